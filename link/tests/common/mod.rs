//! Frames and helpers shared by the integration tests.
#![allow(dead_code)]

use fes_link::{
    BoardInfo, BoardKind, BoardState, Drive, DriveFlags, FaultFlags, Frame, Hello, MAX_FRAME_LEN,
    Nack, NackReason, Reading, ReadingCounters, encode,
};

pub fn hello() -> Hello {
    Hello {
        protocol_version: fes_link::PROTOCOL_VERSION,
        host_version: [0, 1, 0],
        nonce: 0x1234_5678,
    }
}

pub fn board_info() -> BoardInfo {
    BoardInfo {
        protocol_version: fes_link::PROTOCOL_VERSION,
        firmware_version: [1, 2, 3],
        board_kind: BoardKind::PcEmulator,
        nonce: 0x1234_5678,
        pw_ceiling_us: 500,
        slew_up_us_per_10ms: 7,
        link_watchdog_ms: 30,
        tick_us: fes_link::TICK_US,
        samples_per_tick: fes_link::SAMPLES_PER_TICK,
        motor_max_mnm: 7_500,
    }
}

pub fn drive() -> Drive {
    Drive {
        seq: 42,
        pw_x10us: 1500,
        motor_mnm: -250,
        flags: DriveFlags::ARM,
    }
}

pub fn reading() -> Reading {
    Reading {
        seq: 42,
        t_board_us: 430_000,
        elbow_rad: 0.6,
        sea_deflection_rad: -0.0125,
        samples: 10,
        applied_pw_x10us: 1493,
        motor_mnm: -248,
        truth_fes_nm: f32::NAN,
        state: BoardState::Armed,
        fault_flags: FaultFlags::PW_LIMITED,
        last_drive_seq: 41,
        counters: ReadingCounters {
            crc_errors: 3,
            framing_errors: 1,
            drives_accepted: 40,
            drives_rejected: 2,
        },
    }
}

pub fn nack() -> Nack {
    Nack {
        reason: NackReason::StaleSeq,
        rejected_kind: Drive::KIND,
        rejected_seq: 40,
        latest_reading_seq: 42,
    }
}

/// One frame of every kind.
pub fn every_kind() -> [Frame; 5] {
    [
        Frame::Hello(hello()),
        Frame::BoardInfo(board_info()),
        Frame::Drive(drive()),
        Frame::Reading(reading()),
        Frame::Nack(nack()),
    ]
}

/// The complete wire bytes of `frame`.
pub fn wire(frame: &Frame) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode(frame, &mut buf).expect("a test frame encodes");
    buf[..n].to_vec()
}

/// The frame's bytes before COBS: kind | body | crc.
pub fn raw(frame: &Frame) -> Vec<u8> {
    let w = wire(frame);
    let mut out = [0u8; MAX_FRAME_LEN];
    let n = fes_link::cobs::decode(&w[..w.len() - 1], &mut out).unwrap();
    out[..n].to_vec()
}

/// Every result a fresh decoder returns for `bytes`.
pub fn decode_all(bytes: &[u8]) -> Vec<Result<Frame, fes_link::DecodeError>> {
    let mut d = fes_link::Decoder::new();
    let mut out = Vec::new();
    d.feed(bytes, |r| out.push(r));
    out
}
