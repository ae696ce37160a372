//! The streaming decoder on the byte streams a serial line produces: split frames, frames back
//! to back, garbage, truncation, overlong runs.

mod common;

use common::*;
use fes_link::{DecodeError, Decoder, Frame, MAX_ENCODED_LEN};

#[test]
fn a_frame_split_across_many_pushes() {
    let frame = Frame::Reading(reading());
    let w = wire(&frame);
    let mut d = Decoder::new();
    for &b in &w[..w.len() - 1] {
        assert_eq!(d.push(b), None);
    }
    assert_eq!(d.pending(), w.len() - 1);
    assert_eq!(d.push(0), Some(Ok(frame)));
    assert_eq!(d.pending(), 0);
    // And in uneven slices through feed.
    let mut got = Vec::new();
    for chunk in w.chunks(7) {
        d.feed(chunk, |r| got.push(r));
    }
    assert_eq!(got, vec![Ok(frame)]);
    assert_eq!(d.stats().frames_ok, 2);
}

#[test]
fn frames_back_to_back() {
    let frames = every_kind();
    let bytes: Vec<u8> = frames.iter().flat_map(wire).collect();
    let got = decode_all(&bytes);
    assert_eq!(got, frames.iter().map(|f| Ok(*f)).collect::<Vec<_>>());
}

#[test]
fn extra_delimiters_are_ignored() {
    let frame = Frame::Drive(drive());
    let mut bytes = vec![0, 0, 0];
    bytes.extend(wire(&frame));
    bytes.extend([0, 0]);
    bytes.extend(wire(&frame));
    let mut d = Decoder::new();
    let mut got = Vec::new();
    d.feed(&bytes, |r| got.push(r));
    assert_eq!(got, vec![Ok(frame), Ok(frame)]);
    assert_eq!(d.stats().bytes_discarded, 0);
}

#[test]
fn garbage_before_and_between_frames() {
    let a = Frame::Hello(hello());
    let b = Frame::Drive(drive());
    let mut bytes = vec![0x13, 0x37, 0xFF, 0x42, 0x00]; // garbage ending in a delimiter
    bytes.extend(wire(&a));
    bytes.extend([0x99, 0x01, 0x02, 0x00]);
    bytes.extend(wire(&b));
    let got = decode_all(&bytes);
    let oks: Vec<_> = got.iter().filter_map(|r| r.ok()).collect();
    assert_eq!(oks, vec![a, b]);
    assert_eq!(got.len(), 4, "each garbage run is one rejected frame");
}

#[test]
fn garbage_without_a_delimiter_costs_only_the_frame_it_merges_with() {
    let a = Frame::Reading(reading());
    let b = Frame::Drive(drive());
    let mut bytes = vec![0x13, 0x37];
    bytes.extend(wire(&a)); // merges with the garbage: lost
    bytes.extend(wire(&b));
    let got = decode_all(&bytes);
    assert!(got[0].is_err());
    assert_eq!(got[1], Ok(b));
}

#[test]
fn a_truncated_frame_followed_by_a_good_one() {
    let a = Frame::Reading(reading());
    let b = Frame::Drive(drive());
    let wa = wire(&a);
    // Truncated on the line: bytes lost from its end, its delimiter arrives.
    for cut in 1..wa.len() - 1 {
        let mut bytes = wa[..wa.len() - 1 - cut].to_vec();
        bytes.push(0);
        bytes.extend(wire(&b));
        let got = decode_all(&bytes);
        assert_eq!(got.last(), Some(&Ok(b)), "cut {cut}");
        assert!(got[..got.len() - 1].iter().all(|r| r.is_err()), "cut {cut}");
    }
    // A sender restarted mid-frame: its partial frame ends at the lone 0x00 it sends first.
    let mut bytes = wa[..20].to_vec();
    bytes.push(0);
    bytes.extend(wire(&b));
    assert_eq!(decode_all(&bytes).last(), Some(&Ok(b)));
}

#[test]
fn an_overlong_run_is_dropped_up_to_the_next_delimiter() {
    let b = Frame::Drive(drive());
    let mut bytes = vec![0x55; 3 * MAX_ENCODED_LEN + 7];
    bytes.push(0);
    bytes.extend(wire(&b));
    let mut d = Decoder::new();
    let mut got = Vec::new();
    d.feed(&bytes, |r| got.push(r));
    assert_eq!(
        got,
        vec![
            Err(DecodeError::Overlong {
                len: 3 * MAX_ENCODED_LEN + 7,
                max: MAX_ENCODED_LEN
            }),
            Ok(b)
        ]
    );
    let s = d.stats();
    assert_eq!(s.resyncs, 1);
    assert_eq!(s.framing_errors, 1);
    assert_eq!(s.bytes_discarded as usize, 3 * MAX_ENCODED_LEN + 7);
}

#[test]
fn a_run_of_exactly_the_longest_frame_is_not_overlong() {
    let mut bytes = vec![0x55; MAX_ENCODED_LEN];
    bytes.push(0);
    let got = decode_all(&bytes);
    assert_eq!(got.len(), 1);
    assert!(!matches!(got[0], Err(DecodeError::Overlong { .. })));
    bytes.insert(0, 0x55);
    assert!(matches!(
        decode_all(&bytes)[..],
        [Err(DecodeError::Overlong { .. })]
    ));
}

#[test]
fn reset_drops_a_partial_frame_uncounted() {
    let b = Frame::Drive(drive());
    let mut d = Decoder::new();
    d.feed(&wire(&b)[..5], |_| panic!("no frame yet"));
    d.reset();
    let mut got = Vec::new();
    d.feed(&wire(&b), |r| got.push(r));
    assert_eq!(got, vec![Ok(b)]);
    assert_eq!(
        *d.stats(),
        fes_link::DecoderStats {
            frames_ok: 1,
            ..Default::default()
        }
    );
}
