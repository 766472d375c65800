//! Active obstacles, eqs (5)–(7), and what the braking force remembers of
//! the moment each one became active, eqs (44)–(45).

use crate::geometry::Clearance;
use glam::DVec3;

/// Identifies an obstacle across ticks: a static obstacle by its index in
/// the world, another robot by its id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ObstacleKey {
    /// Index into the world's static obstacle table.
    Static(u32),
    /// Another robot.
    Robot(u32),
}

/// σ_ij of eq (5): within the sensing radius R and x'ᵀ n_ij ≥ 0.
pub fn is_active(velocity: DVec3, c: &Clearance, sensing_radius: f64) -> bool {
    c.dist <= sensing_radius && velocity.dot(c.dir) >= 0.0
}

/// n⁰_ij and Ū_i, fixed when obstacle j became active for robot i (t₀).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Activation {
    /// The obstacle.
    pub key: ObstacleKey,
    /// ‖n⁰_ij‖ of eq (44), m.
    pub n0: f64,
    /// Ū_i of eq (45), J.
    pub u_bar: f64,
}

/// The set A_i of eq (6) with each member's activation record.
///
/// An obstacle that stops being active is forgotten; when it becomes active
/// again that is a new t₀. Two buffers are swapped each tick, so once their
/// capacity has grown to the largest active set nothing is allocated.
#[derive(Debug, Clone, Default)]
pub struct ActiveMemory {
    prev: Vec<Activation>,
    next: Vec<Activation>,
}

impl ActiveMemory {
    /// An empty memory with room for `capacity` active obstacles.
    pub fn with_capacity(capacity: usize) -> Self {
        ActiveMemory {
            prev: Vec::with_capacity(capacity),
            next: Vec::with_capacity(capacity),
        }
    }

    /// Starts a tick: members of the previous tick stay known until
    /// [`ActiveMemory::finish`].
    pub fn begin(&mut self) {
        self.next.clear();
    }

    /// Obstacle `key` is active now with ‖n_ij‖ = `n_norm`; returns its
    /// record, created with (`n_norm`, `u_bar_now`) if it was not active on
    /// the previous tick.
    pub fn touch(&mut self, key: ObstacleKey, n_norm: f64, u_bar_now: f64) -> Activation {
        let a = match self.prev.binary_search_by(|a| a.key.cmp(&key)) {
            Ok(i) => self.prev[i],
            Err(_) => Activation {
                key,
                n0: n_norm,
                u_bar: u_bar_now,
            },
        };
        self.next.push(a);
        a
    }

    /// Ends a tick: the obstacles touched since [`ActiveMemory::begin`] are
    /// now the active set.
    pub fn finish(&mut self) {
        self.next.sort_unstable_by(|a, b| a.key.cmp(&b.key));
        core::mem::swap(&mut self.prev, &mut self.next);
    }

    /// The active set after the last [`ActiveMemory::finish`].
    pub fn active(&self) -> &[Activation] {
        &self.prev
    }

    /// Capacity of the buffers (for allocation checks).
    pub fn capacity(&self) -> usize {
        self.prev.capacity().min(self.next.capacity())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn activation_is_remembered_while_active_and_forgotten_after() {
        let mut m = ActiveMemory::with_capacity(4);
        m.begin();
        let a = m.touch(ObstacleKey::Static(3), 0.4, 10.0);
        m.finish();
        assert_eq!((a.n0, a.u_bar), (0.4, 10.0));
        m.begin();
        let a = m.touch(ObstacleKey::Static(3), 0.3, 8.0);
        m.finish();
        assert_eq!((a.n0, a.u_bar), (0.4, 10.0), "t0 values kept");
        m.begin();
        m.finish();
        assert!(m.active().is_empty());
        m.begin();
        let a = m.touch(ObstacleKey::Static(3), 0.2, 5.0);
        m.finish();
        assert_eq!((a.n0, a.u_bar), (0.2, 5.0), "a new activation");
    }

    #[test]
    fn active_test_of_eq5() {
        let c = Clearance {
            dir: DVec3::X,
            dist: 0.3,
        };
        assert!(is_active(DVec3::X, &c, 0.5));
        assert!(is_active(DVec3::Y, &c, 0.5), "x'ᵀn = 0 counts");
        assert!(
            is_active(DVec3::ZERO, &c, 0.5),
            "at rest every obstacle in range is active"
        );
        assert!(!is_active(-DVec3::X, &c, 0.5));
        assert!(!is_active(DVec3::X, &c, 0.2));
    }
}
