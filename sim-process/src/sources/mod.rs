//! Where a tick's commands come from ([`CommandSource`]):
//! the law in the sim's own process ([`inproc`]), or robot processes over
//! iceoryx2 shared memory ([`ipc`]: the launcher, the deadline-bounded
//! collection of commands, the pacer).

pub mod inproc;
pub mod ipc;

pub use inproc::{group_config, InProc};

use crate::engine::physics::State;
use gyroswarm_law::Command;
use shared_types::{
    CommandSample, Obstacle, RobotSample, StateHeader, SwarmGlobals, CMD_FALLBACK, CMD_NO_INPUT, CMD_PREDICTED,
    STATE_ROUND,
};

/// A tick's control could not be obtained (the runtime failed).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct RunError(pub String);

/// What a command source sees of a tick.
#[derive(Debug, Clone, Copy)]
pub struct ControlInput<'a> {
    /// Tick k.
    pub tick: u64,
    /// t_k, s.
    pub t: f64,
    /// λ₂ and U^d.
    pub globals: SwarmGlobals,
    /// Every robot as the law sees it.
    pub samples: &'a [RobotSample],
    /// The states (for miss policies).
    pub states: &'a [State],
    /// The static obstacles.
    pub obstacles: &'a [Obstacle],
    /// An estimator round, not the tick's command ([`STATE_ROUND`]).
    pub round: bool,
}

impl ControlInput<'_> {
    /// The state sample's header for this tick: sequence number `seq`,
    /// written at `write_ns`.
    pub fn header(&self, seq: u64, write_ns: u64) -> StateHeader {
        StateHeader {
            seq,
            tick: self.tick,
            sim_time: self.t,
            write_ns,
            globals: self.globals,
            robots: self.samples.len() as u32,
            flags: if self.round { STATE_ROUND } else { 0 },
        }
    }
}

/// Where a tick's commands come from: the law in this process, or robot
/// processes over shared memory.
pub trait CommandSource {
    /// Fills `out` (one per robot) for this tick and sets `got[i]` for each
    /// robot whose controller proposed an input; the others get the miss
    /// policy. `got` arrives all false.
    fn commands(&mut self, input: &ControlInput, out: &mut [Command], got: &mut [bool]) -> Result<(), RunError>;

    /// One extra estimator round on `input` (`input.round`: the tick's
    /// positions, the newest messages): sets `got[i]` and `out[i].estimator`
    /// for each robot whose round answer came (in time); the others' messages
    /// hold. `got` arrives all false. A source that exchanges one round a
    /// tick (the latency harness's baselines) refuses.
    fn estimator_round(&mut self, input: &ControlInput, out: &mut [Command], got: &mut [bool]) -> Result<(), RunError> {
        let _ = (input, out, got);
        Err(RunError("this command source runs one estimator round per tick".into()))
    }

    /// What the robots said of their own commands so far (from the flags of
    /// the commands accepted): answered from a predicted state, or "no
    /// input".
    fn robot_flags(&self) -> RobotFlags {
        RobotFlags::default()
    }

    /// Robots whose controller is gone (empty: none).
    fn lost(&self) -> &[bool] {
        &[]
    }

    /// The last tick's latency (None: the law ran in this process).
    fn tick_latency(&self) -> Option<crate::observe::latency::TickLatency> {
        None
    }

    /// Ends the source (stops processes) and reports on it.
    fn finish(&mut self) -> Option<crate::observe::latency::IpcReport> {
        None
    }
}

/// Counts of command flags, robot-ticks.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RobotFlags {
    /// Commands computed from a state predicted forward by its age.
    pub predicted: u64,
    /// "No input": no usable state (none yet, or older than max_state_age).
    pub no_input: u64,
    /// Commands for which ORCA or the CBF took its fallback.
    pub law_fallbacks: u64,
    /// Sum of the commands' `compute_ns` (the law with its neighbourhood
    /// lookup, timed where it ran), and how many were timed.
    pub compute_ns: u64,
    /// Commands with a `compute_ns` (0: not timed).
    pub timed: u64,
}

impl RobotFlags {
    /// Counts one accepted command's flags and compute time.
    pub fn count(&mut self, c: &CommandSample) {
        self.predicted += u64::from(c.flags & CMD_PREDICTED != 0);
        self.no_input += u64::from(c.flags & CMD_NO_INPUT != 0);
        self.law_fallbacks += u64::from(c.flags & CMD_FALLBACK != 0);
        if c.flags & CMD_NO_INPUT == 0 && c.compute_ns > 0 {
            self.compute_ns += c.compute_ns;
            self.timed += 1;
        }
    }
}
