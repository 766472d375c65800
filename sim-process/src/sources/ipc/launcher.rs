//! The launcher: starts the robot processes (one per G robots, each with
//! its own command key handed over its stdin once it is non-dumpable),
//! injects the process faults (kill, stall), notices deaths, restarts
//! processes, and shuts the run down.

use super::collect::Collect;
use super::pacer::Pacer;
use super::ports::Ports;
use super::{run_err, IpcOptions, IpcSource};
use crate::config::scenario::Scenario;
use crate::config::{KillAt, Restart, StallAt, Transport};
use crate::observe::latency::Histograms;
use crate::sources::{RobotFlags, RunError};
use robot_process::controller::codec::record_stride;
use robot_process::process::RobotConfig;
use robot_process::transport::auth::Key;
use robot_process::transport::keyfile::{self, KeyFile};
use robot_process::transport::{self, zenoh_link};
use shared_types::{CommandHeader, Obstacle, CMD_HELLO, RECORD_LENGTHS};
use std::io::Write;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The `robot-process` next to this executable.
pub fn default_robot_exe() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(|d| d.join("robot-process")))
        .unwrap_or_else(|| PathBuf::from("robot-process"))
}

static RUN_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A file prefix no other run on this machine uses: `gyroswarm_<pid>_<n>_`.
/// Files already under it were left by a dead process that had this pid
/// (pids are reused; `remove_stale_runs` skips a live pid, ours included):
/// they are removed, so creating the run's files cannot fail on them.
pub fn unique_prefix() -> String {
    let prefix = format!(
        "gyroswarm_{}_{}_",
        std::process::id(),
        RUN_COUNTER.fetch_add(1, Ordering::Relaxed)
    );
    transport::remove_run_files(&prefix);
    prefix
}

/// A robot process that keeps dying is restarted at most this many times;
/// its robots then stay lost.
pub const MAX_RESTARTS: u32 = 3;

/// One robot process as the launcher sees it.
pub(super) struct Proc {
    pub(super) first: u32,
    pub(super) count: u32,
    /// None once it died (and was reaped).
    pub(super) child: Option<Child>,
    pub(super) key: Key,
    /// The key of the process it replaced (its last samples may still arrive).
    pub(super) old_key: Option<Key>,
    /// Restarts so far.
    pub(super) restarts: u32,
    /// Its key is handed over (it said it is non-dumpable).
    pub(super) key_sent: bool,
    /// When this process was (re)started; cleared at its hello.
    pub(super) started: Option<Instant>,
    /// SIGCONT due at this time (stalled).
    pub(super) stalled_until: Option<Instant>,
    /// On another host: its key file (the user starts it; it is never a
    /// child of the sim's).
    pub(super) remote: Option<PathBuf>,
}

/// Whose a command sample is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Verdict {
    /// Process k's, under its key.
    Owner(usize),
    /// Under the key of the process that process k replaced: its last words.
    Stale,
    /// Anyone else's.
    Forged,
}

/// Only the process launched for robot i commands robot i: one sample, one
/// process's robots, all of them, as records of a length a record has
/// (anything else is rejected before its tag is hashed), and that
/// process's tag over the records where they lie.
pub(super) fn authenticate(procs: &[Proc], group: usize, h: &CommandHeader, records: &[u8]) -> Verdict {
    match owner(procs, group, h, records) {
        Some(k) => verdict(k, &procs[k].key, procs[k].old_key.as_ref(), h, records),
        None => Verdict::Forged,
    }
}

/// The process whose robots a sample's records name, if they are one
/// process's robots, all of them, as records of a length a record has:
/// the checks before the tag's.
pub(super) fn owner(procs: &[Proc], group: usize, h: &CommandHeader, records: &[u8]) -> Option<usize> {
    let stride = h.stride as usize;
    if !RECORD_LENGTHS.contains(&stride) || records.len() as u64 != u64::from(h.count) * stride as u64 {
        return None;
    }
    let k = record_robot(records.chunks_exact(stride).next()?) as usize / group;
    let p = procs.get(k)?;
    let range = p.first..p.first + p.count;
    (h.count == p.count && records.chunks_exact(stride).all(|r| range.contains(&record_robot(r)))).then_some(k)
}

/// The verdict on a sample of process k (its structure checked: `owner`)
/// under k's key and the key `old` of the process k replaced.
pub(super) fn verdict(k: usize, key: &Key, old: Option<&Key>, h: &CommandHeader, records: &[u8]) -> Verdict {
    if key.verifies(h, records) {
        Verdict::Owner(k)
    } else if old.is_some_and(|o| o.verifies(h, records)) {
        Verdict::Stale
    } else {
        Verdict::Forged
    }
}

/// How many commands a rejected sample counts for: its records as long as
/// its header says when that is a record's length, else of the core (the
/// count in its header is the sender's word), and one for a sample that
/// holds none (a malformed Zenoh sample, docs/zenoh.md).
pub(super) fn records_in(h: &CommandHeader, records: &[u8]) -> u64 {
    let stride = h.stride as usize;
    let per = if RECORD_LENGTHS.contains(&stride) {
        stride
    } else {
        shared_types::RECORD_CORE
    };
    (records.len() / per).max(1) as u64
}

/// The robot a record commands (its `robot` field, little endian).
pub(super) fn record_robot(r: &[u8]) -> u32 {
    const AT: usize = core::mem::offset_of!(shared_types::CommandSample, robot);
    u32::from_le_bytes([r[AT], r[AT + 1], r[AT + 2], r[AT + 3]])
}

/// A record's flags (little endian).
pub(super) fn record_flags(r: &[u8]) -> u32 {
    const AT: usize = core::mem::offset_of!(shared_types::CommandSample, flags);
    u32::from_le_bytes([r[AT], r[AT + 1], r[AT + 2], r[AT + 3]])
}

/// Starts `robot-process --config JSON` in its own process group and hands
/// it `key` over its stdin. The robot process then moves to a session of
/// its own (`robot_process::process::own_session`), so that it is
/// scheduled on its own where the kernel groups a session's processes.
fn spawn(exe: &std::path::Path, json: &str, netns: Option<&str>) -> Result<Child, RunError> {
    // Its own process group: a terminal's Ctrl-C reaches the sim only, and
    // the sim stops the robot processes in order. Its key goes down stdin
    // once it has said (on stdout) that it is non-dumpable: before that,
    // another process of the user could open /proc/PID/fd/0 and read it.
    let mut c = match netns {
        // ip execs the program: the child is the robot process itself
        Some(ns) => {
            let mut c = std::process::Command::new("ip");
            c.args(["netns", "exec", ns]).arg(exe);
            c
        }
        None => std::process::Command::new(exe),
    };
    c.arg("--config")
        .arg(json)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .process_group(0)
        .spawn()
        .map_err(|e| RunError(format!("cannot start {}: {e}", exe.display())))
}

/// Hands `key` to a child that has written `ready` on its stdout (checked
/// without blocking). Returns whether the key went.
fn hand_key(child: &mut Child, key: &Key) -> Result<bool, RunError> {
    use rustix::event::{poll, PollFd, PollFlags, Timespec};
    use std::io::Read;
    let Some(out) = child.stdout.as_mut() else {
        return Ok(false);
    };
    let zero = Timespec { tv_sec: 0, tv_nsec: 0 };
    let mut fds = [PollFd::new(&*out, PollFlags::IN)];
    if poll(&mut fds, Some(&zero)).unwrap_or(0) == 0 {
        return Ok(false);
    }
    let mut line = [0u8; 16];
    let k = out.read(&mut line).unwrap_or(0);
    if !line[..k].starts_with(b"ready") {
        // exited before it was ready; reaping will tell
        return Ok(false);
    }
    if let Some(mut stdin) = child.stdin.take() {
        // the pipe is private to the two processes; closed when dropped
        writeln!(stdin, "{}", key.to_hex())
            .map_err(|e| RunError(format!("cannot hand a key to robot-process: {e}")))?;
    }
    Ok(true)
}

fn signal(child: &Child, sig: rustix::process::Signal) {
    if let Some(pid) = rustix::process::Pid::from_raw(child.id() as i32) {
        let _ = rustix::process::kill_process(pid, sig);
    }
}

impl IpcSource {
    /// Creates the services, publishes the obstacles, starts ceil(N/G) robot
    /// processes and waits until every robot has said hello.
    pub fn launch(
        scn: &Scenario,
        seed: u64,
        obstacles: &[Obstacle],
        goals: &[glam::DVec3],
        opts: IpcOptions,
    ) -> Result<Self, RunError> {
        transport::quiet_logs();
        // the sim holds every robot process's key: no ptrace, no /proc/PID/mem
        if let Err(e) = robot_process::transport::auth::protect_process() {
            return Err(RunError(format!("cannot make the sim non-dumpable: {e}")));
        }
        if !opts.robot_exe.is_file() {
            return Err(RunError(format!(
                "{} not found: build both binaries with `cargo build --release` (or run with --controllers inproc)",
                opts.robot_exe.display()
            )));
        }
        let n = scn.robots;
        let g = opts.robots_per_process.max(1);
        let procs = n.div_ceil(g);
        let prefix = unique_prefix();
        let config = transport::config(&prefix).map_err(run_err)?;
        transport::remove_stale_runs();
        let remote = match &opts.remote_keys {
            Some(dir) if opts.transport == Transport::Zenoh => remote_keys(dir, n, g, &opts)?,
            Some(_) => {
                return Err(RunError(
                    "--remote-keys needs --transport zenoh (or --zenoh-listen)".into(),
                ))
            }
            None => Vec::new(),
        };
        let ports = match opts.transport {
            Transport::Iceoryx2 => Ports::open_shm(&config, &prefix, n, procs, obstacles)?,
            Transport::Zenoh => {
                let listen = match &opts.zenoh_listen {
                    Some(l) => l.clone(),
                    None => format!("tcp/127.0.0.1:{}", zenoh_link::free_loopback_port().map_err(run_err)?),
                };
                // remote processes know the run by their key files' name
                let run = remote.first().map_or(prefix.as_str(), |r| r.0.run.as_str());
                let configs = remote
                    .iter()
                    .map(|(f, _, _)| {
                        let cfg = robot_config(scn, seed, run, f.first, f.count, procs, goals);
                        serde_json::to_string(&cfg).map(|j| (f.first, j)).map_err(run_err)
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                Ports::open_zenoh(
                    run,
                    &listen,
                    opts.zenoh_config.as_deref(),
                    n,
                    procs,
                    g.min(n),
                    obstacles,
                    configs,
                )?
            }
        };
        // the tags' helper is called only once a tick is known to be all
        // in: where the answers are not counted (Zenoh), it never would be
        let helped_robots = if ports.counts_answers() { n } else { 0 };
        let mut me = IpcSource {
            flags: RobotFlags::default(),
            prefix,
            config,
            robots: n,
            group: g,
            procs: Vec::with_capacity(procs),
            json: Vec::with_capacity(procs),
            ports: Some(ports),
            seq: 0,
            // each process answers every exchange of a tick, so with K
            // rounds a tick K samples of one process may wait after a deadline
            collect: Collect::new(n, procs * (scn.law_params().extra_rounds() as usize + 1)),
            reader: Default::default(),
            // a batch for every process's sample and one more, each of the
            // run's records for its largest process
            tags: Some(super::tags::Tags::new(
                helped_robots,
                procs + 1,
                g.min(n) * record_stride(scn.runtime.law_terms, scn.law_params().uses_estimator()),
            )),
            lost: vec![false; n],
            rejoined: Vec::with_capacity(procs),
            departed: Vec::with_capacity(procs),
            hood: gyroswarm_law::grid::Neighbourhood::new(&scn.law_params()),
            last_child_check: Instant::now(),
            hist: Histograms::default(),
            missed: 0,
            last_tick: Default::default(),
            late: 0,
            unauthenticated: 0,
            robots_lost: 0,
            restarted: 0,
            rejoin_ms_max: None,
            pacer: Pacer::new(opts.rate_hz),
            ticks: 0,
            stopped: false,
            tick_begun: None,
            tick_published: Instant::now(),
            rounds_in_tick: 0,
            rounds_per_tick: scn.law_params().extra_rounds() + 1,
            in_round: false,
            unrecorded: false,
            opts,
        };
        // over Zenoh, local processes use the remote ones' run name too
        let run = remote.first().map(|r| r.0.run.clone());
        me.start_processes(scn, seed, procs, goals, remote, run.as_deref())?;
        me.wait_for_hellos()?;
        Ok(me)
    }

    /// Starts `procs` robot processes, G robots each (the last one the
    /// rest), each with its configuration and a key of its own.
    fn start_processes(
        &mut self,
        scn: &Scenario,
        seed: u64,
        procs: usize,
        goals: &[glam::DVec3],
        remote: Vec<(KeyFile, Key, PathBuf)>,
        run: Option<&str>,
    ) -> Result<(), RunError> {
        let (n, g) = (self.robots, self.group);
        let mut remote = remote.into_iter().peekable();
        for p in 0..procs {
            let first = (p * g) as u32;
            let count = g.min(n - p * g) as u32;
            if let Some((_, key, path)) = remote.next_if(|r| r.0.first == first) {
                // the user starts it on its host, with its key file
                self.json.push(String::new());
                self.procs.push(Proc {
                    first,
                    count,
                    child: None,
                    key,
                    old_key: None,
                    restarts: 0,
                    key_sent: true,
                    started: None,
                    stalled_until: None,
                    remote: Some(path),
                });
                continue;
            }
            let mut cfg = robot_config(scn, seed, run.unwrap_or(&self.prefix), first, count, procs, goals);
            cfg.zenoh = self.ports.as_ref().and_then(Ports::local_endpoint);
            cfg.zenoh_config = self.opts.zenoh_config.clone().filter(|_| cfg.zenoh.is_some());
            let json = serde_json::to_string(&cfg).map_err(run_err)?;
            let key = Key::random().map_err(run_err)?;
            let child = spawn(&self.opts.robot_exe, &json, self.opts.robot_netns.as_deref())?;
            self.json.push(json);
            self.procs.push(Proc {
                first,
                count,
                child: Some(child),
                key,
                old_key: None,
                restarts: 0,
                key_sent: false,
                started: None,
                stalled_until: None,
                remote: None,
            });
        }
        Ok(())
    }

    /// Hands each new process its key once it is ready for it.
    pub(super) fn deliver_keys(&mut self) -> Result<(), RunError> {
        for p in &mut self.procs {
            if !p.key_sent {
                if let Some(child) = &mut p.child {
                    p.key_sent = hand_key(child, &p.key)?;
                }
            }
        }
        Ok(())
    }

    /// Before tick 0: a robot process that exits is an error.
    pub(super) fn check_children(&mut self) -> Result<(), RunError> {
        for p in &mut self.procs {
            if let Some(child) = &mut p.child {
                if let Ok(Some(status)) = child.try_wait() {
                    return Err(RunError(format!(
                        "robot-process for robots {}..{} exited: {status}",
                        p.first,
                        p.first + p.count
                    )));
                }
            }
        }
        Ok(())
    }

    /// During the run: a robot process that died has its robots marked lost
    /// (they stay in the state, braked, and the others avoid them), its
    /// iceoryx2 resources removed, and — with `restart = on-failure` — a
    /// new process started for them.
    pub(super) fn reap_children(&mut self) -> Result<(), RunError> {
        // a remote process is gone when its liveliness token is
        let mut departed = std::mem::take(&mut self.departed);
        if let Some(p) = self.ports.as_mut() {
            p.departed(&mut departed);
        }
        for first in departed.drain(..) {
            // any peer can declare a token: only a remote process's counts
            let k = self.owner(first);
            let remote = self
                .procs
                .get(k)
                .is_some_and(|p| p.remote.is_some() && p.first == first);
            if remote && !self.lost[first as usize] {
                self.lose(k)?;
            }
        }
        self.departed = departed;
        for k in 0..self.procs.len() {
            let died = match &mut self.procs[k].child {
                Some(child) => matches!(child.try_wait(), Ok(Some(_))),
                None => false,
            };
            if died {
                self.lose(k)?;
            }
        }
        Ok(())
    }

    /// Process `k` is gone (reaped): its robots are lost.
    pub(super) fn lose(&mut self, k: usize) -> Result<(), RunError> {
        let p = &mut self.procs[k];
        p.child = None;
        p.stalled_until = None;
        p.started = None;
        let range = p.first as usize..(p.first + p.count) as usize;
        for l in &mut self.lost[range] {
            if !*l {
                *l = true;
                self.robots_lost += 1;
            }
        }
        transport::remove_dead_nodes(&self.config);
        if self.procs[k].remote.is_some() {
            // it may come back: its hello then rejoins it
            self.procs[k].started = Some(Instant::now());
            return Ok(());
        }
        if self.opts.restart == Restart::OnFailure && self.procs[k].restarts < MAX_RESTARTS {
            let key = Key::random().map_err(run_err)?;
            let child = spawn(&self.opts.robot_exe, &self.json[k], self.opts.robot_netns.as_deref())?;
            let p = &mut self.procs[k];
            p.old_key = Some(std::mem::replace(&mut p.key, key));
            p.child = Some(child);
            p.key_sent = false;
            p.started = Some(Instant::now());
            p.restarts += 1;
            self.restarted += 1;
        }
        Ok(())
    }

    /// The process serving robot `robot`.
    pub(super) fn owner(&self, robot: u32) -> usize {
        robot as usize / self.group
    }

    /// SIGKILLs (and reaps) the process of each robot due at `tick`; SIGSTOPs
    /// those due to stall, SIGCONTs those whose stall is over.
    pub(super) fn inject(&mut self, tick: u64) -> Result<(), RunError> {
        for i in 0..self.opts.kill.len() {
            let KillAt { robot, tick: at } = self.opts.kill[i];
            let k = self.owner(robot);
            if at == tick {
                if let Some(mut child) = self.procs[k].child.take() {
                    let _ = child.kill();
                    let _ = child.wait();
                    self.lose(k)?;
                }
            }
        }
        for i in 0..self.opts.stall.len() {
            let StallAt { robot, tick: at, ms } = self.opts.stall[i];
            let k = self.owner(robot);
            let p = &mut self.procs[k];
            if at == tick {
                if let Some(child) = &p.child {
                    signal(child, rustix::process::Signal::STOP);
                    p.stalled_until = Some(Instant::now() + Duration::from_millis(ms));
                }
            }
        }
        self.resume_stalled();
        Ok(())
    }

    pub(super) fn resume_stalled(&mut self) {
        let now = Instant::now();
        for p in &mut self.procs {
            if p.stalled_until.is_some_and(|t| now >= t) {
                p.stalled_until = None;
                if let Some(child) = &p.child {
                    signal(child, rustix::process::Signal::CONT);
                }
            }
        }
    }

    pub(super) fn wait_for_hellos(&mut self) -> Result<(), RunError> {
        let started = Instant::now();
        let mut seen = vec![false; self.robots];
        let mut left = self.robots;
        while left > 0 {
            if started.elapsed() > self.opts.startup_timeout {
                let missing: Vec<String> = self
                    .procs
                    .iter()
                    .filter(|p| !seen[p.first as usize])
                    .map(|p| {
                        let ids = format!("robots {}..{}", p.first, p.first + p.count);
                        match &p.remote {
                            Some(f) => format!("{ids} (remote, key file {})", f.display()),
                            None => ids,
                        }
                    })
                    .take(8)
                    .collect();
                return Err(RunError(format!(
                    "robot processes did not connect within {:?}: {}",
                    self.opts.startup_timeout,
                    missing.join(", ")
                )));
            }
            self.check_children()?;
            self.deliver_keys()?;
            let p = super::ports::ports(&mut self.ports)?;
            // deliver the obstacle history to subscribers that joined
            p.refresh_obstacles();
            // the count before the samples (see Doorbell)
            let count = p.answers();
            while let Some(s) = p.next_batch()? {
                let (h, records) = (s.header(), s.records());
                let Verdict::Owner(_) = authenticate(&self.procs, self.group, &h, records) else {
                    self.unauthenticated += records_in(&h, records);
                    continue;
                };
                for r in records.chunks_exact(h.stride as usize) {
                    let i = record_robot(r) as usize;
                    if record_flags(r) & CMD_HELLO == 0 {
                        continue;
                    }
                    // (read from shared memory again: `get`, not an index)
                    if seen.get(i) == Some(&false) {
                        seen[i] = true;
                        left -= 1;
                    }
                }
            }
            if left > 0 {
                p.wait_answers(count, Instant::now() + Duration::from_millis(5))?;
            }
        }
        if let Some(p) = &self.ports {
            p.refresh_state();
        }
        Ok(())
    }

    /// Ends the run: tells the robot processes to exit, waits for them
    /// (SIGKILL after 2 s), and removes what dead nodes left behind.
    pub fn shutdown(&mut self) {
        if self.stopped {
            return;
        }
        self.stopped = true;
        let Some(p) = self.ports.as_mut() else {
            return;
        };
        p.stop(self.seq + 1, self.ticks);
        let deadline = Instant::now() + Duration::from_secs(2);
        // remote processes: until their tokens go (they read the stop and
        // closed their sessions), so that the stop is sent before ours closes
        let mut remote: Vec<u32> = self
            .procs
            .iter()
            .filter(|q| q.remote.is_some() && !self.lost[q.first as usize])
            .map(|q| q.first)
            .collect();
        while !remote.is_empty() && Instant::now() < deadline {
            p.departed(&mut self.departed);
            remote.retain(|f| !self.departed.contains(f));
            std::thread::sleep(Duration::from_millis(5));
        }
        self.departed.clear();
        for p in &mut self.procs {
            let Some(child) = &mut p.child else {
                continue;
            };
            if p.stalled_until.take().is_some() {
                signal(child, rustix::process::Signal::CONT);
            }
            loop {
                match child.try_wait() {
                    Ok(Some(_)) => break,
                    Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(5)),
                    _ => {
                        let _ = child.kill();
                        let _ = child.wait();
                        break;
                    }
                }
            }
        }
        transport::remove_dead_nodes(&self.config);
        // our own ports and node, then whatever files of this run remain
        self.ports = None;
        transport::remove_run_files(&self.prefix);
    }
}

/// The key files of the remote processes in `dir`, checked against the
/// run's split of `n` robots into processes of `g` (each file one process
/// of it, all of one run) and against the process faults (a remote process
/// cannot be killed or stopped by the sim).
fn remote_keys(
    dir: &std::path::Path,
    n: usize,
    g: usize,
    opts: &IpcOptions,
) -> Result<Vec<(KeyFile, Key, PathBuf)>, RunError> {
    let all = keyfile::read_all(dir).map_err(|e| RunError(format!("--remote-keys: {e}")))?;
    if all.is_empty() {
        return Err(RunError(format!("--remote-keys: no *.key file in {}", dir.display())));
    }
    if opts.zenoh_listen.is_none() {
        return Err(RunError(
            "--remote-keys needs --zenoh-listen tcp/ADDR:PORT (an address the robot hosts can reach)".into(),
        ));
    }
    for w in all.windows(2) {
        if w[0].0.first == w[1].0.first {
            return Err(RunError(format!(
                "--remote-keys: {} and {} are both for robot {}",
                w[0].2.display(),
                w[1].2.display(),
                w[0].0.first
            )));
        }
    }
    for (f, _, path) in &all {
        let first = f.first as usize;
        let expect = if first.is_multiple_of(g) && first < n {
            g.min(n - first)
        } else {
            0
        };
        if f.count as usize != expect {
            return Err(RunError(format!(
                "--remote-keys: {} is for robots {}..{}, not one process of {n} robots in processes of {g} \
                 (write the keys with the run's --robots and --robots-per-process)",
                path.display(),
                f.first,
                f.first + f.count
            )));
        }
        if f.run != all[0].0.run {
            return Err(RunError(format!(
                "--remote-keys: {} is of run {}, {} of run {}",
                path.display(),
                f.run,
                all[0].2.display(),
                all[0].0.run
            )));
        }
    }
    let faulted = opts
        .kill
        .iter()
        .map(|k| k.robot)
        .chain(opts.stall.iter().map(|s| s.robot));
    for robot in faulted {
        if all
            .iter()
            .any(|(f, _, _)| (f.first..f.first + f.count).contains(&robot))
        {
            return Err(RunError(format!(
                "robot {robot} is served by a remote process: the sim cannot kill or stop it"
            )));
        }
    }
    Ok(all)
}

/// The configuration of the robot process serving robots `first ..
/// first + count` of `scn`'s N, one of `processes`, under iceoryx2 prefix
/// `prefix`.
pub fn robot_config(
    scn: &Scenario,
    seed: u64,
    prefix: &str,
    first: u32,
    count: u32,
    processes: usize,
    goals: &[glam::DVec3],
) -> RobotConfig {
    RobotConfig {
        prefix: prefix.to_string(),
        first,
        count,
        processes,
        robots: scn.robots,
        seed,
        avoidance: scn.avoidance,
        dynamics: scn.dynamics,
        law: scn.law,
        mass: scn.law_params().mass,
        dt: scn.dt,
        substeps: scn.substeps,
        faults: scn.faults,
        goals: goals.iter().map(|g| g.to_array()).collect(),
        terms: scn.runtime.law_terms,
        zenoh: None,
        zenoh_config: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_process::controller::codec::to_sample;
    use robot_process::controller::group::{CommandSink, Records};
    use shared_types::{RECORD_CORE, RECORD_ESTIMATOR, RECORD_FULL};

    fn proc(first: u32, count: u32, key: &Key, old_key: Option<&Key>) -> Proc {
        Proc {
            first,
            count,
            child: None,
            key: key.clone(),
            old_key: old_key.cloned(),
            restarts: 0,
            key_sent: true,
            started: None,
            stalled_until: None,
            remote: None,
        }
    }

    /// Robots `ids`' records of `stride` bytes, sealed under `key`.
    fn sample(key: &Key, ids: &[u32], stride: usize) -> (CommandHeader, Vec<u8>) {
        let mut r = Records::new(stride, ids.len());
        for &i in ids {
            r.push(to_sample(i, 5, &gyroswarm_law::Command::zero(), 0, 0, 4));
        }
        r.seal(1, Some(key));
        (*r.header(), r.records().to_vec())
    }

    /// A sample is its process's only when it holds exactly that process's
    /// robots, as records of a record's length, under its key; the key of
    /// the process it replaced makes it stale; anything else is forged,
    /// however it is shaped, and counts for its records (at least one).
    #[test]
    fn only_a_process_commands_its_own_robots() {
        let (k0, k1, old) = (Key::random().unwrap(), Key::random().unwrap(), Key::random().unwrap());
        let procs = [proc(0, 2, &k0, None), proc(2, 2, &k1, Some(&old))];
        let owner = |v: Verdict| match v {
            Verdict::Owner(k) => Some(k),
            _ => None,
        };
        for stride in [RECORD_CORE, RECORD_ESTIMATOR, RECORD_FULL] {
            let (h, r) = sample(&k1, &[3, 2], stride);
            assert_eq!(owner(authenticate(&procs, 2, &h, &r)), Some(1), "{stride}");
            let (h, r) = sample(&old, &[2, 3], stride);
            assert!(matches!(authenticate(&procs, 2, &h, &r), Verdict::Stale));
        }
        let forged = |h: &CommandHeader, r: &[u8]| matches!(authenticate(&procs, 2, h, r), Verdict::Forged);
        // another process's key, robots of two processes, too few, too many
        let (h, r) = sample(&k0, &[2, 3], RECORD_CORE);
        assert!(forged(&h, &r));
        let (h, r) = sample(&k1, &[1, 2], RECORD_CORE);
        assert!(forged(&h, &r));
        let (h, r) = sample(&k1, &[2], RECORD_CORE);
        assert!(forged(&h, &r));
        let (h, r) = sample(&k1, &[2, 3, 3], RECORD_CORE);
        assert!(forged(&h, &r));
        // a robot past the swarm
        let (h, r) = sample(&k1, &[9, 2], RECORD_CORE);
        assert!(forged(&h, &r));
        // headers that do not match their payload, or no record length
        let (h, r) = sample(&k1, &[2, 3], RECORD_CORE);
        for bad in [
            CommandHeader { count: 3, ..h },
            CommandHeader { count: 0, ..h },
            CommandHeader { stride: 0, ..h },
            CommandHeader {
                stride: 64,
                count: 3,
                ..h
            },
            CommandHeader {
                stride: RECORD_ESTIMATOR as u32,
                count: 1,
                ..h
            },
            CommandHeader {
                count: u32::MAX,
                stride: u32::MAX,
                ..h
            },
        ] {
            assert!(forged(&bad, &r), "{bad:?}");
        }
        assert!(forged(&CommandHeader::default(), &[]));
        assert_eq!(records_in(&h, &r), 2);
        assert_eq!(records_in(&CommandHeader { stride: 0, ..h }, &r), 2, "counted as cores");
        assert_eq!(
            records_in(&CommandHeader::default(), &[]),
            1,
            "an empty sample counts as one"
        );
        assert_eq!(
            records_in(&CommandHeader { count: u32::MAX, ..h }, &r),
            2,
            "not the header's count"
        );
    }
}
