//! The biceps: Ding et al. (2007) pulse-width force model with Ding et al. (2003) fatigue.
//!
//! Simulated in the model's own units (newtons, seconds, 50 Hz pulses, the pulse width of each
//! pulse) so that the published dynamics stay intact; [`crate::VirtualSubject`] turns the force
//! into elbow torque with an effective moment arm at the end. Explicit Euler at
//! [`crate::SUBSTEP_S`], which is 1/40 of the pulse period and 1/40 of the fastest time constant.
//!
//! - CN (calcium-troponin factor): `dCN/dt = (sum_i R_i exp(-(t - t_i)/tau_c) - CN) / tau_c`, with
//!   `R_i = 1 + (R0 - 1) exp(-(t_i - t_{i-1})/tau_c)` and `R0 = Km + 1.04`.
//! - Force: `dF/dt = A w(pd) CN/(Km + CN) - F / (tau1 + tau2 CN/(Km + CN))`, where `w(pd)` is the
//!   recruited fraction at pulse width `pd` ([`recruitment`]).
//! - Fatigue (Ding 2003): A, Km and tau1 relax to their rested values with `tau_fat` and move by
//!   `alpha * F` under force; every alpha is multiplied by the subject's fatigue factor.

use crate::SUBSTEP_S;
use crate::params::{MAX_ACTIVATION_DELAY_S, Params};

/// Published parameters of the force model (seconds, newtons).
mod ding {
    /// Time constant of the calcium-troponin factor CN (s).
    pub const TAU_C: f64 = 0.020;
    /// Force decay time constant without fatigue (s).
    pub const TAU1_REST: f64 = 0.050957;
    /// Force decay time constant of the cross-bridges (s).
    pub const TAU2: f64 = 0.1244;
    /// Force scaling factor without fatigue (N/s).
    pub const A_REST: f64 = 3009.0;
    /// Sensitivity of strongly bound cross-bridges to CN without fatigue.
    pub const KM_REST: f64 = 0.103;
    /// R0 = Km + this (Ding 2003).
    pub const R0_OFFSET: f64 = 1.04;
    /// Recovery time constant of the fatigue states (s).
    pub const TAU_FAT: f64 = 127.0;
    /// Fatigue rates per newton of force (converted from ms units).
    pub const ALPHA_A: f64 = -4.0e-7 * 1e6; // 1/s^2
    pub const ALPHA_KM: f64 = 1.9e-8 * 1e3; // 1/(s N)
    pub const ALPHA_TAU1: f64 = 2.1e-5; // 1/N
    /// Pulse-width threshold and scale of the recruitment curve (us), Ding 2007.
    pub const PD0_US: f64 = 131.2;
    pub const PDT_US: f64 = 194.9;
    /// Stimulation frequency (Hz) and its period (s).
    pub const PULSE_PERIOD_S: f64 = 1.0 / 50.0;
}

/// Fraction of the maximal force recruited at pulse width `pw_us` (Ding 2007).
pub fn recruitment(pw_us: f64) -> f64 {
    Recruitment::DING.at(pw_us)
}

/// A recruitment curve `w = 1 - exp(-((pw - threshold) / scale)^exponent)` above its threshold:
/// exponent 1 is Ding 2007's; a larger one gives an S-shaped curve, another shape than the
/// logistic of eq. 1 and than Ding's, for testing estimators on a muscle unlike the default.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Recruitment {
    pub threshold_us: f64,
    pub scale_us: f64,
    pub exponent: f64,
}

impl Recruitment {
    /// Ding 2007's curve.
    pub const DING: Self = Self {
        threshold_us: ding::PD0_US,
        scale_us: ding::PDT_US,
        exponent: 1.0,
    };

    /// Fraction of the maximal force recruited at pulse width `pw_us`.
    pub fn at(&self, pw_us: f64) -> f64 {
        if pw_us <= self.threshold_us {
            return 0.0;
        }
        let x = (pw_us - self.threshold_us) / self.scale_us;
        // Exponent 1 without pow, so that Ding's curve keeps its bits.
        let x = if self.exponent == 1.0 {
            x
        } else {
            libm::pow(x, self.exponent)
        };
        1.0 - libm::exp(-x)
    }
}

/// Pulse widths waiting out the electromechanical delay: a ring of the last pulses commanded.
const DELAY_SLOTS: usize = 16;

/// The biceps' force and fatigue state.
#[derive(Debug, Clone)]
pub struct Muscle {
    fatigue_factor: f64,
    /// Recovery time constant of the fatigue states (s): Ding's over the recovery factor.
    tau_fat_s: f64,
    curve: Recruitment,
    /// Pulse periods between a pulse's command and its effect.
    delay_pulses: usize,
    /// The last `DELAY_SLOTS` pulse widths commanded, `head` the newest.
    commanded: [f64; DELAY_SLOTS],
    head: usize,
    /// Sum of pulse responses `sum R_i exp(-(t - t_i)/tau_c)` driving CN.
    drive: f64,
    cn: f64,
    force_n: f64,
    a: f64,
    km: f64,
    tau1: f64,
    recruited: f64,
    t_s: f64,
    next_pulse_s: f64,
    last_pulse_s: f64,
}

impl Muscle {
    /// A rested muscle with the subject's fatigue and recovery rates, recruitment curve and
    /// electromechanical delay.
    pub fn new(p: &Params) -> Self {
        let delay = libm::round(
            p.activation_delay_s.clamp(0.0, MAX_ACTIVATION_DELAY_S) / ding::PULSE_PERIOD_S,
        ) as usize;
        Self {
            fatigue_factor: p.fatigue_factor,
            tau_fat_s: ding::TAU_FAT / p.recovery_factor,
            curve: Recruitment {
                threshold_us: p.recruitment_threshold_us,
                scale_us: p.recruitment_scale_us,
                exponent: p.recruitment_exponent,
            },
            delay_pulses: delay.min(DELAY_SLOTS - 1),
            commanded: [0.0; DELAY_SLOTS],
            head: 0,
            drive: 0.0,
            cn: 0.0,
            force_n: 0.0,
            a: ding::A_REST,
            km: ding::KM_REST,
            tau1: ding::TAU1_REST,
            recruited: 0.0,
            t_s: 0.0,
            next_pulse_s: 0.0,
            last_pulse_s: f64::NEG_INFINITY,
        }
    }

    /// Force (N).
    pub fn force_n(&self) -> f64 {
        self.force_n
    }

    /// Force scaling factor A (N/s): falls with fatigue, recovers at rest.
    pub fn a(&self) -> f64 {
        self.a
    }

    /// A / A_rest: Ding's force scaling factor against its rested value (1 = fresh).
    pub fn a_relative(&self) -> f64 {
        self.a / ding::A_REST
    }

    /// The peak force (N) that `seconds` of stimulation at `pw_us` would give this muscle, with
    /// its present fatigue, starting from no activation: the subject's true FES capacity. Runs on
    /// a copy; the muscle itself does not change.
    pub fn test_force_n(&self, pw_us: f64, seconds: f64) -> f64 {
        let mut m = Self {
            drive: 0.0,
            cn: 0.0,
            force_n: 0.0,
            recruited: 0.0,
            t_s: 0.0,
            next_pulse_s: 0.0,
            last_pulse_s: f64::NEG_INFINITY,
            commanded: [0.0; DELAY_SLOTS],
            head: 0,
            ..self.clone()
        };
        let mut peak: f64 = 0.0;
        for _ in 0..libm::round(seconds / SUBSTEP_S) as usize {
            m.substep(SUBSTEP_S, pw_us);
            peak = peak.max(m.force_n);
        }
        peak
    }

    /// Advances by `dt` seconds with pulses of width `pw_us` (no pulses when 0).
    pub(crate) fn substep(&mut self, dt: f64, pw_us: f64) {
        if self.t_s + 1e-12 >= self.next_pulse_s {
            self.next_pulse_s += ding::PULSE_PERIOD_S;
            self.head = (self.head + 1) % DELAY_SLOTS;
            self.commanded[self.head] = pw_us;
            let pw_us = self.commanded[(self.head + DELAY_SLOTS - self.delay_pulses) % DELAY_SLOTS];
            if pw_us > 0.0 {
                let r0 = self.km + ding::R0_OFFSET;
                let ri =
                    1.0 + (r0 - 1.0) * libm::exp(-(self.t_s - self.last_pulse_s) / ding::TAU_C);
                self.drive += ri;
                self.last_pulse_s = self.t_s;
                self.recruited = self.curve.at(pw_us);
            }
        }
        let s = self.cn / (self.km + self.cn);
        let d_cn = (self.drive - self.cn) / ding::TAU_C;
        let d_f = self.a * self.recruited * s - self.force_n / (self.tau1 + ding::TAU2 * s);
        let k = self.fatigue_factor * self.force_n;
        let d_a = -(self.a - ding::A_REST) / self.tau_fat_s + ding::ALPHA_A * k;
        let d_km = -(self.km - ding::KM_REST) / self.tau_fat_s + ding::ALPHA_KM * k;
        let d_tau1 = -(self.tau1 - ding::TAU1_REST) / self.tau_fat_s + ding::ALPHA_TAU1 * k;

        self.drive *= libm::exp(-dt / ding::TAU_C);
        self.cn += dt * d_cn;
        self.force_n = (self.force_n + dt * d_f).max(0.0);
        self.a = (self.a + dt * d_a).max(0.0);
        self.km = (self.km + dt * d_km).max(1e-6);
        self.tau1 = (self.tau1 + dt * d_tau1).max(1e-4);
        self.t_s += dt;
    }
}
