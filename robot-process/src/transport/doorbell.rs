//! One wake-up per tick each way: a page of shared memory with two
//! counters, each a futex (docs/model.md#wake-ups).
//!
//! iceoryx2 0.10's `Notifier::notify` sends one datagram per listener, so
//! waking P robot processes takes P system calls, and the sim is woken once
//! per command sample it collects. The doorbell does it with one each way:
//!
//! - **state**: the sim bumps `state` after publishing a state sample and
//!   wakes every robot process waiting on it with one `FUTEX_WAKE`;
//! - **answers**: each robot process bumps `answers` after sending its
//!   command sample; only the one whose bump reaches `target` (the count at
//!   the start of the tick plus the processes expected) wakes the sim, and
//!   only while the sim sleeps (`sim_waiting`).
//!
//! The doorbell is a hint, never the data: the samples travel over iceoryx2
//! and are read in full after every wake-up, and every wait has a timeout
//! (the tick's deadline, or a poll period), so a wake-up lost, early or
//! extra (a late answer of the previous tick, a hello, a process that
//! writes nonsense into the page) costs at most a wait until the deadline,
//! never a sample. The page is a file of the run's prefix in `/dev/shm`
//! (mode 0600), removed with the run's other files.
//!
//! Why no wake-up is lost: a waiter reads the counter, then reads the
//! samples, then sleeps only if the counter still holds what it read (the
//! kernel compares it atomically with the sleep). A writer sends its sample
//! before it bumps the counter, so either the waiter's read of the counter
//! saw the bump (and its read of the samples sees the sample), or the
//! counter changed before the sleep (which then returns at once), or the
//! writer's wake-up comes after the sleep began.

use super::services::TransportError;
use rustix::fd::OwnedFd;
use rustix::mm::{MapFlags, ProtFlags};
use rustix::thread::futex;
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU32, Ordering::SeqCst};
use std::time::{Duration, Instant};

/// "GSDB" and the layout's version: a page of another layout is refused.
const MAGIC: u32 = 0x4753_4401;

/// A counter alone on its cache line (the sim and the robots write
/// different ones).
#[repr(C, align(64))]
struct Line(AtomicU32);

/// The page's layout.
#[repr(C)]
struct Page {
    /// [`MAGIC`], written last by the sim.
    magic: Line,
    /// State samples published.
    state: Line,
    /// Command samples sent (and hellos).
    answers: Line,
    /// `answers` at which this tick's last expected process has answered.
    target: Line,
    /// 1 while the sim sleeps on `answers`.
    sim_waiting: Line,
}

const SIZE: usize = std::mem::size_of::<Page>();

/// The run's doorbell page, mapped.
pub struct Doorbell {
    page: NonNull<Page>,
    /// The shared-memory name (`/PREFIXdoorbell`), unlinked by the creator.
    name: String,
    owner: bool,
    _fd: OwnedFd,
}

// SAFETY: the page is only ever accessed through atomics, from any thread
// or process; the mapping lives as long as the Doorbell.
#[allow(unsafe_code)]
unsafe impl Send for Doorbell {}
// SAFETY: as for Send: every access is atomic.
#[allow(unsafe_code)]
unsafe impl Sync for Doorbell {}

fn io_err(what: String) -> impl FnOnce(rustix::io::Errno) -> TransportError {
    move |e| TransportError {
        what,
        detail: e.to_string(),
    }
}

/// A relative futex timeout.
fn timespec(d: Duration) -> rustix::time::Timespec {
    rustix::time::Timespec {
        tv_sec: d.as_secs() as _,
        tv_nsec: d.subsec_nanos() as _,
    }
}

/// Whether counter value `v` has reached `target` (both wrap).
fn reached(v: u32, target: u32) -> bool {
    v.wrapping_sub(target) as i32 >= 0
}

impl Doorbell {
    /// The doorbell's shared-memory name for the run's iceoryx2 `prefix`.
    pub fn name(prefix: &str) -> String {
        format!("/{prefix}doorbell")
    }

    /// Creates the run's doorbell (the sim, before any robot process).
    pub fn create(prefix: &str) -> Result<Self, TransportError> {
        let name = Self::name(prefix);
        let fd = rustix::shm::open(
            name.as_str(),
            rustix::shm::OFlags::CREATE | rustix::shm::OFlags::EXCL | rustix::shm::OFlags::RDWR,
            rustix::fs::Mode::RUSR | rustix::fs::Mode::WUSR,
        )
        .map_err(io_err(format!("create the doorbell {name}")))?;
        let bell = rustix::fs::ftruncate(&fd, SIZE as u64)
            .map_err(io_err(format!("size the doorbell {name}")))
            .and_then(|()| Self::map(fd, name.clone(), true));
        match bell {
            Ok(b) => {
                b.page().magic.0.store(MAGIC, SeqCst);
                Ok(b)
            }
            Err(e) => {
                let _ = rustix::shm::unlink(name.as_str());
                Err(e)
            }
        }
    }

    /// Opens the run's doorbell (a robot process).
    pub fn open(prefix: &str) -> Result<Self, TransportError> {
        let name = Self::name(prefix);
        let fd = rustix::shm::open(name.as_str(), rustix::shm::OFlags::RDWR, rustix::fs::Mode::empty())
            .map_err(io_err(format!("open the doorbell {name}")))?;
        let size = rustix::fs::fstat(&fd)
            .map_err(io_err(format!("stat the doorbell {name}")))?
            .st_size;
        if size != SIZE as i64 {
            return Err(TransportError {
                what: format!("open the doorbell {name}"),
                detail: format!("{size} bytes, expected {SIZE}: not this version's doorbell"),
            });
        }
        let bell = Self::map(fd, name.clone(), false)?;
        let magic = bell.page().magic.0.load(SeqCst);
        if magic != MAGIC {
            return Err(TransportError {
                what: format!("open the doorbell {name}"),
                detail: format!("magic {magic:#x}, expected {MAGIC:#x}"),
            });
        }
        Ok(bell)
    }

    #[allow(unsafe_code)]
    fn map(fd: OwnedFd, name: String, owner: bool) -> Result<Self, TransportError> {
        // SAFETY: a fresh shared mapping of SIZE bytes of a file of SIZE
        // bytes; the pointer is checked and unmapped only in Drop.
        let p = unsafe {
            rustix::mm::mmap(
                std::ptr::null_mut(),
                SIZE,
                ProtFlags::READ | ProtFlags::WRITE,
                MapFlags::SHARED,
                &fd,
                0,
            )
        }
        .map_err(io_err(format!("map the doorbell {name}")))?;
        let page = NonNull::new(p.cast::<Page>()).ok_or_else(|| TransportError {
            what: format!("map the doorbell {name}"),
            detail: "null mapping".into(),
        })?;
        Ok(Doorbell {
            page,
            name,
            owner,
            _fd: fd,
        })
    }

    #[allow(unsafe_code)]
    fn page(&self) -> &Page {
        // SAFETY: the mapping is page-aligned (Page's alignment is 64),
        // SIZE bytes long, lives until Drop, and Page is made of atomics
        // only, which any process may change at any time.
        unsafe { self.page.as_ref() }
    }

    // --- the state, sim → robot processes ---

    /// The sim: a state sample was published; wakes every robot process
    /// waiting, with one system call. Returns how many were woken.
    pub fn ring_state(&self) -> usize {
        let p = self.page();
        p.state.0.fetch_add(1, SeqCst);
        futex::wake(&p.state.0, futex::Flags::empty(), i32::MAX as u32).unwrap_or(0)
    }

    /// States published so far: read before looking for a new sample, and
    /// pass to [`Doorbell::wait_state`].
    pub fn states(&self) -> u32 {
        self.page().state.0.load(SeqCst)
    }

    /// A robot process: sleeps until a state is published after `seen`
    /// (see [`Doorbell::states`]) or `timeout` passes; returns at once if
    /// one already was. A signal ends the sleep early. Reads no clock (the
    /// kernel times the sleep): a robot process waits once a tick.
    pub fn wait_state(&self, seen: u32, timeout: Duration) {
        wait_for(&self.page().state.0, seen, timeout);
    }

    // --- the answers, robot processes → sim ---

    /// The sim, before publishing a tick's state: `processes` robot
    /// processes are expected to answer it.
    pub fn expect(&self, processes: usize) {
        let p = self.page();
        let now = p.answers.0.load(SeqCst);
        p.target.0.store(now.wrapping_add(processes as u32), SeqCst);
    }

    /// Command samples sent so far: read before reading the samples, and
    /// pass to [`Doorbell::wait_answers`].
    pub fn answers(&self) -> u32 {
        self.page().answers.0.load(SeqCst)
    }

    /// The sim: whether every process it expects has answered (the count
    /// reached the target), so that no robot process is left to run.
    pub fn all_answered(&self) -> bool {
        let p = self.page();
        reached(p.answers.0.load(SeqCst), p.target.0.load(SeqCst))
    }

    /// A robot process, after sending its command sample (or hello): wakes
    /// the sim if this was the last answer it expects and it sleeps.
    /// Returns whether it made the system call.
    pub fn answered(&self) -> bool {
        let p = self.page();
        let now = p.answers.0.fetch_add(1, SeqCst).wrapping_add(1);
        // the first answer to find the sim asleep takes the flag: later
        // ones before it sleeps again make no call (as iceoryx2 sends no
        // datagram to a listener already notified)
        if reached(now, p.target.0.load(SeqCst)) && p.sim_waiting.0.swap(0, SeqCst) != 0 {
            let _ = futex::wake(&p.answers.0, futex::Flags::empty(), 1);
            return true;
        }
        false
    }

    /// The sim: sleeps until the last expected process answers (an answer
    /// after `seen` that reaches the target; see [`Doorbell::answers`]) or
    /// `deadline` passes; returns at once if the count moved since `seen`.
    pub fn wait_answers(&self, seen: u32, deadline: Instant) {
        let p = self.page();
        p.sim_waiting.0.store(1, SeqCst);
        wait(&p.answers.0, seen, deadline);
        p.sim_waiting.0.store(0, SeqCst);
    }
}

/// Sleeps on `word` while it holds `seen`, until `deadline` (EAGAIN: it
/// no longer does; EINTR: a signal; ETIMEDOUT: the deadline — all return).
fn wait(word: &AtomicU32, seen: u32, deadline: Instant) {
    let now = Instant::now();
    if now < deadline {
        wait_for(word, seen, deadline - now);
    }
}

/// Sleeps while `word` holds `seen`, at most `timeout` (the kernel times
/// it: no clock read); returns at once if it already moved.
fn wait_for(word: &AtomicU32, seen: u32, timeout: Duration) {
    if word.load(SeqCst) == seen {
        let _ = futex::wait(word, futex::Flags::empty(), seen, Some(&timespec(timeout)));
    }
}

impl Drop for Doorbell {
    #[allow(unsafe_code)]
    fn drop(&mut self) {
        // SAFETY: the mapping made in `map`, unmapped once; no reference
        // into it outlives `self`.
        let _ = unsafe { rustix::mm::munmap(self.page.as_ptr().cast(), SIZE) };
        if self.owner {
            let _ = rustix::shm::unlink(self.name.as_str());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    fn prefix(tag: &str) -> String {
        format!("gyroswarm_test_{}_{tag}_", std::process::id())
    }

    #[test]
    fn open_sees_what_the_creator_writes_and_the_file_goes_with_the_creator() {
        let pre = prefix("share");
        let sim = Doorbell::create(&pre).unwrap();
        let robot = Doorbell::open(&pre).unwrap();
        assert_eq!(robot.states(), 0);
        sim.ring_state();
        sim.ring_state();
        assert_eq!(robot.states(), 2);
        robot.answered();
        assert_eq!(sim.answers(), 1);
        assert!(Doorbell::create(&pre).is_err(), "a second creator is refused");
        let path = format!("/dev/shm{}", Doorbell::name(&pre));
        assert!(std::path::Path::new(&path).exists());
        drop(robot);
        drop(sim);
        assert!(!std::path::Path::new(&path).exists(), "the creator unlinks");
        let e = Doorbell::open(&pre).err().unwrap().to_string();
        assert!(e.contains("open the doorbell"), "{e}");
    }

    /// Unlinks a shared-memory name when dropped (a failing test leaves
    /// nothing behind).
    struct Unlink(String);
    impl Drop for Unlink {
        fn drop(&mut self) {
            let _ = rustix::shm::unlink(self.0.as_str());
        }
    }

    #[test]
    fn a_page_of_another_layout_is_refused() {
        let pre = prefix("size");
        let name = Doorbell::name(&pre);
        let _gone = Unlink(name.clone());
        let fd = rustix::shm::open(
            name.as_str(),
            rustix::shm::OFlags::CREATE | rustix::shm::OFlags::RDWR,
            rustix::fs::Mode::RUSR | rustix::fs::Mode::WUSR,
        )
        .unwrap();
        rustix::fs::ftruncate(&fd, 64).unwrap();
        let e = Doorbell::open(&pre).err().unwrap().to_string();
        rustix::fs::ftruncate(&fd, SIZE as u64).unwrap();
        let zeroed = Doorbell::open(&pre).err().unwrap().to_string();
        assert!(e.contains("64 bytes"), "{e}");
        assert!(zeroed.contains("magic"), "{zeroed}");
    }

    #[test]
    fn only_the_answer_that_reaches_the_target_rings_and_only_while_the_sim_sleeps() {
        let pre = prefix("target");
        let sim = Doorbell::create(&pre).unwrap();
        let robot = Doorbell::open(&pre).unwrap();
        sim.expect(3);
        sim.page().sim_waiting.0.store(1, SeqCst);
        assert!(!robot.answered());
        assert!(!robot.answered());
        assert!(!sim.all_answered(), "two of three");
        assert!(robot.answered(), "the third of three rings");
        assert!(sim.all_answered(), "three of three");
        assert!(!robot.answered(), "one call per sleep: the ring took the flag");
        sim.page().sim_waiting.0.store(1, SeqCst);
        assert!(
            robot.answered(),
            "a later one too (a late answer moved the count early)"
        );
        sim.page().sim_waiting.0.store(0, SeqCst);
        sim.expect(1);
        assert!(!robot.answered(), "no call while the sim is awake");
        // the counters wrap
        sim.page().answers.0.store(u32::MAX, SeqCst);
        sim.expect(2);
        sim.page().sim_waiting.0.store(1, SeqCst);
        assert!(!robot.answered());
        assert!(!sim.all_answered(), "one of two, across the wrap");
        assert!(robot.answered());
        assert!(sim.all_answered(), "two of two, across the wrap");
    }

    #[test]
    fn waits_end_after_the_timeout_at_once_when_the_count_moved_and_on_a_ring() {
        let pre = prefix("wait");
        let sim = Arc::new(Doorbell::create(&pre).unwrap());
        let robot = Doorbell::open(&pre).unwrap();
        // no ring: the timeout ends the wait, not before
        let t = Instant::now();
        robot.wait_state(robot.states(), Duration::from_millis(30));
        assert!(t.elapsed() >= Duration::from_millis(30));
        // the count moved since it was read: no sleep (a 60 s timeout)
        let seen = robot.states();
        sim.ring_state();
        let t = Instant::now();
        robot.wait_state(seen, Duration::from_secs(60));
        assert!(t.elapsed() < Duration::from_secs(30));
        // a ring from another thread ends a sleep already under way
        let s2 = Arc::clone(&sim);
        let seen = robot.states();
        let ringer = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(50));
            s2.ring_state()
        });
        let t = Instant::now();
        robot.wait_state(seen, Duration::from_secs(60));
        assert!(t.elapsed() < Duration::from_secs(30));
        ringer.join().unwrap();
        // the sim's side: the last expected answer ends its sleep
        sim.expect(2);
        let seen = sim.answers();
        let answering = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            robot.answered();
            std::thread::sleep(Duration::from_millis(20));
            robot.answered()
        });
        let t = Instant::now();
        sim.wait_answers(seen, t + Duration::from_secs(60));
        answering.join().unwrap();
        assert!(t.elapsed() < Duration::from_secs(30));
        assert_eq!(sim.answers(), seen.wrapping_add(2));
    }

    /// The ticks of the loop with threads for processes: a lost wake-up
    /// would leave a tick waiting until its (long) deadline.
    #[test]
    fn no_tick_waits_for_its_deadline_when_everyone_answers() {
        use std::sync::atomic::{AtomicBool, AtomicU64};
        const ROBOTS: usize = 4;
        const TICKS: u64 = 3000;
        let pre = prefix("stress");
        let sim = Doorbell::create(&pre).unwrap();
        // each robot's "command sample": the tick it answered
        let answered: Arc<Vec<AtomicU64>> = Arc::new((0..ROBOTS).map(|_| AtomicU64::new(0)).collect());
        let stop = Arc::new(AtomicBool::new(false));
        let robots: Vec<_> = (0..ROBOTS)
            .map(|k| {
                let (answered, stop, pre) = (Arc::clone(&answered), Arc::clone(&stop), pre.clone());
                std::thread::spawn(move || {
                    let bell = Doorbell::open(&pre).unwrap();
                    let mut last = 0;
                    while !stop.load(SeqCst) {
                        let seen = bell.states();
                        if seen != last {
                            last = seen;
                            answered[k].store(u64::from(seen), SeqCst);
                            bell.answered();
                        } else {
                            bell.wait_state(seen, Duration::from_secs(5));
                        }
                    }
                })
            })
            .collect();
        let first_hit = (1..=TICKS).find(|&tick| {
            sim.expect(ROBOTS);
            sim.ring_state();
            let deadline = Instant::now() + Duration::from_secs(5);
            loop {
                let seen = sim.answers();
                if answered.iter().all(|a| a.load(SeqCst) == tick) {
                    return false;
                }
                if Instant::now() >= deadline {
                    return true;
                }
                sim.wait_answers(seen, deadline);
            }
        });
        stop.store(true, SeqCst);
        sim.ring_state();
        for r in robots {
            r.join().unwrap();
        }
        assert_eq!(first_hit, None, "a tick waited for its deadline");
    }
}
