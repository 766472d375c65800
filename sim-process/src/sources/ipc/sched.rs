//! Real-time scheduling (`--rt-priority P`): the sim's thread runs under
//! SCHED_FIFO at priority P, and so do the robot processes it starts
//! afterwards (a child inherits its parent thread's policy across fork and
//! exec). Needs root, CAP_SYS_NICE or an rtprio limit (`ulimit -r`) of at
//! least P.

use thread_priority::{
    set_thread_priority_and_policy, thread_native_id, thread_schedule_policy_param, RealtimeThreadSchedulePolicy,
    ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
};

/// Puts the calling thread under SCHED_FIFO at `priority` (1–99).
pub fn set_fifo(priority: u8) -> Result<(), String> {
    let value = ThreadPriorityValue::try_from(priority).map_err(|e| format!("--rt-priority {priority}: {e}"))?;
    set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map_err(|e| {
        let why = match e {
            thread_priority::Error::OS(code) => std::io::Error::from_raw_os_error(code).to_string(),
            other => format!("{other:?}"),
        };
        format!(
            "--rt-priority {priority}: SCHED_FIFO was refused ({why}); it needs root, CAP_SYS_NICE or `ulimit -r` of at least {priority}"
        )
    })
}

/// Puts the calling thread under SCHED_IDLE (whatever it inherited, even
/// SCHED_FIFO under `--rt-priority`): it runs only on CPU time nothing else
/// wants (the recording's writer and its live view, the metrics' λ₂).
pub fn set_idle() {
    use thread_priority::NormalThreadSchedulePolicy;
    let _ = set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(0u8.try_into().unwrap_or_default()),
        ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Idle),
    );
}

/// The calling thread's policy and priority, for the summary: `SCHED_FIFO
/// 50`, `SCHED_OTHER`.
pub fn current() -> String {
    match thread_schedule_policy_param(thread_native_id()) {
        Ok((ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo), p)) => {
            format!("SCHED_FIFO {}", p.sched_priority)
        }
        Ok((ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::RoundRobin), p)) => {
            format!("SCHED_RR {}", p.sched_priority)
        }
        Ok((ThreadSchedulePolicy::Realtime(_), p)) => format!("realtime {}", p.sched_priority),
        Ok((ThreadSchedulePolicy::Normal(n), _)) => format!("SCHED_{}", format!("{n:?}").to_uppercase()),
        Err(e) => format!("unknown ({e:?})"),
    }
}
