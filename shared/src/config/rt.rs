//! Real-time settings: how processes wake, their priorities, memory locking and CPUs.

use super::*;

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

impl Config {
    /// The wake-up and each process's real-time settings.
    pub(super) fn validate_rt(&self) -> Result<(), ConfigError> {
        positive_at_most("rt.spin_us", self.rt.spin_us, 5000.0)?;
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
