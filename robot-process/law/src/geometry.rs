//! n_ij: from robot i to the nearest point of obstacle j (assumption 1 iv).
//!
//! Robots are spheres of radius `r_robot`; we grow every obstacle by it
//! (configuration space), so ‖n_ij‖ is the clearance between the robot's
//! surface and the obstacle, and a collision is ‖n_ij‖ < 0. With
//! `r_robot = 0` this is the paper's n_ij (docs/model.md#model): a point obstacle's point, a
//! sphere's surface, another robot's bounding sphere.

use glam::DVec3;

/// The vector n_ij, split into direction and length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clearance {
    /// Unit vector from the robot's centre toward the obstacle.
    pub dir: DVec3,
    /// Surface-to-surface distance, m; < 0 means contact.
    pub dist: f64,
}

/// Clearance from a robot at `x` to a sphere of radius `radius` at
/// `center`, both grown by `r_robot` (a robot obstacle: `radius = r_robot`).
/// `None` when the centres coincide (no direction is defined).
pub fn clearance(x: DVec3, center: DVec3, radius: f64, r_robot: f64) -> Option<Clearance> {
    let offset = center - x;
    let r = offset.length();
    if r.is_nan() || r <= 1e-12 {
        return None;
    }
    Some(Clearance {
        dir: offset * (1.0 / r),
        dist: r - radius - r_robot,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_sphere_and_robot() {
        let x = DVec3::ZERO;
        let c = clearance(x, DVec3::new(2.0, 0.0, 0.0), 0.0, 0.1).unwrap();
        assert_eq!(c.dir, DVec3::X);
        assert!((c.dist - 1.9).abs() < 1e-15);
        let s = clearance(x, DVec3::new(0.0, 3.0, 0.0), 1.0, 0.1).unwrap();
        assert!((s.dist - 1.9).abs() < 1e-15);
        assert!(clearance(x, x, 0.0, 0.1).is_none());
        let contact = clearance(x, DVec3::new(0.05, 0.0, 0.0), 0.0, 0.1).unwrap();
        assert!(contact.dist < 0.0);
    }
}
