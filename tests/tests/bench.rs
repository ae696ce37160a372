//! The latency benchmark runs end to end and reports what the lab reads from it.

use std::process::Command;

use fes_tests::bin_dir;

#[test]
fn the_latency_benchmark_runs_both_chains_and_reports_json_and_histograms() {
    let _machine = fes_tests::exclusive();
    let out = std::env::temp_dir().join(format!("fes-bench-test-{}", std::process::id()));
    let run = Command::new(bin_dir().join("fes-bench"))
        .args([
            "latency",
            "--duration",
            "3",
            "--rate",
            "100",
            "--json",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .expect("run fes-bench");
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "fes-bench failed: {stderr}");
    let json: serde_json::Value =
        serde_json::from_slice(&run.stdout).expect("one JSON object on stdout");
    for key in ["e2e_ns", "baseline_ns"] {
        for p in ["p50", "p99", "p99_9", "max"] {
            assert!(
                json[key][p].as_u64().is_some_and(|v| v > 0),
                "{key}.{p} missing in {json}"
            );
        }
    }
    assert!(json["ratio_p99_9"].as_f64().is_some_and(|r| r > 0.0));
    assert!(json["ticks"].as_u64().is_some_and(|t| t >= 250), "{json}");
    assert!(json["deadline_misses"].as_u64().is_some());
    let hgrm: Vec<_> = walk(&out)
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "hgrm"))
        .collect();
    assert_eq!(hgrm.len(), 6, "{hgrm:?}");
    std::fs::remove_dir_all(&out).unwrap();
}

fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = vec![];
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}
