//! Eq. 6 of the paper: the measured FES torque from the elbow angle and the SEA deflection.
//!
//! The paper's motor is stationary, so the arm is at rest and the muscle's torque balances gravity
//! and the SEA: `z = tau_g - tau_a`. In assist mode the motor moves the arm, and the torque that
//! accelerates it and overcomes damping is the muscle's too: `z = tau_g - tau_a + I alpha + b
//! omega`, with velocity and acceleration filtered from the encoder ([`AngleRates`]). At rest
//! the extra terms are the filter's noise, a few thousandths of a N.m.

use fes_shared::arm::{AngleRates, ArmModel, RATE_CUTOFF_HZ};
use fes_shared::config::Subject;

use crate::device::Reading;

/// The torques derived from one reading (N.m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Torques {
    /// Gravity about the elbow, positive when it extends the arm.
    pub tau_g_nm: f64,
    /// The SEA's torque on the arm, positive in flexion.
    pub tau_a_nm: f64,
    /// Eq. 6 with the arm's motion: the torque the muscle must be producing for the arm to move
    /// as it does.
    pub z_nm: f64,
}

/// Eq. 6 over a stream of readings (it keeps the motion filter's state).
#[derive(Debug, Clone)]
pub struct MeasuredTorque {
    arm: ArmModel,
    rates: AngleRates,
}

impl MeasuredTorque {
    pub fn new(subject: &Subject) -> Self {
        Self {
            arm: ArmModel::from_config(subject),
            rates: AngleRates::new(RATE_CUTOFF_HZ),
        }
    }

    /// This tick's torques; NaN where the reading is not finite (the interlock trips on it).
    pub fn step(&mut self, r: &Reading) -> Torques {
        let tau_g_nm = self.arm.gravity_torque_nm(r.elbow_rad);
        let tau_a_nm = self.arm.stiffness_nm_per_rad * r.sea_deflection_rad;
        let dynamic = match self.rates.update(r.elbow_rad) {
            Some(m) => {
                self.arm.inertia_kgm2 * m.alpha_rad_s2
                    + self.arm.damping_nms_per_rad * m.omega_rad_s
            }
            None => f64::NAN,
        };
        Torques {
            tau_g_nm,
            tau_a_nm,
            z_nm: tau_g_nm - tau_a_nm + dynamic,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_rest_z_is_gravity_minus_sea_torque() {
        let mut eq6 = MeasuredTorque::new(&Subject {
            gravity_nm: 2.0,
            sea_stiffness_nm_per_rad: 20.0,
            ..Subject::default()
        });
        let r = Reading {
            elbow_rad: std::f64::consts::FRAC_PI_2,
            sea_deflection_rad: -0.05,
            tau_fes_true_nm: f64::NAN,
        };
        let mut t = eq6.step(&r);
        for _ in 0..10 {
            t = eq6.step(&r);
        }
        assert!((t.tau_g_nm - 2.0).abs() < 1e-12);
        assert!((t.tau_a_nm + 1.0).abs() < 1e-12);
        assert!((t.z_nm - 3.0).abs() < 1e-9);
    }

    #[test]
    fn a_moving_arm_adds_inertia_and_damping_and_a_bad_reading_gives_nan() {
        let s = Subject::default();
        let mut eq6 = MeasuredTorque::new(&s);
        let w = std::f64::consts::TAU / 6.0;
        let mut last = None;
        for k in 0..1000 {
            let t = k as f64 * 0.01;
            let theta = 0.8 + 0.5 * (w * t).sin();
            let r = Reading {
                elbow_rad: theta,
                sea_deflection_rad: 0.0,
                tau_fes_true_nm: f64::NAN,
            };
            let z = eq6.step(&r).z_nm;
            let expected = s.inertia_kgm2 * (-0.5 * w * w * (w * t).sin())
                + s.damping_nms_per_rad * 0.5 * w * (w * t).cos()
                + s.gravity_nm * theta.sin();
            last = Some((z, expected));
        }
        let (z, expected) = last.unwrap();
        // The filter's ~64 ms lag on 0.52 rad/s of velocity: a few hundredths of a N.m.
        assert!((z - expected).abs() < 0.07, "z {z} vs {expected}");
        let bad = Reading {
            elbow_rad: f64::NAN,
            sea_deflection_rad: 0.0,
            tau_fes_true_nm: f64::NAN,
        };
        assert!(eq6.step(&bad).z_nm.is_nan());
    }
}
