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
