//! Logging setup shared by the binaries: human-readable lines on stderr, each tagged with the
//! process, in colour only on a terminal.
//!
//! Nothing on the 100 Hz path logs at info level; per-tick events are counted and reported in
//! `Status` instead.

use std::io::IsTerminal;

use tracing::span::EnteredSpan;
use tracing_subscriber::EnvFilter;

/// The filter when neither `--log-level` nor `RUST_LOG` says otherwise.
pub const DEFAULT_FILTER: &str = "info";

/// What to log: `level` (`--log-level`: a level or a tracing filter) if given, else `RUST_LOG`
/// if set, else info: the command line beats the environment, as everywhere.
pub fn filter(level: Option<&str>) -> Result<EnvFilter, String> {
    let env = std::env::var(EnvFilter::DEFAULT_ENV).ok();
    let (directives, from) = choose(level, env.as_deref());
    EnvFilter::try_new(directives).map_err(|e| format!("{from} '{directives}': {e}"))
}

/// Which filter applies, and where it came from (for the error message).
fn choose<'a>(level: Option<&'a str>, env: Option<&'a str>) -> (&'a str, &'static str) {
    match (level, env) {
        (Some(l), _) => (l, "--log-level"),
        (None, Some(e)) if !e.trim().is_empty() => (e, "RUST_LOG"),
        _ => (DEFAULT_FILTER, "the default"),
    }
}

/// Initialises logging with [`filter`]. Keep the returned guard alive for the whole process:
/// every line is tagged with `process` (acquisition, estimator, controller, recorder, liveview
/// or launcher) through it.
pub fn init(level: Option<&str>, process: &'static str) -> Result<EnteredSpan, String> {
    tracing_subscriber::fmt()
        .with_env_filter(filter(level)?)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_command_line_beats_rust_log_which_beats_the_default() {
        assert_eq!(choose(Some("warn"), Some("debug")), ("warn", "--log-level"));
        assert_eq!(choose(None, Some("debug")), ("debug", "RUST_LOG"));
        assert_eq!(choose(None, Some(" ")), ("info", "the default"));
        assert_eq!(choose(None, None), ("info", "the default"));
    }

    #[test]
    fn a_bad_filter_is_an_error_that_names_where_it_came_from() {
        let e = filter(Some("fes_estimator=loud")).unwrap_err();
        assert!(e.starts_with("--log-level 'fes_estimator=loud'"), "{e}");
        assert!(filter(Some("info,fes_estimator=debug")).is_ok());
    }
}
