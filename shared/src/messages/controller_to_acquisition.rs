//! `Command`: controller to acquisition (and recorder), one per sample.

use bytemuck::{Pod, Zeroable};
#[cfg(feature = "ipc")]
use iceoryx2::prelude::ZeroCopySend;

use super::impl_message;

/// Bits of [`Command::flags`].
pub mod command_flags {
    /// The estimate for this tick did not arrive in time; FES is held at 0.
    pub const ESTIMATE_LATE: u32 = 1 << 0;
    /// The estimate was invalid (non-finite or uncalibrated) where the mode needed it.
    pub const ESTIMATE_INVALID: u32 = 1 << 1;
    /// The protocol has finished all its cycles.
    pub const PROTOCOL_DONE: u32 = 1 << 2;
    /// Assist: fatigue management rests FES; the motor carries the exercise.
    pub const FES_REST: u32 = 1 << 3;
    /// Assist: still calibrating with the protocol's first cycle.
    pub const CALIBRATING: u32 = 1 << 4;
}

/// Controller modes, as carried in [`Command::mode`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Mode {
    /// No stimulation, motor holds.
    Idle = 0,
    /// The paper's stimulation protocol (Fig. 2).
    Protocol = 1,
    /// Assist-as-needed.
    Assist = 2,
    /// A fault: stimulation 0, motor to its safe hold.
    Safe = 3,
}

impl Mode {
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::Idle),
            1 => Some(Self::Protocol),
            2 => Some(Self::Assist),
            3 => Some(Self::Safe),
            _ => None,
        }
    }
}

/// What the controller asks acquisition to apply for tick `seq`.
///
/// History: V1, first layout.
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend), type_name("fes::CommandV1"))]
#[repr(C)]
pub struct Command {
    pub seq: u64,
    pub t_sample_ns: u64,
    pub t_publish_ns: u64,
    /// Requested pulse width (us); the interlock clamps and slew-limits it.
    pub pw_us: f64,
    /// Requested motor torque (N.m).
    pub motor_nm: f64,
    /// Torque the exercise needs at this tick (N.m).
    pub needed_nm: f64,
    /// FES torque the pulse width is meant to produce (N.m).
    pub fes_target_nm: f64,
    /// Share of the needed torque given to FES (0..1).
    pub fes_share: f64,
    /// [`Mode`] as u32.
    pub mode: u32,
    /// [`command_flags`] bits.
    pub flags: u32,
}

impl_message!(
    Command,
    topic = "command",
    history = 0,
    schema_name = "fes_msgs/msg/Command",
    schema = "uint64 seq
uint64 t_sample_ns
uint64 t_publish_ns
float64 pw_us
float64 motor_nm
float64 needed_nm
float64 fes_target_nm
float64 fes_share
uint32 mode
uint32 flags
"
);

const _: () = assert!(core::mem::size_of::<Command>() == 72);
