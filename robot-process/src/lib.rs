//! gyroswarm's control laws, after Sabattini, Secchi and Fantuzzi (2017),
//! *Collision avoidance for multiple Lagrangian dynamical systems with
//! gyroscopic forces*. One module per concept, each citing its equations:
//!
//! | module | equations |
//! |---|---|
//! | [`active`] | active obstacles and σ_i (5)–(7); n⁰_ij, Ū_i (44)–(45) |
//! | [`braking`] | braking force (17)–(21), γ_ij (48) |
//! | [`gyroscopic`] | gyroscopic force (24)–(33) |
//! | [`apf`] | artificial potential field baseline (78) |
//! | [`rendezvous`] | rendezvous potential (77) |
//! | [`connectivity`] | connectivity maintenance (75)–(76), λ₂ and the Fiedler vector ([`eigen`]: the symmetric eigenproblem without allocating) |
//! | [`dynamics`] | the Lagrangian models (1), (72)–(74) |
//! | [`law`] | the whole input (9), (14) and the distortion index (79) |
//!
//! Around the law: [`serve`] (neighbourhoods, observation), [`group`] (the
//! robots of one process, fault injection, delay compensation), [`faults`],
//! [`auth`] (command tags), [`transport`] and [`runtime`] (the process).
//!
//! Vector math uses glam's `DVec3` (see `benches/law.rs` for the glam vs
//! nalgebra measurement).

pub mod active;
pub mod alloc_count;
pub mod apf;
pub mod auth;
pub mod braking;
pub mod connectivity;
pub mod dynamics;
pub mod eigen;
pub mod faults;
pub mod geometry;
pub mod grid;
pub mod group;
pub mod gyroscopic;
pub mod law;
pub mod params;
pub mod rendezvous;
pub mod runtime;
pub mod serve;
pub mod transport;

pub use dynamics::{Dynamics, DynamicsModel};
pub use law::{control, Command, ControllerState, Observation};
pub use params::{Avoidance, BrakingEnergy, LawParams};
