//! The adaptive kind against the paper's filter and the static calibration on subjects unlike
//! the default virtual subject (short trials: two cycles of the paper's protocol, 240 s), and its
//! determinism.

use fes_estimator_core::estimate::Model;
use fes_offline::evaluate::{Kind, Options, Report, evaluate};
use fes_offline::simulate::{Preset, preset, simulate_subject};
use fes_offline::trial::Trial;
use fes_shared::config::{Adaptive, Estimator, EstimatorKind, Kalman, ParticleFilter};
use fes_shared::messages::{Message, Sample};

fn short_trial(name: &str) -> Trial {
    let p: Preset = preset(name).expect("the preset exists");
    simulate_subject(&p, 1, 2)
}

fn report(trial: &Trial, kind: Kind, runs: usize, adaptive: &Adaptive) -> Report {
    let opts = Options {
        runs,
        seed: 1,
        kind,
        stimulations_per_cycle: 8,
        calibration_min_points: 50,
        pf: ParticleFilter::default(),
        kalman: Kalman::default(),
        adaptive: adaptive.clone(),
        threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    evaluate(trial, &opts, &|_, _| {}).expect("the trial calibrates")
}

/// Model RMSE against the true FES torque: (adaptive, paper, static), with `adaptive` settings.
fn against_truth(trial: &Trial, adaptive: &Adaptive) -> (f64, f64, f64) {
    let truth = |r: &Report| {
        r.model_rmse_truth_nm
            .expect("a simulated trial has its truth")
    };
    let ad = report(trial, Kind::Adaptive, 1, adaptive);
    // 8 runs: the paper model's RMSE varies by about 15% from run to run.
    let paper = report(trial, Kind::Paper, 8, adaptive);
    (
        truth(&ad),
        truth(&paper),
        ad.static_model_rmse_truth_nm.unwrap(),
    )
}

#[test]
fn on_unlike_subjects_the_adaptive_model_has_at_most_half_the_paper_models_error() {
    for name in ["delayed", "moving", "strong"] {
        let trial = short_trial(name);
        let (ad, paper, stat) = against_truth(&trial, &Adaptive::default());
        eprintln!("{name}: adaptive {ad:.4}, paper {paper:.4}, static {stat:.4} N.m");
        assert!(
            ad <= 0.5 * paper,
            "{name}: adaptive {ad:.4} vs paper {paper:.4} N.m"
        );
        assert!(
            ad <= stat,
            "{name}: adaptive {ad:.4} vs static {stat:.4} N.m"
        );
    }
}

/// The bound above discriminates: the same bank without its lag models (a Kalman filter over a, c
/// beside the static model, as the `kalman` kind) misses it on the same trial.
#[test]
fn without_the_activation_lag_the_bank_misses_the_bound() {
    let trial = short_trial("delayed");
    let no_lag = Adaptive {
        lags_s: vec![0.0],
        ..Adaptive::default()
    };
    let (ad, paper, _) = against_truth(&trial, &no_lag);
    assert!(
        ad > 0.5 * paper,
        "without lags {ad:.4} vs paper {paper:.4} N.m: the bound does not test the lag"
    );
}

/// Every estimate's bytes over a trial, for the adaptive kind through the live path.
fn estimate_bytes(trial: &Trial, seed: u64) -> Vec<u8> {
    let cfg = Estimator {
        kind: EstimatorKind::Adaptive,
        ..Estimator::default()
    };
    let mut m = Model::new(&cfg, [2.0, 0.04, 0.02, 185.0], seed);
    let mut out = Vec::new();
    for (k, r) in trial.rows.iter().enumerate() {
        let e = m.estimate(&Sample {
            seq: k as u64,
            pw_us: r.pw_us,
            z_nm: r.z_nm,
            ..Sample::default()
        });
        out.extend_from_slice(e.as_bytes());
    }
    out
}

#[test]
fn the_same_input_gives_the_same_bytes_whatever_the_seed() {
    let trial = simulate_subject(&preset("unlike").unwrap(), 3, 1);
    let a = estimate_bytes(&trial, 1);
    assert_eq!(a, estimate_bytes(&trial, 1));
    // No random draws: the session seed changes nothing.
    assert_eq!(a, estimate_bytes(&trial, 2));
    // Another trial gives other estimates (the comparison sees the data).
    let other = simulate_subject(&preset("unlike").unwrap(), 4, 1);
    assert_ne!(a, estimate_bytes(&other, 1));
}
