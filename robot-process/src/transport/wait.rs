//! Waiting for a wake-up until a deadline, and the clock every process
//! shares.

use super::services::Ipc;
use iceoryx2::port::listener::Listener;
pub use iceoryx2_bb_posix::file_descriptor_set::FileDescriptorSet;
use iceoryx2_bb_posix::file_descriptor_set::FileEvent;
use std::time::Instant;

/// Blocks until `listener` has an event or `deadline` passes, then consumes
/// its pending wake-ups (so the notifiers' socket never fills). Waits in
/// select(2) on `waiter`: the listener's own timed wait is a socket
/// timeout, rounded up to the kernel's tick (4–8 ms here), far past a 1 ms
/// deadline; select's timeout is an hrtimer.
///
/// iceoryx2 sends no datagram while the listener's state says "notified"
/// (it has not drained since), and a notification landing between a drain's
/// reset of that state and its read of the socket leaves "notified" over an
/// empty socket: select alone would then sleep through every later
/// notification. So pending activations are drained first, and a wait with
/// any returns at once (iceoryx2's own waits check the state the same way).
pub fn wait_until(listener: &Listener<Ipc>, waiter: &FileDescriptorSet, deadline: Instant) {
    if listener.try_wait(|_| {}).is_ok_and(|n| n > 0) {
        return;
    }
    let now = Instant::now();
    if now >= deadline {
        return;
    }
    match waiter.add(listener) {
        Ok(guard) => {
            let _ = waiter.timed_wait(deadline - now, FileEvent::Read, |_| {});
            drop(guard);
            let _ = listener.try_wait(|_| {});
        }
        Err(_) => {
            let _ = listener.timed_wait(|_| {}, deadline - now);
        }
    }
}

/// CLOCK_MONOTONIC now, ns (shared by every process on the machine).
pub fn monotonic_ns() -> u64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    (t.tv_sec as u64)
        .wrapping_mul(1_000_000_000)
        .wrapping_add(t.tv_nsec as u64)
}

/// A counter for the intervals inside one tick (each robot's compute):
/// the CPU's time-stamp counter where the kernel's CLOCK_MONOTONIC is that
/// very counter scaled (its clock source is `tsc`), else CLOCK_MONOTONIC.
/// A read of the counter took 11 ns on the 2-core x86-64 VM, a read of
/// CLOCK_MONOTONIC 25 ns (one a robot was 8–12 % of a 1 024-robot
/// process's profile). Counts become ns at the rate the two clocks show
/// between the stopwatch's start and now ([`Stopwatch::ns_per_count`]).
/// The read is not a serializing instruction: an interval is good to the
/// few dozen instructions the CPU may move across its ends. The clock
/// source is looked at once, at the start (a kernel that later gives up
/// the TSC as unstable is not followed).
#[derive(Debug, Clone, Copy)]
pub struct Stopwatch {
    tsc: bool,
    /// CLOCK_MONOTONIC and the counter at the start.
    start_ns: u64,
    start: u64,
}

impl Stopwatch {
    /// The time-stamp counter if the kernel's clock is it, else
    /// CLOCK_MONOTONIC; started now.
    pub fn new() -> Self {
        Self::started(cfg!(target_arch = "x86_64") && kernel_clock_is_tsc())
    }

    /// The start: the counter between two clock reads, the closest of
    /// three tries (a thread switched out between a clock read and the
    /// counter's would skew every later rate by the time it was out, over
    /// the span since).
    fn started(tsc: bool) -> Self {
        let mut w = Stopwatch {
            tsc,
            start_ns: 0,
            start: 0,
        };
        let mut gap = u64::MAX;
        for _ in 0..3 {
            let before = monotonic_ns();
            let c = w.read();
            let after = monotonic_ns();
            if after.saturating_sub(before) < gap {
                gap = after.saturating_sub(before);
                w.start_ns = before + gap / 2;
                w.start = c;
            }
        }
        w
    }

    /// The counter now: time-stamp counts, or ns.
    #[inline]
    pub fn read(&self) -> u64 {
        if self.tsc {
            tsc()
        } else {
            monotonic_ns()
        }
    }

    /// ns per count now (1 when it counts ns): CLOCK_MONOTONIC's time
    /// since the start over the counts since. Its error is the clock
    /// reads' own time over that span: in a robot process the span runs
    /// from before its hello, milliseconds at the first tick and seconds
    /// later.
    pub fn ns_per_count(&self) -> f64 {
        if !self.tsc {
            return 1.0;
        }
        let (ns, counts) = (monotonic_ns(), self.read());
        match counts.saturating_sub(self.start) {
            // no count since the start: every interval is 0 counts too
            0 => 1.0,
            c => ns.saturating_sub(self.start_ns) as f64 / c as f64,
        }
    }
}

impl Default for Stopwatch {
    fn default() -> Self {
        Self::new()
    }
}

/// Whether the kernel's current clock source is the time-stamp counter
/// (then the counter is synchronised across CPUs and runs at a constant
/// rate: the kernel checked both before choosing it).
fn kernel_clock_is_tsc() -> bool {
    std::fs::read_to_string("/sys/devices/system/clocksource/clocksource0/current_clocksource")
        .is_ok_and(|s| s.trim() == "tsc")
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
#[inline]
fn tsc() -> u64 {
    // SAFETY: RDTSC reads a register and touches no memory. Where the
    // kernel forbids it to a process (prctl PR_SET_TSC), it faults with
    // SIGSEGV, which is not undefined behaviour; gyroswarm never sets that.
    unsafe { core::arch::x86_64::_rdtsc() }
}

#[cfg(not(target_arch = "x86_64"))]
fn tsc() -> u64 {
    monotonic_ns()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    /// An interval counted and scaled comes to what CLOCK_MONOTONIC gives
    /// it, within the clock reads' own time (a few µs here, of 4 ms).
    #[test]
    fn counts_scaled_give_the_clocks_ns() {
        // the counter (where the clock source is tsc) and CLOCK_MONOTONIC
        for w in [Stopwatch::new(), Stopwatch::started(false)] {
            std::thread::sleep(Duration::from_millis(5));
            let (t0, c0) = (monotonic_ns(), w.read());
            std::thread::sleep(Duration::from_millis(4));
            let (c1, t1) = (w.read(), monotonic_ns());
            let ns = (c1 - c0) as f64 * w.ns_per_count();
            let clock = (t1 - t0) as f64;
            assert!(
                ns <= clock * 1.001 && ns >= 4e6 * 0.999,
                "{ns} ns counted, {clock} by the clock"
            );
            if !w.tsc {
                assert_eq!(w.ns_per_count(), 1.0);
            }
        }
    }
}
