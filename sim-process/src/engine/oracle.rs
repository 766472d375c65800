//! The exact λ₂ of a run whose law uses the robots' estimator: for the
//! metrics only (docs/model.md#estimator). In process, in lockstep and for
//! small swarms it is solved on the control thread every tick, as with
//! `lambda2 = exact`. A real-time run of more than
//! [`gyroswarm_law::connectivity::DENSE_MAX`] robots cannot afford that (a
//! Lanczos solve at N = 1024 takes ~20 ms, five periods at 250 Hz), so a
//! SCHED_IDLE thread solves the newest snapshot whenever it is free (and
//! has rested: `REST_PER_SOLVE`) and the metrics take the λ₂ of those
//! ticks (`lambda2.sampled_ticks`). The law's
//! trajectory does not depend on which ticks they are.

use glam::DVec3;
use gyroswarm_law::connectivity::FiedlerSolver;
use gyroswarm_law::LawParams;
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::Instant;

/// After each solve the thread rests this many times the solve's own
/// duration before it takes the next snapshot: it uses at most a quarter
/// of a core. SCHED_IDLE keeps it off a core the loop wants, not off the
/// caches the loop comes back to. swarm-1024-connected at 250 Hz, seed 3,
/// 12 000 ticks: missed 5.7e-5 and round trip p50 0.76 ms resting 3×,
/// against 1.8e-4–2.1e-4 and 0.86–1.0 ms not resting (λ₂ sampled on 3 222
/// ticks against 7 661–8 166: a solve warm-started from the last vector
/// took ~3.5 ms there, against ~20 ms cold).
const REST_PER_SOLVE: f64 = 3.0;

/// A tick's positions and the estimators' (least, largest) λ̂₂ then.
#[derive(Debug, Clone, Default)]
struct Snapshot {
    t: f64,
    estimate: (f64, f64),
    positions: Vec<DVec3>,
}

/// A solved snapshot: (t, exact λ₂, the estimate at t).
pub type Sample = (f64, f64, (f64, f64));

#[derive(Debug, Default)]
struct Slot {
    /// Waiting to be solved.
    job: Option<Snapshot>,
    /// Solved, not yet taken.
    done: Option<Sample>,
    /// A buffer for the next snapshot (no allocation once grown).
    spare: Vec<DVec3>,
    /// The solver holds a snapshot (then `spare` is empty: no new job).
    busy: bool,
    stop: bool,
}

/// The λ₂ solver off the control thread.
pub struct Oracle {
    shared: Arc<(Mutex<Slot>, Condvar)>,
    worker: Option<JoinHandle<()>>,
}

impl Oracle {
    /// Starts the solver thread for `n` robots with the law's `params`.
    pub fn start(n: usize, params: LawParams) -> std::io::Result<Self> {
        let shared = Arc::new((
            Mutex::new(Slot {
                spare: Vec::with_capacity(n),
                ..Slot::default()
            }),
            Condvar::new(),
        ));
        let theirs = Arc::clone(&shared);
        let worker = std::thread::Builder::new()
            .name("lambda2-oracle".into())
            .spawn(move || solve_loop(&theirs, params))?;
        Ok(Oracle {
            shared,
            worker: Some(worker),
        })
    }

    /// Offers tick `t`'s positions (copied into the one spare buffer) if
    /// the solver is free; takes what it solved since the last call.
    pub fn offer(&self, t: f64, positions: &[DVec3], estimate: (f64, f64)) -> Option<Sample> {
        let (lock, cv) = &*self.shared;
        // never wait for the SCHED_IDLE thread (it may be preempted inside
        // its short critical section): a contended tick offers nothing
        let mut slot = match lock.try_lock() {
            Ok(slot) => slot,
            Err(std::sync::TryLockError::Poisoned(e)) => e.into_inner(),
            Err(std::sync::TryLockError::WouldBlock) => return None,
        };
        let done = slot.done.take();
        if slot.job.is_none() && !slot.busy {
            let mut buf = std::mem::take(&mut slot.spare);
            buf.clear();
            buf.extend_from_slice(positions);
            slot.job = Some(Snapshot {
                t,
                estimate,
                positions: buf,
            });
            cv.notify_one();
        }
        done
    }

    /// Stops the thread; the last solved sample, if any.
    pub fn finish(mut self) -> Option<Sample> {
        self.stop()
    }

    fn stop(&mut self) -> Option<Sample> {
        let (lock, cv) = &*self.shared;
        lock.lock().unwrap_or_else(|e| e.into_inner()).stop = true;
        cv.notify_one();
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
        lock.lock().unwrap_or_else(|e| e.into_inner()).done.take()
    }
}

impl Drop for Oracle {
    fn drop(&mut self) {
        self.stop();
    }
}

fn solve_loop(shared: &(Mutex<Slot>, Condvar), params: LawParams) {
    crate::sources::ipc::sched::set_idle_or_warn("the λ₂ oracle thread");
    let (lock, cv) = shared;
    let mut solver = FiedlerSolver::default();
    let mut fiedler: Vec<f64> = Vec::new();
    loop {
        let job = {
            let mut slot = lock.lock().unwrap_or_else(|e| e.into_inner());
            loop {
                if slot.stop {
                    return;
                }
                if let Some(j) = slot.job.take() {
                    slot.busy = true;
                    break j;
                }
                slot = cv.wait(slot).unwrap_or_else(|e| e.into_inner());
            }
        };
        fiedler.resize(job.positions.len(), 0.0);
        let started = Instant::now();
        let lambda2 = solver.solve(&job.positions, &params, &mut fiedler);
        let until = Instant::now() + started.elapsed().mul_f64(REST_PER_SOLVE);
        let mut slot = lock.lock().unwrap_or_else(|e| e.into_inner());
        slot.done = Some((job.t, lambda2, job.estimate));
        slot.spare = job.positions;
        // rest before the next snapshot (still busy: none is offered),
        // waking for a stop
        while !slot.stop {
            let now = Instant::now();
            if now >= until {
                break;
            }
            slot = cv.wait_timeout(slot, until - now).unwrap_or_else(|e| e.into_inner()).0;
        }
        slot.busy = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_solves_offered_snapshots_and_stops() {
        let p = LawParams {
            comm_radius: 1.5,
            ..LawParams::default()
        };
        let xs = [DVec3::ZERO, DVec3::X, DVec3::X * 2.0];
        let oracle = Oracle::start(3, p).unwrap();
        let mut got = None;
        for k in 0..2000 {
            if let Some(s) = oracle.offer(k as f64, &xs, (0.1, 0.2)) {
                got = Some(s);
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        let (_, l2, est) = got.expect("a solved sample within 2 s");
        let a = gyroswarm_law::connectivity::edge_weight(1.0, &p);
        assert!((l2 - a).abs() < 1e-12, "path of 3: λ₂ = a");
        assert_eq!(est, (0.1, 0.2));
        let _ = oracle.finish();
    }
}
