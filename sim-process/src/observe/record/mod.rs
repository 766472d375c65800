//! Recording a run for a viewer (docs/recording.md): an MCAP file
//! (`--record FILE.mcap`, zstd chunks) and a live Foxglove WebSocket view
//! (`--live [ADDR:PORT]`), from one writer thread.
//!
//! The control thread's share is a copy: [`Recorder::tick`] takes a frame
//! from a pool, copies the tick into it and hands it over; when the writer
//! has fallen so far behind that no frame is free, a real-time run leaves
//! the tick out of the recording and counts it (`dropped_frames`), so the
//! loop never waits; a run without a deadline (in process, lockstep) waits
//! for a frame instead and loses nothing.
//! The writer thread encodes and writes, under SCHED_OTHER even when the
//! sim runs under SCHED_FIFO, so it only takes the time the loop leaves.

pub mod frame;
pub mod messages;

use crate::observe::{Sink, TickView};
use foxglove::messages::SceneUpdate;
use foxglove::{Channel, Context, McapCompression, McapWriteOptions, PartialMetadata};
use frame::Frame;
use messages::{Latency, Robots, Swarm};
use serde::Serialize;
use shared_types::Obstacle;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Frames in flight between the control thread and the writer.
pub const POOL: usize = 64;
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
    /// N.
    pub robots: usize,
    /// r, m (the spheres' size).
    pub robot_radius: f64,
    /// The static obstacles (written once).
    pub obstacles: Vec<Obstacle>,
    /// Written into the file's metadata record `gyroswarm` (scenario, seed, …).
    pub metadata: BTreeMap<String, String>,
}

/// What a recording did (`recording` in summary.json).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RecordReport {
    /// The MCAP file.
    pub path: Option<String>,
    /// Its size, bytes.
    pub bytes: Option<u64>,
    /// Ticks recorded.
    pub frames: u64,
    /// Ticks left out because the writer was behind (never waited for).
    pub dropped_frames: u64,
    /// Time the writer thread spent encoding and writing, s.
    pub writer_busy_s: f64,
    /// Time to close the file (last chunk, summary section), s.
    pub close_s: f64,
    /// Most live viewers connected at once.
    pub live_clients_max: usize,
}

/// A recording could not be started or finished.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct RecordError(pub String);

/// The recorder: a [`Sink`] whose ticks go to the writer thread.
pub struct Recorder {
    free: Receiver<Box<Frame>>,
    full: Option<SyncSender<Box<Frame>>>,
    thread: Option<JoinHandle<Result<RecordReport, RecordError>>>,
    every: u64,
    lossless: bool,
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
        let (free_tx, free) = sync_channel(POOL);
        let (full, full_rx) = sync_channel(POOL);
        for _ in 0..POOL {
            // capacity POOL: never full
            let _ = free_tx.try_send(Box::new(Frame::with_capacity(opts.robots)));
        }
        let (ready_tx, ready) = sync_channel(1);
        let every = opts.every.max(1);
        let lossless = opts.lossless;
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || writer(opts, full_rx, free_tx, ready_tx))
            .map_err(|e| RecordError(format!("cannot start the recorder thread: {e}")))?;
        match ready.recv() {
            Ok(Ok(live_port)) => Ok(Recorder {
                free,
                full: Some(full),
                thread: Some(thread),
                every,
                lossless,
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

    /// The live view's port, when there is one.
    pub fn live_port(&self) -> Option<u16> {
        self.live_port
    }

    /// Waits for the writer to write every frame handed over, closes the
    /// file and stops the live view.
    pub fn finish(mut self) -> Result<RecordReport, RecordError> {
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
        if !v.tick.is_multiple_of(self.every) {
            return;
        }
        let Some(full) = &self.full else { return };
        let frame = match self.lossless {
            // the writer holds the pool's frames only while it is alive
            true => self.free.recv().map_err(|_| ()),
            false => self.free.try_recv().map_err(|_| ()),
        };
        match frame {
            Ok(mut f) => {
                f.fill(v, wall_ns());
                match full.try_send(f) {
                    Ok(()) => self.frames += 1,
                    // the writer is gone (its error comes with finish)
                    Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => self.dropped += 1,
                }
            }
            Err(_) => self.dropped += 1,
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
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
/// started from the writer thread so that it inherits SCHED_OTHER).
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

/// Drops the calling thread to SCHED_OTHER if it inherited a real-time
/// policy (`--rt-priority`): the writer must not compete with the loop.
fn leave_realtime() {
    use thread_priority::{
        set_thread_priority_and_policy, thread_native_id, thread_schedule_policy, NormalThreadSchedulePolicy,
        ThreadPriority, ThreadSchedulePolicy,
    };
    if let Ok(ThreadSchedulePolicy::Realtime(_)) = thread_schedule_policy() {
        let _ = set_thread_priority_and_policy(
            thread_native_id(),
            ThreadPriority::Crossplatform(0u8.try_into().unwrap_or_default()),
            ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Other),
        );
    }
}

type Ready = SyncSender<Result<Option<u16>, RecordError>>;

fn writer(
    opts: RecordOptions,
    full: Receiver<Box<Frame>>,
    free: SyncSender<Box<Frame>>,
    ready: Ready,
) -> Result<RecordReport, RecordError> {
    leave_realtime();
    // one context for the file and one for the live view: the file gets
    // the obstacles once, a viewer again every second (it may connect late)
    let file_ctx = Context::new();
    let live_ctx = Context::new();
    let write_options = McapWriteOptions::default()
        .compression(Some(McapCompression::Zstd))
        .chunk_size(Some(CHUNK_BYTES));
    let fail = |e: RecordError| {
        let _ = ready.send(Err(RecordError(e.0.clone())));
        Err(e)
    };
    let mcap = match &opts.path {
        Some(p) => match file_ctx
            .mcap_writer_with_options(write_options)
            .create_new_buffered_file(p)
        {
            Ok(h) => Some(h),
            Err(e) => return fail(RecordError(format!("--record {}: {e}", p.display()))),
        },
        None => None,
    };
    if let Some(m) = &mcap {
        if let Err(e) = m.write_metadata("gyroswarm", opts.metadata.clone()) {
            return fail(RecordError(format!("--record: cannot write its metadata: {e}")));
        }
    }
    let live = match &opts.live {
        Some((host, port)) => match Live::start(&live_ctx, host, *port) {
            Ok(l) => Some(l),
            Err(e) => return fail(e),
        },
        None => None,
    };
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
    while let Ok(f) = full.recv() {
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
        for (k, c) in targets.iter().enumerate() {
            let Some(c) = c else { continue };
            if !obstacles_sent[k] && c.obstacles.has_sinks() {
                c.obstacles.log_with_meta(&obstacle_scene, at());
                obstacles_sent[k] = true;
            }
            if c.scene.has_sinks() {
                if !scene_filled {
                    messages::fill_scene(&mut scene, &f, t_ns, opts.robot_radius);
                    scene_filled = true;
                }
                c.scene.log_with_meta(&scene, at());
            }
            if c.robots.has_sinks() {
                if !robots_filled {
                    messages::fill_robots(&mut robots, &f);
                    robots_filled = true;
                }
                c.robots.log_with_meta(&robots, at());
            }
            if c.swarm.has_sinks() {
                c.swarm.log_with_meta(&messages::swarm(&f), at());
            }
            if let (true, Some(l)) = (c.latency.has_sinks(), messages::latency(&f)) {
                c.latency.log_with_meta(&l, at());
            }
        }
        busy += started.elapsed();
        // back to the pool (the control thread may be gone: then it drops)
        let _ = free.try_send(f);
    }
    report.writer_busy_s = busy.as_secs_f64();
    let closing = Instant::now();
    if let Some(m) = mcap {
        m.close()
            .map_err(|e| RecordError(format!("--record: cannot finish the file: {e}")))?;
    }
    if let Some(l) = live {
        l.stop();
    }
    report.close_s = closing.elapsed().as_secs_f64();
    if let Some(p) = &opts.path {
        report.bytes = std::fs::metadata(p).ok().map(|m| m.len());
    }
    Ok(report)
}
