//! SIGINT/SIGTERM as a flag that loops poll.
//!
//! Every process registers the flag before it opens any port and checks it at least every
//! 100 ms; acquisition checks it every tick and turns stimulation off before anything else.
//! iceoryx2's own signal handling is disabled (see [`crate::ipc`]) so that there is exactly one
//! handler.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set once SIGINT or SIGTERM arrives.
#[derive(Debug, Clone)]
pub struct Shutdown(Arc<AtomicBool>);

impl Shutdown {
    /// Installs handlers for SIGINT and SIGTERM.
    pub fn install() -> std::io::Result<Self> {
        let flag = Arc::new(AtomicBool::new(false));
        signal_hook::flag::register(signal_hook::consts::SIGINT, Arc::clone(&flag))?;
        signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(&flag))?;
        Ok(Self(flag))
    }

    pub fn requested(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// Asks the loop to end as if a signal had arrived (for a fatal error in the loop).
    pub fn request(&self) {
        self.0.store(true, Ordering::Relaxed);
    }
}
