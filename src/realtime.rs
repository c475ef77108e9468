//! The control thread's scheduling: SCHED_FIFO where the OS allows it, so that HTTP workers,
//! protocol checks and exports on the same cores cannot delay a tick or an e-stop. The loop
//! sleeps between ticks, so a real-time thread does not starve the rest (and Linux keeps 5 %
//! of each second for normal threads anyway: `sched_rt_runtime_us`).

use thread_priority::{
    RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
};

/// The default SCHED_FIFO priority: above ordinary real-time helpers (1–39), below the
/// kernel's own interrupt threads (50).
pub const DEFAULT_PRIORITY: u8 = 40;

/// Raises the calling thread to SCHED_FIFO at `priority` (None: leaves it). Logs the outcome
/// once: a clear line naming what to grant where the OS refuses.
pub fn raise_current_thread(priority: Option<u8>) {
    let Some(priority) = priority else {
        tracing::info!(
            message = "Control thread at normal priority (control_realtime_priority = 0)."
        );
        return;
    };
    match set_fifo(priority) {
        Ok(()) => tracing::info!(
            message = "Control thread at real-time priority.",
            policy = "SCHED_FIFO",
            priority
        ),
        Err(e) => tracing::warn!(
            message = "Control thread at normal priority: the OS refused real-time scheduling, so heavy load on this machine can delay ticks and the e-stop. Grant CAP_SYS_NICE (or `ulimit -r 99`, or LimitRTPRIO=99 in the systemd unit) to fix.",
            policy = "SCHED_FIFO",
            priority,
            error = %e
        ),
    }
}

fn set_fifo(priority: u8) -> Result<(), String> {
    let value = ThreadPriorityValue::try_from(priority).map_err(|e| e.to_string())?;
    #[cfg(unix)]
    {
        thread_priority::set_thread_priority_and_policy(
            thread_priority::thread_native_id(),
            ThreadPriority::Crossplatform(value),
            ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
        )
        .map_err(|e| format!("{e:?}"))
    }
    #[cfg(not(unix))]
    {
        let _ = value;
        Err("real-time scheduling is only set on Unix".into())
    }
}

/// The calling thread's scheduling policy, for tests and the start-up log.
pub fn current_policy() -> String {
    thread_priority::thread_schedule_policy()
        .map(|p| format!("{p:?}"))
        .unwrap_or_else(|e| format!("unknown ({e:?})"))
}
