//! From the pipeline's topics to Foxglove channels: one polled subscriber and one raw channel per
//! topic, declared from [`fes_shared::messages::channel`] exactly as the recorder declares its
//! MCAP channels, so a browser sees the recording's topics, schemas and bytes.
//!
//! Why this can never slow the pipeline:
//! - the subscribers are polled on the live view's own timer, never woken: no publisher notifies
//!   more listeners because of it;
//! - each holds at most [`LIVE_BUFFER`] messages, and the topics' services run with safe
//!   overflow ([`fes_runtime::ipc`]): when the live view falls behind, the publisher overwrites
//!   the oldest message in its queue; iceoryx2 only retries a delivery (its
//!   `RetryUntilDelivered` back-pressure) into a full queue without safe overflow;
//! - a message is copied out of shared memory at once, so the live view never holds one of the
//!   publisher's samples;
//! - what the WebSocket clients cannot take is dropped by the server's per-client queue, never
//!   waited for (`foxglove::WebSocketServer`'s lossy send).

use std::sync::Arc;

use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema};

use fes_runtime::clock::monotonic_ns;
use fes_runtime::ipc::{Ipc, IpcError, Sub, Topic};
use fes_shared::messages::channel::{
    Carried, ChannelSpec, TopicVisitor, encode_cdr, log_time_ns, visit_every_topic,
};

/// Room in each of the live view's subscriber queues (messages): with [`POLL_PERIOD_MS`] of
/// 10 ms, 64 ms of a 1 kHz topic (a session at time scale 10), 640 ms at 100 Hz. Older messages
/// are lost, never waited for.
pub const LIVE_BUFFER: usize = 64;
/// How often the live view drains its subscribers (ms).
pub const POLL_PERIOD_MS: u64 = 10;
/// How often the last message of a topic kept for late joiners (the calibration) is sent again
/// (ns): the WebSocket protocol keeps nothing for a client that subscribes later.
pub const LATCH_RESEND_NS: u64 = 1_000_000_000;

#[derive(Debug, thiserror::Error)]
pub enum RelayError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("Foxglove channel {topic}")]
    Channel {
        topic: String,
        source: foxglove::FoxgloveError,
    },
}

/// One topic: its subscriber and its channel.
struct Relay<M: Topic> {
    sub: Sub<M>,
    channel: Arc<RawChannel>,
    buf: Vec<u8>,
    forwarded: u64,
    /// The last message, for topics that keep one for late joiners, and when it was last sent.
    latched: Option<(M, u64)>,
}

/// What [`Relays`] does with each topic, whatever its payload type.
trait Forward {
    /// Logs every queued message to the channel; returns how many.
    fn forward(&mut self, wall_offset_ns: i64, now_ns: u64) -> Result<u64, IpcError>;
    fn topic(&self) -> &str;
    fn forwarded(&self) -> u64;
}

impl<M: Topic> Relay<M> {
    fn log(&mut self, msg: &M, wall_offset_ns: i64) {
        encode_cdr(msg, &mut self.buf);
        self.channel.log_with_meta(
            &self.buf,
            PartialMetadata::with_log_time(log_time_ns(msg, wall_offset_ns)),
        );
    }
}

impl<M: Topic> Forward for Relay<M> {
    fn forward(&mut self, wall_offset_ns: i64, now_ns: u64) -> Result<u64, IpcError> {
        let mut n = 0;
        while let Some(msg) = self.sub.try_recv()? {
            self.log(&msg, wall_offset_ns);
            if M::HISTORY > 0 {
                self.latched = Some((msg, now_ns));
            }
            n += 1;
        }
        if let Some((msg, sent)) = self.latched
            && now_ns.saturating_sub(sent) >= LATCH_RESEND_NS
        {
            self.log(&msg, wall_offset_ns);
            self.latched = Some((msg, now_ns));
        }
        self.forwarded += n;
        Ok(n)
    }

    fn topic(&self) -> &str {
        self.channel.topic()
    }

    fn forwarded(&self) -> u64 {
        self.forwarded
    }
}

/// Every topic of the session, relayed to the channels of one Foxglove context.
pub struct Relays {
    relays: Vec<Box<dyn Forward>>,
}

impl std::fmt::Debug for Relays {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list()
            .entries(self.relays.iter().map(|r| r.topic()))
            .finish()
    }
}

struct Open<'a> {
    ipc: &'a Ipc,
    ctx: &'a Arc<Context>,
    relays: Vec<Box<dyn Forward>>,
}

impl TopicVisitor for Open<'_> {
    type Error = RelayError;

    fn visit<M: Carried>(&mut self) -> Result<(), RelayError> {
        let spec = ChannelSpec::of::<M>();
        let channel = ChannelBuilder::new(spec.topic.clone())
            .context(self.ctx)
            .message_encoding(spec.message_encoding)
            .schema(Schema::new(
                spec.schema_name,
                spec.schema_encoding,
                spec.schema.as_bytes(),
            ))
            .build_raw()
            .map_err(|source| RelayError::Channel {
                topic: spec.topic,
                source,
            })?;
        self.relays.push(Box::new(Relay::<M> {
            sub: self.ipc.polled_subscriber_with_buffer(LIVE_BUFFER)?,
            channel,
            buf: Vec::with_capacity(512),
            forwarded: 0,
            latched: None,
        }));
        Ok(())
    }
}

impl Relays {
    /// Subscribes to every topic ([`visit_every_topic`]) and declares its channel in `ctx`.
    pub fn open(ipc: &Ipc, ctx: &Arc<Context>) -> Result<Self, RelayError> {
        let mut open = Open {
            ipc,
            ctx,
            relays: Vec::new(),
        };
        visit_every_topic(&mut open)?;
        Ok(Self {
            relays: open.relays,
        })
    }

    /// Forwards everything queued on every topic; returns how many messages.
    pub fn forward_all(&mut self, wall_offset_ns: i64) -> Result<u64, RelayError> {
        let now = monotonic_ns();
        let mut n = 0;
        for r in &mut self.relays {
            n += r.forward(wall_offset_ns, now)?;
        }
        Ok(n)
    }

    /// Messages forwarded so far, per topic.
    pub fn counts(&self) -> Vec<(String, u64)> {
        self.relays
            .iter()
            .map(|r| (r.topic().to_string(), r.forwarded()))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use fes_shared::messages::Sample;
    use fes_shared::messages::channel::decode_cdr;

    use super::*;

    /// A sink that keeps every message logged to it, with its channel's topic.
    struct Collect {
        id: foxglove::SinkId,
        got: std::sync::Mutex<Vec<(String, Vec<u8>)>>,
    }

    impl foxglove::Sink for Collect {
        fn id(&self) -> foxglove::SinkId {
            self.id
        }

        fn log(
            &self,
            channel: &RawChannel,
            msg: &[u8],
            _metadata: &foxglove::Metadata,
        ) -> Result<(), foxglove::FoxgloveError> {
            self.got
                .lock()
                .unwrap()
                .push((channel.topic().to_string(), msg.to_vec()));
            Ok(())
        }
    }

    /// Removes the namespace's shared memory and IPC files, also when the test fails.
    struct Cleanup(String);

    impl Drop for Cleanup {
        fn drop(&mut self) {
            let prefix = fes_runtime::ipc::file_prefix(&self.0);
            for dir in [
                std::path::PathBuf::from("/dev/shm"),
                fes_runtime::ipc_root::default_root(),
            ] {
                remove_matching(&dir, &prefix);
            }
        }
    }

    fn remove_matching(dir: &std::path::Path, prefix: &str) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let path = e.path();
            if e.file_name().to_string_lossy().contains(prefix) {
                let _ = std::fs::remove_file(&path).or_else(|_| std::fs::remove_dir_all(&path));
            } else if e.file_type().is_ok_and(|t| t.is_dir()) {
                remove_matching(&path, prefix);
            }
        }
    }

    /// A live view that never drains must cost the publisher nothing: 50 queues' worth of
    /// samples are all published without waiting, and the live view then finds the newest
    /// [`LIVE_BUFFER`] of them in order, byte for byte the recording's CDR (the older ones were
    /// overwritten, not waited for). With safe overflow off the publisher either waits for the
    /// full queue (the hang guard fires) or drops the newest messages (seen with iceoryx2 0.10:
    /// the seqs found are then the first 64); either fails here.
    #[test]
    fn a_live_view_that_never_drains_never_blocks_the_publisher() {
        let ns = format!("lv{}_block", std::process::id());
        let _cleanup = Cleanup(ns.clone());
        let live_ipc =
            Ipc::open_trusting("liveview", &ns, fes_runtime::trust::Trust::own_children()).unwrap();
        let ctx = Context::new();
        let mut relays = Relays::open(&live_ipc, &ctx).unwrap();

        let total = 50 * LIVE_BUFFER as u64;
        let (done_tx, done_rx) = std::sync::mpsc::channel();
        let (drained_tx, drained_rx) = std::sync::mpsc::channel::<()>();
        let publisher_ns = ns.clone();
        // Not scoped: a publisher that blocks must not keep the failed test from ending.
        let publishing = std::thread::spawn(move || {
            let ipc = Ipc::open("publisher", &publisher_ns).unwrap();
            let publisher = ipc.publisher::<Sample>().unwrap();
            for seq in 0..total {
                publisher
                    .publish(Sample {
                        seq,
                        ..Sample::default()
                    })
                    .unwrap();
            }
            done_tx.send(()).unwrap();
            // The publisher stays until the live view has drained: what a departed publisher
            // left in a queue is not the question here.
            let _ = drained_rx.recv();
        });
        // A hang guard, not a timing claim: the publishes take microseconds each.
        done_rx
            .recv_timeout(Duration::from_secs(30))
            .expect("the publisher blocked on the live view's full queue");

        let sink = Arc::new(Collect {
            id: foxglove::SinkId::next(),
            got: Default::default(),
        });
        assert!(ctx.add_sink(sink.clone()));
        let forwarded = relays.forward_all(0).unwrap();
        drained_tx.send(()).unwrap();
        publishing.join().unwrap();
        assert_eq!(forwarded, LIVE_BUFFER as u64, "a full queue, no more");
        assert_eq!(
            relays.counts()[0],
            ("/fes/sample".to_string(), LIVE_BUFFER as u64)
        );
        let got = sink.got.lock().unwrap();
        let seqs: Vec<u64> = got
            .iter()
            .map(|(topic, bytes)| {
                assert_eq!(topic, "/fes/sample");
                let s = decode_cdr::<Sample>(bytes).expect("the recording's CDR bytes");
                let mut expected = Vec::new();
                encode_cdr(&s, &mut expected);
                assert_eq!(bytes, &expected);
                s.seq
            })
            .collect();
        assert_eq!(
            seqs,
            (total - LIVE_BUFFER as u64..total).collect::<Vec<_>>()
        );
    }
}
