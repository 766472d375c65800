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
        format!(
            "--rt-priority {priority}: SCHED_FIFO was refused ({}); it needs root, CAP_SYS_NICE or `ulimit -r` of at least {priority}",
            reason(e)
        )
    })
}

/// The OS's reason for a refusal, or the crate's.
fn reason(e: thread_priority::Error) -> String {
    match e {
        thread_priority::Error::OS(code) => std::io::Error::from_raw_os_error(code).to_string(),
        other => format!("{other:?}"),
    }
}

/// Puts the calling thread under SCHED_IDLE (whatever it inherited, even
/// SCHED_FIFO under `--rt-priority`): it runs only on CPU time nothing else
/// wants (the recording's writer and its live view, the metrics' λ₂).
///
/// SCHED_IDLE takes only the static priority 0 (`ThreadPriority::Min`
/// for it). Until 2026-12-20 this asked for `Crossplatform(0)`, which the
/// crate maps to nice 19, out of SCHED_IDLE's range: every call failed,
/// unreported, and those threads ran under SCHED_OTHER (or SCHED_FIFO).
pub fn set_idle() -> Result<(), String> {
    use thread_priority::NormalThreadSchedulePolicy;
    let idle = ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Idle);
    set_thread_priority_and_policy(thread_native_id(), ThreadPriority::Min, idle).or_else(|e| {
        // the crate sets the nice value (0) after the policy: a process
        // started under `nice` without the right to lower it again is
        // refused that second step, and the thread is under SCHED_IDLE all
        // the same
        let now = thread_schedule_policy_param(thread_native_id()).map(|(policy, _)| policy);
        if now == Ok(idle) {
            Ok(())
        } else {
            Err(format!("SCHED_IDLE was refused ({})", reason(e)))
        }
    })
}

/// [`set_idle`] for a helper thread named `what`: a refusal is reported
/// (the thread then competes with the control loop) and the thread goes on.
pub fn set_idle_or_warn(what: &str) {
    if let Err(e) = set_idle() {
        eprintln!("warning: {what}: {e}; it competes with the control loop for the CPU");
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The thread really runs under SCHED_IDLE afterwards (no privilege
    /// needed to lower one's own policy).
    #[test]
    fn set_idle_puts_the_thread_under_sched_idle() {
        let got = std::thread::spawn(|| (set_idle(), current())).join().unwrap();
        assert_eq!(got, (Ok(()), "SCHED_IDLE".to_string()));
    }
}
