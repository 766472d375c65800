//! The point of a ball ∩ half-spaces closest to a preferred point, in 3-D:
//! the one optimisation both ORCA (a velocity) and the CBF filter (a force)
//! need.
//!
//! The algorithm is the incremental one of RVO2-3D (van den Berg, Guy, Snape,
//! Lin, Manocha): add the half-spaces one by one; when the current optimum
//! violates the next one, the new optimum lies on its boundary plane, a 2-D
//! problem solved the same way on lines. It is exact for this objective (the
//! projection onto a convex set), needs no iteration tolerance, and with the
//! buffers of [`Solver`] grown it allocates nothing. When the half-spaces
//! and the ball have no common point, [`Solver::solve`] returns the point of
//! the ball that minimises the largest violation instead (RVO2-3D's
//! `linearProgram4`) and says so.

use glam::DVec3;

/// Squared lengths below this count as zero (parallel planes, a line
/// parallel to a plane).
const EPS: f64 = 1e-12;

/// The half-space {w : n̂·(w − point) ≥ 0}.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfSpace {
    /// A point on the boundary plane.
    pub point: DVec3,
    /// Unit normal, pointing into the feasible side.
    pub normal: DVec3,
}

impl HalfSpace {
    /// {w : n̂·w ≥ c}, for a unit `normal` n̂.
    pub fn at_least(normal: DVec3, c: f64) -> Self {
        HalfSpace {
            point: c * normal,
            normal,
        }
    }

    /// How far `w` is outside (positive) or inside (negative), in the units of w.
    pub fn violation(&self, w: DVec3) -> f64 {
        self.normal.dot(self.point - w)
    }
}

/// What [`Solver::solve`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solution {
    /// The point chosen.
    pub point: DVec3,
    /// Whether it satisfies every half-space (to rounding). When false it is
    /// the point of the ball whose largest violation is least.
    pub feasible: bool,
}

#[derive(Debug, Clone, Copy)]
struct Line {
    point: DVec3,
    dir: DVec3,
}

/// The half-spaces of one problem and the scratch space of the solve; keep
/// one per robot so that nothing is allocated once they have grown.
#[derive(Debug, Clone, Default)]
pub struct Solver {
    planes: Vec<HalfSpace>,
    projected: Vec<HalfSpace>,
}

impl Solver {
    /// A solver with room for `capacity` half-spaces.
    pub fn with_capacity(capacity: usize) -> Self {
        Solver {
            planes: Vec::with_capacity(capacity),
            projected: Vec::with_capacity(capacity),
        }
    }

    /// Forgets the half-spaces of the last problem.
    pub fn clear(&mut self) {
        self.planes.clear();
    }

    /// Adds a half-space to the problem.
    pub fn push(&mut self, h: HalfSpace) {
        self.planes.push(h);
    }

    /// Whether `w` lies in every half-space (the ball aside): then it is
    /// its own answer and nothing needs solving.
    pub fn admits(&self, w: DVec3) -> bool {
        self.planes.iter().all(|h| h.violation(w) <= 0.0)
    }

    /// The half-spaces of the current problem.
    pub fn half_spaces(&self) -> &[HalfSpace] {
        &self.planes
    }

    /// The point of {‖w‖ ≤ radius} ∩ every half-space closest to
    /// `preferred`; if that set is empty, the point of the ball whose
    /// largest violation is least (`feasible: false`).
    pub fn solve(&mut self, radius: f64, preferred: DVec3) -> Solution {
        let (point, fail) = lp3(&self.planes, radius, preferred, false);
        if fail < self.planes.len() {
            let point = lp4(&self.planes, &mut self.projected, fail, radius, point);
            return Solution { point, feasible: false };
        }
        Solution { point, feasible: true }
    }
}

/// Optimum on `line` within the ball and half-spaces `planes[..upto]`.
fn lp1(planes: &[HalfSpace], upto: usize, line: Line, radius: f64, opt: DVec3, direction: bool) -> Option<DVec3> {
    let dot = line.point.dot(line.dir);
    let disc = dot * dot + radius * radius - line.point.length_squared();
    if disc < 0.0 {
        return None; // the line misses the ball
    }
    let s = disc.sqrt();
    let (mut lo, mut hi) = (-dot - s, -dot + s);
    for h in &planes[..upto] {
        let num = (h.point - line.point).dot(h.normal);
        let den = line.dir.dot(h.normal);
        if den * den <= EPS {
            if num > 0.0 {
                return None; // parallel and on the wrong side
            }
            continue;
        }
        let t = num / den;
        if den >= 0.0 {
            lo = lo.max(t);
        } else {
            hi = hi.min(t);
        }
        if lo > hi {
            return None;
        }
    }
    let t = if direction {
        if opt.dot(line.dir) > 0.0 {
            hi
        } else {
            lo
        }
    } else {
        line.dir.dot(opt - line.point).clamp(lo, hi)
    };
    Some(line.point + t * line.dir)
}

/// Optimum on the plane of `planes[k]` within the ball and `planes[..k]`.
fn lp2(planes: &[HalfSpace], k: usize, radius: f64, opt: DVec3, direction: bool) -> Option<DVec3> {
    let plane = planes[k];
    let dist = plane.point.dot(plane.normal);
    let r2 = radius * radius;
    if dist * dist > r2 {
        return None; // the plane misses the ball
    }
    let plane_r2 = r2 - dist * dist;
    let centre = dist * plane.normal;
    let mut result = if direction {
        let along = opt - opt.dot(plane.normal) * plane.normal;
        let l2 = along.length_squared();
        if l2 <= EPS {
            centre
        } else {
            centre + (plane_r2 / l2).sqrt() * along
        }
    } else {
        let p = opt + (plane.point - opt).dot(plane.normal) * plane.normal;
        if p.length_squared() > r2 {
            let off = p - centre;
            let l2 = off.length_squared();
            if l2 <= EPS {
                centre
            } else {
                centre + (plane_r2 / l2).sqrt() * off
            }
        } else {
            p
        }
    };
    for (i, h) in planes[..k].iter().enumerate() {
        if h.violation(result) > 0.0 {
            let cross = h.normal.cross(plane.normal);
            if cross.length_squared() <= EPS {
                return None; // parallel: h excludes the whole plane
            }
            let dir = cross.normalize();
            let line_normal = dir.cross(plane.normal);
            let point = plane.point + ((h.point - plane.point).dot(h.normal) / line_normal.dot(h.normal)) * line_normal;
            result = lp1(planes, i, Line { point, dir }, radius, opt, direction)?;
        }
    }
    Some(result)
}

/// Optimum within the ball and every half-space, or where it failed: the
/// index of the first half-space that could not be added, with the optimum
/// of those before it.
fn lp3(planes: &[HalfSpace], radius: f64, opt: DVec3, direction: bool) -> (DVec3, usize) {
    let mut result = if direction {
        opt * radius
    } else if opt.length_squared() > radius * radius {
        opt.normalize_or_zero() * radius
    } else {
        opt
    };
    for i in 0..planes.len() {
        if planes[i].violation(result) > 0.0 {
            match lp2(planes, i, radius, opt, direction) {
                Some(r) => result = r,
                None => return (result, i),
            }
        }
    }
    (result, planes.len())
}

/// The point of the ball minimising the largest violation, starting from
/// `result`, optimal for `planes[..begin]`.
fn lp4(planes: &[HalfSpace], projected: &mut Vec<HalfSpace>, begin: usize, radius: f64, mut result: DVec3) -> DVec3 {
    let mut distance = 0.0;
    for i in begin..planes.len() {
        let hi = planes[i];
        if hi.violation(result) <= distance {
            continue;
        }
        projected.clear();
        for hj in &planes[..i] {
            let cross = hj.normal.cross(hi.normal);
            let point = if cross.length_squared() <= EPS {
                if hi.normal.dot(hj.normal) > 0.0 {
                    continue; // same direction: hi is the binding one
                }
                0.5 * (hi.point + hj.point)
            } else {
                let line_normal = cross.cross(hi.normal);
                hi.point + ((hj.point - hi.point).dot(hj.normal) / line_normal.dot(hj.normal)) * line_normal
            };
            projected.push(HalfSpace {
                point,
                normal: (hj.normal - hi.normal).normalize_or_zero(),
            });
        }
        let before = result;
        let (r, fail) = lp3(projected, radius, hi.normal, true);
        // a failure here is rounding only; keep the last good point
        result = if fail < projected.len() { before } else { r };
        distance = hi.violation(result);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inside_everything_returns_the_preferred_point() {
        let mut s = Solver::with_capacity(2);
        s.push(HalfSpace::at_least(DVec3::X, -1.0));
        let sol = s.solve(2.0, DVec3::new(0.5, 0.5, 0.0));
        assert_eq!(sol.point, DVec3::new(0.5, 0.5, 0.0));
        assert!(sol.feasible);
    }

    #[test]
    fn one_plane_projects_and_the_ball_clips() {
        let mut s = Solver::with_capacity(2);
        s.push(HalfSpace::at_least(DVec3::X, 1.0));
        let sol = s.solve(10.0, DVec3::new(-3.0, 2.0, 0.0));
        assert!((sol.point - DVec3::new(1.0, 2.0, 0.0)).length() < 1e-15, "{sol:?}");
        // ball of radius 1.5: the closest point of x ≥ 1 ∩ ball to (−3, 2, 0)
        // is on the circle x = 1, radius √1.25, toward +y
        let sol = s.solve(1.5, DVec3::new(-3.0, 2.0, 0.0));
        let want = DVec3::new(1.0, 1.25f64.sqrt(), 0.0);
        assert!((sol.point - want).length() < 1e-12, "{sol:?}");
    }

    #[test]
    fn corner_of_three_planes() {
        let mut s = Solver::with_capacity(3);
        for n in [DVec3::X, DVec3::Y, DVec3::Z] {
            s.push(HalfSpace::at_least(n, 1.0));
        }
        let sol = s.solve(10.0, DVec3::ZERO);
        assert!((sol.point - DVec3::ONE).length() < 1e-12, "{sol:?}");
        assert!(sol.feasible);
    }

    #[test]
    fn infeasible_takes_the_least_worst_point() {
        // x ≥ 1 and x ≤ −1: the least largest violation is 1, at x = 0
        let mut s = Solver::with_capacity(2);
        s.push(HalfSpace::at_least(DVec3::X, 1.0));
        s.push(HalfSpace::at_least(-DVec3::X, 1.0));
        let sol = s.solve(5.0, DVec3::new(3.0, 0.0, 0.0));
        assert!(!sol.feasible);
        assert!(sol.point.x.abs() < 1e-12, "{sol:?}");
        // the ball too small for x ≥ 3
        let mut s = Solver::with_capacity(1);
        s.push(HalfSpace::at_least(DVec3::X, 3.0));
        let sol = s.solve(2.0, DVec3::ZERO);
        assert!(!sol.feasible);
        assert!((sol.point - DVec3::new(2.0, 0.0, 0.0)).length() < 1e-12, "{sol:?}");
    }
}
