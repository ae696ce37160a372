//! The one TOML config of a session, shared by every process.
//!
//! Parsing rejects unknown fields (a typo must not silently fall back to a default), then
//! [`Config::validate`] checks ranges and names the offending field. Every field has a default, so
//! a file only needs what it changes; `config/default.toml` lists them all with units.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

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

fn invalid(field: impl Into<String>, message: impl Into<String>) -> ConfigError {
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

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Session {
    /// Prefix of every iceoryx2 service name and shared-memory file; `[A-Za-z0-9_-]`, 1-32 chars.
    pub namespace: String,
    /// Seed of every random generator of the session (virtual subject noise, filters).
    pub seed: u64,
    /// Subject identifier written into recordings (no personal data).
    pub subject_id: String,
}

impl Default for Session {
    fn default() -> Self {
        Self {
            namespace: "fes".into(),
            seed: 1,
            subject_id: "virtual-01".into(),
        }
    }
}

/// Real-time scheduling of one process.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProcessRt {
    /// SCHED_FIFO priority 1-99; 0 keeps normal scheduling.
    pub priority: u8,
    /// CPU to pin the process to; absent = no pinning.
    pub cpu: Option<usize>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Rt {
    /// Try real-time setup at all; each step is reported and the process runs on without it.
    pub enabled: bool,
    /// Lock all memory (mlockall) so page faults cannot stall the loop.
    pub mlockall: bool,
    /// How the pipeline waits for its next message: block on the event, or spin first.
    pub wake: WakeMode,
    /// In `hybrid` wake-up, how long to poll before blocking (us).
    pub spin_us: f64,
    pub acquisition: ProcessRt,
    pub estimator: ProcessRt,
    pub controller: ProcessRt,
    pub recorder: ProcessRt,
}

impl Default for Rt {
    fn default() -> Self {
        Self {
            enabled: true,
            mlockall: true,
            wake: WakeMode::Event,
            spin_us: 200.0,
            acquisition: ProcessRt {
                priority: 80,
                cpu: None,
            },
            estimator: ProcessRt {
                priority: 70,
                cpu: None,
            },
            controller: ProcessRt {
                priority: 70,
                cpu: None,
            },
            recorder: ProcessRt {
                priority: 10,
                cpu: None,
            },
        }
    }
}

/// See [`Rt::wake`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum WakeMode {
    /// Block until the event arrives.
    #[default]
    Event,
    /// Poll for `spin_us`, then block: lower wake-up latency for a core's worth of polling.
    Hybrid,
}

impl std::fmt::Display for WakeMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Event => "event",
            Self::Hybrid => "hybrid",
        })
    }
}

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

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Device {
    /// Device backend: `virtual` (the simulated subject of `[subject]`), `serial` (the board on
    /// `[device.serial]`: the exoskeleton, or `fes-board-sim` on a pty) or `replay:<file.mcap>`
    /// (the recorded samples of a session, republished; nothing is stimulated).
    pub source: Source,
    /// Session seconds per wall second. 1 = real time; >1 only with the virtual subject
    /// (10 runs ten minutes of session in one minute).
    pub time_scale: f64,
    /// Replay only: `recorded` publishes a sample every tick as recorded; `lockstep` publishes
    /// the next sample as soon as the command for the last one arrived (as fast as possible).
    pub replay_pace: ReplayPace,
    /// The board's serial port, used when `source = "serial"`.
    pub serial: Serial,
}

/// See [`Device::source`]. Written as one string in the config and on the command line
/// (`virtual`, `serial`, `replay:<file.mcap>`), so it is parsed as one.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Source {
    /// The simulated subject of `[subject]`.
    #[default]
    Virtual,
    /// The board on `[device.serial]`.
    Serial,
    /// The samples of a recorded session.
    Replay(PathBuf),
}

impl std::str::FromStr for Source {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "virtual" => Ok(Self::Virtual),
            "serial" => Ok(Self::Serial),
            _ => match s.strip_prefix("replay:") {
                Some(file) if !file.is_empty() => Ok(Self::Replay(PathBuf::from(file))),
                _ => Err(format!(
                    "device.source: unknown source '{s}' (known: virtual, serial, replay:<file.mcap>)"
                )),
            },
        }
    }
}

impl TryFrom<String> for Source {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<Source> for String {
    fn from(s: Source) -> String {
        s.to_string()
    }
}

impl std::fmt::Display for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Virtual => f.write_str("virtual"),
            Self::Serial => f.write_str("serial"),
            Self::Replay(file) => write!(f, "replay:{}", file.display()),
        }
    }
}

/// The link to the board (`device.source = "serial"`), see docs/protocol.md.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Serial {
    /// The port: `/dev/ttyACM0` for the board, the `pty /dev/pts/N` line of `fes-board-sim`.
    pub path: String,
    /// Line speed (bit/s). A pty ignores it; the board's UART runs at 921600.
    pub baud: u32,
    /// No Reading for this long (ms) means the board went silent: the session stops. Five
    /// board ticks by default, so one lost frame or a scheduler hiccup does not end a session.
    pub timeout_ms: u64,
}

impl Default for Serial {
    fn default() -> Self {
        Self {
            path: String::new(),
            baud: 921_600,
            timeout_ms: 50,
        }
    }
}

/// See [`Device::replay_pace`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum ReplayPace {
    #[default]
    Recorded,
    Lockstep,
}

impl Default for Device {
    fn default() -> Self {
        Self {
            source: Source::Virtual,
            time_scale: 1.0,
            replay_pace: ReplayPace::Recorded,
            serial: Serial::default(),
        }
    }
}

impl Device {
    /// The recording a `replay:` source plays, if this is one.
    pub fn replay_file(&self) -> Option<&Path> {
        match &self.source {
            Source::Replay(file) => Some(file),
            _ => None,
        }
    }

    /// Wall-clock length of one tick (ns).
    pub fn wall_tick_ns(&self) -> u64 {
        (TICK_NS as f64 / self.time_scale).round() as u64
    }
}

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

/// The paper's stimulation protocol (Fig. 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Protocol {
    /// Peak pulse width of each stimulation in a cycle, in order (us).
    pub peaks_us: Vec<f64>,
    /// Steps of the ramp up to the peak (the paper: 20).
    pub up_steps: u32,
    /// Steps of the ramp down to 0 (the paper: 5).
    pub down_steps: u32,
    /// Length of one ramp step (ms; the paper: 150).
    pub step_ms: f64,
    /// Rest after each stimulation (s; the paper: 10).
    pub rest_s: f64,
    /// Rest after the last stimulation of a cycle, instead of `rest_s` (s; the paper: 20).
    pub cycle_rest_s: f64,
    /// Rest before the first stimulation (s).
    pub lead_in_s: f64,
    /// Cycles to run; 0 repeats until the session ends.
    pub cycles: u32,
}

impl Default for Protocol {
    fn default() -> Self {
        Self {
            peaks_us: vec![160.0, 200.0, 250.0, 300.0],
            up_steps: 20,
            down_steps: 5,
            step_ms: 150.0,
            rest_s: 10.0,
            cycle_rest_s: 20.0,
            lead_in_s: 2.0,
            cycles: 0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Estimator {
    /// Estimator kind; an unknown one fails at parse with the kinds serde knows.
    pub kind: EstimatorKind,
    /// Fewest stimulating samples the calibration fit accepts.
    pub calibration_min_points: u32,
    pub pf: ParticleFilter,
    pub kalman: Kalman,
    pub adaptive: Adaptive,
}

impl Default for Estimator {
    fn default() -> Self {
        Self {
            kind: EstimatorKind::Paper,
            calibration_min_points: 50,
            pf: ParticleFilter::default(),
            kalman: Kalman::default(),
            adaptive: Adaptive::default(),
        }
    }
}

/// Which estimator answers each sample after calibration (`estimator.kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EstimatorKind {
    /// The particle filter of eqs. 3-11 as the paper gives it.
    Paper,
    /// b, d from calibration; a Kalman filter over a, c.
    Kalman,
    /// The calibrated eq. 1, unchanged: the baseline.
    Static,
    /// A bank of activation-lag models, each with a Kalman filter over a, c, and the static model,
    /// weighted by how well each predicted the recent torque (the recommended kind).
    Adaptive,
}

impl EstimatorKind {
    /// Every kind, in the order the docs list them.
    pub const ALL: [Self; 4] = [Self::Static, Self::Paper, Self::Kalman, Self::Adaptive];

    /// The name in config files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::Kalman => "kalman",
            Self::Static => "static",
            Self::Adaptive => "adaptive",
        }
    }
}

impl std::str::FromStr for EstimatorKind {
    type Err = String;
    /// The command line's spelling, the same as the config file's.
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| format!("unknown kind '{s}' (known: static, paper, kalman, adaptive)"))
    }
}

impl std::fmt::Display for EstimatorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Most activation-lag models the `adaptive` kind holds (its step allocates nothing).
pub const ADAPTIVE_MAX_LAGS: usize = 16;

/// The `adaptive` kind: the muscle's torque trails its recruitment curve (the force builds up and
/// decays with time constants of about 0.05-0.3 s), so the kind runs one model per candidate time
/// constant of that lag, each with a Kalman filter over `[a, c]` as the `kalman` kind has, plus
/// the static calibration, and weights them by their recent predictive likelihood.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Adaptive {
    /// Candidate time constants of the activation lag (s; 0 = no lag), at most 16.
    pub lags_s: Vec<f64>,
    /// Random walk of `[a, c]` per tick (N.m); a's scales with the model's activation (0-1),
    /// since fatigue moves a under force, with a tenth of it at rest for recovery.
    pub process_sd: [f64; 2],
    /// Initial uncertainty of `[a, c]` around the calibration (N.m).
    pub initial_sd: [f64; 2],
    /// Measurement noise plus model mismatch (N.m).
    pub measurement_sd_nm: f64,
    /// Memory of the models' weights: their log-likelihoods decay with this time constant (s).
    pub memory_s: f64,
}

impl Default for Adaptive {
    fn default() -> Self {
        Self {
            lags_s: vec![0.0, 0.03, 0.06, 0.1, 0.15, 0.2, 0.3, 0.45],
            process_sd: [0.001, 0.0001],
            initial_sd: [0.2, 0.05],
            measurement_sd_nm: 0.1,
            memory_s: 1.0,
        }
    }
}

/// The `kalman` kind: b and d from calibration, a Kalman filter over `[a, c]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Kalman {
    /// Random walk of `[a, c]` per tick (N.m).
    pub process_sd: [f64; 2],
    /// Initial uncertainty of `[a, c]` around the calibration (N.m).
    pub initial_sd: [f64; 2],
    /// Measurement noise plus model mismatch (N.m).
    pub measurement_sd_nm: f64,
}

impl Default for Kalman {
    fn default() -> Self {
        Self {
            process_sd: [0.001, 0.0001],
            initial_sd: [0.2, 0.05],
            measurement_sd_nm: 0.3,
        }
    }
}

/// See [`ParticleFilter::sensor_pdf`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SensorPdf {
    #[default]
    Product,
    Mixture,
}

/// The particle filter of the paper (Section 4). Parameter vectors are `[a, b, c, d]` of eq. 1:
/// a (N.m), b (1/us), c (N.m), d (us).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ParticleFilter {
    /// Number of particles N (paper: 50).
    pub particles: usize,
    /// Standard deviation of the random walk of each parameter per tick, eq. 4
    /// (paper: 0.01, 0.00001, 0.01, 0.01).
    pub process_sd: [f64; 4],
    /// Standard deviation of the initial spread around the calibration (not in the paper).
    pub initial_sd: [f64; 4],
    /// Noise on the previous torque estimate in eq. 5, sigma_h (N.m; paper: 0.2).
    pub sigma_h_nm: f64,
    /// Weight of the previous estimate in eq. 5, alpha (paper: 0.5).
    pub alpha: f64,
    /// Laplace rate of the sensor pdf, eq. 8, lambda (1/N.m; paper: 0.5).
    pub lambda: f64,
    /// Gaussian width of the sensor pdf, eq. 8, sigma_v (N.m; paper: 0.2).
    pub sigma_v_nm: f64,
    /// Sensor pdf: `product` reads eq. 8 as exp(-lambda|u| - u^2/(2 sigma_v^2)) (the printed
    /// `+` grows without bound); `mixture` is an equal Gaussian-Laplace mixture.
    pub sensor_pdf: SensorPdf,
    /// Resample (systematic) when the effective sample size falls below this fraction of N.
    pub resample_below: f64,
    /// Length L of the moving average of eq. 11 (paper: 1000); until L estimates exist, the
    /// average is over those so far.
    pub moving_average: usize,
    /// Random-walk a, b and d (eq. 4) only at samples taken while stimulating. Without pulses
    /// eq. 1 gives about c whatever a, b and d are, so the data cannot hold them and over a long
    /// rest they drift freely (a can go negative and eq. 2 has no answer). false = the paper.
    pub walk_only_while_stimulating: bool,
}

impl Default for ParticleFilter {
    fn default() -> Self {
        Self {
            particles: 50,
            process_sd: [0.01, 0.00001, 0.01, 0.01],
            initial_sd: [0.1, 0.001, 0.05, 5.0],
            sigma_h_nm: 0.2,
            alpha: 0.5,
            lambda: 0.5,
            sigma_v_nm: 0.2,
            sensor_pdf: SensorPdf::Product,
            resample_below: 0.5,
            moving_average: 1000,
            walk_only_while_stimulating: false,
        }
    }
}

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

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Recorder {
    /// How often the open chunk is closed and written (ms): the most a crash can lose.
    pub flush_interval_ms: u64,
    /// How often the recorder drains its subscribers (ms).
    pub poll_interval_ms: u64,
    /// Chunk compression: `zstd`, `lz4` or `none`.
    pub compression: Compression,
}

/// See [`Recorder::compression`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Compression {
    #[default]
    Zstd,
    Lz4,
    None,
}

impl Compression {
    pub const ALL: [Self; 3] = [Self::Zstd, Self::Lz4, Self::None];

    /// The name in config files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Zstd => "zstd",
            Self::Lz4 => "lz4",
            Self::None => "none",
        }
    }
}

impl std::str::FromStr for Compression {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|c| c.name() == s)
            .ok_or_else(|| format!("unknown compression '{s}' (known: zstd, lz4, none)"))
    }
}

impl Default for Recorder {
    fn default() -> Self {
        Self {
            flush_interval_ms: 500,
            poll_interval_ms: 20,
            compression: Compression::Zstd,
        }
    }
}

impl Config {
    /// The interlock's rules within their hard bounds (rule 8).
    fn validate_safety(&self) -> Result<(), ConfigError> {
        let s = &self.safety;
        positive_at_most("safety.pw_max_us", s.pw_max_us, HARD_PW_LIMIT_US)?;
        positive_at_most(
            "safety.slew_up_us_per_10ms",
            s.slew_up_us_per_10ms,
            HARD_SLEW_UP_US_PER_10MS,
        )?;
        let wall_tick_ms = self.device.wall_tick_ns() as f64 * 1e-6;
        let min_watchdog_ms = HARD_WATCHDOG_MIN_TICKS * wall_tick_ms;
        if !(s.watchdog_ms >= min_watchdog_ms && s.watchdog_ms <= HARD_WATCHDOG_MAX_MS) {
            return Err(invalid(
                "safety.watchdog_ms",
                format!(
                    "{} ms must be at least {min_watchdog_ms} ms ({HARD_WATCHDOG_MIN_TICKS} wall ticks) and at most {HARD_WATCHDOG_MAX_MS} ms",
                    s.watchdog_ms
                ),
            ));
        }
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

    /// Checks every range the processes rely on; the error names the field. Section by
    /// section, in this order (a later section may rely on an earlier one's bounds).
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_session_and_device()?;
        self.validate_subject()?;
        self.validate_protocol()?;
        self.validate_estimator()?;
        self.validate_controller()?;
        self.validate_recorder_and_rt()?;
        Ok(())
    }

    /// The session, the wake-up, the device, then the safety rules (after the time scale: the
    /// watchdog's lower bound is in wall ticks).
    fn validate_session_and_device(&self) -> Result<(), ConfigError> {
        let ns = &self.session.namespace;
        if ns.is_empty()
            || ns.len() > 32
            || !ns
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            return Err(invalid(
                "session.namespace",
                format!("'{ns}' must be 1-32 characters of [A-Za-z0-9_-]"),
            ));
        }

        positive_at_most("rt.spin_us", self.rt.spin_us, 5000.0)?;

        let d = &self.device;
        if d.source == Source::Serial {
            if d.serial.path.is_empty() {
                return Err(invalid(
                    "device.serial.path",
                    "must name the board's port when device.source = \"serial\"",
                ));
            }
            if d.serial.baud == 0 {
                return Err(invalid("device.serial.baud", "must be > 0"));
            }
            if !(10..=1000).contains(&d.serial.timeout_ms) {
                return Err(invalid(
                    "device.serial.timeout_ms",
                    "must be 10..=1000 (one board tick to one second)",
                ));
            }
            if d.time_scale != 1.0 {
                return Err(invalid(
                    "device.time_scale",
                    "must be 1 with the serial board (its clock is real time)",
                ));
            }
        }
        positive_at_most("device.time_scale", d.time_scale, 100.0)?;
        // After the time scale: the watchdog's lower bound is in wall ticks.
        self.validate_safety()?;
        let s = &self.safety;
        if d.wall_tick_ns() as f64 <= s.watchdog_ms * 1e6 / 100.0 {
            return Err(invalid(
                "device.time_scale",
                "makes a tick shorter than 1% of the watchdog",
            ));
        }
        Ok(())
    }

    /// The virtual subject.
    fn validate_subject(&self) -> Result<(), ConfigError> {
        let s = &self.safety;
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
        if !(s.elbow_min_rad..=s.elbow_max_rad).contains(&sub.motor_angle_rad) {
            return Err(invalid(
                "subject.motor_angle_rad",
                "must lie inside the safety elbow range",
            ));
        }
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

    /// The stimulation protocol, within the safety rules.
    fn validate_protocol(&self) -> Result<(), ConfigError> {
        let s = &self.safety;
        let p = &self.protocol;
        if p.peaks_us.is_empty() {
            return Err(invalid(
                "protocol.peaks_us",
                "needs at least one stimulation",
            ));
        }
        for (i, &peak) in p.peaks_us.iter().enumerate() {
            if !(peak.is_finite() && peak > 0.0 && peak <= s.pw_max_us) {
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
        if p.up_steps == 0 {
            return Err(invalid("protocol.up_steps", "must be at least 1"));
        }
        if p.down_steps == 0 {
            return Err(invalid("protocol.down_steps", "must be at least 1"));
        }
        positive_at_most("protocol.step_ms", p.step_ms, 10_000.0)?;
        non_negative_at_most("protocol.rest_s", p.rest_s, 3600.0)?;
        non_negative_at_most("protocol.cycle_rest_s", p.cycle_rest_s, 3600.0)?;
        non_negative_at_most("protocol.lead_in_s", p.lead_in_s, 3600.0)?;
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
        Ok(())
    }

    /// The estimator kinds' parameters and calibration.
    fn validate_estimator(&self) -> Result<(), ConfigError> {
        let e = &self.estimator;
        let ad = &e.adaptive;
        if !(1..=ADAPTIVE_MAX_LAGS).contains(&ad.lags_s.len()) {
            return Err(invalid(
                "estimator.adaptive.lags_s",
                format!("must hold 1-{ADAPTIVE_MAX_LAGS} time constants"),
            ));
        }
        for (i, lag) in ad.lags_s.iter().enumerate() {
            non_negative_at_most(&format!("estimator.adaptive.lags_s[{i}]"), *lag, 10.0)?;
        }
        for (name, v) in [("process_sd", ad.process_sd), ("initial_sd", ad.initial_sd)] {
            for (i, x) in v.iter().enumerate() {
                non_negative_at_most(&format!("estimator.adaptive.{name}[{i}]"), *x, 10.0)?;
            }
        }
        positive_at_most(
            "estimator.adaptive.measurement_sd_nm",
            ad.measurement_sd_nm,
            100.0,
        )?;
        positive_at_most("estimator.adaptive.memory_s", ad.memory_s, 3600.0)?;
        for (name, v) in [
            ("process_sd", e.kalman.process_sd),
            ("initial_sd", e.kalman.initial_sd),
        ] {
            if let Some(i) = v.iter().position(|x| !(x.is_finite() && *x >= 0.0)) {
                return Err(invalid(
                    format!("estimator.kalman.{name}[{i}]"),
                    "must be finite and >= 0",
                ));
            }
        }
        positive_at_most(
            "estimator.kalman.measurement_sd_nm",
            e.kalman.measurement_sd_nm,
            100.0,
        )?;
        let pf = &e.pf;
        if !(1..=1_000_000).contains(&pf.particles) {
            return Err(invalid("estimator.pf.particles", "must be 1-1000000"));
        }
        for (name, v) in [("process_sd", pf.process_sd), ("initial_sd", pf.initial_sd)] {
            if let Some(i) = v.iter().position(|x| !(x.is_finite() && *x >= 0.0)) {
                return Err(invalid(
                    format!("estimator.pf.{name}[{i}]"),
                    "must be finite and >= 0",
                ));
            }
        }
        positive_at_most("estimator.pf.sigma_h_nm", pf.sigma_h_nm, 100.0)?;
        non_negative_at_most("estimator.pf.alpha", pf.alpha, 1.0)?;
        positive_at_most("estimator.pf.lambda", pf.lambda, 1000.0)?;
        positive_at_most("estimator.pf.sigma_v_nm", pf.sigma_v_nm, 100.0)?;
        non_negative_at_most("estimator.pf.resample_below", pf.resample_below, 1.0)?;
        if !(1..=1_000_000).contains(&pf.moving_average) {
            return Err(invalid("estimator.pf.moving_average", "must be 1-1000000"));
        }
        if self.estimator.calibration_min_points < 5 {
            return Err(invalid(
                "estimator.calibration_min_points",
                "must be at least 5 (four parameters)",
            ));
        }
        Ok(())
    }

    /// The controller and its assist-as-needed plan.
    fn validate_controller(&self) -> Result<(), ConfigError> {
        let c = &self.controller;
        self.validate_assist()?;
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

    /// The recorder and each process's real-time settings.
    fn validate_recorder_and_rt(&self) -> Result<(), ConfigError> {
        let r = &self.recorder;
        if !(1..=1000).contains(&r.flush_interval_ms) {
            return Err(invalid(
                "recorder.flush_interval_ms",
                "must be 1-1000 (loss on a crash is bounded by it)",
            ));
        }
        if !(1..=200).contains(&r.poll_interval_ms) {
            return Err(invalid("recorder.poll_interval_ms", "must be 1-200"));
        }

        for (name, prt) in [
            ("rt.acquisition", &self.rt.acquisition),
            ("rt.estimator", &self.rt.estimator),
            ("rt.controller", &self.rt.controller),
            ("rt.recorder", &self.rt.recorder),
        ] {
            if prt.priority > 99 {
                return Err(invalid(format!("{name}.priority"), "must be 0-99"));
            }
        }
        Ok(())
    }
}

impl Config {
    fn validate_assist(&self) -> Result<(), ConfigError> {
        let a = &self.assist;
        let s = &self.safety;
        for (field, v) in [
            ("assist.min_angle_rad", a.min_angle_rad),
            ("assist.max_angle_rad", a.max_angle_rad),
            ("assist.hold_angle_rad", a.hold_angle_rad),
        ] {
            if !(v.is_finite() && v > s.elbow_min_rad && v < s.elbow_max_rad) {
                return Err(invalid(field, "must lie inside the safety elbow range"));
            }
        }
        if a.min_angle_rad >= a.max_angle_rad {
            return Err(invalid(
                "assist.max_angle_rad",
                "must be above assist.min_angle_rad",
            ));
        }
        positive_at_most("assist.period_s", a.period_s, 600.0)?;
        if a.period_s * 0.5 > s.max_continuous_stim_s {
            return Err(invalid(
                "assist.period_s",
                "half a period of FES is longer than safety.max_continuous_stim_s",
            ));
        }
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
        positive_at_most("assist.index_pw_us", a.index_pw_us, s.pw_max_us)?;
        positive_at_most("assist.pw_rate_us_per_s", a.pw_rate_us_per_s, 100_000.0)?;
        // The controller's own torque ramp must fit inside the interlock's, or the interlock
        // would distort every change the exercise asks for.
        positive_at_most(
            "assist.motor_rate_nm_per_s",
            a.motor_rate_nm_per_s,
            s.motor_slew_nm_per_10ms / TICK_S,
        )?;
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

fn positive_at_most(field: &str, v: f64, max: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 && v <= max {
        Ok(())
    } else {
        Err(invalid(field, format!("{v} must be > 0 and at most {max}")))
    }
}

fn non_negative_at_most(field: &str, v: f64, max: f64) -> Result<(), ConfigError> {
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
    fn the_subject_section_converts_into_the_models_parameters_field_for_field() {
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
        let sub = Subject::from(p);
        assert_eq!(sub.params(), p);
        assert_eq!(sub.fatigue_factor, 1.5);
        assert_eq!(sub.sensor_fault_s, 0.5);
        assert_eq!(Subject::default().params(), fes_subject::Params::default());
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
