//! SIGINT/SIGTERM as a flag that loops poll.
//!
//! Every process registers the flag before it opens any port and checks it at least every
//! 100 ms; acquisition checks it every tick and turns stimulation off before anything else.
//! iceoryx2's own signal handling is disabled (see [`crate::ipc`]) so that there is exactly one
//! handler.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Environment variable through which the launcher tells its children its PID.
pub const SUPERVISOR_ENV: &str = "FES_SUPERVISOR_PID";

/// Set once SIGINT or SIGTERM arrives.
#[derive(Debug, Clone)]
pub struct Shutdown(Arc<AtomicBool>);

impl Shutdown {
    /// Installs handlers for SIGINT and SIGTERM.
    ///
    /// Under the launcher (which sets [`SUPERVISOR_ENV`] to its PID) the process also asks the
    /// kernel for SIGTERM when the launcher dies, so that a killed launcher never leaves a
    /// session running unsupervised.
    pub fn install() -> std::io::Result<Self> {
        let flag = Arc::new(AtomicBool::new(false));
        signal_hook::flag::register(signal_hook::consts::SIGINT, Arc::clone(&flag))?;
        signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(&flag))?;
        if let Ok(pid) = std::env::var(SUPERVISOR_ENV) {
            rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::TERM))?;
            // The launcher may have died before the request took effect.
            let parent = rustix::process::getppid().map(|p| p.as_raw_nonzero().get().to_string());
            if parent.as_deref() != Some(pid.as_str()) {
                flag.store(true, Ordering::Relaxed);
            }
        }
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
