//! The lab circuit under QEMU: the virtual subject (fes-subject, the model the PC's acquisition
//! runs) stands in for the person, the arm, the SEA and the sensors.
//!
//! The model steps at its own 100 Hz tick ([`fes_subject::TICK_S`], 20 substeps each), so the
//! emulated encoders hold its latest reading for the ten 1 kHz samples of a board tick and the
//! board's mean is the model's reading. It is advanced once per 10 ms of board time that has
//! passed, so the subject's time stays the board's when QEMU drops SysTick interrupts.

use fes_board::{Hardware, Motor, PulseWidth, Sample, TICK_US};
use fes_subject::{Drive, Params, VirtualSubject};

/// The seed of every noise draw of the emulated subject: a QEMU run is repeatable.
pub const SUBJECT_SEED: u64 = 1;

/// At most this many model ticks are caught up in one sample, so a long stall of the emulator
/// cannot starve the main loop (the subject then lags board time).
const MAX_CATCH_UP_TICKS: u64 = 10;

#[derive(Debug)]
pub struct Emulated {
    subject: VirtualSubject,
    drive: Drive,
    reading: fes_subject::Reading,
    /// The board tick the model has reached.
    tick: Option<u64>,
}

impl Emulated {
    pub fn new() -> Self {
        let mut subject = VirtualSubject::new(&Params::default(), SUBJECT_SEED);
        let reading = subject.sense();
        Self {
            subject,
            drive: Drive::default(),
            reading,
            tick: Some(0),
        }
    }
}

impl Hardware for Emulated {
    fn sample(&mut self, t_us: u64) -> Sample {
        let k = t_us / TICK_US;
        let reached = self.tick.unwrap_or(0);
        let due = k.saturating_sub(reached).min(MAX_CATCH_UP_TICKS);
        for _ in 0..due {
            self.reading = self.subject.sense();
        }
        self.tick = Some(k.max(reached));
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
