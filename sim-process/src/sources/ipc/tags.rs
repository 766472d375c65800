//! The command samples' tags, checked on two threads.
//!
//! The sim is woken once a tick, by the last answer it expects, and then
//! finds every robot process's command sample waiting: at swarm-1024, 16
//! samples of 64 records, each a keyed BLAKE3 of 8 KB (~6 µs on this
//! project's 2-core hosts) to check before its commands are read. That is
//! the largest item on the sim's path from the last answer to the next
//! state, and the other CPU is idle there (the robot processes are done).
//!
//! From [`PARALLEL_MIN`] robots a helper thread, `tags`, checks part of
//! them once every robot process has answered (before that, a robot
//! process still computing needs the other CPU, and the sim checks alone
//! what is in at its checkpoint or deadline). The sim copies the waiting
//! samples out of shared memory into a batch, waking the helper at the
//! first (a sleeping thread takes tens of µs to run; it spins, up to
//! `READY` (100 µs), until the batch is handed over). Both threads then
//! take samples to check from the front of the batch, and the sim reads
//! the commands from the copies in the order the samples came, as their
//! verdicts come in, whoever checked them. What is read is the copy that
//! was checked: its tag, and that its records name only robots of the
//! process whose key checked it (checked on the shared memory before the
//! copy too, which bounds what is copied).
//!
//! The sim never waits long on the helper: while the next sample's
//! verdict is not in it checks samples no thread has taken, and a sample
//! the helper is still checking after `SPIN` (20 µs: a sample takes it
//! ~6 µs) it checks itself. Two batches take turns, so a helper preempted
//! inside one (it holds it while it checks) never keeps the sim from
//! filling the other. Below [`PARALLEL_MIN`] robots, on one CPU, in a
//! study's pool and over Zenoh (where no tick is known to be all in at
//! once, so the helper would never be called) there is no helper, and the
//! sim checks the batch alone (docs/performance.md, "The tags checked on two threads").

use super::launcher::{record_robot, verdict, Verdict};
use crate::engine::helper::{spare_cpu, Helper};
use crate::engine::physics::PARALLEL_MIN;
use robot_process::transport::auth::Key;
use shared_types::CommandHeader;
use std::sync::atomic::{AtomicU64, AtomicU8, AtomicUsize, Ordering};
use std::sync::{Arc, RwLock, RwLockReadGuard, RwLockWriteGuard, TryLockError};
use std::time::{Duration, Instant};

/// How long the sim spins for a sample the helper is checking before it
/// checks it itself.
const SPIN: Duration = Duration::from_micros(20);

/// How long the helper, woken by a batch's first sample, spins until the
/// batch is handed over (filling one takes the sim ~20 µs at swarm-1024).
const READY: Duration = Duration::from_micros(100);

/// A verdict not yet stored.
const PENDING: u8 = 0;
const OWNER: u8 = 1;
const STALE: u8 = 2;
const FORGED: u8 = 3;

/// A command sample copied out of shared memory, with the keys its tag is
/// checked against.
#[derive(Debug)]
pub(super) struct Copied {
    /// Its header.
    pub(super) h: CommandHeader,
    /// The process whose robots its records name (the structure checked:
    /// `launcher::owner`).
    pub(super) k: usize,
    /// That process's robots.
    robots: std::ops::Range<u32>,
    /// Its key (None: a slot not yet filled).
    key: Option<Key>,
    old: Option<Key>,
    /// Its records, as sent.
    pub(super) records: Vec<u8>,
}

impl Copied {
    /// The verdict on the copy: forged if its records name a robot not of
    /// process k (the bytes in shared memory can change between the
    /// structure check and the copy), else what its tag says.
    fn check(&self) -> u8 {
        let stride = (self.h.stride as usize).max(1);
        let mine = self
            .records
            .chunks_exact(stride)
            .all(|r| self.robots.contains(&record_robot(r)));
        let Some(key) = self.key.as_ref().filter(|_| mine) else {
            return FORGED;
        };
        match verdict(self.k, key, self.old.as_ref(), &self.h, &self.records) {
            Verdict::Owner(_) => OWNER,
            Verdict::Stale => STALE,
            Verdict::Forged => FORGED,
        }
    }
}

#[derive(Debug, Default)]
struct Batch {
    /// The first `len` hold this batch (the rest are kept for their
    /// buffers).
    samples: Vec<Copied>,
    len: usize,
    /// The next sample to take (`len` or more: none left).
    next: AtomicUsize,
    /// Each sample's verdict, or `PENDING`.
    verdicts: Vec<AtomicU8>,
}

/// `Batch::next` of a batch being filled: no sample can be taken.
const FILLING: usize = usize::MAX / 2;

impl Batch {
    /// Checks sample `c`, storing its verdict.
    fn check(&self, c: usize) {
        self.verdicts[c].store(self.samples[c].check(), Ordering::Release);
    }

    /// The next sample no thread has taken.
    fn take(&self) -> Option<usize> {
        let c = self.next.fetch_add(1, Ordering::AcqRel);
        (c < self.len).then_some(c)
    }

    /// Takes samples until none is left, storing each verdict; how many.
    fn check_left(&self) -> u64 {
        let mut n = 0;
        while let Some(c) = self.take() {
            self.check(c);
            n += 1;
        }
        n
    }
}

#[derive(Debug, Default)]
struct Shared {
    batches: [RwLock<Batch>; 2],
    /// The generation whose batch was handed over last.
    handed: AtomicU64,
    /// Samples the helper checked, in all.
    helped: AtomicU64,
}

fn read(b: &RwLock<Batch>) -> RwLockReadGuard<'_, Batch> {
    b.read().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The batches and, from [`PARALLEL_MIN`] robots, the helper thread.
#[derive(Debug)]
pub(super) struct Tags {
    shared: Arc<Shared>,
    /// Called with the batch to check, at its first sample.
    worker: Option<Helper<usize>>,
    /// Samples a batch holds at most.
    slots: usize,
    /// The batch filled last.
    last: std::cell::Cell<usize>,
}

impl Tags {
    /// Batches of up to `slots` samples of up to `bytes` bytes of records
    /// (made at the start, so that which batch a read fills allocates
    /// nothing), for a run of `robots` robots: with a helper thread from
    /// [`PARALLEL_MIN`] robots where the machine has a second CPU and this
    /// is no study's run (a pool that keeps every CPU busy), unless the
    /// thread cannot start. A run that would never call the helper (its
    /// answers not counted: `Ports::counts_answers`) passes 0 robots.
    pub(super) fn new(robots: usize, slots: usize, bytes: usize) -> Self {
        let slots = slots.max(1);
        let shared = Arc::new(Shared::default());
        for b in &shared.batches {
            let mut b = b.write().unwrap_or_else(std::sync::PoisonError::into_inner);
            b.samples = (0..slots)
                .map(|_| Copied {
                    h: CommandHeader::default(),
                    k: 0,
                    robots: 0..0,
                    key: None,
                    old: None,
                    records: Vec::with_capacity(bytes),
                })
                .collect();
            b.verdicts = (0..slots).map(|_| AtomicU8::new(PENDING)).collect();
        }
        let in_pool = rayon::current_thread_index().is_some();
        let worker = (robots >= PARALLEL_MIN && spare_cpu() && !in_pool)
            .then(|| {
                let theirs = Arc::clone(&shared);
                Helper::start("tags", move |generation, which| help(&theirs, generation, which)).ok()
            })
            .flatten();
        Tags {
            shared,
            worker,
            slots,
            last: Default::default(),
        }
    }

    /// Whether a helper thread checks tags.
    #[cfg(test)]
    fn shared(&self) -> bool {
        self.worker.is_some()
    }

    /// Samples the helper thread checked so far (`None`: the run has no
    /// helper).
    pub(super) fn helped(&self) -> Option<u64> {
        self.worker.as_ref().map(|_| self.shared.helped.load(Ordering::Relaxed))
    }

    /// An empty batch to fill, checked with the helper if `help`: the one
    /// not filled last, unless the helper still holds it (then the other).
    pub(super) fn filling(&mut self, help: bool) -> Filling<'_> {
        // (`&mut`: one batch filled or read at a time on this thread)
        let this: &Tags = self;
        let mut held = None;
        for turn in 1..=2 {
            let which = (this.last.get() + turn) % 2;
            match this.shared.batches[which].try_write() {
                Ok(b) => return this.fill(which, b, help),
                Err(TryLockError::Poisoned(p)) => return this.fill(which, p.into_inner(), help),
                Err(TryLockError::WouldBlock) => held = held.or(Some(which)),
            }
        }
        // the helper holds one batch at a time and this thread none: not
        // reached, but for a wait on the one held
        let which = held.unwrap_or(0);
        let b = this.shared.batches[which]
            .write()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        this.fill(which, b, help)
    }

    fn fill<'a>(&'a self, which: usize, mut batch: RwLockWriteGuard<'a, Batch>, help: bool) -> Filling<'a> {
        self.last.set(which);
        batch.len = 0;
        // a batch dropped unfilled (an error while reading) is never taken from
        *batch.next.get_mut() = FILLING;
        Filling {
            tags: self,
            which,
            batch,
            help: help && self.worker.is_some(),
            called: None,
        }
    }
}

/// A batch being filled (the sim holds it alone).
pub(super) struct Filling<'a> {
    tags: &'a Tags,
    which: usize,
    batch: RwLockWriteGuard<'a, Batch>,
    /// The helper is called.
    help: bool,
    /// The generation the helper was called for, at the first sample.
    called: Option<u64>,
}

impl<'a> Filling<'a> {
    /// Whether it holds as many samples as it may.
    pub(super) fn full(&self) -> bool {
        self.batch.len >= self.tags.slots
    }

    /// Copies in a sample of process `k` (its structure checked), whose
    /// records must name `robots` only, to be checked against `key` and the
    /// key `old` of the process k replaced. Nothing is allocated for
    /// records up to the `bytes` the batches were made for.
    pub(super) fn push(
        &mut self,
        h: CommandHeader,
        k: usize,
        robots: std::ops::Range<u32>,
        key: &Key,
        old: Option<&Key>,
        records: &[u8],
    ) {
        if let Some(w) = self.tags.worker.as_ref().filter(|_| self.help && self.called.is_none()) {
            self.called = Some(w.call(self.which));
        }
        let b = &mut *self.batch;
        if b.len == b.samples.len() {
            b.samples.push(Copied {
                h,
                k,
                robots,
                key: Some(key.clone()),
                old: old.cloned(),
                records: records.to_vec(),
            });
            b.verdicts.push(AtomicU8::new(PENDING));
        } else {
            let s = &mut b.samples[b.len];
            s.h = h;
            s.k = k;
            s.robots = robots;
            s.key = Some(key.clone());
            s.old = old.cloned();
            s.records.clear();
            s.records.extend_from_slice(records);
        }
        b.len += 1;
    }

    /// Hands the batch over to be checked and read.
    pub(super) fn hand_over(self) -> Reading<'a> {
        let Filling {
            tags,
            which,
            mut batch,
            called,
            ..
        } = self;
        let len = batch.len;
        for v in &batch.verdicts[..len] {
            v.store(PENDING, Ordering::Relaxed);
        }
        *batch.next.get_mut() = 0;
        drop(batch);
        if let Some(g) = called {
            tags.shared.handed.store(g, Ordering::Release);
        }
        Reading {
            batch: read(&tags.shared.batches[which]),
            next: 0,
        }
    }
}

/// A batch handed over, read in the order its samples were copied in.
pub(super) struct Reading<'a> {
    batch: RwLockReadGuard<'a, Batch>,
    /// The next sample to read.
    next: usize,
}

impl Reading<'_> {
    /// The next sample copied in and its verdict, once it is in: while it
    /// is not, this thread checks samples no thread has taken, and checks
    /// this one itself if the helper is still on it after `SPIN`.
    pub(super) fn next(&mut self) -> Option<(&Copied, Verdict)> {
        let c = self.next;
        let b = &*self.batch;
        if c >= b.len {
            return None;
        }
        self.next += 1;
        let mut since: Option<Instant> = None;
        let code = loop {
            match b.verdicts[c].load(Ordering::Acquire) {
                PENDING => {
                    // (a load before the claim: no write to the line the
                    // helper reads while there is nothing left to take)
                    let left = b.next.load(Ordering::Relaxed) < b.len;
                    if let Some(d) = left.then(|| b.take()).flatten() {
                        b.check(d);
                    } else if since.get_or_insert_with(Instant::now).elapsed() >= SPIN {
                        break b.samples[c].check();
                    } else {
                        std::hint::spin_loop();
                    }
                }
                code => break code,
            }
        };
        let s = &b.samples[c];
        let v = match code {
            OWNER => Verdict::Owner(s.k),
            STALE => Verdict::Stale,
            _ => Verdict::Forged,
        };
        Some((s, v))
    }
}

/// The helper thread's work, called (call `generation`) at the first
/// sample of batch `which`: it spins until the batch is handed over (up to
/// `READY`), then takes samples until none is left.
fn help(shared: &Shared, generation: u64, which: usize) {
    let t0 = Instant::now();
    while shared.handed.load(Ordering::Acquire) < generation {
        if t0.elapsed() >= READY {
            break;
        }
        std::hint::spin_loop();
    }
    // (a batch not handed over yet cannot be taken from; one filled
    // again since is a fresh one, its samples as good to take)
    let n = read(&shared.batches[which]).check_left();
    shared.helped.fetch_add(n, Ordering::Relaxed);
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::RECORD_CORE;

    const RECORDS: u32 = 64;
    /// Room for a sample's records in a slot.
    const BYTES: usize = RECORDS as usize * RECORD_CORE;

    /// Process k's robots.
    fn range(k: usize) -> std::ops::Range<u32> {
        let first = k as u32 * RECORDS;
        first..first + RECORDS
    }

    /// Process `k`'s sample of `RECORDS` core records (robots `k *
    /// RECORDS ..`), tagged with `key`, its bytes varied by `salt`.
    fn sample(k: usize, key: &Key, salt: u64) -> (CommandHeader, Vec<u8>) {
        let mut records = vec![0u8; RECORDS as usize * RECORD_CORE];
        for (j, r) in records.chunks_exact_mut(RECORD_CORE).enumerate() {
            r[..8].copy_from_slice(&salt.to_le_bytes());
            r[8..12].copy_from_slice(&((k * RECORDS as usize + j) as u32).to_le_bytes());
            r[16..24].copy_from_slice(&(salt ^ j as u64).to_le_bytes());
        }
        let mut h = CommandHeader {
            sent_ns: salt,
            stride: RECORD_CORE as u32,
            count: RECORDS,
            mac: [0; 2],
        };
        key.seal(&mut h, &records);
        (h, records)
    }

    /// Process k's key, and the key of the process it replaced.
    fn keys(procs: usize) -> Vec<(Key, Key)> {
        (0..procs)
            .map(|_| (Key::random().unwrap(), Key::random().unwrap()))
            .collect()
    }

    /// One batch's samples, each with the verdict it must get: owners, a
    /// replaced process's last words, a forged tag, a record changed after
    /// the tag, and another process's robots under process k's own tag
    /// (what a copy could hold if the shared memory changed after the
    /// structure check). Which sample gets which moves with `salt`.
    fn samples(keys: &[(Key, Key)], salt: u64) -> Vec<(CommandHeader, usize, Vec<u8>, Verdict)> {
        keys.iter()
            .enumerate()
            .map(|(k, (key, old))| {
                let kind = (k + salt as usize) % 8;
                let (mut h, mut r) = match kind {
                    2 | 6 => sample(k, old, salt),
                    5 => sample(k + 1, key, salt),
                    _ => sample(k, key, salt),
                };
                match kind {
                    3 => h.mac[1] ^= 1,
                    7 => r[20] ^= 0x10,
                    _ => {}
                }
                let v = match kind {
                    0 | 1 | 4 => Verdict::Owner(k),
                    2 | 6 => Verdict::Stale,
                    _ => Verdict::Forged,
                };
                // the tag alone says so too, but for the robots named
                let tag = verdict(k, key, Some(old), &h, &r);
                assert_eq!(tag, if kind == 5 { Verdict::Owner(k) } else { v }, "kind {kind}");
                (h, k, r, v)
            })
            .collect()
    }

    /// A batch filled with `batch`'s samples.
    fn fill<'a>(
        tags: &'a mut Tags,
        keys: &[(Key, Key)],
        batch: &[(CommandHeader, usize, Vec<u8>, Verdict)],
    ) -> Filling<'a> {
        let mut f = tags.filling(true);
        for (h, k, r, _) in batch {
            f.push(*h, *k, range(*k), &keys[*k].0, Some(&keys[*k].1), r);
        }
        f
    }

    /// Each sample read back as it was copied in, with the verdict it must get.
    fn read_as_checked(mut reading: Reading<'_>, batch: &[(CommandHeader, usize, Vec<u8>, Verdict)]) {
        for (c, (h, k, r, want)) in batch.iter().enumerate() {
            let Some((s, v)) = reading.next() else {
                panic!("sample {c} of {} not read", batch.len());
            };
            assert_eq!((&s.h, s.k, &s.records), (h, *k, r), "sample {c}");
            assert_eq!(v, *want, "sample {c}");
        }
        assert!(reading.next().is_none(), "more samples read than copied in");
    }

    /// 16 processes' samples, 40 batches on two threads: each sample read
    /// in the order copied in, with the verdict it must get, every kind of
    /// verdict among them and moving from batch to batch (a verdict left
    /// from the batch before would be wrong).
    #[test]
    fn a_batch_checked_on_two_threads_gives_one_threads_verdicts() {
        let keys = keys(16);
        let mut tags = Tags::new(PARALLEL_MIN, 17, BYTES);
        assert!(tags.shared() || !spare_cpu(), "two CPUs and no helper");
        for salt in 0..40 {
            let batch = samples(&keys, salt);
            let kinds = |v: fn(&Verdict) -> bool| batch.iter().filter(|s| v(&s.3)).count();
            assert_eq!(kinds(|v| matches!(v, Verdict::Owner(_))), 6);
            assert_eq!(kinds(|v| matches!(v, Verdict::Stale)), 4);
            assert_eq!(kinds(|v| matches!(v, Verdict::Forged)), 6);
            read_as_checked(fill(&mut tags, &keys, &batch).hand_over(), &batch);
        }
    }

    /// Handed over and left to the helper until it has checked every
    /// sample: the helper's verdicts are read, each the one it must be.
    #[test]
    fn the_helper_checks_every_sample_it_is_left() {
        let keys = keys(9);
        let mut tags = Tags::new(PARALLEL_MIN, 9, BYTES);
        if !tags.shared() {
            assert!(!spare_cpu());
            return;
        }
        let shared = Arc::clone(&tags.shared);
        let helped = || shared.helped.load(Ordering::Relaxed);
        for round in 1..=3u64 {
            let batch = samples(&keys, round);
            let reading = fill(&mut tags, &keys, &batch).hand_over();
            let t0 = Instant::now();
            while helped() < round * 9 {
                assert!(
                    t0.elapsed() < Duration::from_secs(10),
                    "the helper checked {}",
                    helped()
                );
                std::thread::sleep(Duration::from_millis(1));
            }
            read_as_checked(reading, &batch);
        }
    }

    /// A helper preempted inside a batch (here: another thread holding
    /// the batch and one sample taken but never checked) holds neither the
    /// check nor the next batch: the sim checks that sample itself after
    /// `SPIN`, and fills the other batch while the first is still held.
    #[test]
    fn a_batch_held_elsewhere_does_not_hold_the_sim() {
        let keys = keys(6);
        let mut tags = Tags::new(0, 6, BYTES);
        assert!(!tags.shared());
        let shared = Arc::clone(&tags.shared);
        let batch = samples(&keys, 5);
        let f = fill(&mut tags, &keys, &batch);
        let which = f.which;
        let reading = f.hand_over();
        let (held_tx, held_rx) = std::sync::mpsc::channel();
        let (release_tx, release_rx) = std::sync::mpsc::channel::<()>();
        let released = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = Arc::clone(&released);
        let holder = std::thread::spawn(move || {
            let b = read(&shared.batches[which]);
            assert_eq!(b.take(), Some(0));
            held_tx.send(()).unwrap();
            // a sim that waits for it fails the test (after 30 s) instead
            // of hanging
            let _ = release_rx.recv_timeout(Duration::from_secs(30));
            flag.store(true, Ordering::SeqCst);
            b.verdicts[0].store(b.samples[0].check(), Ordering::Release);
            drop(b);
        });
        held_rx.recv().unwrap();
        read_as_checked(reading, &batch);
        assert!(
            !released.load(Ordering::SeqCst),
            "the check waited for the sample taken"
        );
        // the batches take turns, but the held one is passed over
        for _ in 0..2 {
            let mut f = tags.filling(true);
            assert_ne!(f.which, which, "filled the batch held elsewhere");
            f.push(batch[0].0, batch[0].1, range(0), &keys[0].0, None, &batch[0].2);
            read_as_checked(f.hand_over(), &batch[..1]);
        }
        assert!(
            !released.load(Ordering::SeqCst),
            "the filling waited for the batch held"
        );
        release_tx.send(()).unwrap();
        holder.join().unwrap();
    }

    /// A batch read before every process has answered is checked on this
    /// thread alone: the helper is not called, and the verdicts are one
    /// thread's.
    #[test]
    fn a_batch_read_before_every_answer_is_checked_alone() {
        let keys = keys(8);
        let mut tags = Tags::new(PARALLEL_MIN, 8, BYTES);
        let shared = Arc::clone(&tags.shared);
        let batch = samples(&keys, 3);
        let mut f = tags.filling(false);
        for (h, k, r, _) in &batch {
            f.push(*h, *k, range(*k), &keys[*k].0, Some(&keys[*k].1), r);
        }
        read_as_checked(f.hand_over(), &batch);
        let calls = |t: &Tags| t.worker.as_ref().map_or(0, Helper::calls);
        assert_eq!(calls(&tags), 0, "the helper was called");
        assert_eq!(shared.helped.load(Ordering::Relaxed), 0);
        // and called when asked
        read_as_checked(fill(&mut tags, &keys, &batch).hand_over(), &batch);
        assert_eq!(calls(&tags), u64::from(tags.shared()));
    }

    /// Below [`PARALLEL_MIN`] robots and in a study's pool there is no
    /// helper.
    #[test]
    fn a_small_swarm_or_a_study_checks_on_its_own_thread() {
        assert!(!Tags::new(PARALLEL_MIN - 1, 16, BYTES).shared());
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        assert!(!pool.install(|| Tags::new(4 * PARALLEL_MIN, 16, BYTES)).shared());
        assert!(Tags::new(4 * PARALLEL_MIN, 16, BYTES).shared() || !spare_cpu());
    }
}
