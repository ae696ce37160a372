//! Logging setup shared by the binaries: human-readable lines on stderr, tagged with the process.
//!
//! Nothing on the 100 Hz path logs at info level; per-tick events are counted and reported in
//! `Status` instead.

use tracing::Level;

/// Initialises logging at `level` (`error`, `warn`, `info`, `debug`, `trace`).
pub fn init(level: &str) -> Result<(), String> {
    let level: Level = level
        .parse()
        .map_err(|_| format!("unknown log level '{level}'"))?;
    tracing_subscriber::fmt()
        .with_max_level(level)
        .with_writer(std::io::stderr)
        .with_target(true)
        .try_init()
        .map_err(|e| e.to_string())
}
