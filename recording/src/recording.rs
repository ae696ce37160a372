//! Writing a session into MCAP.
//!
//! Each topic's channel (topic, `ros2msg` schema, CDR bytes) is declared in
//! [`fes_shared::messages::channel`], which the live view serves as well. The writer runs in
//! no-seek mode, so a file cut off by
//! a crash still ends on a record boundary that stream readers (and `recover`) can read up to.
//!
//! What survives what: a new file never replaces an existing one (`create_new`: a clock set back
//! must not destroy an earlier session with the same name); every flush closes the open chunk
//! and syncs the data to the disk (`fdatasync`), so a process crash or a power cut loses at most
//! the last flush interval.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::marker::PhantomData;
use std::path::{Path, PathBuf};

use mcap::write::NoSeek;

use fes_shared::config::Compression;
use fes_shared::messages::Message;
pub use fes_shared::messages::channel::{CDR_HEADER, topic_of};
use fes_shared::messages::channel::{ChannelSpec, encode_cdr, log_time_ns};

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error(
        "recording {path} already exists: refusing to overwrite an earlier session (was the clock set back?)"
    )]
    Exists { path: PathBuf },
    #[error("cannot create recording {path}")]
    Create {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("MCAP write failed")]
    Mcap(#[from] mcap::McapError),
}

pub type Result<T> = std::result::Result<T, RecordingError>;

/// Where a recording's bytes go: a file, or anything else that can make them durable.
pub trait Durable: Write {
    /// Makes everything written so far survive a power cut (`fdatasync` for a file).
    fn sync_data(&mut self) -> io::Result<()>;
}

impl Durable for File {
    fn sync_data(&mut self) -> io::Result<()> {
        File::sync_data(self)
    }
}

/// Syncs its sink at every flush. mcap's `Writer::flush` (the chunk close at each flush
/// interval) and the end of its `finish` flush through the `BufWriter` down to here; when the
/// `BufWriter` merely fills, it writes, and nothing is synced.
#[derive(Debug)]
struct SyncOnFlush<D>(D);

impl<D: Durable> Write for SyncOnFlush<D> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.0.write(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.0.flush()?;
        self.0.sync_data()
    }
}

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

type Sink<D> = NoSeek<BufWriter<SyncOnFlush<D>>>;

/// An MCAP file being written (or, for tests, any [`Durable`] sink).
pub struct Recording<D: Durable = File> {
    writer: mcap::Writer<Sink<D>>,
    path: PathBuf,
    buf: Vec<u8>,
    wall_offset_ns: i64,
}

impl<D: Durable> std::fmt::Debug for Recording<D> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recording")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl Recording<File> {
    /// Creates `path`, which must not exist, its chunks compressed with `compression`.
    /// `wall_offset_ns` turns monotonic stamps into wall-clock log times.
    pub fn create(path: &Path, compression: Compression, wall_offset_ns: i64) -> Result<Self> {
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(|source| match source.kind() {
                io::ErrorKind::AlreadyExists => RecordingError::Exists { path: path.into() },
                _ => RecordingError::Create {
                    path: path.into(),
                    source,
                },
            })?;
        // The file's directory entry must survive a power cut too.
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        File::open(dir)
            .and_then(|d| d.sync_all())
            .map_err(|source| RecordingError::Create {
                path: path.into(),
                source,
            })?;
        Self::with_sink(file, path, compression, wall_offset_ns)
    }
}

impl<D: Durable> Recording<D> {
    /// A recording into `sink`; `name` only names it in messages. See [`Recording::create`].
    pub fn with_sink(
        sink: D,
        name: &Path,
        compression: Compression,
        wall_offset_ns: i64,
    ) -> Result<Self> {
        let compression = match compression {
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::None => None,
        };
        let writer = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(1024 * 1024))
            .profile("ros2")
            .library(concat!("fes-recorder ", env!("CARGO_PKG_VERSION")))
            .disable_seeking(true)
            .create(NoSeek::new(BufWriter::new(SyncOnFlush(sink))))?;
        Ok(Self {
            writer,
            path: name.into(),
            buf: Vec::with_capacity(512),
            wall_offset_ns,
        })
    }

    /// Adds the schema and channel of one payload type.
    pub fn add_channel<M: Message>(&mut self) -> Result<Channel<M>> {
        let spec = ChannelSpec::of::<M>();
        let schema = self.writer.add_schema(
            spec.schema_name,
            spec.schema_encoding,
            spec.schema.as_bytes(),
        )?;
        let id = self.writer.add_channel(
            schema,
            &spec.topic,
            spec.message_encoding,
            &BTreeMap::new(),
        )?;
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
        encode_cdr(msg, &mut self.buf);
        let t = log_time_ns(msg, self.wall_offset_ns);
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

    /// Closes the open chunk and syncs it to the disk: from here neither a crash nor a power cut
    /// can lose it.
    pub fn flush(&mut self) -> Result<()> {
        self.writer.flush()?;
        Ok(())
    }

    /// Writes the summary, syncs and closes the file. Must be called: dropping the writer would
    /// finish it too, but swallow any error.
    pub fn finish(mut self) -> Result<()> {
        self.writer.finish()?;
        // mcap's finish ends with a flush (and so a sync); flush once more so that the last
        // bytes are durable whatever mcap does inside.
        let mut inner = self.writer.into_inner().into_inner();
        inner.flush().map_err(mcap::McapError::from)?;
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
        let mut rec = Recording::create(&path, Compression::Zstd, 1_000).unwrap();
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

    /// A second session with the same file name (a clock set back) must not destroy the first.
    #[test]
    fn an_existing_recording_is_never_overwritten() {
        let dir = std::env::temp_dir().join(format!("fes-rec-exists-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("20260101-000000-fes.mcap");
        let mut rec = Recording::create(&path, Compression::Zstd, 0).unwrap();
        let mut ch = rec.add_channel::<Sample>().unwrap();
        rec.write(&mut ch, &Sample::default()).unwrap();
        rec.finish().unwrap();
        let before = std::fs::read(&path).unwrap();

        let err = Recording::create(&path, Compression::Zstd, 0).unwrap_err();
        assert!(matches!(err, RecordingError::Exists { .. }), "{err}");
        let text = err.to_string();
        assert!(
            text.contains(&path.display().to_string()) && text.contains("already exists"),
            "{text}"
        );
        assert_eq!(
            std::fs::read(&path).unwrap(),
            before,
            "the first session is intact"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A sink that remembers how much of what it got was synced, and how often.
    #[derive(Debug, Clone, Default)]
    struct Probe(std::rc::Rc<std::cell::RefCell<ProbeState>>);

    #[derive(Debug, Default)]
    struct ProbeState {
        bytes: Vec<u8>,
        syncs: usize,
        synced_len: usize,
    }

    impl Write for Probe {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            self.0.borrow_mut().bytes.extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    impl Durable for Probe {
        fn sync_data(&mut self) -> io::Result<()> {
            let mut st = self.0.borrow_mut();
            st.syncs += 1;
            st.synced_len = st.bytes.len();
            Ok(())
        }
    }

    /// Samples a stream reader finds in `bytes` (a file cut anywhere).
    fn readable_samples(bytes: &[u8]) -> Vec<u64> {
        let mut seqs = vec![];
        for m in
            mcap::MessageStream::new_with_options(bytes, mcap::read::Options::IgnoreEndMagic.into())
                .unwrap()
        {
            let Ok(m) = m else { break };
            seqs.push(Sample::from_bytes(&m.data[4..]).unwrap().seq);
        }
        seqs
    }

    /// Every flush syncs, and what it synced holds every message written before it: a power cut
    /// after a flush loses nothing before it. Writing alone never syncs (the recorder must not
    /// stall on the disk between flushes).
    #[test]
    fn every_flush_syncs_what_was_written_before_it() {
        let probe = Probe::default();
        let mut rec =
            Recording::with_sink(probe.clone(), Path::new("probe"), Compression::Zstd, 0).unwrap();
        let mut ch = rec.add_channel::<Sample>().unwrap();
        let mut seq = 0;
        for flush in 1..=3 {
            let syncs_before = probe.0.borrow().syncs;
            for _ in 0..200 {
                let s = Sample {
                    seq,
                    ..Sample::default()
                };
                rec.write(&mut ch, &s).unwrap();
                seq += 1;
            }
            assert_eq!(probe.0.borrow().syncs, syncs_before, "a write synced");
            rec.flush().unwrap();
            let st = probe.0.borrow();
            assert_eq!(
                st.syncs,
                syncs_before + 1,
                "flush {flush} did not sync once"
            );
            assert_eq!(
                st.synced_len,
                st.bytes.len(),
                "flush {flush} left bytes unsynced"
            );
            assert_eq!(
                readable_samples(&st.bytes[..st.synced_len]),
                (0..seq).collect::<Vec<_>>(),
                "what flush {flush} synced"
            );
        }
        rec.finish().unwrap();
        let st = probe.0.borrow();
        assert_eq!(st.synced_len, st.bytes.len(), "finish left bytes unsynced");
        assert!(mcap::Summary::read(&st.bytes).unwrap().is_some());
    }
}
