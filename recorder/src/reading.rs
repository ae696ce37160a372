//! Reading a session back: every message of every topic as its payload type, the metadata and
//! the attachments.
//!
//! A recording is only read if it is one of ours and of this layout version: each `/fes/` channel
//! must carry exactly the schema this build writes (name and text) and every payload exactly its
//! size. A file from another tool or another version is an error that says which, never a
//! misread.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mcap::read::{ChunkFlattener, Options};
use mcap::records::Record;

use fes_shared::messages::{Calibration, Command, Estimate, Message, Sample, Status};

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

    /// Decodes a recording already in memory; `path` only names it in errors.
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Self, ReadError> {
        let not_mcap = |message: String| ReadError::NotMcap {
            path: path.into(),
            message,
        };
        if !bytes.starts_with(mcap::MAGIC) {
            return Err(not_mcap("no MCAP magic at the start".into()));
        }
        let records = ChunkFlattener::new_with_options(bytes, Options::IgnoreEndMagic.into())
            .map_err(|e| not_mcap(e.to_string()))?;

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

    /// The attachment called `name`, if any.
    pub fn attachment(&self, name: &str) -> Option<&Attachment> {
        self.attachments.iter().find(|a| a.name == name)
    }

    /// The config the session ran with, as recorded (TOML text).
    pub fn config_toml(&self) -> Option<&str> {
        self.metadata.get("config")?.get("toml").map(String::as_str)
    }
}
