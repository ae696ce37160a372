//! The fast particle filter gives the results of the filter before it, within Monte-Carlo noise.
//!
//! The filter was rewritten for speed (batched ziggurat normals, a branch-free exp, vectorised
//! passes: docs/estimation.md, "Speed"); it draws different random numbers, so its runs are not
//! the old ones bit for bit, but their distribution must be the same. The reference is 200 runs
//! of the filter as it was at commit 8a69f2f (rand_distr's StandardNormal, libm exp), one run per
//! seed, recorded with
//!
//! ```sh
//! fes-offline simulate --preset strong --seed 1 --out strong.csv   # and mild
//! for s in $(seq 1 200); do
//!   fes-offline evaluate --input strong.csv --runs 1 --seed $s --threads 1 --kind paper --json
//! done
//! ```
//!
//! and summarised below as the mean and the standard deviation over the runs of each RMSE of
//! Table 1. The test runs the filter as it is now M times on the same trials and checks a
//! two-sample z statistic: under "same distribution" the two sample means differ by about
//! `sd * sqrt(1/200 + 1/M)`, so each of the four RMSEs must agree within K of that. With K = 4
//! and eight comparisons a false alarm has odds of about 5e-4 (the runs are seeded, so the
//! verdict is in fact fixed for a given build). To show the test can fail, the same check on a
//! filter whose eq. 5 jitter is 1.5 times too wide (what a normal sampler with the wrong scale
//! would do) must reject it.

use fes_offline::evaluate::{Kind, Options, Report, evaluate};
use fes_offline::simulate::simulate;
use fes_shared::config::{Kalman, ParticleFilter};

/// Runs of the reference.
const REFERENCE_RUNS: f64 = 200.0;
/// Runs of the filter under test per trial.
const RUNS: usize = 48;
/// Allowed standardised difference of the means.
const K: f64 = 4.0;

/// Mean and standard deviation over the reference runs (N.m).
#[derive(Debug, Clone, Copy)]
struct Summary {
    mean: f64,
    sd: f64,
}

/// The reference's four RMSEs: adapted model and filter torque, against the measured and the
/// true torque.
#[derive(Debug, Clone, Copy)]
struct Reference {
    preset: &'static str,
    model: Summary,
    pf: Summary,
    model_truth: Summary,
    pf_truth: Summary,
}

const REFERENCES: [Reference; 2] = [
    Reference {
        preset: "strong",
        model: Summary {
            mean: 0.105603,
            sd: 0.015926,
        },
        pf: Summary {
            mean: 0.039593,
            sd: 0.004539,
        },
        model_truth: Summary {
            mean: 0.101161,
            sd: 0.016584,
        },
        pf_truth: Summary {
            mean: 0.034004,
            sd: 0.005182,
        },
    },
    Reference {
        preset: "mild",
        model: Summary {
            mean: 0.163344,
            sd: 0.011386,
        },
        pf: Summary {
            mean: 0.082159,
            sd: 0.007949,
        },
        model_truth: Summary {
            mean: 0.157310,
            sd: 0.012008,
        },
        pf_truth: Summary {
            mean: 0.075322,
            sd: 0.008652,
        },
    },
];

fn run(preset: &str, pf: ParticleFilter) -> Report {
    let trial = simulate(preset, 1).expect("the preset exists");
    let opts = Options {
        runs: RUNS,
        // Seeds other than the reference's 1..=200: independent runs.
        seed: 10_001,
        kind: Kind::Paper,
        stimulations_per_cycle: 8,
        calibration_min_points: 50,
        pf,
        kalman: Kalman::default(),
        adaptive: Default::default(),
        threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    evaluate(&trial, &opts, &|_, _| {}).expect("the trial calibrates")
}

/// The standardised differences of the four means, named.
fn z_scores(r: &Reference, got: &Report) -> [(&'static str, f64, f64, f64); 4] {
    let se = |s: Summary| s.sd * (1.0 / REFERENCE_RUNS + 1.0 / RUNS as f64).sqrt();
    let z = |name, s: Summary, v: f64| (name, v, s.mean, (v - s.mean) / se(s));
    [
        z("adapted model", r.model, got.model_rmse_nm),
        z("filter torque", r.pf, got.pf_rmse_nm),
        z(
            "adapted model vs truth",
            r.model_truth,
            got.model_rmse_truth_nm
                .expect("simulated trials have the truth"),
        ),
        z(
            "filter torque vs truth",
            r.pf_truth,
            got.pf_rmse_truth_nm
                .expect("simulated trials have the truth"),
        ),
    ]
}

#[test]
fn the_rmses_of_table_1_match_the_reference_within_monte_carlo_noise() {
    for r in &REFERENCES {
        let got = run(r.preset, ParticleFilter::default());
        for (name, v, mean, z) in z_scores(r, &got) {
            println!(
                "{} {name}: {v:.5} N.m now, {mean:.5} N.m before, z = {z:+.2}",
                r.preset
            );
            assert!(
                z.abs() < K,
                "{} {name}: {v:.5} N.m now vs {mean:.5} N.m before (z = {z:.2}, limit {K})",
                r.preset
            );
        }
    }
}

#[test]
fn a_filter_with_a_wrong_jitter_scale_is_told_apart() {
    let r = &REFERENCES[0];
    let wrong = ParticleFilter {
        sigma_h_nm: 1.5 * ParticleFilter::default().sigma_h_nm,
        ..ParticleFilter::default()
    };
    let got = run(r.preset, wrong);
    let worst = z_scores(r, &got)
        .into_iter()
        .map(|(name, _, _, z)| (name, z))
        .fold(
            ("", 0.0_f64),
            |a, b| if b.1.abs() > a.1.abs() { b } else { a },
        );
    println!("sigma_h x 1.5: largest z = {:+.2} ({})", worst.1, worst.0);
    assert!(
        worst.1.abs() >= K,
        "the check did not notice a 1.5x jitter: largest z {:.2} ({})",
        worst.1,
        worst.0
    );
}
