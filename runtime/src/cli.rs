//! Command-line options every process shares, so the launcher can start them all the same way.

use std::path::PathBuf;

use fes_shared::config::{Config, ConfigError};

#[derive(Debug, Clone, clap::Args)]
pub struct CommonArgs {
    /// Session config (TOML); see config/default.toml for every field and its unit.
    #[arg(long, env = "FES_CONFIG", default_value = "config/default.toml")]
    pub config: PathBuf,
    /// iceoryx2 namespace, overriding session.namespace (each concurrent session needs its own).
    #[arg(long)]
    pub namespace: Option<String>,
    /// Log level, or any tracing filter such as `info,fes_estimator=debug` [default: $RUST_LOG
    /// if set, else info].
    #[arg(long, value_parser = LogLevel)]
    pub log_level: Option<String>,
    /// Device source, overriding device.source: `virtual`, `serial` or `replay:<file.mcap>`.
    #[arg(long)]
    pub source: Option<fes_shared::config::Source>,
    /// The board's serial port or pty, overriding device.serial.path.
    #[arg(long)]
    pub serial_path: Option<String>,
    /// Replay pace, overriding device.replay_pace.
    #[arg(long, value_enum)]
    pub replay_pace: Option<fes_shared::config::ReplayPace>,
}

/// `--log-level`: the five levels are what --help and the completions offer, but any tracing
/// filter is taken as it is (checked where the logging starts, which names the bad directive).
/// So not a `ValueEnum`, which would refuse the filters.
#[derive(Debug, Clone, Copy)]
struct LogLevel;

impl clap::builder::TypedValueParser for LogLevel {
    type Value = String;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &std::ffi::OsStr,
    ) -> Result<String, clap::Error> {
        clap::builder::StringValueParser::new().parse_ref(cmd, arg, value)
    }

    fn possible_values(
        &self,
    ) -> Option<Box<dyn Iterator<Item = clap::builder::PossibleValue> + '_>> {
        let levels = ["error", "warn", "info", "debug", "trace"];
        Some(Box::new(
            levels.into_iter().map(clap::builder::PossibleValue::new),
        ))
    }
}

impl CommonArgs {
    /// Loads the config, applies the command-line overrides and validates the result.
    pub fn load(&self) -> Result<Config, ConfigError> {
        let mut cfg = Config::load(&self.config)?;
        self.apply(&mut cfg)?;
        Ok(cfg)
    }

    /// Applies the overrides to `cfg` and validates it again.
    pub fn apply(&self, cfg: &mut Config) -> Result<(), ConfigError> {
        if let Some(ns) = &self.namespace {
            cfg.session.namespace = ns.clone();
        }
        if let Some(source) = &self.source {
            cfg.device.source = source.clone();
        }
        if let Some(path) = &self.serial_path {
            cfg.device.serial.path = path.clone();
        }
        if let Some(pace) = self.replay_pace {
            cfg.device.replay_pace = pace;
        }
        cfg.validate()
    }
}

/// The one place a binary turns its result into an exit code: the error and its causes on one
/// line of stderr, prefixed with the program's name.
pub fn exit_code<E: std::fmt::Display>(
    program: &str,
    result: Result<(), E>,
) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{program}: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
