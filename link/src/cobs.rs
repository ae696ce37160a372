//! Consistent Overhead Byte Stuffing (Cheshire and Baker, 1999): removes every `0x00` from a
//! frame so that `0x00` can delimit frames on the serial line, at a cost of one byte per 254.
//!
//! The encoded data is a sequence of blocks. A block is a code byte `n` (1..=255) followed by
//! `n - 1` non-zero data bytes; it stands for those bytes followed by one zero, except when
//! `n == 255` (a full run of 254 non-zero bytes, no zero) and for the last block (the zero it
//! would add is the frame's end). The encoder here emits the minimal form (no empty block after a
//! final full run); the decoder accepts both that and the form with a trailing `0x01`.
//!
//! Written by hand (a few lines) rather than with a crate, so that the streaming decoder can own
//! its buffer and the exact rules above are the crate's own.

use thiserror::Error;

/// The largest encoded size of `raw_len` bytes: one code byte, plus one more per full run of 254.
pub const fn max_encoded_len(raw_len: usize) -> usize {
    raw_len + 1 + raw_len / 254
}

/// Why COBS encoding or decoding failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum CobsError {
    /// The output buffer cannot hold the result.
    #[error("COBS output buffer too small: needs at least {needed} bytes, has {available}")]
    OutputTooSmall { needed: usize, available: usize },
    /// The encoded data was empty: it must hold at least one code byte.
    #[error("COBS data is empty")]
    Empty,
    /// A `0x00` inside encoded data (it only ever delimits frames).
    #[error("COBS data holds a zero at offset {offset}")]
    ZeroByte { offset: usize },
    /// A code byte at `offset` announces more bytes than the data holds.
    #[error("COBS code byte at offset {offset} runs past the end of the data")]
    Truncated { offset: usize },
}

/// Encodes `raw` into `out`, returning the encoded length (no delimiter is written).
pub fn encode(raw: &[u8], out: &mut [u8]) -> Result<usize, CobsError> {
    let needed = max_encoded_len(raw.len());
    if out.len() < needed {
        return Err(CobsError::OutputTooSmall {
            needed,
            available: out.len(),
        });
    }
    let mut code_at = 0; // where the current block's code byte goes
    let mut write = 1;
    let mut code: u8 = 1;
    for (i, &byte) in raw.iter().enumerate() {
        if byte == 0 {
            out[code_at] = code;
            code_at = write;
            write += 1;
            code = 1;
        } else {
            out[write] = byte;
            write += 1;
            code += 1;
            // A full run: close it without an implied zero, and open the next block only if
            // there is data left for it (the minimal form).
            if code == 0xFF && i + 1 < raw.len() {
                out[code_at] = code;
                code_at = write;
                write += 1;
                code = 1;
            }
        }
    }
    out[code_at] = code;
    Ok(write)
}

/// Decodes `encoded` (one frame without its delimiter) into `out`, returning the decoded length.
pub fn decode(encoded: &[u8], out: &mut [u8]) -> Result<usize, CobsError> {
    if encoded.is_empty() {
        return Err(CobsError::Empty);
    }
    let mut read = 0;
    let mut write = 0;
    while read < encoded.len() {
        let code = encoded[read];
        if code == 0 {
            return Err(CobsError::ZeroByte { offset: read });
        }
        let run = usize::from(code) - 1;
        let end = read + 1 + run;
        if end > encoded.len() {
            return Err(CobsError::Truncated { offset: read });
        }
        for (offset, &byte) in encoded.iter().enumerate().take(end).skip(read + 1) {
            if byte == 0 {
                return Err(CobsError::ZeroByte { offset });
            }
            put(out, write, byte)?;
            write += 1;
        }
        read = end;
        if code != 0xFF && read < encoded.len() {
            put(out, write, 0)?;
            write += 1;
        }
    }
    Ok(write)
}

fn put(out: &mut [u8], at: usize, byte: u8) -> Result<(), CobsError> {
    match out.get_mut(at) {
        Some(slot) => {
            *slot = byte;
            Ok(())
        }
        None => Err(CobsError::OutputTooSmall {
            needed: at + 1,
            available: out.len(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BIG: usize = 600;

    fn round_trip(raw: &[u8]) -> ([u8; BIG], usize) {
        let mut enc = [0u8; BIG];
        let n = encode(raw, &mut enc).unwrap();
        assert!(n <= max_encoded_len(raw.len()));
        assert!(!enc[..n].contains(&0), "encoded data holds a zero");
        let mut dec = [0u8; BIG];
        let m = decode(&enc[..n], &mut dec).unwrap();
        assert_eq!(&dec[..m], raw);
        (enc, n)
    }

    fn nonzero_run(len: usize) -> [u8; BIG] {
        let mut raw = [0u8; BIG];
        for (i, b) in raw.iter_mut().enumerate().take(len) {
            *b = (i % 255) as u8 + 1;
        }
        raw
    }

    #[test]
    fn empty_input_is_one_code_byte() {
        let (enc, n) = round_trip(&[]);
        assert_eq!(&enc[..n], &[0x01]);
    }

    #[test]
    fn no_zeros() {
        let (enc, n) = round_trip(&[0x11, 0x22, 0x33]);
        assert_eq!(&enc[..n], &[0x04, 0x11, 0x22, 0x33]);
    }

    #[test]
    fn all_zeros() {
        let (enc, n) = round_trip(&[0, 0, 0]);
        assert_eq!(&enc[..n], &[0x01, 0x01, 0x01, 0x01]);
        let (enc, n) = round_trip(&[0]);
        assert_eq!(&enc[..n], &[0x01, 0x01]);
    }

    #[test]
    fn mixed() {
        let (enc, n) = round_trip(&[0x11, 0x00, 0x00, 0x22, 0x00]);
        assert_eq!(&enc[..n], &[0x02, 0x11, 0x01, 0x02, 0x22, 0x01]);
    }

    #[test]
    fn run_of_254_is_one_full_block() {
        let raw = nonzero_run(254);
        let (enc, n) = round_trip(&raw[..254]);
        assert_eq!(n, 255);
        assert_eq!(enc[0], 0xFF);
        assert_eq!(&enc[1..255], &raw[..254]);
    }

    #[test]
    fn run_of_255_opens_a_second_block() {
        let raw = nonzero_run(255);
        let (enc, n) = round_trip(&raw[..255]);
        assert_eq!(n, 257);
        assert_eq!(enc[0], 0xFF);
        assert_eq!(&enc[255..257], &[0x02, raw[254]]);
    }

    #[test]
    fn run_of_254_then_zero() {
        let mut raw = nonzero_run(255);
        raw[254] = 0;
        let (enc, n) = round_trip(&raw[..255]);
        // FF block (no implied zero), then an empty block that stands for the zero, then the
        // final empty block.
        assert_eq!(n, 257);
        assert_eq!(&enc[255..257], &[0x01, 0x01]);
    }

    #[test]
    fn long_runs_with_zeros_between() {
        let mut raw = nonzero_run(BIG - 10);
        raw[100] = 0;
        raw[400] = 0;
        round_trip(&raw[..BIG - 10]);
    }

    #[test]
    fn decoder_accepts_a_trailing_empty_block_after_a_full_run() {
        let raw = nonzero_run(254);
        let mut enc = [0u8; 256];
        enc[0] = 0xFF;
        enc[1..255].copy_from_slice(&raw[..254]);
        enc[255] = 0x01;
        let mut dec = [0u8; 300];
        let m = decode(&enc, &mut dec).unwrap();
        assert_eq!(&dec[..m], &raw[..254]);
    }

    #[test]
    fn malformed_data_is_refused() {
        let mut out = [0u8; 16];
        assert_eq!(decode(&[], &mut out), Err(CobsError::Empty));
        assert_eq!(
            decode(&[0x03, 0x11], &mut out),
            Err(CobsError::Truncated { offset: 0 })
        );
        assert_eq!(
            decode(&[0x02, 0x11, 0x00], &mut out),
            Err(CobsError::ZeroByte { offset: 2 })
        );
        assert_eq!(
            decode(&[0x03, 0x00, 0x11], &mut out),
            Err(CobsError::ZeroByte { offset: 1 })
        );
    }

    #[test]
    fn small_buffers_are_refused_not_overrun() {
        let mut out = [0u8; 3];
        assert_eq!(
            encode(&[1, 2, 3], &mut out),
            Err(CobsError::OutputTooSmall {
                needed: 4,
                available: 3
            })
        );
        let mut out = [0u8; 2];
        assert!(matches!(
            decode(&[0x04, 1, 2, 3], &mut out),
            Err(CobsError::OutputTooSmall { .. })
        ));
    }
}
