//! Reading a session back: every message of every topic as its payload type, the metadata and
//! the attachments.
//!
//! A recording is only read if it is one of ours and of this layout version: each `/fes/` channel
//! must carry exactly the schema this build writes (name and text) and every payload exactly its
//! size. A file from another tool or another version is an error that says which, never a
//! misread. Chunk CRCs are checked: a damaged chunk is an error that names it (index and byte
//! offset), and nothing read before the damage is returned.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mcap::records::Record;

use fes_shared::messages::{
    Calibration, Command, Estimate, Link, Message, Process, Sample, Status, status_flags,
};

use crate::chunk_check::{BadChunk, checked_records, first_bad_chunk};
use crate::recording::{CDR_HEADER, topic_of};

#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("cannot read {path}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} is not an MCAP file ({message})")]
    NotMcap { path: PathBuf, message: String },
    #[error(
        "{path} is damaged after {messages} messages ({message}); `fes-recorder recover` rewrites what is readable into a new file"
    )]
    Damaged {
        path: PathBuf,
        messages: u64,
        message: String,
    },
    #[error(
        "{path}: {chunk}; `fes-recorder recover` rewrites what comes before it into a new file"
    )]
    BadChunk { path: PathBuf, chunk: BadChunk },
    #[error("{path} has no /fes/ channels: it is not a recording of this system")]
    Foreign { path: PathBuf },
    #[error(
        "{path}: channel {topic} has {found}, this build reads {expected}: recorded by another version of the software?"
    )]
    Schema {
        path: PathBuf,
        topic: String,
        found: String,
        expected: String,
    },
    #[error(
        "{path}: message {index} on {topic} is {len} bytes, expected {expected} (4-byte CDR header + payload)"
    )]
    Payload {
        path: PathBuf,
        topic: String,
        index: u64,
        len: usize,
        expected: usize,
    },
}

/// One attachment of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Attachment {
    pub name: String,
    pub media_type: String,
    pub data: Vec<u8>,
}

/// A whole recording, decoded.
#[derive(Debug, Clone, Default)]
pub struct SessionLog {
    pub samples: Vec<Sample>,
    pub estimates: Vec<Estimate>,
    pub commands: Vec<Command>,
    pub calibrations: Vec<Calibration>,
    pub statuses: Vec<Status>,
    /// The board's link reports (sessions on a board only).
    pub links: Vec<Link>,
    /// Metadata records by name (`session`, `config`, `recorder`, ...).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    pub attachments: Vec<Attachment>,
    /// The file was finished (its data section ended properly).
    pub finished: bool,
}

/// Where a topic's messages go.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Slot {
    Sample,
    Estimate,
    Command,
    Calibration,
    Status,
    Link,
    /// A channel outside `/fes/` (another tool added it): skipped.
    Other,
}

fn check_schema<M: Message>(
    path: &Path,
    topic: &str,
    schema: Option<(&str, &str, &[u8])>,
) -> Result<(), ReadError> {
    let expected = format!(
        "ros2msg schema {} of {} fields",
        M::SCHEMA_NAME,
        field_count(M::SCHEMA)
    );
    let found = match schema {
        None => "no schema".to_owned(),
        Some((name, encoding, data)) => {
            if name == M::SCHEMA_NAME && encoding == "ros2msg" && data == M::SCHEMA.as_bytes() {
                return Ok(());
            }
            let text = String::from_utf8_lossy(data);
            format!(
                "{encoding} schema {name} of {} fields{}",
                field_count(&text),
                if name == M::SCHEMA_NAME {
                    " with a different layout"
                } else {
                    ""
                }
            )
        }
    };
    Err(ReadError::Schema {
        path: path.into(),
        topic: topic.into(),
        found,
        expected,
    })
}

fn field_count(schema: &str) -> usize {
    schema.lines().filter(|l| !l.trim().is_empty()).count()
}

fn push<M: Message>(
    path: &Path,
    topic: &str,
    index: u64,
    data: &[u8],
    out: &mut Vec<M>,
) -> Result<(), ReadError> {
    let expected = CDR_HEADER.len() + std::mem::size_of::<M>();
    let payload = (data.len() == expected && data[..4] == CDR_HEADER)
        .then(|| M::from_bytes(&data[4..]))
        .flatten();
    match payload {
        Some(m) => {
            out.push(m);
            Ok(())
        }
        None => Err(ReadError::Payload {
            path: path.into(),
            topic: topic.into(),
            index,
            len: data.len(),
            expected,
        }),
    }
}

impl SessionLog {
    /// Reads and decodes the recording at `path`.
    pub fn read(path: &Path) -> Result<Self, ReadError> {
        let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
            path: path.into(),
            source,
        })?;
        Self::from_bytes(path, &bytes)
    }

    /// Decodes a recording already in memory; `path` only names it in errors. Any failure is
    /// first blamed on a damaged chunk if there is one: a flipped byte inside a chunk can surface
    /// as a bad payload or an unknown channel before mcap reaches the chunk's CRC.
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Self, ReadError> {
        Self::decode(path, bytes).map_err(|e| match e {
            ReadError::Io { .. } | ReadError::NotMcap { .. } | ReadError::BadChunk { .. } => e,
            _ => match first_bad_chunk(bytes) {
                Some(chunk) => ReadError::BadChunk {
                    path: path.into(),
                    chunk,
                },
                None => e,
            },
        })
    }

    fn decode(path: &Path, bytes: &[u8]) -> Result<Self, ReadError> {
        let not_mcap = |message: String| ReadError::NotMcap {
            path: path.into(),
            message,
        };
        if !bytes.starts_with(mcap::MAGIC) {
            return Err(not_mcap("no MCAP magic at the start".into()));
        }
        let records = checked_records(bytes);

        let mut log = Self::default();
        let mut schemas: BTreeMap<u16, (String, String, Vec<u8>)> = BTreeMap::new();
        let mut slots: BTreeMap<u16, (Slot, String)> = BTreeMap::new();
        let mut counts: BTreeMap<u16, u64> = BTreeMap::new();
        let mut messages = 0u64;
        for record in records {
            let record = record.map_err(|e| ReadError::Damaged {
                path: path.into(),
                messages,
                message: e.to_string(),
            })?;
            match record {
                Record::Schema { header, data } => {
                    schemas.insert(header.id, (header.name, header.encoding, data.into_owned()));
                }
                Record::Channel(c) => {
                    let schema = schemas
                        .get(&c.schema_id)
                        .map(|(n, e, d)| (n.as_str(), e.as_str(), d.as_slice()));
                    let slot = channel_slot(path, &c, schema)?;
                    slots.insert(c.id, (slot, c.topic.clone()));
                }
                Record::Message { header, data } => {
                    messages += 1;
                    let Some((slot, topic)) = slots.get(&header.channel_id) else {
                        return Err(ReadError::Damaged {
                            path: path.into(),
                            messages,
                            message: format!(
                                "a message on channel {} that was never declared",
                                header.channel_id
                            ),
                        });
                    };
                    let index = counts.entry(header.channel_id).or_default();
                    *index += 1;
                    let (i, d) = (*index - 1, data.as_ref());
                    match slot {
                        Slot::Sample => push(path, topic, i, d, &mut log.samples)?,
                        Slot::Estimate => push(path, topic, i, d, &mut log.estimates)?,
                        Slot::Command => push(path, topic, i, d, &mut log.commands)?,
                        Slot::Calibration => push(path, topic, i, d, &mut log.calibrations)?,
                        Slot::Status => push(path, topic, i, d, &mut log.statuses)?,
                        Slot::Link => push(path, topic, i, d, &mut log.links)?,
                        Slot::Other => {}
                    }
                }
                Record::Metadata(m) => {
                    log.metadata.insert(m.name, m.metadata);
                }
                Record::Attachment { header, data, .. } => log.attachments.push(Attachment {
                    name: header.name,
                    media_type: header.media_type,
                    data: data.into_owned(),
                }),
                Record::DataEnd(_) => {
                    log.finished = true;
                    break;
                }
                _ => {}
            }
        }
        if !slots.values().any(|(s, _)| *s != Slot::Other) {
            return Err(ReadError::Foreign { path: path.into() });
        }
        Ok(log)
    }

    /// The last status process `p` sent at a clean exit (flag FINAL), if it sent one.
    pub fn final_status(&self, p: Process) -> Option<&Status> {
        self.statuses
            .iter()
            .rev()
            .find(|s| s.process == p as u32 && s.flags & status_flags::FINAL != 0)
    }

    /// The attachment called `name`, if any.
    pub fn attachment(&self, name: &str) -> Option<&Attachment> {
        self.attachments.iter().find(|a| a.name == name)
    }

    /// The config the session ran with, as recorded (TOML text).
    pub fn config_toml(&self) -> Option<&str> {
        self.metadata.get("config")?.get("toml").map(String::as_str)
    }
}

/// Which of the session's topics channel `c` carries, after checking its schema and encoding
/// are the ones this version writes; `Slot::Other` for a topic it does not know.
fn channel_slot(
    path: &Path,
    c: &mcap::records::Channel,
    schema: Option<(&str, &str, &[u8])>,
) -> Result<Slot, ReadError> {
    let topic = c.topic.as_str();
    let slot = if topic == topic_of::<Sample>() {
        check_schema::<Sample>(path, topic, schema)?;
        Slot::Sample
    } else if topic == topic_of::<Estimate>() {
        check_schema::<Estimate>(path, topic, schema)?;
        Slot::Estimate
    } else if topic == topic_of::<Command>() {
        check_schema::<Command>(path, topic, schema)?;
        Slot::Command
    } else if topic == topic_of::<Calibration>() {
        check_schema::<Calibration>(path, topic, schema)?;
        Slot::Calibration
    } else if topic == topic_of::<Status>() {
        check_schema::<Status>(path, topic, schema)?;
        Slot::Status
    } else if topic == topic_of::<Link>() {
        check_schema::<Link>(path, topic, schema)?;
        Slot::Link
    } else {
        Slot::Other
    };
    if slot != Slot::Other && c.message_encoding != "cdr" {
        return Err(ReadError::Schema {
            path: path.into(),
            topic: c.topic.clone(),
            found: format!("message encoding {}", c.message_encoding),
            expected: "cdr".into(),
        });
    }
    Ok(slot)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::Recording;

    fn dir() -> PathBuf {
        let d = std::env::temp_dir().join(format!("fes-read-test-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// A small finished recording of ours.
    fn ours(name: &str) -> Vec<u8> {
        ours_compressed(name, "none")
    }

    fn ours_compressed(name: &str, compression: &str) -> Vec<u8> {
        let path = dir().join(name);
        let _ = std::fs::remove_file(&path);
        let mut rec = Recording::create(&path, compression.parse().unwrap(), 0).unwrap();
        let mut samples = rec.add_channel::<Sample>().unwrap();
        let mut estimates = rec.add_channel::<Estimate>().unwrap();
        for k in 0..50 {
            let s = Sample {
                seq: k,
                pw_us: k as f64,
                ..Sample::default()
            };
            rec.write(&mut samples, &s).unwrap();
            let e = Estimate {
                seq: k,
                tau_pf_nm: -(k as f64),
                ..Estimate::default()
            };
            rec.write(&mut estimates, &e).unwrap();
        }
        rec.metadata("session", BTreeMap::from([("seed".into(), "7".into())]))
            .unwrap();
        rec.attach("calibration.json", "application/json", b"{}", 1)
            .unwrap();
        rec.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        bytes
    }

    /// A file written by another tool: its own topic and schema.
    fn foreign(schema_name: &str, topic: &str, schema: &[u8]) -> Vec<u8> {
        let mut buf = std::io::Cursor::new(Vec::new());
        {
            let mut w = mcap::WriteOptions::new().create(&mut buf).unwrap();
            let sid = w.add_schema(schema_name, "ros2msg", schema).unwrap();
            let cid = w.add_channel(sid, topic, "cdr", &BTreeMap::new()).unwrap();
            let mut data = CDR_HEADER.to_vec();
            data.extend_from_slice(&[0u8; 8]);
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: cid,
                    sequence: 0,
                    log_time: 0,
                    publish_time: 0,
                },
                &data,
            )
            .unwrap();
            w.finish().unwrap();
        }
        buf.into_inner()
    }

    #[test]
    fn a_recording_reads_back_with_metadata_and_attachments() {
        let log = SessionLog::from_bytes(Path::new("t.mcap"), &ours("a.mcap")).unwrap();
        assert_eq!(log.samples.len(), 50);
        assert_eq!(log.estimates[49].tau_pf_nm, -49.0);
        assert_eq!(log.metadata["session"]["seed"], "7");
        assert_eq!(log.attachment("calibration.json").unwrap().data, b"{}");
        assert!(log.finished);
    }

    #[test]
    fn empty_and_non_mcap_files_are_refused() {
        for bytes in [
            &b""[..],
            b"not an mcap file at all",
            &[0x89, b'M', b'C', b'A'],
        ] {
            let err = SessionLog::from_bytes(Path::new("x.mcap"), bytes).unwrap_err();
            assert!(matches!(err, ReadError::NotMcap { .. }), "{err}");
        }
    }

    #[test]
    fn a_file_from_another_tool_is_named_as_such() {
        let bytes = foreign("std_msgs/msg/UInt64", "/chatter", b"uint64 data\n");
        let err = SessionLog::from_bytes(Path::new("ros.mcap"), &bytes).unwrap_err();
        assert!(matches!(err, ReadError::Foreign { .. }), "{err}");
        assert!(err.to_string().contains("not a recording of this system"));
    }

    #[test]
    fn another_schema_version_is_refused_not_misread() {
        let newer = format!("{}float64 extra_field\n", Sample::SCHEMA);
        let bytes = foreign(Sample::SCHEMA_NAME, "/fes/sample", newer.as_bytes());
        let err = SessionLog::from_bytes(Path::new("v2.mcap"), &bytes).unwrap_err();
        let text = err.to_string();
        assert!(matches!(err, ReadError::Schema { .. }), "{text}");
        assert!(
            text.contains("different layout") && text.contains("another version"),
            "{text}"
        );

        let renamed = foreign(
            "fes_msgs/msg/SampleV2",
            "/fes/sample",
            Sample::SCHEMA.as_bytes(),
        );
        let err = SessionLog::from_bytes(Path::new("v2.mcap"), &renamed).unwrap_err();
        assert!(err.to_string().contains("SampleV2"), "{err}");
    }

    #[test]
    fn a_payload_of_the_wrong_size_is_an_error() {
        // Our schema, but an 8-byte payload.
        let bytes = foreign(
            Sample::SCHEMA_NAME,
            "/fes/sample",
            Sample::SCHEMA.as_bytes(),
        );
        let err = SessionLog::from_bytes(Path::new("short.mcap"), &bytes).unwrap_err();
        assert!(matches!(err, ReadError::Payload { len: 12, .. }), "{err}");
    }

    #[test]
    fn truncated_files_read_up_to_the_cut_or_fail_cleanly() {
        let bytes = ours("t.mcap");
        for cut in (0..bytes.len()).step_by(7) {
            match SessionLog::from_bytes(Path::new("cut.mcap"), &bytes[..cut]) {
                // A file read to the end of its data section has every message.
                Ok(log) => assert!(
                    !log.finished || (log.samples.len() == 50 && log.estimates.len() == 50),
                    "cut {cut}"
                ),
                Err(e) => assert!(!e.to_string().is_empty()),
            }
        }
    }

    /// A flipped byte anywhere in a chunk's (compressed or plain) records: an error that names
    /// the chunk, never a log with a wrong value in it (a flip that changes nothing read, an
    /// unused bit of a compressed frame's header, reads back the original log).
    #[test]
    fn a_flipped_byte_inside_a_chunk_is_an_error_naming_it() {
        for compression in ["zstd", "lz4", "none"] {
            let bytes = ours_compressed(&format!("crc-{compression}.mcap"), compression);
            let good = SessionLog::from_bytes(Path::new("good.mcap"), &bytes).unwrap();
            let as_bytes = |l: &SessionLog| {
                let s = l.samples.iter().flat_map(|m| m.as_bytes().to_vec());
                s.chain(l.estimates.iter().flat_map(|m| m.as_bytes().to_vec()))
                    .collect::<Vec<u8>>()
            };
            let spans = crate::chunk_check::tests::chunk_spans(&bytes);
            assert!(!spans.is_empty());
            let (mut flips, mut errors) = (0, 0);
            for (index, (offset, records)) in spans.iter().enumerate() {
                for at in records.clone() {
                    let mut damaged = bytes.clone();
                    damaged[at] ^= 0x01;
                    flips += 1;
                    match SessionLog::from_bytes(Path::new("crc.mcap"), &damaged) {
                        Err(ReadError::BadChunk { chunk, .. }) => {
                            errors += 1;
                            assert_eq!(
                                (chunk.index, chunk.offset),
                                (index as u64, *offset as u64),
                                "{compression}: flip at {at}"
                            )
                        }
                        Err(e) => panic!("{compression}: flip at {at}: {e}"),
                        Ok(log) => assert_eq!(
                            as_bytes(&log),
                            as_bytes(&good),
                            "{compression}: flip at {at} was read as wrong data"
                        ),
                    }
                }
            }
            if compression == "none" {
                assert_eq!(errors, flips, "every flip of a plain chunk is an error");
            } else {
                assert!(
                    errors * 10 >= flips * 8,
                    "{compression}: {errors} of {flips}"
                );
            }
            // The message names the chunk and the way out.
            let mut damaged = bytes.clone();
            let (offset, records) = spans[0].clone();
            damaged[(records.start + records.end) / 2] ^= 0xFF;
            let text = match SessionLog::from_bytes(Path::new("crc.mcap"), &damaged) {
                Err(e) => e.to_string(),
                Ok(_) => panic!("{compression}: a flipped middle byte was read"),
            };
            assert!(
                text.contains(&format!("chunk 0 at byte {offset}")) && text.contains("recover"),
                "{text}"
            );
        }
    }

    #[test]
    fn flipped_bytes_never_panic() {
        let bytes = ours("f.mcap");
        for at in 0..bytes.len() {
            let mut damaged = bytes.clone();
            damaged[at] ^= 0xA5;
            // Any outcome but a panic: a clear error, or values read from a flipped payload.
            let _ = SessionLog::from_bytes(Path::new("flip.mcap"), &damaged);
        }
    }
}
