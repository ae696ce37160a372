//! Every kind round-trips, sits at the offsets docs/protocol.md gives, and is refused when its
//! envelope is wrong.

mod common;

use common::*;
use fes_link::{
    BoardInfo, DecodeError, Decoder, Drive, DriveFlags, EncodeError, Frame, Kind, MAX_FRAME_LEN,
    decode, encode,
};

#[test]
fn every_kind_round_trips() {
    for frame in every_kind() {
        let w = wire(&frame);
        assert_eq!(
            *w.last().unwrap(),
            0,
            "a wire frame ends with its delimiter"
        );
        assert!(!w[..w.len() - 1].contains(&0));
        assert!(w.len() <= MAX_FRAME_LEN);
        assert_eq!(decode(&w[..w.len() - 1]), Ok(frame), "{:?}", frame.kind());
        assert_eq!(decode_all(&w), vec![Ok(frame)]);
    }
}

#[test]
fn raw_lengths_are_the_fixed_sizes() {
    for frame in every_kind() {
        assert_eq!(raw(&frame).len(), 1 + frame.kind().body_len() + 4);
    }
    assert_eq!(Kind::Hello.body_len(), 9);
    assert_eq!(Kind::BoardInfo.body_len(), 25);
    assert_eq!(Kind::Drive.body_len(), 11);
    assert_eq!(Kind::Reading.body_len(), 48);
    assert_eq!(Kind::Nack.body_len(), 10);
}

/// Field offsets in the body (raw byte 0 is the kind, so body offset `o` is raw `1 + o`).
fn field(raw: &[u8], offset: usize, len: usize) -> &[u8] {
    &raw[1 + offset..1 + offset + len]
}

#[test]
fn hello_and_board_info_layouts() {
    let r = raw(&Frame::Hello(hello()));
    assert_eq!(r[0], 0x01);
    assert_eq!(field(&r, 0, 2), &2u16.to_le_bytes());
    assert_eq!(field(&r, 2, 3), &[0, 1, 0]);
    assert_eq!(field(&r, 5, 4), &0x1234_5678u32.to_le_bytes());

    let r = raw(&Frame::BoardInfo(board_info()));
    assert_eq!(r[0], 0x02);
    assert_eq!(field(&r, 0, 2), &2u16.to_le_bytes());
    assert_eq!(field(&r, 2, 3), &[1, 2, 3]);
    assert_eq!(field(&r, 5, 1), &[2]);
    assert_eq!(field(&r, 6, 4), &0x1234_5678u32.to_le_bytes());
    assert_eq!(field(&r, 10, 2), &500u16.to_le_bytes());
    assert_eq!(field(&r, 12, 2), &7u16.to_le_bytes());
    assert_eq!(field(&r, 14, 2), &30u16.to_le_bytes());
    assert_eq!(field(&r, 16, 4), &10_000u32.to_le_bytes());
    assert_eq!(field(&r, 20, 1), &[10]);
    assert_eq!(field(&r, 21, 4), &7_500u32.to_le_bytes());
}

/// Protocol 2 appended the board's motor limit: every value of it comes back, and the fields
/// of version 1 stay where a version-1 BoardInfo had them (the layout test above).
#[test]
fn board_info_carries_the_motor_limit() {
    for motor_max_mnm in [0, 1, 10_000, 50_000, u32::MAX] {
        let frame = Frame::BoardInfo(BoardInfo {
            motor_max_mnm,
            ..board_info()
        });
        let w = wire(&frame);
        assert_eq!(decode(&w[..w.len() - 1]), Ok(frame));
        assert_eq!(field(&raw(&frame), 21, 4), &motor_max_mnm.to_le_bytes());
    }
    assert_eq!(board_info().motor_max_nm(), 7.5);
}

/// A version-1 board's BoardInfo (21 bytes, no motor limit) is intact but of the wrong length:
/// what the host's handshake names as a board of another version.
#[test]
fn a_version_1_board_info_is_refused_for_its_length() {
    let mut covered = raw(&Frame::BoardInfo(board_info()));
    covered.truncate(covered.len() - 4 - 4);
    covered[1..3].copy_from_slice(&1u16.to_le_bytes());
    assert_eq!(
        decode_raw(&with_crc(&covered)),
        Err(DecodeError::WrongLength {
            kind: BoardInfo::KIND,
            expected: 25,
            got: 21
        })
    );
}

#[test]
fn drive_and_nack_layouts() {
    let r = raw(&Frame::Drive(drive()));
    assert_eq!(r[0], 0x03);
    assert_eq!(field(&r, 0, 4), &42u32.to_le_bytes());
    assert_eq!(field(&r, 4, 2), &1500u16.to_le_bytes());
    assert_eq!(field(&r, 6, 4), &(-250i32).to_le_bytes());
    assert_eq!(field(&r, 10, 1), &[0b010]);

    let r = raw(&Frame::Nack(nack()));
    assert_eq!(r[0], 0x05);
    assert_eq!(field(&r, 0, 1), &[6]);
    assert_eq!(field(&r, 1, 1), &[0x03]);
    assert_eq!(field(&r, 2, 4), &40u32.to_le_bytes());
    assert_eq!(field(&r, 6, 4), &42u32.to_le_bytes());
}

#[test]
fn reading_layout() {
    let reading = reading();
    let r = raw(&Frame::Reading(reading));
    assert_eq!(r[0], 0x04);
    assert_eq!(field(&r, 0, 4), &42u32.to_le_bytes());
    assert_eq!(field(&r, 4, 8), &430_000u64.to_le_bytes());
    assert_eq!(field(&r, 12, 4), &0.6f32.to_le_bytes());
    assert_eq!(field(&r, 16, 4), &(-0.0125f32).to_le_bytes());
    assert_eq!(field(&r, 20, 1), &[10]);
    assert_eq!(field(&r, 21, 2), &1493u16.to_le_bytes());
    assert_eq!(field(&r, 23, 4), &(-248i32).to_le_bytes());
    assert_eq!(field(&r, 27, 4), &f32::NAN.to_le_bytes());
    assert_eq!(field(&r, 31, 1), &[1]);
    assert_eq!(field(&r, 32, 2), &0b10u16.to_le_bytes());
    assert_eq!(field(&r, 34, 4), &41u32.to_le_bytes());
    assert_eq!(field(&r, 38, 2), &3u16.to_le_bytes());
    assert_eq!(field(&r, 40, 2), &1u16.to_le_bytes());
    assert_eq!(field(&r, 42, 4), &40u32.to_le_bytes());
    assert_eq!(field(&r, 46, 2), &2u16.to_le_bytes());
}

#[test]
fn the_crc_covers_kind_and_body() {
    for frame in every_kind() {
        let r = raw(&frame);
        let (covered, crc) = r.split_at(r.len() - 4);
        assert_eq!(crc, fes_link::crc::crc32c(covered).to_le_bytes());
    }
}

/// COBS-encodes `raw` (kind | body | crc, given) and returns the decoder's verdict.
fn decode_raw(raw: &[u8]) -> Result<Frame, DecodeError> {
    let mut enc = [0u8; 300];
    let n = fes_link::cobs::encode(raw, &mut enc).unwrap();
    decode(&enc[..n])
}

/// `kind | body` with a correct CRC appended.
fn with_crc(covered: &[u8]) -> Vec<u8> {
    let mut v = covered.to_vec();
    v.extend_from_slice(&fes_link::crc::crc32c(covered).to_le_bytes());
    v
}

#[test]
fn an_intact_frame_of_unknown_kind_is_refused() {
    for kind in [0x00, 0x06, 0x7F, 0xFF] {
        let mut covered = raw(&Frame::Drive(drive()));
        covered.truncate(covered.len() - 4);
        covered[0] = kind;
        assert_eq!(
            decode_raw(&with_crc(&covered)),
            Err(DecodeError::UnknownKind { kind })
        );
    }
}

#[test]
fn an_intact_frame_of_the_wrong_length_is_refused() {
    let mut covered = raw(&Frame::Drive(drive()));
    covered.truncate(covered.len() - 4);
    let mut longer = covered.clone();
    longer.push(7);
    assert_eq!(
        decode_raw(&with_crc(&longer)),
        Err(DecodeError::WrongLength {
            kind: Drive::KIND,
            expected: 11,
            got: 12
        })
    );
    covered.pop();
    assert_eq!(
        decode_raw(&with_crc(&covered)),
        Err(DecodeError::WrongLength {
            kind: Drive::KIND,
            expected: 11,
            got: 10
        })
    );
    // Only the kind byte: a body of length 0.
    assert!(matches!(
        decode_raw(&with_crc(&[Drive::KIND])),
        Err(DecodeError::WrongLength { got: 0, .. })
    ));
}

#[test]
fn a_frame_shorter_than_its_envelope_is_refused() {
    for len in 0..5 {
        let raw = [0x03u8; 4];
        assert_eq!(
            decode_raw(&raw[..len.min(4)]),
            Err(DecodeError::TooShort { len: len.min(4) })
        );
    }
}

#[test]
fn a_crc_mismatch_is_refused_and_reports_both_values() {
    let mut r = raw(&Frame::Drive(drive()));
    let n = r.len();
    r[n - 1] ^= 0x80;
    let Err(DecodeError::BadCrc { received, computed }) = decode_raw(&r) else {
        panic!("expected a CRC error");
    };
    assert_eq!(received ^ computed, 0x8000_0000);
}

#[test]
fn undefined_field_values_are_refused() {
    // (frame, body offset of a u8 field, a value outside its enumeration, field name)
    let cases: [(Frame, usize, u8, &str); 5] = [
        (Frame::Drive(drive()), 10, 0b1000, "flags"),
        (Frame::BoardInfo(board_info()), 5, 3, "board_kind"),
        (Frame::Reading(reading()), 31, 3, "state"),
        (Frame::Reading(reading()), 33, 0x80, "fault_flags"),
        (Frame::Nack(nack()), 0, 0, "reason"),
    ];
    for (frame, offset, value, name) in cases {
        let mut covered = raw(&frame);
        covered.truncate(covered.len() - 4);
        covered[1 + offset] = value;
        let Err(DecodeError::BadValue { field, .. }) = decode_raw(&with_crc(&covered)) else {
            panic!("{name}: expected a BadValue");
        };
        assert_eq!(field, name);
    }
}

#[test]
fn encode_refuses_a_small_buffer_and_fits_the_largest_frame() {
    let frame = Frame::Reading(reading());
    let need = wire(&frame).len();
    let mut small = vec![0u8; need - 1];
    assert_eq!(
        encode(&frame, &mut small),
        Err(EncodeError::BufferTooSmall {
            needed: need,
            available: need - 1
        })
    );
    let mut exact = vec![0u8; need];
    assert_eq!(encode(&frame, &mut exact), Ok(need));
    // Below 254 bytes COBS adds exactly one byte whatever the zeros, so the longest kind
    // (Reading) is exactly MAX_FRAME_LEN on the wire.
    assert_eq!(need, MAX_FRAME_LEN);
}

#[test]
fn drive_from_units_rounds_saturates_and_refuses_non_finite() {
    let d = Drive::from_units(7, 150.04, -0.25, DriveFlags::MOTOR_TORQUE).unwrap();
    assert_eq!((d.seq, d.pw_x10us, d.motor_mnm), (7, 1500, -250));
    assert_eq!(d.pw_us(), 150.0);
    assert_eq!(d.motor_nm(), -0.25);
    assert_eq!(
        Drive::from_units(7, f64::NAN, 0.0, DriveFlags::NONE),
        Err(EncodeError::NonFinite { field: "pw_us" })
    );
    assert_eq!(
        Drive::from_units(7, 100.0, f64::INFINITY, DriveFlags::NONE),
        Err(EncodeError::NonFinite { field: "motor_nm" })
    );
    assert_eq!(
        Drive::from_units(7, -5.0, 0.0, DriveFlags::NONE)
            .unwrap()
            .pw_x10us,
        0
    );
}

#[test]
fn flags_refuse_reserved_bits() {
    assert_eq!(DriveFlags::from_bits(0b111), Some(DriveFlags::ALL));
    assert_eq!(DriveFlags::from_bits(0b1000), None);
    assert!((DriveFlags::ARM | DriveFlags::STOP).contains(DriveFlags::STOP));
    assert_eq!(fes_link::FaultFlags::from_bits(1 << 6), None);
    assert_eq!(
        fes_link::FaultFlags::from_bits(0b11_1111),
        Some(fes_link::FaultFlags::ALL)
    );
}

#[test]
fn a_decoder_counts_every_rejection_by_cause() {
    let mut d = Decoder::new();
    let good = wire(&Frame::Drive(drive()));
    let mut bad_crc = good.clone();
    bad_crc[2] ^= 0x01; // the seq's 0x2A (byte 0 is a COBS code, 1 the kind)
    d.feed(&good, |_| {});
    d.feed(&bad_crc, |_| {});
    d.feed(&[0x05, 0x01, 0x00], |_| {}); // COBS code runs past the end
    let s = *d.stats();
    assert_eq!(s.frames_ok, 1);
    assert_eq!(s.crc_errors, 1);
    assert_eq!(s.framing_errors, 1);
    assert_eq!(s.non_crc_errors(), 1);
    assert_eq!(s.bytes_discarded as usize, bad_crc.len() - 1 + 2);
}
