//! Logging setup shared by the binaries: human-readable lines on stderr, each tagged with the
//! process, in colour only on a terminal.
//!
//! Nothing on the 100 Hz path logs at info level; per-tick events are counted and reported in
//! `Status` instead.
//!
//! No thread ever waits for stderr: lines go through a bounded queue to a writer thread
//! (tracing-appender's non-blocking writer), and when the reader of stderr does not keep up
//! (a pipe that nobody reads fills at 64 KiB) the lines that do not fit are dropped and
//! counted ([`dropped_lines`], reported in every `Status`). A real-time loop that logs a
//! warning therefore costs a queue push, never a blocked write.

use std::io::IsTerminal;
use std::sync::OnceLock;

use tracing::span::EnteredSpan;
use tracing_appender::non_blocking::{ErrorCounter, NonBlockingBuilder, WorkerGuard};
use tracing_subscriber::EnvFilter;

/// Lines the queue holds before it drops: a few seconds of the busiest warnings, a bounded
/// amount of memory (the processes lock theirs).
pub const LOG_QUEUE_LINES: usize = 1024;

static DROPPED: OnceLock<ErrorCounter> = OnceLock::new();

/// Log lines dropped so far because the queue to stderr was full (0 before [`init`]).
pub fn dropped_lines() -> u64 {
    DROPPED.get().map_or(0, |c| c.dropped_lines() as u64)
}

/// Keeps logging alive: the process's span and the writer thread, which gets up to a second
/// at drop to write what is queued (and gives up on a stderr that never drains).
#[derive(Debug)]
pub struct LogGuard {
    _span: EnteredSpan,
    _writer: WorkerGuard,
}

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

/// The writer every process logs through: a queue of [`LOG_QUEUE_LINES`] to a thread that
/// writes to `out`, dropping (and counting) what does not fit.
fn non_blocking<W: std::io::Write + Send + 'static>(
    out: W,
) -> (tracing_appender::non_blocking::NonBlocking, WorkerGuard) {
    NonBlockingBuilder::default()
        .lossy(true)
        .buffered_lines_limit(LOG_QUEUE_LINES)
        .thread_name("log-writer")
        .finish(out)
}

/// Initialises logging with [`filter`]. Keep the returned guard alive for the whole process:
/// every line is tagged with `process` (acquisition, estimator, controller, recorder, liveview
/// or launcher) through it.
pub fn init(level: Option<&str>, process: &'static str) -> Result<LogGuard, String> {
    let filter = filter(level)?;
    let (writer, worker) = non_blocking(std::io::stderr());
    let _ = DROPPED.set(writer.error_counter());
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(writer)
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
    Ok(LogGuard {
        _span: span.entered(),
        _writer: worker,
    })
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

    /// A stderr that never takes a byte (a pipe nobody reads): the thread that logs goes on at
    /// once, the lines that do not fit are counted, none waits.
    #[test]
    fn a_log_that_never_drains_costs_the_logging_thread_nothing_and_counts_what_it_drops() {
        struct Stuck(std::sync::mpsc::Receiver<()>);
        impl std::io::Write for Stuck {
            fn write(&mut self, _: &[u8]) -> std::io::Result<usize> {
                // Blocks until the test ends (the sender is dropped).
                let _ = self.0.recv();
                Err(std::io::ErrorKind::BrokenPipe.into())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let (release, stuck) = std::sync::mpsc::channel();
        let (writer, guard) = non_blocking(Stuck(stuck));
        let counter = writer.error_counter();
        let subscriber = tracing_subscriber::fmt().with_writer(writer).finish();
        let lines = 3 * LOG_QUEUE_LINES;
        let started = std::time::Instant::now();
        tracing::subscriber::with_default(subscriber, || {
            for i in 0..lines {
                tracing::warn!("line {i}");
            }
        });
        let elapsed = started.elapsed();
        let dropped = counter.dropped_lines();
        // The writer holds one line in its blocked write, the queue LOG_QUEUE_LINES more.
        assert!(
            dropped >= lines - LOG_QUEUE_LINES - 1 && dropped < lines,
            "{dropped} of {lines} lines dropped"
        );
        // A hang guard, not a timing claim: a blocking writer would never have returned.
        assert!(elapsed < std::time::Duration::from_secs(30));
        drop(release);
        drop(guard);
    }

    #[test]
    fn a_bad_filter_is_an_error_that_names_where_it_came_from() {
        let e = filter(Some("fes_estimator=loud")).unwrap_err();
        assert!(e.starts_with("--log-level 'fes_estimator=loud'"), "{e}");
        assert!(filter(Some("info,fes_estimator=debug")).is_ok());
    }
}
