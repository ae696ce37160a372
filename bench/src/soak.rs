//! `fes-bench soak`: one long session under the launcher, sampled every `--every` seconds:
//! each process's resident memory and open descriptors, the namespace's shared-memory and IPC
//! files, the recording's size. Prints the table and a verdict per resource (flat or growing),
//! the messages lost (from the session's `<session>.json`) and what was left behind at the end.
//!
//! A verdict compares the last third of the samples with the first third after the first
//! sample (start-up allocations are not a leak): growing means more than 5 % and more than
//! 1 MiB for memory, any increase for descriptors and files.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};

use fes_runtime::scratch::Scratch;
use fes_runtime::shutdown::SUPERVISOR_ENV;
use fes_shared::config::Config;

const PROCESSES: [&str; 4] = [
    "fes-acquisition",
    "fes-estimator",
    "fes-controller",
    "fes-recorder",
];

/// One sample of every resource.
#[derive(Debug, Clone)]
struct Row {
    t_s: f64,
    /// Per process of [`PROCESSES`]: (RSS KiB, open descriptors); None if not running.
    procs: Vec<Option<(u64, u64)>>,
    ipc_files: usize,
    recording_bytes: u64,
}

pub struct Soak {
    rows: Vec<Row>,
    leftovers: Vec<PathBuf>,
    result: Option<serde_json::Value>,
    launcher_ok: bool,
}

/// Runs the session and samples it.
pub fn run(
    config: &Path,
    duration_s: f64,
    time_scale: f64,
    every_s: f64,
    out: &Path,
    bin_dir: &Path,
) -> anyhow::Result<Soak> {
    if !(duration_s.is_finite() && duration_s > 0.0 && every_s.is_finite() && every_s > 0.0) {
        bail!("--duration and --every must be positive seconds");
    }
    let mut cfg = Config::load(config)?;
    cfg.device.time_scale = time_scale;
    let ns = Scratch::new("soak");
    cfg.session.namespace = ns.name.clone();
    cfg.validate()?;
    std::fs::create_dir_all(out).with_context(|| format!("create {}", out.display()))?;
    let soak_config = ns.dir.join("soak.toml");
    std::fs::write(&soak_config, cfg.to_toml())?;
    let mut launch = Launched(
        Command::new(bin_dir.join("fes-launch"))
            .arg("--config")
            .arg(&soak_config)
            .args(["--duration", &duration_s.to_string(), "--out"])
            .arg(out)
            .env(SUPERVISOR_ENV, std::process::id().to_string())
            .stdout(Stdio::null())
            .spawn()
            .context("start fes-launch")?,
    );
    let start = Instant::now();
    let bar = fes_about::progress::Timed::stderr(
        format!("soak: {duration_s} s, time scale {time_scale}"),
        duration_s,
    );
    let mut rows = Vec::new();
    let mut next = start;
    let status = loop {
        bar.tick();
        if let Some(st) = launch.0.try_wait()? {
            break st;
        }
        if Instant::now() >= next {
            rows.push(sample(launch.0.id(), &ns, out, start));
            next += Duration::from_secs_f64(every_s);
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let result = newest_result(out);
    Ok(Soak {
        rows,
        leftovers: ns.leftover_files(),
        result,
        launcher_ok: status.success(),
    })
}

struct Launched(Child);

impl Drop for Launched {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

fn sample(launcher: u32, ns: &Scratch, out: &Path, start: Instant) -> Row {
    let children = children(launcher);
    let procs = PROCESSES
        .iter()
        .map(|name| {
            let pid = children
                .iter()
                .find(|(_, comm)| comm == &name[..name.len().min(15)])?
                .0;
            let rss = std::fs::read_to_string(format!("/proc/{pid}/status"))
                .ok()?
                .lines()
                .find_map(|l| l.strip_prefix("VmRSS:"))?
                .split_whitespace()
                .next()?
                .parse()
                .ok()?;
            let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count() as u64;
            Some((rss, fds))
        })
        .collect();
    Row {
        t_s: start.elapsed().as_secs_f64(),
        procs,
        ipc_files: ns.leftover_files().len(),
        recording_bytes: newest(out, "mcap")
            .and_then(|p| std::fs::metadata(p).ok())
            .map_or(0, |m| m.len()),
    }
}

/// (pid, comm) of every child of `pid`.
fn children(pid: u32) -> Vec<(u32, String)> {
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return Vec::new();
    };
    tasks
        .flatten()
        .filter_map(|t| std::fs::read_to_string(t.path().join("children")).ok())
        .flat_map(|c| {
            c.split_whitespace()
                .filter_map(|p| p.parse::<u32>().ok())
                .collect::<Vec<_>>()
        })
        .filter_map(|p| {
            let comm = std::fs::read_to_string(format!("/proc/{p}/comm")).ok()?;
            Some((p, comm.trim().to_string()))
        })
        .collect()
}

fn newest(dir: &Path, ext: &str) -> Option<PathBuf> {
    std::fs::read_dir(dir)
        .ok()?
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == ext))
        .max_by_key(|e| e.metadata().and_then(|m| m.modified()).ok())
        .map(|e| e.path())
}

fn newest_result(out: &Path) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(newest(out, "json")?).ok()?;
    serde_json::from_str(&text).ok()
}

/// Flat or growing, comparing the last third of `v` with the first third after `v[0]`.
fn verdict(v: &[u64], tolerance: impl Fn(u64) -> u64) -> &'static str {
    let v = v.get(1..).unwrap_or(&[]);
    if v.len() < 3 {
        return "too short to tell";
    }
    let third = v.len() / 3;
    let mean = |s: &[u64]| s.iter().sum::<u64>() / s.len() as u64;
    let (early, late) = (mean(&v[..third]), mean(&v[v.len() - third..]));
    if late > early + tolerance(early) {
        "GROWING"
    } else {
        "flat"
    }
}

impl Soak {
    /// The table, the verdicts, the losses, what was left behind.
    pub fn report(&self) -> String {
        let mut s = format!("{:>7}", "t s");
        for p in PROCESSES {
            let short = p.trim_start_matches("fes-");
            s += &format!(" {:>12} {:>4}", format!("{short} MiB"), "fds");
        }
        s += &format!(" {:>9} {:>13}\n", "ipc files", "recording MiB");
        for r in &self.rows {
            s += &format!("{:>7.0}", r.t_s);
            for p in &r.procs {
                match p {
                    Some((rss, fds)) => s += &format!(" {:>12.1} {fds:>4}", *rss as f64 / 1024.0),
                    None => s += &format!(" {:>12} {:>4}", "-", "-"),
                }
            }
            s += &format!(
                " {:>9} {:>13.2}\n",
                r.ipc_files,
                r.recording_bytes as f64 / 1048576.0
            );
        }
        // Only rows where every process ran (start-up and shutdown are not steady state).
        let steady: Vec<&Row> = self
            .rows
            .iter()
            .filter(|r| r.procs.iter().all(Option::is_some))
            .collect();
        for (i, p) in PROCESSES.iter().enumerate() {
            let rss: Vec<u64> = steady.iter().map(|r| r.procs[i].unwrap().0).collect();
            let fds: Vec<u64> = steady.iter().map(|r| r.procs[i].unwrap().1).collect();
            s += &format!(
                "{p:<16} memory {}, descriptors {}\n",
                verdict(&rss, |early| (early / 20).max(1024)),
                verdict(&fds, |_| 0)
            );
        }
        let files: Vec<u64> = steady.iter().map(|r| r.ipc_files as u64).collect();
        s += &format!("ipc files        {}\n", verdict(&files, |_| 0));
        match &self.result {
            Some(r) => {
                let lost = |name: &str| {
                    r["processes"]
                        .as_array()
                        .and_then(|ps| ps.iter().find(|p| p["name"] == name))
                        .and_then(|p| p["final_status"]["dropped"].as_u64())
                };
                s += &format!(
                    "session          {} ({}); messages missing at the recorder {}, samples missed by the estimator {}\n",
                    r["result"].as_str().unwrap_or("?"),
                    r["recording"].as_str().unwrap_or("?"),
                    lost("recorder").map_or("?".into(), |n| n.to_string()),
                    lost("estimator").map_or("?".into(), |n| n.to_string()),
                );
            }
            None => s += "session          no session result was written\n",
        }
        s += &format!(
            "left behind      {} iceoryx2 file(s){}\n",
            self.leftovers.len(),
            if self.leftovers.is_empty() {
                String::new()
            } else {
                format!(": {:?}", self.leftovers)
            }
        );
        s
    }

    /// The session ended ok, nothing grew and nothing was left behind.
    pub fn ok(&self) -> bool {
        self.launcher_ok && self.leftovers.is_empty() && !self.report().contains("GROWING")
    }
}

#[cfg(test)]
mod tests {
    use super::verdict;

    #[test]
    fn a_verdict_ignores_start_up_and_sees_steady_growth() {
        let tol = |e: u64| (e / 20).max(1024);
        // A big first sample (start-up) and then flat: flat.
        assert_eq!(
            verdict(&[100, 9000, 9010, 9000, 9020, 9010, 9000], tol),
            "flat"
        );
        // 2 MiB more by the end: growing.
        let growing: Vec<u64> = (0..10).map(|i| 9000 + i * 300).collect();
        assert_eq!(verdict(&growing, tol), "GROWING");
        assert_eq!(verdict(&[5, 5, 5, 6, 6, 6, 6], |_| 0), "GROWING");
    }
}
