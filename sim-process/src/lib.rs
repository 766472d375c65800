//! gyroswarm's physics process: dynamics integration, the world, scenario
//! files, metrics, the in-process run loop, Monte-Carlo studies and plots.
//!
//! The dynamics models themselves live in `gyroswarm_law::dynamics`
//! (re-exported here), because the controller needs the same model for
//! gravity compensation.

pub mod cli;
pub mod engine;
pub mod faults;
pub mod ipc;
pub mod latency;
pub mod metrics;
pub mod montecarlo;
pub mod physics;
pub mod plots;
pub mod scenario;
pub mod sched;
pub mod series;
pub mod summary;
pub mod trace;
pub mod world;

pub use gyroswarm_law::dynamics;
