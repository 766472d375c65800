//! The contract between `sim-process` and `robot-process`.
//!
//! Everything here is plain data: `#[repr(C)]`, `Copy`, fixed-size fields and
//! no pointers, so that the same types can later be placed in iceoryx2 shared
//! memory unchanged. Nothing in this crate needs the operating system.
//!
//! Units are SI throughout: metres, seconds, kilograms, newtons.

use serde::{Deserialize, Serialize};

/// A static obstacle of the world: a sphere of `radius` around `center`.
/// A point obstacle has `radius == 0`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Obstacle {
    /// Centre, m.
    pub center: [f64; 3],
    /// Radius, m (0 for a point obstacle).
    pub radius: f64,
}

const _: () = assert!(core::mem::size_of::<Obstacle>() == 32);
const _: () = assert!(core::mem::align_of::<Obstacle>() == 8);

/// What the sim knows of one robot at a tick, as another robot sees it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotSample {
    /// Position x_i, m.
    pub position: [f64; 3],
    /// Velocity x'_i, m/s.
    pub velocity: [f64; 3],
    /// This robot's component of the unit-norm Fiedler vector of the
    /// communication graph's weighted Laplacian (dimensionless).
    pub fiedler: f64,
    /// Robot index in the swarm.
    pub id: u32,
    /// [`RobotStatus`] as its `u32` code.
    pub status: u32,
}

const _: () = assert!(core::mem::size_of::<RobotSample>() == 64);
const _: () = assert!(core::mem::align_of::<RobotSample>() == 8);

/// Lifecycle of a robot as the sim sees it.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum RobotStatus {
    /// Commanded normally.
    Active = 0,
    /// Its controller is gone; it still occupies space, so others avoid it.
    Lost = 1,
}

impl RobotStatus {
    /// The code stored in [`RobotSample::status`].
    pub const fn code(self) -> u32 {
        self as u32
    }
}

/// Swarm-wide quantities the sim computes from the whole state each tick and
/// publishes with it (the paper's λ₂ is global; a decentralized estimator is
/// a later step).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SwarmGlobals {
    /// Algebraic connectivity λ₂ of the weighted communication graph.
    pub lambda2: f64,
    /// Total desired potential U^d (rendezvous + connectivity), J.
    pub potential: f64,
}

const _: () = assert!(core::mem::size_of::<SwarmGlobals>() == 16);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_codes_are_stable() {
        assert_eq!(RobotStatus::Active.code(), 0);
        assert_eq!(RobotStatus::Lost.code(), 1);
    }
}
