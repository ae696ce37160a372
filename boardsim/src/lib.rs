//! The emulated board's pseudo-terminal, shared with `fes-bench link` (whose raw pty echo is
//! the baseline the emulator's and QEMU's round trips are measured beside).

pub mod pty;
