//! Rewrites an unfinished recording (the writer was killed) into a valid, indexed file.
//!
//! The recorder writes in no-seek mode and closes a chunk at every flush, so a killed file ends
//! with whole records up to the last flush, possibly followed by a partial one. Everything that
//! reads cleanly is copied in order (schemas, channels, messages, metadata, attachments) into a
//! new file that is finished properly; the first unreadable record ends the copy and is reported.
//! Chunk CRCs are checked before anything is copied: the copy ends before the first damaged chunk
//! (named by index and byte offset), so a flipped byte never becomes a wrong value in the output.
//! The output must not exist: recovering never overwrites a recording.

use std::borrow::Cow;
use std::fs::OpenOptions;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

use mcap::records::Record;

use crate::chunk_check::{checked_records, first_bad_chunk};

#[derive(Debug, thiserror::Error)]
pub enum RecoverError {
    #[error("cannot read {path}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} is not an MCAP file: {message}")]
    NotMcap { path: PathBuf, message: String },
    #[error("{path} already exists: recover never overwrites a file; name another output")]
    OutputExists { path: PathBuf },
    #[error("cannot write {path}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("writing the recovered file failed")]
    Mcap(#[from] mcap::McapError),
}

/// What was recovered, and what was not.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecoverReport {
    pub messages: u64,
    pub channels: u64,
    pub metadata: u64,
    pub attachments: u64,
    /// Log time of the last recovered message (ns, wall clock).
    pub last_log_time: Option<u64>,
    /// The input ended properly (its data section was complete).
    pub complete: bool,
    /// Why reading stopped early, if it did.
    pub damage: Option<String>,
    /// Bytes of the input after the last good record.
    pub lost_bytes: u64,
}

impl std::fmt::Display for RecoverReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "recovered {} messages on {} channels, {} metadata records, {} attachments",
            self.messages, self.channels, self.metadata, self.attachments
        )?;
        match &self.damage {
            None if self.complete => write!(f, "; the input was complete"),
            None => write!(
                f,
                "; the input ended without its summary (writer stopped); {} bytes after the last record",
                self.lost_bytes
            ),
            Some(d) => write!(
                f,
                "; reading stopped at damage ({d}); {} bytes after it were lost",
                self.lost_bytes
            ),
        }
    }
}

/// Recovers the recording at `input` into a new file `output` (which must not exist), synced to
/// the disk before this returns.
pub fn recover(input: &Path, output: &Path) -> Result<RecoverReport, RecoverError> {
    let buf = std::fs::read(input).map_err(|source| RecoverError::Read {
        path: input.into(),
        source,
    })?;
    check_magic(input, &buf)?;
    let file = OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(output)
        .map_err(|source| match source.kind() {
            std::io::ErrorKind::AlreadyExists => RecoverError::OutputExists {
                path: output.into(),
            },
            _ => RecoverError::Write {
                path: output.into(),
                source,
            },
        })?;
    let (report, mut out) = recover_bytes(input, &buf, BufWriter::new(file))?;
    out.flush()
        .and_then(|()| out.get_ref().sync_all())
        .map_err(|source| RecoverError::Write {
            path: output.into(),
            source,
        })?;
    Ok(report)
}

/// Recovers the recording `buf` (a whole file's bytes; `name` only names it in errors) into
/// `out`, and hands `out` back unflushed. [`recover`] is this over files; this entry exists so
/// that tests and fuzzing can recover in memory (a `Cursor<Vec<u8>>`) without a file and a sync
/// per input.
///
/// Whatever returns `Ok` wrote a finished, indexed MCAP file. A record the output's writer
/// refuses (a message on a channel never declared, a channel on an unknown schema, a second
/// record with an id already used for other content) is damage like an unreadable one: the copy
/// ends before it and the report says why.
pub fn recover_bytes<W: Write + Seek>(
    name: &Path,
    buf: &[u8],
    out: W,
) -> Result<(RecoverReport, W), RecoverError> {
    check_magic(name, buf)?;
    // Everything before the first damaged chunk, and nothing of it or after it.
    let bad = first_bad_chunk(buf);
    let readable = bad.as_ref().map_or(buf, |b| &buf[..b.offset as usize]);
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("ros2")
        .library(concat!("fes-recorder recover ", env!("CARGO_PKG_VERSION")))
        .create(out)?;

    let mut report = RecoverReport::default();
    for record in checked_records(readable) {
        let record = match record {
            Ok(r) => r,
            Err(e) => {
                report.damage = Some(e.to_string());
                break;
            }
        };
        match copy_record(&mut w, record, &mut report) {
            Ok(Copied::More) => {}
            Ok(Copied::DataEnd) => {
                report.complete = true;
                break;
            }
            // The output failed, not the input.
            Err(e @ mcap::McapError::Io(_)) => return Err(e.into()),
            Err(e) => {
                report.damage = Some(format!("a record the copy refuses: {e}"));
                break;
            }
        }
    }
    w.finish()?;
    let out = w.into_inner();
    if let Some(b) = bad {
        report.complete = false;
        report.damage = Some(b.to_string());
        report.lost_bytes = buf.len() as u64 - b.offset;
    } else if !report.complete {
        // What the reader could not use: everything after the last whole record it returned is
        // not knowable exactly from the flattener, so count what a stream reader skips.
        report.lost_bytes = lost_tail(buf);
    }
    Ok((report, out))
}

fn check_magic(name: &Path, buf: &[u8]) -> Result<(), RecoverError> {
    if buf.starts_with(mcap::MAGIC) {
        Ok(())
    } else {
        Err(RecoverError::NotMcap {
            path: name.into(),
            message: "no MCAP magic at the start".into(),
        })
    }
}

/// What [`copy_record`] saw.
enum Copied {
    More,
    DataEnd,
}

/// Writes one record of the input into the output, counting it in `report`.
fn copy_record<W: Write + Seek>(
    w: &mut mcap::Writer<W>,
    record: Record<'_>,
    report: &mut RecoverReport,
) -> Result<Copied, mcap::McapError> {
    match record {
        Record::Schema { header, data } => {
            w.add_schema_with_id(header.id, &header.name, &header.encoding, &data)?;
        }
        Record::Channel(c) => {
            w.add_channel_with_id(
                c.id,
                c.schema_id,
                &c.topic,
                &c.message_encoding,
                &c.metadata,
            )?;
            report.channels += 1;
        }
        Record::Message { header, data } => {
            w.write_to_known_channel(&header, &data)?;
            report.messages += 1;
            report.last_log_time = Some(header.log_time);
        }
        Record::Metadata(m) => {
            w.write_metadata(&m)?;
            report.metadata += 1;
        }
        Record::Attachment { header, data, .. } => {
            w.attach(&mcap::Attachment {
                log_time: header.log_time,
                create_time: header.create_time,
                name: header.name,
                media_type: header.media_type,
                data: Cow::Borrowed(&data),
            })?;
            report.attachments += 1;
        }
        Record::DataEnd(_) => return Ok(Copied::DataEnd),
        _ => {}
    }
    Ok(Copied::More)
}

/// Bytes after the last complete top-level record of a file.
fn lost_tail(buf: &[u8]) -> u64 {
    let mut pos = mcap::MAGIC.len();
    // Each record: opcode (1 byte), length (u64 LE), body.
    while pos + 9 <= buf.len() {
        let len = u64::from_le_bytes(buf[pos + 1..pos + 9].try_into().unwrap()) as usize;
        match pos.checked_add(9).and_then(|p| p.checked_add(len)) {
            Some(end) if end <= buf.len() => pos = end,
            _ => break,
        }
    }
    (buf.len() - pos) as u64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::Recording;
    use fes_shared::config::Compression;
    use fes_shared::messages::{Message, Sample};

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("fes-recover-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn read_samples(path: &Path) -> Vec<Sample> {
        let bytes = std::fs::read(path).unwrap();
        assert!(
            mcap::Summary::read(&bytes).unwrap().is_some(),
            "the recovered file is indexed"
        );
        mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| m.unwrap())
            .filter(|m| m.channel.topic == "/fes/sample")
            .map(|m| Sample::from_bytes(&m.data[4..]).unwrap())
            .collect()
    }

    /// A recorder killed after a flush: what was flushed comes back, the open chunk is reported lost.
    #[test]
    fn a_killed_recording_is_recovered_up_to_its_last_flush() {
        let d = dir("killed");
        let (input, output) = (d.join("killed.mcap"), d.join("recovered.mcap"));
        let mut rec = Recording::create(&input, Compression::Zstd, 0).unwrap();
        rec.metadata("session", [("seed".to_string(), "1".to_string())].into())
            .unwrap();
        let mut ch = rec.add_channel::<Sample>().unwrap();
        for k in 0..100 {
            rec.write(
                &mut ch,
                &Sample {
                    seq: k,
                    t_publish_ns: k,
                    ..Sample::default()
                },
            )
            .unwrap();
        }
        rec.flush().unwrap();
        for k in 100..150 {
            rec.write(
                &mut ch,
                &Sample {
                    seq: k,
                    t_publish_ns: k,
                    ..Sample::default()
                },
            )
            .unwrap();
        }
        // SIGKILL: no finish, no further writes (forget also skips Drop's finish).
        std::mem::forget(rec);

        let report = recover(&input, &output).unwrap();
        assert!(!report.complete);
        assert_eq!(report.messages, 100);
        assert_eq!(report.metadata, 1);
        let samples = read_samples(&output);
        assert_eq!(
            samples.iter().map(|s| s.seq).collect::<Vec<_>>(),
            (0..100).collect::<Vec<_>>()
        );
        std::fs::remove_dir_all(&d).unwrap();
    }

    /// A flipped byte inside the second of three chunks: the first comes back, nothing of the
    /// damaged one (no wrong value), and the report names it.
    #[test]
    fn recovery_stops_before_a_damaged_chunk_and_names_it() {
        let d = dir("crc");
        let input = d.join("in.mcap");
        let mut rec = Recording::create(&input, Compression::Zstd, 0).unwrap();
        let mut ch = rec.add_channel::<Sample>().unwrap();
        for k in 0..30 {
            let s = Sample {
                seq: k,
                z_nm: 0.5 * k as f64,
                ..Sample::default()
            };
            rec.write(&mut ch, &s).unwrap();
            if k % 10 == 9 {
                rec.flush().unwrap();
            }
        }
        std::mem::forget(rec);
        let good = std::fs::read(&input).unwrap();
        let spans = crate::chunk_check::tests::chunk_spans(&good);
        let (offset, records) = spans[1].clone();
        for at in [
            records.start,
            (records.start + records.end) / 2,
            records.end - 1,
        ] {
            let mut bad = good.clone();
            bad[at] ^= 0x04;
            let damaged = d.join(format!("bad-{at}.mcap"));
            std::fs::write(&damaged, &bad).unwrap();
            let out = d.join(format!("out-{at}.mcap"));
            let report = recover(&damaged, &out).unwrap();
            let damage = report.damage.clone().unwrap_or_default();
            assert!(
                damage.contains(&format!("chunk 1 at byte {offset}")),
                "flip at {at}: {report}"
            );
            assert_eq!(report.lost_bytes, (bad.len() - offset) as u64);
            let samples = read_samples(&out);
            assert_eq!(report.messages, samples.len() as u64);
            assert_eq!(
                samples.iter().map(|s| (s.seq, s.z_nm)).collect::<Vec<_>>(),
                (0..10).map(|k| (k, 0.5 * k as f64)).collect::<Vec<_>>(),
                "flip at {at}"
            );
        }

        // The output is never overwritten.
        let out = d.join(format!("out-{}.mcap", records.start));
        let err = recover(&input, &out).unwrap_err();
        assert!(matches!(err, RecoverError::OutputExists { .. }), "{err}");
        std::fs::remove_dir_all(&d).unwrap();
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

    /// Sound records the writer of the output refuses (a channel on a schema never declared):
    /// the copy ends there as damage, and what came before is a finished file. (It used to fail
    /// with the output half-written.)
    #[test]
    fn a_record_the_copy_refuses_ends_it_as_damage() {
        let mut file = mcap::MAGIC.to_vec();
        file.extend(record(
            0x01,
            &[string("ros2"), string("hand-made")].concat(),
        ));
        let channel = |id: u16, schema: u16, topic: &str| {
            let body = [
                id.to_le_bytes().to_vec(),
                schema.to_le_bytes().to_vec(),
                string(topic),
                string("cdr"),
                0u32.to_le_bytes().to_vec(),
            ];
            record(0x04, &body.concat())
        };
        let message = |channel: u16, seq: u32| {
            let mut body = channel.to_le_bytes().to_vec();
            body.extend_from_slice(&seq.to_le_bytes());
            body.extend_from_slice(&[0u8; 16]);
            body.extend_from_slice(b"data");
            record(0x05, &body)
        };
        file.extend(channel(1, 0, "/other"));
        file.extend(message(1, 0));
        file.extend(channel(2, 9, "/unknown-schema"));
        file.extend(message(1, 1));
        let (report, out) = recover_bytes(
            Path::new("made.mcap"),
            &file,
            std::io::Cursor::new(Vec::new()),
        )
        .unwrap();
        assert_eq!((report.channels, report.messages), (1, 1), "{report}");
        assert!(!report.complete);
        let damage = report.damage.unwrap_or_default();
        assert!(
            damage.contains("refuses") && damage.contains("/unknown-schema"),
            "{damage}"
        );
        let out = out.into_inner();
        assert!(mcap::Summary::read(&out).unwrap().is_some());
        assert_eq!(mcap::MessageStream::new(&out).unwrap().count(), 1);
    }

    #[test]
    fn a_finished_recording_comes_back_whole_and_bad_inputs_are_errors() {
        let d = dir("finished");
        let (input, output) = (d.join("ok.mcap"), d.join("again.mcap"));
        let mut rec = Recording::create(&input, Compression::Zstd, 0).unwrap();
        let mut ch = rec.add_channel::<Sample>().unwrap();
        for k in 0..10 {
            rec.write(
                &mut ch,
                &Sample {
                    seq: k,
                    ..Sample::default()
                },
            )
            .unwrap();
        }
        rec.finish().unwrap();
        let report = recover(&input, &output).unwrap();
        assert!(report.complete && report.damage.is_none());
        assert_eq!(read_samples(&output).len(), 10);

        // Truncated in the middle of a record, flipped bytes, empty, not MCAP at all: no panic.
        let good = std::fs::read(&input).unwrap();
        let cases: Vec<(&str, Vec<u8>)> = vec![
            ("truncated", good[..good.len() / 2].to_vec()),
            ("cut in the data", good[..mcap::MAGIC.len() + 40].to_vec()),
            (
                "flipped",
                good.iter()
                    .enumerate()
                    .map(|(i, b)| if i > 40 && i % 7 == 0 { !b } else { *b })
                    .collect(),
            ),
            ("empty", vec![]),
            ("csv", b"t_s,pw_us,z_nm\n0,0,0\n".to_vec()),
        ];
        for (name, bytes) in cases {
            let bad = d.join(format!("{name}.mcap"));
            std::fs::write(&bad, bytes).unwrap();
            let out = d.join(format!("{name}-out.mcap"));
            match recover(&bad, &out) {
                Ok(r) => {
                    assert!(r.messages <= 10, "{name}: {r}");
                    assert_eq!(
                        read_samples(&out).len() as u64,
                        r.messages,
                        "{name}: the output holds what the report says"
                    );
                }
                Err(e) => assert!(matches!(e, RecoverError::NotMcap { .. }), "{name}: {e}"),
            }
        }
        std::fs::remove_dir_all(&d).unwrap();
    }
}
