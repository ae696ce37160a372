//! What a recorded session says, for people: per-hop latency histograms ([`hops`]), a text
//! report of the session and the estimator's error ([`report`]), and its figures ([`figures`]).
//!
//! Apart from `fes-recording` so that the recording I/O, which acquisition links for replay,
//! carries no plotting.

pub mod figures;
pub mod hops;
pub mod report;
