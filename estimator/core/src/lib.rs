//! Estimator: calibration of the logistic FES-torque model (paper Section 3) and the estimate
//! published for every sample.
//!
//! Pure structs only, no IPC and no clock: the `fes-estimator` process wires them to iceoryx2,
//! and `fes-offline` runs the same structs on recorded or simulated trials.

pub mod adaptive;
#[cfg(target_arch = "x86_64")]
mod avx2;
pub mod calibration;
pub mod estimate;
pub mod fast_exp;
pub mod fit;
pub mod input;
pub mod kalman;
pub mod normals;
pub mod particle_filter;
pub mod pf_kernel;
pub mod session;
