//! gyroswarm's physics process and launcher. The path of a state sample,
//! top to bottom:
//!
//! | module | what it is |
//! |---|---|
//! | [`config`] | the scenario file and every choice it offers (a leaf) |
//! | [`world`] | obstacles and initial states drawn from a scenario and a seed |
//! | [`engine`] | one run's loop: the globals (λ₂, Fiedler vector, U^d), the command screen and miss policy, the physics |
//! | [`sources`] | where commands come from: the law in process, or robot processes over iceoryx2 (launcher, collector, pacer) |
//! | [`observe`] | metrics, series, trace, latency histograms, the run's summary |
//! | [`studies`] | Monte-Carlo studies, sweeps, the fault sweep |
//! | [`report`] | plots |
//! | [`cli`] | the command line |
//!
//! The law, the dynamics models and λ₂ come from `gyroswarm_law`; the
//! controller the in-process run hosts, and the transport, from
//! `robot_process`.

pub mod cli;
pub mod config;
pub mod engine;
pub mod observe;
pub mod report;
pub mod sources;
pub mod studies;
pub mod world;
