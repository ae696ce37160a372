//! Helpers for the multi-process tests: an isolated iceoryx2 namespace that cleans up after itself,
//! the launcher run as a child with a bounded wait, a probe of the machine's own scheduling
//! stalls, and a decoder for recordings.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

pub use fes_recording::reading::SessionLog;
use fes_runtime::clock::{monotonic_ns, sleep_until};
use fes_shared::messages::Process;

/// Serialises the tests that run a whole pipeline: one pipeline's real-time processes would
/// otherwise preempt another's on a two-core machine, and "no deadline misses" is a claim about a
/// pipeline that has the machine to itself.
pub fn exclusive() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Directory of the release binaries, next to the test executable (`target/release/deps/..`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target directory")
        .to_path_buf();
    let launch = dir.join("fes-launch");
    assert!(
        launch.is_file(),
        "{} is missing: run `cargo build --release --workspace` before the tests (the README's test command does)",
        launch.display()
    );
    dir
}

/// An isolated iceoryx2 namespace and directory that clean up after themselves.
pub use fes_runtime::scratch::Scratch as Namespace;

/// A `fes-rogue` process: not the session's, publishing on its topics (see its `--help`).
/// Killed by PID on drop if it still runs.
#[derive(Debug)]
pub struct Rogue {
    child: Child,
}

impl Rogue {
    /// Starts it in `ns` with `args` (`--topic command --count 300`, ...).
    pub fn start(ns: &Namespace, args: &[&str]) -> Self {
        let child = Command::new(bin_dir().join("fes-rogue"))
            .args(["--namespace", &ns.name])
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start fes-rogue");
        Self { child }
    }

    /// The rogue's PID.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Waits (at most 60 s) for it to finish; the number of messages it sent.
    pub fn wait(mut self) -> u64 {
        let start = Instant::now();
        while self.child.try_wait().ok().flatten().is_none() {
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "fes-rogue did not finish"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        let mut out = String::new();
        if let Some(mut o) = self.child.stdout.take() {
            use std::io::Read;
            let _ = o.read_to_string(&mut out);
        }
        out.trim()
            .strip_prefix("sent ")
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("fes-rogue printed {out:?}"))
    }
}

impl Drop for Rogue {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The test's own IPC node, trusting the processes this test starts (and the test itself, when
/// it plays one of them): every subscriber drops what anyone else publishes.
pub fn observer(name: &str, ns: &Namespace) -> fes_runtime::ipc::Ipc {
    fes_runtime::ipc::Ipc::open_trusting(name, &ns.name, fes_runtime::trust::Trust::own_children())
        .expect("open the test's IPC node")
}

/// The test's IPC node watching the session of the launcher `launcher_pid` (its children).
pub fn observer_of(name: &str, ns: &Namespace, launcher_pid: u32) -> fes_runtime::ipc::Ipc {
    fes_runtime::ipc::Ipc::open_trusting(
        name,
        &ns.name,
        fes_runtime::trust::Trust::children_of(launcher_pid),
    )
    .expect("open the test's IPC node")
}

/// A running `fes-launch`; killed by PID on drop if it is still running.
#[derive(Debug)]
pub struct Launch {
    child: Option<Child>,
    /// Readers of stdout and stderr, so that a chatty process never blocks on a full pipe.
    readers: Vec<std::thread::JoinHandle<String>>,
    /// Where the session's files go, and the results there before it started.
    out: PathBuf,
    results_before: Vec<PathBuf>,
}

/// The `<session>.json` files in `dir`.
fn session_results(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect()
}

/// What a finished launch printed, and its `<session>.json` result (none when it could not
/// start a session).
#[derive(Debug)]
pub struct Finished {
    pub status: ExitStatus,
    pub stdout: String,
    pub stderr: String,
    pub result: Option<serde_json::Value>,
}

impl Finished {
    /// The session's result; panics with the launcher's output when it wrote none.
    pub fn result(&self) -> &serde_json::Value {
        self.result.as_ref().unwrap_or_else(|| {
            panic!(
                "the launcher wrote no session result:\n{}\n{}",
                self.stdout, self.stderr
            )
        })
    }

    /// PIDs of the processes the launcher started.
    pub fn child_pids(&self) -> Vec<u32> {
        let Some(r) = &self.result else {
            return Vec::new();
        };
        r["processes"]
            .as_array()
            .expect("processes")
            .iter()
            .filter_map(|p| p["pid"].as_u64())
            .map(|p| p as u32)
            .collect()
    }

    /// The recording.
    pub fn recording(&self) -> PathBuf {
        PathBuf::from(
            self.result()["recording"]
                .as_str()
                .expect("a recording in the session result"),
        )
    }
}

impl Launch {
    pub fn start(ns: &Namespace, config: &Path, duration_s: f64) -> Self {
        Self::start_with(ns, config, &["--duration", &duration_s.to_string()])
    }

    /// `fes-launch` with the namespace's config and recordings directory, plus `args`.
    pub fn start_with(ns: &Namespace, config: &Path, args: &[&str]) -> Self {
        Self::start_with_env(ns, config, args, &[])
    }

    /// [`Self::start_with`] with environment variables set for the launcher (and so for every
    /// process it starts).
    pub fn start_with_env(
        ns: &Namespace,
        config: &Path,
        args: &[&str],
        env: &[(&str, &std::ffi::OsStr)],
    ) -> Self {
        let out = ns.dir.join("recordings");
        let results_before = session_results(&out);
        let child = Command::new(bin_dir().join("fes-launch"))
            .args([
                "--config",
                config.to_str().unwrap(),
                "--namespace",
                &ns.name,
            ])
            .args(["--out", out.to_str().unwrap()])
            .args(args)
            .envs(env.iter().copied())
            // The session stops if the test process dies (PR_SET_PDEATHSIG in the launcher).
            .env(
                fes_runtime::shutdown::SUPERVISOR_ENV,
                std::process::id().to_string(),
            )
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start fes-launch");
        let mut child = child;
        let readers = vec![
            pipe_reader(child.stdout.take().unwrap()),
            pipe_reader(child.stderr.take().unwrap()),
        ];
        Self {
            child: Some(child),
            readers,
            out,
            results_before,
        }
    }

    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }

    /// The PID of the launcher's child running `binary` (e.g. `fes-controller`), found among
    /// the launcher's children in /proc, once it runs.
    pub fn child_pid(&self, binary: &str) -> Option<u32> {
        let tasks = std::fs::read_dir(format!("/proc/{}/task", self.pid())).ok()?;
        tasks
            .flatten()
            .filter_map(|t| std::fs::read_to_string(t.path().join("children")).ok())
            .flat_map(|c| {
                c.split_whitespace()
                    .filter_map(|p| p.parse::<u32>().ok())
                    .collect::<Vec<_>>()
            })
            .find(|pid| {
                std::fs::read_to_string(format!("/proc/{pid}/comm"))
                    .is_ok_and(|comm| comm.trim() == &binary[..binary.len().min(15)])
            })
    }

    /// Waits at most `limit` (a hang guard, not a timing assertion).
    pub fn wait(mut self, limit: Duration) -> Finished {
        let start = Instant::now();
        let child = self.child.as_mut().expect("running");
        while child.try_wait().unwrap().is_none() {
            assert!(
                start.elapsed() < limit,
                "fes-launch still running after {limit:?}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        let status = self.child.take().unwrap().wait().unwrap();
        let mut texts = self.readers.drain(..).map(|r| r.join().unwrap());
        let new: Vec<PathBuf> = session_results(&self.out)
            .into_iter()
            .filter(|p| !self.results_before.contains(p))
            .collect();
        assert!(new.len() <= 1, "more than one new session result: {new:?}");
        let result = new.first().map(|p| {
            let text = std::fs::read_to_string(p).unwrap();
            serde_json::from_str(&text)
                .unwrap_or_else(|e| panic!("{}: not JSON ({e}):\n{text}", p.display()))
        });
        Finished {
            status,
            stdout: texts.next().unwrap(),
            stderr: texts.next().unwrap(),
            result,
        }
    }
}

fn pipe_reader(mut pipe: impl std::io::Read + Send + 'static) -> std::thread::JoinHandle<String> {
    std::thread::spawn(move || {
        let mut buf = Vec::new();
        let _ = pipe.read_to_end(&mut buf);
        String::from_utf8_lossy(&buf).into_owned()
    })
}

impl Drop for Launch {
    fn drop(&mut self) {
        if let Some(child) = &mut self.child
            && child.try_wait().ok().flatten().is_none()
        {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// One process of the pipeline started on its own (not by the launcher), so that a test can kill
/// it with SIGKILL and start it again. Its stderr is collected line by line while it runs; it is
/// killed by PID when dropped.
#[derive(Debug)]
pub struct Proc {
    pub process: Process,
    child: Child,
    lines: Arc<std::sync::Mutex<Vec<String>>>,
}

impl Proc {
    pub fn spawn(process: Process, ns: &Namespace, config: &Path) -> Self {
        let bin = bin_dir().join(format!("fes-{}", process.name()));
        let mut cmd = Command::new(&bin);
        if process == Process::Estimator {
            cmd.arg("live");
        }
        let mut child = cmd
            .args([
                "--config",
                config.to_str().unwrap(),
                "--namespace",
                &ns.name,
            ])
            .args(["--log-level", "info"])
            .env(
                fes_runtime::shutdown::SUPERVISOR_ENV,
                std::process::id().to_string(),
            )
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("start {}: {e}", bin.display()));
        let lines = Arc::new(std::sync::Mutex::new(Vec::new()));
        let sink = Arc::clone(&lines);
        let stderr = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            use std::io::BufRead;
            for line in std::io::BufReader::new(stderr)
                .lines()
                .map_while(Result::ok)
            {
                sink.lock().unwrap().push(line);
            }
        });
        Self {
            process,
            child,
            lines,
        }
    }

    /// SIGKILL; returns the monotonic time right after the signal was sent.
    pub fn kill9(&mut self) -> u64 {
        self.child.kill().expect("SIGKILL");
        let t = monotonic_ns();
        let _ = self.child.wait();
        t
    }

    /// Sends `signal` (SIGSTOP, SIGCONT, ...) to this process by PID; returns the monotonic
    /// time right after it was sent.
    pub fn signal(&self, signal: rustix::process::Signal) -> u64 {
        let pid = rustix::process::Pid::from_raw(self.child.id() as i32).expect("a child's pid");
        rustix::process::kill_process(pid, signal).expect("send a signal to a child");
        monotonic_ns()
    }

    /// Whether it has exited, and how.
    pub fn try_wait(&mut self) -> Option<ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// The stderr lines so far.
    pub fn lines(&self) -> Vec<String> {
        self.lines.lock().unwrap().clone()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            if let Some(pid) = rustix::process::Pid::from_raw(self.child.id() as i32) {
                let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
            }
            let start = Instant::now();
            while self.child.try_wait().ok().flatten().is_none() {
                if start.elapsed() > Duration::from_secs(5) {
                    let _ = self.child.kill();
                    break;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = self.child.wait();
        }
    }
}

/// Watches the machine's own scheduling: one thread per CPU, pinned, asks to wake every
/// millisecond and records every wake-up later than `threshold`. A deadline miss that coincides
/// with such a stall is the machine's (a hypervisor that did not run the VCPU), not the pipeline's.
#[derive(Debug)]
pub struct StallProbe {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<Vec<(u64, u64)>>>,
}

impl StallProbe {
    pub fn start(threshold: Duration) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let threshold = threshold.as_nanos() as u64;
        let threads = (0..cpus)
            .map(|cpu| {
                let stop = Arc::clone(&stop);
                std::thread::spawn(move || {
                    let mut set = rustix::thread::CpuSet::new();
                    set.set(cpu);
                    let _ = rustix::thread::sched_setaffinity(None, &set);
                    // Above the pipeline's priorities, so that our own processes cannot look like
                    // a stall; without the privilege it still sees hypervisor stalls.
                    let _ = thread_priority::set_thread_priority_and_policy(
                        thread_priority::thread_native_id(),
                        thread_priority::ThreadPriority::Crossplatform(90u8.try_into().unwrap()),
                        thread_priority::ThreadSchedulePolicy::Realtime(
                            thread_priority::RealtimeThreadSchedulePolicy::Fifo,
                        ),
                    );
                    let mut stalls = vec![];
                    let mut next = monotonic_ns();
                    while !stop.load(Ordering::Relaxed) {
                        next += 1_000_000;
                        sleep_until(next);
                        let now = monotonic_ns();
                        if now > next + threshold {
                            stalls.push((next, now));
                        }
                        if now > next + 1_000_000 {
                            next = now;
                        }
                    }
                    stalls
                })
            })
            .collect();
        Self { stop, threads }
    }

    /// Stops the probe; returns the stall windows `[expected, actual]` (ns, monotonic).
    pub fn finish(self) -> Vec<(u64, u64)> {
        self.stop.store(true, Ordering::Relaxed);
        let mut all: Vec<(u64, u64)> = self
            .threads
            .into_iter()
            .flat_map(|t| t.join().unwrap())
            .collect();
        all.sort();
        all
    }
}

/// Every message of a recording, decoded by the recorder's own reader; panics with its error.
pub fn read_recording(path: &Path) -> SessionLog {
    SessionLog::read(path).unwrap_or_else(|e| panic!("{e}"))
}

/// True if the recording ends with its summary section (indexed readers can open it).
pub fn has_summary(path: &Path) -> bool {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    mcap::Summary::read(&bytes).is_ok_and(|s| s.is_some())
}

/// The fault tests' session: one stimulation of 2.5 s (ramping to 250 us within a second of
/// the start) after another, with 0.5 s rests, so that a fault is never far from one; the
/// watchdog at its default 30 ms.
pub const QUICK_PROTOCOL: &str = "
[protocol]
peaks_us = [250.0]
step_ms = 100.0
rest_s = 0.5
cycle_rest_s = 0.5
lead_in_s = 0.5

[safety]
watchdog_ms = 30.0
max_continuous_stim_s = 30.0
";

/// Writes a config file for a test into its namespace directory.
pub fn write_config(ns: &Namespace, name: &str, toml: &str) -> PathBuf {
    let path = ns.dir.join(name);
    std::fs::write(&path, toml).unwrap();
    path
}

/// Runs `fes-recorder report` on a recording into `out`; panics with its stderr if it fails.
pub fn report(recording: &Path, out: &Path) {
    let run = Command::new(bin_dir().join("fes-recorder"))
        .arg("report")
        .arg(recording)
        .arg("--out")
        .arg(out)
        .output()
        .expect("run fes-recorder report");
    assert!(
        run.status.success(),
        "fes-recorder report failed: {}",
        String::from_utf8_lossy(&run.stderr)
    );
}

/// One line of a board's event log (docs/board.md): a change of the pulse width it applies.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardEvent {
    pub t_board_us: u64,
    pub pw_us: f64,
    /// `command`, `watchdog`, `limit`, `fault` or `shutdown`.
    pub reason: String,
    /// Board time of the last valid Drive, on watchdog lines.
    pub last_drive_us: Option<u64>,
}

/// Every line of a board's event log; panics on a line that is not one (the log is a contract).
/// A last line without its newline is the one the board was sending when it was stopped (QEMU
/// killed mid-line at the session's end): not a line yet, so not read.
pub fn board_events(path: &Path) -> Vec<BoardEvent> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let complete = text.rfind('\n').map_or("", |end| &text[..=end]);
    complete
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l)
                .unwrap_or_else(|e| panic!("{}: not JSON ({e}): {l}", path.display()));
            let field = |k: &str| v.get(k).unwrap_or_else(|| panic!("no {k} in {l}"));
            BoardEvent {
                t_board_us: field("t_board_us").as_u64().expect("t_board_us"),
                pw_us: field("pw_us").as_f64().expect("pw_us"),
                reason: field("reason").as_str().expect("reason").to_string(),
                last_drive_us: v.get("last_drive_us").and_then(serde_json::Value::as_u64),
            }
        })
        .collect()
}
