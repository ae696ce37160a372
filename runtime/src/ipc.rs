//! iceoryx2 wiring shared by every process: one node per process, one publish-subscribe service
//! per topic with an event service of the same name for wake-ups.
//!
//! Every service of a topic is opened with the same settings from here, so that whichever process
//! comes first creates it and the others can open it. Each namespace gets its own iceoryx2 file
//! prefix (`fes_<ns>_`), so sessions and tests never see each other's services or shared memory;
//! every file iceoryx2 can put in a directory goes under the user's private root
//! ([`crate::ipc_root`]), never the shared `/tmp/iceoryx2`.
//!
//! Every subscriber is pinned ([`crate::trust`]): it hands on only the messages of the
//! session's process that owns the topic, and drops, counts and reports the others.

use std::time::Duration;

use iceoryx2::config::Config as IoxConfig;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

use crate::clock::monotonic_ns;
use crate::trust::{Gate, SharedLedger, Trust, Verdict, proc_info};
use fes_shared::config::WakeMode;
use fes_shared::messages::Message;

/// A payload iceoryx2 can carry: every [`Message`] of `fes-shared`, built with its `ipc` feature.
pub trait Topic: Message + ZeroCopySend {}
impl<M: Message + ZeroCopySend> Topic for M {}

/// An iceoryx2 call that failed, with what we were doing.
#[derive(Debug, thiserror::Error)]
#[error("iceoryx2: {context}")]
pub struct IpcError {
    pub context: String,
    #[source]
    pub source: Box<dyn std::error::Error + Send + Sync>,
}

/// The error mapper of a call. The context is turned into a String only when the call fails:
/// this runs on every publish and receive, which must not allocate.
fn err<E: std::error::Error + Send + Sync + 'static, C: Into<String>>(
    context: C,
) -> impl FnOnce(E) -> IpcError {
    move |e| IpcError {
        context: context.into(),
        source: Box::new(e),
    }
}

/// Room in the queue of a subscriber that is woken per message (messages): it answers each one
/// at once; the queue only fills while the process is not being run (2.5 s at 100 Hz), and then
/// it still answers every tick, late, rather than leave one unanswered.
pub const WOKEN_BUFFER: usize = 256;
/// Room in the queue of a subscriber drained on a timer (messages): 20 s at 100 Hz, 2 s at a
/// time scale of 10. The recorder can fall that far behind before it loses anything, and nobody
/// ever waits for it (safe overflow drops the oldest instead of blocking the publisher).
pub const POLLED_BUFFER: usize = 2048;
/// Foreign messages one receive drops before it returns to its caller ([`Sub::try_recv_from`]):
/// a whole woken queue's worth, a few tens of microseconds.
pub const MAX_DROPS_PER_RECEIVE: usize = WOKEN_BUFFER;
/// Publishers per topic: every process publishes status; a restarted process needs a free slot
/// while its dead predecessor is cleaned up.
pub const MAX_PUBLISHERS: usize = 8;
/// Subscribers per topic: the processes, the launcher, the live view and test probes.
pub const MAX_SUBSCRIBERS: usize = 8;

/// The iceoryx2 file prefix of a namespace.
pub fn file_prefix(namespace: &str) -> String {
    format!("fes_{namespace}_")
}

/// iceoryx2 settings of a namespace: the user's private root ([`crate::ipc_root`], created or
/// checked here, so that no process starts on a root another user could reach), its own file
/// prefix, everything else default.
pub fn iceoryx_config(namespace: &str) -> Result<IoxConfig, IpcError> {
    let root = crate::ipc_root::default_root();
    crate::ipc_root::ensure_private(&root).map_err(err("private IPC root"))?;
    let mut cfg = IoxConfig::default();
    let mut root_text = root.to_string_lossy().into_owned();
    root_text.push('/');
    cfg.global.set_root_path(
        &Path::new(root_text.as_bytes()).map_err(err(format!("IPC root {root_text}")))?,
    );
    cfg.global.prefix =
        FileName::new(file_prefix(namespace).as_bytes()).map_err(err("file prefix"))?;
    Ok(cfg)
}

/// The service name of a topic in a namespace: `<ns>/<topic>`.
pub fn service_name(namespace: &str, topic: &str) -> String {
    format!("{namespace}/{topic}")
}

/// One process's connection to the pipeline.
#[derive(Debug)]
pub struct Ipc {
    node: Node<ipc::Service>,
    namespace: String,
    wake: Wake,
    trust: Trust,
    ledger: SharedLedger,
}

/// How a process sleeps until its next message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Wake {
    /// Block on the listener until the event arrives: no CPU while waiting.
    #[default]
    Event,
    /// Poll without blocking for `spin`, then block. Saves the scheduler's wake-up (tens of us,
    /// more on a VM) for machines with a core to spare. A wait for a periodic message (every
    /// `period_ns`) blocks until `spin / 2` before it is due and spins from there; any other
    /// wait (an answer to what this process just sent) spins at once.
    Hybrid { spin: Duration, period_ns: u64 },
}

impl Wake {
    /// The wake-up the config's `[rt]` section asks for, for messages every `period_ns` of wall
    /// time.
    pub fn from_config(rt: &fes_shared::config::Rt, period_ns: u64) -> Self {
        match rt.wake {
            WakeMode::Event => Self::Event,
            WakeMode::Hybrid => Self::Hybrid {
                spin: Duration::from_nanos((rt.spin_us * 1e3) as u64),
                period_ns,
            },
        }
    }
}

impl Ipc {
    /// Creates the node of `process` in `namespace`, trusting the processes started beside
    /// it ([`Trust::siblings`]). iceoryx2's signal handling is off: the process owns
    /// SIGINT/SIGTERM through [`crate::shutdown::Shutdown`].
    pub fn open(process: &str, namespace: &str) -> Result<Self, IpcError> {
        Self::open_trusting(process, namespace, Trust::siblings())
    }

    /// Like [`Self::open`], trusting whom `trust` names (the launcher: its own children).
    pub fn open_trusting(process: &str, namespace: &str, trust: Trust) -> Result<Self, IpcError> {
        let cfg = iceoryx_config(namespace)?;
        let name = NodeName::new(process).map_err(err("node name"))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| IpcError {
                context: format!("create node {process}"),
                source: node_failure(e, namespace).into(),
            })?;
        Ok(Self {
            node,
            namespace: namespace.to_owned(),
            wake: Wake::Event,
            trust,
            ledger: SharedLedger::default(),
        })
    }

    /// Whom this process trusts.
    pub fn trust(&self) -> Trust {
        self.trust
    }

    /// The foreign messages this process's subscribers dropped.
    pub fn ledger(&self) -> &SharedLedger {
        &self.ledger
    }

    /// Sets how the subscribers created from now on wait.
    pub fn with_wake(mut self, wake: Wake) -> Self {
        self.wake = wake;
        self
    }

    /// How this process's subscribers wait.
    pub fn wake(&self) -> Wake {
        self.wake
    }

    fn service_name<M: Topic>(&self) -> Result<ServiceName, IpcError> {
        ServiceName::new(&service_name(&self.namespace, M::TOPIC)).map_err(err("service name"))
    }

    fn pubsub<M: Topic>(&self) -> Result<PortFactoryPubSub<M>, IpcError> {
        let name = self.service_name::<M>()?;
        self.node
            .service_builder(&name)
            .publish_subscribe::<M>()
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .subscriber_max_buffer_size(POLLED_BUFFER)
            .history_size(M::HISTORY)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(err(format!("open service {name}")))
    }

    fn event<M: Topic>(&self) -> Result<PortFactoryEvent, IpcError> {
        let name = self.service_name::<M>()?;
        self.node
            .service_builder(&name)
            .event()
            .open_or_create()
            .map_err(err(format!("open event {name}")))
    }

    /// A publisher of `M` that wakes the topic's listeners on every send.
    pub fn publisher<M: Topic>(&self) -> Result<Pub<M>, IpcError> {
        let port = self
            .pubsub::<M>()?
            .publisher_builder()
            .create()
            .map_err(err("create publisher"))?;
        let notifier = self
            .event::<M>()?
            .notifier_builder()
            .create()
            .map_err(err("create notifier"))?;
        Ok(Pub { port, notifier })
    }

    /// Like [`Self::publisher`], but refuses when the session already has a publisher on the
    /// topic: the process that owns a topic (acquisition its samples, the controller its
    /// commands) must be the only one. A crashed owner's publisher does not count (opening the
    /// service cleans dead nodes up first), nor does a foreign one: it is dropped by every
    /// subscriber, and must not keep the session's own from starting.
    pub fn sole_publisher<M: Topic>(&self) -> Result<Pub<M>, IpcError> {
        let _ = self.node.try_cleanup_dead_nodes();
        let mut others = Vec::new();
        let mut gate = Gate::new(self.trust, M::TOPIC);
        let me = rustix::process::getpid().as_raw_nonzero().get() as u32;
        self.pubsub::<M>()?.dynamic_config().list_publishers(|p| {
            let pid = p
                .node_id
                .pid::<ipc::Service>()
                .map_or(0, |p| p.value() as u32);
            if pid != me
                && matches!(
                    gate.classify(p.node_id.value(), pid, monotonic_ns(), &proc_info),
                    Verdict::Session(_)
                )
            {
                others.push(pid);
            }
            CallbackProgression::Continue
        });
        if !others.is_empty() {
            return Err(IpcError {
                context: format!("publish on topic {}", M::TOPIC),
                source: format!(
                    "it already has {} publisher(s) in namespace '{}': another {} is running there",
                    others.len(),
                    self.namespace,
                    match M::TOPIC {
                        "sample" => "acquisition",
                        "command" => "controller",
                        _ => "process",
                    }
                )
                .into(),
            });
        }
        self.publisher()
    }

    /// Removes what the namespace's dead nodes left (their ports, shared memory and files); a
    /// node that cannot be cleaned now is skipped. For a supervisor whose optional child died:
    /// no other process may ever open a service again to clean it up.
    pub fn cleanup_dead_nodes(&self) {
        let _ = self.node.try_cleanup_dead_nodes();
    }

    /// The unique ids of the live publishers of `M` (dead nodes are cleaned up first). Not for
    /// the hot path: it opens the service and allocates.
    pub fn publisher_ids<M: Topic>(&self) -> Result<Vec<u128>, IpcError> {
        // Cleans the ports of dead nodes, so a crashed process's publisher is gone.
        let _ = self.node.try_cleanup_dead_nodes();
        let svc = self.pubsub::<M>()?;
        let mut ids = Vec::new();
        svc.dynamic_config().list_publishers(|p| {
            ids.push(p.publisher_id.value());
            CallbackProgression::Continue
        });
        Ok(ids)
    }

    /// A subscriber of `M` with a listener to sleep on until the next message.
    pub fn subscriber<M: Topic>(&self) -> Result<Sub<M>, IpcError> {
        let port = self
            .pubsub::<M>()?
            .subscriber_builder()
            .buffer_size(WOKEN_BUFFER)
            .create()
            .map_err(err("create subscriber"))?;
        let listener = self
            .event::<M>()?
            .listener_builder()
            .create()
            .map_err(err("create listener"))?;
        Ok(Sub {
            port,
            listener: Some(listener),
            wake: self.wake,
            last_publish_ns: Default::default(),
            gate: std::cell::RefCell::new(Gate::new(self.trust, M::TOPIC)),
            ledger: SharedLedger::clone(&self.ledger),
        })
    }

    /// A subscriber of `M` that is drained on a timer and never woken (the recorder, the
    /// launcher): it adds no wake-ups to the 100 Hz path.
    pub fn polled_subscriber<M: Topic>(&self) -> Result<Sub<M>, IpcError> {
        self.polled_subscriber_with_buffer(POLLED_BUFFER)
    }

    /// Like [`Self::polled_subscriber`] with room for only `buffer` messages (at most
    /// [`POLLED_BUFFER`]), for a watcher that may lose messages but must hold little (the live
    /// view). When the queue is full the publisher overwrites its oldest message (safe overflow):
    /// it never waits.
    pub fn polled_subscriber_with_buffer<M: Topic>(
        &self,
        buffer: usize,
    ) -> Result<Sub<M>, IpcError> {
        let port = self
            .pubsub::<M>()?
            .subscriber_builder()
            .buffer_size(buffer.min(POLLED_BUFFER))
            .create()
            .map_err(err("create subscriber"))?;
        Ok(Sub {
            port,
            listener: None,
            wake: self.wake,
            last_publish_ns: Default::default(),
            gate: std::cell::RefCell::new(Gate::new(self.trust, M::TOPIC)),
            ledger: SharedLedger::clone(&self.ledger),
        })
    }
}

type PortFactoryPubSub<M> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, M, ()>;
type PortFactoryEvent = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// Publisher plus notifier of one topic.
#[derive(Debug)]
pub struct Pub<M: Topic> {
    port: Publisher<ipc::Service, M, ()>,
    notifier: Notifier<ipc::Service>,
}

impl<M: Topic> Pub<M> {
    /// This publisher's unique id, as its subscribers see it on every message.
    pub fn id(&self) -> u128 {
        self.port.id().value()
    }

    /// Stamps `t_publish_ns`, sends, and wakes the listeners. Returns the stamp.
    pub fn publish(&self, msg: M) -> Result<u64, IpcError> {
        let t = self.send(msg)?;
        // A notify error (for example a missed event deadline) does not mean the message was
        // lost; the subscriber still receives it on its next wake-up.
        let _ = self.notifier.notify();
        Ok(t)
    }

    /// Stamps and sends like [`Self::publish`] but wakes nobody: what a publisher leaves behind
    /// when it is killed or preempted between its send and its notify. For the fault tests,
    /// which prove that a listener that finds such a message only at its timeout stays safe; no
    /// process calls it.
    pub fn publish_unannounced(&self, msg: M) -> Result<u64, IpcError> {
        self.send(msg)
    }

    fn send(&self, mut msg: M) -> Result<u64, IpcError> {
        let sample = self.port.loan_uninit().map_err(err("loan"))?;
        let t = monotonic_ns();
        msg.set_t_publish_ns(t);
        sample.write_payload(msg).send().map_err(err("send"))?;
        Ok(t)
    }

    /// Delivers history to subscribers that joined since the last send.
    pub fn update_connections(&self) -> Result<(), IpcError> {
        self.port
            .update_connections()
            .map_err(err("update connections"))
    }
}

/// Subscriber (and, if woken, listener) of one topic.
#[derive(Debug)]
pub struct Sub<M: Topic> {
    port: Subscriber<ipc::Service, M, ()>,
    listener: Option<Listener<ipc::Service>>,
    wake: Wake,
    /// Publish stamp of the last message received, from which the next one is expected.
    last_publish_ns: std::cell::Cell<u64>,
    /// Whose messages this subscription hands on.
    gate: std::cell::RefCell<Gate>,
    /// Where it counts the others.
    ledger: SharedLedger,
}

/// Who sent a message the session trusts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Origin {
    /// The publisher's unique id.
    pub publisher: u128,
    /// The session's process in that role (None only under the benchmark's any-binary trust).
    pub process: Option<fes_shared::messages::Process>,
}

impl<M: Topic> Sub<M> {
    /// The next queued message of the session's owner of the topic, copied out of shared
    /// memory; foreign messages before it are dropped and counted.
    pub fn try_recv(&self) -> Result<Option<M>, IpcError> {
        Ok(self.try_recv_from()?.map(|(m, _)| m))
    }

    /// Like [`Self::try_recv`], with the unique id of the publisher that sent the message.
    pub fn try_recv_with_origin(&self) -> Result<Option<(M, u128)>, IpcError> {
        Ok(self.try_recv_from()?.map(|(m, o)| (m, o.publisher)))
    }

    /// Like [`Self::try_recv`], with who sent the message.
    ///
    /// At most [`MAX_DROPS_PER_RECEIVE`] foreign messages are dropped per call; then it returns
    /// None as if the queue were empty, so that a forger who publishes as fast as it is drained
    /// cannot keep the caller from its own deadline (acquisition's watchdog stop). The rest is
    /// drained on the next call.
    pub fn try_recv_from(&self) -> Result<Option<(M, Origin)>, IpcError> {
        for _ in 0..=MAX_DROPS_PER_RECEIVE {
            let Some(sample) = self.port.receive().map_err(err("receive"))? else {
                return Ok(None);
            };
            let node = sample.header().node_id();
            let pid = node.pid::<ipc::Service>().map_or(0, |p| p.value() as u32);
            let now = monotonic_ns();
            let verdict = self
                .gate
                .borrow_mut()
                .classify(node.value(), pid, now, &proc_info);
            match verdict {
                Verdict::Session(process) => {
                    let msg = *sample;
                    self.last_publish_ns.set(msg.t_publish_ns());
                    let origin = Origin {
                        publisher: sample.header().publisher_id().value(),
                        process,
                    };
                    return Ok(Some((msg, origin)));
                }
                Verdict::Foreign => {
                    drop(sample);
                    if let Ok(mut l) = self.ledger.lock() {
                        l.record(M::TOPIC, pid, now);
                    }
                }
            }
        }
        Ok(None)
    }

    /// When the next message of this periodic topic is due (monotonic ns), if known.
    pub fn next_due_ns(&self) -> Option<u64> {
        match (self.wake, self.last_publish_ns.get()) {
            (Wake::Hybrid { period_ns, .. }, last) if period_ns > 0 && last > 0 => {
                Some(last + period_ns)
            }
            _ => None,
        }
    }

    /// The listener to attach to a WaitSet (None for polled subscribers).
    pub fn listener(&self) -> Option<&Listener<ipc::Service>> {
        self.listener.as_ref()
    }

    /// Consumes pending wake-ups without blocking.
    pub fn clear_wakeups(&self) {
        if let Some(l) = &self.listener {
            let _ = l.try_wait(|_| {});
        }
    }

    /// Sleeps until a wake-up arrives or `timeout` passes (immediately if polled), then consumes
    /// the wake-ups. The next periodic message is expected at [`Self::next_due_ns`].
    pub fn wait(&self, timeout: Duration) -> Result<(), IpcError> {
        wait_any(&[self.listener()], timeout, self.wake, self.next_due_ns())?;
        self.clear_wakeups();
        Ok(())
    }

    /// Like [`Self::wait`] for an answer to what this process just sent: in hybrid wake-up it
    /// spins at once.
    pub fn wait_answer(&self, timeout: Duration) -> Result<(), IpcError> {
        wait_any(&[self.listener()], timeout, self.wake, None)?;
        self.clear_wakeups();
        Ok(())
    }
}

/// Sleeps until any of `listeners` has a wake-up pending, `timeout` passes, or a signal arrives.
/// It does not consume the wake-ups (see [`Sub::clear_wakeups`]). In hybrid wake-up the spin
/// starts `spin / 2` before `due_ns` (monotonic) if given and ahead, else at once.
///
/// The timeout is exact to the microsecond. iceoryx2's own `timed_wait` rests on `SO_RCVTIMEO`,
/// which the kernel rounds up to a jiffy (4 ms at HZ=250), and its WaitSet on `epoll_wait`, which
/// counts whole milliseconds: both too coarse for a deadline inside a 10 ms tick.
pub fn wait_any(
    listeners: &[Option<&Listener<ipc::Service>>],
    timeout: Duration,
    wake: Wake,
    due_ns: Option<u64>,
) -> Result<(), IpcError> {
    let poll = |t| fd_wait::poll_readable(listeners, t).map_err(err("poll listeners"));
    let Wake::Hybrid { spin, .. } = wake else {
        poll(timeout)?;
        return Ok(());
    };
    let start = monotonic_ns();
    let end = start + timeout.as_nanos() as u64;
    let spin_ns = spin.as_nanos() as u64;
    let spin_from = due_ns
        .map_or(start, |d| d.saturating_sub(spin_ns / 2))
        .min(end);
    if spin_from > start && poll(Duration::from_nanos(spin_from - start))? {
        return Ok(());
    }
    let spin_end = (monotonic_ns() + spin_ns).min(end);
    while monotonic_ns() < spin_end {
        if poll(Duration::ZERO)? {
            return Ok(());
        }
        std::hint::spin_loop();
    }
    poll(Duration::from_nanos(end.saturating_sub(monotonic_ns())))?;
    Ok(())
}

/// Why a node could not be created, naming what a user can act on: iceoryx2 reports a
/// management segment it cannot use (left by another user, or written over) only as
/// "UnableToGenerateUniqueNodeId".
fn node_failure(e: impl std::fmt::Debug, namespace: &str) -> String {
    let prefix = file_prefix(namespace);
    let mgmt: Vec<String> = std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with(&prefix) && n.ends_with("global_mgmt"))
        })
        .map(|p| p.display().to_string())
        .collect();
    match mgmt.as_slice() {
        [] => format!("{e:?}"),
        files => format!(
            "{e:?}: iceoryx2 could not use the namespace's management segment {}; if no session runs in namespace '{namespace}', remove it and start again",
            files.join(", ")
        ),
    }
}

#[allow(unsafe_code)]
mod fd_wait {
    use std::os::fd::BorrowedFd;
    use std::time::Duration;

    use iceoryx2::port::listener::Listener;
    use iceoryx2::prelude::*;
    use rustix::event::{PollFd, PollFlags, poll};
    use rustix::io::Errno;
    use rustix::time::Timespec;

    fn fd(l: &Listener<ipc::Service>) -> BorrowedFd<'_> {
        // SAFETY: the descriptor belongs to `l`, which the returned borrow cannot outlive, so it
        // stays open; callers only poll it, never read, write or close it.
        unsafe { BorrowedFd::borrow_raw(l.file_descriptor().native_handle()) }
    }

    /// Polls one or two listeners (the most any process waits on at once); true if one is
    /// readable.
    pub fn poll_readable(
        listeners: &[Option<&Listener<ipc::Service>>],
        timeout: Duration,
    ) -> Result<bool, Errno> {
        let ts = Timespec {
            tv_sec: timeout.as_secs() as i64,
            tv_nsec: timeout.subsec_nanos() as i64,
        };
        let mut present = listeners.iter().flatten();
        let result = match (present.next(), present.next()) {
            (None, _) => {
                std::thread::sleep(timeout);
                return Ok(false);
            }
            (Some(a), None) => {
                let fa = fd(a);
                poll(&mut [PollFd::new(&fa, PollFlags::IN)], Some(&ts))
            }
            (Some(a), Some(b)) => {
                debug_assert!(present.next().is_none(), "at most two listeners");
                let (fa, fb) = (fd(a), fd(b));
                poll(
                    &mut [
                        PollFd::new(&fa, PollFlags::IN),
                        PollFd::new(&fb, PollFlags::IN),
                    ],
                    Some(&ts),
                )
            }
        };
        match result {
            Ok(n) => Ok(n > 0),
            Err(Errno::INTR) => Ok(false),
            Err(e) => Err(e),
        }
    }
}
