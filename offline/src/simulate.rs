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

/// A virtual subject to evaluate estimators on: the default subject with some parameters
/// changed (data only: every preset runs the same model, `fes_subject`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Preset {
    pub name: &'static str,
    /// What is unlike the default subject.
    pub what: &'static str,
    pub fatigue_factor: f64,
    pub recovery_factor: f64,
    pub activation_delay_s: f64,
    /// Recruitment curve `1 - exp(-((pw - threshold) / scale)^exponent)`: threshold, scale (us)
    /// and exponent.
    pub recruitment: (f64, f64, f64),
    pub voluntary_torque_nm: f64,
    pub voluntary_period_s: f64,
    pub angle_noise_rad: f64,
    pub encoder_bits: u32,
}

/// The default subject (Ding's recruitment curve and recovery, no delay, an arm that moves only
/// under FES, 12-bit encoders with 0.5 mrad of noise) at moderate fatigue.
const BASE: Preset = Preset {
    name: "moderate",
    what: "Ding 2003's fatigue rates x5",
    fatigue_factor: 5.0,
    recovery_factor: 1.0,
    activation_delay_s: 0.0,
    recruitment: (131.2, 194.9, 1.0),
    voluntary_torque_nm: 0.0,
    voluntary_period_s: 4.0,
    angle_noise_rad: 0.0005,
    encoder_bits: 12,
};

/// Every preset: the three fatigue presets of the paper's evaluation, then subjects unlike the
/// virtual subject in one respect each, and one unlike it in all of them.
pub const PRESETS: [Preset; 9] = [
    Preset {
        name: "mild",
        what: "Ding 2003's published fatigue rates",
        fatigue_factor: 1.0,
        ..BASE
    },
    BASE,
    Preset {
        name: "strong",
        what: "fatigue rates x15",
        fatigue_factor: 15.0,
        ..BASE
    },
    Preset {
        name: "s-curve",
        what: "an S-shaped recruitment curve (exponent 2, threshold 110 us, scale 160 us)",
        recruitment: (110.0, 160.0, 2.0),
        ..BASE
    },
    Preset {
        name: "delayed",
        what: "an electromechanical delay of 100 ms",
        activation_delay_s: 0.1,
        ..BASE
    },
    Preset {
        name: "fast-fatigue",
        what: "fatigue rates x30, recovery x3 faster",
        fatigue_factor: 30.0,
        recovery_factor: 3.0,
        ..BASE
    },
    Preset {
        name: "slow-recovery",
        what: "fatigue rates x10, recovery x3 slower",
        fatigue_factor: 10.0,
        recovery_factor: 1.0 / 3.0,
        ..BASE
    },
    Preset {
        name: "moving",
        what: "the arm moves on its own: a voluntary torque of 0.2 N.m, period 3 s, in z not in the truth",
        voluntary_torque_nm: 0.2,
        voluntary_period_s: 3.0,
        ..BASE
    },
    Preset {
        name: "noisy",
        what: "4x the angle noise (2 mrad) and 10-bit encoders (0.12 N.m per SEA count)",
        angle_noise_rad: 0.002,
        encoder_bits: 10,
        ..BASE
    },
];

/// Unlike the default subject in every respect at once.
pub const UNLIKE: Preset = Preset {
    name: "unlike",
    what: "all of s-curve, delayed (60 ms), fatigue x20 with recovery x2, moving (0.15 N.m) and noisy",
    fatigue_factor: 20.0,
    recovery_factor: 2.0,
    activation_delay_s: 0.06,
    recruitment: (110.0, 160.0, 2.0),
    voluntary_torque_nm: 0.15,
    voluntary_period_s: 3.0,
    angle_noise_rad: 0.002,
    encoder_bits: 10,
};

/// The preset called `name`.
pub fn preset(name: &str) -> Result<Preset, UnknownPreset> {
    all_presets()
        .find(|p| p.name == name)
        .copied()
        .ok_or_else(|| UnknownPreset(name.into()))
}

impl Preset {
    /// The session config's subject with this preset's parameters.
    pub fn apply(&self, s: &mut fes_shared::config::Subject) {
        s.fatigue_factor = self.fatigue_factor;
        s.recovery_factor = self.recovery_factor;
        s.activation_delay_s = self.activation_delay_s;
        (
            s.recruitment_threshold_us,
            s.recruitment_scale_us,
            s.recruitment_exponent,
        ) = self.recruitment;
        s.voluntary_torque_nm = self.voluntary_torque_nm;
        s.voluntary_period_s = self.voluntary_period_s;
        s.angle_noise_rad = self.angle_noise_rad;
        s.encoder_bits = self.encoder_bits;
    }
}

/// The paper's protocol: eight peaks from 160 to 300 us, three cycles.
pub fn paper_protocol() -> ProtocolConfig {
    ProtocolConfig {
        peaks_us: (0..8).map(|i| 160.0 + 20.0 * i as f64).collect(),
        cycles: 3,
        ..ProtocolConfig::default()
    }
}

#[derive(Debug, thiserror::Error)]
#[error(
    "unknown preset '{0}' (known: mild, moderate, strong, s-curve, delayed, fast-fatigue, slow-recovery, moving, noisy, unlike)"
)]
pub struct UnknownPreset(pub String);

/// Runs the virtual subject at `preset` through the paper's protocol.
pub fn simulate(name: &str, seed: u64) -> Result<Trial, UnknownPreset> {
    Ok(simulate_subject(
        &preset(name)?,
        seed,
        paper_protocol().cycles,
    ))
}

/// Every preset `simulate` knows: [`PRESETS`], then [`UNLIKE`].
pub fn all_presets() -> impl Iterator<Item = &'static Preset> {
    PRESETS.iter().chain([&UNLIKE])
}

/// Runs the virtual subject of `preset` through `cycles` cycles of the paper's protocol.
pub fn simulate_subject(preset: &Preset, seed: u64, cycles: u32) -> Trial {
    let mut cfg = Config::default();
    preset.apply(&mut cfg.subject);
    cfg.protocol = ProtocolConfig {
        cycles,
        ..paper_protocol()
    };
    let protocol = Protocol::new(&cfg.protocol);
    let ticks = (cfg.protocol.lead_in_s / TICK_S) as u64
        + protocol.cycle_ticks() * cfg.protocol.cycles as u64;
    let mut subject = VirtualSubject::new(&cfg.subject, seed);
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
    Trial {
        rows,
        stimulations_per_cycle: Some(cfg.protocol.peaks_us.len()),
    }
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
