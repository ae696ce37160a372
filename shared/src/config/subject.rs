//! The virtual subject's parameters.

use super::*;

/// The virtual subject: Ding et al. 2007 force model with Ding 2003 fatigue, on an elbow held by
/// a stationary motor through a series elastic actuator. The section is the model's own
/// parameters (fes-subject's `serde` feature): one list of fields, one set of defaults
/// (`config/default.toml` lists them for people).
pub type Subject = fes_subject::Params;

// The model counts its own ticks; they must be the session's.
const _: () = assert!(
    fes_subject::TICK_NS == TICK_NS,
    "fes-subject's tick differs from the session tick"
);

impl Config {
    /// The virtual subject.
    pub(super) fn validate_subject(&self) -> Result<(), ConfigError> {
        let sub = &self.subject;
        positive_at_most("subject.fatigue_factor", sub.fatigue_factor, 100.0)?;
        for (field, v) in [
            ("subject.sensor_fault_at_s", sub.sensor_fault_at_s),
            ("subject.sensor_fault_s", sub.sensor_fault_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(field, "must be finite and >= 0"));
            }
        }
        positive_at_most("subject.moment_arm_m", sub.moment_arm_m, 0.1)?;
        positive_at_most("subject.recovery_factor", sub.recovery_factor, 100.0)?;
        non_negative_at_most(
            "subject.activation_delay_s",
            sub.activation_delay_s,
            fes_subject::params::MAX_ACTIVATION_DELAY_S,
        )?;
        positive_at_most(
            "subject.recruitment_threshold_us",
            sub.recruitment_threshold_us,
            400.0,
        )?;
        positive_at_most(
            "subject.recruitment_scale_us",
            sub.recruitment_scale_us,
            1000.0,
        )?;
        positive_at_most(
            "subject.recruitment_exponent",
            sub.recruitment_exponent,
            10.0,
        )?;
        non_negative_at_most("subject.voluntary_torque_nm", sub.voluntary_torque_nm, 2.0)?;
        positive_at_most("subject.voluntary_period_s", sub.voluntary_period_s, 600.0)?;
        positive_at_most("subject.inertia_kgm2", sub.inertia_kgm2, 10.0)?;
        positive_at_most(
            "subject.damping_nms_per_rad",
            sub.damping_nms_per_rad,
            100.0,
        )?;
        positive_at_most("subject.gravity_nm", sub.gravity_nm, 50.0)?;
        positive_at_most(
            "subject.sea_stiffness_nm_per_rad",
            sub.sea_stiffness_nm_per_rad,
            10_000.0,
        )?;
        positive_at_most(
            "subject.motor_time_constant_s",
            sub.motor_time_constant_s,
            1.0,
        )?;
        if !(8..=24).contains(&sub.encoder_bits) {
            return Err(invalid("subject.encoder_bits", "must be 8-24"));
        }
        if !(sub.angle_noise_rad.is_finite() && sub.angle_noise_rad >= 0.0) {
            return Err(invalid(
                "subject.angle_noise_rad",
                "must be finite and >= 0",
            ));
        }
        Ok(())
    }
}
