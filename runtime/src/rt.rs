//! Real-time setup: SCHED_FIFO, mlockall, CPU affinity.
//!
//! Each step is tried and reported. Without the privileges (CAP_SYS_NICE or `ulimit -r` for
//! SCHED_FIFO, a memlock limit for mlockall) the process says so and runs on with normal
//! scheduling: a lab PC without them still works, only with wider latency tails.

use thread_priority::{
    RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
    set_thread_priority_and_policy, thread_native_id,
};

use fes_shared::config::{ProcessRt, Rt};

/// What real-time setup achieved; `Err` holds the reason a step failed, `None` a step not asked.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtReport {
    pub sched_fifo: Option<Result<u8, String>>,
    pub mlockall: Option<Result<(), String>>,
    pub affinity: Option<Result<usize, String>>,
}

impl RtReport {
    pub fn sched_granted(&self) -> bool {
        matches!(self.sched_fifo, Some(Ok(_)))
    }

    pub fn mlock_granted(&self) -> bool {
        matches!(self.mlockall, Some(Ok(())))
    }

    /// Logs one line per step.
    pub fn log(&self) {
        match &self.sched_fifo {
            None => tracing::info!("rt: SCHED_FIFO not requested"),
            Some(Ok(p)) => tracing::info!("rt: SCHED_FIFO priority {p} granted"),
            Some(Err(e)) => {
                tracing::warn!("rt: SCHED_FIFO not permitted ({e}); running with normal scheduling")
            }
        }
        match &self.mlockall {
            None => tracing::info!("rt: mlockall not requested"),
            Some(Ok(())) => tracing::info!("rt: memory locked"),
            Some(Err(e)) => {
                tracing::warn!("rt: mlockall not permitted ({e}); page faults can stall the loop")
            }
        }
        match &self.affinity {
            None => {}
            Some(Ok(cpu)) => tracing::info!("rt: pinned to CPU {cpu}"),
            Some(Err(e)) => tracing::warn!("rt: CPU affinity failed ({e})"),
        }
    }
}

/// Applies the real-time settings of one process to the calling thread and the process memory.
pub fn setup(rt: &Rt, process: &ProcessRt) -> RtReport {
    if !rt.enabled {
        return RtReport {
            sched_fifo: None,
            mlockall: None,
            affinity: None,
        };
    }
    let sched_fifo = (process.priority > 0).then(|| set_fifo(process.priority));
    let mlockall = rt.mlockall.then(lock_memory);
    let affinity = process.cpu.map(pin);
    RtReport {
        sched_fifo,
        mlockall,
        affinity,
    }
}

fn set_fifo(priority: u8) -> Result<u8, String> {
    let value = ThreadPriorityValue::try_from(priority).map_err(|e| e.to_string())?;
    set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map(|()| priority)
    .map_err(|e| format!("{e:?}"))
}

fn lock_memory() -> Result<(), String> {
    use rustix::mm::{MlockAllFlags, mlockall};
    mlockall(MlockAllFlags::CURRENT | MlockAllFlags::FUTURE).map_err(|e| e.to_string())
}

fn pin(cpu: usize) -> Result<usize, String> {
    let mut set = rustix::thread::CpuSet::new();
    if cpu >= rustix::thread::CpuSet::MAX_CPU {
        return Err(format!("CPU {cpu} does not exist"));
    }
    set.set(cpu);
    rustix::thread::sched_setaffinity(None, &set)
        .map(|()| cpu)
        .map_err(|e| e.to_string())
}
