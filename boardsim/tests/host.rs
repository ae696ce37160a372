//! Acquisition's serial side (`fes-serial`) against boards: the emulator under a session that
//! allows the motor more torque than the board does, whose Drives the board must still accept
//! (capped at the limit its BoardInfo announced); and a board of protocol 1, whose shorter
//! BoardInfo the handshake must name as another version rather than as no answer.

use std::io::Write;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use fes_acquisition_core::device::Device;
use fes_board_sim::pty::Pty;
use fes_board_sim::spawn::wait_for_pty;
use fes_link::PROTOCOL_VERSION;
use fes_serial::{SerialDevice, SerialError};
use fes_shared::config::{Safety, Serial};
use fes_subject::{Drive, Motor};

/// The emulator as a child process, killed by its PID on drop.
struct Sim(Child);

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn serial(path: String) -> Serial {
    Serial {
        path,
        ..Serial::default()
    }
}

#[test]
fn torque_above_the_boards_limit_is_sent_at_the_limit_and_accepted() {
    let child = Command::new(env!("CARGO_BIN_EXE_fes-board-sim"))
        .args(["--seed", "5"])
        .stdout(Stdio::piped())
        .spawn()
        .expect("start fes-board-sim");
    // Owned first, so that it is killed if its pty never shows.
    let mut sim = Sim(child);
    let pty = wait_for_pty(&mut sim.0, Duration::from_secs(10), |_| {}).expect("its pty");
    let safety = Safety {
        motor_max_nm: 20.0,
        ..Safety::default()
    };
    let mut dev = SerialDevice::open(&serial(pty), &safety).expect("the handshake");
    assert_eq!(
        dev.board_info().motor_max_mnm,
        10_000,
        "fes-board's default"
    );
    let torque = Drive {
        pw_us: 0.0,
        motor: Motor::Torque(15.0),
    };
    for _ in 0..50 {
        dev.read().expect("a Reading");
        dev.apply(torque).expect("a Drive");
    }
    dev.read().expect("the Reading after the last Drive");
    let board = dev.stats().board;
    println!("board counters after 50 Drives of 15 N.m: {board:?}");
    // Uncapped, every one of them is rejected for its torque. A Drive that a loaded machine sends
    // late is rejected too (stale), so the count of rejections is not asserted to be 0.
    assert!(board.drives_accepted > 0, "{board:?}");
}

/// The 21-byte BoardInfo of a protocol-1 board (kind 2; version 1, the rest zero), on the wire.
fn protocol_1_board_info() -> Vec<u8> {
    let mut raw = vec![0x02];
    raw.extend_from_slice(&1u16.to_le_bytes());
    raw.resize(1 + 21, 0);
    raw.extend_from_slice(&fes_link::crc::crc32c(&raw).to_le_bytes());
    let mut wire = vec![0u8; fes_link::MAX_FRAME_LEN];
    let n = fes_link::cobs::encode(&raw, &mut wire).unwrap();
    wire.truncate(n);
    wire.push(0);
    wire
}

#[test]
fn a_protocol_1_board_is_named_as_another_version() {
    let mut pty = Pty::open().expect("a pty");
    let path = pty.slave_path.clone();
    let done = Arc::new(AtomicBool::new(false));
    // The fake board answers nothing in particular: it repeats its BoardInfo, as a board
    // answering each Hello would, until the host has made up its mind.
    let board = {
        let done = Arc::clone(&done);
        std::thread::spawn(move || {
            let frame = protocol_1_board_info();
            while !done.load(Ordering::Relaxed) {
                let _ = pty.master.write_all(&frame);
                std::thread::sleep(Duration::from_millis(20));
            }
        })
    };
    let result = SerialDevice::open(&serial(path), &Safety::default());
    done.store(true, Ordering::Relaxed);
    board.join().unwrap();
    let err = result.expect_err("a protocol-1 board");
    assert!(
        matches!(
            err,
            SerialError::BoardInfoLength {
                got: 21,
                expected: 25,
                host: PROTOCOL_VERSION,
                ..
            }
        ),
        "{err}"
    );
}
