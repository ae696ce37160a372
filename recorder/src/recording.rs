//! Writing a session into MCAP.
//!
//! A payload is a flat `#[repr(C)]` struct with no padding, so its bytes after the 4-byte CDR
//! header `00 01 00 00` (little-endian CDR) are exactly what a ROS 2 CDR encoder would emit: the
//! recorder never serialises field by field. The writer runs in no-seek mode, so a file cut off by
//! a crash still ends on a record boundary that stream readers (and `recover`) can read up to.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::marker::PhantomData;
use std::path::{Path, PathBuf};

use mcap::write::NoSeek;

use fes_shared::messages::Message;

/// CDR encapsulation header: little-endian plain CDR.
pub const CDR_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// The MCAP topic of a payload type, for example `/fes/sample`.
pub fn topic_of<M: Message>() -> String {
    format!("/fes/{}", M::TOPIC)
}

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("cannot create recording {path}")]
    Create {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("MCAP write failed")]
    Mcap(#[from] mcap::McapError),
}

pub type Result<T> = std::result::Result<T, RecordingError>;

/// A typed channel of the recording; counts sequence gaps of its topic.
#[derive(Debug)]
pub struct Channel<M: Message> {
    id: u16,
    next_seq: Option<u64>,
    written: u64,
    gaps: u64,
    _m: PhantomData<M>,
}

impl<M: Message> Channel<M> {
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Messages missing between consecutive sequence numbers (lost before the recorder).
    pub fn gaps(&self) -> u64 {
        self.gaps
    }
}

type Sink = NoSeek<BufWriter<File>>;

/// An MCAP file being written.
pub struct Recording {
    writer: mcap::Writer<Sink>,
    path: PathBuf,
    buf: Vec<u8>,
    wall_offset_ns: i64,
}

impl std::fmt::Debug for Recording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recording")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl Recording {
    /// Creates `path`; `compression` is `zstd`, `lz4` or `none`. `wall_offset_ns` turns monotonic
    /// stamps into wall-clock log times.
    pub fn create(path: &Path, compression: &str, wall_offset_ns: i64) -> Result<Self> {
        let file = File::create(path).map_err(|source| RecordingError::Create {
            path: path.into(),
            source,
        })?;
        let compression = match compression {
            "zstd" => Some(mcap::Compression::Zstd),
            "lz4" => Some(mcap::Compression::Lz4),
            _ => None,
        };
        let writer = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(1024 * 1024))
            .profile("ros2")
            .library(concat!("fes-recorder ", env!("CARGO_PKG_VERSION")))
            .disable_seeking(true)
            .create(NoSeek::new(BufWriter::new(file)))?;
        Ok(Self {
            writer,
            path: path.into(),
            buf: Vec::with_capacity(512),
            wall_offset_ns,
        })
    }

    /// Adds the schema and channel of one payload type.
    pub fn add_channel<M: Message>(&mut self) -> Result<Channel<M>> {
        let schema = self
            .writer
            .add_schema(M::SCHEMA_NAME, "ros2msg", M::SCHEMA.as_bytes())?;
        let id = self
            .writer
            .add_channel(schema, &topic_of::<M>(), "cdr", &BTreeMap::new())?;
        Ok(Channel {
            id,
            next_seq: None,
            written: 0,
            gaps: 0,
            _m: PhantomData,
        })
    }

    /// Writes one message; its log time is its publish stamp on the wall clock.
    pub fn write<M: Message>(&mut self, ch: &mut Channel<M>, msg: &M) -> Result<()> {
        if let Some(next) = ch.next_seq
            && msg.seq() > next
        {
            ch.gaps += msg.seq() - next;
        }
        ch.next_seq = Some(msg.seq() + 1);
        self.buf.clear();
        self.buf.extend_from_slice(&CDR_HEADER);
        self.buf.extend_from_slice(msg.as_bytes());
        let t = (msg.t_publish_ns() as i64 + self.wall_offset_ns).max(0) as u64;
        self.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch.id,
                sequence: msg.seq() as u32,
                log_time: t,
                publish_time: t,
            },
            &self.buf,
        )?;
        ch.written += 1;
        Ok(())
    }

    /// Writes a metadata record (`name` with string key-value pairs).
    pub fn metadata(&mut self, name: &str, pairs: BTreeMap<String, String>) -> Result<()> {
        self.writer.write_metadata(&mcap::records::Metadata {
            name: name.into(),
            metadata: pairs,
        })?;
        Ok(())
    }

    /// Attaches a file (`name` like `latency/end_to_end.hgrm`); its times are `now_ns` on the
    /// wall clock.
    pub fn attach(&mut self, name: &str, media_type: &str, data: &[u8], now_ns: u64) -> Result<()> {
        self.writer.attach(&mcap::Attachment {
            log_time: now_ns,
            create_time: now_ns,
            name: name.into(),
            media_type: media_type.into(),
            data: std::borrow::Cow::Borrowed(data),
        })?;
        Ok(())
    }

    /// Closes the open chunk and hands it to the OS: from here a crash cannot lose it.
    pub fn flush(&mut self) -> Result<()> {
        self.writer.flush()?;
        Ok(())
    }

    /// Writes the summary and closes the file. Must be called: dropping the writer would finish
    /// it too, but swallow any error.
    pub fn finish(mut self) -> Result<()> {
        self.writer.finish()?;
        let mut inner = self.writer.into_inner().into_inner();
        inner.flush().map_err(mcap::McapError::from)?;
        inner.get_ref().sync_all().map_err(mcap::McapError::from)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fes_shared::messages::{Command, Sample};

    #[test]
    fn a_recording_reads_back_bit_for_bit() {
        let dir = std::env::temp_dir().join(format!("fes-rec-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.mcap");
        let mut rec = Recording::create(&path, "zstd", 1_000).unwrap();
        let mut samples = rec.add_channel::<Sample>().unwrap();
        let mut commands = rec.add_channel::<Command>().unwrap();
        for k in [0u64, 1, 2, 5] {
            let s = Sample {
                seq: k,
                t_publish_ns: 10 * k,
                z_nm: k as f64 * 0.5,
                tau_fes_true_nm: f64::NAN,
                ..Sample::default()
            };
            rec.write(&mut samples, &s).unwrap();
        }
        rec.write(
            &mut commands,
            &Command {
                seq: 0,
                pw_us: 150.0,
                ..Command::default()
            },
        )
        .unwrap();
        assert_eq!(samples.gaps(), 2, "seq 3 and 4 are missing");
        rec.finish().unwrap();

        let bytes = std::fs::read(&path).unwrap();
        let mut got = vec![];
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            assert_eq!(&m.data[..4], &CDR_HEADER);
            if m.channel.topic == "/fes/sample" {
                assert_eq!(
                    m.channel.schema.as_ref().unwrap().name,
                    "fes_msgs/msg/Sample"
                );
                let s = Sample::from_bytes(&m.data[4..]).unwrap();
                assert_eq!(m.log_time, s.t_publish_ns + 1_000);
                got.push(s);
            }
        }
        assert_eq!(
            got.iter().map(|s| s.seq).collect::<Vec<_>>(),
            vec![0, 1, 2, 5]
        );
        assert_eq!(got[2].z_nm, 1.0);
        assert!(got[0].tau_fes_true_nm.is_nan());
        assert!(
            mcap::Summary::read(&bytes).unwrap().is_some(),
            "a finished file is indexed"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
