//! The controller's mode and the assist-as-needed exercise.

use super::*;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Controller {
    /// `protocol` (the paper's stimulation protocol), `assist` (one protocol cycle to calibrate,
    /// then assist-as-needed, see `[assist]`) or `idle` (no stimulation).
    pub mode: ControllerMode,
    /// How long the controller waits for Estimate k after Sample k before it commands without
    /// it, with FES at 0 (fraction of the wall tick; below 0.5, the half period acquisition waits
    /// for a command after a late wake-up).
    pub estimate_wait_fraction: f64,
}

impl Default for Controller {
    fn default() -> Self {
        Self {
            mode: ControllerMode::Protocol,
            estimate_wait_fraction: 0.4,
        }
    }
}

/// See [`Controller::mode`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ControllerMode {
    #[default]
    Protocol,
    Assist,
    Idle,
}

impl std::fmt::Display for ControllerMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Protocol => "protocol",
            Self::Assist => "assist",
            Self::Idle => "idle",
        })
    }
}

/// The exercise an assist session runs after calibration.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Exercise {
    /// Flexion from `min_angle_rad` to `max_angle_rad` and back, once per `period_s`; FES helps
    /// the flexion half, the motor alone the extension.
    #[default]
    Flexion,
    /// Hold at `hold_angle_rad`; FES helps the first half of every `period_s`.
    Hold,
}

/// Assist-as-needed: the needed torque from the arm model, split between FES and motor, with
/// fatigue management (`controller.mode = "assist"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Assist {
    pub exercise: Exercise,
    /// Flexion range (rad).
    pub min_angle_rad: f64,
    pub max_angle_rad: f64,
    /// Angle of the hold exercise (rad).
    pub hold_angle_rad: f64,
    /// One flexion-extension, or one FES on-off cycle of the hold (s of session time).
    pub period_s: f64,
    /// Fraction of the needed torque asked of FES while the muscle is fresh.
    pub fes_share: f64,
    /// false: the share stays `fes_share` whatever the fatigue (the baseline).
    pub fatigue_managed: bool,
    /// Fatigue index (FES capacity now / at calibration) below which the share shifts to the
    /// motor, linearly down to 0 at `rest_below`.
    pub shift_below: f64,
    /// Fatigue index at which FES rests for `rest_s`.
    pub rest_below: f64,
    pub rest_s: f64,
    /// After a rest the share ramps back over this long, and the index is not judged until the
    /// estimator has seen this much new stimulation (s).
    pub resume_s: f64,
    /// Pulse width at which the fatigue index compares capacities (us).
    pub index_pw_us: f64,
    /// Largest change of the commanded pulse width (us per s of session time).
    pub pw_rate_us_per_s: f64,
    /// Largest change of the commanded motor torque (N.m per s).
    pub motor_rate_nm_per_s: f64,
    /// Position feedback of the motor on the exercise's angle (N.m/rad, N.m.s/rad).
    pub kp_nm_per_rad: f64,
    pub kd_nms_per_rad: f64,
    /// Eq. 2 is inverted only inside this fraction of the curve's range from each end.
    pub inverse_margin: f64,
}

impl Default for Assist {
    fn default() -> Self {
        Self {
            exercise: Exercise::Flexion,
            min_angle_rad: 0.3,
            max_angle_rad: 1.3,
            hold_angle_rad: 0.9,
            period_s: 6.0,
            fes_share: 0.6,
            fatigue_managed: true,
            shift_below: 0.9,
            rest_below: 0.65,
            rest_s: 60.0,
            resume_s: 20.0,
            index_pw_us: 300.0,
            pw_rate_us_per_s: 1000.0,
            motor_rate_nm_per_s: 40.0,
            kp_nm_per_rad: 10.0,
            kd_nms_per_rad: 1.0,
            inverse_margin: 0.03,
        }
    }
}

impl Config {
    /// The controller and its assist-as-needed plan.
    pub(super) fn validate_controller(&self) -> Result<(), ConfigError> {
        let c = &self.controller;
        if !(c.estimate_wait_fraction > 0.0 && c.estimate_wait_fraction < 0.5) {
            // After a late wake-up acquisition waits only half a period for the command: a
            // longer wait for a missing estimate would miss every tick until it caught up.
            return Err(invalid(
                "controller.estimate_wait_fraction",
                "must be between 0 and 0.5 (a late tick gives the chain half a period)",
            ));
        }
        Ok(())
    }

    /// The assist-as-needed exercise.
    pub(super) fn validate_assist(&self) -> Result<(), ConfigError> {
        let a = &self.assist;
        for (field, v) in [
            ("assist.min_angle_rad", a.min_angle_rad),
            ("assist.max_angle_rad", a.max_angle_rad),
            ("assist.hold_angle_rad", a.hold_angle_rad),
        ] {
            if !v.is_finite() {
                return Err(invalid(field, "must be finite"));
            }
        }
        if a.min_angle_rad >= a.max_angle_rad {
            return Err(invalid(
                "assist.max_angle_rad",
                "must be above assist.min_angle_rad",
            ));
        }
        positive_at_most("assist.period_s", a.period_s, 600.0)?;
        non_negative_at_most("assist.fes_share", a.fes_share, 1.0)?;
        non_negative_at_most("assist.rest_below", a.rest_below, 1.0)?;
        if !(a.shift_below.is_finite() && a.shift_below > a.rest_below && a.shift_below <= 1.5) {
            return Err(invalid(
                "assist.shift_below",
                "must be above assist.rest_below and at most 1.5",
            ));
        }
        non_negative_at_most("assist.rest_s", a.rest_s, 3600.0)?;
        non_negative_at_most("assist.resume_s", a.resume_s, 3600.0)?;
        positive_at_most("assist.index_pw_us", a.index_pw_us, HARD_PW_LIMIT_US)?;
        positive_at_most("assist.pw_rate_us_per_s", a.pw_rate_us_per_s, 100_000.0)?;
        non_negative_at_most("assist.kp_nm_per_rad", a.kp_nm_per_rad, 1000.0)?;
        non_negative_at_most("assist.kd_nms_per_rad", a.kd_nms_per_rad, 100.0)?;
        if !(a.inverse_margin > 0.0 && a.inverse_margin < 0.5) {
            return Err(invalid(
                "assist.inverse_margin",
                "must be between 0 and 0.5",
            ));
        }
        Ok(())
    }
}
