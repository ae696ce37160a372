//! Latency histograms of the pipeline's hops, in nanoseconds.
//!
//! Each process owns one [`Latency`] and records the hops it can measure as differences of header
//! stamps. Histograms are allocated once at start; recording never allocates (values beyond the
//! range saturate at its top), so it is safe on the 100 Hz path.

use hdrhistogram::Histogram;

use fes_shared::messages::Status;

mod hgrm;

pub use hgrm::percentile_distribution;

pub use fes_shared::messages::{HOPS, Hop};

/// Longest latency a histogram holds exactly (ns); longer values saturate here.
pub const MAX_TRACKED_NS: u64 = 60_000_000_000;

/// One process's hop histograms.
#[derive(Debug)]
pub struct Latency {
    hists: [Histogram<u64>; HOPS],
}

/// p50/p99/p99.9/max of one histogram (ns).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Percentiles {
    pub count: u64,
    pub p50: u64,
    pub p99: u64,
    pub p999: u64,
    pub max: u64,
}

impl Percentiles {
    /// Reads one hop out of a [`Status`].
    pub fn from_status(status: &Status, hop: Hop) -> Self {
        let i = hop as usize;
        Self {
            count: status.lat_count[i],
            p50: status.lat_p50_ns[i],
            p99: status.lat_p99_ns[i],
            p999: status.lat_p999_ns[i],
            max: status.lat_max_ns[i],
        }
    }
}

impl std::fmt::Display for Percentiles {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let us = |ns: u64| ns as f64 / 1000.0;
        write!(
            f,
            "n={} p50={:.1}us p99={:.1}us p99.9={:.1}us max={:.1}us",
            self.count,
            us(self.p50),
            us(self.p99),
            us(self.p999),
            us(self.max)
        )
    }
}

impl Default for Latency {
    fn default() -> Self {
        Self::new()
    }
}

impl Latency {
    pub fn new() -> Self {
        let make = || {
            Histogram::new_with_bounds(1, MAX_TRACKED_NS, 3)
                .expect("static histogram bounds are valid")
        };
        Self {
            hists: std::array::from_fn(|_| make()),
        }
    }

    /// Records one latency; never allocates, never fails.
    #[inline]
    pub fn record(&mut self, hop: Hop, ns: u64) {
        self.hists[hop as usize].saturating_record(ns.max(1));
    }

    /// The histogram of one hop (ns).
    pub fn histogram(&self, hop: Hop) -> &Histogram<u64> {
        &self.hists[hop as usize]
    }

    pub fn percentiles(&self, hop: Hop) -> Percentiles {
        let h = &self.hists[hop as usize];
        if h.is_empty() {
            return Percentiles::default();
        }
        Percentiles {
            count: h.len(),
            p50: h.value_at_quantile(0.50),
            p99: h.value_at_quantile(0.99),
            p999: h.value_at_quantile(0.999),
            max: h.max(),
        }
    }

    /// Copies every hop's percentiles into a status message.
    pub fn fill_status(&self, status: &mut Status) {
        for hop in Hop::ALL {
            let p = self.percentiles(hop);
            let i = hop as usize;
            status.lat_count[i] = p.count;
            status.lat_p50_ns[i] = p.p50;
            status.lat_p99_ns[i] = p.p99;
            status.lat_p999_ns[i] = p.p999;
            status.lat_max_ns[i] = p.max;
        }
    }

    /// One line per non-empty hop, for the shutdown report.
    pub fn report(&self) -> Vec<String> {
        Hop::ALL
            .into_iter()
            .filter(|h| !self.hists[*h as usize].is_empty())
            .map(|h| format!("{:<18} {}", h.name(), self.percentiles(h)))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_reach_the_status_message() {
        let mut lat = Latency::new();
        for v in 1..=1000u64 {
            lat.record(Hop::EndToEnd, v * 1000);
        }
        let mut st = Status::default();
        lat.fill_status(&mut st);
        let p = Percentiles::from_status(&st, Hop::EndToEnd);
        assert_eq!(p.count, 1000);
        assert!((499_000..=501_000).contains(&p.p50), "p50 {}", p.p50);
        assert!((989_000..=991_000).contains(&p.p99), "p99 {}", p.p99);
        assert!(p.max >= 999_000 && p.max <= 1_001_000);
        assert_eq!(Percentiles::from_status(&st, Hop::Compute).count, 0);
    }

    #[test]
    fn values_beyond_the_range_saturate_instead_of_failing() {
        let mut lat = Latency::new();
        lat.record(Hop::Compute, u64::MAX);
        lat.record(Hop::Compute, 0);
        assert_eq!(lat.percentiles(Hop::Compute).count, 2);
    }
}
