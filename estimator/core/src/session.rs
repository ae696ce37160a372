//! The estimator's per-sample core: what the estimator does with each Sample of a session,
//! without IPC, clock or threads. The process (`fes-estimator`), the closed-loop benchmark and the
//! allocation test all run this, so none of them carries a copy of the logic.
//!
//! A session calibrates first: the [`Calibrator`] collects the first stimulation cycle, and when
//! it is complete [`Step::fit_request`] hands the cycle out to be fitted. The fit takes
//! milliseconds, longer than a tick, so the process runs it on a thread of its own; a benchmark
//! fits at once. Either way the result comes back through [`EstimatorSession::fit_done`] and takes
//! effect at a fixed sample, [`FIT_DELAY_TICKS`] after the cycle ended, however long the fit took:
//! a replay then switches from uncalibrated to calibrated at the same sample and reproduces every
//! estimate. A fit that fails is retried on the next cycle.

use fes_shared::config::Config;
use fes_shared::messages::{Calibration, Estimate, Sample};

use crate::calibration::{Calibrator, CycleData, FIT_DELAY_TICKS, disturbed};
use crate::estimate::{Model, uncalibrated};
use crate::fit::{Fit, FitError};
use crate::input::usable;

/// The estimator of one session: calibration, then the configured kind's estimate per sample.
#[derive(Debug)]
pub struct EstimatorSession {
    cfg: fes_shared::config::Estimator,
    seed: u64,
    calibrator: Calibrator,
    model: Option<Model>,
    /// The sample at which the pending fit takes effect.
    fit_due: Option<u64>,
    fit_done: Option<(CycleData, Result<Fit, FitError>)>,
}

/// A calibration that took effect at this sample.
#[derive(Debug, Clone)]
pub struct Calibrated {
    /// The message to publish (history 1: late joiners get it).
    pub calibration: Calibration,
    pub fit: Fit,
    /// Ticks of the calibration cycle.
    pub first_seq: u64,
    pub last_seq: u64,
}

/// What one sample did, besides its estimate, for the caller to act on and report.
#[derive(Debug)]
pub struct Step {
    pub estimate: Estimate,
    /// A complete calibration cycle to fit off the per-sample path; hand the result to
    /// [`EstimatorSession::fit_done`] before the sample [`EstimatorSession::waits_for_fit`] names.
    pub fit_request: Option<CycleData>,
    /// The calibration that took effect at this sample.
    pub calibrated: Option<Calibrated>,
    /// The pending fit failed; calibration is retried on the next cycle.
    pub fit_failed: Option<FitError>,
    /// A calibration cycle had too few points (their number); the next cycle is waited for.
    pub too_few_points: Option<usize>,
    /// The sample's pulse width or torque is not finite: every kind skipped it.
    pub skipped_input: bool,
}

/// [`EstimatorSession::step`] was called at the sample where the pending fit takes effect
/// before the fit's result was handed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the calibration fit due at sample {due} has not been handed in")]
pub struct FitNotDone {
    pub due: u64,
}

impl EstimatorSession {
    pub fn new(cfg: &Config) -> Self {
        Self {
            cfg: cfg.estimator.clone(),
            seed: cfg.session.seed,
            calibrator: Calibrator::for_protocol(&cfg.protocol),
            model: None,
            fit_due: None,
            fit_done: None,
        }
    }

    /// True when sample `seq` cannot be estimated before the pending fit's result is handed in.
    pub fn waits_for_fit(&self, seq: u64) -> bool {
        self.fit_due.is_some_and(|due| seq >= due) && self.fit_done.is_none()
    }

    /// True while a fit was requested and its result has not come back.
    pub fn fit_pending(&self) -> bool {
        self.fit_due.is_some() && self.fit_done.is_none()
    }

    /// The result of fitting the cycle of the last [`Step::fit_request`].
    pub fn fit_done(&mut self, cycle: CycleData, fit: Result<Fit, FitError>) {
        self.fit_done = Some((cycle, fit));
    }

    /// True once a calibration took effect.
    pub fn calibrated(&self) -> bool {
        self.model.is_some()
    }

    /// One sample: the pending calibration if it is due, the estimate, the calibrator.
    pub fn step(&mut self, sample: &Sample) -> Result<Step, FitNotDone> {
        let mut step = Step {
            estimate: Estimate::default(),
            fit_request: None,
            calibrated: None,
            fit_failed: None,
            too_few_points: None,
            skipped_input: !usable(sample.pw_us, sample.z_nm),
        };
        if let Some(due) = self.fit_due
            && sample.seq >= due
        {
            let (cycle, fit) = self.fit_done.take().ok_or(FitNotDone { due })?;
            self.fit_due = None;
            match fit {
                Ok(fit) => {
                    self.model = Some(Model::new(&self.cfg, fit.x, self.seed));
                    step.calibrated = Some(Calibrated {
                        calibration: cycle.calibration(&fit, sample.seq, sample.t_sample_ns),
                        fit,
                        first_seq: cycle.first_seq,
                        last_seq: cycle.last_seq,
                    });
                }
                Err(e) => step.fit_failed = Some(e),
            }
        }
        step.estimate = match &mut self.model {
            Some(m) => m.estimate(sample),
            None => uncalibrated(sample),
        };
        if self.model.is_none()
            && self.fit_due.is_none()
            && let Some(cycle) = self.calibrator.step(
                sample.seq,
                sample.pw_us,
                sample.z_nm,
                disturbed(sample.flags),
            )
        {
            if cycle.points.len() < self.cfg.calibration_min_points as usize {
                step.too_few_points = Some(cycle.points.len());
            } else {
                self.fit_due = Some(sample.seq + FIT_DELAY_TICKS);
                step.fit_request = Some(cycle);
            }
        }
        Ok(step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::fit_logistic;
    use fes_shared::messages::sample_flags;

    /// A session fed a synthetic protocol: eq. 1 with known parameters at the ramps' pulse
    /// widths, the cycle repeated.
    fn samples(cfg: &Config, n: u64) -> Vec<Sample> {
        let x = [4.0, 0.04, 0.1, 200.0];
        let mut protocol_pw = Vec::new();
        let step_ticks = (cfg.protocol.step_ms / 10.0).ceil() as usize;
        for &peak in &cfg.protocol.peaks_us {
            let up = cfg.protocol.up_steps as usize;
            for i in 1..=up {
                protocol_pw.extend(std::iter::repeat_n(peak * i as f64 / up as f64, step_ticks));
            }
            protocol_pw.extend(std::iter::repeat_n(0.0, 1200));
        }
        (0..n)
            .map(|k| {
                let pw = protocol_pw[k as usize % protocol_pw.len()];
                Sample {
                    seq: k,
                    t_sample_ns: k * 10_000_000,
                    pw_us: pw,
                    z_nm: fes_shared::model::torque(&x, pw),
                    flags: if pw > 0.0 {
                        sample_flags::STIMULATING
                    } else {
                        0
                    },
                    ..Sample::default()
                }
            })
            .collect()
    }

    /// The fit is requested once, takes effect exactly FIT_DELAY_TICKS after the cycle's end
    /// whenever it is handed in, and the session refuses to go past that sample without it.
    #[test]
    fn a_fit_takes_effect_at_its_due_sample_and_not_without_its_result() {
        let cfg = Config::default();
        let all = samples(&cfg, 20_000);
        let mut s = EstimatorSession::new(&cfg);
        let mut request = None;
        let mut requested_at = 0;
        for sample in &all {
            if s.waits_for_fit(sample.seq) {
                assert_eq!(
                    s.step(sample).unwrap_err(),
                    FitNotDone {
                        due: requested_at + FIT_DELAY_TICKS
                    }
                );
                let cycle: CycleData = request.take().expect("a fit was requested");
                let fit = fit_logistic(&cycle.points);
                s.fit_done(cycle, fit);
            }
            let step = s.step(sample).unwrap();
            if let Some(cycle) = step.fit_request {
                assert!(request.is_none() && !s.calibrated(), "a second fit request");
                request = Some(cycle);
                requested_at = sample.seq;
            }
            if let Some(c) = step.calibrated {
                assert_eq!(sample.seq, requested_at + FIT_DELAY_TICKS);
                assert_eq!(c.calibration.seq, sample.seq);
                assert!((c.fit.x[0] - 4.0).abs() < 0.05, "a = {}", c.fit.x[0]);
                assert!(s.calibrated());
            }
        }
        assert!(s.calibrated(), "never calibrated");
    }

    /// A failed fit is reported at its due sample and calibration is retried on the next cycle.
    #[test]
    fn a_failed_fit_is_retried_on_the_next_cycle() {
        let mut cfg = Config::default();
        cfg.protocol.peaks_us = vec![300.0, 300.0];
        let all = samples(&cfg, 30_000);
        let mut s = EstimatorSession::new(&cfg);
        let (mut requests, mut failures) = (0, 0);
        let mut pending = None;
        for sample in &all {
            if s.waits_for_fit(sample.seq) {
                let cycle: CycleData = pending.take().unwrap();
                // The first fit fails, as a degenerate cycle's would.
                let fit = if requests == 1 {
                    Err(FitError::TooFewPoints { got: 0, need: 1 })
                } else {
                    fit_logistic(&cycle.points)
                };
                s.fit_done(cycle, fit);
            }
            let step = s.step(sample).unwrap();
            if step.fit_request.is_some() {
                requests += 1;
                pending = step.fit_request;
            }
            failures += u32::from(step.fit_failed.is_some());
        }
        assert_eq!((requests, failures), (2, 1));
        assert!(s.calibrated());
    }
}
