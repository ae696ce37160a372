//! Property tests of `Trial::from_csv`: generated trials survive `to_csv` and `from_csv` bit for
//! bit (with and without truth, with rows of unknown truth); text of CSV-like pieces (quotes,
//! blank lines, NaN, stray commas) never panics the parser, and whatever it accepts has finite
//! values and strictly increasing times; a time that does not increase, or increases by more or
//! less than one tick, is refused naming its line.
//!
//! proptest draws from its own generator, seeded here with a fixed value (no failure files
//! written): every run checks the same cases.

use std::path::Path;

use fes_offline::simulate::to_csv;
use fes_offline::trial::{Row, Trial, TrialError};
use proptest::prelude::*;
use proptest::test_runner::RngSeed;

fn config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        rng_seed: RngSeed::Fixed(0x0FE5_C5F0),
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// Any finite f64, subnormals, -0.0 and extremes included.
fn finite() -> impl Strategy<Value = f64> {
    any::<u64>()
        .prop_map(f64::from_bits)
        .prop_filter("finite", |v| v.is_finite())
}

/// A trial of 1-200 rows: times from any start, one tick (10 ms) apart with the jitter the
/// reader allows (under 1 %), pulse widths >= 0, truth on every row, none, or some.
fn any_trial() -> impl Strategy<Value = Trial> {
    let row = (
        // 0.9 % at most: |t| < 1.3e6 adds well under 1e-9 s of rounding to each step.
        prop_oneof![Just(0.01f64), 0.00991f64..0.01009],
        prop_oneof![Just(0.0f64), 0.0f64..500.0, finite().prop_map(f64::abs)],
        finite(),
        proptest::option::of(finite()),
    );
    (-1e6f64..1e6, proptest::collection::vec(row, 1..200), 0u8..3).prop_map(
        |(start, rows, truth)| {
            let mut t = start;
            let rows = rows
                .into_iter()
                .map(|(dt, pw_us, z_nm, truth_nm)| {
                    let r = Row {
                        t_s: t,
                        pw_us,
                        z_nm,
                        truth_nm: match truth {
                            0 => None,
                            1 => Some(truth_nm.unwrap_or(z_nm)),
                            _ => truth_nm,
                        },
                        disturbed: false,
                    };
                    // |t| stays below 1.3e6, where an f64 resolves steps far finer than 1e-9.
                    t += dt;
                    r
                })
                .collect();
            Trial {
                rows,
                stimulations_per_cycle: None,
            }
        },
    )
}

/// Text built from the pieces a CSV is made of, and the ways it goes wrong.
fn csv_like_text() -> impl Strategy<Value = String> {
    let piece = prop::sample::select(vec![
        "t_s", "pw_us", "z_nm", "truth_nm", ",", ",", ",", "\n", "\n", "\r\n", "\"", "\"t_s\"",
        " ", "0", "0.01", "1e308", "-1e308", "1e309", "-0", "NaN", "inf", "-5", "5e-324", "+3",
        ".5", "1_000", "0x10", "\u{feff}", "é", "", "\t",
    ]);
    let header = prop::sample::select(vec![
        "t_s,pw_us,z_nm\n",
        "t_s,pw_us,z_nm,truth_nm\n",
        "z_nm,truth_nm,pw_us,t_s\n",
        "",
    ]);
    (header, proptest::collection::vec(piece, 0..80))
        .prop_map(|(h, pieces)| format!("{h}{}", pieces.concat()))
}

fn parse(text: &str) -> Result<Trial, TrialError> {
    Trial::from_csv(Path::new("prop.csv"), text)
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn a_trial_survives_to_csv_and_from_csv_bit_for_bit(trial in any_trial()) {
        let back = parse(&to_csv(&trial)).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(back.rows.len(), trial.rows.len());
        for (a, b) in back.rows.iter().zip(&trial.rows) {
            prop_assert_eq!(a.t_s.to_bits(), b.t_s.to_bits());
            prop_assert_eq!(a.pw_us.to_bits(), b.pw_us.to_bits());
            prop_assert_eq!(a.z_nm.to_bits(), b.z_nm.to_bits());
            prop_assert_eq!(a.truth_nm.map(f64::to_bits), b.truth_nm.map(f64::to_bits));
        }
    }

    #[test]
    fn csv_like_text_never_panics_and_what_parses_is_sound(text in csv_like_text()) {
        match parse(&text) {
            Ok(trial) => {
                prop_assert!(!trial.rows.is_empty());
                for r in &trial.rows {
                    prop_assert!(r.t_s.is_finite() && r.z_nm.is_finite());
                    prop_assert!(r.pw_us.is_finite() && r.pw_us >= 0.0);
                    prop_assert!(r.truth_nm.is_none_or(f64::is_finite));
                }
                prop_assert!(trial.rows.windows(2).all(|w| w[0].t_s < w[1].t_s));
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    #[test]
    fn a_time_that_does_not_increase_is_refused_naming_its_line(
        n in 2usize..50,
        bad in 1usize..50,
        back_by in prop_oneof![Just(0.0f64), 1e-9f64..10.0],
    ) {
        let bad = bad % n;
        prop_assume!(bad > 0);
        let mut text = String::from("t_s,pw_us,z_nm\n");
        for k in 0..n {
            let t = if k == bad { (bad - 1) as f64 * 0.01 - back_by } else { k as f64 * 0.01 };
            text.push_str(&format!("{t},0,0\n"));
        }
        match parse(&text) {
            Err(TrialError::TimeOrder { line, .. }) => prop_assert_eq!(line, bad + 2),
            other => prop_assert!(false, "{:?}", other.map(|t| t.rows.len())),
        }
    }

    #[test]
    fn a_step_other_than_one_tick_is_refused_naming_its_line(
        n in 2usize..50,
        bad in 1usize..50,
        // Half a tick to a hundred ticks, at least 1.01 % away from one tick.
        step in prop_oneof![0.005f64..0.0098989, 0.0101011f64..1.0],
    ) {
        let bad = bad % n;
        prop_assume!(bad > 0);
        let mut text = String::from("t_s,pw_us,z_nm\n");
        let mut t = 0.0;
        for k in 0..n {
            t += if k == 0 { 0.0 } else if k == bad { step } else { 0.01 };
            text.push_str(&format!("{t},0,0\n"));
        }
        match parse(&text) {
            Err(TrialError::TickInterval { line, .. }) => prop_assert_eq!(line, bad + 2),
            other => prop_assert!(false, "{:?}", other.map(|t| t.rows.len())),
        }
    }
}
