//! The multi-process runtime: the sim writes the swarm state into iceoryx2
//! shared memory each tick, wakes the robot processes, collects their
//! commands until the deadline and applies the miss policy.
//!
//! Two clocks: `realtime` paces ticks on absolute wall-clock times (an
//! overrun skips the missed periods, no catch-up burst, as ros2_control
//! does) and enforces the deadline; `lockstep` waits for every command and
//! is deterministic (its trace equals the in-process run's, bit for bit).

pub mod collect;
pub mod launcher;
pub mod pacer;
mod ports;
pub mod sched;
mod tags;

use crate::config::{Clock, KillAt, Restart, StallAt, Transport};
use crate::observe::latency::{DeadlineReport, Histograms, IpcReport};
use crate::sources::{CommandSource, ControlInput, RobotFlags, RunError};
use gyroswarm_law::Command;
use iceoryx2::prelude::*;
use robot_process::controller::codec::RecordReader;
pub use robot_process::transport::{wait_until, FileDescriptorSet};
use shared_types::{CommandHeader, CMD_HELLO, CMD_ROUND};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use collect::{Collect, Offer, Published};
pub use launcher::{default_robot_exe, robot_config, unique_prefix, MAX_RESTARTS};
use launcher::{owner, record_flags, records_in, Proc, Verdict};
pub use pacer::Pacer;
use ports::Ports;
use tags::Tags;

/// Options of a multi-process run.
#[derive(Debug, Clone)]
pub struct IpcOptions {
    /// The clock.
    pub clock: Clock,
    /// Ticks per wall-clock second (realtime).
    pub rate_hz: f64,
    /// Deadline after the state is published.
    pub deadline: Duration,
    /// Robots per robot process G.
    pub robots_per_process: usize,
    /// How long robot processes may take to connect.
    pub startup_timeout: Duration,
    /// A lockstep tick with no answer for this long fails the run.
    pub lockstep_timeout: Duration,
    /// The `robot-process` executable.
    pub robot_exe: PathBuf,
    /// Restart a robot process that died.
    pub restart: Restart,
    /// SIGKILL the process serving a robot at a tick.
    pub kill: Vec<KillAt>,
    /// SIGSTOP the process serving a robot at a tick, for a while.
    pub stall: Vec<StallAt>,
    /// What carries the samples.
    pub transport: Transport,
    /// With Zenoh: the endpoint to listen on (None: a free port on
    /// 127.0.0.1).
    pub zenoh_listen: Option<String>,
    /// With Zenoh: the key files of the robot processes the user starts on
    /// other hosts (`sim-process keys`); the launcher starts the others.
    pub remote_keys: Option<PathBuf>,
    /// Start the launcher's robot processes inside this network namespace
    /// (`ip netns exec`; the latency harness's `zenoh-netns`).
    pub robot_netns: Option<String>,
    /// With Zenoh: the configuration file the sim and its local robot
    /// processes start from.
    pub zenoh_config: Option<PathBuf>,
}

fn gone() -> RunError {
    RunError("the multi-process runtime is already shut down".into())
}

/// The multi-process command source: owns the ports and the children.
pub struct IpcSource {
    /// The flags of the commands accepted.
    flags: RobotFlags,
    prefix: String,
    config: Config,
    opts: IpcOptions,
    robots: usize,
    group: usize,
    procs: Vec<Proc>,
    json: Vec<String>,
    ports: Option<Ports>,
    seq: u64,
    collect: Collect,
    /// Reads the command records (one at a time, into one command).
    reader: RecordReader,
    /// The command samples copied out and their tags checked (None only
    /// while they are read).
    tags: Option<Tags>,
    lost: Vec<bool>,
    rejoined: Vec<usize>,
    /// Remote processes whose liveliness token went (by first robot).
    departed: Vec<u32>,
    /// The robots' grid, as every robot process would build it.
    hood: gyroswarm_law::grid::Neighbourhood,
    last_child_check: Instant,
    hist: Histograms,
    missed: u64,
    last_tick: crate::observe::latency::TickLatency,
    late: u64,
    unauthenticated: u64,
    robots_lost: u64,
    restarted: u64,
    rejoin_ms_max: Option<f64>,
    pacer: Pacer,
    ticks: u64,
    stopped: bool,
    /// The tick whose first exchange was published (paced and
    /// faults injected once a tick, whatever its rounds).
    tick_begun: Option<u64>,
    /// When that first exchange was published: the tick's deadline runs
    /// from it.
    tick_published: Instant,
    /// Extra estimator rounds done this tick.
    rounds_in_tick: u32,
    /// Estimator rounds per tick K (the tick's command is the K-th).
    rounds_per_tick: u32,
    /// Collecting an extra round's answers (their times go to the round's
    /// histogram).
    in_round: bool,
    /// The last tick's answers are not yet in the histograms: they are
    /// recorded once the next state is out (off the path from the last
    /// answer to the next state), or at the end.
    unrecorded: bool,
}

fn run_err(e: impl std::fmt::Display) -> RunError {
    RunError(e.to_string())
}

impl IpcSource {
    /// The report for the summary.
    pub fn report(&self) -> IpcReport {
        let total = (self.ticks * self.robots as u64).max(1);
        IpcReport {
            clock: self.opts.clock.to_string(),
            processes: self.procs.len(),
            deadline: DeadlineReport {
                period_us: self.pacer.period_ns() as f64 / 1000.0,
                deadline_us: self.opts.deadline.as_nanos() as f64 / 1000.0,
                missed: self.missed,
                missed_ratio: self.missed as f64 / total as f64,
                skipped_periods: self.pacer.skipped,
                pacer_spin_us: self.pacer.mean_spin_us(self.ticks),
                late_commands: self.late,
            },
            histograms: self.hist.clone(),
            robots_lost: self.robots_lost,
            robots_restarted: self.restarted,
            unauthenticated: self.unauthenticated,
            rejoin_ms_max: self.rejoin_ms_max,
            tag_samples_helped: self.tags.as_ref().and_then(Tags::helped),
        }
    }
}

/// The placeholder robot of an empty stop sample (never read).
pub fn unreachable_sample() -> shared_types::RobotSample {
    shared_types::RobotSample {
        position: [0.0; 3],
        velocity: [0.0; 3],
        fiedler: 0.0,
        id: u32::MAX,
        status: 0,
        estimator: Default::default(),
    }
}

impl IpcSource {
    /// Publishes this tick's state (and, above the small-swarm size, the
    /// neighbourhood index before it) and wakes the robot processes, of
    /// which `answering` are expected to answer; returns when the state was
    /// written and published.
    fn publish(&mut self, input: &ControlInput, answering: usize) -> Result<Published, RunError> {
        let restarting = self.procs.iter().any(|q| q.started.is_some());
        let p = ports::ports(&mut self.ports)?;
        if restarting {
            // a restarted process gets the obstacle table from the history
            p.refresh_obstacles();
        }
        p.publish(&mut self.hood, input, self.seq, answering)
    }

    /// Reads command samples until every live robot answered, the deadline
    /// passed (realtime) or the flood bound was reached; in lockstep, waits
    /// for every live robot, watching for dead processes and stalls.
    fn collect_until_done(
        &mut self,
        expected: usize,
        published: Instant,
        out: &mut [Command],
        got: &mut [bool],
    ) -> Result<(), RunError> {
        let realtime = self.opts.clock == Clock::Realtime;
        let deadline = self.collect.deadline();
        let mut last_check = Instant::now();
        loop {
            // the count before the samples (see Doorbell)
            let seen = ports::ports(&mut self.ports)?.answers();
            if self.read_samples(out, got)? || self.collect.answers() >= expected {
                break;
            }
            let p = ports::ports(&mut self.ports)?;
            let now = Instant::now();
            if realtime {
                if now >= deadline {
                    break;
                }
                p.wait_answers(seen, self.collect.sleep_until(now))?;
            } else {
                p.wait_answers(seen, now + Duration::from_millis(5))?;
                self.resume_stalled();
                if now - last_check > Duration::from_millis(100) {
                    last_check = now;
                    self.reap_children()?;
                    if now - published > self.opts.lockstep_timeout {
                        return Err(RunError(format!(
                            "lockstep: no command from {} robot(s) within {:?}",
                            expected.saturating_sub(self.collect.answers()),
                            self.opts.lockstep_timeout
                        )));
                    }
                    // robots lost meanwhile are not waited for
                    let still = self.lost.iter().filter(|l| !**l).count();
                    if self.collect.answers() >= still {
                        break;
                    }
                }
            }
        }
        Ok(())
    }

    /// Reads every command sample waiting; true when the flood bound says
    /// the tick must stop reading. The samples are copied out in batches
    /// and their tags checked on two threads in a large swarm (`tags`),
    /// then read in the order they came.
    fn read_samples(&mut self, out: &mut [Command], got: &mut [bool]) -> Result<bool, RunError> {
        let mut tags = self.tags.take().ok_or_else(gone)?;
        let r = self.read_batches(&mut tags, out, got);
        self.tags = Some(tags);
        r
    }

    fn read_batches(&mut self, tags: &mut Tags, out: &mut [Command], got: &mut [bool]) -> Result<bool, RunError> {
        loop {
            let p = ports::ports(&mut self.ports)?;
            // with every answer in, no robot process needs the other CPU;
            // but after a tick with a miss the count can reach the target
            // early (a late answer to that tick), with a process still
            // computing this one
            let mut batch = tags.filling(self.last_tick.missed == 0 && p.all_answered());
            let (mut flooded, mut drained) = (false, false);
            while !batch.full() {
                let Some(s) = p.next_batch()? else {
                    drained = true;
                    break;
                };
                let (h, records) = (s.header(), s.records());
                match owner(&self.procs, self.group, &h, records) {
                    Some(k) => {
                        let q = &self.procs[k];
                        batch.push(h, k, q.first..q.first + q.count, &q.key, q.old_key.as_ref(), records);
                    }
                    None => self.unauthenticated += records_in(&h, records),
                }
                // every sample read counts against the flood bound, forged
                // and stale ones too: a flood cannot hold the tick past its
                // deadline
                if self.collect.flooded() {
                    flooded = true;
                    break;
                }
            }
            let mut reading = batch.hand_over();
            while let Some((s, v)) = reading.next() {
                self.take_sample(v, &s.h, &s.records, out, got);
            }
            if flooded || drained {
                return Ok(flooded);
            }
        }
    }

    /// Takes the commands of a sample whose tag was checked (`v`).
    fn take_sample(&mut self, v: Verdict, h: &CommandHeader, records: &[u8], out: &mut [Command], got: &mut [bool]) {
        let stride = h.stride as usize;
        match v {
            Verdict::Owner(k) => {
                // one send time per sample; another host's clock is not
                // ours: its commands are on time when read in time
                let sent_ns = if self.procs[k].remote.is_some() { 0 } else { h.sent_ns };
                let sent_late = self.collect.sent_late(sent_ns);
                for r in records.chunks_exact(stride) {
                    let c = self.reader.read(r, h.sent_ns);
                    if c.flags & CMD_HELLO != 0 {
                        // a restarted process rejoins from the next tick on
                        if let Some(t) = self.procs[k].started.take() {
                            let ms = t.elapsed().as_secs_f64() * 1e3;
                            self.rejoin_ms_max = Some(self.rejoin_ms_max.map_or(ms, |m: f64| m.max(ms)));
                            self.rejoined.push(k);
                        }
                        continue;
                    }
                    // the copy's robots were checked, but not indexed: a
                    // robot out of range is skipped
                    let Some(&refuse) = self.lost.get(c.robot as usize) else {
                        continue;
                    };
                    // a round answers a round, a command a tick: the
                    // sequence numbers differ, and so do the flags
                    let is_round = c.flags & CMD_ROUND != 0;
                    if is_round != self.in_round {
                        // a late command counts as one; a late round
                        // answer is only a message that held
                        self.late += u64::from(!is_round);
                        continue;
                    }
                    match self.collect.offer(c, sent_late, refuse, out, got, !self.in_round) {
                        Offer::Taken if !self.in_round => self.flags.count(c),
                        Offer::Late if !self.in_round => self.late += 1,
                        _ => {}
                    }
                }
                self.collect.end_sample();
            }
            // a replaced process's commands are late ones; its round
            // answers only messages that held
            Verdict::Stale => {
                self.late += records
                    .chunks_exact(stride)
                    .filter(|r| record_flags(r) & CMD_ROUND == 0)
                    .count() as u64
            }
            Verdict::Forged => self.unauthenticated += records_in(h, records),
        }
    }

    /// Records the last tick's answers in the histograms, if not yet.
    fn record_unrecorded(&mut self) {
        if std::mem::take(&mut self.unrecorded) {
            self.collect.record_tick(&mut self.hist);
        }
    }

    /// Closes the tick: its round trip, its misses, the processes that
    /// rejoined during it, and (realtime) a look at the children.
    fn end_tick(&mut self, expected: usize) -> Result<(), RunError> {
        let realtime = self.opts.clock == Clock::Realtime;
        let rt = self.collect.round_trip_ns(expected);
        if realtime {
            let _ = self.hist.round_trip.record_correct(rt, self.pacer.period_ns());
        } else {
            let _ = self.hist.round_trip.record(rt);
        }
        self.unrecorded = true;
        let mut missed = 0u32;
        for (a, l) in self.collect.answered().iter().zip(&self.lost) {
            missed += u32::from(!*a && !*l);
        }
        self.missed += u64::from(missed);
        self.last_tick = crate::observe::latency::TickLatency {
            round_trip_ns: rt,
            state_delivery_max_ns: self.collect.delivery_max_ns(),
            missed,
        };
        // rejoined processes are commanded from the next tick on
        for k in self.rejoined.drain(..) {
            let p = &self.procs[k];
            self.lost[p.first as usize..(p.first + p.count) as usize].fill(false);
        }
        if realtime && self.last_child_check.elapsed() > Duration::from_millis(100) {
            self.last_child_check = Instant::now();
            self.reap_children()?;
        }
        self.ticks += 1;
        Ok(())
    }
}

impl IpcSource {
    /// Starts tick `tick` at its first exchange (an extra estimator round
    /// or the command): the process faults, the keys, the pacer — once a
    /// tick, however many rounds it has.
    fn begin_tick(&mut self, tick: u64) -> Result<(), RunError> {
        if self.tick_begun == Some(tick) {
            return Ok(());
        }
        self.tick_begun = Some(tick);
        self.rounds_in_tick = 0;
        self.inject(tick)?;
        if self.procs.iter().any(|p| !p.key_sent) {
            self.deliver_keys()?;
        }
        if self.opts.clock == Clock::Realtime {
            let late = self.pacer.pace();
            let _ = self
                .hist
                .tick_jitter
                .record_correct(late.max(1), self.pacer.period_ns());
        }
        Ok(())
    }

    /// Publishes `input` and collects its answers until its deadline: the
    /// tick's deadline D runs from the tick's first exchange; with K rounds
    /// a tick, extra round r (1-based) ends at r D / K, the command at D
    /// (K = 1: D after the command's own publication, as always). Returns
    /// the robots expected to answer.
    fn exchange(&mut self, input: &ControlInput, out: &mut [Command], got: &mut [bool]) -> Result<usize, RunError> {
        let realtime = self.opts.clock == Clock::Realtime;
        self.seq += 1;
        let expected = self.lost.iter().filter(|l| !**l).count();
        let lost = &self.lost;
        let answering = self
            .procs
            .iter()
            .filter(|p| lost[p.first as usize..(p.first + p.count) as usize].iter().any(|l| !*l))
            .count();
        let p = self.publish(input, answering)?;
        let published = p.at;
        // the last tick's times, now that the robots have this state (and
        // before `begin` clears them)
        self.record_unrecorded();
        // the tick's first exchange (its first round, or its command when
        // it has none) starts the tick's deadline
        if self.rounds_in_tick == 0 {
            self.tick_published = published;
        }
        let d = self.opts.deadline;
        let end = if input.round {
            let r = self.rounds_in_tick + 1;
            self.tick_published + d.mul_f64(f64::from(r) / f64::from(self.rounds_per_tick))
        } else {
            self.tick_published + d
        };
        self.collect
            .begin(self.seq, realtime, &p, end.saturating_duration_since(published));
        self.in_round = input.round;
        let done = self.collect_until_done(expected, published, out, got);
        self.in_round = false;
        done.map(|_| expected)
    }
}

impl CommandSource for IpcSource {
    fn commands(&mut self, input: &ControlInput, out: &mut [Command], got: &mut [bool]) -> Result<(), RunError> {
        self.begin_tick(input.tick)?;
        let expected = self.exchange(input, out, got)?;
        self.end_tick(expected)
    }

    fn estimator_round(&mut self, input: &ControlInput, out: &mut [Command], got: &mut [bool]) -> Result<(), RunError> {
        self.begin_tick(input.tick)?;
        let expected = self.exchange(input, out, got)?;
        self.rounds_in_tick += 1;
        let rt = self.collect.round_trip_ns(expected);
        let _ = self.hist.estimator_round.record(rt);
        Ok(())
    }

    fn lost(&self) -> &[bool] {
        &self.lost
    }

    fn robot_flags(&self) -> RobotFlags {
        self.flags
    }

    fn tick_latency(&self) -> Option<crate::observe::latency::TickLatency> {
        Some(self.last_tick)
    }

    fn finish(&mut self) -> Option<IpcReport> {
        self.shutdown();
        self.record_unrecorded();
        Some(self.report())
    }
}

impl Drop for IpcSource {
    fn drop(&mut self) {
        self.shutdown();
    }
}
