//! Controller: the paper's stimulation protocol (Fig. 2) and assist-as-needed control with
//! fatigue management (its Section 6).
//!
//! Pure structs only; `fes-controller` wires them to iceoryx2.

pub mod assist;
pub mod control;
pub mod protocol;
