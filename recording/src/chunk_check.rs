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
//!
//! Before mcap parses a record, [`check_field_lengths`] checks every length prefix inside it
//! against the record's end: mcap (through binrw) reserves a string's declared length before
//! reading it, so a damaged length in a 100-byte record asked for up to 4 GiB (found by the
//! `recording_read` fuzz target), and it slices an attachment's body assuming its CRC fits.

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
    // The reader is fed only up to the first chunk it cannot walk safely; reaching there is an
    // error.
    let overrun = first_overrun_chunk(buf);
    CheckedRecords {
        buf: overrun.map_or(buf, |at| &buf[..at]),
        overrun,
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
    /// Offset of the first uncompressed chunk whose records overrun it, where `buf` was cut.
    overrun: Option<usize>,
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

/// Why a record could not be read.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error(transparent)]
    Mcap(#[from] McapError),
    /// A length inside a record runs past the record's end.
    #[error(
        "a {record} record's {field} declares {declared} bytes, but only {available} are left in the record"
    )]
    FieldPastEnd {
        record: &'static str,
        field: &'static str,
        declared: u64,
        available: u64,
    },
    /// The records inside an uncompressed chunk do not end where the chunk ends.
    #[error("the records of the uncompressed chunk at byte {offset} run past its end")]
    ChunkOverrun { offset: u64 },
}

impl Iterator for CheckedRecords<'_> {
    type Item = Result<Record<'static>, RecordError>;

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
                Ok(LinearReadEvent::Record { data, opcode }) => check_field_lengths(opcode, data)
                    .and_then(|()| Ok(mcap::parse_record(opcode, data)?.into_owned())),
                Err(e) => Err(e.into()),
            };
            self.failed = out.is_err();
            return Some(out);
        }
        self.failed = true;
        // Everything before the overrunning chunk was read; the chunk itself is the error.
        self.overrun.map(|offset| {
            Err(RecordError::ChunkOverrun {
                offset: offset as u64,
            })
        })
    }
}

/// The offset of the first uncompressed chunk whose records do not tile it exactly (one ends
/// past the chunk, or the chunk ends inside a record's prefix). mcap's reader walks such a
/// chunk's records by their own lengths and subtracts each from what is left of the chunk: an
/// overrun underflowed (a panic with overflow checks, found by the `recording_read` fuzz target,
/// and otherwise a reader that runs on past the chunk). A chunk is at risk when it has no CRC
/// (0) to be checked before its records are walked; compressed chunks are decompressed whole
/// first, but are checked the same way when uncompressed. A chunk cut off by the end of the
/// file is checked as far as it goes: the reader walks it as its bytes arrive. Like the reader,
/// the walk steps over records of any opcode (MCAP readers skip the ones they do not know; the
/// fuzz target found a chunk behind one) and stops at the footer.
fn first_overrun_chunk(buf: &[u8]) -> Option<usize> {
    let mut pos = mcap::MAGIC.len();
    while pos + RECORD_PREFIX <= buf.len() {
        let opcode = buf[pos];
        if opcode == op::FOOTER {
            return None;
        }
        let len = u64::from_le_bytes(buf[pos + 1..pos + RECORD_PREFIX].try_into().unwrap());
        let end = usize::try_from(len)
            .ok()
            .and_then(|l| (pos + RECORD_PREFIX).checked_add(l));
        let available = &buf[pos + RECORD_PREFIX..end.unwrap_or(usize::MAX).min(buf.len())];
        if opcode == op::CHUNK && !uncompressed_records_tile(available) {
            return Some(pos);
        }
        match end {
            Some(end) if end <= buf.len() => pos = end,
            _ => return None,
        }
    }
    None
}

/// False if `body` (a chunk record's body, or as much of it as the file holds) is uncompressed
/// and a record in it runs past the end its header declares for the records, or that end falls
/// inside a record's prefix; true otherwise (compressed, whole, or cut off by the file before any
/// such overrun; a header mcap itself refuses).
fn uncompressed_records_tile(body: &[u8]) -> bool {
    let mut f = Fields {
        record: "chunk",
        rest: body,
    };
    // Start and end time, uncompressed size, CRC, then the compression and the records' length.
    let declared = f.fixed("header", 28).and_then(|()| {
        let name = f.length::<4>("compression")?;
        if name != 0 {
            return Ok(None);
        }
        f.length::<8>("records length").map(Some)
    });
    let Ok(Some(declared)) = declared else {
        return true;
    };
    // What is left of the declared records, and the bytes of them the file holds.
    let mut left = declared;
    let mut held = f.rest;
    while left > 0 {
        if left < RECORD_PREFIX as u64 {
            return false;
        }
        let Some(prefix) = held.get(..RECORD_PREFIX) else {
            // The file ends first: the reader stops there with an error of its own.
            return true;
        };
        let len = u64::from_le_bytes(prefix[1..].try_into().unwrap());
        let Some(size) = len.checked_add(RECORD_PREFIX as u64).filter(|&n| n <= left) else {
            return false;
        };
        left -= size;
        held = usize::try_from(size)
            .ok()
            .and_then(|n| held.get(n..))
            .unwrap_or(&[]);
    }
    true
}

/// Reads a record body's fields in order, checking each length prefix against what is left.
struct Fields<'a> {
    record: &'static str,
    rest: &'a [u8],
}

impl Fields<'_> {
    fn past_end(&self, field: &'static str, declared: u64) -> RecordError {
        RecordError::FieldPastEnd {
            record: self.record,
            field,
            declared,
            available: self.rest.len() as u64,
        }
    }

    /// Skips `n` fixed bytes.
    fn fixed(&mut self, field: &'static str, n: usize) -> Result<(), RecordError> {
        match self.rest.get(n..) {
            Some(rest) => {
                self.rest = rest;
                Ok(())
            }
            None => Err(self.past_end(field, n as u64)),
        }
    }

    /// A little-endian length of `N` bytes (4 or 8).
    fn length<const N: usize>(&mut self, field: &'static str) -> Result<u64, RecordError> {
        let bytes: [u8; N] = self
            .rest
            .get(..N)
            .and_then(|b| b.try_into().ok())
            .ok_or_else(|| self.past_end(field, N as u64))?;
        self.rest = &self.rest[N..];
        let mut wide = [0u8; 8];
        wide[..N].copy_from_slice(&bytes);
        Ok(u64::from_le_bytes(wide))
    }

    /// `n` bytes of content whose length was declared in the record.
    fn declared(&mut self, field: &'static str, n: u64) -> Result<(), RecordError> {
        match usize::try_from(n).ok().and_then(|n| self.rest.get(n..)) {
            Some(rest) => {
                self.rest = rest;
                Ok(())
            }
            None => Err(self.past_end(field, n)),
        }
    }

    /// A string: u32 length, then its bytes.
    fn string(&mut self, field: &'static str) -> Result<(), RecordError> {
        let n = self.length::<4>(field)?;
        self.declared(field, n)
    }

    /// A string-to-string map: u32 length in bytes, then key and value strings.
    fn string_map(&mut self, field: &'static str) -> Result<(), RecordError> {
        let n = self.length::<4>(field)?;
        let start = self.rest.len();
        if n > start as u64 {
            return Err(self.past_end(field, n));
        }
        while ((start - self.rest.len()) as u64) < n {
            self.string(field)?;
            self.string(field)?;
        }
        Ok(())
    }
}

/// Checks every length prefix of a record that mcap would trust before reading it: the strings
/// and maps of the records the readers parse, and an attachment's data and CRC.
pub fn check_field_lengths(opcode: u8, body: &[u8]) -> Result<(), RecordError> {
    let f = |record| Fields { record, rest: body };
    match opcode {
        op::HEADER => {
            let mut r = f("header");
            r.string("profile")?;
            r.string("library")
        }
        op::SCHEMA => {
            let mut r = f("schema");
            r.fixed("id", 2)?;
            r.string("name")?;
            r.string("encoding")
        }
        op::CHANNEL => {
            let mut r = f("channel");
            r.fixed("ids", 4)?;
            r.string("topic")?;
            r.string("message encoding")?;
            r.string_map("metadata")
        }
        op::METADATA => {
            let mut r = f("metadata");
            r.string("name")?;
            r.string_map("metadata")
        }
        op::ATTACHMENT => {
            let mut r = f("attachment");
            r.fixed("times", 16)?;
            r.string("name")?;
            r.string("media type")?;
            let n = r.length::<8>("data length")?;
            r.declared("data", n)?;
            r.fixed("crc", 4)
        }
        op::ATTACHMENT_INDEX => {
            let mut r = f("attachment index");
            r.fixed("offsets, times and size", 40)?;
            r.string("name")?;
            r.string("media type")
        }
        op::METADATA_INDEX => {
            let mut r = f("metadata index");
            r.fixed("offset and length", 16)?;
            r.string("name")
        }
        op::CHUNK_INDEX => {
            let mut r = f("chunk index");
            r.fixed("times and offsets", 32)?;
            let n = r.length::<4>("message index offsets")?;
            r.declared("message index offsets", n)?;
            r.fixed("message index length", 8)?;
            r.string("compression")
        }
        _ => Ok(()),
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
        RecordError::Mcap(McapError::BadChunkCrc { saved, calculated }) => {
            Some(ChunkProblem::Crc { saved, calculated })
        }
        // Its offset in `file` is meaningless to the caller, who names the chunk.
        RecordError::ChunkOverrun { .. } => Some(ChunkProblem::Unreadable(
            "its records run past its end".into(),
        )),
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
        let mut rec = Recording::create(&path, compression.parse().unwrap(), 0).unwrap();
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

    /// One MCAP record: opcode, length, body.
    fn record(opcode: u8, body: &[u8]) -> Vec<u8> {
        let mut r = vec![opcode];
        r.extend_from_slice(&(body.len() as u64).to_le_bytes());
        r.extend_from_slice(body);
        r
    }

    fn string(s: &str) -> Vec<u8> {
        let mut b = (s.len() as u32).to_le_bytes().to_vec();
        b.extend_from_slice(s.as_bytes());
        b
    }

    /// The first error reading `records` after the magic and a header.
    fn first_error(records: &[u8]) -> String {
        let mut file = mcap::MAGIC.to_vec();
        file.extend(record(op::HEADER, &[string("ros2"), string("t")].concat()));
        file.extend_from_slice(records);
        let e = checked_records(&file).find_map(Result::err);
        e.map(|e| e.to_string()).unwrap_or_default()
    }

    /// Regression (the `recording_read` fuzz target): a metadata record whose map holds a
    /// string of a declared 4 GiB made mcap reserve 4 GiB (libFuzzer: out of memory). It is
    /// now an error naming the record and the field, before mcap sees it.
    #[test]
    fn a_length_past_its_record_is_an_error_not_an_allocation() {
        let mut map = string("key");
        map.extend_from_slice(&0xFFFF_FFF0u32.to_le_bytes());
        map.extend_from_slice(b"tail");
        let mut body = string("config");
        body.extend_from_slice(&(map.len() as u32).to_le_bytes());
        body.extend(map);
        let text = first_error(&record(op::METADATA, &body));
        assert!(
            text.contains("metadata record's metadata declares 4294967280 bytes"),
            "{text}"
        );
        let channel = [&[1, 0, 1, 0][..], &0xFFFF_FFFFu32.to_le_bytes(), b"/fes/x"].concat();
        let text = first_error(&record(op::CHANNEL, &channel));
        assert!(text.contains("channel record's topic"), "{text}");
    }

    /// Regression (the `recording_read` fuzz target): an uncompressed chunk without a CRC
    /// (0: nothing to check before its records are walked) whose record claims more bytes than
    /// the chunk holds made mcap's reader subtract past zero (a panic with overflow checks),
    /// whole or cut off by the end of the file. Now the records before it are read, and the
    /// chunk is an error named by its offset, and by index in the reader's and recover's
    /// messages.
    #[test]
    fn an_uncompressed_chunk_whose_records_overrun_it_is_an_error_not_a_panic() {
        let good = three_chunks("none");
        let spans = chunk_spans(&good);
        let (offset, records) = spans[1].clone();
        let first_chunk = messages(&good)[..10].to_vec();
        let first_len = u64::from_le_bytes(
            good[records.start + 1..records.start + RECORD_PREFIX]
                .try_into()
                .unwrap(),
        );
        // Into the next chunk: the bytes are there, so mcap read the record and then subtracted.
        let into_next =
            (records.end - records.start) as u64 + 20 - RECORD_PREFIX as u64 - first_len;
        // (grow the chunk's first record by, cut the file inside that record)
        for (grow, cut) in [
            (into_next, false),
            (9_000u64, false),
            (9_000, true),
            (1 << 40, false),
            (1, false),
        ] {
            let mut bad = good.clone();
            let crc = offset + RECORD_PREFIX + 24..offset + RECORD_PREFIX + 28;
            bad[crc].fill(0);
            let at = records.start + 1..records.start + RECORD_PREFIX;
            let len = u64::from_le_bytes(bad[at.clone()].try_into().unwrap());
            bad[at].copy_from_slice(&(len + grow).to_le_bytes());
            if cut {
                bad.truncate(records.start + RECORD_PREFIX + 5);
            }
            let case = format!("grow {grow}, cut {cut}");
            let errors: Vec<_> = checked_records(&bad).filter_map(Result::err).collect();
            assert!(
                matches!(errors[..], [RecordError::ChunkOverrun { offset: o }] if o == offset as u64),
                "{case}: {errors:?}"
            );
            // Behind a record of an opcode MCAP does not define, which readers step over.
            let unknown = record(0x21, b"private");
            let mut behind = bad[..offset].to_vec();
            behind.extend_from_slice(&unknown);
            behind.extend_from_slice(&bad[offset..]);
            let errors: Vec<_> = checked_records(&behind).filter_map(Result::err).collect();
            let moved = (offset + unknown.len()) as u64;
            assert!(
                matches!(errors[..], [RecordError::ChunkOverrun { offset: o }] if o == moved),
                "{case}, behind an unknown record: {errors:?}"
            );
            assert_eq!(messages(&bad), first_chunk, "{case}");
            if !cut {
                let b = first_bad_chunk(&bad).expect("the chunk is named");
                assert_eq!((b.index, b.offset), (1, offset as u64), "{case}");
                assert!(b.to_string().contains("run past its end"), "{b}");
            }
        }
    }

    /// mcap slices an attachment's body up to its CRC: one too short for the CRC after its
    /// data panicked inside mcap. Now it is an error.
    #[test]
    fn an_attachment_too_short_for_its_crc_is_an_error_not_a_panic() {
        let mut body = vec![0u8; 16];
        body.extend(string("a.json"));
        body.extend(string("application/json"));
        body.extend_from_slice(&0u64.to_le_bytes());
        body.extend_from_slice(&[0, 0]);
        let text = first_error(&record(op::ATTACHMENT, &body));
        assert!(text.contains("attachment record's crc"), "{text}");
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
