//! The one TOML config of a session, shared by every process.
//!
//! Parsing rejects unknown fields (a typo must not silently fall back to a default), then
//! [`Config::validate`] checks ranges and names the offending field. Every field has a default, so
//! a file only needs what it changes; `config/default.toml` lists them all with units.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

mod controller;
mod device;
mod estimator;
mod protocol;
mod recorder;
mod rt;
mod safety;
mod session;
mod subject;
pub use controller::*;
pub use device::*;
pub use estimator::*;
pub use protocol::*;
pub use recorder::*;
pub use rt::*;
pub use safety::*;
pub use session::*;
pub use subject::*;

/// Session tick (ns of session time): the paper's 100 Hz. With `device.time_scale` > 1 a tick
/// takes less wall time, but every model and the protocol still see 10 ms per tick.
pub const TICK_NS: u64 = 10_000_000;
/// Session tick (s).
pub const TICK_S: f64 = TICK_NS as f64 * 1e-9;
/// No config can allow more pulse width than this (us): the usual stimulator range.
pub const HARD_PW_LIMIT_US: f64 = 500.0;

// Hard bounds of the safety rules (DESIGN.md rule 8): a config may tighten every rule and loosen
// none past these. The README's Safety section gives each with its reason.

/// Fastest pulse-width rise (us per 10 ms): 0 to 500 us in no less than 100 ms. Stimulators ramp
/// over 0.5-2 s to spare the subject a jolt; a larger step is a switch, not a ramp.
pub const HARD_SLEW_UP_US_PER_10MS: f64 = 50.0;
/// Longest watchdog (ms): ten ticks. Longer, and a dead controller leaves the person stimulated
/// for a noticeable fraction of a second at whatever it last asked.
pub const HARD_WATCHDOG_MAX_MS: f64 = 100.0;
/// Shortest watchdog, in wall ticks: one late tick must not trip it, and a watchdog shorter than
/// a tick would trip on every tick.
pub const HARD_WATCHDOG_MIN_TICKS: f64 = 1.5;
/// Fewest consecutive valid commands before stimulation resumes after a trip: 50 ms of a sane
/// controller, so one lucky command after a fault does not restart stimulation.
pub const HARD_RESUME_MIN: u32 = 5;
/// Longest continuous stimulation (s): FES exercise trains stay well below this; longer trains
/// fatigue the muscle quickly and heat the skin under the electrodes.
pub const HARD_CONTINUOUS_MAX_S: f64 = 30.0;
/// Shortest forced rest (s): less than this gives the muscle no recovery.
pub const HARD_REST_MIN_S: f64 = 5.0;
/// Longest dose window (s); the interlock keeps one bucket per second of it.
pub const HARD_DOSE_WINDOW_MAX_S: f64 = 600.0;
/// Shortest dose window (s): shorter, and it is only the continuous limit again.
pub const HARD_DOSE_WINDOW_MIN_S: f64 = 10.0;
/// Highest duty within a dose window: short gaps must never allow stimulation all the time.
pub const HARD_DOSE_DUTY_MAX: f64 = 0.8;
/// Largest motor torque (N.m): about twice what an assisted elbow needs (gravity 2-3 N.m plus
/// 2-4 N.m of exercise); the motor can hurt a joint, so no config may allow more.
pub const HARD_MOTOR_MAX_NM: f64 = 15.0;
/// Fastest motor torque change (N.m per 10 ms): 100 N.m/s.
pub const HARD_MOTOR_SLEW_NM_PER_10MS: f64 = 1.0;
/// Plausible elbow range can be no wider than this (rad): beyond full extension or flexion.
pub const HARD_ELBOW_MIN_RAD: f64 = -0.5;
pub const HARD_ELBOW_MAX_RAD: f64 = 2.8;
/// Largest plausible SEA deflection (rad).
pub const HARD_DEFLECTION_MAX_RAD: f64 = 1.0;

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config {path}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("config {path} is not valid TOML for this version: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("config field `{field}`: {message}")]
    Invalid { field: String, message: String },
}

pub(super) fn invalid(field: impl Into<String>, message: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        field: field.into(),
        message: message.into(),
    }
}

/// A whole session's configuration.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub session: Session,
    pub rt: Rt,
    pub safety: Safety,
    pub device: Device,
    pub subject: Subject,
    pub protocol: Protocol,
    pub estimator: Estimator,
    pub controller: Controller,
    pub assist: Assist,
    pub recorder: Recorder,
}

impl Config {
    /// Reads, parses and validates a config file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.into(),
            source,
        })?;
        Self::parse(&text).map_err(|e| match e {
            ConfigError::Parse { message, .. } => ConfigError::Parse {
                path: path.into(),
                message,
            },
            other => other,
        })
    }

    /// Parses and validates config text.
    pub fn parse(text: &str) -> Result<Self, ConfigError> {
        let cfg: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: PathBuf::new(),
            message: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The config as TOML, as written into recordings.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("config serialises")
    }

    /// Checks every range the processes rely on; the error names the field. Each section's own
    /// ranges first (in the section's file), then the rules that relate sections.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_session()?;
        self.validate_rt()?;
        self.validate_device()?;
        self.validate_safety()?;
        self.validate_subject()?;
        self.validate_protocol()?;
        self.validate_estimator()?;
        self.validate_controller()?;
        self.validate_assist()?;
        self.validate_recorder()?;
        self.validate_across_sections()
    }

    /// The rules that relate sections: the safety rules bound what the protocol, the assist
    /// exercise, the virtual subject and the device's time scale may ask. One place, so that a
    /// reader sees every coupling at once; each section's own ranges are in its file.
    fn validate_across_sections(&self) -> Result<(), ConfigError> {
        let s = &self.safety;
        let d = &self.device;
        let wall_tick_ms = d.wall_tick_ns() as f64 * 1e-6;
        let min_watchdog_ms = HARD_WATCHDOG_MIN_TICKS * wall_tick_ms;
        if s.watchdog_ms < min_watchdog_ms {
            return Err(invalid(
                "safety.watchdog_ms",
                format!(
                    "{} ms must be at least {min_watchdog_ms} ms ({HARD_WATCHDOG_MIN_TICKS} wall ticks) and at most {HARD_WATCHDOG_MAX_MS} ms",
                    s.watchdog_ms
                ),
            ));
        }
        if d.wall_tick_ns() as f64 <= s.watchdog_ms * 1e6 / 100.0 {
            return Err(invalid(
                "device.time_scale",
                "makes a tick shorter than 1% of the watchdog",
            ));
        }
        if !(s.elbow_min_rad..=s.elbow_max_rad).contains(&self.subject.motor_angle_rad) {
            return Err(invalid(
                "subject.motor_angle_rad",
                "must lie inside the safety elbow range",
            ));
        }
        self.validate_asks_within_safety()
    }

    /// The protocol and the assist exercise ask only what the safety rules allow.
    fn validate_asks_within_safety(&self) -> Result<(), ConfigError> {
        let s = &self.safety;
        let p = &self.protocol;
        for (i, &peak) in p.peaks_us.iter().enumerate() {
            if peak > s.pw_max_us {
                return Err(invalid(
                    format!("protocol.peaks_us[{i}]"),
                    format!(
                        "{peak} us must be > 0 and at most safety.pw_max_us ({} us)",
                        s.pw_max_us
                    ),
                ));
            }
            if peak / p.up_steps.max(1) as f64 > s.slew_up_us_per_10ms {
                return Err(invalid(
                    format!("protocol.peaks_us[{i}]"),
                    "its ramp step is larger than safety.slew_up_us_per_10ms: the interlock would distort it",
                ));
            }
        }
        // In f64: a u32 sum of two huge step counts would overflow.
        let stim_s = (f64::from(p.up_steps) + f64::from(p.down_steps) - 1.0) * p.step_ms * 1e-3;
        if stim_s > s.max_continuous_stim_s {
            return Err(invalid(
                "protocol.step_ms",
                format!(
                    "one stimulation lasts {stim_s} s, longer than safety.max_continuous_stim_s"
                ),
            ));
        }
        let a = &self.assist;
        for (field, v) in [
            ("assist.min_angle_rad", a.min_angle_rad),
            ("assist.max_angle_rad", a.max_angle_rad),
            ("assist.hold_angle_rad", a.hold_angle_rad),
        ] {
            if !(v > s.elbow_min_rad && v < s.elbow_max_rad) {
                return Err(invalid(field, "must lie inside the safety elbow range"));
            }
        }
        if a.period_s * 0.5 > s.max_continuous_stim_s {
            return Err(invalid(
                "assist.period_s",
                "half a period of FES is longer than safety.max_continuous_stim_s",
            ));
        }
        if a.index_pw_us > s.pw_max_us {
            return Err(invalid(
                "assist.index_pw_us",
                format!("{} must be > 0 and at most {}", a.index_pw_us, s.pw_max_us),
            ));
        }
        // The controller's own torque ramp must fit inside the interlock's, or the interlock
        // would distort every change the exercise asks for.
        positive_at_most(
            "assist.motor_rate_nm_per_s",
            a.motor_rate_nm_per_s,
            s.motor_slew_nm_per_10ms / TICK_S,
        )?;
        Ok(())
    }
}

pub(super) fn positive_at_most(field: &str, v: f64, max: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 && v <= max {
        Ok(())
    } else {
        Err(invalid(field, format!("{v} must be > 0 and at most {max}")))
    }
}

pub(super) fn non_negative_at_most(field: &str, v: f64, max: f64) -> Result<(), ConfigError> {
    if v.is_finite() && (0.0..=max).contains(&v) {
        Ok(())
    } else {
        Err(invalid(field, format!("{v} must be between 0 and {max}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures")
            .join(name)
    }

    #[test]
    fn the_shipped_default_config_is_valid_and_equals_the_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/default.toml");
        let cfg = Config::load(&path).unwrap();
        assert_eq!(
            cfg,
            Config::default(),
            "config/default.toml drifted from Config::default()"
        );
    }

    #[test]
    fn the_shipped_configs_are_valid() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                Config::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            }
        }
    }

    #[test]
    fn valid_fixture_overrides_only_what_it_names() {
        let cfg = Config::load(&fixture("valid_fast.toml")).unwrap();
        assert_eq!(cfg.device.time_scale, 10.0);
        assert_eq!(cfg.session.namespace, "fixture_ns");
        assert_eq!(cfg.safety, Safety::default());
    }

    /// Each invalid fixture's error must name the field that is wrong.
    #[test]
    fn invalid_fixtures_name_the_bad_field() {
        let cases = [
            ("pw_above_hard_limit.toml", "safety.pw_max_us"),
            ("peak_above_pw_max.toml", "protocol.peaks_us[2]"),
            ("unknown_field.toml", "watchdog_msec"),
            ("bad_namespace.toml", "session.namespace"),
            ("time_scale_zero.toml", "device.time_scale"),
            ("wrong_type.toml", "pw_max_us"),
            ("unknown_source.toml", "device.source"),
        ];
        for (file, field) in cases {
            let err = Config::load(&fixture(file)).expect_err(file).to_string();
            assert!(
                err.contains(field),
                "{file}: error '{err}' does not name {field}"
            );
        }
    }

    /// Rule 8: no config loosens a rule past its hard bound; the refusal names the field.
    #[test]
    fn hard_bounds_refuse_configs_that_weaken_a_rule() {
        let cases = [
            (
                "[safety]\nslew_up_us_per_10ms = 500.0",
                "safety.slew_up_us_per_10ms",
            ),
            (
                "[safety]\nslew_up_us_per_tick = 500.0",
                "safety.slew_up_us_per_10ms",
            ),
            ("[safety]\nwatchdog_ms = 1000.0", "safety.watchdog_ms"),
            ("[safety]\nwatchdog_ms = 5.0", "safety.watchdog_ms"),
            // A tick at time scale 1 is 10 ms: a 12 ms watchdog trips on one late tick.
            ("[safety]\nwatchdog_ms = 12.0", "safety.watchdog_ms"),
            (
                "[safety]\nresume_after_valid = 1",
                "safety.resume_after_valid",
            ),
            ("[safety]\nmotor_max_nm = 50.0", "safety.motor_max_nm"),
            (
                "[safety]\nmotor_slew_nm_per_10ms = 5.0",
                "safety.motor_slew_nm_per_10ms",
            ),
            (
                "[safety]\nmax_continuous_stim_s = 120.0",
                "safety.max_continuous_stim_s",
            ),
            ("[safety]\nforced_rest_s = 1.0", "safety.forced_rest_s"),
            ("[safety]\nmax_dose_s = 59.0", "safety.max_dose_s"),
            ("[safety]\ndose_window_s = 3600.0", "safety.dose_window_s"),
            ("[safety]\ndose_window_s = 60.5", "safety.dose_window_s"),
            ("[safety]\nelbow_max_rad = 3.5", "safety.elbow_max_rad"),
            ("[safety]\nelbow_min_rad = -1.0", "safety.elbow_min_rad"),
            ("[safety]\nelbow_min_rad = nan", "safety.elbow_min_rad"),
            (
                "[safety]\nelbow_min_rad = 1.0\nelbow_max_rad = 0.5",
                "safety.elbow_max_rad",
            ),
            (
                "[safety]\nmax_deflection_rad = 2.0",
                "safety.max_deflection_rad",
            ),
            (
                "[safety]\nmotor_slew_nm_per_10ms = 0.2\n[assist]\nmotor_rate_nm_per_s = 40.0",
                "assist.motor_rate_nm_per_s",
            ),
        ];
        for (toml, field) in cases {
            let err = Config::parse(toml).expect_err(toml).to_string();
            assert!(
                err.contains(field),
                "{toml}: error '{err}' does not name {field}"
            );
        }
        // At ten times real time a tick is 1 ms of wall time: a 5 ms watchdog is fine there.
        Config::parse("[device]\ntime_scale = 10.0\n[safety]\nwatchdog_ms = 5.0").unwrap();
        // The old name of the slew field still reads.
        let cfg = Config::parse("[safety]\nslew_up_us_per_tick = 15.0").unwrap();
        assert_eq!(cfg.safety.slew_up_us_per_10ms, 15.0);
    }

    /// Ramp steps near u32::MAX: the stimulation's length must not overflow (a panic in a debug
    /// build, and in a release build a wrapped sum that accepted a stimulation far longer than
    /// safety.max_continuous_stim_s).
    #[test]
    fn huge_ramp_step_counts_are_refused_not_overflowed() {
        let err = Config::parse("[protocol]\nup_steps = 4294967295\ndown_steps = 2\nstep_ms = 1.0")
            .unwrap_err();
        assert!(err.to_string().contains("protocol.step_ms"), "{err}");
    }

    #[test]
    fn a_missing_file_is_a_read_error_naming_the_path() {
        let err = Config::load(Path::new("/nonexistent/fes.toml")).unwrap_err();
        assert!(matches!(err, ConfigError::Read { .. }));
        assert!(err.to_string().contains("/nonexistent/fes.toml"));
    }

    #[test]
    fn the_subject_section_reads_back_every_field_of_the_models_parameters() {
        // Every field distinct, so a swapped pair of fields would show.
        let p = fes_subject::Params {
            fatigue_factor: 1.5,
            moment_arm_m: 0.011,
            inertia_kgm2: 0.07,
            damping_nms_per_rad: 1.2,
            gravity_nm: 2.3,
            sea_stiffness_nm_per_rad: 21.0,
            motor_angle_rad: 0.36,
            motor_time_constant_s: 0.025,
            encoder_bits: 14,
            angle_noise_rad: 0.0004,
            sensor_fault_at_s: 3.0,
            sensor_fault_s: 0.5,
            recovery_factor: 0.7,
            activation_delay_s: 0.04,
            recruitment_threshold_us: 120.0,
            recruitment_scale_us: 180.0,
            recruitment_exponent: 1.8,
            voluntary_torque_nm: 0.15,
            voluntary_period_s: 3.5,
        };
        let cfg = Config {
            subject: p,
            ..Config::default()
        };
        let text = cfg.to_toml();
        assert!(text.contains("recruitment_exponent = 1.8"), "{text}");
        assert_eq!(Config::parse(&text).unwrap().subject, p);
        // A field the model does not have is a parse error naming it.
        let err = Config::parse("[subject]\nfatigue_factr = 2.0").unwrap_err();
        assert!(err.to_string().contains("fatigue_factr"), "{err}");
    }

    #[test]
    fn an_unknown_estimator_kind_fails_at_parse_naming_the_known_ones() {
        let err = Config::parse("[estimator]\nkind = \"particle\"").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("unknown variant `particle`"), "{msg}");
        assert!(msg.contains("adaptive"), "{msg}");
        for kind in EstimatorKind::ALL {
            let cfg = Config::parse(&format!("[estimator]\nkind = \"{kind}\"")).unwrap();
            assert_eq!(cfg.estimator.kind, kind);
            assert_eq!(kind.name().parse::<EstimatorKind>(), Ok(kind));
        }
        let err = Config::parse("[estimator.adaptive]\nlags_s = []").unwrap_err();
        assert!(
            err.to_string().contains("estimator.adaptive.lags_s"),
            "{err}"
        );
    }

    #[test]
    fn a_serial_source_needs_a_path_and_real_time() {
        let err = Config::parse("[device]\nsource = \"serial\"").unwrap_err();
        assert!(err.to_string().contains("device.serial.path"), "{err}");
        let cfg =
            Config::parse("[device]\nsource = \"serial\"\n[device.serial]\npath = \"/dev/pts/9\"")
                .unwrap();
        assert_eq!(cfg.device.serial.baud, 921_600);
        assert_eq!(cfg.device.serial.timeout_ms, 50);
        let err = Config::parse(
            "[device]\nsource = \"serial\"\ntime_scale = 2.0\n[device.serial]\npath = \"/dev/pts/9\"",
        )
        .unwrap_err();
        assert!(err.to_string().contains("device.time_scale"), "{err}");
        let err = Config::parse("[device.serial]\npath = \"x\"\nbogus = 1").unwrap_err();
        assert!(err.to_string().contains("bogus"), "{err}");
    }
}
