//! The virtual subject: a person's biceps under FES on an elbow driven by a motor through an SEA.
//!
//! Muscle: Ding et al. (2007) pulse-width force model with the Ding et al. (2003) fatigue and
//! recovery dynamics, simulated in its own units (newtons, seconds, 50 Hz pulses) and turned into
//! elbow torque by an effective moment arm at the end, so the published dynamics stay intact.
//! Arm: inertia, viscous damping and gravity, coupled to the motor through the SEA spring. The
//! motor either holds its angle (the paper's stationary motor, and the safe state) or drives an
//! SEA torque through its own torque loop, a first-order lag of `motor_time_constant_s`.
//! Sensors: elbow and SEA encoders with analog noise and quantisation. Every draw comes from one
//! seeded PCG generator: a session is repeatable from its seed.

use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64Mcg;

use fes_shared::config::{Subject, TICK_S};

use crate::device::{Device, DeviceError, Drive, Motor, Reading};

/// Published parameters of the force model (seconds, newtons).
mod ding {
    /// Time constant of the calcium-troponin factor CN (s).
    pub const TAU_C: f64 = 0.020;
    /// Force decay time constant without fatigue (s).
    pub const TAU1_REST: f64 = 0.050957;
    /// Force decay time constant of the cross-bridges (s).
    pub const TAU2: f64 = 0.1244;
    /// Force scaling factor without fatigue (N/s).
    pub const A_REST: f64 = 3009.0;
    /// Sensitivity of strongly bound cross-bridges to CN without fatigue.
    pub const KM_REST: f64 = 0.103;
    /// R0 = Km + this (Ding 2003).
    pub const R0_OFFSET: f64 = 1.04;
    /// Recovery time constant of the fatigue states (s).
    pub const TAU_FAT: f64 = 127.0;
    /// Fatigue rates per newton of force (converted from ms units).
    pub const ALPHA_A: f64 = -4.0e-7 * 1e6; // 1/s^2
    pub const ALPHA_KM: f64 = 1.9e-8 * 1e3; // 1/(s N)
    pub const ALPHA_TAU1: f64 = 2.1e-5; // 1/N
    /// Pulse-width threshold and scale of the recruitment curve (us), Ding 2007.
    pub const PD0_US: f64 = 131.2;
    pub const PDT_US: f64 = 194.9;
    /// Stimulation frequency (Hz) and its period (s).
    pub const PULSE_PERIOD_S: f64 = 1.0 / 50.0;
}

/// Integration step of the muscle and arm ODEs (s): 20 per 10 ms tick.
const SUBSTEP_S: f64 = 0.0005;
const SUBSTEPS: usize = (TICK_S / SUBSTEP_S + 0.5) as usize;

/// Fraction of the maximal force recruited at pulse width `pw_us` (Ding 2007).
pub fn recruitment(pw_us: f64) -> f64 {
    if pw_us <= ding::PD0_US {
        0.0
    } else {
        1.0 - (-(pw_us - ding::PD0_US) / ding::PDT_US).exp()
    }
}

/// The biceps' force and fatigue state.
#[derive(Debug, Clone)]
pub struct Muscle {
    fatigue_factor: f64,
    /// Sum of pulse responses `sum R_i exp(-(t - t_i)/tau_c)` driving CN.
    drive: f64,
    cn: f64,
    force_n: f64,
    a: f64,
    km: f64,
    tau1: f64,
    recruited: f64,
    t_s: f64,
    next_pulse_s: f64,
    last_pulse_s: f64,
}

impl Muscle {
    pub fn new(fatigue_factor: f64) -> Self {
        Self {
            fatigue_factor,
            drive: 0.0,
            cn: 0.0,
            force_n: 0.0,
            a: ding::A_REST,
            km: ding::KM_REST,
            tau1: ding::TAU1_REST,
            recruited: 0.0,
            t_s: 0.0,
            next_pulse_s: 0.0,
            last_pulse_s: f64::NEG_INFINITY,
        }
    }

    /// Force (N).
    pub fn force_n(&self) -> f64 {
        self.force_n
    }

    /// Force scaling factor A (N/s): falls with fatigue, recovers at rest.
    pub fn a(&self) -> f64 {
        self.a
    }

    /// A / A_rest: Ding's force scaling factor against its rested value (1 = fresh).
    pub fn a_relative(&self) -> f64 {
        self.a / ding::A_REST
    }

    /// The peak force (N) that `seconds` of stimulation at `pw_us` would give this muscle, with
    /// its present fatigue, starting from no activation: the subject's true FES capacity.
    pub fn test_force_n(&self, pw_us: f64, seconds: f64) -> f64 {
        let mut m = Self {
            drive: 0.0,
            cn: 0.0,
            force_n: 0.0,
            recruited: 0.0,
            t_s: 0.0,
            next_pulse_s: 0.0,
            last_pulse_s: f64::NEG_INFINITY,
            ..self.clone()
        };
        let mut peak: f64 = 0.0;
        for _ in 0..(seconds / SUBSTEP_S).round() as usize {
            m.substep(SUBSTEP_S, pw_us);
            peak = peak.max(m.force_n);
        }
        peak
    }

    /// Advances by `dt` seconds with pulses of width `pw_us` (no pulses when 0).
    fn substep(&mut self, dt: f64, pw_us: f64) {
        if self.t_s + 1e-12 >= self.next_pulse_s {
            self.next_pulse_s += ding::PULSE_PERIOD_S;
            if pw_us > 0.0 {
                let r0 = self.km + ding::R0_OFFSET;
                let ri = 1.0 + (r0 - 1.0) * (-(self.t_s - self.last_pulse_s) / ding::TAU_C).exp();
                self.drive += ri;
                self.last_pulse_s = self.t_s;
                self.recruited = recruitment(pw_us);
            }
        }
        let s = self.cn / (self.km + self.cn);
        let d_cn = (self.drive - self.cn) / ding::TAU_C;
        let d_f = self.a * self.recruited * s - self.force_n / (self.tau1 + ding::TAU2 * s);
        let k = self.fatigue_factor * self.force_n;
        let d_a = -(self.a - ding::A_REST) / ding::TAU_FAT + ding::ALPHA_A * k;
        let d_km = -(self.km - ding::KM_REST) / ding::TAU_FAT + ding::ALPHA_KM * k;
        let d_tau1 = -(self.tau1 - ding::TAU1_REST) / ding::TAU_FAT + ding::ALPHA_TAU1 * k;

        self.drive *= (-dt / ding::TAU_C).exp();
        self.cn += dt * d_cn;
        self.force_n = (self.force_n + dt * d_f).max(0.0);
        self.a = (self.a + dt * d_a).max(0.0);
        self.km = (self.km + dt * d_km).max(1e-6);
        self.tau1 = (self.tau1 + dt * d_tau1).max(1e-4);
        self.t_s += dt;
    }
}

/// Elbow joint and motor state.
#[derive(Debug, Clone, Copy)]
struct Arm {
    theta: f64,
    omega: f64,
    /// Motor-side angle of the SEA (rad).
    motor: f64,
}

/// The whole virtual subject on the motor, as a [`Device`].
#[derive(Debug)]
pub struct VirtualSubject {
    p: Subject,
    muscle: Muscle,
    arm: Arm,
    drive: Drive,
    rng: Pcg64Mcg,
    noise: Normal<f64>,
    quantum_rad: f64,
    started: bool,
    ticks: u64,
}

impl VirtualSubject {
    pub fn new(p: &Subject, seed: u64) -> Self {
        let mut s = Self {
            p: p.clone(),
            muscle: Muscle::new(p.fatigue_factor),
            arm: Arm {
                theta: p.motor_angle_rad,
                omega: 0.0,
                motor: p.motor_angle_rad,
            },
            drive: Drive::default(),
            rng: Pcg64Mcg::seed_from_u64(seed),
            noise: Normal::new(0.0, p.angle_noise_rad)
                .expect("validated: noise is finite and >= 0"),
            quantum_rad: std::f64::consts::TAU / (1u64 << p.encoder_bits) as f64,
            started: false,
            ticks: 0,
        };
        s.arm.theta = s.rest_angle();
        s
    }

    /// Where the arm rests without FES: SEA torque balances gravity.
    fn rest_angle(&self) -> f64 {
        let (k, g, m) = (
            self.p.sea_stiffness_nm_per_rad,
            self.p.gravity_nm,
            self.p.motor_angle_rad,
        );
        let mut th = m;
        for _ in 0..50 {
            th -= (k * (m - th) - g * th.sin()) / (-k - g * th.cos());
        }
        th
    }

    pub fn muscle(&self) -> &Muscle {
        &self.muscle
    }

    /// True FES torque about the elbow (N.m).
    pub fn fes_torque_nm(&self) -> f64 {
        self.muscle.force_n() * self.p.moment_arm_m
    }

    /// True torque of the SEA on the arm (N.m, positive in flexion).
    pub fn sea_torque_nm(&self) -> f64 {
        self.p.sea_stiffness_nm_per_rad * (self.arm.motor - self.arm.theta)
    }

    /// True elbow angle (rad).
    pub fn elbow_rad(&self) -> f64 {
        self.arm.theta
    }

    /// Advances the subject by one tick with the current drive.
    pub fn advance_tick(&mut self) {
        let p = &self.p;
        for _ in 0..SUBSTEPS {
            self.muscle.substep(SUBSTEP_S, self.drive.pw_us);
            let tau_f = self.muscle.force_n() * p.moment_arm_m;
            let k = p.sea_stiffness_nm_per_rad;
            let tau_a = k * (self.arm.motor - self.arm.theta);
            let tau_g = p.gravity_nm * self.arm.theta.sin();
            let acc =
                (tau_f + tau_a - tau_g - p.damping_nms_per_rad * self.arm.omega) / p.inertia_kgm2;
            if let Motor::Torque(nm) = self.drive.motor {
                // The torque loop moves the motor with the arm and closes the deflection error.
                let deflection_error = nm / k - (self.arm.motor - self.arm.theta);
                self.arm.motor +=
                    SUBSTEP_S * (self.arm.omega + deflection_error / p.motor_time_constant_s);
            }
            self.arm.omega += SUBSTEP_S * acc;
            self.arm.theta += SUBSTEP_S * self.arm.omega;
        }
    }

    fn encoder(&mut self, angle: f64) -> f64 {
        let noisy = angle + self.noise.sample(&mut self.rng);
        (noisy / self.quantum_rad).round() * self.quantum_rad
    }
}

impl Device for VirtualSubject {
    fn simulated(&self) -> bool {
        true
    }

    fn read(&mut self) -> Result<Reading, DeviceError> {
        if self.started {
            self.advance_tick();
            self.ticks += 1;
        }
        self.started = true;
        let mut elbow_rad = self.encoder(self.arm.theta);
        let t_s = self.ticks as f64 * TICK_S;
        let fault = (self.p.sensor_fault_at_s, self.p.sensor_fault_s);
        if fault.0 > 0.0 && (fault.0..fault.0 + fault.1).contains(&t_s) {
            elbow_rad = f64::NAN;
        }
        let sea_deflection_rad = self.encoder(self.arm.motor - self.arm.theta);
        Ok(Reading {
            elbow_rad,
            sea_deflection_rad,
            tau_fes_true_nm: self.fes_torque_nm(),
        })
    }

    fn apply(&mut self, drive: Drive) -> Result<(), DeviceError> {
        self.drive = drive;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::torque::MeasuredTorque;

    /// Force after `seconds` of constant stimulation from rest (N).
    fn force_after(pw_us: f64, seconds: f64) -> f64 {
        let mut s = VirtualSubject::new(
            &Subject {
                fatigue_factor: 1.0,
                ..Subject::default()
            },
            1,
        );
        s.apply(Drive::stimulation(pw_us)).unwrap();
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
    fn torque_is_in_the_elbow_range_and_z_measures_it() {
        let mut s = VirtualSubject::new(&Subject::default(), 3);
        let mut eq6 = MeasuredTorque::new(&Subject::default());
        s.apply(Drive::stimulation(300.0)).unwrap();
        let mut last = None;
        for _ in 0..200 {
            let r = s.read().unwrap();
            last = Some((r, eq6.step(&r)));
        }
        let (r, t) = last.unwrap();
        assert!(
            (2.0..4.0).contains(&r.tau_fes_true_nm),
            "torque {} N.m",
            r.tau_fes_true_nm
        );
        let z = t.z_nm;
        assert!(
            (z - r.tau_fes_true_nm).abs() < 0.15,
            "z {z} vs true {}",
            r.tau_fes_true_nm
        );
    }

    /// Peak torque of a 3.6 s stimulation at 300 us.
    fn stimulate(s: &mut VirtualSubject, on_ticks: usize, off_ticks: usize) -> f64 {
        let mut peak: f64 = 0.0;
        s.apply(Drive::stimulation(300.0)).unwrap();
        for _ in 0..on_ticks {
            s.advance_tick();
            peak = peak.max(s.fes_torque_nm());
        }
        s.apply(Drive::default()).unwrap();
        for _ in 0..off_ticks {
            s.advance_tick();
        }
        peak
    }

    #[test]
    fn the_subject_fatigues_under_stimulation_and_recovers_at_rest() {
        let mut s = VirtualSubject::new(
            &Subject {
                fatigue_factor: 15.0,
                ..Subject::default()
            },
            1,
        );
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
        let mut s = VirtualSubject::new(
            &Subject {
                fatigue_factor: 15.0,
                ..Subject::default()
            },
            1,
        );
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
            let mut s = VirtualSubject::new(
                &Subject {
                    fatigue_factor: f,
                    ..Subject::default()
                },
                1,
            );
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
        let p = Subject::default();
        let mut s = VirtualSubject::new(&p, 1);
        let tau = 1.5;
        s.apply(Drive {
            pw_us: 0.0,
            motor: Motor::Torque(tau),
        })
        .unwrap();
        for _ in 0..500 {
            s.advance_tick();
        }
        // At rest the SEA torque balances gravity: g sin(theta) = tau.
        let expected = (tau / p.gravity_nm).asin();
        assert!(
            (s.sea_torque_nm() - tau).abs() < 1e-3,
            "{}",
            s.sea_torque_nm()
        );
        assert!((s.elbow_rad() - expected).abs() < 1e-3, "{}", s.elbow_rad());
        s.apply(Drive::default()).unwrap();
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
    fn readings_are_quantised_and_repeatable_from_the_seed() {
        let read_all = |seed| {
            let mut s = VirtualSubject::new(&Subject::default(), seed);
            (0..50)
                .map(|_| s.read().unwrap().elbow_rad)
                .collect::<Vec<_>>()
        };
        let a = read_all(7);
        assert_eq!(a, read_all(7));
        assert_ne!(a, read_all(8));
        let q = std::f64::consts::TAU / 4096.0;
        assert!(a.iter().all(|v| ((v / q) - (v / q).round()).abs() < 1e-6));
    }
}
