//! Real-time scheduling (`--rt-priority P`): the sim's thread runs under
//! SCHED_FIFO at priority P, and so do the robot processes it starts
//! afterwards (a child inherits its parent thread's policy across fork and
//! exec). Needs root, CAP_SYS_NICE or an rtprio limit (`ulimit -r`) of at
//! least P.
//!
//! And the CPUs' idle states (`--idle-latency-us US`, [`IdleLatency`]): a
//! request, held for the run, that an idle CPU wake within US µs, so that
//! a robot process woken on an idle CPU does not first wait for the CPU to
//! leave a deep idle state (on a virtual machine, for the host to run the
//! halted virtual CPU again). What `cyclictest` asks with `--latency`.

use thread_priority::{
    set_thread_priority_and_policy, thread_native_id, thread_schedule_policy_param, RealtimeThreadSchedulePolicy,
    ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
};

/// Puts the calling thread under SCHED_FIFO at `priority` (1–99). A
/// refusal's message starts with `what`: where the value came from, as
/// [`named`] says it (`--rt-priority 50`).
pub fn set_fifo(priority: u8, what: &str) -> Result<(), String> {
    let value = ThreadPriorityValue::try_from(priority).map_err(|e| format!("{what}: {e}"))?;
    set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map_err(|e| {
        format!(
            "{what}: SCHED_FIFO was refused ({}); it needs root, CAP_SYS_NICE or `ulimit -r` of at least {priority}",
            reason(e)
        )
    })
}

/// How a refusal names a value: the command line's `--flag value` where
/// it was given there (`given`), else the scenario's `key = value in FILE`,
/// so that a user knows which to change.
pub fn named(given: bool, flag: &str, key: &str, value: impl std::fmt::Display, scenario: &std::path::Path) -> String {
    match given {
        true => format!("{flag} {value}"),
        false => format!("{key} = {value} in {}", scenario.display()),
    }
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

/// Where Linux takes requests for the CPUs' wake-up latency (PM QoS): a
/// request holds while the file stays open, and the kernel drops it when
/// it is closed, the holder's exit or crash included.
pub const CPU_LATENCY_QOS: &str = "/dev/cpu_dma_latency";

/// The most µs a request may name: the kernel's own "no limit"
/// (`PM_QOS_CPU_LATENCY_DEFAULT_VALUE`, 2 000 s).
pub const IDLE_LATENCY_MAX_US: u32 = 2_000_000_000;

/// A request that every CPU's idle state wake within `us` µs, held until
/// this is dropped ([`IdleLatency::hold`]). 0 keeps idle CPUs polling: a
/// wake-up then finds its CPU running, at the cost of that CPU's power
/// (and, on a virtual machine, of the host CPU it spins on).
#[derive(Debug)]
pub struct IdleLatency {
    _file: std::fs::File,
    us: u32,
}

impl IdleLatency {
    /// Asks the kernel ([`CPU_LATENCY_QOS`]) to keep the CPUs' idle states
    /// to those that wake within `us` µs (at most [`IDLE_LATENCY_MAX_US`]).
    /// Needs write access to it (root, by default). A refusal's message
    /// starts with `what`, as [`named`] says it (`--idle-latency-us 0`).
    pub fn hold(us: u32, what: &str) -> Result<Self, String> {
        Self::hold_at(std::path::Path::new(CPU_LATENCY_QOS), us, what)
    }

    /// [`IdleLatency::hold`] through the file at `path`: the request is
    /// the 4 bytes of `us` as a native-endian i32, which the kernel takes
    /// as a binary value.
    pub fn hold_at(path: &std::path::Path, us: u32, what: &str) -> Result<Self, String> {
        use std::io::Write;
        let value = i32::try_from(us)
            .ok()
            .filter(|_| us <= IDLE_LATENCY_MAX_US)
            .ok_or_else(|| format!("{what}: at most {IDLE_LATENCY_MAX_US}"))?;
        let mut file = std::fs::OpenOptions::new().write(true).open(path).map_err(|e| {
            format!(
                "{what}: cannot open {} ({e}); asking for the CPUs' idle states needs root or write access to it",
                path.display()
            )
        })?;
        file.write_all(&value.to_ne_bytes())
            .map_err(|e| format!("{what}: {} refused the request ({e})", path.display()))?;
        Ok(IdleLatency { _file: file, us })
    }

    /// The latency asked for, µs.
    pub fn us(&self) -> u32 {
        self.us
    }
}

/// The machine-wide wake-up latency limit now in force, µs (per-CPU
/// resume-latency limits, which cpuidle also obeys, aside): the least of
/// every request held on [`CPU_LATENCY_QOS`] (the kernel's "no limit"
/// when none is), or
/// None where [`CPU_LATENCY_QOS`] cannot be read (unprivileged, not
/// Linux). Reading opens it, which adds a request of "no limit" for the
/// moment it is open: it lowers nothing.
pub fn idle_latency_now_us() -> Option<i32> {
    use std::io::Read;
    let mut b = [0u8; 4];
    std::fs::File::open(CPU_LATENCY_QOS).ok()?.read_exact(&mut b).ok()?;
    Some(i32::from_ne_bytes(b))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The request is the value's 4 bytes, written once from the file's
    /// start.
    #[test]
    fn an_idle_latency_request_writes_its_value_as_4_bytes() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("qos");
        std::fs::write(&p, b"").unwrap();
        let held = IdleLatency::hold_at(&p, 7, "--idle-latency-us 7").unwrap();
        assert_eq!(held.us(), 7);
        assert_eq!(std::fs::read(&p).unwrap(), 7i32.to_ne_bytes());
        let mut zero = IdleLatency::hold_at(&p, 0, "--idle-latency-us 0").unwrap();
        // the second request wrote its 4 bytes from its own start
        assert_eq!(std::fs::read(&p).unwrap(), 0i32.to_ne_bytes());
        assert_eq!(zero.us(), 0);
        zero = IdleLatency::hold_at(&p, IDLE_LATENCY_MAX_US, "x").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), 2_000_000_000i32.to_ne_bytes());
        drop((held, zero));
    }

    /// A file that cannot be opened, and a value past the kernel's range,
    /// are refused with where the value came from and the reason in the
    /// message.
    #[test]
    fn an_idle_latency_request_that_cannot_be_made_says_why() {
        let d = tempfile::tempdir().unwrap();
        let missing = d.path().join("no").join("qos");
        let scenario = std::path::Path::new("scenarios/x.toml");
        let cli = named(true, "--idle-latency-us", "runtime.idle_latency_us", 0, scenario);
        let e = IdleLatency::hold_at(&missing, 0, &cli).unwrap_err();
        assert!(e.starts_with("--idle-latency-us 0: cannot open "), "{e}");
        assert!(e.contains("needs root or write access"), "{e}");
        let from_file = named(false, "--idle-latency-us", "runtime.idle_latency_us", 0, scenario);
        let e = IdleLatency::hold_at(&missing, 0, &from_file).unwrap_err();
        assert!(
            e.starts_with("runtime.idle_latency_us = 0 in scenarios/x.toml: cannot open "),
            "{e}"
        );
        let p = d.path().join("qos");
        std::fs::write(&p, b"").unwrap();
        let e = IdleLatency::hold_at(&p, IDLE_LATENCY_MAX_US + 1, "--idle-latency-us 2000000001").unwrap_err();
        assert_eq!(e, "--idle-latency-us 2000000001: at most 2000000000");
        assert_eq!(std::fs::read(&p).unwrap(), b"", "nothing written");
    }

    /// A priority out of SCHED_FIFO's range is refused before any system
    /// call, named as [`named`] says it: the scenario's key where it came
    /// from there, the option where it was given.
    #[test]
    fn a_fifo_refusal_names_where_the_priority_came_from() {
        let scenario = std::path::Path::new("scenarios/x.toml");
        for (given, starts) in [
            (false, "runtime.rt_priority = 120 in scenarios/x.toml: "),
            (true, "--rt-priority 120: "),
        ] {
            let what = named(given, "--rt-priority", "runtime.rt_priority", 120, scenario);
            let e = set_fifo(120, &what).unwrap_err();
            assert!(e.starts_with(starts), "{e}");
        }
    }

    /// The thread really runs under SCHED_IDLE afterwards (no privilege
    /// needed to lower one's own policy).
    #[test]
    fn set_idle_puts_the_thread_under_sched_idle() {
        let got = std::thread::spawn(|| (set_idle(), current())).join().unwrap();
        assert_eq!(got, (Ok(()), "SCHED_IDLE".to_string()));
    }
}
