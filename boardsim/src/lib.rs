//! The emulated board's pseudo-terminal, shared with `fes-bench link` (whose raw pty echo is
//! the baseline the emulator's and QEMU's round trips are measured beside), and how a board
//! process is started and found (`spawn`), shared by the launcher and `fes-bench link`.

pub mod pty;
pub mod spawn;
