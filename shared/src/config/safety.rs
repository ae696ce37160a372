//! The interlock's rules (DESIGN.md's safety rules) and their hard bounds.

use super::*;

/// The interlock in acquisition (DESIGN.md, safety rules 1-8). Every rule about the person
/// counts session time (monotonic time times `device.time_scale`), never ticks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Safety {
    /// Highest pulse width ever applied (us); at most 500 us. Commands above it are rejected.
    pub pw_max_us: f64,
    /// Largest pulse-width increase per 10 ms of session time (us); decreases are never limited.
    /// (Named `slew_up_us_per_tick` before: the old name is still read.)
    #[serde(alias = "slew_up_us_per_tick")]
    pub slew_up_us_per_10ms: f64,
    /// Stimulation stops when no valid command arrived for this long (ms of wall time).
    pub watchdog_ms: f64,
    /// Longest continuous stimulation before a forced rest (s of session time).
    pub max_continuous_stim_s: f64,
    /// Length of the forced rest (s of session time).
    pub forced_rest_s: f64,
    /// Sliding window of the dose limit (s of session time, whole seconds).
    pub dose_window_s: f64,
    /// Most stimulation within any dose window (s); reaching it forces a rest. Unlike the
    /// continuous limit, short gaps cannot reset it.
    pub max_dose_s: f64,
    /// Consecutive valid commands needed before stimulation resumes after a trip.
    pub resume_after_valid: u32,
    /// Plausible elbow angle range (rad); outside it stimulation stops.
    pub elbow_min_rad: f64,
    pub elbow_max_rad: f64,
    /// Largest plausible SEA deflection magnitude (rad).
    pub max_deflection_rad: f64,
    /// Largest motor torque magnitude a command may ask for (N.m).
    pub motor_max_nm: f64,
    /// Largest change of the applied motor torque per 10 ms of session time (N.m).
    pub motor_slew_nm_per_10ms: f64,
}

impl Default for Safety {
    fn default() -> Self {
        Self {
            pw_max_us: 350.0,
            slew_up_us_per_10ms: 20.0,
            watchdog_ms: 30.0,
            max_continuous_stim_s: 8.0,
            forced_rest_s: 10.0,
            dose_window_s: 60.0,
            max_dose_s: 36.0,
            resume_after_valid: 10,
            elbow_min_rad: -0.3,
            elbow_max_rad: 2.6,
            max_deflection_rad: 0.8,
            motor_max_nm: 10.0,
            motor_slew_nm_per_10ms: 0.5,
        }
    }
}

impl Config {
    /// The interlock's rules within their hard bounds (rule 8): stimulation's first, then the
    /// motor's and the elbow's.
    pub(super) fn validate_safety(&self) -> Result<(), ConfigError> {
        let s = &self.safety;
        positive_at_most("safety.pw_max_us", s.pw_max_us, HARD_PW_LIMIT_US)?;
        positive_at_most(
            "safety.slew_up_us_per_10ms",
            s.slew_up_us_per_10ms,
            HARD_SLEW_UP_US_PER_10MS,
        )?;
        positive_at_most("safety.watchdog_ms", s.watchdog_ms, HARD_WATCHDOG_MAX_MS)?;
        positive_at_most(
            "safety.max_continuous_stim_s",
            s.max_continuous_stim_s,
            HARD_CONTINUOUS_MAX_S,
        )?;
        if !(s.forced_rest_s >= HARD_REST_MIN_S && s.forced_rest_s <= 600.0) {
            return Err(invalid(
                "safety.forced_rest_s",
                format!("{} s must be {HARD_REST_MIN_S}-600 s", s.forced_rest_s),
            ));
        }
        if !(s.dose_window_s >= HARD_DOSE_WINDOW_MIN_S
            && s.dose_window_s <= HARD_DOSE_WINDOW_MAX_S
            && s.dose_window_s.fract() == 0.0)
        {
            return Err(invalid(
                "safety.dose_window_s",
                format!(
                    "{} s must be whole seconds, {HARD_DOSE_WINDOW_MIN_S}-{HARD_DOSE_WINDOW_MAX_S} s",
                    s.dose_window_s
                ),
            ));
        }
        positive_at_most(
            "safety.max_dose_s",
            s.max_dose_s,
            HARD_DOSE_DUTY_MAX * s.dose_window_s,
        )?;
        if s.max_dose_s < s.max_continuous_stim_s {
            return Err(invalid(
                "safety.max_dose_s",
                "must be at least safety.max_continuous_stim_s (else it is the continuous limit)",
            ));
        }
        if !(s.resume_after_valid >= HARD_RESUME_MIN && s.resume_after_valid <= 1000) {
            return Err(invalid(
                "safety.resume_after_valid",
                format!(
                    "{} must be {HARD_RESUME_MIN}-1000 commands",
                    s.resume_after_valid
                ),
            ));
        }
        self.validate_safety_motor_and_angles()
    }

    /// The motor's limits and the elbow's range.
    fn validate_safety_motor_and_angles(&self) -> Result<(), ConfigError> {
        let s = &self.safety;
        positive_at_most(
            "safety.max_deflection_rad",
            s.max_deflection_rad,
            HARD_DEFLECTION_MAX_RAD,
        )?;
        positive_at_most("safety.motor_max_nm", s.motor_max_nm, HARD_MOTOR_MAX_NM)?;
        positive_at_most(
            "safety.motor_slew_nm_per_10ms",
            s.motor_slew_nm_per_10ms,
            HARD_MOTOR_SLEW_NM_PER_10MS,
        )?;
        // Each end named on its own, so that a refusal names the field that is out of bounds.
        for (field, v) in [
            ("safety.elbow_min_rad", s.elbow_min_rad),
            ("safety.elbow_max_rad", s.elbow_max_rad),
        ] {
            if !(v.is_finite() && (HARD_ELBOW_MIN_RAD..=HARD_ELBOW_MAX_RAD).contains(&v)) {
                return Err(invalid(
                    field,
                    format!(
                        "{v} rad must be finite and within {HARD_ELBOW_MIN_RAD}..{HARD_ELBOW_MAX_RAD} rad"
                    ),
                ));
            }
        }
        if s.elbow_min_rad >= s.elbow_max_rad {
            return Err(invalid(
                "safety.elbow_max_rad",
                "must be above safety.elbow_min_rad",
            ));
        }
        Ok(())
    }
}
