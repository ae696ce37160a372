//! The estimate published for every sample.
//!
//! Until calibration the fields are NaN and flagged; afterwards the configured kind answers: the
//! paper's particle filter, the Kalman filter over a and c, or the static calibrated eq. 1 (the
//! baseline).

use fes_shared::config::Estimator as EstimatorConfig;
use fes_shared::messages::{Estimate, Sample, estimate_flags};
use fes_shared::model::{self, Params};

use crate::kalman::KalmanModel;
use crate::particle_filter::{ParticleFilter, PfSettings};

/// `Estimate::kind` of the static calibrated model.
pub const KIND_STATIC: u32 = 0;
/// `Estimate::kind` of the paper's particle filter.
pub const KIND_PAPER: u32 = 1;
/// `Estimate::kind` of the Kalman filter over a and c.
pub const KIND_KALMAN: u32 = 2;

/// Offsets the session seed for the estimator's generator, so that it never draws the same
/// stream as the virtual subject, which uses the seed as it is.
pub const SEED_STREAM: u64 = 0x9E37_79B9_7F4A_7C15;

/// A calibrated estimator of one kind.
#[derive(Debug, Clone)]
pub enum Model {
    Static(StaticModel),
    Paper(Box<ParticleFilter>),
    Kalman(KalmanModel),
}

impl Model {
    /// The estimator `cfg.kind` starting from the calibration `x`.
    pub fn new(cfg: &EstimatorConfig, x: Params, session_seed: u64) -> Self {
        match cfg.kind.as_str() {
            "static" => Self::Static(StaticModel { x }),
            "kalman" => Self::Kalman(KalmanModel::new(&cfg.kalman, x)),
            _ => Self::Paper(Box::new(ParticleFilter::new(
                PfSettings::from_config(&cfg.pf),
                x,
                session_seed ^ SEED_STREAM,
            ))),
        }
    }

    /// Estimate for one sample.
    pub fn estimate(&mut self, sample: &Sample) -> Estimate {
        match self {
            Self::Static(m) => m.estimate(sample),
            Self::Kalman(kf) => {
                let e = kf.step(sample.pw_us, sample.z_nm);
                let torques = Torques {
                    tau_pf_nm: e.tau_post_nm,
                    x_pf: e.x,
                    x_avg: e.x,
                    tau_model_nm: e.tau_model_nm,
                    ess: f64::NAN,
                };
                estimate(sample, torques, 0, KIND_KALMAN)
            }
            Self::Paper(pf) => {
                let e = pf.step(sample.pw_us, sample.z_nm);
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

/// The estimate before calibration: nothing is known.
pub fn uncalibrated(sample: &Sample) -> Estimate {
    let nan = Torques {
        tau_pf_nm: f64::NAN,
        x_pf: [f64::NAN; 4],
        x_avg: [f64::NAN; 4],
        tau_model_nm: f64::NAN,
        ess: f64::NAN,
    };
    estimate(sample, nan, estimate_flags::UNCALIBRATED, KIND_STATIC)
}

/// The calibrated model of eq. 1, unchanged over the session.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaticModel {
    pub x: Params,
}

impl StaticModel {
    /// Without a filter, `tau_pf` equals the model torque, so the controller's error correction
    /// (`tau_pf - tau_model`) is zero rather than undefined.
    pub fn estimate(&self, sample: &Sample) -> Estimate {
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

    #[test]
    fn static_estimate_is_eq1_at_the_sample_pulse_width() {
        let m = StaticModel {
            x: [3.0, 0.03, 0.0, 220.0],
        };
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
}
