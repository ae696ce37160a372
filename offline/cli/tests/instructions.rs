//! What the paper's particle filter costs, in instructions: at most 150 per particle per step at
//! N = 50 (issue 15), counted by callgrind on the 358 s strong trial as docs/estimation.md does.
//!
//! Instructions, not seconds: the machines that run this are shared and their wall times swing
//! by several times from hour to hour, while callgrind's count for the same binary and input is
//! the same whatever else runs. The difference between two runs of the filter and one is one run
//! of the filter alone (reading the trial and the calibration cancel).
//!
//! Needs valgrind and an x86-64 processor with AVX2 (the 150 is the AVX2 build's goal; the
//! baseline build takes more). Without them the test prints a line starting `SKIPPED` and says
//! why; but with `FES_REQUIRE_VALGRIND` set (CI sets it where valgrind exists) a missing valgrind
//! fails it.

mod common;

use std::path::Path;
use std::process::{Child, Command, Stdio};

/// The goal, instructions per particle per step.
const GOAL: f64 = 150.0;
/// The filter's particles in the default config (what the goal is stated for).
const PARTICLES: f64 = 50.0;

/// A child that is killed if the test fails before waiting for it.
struct Running(Option<Child>);

impl Running {
    fn wait(mut self) -> std::process::Output {
        self.0.take().unwrap().wait_with_output().unwrap()
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        if let Some(child) = self.0.as_mut() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Why the count cannot be taken here, if it cannot.
fn cannot_count() -> Option<&'static str> {
    let valgrind = Command::new("valgrind")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !valgrind {
        assert!(
            std::env::var_os("FES_REQUIRE_VALGRIND").is_none(),
            "FES_REQUIRE_VALGRIND is set but valgrind does not run"
        );
        return Some("valgrind is not installed");
    }
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        return None;
    }
    Some("the goal is for the AVX2 build and this processor has no AVX2")
}

/// `fes-offline evaluate` of `csv` with `runs` runs of the paper filter on one thread, under
/// callgrind, writing its counts to `out`.
fn evaluate_under_callgrind(csv: &Path, runs: u32, out: &Path) -> Running {
    let child = Command::new("valgrind")
        .arg("--tool=callgrind")
        .arg(format!("--callgrind-out-file={}", out.display()))
        .arg(env!("CARGO_BIN_EXE_fes-offline"))
        .args([
            "evaluate",
            "--kind",
            "paper",
            "--threads",
            "1",
            "--seed",
            "1",
        ])
        .args(["--runs", &runs.to_string(), "--json", "--input"])
        .arg(csv)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("valgrind starts");
    Running(Some(child))
}

/// The total instruction count of a callgrind output file (its `summary:` line).
fn instructions(out: &Path) -> u64 {
    let text = std::fs::read_to_string(out).unwrap();
    let line = text
        .lines()
        .find_map(|l| l.strip_prefix("summary:"))
        .unwrap_or_else(|| panic!("no summary line in {}", out.display()));
    line.trim().parse().unwrap()
}

#[test]
fn the_paper_filter_takes_at_most_150_instructions_per_particle_step() {
    if let Some(why) = cannot_count() {
        // Straight to stderr: the harness captures println!, and a skip must be seen.
        let _ = std::io::Write::write_fmt(
            &mut std::io::stderr(),
            format_args!("SKIPPED the instruction count of the particle filter: {why}\n"),
        );
        return;
    }
    let dir = common::TempDir::new("instructions");
    let csv = common::simulate(&dir.0, "strong", 1);

    // Both at once: they share the machine's two cores, and counts do not depend on that.
    let outs = [1, 2].map(|runs| dir.0.join(format!("callgrind.{runs}")));
    let children =
        [1, 2].map(|runs| evaluate_under_callgrind(&csv, runs, &outs[runs as usize - 1]));
    let mut samples = 0.0;
    for child in children {
        let out = child.wait();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        samples = json["samples"]
            .as_f64()
            .expect("the JSON names its samples");
    }
    let [one, two] = outs.map(|o| instructions(&o));
    let filter = two.checked_sub(one).expect("two runs cost more than one");
    let per = filter as f64 / (samples * PARTICLES);
    eprintln!(
        "particle filter: {per:.1} instructions per particle-step ({one} for one run, {two} for \
         two, {samples} steps, N = {PARTICLES})"
    );
    assert!(
        per <= GOAL,
        "{per:.1} instructions per particle-step, the goal is at most {GOAL}"
    );
    // A second run that never stepped the filter would pass the bound trivially.
    assert!(
        per > GOAL / 3.0,
        "{per:.1}: the second run did not run the filter"
    );
}
