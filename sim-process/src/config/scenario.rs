//! Scenario files: TOML, parsed with `deny_unknown_fields`, then
//! [`Scenario::validate`]d into a typed error that names the key.

use super::choices::Controllers;
use gyroswarm_law::dynamics::EARTH_RADIUS;
use gyroswarm_law::{Avoidance, DynamicsModel, LawParams};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// When a run has reached rendezvous (docs/model.md#convergence).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Convergence {
    /// Every robot within this distance of the centroid, m.
    pub converge_radius: f64,
    /// ... for this long, s.
    pub converge_hold: f64,
    /// Settled: in addition every speed below this, m/s.
    pub converge_speed: f64,
}

/// A spherical obstacle placed by hand.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SphereSpec {
    /// Centre, m.
    pub center: [f64; 3],
    /// Radius, m.
    pub radius: f64,
}

/// A robot's initial state placed by hand.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialState {
    /// Position, m.
    pub position: [f64; 3],
    /// Velocity, m/s.
    #[serde(default)]
    pub velocity: [f64; 3],
}

/// A point obstacle placed by hand (in addition to the random ones).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointSpec {
    /// Position, m.
    pub position: [f64; 3],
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
    /// Time after the state is published by which a command must arrive, µs.
    pub deadline_us: u64,
    /// What the sim applies for a robot whose command missed the deadline.
    pub miss_policy: crate::config::MissPolicy,
    /// Robots served by one robot process.
    pub robots_per_process: usize,
    /// Actuator limit ‖u‖ ≤ u_max, N: the sim rejects (and counts) a command
    /// beyond it, or one that is not finite, and applies the miss policy.
    pub u_max: f64,
    /// Whether the launcher restarts a robot process that died.
    #[serde(default)]
    pub restart: crate::config::Restart,
    /// SCHED_FIFO priority (1–99) of the sim and its robot processes; 0:
    /// the default scheduling. Applies to `run` only (`montecarlo` and
    /// `faults` run in-process on all cores). See [`crate::sources::ipc::sched`].
    #[serde(default, skip_serializing_if = "is_zero")]
    pub rt_priority: u8,
    /// SIGKILL the process serving robot ID at tick TICK: `"ID@TICK"`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub kill_robot: Vec<crate::config::KillAt>,
    /// SIGSTOP the process serving robot ID at tick TICK for MS ms:
    /// `"ID@TICK:MS"`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub stall_robot: Vec<crate::config::StallAt>,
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
    pub seed: u64,
    /// Number of robots N.
    pub robots: usize,
    /// Number of random point obstacles, placed uniformly in the world cube.
    pub obstacles: usize,
    /// Side of the world cube centred on the origin, m.
    pub world_size: f64,
    /// Random initial positions: side of the cube they are drawn in, m.
    pub init_size: f64,
    /// Random initial positions: least distance between robot centres, m.
    pub init_min_separation: f64,
    /// Random initial positions: least clearance to any obstacle, m.
    pub init_clearance: f64,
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
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(bad(key, format!("must be a finite number > 0 (got {v})")))
    }
}

fn non_negative(key: &str, v: f64) -> Result<(), InvalidKey> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(bad(key, format!("must be a finite number >= 0 (got {v})")))
    }
}

fn finite3(key: &str, v: [f64; 3]) -> Result<(), InvalidKey> {
    if v.iter().all(|c| c.is_finite()) {
        Ok(())
    } else {
        Err(bad(key, format!("must be three finite numbers (got {v:?})")))
    }
}

/// Largest swarm a scenario may ask for.
pub const MAX_ROBOTS: usize = 65_536;
/// Largest number of random obstacles.
pub const MAX_OBSTACLES: usize = 10_000_000;

impl Scenario {
    /// Checks every value's range; the first problem names its key.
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
        positive("world_size", self.world_size)?;
        positive("init_size", self.init_size)?;
        if self.init_size > self.world_size {
            return Err(bad("init_size", "must not exceed world_size"));
        }
        non_negative("init_min_separation", self.init_min_separation)?;
        non_negative("init_clearance", self.init_clearance)?;
        positive("dt", self.dt)?;
        if self.substeps == 0 || self.substeps > 10_000 {
            return Err(bad("substeps", format!("must be 1..=10000 (got {})", self.substeps)));
        }
        match self.ticks {
            Some(0) => return Err(bad("ticks", "must be at least 1")),
            Some(_) => {}
            None => positive("duration", self.duration)?,
        }
        match self.dynamics {
            DynamicsModel::DoubleIntegrator { mass, damping } => {
                positive("dynamics.mass", mass)?;
                non_negative("dynamics.damping", damping)?;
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
            }
        }
        let l = &self.law;
        non_negative("law.k_r", l.k_r)?;
        non_negative("law.k_d", l.k_d)?;
        non_negative("law.k_c", l.k_c)?;
        positive("law.comm_radius", l.comm_radius)?;
        if !(l.delta > 0.0 && l.delta < 1.0) {
            return Err(bad("law.delta", format!("must be in (0, 1) (got {})", l.delta)));
        }
        positive("law.epsilon", l.epsilon)?;
        positive("law.sensing_radius", l.sensing_radius)?;
        positive("law.k_g", l.k_g)?;
        positive("law.v_max", l.v_max)?;
        non_negative("law.k_p", l.k_p)?;
        non_negative("law.robot_radius", l.robot_radius)?;
        positive("law.perturbation", l.perturbation)?;
        non_negative("law.parallel_tol", l.parallel_tol)?;
        positive("law.lambda_floor", l.lambda_floor)?;
        let r = &self.runtime;
        positive("runtime.rate_hz", r.rate_hz)?;
        if r.rate_hz > 100_000.0 {
            return Err(bad(
                "runtime.rate_hz",
                format!("must be at most 100000 (got {})", r.rate_hz),
            ));
        }
        if r.deadline_us == 0 {
            return Err(bad("runtime.deadline_us", "must be at least 1"));
        }
        if r.robots_per_process == 0 {
            return Err(bad("runtime.robots_per_process", "must be at least 1"));
        }
        positive("runtime.u_max", r.u_max)?;
        if r.rt_priority > 99 {
            return Err(bad(
                "runtime.rt_priority",
                format!("must be 0 (default scheduling) or 1..=99 (got {})", r.rt_priority),
            ));
        }
        for k in &r.kill_robot {
            if k.robot as usize >= self.robots {
                return Err(bad(
                    "runtime.kill_robot",
                    format!("robot {} of {} robots", k.robot, self.robots),
                ));
            }
        }
        for k in &r.stall_robot {
            if k.robot as usize >= self.robots {
                return Err(bad(
                    "runtime.stall_robot",
                    format!("robot {} of {} robots", k.robot, self.robots),
                ));
            }
        }
        let f = &self.faults;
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
        let c = &self.convergence;
        positive("convergence.converge_radius", c.converge_radius)?;
        non_negative("convergence.converge_hold", c.converge_hold)?;
        positive("convergence.converge_speed", c.converge_speed)?;
        for (i, s) in self.spheres.iter().enumerate() {
            finite3(&format!("spheres[{i}].center"), s.center)?;
            positive(&format!("spheres[{i}].radius"), s.radius)?;
        }
        for (i, p) in self.points.iter().enumerate() {
            finite3(&format!("points[{i}].position"), p.position)?;
        }
        if !self.initial.is_empty() && self.initial.len() != self.robots {
            return Err(bad(
                "initial",
                format!("has {} entries but robots = {}", self.initial.len(), self.robots),
            ));
        }
        for (i, s) in self.initial.iter().enumerate() {
            finite3(&format!("initial[{i}].position"), s.position)?;
            finite3(&format!("initial[{i}].velocity"), s.velocity)?;
        }
        Ok(())
    }

    /// The law's parameters with the mass taken from the dynamics model.
    pub fn law_params(&self) -> LawParams {
        use gyroswarm_law::Dynamics;
        LawParams {
            mass: self.dynamics.mass(),
            ..self.law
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
        .map(|l| l.trim())
        .find(|l| l.starts_with('['))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim().to_string());
    Some(match table {
        Some(t) if !t.is_empty() => format!("{t}.{key}"),
        _ => key.to_string(),
    })
}

/// Reads and parses a scenario file, applies `sets` (dotted or unique bare
/// keys with numeric values, as `--sweep` uses them), and validates it.
pub fn load(path: &Path, sets: &[(String, f64)]) -> Result<Scenario, ScenarioError> {
    let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse(path, &text, sets)
}

/// [`load`] on text already read.
pub fn parse(path: &Path, text: &str, sets: &[(String, f64)]) -> Result<Scenario, ScenarioError> {
    let parse_err = |e: toml::de::Error| {
        let line = e.span().map(|s| line_of(text, s.start)).unwrap_or(0);
        let message = e.message().replace('\n', " ").trim().to_string();
        let message = match key_at(text, line) {
            Some(k) if !message.contains(&k) => format!("key `{k}`: {message}"),
            _ => message,
        };
        ScenarioError::Parse {
            path: path.to_path_buf(),
            line,
            message,
        }
    };
    let mut scn: Scenario = toml::from_str(text).map_err(parse_err)?;
    if !sets.is_empty() {
        let mut table: toml::Table = toml::from_str(text).map_err(parse_err)?;
        for (key, value) in sets {
            set_numeric(&mut table, key, *value).map_err(|reason| ScenarioError::Invalid {
                path: path.to_path_buf(),
                key: key.clone(),
                reason,
            })?;
        }
        scn = toml::Value::Table(table)
            .try_into()
            .map_err(|e: toml::de::Error| ScenarioError::Parse {
                path: path.to_path_buf(),
                line: 0,
                message: e.message().replace('\n', " ").trim().to_string(),
            })?;
    }
    scn.validate().map_err(|e| ScenarioError::Invalid {
        path: path.to_path_buf(),
        key: e.key,
        reason: e.reason,
    })?;
    Ok(scn)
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

fn set_numeric(table: &mut toml::Table, key: &str, value: f64) -> Result<(), String> {
    let path = resolve_key(table, key)?;
    let (last, parents) = path.split_last().ok_or("empty key")?;
    let mut t = table;
    for p in parents {
        t = t
            .get_mut(p)
            .and_then(|v| v.as_table_mut())
            .ok_or_else(|| format!("`{p}` is not a table"))?;
    }
    let slot = t.get_mut(last).ok_or("no such key in the scenario")?;
    *slot = match slot {
        toml::Value::Integer(_) => {
            if value.fract() != 0.0 || !value.is_finite() {
                return Err(format!("is an integer; {value} is not"));
            }
            toml::Value::Integer(value as i64)
        }
        toml::Value::Float(_) => toml::Value::Float(value),
        _ => return Err("is not numeric".to_string()),
    };
    Ok(())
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
    fn out_of_range_value_names_the_key() {
        let e = parse(Path::new("x.toml"), &paper(), &[("sensing_radius".into(), -1.0)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("law.sensing_radius") && e.contains("> 0"), "{e}");
    }

    #[test]
    fn sweep_keys_resolve_bare_and_dotted() {
        let s = parse(
            Path::new("x.toml"),
            &paper(),
            &[("sensing_radius".into(), 0.7), ("obstacles".into(), 20.0)],
        )
        .unwrap();
        assert_eq!(s.law.sensing_radius, 0.7);
        assert_eq!(s.obstacles, 20);
        let e = parse(Path::new("x.toml"), &paper(), &[("obstacles".into(), 2.5)]).unwrap_err();
        assert!(e.to_string().contains("integer"), "{e}");
        let e = parse(Path::new("x.toml"), &paper(), &[("nope".into(), 1.0)]).unwrap_err();
        assert!(e.to_string().contains("no such key"), "{e}");
    }
}
