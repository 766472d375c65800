//! The configuration a run starts from: the scenario file ([`scenario`]:
//! TOML, parsed with `deny_unknown_fields`, validated into an error that
//! names the key) and every choice it offers ([`choices`]). A leaf: it
//! imports nothing else of the sim.

pub mod choices;
pub mod scenario;

pub use choices::{Clock, Controllers, KillAt, MissPolicy, Restart, StallAt};
pub use scenario::{load, Scenario, ScenarioError};
