//! What a robot process is and does with one state sample, whatever
//! carries it: its configuration, how it ends, and the robots' side of a
//! state (the stop flag, the sequence rule, the law, the signed commands).
//! [`crate::process`] runs it over shared memory, [`crate::remote`] over
//! Zenoh.

use crate::controller::codec::to_sample;
use crate::controller::faults::{classify, Arrival};
use crate::controller::group::{CommandSink, GroupConfig, RobotGroup};
use crate::transport::auth::Key;
use crate::transport::TransportError;
use gyroswarm_law::control::Command;
use gyroswarm_law::params::{Avoidance, LawParams};
use gyroswarm_law::DynamicsModel;
use serde::{Deserialize, Serialize};
use shared_types::{Obstacle, CMD_HELLO, STATE_ROUND, STATE_STOP};
use std::process::ExitCode;
use std::time::Duration;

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
    /// Send the law's terms with each command (the sim writes a trace or a
    /// recording; absent: on).
    #[serde(default = "terms_default")]
    pub terms: bool,
    /// Reach the sim over Zenoh at this endpoint (`tcp/HOST:PORT`) instead
    /// of iceoryx2 shared memory (docs/zenoh.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zenoh: Option<String>,
    /// A Zenoh configuration file to start from (TLS, authentication).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zenoh_config: Option<std::path::PathBuf>,
}

fn terms_default() -> bool {
    true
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
            terms: self.terms,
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
/// commands, signed, into the caller's sink).
pub(crate) struct Served {
    pub(crate) group: RobotGroup,
    last_seq: Option<u64>,
    first: u32,
    last: u32,
}

impl Served {
    pub(crate) fn new(cfg: &RobotConfig, obstacles: Vec<Obstacle>, key: &Key) -> Self {
        Served {
            group: RobotGroup::new(cfg.group(), obstacles, Some(key.clone())),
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
    /// neighbourhood index of that very sample if it sent one; an answer's
    /// commands go into `out` (one a robot served).
    pub(crate) fn on_state(
        &mut self,
        h: &shared_types::StateHeader,
        robots: &[shared_types::RobotSample],
        view: Option<&gyroswarm_law::grid::GridView<'_>>,
        rx_ns: u64,
        out: &mut impl CommandSink,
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
        if h.flags & STATE_ROUND != 0 {
            self.group.serve_round(h, robots, delivery_ns, out);
        } else {
            self.group.serve_in(view, h, robots, delivery_ns, out);
        }
        Ok(Handled::Answered)
    }
}

/// The hello of every robot served into `out`, signed: the sim then knows
/// the process is ready (or a restarted one has rejoined).
pub(crate) fn hello(cfg: &RobotConfig, key: &Key, out: &mut impl CommandSink) {
    out.clear();
    for j in 0..cfg.count {
        let mut c = to_sample(cfg.first + j, 0, &Command::zero(), 0, 0, 0);
        c.flags = CMD_HELLO;
        out.push(c);
    }
    out.seal(0, Some(key));
}

/// The exit code of a run that ended with `result` (0 stopped or
/// interrupted, 1 the sim is gone or a failure), saying why on stderr as
/// `NAME IDS: …`.
pub(crate) fn exit_code(name: &str, ids: &str, result: Result<End, RuntimeError>) -> ExitCode {
    match result {
        Ok(End::Stopped) | Ok(End::Interrupted) => ExitCode::SUCCESS,
        Ok(End::SimGone) => {
            eprintln!("{name} {ids}: the sim is gone; exiting");
            ExitCode::from(1)
        }
        Err(e) => {
            eprintln!("{name} {ids}: error: {e}");
            ExitCode::from(1)
        }
    }
}
