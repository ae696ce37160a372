//! The subject's parameters: a plain struct, so the model needs no config parser.
//!
//! The session config's `[subject]` section is this struct (`fes_shared::config::Subject`,
//! read with serde when the `serde` feature is on), with its defaults from [`Params::default`]:
//! one set of fields and default numbers. The model trusts these values: the config's
//! `validate()` is where they are checked, and a board that builds its own `Params` must keep
//! within the same ranges.

/// Parameters of the virtual subject.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(deny_unknown_fields, default)
)]
pub struct Params {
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
    /// Multiplies the rate at which the fatigue states recover at rest (Ding 2003's 1/127 s):
    /// 1 = published, 3 = recovers three times faster, 0.3 = three times slower.
    pub recovery_factor: f64,
    /// Electromechanical delay: each pulse acts on the muscle this long after it is commanded
    /// (s, whole pulse periods of 20 ms, at most [`MAX_ACTIVATION_DELAY_S`]; 0 = Ding's model).
    pub activation_delay_s: f64,
    /// Recruitment curve `w = 1 - exp(-((pw - threshold) / scale)^exponent)` above the threshold
    /// (us): Ding 2007's threshold is 131.2 us.
    pub recruitment_threshold_us: f64,
    /// Scale of the recruitment curve (us): Ding 2007's is 194.9 us.
    pub recruitment_scale_us: f64,
    /// Shape of the recruitment curve: 1 = Ding 2007's (steepest at the threshold), 2 and more =
    /// an S-shaped curve that starts slowly above the threshold.
    pub recruitment_exponent: f64,
    /// The subject's own movement: a voluntary torque `amplitude sin(2 pi t / period)` on the
    /// elbow, not FES, that moves the arm and that eq. 6 measures with the FES torque (N.m; 0 =
    /// an arm that does not move on its own).
    pub voluntary_torque_nm: f64,
    /// Period of that voluntary torque (s).
    pub voluntary_period_s: f64,
}

/// Longest electromechanical delay the model holds (s): 15 pulse periods.
pub const MAX_ACTIVATION_DELAY_S: f64 = 0.3;

impl Default for Params {
    /// The lab's virtual subject: about 3 N.m at 300 us (moment arm 0.012 m on Ding's ~250 N),
    /// moderate fatigue (5x the published rates), a forearm of 2.2 N.m gravity torque on a
    /// 20 N.m/rad SEA, 12-bit encoders; Ding's recruitment curve, recovery and no delay, an arm
    /// that moves only under FES.
    fn default() -> Self {
        Self {
            fatigue_factor: 5.0,
            moment_arm_m: 0.012,
            inertia_kgm2: 0.06,
            damping_nms_per_rad: 1.0,
            gravity_nm: 2.2,
            sea_stiffness_nm_per_rad: 20.0,
            motor_angle_rad: 0.35,
            motor_time_constant_s: 0.02,
            encoder_bits: 12,
            angle_noise_rad: 0.0005,
            sensor_fault_at_s: 0.0,
            sensor_fault_s: 0.0,
            recovery_factor: 1.0,
            activation_delay_s: 0.0,
            recruitment_threshold_us: 131.2,
            recruitment_scale_us: 194.9,
            recruitment_exponent: 1.0,
            voluntary_torque_nm: 0.0,
            voluntary_period_s: 4.0,
        }
    }
}
