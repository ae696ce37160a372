//! Feeds arbitrary text to `Trial::from_csv`. It must never panic; a trial it accepts has at
//! least one row, finite values, non-negative pulse widths and strictly increasing times, and
//! survives the trip through `to_csv` (the simulator's writer) bit for bit.
#![no_main]

use std::path::Path;

use fes_offline::simulate::to_csv;
use fes_offline::trial::Trial;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let Ok(trial) = Trial::from_csv(Path::new("fuzz.csv"), &text) else {
        return;
    };
    assert!(!trial.rows.is_empty());
    for r in &trial.rows {
        assert!(r.t_s.is_finite() && r.pw_us.is_finite() && r.z_nm.is_finite());
        assert!(r.pw_us >= 0.0);
        assert!(r.truth_nm.is_none_or(f64::is_finite));
    }
    assert!(
        trial.rows.windows(2).all(|w| w[0].t_s < w[1].t_s),
        "times do not increase"
    );
    let back = Trial::from_csv(Path::new("again.csv"), &to_csv(&trial)).expect("to_csv reads back");
    assert_eq!(back.rows, trial.rows);
});
