//! The whole virtual subject behind the device boundary: [`Drive`] in, [`Reading`] out.
//!
//! One tick is [`crate::TICK_S`] of session time, integrated in [`crate::SUBSTEPS`] substeps of
//! the muscle and then the arm. Sensors: the elbow and SEA encoders read the true angles plus
//! analog noise, quantised to the encoder's resolution; the elbow encoder can be made to fail
//! (NaN) for a while, to test the interlock's plausibility rule. The order of calls is the
//! board's: [`VirtualSubject::sense`] at tick k (which first advances the model over the tick
//! just ended, with the drive applied during it), then [`VirtualSubject::set_drive`] with the
//! drive for the tick that follows.

use core::f64::consts::TAU;

use crate::arm::Arm;
use crate::boundary::{Drive, Reading};
use crate::muscle::Muscle;
use crate::noise::Gaussian;
use crate::params::Params;
use crate::{SUBSTEP_S, SUBSTEPS, TICK_S};

/// The virtual subject on the motor.
#[derive(Debug, Clone)]
pub struct VirtualSubject {
    p: Params,
    muscle: Muscle,
    arm: Arm,
    drive: Drive,
    noise: Gaussian,
    quantum_rad: f64,
    started: bool,
    ticks: u64,
    /// Ticks the model has advanced (the clock of the voluntary torque).
    ticks_advanced: u64,
}

impl VirtualSubject {
    /// A rested subject with the arm at rest on the holding motor; `seed` fixes every noise draw.
    pub fn new(p: &Params, seed: u64) -> Self {
        Self {
            p: *p,
            muscle: Muscle::new(p),
            arm: Arm::at_rest(p),
            drive: Drive::default(),
            noise: Gaussian::new(p.angle_noise_rad, seed),
            quantum_rad: TAU / (1u64 << p.encoder_bits) as f64,
            started: false,
            ticks: 0,
            ticks_advanced: 0,
        }
    }

    pub fn params(&self) -> &Params {
        &self.p
    }

    pub fn muscle(&self) -> &Muscle {
        &self.muscle
    }

    /// True FES torque about the elbow (N.m): the muscle's alone, never the voluntary torque.
    pub fn fes_torque_nm(&self) -> f64 {
        self.muscle.force_n() * self.p.moment_arm_m
    }

    /// True torque of the SEA on the arm (N.m, positive in flexion).
    pub fn sea_torque_nm(&self) -> f64 {
        self.arm.sea_torque_nm(&self.p)
    }

    /// True elbow angle (rad).
    pub fn elbow_rad(&self) -> f64 {
        self.arm.theta
    }

    /// The drive applied now.
    pub fn drive(&self) -> Drive {
        self.drive
    }

    /// Advances the subject by one tick with the current drive, without reading the sensors (so
    /// without a noise draw).
    pub fn advance_tick(&mut self) {
        for i in 0..SUBSTEPS {
            self.muscle.substep(SUBSTEP_S, self.drive.pw_us);
            let mut tau_nm = self.muscle.force_n() * self.p.moment_arm_m;
            if self.p.voluntary_torque_nm != 0.0 {
                let t_s = self.ticks_advanced as f64 * TICK_S + i as f64 * SUBSTEP_S;
                tau_nm +=
                    self.p.voluntary_torque_nm * libm::sin(TAU * t_s / self.p.voluntary_period_s);
            }
            self.arm
                .substep(&self.p, SUBSTEP_S, tau_nm, self.drive.motor);
        }
        self.ticks_advanced += 1;
    }

    /// Reads the sensors at the current tick; from the second call on, first advances the model
    /// by the tick since the previous one with the drive applied in it. Draws two noise values.
    pub fn sense(&mut self) -> Reading {
        if self.started {
            self.advance_tick();
            self.ticks += 1;
        }
        self.started = true;
        let mut elbow_rad = self.encoder(self.arm.theta);
        let t_s = self.ticks as f64 * TICK_S;
        let (at, lasting) = (self.p.sensor_fault_at_s, self.p.sensor_fault_s);
        if at > 0.0 && (at..at + lasting).contains(&t_s) {
            elbow_rad = f64::NAN;
        }
        let sea_deflection_rad = self.encoder(self.arm.motor - self.arm.theta);
        Reading {
            elbow_rad,
            sea_deflection_rad,
            tau_fes_true_nm: self.fes_torque_nm(),
        }
    }

    /// Applies `drive` until the next call.
    pub fn set_drive(&mut self, drive: Drive) {
        self.drive = drive;
    }

    /// An encoder's reading of `angle`: analog noise, then quantisation.
    fn encoder(&mut self, angle: f64) -> f64 {
        let noisy = angle + self.noise.sample();
        libm::round(noisy / self.quantum_rad) * self.quantum_rad
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use std::vec::Vec;

    use super::*;
    use crate::boundary::Motor;
    use crate::fingerprint;

    fn with_fatigue(fatigue_factor: f64) -> Params {
        Params {
            fatigue_factor,
            ..Params::default()
        }
    }

    /// Force after `seconds` of constant stimulation from rest (N).
    fn force_after(pw_us: f64, seconds: f64) -> f64 {
        let mut s = VirtualSubject::new(&with_fatigue(1.0), 1);
        s.set_drive(Drive::stimulation(pw_us));
        for _ in 0..(seconds / TICK_S) as usize {
            s.advance_tick();
        }
        s.muscle().force_n()
    }

    #[test]
    fn force_matches_the_published_recruitment_curve() {
        // DESIGN.md's check of Ding 2007 (1.5 s at 50 Hz): ~60 N at 160 us, ~130 N at 200,
        // ~250 N at 300, ~370 N at 500, nothing below the 131 us threshold.
        assert!(force_after(120.0, 1.5) < 1e-9);
        for (pw, expected) in [
            (160.0, 60.0),
            (200.0, 130.0),
            (300.0, 250.0),
            (500.0, 370.0),
        ] {
            let f = force_after(pw, 1.5);
            assert!(
                (f - expected).abs() < 0.15 * expected,
                "{pw} us: {f:.1} N, expected about {expected} N"
            );
        }
    }

    #[test]
    fn the_default_subject_gives_elbow_torque_of_about_3_nm_at_300_us() {
        // DESIGN.md: a moment arm of about 0.012 m gives 3 N.m at 300 us.
        let mut s = VirtualSubject::new(&with_fatigue(1.0), 1);
        s.set_drive(Drive::stimulation(300.0));
        for _ in 0..150 {
            s.advance_tick();
        }
        let tau = s.fes_torque_nm();
        assert!((tau - 3.0).abs() < 0.45, "{tau} N.m");
    }

    /// Peak torque of `on_ticks` of stimulation at 300 us, then `off_ticks` of rest.
    fn stimulate(s: &mut VirtualSubject, on_ticks: usize, off_ticks: usize) -> f64 {
        let mut peak: f64 = 0.0;
        s.set_drive(Drive::stimulation(300.0));
        for _ in 0..on_ticks {
            s.advance_tick();
            peak = peak.max(s.fes_torque_nm());
        }
        s.set_drive(Drive::default());
        for _ in 0..off_ticks {
            s.advance_tick();
        }
        peak
    }

    #[test]
    fn the_subject_fatigues_under_stimulation_and_recovers_at_rest() {
        let mut s = VirtualSubject::new(&with_fatigue(15.0), 1);
        let first = stimulate(&mut s, 360, 300);
        let mut later = first;
        for _ in 0..15 {
            later = stimulate(&mut s, 360, 300);
        }
        assert!(
            later < 0.8 * first,
            "no fatigue: first peak {first:.2}, later {later:.2} N.m"
        );
        let a_fatigued = s.muscle().a();
        stimulate(&mut s, 0, 30_000); // 5 minutes of rest
        let recovered = stimulate(&mut s, 360, 0);
        assert!(s.muscle().a() > a_fatigued);
        assert!(
            recovered > later + 0.5 * (first - later),
            "no recovery: {later:.2} -> {recovered:.2} N.m (fresh {first:.2})"
        );
    }

    #[test]
    fn the_capacity_test_sees_fatigue_without_changing_the_subject() {
        let mut s = VirtualSubject::new(&with_fatigue(15.0), 1);
        let fresh = s.muscle().test_force_n(300.0, 1.5);
        // DESIGN.md's ~250 N at 300 us (this is the peak, ripple included).
        assert!((220.0..320.0).contains(&fresh), "fresh {fresh:.1} N");
        for _ in 0..10 {
            stimulate(&mut s, 360, 300);
        }
        let before = s.muscle().clone();
        let tired = s.muscle().test_force_n(300.0, 1.5);
        assert!(
            tired < 0.9 * fresh,
            "fresh {fresh:.1} N, tired {tired:.1} N"
        );
        assert!(s.muscle().a_relative() < 1.0);
        assert_eq!(s.muscle().force_n(), before.force_n());
    }

    #[test]
    fn stronger_fatigue_factor_fatigues_more() {
        let run = |f: f64| {
            let mut s = VirtualSubject::new(&with_fatigue(f), 1);
            let first = stimulate(&mut s, 360, 300);
            let mut last = first;
            for _ in 0..10 {
                last = stimulate(&mut s, 360, 300);
            }
            last / first
        };
        let (mild, strong) = (run(1.0), run(15.0));
        assert!(
            strong < mild - 0.1,
            "mild kept {mild:.2}, strong kept {strong:.2}"
        );
    }

    #[test]
    fn a_torque_controlled_motor_moves_the_arm_and_a_hold_keeps_it_there() {
        let p = Params::default();
        let mut s = VirtualSubject::new(&p, 1);
        let tau = 1.5;
        s.set_drive(Drive {
            pw_us: 0.0,
            motor: Motor::Torque(tau),
        });
        for _ in 0..500 {
            s.advance_tick();
        }
        // At rest the SEA torque balances gravity: g sin(theta) = tau.
        let expected = libm::asin(tau / p.gravity_nm);
        assert!(
            (s.sea_torque_nm() - tau).abs() < 1e-3,
            "{}",
            s.sea_torque_nm()
        );
        assert!((s.elbow_rad() - expected).abs() < 1e-3, "{}", s.elbow_rad());
        s.set_drive(Drive::default());
        for _ in 0..500 {
            s.advance_tick();
        }
        assert!(
            (s.elbow_rad() - expected).abs() < 1e-3,
            "held at {}",
            s.elbow_rad()
        );
    }

    #[test]
    fn the_arm_starts_at_rest_on_the_holding_motor() {
        let p = Params::default();
        let s = VirtualSubject::new(&p, 1);
        // SEA torque balances gravity, and the angle lies between hanging and the motor's.
        let gravity = p.gravity_nm * libm::sin(s.elbow_rad());
        assert!((s.sea_torque_nm() - gravity).abs() < 1e-12);
        assert!((0.0..p.motor_angle_rad).contains(&s.elbow_rad()));
    }

    /// Every reading of `ticks` ticks of the fingerprint's scripted session (stimulation ramps,
    /// rests, motor torque, an elbow fault), as raw bits so that the comparison is bit for bit.
    fn session_bits(seed: u64, ticks: u32) -> Vec<[u64; 3]> {
        let mut s = VirtualSubject::new(&fingerprint::scripted_params(), seed);
        (0..ticks)
            .map(|k| {
                let r = s.sense();
                s.set_drive(fingerprint::scripted_drive(k));
                [
                    r.elbow_rad.to_bits(),
                    r.sea_deflection_rad.to_bits(),
                    r.tau_fes_true_nm.to_bits(),
                ]
            })
            .collect()
    }

    #[test]
    fn the_same_seed_gives_the_same_readings_bit_for_bit() {
        let a = session_bits(7, 3000);
        assert_eq!(a, session_bits(7, 3000));
        let b = session_bits(8, 3000);
        assert_ne!(a, b);
        // The seed changes only the noise: the true torque is the same whatever the seed.
        assert!(a.iter().zip(&b).all(|(x, y)| x[2] == y[2]));
        // The injected fault is in the stream: ticks 200..205 read NaN at the elbow.
        let nan = f64::NAN.to_bits();
        let faulty: Vec<usize> = (0..a.len()).filter(|&k| a[k][0] == nan).collect();
        assert_eq!(faulty, (200..205).collect::<Vec<_>>());
    }

    /// Elbow errors (reading minus true angle) of `n` ticks at rest with `angle_noise_rad`.
    fn elbow_errors(angle_noise_rad: f64, n: usize) -> Vec<f64> {
        let mut s = VirtualSubject::new(
            &Params {
                angle_noise_rad,
                ..Params::default()
            },
            7,
        );
        let q = TAU / 4096.0;
        (0..n)
            .map(|_| {
                let r = s.sense();
                for v in [r.elbow_rad, r.sea_deflection_rad] {
                    assert!(
                        ((v / q) - libm::round(v / q)).abs() < 1e-6,
                        "{v} not quantised"
                    );
                }
                r.elbow_rad - s.elbow_rad()
            })
            .collect()
    }

    #[test]
    fn readings_are_quantised_and_noisy_as_configured() {
        let q = TAU / 4096.0;
        // Without analog noise an encoder reads the true angle rounded to its quantum.
        let exact = elbow_errors(0.0, 200);
        assert!(exact.iter().all(|e| e.abs() <= q / 2.0 + 1e-12));
        assert!(
            exact.windows(2).all(|w| w[0] == w[1]),
            "no noise, no change"
        );
        // With noise of 10 quanta the rounding error is nearly uniform and independent of it:
        // the error's sd is sqrt(sd^2 + q^2/12), estimated here to 0.5% (n = 20000).
        let sd_rad = 10.0 * q;
        let e = elbow_errors(sd_rad, 20_000);
        let n = e.len() as f64;
        let mean = e.iter().sum::<f64>() / n;
        let sd = libm::sqrt(e.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n);
        let expected = libm::sqrt(sd_rad * sd_rad + q * q / 12.0);
        assert!(mean.abs() < 4.0 * expected / libm::sqrt(n), "mean {mean}");
        assert!(
            (sd - expected).abs() < 0.03 * expected,
            "sd {sd} vs {expected}"
        );
    }
}
