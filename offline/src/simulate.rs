//! Trials from the virtual subject, so anyone can reproduce the evaluation.
//!
//! The paper's trial (eight stimulations from 160 to 300 us per cycle, three cycles, about six
//! minutes) on the virtual subject at a fatigue preset; the pulse width goes straight to the
//! subject (no pipeline, no interlock), and z is computed by eq. 6 from its noisy encoders.

use std::fmt::Write as _;

use fes_acquisition_core::device::{Device, Drive};
use fes_acquisition_core::torque::MeasuredTorque;
use fes_acquisition_core::virtual_subject::VirtualSubject;
use fes_controller_core::protocol::Protocol;
use fes_shared::config::{Config, Protocol as ProtocolConfig, TICK_S};

use super::trial::{Row, Trial};

/// Fatigue presets: the factor on Ding 2003's fatigue rates.
pub const PRESETS: [(&str, f64); 3] = [("mild", 1.0), ("moderate", 5.0), ("strong", 15.0)];

/// The paper's protocol: eight peaks from 160 to 300 us, three cycles.
pub fn paper_protocol() -> ProtocolConfig {
    ProtocolConfig {
        peaks_us: (0..8).map(|i| 160.0 + 20.0 * i as f64).collect(),
        cycles: 3,
        ..ProtocolConfig::default()
    }
}

#[derive(Debug, thiserror::Error)]
#[error("unknown preset '{0}' (known: mild, moderate, strong)")]
pub struct UnknownPreset(pub String);

/// Runs the virtual subject at `preset` through the paper's protocol.
pub fn simulate(preset: &str, seed: u64) -> Result<Trial, UnknownPreset> {
    let factor = PRESETS
        .iter()
        .find(|(n, _)| *n == preset)
        .map(|p| p.1)
        .ok_or_else(|| UnknownPreset(preset.into()))?;
    let mut cfg = Config::default();
    cfg.subject.fatigue_factor = factor;
    cfg.protocol = paper_protocol();
    let protocol = Protocol::new(&cfg.protocol);
    let ticks = (cfg.protocol.lead_in_s / TICK_S) as u64
        + protocol.cycle_ticks() * cfg.protocol.cycles as u64;
    let mut subject = VirtualSubject::new(&cfg.subject.params(), seed);
    let mut eq6 = MeasuredTorque::new(&cfg.subject);
    let mut rows = Vec::with_capacity(ticks as usize);
    let mut pw = 0.0;
    for k in 0..ticks {
        let r = subject.read().expect("the virtual subject never fails");
        rows.push(Row {
            t_s: k as f64 * TICK_S,
            pw_us: pw,
            z_nm: eq6.step(&r).z_nm,
            truth_nm: Some(r.tau_fes_true_nm),
            disturbed: false,
        });
        pw = protocol.at(k).pw_us;
        subject
            .apply(Drive::stimulation(pw))
            .expect("the virtual subject never fails");
    }
    Ok(Trial {
        rows,
        stimulations_per_cycle: Some(cfg.protocol.peaks_us.len()),
    })
}

/// The trial as CSV (`t_s,pw_us,z_nm,truth_nm`), every value exactly (shortest round-trip form);
/// a row whose truth is unknown has an empty `truth_nm` field, which [`Trial::from_csv`] reads
/// back as unknown (a `NaN` there would be refused as not finite).
pub fn to_csv(trial: &Trial) -> String {
    let mut out = String::with_capacity(trial.rows.len() * 48);
    out.push_str("t_s,pw_us,z_nm,truth_nm\n");
    for r in &trial.rows {
        let _ = write!(out, "{},{},{},", r.t_s, r.pw_us, r.z_nm);
        let _ = match r.truth_nm {
            Some(t) => writeln!(out, "{t}"),
            None => writeln!(out),
        };
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn a_simulated_trial_is_repeatable_and_round_trips_through_csv() {
        let a = simulate("strong", 3).unwrap();
        assert_eq!(a, simulate("strong", 3).unwrap());
        assert_ne!(a.rows, simulate("strong", 4).unwrap().rows);
        let back = Trial::from_csv(Path::new("x.csv"), &to_csv(&a)).unwrap();
        assert_eq!(back.rows, a.rows, "CSV must keep every value bit for bit");
        assert!(
            (350.0..370.0).contains(&(a.rows.len() as f64 * TICK_S)),
            "about six minutes"
        );
        assert_eq!(a.infer_stimulations_per_cycle(15.0), Some(8));
    }

    #[test]
    fn stronger_presets_fatigue_more() {
        let peak_of_last_cycle = |p: &str| {
            let t = simulate(p, 1).unwrap();
            let n = t.rows.len();
            let first = t.rows[..n / 3]
                .iter()
                .filter_map(|r| r.truth_nm)
                .fold(0.0, f64::max);
            let last = t.rows[2 * n / 3..]
                .iter()
                .filter_map(|r| r.truth_nm)
                .fold(0.0, f64::max);
            last / first
        };
        let (mild, strong) = (peak_of_last_cycle("mild"), peak_of_last_cycle("strong"));
        assert!(
            strong < mild - 0.1,
            "mild keeps {mild:.2} of its peak, strong {strong:.2}"
        );
        assert!(simulate("extreme", 1).is_err());
    }
}
