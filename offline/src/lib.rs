//! Offline tools: trials from CSV or recordings, the virtual-subject trial generator, the
//! Monte Carlo evaluation of the paper (Table 1) and its progress bar.
//!
//! They run the very cores the processes run (`fes-acquisition-core`'s virtual subject and
//! eq. 6, `fes-controller-core`'s protocol, `fes-estimator-core`'s filters) and re-implement
//! none of them; the live estimator does not link these tools.

pub mod evaluate;
pub mod simulate;
pub mod trial;
