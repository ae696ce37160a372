//! The lab circuit emulated: the virtual subject (fes-subject, the model the PC's acquisition
//! runs) stands in for the person, the arm, the SEA and the sensors. One implementation for
//! both emulated boards: the firmware under QEMU and `fes-board-sim` on the PC.
//!
//! The model steps at its own 100 Hz tick ([`fes_subject::TICK_S`], 20 substeps each), so the
//! emulated encoders hold its latest reading for the ten 1 kHz samples of a board tick and the
//! board's mean is the model's reading. It advances once per 10 ms of board time that has
//! passed, so the subject's time stays the board's when the emulator drops ticks (QEMU's SysTick
//! under load, a stalled PC).

use fes_subject::{Drive, Params, VirtualSubject};

use crate::{Hardware, Motor, PulseWidth, Sample, TICK_US};

/// At most this many model ticks are caught up in one sample, so a long stall cannot starve
/// the board's loop (the subject then lags board time).
const MAX_CATCH_UP_TICKS: u64 = 10;

/// [`Hardware`] over the virtual subject.
#[derive(Debug)]
pub struct SubjectHardware {
    subject: VirtualSubject,
    drive: Drive,
    reading: fes_subject::Reading,
    /// The board tick the model has reached.
    tick: u64,
}

impl SubjectHardware {
    /// The subject with `params`, every noise draw from `seed` (a run is repeatable).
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_subject_advances_once_per_board_tick_and_catches_up_at_most_ten() {
        let mut hw = SubjectHardware::new(&Params::default(), 1);
        let first = hw.sample(0);
        // Within the first board tick the model does not move.
        assert_eq!(hw.sample(9_000), first);
        let _ = hw.sample(10_000);
        assert_eq!(hw.tick, 1);
        // A stall of a second catches up ten model ticks, not a hundred, and board time wins.
        let _ = hw.sample(1_010_000);
        assert_eq!(hw.tick, 101);
    }
}
