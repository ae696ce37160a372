//! The paper's evaluation (Section 5, Table 1): calibrate on the first cycle, run the filter over
//! the whole trial many times (Monte Carlo), average the RMS errors.
//!
//! RMSE as the paper defines it: over the whole trial, against the measured torque, in N.m and in
//! percent of the maximum measured torque; against the true torque too when the trial has it.
//! The filter runs from the first sample with the calibration found on the first cycle, as the
//! paper's offline analysis did. Runs are spread over all cores; each has its own seed, and the
//! averages are summed in run order, so the report does not depend on the number of threads.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use serde::Serialize;

use fes_shared::config::{
    Adaptive as AdaptiveConfig, Kalman as KalmanConfig, ParticleFilter as PfConfig, TICK_S,
};
use fes_shared::model::{self, Params};

use super::trial::Trial;
use fes_estimator_core::adaptive::AdaptiveModel;
use fes_estimator_core::calibration::Calibrator;
use fes_estimator_core::estimate::SEED_STREAM;
use fes_estimator_core::fit::{Fit, FitError, fit_logistic};
use fes_estimator_core::kalman::KalmanModel;
use fes_estimator_core::particle_filter::{ParticleFilter, PfSettings};

/// Estimator kinds the evaluation compares: the config's.
pub use fes_shared::config::EstimatorKind as Kind;

#[derive(Debug, Clone)]
pub struct Options {
    pub runs: usize,
    pub seed: u64,
    pub kind: Kind,
    pub stimulations_per_cycle: usize,
    pub calibration_min_points: usize,
    pub pf: PfConfig,
    pub kalman: KalmanConfig,
    pub adaptive: AdaptiveConfig,
    pub threads: usize,
}

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("the trial never completes a calibration cycle of {0} stimulations")]
    NoCalibrationCycle(usize),
    #[error("the calibration cycle has {got} stimulating samples, fewer than {need}")]
    TooFewPoints { got: usize, need: usize },
    #[error("calibration failed")]
    Fit(#[from] FitError),
    #[error("--runs must be at least 1")]
    NoRuns,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct CalibrationReport {
    pub a: f64,
    pub b: f64,
    pub c: f64,
    pub d: f64,
    pub rmse_nm: f64,
    pub spearman_r: f64,
    pub n_points: usize,
}

/// Table 1 for one trial and one kind.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Report {
    pub kind: Kind,
    pub calibration: CalibrationReport,
    pub samples: usize,
    pub max_measured_nm: f64,
    pub runs: usize,
    pub static_model_rmse_nm: f64,
    pub model_rmse_nm: f64,
    pub model_rmse_pct: f64,
    pub pf_rmse_nm: f64,
    pub pf_rmse_pct: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub static_model_rmse_truth_nm: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model_rmse_truth_nm: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pf_rmse_truth_nm: Option<f64>,
    pub steps_per_second: f64,
    pub seconds: f64,
}

/// Calibrates eq. 1 on the first cycle of the trial.
pub fn calibrate(trial: &Trial, stimulations: usize, min_points: usize) -> Result<Fit, EvalError> {
    let min_rest_ticks = (5.0 / TICK_S) as u64;
    let mut cal = Calibrator::new(stimulations, min_rest_ticks, trial.rows.len());
    let cycle = trial
        .rows
        .iter()
        .enumerate()
        .find_map(|(k, r)| cal.step(k as u64, r.pw_us, r.z_nm, r.disturbed))
        .ok_or(EvalError::NoCalibrationCycle(stimulations))?;
    if cycle.points.len() < min_points {
        return Err(EvalError::TooFewPoints {
            got: cycle.points.len(),
            need: min_points,
        });
    }
    Ok(fit_logistic(&cycle.points)?)
}

/// Sums of squared errors of one run.
#[derive(Debug, Clone, Copy, Default)]
struct RunSse {
    model: f64,
    pf: f64,
    model_truth: f64,
    pf_truth: f64,
}

fn one_run(
    trial: &Trial,
    x0: Params,
    opts: &Options,
    settings: &PfSettings,
    kind: Kind,
    seed: u64,
) -> RunSse {
    let mut sse = RunSse::default();
    let mut pf = (kind == Kind::Paper).then(|| ParticleFilter::new(settings.clone(), x0, seed));
    let mut kf = (kind == Kind::Kalman).then(|| KalmanModel::new(&opts.kalman, x0));
    let mut ad = (kind == Kind::Adaptive).then(|| AdaptiveModel::new(&opts.adaptive, x0));
    for r in &trial.rows {
        // A CSV's rows are finite (the reader refuses others); a recording whose sensor failed
        // can hold non-finite ones: every kind skips them, and they add no error (the RMSE still
        // divides by every row).
        if !fes_estimator_core::input::usable(r.pw_us, r.z_nm) {
            continue;
        }
        let (tau_model, tau_pf) = match (&mut pf, &mut kf, &mut ad) {
            (Some(pf), _, _) => match pf.step(r.pw_us, r.z_nm) {
                Some(e) => (e.tau_model_nm, e.tau_pf_nm),
                None => continue,
            },
            (_, Some(kf), _) => match kf.step(r.pw_us, r.z_nm) {
                Some(e) => (e.tau_model_nm, e.tau_post_nm),
                None => continue,
            },
            (_, _, Some(ad)) => match ad.step(r.pw_us, r.z_nm) {
                Some(e) => (e.tau_model_nm, e.tau_post_nm),
                None => continue,
            },
            _ => {
                let t = model::torque(&x0, r.pw_us);
                (t, t)
            }
        };
        sse.model += (tau_model - r.z_nm).powi(2);
        sse.pf += (tau_pf - r.z_nm).powi(2);
        if let Some(t) = r.truth_nm {
            sse.model_truth += (tau_model - t).powi(2);
            sse.pf_truth += (tau_pf - t).powi(2);
        }
    }
    sse
}

/// The seed of Monte Carlo run `run`.
pub fn run_seed(seed: u64, run: usize) -> u64 {
    (seed ^ SEED_STREAM).wrapping_add((run as u64).wrapping_mul(0xD1B5_4A32_D192_ED03))
}

/// Runs `run(0..runs)` on `threads` workers (each takes the next run number when it is free) and
/// returns the results in run order, whatever order they finished in; `progress(done, runs)`
/// after each.
fn in_parallel<T: Send>(
    runs: usize,
    threads: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
    run: impl Fn(usize) -> T + Sync,
) -> Vec<T> {
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let mut results: Vec<(usize, T)> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads.max(1).min(runs))
            .map(|_| {
                scope.spawn(|| {
                    let mut out = Vec::new();
                    loop {
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        if k >= runs {
                            break out;
                        }
                        out.push((k, run(k)));
                        progress(done.fetch_add(1, Ordering::Relaxed) + 1, runs);
                    }
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().expect("evaluation worker panicked"))
            .collect()
    });
    results.sort_by_key(|(k, _)| *k);
    results.into_iter().map(|(_, r)| r).collect()
}

/// Runs the evaluation; `progress(done, total)` is called as runs finish.
pub fn evaluate(
    trial: &Trial,
    opts: &Options,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Report, EvalError> {
    if opts.runs == 0 {
        return Err(EvalError::NoRuns);
    }
    let fit = calibrate(
        trial,
        opts.stimulations_per_cycle,
        opts.calibration_min_points,
    )?;
    let x0 = fit.x;
    let settings = PfSettings::from_config(&opts.pf);
    // Only the particle filter draws random numbers; the other kinds give the same run every time.
    let runs = if opts.kind == Kind::Paper {
        opts.runs
    } else {
        1
    };
    let n = trial.rows.len() as f64;

    let start = Instant::now();
    let results = in_parallel(runs, opts.threads, progress, |run| {
        one_run(
            trial,
            x0,
            opts,
            &settings,
            opts.kind,
            run_seed(opts.seed, run),
        )
    });
    let seconds = start.elapsed().as_secs_f64();

    let mean_rmse = |f: fn(&RunSse) -> f64| {
        results.iter().map(|s| (f(s) / n).sqrt()).sum::<f64>() / runs as f64
    };
    let static_run = one_run(trial, x0, opts, &settings, Kind::Static, 0);
    let max_measured = trial.max_measured_nm();
    let truth = trial.has_truth();
    let model_rmse = mean_rmse(|s| s.model);
    let pf_rmse = mean_rmse(|s| s.pf);
    let [a, b, c, d] = fit.x;
    Ok(Report {
        kind: opts.kind,
        calibration: CalibrationReport {
            a,
            b,
            c,
            d,
            rmse_nm: fit.rmse_nm,
            spearman_r: fit.spearman_r,
            n_points: fit.n_points,
        },
        samples: trial.rows.len(),
        max_measured_nm: max_measured,
        runs,
        static_model_rmse_nm: (static_run.model / n).sqrt(),
        model_rmse_nm: model_rmse,
        model_rmse_pct: 100.0 * model_rmse / max_measured,
        pf_rmse_nm: pf_rmse,
        pf_rmse_pct: 100.0 * pf_rmse / max_measured,
        static_model_rmse_truth_nm: truth.then(|| (static_run.model_truth / n).sqrt()),
        model_rmse_truth_nm: truth.then(|| mean_rmse(|s| s.model_truth)),
        pf_rmse_truth_nm: truth.then(|| mean_rmse(|s| s.pf_truth)),
        steps_per_second: runs as f64 * n / seconds,
        seconds,
    })
}

impl Report {
    /// A Table-1-style text report.
    pub fn table(&self) -> String {
        let c = &self.calibration;
        let mut s = format!(
            "calibration (first cycle, {} points): a={:.3} N.m b={:.5} 1/us c={:.3} N.m d={:.1} us, RMSE {:.3} N.m, Spearman R {:.3}\n",
            c.n_points, c.a, c.b, c.c, c.d, c.rmse_nm, c.spearman_r
        );
        s += &format!(
            "{} samples, max measured torque {:.3} N.m, kind {:?}, {} runs\n\n",
            self.samples, self.max_measured_nm, self.kind, self.runs
        );
        s += "                       RMSE (N.m)   RMSE (%)   vs truth (N.m)\n";
        let pct = |v: f64| 100.0 * v / self.max_measured_nm;
        let t = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
        s += &format!(
            "static model (eq. 1)   {:>10.3}   {:>8.2}   {:>14}\n",
            self.static_model_rmse_nm,
            pct(self.static_model_rmse_nm),
            t(self.static_model_rmse_truth_nm)
        );
        s += &format!(
            "adapted model (x_avg)  {:>10.3}   {:>8.2}   {:>14}\n",
            self.model_rmse_nm,
            self.model_rmse_pct,
            t(self.model_rmse_truth_nm)
        );
        s += &format!(
            "particle filter (eq.9) {:>10.3}   {:>8.2}   {:>14}\n",
            self.pf_rmse_nm,
            self.pf_rmse_pct,
            t(self.pf_rmse_truth_nm)
        );
        s += &format!(
            "\n{:.0} filter steps/s over {:.2} s\n",
            self.steps_per_second, self.seconds
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::simulate;

    fn opts(kind: Kind, runs: usize, threads: usize) -> Options {
        Options {
            runs,
            seed: 1,
            kind,
            stimulations_per_cycle: 8,
            calibration_min_points: 50,
            pf: PfConfig::default(),
            kalman: KalmanConfig::default(),
            adaptive: AdaptiveConfig::default(),
            threads,
        }
    }

    #[test]
    fn on_a_fatiguing_subject_the_filter_beats_the_static_model() {
        let trial = simulate("strong", 1).unwrap();
        let r = evaluate(&trial, &opts(Kind::Paper, 4, 2), &|_, _| {}).unwrap();
        assert!(
            r.pf_rmse_nm < r.static_model_rmse_nm,
            "pf {:.3} vs static {:.3}",
            r.pf_rmse_nm,
            r.static_model_rmse_nm
        );
        assert!(r.pf_rmse_truth_nm.unwrap() < r.static_model_rmse_truth_nm.unwrap());
    }

    #[test]
    fn under_strong_fatigue_the_kalman_model_beats_the_paper_model_and_the_static_one() {
        let trial = simulate("strong", 1).unwrap();
        // 32 runs: the paper model's RMSE varies from run to run by 15% (sd 0.016 N.m on a mean
        // of 0.106), so a mean of 4 runs could land either side of the bound by chance.
        let paper = evaluate(&trial, &opts(Kind::Paper, 32, 2), &|_, _| {}).unwrap();
        let kalman = evaluate(&trial, &opts(Kind::Kalman, 1, 1), &|_, _| {}).unwrap();
        assert!(
            kalman.model_rmse_nm <= 0.75 * paper.model_rmse_nm,
            "kalman {:.3} vs paper {:.3} N.m",
            kalman.model_rmse_nm,
            paper.model_rmse_nm
        );
        assert!(kalman.model_rmse_nm < kalman.static_model_rmse_nm);
    }

    #[test]
    fn the_report_does_not_depend_on_the_number_of_threads() {
        let trial = simulate("mild", 2).unwrap();
        let mut a = evaluate(&trial, &opts(Kind::Paper, 3, 1), &|_, _| {}).unwrap();
        let mut b = evaluate(&trial, &opts(Kind::Paper, 3, 3), &|_, _| {}).unwrap();
        for r in [&mut a, &mut b] {
            r.steps_per_second = 0.0;
            r.seconds = 0.0;
        }
        assert_eq!(a, b);
    }

    #[test]
    fn a_trial_without_a_whole_cycle_is_a_clear_error() {
        let mut trial = simulate("mild", 1).unwrap();
        trial.rows.truncate(3000);
        let err = evaluate(&trial, &opts(Kind::Paper, 1, 1), &|_, _| {}).unwrap_err();
        assert!(matches!(err, EvalError::NoCalibrationCycle(8)), "{err}");
    }
}
