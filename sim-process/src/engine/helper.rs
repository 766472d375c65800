//! A helper thread that shares the tick's work: it sleeps until it is
//! called, does what the call says, and sleeps again; it is stopped and
//! joined when dropped. The physics step (`engine::physics`) and the check
//! of the command samples' tags (`sources::ipc::tags`) each have one.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

/// `m`'s lock, a poisoned one too (what it guards is then for the caller
/// to judge).
pub fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Whether the machine has a CPU besides the sim's: two or more.
pub fn spare_cpu() -> bool {
    std::thread::available_parallelism().map_or(1, usize::from) >= 2
}

#[derive(Debug, Default)]
struct Calls<W> {
    /// +1 each call.
    generation: u64,
    /// What the last call said.
    with: W,
    stop: bool,
}

#[derive(Debug, Default)]
struct Bell<W> {
    calls: Mutex<Calls<W>>,
    cv: Condvar,
}

/// A helper thread, called with a `W` each time (one futex wake-up when it
/// sleeps). A call made while it works is taken when it is done, and only
/// the last of several: the thread runs for the latest call.
#[derive(Debug)]
pub struct Helper<W> {
    bell: Arc<Bell<W>>,
    thread: Option<JoinHandle<()>>,
}

impl<W: Copy + Default + Send + 'static> Helper<W> {
    /// Starts thread `name`, which runs `work(generation, with)` for each
    /// call it takes.
    pub fn start(name: &str, mut work: impl FnMut(u64, W) + Send + 'static) -> std::io::Result<Self> {
        let bell = Arc::new(Bell::<W>::default());
        let theirs = Arc::clone(&bell);
        let thread = std::thread::Builder::new().name(name.into()).spawn(move || {
            let mut seen = 0;
            loop {
                let with = {
                    let mut c = lock(&theirs.calls);
                    while c.generation == seen && !c.stop {
                        c = theirs.cv.wait(c).unwrap_or_else(std::sync::PoisonError::into_inner);
                    }
                    if c.stop {
                        return;
                    }
                    seen = c.generation;
                    c.with
                };
                work(seen, with);
            }
        })?;
        Ok(Helper {
            bell,
            thread: Some(thread),
        })
    }

    /// Calls the thread with `with`; the call's generation.
    pub fn call(&self, with: W) -> u64 {
        let mut c = lock(&self.bell.calls);
        c.generation += 1;
        c.with = with;
        let g = c.generation;
        drop(c);
        self.bell.cv.notify_one();
        g
    }

    /// Calls made so far.
    pub fn calls(&self) -> u64 {
        lock(&self.bell.calls).generation
    }
}

impl<W> Drop for Helper<W> {
    fn drop(&mut self) {
        lock(&self.bell.calls).stop = true;
        self.bell.cv.notify_one();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc;
    use std::time::Duration;

    /// Each call is taken with what it said; calls made while the thread
    /// works come as the last of them; a drop stops and joins the thread.
    #[test]
    fn a_call_runs_the_work_with_what_it_says() {
        let (tx, rx) = mpsc::channel();
        let (go_tx, go_rx) = mpsc::channel::<()>();
        let h = Helper::start("test-helper", move |g, with: u32| {
            tx.send((g, with)).unwrap();
            let _ = go_rx.recv_timeout(Duration::from_secs(30));
        })
        .unwrap();
        assert_eq!(h.calls(), 0);
        assert_eq!(h.call(7), 1);
        let wait = |rx: &mpsc::Receiver<(u64, u32)>| rx.recv_timeout(Duration::from_secs(30)).unwrap();
        assert_eq!(wait(&rx), (1, 7));
        // the thread is busy with call 1: calls 2 and 3 come as call 3
        h.call(8);
        h.call(9);
        go_tx.send(()).unwrap();
        assert_eq!(wait(&rx), (3, 9));
        assert_eq!(h.calls(), 3);
        go_tx.send(()).unwrap();
        drop(h);
        assert!(rx.try_recv().is_err(), "work after the last call");
    }
}
