//! The estimate published for every sample.
//!
//! Until calibration the fields are NaN and flagged; afterwards the configured kind answers: the
//! paper's particle filter, the Kalman filter over a and c, the adaptive bank of activation-lag
//! models (see [`crate::adaptive`]), or the static calibrated eq. 1 (the baseline).
//!
//! A sample with a non-finite pulse width or torque changes no estimator (see [`crate::input`]);
//! its estimate is NaN, flagged `INVALID | INPUT_SKIPPED`, so the controller gives no FES for it.

use fes_shared::config::{Estimator as EstimatorConfig, EstimatorKind};
use fes_shared::messages::{Estimate, Sample, estimate_flags};
use fes_shared::model::{self, Params};

use crate::adaptive::AdaptiveModel;
use crate::kalman::KalmanModel;
use crate::particle_filter::{ParticleFilter, PfSettings};

/// `Estimate::kind` of the static calibrated model.
pub const KIND_STATIC: u32 = 0;
/// `Estimate::kind` of the paper's particle filter.
pub const KIND_PAPER: u32 = 1;
/// `Estimate::kind` of the Kalman filter over a and c.
pub const KIND_KALMAN: u32 = 2;
/// `Estimate::kind` of the adaptive bank of activation-lag models.
pub const KIND_ADAPTIVE: u32 = 3;

/// Offsets the session seed for the estimator's generator, so that it never draws the same
/// stream as the virtual subject, which uses the seed as it is.
pub const SEED_STREAM: u64 = 0x9E37_79B9_7F4A_7C15;

/// A calibrated estimator of one kind.
#[derive(Debug, Clone)]
pub enum Model {
    Static(StaticModel),
    Paper(Box<ParticleFilter>),
    Kalman(KalmanModel),
    Adaptive(Box<AdaptiveModel>),
}

impl Model {
    /// The estimator `cfg.kind` starting from the calibration `x`.
    pub fn new(cfg: &EstimatorConfig, x: Params, session_seed: u64) -> Self {
        match cfg.kind {
            EstimatorKind::Static => Self::Static(StaticModel::new(x)),
            EstimatorKind::Kalman => Self::Kalman(KalmanModel::new(&cfg.kalman, x)),
            EstimatorKind::Adaptive => {
                Self::Adaptive(Box::new(AdaptiveModel::new(&cfg.adaptive, x)))
            }
            EstimatorKind::Paper => Self::Paper(Box::new(ParticleFilter::new(
                PfSettings::from_config(&cfg.pf),
                x,
                session_seed ^ SEED_STREAM,
            ))),
        }
    }

    /// Samples this estimator skipped because their pulse width or torque was not finite.
    pub fn skipped(&self) -> u64 {
        match self {
            Self::Static(m) => m.skipped,
            Self::Paper(pf) => pf.skipped(),
            Self::Kalman(kf) => kf.skipped(),
            Self::Adaptive(m) => m.skipped(),
        }
    }

    /// Estimate for one sample.
    pub fn estimate(&mut self, sample: &Sample) -> Estimate {
        match self {
            Self::Static(m) => m.estimate(sample),
            Self::Kalman(kf) => {
                let Some(e) = kf.step(sample.pw_us, sample.z_nm) else {
                    return skipped(sample, KIND_KALMAN);
                };
                let torques = Torques {
                    tau_pf_nm: e.tau_post_nm,
                    x_pf: e.x,
                    x_avg: e.x,
                    tau_model_nm: e.tau_model_nm,
                    ess: f64::NAN,
                };
                estimate(sample, torques, 0, KIND_KALMAN)
            }
            Self::Adaptive(m) => {
                let Some(e) = m.step(sample.pw_us, sample.z_nm) else {
                    return skipped(sample, KIND_ADAPTIVE);
                };
                // x_avg is what eq. 2 inverts and tau_model is eq. 1 with it; x_pf the
                // steady-state curve after the sample.
                let torques = Torques {
                    tau_pf_nm: e.tau_post_nm,
                    x_pf: e.x_steady,
                    x_avg: e.x_model,
                    tau_model_nm: e.tau_model_nm,
                    ess: f64::NAN,
                };
                estimate(sample, torques, 0, KIND_ADAPTIVE)
            }
            Self::Paper(pf) => {
                let Some(e) = pf.step(sample.pw_us, sample.z_nm) else {
                    return skipped(sample, KIND_PAPER);
                };
                let torques = Torques {
                    tau_pf_nm: e.tau_pf_nm,
                    x_pf: e.x_pf,
                    x_avg: e.x_avg,
                    tau_model_nm: e.tau_model_nm,
                    ess: e.ess,
                };
                estimate(sample, torques, 0, KIND_PAPER)
            }
        }
    }
}

/// What an estimator says about one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Torques {
    tau_pf_nm: f64,
    x_pf: Params,
    x_avg: Params,
    tau_model_nm: f64,
    ess: f64,
}

/// The message for `sample`; flagged invalid if a value the controller uses is not finite.
fn estimate(sample: &Sample, t: Torques, flags: u32, kind: u32) -> Estimate {
    let finite = t.tau_pf_nm.is_finite()
        && t.tau_model_nm.is_finite()
        && t.x_avg.iter().all(|v| v.is_finite());
    Estimate {
        seq: sample.seq,
        t_sample_ns: sample.t_sample_ns,
        t_publish_ns: 0,
        tau_pf_nm: t.tau_pf_nm,
        x_pf: t.x_pf,
        x_avg: t.x_avg,
        tau_model_nm: t.tau_model_nm,
        ess: t.ess,
        flags: if finite {
            flags
        } else {
            flags | estimate_flags::INVALID
        },
        kind,
    }
}

const UNKNOWN: Torques = Torques {
    tau_pf_nm: f64::NAN,
    x_pf: [f64::NAN; 4],
    x_avg: [f64::NAN; 4],
    tau_model_nm: f64::NAN,
    ess: f64::NAN,
};

/// The estimate before calibration: nothing is known.
pub fn uncalibrated(sample: &Sample) -> Estimate {
    estimate(sample, UNKNOWN, estimate_flags::UNCALIBRATED, KIND_STATIC)
}

/// The estimate of a sample the estimator skipped (a non-finite input): nothing to say about it.
fn skipped(sample: &Sample, kind: u32) -> Estimate {
    estimate(sample, UNKNOWN, estimate_flags::INPUT_SKIPPED, kind)
}

/// The calibrated model of eq. 1, unchanged over the session.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaticModel {
    pub x: Params,
    /// Samples skipped for a non-finite input.
    pub skipped: u64,
}

impl StaticModel {
    pub fn new(x: Params) -> Self {
        Self { x, skipped: 0 }
    }

    /// Without a filter, `tau_pf` equals the model torque, so the controller's error correction
    /// (`tau_pf - tau_model`) is zero rather than undefined.
    pub fn estimate(&mut self, sample: &Sample) -> Estimate {
        if !crate::input::usable(sample.pw_us, sample.z_nm) {
            self.skipped += 1;
            return skipped(sample, KIND_STATIC);
        }
        let tau = model::torque(&self.x, sample.pw_us);
        let t = Torques {
            tau_pf_nm: tau,
            x_pf: self.x,
            x_avg: self.x,
            tau_model_nm: tau,
            ess: f64::NAN,
        };
        estimate(sample, t, estimate_flags::STATIC_MODEL, KIND_STATIC)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fes_shared::messages::Message;

    #[test]
    fn static_estimate_is_eq1_at_the_sample_pulse_width() {
        let mut m = StaticModel::new([3.0, 0.03, 0.0, 220.0]);
        let s = Sample {
            seq: 5,
            t_sample_ns: 77,
            pw_us: 220.0,
            ..Sample::default()
        };
        let e = m.estimate(&s);
        assert_eq!((e.seq, e.t_sample_ns), (5, 77));
        assert!((e.tau_model_nm - 1.5).abs() < 1e-12);
        assert_eq!(e.tau_pf_nm, e.tau_model_nm);
        assert_eq!(e.flags & estimate_flags::INVALID, 0);
        assert!(uncalibrated(&s).flags & estimate_flags::UNCALIBRATED != 0);
    }

    /// Every kind, fed NaN and infinities in torque and in pulse width between valid samples:
    /// each bad one gets an invalid, flagged estimate and is counted; every other estimate is
    /// finite and equals that of a run without the bad samples.
    #[test]
    fn every_kind_skips_non_finite_inputs_and_counts_them() {
        let x0 = [3.0, 0.03, 0.1, 220.0];
        let bad = [
            (f64::NAN, 1.0),
            (200.0, f64::NAN),
            (f64::INFINITY, 1.0),
            (200.0, -f64::INFINITY),
        ];
        for kind in EstimatorKind::ALL {
            let cfg = EstimatorConfig {
                kind,
                ..EstimatorConfig::default()
            };
            let (mut clean, mut dirty) = (Model::new(&cfg, x0, 3), Model::new(&cfg, x0, 3));
            for seq in 0..800u64 {
                let k = seq;
                let pw = if k % 200 < 120 {
                    100.0 + k as f64 % 200.0
                } else {
                    0.0
                };
                let z = model::torque(&[2.5, 0.03, 0.1, 220.0], pw) + 0.05 * ((k % 7) as f64 - 3.0);
                if k % 100 == 3 {
                    for (pw_us, z_nm) in bad {
                        let e = dirty.estimate(&Sample {
                            seq,
                            pw_us,
                            z_nm,
                            ..Sample::default()
                        });
                        let want = estimate_flags::INVALID | estimate_flags::INPUT_SKIPPED;
                        assert_eq!(e.flags & want, want, "{kind}");
                        assert_eq!(e.seq, seq);
                    }
                }
                let s = Sample {
                    seq,
                    pw_us: pw,
                    z_nm: z,
                    ..Sample::default()
                };
                let (a, b) = (clean.estimate(&s), dirty.estimate(&s));
                assert_eq!(
                    b.flags & estimate_flags::INVALID,
                    0,
                    "{kind} tick {k}: {b:?}"
                );
                assert!(
                    b.tau_pf_nm.is_finite() && b.x_avg.iter().all(|v| v.is_finite()),
                    "{kind} tick {k}: {b:?}"
                );
                // Bytes, not ==: NaN fields (ess without a filter) must match too.
                assert_eq!(a.as_bytes(), b.as_bytes(), "{kind} tick {k}");
            }
            assert_eq!(dirty.skipped(), 8 * bad.len() as u64, "{kind}");
            assert_eq!(clean.skipped(), 0);
        }
    }
}
