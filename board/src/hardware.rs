//! The lab circuit behind the board, as the safety core sees it.
//!
//! Three implementations: the STM32F4's timers and ADC (firmware, silicon), the virtual subject
//! (firmware under QEMU, and the PC board emulator). The core calls nothing else, so the rules in
//! [`crate::Board`] are the same on all three.

/// A stimulator pulse width in 0.1 us, the wire's unit ([`fes_link::Drive::pw_x10us`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default)]
pub struct PulseWidth(u16);

impl PulseWidth {
    /// No pulses at all.
    pub const ZERO: Self = Self(0);

    pub const fn from_x10us(x10us: u16) -> Self {
        Self(x10us)
    }

    /// The pulse width in 0.1 us.
    pub const fn x10us(self) -> u16 {
        self.0
    }

    /// The pulse width in us.
    pub fn us(self) -> f32 {
        f32::from(self.0) / 10.0
    }

    pub const fn is_zero(self) -> bool {
        self.0 == 0
    }
}

/// What the motor does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Motor {
    /// Hold the present angle (the safe state after every trip).
    #[default]
    Hold,
    /// Apply this torque, mN.m (already checked against the board's motor limit).
    Torque { mnm: i32 },
}

impl Motor {
    /// The torque the Reading reports: the commanded torque, 0 while holding.
    pub fn reported_mnm(self) -> i32 {
        match self {
            Motor::Hold => 0,
            Motor::Torque { mnm } => mnm,
        }
    }
}

/// One 1 kHz sensor sample, physical units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Elbow angle from the joint encoder, rad.
    pub elbow_rad: f32,
    /// SEA spring deflection (motor side minus joint side), rad.
    pub sea_deflection_rad: f32,
}

/// The board's circuit: sensors in, stimulator and motor out.
///
/// Calls are short and never block; the core calls `set_pulse_width` before anything else
/// whenever it stops stimulation, so an implementation must make that call take effect at once
/// (on silicon: write the timer's compare register, not a queued update).
pub trait Hardware {
    /// Reads the elbow encoder and the SEA sensor once; `t_us` is the board time of the sample
    /// (an emulated subject advances to it).
    fn sample(&mut self, t_us: u64) -> Sample;

    /// Sets the stimulator's pulse width; [`PulseWidth::ZERO`] means no pulses.
    fn set_pulse_width(&mut self, pw: PulseWidth);

    /// Sets the motor.
    fn set_motor(&mut self, motor: Motor);

    /// The true FES torque, N.m, known only to an emulated subject (NaN on silicon): reported in
    /// Readings for evaluation, never used by the board.
    fn truth_fes_nm(&mut self) -> f32 {
        f32::NAN
    }
}
