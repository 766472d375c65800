//! The command screen: what may reach the physics, and what a robot gets
//! when no valid command arrived (the miss policy).

use super::physics::State;
use crate::config::MissPolicy;
use gyroswarm_law::{Command, Dynamics, DynamicsModel};

/// What the sim applies for robot `i` without a valid command this tick.
pub fn fallback(policy: MissPolicy, model: &DynamicsModel, k_d: f64, s: &State, last: Option<&Command>) -> Command {
    match (policy, last) {
        (MissPolicy::Hold, Some(c)) => *c,
        (MissPolicy::Zero, _) => Command::zero(),
        // `hold` with nothing to hold yet brakes
        (MissPolicy::Hold, None) | (MissPolicy::Brake, _) => {
            let mut c = Command::zero();
            c.gravity = model.gravity(s.x);
            c.u = c.gravity - k_d * s.v;
            c
        }
    }
}

/// Whether a command may reach the physics: finite and within the
/// actuator limit.
pub fn valid_input(c: &Command, u_max: f64) -> bool {
    c.u.is_finite() && c.u.length() <= u_max
}
