//! The device boundary: what is read from the exoskeleton and what is applied to it.
//!
//! These types live here, beside the model, because the board speaks them too: the virtual
//! subject on the PC, the board's emulator and the board itself exchange the same readings and
//! drives. Acquisition re-exports them from its `device` module.

/// One reading of the sensors, in physical units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// Elbow angle, 0 = arm hanging, positive = flexion (rad).
    pub elbow_rad: f64,
    /// SEA deflection, motor side minus arm side (rad).
    pub sea_deflection_rad: f64,
    /// True FES torque of a simulated subject (N.m); NaN on real hardware.
    pub tau_fes_true_nm: f64,
}

/// What the motor does for the next period.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Motor {
    /// Hold the motor's current angle: the arm rests on the SEA spring. The safe state, and the
    /// stationary motor of the paper's protocol.
    #[default]
    Hold,
    /// Drive this SEA torque on the arm (N.m, positive in flexion).
    Torque(f64),
}

impl Motor {
    /// The commanded torque, 0 while holding.
    pub fn torque_nm(self) -> f64 {
        match self {
            Self::Hold => 0.0,
            Self::Torque(nm) => nm,
        }
    }
}

/// What is applied for the next period (on the PC: after the interlock).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Drive {
    /// Stimulation pulse width (us); 0 = no pulses.
    pub pw_us: f64,
    pub motor: Motor,
}

impl Drive {
    /// Stimulation at `pw_us` with the motor holding.
    pub fn stimulation(pw_us: f64) -> Self {
        Self {
            pw_us,
            motor: Motor::Hold,
        }
    }
}
