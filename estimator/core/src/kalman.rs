//! An estimator built to beat the paper's where control needs it: the adapted model.
//!
//! Eq. 1 is linear in a and c once b and d are fixed: `tau = a s(pw) + c` with
//! `s = 1 / (1 + exp(-b (pw - d)))`. Calibration fixes b and d (the paper notes b changes within
//! about 10%); a Kalman filter tracks `[a, c]` as a random walk. The measurement row `[s(pw), 1]`
//! makes the filter learn about a only while the pulse width recruits the muscle and about c at
//! rest: parameters diffuse everywhere but are corrected only where the data carries information
//! about them. Exact, two-by-two, no random draws (Zhang et al. 2011 use a forgetting-factor
//! Kalman filter in the same spirit).
//!
//! A sample with a non-finite pulse width or torque is skipped whole and counted (see
//! [`crate::input`]): not even the covariance grows, so the estimates after it are those of a
//! run without it.

use fes_shared::config::Kalman as KalmanConfig;
use fes_shared::model::{self, Params};

/// One step's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KalmanEstimate {
    /// Eq. 1 with the parameters before this sample: what the controller would have predicted.
    pub tau_model_nm: f64,
    /// Eq. 1 with the parameters after this sample.
    pub tau_post_nm: f64,
    /// Parameters after this sample, `[a, b, c, d]`.
    pub x: Params,
}

#[derive(Debug, Clone, PartialEq)]
pub struct KalmanModel {
    b: f64,
    d: f64,
    /// `[a, c]` and its covariance.
    theta: [f64; 2],
    p: [[f64; 2]; 2],
    q: [f64; 2],
    r: f64,
    /// Samples skipped for a non-finite input.
    skipped: u64,
}

impl KalmanModel {
    pub fn new(cfg: &KalmanConfig, x0: Params) -> Self {
        let [a, b, c, d] = x0;
        Self {
            b,
            d,
            theta: [a, c],
            p: [
                [cfg.initial_sd[0].powi(2), 0.0],
                [0.0, cfg.initial_sd[1].powi(2)],
            ],
            q: [cfg.process_sd[0].powi(2), cfg.process_sd[1].powi(2)],
            r: cfg.measurement_sd_nm.powi(2),
            skipped: 0,
        }
    }

    pub fn params(&self) -> Params {
        [self.theta[0], self.b, self.theta[1], self.d]
    }

    /// Samples skipped so far because their pulse width or torque was not finite.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// One sample: pulse width `pw_us` applied, torque `z_nm` measured. None, and no change to
    /// the filter, if either is not finite.
    pub fn step(&mut self, pw_us: f64, z_nm: f64) -> Option<KalmanEstimate> {
        if !crate::input::usable(pw_us, z_nm) {
            self.skipped += 1;
            return None;
        }
        self.p[0][0] += self.q[0];
        self.p[1][1] += self.q[1];
        let tau_model_nm = model::torque(&self.params(), pw_us);
        let s = 1.0 / (1.0 + (-self.b * (pw_us - self.d)).exp());
        let h = [s, 1.0];
        let ph = [
            self.p[0][0] * h[0] + self.p[0][1] * h[1],
            self.p[1][0] * h[0] + self.p[1][1] * h[1],
        ];
        let innovation_var = h[0] * ph[0] + h[1] * ph[1] + self.r;
        let k = [ph[0] / innovation_var, ph[1] / innovation_var];
        let innovation = z_nm - tau_model_nm;
        if innovation.is_finite() {
            self.theta[0] += k[0] * innovation;
            self.theta[1] += k[1] * innovation;
            // Joseph-free form is enough at this size; keep P symmetric.
            let p = self.p;
            for i in 0..2 {
                for j in 0..2 {
                    self.p[i][j] = p[i][j] - k[i] * ph[j];
                }
            }
            let off = 0.5 * (self.p[0][1] + self.p[1][0]);
            self.p[0][1] = off;
            self.p[1][0] = off;
        }
        let x = self.params();
        Some(KalmanEstimate {
            tau_model_nm,
            tau_post_nm: model::torque(&x, pw_us),
            x,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_tracks_a_fall_of_a_and_only_learns_a_while_stimulating() {
        let cfg = KalmanConfig::default();
        let x0 = [3.0, 0.035, 0.0, 200.0];
        let mut kf = KalmanModel::new(&cfg, x0);
        // Rest only: a must not move (nothing about it is observed).
        for _ in 0..1000 {
            kf.step(0.0, 0.0).unwrap();
        }
        assert!(
            (kf.params()[0] - 3.0).abs() < 0.05,
            "a moved at rest: {}",
            kf.params()[0]
        );
        // Stimulation at a muscle 40% weaker.
        let weak = [1.8, 0.035, 0.0, 200.0];
        for k in 0..3000 {
            let pw = if k % 400 < 300 { 250.0 } else { 0.0 };
            kf.step(pw, model::torque(&weak, pw)).unwrap();
        }
        assert!((kf.params()[0] - 1.8).abs() < 0.1, "a = {}", kf.params()[0]);
    }

    /// NaN and infinities in torque and in pulse width: skipped and counted; the covariance does
    /// not grow over them, so what follows equals a run without them, bit for bit.
    #[test]
    fn non_finite_inputs_are_skipped_and_change_nothing() {
        let cfg = KalmanConfig::default();
        let x0 = [3.0, 0.035, 0.0, 200.0];
        let (mut clean, mut dirty) = (KalmanModel::new(&cfg, x0), KalmanModel::new(&cfg, x0));
        let weak = [2.0, 0.035, 0.1, 200.0];
        let bad = [
            (f64::NAN, 1.0),
            (250.0, f64::NAN),
            (f64::INFINITY, 1.0),
            (250.0, -f64::INFINITY),
        ];
        for k in 0..2000 {
            if k % 300 == 7 {
                for (pw, z) in bad {
                    assert_eq!(dirty.step(pw, z), None, "pw {pw} z {z}");
                }
            }
            let pw = if k % 400 < 300 { 250.0 } else { 0.0 };
            let z = model::torque(&weak, pw);
            let (a, b) = (clean.step(pw, z).unwrap(), dirty.step(pw, z).unwrap());
            assert!(b.x.iter().all(|v| v.is_finite()), "tick {k}: {b:?}");
            assert_eq!(a, b, "tick {k}");
        }
        assert_eq!(clean, {
            let mut d = dirty.clone();
            d.skipped = 0;
            d
        });
        assert_eq!(dirty.skipped(), 7 * bad.len() as u64);
    }
}
