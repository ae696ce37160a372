//! The byte path: frames through the board's own decoder, damage counted and harmless.

mod common;

use common::{Rig, drive};
use fes_board::BoardConfig;
use fes_link::{DriveFlags, Frame, MAX_FRAME_LEN, encode};

fn bytes(f: &Frame) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode(f, &mut buf).unwrap();
    buf[..n].to_vec()
}

fn feed(rig: &mut Rig, t: u64, wire: &[u8]) -> Vec<Frame> {
    let mut replies = Vec::new();
    for &b in wire {
        replies.extend(rig.board.on_rx_byte(t, b).frame);
    }
    replies
}

#[test]
fn a_corrupted_drive_never_moves_the_pulse_width() {
    let config = BoardConfig {
        slew_up_us_per_10ms: 500,
        ..BoardConfig::default()
    };
    let mut rig = Rig::new(config);
    rig.drive_for(3, 100, true);
    let (r, t) = rig.next_reading();
    let good = bytes(&drive(r.seq, 300, DriveFlags::NONE));
    // Flip every bit of every byte but the delimiter, one at a time: no such frame may change
    // the pulse width (a flip that happens to keep a valid frame would need 3+ bit errors).
    for i in 0..good.len() - 1 {
        for bit in 0..8 {
            let mut bad = good.clone();
            bad[i] ^= 1 << bit;
            feed(&mut rig, t, &bad);
            feed(&mut rig, t, &[0]); // end any frame the flip left open
            assert_eq!(
                rig.pw_us(),
                100.0,
                "byte {i} bit {bit} moved the pulse width"
            );
        }
    }
    let stats = *rig.board.decoder_stats();
    assert!(stats.crc_errors > 0);
    assert_eq!(stats.frames_ok, 0);
    // The intact frame still works, and the counters reach the host in the next Reading.
    feed(&mut rig, t, &good);
    assert_eq!(rig.pw_us(), 300.0);
    let (r, _) = rig.next_reading();
    assert_eq!(
        u32::from(r.counters.crc_errors) + u32::from(r.counters.framing_errors),
        stats.crc_errors + stats.non_crc_errors()
    );
}

#[test]
fn hello_over_the_wire_gets_board_info_with_the_limits() {
    let mut board = common::board(BoardConfig {
        pw_ceiling_us: 350,
        motor_max_nm: 7.25,
        ..BoardConfig::default()
    });
    let replies: Vec<_> = bytes(&common::hello(0xC0FFEE))
        .into_iter()
        .filter_map(|b| board.on_rx_byte(0, b).frame)
        .collect();
    match replies[..] {
        [Frame::BoardInfo(i)] => {
            assert_eq!(i.nonce, 0xC0FFEE);
            assert_eq!(i.protocol_version, fes_link::PROTOCOL_VERSION);
            assert_eq!(i.pw_ceiling_us, 350);
            assert_eq!(i.slew_up_us_per_10ms, 20);
            assert_eq!(i.link_watchdog_ms, 30);
            assert_eq!(i.tick_us, 10_000);
            assert_eq!(i.samples_per_tick, 10);
            assert_eq!(i.motor_max_mnm, 7_250);
        }
        _ => panic!("{replies:?}"),
    }
}
