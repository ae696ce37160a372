//! Reading records with every chunk's CRC checked first, and naming the first damaged chunk of a
//! recording by index and byte offset.
//!
//! Each chunk stores the CRC-32 of its uncompressed records. mcap's `ChunkFlattener` checks it
//! only on request, and then at the chunk's end, after its records were handed out; a flipped
//! byte in a compressed chunk can also decompress to a record length of exabytes, which it tries
//! to allocate. [`checked_records`] drives mcap's sans-io reader instead, which decompresses a
//! whole chunk (at most [`RECORD_LIMIT`]) and checks its CRC before any record of it is parsed.
//! mcap's error (`BadChunkCrc { saved, calculated }`) does not say which chunk, so
//! [`first_bad_chunk`] walks the top-level records and reads each chunk on its own. Only the
//! chunks' records are covered: metadata records carry no CRC, attachments their own (which mcap
//! checks).

use mcap::McapError;
use mcap::records::{Record, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

/// Longest record, and longest chunk compressed or not, the readers accept (bytes). The
/// recorder's chunks are 1 MiB; a length above this is damage, not data to allocate for.
pub const RECORD_LIMIT: usize = 64 << 20;

/// The records of `buf` (an MCAP file from its magic, possibly cut short) in file order, chunks
/// unpacked, each chunk CRC-checked before its first record is returned. Ends after the first
/// error.
pub fn checked_records(buf: &[u8]) -> CheckedRecords<'_> {
    CheckedRecords {
        buf,
        reader: LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_skip_end_magic(true)
                .with_prevalidate_chunk_crcs(true)
                .with_record_length_limit(RECORD_LIMIT),
        ),
        failed: false,
    }
}

/// See [`checked_records`].
pub struct CheckedRecords<'a> {
    buf: &'a [u8],
    reader: LinearReader,
    failed: bool,
}

impl std::fmt::Debug for CheckedRecords<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CheckedRecords")
            .field("unread", &self.buf.len())
            .finish_non_exhaustive()
    }
}

impl Iterator for CheckedRecords<'_> {
    type Item = Result<Record<'static>, McapError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        while let Some(event) = self.reader.next_event() {
            let out = match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    // Never more than what is left: `need` comes from lengths in the file.
                    let n = need.min(self.buf.len());
                    self.reader.insert(n).copy_from_slice(&self.buf[..n]);
                    self.reader.notify_read(n);
                    self.buf = &self.buf[n..];
                    continue;
                }
                Ok(LinearReadEvent::Record { data, opcode }) => {
                    mcap::parse_record(opcode, data).map(Record::into_owned)
                }
                Err(e) => Err(e),
            };
            self.failed = out.is_err();
            return Some(out);
        }
        None
    }
}

/// What is wrong with a chunk.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ChunkProblem {
    /// Its records decompressed, but not to what was written.
    #[error("CRC mismatch (saved {saved:#010x}, calculated {calculated:#010x})")]
    Crc { saved: u32, calculated: u32 },
    /// Its records could not be decompressed or parsed.
    #[error("unreadable ({0})")]
    Unreadable(String),
}

/// A damaged chunk: the `index`-th chunk record of the file (from 0), starting at byte `offset`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BadChunk {
    pub index: u64,
    pub offset: u64,
    pub problem: ChunkProblem,
}

impl std::fmt::Display for BadChunk {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "chunk {} at byte {} is damaged: {}",
            self.index, self.offset, self.problem
        )
    }
}

/// Opcode and length of every record (bytes).
const RECORD_PREFIX: usize = 9;

/// The first chunk of `buf` (a whole MCAP file, possibly cut short) whose records fail their CRC
/// or cannot be read; None if every whole chunk is sound. The walk stops at a cut-off record or
/// an opcode MCAP does not define (the file is damaged there, but not inside a chunk).
pub fn first_bad_chunk(buf: &[u8]) -> Option<BadChunk> {
    let mut pos = mcap::MAGIC.len();
    let mut index = 0;
    let mut one = Vec::new();
    while pos + RECORD_PREFIX <= buf.len() {
        let opcode = buf[pos];
        if !(op::HEADER..=op::DATA_END).contains(&opcode) {
            return None;
        }
        let len = u64::from_le_bytes(buf[pos + 1..pos + RECORD_PREFIX].try_into().unwrap());
        let end = usize::try_from(len)
            .ok()
            .and_then(|l| (pos + RECORD_PREFIX).checked_add(l))
            .filter(|&end| end <= buf.len())?;
        if opcode == op::CHUNK {
            one.clear();
            one.extend_from_slice(mcap::MAGIC);
            one.extend_from_slice(&buf[pos..end]);
            if let Some(problem) = check_one(&one) {
                return Some(BadChunk {
                    index,
                    offset: pos as u64,
                    problem,
                });
            }
            index += 1;
        }
        pos = end;
    }
    None
}

/// Reads a file made of the magic and one chunk record, CRC checked.
fn check_one(file: &[u8]) -> Option<ChunkProblem> {
    match checked_records(file).find_map(Result::err)? {
        McapError::BadChunkCrc { saved, calculated } => {
            Some(ChunkProblem::Crc { saved, calculated })
        }
        e => Some(ChunkProblem::Unreadable(e.to_string())),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::recording::Recording;
    use fes_shared::messages::Sample;

    /// Three flushed chunks of samples, in a finished file.
    fn three_chunks(compression: &str) -> Vec<u8> {
        let dir = std::env::temp_dir().join(format!(
            "fes-chunk-check-{compression}-{:?}-{}",
            std::thread::current().id(),
            std::process::id()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("{compression}.mcap"));
        let _ = std::fs::remove_file(&path);
        let mut rec = Recording::create(&path, compression, 0).unwrap();
        let mut ch = rec.add_channel::<Sample>().unwrap();
        for k in 0..30 {
            let s = Sample {
                seq: k,
                z_nm: k as f64 * 0.25,
                ..Sample::default()
            };
            rec.write(&mut ch, &s).unwrap();
            if k % 10 == 9 {
                rec.flush().unwrap();
            }
        }
        rec.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        bytes
    }

    /// Offsets of the chunk records and the range of each one's compressed records.
    pub(crate) fn chunk_spans(buf: &[u8]) -> Vec<(usize, std::ops::Range<usize>)> {
        let mut pos = mcap::MAGIC.len();
        let mut out = vec![];
        while pos + RECORD_PREFIX <= buf.len() {
            let len = u64::from_le_bytes(buf[pos + 1..pos + 9].try_into().unwrap()) as usize;
            let end = pos + RECORD_PREFIX + len;
            if buf[pos] == op::CHUNK {
                // start, end, uncompressed size (u64 each), CRC (u32), compression (u32-prefixed
                // string), compressed size (u64), then the records.
                let at = pos + RECORD_PREFIX + 28;
                let name_len = u32::from_le_bytes(buf[at..at + 4].try_into().unwrap()) as usize;
                let records = at + 4 + name_len + 8;
                out.push((pos, records..end));
            }
            if buf[pos] == op::FOOTER {
                break;
            }
            pos = end;
        }
        out
    }

    #[test]
    fn sound_files_have_no_bad_chunk() {
        for c in ["zstd", "lz4", "none"] {
            let bytes = three_chunks(c);
            assert!(chunk_spans(&bytes).len() >= 3, "{c}");
            assert_eq!(first_bad_chunk(&bytes), None, "{c}");
        }
    }

    /// Every message's bytes, as a reader that checks nothing returns them.
    fn messages(buf: &[u8]) -> Vec<Vec<u8>> {
        checked_records(buf)
            .map_while(|r| r.ok())
            .filter_map(|r| match r {
                mcap::records::Record::Message { data, .. } => Some(data.into_owned()),
                _ => None,
            })
            .collect()
    }

    /// A flipped byte in a chunk's records is found and named, unless it changed nothing that
    /// is read (an unused bit of a zstd or lz4 frame header): then every message is as written.
    /// Uncompressed, every flip is found.
    #[test]
    fn a_flipped_byte_in_any_chunk_is_named_by_index_and_offset() {
        for c in ["zstd", "lz4", "none"] {
            let bytes = three_chunks(c);
            let original = messages(&bytes);
            let (mut flips, mut found) = (0, 0);
            for (index, (offset, records)) in chunk_spans(&bytes).iter().enumerate() {
                for at in records.clone() {
                    let mut bad = bytes.clone();
                    bad[at] ^= 0x10;
                    flips += 1;
                    match first_bad_chunk(&bad) {
                        Some(b) => {
                            found += 1;
                            assert_eq!(
                                (b.index, b.offset),
                                (index as u64, *offset as u64),
                                "{c}: flip at {at}: {b}"
                            );
                        }
                        None => assert_eq!(messages(&bad), original, "{c}: flip at {at} unseen"),
                    }
                }
            }
            eprintln!("{c}: {found} of {flips} flips found, the others changed no message");
            if c == "none" {
                assert_eq!(found, flips);
            } else {
                assert!(
                    found * 10 >= flips * 8,
                    "{c}: only {found} of {flips} found"
                );
            }
        }
    }
}
