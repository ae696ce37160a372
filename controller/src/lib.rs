//! Controller: the paper's stimulation protocol (Fig. 2) and, later, assist-as-needed control.
//!
//! Pure structs only; `fes-controller` wires them to iceoryx2.

pub mod control;
pub mod protocol;
