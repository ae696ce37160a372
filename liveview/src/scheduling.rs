//! The live view is not real-time: it must never compete with the pipeline at SCHED_FIFO.
//!
//! A child inherits its parent's scheduling policy, and threads inherit the thread that spawns
//! them. A launcher started under `chrt -f` (or by a unit with a real-time CPUSchedulingPolicy)
//! would hand SCHED_FIFO to the live view and, through it, to the server's threads. So the main
//! thread leaves any real-time policy before any other thread exists.

use thread_priority::{
    NormalThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
    set_thread_priority_and_policy, thread_native_id, thread_schedule_policy,
};

#[derive(Debug, thiserror::Error)]
#[error("cannot leave real-time scheduling ({0})")]
pub struct SchedulingError(String);

/// Puts the calling thread under SCHED_OTHER if it runs under a real-time policy; returns
/// whether it had to. Call it before spawning any thread.
pub fn leave_realtime() -> Result<bool, SchedulingError> {
    let policy = thread_schedule_policy().map_err(|e| SchedulingError(format!("{e:?}")))?;
    if !matches!(policy, ThreadSchedulePolicy::Realtime(_)) {
        return Ok(false);
    }
    // thread-priority maps its 0..=99 onto niceness 19..=-20: 48 is niceness 0, the default.
    let nice_0 = ThreadPriorityValue::try_from(48u8).map_err(SchedulingError)?;
    set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(nice_0),
        ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Other),
    )
    .map_err(|e| SchedulingError(format!("{e:?}")))?;
    Ok(true)
}
