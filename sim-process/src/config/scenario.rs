//! Scenario files: TOML, parsed with `deny_unknown_fields` into types that
//! hold their own ranges ([`super::bounded`]), then [`Scenario::validate`]d
//! for the rest; either way the error names the key.

use super::bounded::{Finite3, NonNegative, Positive};
use super::choices::{Controllers, Goals, Law};
use gyroswarm_law::dynamics::EARTH_RADIUS;
use gyroswarm_law::{Avoidance, DynamicsModel, LawParams};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// When a run has reached rendezvous (docs/model.md#convergence).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Convergence {
    /// Every robot within this distance of the centroid, m.
    pub converge_radius: Positive,
    /// ... for this long, s.
    pub converge_hold: NonNegative,
    /// Settled: in addition every speed below this, m/s.
    pub converge_speed: Positive,
}

/// A spherical obstacle placed by hand.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SphereSpec {
    /// Centre, m.
    pub center: Finite3,
    /// Radius, m.
    pub radius: Positive,
}

/// A robot's initial state placed by hand.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialState {
    /// Position, m.
    pub position: Finite3,
    /// Velocity, m/s.
    #[serde(default)]
    pub velocity: Finite3,
}

/// A point obstacle placed by hand (in addition to the random ones).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointSpec {
    /// Position, m.
    pub position: Finite3,
}

/// How a multi-process run is paced (docs/model.md#deadlines); `--clock`, `--rate-hz`,
/// `--deadline-us`, `--miss-policy`, `--robots-per-process`, `--restart`,
/// `--kill-robot` and `--stall-robot` override it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Runtime {
    /// `realtime` or `lockstep`.
    pub clock: crate::config::Clock,
    /// Control ticks per wall-clock second (realtime clock); 1/dt runs the
    /// simulation in real time.
    pub rate_hz: f64,
    /// Deadline after the state is published, µs: a robot process must send
    /// its command within it (the CLOCK_MONOTONIC `sent_ns` it stamps on the
    /// command is what counts, however late the sim reads it).
    pub deadline_us: u64,
    /// What the sim applies to every robot without a valid command this tick
    /// (missed, dropped, rejected or "no input"); a lost robot is braked
    /// whatever the policy.
    pub miss_policy: crate::config::MissPolicy,
    /// Robots served by one robot process.
    pub robots_per_process: usize,
    /// Actuator limit ‖u‖ ≤ u_max, N: the sim rejects (and counts) a command
    /// beyond it, or one that is not finite, and applies the miss policy.
    pub u_max: Positive,
    /// Whether the launcher restarts a robot process that died.
    #[serde(default)]
    pub restart: crate::config::Restart,
    /// SCHED_FIFO priority (1–99) of the sim and its robot processes; 0:
    /// the default scheduling. Applies to `run` only (`montecarlo` and
    /// `faults` run in-process on all cores). See [`crate::sources::ipc::sched`].
    #[serde(default, skip_serializing_if = "is_zero")]
    pub rt_priority: u8,
    /// The CPUs' idle states limited, for the run, to those that wake
    /// within this many µs (0: idle CPUs poll); none: as the machine has
    /// them. Applies to `run` only. See
    /// [`crate::sources::ipc::sched::IdleLatency`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub idle_latency_us: Option<u32>,
    /// What carries the samples between the sim and its robot processes.
    #[serde(default, skip_serializing_if = "is_iceoryx2")]
    pub transport: crate::config::Transport,
    /// With `transport = "zenoh"`: the sim's Zenoh endpoint
    /// (`tcp/ADDR:PORT`), where remote robot processes connect too; none:
    /// a free port on 127.0.0.1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zenoh_listen: Option<String>,
    /// With `transport = "zenoh"`: the folder of key files (`sim-process
    /// keys`) of the robot processes the user starts on other hosts.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub remote_keys: Option<std::path::PathBuf>,
    /// With `transport = "zenoh"`: a Zenoh configuration file (JSON5) the
    /// sim and its local robot processes start from (TLS, authentication).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zenoh_config: Option<std::path::PathBuf>,
    /// SIGKILL the process serving robot ID at tick TICK: `"ID@TICK"`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub kill_robot: Vec<crate::config::KillAt>,
    /// SIGSTOP the process serving robot ID at tick TICK for MS ms:
    /// `"ID@TICK:MS"`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub stall_robot: Vec<crate::config::StallAt>,
    /// Whether the law's terms (u^d, σu^a, σb, g, |A|, the gyroscopic
    /// case) travel with each command: a trace or a recording reads them,
    /// nothing else does. Not a scenario key: `run` sets it (on unless it
    /// writes neither); on by default.
    #[serde(skip, default = "law_terms_default")]
    pub law_terms: bool,
}

fn law_terms_default() -> bool {
    true
}

fn is_no_goal(g: &Goals) -> bool {
    *g == Goals::None
}

fn is_iceoryx2(t: &crate::config::Transport) -> bool {
    *t == crate::config::Transport::Iceoryx2
}

fn is_zero(v: &u8) -> bool {
    *v == 0
}

/// One scenario: the world, the swarm, the law and the run length.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name written into the outputs.
    pub name: String,
    /// Seed of the world, the initial positions and the law's perturbations.
    /// Any u64, in a file as on the command line.
    pub seed: u64,
    /// Number of robots N.
    pub robots: usize,
    /// Number of random point obstacles, placed uniformly in the world cube.
    pub obstacles: usize,
    /// Side of the world cube centred on the origin, m.
    pub world_size: Positive,
    /// Random initial positions: side of the cube they are drawn in, m.
    pub init_size: Positive,
    /// Random initial positions: least distance between robot centres, m.
    pub init_min_separation: NonNegative,
    /// Random initial positions: least clearance to any obstacle, m.
    pub init_clearance: NonNegative,
    /// Control period dt (the law's u is held over it), s.
    pub dt: f64,
    /// RK4 substeps inside one control period.
    pub substeps: u32,
    /// Simulated time to run, s (ignored when `ticks` is set).
    pub duration: f64,
    /// Run exactly this many control ticks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ticks: Option<u64>,
    /// Collision-avoidance law.
    pub avoidance: Avoidance,
    /// Each robot's goal besides the rendezvous (absent: none).
    #[serde(default, skip_serializing_if = "is_no_goal")]
    pub goals: Goals,
    /// Where the law runs.
    pub controllers: Controllers,
    /// The robot dynamics.
    pub dynamics: DynamicsModel,
    /// The law's gains and geometry.
    pub law: LawParams,
    /// Rendezvous criteria.
    pub convergence: Convergence,
    /// Multi-process pacing, actuator limit, process faults.
    pub runtime: Runtime,
    /// Injected faults of state samples and commands (absent: none).
    #[serde(default)]
    pub faults: robot_process::controller::faults::FaultRates,
    /// Spherical obstacles placed by hand.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub spheres: Vec<SphereSpec>,
    /// Point obstacles placed by hand.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub points: Vec<PointSpec>,
    /// Initial states placed by hand (one per robot), instead of random ones.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub initial: Vec<InitialState>,
}

/// Why a scenario could not be used. Each message is one line naming the
/// file, the key and the reason.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{path}: cannot read")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The TOML is malformed, a key is unknown or missing, or a value has
    /// the wrong type.
    #[error("{path}:{line}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line of the offending text (0 when unknown).
        line: usize,
        /// The parser's message (it names the key).
        message: String,
    },
    /// A value is out of its range.
    #[error("{path}: key `{key}`: {reason}")]
    Invalid {
        /// The file (or `<command line>`).
        path: PathBuf,
        /// Dotted key.
        key: String,
        /// What is wrong with it.
        reason: String,
    },
}

/// A value problem found by [`Scenario::validate`], before the file is known.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("key `{key}`: {reason}")]
pub struct InvalidKey {
    /// Dotted key.
    pub key: String,
    /// What is wrong.
    pub reason: String,
}

fn bad(key: &str, reason: impl Into<String>) -> InvalidKey {
    InvalidKey {
        key: key.to_string(),
        reason: reason.into(),
    }
}

fn positive(key: &str, v: f64) -> Result<(), InvalidKey> {
    Positive::try_from(v).map(|_| ()).map_err(|reason| bad(key, reason))
}

fn non_negative(key: &str, v: f64) -> Result<(), InvalidKey> {
    NonNegative::try_from(v).map(|_| ()).map_err(|reason| bad(key, reason))
}

fn check_dynamics(d: &DynamicsModel) -> Result<(), InvalidKey> {
    match *d {
        DynamicsModel::DoubleIntegrator { mass, damping } => {
            positive("dynamics.mass", mass)?;
            non_negative("dynamics.damping", damping)
        }
        DynamicsModel::Hill { mass, orbit_radius } | DynamicsModel::Kristiansen { mass, orbit_radius } => {
            positive("dynamics.mass", mass)?;
            positive("dynamics.orbit_radius", orbit_radius)?;
            if orbit_radius <= EARTH_RADIUS {
                return Err(bad(
                    "dynamics.orbit_radius",
                    format!("must exceed Earth's radius {EARTH_RADIUS} m (got {orbit_radius})"),
                ));
            }
            Ok(())
        }
    }
}

/// The most estimator rounds a tick may take (each one a wake-up of every
/// robot process).
pub const MAX_ESTIMATOR_ROUNDS: u32 = 16;

fn check_law(l: &LawParams) -> Result<(), InvalidKey> {
    for (key, v) in [
        ("law.k_r", l.k_r),
        ("law.k_d", l.k_d),
        ("law.k_c", l.k_c),
        ("law.k_p", l.k_p),
        ("law.robot_radius", l.robot_radius),
        ("law.parallel_tol", l.parallel_tol),
    ] {
        non_negative(key, v)?;
    }
    for (key, v) in [
        ("law.comm_radius", l.comm_radius),
        ("law.epsilon", l.epsilon),
        ("law.sensing_radius", l.sensing_radius),
        ("law.k_g", l.k_g),
        ("law.v_max", l.v_max),
        ("law.perturbation", l.perturbation),
        ("law.lambda_floor", l.lambda_floor),
        ("law.estimator_kappa", l.estimator_kappa),
        ("law.estimator_degree_bound", l.estimator_degree_bound),
    ] {
        positive(key, v)?;
    }
    non_negative("law.estimator_error_bound", l.estimator_error_bound)?;
    if !(1..=MAX_ESTIMATOR_ROUNDS).contains(&l.estimator_rounds) {
        return Err(bad(
            "law.estimator_rounds",
            format!("must be in 1..={MAX_ESTIMATOR_ROUNDS} (got {})", l.estimator_rounds),
        ));
    }
    if !(l.delta > 0.0 && l.delta < 1.0) {
        return Err(bad("law.delta", format!("must be in (0, 1) (got {})", l.delta)));
    }
    Ok(())
}

impl Runtime {
    /// The ranges, and that the process faults name robots of the swarm.
    fn check(&self, robots: usize) -> Result<(), InvalidKey> {
        positive("runtime.rate_hz", self.rate_hz)?;
        if self.rate_hz > 100_000.0 {
            return Err(bad(
                "runtime.rate_hz",
                format!("must be at most 100000 (got {})", self.rate_hz),
            ));
        }
        if self.deadline_us == 0 {
            return Err(bad("runtime.deadline_us", "must be at least 1"));
        }
        if self.robots_per_process == 0 {
            return Err(bad("runtime.robots_per_process", "must be at least 1"));
        }
        if self.rt_priority > 99 {
            return Err(bad(
                "runtime.rt_priority",
                format!("must be 0 (default scheduling) or 1..=99 (got {})", self.rt_priority),
            ));
        }
        if let Some(us) = self
            .idle_latency_us
            .filter(|&us| us > crate::sources::ipc::sched::IDLE_LATENCY_MAX_US)
        {
            return Err(bad(
                "runtime.idle_latency_us",
                format!(
                    "must be at most {} µs (got {us})",
                    crate::sources::ipc::sched::IDLE_LATENCY_MAX_US
                ),
            ));
        }
        if let Some(l) = &self.zenoh_listen {
            if self.transport != crate::config::Transport::Zenoh {
                return Err(bad("runtime.zenoh_listen", "needs runtime.transport = \"zenoh\""));
            }
            let addr = l.strip_prefix("tcp/").or_else(|| l.strip_prefix("tls/"));
            if addr.is_none_or(|a| a.parse::<std::net::SocketAddr>().is_err()) {
                return Err(bad(
                    "runtime.zenoh_listen",
                    format!("must be tcp/ADDR:PORT or tls/ADDR:PORT with a numeric address (got {l:?})"),
                ));
            }
            if l.starts_with("tls/") && self.zenoh_config.is_none() {
                return Err(bad(
                    "runtime.zenoh_listen",
                    "a tls/ endpoint needs runtime.zenoh_config (--zenoh-config) with its certificates (docs/zenoh.md)",
                ));
            }
        }
        if self.zenoh_config.is_some() && self.transport != crate::config::Transport::Zenoh {
            return Err(bad("runtime.zenoh_config", "needs runtime.transport = \"zenoh\""));
        }
        if self.remote_keys.is_some() && self.transport != crate::config::Transport::Zenoh {
            return Err(bad("runtime.remote_keys", "needs runtime.transport = \"zenoh\""));
        }
        let kills = self.kill_robot.iter().map(|k| ("runtime.kill_robot", k.robot));
        let stalls = self.stall_robot.iter().map(|k| ("runtime.stall_robot", k.robot));
        for (key, robot) in kills.chain(stalls) {
            if robot as usize >= robots {
                return Err(bad(key, format!("robot {robot} of {robots} robots")));
            }
        }
        Ok(())
    }
}

fn check_faults(f: &robot_process::controller::faults::FaultRates) -> Result<(), InvalidKey> {
    for (key, p) in [
        ("faults.drop_state", f.drop_state),
        ("faults.drop_commands", f.drop_commands),
        ("faults.corrupt_commands", f.corrupt_commands),
    ] {
        if !(0.0..=1.0).contains(&p) {
            return Err(bad(key, format!("is a probability: 0..=1 (got {p})")));
        }
    }
    if f.delay_state > f.max_state_age {
        return Err(bad(
            "faults.delay_state",
            format!(
                "{} ticks is older than faults.max_state_age = {}: no sample would be used",
                f.delay_state, f.max_state_age
            ),
        ));
    }
    // a robot keeps max_state_age + 1 copies of the state
    if f.max_state_age > 1000 {
        return Err(bad("faults.max_state_age", "must be at most 1000 ticks"));
    }
    Ok(())
}

/// Largest swarm a scenario may ask for.
pub const MAX_ROBOTS: usize = 65_536;
/// Largest number of random obstacles.
pub const MAX_OBSTACLES: usize = 10_000_000;

impl Scenario {
    /// Checks what the types do not: the ranges of the fields that other
    /// crates own or that code sets by hand, and the checks across fields.
    /// The first problem names its key.
    pub fn validate(&self) -> Result<(), InvalidKey> {
        if self.name.trim().is_empty() {
            return Err(bad("name", "must not be empty"));
        }
        if self.robots == 0 || self.robots > MAX_ROBOTS {
            return Err(bad("robots", format!("must be 1..={MAX_ROBOTS} (got {})", self.robots)));
        }
        if self.obstacles > MAX_OBSTACLES {
            return Err(bad("obstacles", format!("must be at most {MAX_OBSTACLES}")));
        }
        if self.init_size > self.world_size {
            return Err(bad("init_size", "must not exceed world_size"));
        }
        positive("dt", self.dt)?;
        if self.substeps == 0 || self.substeps > 10_000 {
            return Err(bad("substeps", format!("must be 1..=10000 (got {})", self.substeps)));
        }
        match self.ticks {
            Some(0) => return Err(bad("ticks", "must be at least 1")),
            Some(_) => {}
            None => positive("duration", self.duration)?,
        }
        check_dynamics(&self.dynamics)?;
        check_law(&self.law)?;
        self.runtime.check(self.robots)?;
        check_faults(&self.faults)?;
        if !self.initial.is_empty() && self.initial.len() != self.robots {
            return Err(bad(
                "initial",
                format!("has {} entries but robots = {}", self.initial.len(), self.robots),
            ));
        }
        Ok(())
    }

    /// The law's parameters with the mass taken from the dynamics model.
    pub fn law_params(&self) -> LawParams {
        use gyroswarm_law::Dynamics;
        LawParams {
            mass: self.dynamics.mass(),
            dt: self.dt,
            ..self.law
        }
    }

    /// The law run: the avoidance law, and for the gyroscopic one its
    /// activation (`gyroscopic-approaching` in the outputs).
    pub fn law(&self) -> Law {
        Law::of(self.avoidance, self.law.activation)
    }

    /// Sets the avoidance law (and for the gyroscopic one its activation).
    pub fn set_law(&mut self, law: Law) {
        self.avoidance = law.avoidance();
        if law.avoidance() == Avoidance::Gyroscopic {
            self.law.activation = law.activation();
        }
    }

    /// Number of control ticks the run lasts.
    pub fn total_ticks(&self) -> u64 {
        self.ticks
            .unwrap_or_else(|| (self.duration / self.dt).round().max(1.0) as u64)
    }

    /// The scenario as TOML (for `check`).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# cannot render: {e}\n"))
    }
}

fn line_of(text: &str, offset: usize) -> usize {
    text.get(..offset.min(text.len()))
        .map(|s| s.bytes().filter(|&b| b == b'\n').count() + 1)
        .unwrap_or(0)
}

/// The dotted key written on 1-based `line` of `text` (its table header
/// included), when that line is a `key = value` line.
fn key_at(text: &str, line: usize) -> Option<String> {
    let lines: Vec<&str> = text.lines().collect();
    let here = lines.get(line.checked_sub(1)?)?;
    let (key, _) = here.split_once('=')?;
    let key = key.trim();
    let table = lines[..line - 1]
        .iter()
        .rev()
        .map(|l| l.split('#').next().unwrap_or_default().trim())
        .find(|l| l.starts_with('['))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim().to_string());
    Some(match table {
        Some(t) if !t.is_empty() => format!("{t}.{key}"),
        _ => key.to_string(),
    })
}

/// A number given for a scenario key on the command line, kept as it was
/// written: an integer literal stays an exact integer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Number {
    /// An integer literal (`8`, `-3`, `18446744073709551615`); i128 holds
    /// every i64 and every u64.
    Int(i128),
    /// Any other number (`0.5`, `1e3`, `8.0`, `inf`).
    Float(f64),
}

impl Number {
    /// The value as an f64 (exact for integers up to 2^53): what a float key
    /// gets, and what `sweep.json` and the sweep plots show.
    pub fn as_f64(self) -> f64 {
        match self {
            Number::Int(i) => i as f64,
            Number::Float(f) => f,
        }
    }
}

impl FromStr for Number {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let s = s.trim();
        if let Ok(i) = s.parse::<i128>() {
            return Ok(Number::Int(i));
        }
        s.parse::<f64>()
            .map(Number::Float)
            .map_err(|_| format!("`{s}` is not a number"))
    }
}

impl fmt::Display for Number {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Number::Int(i) => write!(f, "{i}"),
            Number::Float(x) => write!(f, "{x:?}"),
        }
    }
}

impl From<u64> for Number {
    fn from(v: u64) -> Self {
        Number::Int(i128::from(v))
    }
}

impl From<f64> for Number {
    fn from(v: f64) -> Self {
        Number::Float(v)
    }
}

/// `KEY = VALUE` set on a scenario before it is validated (`--robots`,
/// `--sweep KEY=V1,…`). KEY is dotted (`law.k_p`) or a bare key found at the
/// top level or in exactly one table. The value takes the type the key has
/// in the file: an integer key takes an integer literal only (`1.5` and
/// `4.0` are refused), a float key any number. `seed` takes any u64: wider
/// than the i64 of a `toml::Value` integer, it is set on the parsed scenario
/// instead of in the table.
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    /// The key as given.
    pub key: String,
    /// Its new value.
    pub value: Number,
}

impl Override {
    /// `key = value`.
    pub fn new(key: impl Into<String>, value: impl Into<Number>) -> Self {
        Override {
            key: key.into(),
            value: value.into(),
        }
    }
}

/// Reads and parses a scenario file, applies `sets`, and validates it.
pub fn load(path: &Path, sets: &[Override]) -> Result<Scenario, ScenarioError> {
    let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse(path, &text, sets)
}

/// [`load`] on text already read.
pub fn parse(path: &Path, text: &str, sets: &[Override]) -> Result<Scenario, ScenarioError> {
    let de = toml::Deserializer::parse(text).map_err(|e| file_error(path, text, None, e))?;
    let mut scn: Scenario = by_path(de).map_err(|(key, e)| file_error(path, text, key, e))?;
    if !sets.is_empty() {
        scn = with_overrides(path, &scn, sets)?;
    }
    scn.validate().map_err(|e| ScenarioError::Invalid {
        path: path.to_path_buf(),
        key: e.key,
        reason: e.reason,
    })?;
    Ok(scn)
}

/// Deserializes a scenario; an error comes with the dotted path of the key
/// it is about (`law.k_g`, `spheres[1].radius`), None at the top.
fn by_path<'de, D: serde::Deserializer<'de>>(de: D) -> Result<Scenario, (Option<String>, D::Error)> {
    serde_path_to_error::deserialize(de).map_err(|e| {
        let key = Some(e.path().to_string()).filter(|k| k != ".");
        (key, e.into_inner())
    })
}

fn message(e: &toml::de::Error) -> String {
    e.message().replace('\n', " ").trim().to_string()
}

/// A TOML or type error in the file at its line, naming the key: the path
/// serde took, or for a syntax error the key written on that line.
fn file_error(path: &Path, text: &str, key: Option<String>, e: toml::de::Error) -> ScenarioError {
    let line = e.span().map(|s| line_of(text, s.start)).unwrap_or(0);
    let message = message(&e);
    let message = match key.or_else(|| key_at(text, line)) {
        Some(k) if !message.contains(&k) => format!("key `{k}`: {message}"),
        _ => message,
    };
    ScenarioError::Parse {
        path: path.to_path_buf(),
        line,
        message,
    }
}

/// `scn` with `sets` applied. They are set in `scn` serialized, so that each
/// key has its field's type whatever the file wrote (`duration = 120` is
/// still a float key); the seed, a u64 wider than a `toml::Value` integer
/// (i64), is kept out of the table.
fn with_overrides(path: &Path, scn: &Scenario, sets: &[Override]) -> Result<Scenario, ScenarioError> {
    let invalid = |key: String, reason: String| ScenarioError::Invalid {
        path: path.to_path_buf(),
        key,
        reason,
    };
    let mut table = toml::Table::try_from(Scenario { seed: 0, ..scn.clone() }).map_err(|e| ScenarioError::Parse {
        path: path.to_path_buf(),
        line: 0,
        message: format!("cannot apply the command line's keys: {e}"),
    })?;
    let mut seed = scn.seed;
    for o in sets {
        if let Some(s) = set_typed(&mut table, &o.key, o.value).map_err(|reason| invalid(o.key.clone(), reason))? {
            seed = s;
        }
    }
    let mut out = by_path(toml::Value::Table(table))
        .map_err(|(key, e)| invalid(key.unwrap_or_else(|| ".".to_string()), message(&e)))?;
    out.seed = seed;
    Ok(out)
}

/// Resolves a key: `a.b` as written, or a bare key found at the top level or
/// in exactly one sub-table. Returns the dotted path.
pub fn resolve_key(table: &toml::Table, key: &str) -> Result<Vec<String>, String> {
    if key.contains('.') {
        return Ok(key.split('.').map(str::to_string).collect());
    }
    if table.contains_key(key) {
        return Ok(vec![key.to_string()]);
    }
    let found: Vec<&String> = table
        .iter()
        .filter_map(|(k, v)| v.as_table().filter(|t| t.contains_key(key)).map(|_| k))
        .collect();
    match found.as_slice() {
        [one] => Ok(vec![(*one).clone(), key.to_string()]),
        [] => Err("no such key in the scenario".to_string()),
        _ => Err(format!("ambiguous: found in {found:?}; write it as table.key")),
    }
}

/// Sets `value` at `key` in `table`, typed by the value there (see
/// [`Override`]); a seed is returned instead, to be set on the scenario.
fn set_typed(table: &mut toml::Table, key: &str, value: Number) -> Result<Option<u64>, String> {
    let path = resolve_key(table, key)?;
    if path == ["seed"] {
        return match value {
            Number::Int(i) => u64::try_from(i).map(Some).map_err(|_| format!("is a u64; {i} is not")),
            Number::Float(_) => Err(format!("is an integer; {value} is not")),
        };
    }
    let (last, parents) = path.split_last().ok_or("empty key")?;
    let mut t = table;
    for p in parents {
        t = t
            .get_mut(p)
            .and_then(|v| v.as_table_mut())
            .ok_or_else(|| format!("`{p}` is not a table"))?;
    }
    let slot = t.get_mut(last).ok_or("no such key in the scenario")?;
    *slot = match (&slot, value) {
        (toml::Value::Integer(_), Number::Int(i)) => {
            toml::Value::Integer(i64::try_from(i).map_err(|_| format!("{i} is out of range (at most {})", i64::MAX))?)
        }
        (toml::Value::Integer(_), Number::Float(_)) => return Err(format!("is an integer; {value} is not")),
        (toml::Value::Float(_), v) => toml::Value::Float(v.as_f64()),
        _ => return Err("is not numeric".to_string()),
    };
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> String {
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/paper.toml")).unwrap_or_default()
    }

    #[test]
    fn paper_scenario_parses_and_validates() {
        let s = parse(Path::new("paper.toml"), &paper(), &[]).unwrap();
        assert_eq!(s.robots, 4);
        assert_eq!(s.obstacles, 150);
    }

    #[test]
    fn unknown_key_is_named_with_its_line() {
        let text = paper().replacen("sensing_radius", "sensing_radiu", 1);
        let e = parse(Path::new("x.toml"), &text, &[]).unwrap_err().to_string();
        assert!(e.contains("sensing_radiu"), "{e}");
        assert!(e.starts_with("x.toml:"), "{e}");
        assert!(!e.contains('\n'));
    }

    #[test]
    fn syntax_error_names_the_key_under_a_commented_header() {
        let text = paper().replacen("miss_policy = \"hold\"", "miss_policy = hold", 1);
        let e = parse(Path::new("x.toml"), &text, &[]).unwrap_err().to_string();
        assert!(e.contains("key `runtime.miss_policy`"), "{e}");
    }

    #[test]
    fn out_of_range_value_names_the_key() {
        let e = parse(Path::new("x.toml"), &paper(), &[Override::new("sensing_radius", -1.0)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("law.sensing_radius") && e.contains("> 0"), "{e}");
    }

    #[test]
    fn sweep_keys_resolve_bare_and_dotted() {
        let s = parse(
            Path::new("x.toml"),
            &paper(),
            &[Override::new("sensing_radius", 0.7), Override::new("obstacles", 20_u64)],
        )
        .unwrap();
        assert_eq!(s.law.sensing_radius, 0.7);
        assert_eq!(s.obstacles, 20);
        let e = parse(Path::new("x.toml"), &paper(), &[Override::new("obstacles", 2.5)]).unwrap_err();
        assert!(e.to_string().contains("integer"), "{e}");
        let e = parse(Path::new("x.toml"), &paper(), &[Override::new("nope", 1.0)]).unwrap_err();
        assert!(e.to_string().contains("no such key"), "{e}");
    }

    fn with(key: &str, value: &str) -> Result<Scenario, String> {
        let n: Number = value.parse()?;
        parse(Path::new("x.toml"), &paper(), &[Override::new(key, n)]).map_err(|e| e.to_string())
    }

    #[test]
    fn overrides_take_the_type_of_their_key() {
        // a u64 seed takes every u64, beyond i64 and f64's 2^53
        assert_eq!(with("seed", "18446744073709551615").map(|s| s.seed), Ok(u64::MAX));
        assert_eq!(
            with("seed", "9007199254740993").map(|s| s.seed),
            Ok(9_007_199_254_740_993)
        );
        for bad in ["-1", "18446744073709551616", "1.5", "1e300"] {
            let e = with("seed", bad).unwrap_err();
            assert!(e.contains("key `seed`") && e.contains(bad), "{e}");
        }
        // integer keys take integer literals only
        assert_eq!(with("robots", "8").map(|s| s.robots), Ok(8));
        for bad in ["8.5", "4.0", "1e3", "inf"] {
            let e = with("robots", bad).unwrap_err();
            assert!(e.contains("key `robots`") && e.contains("is an integer"), "{e}");
        }
        let e = with("robots", "-1").unwrap_err();
        assert!(e.contains("robots"), "{e}");
        let e = with("substeps", "99999999999999999999").unwrap_err();
        assert!(e.contains("substeps") && e.contains("out of range"), "{e}");
        // float keys take any number
        assert_eq!(with("k_p", "2").map(|s| s.law.k_p), Ok(2.0));
        assert_eq!(with("law.k_p", "0.25").map(|s| s.law.k_p), Ok(0.25));
        assert_eq!(with("duration", "1e2").map(|s| s.duration), Ok(100.0));
        // not numeric, or no such key
        assert!(with("name", "1").unwrap_err().contains("not numeric"));
        assert!(with("law.connectivity", "1").unwrap_err().contains("not numeric"));
        assert!(with("law.nope", "1").is_err());
        assert!("abc".parse::<Number>().unwrap_err().contains("`abc` is not a number"));
    }

    #[test]
    fn overrides_type_by_the_field_not_by_the_file() {
        // an integer literal in the file is still a float key
        let text = paper().replacen("duration = 120.0", "duration = 120", 1);
        let s = parse(Path::new("x.toml"), &text, &[Override::new("duration", 60.5)]).unwrap();
        assert_eq!(s.duration, 60.5);
        // a seed beyond i64 in the file survives an override of another key
        let text = paper().replacen("seed = 1 ", "seed = 18446744073709551615 ", 1);
        let s = parse(Path::new("x.toml"), &text, &[Override::new("robots", 5_u64)]).unwrap();
        assert_eq!((s.seed, s.robots), (u64::MAX, 5));
        // setting a key to its own value changes nothing
        let plain = parse(Path::new("x.toml"), &paper(), &[]).unwrap();
        let same = parse(Path::new("x.toml"), &paper(), &[Override::new("k_p", plain.law.k_p)]).unwrap();
        assert_eq!(plain, same);
        // [faults] is absent from the file: its keys can be set all the same
        let start = paper().find("[faults]").unwrap();
        let end = paper().find("[convergence]").unwrap();
        let text = format!("{}{}", &paper()[..start], &paper()[end..]);
        let s = parse(Path::new("x.toml"), &text, &[Override::new("drop_state", 0.25)]).unwrap();
        assert_eq!(s.faults.drop_state, 0.25);
    }
}
