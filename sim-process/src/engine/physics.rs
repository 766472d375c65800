//! Integration of eq (1): the input u computed at tick k is held over
//! [t_k, t_k + dt) (zero-order hold, as on a digital controller) and the
//! interval is integrated with classical RK4, in `substeps` equal steps.
//!
//! A large swarm's step is shared with a helper thread ([`Physics`]): on
//! the sim's path from the last answer to the next state the robot
//! processes wait and a core is idle, so the helper integrates part of the
//! robots there while the sim observes the tick.

pub use gyroswarm_law::dynamics::{rk4, step_zoh, step_zoh_all, State};

pub use super::helper::spare_cpu;
use super::helper::{lock, Helper};
use glam::DVec3;
use gyroswarm_law::DynamicsModel;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, TryLockError};
use std::time::{Duration, Instant};

/// From this many robots the step is shared with a helper thread (where
/// the machine has a second CPU): below, waking it costs about what it
/// saves.
pub const PARALLEL_MIN: usize = 512;

/// Robots in one share of the work: whichever thread takes a share
/// integrates its robots, each with the same operations as
/// [`step_zoh_all`] (the same bits, whoever takes it).
const SHARE: usize = 64;

/// One share: its robots' states and held inputs, copied in by the sim.
#[derive(Debug)]
struct Share {
    states: Vec<State>,
    u: Vec<DVec3>,
    /// Integrated since it was copied in.
    done: bool,
}

#[derive(Debug)]
struct Shared {
    shares: Vec<Mutex<Share>>,
    /// The next share to take (`shares.len()` or more: none left).
    next: AtomicUsize,
    /// Shares the helper thread integrated, in all.
    helped: AtomicU64,
    model: DynamicsModel,
    dt: f64,
    substeps: u32,
}

/// How long the sim spins for a share the helper is integrating before it
/// integrates those robots itself: a share takes the helper ~5–8 µs (64
/// robots, the Kristiansen model), and a helper preempted inside a share
/// (a busy host) could otherwise hold the sim for a time slice.
const SPIN: Duration = Duration::from_micros(20);

/// `m`'s lock if no other thread holds it, trying for up to `spin`; None
/// for a lock still held then, and for a poisoned one (a share whose
/// integration panicked: its states are not to be read).
fn try_lock_for<T>(m: &Mutex<T>, spin: Duration) -> Option<MutexGuard<'_, T>> {
    let mut since: Option<Instant> = None;
    loop {
        match m.try_lock() {
            Ok(g) => return Some(g),
            Err(TryLockError::Poisoned(_)) => return None,
            Err(TryLockError::WouldBlock) => {
                if since.get_or_insert_with(Instant::now).elapsed() >= spin {
                    return None;
                }
                std::hint::spin_loop();
            }
        }
    }
}

impl Shared {
    /// Integrates `share` unless it is done; whether it did.
    fn integrate(&self, share: &mut Share) -> bool {
        if share.done {
            return false;
        }
        let u = &share.u;
        step_zoh_all(&self.model, &mut share.states, |i| u[i], self.dt, self.substeps);
        share.done = true;
        true
    }

    /// Takes shares until none is left; how many it integrated. A share is
    /// marked done under its lock, and a share copied in is not done:
    /// whichever thread locks it first integrates it, once. The helper
    /// waits for a share's lock; the sim (`wait` false) passes over a share
    /// another thread holds (it takes it, or its robots, at the copy back).
    fn take_shares(&self, wait: bool) -> u64 {
        let mut n = 0;
        loop {
            let c = self.next.fetch_add(1, Ordering::AcqRel);
            let Some(share) = self.shares.get(c) else {
                return n;
            };
            let share = if wait {
                Some(lock(share))
            } else {
                try_lock_for(share, Duration::ZERO)
            };
            if let Some(mut share) = share {
                n += u64::from(self.integrate(&mut share));
            }
        }
    }
}

/// The physics step of a swarm, with a helper thread from
/// [`PARALLEL_MIN`] robots. [`Physics::begin`] hands the step over as
/// soon as the inputs are final, [`Physics::finish`] does what the helper
/// has not and writes the new states; the sim never waits on the helper
/// for longer than `SPIN` (20 µs), and nothing is allocated per step.
#[derive(Debug)]
pub struct Physics {
    model: DynamicsModel,
    dt: f64,
    substeps: u32,
    helper: Option<Sharing>,
}

/// The step shared with the helper thread.
#[derive(Debug)]
struct Sharing {
    shared: Arc<Shared>,
    thread: Helper<()>,
    /// `begin` handed this step over.
    begun: bool,
    /// Robots stepped (a slice of another length is stepped alone).
    n: usize,
}

impl Physics {
    /// The step of `n` robots: on this thread alone below
    /// [`PARALLEL_MIN`], on one CPU, in a study's runs (each run on a
    /// worker of a pool that keeps every CPU busy: no CPU is idle to help),
    /// or if the thread cannot start.
    pub fn new(model: DynamicsModel, dt: f64, substeps: u32, n: usize) -> Self {
        let in_pool = rayon::current_thread_index().is_some();
        let helper = (n >= PARALLEL_MIN && spare_cpu() && !in_pool)
            .then(|| Sharing::start(model, dt, substeps, n).ok())
            .flatten();
        Physics {
            model,
            dt,
            substeps,
            helper,
        }
    }

    /// Whether a helper thread shares the step.
    pub fn shared(&self) -> bool {
        self.helper.is_some()
    }

    /// Shares of `SHARE` (64) robots the helper thread integrated so far.
    pub fn helped(&self) -> u64 {
        self.helper
            .as_ref()
            .map_or(0, |h| h.shared.helped.load(Ordering::Relaxed))
    }

    /// Hands the step of `states` with `u(i)` held to the helper (copies
    /// them and wakes it); without one, nothing. A share the helper still
    /// holds from an earlier step (it was preempted inside it) keeps this
    /// step on the sim's thread.
    pub fn begin(&mut self, states: &[State], u: impl Fn(usize) -> DVec3) {
        let Some(h) = self.helper.as_mut().filter(|h| h.n == states.len()) else {
            return;
        };
        for (c, share) in h.shared.shares.iter().enumerate() {
            let Some(mut share) = try_lock_for(share, Duration::ZERO) else {
                return;
            };
            let first = c * SHARE;
            let len = SHARE.min(h.n - first);
            share.states.clear();
            share.states.extend_from_slice(&states[first..first + len]);
            share.u.clear();
            share.u.extend((first..first + len).map(&u));
            share.done = false;
        }
        h.shared.next.store(0, Ordering::Release);
        h.thread.call(());
        h.begun = true;
    }

    /// Advances `states` one control period with `u(i)` held: what
    /// [`step_zoh_all`] does, the same bits. After [`Physics::begin`] it
    /// takes the shares the helper has not, and copies the new states back;
    /// a share the helper is still on after `SPIN` it integrates from
    /// `states` and `u` itself (the helper's result is not read).
    pub fn finish(&mut self, states: &mut [State], u: impl Fn(usize) -> DVec3) {
        match self.helper.as_mut() {
            Some(h) if h.begun && h.n == states.len() => {
                h.begun = false;
                h.shared.take_shares(false);
                for (c, share) in h.shared.shares.iter().enumerate() {
                    let first = c * SHARE;
                    let len = SHARE.min(h.n - first);
                    let mine = &mut states[first..first + len];
                    match try_lock_for(share, SPIN) {
                        Some(mut share) => {
                            h.shared.integrate(&mut share);
                            mine.copy_from_slice(&share.states);
                        }
                        None => step_zoh_all(&self.model, mine, |j| u(first + j), self.dt, self.substeps),
                    }
                }
            }
            _ => step_zoh_all(&self.model, states, u, self.dt, self.substeps),
        }
    }
}

impl Sharing {
    fn start(model: DynamicsModel, dt: f64, substeps: u32, n: usize) -> std::io::Result<Self> {
        let shares = (0..n.div_ceil(SHARE))
            .map(|_| {
                Mutex::new(Share {
                    states: Vec::with_capacity(SHARE),
                    u: Vec::with_capacity(SHARE),
                    done: true,
                })
            })
            .collect();
        let shared = Arc::new(Shared {
            next: AtomicUsize::new(n.div_ceil(SHARE)),
            helped: AtomicU64::new(0),
            shares,
            model,
            dt,
            substeps,
        });
        // each step handed over, the helper takes shares until none is left
        let theirs = Arc::clone(&shared);
        let thread = Helper::start("physics", move |_, ()| {
            let n = theirs.take_shares(true);
            theirs.helped.fetch_add(n, Ordering::Relaxed);
        })?;
        Ok(Sharing {
            shared,
            thread,
            begun: false,
            n,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kristiansen() -> DynamicsModel {
        DynamicsModel::Kristiansen {
            mass: 1.0,
            orbit_radius: 6.778e6,
        }
    }

    /// `n` robots spread over 40 m, moving, each with its own input.
    fn swarm(n: usize) -> (Vec<State>, Vec<DVec3>) {
        let f = |i: usize, k: f64| ((i as f64 + 1.0) * k).sin();
        let states = (0..n)
            .map(|i| State {
                x: 20.0 * DVec3::new(f(i, 0.37), f(i, 0.73), f(i, 1.31)),
                v: DVec3::new(f(i, 2.1), f(i, 3.7), f(i, 5.3)),
            })
            .collect();
        let u = (0..n)
            .map(|i| 1e-2 * DVec3::new(f(i, 7.1), f(i, 11.3), f(i, 13.7)))
            .collect();
        (states, u)
    }

    /// The states' bits.
    fn bits(states: &[State]) -> Vec<[u64; 6]> {
        states
            .iter()
            .map(|s| {
                let [a, b, c] = s.x.to_array().map(f64::to_bits);
                let [d, e, f] = s.v.to_array().map(f64::to_bits);
                [a, b, c, d, e, f]
            })
            .collect()
    }

    /// Steps `alone` on this thread (`step_zoh_all`) and asserts that
    /// `states` holds its bits.
    fn same_as_one_thread(states: &[State], alone: &mut [State], u: &[DVec3], substeps: u32) {
        step_zoh_all(&kristiansen(), alone, |i| u[i], 0.004, substeps);
        assert_eq!(bits(states), bits(alone));
    }

    /// 1 000 robots (15 shares of 64 and one of 40), five steps handed
    /// over and finished: the bits of the step on one thread.
    #[test]
    fn a_shared_step_gives_the_bits_of_one_thread() {
        let n = 1000;
        assert!(n >= PARALLEL_MIN);
        let (mut states, u) = swarm(n);
        let mut alone = states.clone();
        let mut p = Physics::new(kristiansen(), 0.004, 2, n);
        assert!(p.shared() || !spare_cpu(), "two CPUs and no helper");
        for _ in 0..5 {
            p.begin(&states, |i| u[i]);
            p.finish(&mut states, |i| u[i]);
            same_as_one_thread(&states, &mut alone, &u, 2);
        }
    }

    /// Handed over and left to the helper until it has done every share:
    /// the helper integrates (the sim then only copies the states back),
    /// and the states are those of one thread.
    #[test]
    fn the_helper_integrates_every_share_it_is_left() {
        let n = PARALLEL_MIN + 7;
        let (mut states, u) = swarm(n);
        let mut alone = states.clone();
        let mut p = Physics::new(kristiansen(), 0.004, 1, n);
        if !p.shared() {
            assert!(!spare_cpu());
            return;
        }
        let shares = n.div_ceil(SHARE) as u64;
        for step in 1..=3 {
            p.begin(&states, |i| u[i]);
            let t0 = Instant::now();
            while p.helped() < step * shares {
                assert!(
                    t0.elapsed() < Duration::from_secs(10),
                    "the helper did {} shares",
                    p.helped()
                );
                std::thread::sleep(Duration::from_millis(1));
            }
            p.finish(&mut states, |i| u[i]);
            assert_eq!(p.helped(), step * shares, "a share integrated twice");
            same_as_one_thread(&states, &mut alone, &u, 1);
        }
    }

    /// A helper preempted inside a share (here: another thread holding the
    /// share's lock) holds neither the hand-over nor the step: `begin`
    /// keeps the step on the sim's thread, and a `finish` after a hand-over
    /// integrates that share's robots itself, returning while the lock is
    /// still held. The states are those of one thread either way.
    #[test]
    fn a_share_held_elsewhere_does_not_hold_the_sim() {
        use std::sync::mpsc;
        let n = PARALLEL_MIN + 3;
        let (mut states, u) = swarm(n);
        let mut alone = states.clone();
        let mut p = Physics::new(kristiansen(), 0.004, 1, n);
        let Some(shared) = p.helper.as_ref().map(|h| Arc::clone(&h.shared)) else {
            assert!(!spare_cpu());
            return;
        };
        let hold = |shared: Arc<Shared>| {
            let (held_tx, held_rx) = mpsc::channel();
            let (release_tx, release_rx) = mpsc::channel::<()>();
            let released = Arc::new(std::sync::atomic::AtomicBool::new(false));
            let flag = Arc::clone(&released);
            let holder = std::thread::spawn(move || {
                let _g = lock(&shared.shares[3]);
                held_tx.send(()).unwrap();
                let _ = release_rx.recv_timeout(Duration::from_secs(30));
                flag.store(true, Ordering::SeqCst);
            });
            held_rx.recv().unwrap();
            (holder, release_tx, released)
        };
        // held before the hand-over: the step stays here
        let (holder, release, released) = hold(Arc::clone(&shared));
        p.begin(&states, |i| u[i]);
        assert!(
            p.helper.as_ref().is_some_and(|h| !h.begun),
            "handed over with a share held"
        );
        p.finish(&mut states, |i| u[i]);
        assert!(!released.load(Ordering::SeqCst), "the step waited for the share");
        release.send(()).unwrap();
        holder.join().unwrap();
        same_as_one_thread(&states, &mut alone, &u, 1);
        // held after the hand-over: the sim steps those robots itself
        p.begin(&states, |i| u[i]);
        assert!(p.helper.as_ref().is_some_and(|h| h.begun), "not handed over");
        let (holder, release, released) = hold(shared);
        p.finish(&mut states, |i| u[i]);
        assert!(!released.load(Ordering::SeqCst), "the copy back waited for the share");
        release.send(()).unwrap();
        holder.join().unwrap();
        same_as_one_thread(&states, &mut alone, &u, 1);
    }

    /// A run on a pool's worker (a study's) has no helper, however many
    /// robots.
    #[test]
    fn a_run_in_a_study_has_no_helper() {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let p = pool.install(|| Physics::new(kristiansen(), 0.004, 1, 4 * PARALLEL_MIN));
        assert!(!p.shared());
        assert!(Physics::new(kristiansen(), 0.004, 1, 4 * PARALLEL_MIN).shared() || !spare_cpu());
    }

    /// Below [`PARALLEL_MIN`] there is no helper, and `finish` alone (no
    /// `begin`) is the step.
    #[test]
    fn a_small_swarm_steps_on_its_own_thread() {
        let n = PARALLEL_MIN - 1;
        let (mut states, u) = swarm(n);
        let mut alone = states.clone();
        let mut p = Physics::new(kristiansen(), 0.004, 1, n);
        assert!(!p.shared());
        p.begin(&states, |i| u[i]);
        p.finish(&mut states, |i| u[i]);
        same_as_one_thread(&states, &mut alone, &u, 1);
        assert_eq!(p.helped(), 0);
    }

    #[test]
    fn constant_force_is_integrated_exactly() {
        let m = DynamicsModel::DoubleIntegrator {
            mass: 2.0,
            damping: 0.0,
        };
        let s = step_zoh(
            &m,
            State {
                x: DVec3::ZERO,
                v: DVec3::X,
            },
            DVec3::new(0.0, 4.0, 0.0),
            0.5,
            3,
        );
        // x = v t + ½ (u/m) t²
        assert!((s.x - DVec3::new(0.5, 0.25, 0.0)).length() < 1e-14);
        assert!((s.v - DVec3::new(1.0, 1.0, 0.0)).length() < 1e-14);
    }
}
