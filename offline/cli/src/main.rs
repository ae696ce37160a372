//! `fes-offline`: the offline tools. `simulate` writes a trial of the virtual subject through the
//! paper's protocol; `evaluate` runs an estimator on a trial the paper's way (Monte Carlo,
//! Table 1). Both run the processes' own pure cores.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::builder::{PossibleValue, PossibleValuesParser};
use clap::{Parser, Subcommand};

use fes_about::progress::RunsProgress;
use fes_offline::evaluate::{Kind, Options, evaluate};
use fes_offline::simulate::{all_presets, simulate, to_csv};
use fes_offline::trial::Trial;
use fes_shared::config::Config;

/// Offline tools: trials of the virtual subject, and the Monte Carlo evaluation of an estimator.
#[derive(Debug, Parser)]
#[command(name = "fes-offline", version = fes_about::VERSION, args_conflicts_with_subcommands = true)]
struct Args {
    #[command(subcommand)]
    command: Option<Cmd>,
    #[command(flatten)]
    docs: fes_about::Docs,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Evaluate an estimator on a recorded trial the paper's way (Monte Carlo, Table 1).
    Evaluate {
        /// Trial: CSV with header `t_s,pw_us,z_nm[,truth_nm]` at 100 Hz, or an MCAP recording.
        #[arg(long)]
        input: PathBuf,
        /// Monte Carlo runs of the filter.
        #[arg(long, default_value_t = 100)]
        runs: usize,
        /// Seed of the first run (run r uses a seed derived from it and r).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Estimator kind.
        #[arg(long, value_enum, default_value_t = Kind::Paper)]
        kind: Kind,
        /// Config whose [estimator] section sets the filter (defaults: the paper's values).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Stimulations in the calibration cycle [default: from the recording's config, else the
        /// stimulations before the first rest of 15 s or more]
        #[arg(long)]
        stimulations: Option<usize>,
        /// Worker threads [default: every core]
        #[arg(long)]
        threads: Option<usize>,
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Write a trial of the virtual subject through the paper's protocol as CSV.
    Simulate {
        /// Subject: the paper's three fatigue presets, or one unlike the virtual subject
        /// (`fes_offline::simulate::PRESETS` says what each changes).
        #[arg(long, value_parser = presets())]
        preset: String,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output CSV (`t_s,pw_us,z_nm,truth_nm`).
        #[arg(long)]
        out: PathBuf,
    },
}

/// `--preset`'s values, each with what it changes: --help and the completions list them, and a
/// misspelt one is refused with the list.
fn presets() -> PossibleValuesParser {
    PossibleValuesParser::new(all_presets().map(|p| PossibleValue::new(p.name).help(p.what)))
}

fn run(command: Cmd) -> anyhow::Result<()> {
    match command {
        Cmd::Evaluate {
            input,
            runs,
            seed,
            kind,
            config,
            stimulations,
            threads,
            json,
        } => {
            let cfg = match &config {
                Some(path) => Config::load(path)?,
                None => Config::default(),
            };
            let trial = Trial::load(&input)?;
            let stimulations = stimulations
                .or(trial.stimulations_per_cycle)
                .or_else(|| trial.infer_stimulations_per_cycle(15.0))
                .context("cannot tell how many stimulations the calibration cycle has; pass --stimulations")?;
            let opts = Options {
                runs,
                seed,
                kind,
                stimulations_per_cycle: stimulations,
                calibration_min_points: cfg.estimator.calibration_min_points as usize,
                pf: cfg.estimator.pf.clone(),
                kalman: cfg.estimator.kalman.clone(),
                adaptive: cfg.estimator.adaptive.clone(),
                threads: threads
                    .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
            };
            let progress = RunsProgress::stderr("evaluate");
            let report = evaluate(&trial, &opts, &|done, total| progress.run_done(done, total));
            progress.finish();
            let report = report?;
            if json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                print!("{}", report.table());
            }
            Ok(())
        }
        Cmd::Simulate { preset, seed, out } => {
            let trial = simulate(&preset, seed)?;
            std::fs::write(&out, to_csv(&trial))
                .with_context(|| format!("write {}", out.display()))?;
            eprintln!(
                "wrote {} ({} samples, preset {preset}, seed {seed})",
                out.display(),
                trial.rows.len()
            );
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Some(code) = args.docs.run::<Args>() {
        return code;
    }
    let Some(command) = args.command else {
        return fes_about::missing_subcommand::<Args>();
    };
    fes_runtime::cli::exit_code("fes-offline", run(command))
}
