//! Property tests: arbitrary frames round-trip; no byte soup panics the decoder; bit errors and
//! truncation never turn into a frame other than the one sent; garbage between frames costs no
//! frame after its terminating `0x00`.
//!
//! proptest draws from its own generator, seeded here with a fixed value (no failure files
//! written): every run checks the same cases.

mod common;

use common::*;
use fes_link::{
    BoardInfo, BoardKind, BoardState, Decoder, Drive, DriveFlags, FaultFlags, Frame, Hello, Nack,
    NackReason, Reading, ReadingCounters,
};
use proptest::prelude::*;
use proptest::test_runner::RngSeed;

fn config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        rng_seed: RngSeed::Fixed(0x0FE5_0113),
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// Any f32 bit pattern: NaNs, infinities, subnormals and -0.0 included.
fn any_f32_bits() -> impl Strategy<Value = f32> {
    any::<u32>().prop_map(f32::from_bits)
}

fn any_frame() -> impl Strategy<Value = Frame> {
    let hello = (any::<u16>(), any::<[u8; 3]>(), any::<u32>()).prop_map(|(v, h, n)| {
        Frame::Hello(Hello {
            protocol_version: v,
            host_version: h,
            nonce: n,
        })
    });
    let board_kind = prop_oneof![
        Just(BoardKind::Silicon),
        Just(BoardKind::QemuEmulation),
        Just(BoardKind::PcEmulator)
    ];
    let info = (
        (any::<u16>(), any::<[u8; 3]>(), board_kind, any::<u32>()),
        (
            any::<u16>(),
            any::<u16>(),
            any::<u16>(),
            any::<u32>(),
            any::<u8>(),
            any::<u32>(),
        ),
    )
        .prop_map(
            |((v, fw, kind, nonce), (ceil, slew, wd, tick, spt, motor))| {
                Frame::BoardInfo(BoardInfo {
                    protocol_version: v,
                    firmware_version: fw,
                    board_kind: kind,
                    nonce,
                    pw_ceiling_us: ceil,
                    slew_up_us_per_10ms: slew,
                    link_watchdog_ms: wd,
                    tick_us: tick,
                    samples_per_tick: spt,
                    motor_max_mnm: motor,
                })
            },
        );
    let drive = (any::<u32>(), any::<u16>(), any::<i32>(), 0u8..8).prop_map(|(s, pw, m, f)| {
        Frame::Drive(Drive {
            seq: s,
            pw_x10us: pw,
            motor_mnm: m,
            flags: DriveFlags::from_bits(f).expect("0..8 are defined bits"),
        })
    });
    let state = prop_oneof![
        Just(BoardState::Unarmed),
        Just(BoardState::Armed),
        Just(BoardState::Tripped)
    ];
    let reading = (
        (
            any::<u32>(),
            any::<u64>(),
            any_f32_bits(),
            any_f32_bits(),
            any::<u8>(),
            any::<u16>(),
            any::<i32>(),
            any_f32_bits(),
        ),
        (state, 0u16..64, any::<u32>(), any::<(u16, u16, u32, u16)>()),
    )
        .prop_map(
            |((seq, t, elbow, sea, n, pw, motor, truth), (state, faults, last, c))| {
                Frame::Reading(Reading {
                    seq,
                    t_board_us: t,
                    elbow_rad: elbow,
                    sea_deflection_rad: sea,
                    samples: n,
                    applied_pw_x10us: pw,
                    motor_mnm: motor,
                    truth_fes_nm: truth,
                    state,
                    fault_flags: FaultFlags::from_bits(faults).expect("0..64 are defined bits"),
                    last_drive_seq: last,
                    counters: ReadingCounters {
                        crc_errors: c.0,
                        framing_errors: c.1,
                        drives_accepted: c.2,
                        drives_rejected: c.3,
                    },
                })
            },
        );
    let reason = (1u8..=10).prop_map(|r| match r {
        1 => NackReason::BadCrc,
        2 => NackReason::Framing,
        3 => NackReason::UnknownKind,
        4 => NackReason::WrongLength,
        5 => NackReason::BadValue,
        6 => NackReason::StaleSeq,
        7 => NackReason::DuplicateSeq,
        8 => NackReason::NoSession,
        9 => NackReason::VersionMismatch,
        _ => NackReason::WrongDirection,
    });
    let nack = (reason, any::<u8>(), any::<u32>(), any::<u32>()).prop_map(|(r, k, s, l)| {
        Frame::Nack(Nack {
            reason: r,
            rejected_kind: k,
            rejected_seq: s,
            latest_reading_seq: l,
        })
    });
    prop_oneof![hello, info, drive, reading, nack]
}

/// Every frame `bytes` decode to, each asserted equal to `sent`; returns how many there were.
fn only_frames_equal_to(sent: &Frame, bytes: &[u8]) -> Result<usize, TestCaseError> {
    let mut n = 0;
    for f in decode_all(bytes).into_iter().flatten() {
        prop_assert_eq!(&f, sent);
        n += 1;
    }
    Ok(n)
}

proptest! {
    #![proptest_config(config(1024))]

    #[test]
    fn arbitrary_frames_round_trip(frame in any_frame()) {
        let w = wire(&frame);
        prop_assert!(!w[..w.len() - 1].contains(&0));
        prop_assert_eq!(decode_all(&w), vec![Ok(frame)]);
        prop_assert_eq!(wire(&decode_all(&w)[0].unwrap()), w);
    }

    #[test]
    fn byte_soup_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let mut d = Decoder::new();
        let mut results = 0u32;
        d.feed(&bytes, |_| results += 1);
        let s = *d.stats();
        prop_assert_eq!(s.frames_ok + s.crc_errors + s.non_crc_errors(), results);
        prop_assert!(d.pending() <= bytes.len());
        let _ = fes_link::decode(&bytes);
    }

    /// Soup biased towards what a decoder must reject: a valid frame's bytes, mutated.
    #[test]
    fn mutated_frames_never_panic(
        frame in any_frame(),
        edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8),
    ) {
        let mut w = wire(&frame);
        for (at, byte) in edits {
            let i = at % w.len();
            w[i] = byte;
        }
        for f in decode_all(&w).into_iter().flatten() {
            // Whatever decodes re-encodes to itself.
            let again = wire(&f);
            prop_assert_eq!(decode_all(&again), vec![Ok(f)]);
        }
    }

    #[test]
    fn truncation_never_yields_another_frame(frame in any_frame()) {
        let w = wire(&frame);
        for cut in 0..w.len() {
            prop_assert_eq!(only_frames_equal_to(&frame, &w[..cut])?, 0);
            let mut delimited = w[..cut].to_vec();
            delimited.push(0);
            // Only the complete frame (cut = len - 1, its own delimiter re-added) decodes.
            let n = only_frames_equal_to(&frame, &delimited)?;
            prop_assert_eq!(n, usize::from(cut == w.len() - 1));
        }
    }
}

proptest! {
    #![proptest_config(config(256))]

    /// Every single bit of the wire frame, delimiter included, flipped in turn; and after the
    /// damage a lone 0x00 and a good frame: the good frame always decodes.
    #[test]
    fn any_single_bit_flip_never_yields_another_frame(frame in any_frame(), next in any_frame()) {
        let w = wire(&frame);
        let wn = wire(&next);
        for bit in 0..w.len() * 8 {
            let mut bad = w.clone();
            bad[bit / 8] ^= 1 << (bit % 8);
            prop_assert_eq!(only_frames_equal_to(&frame, &bad)?, 0, "bit {} decoded", bit);
            bad.push(0);
            bad.extend_from_slice(&wn);
            let got: Vec<_> = decode_all(&bad).into_iter().filter_map(|r| r.ok()).collect();
            prop_assert_eq!(got, vec![next], "bit {}", bit);
        }
    }

    #[test]
    fn two_or_three_bit_flips_never_yield_another_frame(
        frame in any_frame(),
        bits in proptest::collection::btree_set(any::<usize>(), 2..=3),
    ) {
        let mut w = wire(&frame);
        let total = w.len() * 8;
        let mut flipped = std::collections::BTreeSet::new();
        for b in bits {
            flipped.insert(b % total);
        }
        for b in &flipped {
            w[b / 8] ^= 1 << (b % 8);
        }
        let n = only_frames_equal_to(&frame, &w)?;
        prop_assert_eq!(n, 0, "{:?} decoded", flipped);
    }

    /// Frames with arbitrary garbage (zeros allowed) after each, every garbage run terminated by
    /// a 0x00: every frame still decodes, in order, and nothing else does.
    #[test]
    fn garbage_between_frames_costs_no_frame(
        items in proptest::collection::vec(
            (any_frame(), proptest::collection::vec(any::<u8>(), 0..120)),
            1..8,
        ),
    ) {
        let mut bytes = Vec::new();
        for (frame, garbage) in &items {
            bytes.extend(wire(frame));
            bytes.extend(garbage);
            bytes.push(0);
        }
        let got: Vec<_> = decode_all(&bytes).into_iter().filter_map(|r| r.ok()).collect();
        let sent: Vec<_> = items.iter().map(|(f, _)| *f).collect();
        prop_assert_eq!(got, sent);
    }
}
