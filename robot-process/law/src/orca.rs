//! ORCA-3D (reciprocal velocity obstacles; van den Berg, Guy, Lin, Manocha
//! 2011, and RVO2-3D) for a Lagrangian robot.
//!
//! ORCA picks a velocity; our robots take a force. So the law has three
//! steps (docs/model.md#orca):
//!
//! 1. the preferred velocity is where the desired control would take the
//!    robot in one control period T: v_pref = x' + T (u^d − C x' − D x')/m;
//! 2. ORCA's safe velocity v_s is the point of {‖v‖ ≤ v_max} ∩ the ORCA
//!    half-spaces closest to v_pref: one half-space per robot within R
//!    (half the responsibility, horizon τ) and per static obstacle within R
//!    (a robot that never moves, all the responsibility, horizon τ_o);
//! 3. the force that reaches v_s in one period, feedback-linearised with
//!    the model: u = g + C x' + D x' + m (v_s − x')/T.
//!
//! With no half-space, or v_s = v_pref, u = g + u^d exactly: the avoidance
//! action u^o = u − g − u^d is zero.

use crate::halfspace::{HalfSpace, Solver};
use glam::DVec3;

/// One ORCA neighbour: a robot or a static obstacle.
#[derive(Debug, Clone, Copy)]
pub struct Neighbour {
    /// Centre, m.
    pub position: DVec3,
    /// Velocity, m/s (zero for a static obstacle).
    pub velocity: DVec3,
    /// Radius of the neighbour plus the robot's own, m.
    pub combined_radius: f64,
    /// Share of the avoidance this robot takes: ½ for a cooperating robot,
    /// 1 for a static obstacle or a robot that does not avoid.
    pub responsibility: f64,
    /// Time horizon τ, s.
    pub horizon: f64,
}

/// `w/‖w‖`, or where `w` = 0 (a relative velocity exactly along the line
/// of centres: every direction across it is as near) a unit vector across
/// `axis` chosen so that the opposite axis gives the opposite vector: the
/// two robots of a head-on pair then turn to opposite sides.
fn unit_or_across(w: DVec3, axis: DVec3) -> DVec3 {
    if let Some(u) = w.try_normalize() {
        return u;
    }
    let a = axis.abs();
    let e = if a.x <= a.y && a.x <= a.z {
        DVec3::X
    } else if a.y <= a.z {
        DVec3::Y
    } else {
        DVec3::Z
    };
    axis.cross(e).try_normalize().unwrap_or(DVec3::X)
}

/// The ORCA half-space of velocities for a robot at `x` moving at `v`
/// against `n`, within one control period `dt` (used when the two already
/// overlap). `None` only where the two centres coincide.
pub fn half_space(x: DVec3, v: DVec3, n: &Neighbour, dt: f64) -> Option<HalfSpace> {
    let rel_pos = n.position - x;
    let rel_vel = v - n.velocity;
    let dist_sq = rel_pos.length_squared();
    let r = n.combined_radius;
    let r_sq = r * r;
    if dist_sq == 0.0 || !dist_sq.is_finite() {
        return None;
    }
    let (normal, u) = if dist_sq > r_sq {
        let inv_tau = 1.0 / n.horizon;
        // w: from the cut-off sphere's centre to the relative velocity
        let w = rel_vel - inv_tau * rel_pos;
        let w_len_sq = w.length_squared();
        let dot = w.dot(rel_pos);
        if dot < 0.0 && dot * dot > r_sq * w_len_sq {
            // project on the cut-off sphere
            let w_len = w_len_sq.sqrt();
            let unit = unit_or_across(w, rel_pos);
            (unit, (r * inv_tau - w_len) * unit)
        } else {
            // project on the cone's side
            let a = dist_sq;
            let b = rel_pos.dot(rel_vel);
            let c = rel_vel.length_squared() - rel_pos.cross(rel_vel).length_squared() / (dist_sq - r_sq);
            let t = (b + (b * b - a * c).max(0.0).sqrt()) / a;
            let ww = rel_vel - t * rel_pos;
            let unit = unit_or_across(ww, rel_pos);
            (unit, (r * t - ww.length()) * unit)
        }
    } else {
        // already overlapping: leave the overlap within one period
        let inv_dt = 1.0 / dt;
        let w = rel_vel - inv_dt * rel_pos;
        let unit = unit_or_across(w, rel_pos);
        (unit, (r * inv_dt - w.length()) * unit)
    };
    Some(HalfSpace {
        point: v + n.responsibility * u,
        normal,
    })
}

/// ORCA's parameters for one call.
#[derive(Debug, Clone, Copy)]
pub struct OrcaInput {
    /// v_pref, m/s.
    pub preferred: DVec3,
    /// v_max, m/s: the ball the safe velocity is chosen in.
    pub max_speed: f64,
}

/// What ORCA chose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrcaVelocity {
    /// v_s, m/s.
    pub velocity: DVec3,
    /// Whether v_s satisfies every half-space; if not, it is the velocity
    /// of the ball that violates the worst one least (RVO2-3D's fallback).
    pub feasible: bool,
}

/// v_s for the half-spaces already pushed into `solver`.
pub fn safe_velocity(solver: &mut Solver, input: &OrcaInput) -> OrcaVelocity {
    let s = solver.solve(input.max_speed, input.preferred);
    OrcaVelocity {
        velocity: s.point,
        feasible: s.feasible,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn head_on_pair_gets_a_plane_between_them() {
        // two robots 2 m apart closing at 1 m/s each, radius 0.1 each, τ = 2 s:
        // the relative velocity 2 m/s is inside the truncated cone
        let n = Neighbour {
            position: DVec3::new(2.0, 0.0, 0.0),
            velocity: DVec3::new(-1.0, 0.0, 0.0),
            combined_radius: 0.2,
            responsibility: 0.5,
            horizon: 2.0,
        };
        let h = half_space(DVec3::ZERO, DVec3::X, &n, 0.01).unwrap();
        assert!(
            h.violation(DVec3::X) > 0.0,
            "the current velocity is not allowed: {h:?}"
        );
        // the relative velocity is on the cone's axis: the nearest way out is
        // across it, |rel_vel| sin α = 2 · 0.1 = 0.2 m/s, half of it ours
        assert!(h.normal.dot(DVec3::X).abs() < 1e-15, "{h:?}");
        assert!((h.violation(DVec3::X) - 0.1).abs() < 1e-12, "{h:?}");
        // reciprocity: the other robot's plane is the mirror image
        let me = Neighbour {
            position: DVec3::ZERO,
            velocity: DVec3::X,
            ..n
        };
        let g = half_space(n.position, n.velocity, &me, 0.01).unwrap();
        assert!((g.normal + h.normal).length() < 1e-12);
        assert!((g.point + h.point).length() < 1e-12);
    }

    #[test]
    fn off_axis_pair_turns_away_from_the_neighbour() {
        // the neighbour slightly to +y: the safe side is −y
        let n = Neighbour {
            position: DVec3::new(2.0, 0.1, 0.0),
            velocity: DVec3::ZERO,
            combined_radius: 0.2,
            responsibility: 1.0,
            horizon: 4.0,
        };
        let h = half_space(DVec3::ZERO, DVec3::X, &n, 0.01).unwrap();
        assert!(h.violation(DVec3::X) > 0.0);
        assert!(h.normal.y < 0.0, "{h:?}");
        let mut s = Solver::with_capacity(1);
        s.push(h);
        let v = safe_velocity(
            &mut s,
            &OrcaInput {
                preferred: DVec3::X,
                max_speed: 2.0,
            },
        );
        assert!(v.feasible && v.velocity.y < 0.0, "{v:?}");
        assert!(h.violation(v.velocity) <= 1e-12);
    }

    #[test]
    fn a_neighbour_moving_away_leaves_the_velocity_free() {
        let n = Neighbour {
            position: DVec3::new(1.0, 0.0, 0.0),
            velocity: DVec3::new(1.0, 0.0, 0.0),
            combined_radius: 0.2,
            responsibility: 0.5,
            horizon: 1.0,
        };
        let h = half_space(DVec3::ZERO, DVec3::new(0.5, 0.0, 0.0), &n, 0.01).unwrap();
        assert!(h.violation(DVec3::new(0.5, 0.0, 0.0)) <= 0.0, "{h:?}");
    }
}
