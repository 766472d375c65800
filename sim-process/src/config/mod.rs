//! The configuration a run starts from: the scenario file ([`scenario`]:
//! TOML, parsed with `deny_unknown_fields`, validated into an error that
//! names the key), the numbers that hold their range ([`bounded`]) and every
//! choice it offers ([`choices`]). A leaf: it imports nothing else of the
//! sim.

pub mod bounded;
pub mod choices;
pub mod scenario;

pub use bounded::{Finite3, NonNegative, Positive};
pub use choices::{Clock, Controllers, Goals, KillAt, Law, MissPolicy, Restart, StallAt, Transport};
pub use scenario::{load, Number, Override, Scenario, ScenarioError};
