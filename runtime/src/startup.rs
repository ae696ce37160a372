//! What every process does before its loop, in the same order: load and validate the config,
//! start logging, take over SIGINT/SIGTERM; then, when the process is ready for it, real-time
//! setup.

use crate::cli::CommonArgs;
use crate::rt::{self, RtReport};
use crate::shutdown::Shutdown;
use fes_shared::config::{Config, ConfigError};
use fes_shared::messages::Process;

#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("logging: {0}")]
    Logging(String),
    #[error("cannot install signal handlers")]
    Signals(#[from] std::io::Error),
}

/// A process that has its config, its log and its shutdown flag.
#[derive(Debug)]
pub struct Started {
    pub process: Process,
    pub cfg: Config,
    pub shutdown: Shutdown,
    _log: crate::logging::LogGuard,
}

pub fn start(common: &CommonArgs, process: Process) -> Result<Started, StartError> {
    let cfg = common.load()?;
    let _log = crate::logging::init(common.log_level.as_deref(), process.name())
        .map_err(StartError::Logging)?;
    let shutdown = Shutdown::install()?;
    Ok(Started {
        process,
        cfg,
        shutdown,
        _log,
    })
}

impl Started {
    /// Applies this process's `[rt]` settings to the calling thread and logs what was granted.
    pub fn realtime(&self) -> RtReport {
        let rt = &self.cfg.rt;
        let own = match self.process {
            Process::Acquisition => &rt.acquisition,
            Process::Estimator => &rt.estimator,
            Process::Controller => &rt.controller,
            Process::Recorder => &rt.recorder,
        };
        let report = rt::setup(rt, own);
        report.log();
        report
    }
}
