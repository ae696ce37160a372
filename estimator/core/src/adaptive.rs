//! The `adaptive` kind: eq. 1 whose parameters follow the muscle's activation lag and its fatigue.
//!
//! Why: on the virtual subject most of what the static curve, the paper's filter and the `kalman`
//! kind miss is not fatigue but time. The force builds up and decays behind the pulse width with
//! time constants of about 0.05-0.3 s (Ding's `tau1 + tau2 CN/(Km + CN)`), so on every 150 ms
//! ramp step the torque trails the curve. A curve fitted afresh to each stimulation with hindsight
//! still misses 0.13 N.m (mild) of it; the same curve behind a first-order lag of 0.15-0.2 s
//! misses 0.03-0.04 N.m. So each model here is eq. 1 behind a lag:
//!
//! - activation `g <- g + alpha (s(pw) - g)`, `s(pw) = 1 / (1 + exp(-b (pw - d)))`, with
//!   `alpha = 1 - exp(-dt / T)` for a candidate time constant T (T = 0: no lag, `g = s(pw)`);
//! - torque `a g + c`, linear in `[a, c]`: a Kalman filter over them (b, d from calibration) with
//!   the measurement row `[g, 1]`, as the `kalman` kind has, a's random walk scaled by the
//!   activation (fatigue moves a under force; a tenth of it at rest, for recovery).
//!
//! The lag differs between people and muscles (and an electromechanical delay looks like more of
//! it), so the kind runs a bank of candidate time constants (`[estimator.adaptive] lags_s`) plus
//! the static calibration itself, and weights them by their predictive likelihood over the last
//! `memory_s` (a multiple-model estimator: the Rao-Blackwellised idea of Section 5 with the
//! non-linear part, the lag, on a fixed grid instead of particles, so there are no random draws
//! and the result is the same on every run). The static model in the bank is what keeps the kind
//! from doing worse than the calibration for long: when it predicts best, it carries the weight.
//!
//! What eq. 2 inverts: eq. 1 with the parameters `[a, b, c, d']`, where a and c are the
//! weighted mixture's and `d' = d + pw - pw_g` carries the lag: `pw_g` is the pulse width whose
//! steady-state response equals the mixture's activation now (clamped to 0-500 us, the
//! stimulator's range), so that eq. 1 at this sample's pulse width gives the mixture's torque. At
//! rest and in steady stimulation `d' = d`; on a rising ramp `d' > d` (the muscle acts as if its
//! curve had moved right by how far its activation trails the command). `x_pf` holds the
//! steady-state curve `[a, b, c, d]` after the sample.
//!
//! The step allocates nothing (fixed arrays of at most [`MAX_MODELS`]) and reads no clock.

use fes_shared::config::{ADAPTIVE_MAX_LAGS, Adaptive as AdaptiveConfig, TICK_S};
use fes_shared::model::{self, Params};

/// Lag models at most, plus the static calibration.
pub const MAX_MODELS: usize = ADAPTIVE_MAX_LAGS + 1;

/// Largest innovation a model learns from (N.m): far beyond any elbow torque, it only keeps a
/// corrupt sample's arithmetic finite.
const MAX_INNOVATION_NM: f64 = 100.0;

/// Pulse-width range over which the activation is mapped back into `d'` (us): the stimulator's.
const PW_RANGE_US: (f64, f64) = (0.0, 500.0);

/// One step's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptiveEstimate {
    /// Eq. 1 with [`Self::x_model`] at this sample's pulse width: the torque predicted before
    /// the sample was seen.
    pub tau_model_nm: f64,
    /// The mixture's torque after the sample.
    pub tau_post_nm: f64,
    /// `[a, b, c, d']` before the sample: what eq. 2 inverts (the lag in d').
    pub x_model: Params,
    /// The steady-state curve `[a, b, c, d]` after the sample.
    pub x_steady: Params,
}

/// The bank of lag models and the static calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptiveModel {
    /// The calibration: b and d for every model, and the static model itself.
    x_cal: Params,
    /// Lag models in use (the static one is index `lags`).
    lags: usize,
    /// Activation filter gain per tick of each lag model.
    alpha: [f64; ADAPTIVE_MAX_LAGS],
    /// Activation of each lag model (0-1).
    g: [f64; ADAPTIVE_MAX_LAGS],
    /// `[a, c]` of each lag model and its covariance.
    theta: [[f64; 2]; ADAPTIVE_MAX_LAGS],
    p: [[[f64; 2]; 2]; ADAPTIVE_MAX_LAGS],
    /// Discounted predictive log-likelihood of each model, the static one last.
    loglik: [f64; MAX_MODELS],
    q: [f64; 2],
    r: f64,
    /// Per-tick factor on the log-likelihoods.
    forget: f64,
    /// The models' weights from the log-likelihoods, kept between steps.
    w: [f64; MAX_MODELS],
    /// The activation at the ends of the stimulator's range, `s(0)` and `s(500 us)`.
    s_range: (f64, f64),
    /// Samples skipped for a non-finite input.
    skipped: u64,
}

fn logistic(b: f64, d: f64, pw_us: f64) -> f64 {
    1.0 / (1.0 + (-b * (pw_us - d)).exp())
}

impl AdaptiveModel {
    /// The bank starting from the calibration `x0`, every model rested (activation at rest) and
    /// equally weighted.
    pub fn new(cfg: &AdaptiveConfig, x0: Params) -> Self {
        let [a, b, c, d] = x0;
        let lags = cfg.lags_s.len().min(ADAPTIVE_MAX_LAGS);
        let mut alpha = [1.0; ADAPTIVE_MAX_LAGS];
        for (al, t) in alpha.iter_mut().zip(&cfg.lags_s) {
            if *t > 0.0 {
                *al = 1.0 - (-TICK_S / t).exp();
            }
        }
        let p0 = [
            [cfg.initial_sd[0].powi(2), 0.0],
            [0.0, cfg.initial_sd[1].powi(2)],
        ];
        Self {
            x_cal: x0,
            lags,
            alpha,
            g: [logistic(b, d, 0.0); ADAPTIVE_MAX_LAGS],
            theta: [[a, c]; ADAPTIVE_MAX_LAGS],
            p: [p0; ADAPTIVE_MAX_LAGS],
            loglik: [0.0; MAX_MODELS],
            q: [cfg.process_sd[0].powi(2), cfg.process_sd[1].powi(2)],
            r: cfg.measurement_sd_nm.powi(2),
            forget: (-TICK_S / cfg.memory_s).exp(),
            w: {
                let mut w = [0.0; MAX_MODELS];
                w[..=lags].fill(1.0 / (lags + 1) as f64);
                w
            },
            s_range: (logistic(b, d, PW_RANGE_US.0), logistic(b, d, PW_RANGE_US.1)),
            skipped: 0,
        }
    }

    /// Samples skipped so far because their pulse width or torque was not finite.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Each model's weight now, the static calibration's last (`lags + 1` values summing to 1).
    pub fn weights(&self) -> ([f64; MAX_MODELS], usize) {
        (self.w, self.lags + 1)
    }

    /// The weights from the log-likelihoods.
    fn reweigh(&mut self) {
        let n = self.lags + 1;
        let w = &mut self.w;
        let top = self.loglik[..n]
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        let mut sum = 0.0;
        for (wi, l) in w[..n].iter_mut().zip(&self.loglik[..n]) {
            *wi = (l - top).exp();
            sum += *wi;
        }
        for wi in &mut w[..n] {
            *wi /= sum;
        }
    }

    /// The weighted `[a, c]` and torque at pulse width `pw_us` with activation `s` for the
    /// static model, from the models' present state.
    fn mixture(&self, w: &[f64; MAX_MODELS], s: f64) -> (f64, f64, f64) {
        let (a0, c0) = (self.x_cal[0], self.x_cal[2]);
        let ws = w[self.lags];
        let (mut a, mut c, mut tau) = (ws * a0, ws * c0, ws * (a0 * s + c0));
        let models = self.theta.iter().zip(&self.g).take(self.lags);
        for (wi, (&[ai, ci], gi)) in w.iter().zip(models) {
            a += wi * ai;
            c += wi * ci;
            tau += wi * (ai * gi + ci);
        }
        (a, c, tau)
    }

    /// `[a, b, c, d']` whose eq. 1 at `pw_us` is `tau` (see the module doc); d' = d when a is
    /// not positive or the mapping is not finite.
    fn lagged_params(&self, a: f64, c: f64, tau: f64, pw_us: f64) -> Params {
        let [_, b, _, d] = self.x_cal;
        let (lo, hi) = (logistic(b, d, PW_RANGE_US.0), logistic(b, d, PW_RANGE_US.1));
        let mut d_lag = d;
        if a > 0.0 && b > 0.0 {
            let g = ((tau - c) / a).clamp(lo, hi);
            let pw_g = d + (g / (1.0 - g)).ln() / b;
            let shifted = d + pw_us - pw_g;
            if shifted.is_finite() {
                d_lag = shifted;
            }
        }
        [a, b, c, d_lag]
    }

    /// One sample: pulse width `pw_us` applied, torque `z_nm` measured. None, and no change to
    /// any model, if either is not finite.
    pub fn step(&mut self, pw_us: f64, z_nm: f64) -> Option<AdaptiveEstimate> {
        if !crate::input::usable(pw_us, z_nm) {
            self.skipped += 1;
            return None;
        }
        let [_, b, _, d] = self.x_cal;
        let s = logistic(b, d, pw_us);
        for i in 0..self.lags {
            self.g[i] += self.alpha[i] * (s - self.g[i]);
            // Fatigue moves a under force; recovery, slower, at rest.
            self.p[i][0][0] += self.q[0] * self.g[i].max(0.1);
            self.p[i][1][1] += self.q[1];
        }

        // Prediction before the sample: what the controller would have used.
        let (a, c, tau) = self.mixture(&self.w, s);
        let x_model = self.lagged_params(a, c, tau, pw_us);
        let tau_model_nm = model::torque(&x_model, pw_us);

        // Likelihoods, then the Kalman update of every lag model.
        let static_innovation =
            (z_nm - model::torque(&self.x_cal, pw_us)).clamp(-MAX_INNOVATION_NM, MAX_INNOVATION_NM);
        self.loglik[self.lags] = self.forget * self.loglik[self.lags]
            - 0.5 * (static_innovation * static_innovation / self.r + self.r.ln());
        for i in 0..self.lags {
            let h = [self.g[i], 1.0];
            let p = self.p[i];
            let ph = [
                p[0][0] * h[0] + p[0][1] * h[1],
                p[1][0] * h[0] + p[1][1] * h[1],
            ];
            let var = h[0] * ph[0] + h[1] * ph[1] + self.r;
            let [ai, ci] = self.theta[i];
            let innovation = (z_nm - (ai * h[0] + ci)).clamp(-MAX_INNOVATION_NM, MAX_INNOVATION_NM);
            self.loglik[i] =
                self.forget * self.loglik[i] - 0.5 * (innovation * innovation / var + var.ln());
            let k = [ph[0] / var, ph[1] / var];
            self.theta[i] = [ai + k[0] * innovation, ci + k[1] * innovation];
            for (r, row) in self.p[i].iter_mut().enumerate() {
                for (col, v) in row.iter_mut().enumerate() {
                    *v = p[r][col] - k[r] * ph[col];
                }
            }
            let off = 0.5 * (self.p[i][0][1] + self.p[i][1][0]);
            self.p[i][0][1] = off;
            self.p[i][1][0] = off;
        }

        self.reweigh();
        let (a_post, c_post, tau_post_nm) = self.mixture(&self.w, s);
        Some(AdaptiveEstimate {
            tau_model_nm,
            tau_post_nm,
            x_model,
            x_steady: [a_post, b, c_post, d],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A muscle whose torque trails eq. 1 by a first-order lag of `lag_s`, fatiguing: a falls by
    /// a tenth of a percent per stimulating tick.
    fn lagged_trial(lag_s: f64, ticks: usize) -> Vec<(f64, f64)> {
        let (mut a, b, c, d) = (3.0, 0.035, 0.05, 200.0);
        let alpha = 1.0 - (-TICK_S / lag_s).exp();
        let mut tau = c;
        (0..ticks)
            .map(|k| {
                let phase = k % 1300;
                let pw = if phase < 300 {
                    300.0 * ((phase / 15) as f64 + 1.0) / 20.0
                } else {
                    0.0
                };
                if pw > 0.0 {
                    a *= 0.999;
                }
                tau += alpha * (model::torque(&[a, b, c, d], pw) - tau);
                (pw, tau)
            })
            .collect()
    }

    fn rmse(m: &mut AdaptiveModel, trial: &[(f64, f64)]) -> f64 {
        let sse: f64 = trial
            .iter()
            .map(|&(pw, z)| (m.step(pw, z).unwrap().tau_model_nm - z).powi(2))
            .sum();
        (sse / trial.len() as f64).sqrt()
    }

    #[test]
    fn it_finds_the_lag_and_follows_fatigue_far_better_than_the_static_curve() {
        let trial = lagged_trial(0.15, 13_000);
        let x0 = [3.0, 0.035, 0.05, 200.0];
        let mut m = AdaptiveModel::new(&AdaptiveConfig::default(), x0);
        // Ends at the top of the last stimulation's ramp, where the lags tell apart (at rest
        // every model predicts the same, and the weights even out).
        let trial = &trial[..13_000 - 1300 + 299];
        let adaptive = rmse(&mut m, trial);
        let static_sse: f64 = trial
            .iter()
            .map(|&(pw, z)| (model::torque(&x0, pw) - z).powi(2))
            .sum();
        let static_rmse = (static_sse / trial.len() as f64).sqrt();
        assert!(
            adaptive < 0.25 * static_rmse,
            "adaptive {adaptive:.4} vs static {static_rmse:.4} N.m"
        );
        assert_eq!(m.weights().1, 9, "eight lags and the static model");
        // The lags are what does it: the same bank without them (a Kalman filter over a, c
        // beside the static model) follows the fatigue but not the lag.
        let no_lag = AdaptiveConfig {
            lags_s: vec![0.0],
            ..AdaptiveConfig::default()
        };
        let without = rmse(&mut AdaptiveModel::new(&no_lag, x0), trial);
        assert!(
            adaptive < 0.5 * without,
            "adaptive {adaptive:.4} vs without lags {without:.4} N.m"
        );
    }

    #[test]
    fn the_reported_parameters_give_the_reported_torque_and_d_is_unshifted_at_rest() {
        let trial = lagged_trial(0.2, 3000);
        let mut m = AdaptiveModel::new(&AdaptiveConfig::default(), [3.0, 0.035, 0.05, 200.0]);
        for &(pw, z) in &trial {
            let e = m.step(pw, z).unwrap();
            assert_eq!(e.tau_model_nm, model::torque(&e.x_model, pw));
            assert!(e.x_model.iter().all(|v| v.is_finite()));
            assert_eq!(e.x_steady[3], 200.0);
        }
        // Long after the last stimulation every activation is back at rest: no lag left.
        let mut e = m.step(0.0, 0.05).unwrap();
        for _ in 0..3000 {
            e = m.step(0.0, 0.05).unwrap();
        }
        assert!((e.x_model[3] - 200.0).abs() < 1e-6, "{:?}", e.x_model);
    }

    /// On the calibration's own curve (no lag, no fatigue) the static model in the bank carries
    /// the weight, so the kind is not worse than the calibration.
    #[test]
    fn on_a_muscle_that_is_its_calibration_it_does_no_worse_than_the_calibration() {
        let x0 = [3.0, 0.035, 0.05, 200.0];
        let trial: Vec<(f64, f64)> = lagged_trial(0.15, 6000)
            .into_iter()
            .enumerate()
            .map(|(k, (pw, _))| (pw, model::torque(&x0, pw) + 0.02 * ((k % 5) as f64 - 2.0)))
            .collect();
        let mut m = AdaptiveModel::new(&AdaptiveConfig::default(), x0);
        let adaptive = rmse(&mut m, &trial);
        let static_sse: f64 = trial
            .iter()
            .map(|&(pw, z)| (model::torque(&x0, pw) - z).powi(2))
            .sum();
        let static_rmse = (static_sse / trial.len() as f64).sqrt();
        assert!(
            adaptive <= 1.05 * static_rmse,
            "adaptive {adaptive:.4} vs static {static_rmse:.4} N.m"
        );
    }

    /// NaN and infinities skipped and counted, changing nothing; absurd finite torques keep
    /// every output finite.
    #[test]
    fn bad_inputs_never_make_a_nan() {
        let x0 = [3.0, 0.035, 0.05, 200.0];
        let (mut clean, mut dirty) = (
            AdaptiveModel::new(&AdaptiveConfig::default(), x0),
            AdaptiveModel::new(&AdaptiveConfig::default(), x0),
        );
        for (k, &(pw, z)) in lagged_trial(0.1, 3000).iter().enumerate() {
            if k % 250 == 9 {
                for (bp, bz) in [(f64::NAN, 1.0), (pw, f64::NAN), (f64::INFINITY, z)] {
                    assert_eq!(dirty.step(bp, bz), None);
                }
            }
            assert_eq!(clean.step(pw, z), dirty.step(pw, z), "tick {k}");
        }
        assert_eq!(dirty.skipped(), 12 * 3);
        for z in [1e300, -1e300, 1e30, 0.0, f64::MAX, f64::MIN_POSITIVE] {
            for pw in [0.0, 250.0, 1e300] {
                let e = dirty.step(pw, z).unwrap();
                assert!(
                    e.tau_model_nm.is_finite()
                        && e.tau_post_nm.is_finite()
                        && e.x_model.iter().chain(&e.x_steady).all(|v| v.is_finite()),
                    "pw {pw} z {z}: {e:?}"
                );
            }
        }
    }
}
