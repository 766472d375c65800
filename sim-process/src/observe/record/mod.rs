//! Recording a run for a viewer (docs/recording.md): an MCAP file
//! (`--record FILE.mcap`, zstd chunks) and a live Foxglove WebSocket view
//! (`--live [ADDR:PORT]`), from one writer thread.
//!
//! The control thread's share is a copy: [`Recorder::tick`] takes a frame
//! from a pool (the last one returned: it is in cache), copies the tick into it and hands it over; when the writer
//! has fallen so far behind that no frame is free, a real-time run leaves
//! the tick out of the recording and counts it (`dropped_frames`), so the
//! loop never waits; a run without a deadline (in process, lockstep) waits
//! for a frame instead and loses nothing.
//! The writer thread encodes and writes under SCHED_IDLE (even when the sim
//! runs under SCHED_FIFO), so it only takes the time the loop leaves, and
//! it polls the queue every [`POLL`] instead of being woken per tick.

pub mod frame;
pub mod messages;

use crate::observe::{Sink, TickView};
use foxglove::messages::SceneUpdate;
use foxglove::{Channel, Context, McapCompression, McapWriteOptions, PartialMetadata};
use frame::Frame;
use messages::{Latency, Robots, Swarm};
use robot_process::transport::monotonic_ns;
use serde::Serialize;
use shared_types::Obstacle;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Frames in flight between the control thread and the writer: as many as
/// [`POOL_BYTES`] holds, at least [`POOL_MIN`], at most [`POOL_MAX`] (4 s at
/// 1 kHz: a writer further behind than that loses ticks).
pub const POOL_MIN: usize = 64;
/// See [`POOL_MIN`].
pub const POOL_MAX: usize = 4096;
/// Memory the frame pool may take, bytes.
pub const POOL_BYTES: usize = 64 << 20;
/// How long the writer sleeps between looks at the queue. It never blocks
/// on it: a blocked receiver would make every hand-over a wake-up system
/// call on the control thread.
pub const POLL: Duration = Duration::from_millis(10);
/// Messages queued per live viewer before its oldest are dropped.
pub const LIVE_BACKLOG: usize = 64;
/// zstd level of the chunks: 1, the fastest (measured in docs/recording.md).
pub const ZSTD_LEVEL: u32 = 1;
/// Uncompressed bytes per MCAP chunk: what a crash can lose at most.
pub const CHUNK_BYTES: u64 = 1 << 20;

/// Where a run is recorded to, and what the recording needs of its world.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// The MCAP file (None: live view only).
    pub path: Option<PathBuf>,
    /// Serve the live view on this host and port (port 0: any free port).
    pub live: Option<(String, u16)>,
    /// Record every K-th tick (1: all).
    pub every: u64,
    /// Wait for the writer rather than leave a tick out: for runs without a
    /// deadline (in process, lockstep), where waiting costs only wall time.
    pub lossless: bool,
    /// The control period of a real-time run: the writer then works only
    /// in each tick's quiet window, after its commands are in and before
    /// the next state goes out (None: whenever it can).
    pub period: Option<Duration>,
    /// N.
    pub robots: usize,
    /// r, m (the spheres' size).
    pub robot_radius: f64,
    /// The static obstacles (written once).
    pub obstacles: Vec<Obstacle>,
    /// Written into the file's metadata record `gyroswarm` (scenario, seed, …).
    pub metadata: BTreeMap<String, String>,
    /// Frames in the pool (0: by [`POOL_BYTES`]).
    pub pool_frames: usize,
}

/// What a recording did (`recording` in summary.json).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RecordReport {
    /// The MCAP file.
    pub path: Option<String>,
    /// Its size, bytes.
    pub bytes: Option<u64>,
    /// Ticks handed to the writer (written, unless `error` says otherwise).
    pub frames: u64,
    /// Ticks left out because the writer was behind (never waited for).
    pub dropped_frames: u64,
    /// Time the writer thread spent encoding and writing, s (wall).
    pub writer_busy_s: f64,
    /// CPU time of the writer thread (encoding, compression, writing), s.
    pub writer_cpu_s: f64,
    /// Time to close the file (last chunk, summary section), s.
    pub close_s: f64,
    /// Most live viewers connected at once.
    pub live_clients_max: usize,
    /// Why the file is incomplete, if it is (the run's other outputs are
    /// written all the same, and the run exits 1).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// A recording could not be started or finished.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct RecordError(pub String);

/// The recorder: a [`Sink`] whose ticks go to the writer thread.
pub struct Recorder {
    pool: Arc<Pool>,
    full: Option<SyncSender<Frame>>,
    thread: Option<JoinHandle<Result<RecordReport, RecordError>>>,
    every: u64,
    lossless: bool,
    quiet: Option<(Arc<Quiet>, u64)>,
    frames: u64,
    dropped: u64,
    live_port: Option<u16>,
}

fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// Simulated time t, s, as the nanoseconds of a log time.
pub fn sim_ns(t: f64) -> u64 {
    (t * 1e9).round().max(0.0) as u64
}

impl Recorder {
    /// Creates the file and/or binds the live view, then returns: an error
    /// here (a path that cannot be created, a port in use) comes before
    /// the first tick.
    pub fn start(opts: RecordOptions) -> Result<Recorder, RecordError> {
        let frame_bytes = std::mem::size_of::<Frame>() + std::mem::size_of::<frame::RobotFrame>() * opts.robots;
        let pool = match opts.pool_frames {
            0 => (POOL_BYTES / frame_bytes).clamp(POOL_MIN, POOL_MAX),
            k => k,
        };
        let (full, full_rx) = sync_channel(pool);
        let pool = Arc::new(Pool {
            frames: Mutex::new((0..pool).map(|_| Frame::with_capacity(opts.robots)).collect()),
            returned: Condvar::new(),
            writer_gone: AtomicBool::new(false),
            notify: opts.lossless,
        });
        let writer_pool = pool.clone();
        let (ready_tx, ready) = sync_channel(1);
        let every = opts.every.max(1);
        let lossless = opts.lossless;
        let quiet_until = Arc::new(Quiet::default());
        let quiet = opts.period.map(|p| (quiet_until.clone(), p.as_nanos() as u64));
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                // set even if the writer panics: a lossless tick waiting for
                // a frame must not wait for ever
                let _gone = WriterGone(&writer_pool);
                writer(opts, full_rx, &writer_pool, ready_tx, &quiet_until)
            })
            .map_err(|e| RecordError(format!("cannot start the recorder thread: {e}")))?;
        match ready.recv() {
            Ok(Ok(live_port)) => Ok(Recorder {
                pool,
                full: Some(full),
                thread: Some(thread),
                every,
                lossless,
                quiet,
                frames: 0,
                dropped: 0,
                live_port,
            }),
            Ok(Err(e)) => {
                let _ = thread.join();
                Err(e)
            }
            Err(_) => Err(match thread.join() {
                Ok(Err(e)) => e,
                _ => RecordError("the recorder thread stopped before it started".into()),
            }),
        }
    }

    /// No tick follows: the writer may work without waiting for quiet.
    fn end_quiet(&self) {
        if let Some((q, _)) = &self.quiet {
            q.until.store(u64::MAX, Ordering::Relaxed);
        }
    }

    /// The live view's port, when there is one.
    pub fn live_port(&self) -> Option<u16> {
        self.live_port
    }

    /// Waits for the writer to write every frame handed over, closes the
    /// file and stops the live view.
    pub fn finish(mut self) -> Result<RecordReport, RecordError> {
        self.end_quiet();
        self.full = None;
        let thread = self
            .thread
            .take()
            .ok_or_else(|| RecordError("the recorder was already finished".into()))?;
        let mut report = thread
            .join()
            .map_err(|_| RecordError("the recorder thread panicked".into()))??;
        report.frames = self.frames;
        report.dropped_frames = self.dropped;
        Ok(report)
    }
}

impl Sink for Recorder {
    fn tick(&mut self, v: &TickView) {
        if let Some((q, period)) = &self.quiet {
            // the commands are in: quiet until shortly before the next state
            // goes out (a tenth of the period to spare)
            let rt = v.latency.map_or(0, |l| l.round_trip_ns);
            let quiet = period.saturating_sub(rt).saturating_sub(period / 10);
            let now = monotonic_ns();
            q.tick_ns.store(now, Ordering::Relaxed);
            q.until.store(now + quiet, Ordering::Relaxed);
        }
        if !v.tick.is_multiple_of(self.every) {
            return;
        }
        let Some(full) = &self.full else { return };
        match self.pool.take(self.lossless) {
            Some(mut f) => {
                f.fill(v, wall_ns());
                match full.try_send(f) {
                    Ok(()) => self.frames += 1,
                    // the writer is gone (its error comes with finish)
                    Err(TrySendError::Full(f) | TrySendError::Disconnected(f)) => {
                        self.pool.put(f);
                        self.dropped += 1;
                    }
                }
            }
            None => self.dropped += 1,
        }
    }
}

/// Marks the writer gone when dropped (returning or unwinding).
struct WriterGone<'a>(&'a Pool);

impl Drop for WriterGone<'_> {
    fn drop(&mut self) {
        self.0.writer_gone.store(true, Ordering::Release);
        self.0.returned.notify_all();
    }
}

/// The frames not in flight, reused last-returned first: the few a run
/// cycles through stay in cache (a FIFO would walk the whole pool, a
/// first-touched page a tick).
struct Pool {
    frames: Mutex<Vec<Frame>>,
    returned: Condvar,
    writer_gone: AtomicBool,
    /// Whether a taker may be waiting (lossless runs): only then does a
    /// return cost the writer a wake-up call.
    notify: bool,
}

impl Pool {
    /// A free frame; `wait`: until one is returned (None once the writer
    /// is gone).
    fn take(&self, wait: bool) -> Option<Frame> {
        let mut frames = self.frames.lock().unwrap_or_else(|e| e.into_inner());
        loop {
            if let Some(f) = frames.pop() {
                return Some(f);
            }
            if !wait || self.writer_gone.load(Ordering::Acquire) {
                return None;
            }
            frames = self
                .returned
                .wait_timeout(frames, Duration::from_millis(100))
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }

    /// Gives a frame back.
    fn put(&self, f: Frame) {
        self.frames.lock().unwrap_or_else(|e| e.into_inner()).push(f);
        if self.notify {
            self.returned.notify_one();
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.end_quiet();
        self.full = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The recording's channels.
struct Channels {
    scene: Channel<SceneUpdate>,
    obstacles: Channel<SceneUpdate>,
    robots: Channel<Robots>,
    swarm: Channel<Swarm>,
    latency: Channel<Latency>,
}

impl Channels {
    fn new(ctx: &Arc<Context>) -> Self {
        Channels {
            scene: ctx.channel_builder(messages::SCENE).build(),
            obstacles: ctx.channel_builder(messages::OBSTACLES).build(),
            robots: ctx.channel_builder(messages::ROBOTS).build(),
            swarm: ctx.channel_builder(messages::SWARM).build(),
            latency: ctx.channel_builder(messages::LATENCY).build(),
        }
    }
}

/// The live view's server and the runtime it runs on (one worker thread,
/// started from the writer thread so that it inherits its policy:
/// SCHED_IDLE in a real-time run).
struct Live {
    server: foxglove::WebSocketServerHandle,
    runtime: tokio::runtime::Runtime,
}

impl Live {
    fn start(ctx: &Arc<Context>, host: &str, port: u16) -> Result<Live, RecordError> {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("live-view")
            .enable_all()
            .build()
            .map_err(|e| RecordError(format!("--live: cannot start its runtime: {e}")))?;
        let server = ctx
            .websocket_server()
            .name("gyroswarm")
            .bind(host, port)
            // per viewer: a slow one loses its oldest messages, and a large
            // swarm's scenes (~300 kB each at N = 1024) stay bounded in memory
            .message_backlog_size(LIVE_BACKLOG)
            .tokio_runtime(runtime.handle())
            .start_blocking()
            .map_err(|e| RecordError(format!("--live {host}:{port}: {e}")))?;
        Ok(Live { server, runtime })
    }

    fn stop(self) {
        let handle = self.server.stop();
        self.runtime.block_on(handle.wait());
        self.runtime.shutdown_timeout(Duration::from_secs(1));
    }
}

/// CPU time of the calling thread.
fn thread_cpu() -> Duration {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::ThreadCPUTime);
    Duration::new(t.tv_sec as u64, t.tv_nsec as u32)
}

/// A real-time run's quiet window, as the control thread last set it
/// (CLOCK_MONOTONIC ns).
#[derive(Debug, Default)]
struct Quiet {
    /// When the last tick's commands were in.
    tick_ns: AtomicU64,
    /// Until when the writer may work.
    until: AtomicU64,
}

type Ready = SyncSender<Result<Option<u16>, RecordError>>;

fn writer(
    opts: RecordOptions,
    full: Receiver<Frame>,
    pool: &Pool,
    ready: Ready,
    q: &Quiet,
) -> Result<RecordReport, RecordError> {
    let period = opts.period.map(|p| p.as_nanos() as u64);
    // waits for a tick's quiet window (real-time runs), waking about once a
    // tick: at the next window's expected start, then every tenth period
    let quiet = || -> Duration {
        let began = Instant::now();
        if let Some(p) = period {
            loop {
                let now = monotonic_ns();
                if now < q.until.load(Ordering::Relaxed) {
                    break;
                }
                let next = q.tick_ns.load(Ordering::Relaxed) + p + p / 50;
                std::thread::sleep(Duration::from_nanos(next.saturating_sub(now).max(p / 10)));
            }
        }
        began.elapsed()
    };
    if period.is_some() {
        // a deadline to protect: only the CPU time nothing else wants (a
        // run without one waits for the writer instead, at normal priority)
        crate::sources::ipc::sched::set_idle_or_warn("the recording's writer thread");
    }
    let cpu_at_start = thread_cpu();
    // one context for the file and one for the live view: the file gets
    // the obstacles once, a viewer again every second (it may connect late)
    let file_ctx = Context::new();
    let live_ctx = Context::new();
    let write_options = McapWriteOptions::default()
        .compression(Some(McapCompression::Zstd))
        .compression_level(ZSTD_LEVEL)
        // in this thread: zstd's own workers would not be SCHED_IDLE
        .compression_threads(0)
        .chunk_size(Some(CHUNK_BYTES));
    let fail = |e: RecordError| {
        let _ = ready.send(Err(RecordError(e.0.clone())));
        Err(e)
    };
    let live = match &opts.live {
        Some((host, port)) => match Live::start(&live_ctx, host, *port) {
            Ok(l) => Some(l),
            Err(e) => return fail(e),
        },
        None => None,
    };
    let mcap = match &opts.path {
        Some(p) => match file_ctx
            .mcap_writer_with_options(write_options)
            .create_new_buffered_file(p)
        {
            Ok(h) => Some(h),
            Err(foxglove::FoxgloveError::IoError(e)) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                return fail(RecordError(format!(
                    "--record {}: the file exists (a recording is never overwritten: remove it or name another)",
                    p.display()
                )))
            }
            Err(e) => return fail(RecordError(format!("--record {}: {e}", p.display()))),
        },
        None => None,
    };
    if let Some(m) = &mcap {
        if let Err(e) = m.write_metadata("gyroswarm", opts.metadata.clone()) {
            return fail(RecordError(format!("--record: cannot write its metadata: {e}")));
        }
    }
    let targets = [
        mcap.is_some().then(|| Channels::new(&file_ctx)),
        live.is_some().then(|| Channels::new(&live_ctx)),
    ];
    let _ = ready.send(Ok(live.as_ref().map(|l| l.server.port())));

    let mut report = RecordReport {
        path: opts.path.as_ref().map(|p| p.display().to_string()),
        ..Default::default()
    };
    let mut scene = SceneUpdate::default();
    let mut robots = Robots::default();
    let obstacle_scene = messages::obstacle_scene(&opts.obstacles);
    let mut obstacles_sent = [false, false];
    let mut live_obstacles_at = Instant::now();
    let mut busy = Duration::ZERO;
    loop {
        let f = match full.try_recv() {
            Ok(f) => f,
            Err(std::sync::mpsc::TryRecvError::Empty) => {
                std::thread::sleep(POLL);
                continue;
            }
            Err(std::sync::mpsc::TryRecvError::Disconnected) => break,
        };
        let mut waited = quiet();
        let started = Instant::now();
        if let Some(l) = &live {
            report.live_clients_max = report.live_clients_max.max(l.server.client_count());
            if live_obstacles_at.elapsed() > Duration::from_secs(1) {
                live_obstacles_at = Instant::now();
                obstacles_sent[1] = false;
            }
        }
        let t_ns = sim_ns(f.t);
        let at = || PartialMetadata::with_log_time(t_ns);
        let (mut scene_filled, mut robots_filled) = (false, false);
        let (swarm, latency) = (messages::swarm(&f), messages::latency(&f));
        for (k, c) in targets.iter().enumerate() {
            let Some(c) = c else { continue };
            if !obstacles_sent[k] && c.obstacles.has_sinks() {
                c.obstacles.log_with_meta(&obstacle_scene, at());
                obstacles_sent[k] = true;
            }
            if c.scene.has_sinks() {
                waited += quiet();
                if !scene_filled {
                    messages::fill_scene(&mut scene, &f, t_ns, opts.robot_radius);
                    scene_filled = true;
                }
                c.scene.log_with_meta(&scene, at());
                std::thread::yield_now();
            }
            if c.robots.has_sinks() {
                waited += quiet();
                if !robots_filled {
                    messages::fill_robots(&mut robots, &f);
                    robots_filled = true;
                }
                c.robots.log_with_meta(&robots, at());
                std::thread::yield_now();
            }
            if c.swarm.has_sinks() {
                c.swarm.log_with_meta(&swarm, at());
            }
            if let (true, Some(l)) = (c.latency.has_sinks(), &latency) {
                c.latency.log_with_meta(l, at());
            }
        }
        busy += started.elapsed().saturating_sub(waited);
        pool.put(f);
        // a message at a time: a robot process or the sim thread waiting
        // for a CPU gets it before the next (SCHED_IDLE alone lets a
        // picked writer run out its slice, ~1.5 ms, while they wait)
        std::thread::yield_now();
    }
    report.writer_busy_s = busy.as_secs_f64();
    if let Some(l) = live {
        l.stop();
    }
    let closing = Instant::now();
    if let Some(m) = mcap {
        // a write that failed during the run (a full disk) fails here too
        if let Err(e) = m.close() {
            report.error = Some(format!("--record: the file is incomplete: {e}"));
        }
    }
    report.close_s = closing.elapsed().as_secs_f64();
    report.writer_cpu_s = (thread_cpu() - cpu_at_start).as_secs_f64();
    if let Some(p) = &opts.path {
        report.bytes = std::fs::metadata(p).ok().map(|m| m.len());
    }
    Ok(report)
}
