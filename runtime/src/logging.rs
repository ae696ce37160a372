//! Logging setup shared by the binaries: human-readable lines on stderr, each tagged with the
//! process, in colour only on a terminal.
//!
//! Nothing on the 100 Hz path logs at info level; per-tick events are counted and reported in
//! `Status` instead.

use std::io::IsTerminal;

use tracing::Level;
use tracing::span::EnteredSpan;

/// Initialises logging at `level` (`error`, `warn`, `info`, `debug`, `trace`). Keep the returned
/// guard alive for the whole process: every line is tagged with `process` (acquisition, estimator, controller, recorder,
/// liveview or launcher) through it.
pub fn init(level: &str, process: &'static str) -> Result<EnteredSpan, String> {
    let level: Level = level
        .parse()
        .map_err(|_| format!("unknown log level '{level}'"))?;
    tracing_subscriber::fmt()
        .with_max_level(level)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_target(false)
        .try_init()
        .map_err(|e| e.to_string())?;
    let span = match process {
        "acquisition" => tracing::info_span!("acquisition"),
        "estimator" => tracing::info_span!("estimator"),
        "controller" => tracing::info_span!("controller"),
        "recorder" => tracing::info_span!("recorder"),
        "liveview" => tracing::info_span!("liveview"),
        _ => tracing::info_span!("launcher"),
    };
    Ok(span.entered())
}
