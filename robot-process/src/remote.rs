//! The robot process over Zenoh (docs/zenoh.md): the loop of
//! [`crate::process`] with the state, the obstacle table and the commands
//! carried by a Zenoh session connected to the sim's endpoint instead of
//! iceoryx2 shared memory. The law, the sequence rule, the tags and the
//! timestamps are the same code.

use crate::controller::group::Records;
use crate::serving::{hello, End, Handled, RobotConfig, RuntimeError, Served};
use crate::transport::auth::Key;
use crate::transport::zenoh_link::{self, Keys, QUERY_TIMEOUT};
use crate::transport::{self, err, TransportError};
use shared_types::{Obstacle, RobotSample};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use zenoh::handlers::{FifoChannelHandler, RingChannel};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Sample;
use zenoh::Wait;

/// A hello goes again this often until the first state arrives (a put
/// made before the sim's subscription reached this session is lost).
const HELLO_AGAIN: Duration = Duration::from_millis(200);

/// How long the process waits for the obstacle table.
const OBSTACLE_WAIT: Duration = Duration::from_secs(20);

/// This process's session and its ports.
struct Link {
    keys: Keys,
    state_sub: zenoh::pubsub::Subscriber<zenoh::handlers::RingChannelHandler<Sample>>,
    cmd_pub: zenoh::pubsub::Publisher<'static>,
    _alive: zenoh::liveliness::LivelinessToken,
    session: zenoh::Session,
    buf: Vec<u8>,
    /// The launcher's pid, for a process it started (a remote one has none
    /// to watch).
    parent: Option<u32>,
}

fn reparented(parent: Option<u32>) -> bool {
    parent.is_some_and(|p| std::os::unix::process::parent_id() != p)
}

impl Link {
    fn open(cfg: &RobotConfig, session: zenoh::Session, parent: Option<u32>) -> Result<Self, TransportError> {
        let keys = Keys::new(&cfg.prefix);
        // the newest few states, as the shared-memory subscriber's buffer
        let state_sub = session
            .declare_subscriber(keys.state())
            .with(RingChannel::new(4))
            .wait()
            .map_err(err("zenoh state subscriber"))?;
        let cmd_pub = session
            .declare_publisher(keys.commands_of(cfg.first))
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::RealTime)
            .express(true)
            .wait()
            .map_err(err("zenoh command publisher"))?;
        // the sim sees this process go when the token does (a remote
        // process is no child of the sim's)
        let _alive = session
            .liveliness()
            .declare_token(keys.alive_of(cfg.first))
            .wait()
            .map_err(err("zenoh liveliness token"))?;
        Ok(Link {
            keys,
            state_sub,
            cmd_pub,
            _alive,
            session,
            buf: Vec::with_capacity(280 * cfg.count as usize + 8),
            parent,
        })
    }

    /// The obstacle table, asked of the sim's queryable until it answers.
    fn obstacles(&self, stop: &AtomicBool) -> Result<Result<Vec<Obstacle>, End>, RuntimeError> {
        let started = Instant::now();
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(Err(End::Interrupted));
            }
            let replies: FifoChannelHandler<zenoh::query::Reply> = self
                .session
                .get(self.keys.obstacles())
                .timeout(QUERY_TIMEOUT)
                .wait()
                .map_err(err("ask for the obstacles"))?;
            while let Ok(r) = replies.recv() {
                if let Ok(s) = r.result() {
                    let bytes = zenoh_link::payload(s);
                    match zenoh_link::decode_obstacles(&bytes) {
                        Ok(o) => return Ok(Ok(o)),
                        Err(e) => return Err(err("obstacle table")(e).into()),
                    }
                }
            }
            if reparented(self.parent) {
                return Ok(Err(End::SimGone));
            }
            if started.elapsed() > OBSTACLE_WAIT {
                return Err(RuntimeError::NoObstacles(OBSTACLE_WAIT));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn send(&mut self, batch: &Records, what: &str) -> Result<(), TransportError> {
        zenoh_link::encode_commands(batch.header(), batch.records(), &mut self.buf);
        self.cmd_pub.put(&self.buf[..]).wait().map_err(err(what))
    }

    /// Whether the sim is gone: this process was reparented, or the sim's
    /// liveliness token is not there.
    fn sim_gone(&self) -> bool {
        if reparented(self.parent) {
            return true;
        }
        let Ok(replies) = self
            .session
            .liveliness()
            .get(self.keys.sim_alive())
            .timeout(QUERY_TIMEOUT)
            .wait()
        else {
            return false;
        };
        let mut alive = false;
        while let Ok(r) = replies.recv() {
            alive |= r.result().is_ok();
        }
        !alive
    }
}

/// Serves robots `first .. first + count` over a Zenoh session connected
/// to `endpoint` until the sim stops the run, the sim disappears (or the
/// launcher that started this process dies), or `stop` is set.
pub fn run(
    cfg: &RobotConfig,
    endpoint: &str,
    key: &Key,
    stop: &AtomicBool,
    after_tick: &mut dyn FnMut(u64),
) -> Result<End, RuntimeError> {
    let session = zenoh_link::open(zenoh_link::config(cfg.zenoh_config.as_deref(), None, Some(endpoint))?)?;
    let parent = Some(std::os::unix::process::parent_id());
    run_on(session, cfg, key, stop, after_tick, parent)
}

/// [`run`] on an open session; `parent`: the launcher's pid to watch.
fn run_on(
    session: zenoh::Session,
    cfg: &RobotConfig,
    key: &Key,
    stop: &AtomicBool,
    after_tick: &mut dyn FnMut(u64),
    parent: Option<u32>,
) -> Result<End, RuntimeError> {
    let mut link = Link::open(cfg, session, parent)?;
    let obstacles = match link.obstacles(stop)? {
        Ok(o) => o,
        Err(end) => return Ok(end),
    };
    // ready before the hello (see crate::process)
    let mut served = Served::new(cfg, obstacles, key);
    let stride = cfg.group().stride();
    let mut out = Records::new(stride, cfg.count as usize);
    let mut greeting = Records::new(stride, cfg.count as usize);
    hello(cfg, key, &mut greeting);
    link.send(&greeting, "send hello")?;
    let mut hello_at = Some(Instant::now());
    // the configuration came over the network: no more than a million robots
    let mut robots: Vec<RobotSample> = Vec::with_capacity(cfg.robots.min(1 << 20));
    let mut last_rx = Instant::now();
    let mut last_alive_check = Instant::now();
    let mut ticks = 0u64;
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(End::Interrupted);
        }
        let mut latest = None;
        while let Some(s) = link.state_sub.try_recv().map_err(err("receive state"))? {
            latest = Some(s);
        }
        if latest.is_none() {
            // A signal ends the wait at the latest 50 ms on; the loop then sees `stop`.
            latest = link
                .state_sub
                .recv_deadline(Instant::now() + Duration::from_millis(50))
                .map_err(err("receive state"))?;
        }
        let Some(sample) = latest else {
            if let Some(t) = hello_at {
                if t.elapsed() > HELLO_AGAIN {
                    link.send(&greeting, "send hello")?;
                    hello_at = Some(Instant::now());
                }
            }
            if last_rx.elapsed() > Duration::from_secs(1) && last_alive_check.elapsed() > Duration::from_secs(1) {
                last_alive_check = Instant::now();
                if link.sim_gone() {
                    return Ok(End::SimGone);
                }
            }
            continue;
        };
        let rx_ns = transport::monotonic_ns();
        last_rx = Instant::now();
        hello_at = None;
        let bytes = zenoh_link::payload(&sample);
        // a state sample that does not parse is not acted on (as a stale one)
        let Ok(h) = zenoh_link::decode_state(&bytes, &mut robots, cfg.robots) else {
            continue;
        };
        // nor one too short for the robots served (shared memory's is the
        // sim's own and an error; this one may be anyone's)
        if h.flags & shared_types::STATE_STOP == 0 && robots.len() < (cfg.first + cfg.count) as usize {
            continue;
        }
        drop(bytes);
        drop(sample);
        match served.on_state(&h, &robots, None, rx_ns, &mut out)? {
            Handled::Stop => return Ok(End::Stopped),
            Handled::Skip => continue,
            Handled::Answered => {}
        }
        link.send(&out, "send command")?;
        ticks += 1;
        after_tick(ticks);
    }
}

/// `robot-process --zenoh-connect tcp/HOST:PORT --key-file FILE`: a robot
/// process on another host, started by the user (docs/zenoh.md).
#[derive(Debug, clap::Parser)]
#[command(
    name = "robot-process",
    about = "A robot process on another host: serves the robots of its key file for the sim at --zenoh-connect"
)]
struct RemoteArgs {
    /// The sim's Zenoh endpoint (what it was given as `--zenoh-listen`,
    /// with the sim host's address).
    #[arg(long, value_name = "tcp/HOST:PORT")]
    zenoh_connect: String,
    /// This process's key file, written by `sim-process keys` (mode 0600).
    #[arg(long, value_name = "FILE")]
    key_file: std::path::PathBuf,
    /// The robots served, FIRST-LAST (checked against the key file).
    #[arg(long, value_name = "FIRST-LAST")]
    robots: Option<String>,
    /// How long to wait for the sim to answer, s.
    #[arg(long, default_value_t = 60)]
    wait_s: u64,
    /// A Zenoh configuration file (JSON5) to start from: TLS certificates,
    /// user/password (docs/zenoh.md).
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<std::path::PathBuf>,
}

/// Waits up to `wait` for the sim at `endpoint`: a session, and this
/// process's configuration from the sim.
fn join(
    endpoint: &str,
    base: Option<&std::path::Path>,
    first: u32,
    run: &str,
    wait: Duration,
    stop: &AtomicBool,
) -> Result<(zenoh::Session, RobotConfig), String> {
    let started = Instant::now();
    let keys = Keys::new(run);
    let mut said = false;
    let mut last = String::new();
    while started.elapsed() < wait && !stop.load(Ordering::Relaxed) {
        let config = zenoh_link::config(base, None, Some(endpoint)).map_err(|e| e.to_string())?;
        let session = match zenoh_link::open(config) {
            Ok(s) => s,
            Err(e) => {
                last = e.to_string();
                if !said {
                    eprintln!("robot-process {first}: waiting for the sim at {endpoint}");
                    said = true;
                }
                std::thread::sleep(Duration::from_millis(500));
                continue;
            }
        };
        while started.elapsed() < wait && !stop.load(Ordering::Relaxed) {
            let replies = session
                .get(keys.config_of(first))
                .timeout(QUERY_TIMEOUT)
                .wait()
                .map_err(|e| format!("ask for the configuration: {e}"))?;
            while let Ok(r) = replies.recv() {
                if let Ok(s) = r.result() {
                    let bytes = zenoh_link::payload(s);
                    let cfg: RobotConfig = serde_json::from_slice(&bytes)
                        .map_err(|e| format!("the sim's configuration does not parse: {e}"))?;
                    return Ok((session, cfg));
                }
            }
            last = format!("the sim at {endpoint} has no run {run} with a process for robot {first}");
            std::thread::sleep(Duration::from_millis(200));
        }
    }
    Err(format!("no sim within {wait:?} ({last})"))
}

/// The whole remote robot process: parses, reads its key file, protects
/// the process, joins the sim's run, serves, and maps the end to an exit
/// code (0 stopped or interrupted, 1 the sim is gone or a failure, 2 bad
/// input).
pub fn remote_main(
    name: &str,
    args: &[String],
    after_tick: &mut dyn FnMut(u64),
) -> (std::process::ExitCode, Option<RobotConfig>) {
    use clap::Parser;
    use std::process::ExitCode;
    let a = match RemoteArgs::try_parse_from(args) {
        Ok(a) => a,
        Err(e) => {
            let _ = e.print();
            return (ExitCode::from(if e.use_stderr() { 2 } else { 0 }), None);
        }
    };
    let (file, key) = match crate::transport::keyfile::KeyFile::read(&a.key_file) {
        Ok(k) => k,
        Err(e) => {
            eprintln!("{name}: error: --key-file: {e}");
            return (ExitCode::from(2), None);
        }
    };
    let last = file.first + file.count - 1;
    if let Some(r) = &a.robots {
        if *r != format!("{}-{last}", file.first) {
            eprintln!(
                "{name}: error: --robots {r}, but {} is the key of robots {}-{last}",
                a.key_file.display(),
                file.first
            );
            return (ExitCode::from(2), None);
        }
    }
    if let Err(e) = crate::transport::auth::protect_process() {
        eprintln!("{name}: error: cannot make the process non-dumpable: {e}");
        return (ExitCode::from(1), None);
    }
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let flag = std::sync::Arc::clone(&stop);
    if let Err(e) = ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed)) {
        eprintln!("{name}: error: cannot install the signal handler: {e}");
        return (ExitCode::from(1), None);
    }
    let (session, mut cfg) = match join(
        &a.zenoh_connect,
        a.zenoh_config.as_deref(),
        file.first,
        &file.run,
        Duration::from_secs(a.wait_s),
        &stop,
    ) {
        Ok(j) => j,
        Err(e) => {
            eprintln!("{name} {}-{last}: error: {e}", file.first);
            return (ExitCode::from(1), None);
        }
    };
    if (cfg.first, cfg.count) != (file.first, file.count) {
        eprintln!(
            "{name}: error: the sim's process {} serves {} robots, the key file {}",
            cfg.first, cfg.count, file.count
        );
        return (ExitCode::from(2), None);
    }
    cfg.zenoh = Some(a.zenoh_connect.clone());
    cfg.zenoh_config = a.zenoh_config.clone();
    let ids = format!("{}..{}", cfg.first, cfg.first + cfg.count);
    let code = crate::serving::exit_code(name, &ids, run_on(session, &cfg, &key, &stop, after_tick, None));
    (code, Some(cfg))
}
