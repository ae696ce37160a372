//! Structured: starts from one of a few valid small recordings (finished or killed, zstd, lz4
//! or plain chunks) and applies the edits the input describes (flip, set, insert or delete a
//! byte, cut the file), so that most inputs stay close enough to a real recording to get past
//! the magic and the record framing. The reader must not panic, and recovery must pass
//! `fes_fuzz::check_recover`.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;

fn bases() -> &'static [Vec<u8>] {
    static BASES: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    BASES.get_or_init(|| {
        let mut v = Vec::new();
        for compression in ["none", "zstd", "lz4"] {
            for finished in [true, false] {
                v.push(fes_fuzz::small_recording(compression, 2, finished));
            }
        }
        v
    })
}

fuzz_target!(|data: &[u8]| {
    let Some((&pick, edits)) = data.split_first() else {
        return;
    };
    let bases = bases();
    let mut bytes = bases[pick as usize % bases.len()].clone();
    // Each edit: kind, a 16-bit position (scaled to the current length), a value.
    for e in edits.chunks_exact(4).take(16) {
        if bytes.is_empty() {
            break;
        }
        let at = u16::from_le_bytes([e[1], e[2]]) as usize * bytes.len() / 65536;
        match e[0] % 5 {
            0 => bytes[at] ^= e[3] | 1,
            1 => bytes[at] = e[3],
            2 => bytes.insert(at, e[3]),
            3 => {
                bytes.remove(at);
            }
            _ => bytes.truncate(at),
        }
    }
    // The reader's outcome is checked against recovery's inside check_recover.
    fes_fuzz::check_recover(&bytes);
});
