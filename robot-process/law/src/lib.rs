//! gyroswarm's control law, after Sabattini, Secchi and Fantuzzi (2017),
//! *Collision avoidance for multiple Lagrangian dynamical systems with
//! gyroscopic forces*: equations only — a function of an observation and
//! parameters returning a command, with no I/O, no clock and no transport
//! (this crate does not depend on iceoryx2). One module per concept, each
//! citing its equations; `docs/model.md` says how we read the paper.
//!
//! | module | equations |
//! |---|---|
//! | [`control`](mod@control) | the whole input (9), (14) and the distortion index (79) |
//! | [`active`] | active obstacles and σ_i (5)–(7); n⁰_ij, Ū_i (44)–(45) |
//! | [`braking`] | braking force (17)–(21), γ_ij (48) |
//! | [`gyroscopic`] | gyroscopic force (24)–(33) |
//! | [`apf`] | artificial potential field baseline (78) |
//! | [`orca`] | ORCA-3D's half-spaces (a modern baseline, not in the paper) |
//! | [`cbf`] | exponential control-barrier-function constraints (a modern baseline) |
//! | [`rendezvous`] | rendezvous potential (77) |
//! | [`connectivity`] | connectivity maintenance (75)–(76), λ₂ and the Fiedler vector (faer's symmetric eigenproblem on a kept workspace: no allocation) |
//! | [`estimator`] | the decentralized λ₂ estimator the text after (76) points to (power iteration with PI average consensus) |
//! | [`dynamics`] | the Lagrangian models (1), (72)–(74), and the zero-order-hold RK4 step |
//!
//! What they are built on: [`halfspace`] (the closest point of a ball and
//! half-spaces: ORCA's and the CBF's one optimisation), [`params`] (the law's parameters), [`geometry`]
//! (the clearance n_ij) and [`grid`] (who is near whom: the uniform grid over
//! obstacles and robots that both the law's callers and the sim query).
//!
//! Vector math uses glam's `DVec3` (`benches/law.rs` measures glam against
//! nalgebra).

pub mod active;
pub mod apf;
pub mod braking;
pub mod cbf;
pub mod connectivity;
pub mod control;
pub mod dynamics;
pub mod estimator;
pub mod geometry;
pub mod grid;
pub mod gyroscopic;
pub mod halfspace;
pub mod orca;
pub mod params;
pub mod rendezvous;

pub use control::{control, Command, ControllerState, Observation};
pub use dynamics::{Dynamics, DynamicsModel};
pub use params::{Activation, Avoidance, BrakingEnergy, Lambda2Source, LawParams};
