//! Offline tools: trials from CSV or recordings, the virtual-subject trial generator, and the
//! Monte Carlo evaluation of the paper (Table 1).

pub mod evaluate;
pub mod simulate;
pub mod trial;
