//! A control-barrier-function filter (Ames et al. 2017; the exponential CBF
//! of Nguyen & Sreenath 2016 for relative degree 2) on the same robots.
//!
//! Per obstacle or robot j within R, the barrier is the clearance
//! h = ‖x_i − c_j‖ − r_j − r_i. With ρ = ‖x_i − c_j‖, d̂ = (x_i − c_j)/ρ and
//! the relative velocity v = x'_i − x'_j:
//!
//!   ḣ = d̂·v,   ḧ = d̂·(a_i − a_j) + (‖v‖² − ḣ²)/ρ,
//!
//! and the constraint ḧ + 2p ḣ + p² h ≥ 0 keeps h ≥ 0 for all time from a
//! state with h ≥ 0 and ḣ + p h ≥ 0 ((d/dt + p)² h ≥ 0). In the robot's net
//! force w = u − g − C x' − D x' = m a_i it is affine:
//!
//!   d̂·w ≥ s m (−2p ḣ − p² h − (‖v‖² − ḣ²)/ρ),
//!
//! with s = ½ for a cooperating robot (each takes half, a_j assumed 0) and
//! s = 1 for a static obstacle or a robot that does not avoid. The filter
//! picks the w closest to the desired w^d = u^d − C x' − D x' within
//! ‖w‖ ≤ F_max, and u = g + C x' + D x' + w. When the constraints and the
//! bound have no common point the QP is infeasible: the robot takes the w
//! of the ball whose worst barrier violation is least, and the command says
//! so (docs/model.md#cbf).

use crate::halfspace::HalfSpace;
use glam::DVec3;

/// The barrier's state against one obstacle or robot.
#[derive(Debug, Clone, Copy)]
pub struct Barrier {
    /// x_i − c_j, m.
    pub offset: DVec3,
    /// x'_i − x'_j, m/s.
    pub relative_velocity: DVec3,
    /// h: the surface-to-surface clearance, m.
    pub h: f64,
    /// s: the share of the constraint this robot takes (½ or 1).
    pub share: f64,
}

/// The half-space in w of one barrier, with pole p (s⁻¹) and mass m (kg).
/// `None` where the centres coincide.
pub fn constraint(b: &Barrier, p: f64, mass: f64) -> Option<HalfSpace> {
    let rho = b.offset.length();
    let d = b.offset.try_normalize()?;
    let hdot = d.dot(b.relative_velocity);
    let tangential = (b.relative_velocity.length_squared() - hdot * hdot).max(0.0) / rho;
    let need = -2.0 * p * hdot - p * p * b.h - tangential;
    Some(HalfSpace::at_least(d, b.share * mass * need))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn far_and_slow_is_free_near_and_fast_must_brake() {
        // static obstacle 1 m ahead (+x), robot at rest: nothing needed
        let b = Barrier {
            offset: DVec3::new(-1.0, 0.0, 0.0),
            relative_velocity: DVec3::ZERO,
            h: 0.9,
            share: 1.0,
        };
        let c = constraint(&b, 4.0, 1.0).unwrap();
        assert!(c.violation(DVec3::ZERO) < 0.0);
        // closing at 1 m/s at h = 0.1: −2p ḣ − p² h = 8 − 1.6 = 6.4 N of braking
        let b = Barrier {
            relative_velocity: DVec3::X,
            h: 0.1,
            ..b
        };
        let c = constraint(&b, 4.0, 1.0).unwrap();
        assert!((c.violation(DVec3::ZERO) - 6.4).abs() < 1e-12, "{c:?}");
        assert_eq!(c.normal, -DVec3::X);
        // a robot pair takes half
        let c2 = constraint(&Barrier { share: 0.5, ..b }, 4.0, 1.0).unwrap();
        assert!((c2.violation(DVec3::ZERO) - 3.2).abs() < 1e-12);
    }

    #[test]
    fn passing_sideways_needs_the_centripetal_term() {
        // moving across at 1 m/s, 0.5 m from the centre, h = 0.4: ḣ = 0,
        // the constraint asks d̂·w ≥ m(−p² h − 1/0.5)
        let b = Barrier {
            offset: DVec3::new(0.0, -0.5, 0.0),
            relative_velocity: DVec3::X,
            h: 0.4,
            share: 1.0,
        };
        let c = constraint(&b, 1.0, 2.0).unwrap();
        let want = 2.0 * (-0.4 - 2.0);
        assert!((c.violation(DVec3::ZERO) - want).abs() < 1e-12, "{c:?}");
    }
}
