//! Progress bars of the long-running programs, on stderr and drawn only when stderr is a
//! terminal (indicatif's `ProgressDrawTarget::stderr` hides itself otherwise), so piped or
//! captured output, and `--json` on stdout, are as they were.
//!
//! - [`RunsProgress`]: `fes-offline evaluate`'s Monte Carlo runs done, runs per second and time
//!   left. It moves once per finished run, from the worker that finished it (an atomic add;
//!   drawing is rate-limited by indicatif to 20 per second), never inside a run: the runs, their
//!   seeds and their order of summation do not see it.
//! - [`Timed`]: the benchmarks that run for a set wall time (`fes-bench latency`, the baseline
//!   chain then the pipeline, --duration each; `soak`, an hour by default). The runs are timed,
//!   so time is their progress; the benchmark only polls its child every 100 ms and moves the
//!   bar then, and nothing reaches the measured processes. (`assist` and `link` finish in
//!   seconds and have none.)

use std::process::{Child, ExitStatus};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

const RUNS_TEMPLATE: &str =
    "{msg} [{elapsed_precise}] {wide_bar} {pos}/{len} runs, {per_sec}, {eta} left";

/// A bar over the Monte Carlo runs of one evaluation.
#[derive(Debug, Clone)]
pub struct RunsProgress {
    bar: ProgressBar,
}

impl RunsProgress {
    /// On stderr, hidden when stderr is not a terminal.
    pub fn stderr(message: &str) -> Self {
        Self::with_target(message, ProgressDrawTarget::stderr())
    }

    pub fn with_target(message: &str, target: ProgressDrawTarget) -> Self {
        let style = ProgressStyle::with_template(RUNS_TEMPLATE).expect("the template is valid");
        let bar = ProgressBar::with_draw_target(None, target)
            .with_style(style)
            .with_message(message.to_owned());
        Self { bar }
    }

    /// What `evaluate` calls as each run finishes: `total` runs in all (known only inside
    /// `evaluate`: the deterministic kinds run once).
    pub fn run_done(&self, _done: usize, total: usize) {
        // Runs finish on several threads, so their `done` counts can arrive out of order:
        // count the calls instead of setting the position.
        self.bar.set_length(total as u64);
        self.bar.inc(1);
    }

    /// Runs counted so far.
    pub fn position(&self) -> u64 {
        self.bar.position()
    }

    /// Removes the bar: the report follows on stdout.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

const TIMED_TEMPLATE: &str = "{msg} [{elapsed_precise}] {wide_bar} {percent}%, {eta} left";

/// How often a waiting benchmark looks at its child and moves the bar.
const POLL: Duration = Duration::from_millis(100);

/// A bar over a run of known wall time, in ms; cleared when dropped.
#[derive(Debug)]
pub struct Timed {
    bar: ProgressBar,
    start: Instant,
}

impl Timed {
    /// On stderr, hidden when stderr is not a terminal.
    pub fn stderr(message: String, seconds: f64) -> Self {
        Self::with_target(message, seconds, ProgressDrawTarget::stderr())
    }

    pub fn with_target(message: String, seconds: f64, target: ProgressDrawTarget) -> Self {
        let style = ProgressStyle::with_template(TIMED_TEMPLATE).expect("the template is valid");
        let len = (seconds.max(0.0) * 1e3) as u64;
        let bar = ProgressBar::with_draw_target(Some(len.max(1)), target)
            .with_style(style)
            .with_message(message);
        Self {
            bar,
            start: Instant::now(),
        }
    }

    /// Moves the bar to the time gone (it stays full if the run takes longer than planned:
    /// start-up and shutdown come on top of --duration).
    pub fn tick(&self) {
        let gone = self.start.elapsed().as_millis() as u64;
        self.bar
            .set_position(gone.min(self.bar.length().unwrap_or(0)));
    }

    /// Waits for `child` to exit, moving the bar meanwhile.
    pub fn wait(&self, child: &mut Child) -> std::io::Result<ExitStatus> {
        loop {
            if let Some(status) = child.try_wait()? {
                self.tick();
                return Ok(status);
            }
            self.tick();
            std::thread::sleep(POLL);
        }
    }
}

impl Drop for Timed {
    fn drop(&mut self) {
        self.bar.finish_and_clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use indicatif::TermLike;
    use std::process::Command;
    use std::sync::{Arc, Mutex};

    /// A terminal that keeps what is written to it.
    #[derive(Debug, Default, Clone)]
    struct Screen(Arc<Mutex<String>>);

    impl TermLike for Screen {
        fn width(&self) -> u16 {
            100
        }
        fn move_cursor_up(&self, _: usize) -> std::io::Result<()> {
            Ok(())
        }
        fn move_cursor_down(&self, _: usize) -> std::io::Result<()> {
            Ok(())
        }
        fn move_cursor_right(&self, _: usize) -> std::io::Result<()> {
            Ok(())
        }
        fn move_cursor_left(&self, _: usize) -> std::io::Result<()> {
            Ok(())
        }
        fn write_line(&self, s: &str) -> std::io::Result<()> {
            self.write_str(&format!("{s}\n"))
        }
        fn write_str(&self, s: &str) -> std::io::Result<()> {
            self.0.lock().unwrap().push_str(s);
            Ok(())
        }
        fn clear_line(&self) -> std::io::Result<()> {
            Ok(())
        }
        fn flush(&self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn waiting_for_a_run_moves_the_bar_and_shows_the_time_left() {
        let screen = Screen::default();
        let target = ProgressDrawTarget::term_like_with_hz(Box::new(screen.clone()), 20);
        let timed = Timed::with_target("pipeline: 1 s at 100 Hz".into(), 1.0, target);
        let mut child = Command::new("sleep").arg("0.4").spawn().unwrap();
        let status = timed.wait(&mut child).unwrap();
        assert!(status.success());
        let at = timed.bar.position();
        assert!((350..=1000).contains(&at), "{at} ms");
        let shown = screen.0.lock().unwrap().clone();
        assert!(shown.contains("pipeline: 1 s at 100 Hz ["), "{shown}");
        assert!(shown.contains("%, "), "{shown}");
        assert!(shown.contains(" left"), "{shown}");
    }

    #[test]
    fn a_run_longer_than_planned_keeps_the_bar_full() {
        let timed = Timed::with_target("x".into(), 0.05, ProgressDrawTarget::hidden());
        std::thread::sleep(Duration::from_millis(120));
        timed.tick();
        assert_eq!(timed.bar.position(), 50);
    }

    #[test]
    fn on_a_terminal_the_bar_shows_runs_rate_and_time_left() {
        let screen = Screen::default();
        let target = ProgressDrawTarget::term_like_with_hz(Box::new(screen.clone()), 20);
        let p = RunsProgress::with_target("paper", target);
        p.run_done(1, 4);
        std::thread::sleep(std::time::Duration::from_millis(120));
        p.run_done(2, 4);
        let shown = screen.0.lock().unwrap().clone();
        assert!(shown.contains("paper ["), "{shown}");
        assert!(shown.contains("2/4 runs, "), "{shown}");
        assert!(shown.contains("/s, "), "{shown}");
        assert!(shown.contains(" left"), "{shown}");
    }

    #[test]
    fn runs_finishing_on_many_threads_are_all_counted() {
        let p = RunsProgress::with_target("paper", ProgressDrawTarget::hidden());
        std::thread::scope(|s| {
            for _ in 0..4 {
                s.spawn(|| {
                    for k in 0..250 {
                        p.run_done(1000 - k, 1000);
                    }
                });
            }
        });
        assert_eq!(p.position(), 1000);
    }
}
