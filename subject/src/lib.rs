//! The virtual subject: a person's biceps under FES on an elbow driven by a motor through an SEA.
//!
//! `no_std` and allocation-free, so that the acquisition process on the PC and the STM32F4
//! board's emulator run the very same model. Every transcendental function comes from `libm` on
//! every target (never std's, which is the C library's on the host) and every random draw from one
//! seeded PCG generator through [`noise::Gaussian`], so a seed gives the same readings bit for bit
//! wherever the model runs.
//!
//! - [`muscle`]: Ding et al. (2007) pulse-width force model with the Ding et al. (2003) fatigue
//!   and recovery dynamics, in its own units (newtons, seconds, 50 Hz pulses).
//! - [`arm`]: inertia, viscous damping and gravity, coupled to the motor through the SEA spring.
//! - [`noise`]: the normal draw of the encoders' analog noise.
//! - [`subject`]: the three together behind the device boundary ([`Drive`] in, [`Reading`] out).
//! - [`fingerprint`]: a hash of a scripted session's readings, to compare targets.
//!
//! The model's parameters are a plain [`Params`], which is also the session config's `[subject]`
//! section (`fes_shared::config::Subject`; the optional `serde` feature derives its reading).
//! The crate itself reads no file and does no I/O.

#![no_std]

pub mod arm;
pub mod boundary;
pub mod fingerprint;
pub mod muscle;
pub mod noise;
pub mod params;
pub mod subject;

pub use boundary::{Drive, Motor, Reading};
pub use muscle::{Muscle, recruitment};
pub use params::Params;
pub use subject::VirtualSubject;

/// One tick of the model (ns of session time): the paper's 100 Hz. Must equal
/// `fes_shared::config::TICK_NS`; the config's conversion into [`Params`] checks it at compile time.
pub const TICK_NS: u64 = 10_000_000;
/// One tick of the model (s), computed as the session config computes its own.
pub const TICK_S: f64 = TICK_NS as f64 * 1e-9;
/// Integration step of the muscle and arm ODEs (s).
pub const SUBSTEP_S: f64 = 0.0005;
/// Substeps per tick: 20.
pub const SUBSTEPS: usize = (TICK_S / SUBSTEP_S + 0.5) as usize;
