//! Property tests of `Config::parse`: a generated valid config survives `to_toml` and `parse`
//! unchanged (what a recording says the session ran with is what it ran with); a config with one
//! safety field past its hard bound is refused, naming that field; no text panics the parser.
//!
//! proptest draws from its own generator, seeded here with a fixed value (no failure files
//! written): every run checks the same cases.

use fes_shared::config::{self, Compression, Config, ControllerMode};
use proptest::prelude::*;
use proptest::test_runner::RngSeed;

fn config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        rng_seed: RngSeed::Fixed(0x0FE5_C0F1),
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// `lo + u (hi - lo)`, u in 0..=1.
fn lerp(lo: f64, hi: f64, u: f64) -> f64 {
    (lo + u * (hi - lo)).clamp(lo, hi)
}

/// A valid config far from the defaults: every safety rule, the protocol, the session's names
/// and the process settings drawn within what validation accepts (dependent fields derived from
/// the ones they depend on).
fn valid_config() -> impl Strategy<Value = Config> {
    let safety = (
        (
            1.0f64..=500.0,
            proptest::collection::vec(0.01f64..=1.0, 1..6),
        ),
        (10u32..=40, 1u32..=10, 10.0f64..=150.0),
        (0.0f64..=1.0, 0.0f64..=1.0, 0.0f64..=1.0, 0.0f64..=1.0),
        (15.0f64..=100.0, 5.0f64..=600.0, 5u32..=1000),
        (
            0.01f64..=15.0,
            0.4f64..=1.0,
            -0.5f64..=0.0,
            2.0f64..=2.8,
            0.01f64..=1.0,
        ),
    );
    let session = (
        "[A-Za-z0-9_-]{1,32}",
        0u64..=i64::MAX as u64,
        any::<String>(),
        proptest::collection::vec((0u8..=99, proptest::option::of(0usize..64)), 4),
    );
    let choices = (
        prop::sample::select(fes_shared::config::EstimatorKind::ALL.to_vec()),
        prop::sample::select(vec![
            ControllerMode::Protocol,
            ControllerMode::Assist,
            ControllerMode::Idle,
        ]),
        prop::sample::select(Compression::ALL.to_vec()),
        (1u64..=1000, 1u64..=200, 0u32..100),
    );
    (safety, session, choices).prop_map(|(safety, session, choices)| {
        let (
            (pw_max, peak_fractions),
            (up, down, step_ms),
            (u_slew, u_cont, u_window, u_dose),
            (watchdog, forced_rest, resume),
            (motor_max, motor_slew, elbow_min, elbow_max, deflection),
        ) = safety;
        let mut c = Config::default();
        let p = &mut c.protocol;
        p.peaks_us = peak_fractions.iter().map(|f| f * pw_max).collect();
        (p.up_steps, p.down_steps, p.step_ms) = (up, down, step_ms);
        p.cycles = choices.3.2;
        let max_peak = p.peaks_us.iter().copied().fold(0.0, f64::max);
        let stim_s = (up + down - 1) as f64 * step_ms * 1e-3;
        let s = &mut c.safety;
        s.pw_max_us = pw_max;
        s.slew_up_us_per_10ms = lerp(
            max_peak / up as f64,
            config::HARD_SLEW_UP_US_PER_10MS,
            u_slew,
        );
        // At least half an assist period of FES (the default period is 6 s).
        s.max_continuous_stim_s = lerp(stim_s.max(3.0), config::HARD_CONTINUOUS_MAX_S, u_cont);
        let min_window = (s.max_continuous_stim_s / config::HARD_DOSE_DUTY_MAX).ceil();
        s.dose_window_s = lerp(min_window, config::HARD_DOSE_WINDOW_MAX_S, u_window).round();
        s.max_dose_s = lerp(
            s.max_continuous_stim_s,
            config::HARD_DOSE_DUTY_MAX * s.dose_window_s,
            u_dose,
        );
        (s.watchdog_ms, s.forced_rest_s, s.resume_after_valid) = (watchdog, forced_rest, resume);
        (s.motor_max_nm, s.motor_slew_nm_per_10ms) = (motor_max, motor_slew);
        (s.elbow_min_rad, s.elbow_max_rad, s.max_deflection_rad) =
            (elbow_min, elbow_max, deflection);
        c.assist.index_pw_us = pw_max * peak_fractions[0];
        let (namespace, seed, subject_id, rts) = session;
        (c.session.namespace, c.session.seed, c.session.subject_id) = (namespace, seed, subject_id);
        for (prt, (priority, cpu)) in [
            &mut c.rt.acquisition,
            &mut c.rt.estimator,
            &mut c.rt.controller,
            &mut c.rt.recorder,
        ]
        .into_iter()
        .zip(rts)
        {
            (prt.priority, prt.cpu) = (priority, cpu);
        }
        let (kind, mode, compression, (flush, poll, _)) = choices;
        c.estimator.kind = kind;
        c.controller.mode = mode;
        c.recorder.compression = compression;
        (c.recorder.flush_interval_ms, c.recorder.poll_interval_ms) = (flush, poll);
        c
    })
}

/// A value past a hard bound for the field at `index` of [`BOUNDED`], set in a default config.
fn with_one_field_out_of_bounds(index: usize, beyond: f64, kind: u8) -> Config {
    let mut c = Config::default();
    let s = &mut c.safety;
    // `beyond` > 0: how far past the bound; `kind` picks above, below, or a non-finite value.
    let pick = |lo: f64, hi: f64| match kind % 4 {
        0 => hi + beyond,
        1 => lo - beyond,
        2 => f64::NAN,
        _ => f64::INFINITY,
    };
    match BOUNDED[index] {
        "safety.pw_max_us" => s.pw_max_us = pick(0.0, config::HARD_PW_LIMIT_US),
        "safety.slew_up_us_per_10ms" => {
            s.slew_up_us_per_10ms = pick(0.0, config::HARD_SLEW_UP_US_PER_10MS)
        }
        "safety.watchdog_ms" => s.watchdog_ms = pick(15.0, config::HARD_WATCHDOG_MAX_MS),
        "safety.max_continuous_stim_s" => {
            s.max_continuous_stim_s = pick(0.0, config::HARD_CONTINUOUS_MAX_S)
        }
        "safety.forced_rest_s" => s.forced_rest_s = pick(config::HARD_REST_MIN_S, 600.0),
        "safety.dose_window_s" => {
            s.dose_window_s = pick(
                config::HARD_DOSE_WINDOW_MIN_S,
                config::HARD_DOSE_WINDOW_MAX_S,
            )
        }
        "safety.max_dose_s" => {
            s.max_dose_s = pick(0.0, config::HARD_DOSE_DUTY_MAX * s.dose_window_s)
        }
        "safety.resume_after_valid" => {
            s.resume_after_valid = if kind % 2 == 0 {
                1001 + beyond as u32
            } else {
                config::HARD_RESUME_MIN - 1 - (beyond as u32 % config::HARD_RESUME_MIN)
            }
        }
        "safety.motor_max_nm" => s.motor_max_nm = pick(0.0, config::HARD_MOTOR_MAX_NM),
        "safety.motor_slew_nm_per_10ms" => {
            s.motor_slew_nm_per_10ms = pick(0.0, config::HARD_MOTOR_SLEW_NM_PER_10MS)
        }
        "safety.elbow_min_rad" => {
            s.elbow_min_rad = match kind % 3 {
                0 => config::HARD_ELBOW_MIN_RAD - beyond,
                1 => f64::NAN,
                _ => f64::NEG_INFINITY,
            }
        }
        "safety.elbow_max_rad" => {
            s.elbow_max_rad = match kind % 3 {
                0 => config::HARD_ELBOW_MAX_RAD + beyond,
                1 => f64::NAN,
                _ => f64::INFINITY,
            }
        }
        "safety.max_deflection_rad" => {
            s.max_deflection_rad = pick(0.0, config::HARD_DEFLECTION_MAX_RAD)
        }
        other => unreachable!("{other} has no generator"),
    }
    c
}

/// Every safety field with a hard bound.
const BOUNDED: [&str; 13] = [
    "safety.pw_max_us",
    "safety.slew_up_us_per_10ms",
    "safety.watchdog_ms",
    "safety.max_continuous_stim_s",
    "safety.forced_rest_s",
    "safety.dose_window_s",
    "safety.max_dose_s",
    "safety.resume_after_valid",
    "safety.motor_max_nm",
    "safety.motor_slew_nm_per_10ms",
    "safety.elbow_min_rad",
    "safety.elbow_max_rad",
    "safety.max_deflection_rad",
];

/// Lines that look like a config: known sections and keys, values of every TOML kind.
fn config_like_text() -> impl Strategy<Value = String> {
    let line = prop_oneof![
        prop::sample::select(vec![
            "[safety]",
            "[protocol]",
            "[device]",
            "[device.serial]",
            "[assist]",
            "[rt]",
            "[rt.acquisition]",
            "[estimator.pf]",
            "[session]",
            "[recorder]",
            "[[protocol]]",
        ])
        .prop_map(str::to_owned),
        (
            prop::sample::select(vec![
                "pw_max_us",
                "slew_up_us_per_tick",
                "watchdog_ms",
                "up_steps",
                "down_steps",
                "peaks_us",
                "time_scale",
                "source",
                "namespace",
                "cpu",
                "priority",
                "seed",
                "particles",
                "dose_window_s",
                "elbow_min_rad",
                "timeout_ms",
            ]),
            prop::sample::select(vec![
                "0",
                "-1",
                "4294967295",
                "18446744073709551615",
                "9223372036854775807",
                "1e308",
                "-0.0",
                "nan",
                "inf",
                "-inf",
                "\"serial\"",
                "\"replay:\"",
                "[]",
                "[1, 2.5]",
                "{}",
                "true",
                "\"\"",
                "1979-05-27",
                "0.5",
                "300.0",
                "[nan]",
            ]),
        )
            .prop_map(|(k, v)| format!("{k} = {v}")),
        "[ -~]{0,20}",
    ];
    proptest::collection::vec(line, 0..12).prop_map(|lines| lines.join("\n"))
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn a_valid_config_survives_to_toml_and_parse(cfg in valid_config()) {
        cfg.validate().map_err(|e| TestCaseError::fail(format!("generated an invalid config: {e}")))?;
        let back = Config::parse(&cfg.to_toml()).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(back, cfg);
    }

    #[test]
    fn one_safety_field_past_its_hard_bound_is_refused_naming_it(
        index in 0..BOUNDED.len(),
        beyond in 1e-6f64..1e6,
        kind in any::<u8>(),
    ) {
        let cfg = with_one_field_out_of_bounds(index, beyond, kind);
        let field = BOUNDED[index];
        // Refused both as a value and as the TOML a user would write.
        for err in [cfg.validate().err(), Config::parse(&cfg.to_toml()).err()] {
            let err = err.ok_or_else(|| TestCaseError::fail(format!("{field} accepted")))?;
            let text = err.to_string();
            prop_assert!(text.contains(&format!("`{field}`")), "{}: {}", field, text);
        }
    }

    #[test]
    fn no_text_panics_the_parser(text in config_like_text()) {
        if let Ok(cfg) = Config::parse(&text) {
            prop_assert!(cfg.validate().is_ok());
            prop_assert_eq!(Config::parse(&cfg.to_toml()).ok(), Some(cfg));
        }
    }

    #[test]
    fn no_unicode_soup_panics_the_parser(text in any::<String>()) {
        let _ = Config::parse(&text);
    }
}
