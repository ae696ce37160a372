//! A child that cannot ask for it itself (QEMU) still dies with the launcher.
//!
//! The processes of the pipeline and fes-board-sim set `PR_SET_PDEATHSIG` themselves when they
//! see [`fes_runtime::shutdown::SUPERVISOR_ENV`]; QEMU knows nothing of it, so the launcher sets it
//! for QEMU between fork and exec. Without it, a launcher killed with SIGKILL would leave QEMU
//! running, holding its pty and its event log.
#![allow(unsafe_code)]

use std::os::unix::process::CommandExt;
use std::process::Command;

/// Makes the child get SIGTERM when the launcher's thread that spawned it ends.
pub fn terminate_with_parent(cmd: &mut Command) -> &mut Command {
    // SAFETY: the closure runs in the forked child before exec and only makes one prctl system
    // call (async-signal-safe); it touches no memory of the parent, takes no lock and does not
    // allocate.
    unsafe {
        cmd.pre_exec(|| {
            rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::TERM))
                .map_err(std::io::Error::from)
        })
    }
}
