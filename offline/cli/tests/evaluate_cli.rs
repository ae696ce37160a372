//! The `fes-offline` binary end to end: `simulate` writes a CSV that `evaluate` reads back (the
//! csv crate's reader on the simulator's writer), and with stderr not a terminal the progress
//! bar draws nothing: stderr stays empty and stdout holds the one JSON object it always held.

mod common;

use std::process::{Command, Stdio};

#[test]
fn simulate_then_evaluate_prints_only_the_json_when_stderr_is_a_pipe() {
    let dir = common::TempDir::new("cli");
    let csv = common::simulate(&dir.0, "mild", 3);

    let eval = Command::new(env!("CARGO_BIN_EXE_fes-offline"))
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
