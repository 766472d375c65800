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
use sim_process::sources::ipc::collect::{Collect, Offer, Published};
use sim_process::sources::ipc::Pacer;
use sim_process::sources::{CommandSource, ControlInput, RunError};
use std::io::{ErrorKind, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitCode, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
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

/// One robot process's socket (non-blocking), with what has arrived of its
/// next frames and what is still to be written of the state frame it was
/// last sent.
struct Peer {
    stream: UnixStream,
    first: u32,
    inbox: Vec<u8>,
    /// The state frame being written and how much of it has been.
    outbox: Option<(Arc<Vec<u8>>, usize)>,
}

impl Peer {
    /// Writes what the socket takes of the pending frame; true when done.
    fn write_some(&mut self) -> std::io::Result<bool> {
        let Some((frame, at)) = &mut self.outbox else {
            return Ok(true);
        };
        while *at < frame.len() {
            match self.stream.write(&frame[*at..]) {
                Ok(0) => return Err(std::io::Error::from(ErrorKind::WriteZero)),
                Ok(k) => *at += k,
                Err(x) if x.kind() == ErrorKind::WouldBlock => return Ok(false),
                Err(x) if x.kind() == ErrorKind::Interrupted => {}
                Err(x) => return Err(x),
            }
        }
        self.outbox = None;
        Ok(true)
    }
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
    /// The last state frame, shared by the peers still writing it.
    sent: Arc<Vec<u8>>,
    chunk: Vec<u8>,
    processes: usize,
    seq: u64,
    missed: u64,
    ticks: u64,
}

static N: AtomicU64 = AtomicU64::new(0);

impl UdsSource {
    /// Starts ceil(N/G) `exe --uds-child` processes (`--uds-bare-child`
    /// when `bare`: a zero command per robot, no law) and hands each its
    /// robots and the obstacle table.
    pub fn launch(
        cfgs: Vec<RobotConfig>,
        obstacles: &[Obstacle],
        rate_hz: f64,
        exe: &Path,
        bare: bool,
    ) -> Result<Self> {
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
            sent: Arc::new(Vec::new()),
            chunk: vec![0; 1 << 16],
            processes: cfgs.len(),
            seq: 0,
            missed: 0,
            ticks: 0,
        };
        for c in &cfgs {
            me.children.push(
                std::process::Command::new(exe)
                    .arg(if bare { "--uds-bare-child" } else { "--uds-child" })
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
                    write_frame(&mut stream, &obstacle_frame)?;
                    // from here on the sim never blocks on a child: it writes
                    // what a socket takes and reads whatever has arrived
                    stream.set_nonblocking(true)?;
                    me.peers.push(Peer {
                        stream,
                        first,
                        inbox: Vec::new(),
                        outbox: None,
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
        // the last frame's buffer, once no peer is still writing it
        if let Some(v) = Arc::get_mut(&mut self.sent) {
            self.frame = std::mem::take(v);
        }
        self.frame.clear();
        self.frame.extend_from_slice(&[0; 4]);
        let body = postcard::to_extend(&(header, input.samples), std::mem::take(&mut self.frame)).map_err(|x| e(&x))?;
        self.frame = body;
        let len = (self.frame.len() - 4) as u32;
        self.frame[..4].copy_from_slice(&len.to_le_bytes());
        // the deadline runs from the state's publication, as for the other
        // transports: the writes are this transport's wake-ups
        let written_ns = robot_process::transport::monotonic_ns();
        self.collect.begin(
            seq,
            true,
            &Published {
                write_ns,
                written_ns,
                at: Instant::now(),
                at_ns: robot_process::transport::monotonic_ns(),
            },
            Duration::from_nanos(period),
        );
        let deadline = self.collect.deadline();
        // every process gets this state, unless it is still being written
        // the last one: then its robots miss this tick, as over a link
        // that cannot keep up (a blocking write here would wait for a child
        // that is itself blocked writing answers nobody reads: a deadlock)
        self.sent = Arc::new(std::mem::take(&mut self.frame));
        for p in &mut self.peers {
            if p.outbox.is_none() {
                p.outbox = Some((self.sent.clone(), 0));
            }
            p.write_some().map_err(|x| e(&x))?;
        }
        loop {
            // wait on every socket at once — to read (answers owed, and late
            // ones to drain so that no child blocks on a full socket) and,
            // where a state is still being written, to write — with an
            // hrtimer timeout (a socket receive timeout would be rounded up
            // to the kernel's tick); at the deadline one last look
            let now = Instant::now();
            let left = deadline.saturating_duration_since(now);
            let mut fds: Vec<PollFd> = self
                .peers
                .iter()
                .map(|p| {
                    let out = if p.outbox.is_some() {
                        PollFlags::OUT
                    } else {
                        PollFlags::empty()
                    };
                    PollFd::new(&p.stream, PollFlags::IN | out)
                })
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
            let ready: Vec<(usize, PollFlags)> = fds
                .iter()
                .enumerate()
                .filter(|(_, f)| !f.revents().is_empty())
                .map(|(pi, f)| (pi, f.revents()))
                .collect();
            drop(fds);
            for (pi, revents) in ready {
                let p = &mut self.peers[pi];
                if revents.contains(PollFlags::OUT) {
                    p.write_some().map_err(|x| e(&x))?;
                }
                if !revents.intersects(PollFlags::IN | PollFlags::HUP | PollFlags::ERR) {
                    continue;
                }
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
                        let _: Offer = self.collect.offer(c, late, false, out, got, true);
                    }
                    self.collect.end_sample();
                }
            }
            if self.collect.answers() >= n || left.is_zero() {
                break;
            }
        }
        // the round trip first (on a tick with a miss it ends now), then
        // the tick's records, outside it, as in the sim
        let _ = self
            .hist
            .round_trip
            .record_correct(self.collect.round_trip_ns(n), period);
        self.collect.record_tick(&mut self.hist);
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
                pacer_spin_us: self.pacer.mean_spin_us(self.ticks),
                late_commands: 0,
            },
            histograms: self.hist.clone(),
            robots_lost: 0,
            robots_restarted: 0,
            unauthenticated: 0,
            rejoin_ms_max: None,
            tag_samples_helped: None,
        })
    }
}

impl Drop for UdsSource {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// `latency-bench --uds-child PATH JSON`: serves its robots over the socket
/// (`bare`: `--uds-bare-child`, a zero command per robot, no law).
pub fn child(path: &str, json: &str, bare: bool) -> ExitCode {
    match child_loop(path, json, bare) {
        // the sim has gone (it closes the sockets when the run ends, maybe
        // while an answer is on its way): the end, not an error
        Err(e) if peer_gone(&e) => ExitCode::SUCCESS,
        r => crate::bare::exit("uds child", r),
    }
}

/// Whether `e` says the other end of the socket is closed.
fn peer_gone(e: &anyhow::Error) -> bool {
    e.chain().filter_map(|c| c.downcast_ref::<std::io::Error>()).any(|io| {
        matches!(
            io.kind(),
            ErrorKind::BrokenPipe | ErrorKind::ConnectionReset | ErrorKind::UnexpectedEof
        )
    })
}

fn child_loop(path: &str, json: &str, bare: bool) -> Result<()> {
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
        if bare {
            // the transport alone: what `bare` answers, over this socket
            let sent_ns = robot_process::transport::monotonic_ns();
            out.clear();
            out.extend((cfg.first..cfg.first + cfg.count).map(|id| {
                let mut c = robot_process::controller::codec::to_sample(
                    id,
                    h.seq,
                    &Command::zero(),
                    0,
                    rx.saturating_sub(h.write_ns),
                    h.tick,
                );
                c.sent_ns = sent_ns;
                c
            }));
        } else {
            group.serve(&h, &robots, rx.saturating_sub(h.write_ns), &mut out);
        }
        reply.clear();
        reply.extend_from_slice(&[0; 4]);
        reply = postcard::to_extend(&out, std::mem::take(&mut reply))?;
        let len = (reply.len() - 4) as u32;
        reply[..4].copy_from_slice(&len.to_le_bytes());
        s.write_all(&reply)?;
    }
}

/// `bare-uds`: `bare`'s fan-out/fan-in over these sockets — the state (N
/// fixed robots) serialized to every process, a zero command per robot
/// back — with no simulation and no law: the copying transport's floor,
/// beside `bare`, the zero-copy one's.
pub fn run_bare(cfgs: Vec<RobotConfig>, rate_hz: f64, ticks: u64, exe: &Path) -> Result<IpcReport> {
    let n = cfgs.first().map_or(0, |c| c.robots);
    let mut src = UdsSource::launch(cfgs, &[], rate_hz, exe, true)?;
    let samples = crate::bare::fixed_robots(n);
    let mut out = vec![Command::zero(); n];
    let mut got = vec![false; n];
    for k in 0..ticks {
        let input = ControlInput {
            tick: k,
            t: k as f64 / rate_hz,
            globals: Default::default(),
            samples: &samples,
            states: &[],
            obstacles: &[],
            round: false,
        };
        got.fill(false);
        src.commands(&input, &mut out, &mut got).map_err(|e| anyhow!("{e}"))?;
    }
    src.finish().ok_or_else(|| anyhow!("bare-uds: no report"))
}
