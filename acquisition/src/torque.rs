//! Eq. 6 of the paper: the measured FES torque from the elbow angle and the SEA deflection.

use fes_shared::config::Subject;

use crate::device::Reading;

/// The torques derived from one reading (N.m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Torques {
    /// Gravity about the elbow, positive when it extends the arm.
    pub tau_g_nm: f64,
    /// The SEA's torque on the arm, positive in flexion.
    pub tau_a_nm: f64,
    /// Eq. 6: `z = tau_g - tau_a`, the torque the muscle must be producing for the arm to be at
    /// rest where it is (inertia neglected, as in the paper with a stationary motor).
    pub z_nm: f64,
}

/// The arm's static model: gravity torque and SEA spring.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmModel {
    /// m g l (N.m).
    pub gravity_nm: f64,
    /// SEA stiffness (N.m/rad).
    pub stiffness_nm_per_rad: f64,
}

impl ArmModel {
    pub fn from_config(subject: &Subject) -> Self {
        Self {
            gravity_nm: subject.gravity_nm,
            stiffness_nm_per_rad: subject.sea_stiffness_nm_per_rad,
        }
    }

    pub fn torques(&self, r: &Reading) -> Torques {
        let tau_g_nm = self.gravity_nm * r.elbow_rad.sin();
        let tau_a_nm = self.stiffness_nm_per_rad * r.sea_deflection_rad;
        Torques {
            tau_g_nm,
            tau_a_nm,
            z_nm: tau_g_nm - tau_a_nm,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn z_is_gravity_minus_sea_torque() {
        let arm = ArmModel {
            gravity_nm: 2.0,
            stiffness_nm_per_rad: 20.0,
        };
        let t = arm.torques(&Reading {
            elbow_rad: std::f64::consts::FRAC_PI_2,
            sea_deflection_rad: -0.05,
            tau_fes_true_nm: f64::NAN,
        });
        assert!((t.tau_g_nm - 2.0).abs() < 1e-12);
        assert!((t.tau_a_nm + 1.0).abs() < 1e-12);
        assert!((t.z_nm - 3.0).abs() < 1e-12);
    }
}
