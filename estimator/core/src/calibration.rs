//! Collects the first stimulation cycle for the calibration fit (paper Section 3).
//!
//! A cycle is recognised from the data itself, not from the controller's clock, so the same
//! collector works live, on a replay and on an offline CSV: a stimulation is a run of samples with
//! pulse width > 0 that ends with at least `min_rest_ticks` at 0. The rest requirement keeps a
//! short interruption (an interlock trip, a missed command) from counting as the end of a
//! stimulation. Samples the interlock disturbed (a trip, a forced rest) and the half second after
//! them are left out: after a trip the pulse width ramps back faster than the muscle follows, and
//! those points would drag the fit down. A sample with a non-finite pulse width or torque is
//! skipped whole and counted (see [`crate::input`]): it neither adds a point nor counts as rest
//! or stimulation, so a NaN cannot end a stimulation early.

use fes_shared::messages::Calibration;

use crate::fit::{Fit, Point};

/// The points of one calibration cycle.
#[derive(Debug, Clone, PartialEq)]
pub struct CycleData {
    pub points: Vec<Point>,
    pub first_seq: u64,
    pub last_seq: u64,
}

impl CycleData {
    /// The `Calibration` message of `fit` on this cycle, effective from sample `seq` (stamped
    /// `t_sample_ns`).
    pub fn calibration(&self, fit: &Fit, seq: u64, t_sample_ns: u64) -> Calibration {
        Calibration {
            seq,
            t_sample_ns,
            t_publish_ns: 0,
            x: fit.x,
            rmse_nm: fit.rmse_nm,
            spearman_r: fit.spearman_r,
            n_points: fit.n_points as u64,
            first_seq: self.first_seq,
            last_seq: self.last_seq,
        }
    }
}

/// True if the interlock, not the controller, decided a sample's stimulation (`Sample::flags`).
pub fn disturbed(flags: u32) -> bool {
    flags & fes_shared::messages::sample_flags::DISTURBED != 0
}

/// Samples left out after the interlock disturbed stimulation (0.5 s).
pub const HOLDOFF_TICKS: u64 = 50;

/// Samples between the end of a calibration cycle and the first estimate of its fit (0.5 s of
/// session time; the fit takes milliseconds). Fixed, however long the fit took, so that a replay
/// switches from uncalibrated to calibrated at the same sample and reproduces every estimate.
pub const FIT_DELAY_TICKS: u64 = 50;

#[derive(Debug, Clone)]
pub struct Calibrator {
    stimulations_per_cycle: usize,
    min_rest_ticks: u64,
    completed: usize,
    stimulating: bool,
    rest_ticks: u64,
    holdoff_ticks: u64,
    points: Vec<Point>,
    first_seq: Option<u64>,
    last_seq: u64,
    /// Samples skipped for a non-finite input.
    skipped: u64,
}

impl Calibrator {
    /// `stimulations_per_cycle` is the protocol's number of peaks; `min_rest_ticks` how long the
    /// pulse width must stay at 0 for a stimulation to count as ended; `capacity` the expected
    /// number of stimulating samples per cycle, reserved up front so collecting does not allocate.
    pub fn new(stimulations_per_cycle: usize, min_rest_ticks: u64, capacity: usize) -> Self {
        Self {
            stimulations_per_cycle: stimulations_per_cycle.max(1),
            min_rest_ticks: min_rest_ticks.max(1),
            completed: 0,
            stimulating: false,
            rest_ticks: 0,
            holdoff_ticks: 0,
            points: Vec::with_capacity(capacity),
            first_seq: None,
            last_seq: 0,
            skipped: 0,
        }
    }

    /// The collector for the stimulation protocol `p`.
    pub fn for_protocol(p: &fes_shared::config::Protocol) -> Self {
        let step_ticks = (p.step_ms * 1e-3 / fes_shared::config::TICK_S).ceil() as usize;
        let capacity = p.peaks_us.len() * (p.up_steps + p.down_steps) as usize * step_ticks + 64;
        // Half the protocol's rest: long enough that a trip is not an end, short enough to fit.
        let min_rest_ticks =
            (p.rest_s.min(p.cycle_rest_s) * 0.5 / fes_shared::config::TICK_S).max(1.0) as u64;
        Self::new(p.peaks_us.len(), min_rest_ticks, capacity)
    }

    /// Stimulations completed so far in the cycle being collected.
    pub fn completed(&self) -> usize {
        self.completed
    }

    /// Samples skipped so far because their pulse width or torque was not finite.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Feeds one sample; `disturbed` if the interlock overrode the controller at it. Returns the
    /// cycle once its last stimulation has ended, then starts over (so a failed fit can be retried
    /// on the next cycle).
    pub fn step(&mut self, seq: u64, pw_us: f64, z_nm: f64, disturbed: bool) -> Option<CycleData> {
        if disturbed {
            // Whatever its values, the interlock acted here: the holdoff starts anyway.
            self.holdoff_ticks = HOLDOFF_TICKS;
        }
        if !crate::input::usable(pw_us, z_nm) {
            self.skipped += 1;
            return None;
        }
        if !disturbed {
            self.holdoff_ticks = self.holdoff_ticks.saturating_sub(1);
        }
        let on = pw_us > 0.0;
        if on && self.holdoff_ticks == 0 {
            self.first_seq.get_or_insert(seq);
            self.last_seq = seq;
            self.points.push(Point {
                pw_us,
                tau_nm: z_nm,
            });
        }
        if on {
            self.stimulating = true;
            self.rest_ticks = 0;
            return None;
        }
        self.rest_ticks += 1;
        if self.stimulating && self.rest_ticks >= self.min_rest_ticks {
            self.stimulating = false;
            self.completed += 1;
            if self.completed == self.stimulations_per_cycle {
                // The next cycle gets the same room, allocated here once, not while collecting.
                let room = Vec::with_capacity(self.points.capacity());
                let data = CycleData {
                    points: std::mem::replace(&mut self.points, room),
                    first_seq: self.first_seq.take().unwrap_or(seq),
                    last_seq: self.last_seq,
                };
                self.completed = 0;
                return Some(data);
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cycle_is_ready_when_its_last_stimulation_ends() {
        let mut c = Calibrator::new(2, 3, 100);
        let mut seq = 0;
        let mut feed = |c: &mut Calibrator, pw: f64, n: usize| {
            let mut out = None;
            for _ in 0..n {
                out = out.or(c.step(seq, pw, pw / 100.0, false));
                seq += 1;
            }
            out
        };
        assert!(feed(&mut c, 0.0, 10).is_none());
        assert!(feed(&mut c, 150.0, 5).is_none());
        // An interruption shorter than the rest (a trip) does not end the stimulation.
        assert!(feed(&mut c, 0.0, 2).is_none());
        assert!(feed(&mut c, 150.0, 5).is_none());
        assert!(feed(&mut c, 0.0, 10).is_none());
        assert_eq!(c.completed(), 1);
        assert!(feed(&mut c, 200.0, 5).is_none());
        assert!(feed(&mut c, 0.0, 2).is_none());
        let data = feed(&mut c, 0.0, 1).expect("cycle complete");
        assert_eq!(data.points.len(), 15);
        assert_eq!((data.first_seq, data.last_seq), (10, 36));
        assert!(data.points.iter().all(|p| p.pw_us > 0.0));
        assert_eq!(c.completed(), 0);
    }

    /// NaN and infinities in torque and pulse width are skipped and counted: the cycle is the
    /// one of a run without them (a NaN pulse width used to count as rest, +inf as stimulation).
    #[test]
    fn non_finite_inputs_are_skipped_and_change_nothing() {
        let bad = [
            (f64::NAN, 1.0),
            (150.0, f64::NAN),
            (f64::INFINITY, 1.0),
            (-f64::INFINITY, 0.0),
            (0.0, f64::INFINITY),
        ];
        let (mut clean, mut dirty) = (Calibrator::new(2, 3, 100), Calibrator::new(2, 3, 100));
        // Rest, stimulation, a rest of 2 (not an end), stimulation, rest, stimulation, rest.
        let pws = [0.0; 5]
            .into_iter()
            .chain([150.0; 6])
            .chain([0.0; 2])
            .chain([180.0; 6])
            .chain([0.0; 5])
            .chain([200.0; 6])
            .chain([0.0; 5]);
        let (mut a, mut b) = (None, None);
        for (k, pw) in pws.enumerate() {
            if k % 4 == 1 {
                for (bpw, bz) in bad {
                    assert_eq!(dirty.step(k as u64, bpw, bz, false), None);
                }
            }
            a = a.or(clean.step(k as u64, pw, pw / 100.0, false));
            b = b.or(dirty.step(k as u64, pw, pw / 100.0, false));
            assert_eq!(clean.completed(), dirty.completed(), "tick {k}");
        }
        let (a, b) = (a.expect("a cycle"), b.expect("a cycle"));
        assert_eq!(a, b);
        assert_eq!(a.points.len(), 18);
        assert!(
            b.points
                .iter()
                .all(|p| p.pw_us.is_finite() && p.tau_nm.is_finite())
        );
        assert_eq!(dirty.skipped(), 9 * bad.len() as u64);
    }

    #[test]
    fn samples_the_interlock_disturbed_are_left_out_with_their_holdoff() {
        let mut c = Calibrator::new(1, 5, 1000);
        c.step(0, 100.0, 1.0, true);
        for k in 1..200 {
            c.step(k, 100.0, 1.0, false);
        }
        let data = (200..210).find_map(|k| c.step(k, 0.0, 0.0, false)).unwrap();
        assert_eq!(data.points.len() as u64, 200 - HOLDOFF_TICKS);
        assert_eq!(data.first_seq, HOLDOFF_TICKS);
    }
}
