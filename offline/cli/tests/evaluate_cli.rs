//! The `fes-offline` binary end to end: `simulate` writes a CSV that `evaluate` reads back (the
//! csv crate's reader on the simulator's writer), and with stderr not a terminal the progress
//! bar draws nothing: stderr stays empty and stdout holds the one JSON object it always held.

use std::path::PathBuf;
use std::process::{Command, Stdio};

/// A directory of this test's own, removed when the test ends.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("fes-offline-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn simulate_then_evaluate_prints_only_the_json_when_stderr_is_a_pipe() {
    let dir = TempDir::new("cli");
    let csv = dir.0.join("mild.csv");
    let bin = env!("CARGO_BIN_EXE_fes-offline");
    let sim = Command::new(bin)
        .args(["simulate", "--preset", "mild", "--seed", "3", "--out"])
        .arg(&csv)
        .output()
        .unwrap();
    assert!(
        sim.status.success(),
        "{}",
        String::from_utf8_lossy(&sim.stderr)
    );

    let eval = Command::new(bin)
        .args([
            "evaluate",
            "--runs",
            "3",
            "--threads",
            "2",
            "--seed",
            "1",
            "--json",
        ])
        .arg("--input")
        .arg(&csv)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&eval.stderr);
    assert!(eval.status.success(), "{stderr}");
    assert!(stderr.is_empty(), "stderr is a pipe, yet: {stderr:?}");
    let stdout = String::from_utf8(eval.stdout).unwrap();
    assert_eq!(stdout.lines().count(), 1, "{stdout}");
    let json: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(json["runs"], 3, "{json}");
    assert!(
        json["samples"].as_u64().is_some_and(|n| n > 10_000),
        "{json}"
    );
    assert!(
        json["pf_rmse_nm"].as_f64().is_some_and(f64::is_finite),
        "{json}"
    );
}
