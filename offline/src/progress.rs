//! The progress bar of `fes-offline evaluate`: Monte Carlo runs done, runs per second and time
//! left, on stderr, drawn only when stderr is a terminal (indicatif's
//! `ProgressDrawTarget::stderr` hides itself otherwise), so piped or captured output, and the
//! `--json` on stdout, are as they were.
//!
//! It moves once per finished run, from the worker that finished it (an atomic add; drawing is
//! rate-limited by indicatif to 20 per second), never inside a run: the runs, their seeds and
//! their order of summation do not see it.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

const TEMPLATE: &str =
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
        let style = ProgressStyle::with_template(TEMPLATE).expect("the template is valid");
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

#[cfg(test)]
mod tests {
    use super::*;
    use indicatif::TermLike;
    use std::sync::{Arc, Mutex};

    /// A terminal that keeps what is written to it.
    #[derive(Debug, Default, Clone)]
    struct Screen(Arc<Mutex<String>>);

    impl TermLike for Screen {
        fn width(&self) -> u16 {
            120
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
            let mut screen = self.0.lock().unwrap();
            screen.push_str(s);
            screen.push('\n');
            Ok(())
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
