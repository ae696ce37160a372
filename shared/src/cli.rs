//! Command-line options every process shares, so the launcher can start them all the same way.

use std::path::PathBuf;

use crate::config::{Config, ConfigError};

#[derive(Debug, Clone, clap::Args)]
pub struct CommonArgs {
    /// Session config (TOML); see config/default.toml for every field and its unit.
    #[arg(long, default_value = "config/default.toml")]
    pub config: PathBuf,
    /// iceoryx2 namespace, overriding session.namespace (each concurrent session needs its own).
    #[arg(long)]
    pub namespace: Option<String>,
    /// Log level: error, warn, info, debug or trace.
    #[arg(long, default_value = "info")]
    pub log_level: String,
}

impl CommonArgs {
    /// Loads the config, applies the command-line overrides and validates the result.
    pub fn load(&self) -> Result<Config, ConfigError> {
        let mut cfg = Config::load(&self.config)?;
        if let Some(ns) = &self.namespace {
            cfg.session.namespace = ns.clone();
            cfg.validate()?;
        }
        Ok(cfg)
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
