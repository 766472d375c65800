//! Active obstacles, eqs (5)–(7), and what the braking force remembers of
//! the moment each one became active, eqs (44)–(45).

use crate::geometry::Clearance;
use glam::DVec3;

/// Identifies an obstacle across ticks: a static obstacle by its index in
/// the world, another robot by its id. Static obstacles sort before robots.
/// (One `u64`, so that the per-tick lookups compare in one instruction.)
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ObstacleKey(u64);

const ROBOT_BIT: u64 = 1 << 32;

impl ObstacleKey {
    /// Static obstacle `index` of the world's table.
    pub const fn fixed(index: u32) -> Self {
        ObstacleKey(index as u64)
    }

    /// Robot `id`.
    pub const fn robot(id: u32) -> Self {
        ObstacleKey(ROBOT_BIT | id as u64)
    }
}

/// σ_ij of eq (5): within the sensing radius R and x'ᵀ n_ij ≥ 0.
pub fn is_active(velocity: DVec3, c: &Clearance, sensing_radius: f64) -> bool {
    c.dist <= sensing_radius && velocity.dot(c.dir) >= 0.0
}

/// The `approaching` activation (docs/model.md#approaching): within R and
/// x'ᵀ n_ij > 0, so nothing is active for a robot at rest.
pub fn is_approaching(velocity: DVec3, c: &Clearance, sensing_radius: f64) -> bool {
    c.dist <= sensing_radius && velocity.dot(c.dir) > 0.0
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
    /// γ_ij of eq (48), fixed with n⁰_ij and Ū_i, N.
    pub gamma: f64,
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
    /// Where the last lookup in `prev` ended: keys usually come in
    /// ascending order, so lookups walk `prev` once per tick.
    cursor: usize,
    /// Whether `next` was filled in ascending key order.
    sorted: bool,
}

impl ActiveMemory {
    /// An empty memory with room for `capacity` active obstacles.
    pub fn with_capacity(capacity: usize) -> Self {
        ActiveMemory {
            prev: Vec::with_capacity(capacity),
            next: Vec::with_capacity(capacity),
            cursor: 0,
            sorted: true,
        }
    }

    /// Starts a tick: members of the previous tick stay known until
    /// [`ActiveMemory::finish`].
    pub fn begin(&mut self) {
        self.next.clear();
        self.cursor = 0;
        self.sorted = true;
    }

    /// Obstacle `key` is active now with ‖n_ij‖ = `n_norm`; returns its
    /// record, created with (`n_norm`, `u_bar_now`, γ from eq (48) with
    /// `k_bar`) if it was not active on the previous tick.
    pub fn touch(&mut self, key: ObstacleKey, n_norm: f64, u_bar_now: f64, k_bar: f64) -> Activation {
        let found = match self.prev.get(self.cursor) {
            Some(a) if a.key == key => {
                self.cursor += 1;
                Some(*a)
            }
            Some(a) if a.key < key => {
                // walk forward from the cursor (keys usually ascend)
                let rest = &self.prev[self.cursor..];
                let i = rest.iter().position(|a| a.key >= key).unwrap_or(rest.len());
                self.cursor += i;
                match self.prev.get(self.cursor) {
                    Some(a) if a.key == key => {
                        self.cursor += 1;
                        Some(*a)
                    }
                    _ => None,
                }
            }
            _ => self
                .prev
                .binary_search_by(|a| a.key.cmp(&key))
                .ok()
                .map(|i| self.prev[i]),
        };
        let a = found.unwrap_or(Activation {
            key,
            n0: n_norm,
            u_bar: u_bar_now,
            gamma: crate::braking::gamma(k_bar, u_bar_now, n_norm),
        });
        if self.next.last().is_some_and(|l| l.key > key) {
            self.sorted = false;
        }
        self.next.push(a);
        a
    }

    /// Ends a tick: the obstacles touched since [`ActiveMemory::begin`] are
    /// now the active set.
    pub fn finish(&mut self) {
        if !self.sorted {
            self.next.sort_unstable_by_key(|a| a.key);
        }
        core::mem::swap(&mut self.prev, &mut self.next);
    }

    /// The active set after the last [`ActiveMemory::finish`].
    pub fn active(&self) -> &[Activation] {
        &self.prev
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn activation_is_remembered_while_active_and_forgotten_after() {
        let mut m = ActiveMemory::with_capacity(4);
        m.begin();
        let a = m.touch(ObstacleKey::fixed(3), 0.4, 10.0, 1.0);
        m.finish();
        assert_eq!((a.n0, a.u_bar, a.gamma), (0.4, 10.0, 2.0 * 11.0 / 0.4));
        m.begin();
        let a = m.touch(ObstacleKey::fixed(3), 0.3, 8.0, 1.0);
        m.finish();
        assert_eq!((a.n0, a.u_bar), (0.4, 10.0), "t0 values kept");
        m.begin();
        m.finish();
        assert!(m.active().is_empty());
        m.begin();
        let a = m.touch(ObstacleKey::fixed(3), 0.2, 5.0, 1.0);
        m.finish();
        assert_eq!((a.n0, a.u_bar), (0.2, 5.0), "a new activation");
    }

    #[test]
    fn lookups_work_in_any_key_order() {
        let mut m = ActiveMemory::with_capacity(8);
        let keys = [
            ObstacleKey::fixed(1),
            ObstacleKey::fixed(5),
            ObstacleKey::fixed(9),
            ObstacleKey::robot(2),
        ];
        m.begin();
        for (i, k) in keys.iter().enumerate() {
            m.touch(*k, 1.0 + i as f64, 0.0, 0.0);
        }
        m.finish();
        // a later tick visits them out of order, plus a new one
        m.begin();
        for (i, k) in [3usize, 0, 2, 1].into_iter().map(|i| (i, keys[i])) {
            assert_eq!(m.touch(k, 99.0, 0.0, 0.0).n0, 1.0 + i as f64, "{k:?}");
        }
        assert_eq!(m.touch(ObstacleKey::fixed(4), 7.0, 0.0, 0.0).n0, 7.0);
        m.finish();
        let got: Vec<ObstacleKey> = m.active().iter().map(|a| a.key).collect();
        let mut want = got.clone();
        want.sort();
        assert_eq!(got, want, "kept sorted");
        assert_eq!(got.len(), 5);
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
