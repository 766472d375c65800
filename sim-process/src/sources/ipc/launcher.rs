//! The launcher: starts the robot processes (one per G robots, each with
//! its own command key handed over its stdin once it is non-dumpable),
//! injects the process faults (kill, stall), notices deaths, restarts
//! processes, and shuts the run down.

use super::collect::Collect;
use super::pacer::Pacer;
use super::{gone, run_err, unreachable_sample, IpcOptions, IpcSource, Ports};
use crate::config::scenario::Scenario;
use crate::config::{KillAt, Restart, StallAt};
use crate::observe::latency::Histograms;
use crate::sources::{RobotFlags, RunError};
use iceoryx2::port::update_connections::UpdateConnections;
use robot_process::process::RobotConfig;
use robot_process::transport::auth::Key;
use robot_process::transport::{self, err, Doorbell, Limits, Services};
use shared_types::{Obstacle, StateHeader, CMD_HELLO, STATE_STOP};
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
}

/// Whose a command sample is.
pub(super) enum Verdict {
    /// Process k's, under its key.
    Owner(usize),
    /// Under the key of the process that process k replaced: its last words.
    Stale,
    /// Anyone else's.
    Forged,
}

/// Only the process launched for robot i commands robot i: one sample, one
/// process's robots, all of them (anything else is rejected before its tag
/// is hashed), and that process's tag.
pub(super) fn authenticate(
    procs: &[Proc],
    group: usize,
    mac_buf: &mut Vec<u8>,
    cmds: &[shared_types::CommandSample],
) -> Verdict {
    let Some(k) = cmds.first().map(|c| c.robot as usize / group) else {
        return Verdict::Forged;
    };
    let Some(p) = procs.get(k) else {
        return Verdict::Forged;
    };
    let range = p.first..p.first + p.count;
    if cmds.len() != p.count as usize || !cmds.iter().all(|c| range.contains(&c.robot)) {
        return Verdict::Forged;
    }
    if p.key.verify_all(cmds, mac_buf) {
        Verdict::Owner(k)
    } else if p.old_key.as_ref().is_some_and(|o| o.verify_all(cmds, mac_buf)) {
        Verdict::Stale
    } else {
        Verdict::Forged
    }
}

/// Starts `robot-process --config JSON` in its own process group and hands
/// it `key` over its stdin.
fn spawn(exe: &std::path::Path, json: &str) -> Result<Child, RunError> {
    // Its own process group: a terminal's Ctrl-C reaches the sim only, and
    // the sim stops the robot processes in order. Its key goes down stdin
    // once it has said (on stdout) that it is non-dumpable: before that,
    // another process of the user could open /proc/PID/fd/0 and read it.
    std::process::Command::new(exe)
        .arg("--config")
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
        let ports = Ports::open(&config, &prefix, n, procs, obstacles)?;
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
            collect: Collect::new(n, procs),
            lost: vec![false; n],
            mac_buf: Vec::with_capacity(256 * g),
            rejoined: Vec::with_capacity(procs),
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
            opts,
        };
        me.start_processes(scn, seed, procs, goals)?;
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
    ) -> Result<(), RunError> {
        let (n, g) = (self.robots, self.group);
        for p in 0..procs {
            let first = (p * g) as u32;
            let count = g.min(n - p * g) as u32;
            let cfg = robot_config(scn, seed, &self.prefix, first, count, procs, goals);
            let json = serde_json::to_string(&cfg).map_err(run_err)?;
            let key = Key::random().map_err(run_err)?;
            let child = spawn(&self.opts.robot_exe, &json)?;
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
        if self.opts.restart == Restart::OnFailure && self.procs[k].restarts < MAX_RESTARTS {
            let key = Key::random().map_err(run_err)?;
            let child = spawn(&self.opts.robot_exe, &self.json[k])?;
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
                let missing: Vec<usize> = seen.iter().enumerate().filter(|s| !*s.1).map(|s| s.0).take(8).collect();
                return Err(RunError(format!(
                    "robot processes did not connect within {:?} (robots {missing:?}… missing)",
                    self.opts.startup_timeout
                )));
            }
            self.check_children()?;
            self.deliver_keys()?;
            let p = self.ports.as_ref().ok_or_else(gone)?;
            // deliver the obstacle history to subscribers that joined
            let _ = p.obstacle_pub.update_connections();
            // the count before the samples (see Doorbell)
            let count = p.bell.answers();
            while let Some(s) = p.cmd_sub.receive().map_err(|e| run_err(err::<_>("receive hello")(e)))? {
                let cmds = s.payload();
                let Verdict::Owner(_) = authenticate(&self.procs, self.group, &mut self.mac_buf, cmds) else {
                    self.unauthenticated += cmds.len() as u64;
                    continue;
                };
                for c in cmds {
                    let i = c.robot as usize;
                    if c.flags & CMD_HELLO == 0 {
                        continue;
                    }
                    if !seen[i] {
                        seen[i] = true;
                        left -= 1;
                    }
                }
            }
            if left > 0 {
                p.bell.wait_answers(count, Instant::now() + Duration::from_millis(5));
            }
        }
        if let Some(p) = &self.ports {
            let _ = p.state_pub.update_connections();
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
        let Some(p) = self.ports.as_ref() else {
            return;
        };
        if let Ok(s) = p.state_pub.loan_slice_uninit(0) {
            let mut s = s;
            *s.user_header_mut() = StateHeader {
                seq: self.seq + 1,
                tick: self.ticks,
                sim_time: 0.0,
                write_ns: transport::monotonic_ns(),
                globals: shared_types::SwarmGlobals {
                    lambda2: 0.0,
                    potential: 0.0,
                },
                robots: 0,
                flags: STATE_STOP,
            };
            let s = s.write_from_fn(|_| unreachable_sample());
            let _ = s.send();
            p.bell.ring_state();
        }
        let deadline = Instant::now() + Duration::from_secs(2);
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

impl Ports {
    /// The sim's node, services and ports for `n` robots in `procs`
    /// processes, with the static obstacles published once (the service
    /// keeps them as history for late joiners).
    fn open(
        config: &iceoryx2::config::Config,
        prefix: &str,
        n: usize,
        procs: usize,
        obstacles: &[Obstacle],
    ) -> Result<Self, RunError> {
        let node = transport::node(config, "sim").map_err(run_err)?;
        let limits = Limits {
            processes: procs,
            robots: n,
        };
        let services = Services::open_or_create(&node, limits, true).map_err(run_err)?;
        let state_pub = services.state_publisher(n).map_err(run_err)?;
        let index_pub = if n > gyroswarm_law::grid::SMALL_SWARM {
            Some(services.index_publisher(n).map_err(run_err)?)
        } else {
            None
        };
        let obstacle_pub = services
            .obstacles
            .publisher_builder()
            .initial_max_slice_len(obstacles.len().max(1))
            .create()
            .map_err(|e| run_err(err::<_>("obstacle publisher")(e)))?;
        let cmd_sub = services
            .commands
            .subscriber_builder()
            .create()
            .map_err(|e| run_err(err::<_>("command subscriber")(e)))?;
        let bell = Doorbell::create(prefix).map_err(run_err)?;
        let s = obstacle_pub
            .loan_slice_uninit(obstacles.len())
            .map_err(|e| run_err(err::<_>("loan obstacles")(e)))?;
        let s = s.write_from_slice(obstacles);
        s.send().map_err(|e| run_err(err::<_>("send obstacles")(e)))?;
        Ok(Ports {
            state_pub,
            index_pub,
            obstacle_pub,
            cmd_sub,
            bell,
            _services: services,
            _node: node,
        })
    }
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
    }
}
