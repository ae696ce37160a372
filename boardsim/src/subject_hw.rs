//! The lab circuit on the PC: the virtual subject (fes-subject) stands in for the person, the
//! arm, the SEA and the sensors, as in the firmware's QEMU build.
//!
//! The model steps at its own 100 Hz tick ([`fes_subject::TICK_S`]), so the emulated encoders
//! hold its latest reading for the ten 1 kHz samples of a board tick and the board's mean is the
//! model's reading. It advances once per 10 ms of board time that has passed.
//!
//! Written for the PC rather than shared with `firmware/src/emulated.rs`: moving that one into
//! a no_std crate would change the firmware, which only its QEMU run (not built here) tests.

use fes_board::{Hardware, Motor, PulseWidth, Sample, TICK_US};
use fes_subject::{Drive, Params, VirtualSubject};

/// At most this many model ticks are caught up in one sample, so a long stall of the PC cannot
/// make one sample run seconds of model time.
const MAX_CATCH_UP_TICKS: u64 = 10;

#[derive(Debug)]
pub struct SubjectHardware {
    subject: VirtualSubject,
    drive: Drive,
    reading: fes_subject::Reading,
    /// The board tick the model has reached.
    tick: u64,
}

impl SubjectHardware {
    pub fn new(params: &Params, seed: u64) -> Self {
        let mut subject = VirtualSubject::new(params, seed);
        let reading = subject.sense();
        Self {
            subject,
            drive: Drive::default(),
            reading,
            tick: 0,
        }
    }
}

impl Hardware for SubjectHardware {
    fn sample(&mut self, t_us: u64) -> Sample {
        let k = t_us / TICK_US;
        let due = k.saturating_sub(self.tick).min(MAX_CATCH_UP_TICKS);
        for _ in 0..due {
            self.reading = self.subject.sense();
        }
        self.tick = self.tick.max(k);
        Sample {
            elbow_rad: self.reading.elbow_rad as f32,
            sea_deflection_rad: self.reading.sea_deflection_rad as f32,
        }
    }

    fn set_pulse_width(&mut self, pw: PulseWidth) {
        self.drive.pw_us = f64::from(pw.us());
        self.subject.set_drive(self.drive);
    }

    fn set_motor(&mut self, motor: Motor) {
        self.drive.motor = match motor {
            Motor::Hold => fes_subject::Motor::Hold,
            Motor::Torque { mnm } => fes_subject::Motor::Torque(f64::from(mnm) / 1000.0),
        };
        self.subject.set_drive(self.drive);
    }

    fn truth_fes_nm(&mut self) -> f32 {
        self.reading.tau_fes_true_nm as f32
    }
}
