//! What the `fes-offline` binary's tests share: a directory of their own and a simulated trial.

use std::path::{Path, PathBuf};
use std::process::Command;

/// A directory of this test's own, removed when the test ends.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(name: &str) -> Self {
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

/// `fes-offline simulate --preset preset --seed seed` into `dir/<preset>.csv`, its path.
pub fn simulate(dir: &Path, preset: &str, seed: u64) -> PathBuf {
    let csv = dir.join(format!("{preset}.csv"));
    let sim = Command::new(env!("CARGO_BIN_EXE_fes-offline"))
        .args([
            "simulate",
            "--preset",
            preset,
            "--seed",
            &seed.to_string(),
            "--out",
        ])
        .arg(&csv)
        .output()
        .unwrap();
    assert!(
        sim.status.success(),
        "{}",
        String::from_utf8_lossy(&sim.stderr)
    );
    csv
}
