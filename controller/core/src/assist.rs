//! Assist-as-needed (the paper's Section 6): the torque an exercise needs, split between FES and
//! the motor, with FES handed back to the motor as the muscle fatigues.
//!
//! Every tick: the exercise gives the reference angle and its derivatives; the arm model turns
//! them into the feed-forward torque, and position feedback on the measured angle adds what the
//! model missed (that part is the motor's: FES is too slow for feedback). FES is asked for its
//! share of the feed-forward torque, and eq. 2 with the estimator's smoothed parameters gives the
//! pulse width. The motor supplies the rest: needed minus the FES torque eq. 1 predicts at that
//! pulse width, minus the estimator's current error (`tau_pf - tau_model`). Both outputs are
//! rate-limited so that the person feels neither step.
//!
//! Time is the tick index from the start of the exercise, never the wall clock, so an assist
//! session is the same at any time scale and on a replay.

use fes_shared::arm::{AngleRates, ArmModel, RATE_CUTOFF_HZ};
use fes_shared::config::{Assist as AssistConfig, Exercise, Safety, TICK_S};
use fes_shared::messages::{Estimate, Sample, command_flags, estimate_flags};
use fes_shared::model::{self, Params};

/// The exercise's reference at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    pub theta_rad: f64,
    pub omega_rad_s: f64,
    pub alpha_rad_s2: f64,
    /// FES helps in this part of the exercise.
    pub fes_phase: bool,
}

/// The exercise as a function of time since it started (s); `start_rad` is where the arm was.
pub fn reference(cfg: &AssistConfig, start_rad: f64, t_s: f64) -> Reference {
    let w = std::f64::consts::TAU / cfg.period_s;
    let in_first_half = (t_s / cfg.period_s).fract() < 0.5;
    match cfg.exercise {
        Exercise::Flexion => {
            // min + range (1 - cos wt) / 2: starts at rest at the bottom, flexes for half a
            // period, extends for the other half.
            let half_range = 0.5 * (cfg.max_angle_rad - cfg.min_angle_rad);
            Reference {
                theta_rad: cfg.min_angle_rad + half_range * (1.0 - (w * t_s).cos()),
                omega_rad_s: half_range * w * (w * t_s).sin(),
                alpha_rad_s2: half_range * w * w * (w * t_s).cos(),
                fes_phase: in_first_half,
            }
        }
        Exercise::Hold => {
            // Half a period to move from where the arm was to the hold angle, then hold.
            let move_s = 0.5 * cfg.period_s;
            let delta = cfg.hold_angle_rad - start_rad;
            let (theta, omega, alpha) = if t_s < move_s {
                let v = std::f64::consts::PI / move_s;
                (
                    start_rad + 0.5 * delta * (1.0 - (v * t_s).cos()),
                    0.5 * delta * v * (v * t_s).sin(),
                    0.5 * delta * v * v * (v * t_s).cos(),
                )
            } else {
                (cfg.hold_angle_rad, 0.0, 0.0)
            };
            Reference {
                theta_rad: theta,
                omega_rad_s: omega,
                alpha_rad_s2: alpha,
                fes_phase: in_first_half,
            }
        }
    }
}

/// FES torque capacity of a model at `pw_us`: eq. 1 above its zero-drive offset (N.m).
pub fn capacity_nm(x: &Params, pw_us: f64) -> f64 {
    model::torque(x, pw_us) - model::torque(x, 0.0)
}

/// Where fatigue management is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FatigueState {
    /// FES gets its share, less as the index falls below `shift_below`.
    Active,
    /// FES rests until this exercise time (s); the motor does everything.
    Resting { until_s: f64 },
    /// Back from a rest since this time (s): the share ramps up and the index is not judged
    /// until the estimator has seen the recovered muscle.
    Resuming { since_s: f64 },
}

/// The share of FES as fatigue changes it (or not, in a fixed-share session).
#[derive(Debug, Clone)]
pub struct FatigueManager {
    base_share: f64,
    managed: bool,
    shift_below: f64,
    rest_below: f64,
    rest_s: f64,
    resume_s: f64,
    state: FatigueState,
    index: f64,
    rests: u32,
}

impl FatigueManager {
    pub fn new(cfg: &AssistConfig) -> Self {
        Self {
            base_share: cfg.fes_share,
            managed: cfg.fatigue_managed,
            shift_below: cfg.shift_below,
            rest_below: cfg.rest_below,
            rest_s: cfg.rest_s,
            resume_s: cfg.resume_s,
            state: FatigueState::Active,
            index: 1.0,
            rests: 0,
        }
    }

    pub fn state(&self) -> FatigueState {
        self.state
    }

    /// The last fatigue index judged (1 = as calibrated).
    pub fn index(&self) -> f64 {
        self.index
    }

    /// Rests taken so far.
    pub fn rests(&self) -> u32 {
        self.rests
    }

    /// A new fatigue index, measured at exercise time `t_s`.
    pub fn observe(&mut self, index: f64, t_s: f64) {
        if !(self.managed && index.is_finite()) {
            return;
        }
        if let FatigueState::Active = self.state {
            self.index = index;
            if index <= self.rest_below {
                self.state = FatigueState::Resting {
                    until_s: t_s + self.rest_s,
                };
                self.rests += 1;
            }
        }
    }

    /// FES share at exercise time `t_s` (advances rest and resumption).
    pub fn share(&mut self, t_s: f64) -> f64 {
        if !self.managed {
            return self.base_share;
        }
        match self.state {
            FatigueState::Active => {
                let scale = (self.index - self.rest_below) / (self.shift_below - self.rest_below);
                self.base_share * scale.clamp(0.0, 1.0)
            }
            FatigueState::Resting { until_s } => {
                if t_s >= until_s {
                    self.state = FatigueState::Resuming { since_s: t_s };
                }
                0.0
            }
            FatigueState::Resuming { since_s } => {
                let ramp = if self.resume_s > 0.0 {
                    ((t_s - since_s) / self.resume_s).min(1.0)
                } else {
                    1.0
                };
                if ramp >= 1.0 {
                    self.state = FatigueState::Active;
                    self.index = 1.0;
                }
                self.base_share * ramp
            }
        }
    }
}

/// Moves `from` toward `to` by at most `step`.
fn rate_limit(from: f64, to: f64, step: f64) -> f64 {
    from + (to - from).clamp(-step, step)
}

/// What assist commands for one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AssistOutput {
    pub pw_us: f64,
    pub motor_nm: f64,
    pub needed_nm: f64,
    pub fes_target_nm: f64,
    pub fes_share: f64,
    /// `command_flags` bits.
    pub flags: u32,
}

/// The assist controller of one exercise, from its first tick.
#[derive(Debug, Clone)]
pub struct Assist {
    cfg: AssistConfig,
    arm: ArmModel,
    pw_max_us: f64,
    motor_max_nm: f64,
    rates: AngleRates,
    fatigue: FatigueManager,
    /// The calibrated model: the reference of the fatigue index.
    x_cal: Params,
    start_seq: u64,
    start_rad: f64,
    pw_us: f64,
    motor_nm: f64,
}

impl Assist {
    /// Starts the exercise at `sample` with the calibrated model `x_cal`; `pw_us` is the pulse
    /// width commanded last (the rate limit starts from it) and the motor takes over from the
    /// SEA torque the sample measured.
    pub fn start(
        cfg: &AssistConfig,
        arm: ArmModel,
        safety: &Safety,
        x_cal: Params,
        sample: &Sample,
        pw_us: f64,
    ) -> Self {
        Self {
            cfg: cfg.clone(),
            arm,
            pw_max_us: safety.pw_max_us,
            motor_max_nm: safety.motor_max_nm,
            rates: AngleRates::new(RATE_CUTOFF_HZ),
            fatigue: FatigueManager::new(cfg),
            x_cal,
            start_seq: sample.seq,
            start_rad: if sample.elbow_rad.is_finite() {
                sample.elbow_rad
            } else {
                cfg.min_angle_rad
            },
            pw_us,
            motor_nm: if sample.tau_a_nm.is_finite() {
                sample.tau_a_nm
            } else {
                0.0
            },
        }
    }

    /// Stimulation and the motor's torque were stopped by something else (an interlock trip,
    /// safe mode): the rate limits start again from what is applied now, so that neither jumps
    /// back to where the exercise had left it.
    pub fn interrupt(&mut self, sample: &Sample) {
        self.pw_us = 0.0;
        if sample.tau_a_nm.is_finite() {
            self.motor_nm = sample.tau_a_nm;
        }
    }

    pub fn fatigue(&self) -> &FatigueManager {
        &self.fatigue
    }

    /// The exercise's reference at exercise time `t_s`.
    pub fn reference(&self, t_s: f64) -> Reference {
        reference(&self.cfg, self.start_rad, t_s)
    }

    /// Exercise time of a sample (s).
    pub fn time_s(&self, sample: &Sample) -> f64 {
        sample.seq.saturating_sub(self.start_seq) as f64 * TICK_S
    }

    /// Command for `sample`. `estimate` is its estimate if one arrived in time; without a
    /// usable one FES is 0 at once (not ramped) and the motor takes the whole needed torque.
    pub fn step(&mut self, sample: &Sample, estimate: Option<&Estimate>) -> AssistOutput {
        let mut flags = 0;
        let t = self.time_s(sample);
        let r = reference(&self.cfg, self.start_rad, t);
        let (feed_forward, needed) = self.needed_torque(&r, sample.elbow_rad);
        let usable = usable_estimate(estimate, &mut flags);

        if let Some(e) = usable
            && sample.pw_us > 0.0
        {
            let cal = capacity_nm(&self.x_cal, self.cfg.index_pw_us);
            if cal > 0.0 {
                self.fatigue
                    .observe(capacity_nm(&e.x_avg, self.cfg.index_pw_us) / cal, t);
            }
        }
        // Advanced every tick (rests end on time), used only in the FES part of the exercise.
        let share = self.fatigue.share(t);
        let share = if r.fes_phase { share } else { 0.0 };
        if matches!(self.fatigue.state(), FatigueState::Resting { .. }) {
            flags |= command_flags::FES_REST;
        }
        let fes_target = share * feed_forward.max(0.0);

        let (pw, fes_predicted, error) = match usable {
            Some(e) => self.fes_drive(e, sample, fes_target, &mut flags),
            None => (0.0, 0.0, 0.0),
        };
        self.pw_us = pw;
        let motor_wanted = needed - fes_predicted - error;
        self.motor_nm = rate_limit(
            self.motor_nm,
            motor_wanted,
            self.cfg.motor_rate_nm_per_s * TICK_S,
        )
        .clamp(-self.motor_max_nm, self.motor_max_nm);
        AssistOutput {
            pw_us: pw,
            motor_nm: self.motor_nm,
            needed_nm: needed,
            fes_target_nm: fes_target,
            fes_share: share,
            flags,
        }
    }

    /// The torque the reference `r` needs with the elbow measured at `elbow_rad`: the arm's
    /// inverse dynamics (feed-forward) plus PD feedback on the measured motion. Returns
    /// (feed-forward, needed).
    fn needed_torque(&mut self, r: &Reference, elbow_rad: f64) -> (f64, f64) {
        let motion = self.rates.update(elbow_rad);
        let (theta, omega) = motion.map_or((r.theta_rad, r.omega_rad_s), |m| {
            (m.theta_rad, m.omega_rad_s)
        });
        let feed_forward = self
            .arm
            .inverse_dynamics(r.theta_rad, r.omega_rad_s, r.alpha_rad_s2);
        let feedback = self.cfg.kp_nm_per_rad * (r.theta_rad - theta)
            + self.cfg.kd_nms_per_rad * (r.omega_rad_s - omega);
        (feed_forward, feed_forward + feedback)
    }

    /// FES for `fes_target` N.m with estimate `e`: eq. 2 inverted, rate limited. Returns (pulse
    /// width, the FES torque it predicts, the estimator's error at the sample's pulse width) for
    /// the motor to make up.
    fn fes_drive(
        &self,
        e: &Estimate,
        sample: &Sample,
        fes_target: f64,
        flags: &mut u32,
    ) -> (f64, f64, f64) {
        // Back from a rest the estimator's parameters still describe the tired muscle it saw
        // last: inverting them would over-stimulate the recovered one (measured: three times the
        // asked torque). Until it has seen the muscle again, the calibrated model is the better
        // guess, and errs on the side of too little.
        let x = match self.fatigue.state() {
            FatigueState::Resuming { .. } => self.x_cal,
            _ => e.x_avg,
        };
        let wanted = if fes_target > 0.0 {
            match model::inverse_clamped(
                &x,
                model::torque(&x, 0.0) + fes_target,
                self.cfg.inverse_margin,
            ) {
                Ok(pw) => pw.clamp(0.0, self.pw_max_us),
                Err(_) => {
                    *flags |= command_flags::ESTIMATE_INVALID;
                    0.0
                }
            }
        } else {
            0.0
        };
        let pw = if *flags & command_flags::ESTIMATE_INVALID != 0 {
            0.0
        } else {
            rate_limit(self.pw_us, wanted, self.cfg.pw_rate_us_per_s * TICK_S)
        };
        let predicted = if pw > 0.0 { capacity_nm(&x, pw) } else { 0.0 };
        // The estimator's error at the pulse width this sample was taken with:
        // `tau_pf - tau_model` when the model is x_avg.
        let error = if sample.pw_us > 0.0 {
            (e.tau_pf_nm - model::torque(&x, sample.pw_us)).clamp(-x[0].abs(), x[0].abs())
        } else {
            0.0
        };
        (pw, predicted, error)
    }
}

/// The estimate if it can be used: late or invalid ones are flagged in `flags` and not used.
fn usable_estimate<'e>(estimate: Option<&'e Estimate>, flags: &mut u32) -> Option<&'e Estimate> {
    match estimate {
        None => {
            *flags |= command_flags::ESTIMATE_LATE;
            None
        }
        Some(e) if e.flags & (estimate_flags::INVALID | estimate_flags::UNCALIBRATED) != 0 => {
            *flags |= command_flags::ESTIMATE_INVALID;
            None
        }
        Some(e) => Some(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fes_shared::config::Subject;

    const X: Params = [3.0, 0.03, 0.0, 220.0];

    fn assist(cfg: &AssistConfig) -> Assist {
        let start = Sample {
            seq: 1000,
            elbow_rad: cfg.min_angle_rad,
            ..Sample::default()
        };
        Assist::start(
            cfg,
            ArmModel::from_config(&Subject::default()),
            &Safety::default(),
            X,
            &start,
            0.0,
        )
    }

    /// A sample on the reference at exercise tick `k` (the exercise starts at tick 1000),
    /// stimulated at `pw_us`.
    fn on_reference(cfg: &AssistConfig, k: u64, pw_us: f64) -> Sample {
        let r = reference(cfg, cfg.min_angle_rad, k as f64 * TICK_S);
        Sample {
            seq: 1000 + k,
            elbow_rad: r.theta_rad,
            pw_us,
            ..Sample::default()
        }
    }

    /// A perfect estimate for `s`: the particle filter agrees with eq. 1 of `x`.
    fn estimate(x: Params, s: &Sample) -> Estimate {
        let tau = model::torque(&x, s.pw_us);
        Estimate {
            seq: s.seq,
            x_avg: x,
            x_pf: x,
            tau_pf_nm: tau,
            tau_model_nm: tau,
            ..Estimate::default()
        }
    }

    #[test]
    fn flexion_reference_starts_at_rest_and_reaches_the_top_at_half_period() {
        let cfg = AssistConfig::default();
        let r0 = reference(&cfg, 0.0, 0.0);
        assert_eq!((r0.theta_rad, r0.omega_rad_s), (cfg.min_angle_rad, 0.0));
        assert!(r0.fes_phase);
        let top = reference(&cfg, 0.0, cfg.period_s / 2.0);
        assert!((top.theta_rad - cfg.max_angle_rad).abs() < 1e-12);
        assert!(!reference(&cfg, 0.0, cfg.period_s * 0.75).fes_phase);
    }

    #[test]
    fn hold_reference_moves_smoothly_to_the_angle_and_stays() {
        let cfg = AssistConfig {
            exercise: Exercise::Hold,
            ..AssistConfig::default()
        };
        let r = reference(&cfg, 0.3, 0.0);
        assert_eq!((r.theta_rad, r.omega_rad_s), (0.3, 0.0));
        let held = reference(&cfg, 0.3, cfg.period_s * 3.2);
        assert_eq!(held.theta_rad, cfg.hold_angle_rad);
        assert_eq!((held.omega_rad_s, held.alpha_rad_s2), (0.0, 0.0));
    }

    #[test]
    fn fes_gets_its_share_and_the_motor_the_rest_through_eq2() {
        let cfg = AssistConfig::default();
        let mut a = assist(&cfg);
        let arm = ArmModel::from_config(&Subject::default());
        // Well into the flexion half, stimulating steadily, with a perfect model.
        let mut out = AssistOutput::default();
        let mut pw = 0.0;
        for k in 0..200 {
            let s = on_reference(&cfg, k, pw);
            out = a.step(&s, Some(&estimate(X, &s)));
            pw = out.pw_us;
        }
        let r = reference(&cfg, cfg.min_angle_rad, 199.0 * TICK_S);
        let ff = arm.inverse_dynamics(r.theta_rad, r.omega_rad_s, r.alpha_rad_s2);
        assert!((out.fes_target_nm - cfg.fes_share * ff).abs() < 1e-9);
        // Eq. 2 gave the pulse width whose eq. 1 torque is the FES target...
        assert!((capacity_nm(&X, out.pw_us) - out.fes_target_nm).abs() < 1e-6);
        // ...and the motor supplies what FES does not (on the reference no feedback is needed
        // beyond the filter's lag).
        assert!(
            (out.motor_nm - (out.needed_nm - out.fes_target_nm)).abs() < 0.05,
            "{out:?}"
        );
        assert!(out.flags == 0);
    }

    #[test]
    fn the_estimators_error_moves_to_the_motor() {
        let cfg = AssistConfig::default();
        let run = |error_nm: f64| {
            let mut a = assist(&cfg);
            let mut out = AssistOutput::default();
            for k in 0..200 {
                let s = on_reference(&cfg, k, 200.0);
                let perfect = estimate(X, &s);
                let e = Estimate {
                    tau_pf_nm: perfect.tau_pf_nm + error_nm,
                    ..perfect
                };
                out = a.step(&s, Some(&e));
            }
            out.motor_nm
        };
        // The muscle gives 0.3 N.m more than the model says: the motor gives 0.3 N.m less.
        assert!((run(0.0) - run(0.3) - 0.3).abs() < 1e-9);
    }

    #[test]
    fn without_a_usable_estimate_fes_stops_at_once_and_the_motor_takes_over() {
        let cfg = AssistConfig::default();
        let mut a = assist(&cfg);
        let mut pw = 0.0;
        for k in 0..150 {
            let s = on_reference(&cfg, k, pw);
            pw = a.step(&s, Some(&estimate(X, &s))).pw_us;
        }
        assert!(pw > 150.0);
        let s = on_reference(&cfg, 150, pw);
        let late = a.step(&s, None);
        assert_eq!(late.pw_us, 0.0);
        assert!(late.flags & command_flags::ESTIMATE_LATE != 0);
        let nan = Estimate {
            x_avg: [f64::NAN; 4],
            flags: estimate_flags::INVALID,
            ..estimate(X, &s)
        };
        let invalid = a.step(&on_reference(&cfg, 151, 0.0), Some(&nan));
        assert_eq!(invalid.pw_us, 0.0);
        assert!(invalid.flags & command_flags::ESTIMATE_INVALID != 0);
        // The motor ramps toward the whole needed torque.
        let mut out = invalid;
        for k in 152..260 {
            out = a.step(&on_reference(&cfg, k, 0.0), None);
        }
        assert!((out.motor_nm - out.needed_nm).abs() < 0.05, "{out:?}");
    }

    #[test]
    fn pulse_width_and_motor_torque_change_no_faster_than_their_limits() {
        let cfg = AssistConfig::default();
        let mut a = assist(&cfg);
        let (mut pw, mut motor) = (0.0, 0.0);
        for k in 0..2000 {
            let s = on_reference(&cfg, k, pw);
            let out = a.step(&s, Some(&estimate(X, &s)));
            assert!((out.pw_us - pw).abs() <= cfg.pw_rate_us_per_s * TICK_S + 1e-9);
            if k > 0 {
                assert!((out.motor_nm - motor).abs() <= cfg.motor_rate_nm_per_s * TICK_S + 1e-9);
            }
            assert!(out.pw_us <= Safety::default().pw_max_us);
            (pw, motor) = (out.pw_us, out.motor_nm);
        }
    }

    #[test]
    fn a_fatigued_muscle_hands_its_share_to_the_motor_then_rests_and_comes_back() {
        let cfg = AssistConfig::default();
        let mut a = assist(&cfg);
        let period = (cfg.period_s / TICK_S) as u64;
        let mut x = X;
        let mut shares = Vec::new();
        let mut k = 0;
        // The muscle loses capacity steadily; the controller sees it through x_avg.
        while a.fatigue().rests() == 0 {
            x[0] = X[0] * (1.0 - k as f64 * 1e-5);
            let s = on_reference(&cfg, k, 200.0);
            let out = a.step(&s, Some(&estimate(x, &s)));
            if k % period == period / 4 {
                shares.push(out.fes_share);
            }
            k += 1;
            assert!(k < 100_000, "never rested");
        }
        assert!(
            shares.windows(2).all(|w| w[1] <= w[0] + 1e-12),
            "the share only falls: {shares:?}"
        );
        assert!(shares[0] == cfg.fes_share && *shares.last().unwrap() < 0.2 * cfg.fes_share);
        let rest_start = k;
        // Resting: FES ramps down within half a second (the rate limit) and stays off for
        // rest_s, flagged; the motor carries the exercise.
        let mut out = AssistOutput::default();
        while (k - rest_start) as f64 * TICK_S < cfg.rest_s - 0.01 {
            let s = on_reference(&cfg, k, 0.0);
            out = a.step(&s, Some(&estimate(x, &s)));
            if k - rest_start >= 50 {
                assert_eq!(out.pw_us, 0.0);
            }
            assert!(out.flags & command_flags::FES_REST != 0);
            k += 1;
        }
        // Then the share comes back (the muscle has recovered: x as calibrated again).
        let mut back = 0.0f64;
        for _ in 0..(cfg.resume_s / TICK_S) as u64 + 2 * period {
            let s = on_reference(&cfg, k, 200.0);
            out = a.step(&s, Some(&estimate(X, &s)));
            back = back.max(out.fes_share);
            k += 1;
        }
        assert_eq!(back, cfg.fes_share);
        assert_eq!(a.fatigue().state(), FatigueState::Active);
        assert_eq!(out.flags & command_flags::FES_REST, 0);
    }

    #[test]
    fn back_from_a_rest_eq2_uses_the_calibration_not_the_tired_parameters() {
        let cfg = AssistConfig {
            rest_s: 6.0,
            resume_s: 30.0,
            ..AssistConfig::default()
        };
        let mut a = assist(&cfg);
        let tired = [X[0] * 0.5, X[1], X[2], X[3]];
        let mut k = 0;
        while a.fatigue().rests() == 0 {
            let s = on_reference(&cfg, k, 200.0);
            a.step(&s, Some(&estimate(tired, &s)));
            k += 1;
        }
        while !matches!(a.fatigue().state(), FatigueState::Resuming { .. }) {
            let s = on_reference(&cfg, k, 0.0);
            a.step(&s, Some(&estimate(tired, &s)));
            k += 1;
        }
        // Still told the tired parameters: 1.5 s into the next flexion half (the rate limit has
        // long caught up) the pulse width is the one the calibrated model needs for the target,
        // well below what the tired one would ask.
        let period = (cfg.period_s / TICK_S) as u64;
        let mut pw = 0.0;
        while k % period != 0 {
            let s = on_reference(&cfg, k, pw);
            pw = a.step(&s, Some(&estimate(tired, &s))).pw_us;
            k += 1;
        }
        let mut out = AssistOutput::default();
        for _ in 0..150 {
            let s = on_reference(&cfg, k, pw);
            out = a.step(&s, Some(&estimate(tired, &s)));
            pw = out.pw_us;
            k += 1;
        }
        assert!(matches!(a.fatigue().state(), FatigueState::Resuming { .. }));
        let offset = |x: &Params| model::torque(x, 0.0);
        let from_cal =
            model::inverse_clamped(&X, offset(&X) + out.fes_target_nm, cfg.inverse_margin).unwrap();
        let from_tired = model::inverse_clamped(
            &tired,
            offset(&tired) + out.fes_target_nm,
            cfg.inverse_margin,
        )
        .unwrap();
        assert!(out.fes_target_nm > 0.05, "{out:?}");
        assert!(
            (out.pw_us - from_cal).abs() < 5.0,
            "{out:?}: calibrated model {from_cal}"
        );
        assert!(from_tired > from_cal + 20.0, "{from_tired} vs {from_cal}");
    }

    #[test]
    fn a_fixed_share_ignores_fatigue() {
        let cfg = AssistConfig {
            fatigue_managed: false,
            ..AssistConfig::default()
        };
        let mut a = assist(&cfg);
        let tired = [1.0, X[1], X[2], X[3]];
        for k in 0..3000 {
            let s = on_reference(&cfg, k, 200.0);
            let out = a.step(&s, Some(&estimate(tired, &s)));
            if reference(&cfg, cfg.min_angle_rad, k as f64 * TICK_S).fes_phase {
                assert_eq!(out.fes_share, cfg.fes_share);
            }
        }
        assert_eq!(a.fatigue().rests(), 0);
    }
}
