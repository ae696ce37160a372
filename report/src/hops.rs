//! The pipeline's hop latencies, rebuilt from the stamps every message carries: the same
//! subtractions the processes make, so the recorder can attach whole histograms to the file (a
//! Status only holds five percentiles) and the report can plot them from any recording.

use hdrhistogram::Histogram;

use fes_runtime::latency::{MAX_TRACKED_NS, percentile_distribution};
use fes_shared::messages::{Command, Estimate, Sample, command_flags};

use fes_recording::reading::SessionLog;

/// Estimates remembered to pair with their commands (commands follow within a tick or two).
const RECENT: usize = 64;

#[derive(Debug, Clone)]
pub struct HopHistograms {
    /// Sample sensed to its command back in acquisition (`Sample::command_latency_ns`).
    pub end_to_end: Histogram<u64>,
    pub sample_to_estimate: Histogram<u64>,
    pub estimate_to_command: Histogram<u64>,
    recent_estimates: [(u64, u64); RECENT],
}

impl Default for HopHistograms {
    fn default() -> Self {
        let h = || Histogram::new_with_bounds(1, MAX_TRACKED_NS, 3).expect("static bounds");
        Self {
            end_to_end: h(),
            sample_to_estimate: h(),
            estimate_to_command: h(),
            recent_estimates: [(u64::MAX, 0); RECENT],
        }
    }
}

impl HopHistograms {
    pub fn sample(&mut self, s: &Sample) {
        // Sample k carries the latency of command k-1; 0 = that command never came.
        if s.command_latency_ns > 0 {
            self.end_to_end.saturating_record(s.command_latency_ns);
        }
    }

    pub fn estimate(&mut self, e: &Estimate) {
        self.sample_to_estimate
            .saturating_record(e.t_publish_ns.saturating_sub(e.t_sample_ns).max(1));
        self.recent_estimates[e.seq as usize % RECENT] = (e.seq, e.t_publish_ns);
    }

    /// A command answered without its estimate (it came too late) is no estimate-to-command hop.
    pub fn command(&mut self, c: &Command) {
        let (seq, t_est) = self.recent_estimates[c.seq as usize % RECENT];
        if seq == c.seq && c.flags & command_flags::ESTIMATE_LATE == 0 && c.t_publish_ns >= t_est {
            self.estimate_to_command
                .saturating_record((c.t_publish_ns - t_est).max(1));
        }
    }

    /// The hops of a whole recording.
    pub fn from_log(log: &SessionLog) -> Self {
        let mut h = Self::default();
        for s in &log.samples {
            h.sample(s);
        }
        // A command is paired with its recent estimate: feed both in seq order, as they came.
        let mut commands = log.commands.iter().peekable();
        for e in &log.estimates {
            h.estimate(e);
            while let Some(c) = commands.next_if(|c| c.seq <= e.seq) {
                h.command(c);
            }
        }
        h
    }

    /// `(file name, HdrHistogram percentile distribution)` of each hop, values in us.
    pub fn attachments(&self) -> Vec<(String, String)> {
        [
            ("end_to_end", &self.end_to_end),
            ("sample_to_estimate", &self.sample_to_estimate),
            ("estimate_to_command", &self.estimate_to_command),
        ]
        .into_iter()
        .map(|(n, h)| (format!("latency/{n}.hgrm"), percentile_distribution(h)))
        .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hops_are_the_differences_of_the_stamps() {
        let mut h = HopHistograms::default();
        h.estimate(&Estimate {
            seq: 5,
            t_sample_ns: 1_000,
            t_publish_ns: 101_000,
            ..Estimate::default()
        });
        h.command(&Command {
            seq: 5,
            t_publish_ns: 151_000,
            ..Command::default()
        });
        // A command whose estimate was never seen is not paired with another one's.
        h.command(&Command {
            seq: 5 + RECENT as u64,
            t_publish_ns: 200_000,
            ..Command::default()
        });
        h.sample(&Sample {
            command_latency_ns: 180_000,
            ..Sample::default()
        });
        h.sample(&Sample::default());
        assert_eq!(h.sample_to_estimate.len(), 1);
        assert!(
            h.sample_to_estimate
                .equivalent(h.sample_to_estimate.max(), 100_000)
        );
        assert_eq!(h.estimate_to_command.len(), 1);
        assert!(
            h.estimate_to_command
                .equivalent(h.estimate_to_command.max(), 50_000)
        );
        assert_eq!(h.end_to_end.len(), 1);
        let files = h.attachments();
        assert_eq!(files[0].0, "latency/end_to_end.hgrm");
        assert!(files[0].1.contains("Total count    =            1"));
    }
}
