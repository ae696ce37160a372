//! `Sample`: acquisition to estimator, controller and recorder, once per tick.

use bytemuck::{Pod, Zeroable};
#[cfg(feature = "ipc")]
use iceoryx2::prelude::ZeroCopySend;

use super::impl_message;

/// Bits of [`Sample::flags`].
pub mod sample_flags {
    /// The device is the virtual subject; `tau_fes_true_nm` holds its true FES torque.
    pub const SIMULATED: u32 = 1 << 0;
    /// Stimulation was on (pulse width > 0) during the period that ended at this tick.
    pub const STIMULATING: u32 = 1 << 1;
    /// The interlock holds stimulation at 0; `trip_reason` says why.
    pub const INTERLOCK_TRIPPED: u32 = 1 << 2;
    /// No valid command arrived within `watchdog_ms`.
    pub const WATCHDOG: u32 = 1 << 3;
    /// Command k-1 did not reach acquisition before this tick (a deadline miss).
    pub const DEADLINE_MISSED: u32 = 1 << 4;
    /// The continuous-stimulation or the dose limit forces a rest.
    pub const FORCED_REST: u32 = 1 << 5;
    /// A sensor reading was implausible (out of range or not finite).
    pub const SENSOR_FAULT: u32 = 1 << 6;
    /// Republished from a recording by acquisition's replay source: nothing was sensed or
    /// applied at this tick.
    pub const REPLAYED: u32 = 1 << 7;
    /// The motor drove `motor_nm` on the arm (assist); without this bit it held its angle.
    pub const MOTOR_TORQUE: u32 = 1 << 8;
    /// The forced rest comes from the dose limit (stimulation time within a sliding window).
    pub const DOSE_LIMIT: u32 = 1 << 9;
    /// The last sample of the session: acquisition published it after it stopped, with the
    /// drive it left applied (pulse width 0, motor holding) and `t_sample_ns` the moment it did.
    /// It answers no tick: the estimator and the controller ignore it.
    pub const FINAL: u32 = 1 << 10;
    /// The interlock, not the controller, decided this tick's stimulation.
    pub const DISTURBED: u32 = INTERLOCK_TRIPPED | FORCED_REST;
}

/// One tick of the elbow: what was sensed and what was applied.
///
/// History: V1, first layout.
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend), type_name("fes::SampleV1"))]
#[repr(C)]
pub struct Sample {
    pub seq: u64,
    pub t_sample_ns: u64,
    pub t_publish_ns: u64,
    /// Pulse width applied during the period that ended at this tick (us).
    pub pw_us: f64,
    /// Elbow angle, 0 = arm hanging, positive = flexion (rad).
    pub elbow_rad: f64,
    /// SEA deflection, motor side minus arm side (rad).
    pub sea_deflection_rad: f64,
    /// Torque of gravity about the elbow, positive when it extends the arm (N.m).
    pub tau_g_nm: f64,
    /// Torque the SEA applies to the arm, positive in flexion (N.m).
    pub tau_a_nm: f64,
    /// Measured FES torque, eq. 6 of the paper: `tau_g - tau_a` (N.m).
    pub z_nm: f64,
    /// Motor torque commanded after the interlock (N.m); 0 while the motor holds its angle
    /// (`MOTOR_TORQUE` clear).
    pub motor_nm: f64,
    /// True FES torque of the virtual subject (N.m); NaN on real hardware. For evaluation only:
    /// no process may use it to estimate or control.
    pub tau_fes_true_nm: f64,
    /// End-to-end latency of the command applied at this tick: its arrival minus its
    /// `t_sample_ns` (ns); 0 when no command arrived in time.
    pub command_latency_ns: u64,
    /// [`sample_flags`] bits.
    pub flags: u32,
    /// Interlock reason code of the current trip (`fes_acquisition_core::interlock::Reason`), 0 if none.
    pub trip_reason: u32,
}

impl_message!(
    Sample,
    topic = "sample",
    history = 0,
    schema_name = "fes_msgs/msg/Sample",
    schema = "uint64 seq
uint64 t_sample_ns
uint64 t_publish_ns
float64 pw_us
float64 elbow_rad
float64 sea_deflection_rad
float64 tau_g_nm
float64 tau_a_nm
float64 z_nm
float64 motor_nm
float64 tau_fes_true_nm
uint64 command_latency_ns
uint32 flags
uint32 trip_reason
"
);

const _: () = assert!(core::mem::size_of::<Sample>() == 104);
