//! `Estimate` (every tick) and `Calibration` (on change): estimator to controller and recorder.

use bytemuck::{Pod, Zeroable};
#[cfg(feature = "ipc")]
use iceoryx2::prelude::ZeroCopySend;

use super::impl_message;

/// Bits of [`Estimate::flags`].
pub mod estimate_flags {
    /// Calibration has not finished: every torque and parameter field is NaN.
    pub const UNCALIBRATED: u32 = 1 << 0;
    /// The parameters are the static calibration (no adaptation yet).
    pub const STATIC_MODEL: u32 = 1 << 1;
    /// The estimate is not finite; the controller must not use it.
    pub const INVALID: u32 = 1 << 2;
    /// The sample's pulse width or torque was not finite: the estimator skipped it (no state
    /// changed) and counted it in `Status::skipped_inputs`; the fields are NaN (so `INVALID` too).
    pub const INPUT_SKIPPED: u32 = 1 << 3;
}

/// The estimated FES torque for tick `seq` and the model parameters behind it.
///
/// Parameter vectors are `[a, b, c, d]` of eq. 1: a (N.m), b (1/us), c (N.m), d (us).
///
/// History: V1, first layout.
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend), type_name("fes::EstimateV1"))]
#[repr(C)]
pub struct Estimate {
    pub seq: u64,
    pub t_sample_ns: u64,
    pub t_publish_ns: u64,
    /// Particle-filter torque, eq. 9 (N.m).
    pub tau_pf_nm: f64,
    /// Weighted mean of the particles, eq. 10.
    pub x_pf: [f64; 4],
    /// Moving average of `x_pf`, eq. 11: the parameters the controller inverts.
    pub x_avg: [f64; 4],
    /// Eq. 1 with `x_avg` at this tick's pulse width (N.m).
    pub tau_model_nm: f64,
    /// Effective sample size of the particle weights (particles); NaN without a filter.
    pub ess: f64,
    /// [`estimate_flags`] bits.
    pub flags: u32,
    /// Estimator kind that produced it (0 = static calibrated model).
    pub kind: u32,
}

impl_message!(
    Estimate,
    topic = "estimate",
    history = 0,
    schema_name = "fes_msgs/msg/Estimate",
    schema = "uint64 seq
uint64 t_sample_ns
uint64 t_publish_ns
float64 tau_pf_nm
float64[4] x_pf
float64[4] x_avg
float64 tau_model_nm
float64 ess
uint32 flags
uint32 kind
"
);

const _: () = assert!(core::mem::size_of::<Estimate>() == 120);

/// The least-squares fit of eq. 1 to the first stimulation cycle (paper Section 3, Fig. 3).
///
/// `seq` is the tick at which the fit was made; `t_sample_ns` that tick's stamp.
///
/// History: V1, first layout.
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend), type_name("fes::CalibrationV1"))]
#[repr(C)]
pub struct Calibration {
    pub seq: u64,
    pub t_sample_ns: u64,
    pub t_publish_ns: u64,
    /// `[a, b, c, d]` of eq. 1: a (N.m), b (1/us), c (N.m), d (us).
    pub x: [f64; 4],
    /// Root-mean-square error of the fit against the measured torque (N.m).
    pub rmse_nm: f64,
    /// Spearman rank correlation between measured torque and pulse width.
    pub spearman_r: f64,
    /// Number of samples in the fit.
    pub n_points: u64,
    /// First and last tick of the calibration data.
    pub first_seq: u64,
    pub last_seq: u64,
}

impl_message!(
    Calibration,
    topic = "calibration",
    history = 1,
    schema_name = "fes_msgs/msg/Calibration",
    schema = "uint64 seq
uint64 t_sample_ns
uint64 t_publish_ns
float64[4] x
float64 rmse_nm
float64 spearman_r
uint64 n_points
uint64 first_seq
uint64 last_seq
"
);

const _: () = assert!(core::mem::size_of::<Calibration>() == 96);
