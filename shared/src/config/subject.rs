//! The virtual subject's parameters.

use super::*;

/// The virtual subject: Ding et al. 2007 force model with Ding 2003 fatigue, on an elbow held by
/// a stationary motor through a series elastic actuator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Subject {
    /// Multiplies every published fatigue rate: 1 = published, 5 = moderate, 15 = strong.
    pub fatigue_factor: f64,
    /// Effective moment arm turning biceps force into elbow torque (m).
    pub moment_arm_m: f64,
    /// Forearm, hand and exoskeleton link inertia about the elbow (kg.m^2).
    pub inertia_kgm2: f64,
    /// Viscous damping of the elbow (N.m.s/rad).
    pub damping_nms_per_rad: f64,
    /// Gravity torque with the forearm horizontal: m g l (N.m).
    pub gravity_nm: f64,
    /// SEA spring stiffness (N.m/rad).
    pub sea_stiffness_nm_per_rad: f64,
    /// Angle at which the motor holds the SEA until a command drives its torque (rad).
    pub motor_angle_rad: f64,
    /// Time constant of the motor's SEA torque loop when it is torque-controlled (s).
    pub motor_time_constant_s: f64,
    /// Encoder resolution (bits per revolution) of the elbow and SEA encoders.
    pub encoder_bits: u32,
    /// Standard deviation of the analog angle noise before quantisation (rad).
    pub angle_noise_rad: f64,
    /// Fault injection: the elbow encoder reads NaN from this session time on (s; 0 = never).
    pub sensor_fault_at_s: f64,
    /// How long the injected sensor fault lasts (s).
    pub sensor_fault_s: f64,
    /// Multiplies the recovery rate of the fatigue states at rest (Ding 2003's 1/127 s): 1 =
    /// published.
    pub recovery_factor: f64,
    /// Electromechanical delay of each pulse's effect (s, whole 20 ms pulse periods, at most
    /// 0.3; 0 = Ding's model).
    pub activation_delay_s: f64,
    /// Threshold of the recruitment curve (us; Ding 2007: 131.2).
    pub recruitment_threshold_us: f64,
    /// Scale of the recruitment curve (us; Ding 2007: 194.9).
    pub recruitment_scale_us: f64,
    /// Shape of the recruitment curve `1 - exp(-((pw - threshold) / scale)^exponent)`: 1 =
    /// Ding 2007's, 2 or more = S-shaped.
    pub recruitment_exponent: f64,
    /// Amplitude of the subject's own sinusoidal voluntary torque on the elbow (N.m; 0 = none).
    pub voluntary_torque_nm: f64,
    /// Period of that voluntary torque (s).
    pub voluntary_period_s: f64,
}

impl Default for Subject {
    /// The model crate's defaults, so that the numbers exist once (`config/default.toml` lists
    /// them for people).
    fn default() -> Self {
        Self::from(fes_subject::Params::default())
    }
}

// The model counts its own ticks; they must be the session's.
const _: () = assert!(
    fes_subject::TICK_NS == TICK_NS,
    "fes-subject's tick differs from the session tick"
);

impl Subject {
    /// The virtual subject's parameters, field for field (same names, same units).
    pub fn params(&self) -> fes_subject::Params {
        fes_subject::Params {
            fatigue_factor: self.fatigue_factor,
            moment_arm_m: self.moment_arm_m,
            inertia_kgm2: self.inertia_kgm2,
            damping_nms_per_rad: self.damping_nms_per_rad,
            gravity_nm: self.gravity_nm,
            sea_stiffness_nm_per_rad: self.sea_stiffness_nm_per_rad,
            motor_angle_rad: self.motor_angle_rad,
            motor_time_constant_s: self.motor_time_constant_s,
            encoder_bits: self.encoder_bits,
            angle_noise_rad: self.angle_noise_rad,
            sensor_fault_at_s: self.sensor_fault_at_s,
            sensor_fault_s: self.sensor_fault_s,
            recovery_factor: self.recovery_factor,
            activation_delay_s: self.activation_delay_s,
            recruitment_threshold_us: self.recruitment_threshold_us,
            recruitment_scale_us: self.recruitment_scale_us,
            recruitment_exponent: self.recruitment_exponent,
            voluntary_torque_nm: self.voluntary_torque_nm,
            voluntary_period_s: self.voluntary_period_s,
        }
    }
}

impl From<fes_subject::Params> for Subject {
    fn from(p: fes_subject::Params) -> Self {
        // Destructured, so that a field added to the model's parameters fails to compile here
        // until the config has it too.
        let fes_subject::Params {
            fatigue_factor,
            moment_arm_m,
            inertia_kgm2,
            damping_nms_per_rad,
            gravity_nm,
            sea_stiffness_nm_per_rad,
            motor_angle_rad,
            motor_time_constant_s,
            encoder_bits,
            angle_noise_rad,
            sensor_fault_at_s,
            sensor_fault_s,
            recovery_factor,
            activation_delay_s,
            recruitment_threshold_us,
            recruitment_scale_us,
            recruitment_exponent,
            voluntary_torque_nm,
            voluntary_period_s,
        } = p;
        Self {
            fatigue_factor,
            moment_arm_m,
            inertia_kgm2,
            damping_nms_per_rad,
            gravity_nm,
            sea_stiffness_nm_per_rad,
            motor_angle_rad,
            motor_time_constant_s,
            encoder_bits,
            angle_noise_rad,
            sensor_fault_at_s,
            sensor_fault_s,
            recovery_factor,
            activation_delay_s,
            recruitment_threshold_us,
            recruitment_scale_us,
            recruitment_exponent,
            voluntary_torque_nm,
            voluntary_period_s,
        }
    }
}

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
