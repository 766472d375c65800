//! What a run observes of itself: per-tick [`metrics`] (distances,
//! collisions, δ, convergence, energy), the [`series`] behind the figures,
//! the [`trace`] (`trace.csv`), the latency histograms of a multi-process
//! run ([`latency`]) and the run's [`summary`] (`summary.json`).

pub mod latency;
pub mod metrics;
pub mod series;
pub mod summary;
pub mod trace;
