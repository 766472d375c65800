//! `uds`: what a user would write without shared memory — the state
//! serialized (postcard, a compact serde binary format) and written to every
//! robot process over a Unix domain socket, the commands serialized back
//! the same way. The robot side runs the same controllers as `gyroswarm`
//! (`robot_process::controller::group::RobotGroup`), the sim side the same simulation;
//! only the transport differs.

use anyhow::{anyhow, Context, Result};
use gyroswarm_law::Command;
use robot_process::controller::group::RobotGroup;
use robot_process::process::RobotConfig;
use rustix::event::{poll, PollFd, PollFlags, Timespec};
use shared_types::{CommandSample, Obstacle, RobotSample, StateHeader};
use sim_process::observe::latency::{DeadlineReport, Histograms, IpcReport};
use sim_process::sources::ipc::collect::{Collect, Offer};
use sim_process::sources::ipc::Pacer;
use sim_process::sources::{CommandSource, ControlInput, RunError};
use std::io::{ErrorKind, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitCode, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

fn write_frame(s: &mut UnixStream, body: &[u8]) -> std::io::Result<()> {
    s.write_all(&(body.len() as u32).to_le_bytes())?;
    s.write_all(body)
}

fn read_frame(s: &mut UnixStream, buf: &mut Vec<u8>) -> std::io::Result<bool> {
    let mut len = [0u8; 4];
    match s.read_exact(&mut len) {
        Ok(()) => {}
        Err(e) if e.kind() == ErrorKind::UnexpectedEof => return Ok(false),
        Err(e) => return Err(e),
    }
    buf.resize(u32::from_le_bytes(len) as usize, 0);
    s.read_exact(buf)?;
    Ok(true)
}

/// One robot process's socket, with what has arrived of its next frames.
struct Peer {
    stream: UnixStream,
    first: u32,
    count: u32,
    inbox: Vec<u8>,
}

/// The sim side: a [`CommandSource`] over Unix domain sockets.
pub struct UdsSource {
    peers: Vec<Peer>,
    children: Vec<Child>,
    path: PathBuf,
    pacer: Pacer,
    hist: Histograms,
    collect: Collect,
    frame: Vec<u8>,
    chunk: Vec<u8>,
    peer_got: Vec<u32>,
    processes: usize,
    seq: u64,
    missed: u64,
    ticks: u64,
}

static N: AtomicU64 = AtomicU64::new(0);

impl UdsSource {
    /// Starts ceil(N/G) `exe --uds-child` processes and hands each its robots
    /// and the obstacle table.
    pub fn launch(cfgs: Vec<RobotConfig>, obstacles: &[Obstacle], rate_hz: f64, exe: &Path) -> Result<Self> {
        let path = std::env::temp_dir().join(format!(
            "gyroswarm-uds-{}-{}.sock",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_file(&path);
        let listener = UnixListener::bind(&path).with_context(|| format!("bind {}", path.display()))?;
        listener.set_nonblocking(true)?;
        let robots = cfgs.first().map_or(0, |c| c.robots);
        let mut me = UdsSource {
            peers: Vec::new(),
            children: Vec::new(),
            path: path.clone(),
            pacer: Pacer::new(rate_hz),
            hist: Histograms::default(),
            collect: Collect::new(robots, cfgs.len()),
            frame: Vec::new(),
            chunk: vec![0; 1 << 16],
            peer_got: vec![0; cfgs.len()],
            processes: cfgs.len(),
            seq: 0,
            missed: 0,
            ticks: 0,
        };
        for c in &cfgs {
            me.children.push(
                std::process::Command::new(exe)
                    .arg("--uds-child")
                    .arg(&path)
                    .arg(serde_json::to_string(c)?)
                    .stdin(Stdio::null())
                    .process_group(0)
                    .spawn()
                    .context("start a uds child")?,
            );
        }
        let started = Instant::now();
        let obstacle_frame = postcard::to_stdvec(obstacles)?;
        let mut hello = Vec::new();
        while me.peers.len() < cfgs.len() {
            if started.elapsed() > Duration::from_secs(30) {
                return Err(anyhow!("uds children did not connect within 30 s"));
            }
            match listener.accept() {
                Ok((mut stream, _)) => {
                    stream.set_nonblocking(false)?;
                    if !read_frame(&mut stream, &mut hello)? {
                        return Err(anyhow!("a uds child hung up before its hello"));
                    }
                    let first: u32 = postcard::from_bytes(&hello)?;
                    let count = cfgs.iter().find(|c| c.first == first).map_or(0, |c| c.count);
                    write_frame(&mut stream, &obstacle_frame)?;
                    me.peers.push(Peer {
                        stream,
                        first,
                        count,
                        inbox: Vec::new(),
                    });
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => std::thread::sleep(Duration::from_millis(1)),
                Err(e) => return Err(e.into()),
            }
        }
        Ok(me)
    }

    fn shutdown(&mut self) {
        // closing the sockets ends the children
        self.peers.clear();
        let until = Instant::now() + Duration::from_secs(2);
        for c in &mut self.children {
            while c.try_wait().ok().flatten().is_none() && Instant::now() < until {
                std::thread::sleep(Duration::from_millis(5));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
        self.children.clear();
        let _ = std::fs::remove_file(&self.path);
    }
}

impl CommandSource for UdsSource {
    fn commands(&mut self, input: &ControlInput, out: &mut [Command], got: &mut [bool]) -> Result<(), RunError> {
        let e = |x: &dyn std::fmt::Display| RunError(format!("uds: {x}"));
        self.pacer.pace();
        let period = self.pacer.period_ns();
        self.seq += 1;
        let seq = self.seq;
        let n = input.samples.len();
        let write_ns = robot_process::transport::monotonic_ns();
        let header = input.header(seq, write_ns);
        // a serialized copy of the state, the same bytes to every process
        self.frame.clear();
        self.frame.extend_from_slice(&[0; 4]);
        let body = postcard::to_extend(&(header, input.samples), std::mem::take(&mut self.frame)).map_err(|x| e(&x))?;
        self.frame = body;
        let len = (self.frame.len() - 4) as u32;
        self.frame[..4].copy_from_slice(&len.to_le_bytes());
        // the deadline runs from the state's publication, as for the other
        // transports: the writes are this transport's wake-ups
        self.collect.begin(
            seq,
            true,
            write_ns,
            Instant::now(),
            robot_process::transport::monotonic_ns(),
            Duration::from_nanos(period),
        );
        let deadline = self.collect.deadline();
        for p in &mut self.peers {
            p.stream.write_all(&self.frame).map_err(|x| e(&x))?;
        }
        self.peer_got.iter_mut().for_each(|g| *g = 0);
        loop {
            // wait on every socket still owing answers at once, with an
            // hrtimer timeout (a socket receive timeout would be rounded up
            // to the kernel's tick); at the deadline one last look
            let now = Instant::now();
            let left = deadline.saturating_duration_since(now);
            let owing: Vec<usize> = (0..self.peers.len())
                .filter(|&pi| self.peer_got[pi] < self.peers[pi].count)
                .collect();
            let mut fds: Vec<PollFd> = owing
                .iter()
                .map(|&pi| PollFd::new(&self.peers[pi].stream, PollFlags::IN))
                .collect();
            let ts = Timespec {
                tv_sec: left.as_secs() as _,
                tv_nsec: left.subsec_nanos() as _,
            };
            match poll(&mut fds, Some(&ts)) {
                Ok(_) => {}
                Err(x) if x == rustix::io::Errno::INTR => {}
                Err(x) => return Err(e(&x)),
            }
            let ready: Vec<usize> = owing
                .iter()
                .zip(&fds)
                .filter(|(_, f)| !f.revents().is_empty())
                .map(|(&pi, _)| pi)
                .collect();
            drop(fds);
            for pi in ready {
                let p = &mut self.peers[pi];
                match p.stream.read(&mut self.chunk) {
                    Ok(0) => return Err(e(&format!("robot process for {}.. hung up", p.first))),
                    Ok(k) => p.inbox.extend_from_slice(&self.chunk[..k]),
                    Err(x) if matches!(x.kind(), ErrorKind::WouldBlock | ErrorKind::Interrupted) => {}
                    Err(x) => return Err(e(&x)),
                }
                // whole frames; an old tick's late answer is dropped
                while p.inbox.len() >= 4 {
                    let len = u32::from_le_bytes([p.inbox[0], p.inbox[1], p.inbox[2], p.inbox[3]]) as usize;
                    if p.inbox.len() < 4 + len {
                        break;
                    }
                    let cmds: Vec<CommandSample> = postcard::from_bytes(&p.inbox[4..4 + len]).map_err(|x| e(&x))?;
                    p.inbox.drain(..4 + len);
                    for c in &cmds {
                        // the sim's rules: sent within the deadline, first answer
                        let late = self.collect.sent_late(c.sent_ns);
                        if self.collect.offer(c, late, false, out, got, &mut self.hist) == Offer::Taken {
                            self.peer_got[pi] += 1;
                        }
                    }
                }
            }
            if self.collect.answers() >= n || left.is_zero() {
                break;
            }
        }
        let _ = self
            .hist
            .round_trip
            .record_correct(self.collect.round_trip_ns(n), period);
        self.missed += (n - self.collect.answers()) as u64;
        self.ticks += 1;
        Ok(())
    }

    fn finish(&mut self) -> Option<IpcReport> {
        self.shutdown();
        let n = self.collect.answered().len() as u64;
        Some(IpcReport {
            clock: "realtime".into(),
            processes: self.processes,
            deadline: DeadlineReport {
                period_us: self.pacer.period_ns() as f64 / 1e3,
                deadline_us: self.pacer.period_ns() as f64 / 1e3,
                missed: self.missed,
                missed_ratio: self.missed as f64 / (self.ticks * n).max(1) as f64,
                skipped_periods: self.pacer.skipped,
                late_commands: 0,
            },
            histograms: self.hist.clone(),
            robots_lost: 0,
            robots_restarted: 0,
            unauthenticated: 0,
            rejoin_ms_max: None,
        })
    }
}

impl Drop for UdsSource {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// `latency-bench --uds-child PATH JSON`: serves its robots over the socket.
pub fn child(path: &str, json: &str) -> ExitCode {
    match child_loop(path, json) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("latency-bench uds child: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn child_loop(path: &str, json: &str) -> Result<()> {
    robot_process::transport::quiet_logs();
    let cfg: RobotConfig = serde_json::from_str(json)?;
    let mut s = UnixStream::connect(path).with_context(|| format!("connect {path}"))?;
    write_frame(&mut s, &postcard::to_stdvec(&cfg.first)?)?;
    let mut buf = Vec::new();
    if !read_frame(&mut s, &mut buf)? {
        return Ok(());
    }
    let obstacles: Vec<Obstacle> = postcard::from_bytes(&buf)?;
    let mut group = RobotGroup::new(cfg.group(), obstacles, None);
    let mut out = Vec::with_capacity(cfg.count as usize);
    let mut reply = Vec::new();
    loop {
        if !read_frame(&mut s, &mut buf)? {
            return Ok(());
        }
        let rx = robot_process::transport::monotonic_ns();
        let (h, robots): (StateHeader, Vec<RobotSample>) = postcard::from_bytes(&buf)?;
        group.serve(&h, &robots, rx.saturating_sub(h.write_ns), &mut out);
        reply.clear();
        reply.extend_from_slice(&[0; 4]);
        reply = postcard::to_extend(&out, std::mem::take(&mut reply))?;
        let len = (reply.len() - 4) as u32;
        reply[..4].copy_from_slice(&len.to_le_bytes());
        s.write_all(&reply)?;
    }
}
