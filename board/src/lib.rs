//! The exoskeleton board's safety core: the rules that stop stimulation when the PC cannot.
//!
//! When the host's acquisition process dies (SIGKILL, OOM, a hang), nothing on the PC can turn
//! the stimulator off: the board must, on its own clock. This crate is that logic, independent
//! of registers, so it is unit-tested on the PC and runs unchanged in the STM32F4 firmware
//! (`firmware/`, silicon and QEMU) and in the PC board emulator:
//! - [`Board`] over a [`Hardware`]: 1 kHz sampling averaged into one [`fes_link::Reading`] per
//!   10 ms of board time, the handshake, Drives applied only through the board's own limits;
//! - [`BoardConfig`] / [`Limits`]: the pulse-width ceiling ([`HARD_PW_CEILING_US`] in code, a
//!   configured one at most that), the slew limit, the link watchdog;
//! - [`Event`] / [`EventLine`]: one JSON line per change of the applied pulse width.
//!
//! `#![no_std]`, no allocation: every buffer is fixed.
#![no_std]

mod averager;
mod board;
#[cfg(feature = "emulated")]
pub mod emulated;
mod event_log;
mod guard;
mod hardware;
mod limits;

pub use averager::Means;
pub use board::{Board, Identity, Output};
pub use event_log::{Event, EventLine, Reason};
pub use guard::{State, TripReason};
pub use hardware::{Hardware, Motor, PulseWidth, Sample};
pub use limits::{
    BoardConfig, ConfigError, HARD_MAX_WATCHDOG_MS, HARD_MOTOR_MAX_NM, HARD_PW_CEILING_US, Limits,
    SAMPLE_US, TICK_US,
};
