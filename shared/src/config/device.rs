//! The device backend: the virtual subject, the serial board, or a replay.

use super::*;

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

    /// A replay in lock step: the pipeline runs as fast as it answers, so the replay waits for
    /// the recorder to keep up (it would otherwise lose what its queue cannot hold).
    pub fn lockstep_replay(&self) -> bool {
        self.replay_file().is_some() && self.replay_pace == ReplayPace::Lockstep
    }

    /// Wall-clock length of one tick (ns).
    pub fn wall_tick_ns(&self) -> u64 {
        (TICK_NS as f64 / self.time_scale).round() as u64
    }
}

impl Config {
    /// The device: the serial board's settings when it is the source, the time scale.
    pub(super) fn validate_device(&self) -> Result<(), ConfigError> {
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
        positive_at_most("device.time_scale", d.time_scale, 100.0)?;
        Ok(())
    }
}
