//! What a run observes of itself: per-tick [`metrics`] (distances,
//! collisions, δ, convergence, energy), the [`series`] behind the figures,
//! the [`trace`] (`trace.csv`), the [`record`]ing for a viewer (MCAP, live), the latency histograms of a multi-process
//! run ([`latency`]) and the run's [`summary`] (`summary.json`).

pub mod latency;
pub mod metrics;
pub mod record;
pub mod series;
pub mod summary;
pub mod trace;

use crate::engine::physics::State;
use gyroswarm_law::Command;
use metrics::Distances;
use shared_types::SwarmGlobals;

/// What a sink sees of one tick.
#[derive(Debug, Clone, Copy)]
pub struct TickView<'a> {
    /// Tick index k.
    pub tick: u64,
    /// t_k, s.
    pub t: f64,
    /// The states the commands were computed from.
    pub states: &'a [State],
    /// The commands.
    pub commands: &'a [Command],
    /// λ₂ and U^d.
    pub globals: SwarmGlobals,
    /// U^d + K, J.
    pub energy: f64,
    /// Clearances of this state.
    pub distances: Distances,
    /// Robots whose own controller's command is applied this tick (false:
    /// the miss policy's, or a lost robot's brake).
    pub answered: &'a [bool],
    /// Robots whose controller is gone (empty: none).
    pub lost: &'a [bool],
    /// The tick's latency, for a multi-process run.
    pub latency: Option<latency::TickLatency>,
    /// The least and largest λ̂₂ over the robots' estimators (`lambda2 =
    /// estimated`); `globals.lambda2` is the exact value beside it.
    pub lambda2_estimate: Option<(f64, f64)>,
}

/// Receives every tick (a trace writer, a plot recorder).
pub trait Sink {
    /// Called once per tick, after the commands are computed and before
    /// the physics step.
    fn tick(&mut self, view: &TickView);
}

/// A sink that keeps nothing.
pub struct NoSink;

impl Sink for NoSink {
    fn tick(&mut self, _view: &TickView) {}
}
