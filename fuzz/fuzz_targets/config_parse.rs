//! Feeds arbitrary text to `Config::parse`. It must never panic; a config it accepts must keep
//! every safety rule within its hard bound, and must survive the trip through `to_toml` (as
//! written into every recording) unchanged: what a recording says the session ran with is what
//! it ran with.
#![no_main]

use fes_shared::config::{self, Config};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(cfg) = Config::parse(text) else {
        return;
    };
    let s = &cfg.safety;
    assert!(s.pw_max_us > 0.0 && s.pw_max_us <= config::HARD_PW_LIMIT_US);
    assert!(
        s.slew_up_us_per_10ms > 0.0 && s.slew_up_us_per_10ms <= config::HARD_SLEW_UP_US_PER_10MS
    );
    assert!(s.watchdog_ms <= config::HARD_WATCHDOG_MAX_MS);
    assert!(s.resume_after_valid >= config::HARD_RESUME_MIN);
    assert!(
        s.max_continuous_stim_s > 0.0 && s.max_continuous_stim_s <= config::HARD_CONTINUOUS_MAX_S
    );
    assert!(s.forced_rest_s >= config::HARD_REST_MIN_S);
    assert!(s.max_dose_s <= config::HARD_DOSE_DUTY_MAX * s.dose_window_s);
    assert!(s.motor_max_nm > 0.0 && s.motor_max_nm <= config::HARD_MOTOR_MAX_NM);
    assert!(
        s.motor_slew_nm_per_10ms > 0.0
            && s.motor_slew_nm_per_10ms <= config::HARD_MOTOR_SLEW_NM_PER_10MS
    );
    assert!(
        s.elbow_min_rad >= config::HARD_ELBOW_MIN_RAD
            && s.elbow_max_rad <= config::HARD_ELBOW_MAX_RAD
    );
    assert!(
        cfg.protocol
            .peaks_us
            .iter()
            .all(|&p| p > 0.0 && p <= s.pw_max_us)
    );

    let again = Config::parse(&cfg.to_toml()).expect("a config's own TOML parses and validates");
    assert_eq!(again, cfg, "to_toml then parse changed the config");
});
