//! The command line (see `--help` and README.md). Exit codes: 0 success, 2 bad input (one
//! line naming the file, key and reason, or the option and its value; a usage error gets
//! clap's usage text), 1 a run that failed. Every enumerated option is a `clap::ValueEnum`
//! under the names the scenario file uses.

use crate::config::scenario::{load, Scenario};
use crate::config::{Clock, Controllers, Law, MissPolicy, Number, Override, Restart};
use crate::engine::Simulation;
use crate::observe::series::Series;
use crate::observe::summary::RunSummary;
use crate::observe::trace::TraceWriter;
use crate::observe::{NoSink, Sink, TickView};
use crate::report::plots::{figures, xy_panels, Curve, RunPlot};
use crate::sources::ipc::{default_robot_exe, IpcOptions, IpcSource};
use crate::studies::montecarlo::{study, sweep_md, table_md, SweepEntry};
use anyhow::{anyhow, Context};
use clap::{Args, Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};

/// gyroswarm physics process and launcher.
#[derive(Debug, Parser)]
#[command(name = "sim-process", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// One run: summary.json, plots, optionally trace.csv.
    Run(Box<RunArgs>),
    /// K seeded runs per strategy: montecarlo.json, table.md, figures.
    Montecarlo(McArgs),
    /// The fault sweep (docs/model.md#run-files): faults.json, faults.md and plots of how
    /// the law copes with dropped and delayed samples.
    Faults(FaultsArgs),
    /// Validate only and print the resolved scenario.
    Check(CommonArgs),
    /// Write the key files of robot processes to be started on other hosts
    /// (docs/zenoh.md): one per process, mode 0600, in a new folder.
    Keys(KeysArgs),
}

#[derive(Debug, Args)]
struct KeysArgs {
    /// Scenario file (TOML): N and G of the run.
    scenario: PathBuf,
    /// Number of robots N (as the run will have it).
    #[arg(long)]
    robots: Option<u64>,
    /// Robots served by one robot process (as the run will have it).
    #[arg(long)]
    robots_per_process: Option<usize>,
    /// Only the processes serving robots FIRST-LAST are remote (default:
    /// every process).
    #[arg(long, value_name = "FIRST-LAST")]
    remote: Option<String>,
    /// The folder to create.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Debug, Args)]
struct CommonArgs {
    /// Scenario file (TOML).
    scenario: PathBuf,
    /// Number of robots N.
    #[arg(long)]
    robots: Option<u64>,
    /// Number of random point obstacles.
    #[arg(long)]
    obstacles: Option<u64>,
    /// RNG seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Simulated time to run, s.
    #[arg(long)]
    duration: Option<f64>,
    /// Run exactly T control ticks (overrides --duration).
    #[arg(long)]
    ticks: Option<u64>,
    /// Control period dt, s (the scenario's `dt`). With robot processes on
    /// the wall clock, 1/dt ticks a second is real time: pair it with
    /// `--rate-hz`.
    #[arg(long)]
    dt: Option<f64>,
    /// Connectivity from the robots' decentralized estimator, or from the
    /// sim's exact eigen-solve (the scenario's `law.lambda2`; metrics
    /// always use the exact value).
    #[arg(long, value_enum)]
    lambda2: Option<gyroswarm_law::Lambda2Source>,
    /// Estimator rounds per control tick (the scenario's
    /// `law.estimator_rounds`): K − 1 message exchanges before each
    /// command, each a wake-up of every robot process.
    #[arg(long)]
    estimator_rounds: Option<u32>,
}

#[derive(Debug, Args)]
struct RunArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// Collision-avoidance law (default: the scenario's `avoidance` and
    /// `law.activation`).
    #[arg(long)]
    avoidance: Option<Law>,
    /// Where the law runs (default: the scenario's `controllers`).
    #[arg(long)]
    controllers: Option<Controllers>,
    /// How ticks are paced (ipc).
    #[arg(long)]
    clock: Option<Clock>,
    /// Control ticks per wall-clock second (realtime clock).
    #[arg(long)]
    rate_hz: Option<f64>,
    /// Deadline after the state is published, µs: a robot process must send
    /// its command within it.
    ///
    /// A command is on time when the CLOCK_MONOTONIC `sent_ns` its robot
    /// process stamps on it is within the deadline, however late the sim
    /// reads it (docs/model.md#deadlines).
    #[arg(long)]
    deadline_us: Option<u64>,
    /// What a robot without a valid command this tick gets.
    ///
    /// That is every robot whose command missed the deadline, was dropped or
    /// rejected, or that answered "no input"; a lost robot is braked whatever
    /// the policy.
    #[arg(long)]
    miss_policy: Option<MissPolicy>,
    /// Robots served by one robot-process.
    #[arg(long)]
    robots_per_process: Option<usize>,
    /// What carries the state and the commands to the robot processes:
    /// iceoryx2 shared memory, or Zenoh over TCP (docs/zenoh.md).
    #[arg(long)]
    transport: Option<crate::config::Transport>,
    /// Listen for robot processes over Zenoh on this endpoint
    /// (`tcp/ADDR:PORT`); remote ones connect with `robot-process
    /// --zenoh-connect`. Implies `--transport zenoh`.
    #[arg(long, value_name = "tcp/ADDR:PORT")]
    zenoh_listen: Option<String>,
    /// The key files (`sim-process keys --out DIR`) of the robot processes
    /// started by hand on other hosts; the launcher starts the others.
    /// Needs `--zenoh-listen`.
    #[arg(long, value_name = "DIR")]
    remote_keys: Option<PathBuf>,
    /// A Zenoh configuration file (JSON5) for the sim and its local robot
    /// processes to start from: TLS certificates, user/password
    /// (docs/zenoh.md). Implies `--transport zenoh`.
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
    /// Run the sim and its robot processes under SCHED_FIFO at this
    /// priority (1–99; needs root, CAP_SYS_NICE or `ulimit -r`).
    #[arg(long, value_name = "P")]
    rt_priority: Option<u8>,
    /// Keep the CPUs' idle states, for the run, to those that wake within
    /// US µs (0: idle CPUs poll), so that a robot process woken on an idle
    /// CPU starts at once (a PM QoS request on /dev/cpu_dma_latency, as
    /// `cyclictest` makes; needs root or write access to it).
    #[arg(long, value_name = "US")]
    idle_latency_us: Option<u32>,
    /// Output folder (default runs/<timestamp>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also write trace.csv.
    #[arg(long)]
    trace: bool,
    /// Record the run into an MCAP file for Foxglove (docs/recording.md):
    /// the 3-D scene, every robot's law terms, λ₂, U^d and the latency, per
    /// tick, zstd-compressed, written off the control thread.
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// Record (and serve live) every K-th tick only.
    #[arg(long, value_name = "K", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    record_every: u64,
    /// Serve the same messages live to Foxglove (its WebSocket protocol) on
    /// ADDR:PORT (default 127.0.0.1:8765; port 0: any free port). Frames a
    /// slow viewer cannot take are dropped, never waited for.
    #[arg(long, value_name = "ADDR:PORT", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    live: Option<String>,
    /// Replay the world of a world.json (obstacles, initial states, seed)
    /// under this scenario's law and runtime.
    #[arg(long, value_name = "world.json")]
    world: Option<PathBuf>,
    /// Exit 1 at the first collision.
    #[arg(long)]
    fail_on_collision: bool,
    #[command(flatten)]
    faults: FaultArgs,
}

/// Fault injection (README.md, "Faults"); each overrides the scenario's `[faults]` or
/// `[runtime]` key of the same name.
#[derive(Debug, Args)]
struct FaultArgs {
    /// Probability that a robot misses a tick's state sample.
    #[arg(long, value_name = "P")]
    drop_state: Option<f64>,
    /// A robot gets the state of tick k − TICKS.
    #[arg(long, value_name = "TICKS")]
    delay_state: Option<u32>,
    /// Draw each delay uniformly from 0..=--delay-state.
    #[arg(long)]
    delay_random: bool,
    /// Probability that a command is lost on its way to the sim.
    #[arg(long, value_name = "P")]
    drop_commands: Option<f64>,
    /// Probability that a robot sends a corrupted u (NaN, ∞, 1e12 N).
    #[arg(long, value_name = "P")]
    corrupt_commands: Option<f64>,
    /// SIGKILL the process serving robot ID at tick TICK (repeatable).
    #[arg(long, value_name = "ID@TICK")]
    kill_robot: Vec<crate::config::KillAt>,
    /// SIGSTOP the process serving robot ID at TICK for MS ms (repeatable).
    #[arg(long, value_name = "ID@TICK:MS")]
    stall_robot: Vec<crate::config::StallAt>,
    /// Predict a delayed state forward by its age.
    #[arg(long)]
    delay_compensation: Option<Switch>,
    /// Whether to restart a robot process that died.
    #[arg(long)]
    restart: Option<Restart>,
}

/// A setting that is on or off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Switch {
    On,
    Off,
}

impl From<Switch> for bool {
    fn from(s: Switch) -> bool {
        s == Switch::On
    }
}

#[derive(Debug, Args)]
struct FaultsArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// Runs per setting.
    #[arg(long, default_value_t = 100)]
    runs: usize,
    /// Collision-avoidance law swept (default: the scenario's).
    #[arg(long)]
    avoidance: Option<Law>,
    /// Where the law runs: inproc on all cores (the same code as a robot
    /// process), or ipc in lockstep robot processes, one run at a time.
    #[arg(long, value_enum, default_value_t = Controllers::Inproc)]
    controllers: Controllers,
    /// Output folder (default runs/<timestamp>).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Debug, Args)]
struct McArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// Runs per strategy.
    #[arg(long, default_value_t = 100)]
    runs: usize,
    /// Comma list of laws, one row each, all in the same worlds.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "gyroscopic,gyroscopic-approaching,apf,orca,cbf"
    )]
    avoidance: Vec<Law>,
    /// Repeat the study for each value of a numeric scenario key:
    /// KEY=V1,V2,… (may be given more than once).
    ///
    /// KEY is dotted (`law.k_p`) or a bare key found in one table only; each
    /// value takes the key's type: integer keys take integers, float keys any
    /// number.
    #[arg(long, value_name = "KEY=V1,V2,…")]
    sweep: Vec<Sweep>,
    /// Output folder (default runs/<timestamp>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also record run K (seed + K) of every law into
    /// record-run-K-<law>.mcap (docs/recording.md).
    #[arg(long, value_name = "K")]
    record_run: Option<usize>,
}

/// `--sweep KEY=V1,V2,…`.
#[derive(Debug, Clone)]
struct Sweep {
    key: String,
    values: Vec<Number>,
}

impl std::str::FromStr for Sweep {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (key, values) = s
            .split_once('=')
            .filter(|(k, _)| !k.trim().is_empty())
            .ok_or("expected KEY=V1,V2,…")?;
        let values = values.split(',').map(str::parse).collect::<Result<_, _>>()?;
        Ok(Sweep {
            key: key.trim().to_string(),
            values,
        })
    }
}

/// A failure and the exit code it maps to.
enum Failure {
    BadInput(anyhow::Error),
    Failed(anyhow::Error),
}

impl<E: Into<anyhow::Error>> From<E> for Failure {
    fn from(e: E) -> Self {
        Failure::Failed(e.into())
    }
}

fn bad(e: impl Into<anyhow::Error>) -> Failure {
    Failure::BadInput(e.into())
}

/// Entry point of the binary.
pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => return clap_error(e),
    };
    match dispatch(cli) {
        Ok(code) => code,
        Err(Failure::BadInput(e)) => {
            eprintln!("sim-process: error: {}", one_line(&e));
            ExitCode::from(2)
        }
        Err(Failure::Failed(e)) => {
            eprintln!("sim-process: error: {}", one_line(&e));
            ExitCode::from(1)
        }
    }
}

/// clap's own errors: a bad option value in one line (exit 2) like any bad
/// input; help and version (exit 0) and usage errors (exit 2, with the usage)
/// as clap prints them.
fn clap_error(e: clap::Error) -> ExitCode {
    use clap::error::ErrorKind;
    if !matches!(e.kind(), ErrorKind::InvalidValue | ErrorKind::ValueValidation) {
        e.exit()
    }
    let text = e.render().to_string();
    let line: Vec<&str> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with("For more information"))
        .collect();
    // clap's text begins with "error: "
    eprintln!("sim-process: {}", line.join(" "));
    ExitCode::from(2)
}

fn one_line(e: &anyhow::Error) -> String {
    format!("{e:#}").replace('\n', " ")
}

fn dispatch(cli: Cli) -> Result<ExitCode, Failure> {
    match cli.command {
        Command::Check(c) => {
            let scn = resolve(&c, None)?;
            print!("{}", scn.to_toml());
            Ok(ExitCode::SUCCESS)
        }
        Command::Run(r) => run(*r),
        Command::Montecarlo(m) => montecarlo(m),
        Command::Faults(f) => faults_sweep(f),
        Command::Keys(k) => write_keys(k),
    }
}

/// `sim-process keys`: one key file per remote process, and how to use them.
fn write_keys(k: KeysArgs) -> Result<ExitCode, Failure> {
    use robot_process::transport::keyfile;
    let sets: Vec<Override> = k.robots.map(|v| Override::new("robots", v)).into_iter().collect();
    let scn = load(&k.scenario, &sets).map_err(bad)?;
    let g = k.robots_per_process.unwrap_or(scn.runtime.robots_per_process);
    if g == 0 {
        return Err(bad(anyhow!("--robots-per-process must be at least 1")));
    }
    let range = match &k.remote {
        None => 0..=u32::MAX,
        Some(r) => {
            let parsed = r
                .split_once('-')
                .and_then(|(a, b)| Some((a.trim().parse::<u32>().ok()?, b.trim().parse::<u32>().ok()?)));
            match parsed {
                Some((a, b)) if a <= b => a..=b,
                _ => return Err(bad(anyhow!("--remote {r:?}: expected FIRST-LAST, e.g. 0-7"))),
            }
        }
    };
    let run = keyfile::fresh_run_name().map_err(|e| Failure::Failed(anyhow!("{e}")))?;
    let files = keyfile::write_all(&k.out, &run, scn.robots, g, |first| range.contains(&first))
        .map_err(|e| Failure::Failed(anyhow!("{e}")))?;
    if files.is_empty() {
        return Err(bad(anyhow!(
            "no process of {} robots in processes of {g} serves robots in {range:?}",
            scn.robots
        )));
    }
    println!("run {run}: {} key file(s) in {}", files.len(), k.out.display());
    for f in &files {
        println!("  {}", f.display());
    }
    println!(
        "sim:    sim-process run {} --robots {} --robots-per-process {g} --zenoh-listen tcp/0.0.0.0:7447 --remote-keys {}",
        k.scenario.display(),
        scn.robots,
        k.out.display()
    );
    println!("robots: robot-process --zenoh-connect tcp/SIM_HOST:7447 --key-file FILE   (one per file, on its host)");
    Ok(ExitCode::SUCCESS)
}

/// Loads the scenario with the command line's overrides, then `extra`.
fn resolve(c: &CommonArgs, extra: Option<Override>) -> Result<Scenario, Failure> {
    let sets: Vec<Override> = [
        c.robots.map(|v| Override::new("robots", v)),
        c.obstacles.map(|v| Override::new("obstacles", v)),
        c.seed.map(|v| Override::new("seed", v)),
        c.duration.map(|v| Override::new("duration", v)),
        c.dt.map(|v| Override::new("dt", v)),
        extra,
    ]
    .into_iter()
    .flatten()
    .collect();
    let mut scn = load(&c.scenario, &sets).map_err(bad)?;
    if let Some(t) = c.ticks {
        scn.ticks = Some(t);
    }
    if let Some(l) = c.lambda2 {
        scn.law.lambda2 = l;
    }
    if let Some(k) = c.estimator_rounds {
        scn.law.estimator_rounds = k;
    }
    scn.validate()
        .map_err(|e| bad(anyhow!("{}: command line: {e}", c.scenario.display())))?;
    Ok(scn)
}

fn out_dir(out: Option<PathBuf>) -> Result<PathBuf, Failure> {
    let dir = out.unwrap_or_else(|| {
        let stamp = humantime::format_rfc3339_seconds(std::time::SystemTime::now())
            .to_string()
            .replace(':', "-");
        PathBuf::from("runs").join(stamp)
    });
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create output folder {}", dir.display()))?;
    Ok(dir)
}

fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<(), Failure> {
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text + "\n").with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    let style = ProgressStyle::with_template("{msg} [{elapsed_precise}] {wide_bar} {pos}/{len} (eta {eta})")
        .unwrap_or_else(|_| ProgressStyle::default_bar());
    pb.set_style(style);
    pb.set_message(what.to_string());
    pb
}

/// Two sinks at once.
struct Both<'a>(&'a mut dyn Sink, &'a mut dyn Sink);

impl Sink for Both<'_> {
    fn tick(&mut self, v: &TickView) {
        self.0.tick(v);
        self.1.tick(v);
    }
}

/// Set by Ctrl-C (SIGINT/SIGTERM): the run stops after the current tick.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

fn install_ctrlc() -> Result<(), Failure> {
    static ONCE: std::sync::Once = std::sync::Once::new();
    let mut result = Ok(());
    ONCE.call_once(|| {
        result = ctrlc::set_handler(|| INTERRUPTED.store(true, Ordering::SeqCst))
            .map_err(|e| Failure::Failed(anyhow!("cannot install the Ctrl-C handler: {e}")));
    });
    result
}

/// The IPC options of a scenario.
pub fn ipc_options(scn: &Scenario) -> IpcOptions {
    let r = &scn.runtime;
    IpcOptions {
        clock: r.clock,
        rate_hz: r.rate_hz,
        deadline: std::time::Duration::from_micros(r.deadline_us),
        robots_per_process: r.robots_per_process,
        startup_timeout: std::time::Duration::from_secs(10 + scn.robots as u64 / 50),
        lockstep_timeout: std::time::Duration::from_secs(10),
        robot_exe: default_robot_exe(),
        restart: r.restart,
        kill: r.kill_robot.clone(),
        stall: r.stall_robot.clone(),
        transport: r.transport,
        zenoh_listen: r.zenoh_listen.clone(),
        remote_keys: r.remote_keys.clone(),
        robot_netns: None,
        zenoh_config: r.zenoh_config.clone(),
    }
}

/// A run's summary, its plot series and its obstacles.
type Recorded = (RunSummary, Series, Vec<shared_types::Obstacle>);

/// Runs `scn` with `seed`, recording the plot series; `trace` gets every
/// tick. With `controllers = ipc` the law runs in robot processes.
fn run_recorded(
    scn: &Scenario,
    seed: u64,
    trace: &mut dyn Sink,
    fail_on_collision: bool,
    progress: Option<&ProgressBar>,
) -> Result<Recorded, Failure> {
    let sim = Simulation::new(scn, seed).map_err(bad)?;
    run_sim(sim, scn, seed, trace, fail_on_collision, progress)
}

/// [`run_recorded`] of a simulation already built (its world given).
fn run_sim(
    mut sim: Simulation,
    scn: &Scenario,
    seed: u64,
    trace: &mut dyn Sink,
    fail_on_collision: bool,
    progress: Option<&ProgressBar>,
) -> Result<Recorded, Failure> {
    sim.set_fail_on_collision(fail_on_collision);
    if scn.controllers == Controllers::Ipc {
        let src = IpcSource::launch(scn, seed, sim.obstacles(), sim.goals(), ipc_options(scn))
            .map_err(|e| Failure::Failed(anyhow!("multi-process runtime: {e}")))?;
        sim.set_source(Box::new(src));
    }
    let ticks = scn.total_ticks();
    let mut series = Series::new((ticks / 500).max(1));
    let every = (ticks / 100).max(1);
    let mut k = 0u64;
    while sim.step(&mut Both(&mut series, trace)) {
        k += 1;
        if INTERRUPTED.load(Ordering::Relaxed) {
            sim.stop();
        }
        if let Some(pb) = progress {
            if k.is_multiple_of(every) {
                pb.set_position(k);
            }
        }
    }
    for (p, s) in series.paths.iter_mut().zip(sim.states()) {
        p.push(s.x);
    }
    let obstacles = sim.obstacles().to_vec();
    Ok((sim.finish(), series, obstacles))
}

/// The world of `run`: the one `--world` names (its seed with it), or the
/// scenario's for its seed.
fn run_world(r: &RunArgs, scn: &Scenario) -> Result<(u64, crate::world::World), Failure> {
    let Some(path) = &r.world else {
        return Ok((scn.seed, crate::world::build(scn, scn.seed).map_err(bad)?));
    };
    if r.common.seed.is_some() {
        return Err(bad(anyhow!(
            "--seed with --world: the world file's seed is the one replayed"
        )));
    }
    let text = std::fs::read_to_string(path).map_err(|e| bad(anyhow!("{}: cannot read: {e}", path.display())))?;
    let file: crate::world::WorldFile =
        serde_json::from_str(&text).map_err(|e| bad(anyhow!("{}: {e}", path.display())))?;
    let world = file.world(scn).map_err(|e| bad(anyhow!("{}: {e}", path.display())))?;
    Ok((file.seed, world))
}

/// `world.json` of a run of `scn` with `seed` from `world`.
fn write_world(path: &Path, scn: &Scenario, seed: u64, world: &crate::world::World) -> Result<(), Failure> {
    let file = crate::world::WorldFile::new(scn, seed, &world.obstacles, &world.initial);
    write_json(path, &file)
}

/// The recorder of `run`, when `--record` or `--live` asks for one.
fn start_recorder(
    r: &RunArgs,
    scn: &Scenario,
    seed: u64,
    obstacles: &[shared_types::Obstacle],
) -> Result<Option<crate::observe::record::Recorder>, Failure> {
    let live = match &r.live {
        Some(a) => Some(parse_live(a)?),
        None => None,
    };
    if r.record.is_none() && live.is_none() {
        return Ok(None);
    }
    let host = live.as_ref().map(|(h, _)| h.clone());
    let rec = crate::observe::record::Recorder::start(record_options(
        scn,
        seed,
        obstacles,
        r.record.clone(),
        live,
        r.record_every,
    ))
    .map_err(|e| bad(anyhow!("{e}")))?;
    if let (Some(port), Some(host)) = (rec.live_port(), &host) {
        // an IPv6 address goes in brackets in a URL
        let host = if host.contains(':') {
            format!("[{host}]")
        } else {
            host.clone()
        };
        eprintln!("sim-process: live view on ws://{host}:{port} (Foxglove: Open connection → Foxglove WebSocket)");
    }
    Ok(Some(rec))
}

/// `--live ADDR:PORT`.
fn parse_live(a: &str) -> Result<(String, u16), Failure> {
    let (host, port) = a
        .rsplit_once(':')
        .ok_or_else(|| bad(anyhow!("--live {a}: expected ADDR:PORT, e.g. 127.0.0.1:8765")))?;
    let port = port
        .parse::<u16>()
        .map_err(|_| bad(anyhow!("--live {a}: `{port}` is not a port (0–65535)")))?;
    if host.is_empty() {
        return Err(bad(anyhow!("--live {a}: no address before the port")));
    }
    Ok((host.trim_start_matches('[').trim_end_matches(']').to_string(), port))
}

/// What a recording of `scn` needs.
fn record_options(
    scn: &Scenario,
    seed: u64,
    obstacles: &[shared_types::Obstacle],
    path: Option<PathBuf>,
    live: Option<(String, u16)>,
    every: u64,
) -> crate::observe::record::RecordOptions {
    let metadata = [
        ("scenario", scn.name.clone()),
        ("seed", seed.to_string()),
        ("avoidance", scn.law().name().to_string()),
        ("controllers", scn.controllers.to_string()),
        ("dt", scn.dt.to_string()),
        ("record_every", every.to_string()),
        ("version", env!("CARGO_PKG_VERSION").to_string()),
        ("scenario_toml", scn.to_toml()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    crate::observe::record::RecordOptions {
        path,
        live,
        every,
        lossless: scn.controllers == Controllers::Inproc || scn.runtime.clock == Clock::Lockstep,
        period: (scn.controllers == Controllers::Ipc && scn.runtime.clock == Clock::Realtime)
            .then(|| std::time::Duration::from_secs_f64(1.0 / scn.runtime.rate_hz)),
        robots: scn.robots,
        robot_radius: scn.law.robot_radius,
        obstacles: obstacles.to_vec(),
        metadata,
        pool_frames: 0,
    }
}

fn run(r: RunArgs) -> Result<ExitCode, Failure> {
    let mut scn = run_scenario(&r)?;
    let (seed, world) = run_world(&r, &scn)?;
    // a replay runs, and says it runs, under the world's seed
    scn.seed = seed;
    install_ctrlc()?;
    use crate::sources::ipc::sched::{named, set_fifo, IdleLatency};
    let file = &r.common.scenario;
    if scn.runtime.rt_priority > 0 {
        // before the robot processes start: they inherit it
        let p = scn.runtime.rt_priority;
        let what = named(r.rt_priority.is_some(), "--rt-priority", "runtime.rt_priority", p, file);
        set_fifo(p, &what).map_err(|e| Failure::Failed(anyhow!("{e}")))?;
    }
    // held to the end of the run; the kernel drops it if the sim dies
    let idle_latency = scn
        .runtime
        .idle_latency_us
        .map(|us| {
            let given = r.idle_latency_us.is_some();
            IdleLatency::hold(
                us,
                &named(given, "--idle-latency-us", "runtime.idle_latency_us", us, file),
            )
        })
        .transpose()
        .map_err(|e| Failure::Failed(anyhow!("{e}")))?;
    let dir = out_dir(r.out.clone())?;
    // the world first: a run that fails or is killed still leaves it
    write_world(&dir.join("world.json"), &scn, seed, &world)?;
    let mut recorder = start_recorder(&r, &scn, seed, &world.obstacles)?;
    // the law's terms travel with each command only for what reads them
    scn.runtime.law_terms = r.trace || recorder.is_some();
    let mut trace = match r.trace {
        true => {
            let path = dir.join("trace.csv");
            let file = std::fs::File::create(&path).with_context(|| format!("cannot create {}", path.display()))?;
            Some(TraceWriter::new(std::io::BufWriter::new(file))?)
        }
        false => None,
    };
    let sim = Simulation::with_world(&scn, seed, world.obstacles, world.initial);
    let pb = bar(scn.total_ticks(), "run");
    let (mut no_trace, mut no_record) = (NoSink, NoSink);
    let sinks = &mut Both(
        match trace.as_mut() {
            Some(t) => t,
            None => &mut no_trace,
        },
        match recorder.as_mut() {
            Some(rec) => rec,
            None => &mut no_record,
        },
    );
    let (mut summary, series, obstacles) = run_sim(sim, &scn, seed, sinks, r.fail_on_collision, Some(&pb))?;
    pb.finish_and_clear();
    if let Some(t) = trace {
        let path = dir.join("trace.csv");
        t.finish().with_context(|| format!("cannot write {}", path.display()))?;
    }
    // a recording that failed does not cost the run its other outputs
    let mut record_error = None;
    if let Some(rec) = recorder {
        match rec.finish() {
            Ok(report) => {
                record_error.clone_from(&report.error);
                summary.recording = Some(report);
            }
            Err(e) => record_error = Some(e.to_string()),
        }
    }
    summary.scheduling = Some(crate::sources::ipc::sched::current());
    summary.idle_latency_us = idle_latency.as_ref().map(|l| l.us());
    write_run(&dir, &scn, &summary, &series, &obstacles)?;
    print_summary(&summary, &dir);
    if let Some(e) = record_error {
        return Err(Failure::Failed(anyhow!("{e}")));
    }
    run_outcome(&summary)
}

/// The scenario of `run`: the file with the command line's overrides and
/// options, validated.
fn run_scenario(r: &RunArgs) -> Result<Scenario, Failure> {
    let mut scn = resolve(&r.common, None)?;
    r.apply(&mut scn);
    r.faults.apply(&mut scn);
    if scn.controllers == Controllers::Inproc
        && (!scn.runtime.kill_robot.is_empty() || !scn.runtime.stall_robot.is_empty())
    {
        return Err(bad(anyhow!(
            "--kill-robot/--stall-robot act on robot processes: they need --controllers ipc"
        )));
    }
    scn.validate()
        .map_err(|e| bad(anyhow!("{}: command line: {e}", r.common.scenario.display())))?;
    Ok(scn)
}

impl RunArgs {
    /// Sets the law and runtime options given.
    fn apply(&self, scn: &mut Scenario) {
        if let Some(a) = self.avoidance {
            scn.set_law(a);
        }
        if let Some(c) = self.controllers {
            scn.controllers = c;
        }
        let rt = &mut scn.runtime;
        if let Some(c) = self.clock {
            rt.clock = c;
        }
        if let Some(m) = self.miss_policy {
            rt.miss_policy = m;
        }
        if let Some(v) = self.rate_hz {
            rt.rate_hz = v;
        }
        if let Some(v) = self.deadline_us {
            rt.deadline_us = v;
        }
        if let Some(v) = self.robots_per_process {
            rt.robots_per_process = v;
        }
        if let Some(v) = self.rt_priority {
            rt.rt_priority = v;
        }
        if let Some(v) = self.idle_latency_us {
            rt.idle_latency_us = Some(v);
        }
        if let Some(t) = self.transport {
            rt.transport = t;
        }
        if let Some(l) = &self.zenoh_listen {
            rt.transport = crate::config::Transport::Zenoh;
            rt.zenoh_listen = Some(l.clone());
        }
        if let Some(d) = &self.remote_keys {
            rt.remote_keys = Some(d.clone());
        }
        if let Some(f) = &self.zenoh_config {
            rt.transport = crate::config::Transport::Zenoh;
            rt.zenoh_config = Some(f.clone());
        }
    }
}

impl FaultArgs {
    /// Sets the faults given; the process faults add to the scenario's.
    fn apply(&self, scn: &mut Scenario) {
        let r = &mut scn.faults;
        if let Some(v) = self.drop_state {
            r.drop_state = v;
        }
        if let Some(v) = self.delay_state {
            r.delay_state = v;
        }
        if self.delay_random {
            r.delay_random = true;
        }
        if let Some(v) = self.drop_commands {
            r.drop_commands = v;
        }
        if let Some(v) = self.corrupt_commands {
            r.corrupt_commands = v;
        }
        if let Some(v) = self.delay_compensation {
            r.delay_compensation = v.into();
        }
        if let Some(v) = self.restart {
            scn.runtime.restart = v;
        }
        scn.runtime.kill_robot.extend_from_slice(&self.kill_robot);
        scn.runtime.stall_robot.extend_from_slice(&self.stall_robot);
    }
}

/// summary.json, the plots and, for an ipc run, the latency histograms.
fn write_run(
    dir: &Path,
    scn: &Scenario,
    summary: &RunSummary,
    series: &Series,
    obstacles: &[shared_types::Obstacle],
) -> Result<(), Failure> {
    write_json(&dir.join("summary.json"), summary)?;
    figures(
        dir,
        obstacles,
        &[RunPlot {
            label: scn.law().name(),
            series,
        }],
    )?;
    if let Some(ipc) = &summary.ipc {
        ipc.write_hlogs(dir)
            .with_context(|| format!("cannot write .hlog files in {}", dir.display()))?;
        crate::report::plots::latency_percentiles(&dir.join("latency.svg"), ipc)?;
    }
    Ok(())
}

/// The exit code of a finished run: 1 for an error or a collision under
/// --fail-on-collision, 130 when interrupted.
fn run_outcome(summary: &RunSummary) -> Result<ExitCode, Failure> {
    if let Some(e) = &summary.error {
        return Err(Failure::Failed(anyhow!("run stopped at tick {}: {e}", summary.ticks)));
    }
    if summary.interrupted {
        eprintln!(
            "sim-process: interrupted at tick {}; partial results written",
            summary.ticks
        );
        return Ok(ExitCode::from(130));
    }
    if summary.stopped_on_collision {
        return Err(Failure::Failed(anyhow!(
            "collision at t = {:.3} s (--fail-on-collision)",
            summary.sim_time_s
        )));
    }
    Ok(ExitCode::SUCCESS)
}

fn opt(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.4}")).unwrap_or_else(|| "–".into())
}

fn print_summary(s: &RunSummary, dir: &Path) {
    println!(
        "{} / {} / {} robots / {} obstacles / {} ticks ({:.1} s)",
        s.scenario, s.avoidance, s.robots, s.obstacles, s.ticks, s.sim_time_s
    );
    println!(
        "  converged: {} (at {} s)   settled: {}   final max speed: {:.4} m/s",
        s.converged,
        opt(s.convergence_time_s),
        s.settled,
        s.final_max_speed_m_s
    );
    println!(
        "  distortion δ: {} ± {}   collisions: {}   min distance robot–obstacle {} m, robot–robot {} m",
        opt(s.distortion.mean),
        opt(s.distortion.std),
        s.collisions,
        opt(s.min_robot_obstacle_distance_m),
        opt(s.min_robot_robot_distance_m)
    );
    let f = &s.faults;
    if f.fallback > 0 || f.robots_lost > 0 || f.commands_unauthenticated > 0 {
        println!(
            "  faults: state dropped {} delayed {} (commands from predicted states {}, no usable state {}), commands dropped {} rejected {} unauthenticated {}, robots lost {} restarted {}, miss policy applied {} ({:.2e})",
            f.state_dropped,
            f.state_delayed,
            f.commands_predicted,
            f.robot_no_input,
            f.commands_dropped,
            f.commands_rejected,
            f.commands_unauthenticated,
            f.robots_lost,
            f.robots_restarted,
            f.fallback,
            f.fallback_ratio
        );
    }
    if let Some(ipc) = &s.ipc {
        let idle = s
            .idle_latency_us
            .map_or(String::new(), |us| format!(", idle CPUs wake within {us} µs"));
        println!(
            "  {} clock, {} robot processes, {}{idle}",
            ipc.clock,
            ipc.processes,
            s.scheduling.as_deref().unwrap_or("default scheduling")
        );
        print!("{}", ipc.table());
    }
    println!("  wrote {}", dir.display());
}

fn montecarlo(m: McArgs) -> Result<ExitCode, Failure> {
    if m.runs == 0 {
        return Err(bad(anyhow!("--runs: must be at least 1")));
    }
    if let Some(k) = m.record_run.filter(|&k| k >= m.runs) {
        return Err(bad(anyhow!(
            "--record-run {k}: runs are numbered 0 to {} (--runs {})",
            m.runs - 1,
            m.runs
        )));
    }
    if let (Some(k), Some(out)) = (m.record_run, &m.out) {
        // before the study, not after it: a recording is never overwritten
        for a in &m.avoidance {
            let f = out.join(record_run_file(k, *a));
            if f.exists() {
                return Err(bad(anyhow!(
                    "--record-run {k}: {} exists (a recording is never overwritten: remove it or give another --out)",
                    f.display()
                )));
            }
        }
    }
    let strategies = &m.avoidance;
    let mut scn = resolve(&m.common, None)?;
    scn.controllers = Controllers::Inproc;
    // every swept scenario checked before the first run
    let mut swept = Vec::new();
    for sw in &m.sweep {
        for &v in &sw.values {
            let mut s = resolve(&m.common, Some(Override::new(sw.key.clone(), v)))?;
            s.controllers = Controllers::Inproc;
            swept.push((sw.key.clone(), v, s));
        }
    }
    let dir = out_dir(m.out.clone())?;
    let total = (strategies.len() * m.runs) as u64 * (1 + swept.len() as u64);
    let pb = bar(total, "montecarlo");
    let tick = || pb.inc(1);
    let started = std::time::Instant::now();
    let main_study = study(&scn, strategies, m.runs, &tick).map_err(bad)?;
    let elapsed = started.elapsed();
    write_json(&dir.join("montecarlo.json"), &main_study)?;
    let table = table_md(&main_study);
    std::fs::write(dir.join("table.md"), &table).with_context(|| format!("cannot write {}", dir.display()))?;
    let mut entries = Vec::new();
    for (key, v, s) in swept {
        let st = study(&s, strategies, m.runs, &tick).map_err(bad)?;
        entries.push(SweepEntry {
            key,
            value: v.as_f64(),
            strategies: st.strategies,
        });
    }
    pb.finish_and_clear();
    if !m.sweep.is_empty() {
        write_sweep(&dir, &m, &entries)?;
    }
    study_figures(&dir.join("figures"), &scn, strategies)?;
    write_worlds(&dir.join("worlds"), &scn, m.runs)?;
    if let Some(k) = m.record_run {
        record_run(&dir, &scn, strategies, k)?;
    }
    print!("{table}");
    println!(
        "{} runs in {:.1} s on {} threads; wrote {}",
        main_study.per_run.len(),
        elapsed.as_secs_f64(),
        rayon::current_num_threads(),
        dir.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn faults_sweep(f: FaultsArgs) -> Result<ExitCode, Failure> {
    use crate::studies::fault_sweep::{faults_md, sweep};
    if f.runs == 0 {
        return Err(bad(anyhow!("--runs: must be at least 1")));
    }
    let mut scn = resolve(&f.common, None)?;
    scn.controllers = f.controllers;
    if let Some(l) = f.avoidance {
        scn.set_law(l);
    }
    // lockstep: the faults, not the machine's load, decide what is late
    scn.runtime.clock = Clock::Lockstep;
    install_ctrlc()?;
    let dir = out_dir(f.out)?;
    let settings = crate::studies::fault_sweep::sweep_settings();
    let pb = bar((settings.len() * f.runs) as u64, "faults");
    let tick = || pb.inc(1);
    let started = std::time::Instant::now();
    let run_one = |s: &Scenario, seed: u64| -> Result<RunSummary, Failure> {
        if INTERRUPTED.load(Ordering::Relaxed) {
            return Err(Failure::Failed(anyhow!("interrupted")));
        }
        if s.controllers == Controllers::Ipc {
            return run_recorded(s, seed, &mut NoSink, false, None).map(|r| r.0);
        }
        Ok(Simulation::new(s, seed).map_err(bad)?.run(&mut NoSink))
    };
    let rows = sweep(&scn, f.runs, scn.controllers == Controllers::Inproc, &run_one, &tick)?;
    pb.finish_and_clear();
    write_json(&dir.join("faults.json"), &rows)?;
    let md = faults_md(&scn, &rows, &scn.controllers.to_string());
    std::fs::write(dir.join("faults.md"), &md).with_context(|| format!("cannot write {}", dir.display()))?;
    for kind in ["drop_state", "delay_state", "drop_commands"] {
        faults_plot(&dir.join(format!("faults-{kind}.svg")), kind, &rows)?;
    }
    print!("{md}");
    println!(
        "{} runs in {:.1} s; wrote {}",
        settings.len() * f.runs,
        started.elapsed().as_secs_f64(),
        dir.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// worlds/seed-S.json for every run of the study (the same world for
/// every law): `run --world` replays any of them.
fn write_worlds(dir: &Path, scn: &Scenario, runs: usize) -> Result<(), Failure> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    for r in 0..runs as u64 {
        let seed = scn.seed.wrapping_add(r);
        let world = crate::world::build(scn, seed).map_err(bad)?;
        write_world(&dir.join(format!("seed-{seed}.json")), scn, seed, &world)?;
    }
    Ok(())
}

/// The recording of run `k` of law `a` in a study's folder.
fn record_run_file(k: usize, a: Law) -> String {
    format!("record-run-{k}-{}.mcap", a.name())
}

/// Run `k` of the study again for every law, recorded into
/// record-run-K-<law>.mcap (the runs are deterministic: the same runs).
fn record_run(dir: &Path, scn: &Scenario, strategies: &[Law], k: usize) -> Result<(), Failure> {
    let seed = scn.seed.wrapping_add(k as u64);
    for &a in strategies {
        let mut s = scn.clone();
        s.set_law(a);
        let sim = Simulation::new(&s, seed).map_err(bad)?;
        let path = dir.join(record_run_file(k, a));
        let mut rec = crate::observe::record::Recorder::start(record_options(
            &s,
            seed,
            sim.obstacles(),
            Some(path.clone()),
            None,
            1,
        ))
        .map_err(|e| Failure::Failed(anyhow!("{e}")))?;
        run_sim(sim, &s, seed, &mut rec, false, None)?;
        rec.finish().map_err(|e| Failure::Failed(anyhow!("{e}")))?;
        println!("recorded run {k} ({}) into {}", a.name(), path.display());
    }
    Ok(())
}

/// sweep.json, sweep.md and a plot per swept key.
fn write_sweep(dir: &Path, m: &McArgs, entries: &[SweepEntry]) -> Result<(), Failure> {
    write_json(&dir.join("sweep.json"), &entries)?;
    std::fs::write(dir.join("sweep.md"), sweep_md(entries, m.runs))
        .with_context(|| format!("cannot write {}", dir.display()))?;
    for sw in &m.sweep {
        let k = &sw.key;
        sweep_plot(&dir.join(format!("sweep-{k}.svg")), k, entries, &m.avoidance)?;
    }
    Ok(())
}

/// Figures 1–5 in `fig_dir` from run 0's seed, every law in the same world.
fn study_figures(fig_dir: &Path, scn: &Scenario, strategies: &[Law]) -> Result<(), Failure> {
    std::fs::create_dir_all(fig_dir).with_context(|| format!("cannot create {}", fig_dir.display()))?;
    let mut recorded = Vec::new();
    let mut obstacles = Vec::new();
    for &a in strategies {
        let mut s = scn.clone();
        s.set_law(a);
        let (_, series, obs) = run_recorded(&s, s.seed, &mut NoSink, false, None)?;
        obstacles = obs;
        recorded.push((a, series));
    }
    let plots: Vec<RunPlot> = recorded
        .iter()
        .map(|(a, s)| RunPlot {
            label: a.name(),
            series: s,
        })
        .collect();
    figures(fig_dir, &obstacles, &plots)?;
    Ok(())
}

/// Collisions, convergence, clearance and δ against one fault's value,
/// with and without delay compensation (the no-fault row at value 0).
fn faults_plot(path: &Path, kind: &str, rows: &[crate::studies::fault_sweep::FaultRow]) -> Result<(), Failure> {
    let curves = |f: fn(&crate::studies::fault_sweep::FaultRow) -> Option<f64>| -> Vec<Curve> {
        [(false, "compensation off"), (true, "compensation on")]
            .iter()
            .map(|&(comp, label)| Curve {
                label,
                points: rows
                    .iter()
                    .filter(|r| r.which.delay_compensation == comp && (r.which.kind == kind || r.which.kind == "none"))
                    .filter_map(|r| f(r).map(|y| (r.which.value, y)))
                    .collect(),
            })
            .collect()
    };
    xy_panels(
        path,
        &format!("Fault sweep: {kind}"),
        kind,
        &[
            ("collision runs", curves(|r| Some(r.collision_runs as f64))),
            ("converged runs", curves(|r| Some(r.converged_runs as f64))),
            ("min distance (m)", curves(|r| r.min_distance_m)),
            ("δ mean", curves(|r| r.distortion_mean)),
            ("missed ratio", curves(|r| Some(r.missed_ratio))),
        ],
    )?;
    Ok(())
}

fn sweep_plot(path: &Path, key: &str, entries: &[SweepEntry], strategies: &[Law]) -> Result<(), Failure> {
    let mine: Vec<&SweepEntry> = entries.iter().filter(|e| e.key == key).collect();
    let curves = |f: fn(&crate::studies::montecarlo::StrategyStats) -> Option<f64>| -> Vec<Curve> {
        strategies
            .iter()
            .map(|a| Curve {
                label: a.name(),
                points: mine
                    .iter()
                    .filter_map(|e| {
                        let row = e.strategies.iter().find(|(n, _)| n == a.name());
                        row.and_then(|(_, st)| f(st)).map(|y| (e.value, y))
                    })
                    .collect(),
            })
            .collect()
    };
    xy_panels(
        path,
        &format!("Sweep over {key}"),
        key,
        &[
            ("δ mean", curves(|s| s.distortion_mean)),
            ("δ median", curves(|s| s.distortion_median)),
            ("converged runs", curves(|s| Some(s.converged_runs as f64))),
            ("collision runs", curves(|s| Some(s.collision_runs as f64))),
            ("min distance (m)", curves(|s| s.min_distance_m)),
        ],
    )?;
    Ok(())
}
