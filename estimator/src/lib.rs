//! Estimator: calibration of the logistic FES-torque model (paper Section 3) and the estimate
//! published for every sample.
//!
//! Pure structs only; the `fes-estimator` binary wires them to iceoryx2.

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
pub mod offline;
pub mod particle_filter;
pub mod pf_kernel;
