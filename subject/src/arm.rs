//! The elbow on the motor through the SEA.
//!
//! The forearm is a pendulum (inertia, viscous damping, gravity `g sin(theta)` with 0 = hanging)
//! driven by the muscle's torque and the SEA spring `k (motor - theta)`. The motor either holds
//! its angle (the paper's stationary motor, and the safe state) or drives an SEA torque through
//! its own torque loop, a first-order lag of `motor_time_constant_s` on the deflection that moves
//! the motor with the arm. Semi-implicit Euler (velocity first, then angle) at
//! [`crate::SUBSTEP_S`]: at the defaults the arm on the SEA swings at sqrt(k / I) = 18 rad/s, so
//! `omega dt` is about 0.01, far inside the method's stability limit of 2.

use crate::boundary::Motor;
use crate::params::Params;

/// Elbow joint and motor state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arm {
    /// Elbow angle (rad, 0 = hanging, positive in flexion).
    pub theta: f64,
    /// Elbow angular velocity (rad/s).
    pub omega: f64,
    /// Motor-side angle of the SEA (rad).
    pub motor: f64,
}

impl Arm {
    /// The arm at rest without FES with the motor holding at `p.motor_angle_rad`: the angle where
    /// the SEA's torque balances gravity, by Newton's method from the motor angle (50 iterations,
    /// far more than the few it needs, so the result does not depend on a tolerance).
    pub fn at_rest(p: &Params) -> Self {
        let (k, g, m) = (p.sea_stiffness_nm_per_rad, p.gravity_nm, p.motor_angle_rad);
        let mut th = m;
        for _ in 0..50 {
            th -= (k * (m - th) - g * libm::sin(th)) / (-k - g * libm::cos(th));
        }
        Self {
            theta: th,
            omega: 0.0,
            motor: m,
        }
    }

    /// Torque of the SEA on the arm (N.m, positive in flexion).
    pub fn sea_torque_nm(&self, p: &Params) -> f64 {
        p.sea_stiffness_nm_per_rad * (self.motor - self.theta)
    }

    /// Advances by `dt` seconds under the muscle's torque `tau_fes_nm` and the motor's `motor`.
    pub fn substep(&mut self, p: &Params, dt: f64, tau_fes_nm: f64, motor: Motor) {
        let k = p.sea_stiffness_nm_per_rad;
        let tau_a = k * (self.motor - self.theta);
        let tau_g = p.gravity_nm * libm::sin(self.theta);
        let acc =
            (tau_fes_nm + tau_a - tau_g - p.damping_nms_per_rad * self.omega) / p.inertia_kgm2;
        if let Motor::Torque(nm) = motor {
            // The torque loop moves the motor with the arm and closes the deflection error.
            let deflection_error = nm / k - (self.motor - self.theta);
            self.motor += dt * (self.omega + deflection_error / p.motor_time_constant_s);
        }
        self.omega += dt * acc;
        self.theta += dt * self.omega;
    }
}
