//! Feeds arbitrary bytes to the board link's streaming decoder. It must never panic, its counters
//! must account for every result, and every frame it accepts must re-encode to a wire frame that
//! decodes (streaming and one-shot) to the same frame.
#![no_main]

use fes_link::{Decoder, Frame, MAX_FRAME_LEN, decode, encode};
use libfuzzer_sys::fuzz_target;

fn check_re_encodes(frame: &Frame) {
    let mut wire = [0u8; MAX_FRAME_LEN];
    let n = encode(frame, &mut wire).expect("a decoded frame encodes");
    assert_eq!(wire[n - 1], 0, "a wire frame ends with its delimiter");
    assert_eq!(decode(&wire[..n - 1]).as_ref(), Ok(frame));
    let mut fresh = Decoder::new();
    let mut again = None;
    fresh.feed(&wire[..n], |r| {
        assert!(again.is_none(), "one wire frame decoded to two results");
        again = Some(r);
    });
    assert_eq!(again.as_ref(), Some(&Ok(*frame)));
}

fuzz_target!(|data: &[u8]| {
    let mut decoder = Decoder::new();
    let mut results = 0u32;
    decoder.feed(data, |r| {
        results += 1;
        if let Ok(frame) = r {
            check_re_encodes(&frame);
        }
    });
    let s = decoder.stats();
    assert_eq!(s.frames_ok + s.crc_errors + s.non_crc_errors(), results);
    if let Ok(frame) = decode(data) {
        check_re_encodes(&frame);
    }
});
