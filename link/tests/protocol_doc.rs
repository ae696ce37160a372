//! docs/protocol.md's worked example and numbers are the encoder's.

mod common;

use fes_link::{Frame, Kind, MAX_FRAME_LEN, MAX_RAW_LEN};

const DOC: &str = include_str!("../../docs/protocol.md");

/// The hex bytes of the doc's line that starts with `label`.
fn doc_bytes(label: &str) -> Vec<u8> {
    let line = DOC
        .lines()
        .find(|l| l.starts_with(label))
        .unwrap_or_else(|| panic!("docs/protocol.md has no line starting {label:?}"));
    line[label.len()..]
        .split_whitespace()
        .map(|h| u8::from_str_radix(h, 16).expect("hex byte"))
        .collect()
}

#[test]
fn the_worked_example_is_what_the_encoder_writes() {
    let frame = Frame::Drive(common::drive());
    assert_eq!(doc_bytes("raw: "), common::raw(&frame));
    assert_eq!(doc_bytes("wire: "), common::wire(&frame));
    let raw = common::raw(&frame);
    let crc = u32::from_le_bytes(raw[raw.len() - 4..].try_into().unwrap());
    assert!(DOC.contains(&format!("CRC 0x{crc:08X}")));
}

#[test]
fn the_kind_table_matches_the_lengths() {
    for kind in Kind::ALL {
        let body = kind.body_len();
        let row = format!("| 0x{:02X} | {:?} |", kind as u8, kind);
        let line = DOC
            .lines()
            .find(|l| l.starts_with(&row))
            .unwrap_or_else(|| panic!("no kind table row {row:?}"));
        assert!(
            line.ends_with(&format!("| {} | {} |", body, body + 7)),
            "{line}"
        );
    }
    assert!(DOC.contains(&format!("before COBS is {MAX_RAW_LEN} bytes")));
    assert!(DOC.contains(&format!("with its delimiter {MAX_FRAME_LEN}")));
    assert!(DOC.contains("is 0xE3069283"));
    assert_eq!(fes_link::crc::crc32c(b"123456789"), 0xE306_9283);
}
