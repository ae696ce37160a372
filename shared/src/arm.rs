//! The elbow as a rigid body: what torque moves the arm the way an exercise asks (the controller's
//! needed torque), and what the muscle must be producing given how the arm moves (acquisition's
//! eq. 6). Both sides use the same model so that what one asks for, the other measures.

use crate::config::{Subject, TICK_S};

/// Rigid-body parameters of the forearm about the elbow.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmModel {
    /// Forearm, hand and link inertia (kg.m^2).
    pub inertia_kgm2: f64,
    /// Viscous damping (N.m.s/rad).
    pub damping_nms_per_rad: f64,
    /// m g l (N.m): gravity's torque with the forearm horizontal.
    pub gravity_nm: f64,
    /// SEA spring (N.m/rad).
    pub stiffness_nm_per_rad: f64,
}

impl ArmModel {
    pub fn from_config(s: &Subject) -> Self {
        Self {
            inertia_kgm2: s.inertia_kgm2,
            damping_nms_per_rad: s.damping_nms_per_rad,
            gravity_nm: s.gravity_nm,
            stiffness_nm_per_rad: s.sea_stiffness_nm_per_rad,
        }
    }

    /// Gravity's torque at `theta` (0 = hanging), positive when it extends the arm (N.m).
    #[inline]
    pub fn gravity_torque_nm(&self, theta_rad: f64) -> f64 {
        self.gravity_nm * theta_rad.sin()
    }

    /// Flexion torque that gives the arm velocity `omega` and acceleration `alpha` at `theta`:
    /// `I alpha + b omega + g sin(theta)` (N.m).
    #[inline]
    pub fn inverse_dynamics(&self, theta_rad: f64, omega_rad_s: f64, alpha_rad_s2: f64) -> f64 {
        self.inertia_kgm2 * alpha_rad_s2
            + self.damping_nms_per_rad * omega_rad_s
            + self.gravity_torque_nm(theta_rad)
    }
}

/// Angle, velocity and acceleration of the elbow, as [`AngleRates`] estimates them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Motion {
    pub theta_rad: f64,
    pub omega_rad_s: f64,
    pub alpha_rad_s2: f64,
}

/// Velocity and acceleration from a noisy, quantised encoder read every tick.
///
/// Differencing a 12-bit encoder twice at 100 Hz amplifies its 1.5 mrad quantum into tens of
/// rad/s^2; a critically damped second-order tracking filter (cut-off `cutoff_hz`) keeps the
/// noise on `I alpha` to a few hundredths of a N.m at the cost of a lag of about `1 / (pi f_c)`.
/// Integrated in 1 ms sub-steps (semi-implicit Euler, stable for `2 pi f_c dt << 1`).
#[derive(Debug, Clone, Copy)]
pub struct AngleRates {
    omega_c: f64,
    x: f64,
    v: f64,
    /// Previous tick's angle.
    last: f64,
    started: bool,
}

const RATE_SUBSTEPS: usize = 10;

/// Cut-off of the motion filter (Hz), for eq. 6 in acquisition and the controller's feedback
/// alike: the elbow exercises move at a fraction of a hertz, the encoder's quantisation noise is
/// white up to 50 Hz.
pub const RATE_CUTOFF_HZ: f64 = 5.0;

impl AngleRates {
    pub fn new(cutoff_hz: f64) -> Self {
        Self {
            omega_c: std::f64::consts::TAU * cutoff_hz,
            x: 0.0,
            v: 0.0,
            last: 0.0,
            started: false,
        }
    }

    /// Takes this tick's angle. A non-finite angle leaves the filter as it was (a sensor fault
    /// must not poison every later estimate) and yields None.
    pub fn update(&mut self, theta_rad: f64) -> Option<Motion> {
        if !theta_rad.is_finite() {
            return None;
        }
        if !self.started {
            self.started = true;
            self.x = theta_rad;
            self.v = 0.0;
            self.last = theta_rad;
        }
        let (w, dt) = (self.omega_c, TICK_S / RATE_SUBSTEPS as f64);
        let accel = |input: f64, x: f64, v: f64| w * w * (input - x) - 2.0 * w * v;
        // The angle is interpolated across the tick: held constant, its step every tick would
        // ring through the acceleration by w^2 times the step (several rad/s^2).
        let v_start = self.v;
        for i in 1..=RATE_SUBSTEPS {
            let input = self.last + (theta_rad - self.last) * i as f64 / RATE_SUBSTEPS as f64;
            self.v += dt * accel(input, self.x, self.v);
            self.x += dt * self.v;
        }
        self.last = theta_rad;
        Some(Motion {
            theta_rad,
            omega_rad_s: self.v,
            // The change of the filtered velocity over the tick, not w^2 (input - x) - 2 w v at
            // its end: that difference of two large terms carries the integrator's O(dt) offset,
            // which showed as an error in phase with the velocity.
            alpha_rad_s2: (self.v - v_start) / TICK_S,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_dynamics_holds_gravity_and_adds_inertia_and_damping() {
        let arm = ArmModel::from_config(&Subject::default());
        let half_pi = std::f64::consts::FRAC_PI_2;
        assert!((arm.inverse_dynamics(half_pi, 0.0, 0.0) - arm.gravity_nm).abs() < 1e-12);
        assert_eq!(arm.inverse_dynamics(0.0, 0.0, 0.0), 0.0);
        let moving = arm.inverse_dynamics(0.0, 2.0, 3.0);
        assert!((moving - (2.0 * arm.damping_nms_per_rad + 3.0 * arm.inertia_kgm2)).abs() < 1e-12);
    }

    #[test]
    fn rates_follow_a_sinusoid_with_a_small_lag_and_survive_a_nan() {
        let (amp, w) = (0.5, std::f64::consts::TAU / 6.0);
        let mut f = AngleRates::new(5.0);
        let mut worst = (0.0f64, 0.0f64);
        for k in 0..3000 {
            let t = k as f64 * TICK_S;
            let theta = amp * (w * t).sin();
            if k == 1500 {
                assert!(f.update(f64::NAN).is_none());
                continue;
            }
            let m = f.update(theta).unwrap();
            // Skip the start-up and the transient of the missed tick.
            if k > 300 && !(1500..1600).contains(&k) {
                worst.0 = worst.0.max((m.omega_rad_s - amp * w * (w * t).cos()).abs());
                worst.1 = worst
                    .1
                    .max((m.alpha_rad_s2 + amp * w * w * (w * t).sin()).abs());
            }
        }
        // Velocity amplitude 0.52 rad/s, acceleration 0.55 rad/s^2: a lag of ~64 ms is a few
        // percent of each; after the NaN the filter is back on track.
        assert!(worst.0 < 0.06, "velocity error {}", worst.0);
        assert!(worst.1 < 0.12, "acceleration error {}", worst.1);
    }
}
