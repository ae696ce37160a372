//! `fes-bench latency`: the real pipeline beside a raw iceoryx2 three-hop baseline, in one run, on
//! the same machine, with the same payloads and wake-up mechanism. Prints per-hop and end-to-end
//! percentiles, deadline misses, CPU time per process and the ratio pipeline / baseline; writes
//! HdrHistogram percentile distributions (`.hgrm`) to `--out`.
//!
//! `fes-bench assist`: the assist controller in closed loop on the virtual subject, fatigue-managed
//! against fixed share (see `assist.rs`).
//!
//! The timed runs (`latency`, `soak`) show a progress bar on stderr when it is a terminal
//! (`progress.rs`).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use hdrhistogram::Histogram;
use serde::Serialize;

use fes_recording::reading::SessionLog;
use fes_report::figures;
use fes_report::hops::HopHistograms;
use fes_runtime::ipc::Ipc;
use fes_runtime::latency::percentile_distribution;
use fes_runtime::scratch::Scratch;
use fes_runtime::shutdown::SUPERVISOR_ENV;
use fes_shared::config::{TICK_NS, WakeMode};
use fes_shared::messages::{Process, Status, status_flags};

mod assist;
mod chain;
mod link;
use fes_about::progress;
mod soak;

#[derive(Debug, Parser)]
#[command(
    version = fes_about::VERSION,
    args_conflicts_with_subcommands = true,
    about = "Benchmarks of the FES system: pipeline latency beside a raw iceoryx2 baseline, the assist controller in closed loop, the serial link beside a raw pty echo"
)]
struct Args {
    #[command(subcommand)]
    command: Option<Cmd>,
    #[command(flatten)]
    docs: fes_about::Docs,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Run the baseline chain, then the pipeline, for --duration each, and compare them.
    Latency {
        /// Wall-clock seconds of each run.
        #[arg(long, default_value_t = 60.0)]
        duration: f64,
        /// Tick rate (Hz): 100 is real time; faster runs the virtual subject's time scale.
        #[arg(long, default_value_t = 100.0)]
        rate: f64,
        /// Directory for the .hgrm files and the recordings.
        #[arg(long, default_value = "bench-out")]
        out: PathBuf,
        /// Real-time setup (SCHED_FIFO, mlockall) in both runs; reported when not permitted.
        #[arg(long)]
        rt: bool,
        /// A CPU hog on every core during both runs.
        #[arg(long)]
        stress: bool,
        /// How every process waits for its next message, in both runs: block on the event, or
        /// poll for `rt.spin_us` (200 us) first.
        #[arg(long, value_enum, default_value_t = WakeMode::Event)]
        wake: WakeMode,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Closed-loop evaluation of assist-as-needed on the virtual subject: calibration, then
    /// --minutes of the [assist] exercise, once with fatigue management and once with a fixed
    /// FES share, on the same subject and seed. Runs in seconds (no IPC, no wall clock).
    Assist {
        /// Session config (its [subject], [protocol], [estimator], [safety] and [assist]).
        #[arg(long, default_value = "config/assist.toml")]
        config: PathBuf,
        /// Minutes of exercise after calibration.
        #[arg(long, default_value_t = 10.0)]
        minutes: f64,
        /// Override the session seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Override subject.fatigue_factor (1 published, 5 moderate, 15 strong).
        #[arg(long)]
        fatigue_factor: Option<f64>,
        /// Directory for per-tick traces (managed.csv, fixed.csv).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// The serial link's round trip (a Hello out, its BoardInfo back) with the emulated board,
    /// and with the firmware under QEMU if given, beside a raw pty echo in the same run.
    Link {
        /// Round trips per row.
        #[arg(long, default_value_t = 2000)]
        pings: u64,
        /// qemu-system-arm (firmware/qemu/fetch.sh puts it in target/qemu/); needs --firmware.
        #[arg(long, requires = "firmware")]
        qemu: Option<PathBuf>,
        /// The firmware ELF (firmware/target/thumbv7em-none-eabihf/release/fes-firmware).
        #[arg(long, requires = "qemu")]
        firmware: Option<PathBuf>,
        /// Print the rows as JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// One long session under the launcher, sampled every --every seconds: each process's
    /// memory and descriptors, the namespace's IPC files, the recording's size; a verdict per
    /// resource (flat or growing), the messages lost, what was left behind. Exit status 1 if
    /// anything grew, the session failed or files were left.
    Soak {
        /// Wall-clock seconds of the session.
        #[arg(long, default_value_t = 3600.0)]
        duration: f64,
        /// Session seconds per wall second (the virtual subject only): 10 runs ten hours of
        /// session in an hour.
        #[arg(long, default_value_t = 10.0)]
        time_scale: f64,
        /// Seconds between samples.
        #[arg(long, default_value_t = 10.0)]
        every: f64,
        /// Session config.
        #[arg(long, default_value = "config/default.toml")]
        config: PathBuf,
        /// Directory for the recording, the summary and the session result.
        #[arg(long, default_value = "soak-out")]
        out: PathBuf,
    },
    /// One node of the baseline chain (started by `latency`).
    #[command(hide = true)]
    ChainNode {
        #[arg(long)]
        role: String,
        #[arg(long)]
        namespace: String,
        #[arg(long)]
        wall_tick_ns: u64,
        #[arg(long)]
        ticks: u64,
        #[arg(long)]
        rt: bool,
        #[arg(long, value_enum)]
        wake: WakeMode,
        #[arg(long)]
        out: PathBuf,
    },
}

/// Percentiles of one histogram (ns).
#[derive(Debug, Clone, Copy, Serialize)]
struct Pct {
    count: u64,
    p50: u64,
    p90: u64,
    p99: u64,
    p99_9: u64,
    p99_99: u64,
    max: u64,
}

fn histogram(values: impl IntoIterator<Item = u64>) -> Histogram<u64> {
    let mut h = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).expect("static bounds");
    for v in values {
        h.saturating_record(v.max(1));
    }
    h
}

fn pct(h: &Histogram<u64>) -> Pct {
    let q = |x| {
        if h.is_empty() {
            0
        } else {
            h.value_at_quantile(x)
        }
    };
    Pct {
        count: h.len(),
        p50: q(0.5),
        p90: q(0.9),
        p99: q(0.99),
        p99_9: q(0.999),
        p99_99: q(0.9999),
        max: h.max(),
    }
}

fn write_hgrm(path: &Path, h: &Histogram<u64>) -> anyhow::Result<()> {
    std::fs::write(path, percentile_distribution(h))
        .with_context(|| format!("write {}", path.display()))
}

/// Busy threads on every core until dropped.
struct Stress {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Stress {
    fn start() -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let n = std::thread::available_parallelism().map_or(1, |n| n.get());
        let threads = (0..n)
            .map(|_| {
                let stop = Arc::clone(&stop);
                std::thread::spawn(move || {
                    let mut x = 1u64;
                    while !stop.load(Ordering::Relaxed) {
                        x = std::hint::black_box(
                            x.wrapping_mul(6364136223846793005).wrapping_add(1),
                        );
                    }
                })
            })
            .collect();
        Self { stop, threads }
    }
}

impl Drop for Stress {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// A child process killed by PID if still running when dropped.
struct Node(Child);

impl Drop for Node {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

fn terminate(node: &mut Node) -> anyhow::Result<()> {
    if let Some(pid) = rustix::process::Pid::from_raw(node.0.id() as i32) {
        let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
    }
    let st = node.0.wait()?;
    anyhow::ensure!(st.success(), "a baseline node failed: {st}");
    Ok(())
}

struct Baseline {
    e2e: Histogram<u64>,
    hop_b: Histogram<u64>,
    hop_c: Histogram<u64>,
    misses: u64,
    ticks: u64,
    cpu_pct: [f64; 3],
}

fn run_baseline(
    ns: &Scratch,
    out: &Path,
    wall_tick_ns: u64,
    ticks: u64,
    rt: bool,
    wake: WakeMode,
) -> anyhow::Result<Baseline> {
    let me = std::env::current_exe()?;
    let ipc = Ipc::open_trusting(
        "bench",
        &ns.name,
        fes_runtime::trust::Trust::own_children().any_binary(),
    )?;
    let statuses = ipc.polled_subscriber::<Status>()?;
    let mut nodes = Vec::new();
    for (role, process) in [
        ("c", Process::Controller),
        ("b", Process::Estimator),
        ("a", Process::Acquisition),
    ] {
        let mut cmd = Command::new(&me);
        cmd.args(["chain-node", "--role", role, "--namespace", &ns.name]);
        cmd.args([
            "--wall-tick-ns",
            &wall_tick_ns.to_string(),
            "--ticks",
            &ticks.to_string(),
        ]);
        cmd.args(["--out", out.to_str().context("out path is not UTF-8")?]);
        cmd.args(["--wake", &wake.to_string()]);
        cmd.env(SUPERVISOR_ENV, std::process::id().to_string());
        if rt {
            cmd.arg("--rt");
        }
        nodes.push(Node(cmd.spawn().context("start a baseline node")?));
        let start = Instant::now();
        'ready: loop {
            while let Some(st) = statuses.try_recv()? {
                if st.process == process as u32 && st.flags & status_flags::READY != 0 {
                    break 'ready;
                }
            }
            if start.elapsed() > Duration::from_secs(10) {
                bail!("baseline node {role} did not start");
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    let a = nodes.pop().unwrap();
    let mut a = a;
    let bar = progress::Timed::stderr(
        format!(
            "baseline: {ticks} ticks at {:.0} Hz",
            1e9 / wall_tick_ns.max(1) as f64
        ),
        ticks as f64 * wall_tick_ns as f64 * 1e-9,
    );
    let st = bar.wait(&mut a.0)?;
    drop(bar);
    anyhow::ensure!(st.success(), "baseline node a failed: {st}");
    for n in nodes.iter_mut().rev() {
        terminate(n)?;
    }
    let (ra, rb, rc) = (
        chain::load(out, "a")?,
        chain::load(out, "b")?,
        chain::load(out, "c")?,
    );
    let cpu = |r: &chain::NodeResult| 100.0 * r.cpu_ns as f64 / r.uptime_ns.max(1) as f64;
    Ok(Baseline {
        cpu_pct: [cpu(&ra), cpu(&rb), cpu(&rc)],
        e2e: histogram(ra.latencies_ns),
        hop_b: histogram(rb.latencies_ns),
        hop_c: histogram(rc.latencies_ns),
        misses: ra.misses,
        ticks: ra.ticks,
    })
}

struct PipelineRun {
    e2e: Histogram<u64>,
    sample_to_estimate: Histogram<u64>,
    estimate_to_command: Histogram<u64>,
    misses: u64,
    late_wakeups: u64,
    ticks: u64,
    jitter: fes_runtime::latency::Percentiles,
    cpu_pct: Vec<(String, f64)>,
    sched_fifo: Vec<(String, bool)>,
}

fn run_pipeline(
    ns: &Scratch,
    out: &Path,
    rate: f64,
    duration: f64,
    rt: bool,
    wake: WakeMode,
) -> anyhow::Result<PipelineRun> {
    let config = out.join("bench.toml");
    std::fs::write(
        &config,
        format!(
            "[device]\ntime_scale = {}\n\n[rt]\nenabled = {rt}\nwake = \"{wake}\"\n",
            rate / 100.0
        ),
    )?;
    let me = std::env::current_exe()?;
    let launch = me
        .parent()
        .context("fes-bench has no directory")?
        .join("fes-launch");
    let mut session = Command::new(&launch)
        .args([
            "--config",
            config.to_str().unwrap(),
            "--namespace",
            &ns.name,
            "--duration",
            &duration.to_string(),
        ])
        .args(["--out", out.to_str().unwrap(), "--log-level", "warn"])
        // The session stops if the benchmark dies (PR_SET_PDEATHSIG in the launcher).
        .env(SUPERVISOR_ENV, std::process::id().to_string())
        .stdout(std::process::Stdio::null())
        .spawn()
        .with_context(|| format!("run {}", launch.display()))?;
    let bar = progress::Timed::stderr(format!("pipeline: {duration} s at {rate} Hz"), duration);
    let st = bar.wait(&mut session)?;
    drop(bar);
    anyhow::ensure!(st.success(), "the pipeline run failed: {st}");
    let mcap = std::fs::read_dir(out)?
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .context("the pipeline run left no recording")?;
    let rec = SessionLog::read(&mcap)?;
    let final_of = |p: Process| rec.final_status(p);
    let acq = final_of(Process::Acquisition).context("no final status from acquisition")?;
    let hops = HopHistograms::from_log(&rec);
    Ok(PipelineRun {
        e2e: hops.end_to_end,
        sample_to_estimate: hops.sample_to_estimate,
        estimate_to_command: hops.estimate_to_command,
        misses: acq.deadline_misses,
        late_wakeups: acq.late_wakeups,
        ticks: acq.ticks,
        jitter: fes_runtime::latency::Percentiles::from_status(
            acq,
            fes_runtime::latency::Hop::TickJitter,
        ),
        cpu_pct: Process::ALL
            .iter()
            .filter_map(|p| {
                final_of(*p).map(|s| {
                    (
                        p.name().to_string(),
                        100.0 * s.cpu_ns as f64 / s.uptime_ns.max(1) as f64,
                    )
                })
            })
            .collect(),
        sched_fifo: Process::ALL
            .iter()
            .filter_map(|p| {
                final_of(*p).map(|s| (p.name().to_string(), s.flags & status_flags::RT_SCHED != 0))
            })
            .collect(),
    })
}

/// Every histogram of a latency run as `<name>.hgrm` in `run_dir`.
fn write_histograms(run_dir: &Path, base: &Baseline, pipe: &PipelineRun) -> anyhow::Result<()> {
    for (name, h) in [
        ("baseline_e2e", &base.e2e),
        ("baseline_hop_ab", &base.hop_b),
        ("baseline_hop_bc", &base.hop_c),
        ("pipeline_e2e", &pipe.e2e),
        ("pipeline_sample_to_estimate", &pipe.sample_to_estimate),
        ("pipeline_estimate_to_command", &pipe.estimate_to_command),
    ] {
        write_hgrm(&run_dir.join(format!("{name}.hgrm")), h)?;
    }
    Ok(())
}

impl Report {
    fn new(
        rate_hz: f64,
        duration_s: f64,
        rt: bool,
        stress: bool,
        wake: WakeMode,
        base: &Baseline,
        pipe: &PipelineRun,
    ) -> Self {
        let (e2e, bl) = (pct(&pipe.e2e), pct(&base.e2e));
        Self {
            rate_hz,
            duration_s,
            rt,
            stress,
            wake,
            ticks: pipe.ticks,
            deadline_misses: pipe.misses,
            late_wakeups: pipe.late_wakeups,
            baseline_ticks: base.ticks,
            baseline_deadline_misses: base.misses,
            e2e_ns: e2e,
            baseline_ns: bl,
            sample_to_estimate_ns: pct(&pipe.sample_to_estimate),
            estimate_to_command_ns: pct(&pipe.estimate_to_command),
            baseline_hop_ab_ns: pct(&base.hop_b),
            baseline_hop_bc_ns: pct(&base.hop_c),
            tick_jitter_p50_ns: pipe.jitter.p50,
            tick_jitter_p999_ns: pipe.jitter.p999,
            tick_jitter_max_ns: pipe.jitter.max,
            ratio_p99_9: e2e.p99_9 as f64 / bl.p99_9.max(1) as f64,
            cpu_pct: pipe.cpu_pct.clone(),
            baseline_cpu_pct: base.cpu_pct,
            sched_fifo: pipe.sched_fifo.clone(),
        }
    }
}

#[derive(Debug, Serialize)]
struct Report {
    rate_hz: f64,
    duration_s: f64,
    rt: bool,
    stress: bool,
    wake: WakeMode,
    ticks: u64,
    deadline_misses: u64,
    late_wakeups: u64,
    baseline_ticks: u64,
    baseline_deadline_misses: u64,
    e2e_ns: Pct,
    baseline_ns: Pct,
    sample_to_estimate_ns: Pct,
    estimate_to_command_ns: Pct,
    baseline_hop_ab_ns: Pct,
    baseline_hop_bc_ns: Pct,
    tick_jitter_p50_ns: u64,
    tick_jitter_p999_ns: u64,
    tick_jitter_max_ns: u64,
    ratio_p99_9: f64,
    cpu_pct: Vec<(String, f64)>,
    baseline_cpu_pct: [f64; 3],
    /// Whether each pipeline process got SCHED_FIFO (with --rt; false without the privilege).
    sched_fifo: Vec<(String, bool)>,
}

fn latency(
    duration: f64,
    rate: f64,
    out: &Path,
    rt: bool,
    stress: bool,
    wake: WakeMode,
    json: bool,
) -> anyhow::Result<()> {
    anyhow::ensure!(
        duration > 0.0 && rate > 0.0 && rate <= 10_000.0,
        "--duration and --rate must be positive (rate at most 10 kHz)"
    );
    let wall_tick_ns = (TICK_NS as f64 * 100.0 / rate) as u64;
    let ticks = (duration * rate) as u64;
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)?
        .as_secs();
    let run_dir = out.join(format!(
        "{stamp}-{rate}hz{}{}-{wake}",
        if rt { "-rt" } else { "" },
        if stress { "-stress" } else { "" }
    ));
    let (bdir, pdir) = (run_dir.join("baseline"), run_dir.join("pipeline"));
    std::fs::create_dir_all(&bdir)?;
    std::fs::create_dir_all(&pdir)?;
    let _stress = stress.then(Stress::start);

    eprintln!("baseline chain: {ticks} ticks at {rate} Hz ...");
    let bns = Scratch::new("benchb");
    let base = run_baseline(&bns, &bdir, wall_tick_ns, ticks, rt, wake)?;
    eprintln!("pipeline: {duration} s at {rate} Hz ...");
    let pns = Scratch::new("benchp");
    let pipe = run_pipeline(&pns, &pdir, rate, duration, rt, wake)?;

    write_histograms(&run_dir, &base, &pipe)?;
    let title = format!(
        "Latency by percentile, {rate} Hz, {duration} s, rt {rt}, stress {stress}, wake {wake}"
    );
    let figure = figures::latency_figure(
        title,
        &[
            ("pipeline end-to-end", &pipe.e2e),
            ("baseline end-to-end", &base.e2e),
            ("pipeline sample -> estimate", &pipe.sample_to_estimate),
            ("pipeline estimate -> command", &pipe.estimate_to_command),
        ],
    );
    figures::write(&figure, &run_dir.join("percentiles"))?;
    let report = Report::new(rate, duration, rt, stress, wake, &base, &pipe);
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_table(&report, &run_dir);
    }
    Ok(())
}

fn print_table(r: &Report, dir: &Path) {
    println!(
        "\n{} Hz, {} s each, rt {}, stress {}, wake {}",
        r.rate_hz, r.duration_s, r.rt, r.stress, r.wake
    );
    println!(
        "{:<30} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "(us)", "n", "p50", "p90", "p99", "p99.9", "p99.99", "max"
    );
    let row = |name: &str, p: &Pct| {
        let us = |v: u64| v as f64 / 1000.0;
        println!(
            "{name:<30} {:>8} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
            p.count,
            us(p.p50),
            us(p.p90),
            us(p.p99),
            us(p.p99_9),
            us(p.p99_99),
            us(p.max)
        );
    };
    row("baseline A->B", &r.baseline_hop_ab_ns);
    row("baseline B->C", &r.baseline_hop_bc_ns);
    row("baseline end-to-end", &r.baseline_ns);
    row("pipeline sample->estimate", &r.sample_to_estimate_ns);
    row("pipeline estimate->command", &r.estimate_to_command_ns);
    row("pipeline end-to-end", &r.e2e_ns);
    println!("ratio p99.9 pipeline/baseline  {:.2}", r.ratio_p99_9);
    println!(
        "deadline misses                pipeline {} of {} ticks ({} late wake-ups), baseline {} of {}",
        r.deadline_misses, r.ticks, r.late_wakeups, r.baseline_deadline_misses, r.baseline_ticks
    );
    println!(
        "tick jitter (pipeline)         p50 {:.1} us, p99.9 {:.1} us, max {:.1} us",
        r.tick_jitter_p50_ns as f64 / 1e3,
        r.tick_jitter_p999_ns as f64 / 1e3,
        r.tick_jitter_max_ns as f64 / 1e3
    );
    let cpu: Vec<String> = r
        .cpu_pct
        .iter()
        .map(|(n, c)| format!("{n} {c:.2}%"))
        .collect();
    println!(
        "CPU (of one core)              pipeline: {}",
        cpu.join(", ")
    );
    println!(
        "                               baseline: a {:.2}%, b {:.2}%, c {:.2}%",
        r.baseline_cpu_pct[0], r.baseline_cpu_pct[1], r.baseline_cpu_pct[2]
    );
    let sched: Vec<String> = r
        .sched_fifo
        .iter()
        .map(|(n, fifo)| format!("{n} {}", if *fifo { "SCHED_FIFO" } else { "normal" }))
        .collect();
    println!("scheduling (pipeline)          {}", sched.join(", "));
    if r.rt && r.sched_fifo.iter().any(|(_, f)| !f) {
        println!(
            "                               --rt was asked but not permitted: see the README (CAP_SYS_NICE, ulimit -r)"
        );
    }
    println!("histograms                     {}", dir.display());
}

fn assist_evaluation(
    config: &Path,
    minutes: f64,
    seed: Option<u64>,
    fatigue_factor: Option<f64>,
    out: Option<&Path>,
    json: bool,
) -> anyhow::Result<()> {
    if !(minutes.is_finite() && minutes > 0.0) {
        bail!("--minutes must be > 0");
    }
    let mut cfg = fes_shared::Config::load(config)?;
    if let Some(seed) = seed {
        cfg.session.seed = seed;
    }
    if let Some(f) = fatigue_factor {
        cfg.subject.fatigue_factor = f;
    }
    let e = assist::evaluate(&cfg, minutes * 60.0, out)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&e)?);
    } else {
        print!("{}", assist::table(&e));
        if let Some(dir) = out {
            println!("per-tick traces in {}", dir.display());
        }
    }
    Ok(())
}

fn link_benchmark(pings: u64, qemu: Option<(&Path, &Path)>, json: bool) -> anyhow::Result<()> {
    let rows = link::run(pings, &link::own_dir()?, qemu)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        print!("{}", link::table(&rows));
    }
    Ok(())
}

fn soak_benchmark(
    config: &Path,
    duration: f64,
    time_scale: f64,
    every: f64,
    out: &Path,
) -> anyhow::Result<()> {
    let soak = soak::run(config, duration, time_scale, every, out, &link::own_dir()?)?;
    print!("{}", soak.report());
    if !soak.ok() {
        bail!("the soak found growth, a failed session or files left behind");
    }
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Some(code) = args.docs.run::<Args>() {
        return code;
    }
    let Some(command) = args.command else {
        return fes_about::missing_subcommand::<Args>();
    };
    let result = match command {
        Cmd::Latency {
            duration,
            rate,
            out,
            rt,
            stress,
            wake,
            json,
        } => latency(duration, rate, &out, rt, stress, wake, json),
        Cmd::Assist {
            config,
            minutes,
            seed,
            fatigue_factor,
            out,
            json,
        } => assist_evaluation(&config, minutes, seed, fatigue_factor, out.as_deref(), json),
        Cmd::Link {
            pings,
            qemu,
            firmware,
            json,
        } => link_benchmark(pings, qemu.as_deref().zip(firmware.as_deref()), json),
        Cmd::Soak {
            duration,
            time_scale,
            every,
            config,
            out,
        } => soak_benchmark(&config, duration, time_scale, every, &out),
        Cmd::ChainNode {
            role,
            namespace,
            wall_tick_ns,
            ticks,
            rt,
            wake,
            out,
        } => chain::run_node(&role, &namespace, wall_tick_ns, ticks, rt, wake, &out),
    };
    fes_runtime::cli::exit_code("fes-bench", result)
}
