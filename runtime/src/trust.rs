//! Which messages belong to the session: every subscription accepts a topic's messages only
//! from the process of this session that owns the topic, and drops, counts and reports the
//! rest (docs/design.md, "Trust").
//!
//! The session is what one supervisor started: the launcher's children, or the processes a
//! test harness (or a shell) started side by side. The kernel keeps that record: every
//! iceoryx2 message names its node, every node id carries the PID of the process that made it,
//! and `/proc/<pid>/stat` gives that process's parent and its command name. A message is the
//! session's when its sender is a child of this process's supervisor and runs the binary that
//! owns the topic (`fes-controller` for commands, ...), or is the supervisor itself (a test
//! harness that plays one of the processes; the launcher publishes none of the pipeline's
//! topics). A process started later, or a faster one, from anywhere else never qualifies,
//! whatever it publishes and however early.
//!
//! Of the qualifying senders one is pinned per role: the first seen. Another one is taken only
//! once the pinned process has gone (a restarted controller after a crash); while it lives,
//! the newcomer is foreign.
//!
//! The check costs one comparison per message for the pinned sender; `/proc` is read only the
//! first time a sender is seen, at most [`LOOKUPS_PER_S`] times a second per subscription.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use tracing::warn;

use crate::clock::monotonic_ns;
use fes_shared::messages::{Process, TOPICS};

/// Reads of `/proc` a subscription may make per second for senders it has not seen: a forger
/// that makes a new node for every message is then dropped unverified instead of costing the
/// real-time loop one read each.
pub const LOOKUPS_PER_S: u32 = 32;
/// Foreign senders a subscription remembers as such (beyond that, they are looked up again,
/// within the budget above).
const FOREIGN_REMEMBERED: usize = 8;
/// Time between two summary lines of foreign messages in the log (ns).
pub const FOREIGN_LOG_PERIOD_NS: u64 = 10_000_000_000;
/// Foreign publishers the ledger names one by one; the rest are summed.
const PUBLISHERS_NAMED: usize = 16;

/// Who this process trusts: the children of `supervisor`, running the topic owner's binary
/// (or any binary, for the latency benchmark's stand-in processes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Trust {
    supervisor: u32,
    names: Names,
}

/// Whether the sender's binary must be the topic owner's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Names {
    /// `fes-acquisition` for samples, `fes-controller` for commands, ...
    Owners,
    /// Any binary: for the benchmark's chain, whose three stand-ins are one binary.
    Any,
}

impl Trust {
    /// The processes started beside this one: its parent's children (under the launcher, the
    /// launcher's; `fes_runtime::shutdown` already stops a process whose parent is not the
    /// supervisor it was told of).
    pub fn siblings() -> Self {
        let parent = rustix::process::getppid().map_or(0, |p| p.as_raw_nonzero().get() as u32);
        Self::children_of(parent)
    }

    /// The processes this one started: for the launcher and for test harnesses.
    pub fn own_children() -> Self {
        Self::children_of(rustix::process::getpid().as_raw_nonzero().get() as u32)
    }

    /// The processes `pid` started (a test that watches a launcher's session).
    pub fn children_of(pid: u32) -> Self {
        Self {
            supervisor: pid,
            names: Names::Owners,
        }
    }

    /// Any binary among the supervisor's children qualifies.
    pub fn any_binary(mut self) -> Self {
        self.names = Names::Any;
        self
    }

    /// The supervisor's PID.
    pub fn supervisor(&self) -> u32 {
        self.supervisor
    }
}

/// What `/proc/<pid>/stat` says about a process.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProcInfo {
    pub ppid: u32,
    /// The kernel's command name: the binary's file name, cut to 15 bytes.
    pub comm: String,
    /// Not a zombie: a killed process that nobody has reaped yet has gone for us.
    pub alive: bool,
}

/// Reads `/proc/<pid>/stat`; None if there is no such process.
pub fn proc_info(pid: u32) -> Option<ProcInfo> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    parse_stat(&text)
}

/// `pid (comm) state ppid ...`; the command name may hold spaces and parentheses, so it runs to
/// the last `)`.
fn parse_stat(text: &str) -> Option<ProcInfo> {
    let open = text.find('(')?;
    let close = text.rfind(')')?;
    let comm = text.get(open + 1..close)?.to_string();
    let mut rest = text.get(close + 1..)?.split_whitespace();
    let state = rest.next()?;
    let ppid = rest.next()?.parse().ok()?;
    Some(ProcInfo {
        ppid,
        comm,
        alive: !matches!(state, "Z" | "X" | "x"),
    })
}

/// The binary of `p` as the kernel names it (`fes-acquisition`: exactly 15 bytes).
pub fn binary_comm(p: Process) -> String {
    let mut name = format!("fes-{}", p.name());
    name.truncate(15);
    name
}

/// The processes whose messages a topic carries.
pub fn owners(topic: &str) -> &'static [Process] {
    match topic {
        "sample" | "link" => &[Process::Acquisition],
        "command" => &[Process::Controller],
        "estimate" | "calibration" => &[Process::Estimator],
        _ => &Process::ALL,
    }
}

/// The index of a topic in [`TOPICS`] (and in `Status::foreign`).
pub fn topic_index(topic: &str) -> usize {
    TOPICS.iter().position(|t| *t == topic).unwrap_or(0)
}

/// Where a message came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// From the session's process in that role (None: the benchmark's any-binary trust, on a
    /// topic with several owners).
    Session(Option<Process>),
    /// From anyone else: dropped.
    Foreign,
}

/// One subscription's decisions: the pinned sender per role, the senders known foreign, and
/// the budget of lookups. Pure: `/proc` comes in through `lookup`.
#[derive(Debug)]
pub struct Gate {
    trust: Trust,
    owners: &'static [Process],
    /// Pinned node id and PID per owner (same index as `owners`).
    pinned: [Option<(u128, u32)>; 4],
    foreign: [u128; FOREIGN_REMEMBERED],
    next_foreign: usize,
    window_start_ns: u64,
    lookups_in_window: u32,
}

impl Gate {
    pub fn new(trust: Trust, topic: &str) -> Self {
        Self {
            trust,
            owners: owners(topic),
            pinned: [None; 4],
            foreign: [0; FOREIGN_REMEMBERED],
            next_foreign: 0,
            window_start_ns: 0,
            lookups_in_window: 0,
        }
    }

    /// The node ids pinned so far, by role.
    pub fn pinned(&self, p: Process) -> Option<u128> {
        let i = self.owners.iter().position(|o| *o == p)?;
        self.pinned[i].map(|(node, _)| node)
    }

    /// Decides on a message from node `node` of process `pid`, at `now_ns`.
    pub fn classify(
        &mut self,
        node: u128,
        pid: u32,
        now_ns: u64,
        lookup: &dyn Fn(u32) -> Option<ProcInfo>,
    ) -> Verdict {
        if let Some(i) = self
            .pinned
            .iter()
            .position(|p| p.is_some_and(|p| p.0 == node))
        {
            return Verdict::Session(self.role(i));
        }
        if pid == self.trust.supervisor && pid != 0 {
            return Verdict::Session((self.owners.len() == 1).then(|| self.owners[0]));
        }
        if node != 0 && self.foreign.contains(&node) {
            return Verdict::Foreign;
        }
        if !self.spend_lookup(now_ns) {
            return Verdict::Foreign;
        }
        let Some(mut role) = self.qualifies(pid, lookup) else {
            self.remember_foreign(node);
            return Verdict::Foreign;
        };
        if self.trust.names == Names::Any && self.owners.len() > 1 {
            // The benchmark's stand-ins all run one binary: each takes a free slot.
            match (0..self.pinned.len()).find(|&i| {
                self.pinned[i].is_none_or(|(_, old)| self.qualifies(old, lookup).is_none())
            }) {
                Some(free) => role = free,
                None => return Verdict::Foreign,
            }
        }
        match self.pinned[role] {
            // The pinned one still runs: a second owner does not take over (not remembered:
            // it is asked again, within the budget, once the first has gone). A new node of the
            // pinned PID is the pinned process's successor (a restart that got the same PID):
            // the old process cannot be alive beside it.
            Some((_, old)) if old != pid && self.qualifies(old, lookup) == Some(role) => {
                Verdict::Foreign
            }
            _ => {
                self.pinned[role] = Some((node, pid));
                Verdict::Session(self.role(role))
            }
        }
    }

    fn role(&self, i: usize) -> Option<Process> {
        match self.trust.names {
            Names::Owners => Some(self.owners[i]),
            Names::Any if self.owners.len() == 1 => Some(self.owners[0]),
            Names::Any => None,
        }
    }

    /// The owner index `pid` qualifies as, if it is a live child of the supervisor running an
    /// owner's binary.
    fn qualifies(&self, pid: u32, lookup: &dyn Fn(u32) -> Option<ProcInfo>) -> Option<usize> {
        let info = lookup(pid)?;
        if !info.alive || info.ppid != self.trust.supervisor || pid == 0 {
            return None;
        }
        match self.trust.names {
            Names::Any => Some(0),
            Names::Owners => self
                .owners
                .iter()
                .position(|p| binary_comm(*p) == info.comm),
        }
    }

    fn spend_lookup(&mut self, now_ns: u64) -> bool {
        if now_ns.saturating_sub(self.window_start_ns) >= 1_000_000_000 {
            self.window_start_ns = now_ns;
            self.lookups_in_window = 0;
        }
        if self.lookups_in_window >= LOOKUPS_PER_S {
            return false;
        }
        self.lookups_in_window += 1;
        true
    }

    fn remember_foreign(&mut self, node: u128) {
        self.foreign[self.next_foreign] = node;
        self.next_foreign = (self.next_foreign + 1) % FOREIGN_REMEMBERED;
    }
}

/// One foreign publisher as the ledger names it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ForeignPublisher {
    pub pid: u32,
    /// Its command name, if it still ran when first seen.
    pub comm: Option<String>,
    pub topic: &'static str,
    pub count: u64,
}

/// Every foreign message a process dropped, per topic and per publisher, and the rate-limited
/// log of them: the first at once, then a summary at most every [`FOREIGN_LOG_PERIOD_NS`].
#[derive(Debug, Default)]
pub struct Ledger {
    by_topic: [u64; TOPICS.len()],
    publishers: VecDeque<ForeignPublisher>,
    /// Messages from publishers beyond the named ones.
    others: u64,
    logged_first: bool,
    last_log_ns: u64,
    since_log: u64,
}

/// A process's ledger, shared by its subscriptions.
pub type SharedLedger = Arc<Mutex<Ledger>>;

impl Ledger {
    /// Counts one dropped message; logs it if it is the first, or a summary if one is due.
    pub fn record(&mut self, topic: &'static str, pid: u32, now_ns: u64) {
        self.by_topic[topic_index(topic)] += 1;
        self.since_log += 1;
        let named = self.publishers.len();
        match self
            .publishers
            .iter_mut()
            .find(|p| p.pid == pid && p.topic == topic)
        {
            Some(p) => p.count += 1,
            None if named < PUBLISHERS_NAMED => {
                self.publishers.push_back(ForeignPublisher {
                    pid,
                    comm: proc_info(pid).map(|i| i.comm),
                    topic,
                    count: 1,
                });
            }
            None => self.others += 1,
        }
        if !self.logged_first {
            self.logged_first = true;
            self.last_log_ns = now_ns;
            self.since_log = 0;
            let who = self
                .publishers
                .back()
                .map_or(format!("pid {pid}"), describe);
            warn!(
                "dropped a {topic} message from {who}, which is not this session's {}: foreign messages are counted (status, summary) and never used or recorded; a summary follows at most every {} s",
                owners(topic)
                    .iter()
                    .map(|p| p.name())
                    .collect::<Vec<_>>()
                    .join(" or "),
                FOREIGN_LOG_PERIOD_NS / 1_000_000_000
            );
        } else {
            self.summary_if_due(now_ns);
        }
    }

    /// Logs the summary of what came since the last line, if any came and the period is over.
    pub fn summary_if_due(&mut self, now_ns: u64) {
        if self.since_log > 0 && now_ns.saturating_sub(self.last_log_ns) >= FOREIGN_LOG_PERIOD_NS {
            self.log_summary(now_ns);
        }
    }

    /// Logs the summary now if anything came since the last line (at the end of a process).
    pub fn final_summary(&mut self) {
        if self.since_log > 0 {
            self.log_summary(monotonic_ns());
        }
    }

    fn log_summary(&mut self, now_ns: u64) {
        warn!(
            "{} more foreign messages dropped in {:.0} s; in all: {}",
            self.since_log,
            now_ns.saturating_sub(self.last_log_ns) as f64 / 1e9,
            self.describe_all()
        );
        self.last_log_ns = now_ns;
        self.since_log = 0;
    }

    /// "command 4802 from pid 4711 (python3), ..." for the log.
    pub fn describe_all(&self) -> String {
        let mut parts: Vec<String> = self
            .publishers
            .iter()
            .map(|p| format!("{} {} from {}", p.topic, p.count, describe(p)))
            .collect();
        if self.others > 0 {
            parts.push(format!("{} from other publishers", self.others));
        }
        parts.join(", ")
    }

    /// Foreign messages per topic, indexed like [`TOPICS`].
    pub fn by_topic(&self) -> [u64; TOPICS.len()] {
        self.by_topic
    }

    /// Distinct foreign processes seen (by PID, over every topic), counting those beyond the
    /// named ones as one more.
    pub fn publishers(&self) -> u64 {
        let mut pids: Vec<u32> = self.publishers.iter().map(|p| p.pid).collect();
        pids.sort_unstable();
        pids.dedup();
        pids.len() as u64 + u64::from(self.others > 0)
    }

    /// The publishers named one by one.
    pub fn named(&self) -> impl Iterator<Item = &ForeignPublisher> {
        self.publishers.iter()
    }
}

fn describe(p: &ForeignPublisher) -> String {
    match &p.comm {
        Some(c) => format!("pid {} ({c})", p.pid),
        None => format!("pid {} (gone)", p.pid),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SUP: u32 = 100;

    fn table<'a>(
        entries: &'a [(u32, u32, &'a str, bool)],
    ) -> impl Fn(u32) -> Option<ProcInfo> + 'a {
        move |pid| {
            entries
                .iter()
                .find(|e| e.0 == pid)
                .map(|&(_, ppid, comm, alive)| ProcInfo {
                    ppid,
                    comm: comm.to_string(),
                    alive,
                })
        }
    }

    #[test]
    fn stat_lines_parse_with_spaces_and_parentheses_in_the_name() {
        let i = parse_stat("4711 (fes-controller) S 100 4711 4711 0 -1").unwrap();
        assert_eq!(
            (i.ppid, i.comm.as_str(), i.alive),
            (100, "fes-controller", true)
        );
        let i = parse_stat("12 (a (b) c) Z 1 12").unwrap();
        assert_eq!((i.ppid, i.comm.as_str(), i.alive), (1, "a (b) c", false));
        assert!(parse_stat("garbage").is_none());
        // This process, read for real.
        let me = proc_info(std::process::id()).unwrap();
        assert!(me.alive);
    }

    #[test]
    fn the_binary_names_fit_the_kernels_fifteen_bytes() {
        assert_eq!(binary_comm(Process::Acquisition), "fes-acquisition");
        assert_eq!(binary_comm(Process::Controller), "fes-controller");
    }

    #[test]
    fn only_the_supervisors_child_running_the_owners_binary_is_the_session() {
        let procs = [
            (1, SUP, "fes-controller", true),
            (2, 55, "fes-controller", true), // another launcher's, or a leftover
            (3, SUP, "python3", true),       // a tool the supervisor started
        ];
        let lookup = table(&procs);
        let mut g = Gate::new(Trust::children_of(SUP), "command");
        assert_eq!(g.classify(20, 2, 0, &lookup), Verdict::Foreign);
        assert_eq!(g.classify(30, 3, 0, &lookup), Verdict::Foreign);
        assert_eq!(
            g.classify(10, 1, 0, &lookup),
            Verdict::Session(Some(Process::Controller))
        );
        // Started before the session's own, or faster: still foreign.
        assert_eq!(g.classify(20, 2, 0, &lookup), Verdict::Foreign);
        assert_eq!(g.pinned(Process::Controller), Some(10));
    }

    #[test]
    fn a_second_owner_takes_over_only_once_the_pinned_one_has_gone() {
        let mut procs = vec![
            (1, SUP, "fes-controller", true),
            (4, SUP, "fes-controller", true),
        ];
        let mut g = Gate::new(Trust::children_of(SUP), "command");
        assert_eq!(
            g.classify(10, 1, 0, &table(&procs)),
            Verdict::Session(Some(Process::Controller))
        );
        assert_eq!(g.classify(40, 4, 1, &table(&procs)), Verdict::Foreign);
        // Killed and not yet reaped: gone.
        procs[0].3 = false;
        assert_eq!(
            g.classify(40, 4, 2, &table(&procs)),
            Verdict::Session(Some(Process::Controller))
        );
        // The old one's late messages are now foreign.
        procs.remove(0);
        assert_eq!(g.classify(10, 1, 3, &table(&procs)), Verdict::Foreign);
        // A restart that got the pinned PID again takes over at once.
        assert_eq!(
            g.classify(41, 4, 4, &table(&procs)),
            Verdict::Session(Some(Process::Controller))
        );
    }

    #[test]
    fn status_is_every_processs_but_each_from_its_own_binary() {
        let procs = [
            (1, SUP, "fes-acquisition", true),
            (2, SUP, "fes-recorder", true),
            (3, 9, "fes-recorder", true),
        ];
        let lookup = table(&procs);
        let mut g = Gate::new(Trust::children_of(SUP), "status");
        assert_eq!(
            g.classify(10, 1, 0, &lookup),
            Verdict::Session(Some(Process::Acquisition))
        );
        assert_eq!(
            g.classify(20, 2, 0, &lookup),
            Verdict::Session(Some(Process::Recorder))
        );
        assert_eq!(g.classify(30, 3, 0, &lookup), Verdict::Foreign);
    }

    #[test]
    fn the_supervisor_itself_is_trusted_its_other_children_by_binary_only() {
        let procs = [(7, SUP, "fes-rogue", true)];
        let lookup = table(&procs);
        let mut g = Gate::new(Trust::children_of(SUP), "command");
        assert_eq!(
            g.classify(1, SUP, 0, &lookup),
            Verdict::Session(Some(Process::Controller))
        );
        assert_eq!(g.classify(2, 7, 0, &lookup), Verdict::Foreign);
    }

    #[test]
    fn under_any_binary_trust_each_child_is_trusted_on_a_shared_topic() {
        let procs = [(1, SUP, "fes-bench", true), (2, SUP, "fes-bench", true)];
        let lookup = table(&procs);
        let mut g = Gate::new(Trust::children_of(SUP).any_binary(), "status");
        assert_eq!(g.classify(10, 1, 0, &lookup), Verdict::Session(None));
        assert_eq!(g.classify(20, 2, 0, &lookup), Verdict::Session(None));
        assert_eq!(g.classify(10, 1, 0, &lookup), Verdict::Session(None));
    }

    #[test]
    fn new_senders_beyond_the_budget_are_dropped_unverified() {
        let procs: Vec<_> = (1001..=1100).map(|p| (p, 7, "rogue", true)).collect();
        let lookups = std::cell::Cell::new(0);
        let lookup = |pid| {
            lookups.set(lookups.get() + 1);
            table(&procs)(pid)
        };
        let mut g = Gate::new(Trust::children_of(SUP), "estimate");
        for node in 1001..=1100u128 {
            assert_eq!(g.classify(node, node as u32, 5, &lookup), Verdict::Foreign);
        }
        assert_eq!(lookups.get(), LOOKUPS_PER_S as usize);
        // A second later the budget is back, for the session's own.
        let own = [(200, SUP, "fes-estimator", true)];
        assert_eq!(
            g.classify(999, 200, 1_000_000_005, &table(&own)),
            Verdict::Session(Some(Process::Estimator))
        );
    }

    #[test]
    fn the_ledger_counts_per_topic_and_publisher() {
        let mut l = Ledger::default();
        for _ in 0..3 {
            l.record("command", 4711, 0);
        }
        l.record("estimate", 4711, 1);
        l.record("estimate", 4712, 2);
        let by = l.by_topic();
        assert_eq!(by[topic_index("command")], 3);
        assert_eq!(by[topic_index("estimate")], 2);
        // Two processes, one of them on two topics.
        assert_eq!(l.publishers(), 2);
        assert!(l.describe_all().contains("command 3 from pid 4711"));
    }
}
