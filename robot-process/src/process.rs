//! The robot-controller process: reads the state from shared memory, runs
//! the law for the robots it serves, returns their commands. The law itself
//! stays pure ([`gyroswarm_law::control::control`]); this is the I/O around it.

use crate::controller::codec::to_sample;
use crate::controller::faults::{classify, Arrival};
use crate::controller::group::{GroupConfig, RobotGroup};
use crate::transport::auth::Key;
use crate::transport::Ipc;
use crate::transport::{self, err, Doorbell, Limits, Services, TransportError};
use gyroswarm_law::control::Command;
use gyroswarm_law::params::{Avoidance, LawParams};
use gyroswarm_law::DynamicsModel;
use iceoryx2::prelude::{Node, PortFactory};
use serde::{Deserialize, Serialize};
use shared_types::{CommandSample, Obstacle, CMD_HELLO, STATE_STOP};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// What the launcher tells a robot process (as JSON on its command line).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// The run's iceoryx2 file prefix.
    pub prefix: String,
    /// First robot id served.
    pub first: u32,
    /// Number of robots served.
    pub count: u32,
    /// Robot processes in the run.
    pub processes: usize,
    /// Robots N in the run.
    pub robots: usize,
    /// The run's seed (each robot's RNG stream is (seed, id)).
    pub seed: u64,
    /// The law.
    pub avoidance: Avoidance,
    /// The plant model (gravity compensation).
    pub dynamics: DynamicsModel,
    /// The law's parameters (`mass` travels separately: it is not a scenario key).
    pub law: LawParams,
    /// m, kg.
    pub mass: f64,
    /// Control period, s.
    pub dt: f64,
    /// RK4 substeps per period.
    pub substeps: u32,
    /// Robot-side fault injection and delay compensation.
    pub faults: crate::controller::faults::FaultRates,
    /// Every robot's goal, by id (empty: rendezvous only).
    #[serde(default)]
    pub goals: Vec<[f64; 3]>,
    /// Reach the sim over Zenoh at this endpoint (`tcp/HOST:PORT`) instead
    /// of iceoryx2 shared memory (docs/zenoh.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zenoh: Option<String>,
    /// A Zenoh configuration file to start from (TLS, authentication).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zenoh_config: Option<std::path::PathBuf>,
}

impl RobotConfig {
    /// The group this process serves.
    pub fn group(&self) -> GroupConfig {
        GroupConfig {
            first: self.first,
            count: self.count,
            robots: self.robots,
            seed: self.seed,
            params: LawParams {
                mass: self.mass,
                dt: self.dt,
                ..self.law
            },
            avoidance: self.avoidance,
            model: self.dynamics,
            dt: self.dt,
            substeps: self.substeps,
            faults: self.faults,
            time_compute: true,
            goals: self.goals.clone(),
        }
    }
}

/// Why a robot process stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum End {
    /// The sim ended the run.
    Stopped,
    /// SIGINT or SIGTERM.
    Interrupted,
    /// The sim is gone (its process died, or no publisher for a second).
    SimGone,
}

/// A robot process could not run.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// iceoryx2 failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The obstacles never arrived.
    #[error("no obstacle table from the sim within {0:?}")]
    NoObstacles(Duration),
    /// The state has fewer robots than this process serves.
    #[error("state sample has {got} robots, this process serves ids {first}..{last}")]
    ShortState {
        /// Robots in the sample.
        got: usize,
        /// First id served.
        first: u32,
        /// One past the last id served.
        last: u32,
    },
}

/// Serves robots `first .. first + count` until the sim stops the run, the
/// sim disappears, or `stop` is set; commands are signed with `key`.
pub fn run(cfg: &RobotConfig, key: &Key, stop: &AtomicBool) -> Result<End, RuntimeError> {
    run_with(cfg, key, stop, &mut |_| {})
}

/// The robot process's iceoryx2 ports (the node last: dropped after them).
struct Ports {
    state_sub: transport::StateSubscriber,
    obstacle_sub: transport::ObstacleSubscriber,
    index_sub: transport::IndexSubscriber,
    cmd_pub: transport::CommandPublisher,
    bell: Doorbell,
    services: Services,
    _node: Node<Ipc>,
}

impl Ports {
    /// Opens the run's services and this process's ports.
    fn open(cfg: &RobotConfig) -> Result<Self, RuntimeError> {
        let config = transport::config(&cfg.prefix)?;
        let node = transport::node(&config, &format!("robot-{}", cfg.first))?;
        let limits = Limits {
            processes: cfg.processes,
            robots: cfg.robots,
        };
        let services = Services::open_or_create(&node, limits, false)?;
        Ok(Ports {
            state_sub: services
                .state
                .subscriber_builder()
                .create()
                .map_err(err("state subscriber"))?,
            obstacle_sub: services
                .obstacles
                .subscriber_builder()
                .create()
                .map_err(err("obstacle subscriber"))?,
            index_sub: services
                .index
                .subscriber_builder()
                .create()
                .map_err(err("index subscriber"))?,
            cmd_pub: services.command_publisher(cfg.count as usize)?,
            bell: Doorbell::open(&cfg.prefix)?,
            services,
            _node: node,
        })
    }

    /// Sends one command sample and rings the sim's doorbell (which wakes
    /// the sim if this was the last answer it waits for); `what` names the
    /// loan and the send in an error.
    fn send(&self, batch: &[CommandSample], what: [&'static str; 2]) -> Result<(), TransportError> {
        let s = self.cmd_pub.loan_slice_uninit(batch.len()).map_err(err(what[0]))?;
        let s = s.write_from_fn(|j| batch[j]);
        s.send().map_err(err(what[1]))?;
        self.bell.answered();
        Ok(())
    }

    /// Says hello for every robot served, signed: the sim then knows the
    /// process is ready (or a restarted one has rejoined).
    fn hello(&self, cfg: &RobotConfig, key: &Key) -> Result<(), TransportError> {
        self.send(&hello_batch(cfg, key), ["loan hello", "send hello"])
    }

    /// The obstacle table, from the service's history (the sim keeps
    /// updating its connections until every robot has said hello); or why
    /// the process should end instead.
    fn obstacles(&self, stop: &AtomicBool, parent: u32) -> Result<Result<Vec<Obstacle>, End>, RuntimeError> {
        let wait = Duration::from_secs(20);
        let started = Instant::now();
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(Err(End::Interrupted));
            }
            if let Some(s) = self.obstacle_sub.receive().map_err(err("receive obstacles"))? {
                return Ok(Ok(s.payload().to_vec()));
            }
            if std::os::unix::process::parent_id() != parent {
                return Ok(Err(End::SimGone));
            }
            if started.elapsed() > wait {
                return Err(RuntimeError::NoObstacles(wait));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Whether the sim is gone: this process was reparented, or the state
    /// service has no publisher.
    fn sim_gone(&self, parent: u32) -> bool {
        std::os::unix::process::parent_id() != parent
            || self.services.state.dynamic_config().number_of_publishers() == 0
    }
}

/// [`run`], calling `after_tick(ticks served so far)` after each answered
/// state sample (the binary uses it to count allocations in steady state).
pub fn run_with(
    cfg: &RobotConfig,
    key: &Key,
    stop: &AtomicBool,
    after_tick: &mut dyn FnMut(u64),
) -> Result<End, RuntimeError> {
    match &cfg.zenoh {
        Some(endpoint) => crate::remote::run(cfg, endpoint, key, stop, after_tick),
        None => run_shm(cfg, key, stop, after_tick),
    }
}

/// What became of one state sample.
pub(crate) enum Handled {
    /// The sim ended the run.
    Stop,
    /// Seen before, or older than one acted on: not answered.
    Skip,
    /// Answered: the commands are in the caller's buffer.
    Answered,
}

/// The robots' side of one state sample, whatever brought it: the stop
/// flag, the sequence rule, and the law for every robot served (its
/// commands into `out`, signed).
pub(crate) struct Served {
    pub(crate) group: RobotGroup,
    pub(crate) out: Vec<CommandSample>,
    last_seq: Option<u64>,
    first: u32,
    last: u32,
}

impl Served {
    pub(crate) fn new(cfg: &RobotConfig, obstacles: Vec<Obstacle>, key: &Key) -> Self {
        Served {
            group: RobotGroup::new(cfg.group(), obstacles, Some(key.clone())),
            out: Vec::with_capacity(cfg.count as usize),
            last_seq: None,
            first: cfg.first,
            last: cfg.first + cfg.count,
        }
    }

    /// Whether `h` would be acted on (not the stop, not seen before, not
    /// older than one acted on).
    pub(crate) fn fresh(&self, h: &shared_types::StateHeader) -> bool {
        h.flags & STATE_STOP == 0 && classify(self.last_seq, h.seq) == Arrival::Fresh
    }

    /// Acts on the state `h` + `robots` received at `rx_ns`, with the sim's
    /// neighbourhood index of that very sample if it sent one.
    pub(crate) fn on_state(
        &mut self,
        h: &shared_types::StateHeader,
        robots: &[shared_types::RobotSample],
        view: Option<&gyroswarm_law::grid::GridView<'_>>,
        rx_ns: u64,
    ) -> Result<Handled, RuntimeError> {
        if h.flags & STATE_STOP != 0 {
            return Ok(Handled::Stop);
        }
        // a sample seen before, or older than one acted on, is not answered
        if classify(self.last_seq, h.seq) != Arrival::Fresh {
            return Ok(Handled::Skip);
        }
        self.last_seq = Some(h.seq);
        if robots.len() < self.last as usize {
            return Err(RuntimeError::ShortState {
                got: robots.len(),
                first: self.first,
                last: self.last,
            });
        }
        let delivery_ns = rx_ns.saturating_sub(h.write_ns);
        self.group.serve_in(view, h, robots, delivery_ns, &mut self.out);
        Ok(Handled::Answered)
    }
}

/// The hello batch of every robot served, signed: the sim then knows the
/// process is ready (or a restarted one has rejoined).
pub(crate) fn hello_batch(cfg: &RobotConfig, key: &Key) -> Vec<CommandSample> {
    let mut batch: Vec<CommandSample> = (0..cfg.count)
        .map(|j| {
            let mut c = to_sample(cfg.first + j, 0, &Command::zero(), 0, 0, 0);
            c.flags = CMD_HELLO;
            c
        })
        .collect();
    key.sign_all(&mut batch, &mut Vec::new());
    batch
}

/// The loop over iceoryx2 shared memory.
fn run_shm(
    cfg: &RobotConfig,
    key: &Key,
    stop: &AtomicBool,
    after_tick: &mut dyn FnMut(u64),
) -> Result<End, RuntimeError> {
    let parent = std::os::unix::process::parent_id();
    let ports = Ports::open(cfg)?;
    // a robot says hello only once it has the obstacle table, so tick 0
    // finds it ready
    let obstacles = match ports.obstacles(stop, parent)? {
        Ok(o) => o,
        Err(end) => return Ok(end),
    };
    ports.hello(cfg, key)?;
    let mut served = Served::new(cfg, obstacles, key);
    let mut last_rx = Instant::now();
    let mut ticks = 0u64;

    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(End::Interrupted);
        }
        // the count before the samples (see Doorbell)
        let seen = ports.bell.states();
        let mut latest = None;
        while let Some(s) = ports.state_sub.receive().map_err(err("receive state"))? {
            latest = Some(s);
        }
        let Some(sample) = latest else {
            if last_rx.elapsed() > Duration::from_secs(1) && ports.sim_gone(parent) {
                return Ok(End::SimGone);
            }
            // A signal interrupts the wait; the loop then sees `stop`.
            ports.bell.wait_state(seen, Instant::now() + Duration::from_millis(50));
            continue;
        };
        let rx_ns = transport::monotonic_ns();
        last_rx = Instant::now();
        let h = *sample.user_header();
        let robots = sample.payload();
        // the sim's neighbourhood index of this very sample, if it sent one
        // (it sends it before the state)
        let mut index = None;
        if served.fresh(&h) {
            while let Some(s) = ports.index_sub.receive().map_err(err("receive index"))? {
                if s.user_header().seq == h.seq && s.user_header().robots as usize == robots.len() {
                    index = Some(s);
                }
            }
        }
        let view = index
            .as_ref()
            .and_then(|s| gyroswarm_law::grid::GridView::from_index(s.user_header(), s.payload()));
        let handled = served.on_state(&h, robots, view.as_ref(), rx_ns)?;
        drop(index);
        drop(sample);
        match handled {
            Handled::Stop => return Ok(End::Stopped),
            Handled::Skip => continue,
            Handled::Answered => {}
        }
        ports.send(&served.out, ["loan command", "send command"])?;
        ticks += 1;
        after_tick(ticks);
    }
}

/// The whole robot process behind `NAME --config JSON` with the key on
/// stdin: parses, protects the process, installs the signal handler, runs,
/// and maps the end to an exit code (0 stopped or interrupted, 1 the sim is
/// gone or a failure, 2 bad input). Returns the configuration it ran, if
/// any. `robot-process` is this and an allocation counter; the latency
/// harness runs it too, so both run the same controller.
pub fn process_main(
    name: &str,
    args: &[String],
    after_tick: &mut dyn FnMut(u64),
) -> (std::process::ExitCode, Option<RobotConfig>) {
    use std::process::ExitCode;
    if args
        .iter()
        .skip(1)
        .any(|a| a.starts_with("--zenoh-connect") || a.starts_with("--key-file") || a == "--help")
    {
        return crate::remote::remote_main(name, args, after_tick);
    }
    let json = match args {
        [_, flag, json] if flag == "--config" => json,
        _ => {
            eprintln!(
                "{name}: usage: {name} --config JSON (started by `sim-process run --controllers ipc`), \
                 or {name} --zenoh-connect tcp/HOST:PORT --key-file FILE (on another host: docs/zenoh.md)"
            );
            return (ExitCode::from(2), None);
        }
    };
    let cfg: RobotConfig = match serde_json::from_str(json) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{name}: error: --config: {e}");
            return (ExitCode::from(2), None);
        }
    };
    if let Err(e) = crate::transport::auth::protect_process() {
        eprintln!("{name}: error: cannot make the process non-dumpable: {e}");
        return (ExitCode::from(1), None);
    }
    // only now may the launcher send the key (see sim_process::sources::ipc::launcher)
    {
        use std::io::Write;
        let mut out = std::io::stdout();
        if writeln!(out, "ready").and_then(|_| out.flush()).is_err() {
            eprintln!("{name}: error: cannot tell the launcher it is ready");
            return (ExitCode::from(1), None);
        }
    }
    let mut line = String::new();
    let key = match std::io::stdin()
        .read_line(&mut line)
        .map_err(|e| e.to_string())
        .and_then(|_| Key::from_hex(&line).map_err(|e| e.to_string()))
    {
        Ok(k) => k,
        Err(e) => {
            eprintln!("{name}: error: no command key on stdin ({e}); robot processes are started by sim-process");
            return (ExitCode::from(2), None);
        }
    };
    line.clear();
    transport::quiet_logs();
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let flag = std::sync::Arc::clone(&stop);
    if let Err(e) = ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed)) {
        eprintln!("{name}: error: cannot install the signal handler: {e}");
        return (ExitCode::from(1), None);
    }
    let ids = format!("{}..{}", cfg.first, cfg.first + cfg.count);
    let code = match run_with(&cfg, &key, &stop, after_tick) {
        Ok(End::Stopped) | Ok(End::Interrupted) => ExitCode::SUCCESS,
        Ok(End::SimGone) => {
            eprintln!("{name} {ids}: the sim is gone; exiting");
            ExitCode::from(1)
        }
        Err(e) => {
            eprintln!("{name} {ids}: error: {e}");
            ExitCode::from(1)
        }
    };
    (code, Some(cfg))
}
