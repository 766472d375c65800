//! The sim's own sums over near pairs in a large swarm — U_r of the whole
//! swarm (for the published U^d and the energy metric) and the clearances
//! of the metrics — from Verlet lists instead of a grid query per robot
//! per tick.
//!
//! An epoch starts from the robots' positions (the anchors): every pair of
//! robots within `pair_reach + skin` of each other there, and every
//! obstacle within `obstacle_reach + skin / 2` of each robot, is listed.
//! The epoch lasts while every robot stays within `skin / 2` of its anchor,
//! so every pair within `pair_reach` now, and every obstacle within
//! `obstacle_reach` of a robot now, is listed: a sum over the listed pairs
//! that keeps those within reach is the sum over all pairs within reach.
//! Pairs are listed as (i, j), j > i, i ascending and j ascending within
//! an i: the order of an all-pairs loop, so the sum has the same bits.

use glam::DVec3;
use gyroswarm_law::grid::Grid;
use shared_types::Obstacle;

/// The near pairs of a swarm and its obstacles, kept between ticks.
#[derive(Debug, Clone)]
pub struct NearPairs {
    /// (pair_reach + skin)², a hair wider.
    pairs2: f64,
    /// (close_reach + skin)², a hair wider.
    close2: f64,
    /// (obstacle_reach + skin / 2)², a hair wider.
    obstacles2: f64,
    /// (skin / 2)².
    half_skin2: f64,
    anchors: Vec<DVec3>,
    robot_grid: Grid,
    obstacle_grid: Grid,
    /// The obstacles' centres, by index.
    obstacle_centres: Vec<DVec3>,
    /// The robots j > i listed with robot i: `js[starts[i]..starts[i + 1]]`.
    starts: Vec<u32>,
    js: Vec<u32>,
    /// Those within close reach: `close_js[close_starts[i]..close_starts[i + 1]]`.
    close_starts: Vec<u32>,
    close_js: Vec<u32>,
    /// The obstacles listed with robot i: `ks[k_starts[i]..k_starts[i + 1]]`.
    k_starts: Vec<u32>,
    ks: Vec<u32>,
    scratch: Vec<u32>,
    epochs: u64,
}

impl NearPairs {
    /// Lists for pairs of robots within `pair_reach`, a shorter list of
    /// those within `close_reach` (at most `pair_reach`), and robot–obstacle
    /// pairs (centre to centre) within `obstacle_reach`, with a skin of
    /// `pair_reach / 4` (as the robot processes' lists) for all three: with a
    /// large `pair_reach` the short lists reach further than they need (never
    /// wrongly). The obstacles are those the lists are for, fixed. Nothing is
    /// listed before the first [`NearPairs::update`].
    pub fn new(pair_reach: f64, close_reach: f64, obstacle_reach: f64, obstacles: &[Obstacle]) -> Self {
        let skin = pair_reach / 4.0;
        let hair = 1.0 + 1e-9;
        let o_reach = obstacle_reach + skin / 2.0;
        let close = close_reach.min(pair_reach) + skin;
        // the grids' query boxes a hair wider too: rounding in the epoch
        // check never leaves a pair the lists need outside them
        let reach = pair_reach + skin;
        NearPairs {
            pairs2: (pair_reach + skin) * (pair_reach + skin) * hair,
            close2: close * close * hair,
            obstacles2: o_reach * o_reach * hair,
            half_skin2: skin * skin / 4.0,
            anchors: Vec::new(),
            robot_grid: Grid::with_cell(reach * hair),
            obstacle_grid: Grid::new(obstacles, o_reach * hair),
            obstacle_centres: obstacles.iter().map(|o| DVec3::from_array(o.center)).collect(),
            starts: Vec::new(),
            js: Vec::new(),
            close_starts: Vec::new(),
            close_js: Vec::new(),
            k_starts: Vec::new(),
            ks: Vec::new(),
            scratch: Vec::new(),
            epochs: 0,
        }
    }

    /// Brings the lists up to `positions`: a new epoch if any robot has
    /// moved more than half the skin from its anchor (or the swarm's size
    /// changed, or a position is not finite). Allocation-free unless the
    /// swarm is denser than at any epoch before.
    pub fn update(&mut self, positions: &[DVec3]) {
        let h = self.half_skin2;
        let moved = self.anchors.len() != positions.len()
            || self.anchors.iter().zip(positions).any(|(a, x)| {
                let d = a.distance_squared(*x);
                d > h || d.is_nan()
            });
        if moved {
            self.begin(positions);
        }
    }

    fn begin(&mut self, positions: &[DVec3]) {
        self.epochs += 1;
        self.anchors.clear();
        self.anchors.extend_from_slice(positions);
        self.robot_grid.rebuild(positions.iter().copied());
        self.starts.clear();
        self.js.clear();
        self.close_starts.clear();
        self.close_js.clear();
        self.close_starts.push(0);
        self.k_starts.clear();
        self.ks.clear();
        self.starts.push(0);
        self.k_starts.push(0);
        for (i, &x) in positions.iter().enumerate() {
            let (scratch, pairs2) = (&mut self.scratch, self.pairs2);
            scratch.clear();
            self.robot_grid.for_each_near(x, |j| {
                if j as usize > i && positions[j as usize].distance_squared(x) <= pairs2 {
                    scratch.push(j);
                }
            });
            scratch.sort_unstable();
            self.js.extend_from_slice(scratch);
            self.starts.push(self.js.len() as u32);
            let close2 = self.close2;
            self.close_js.extend(
                scratch
                    .iter()
                    .copied()
                    .filter(|&j| positions[j as usize].distance_squared(x) <= close2),
            );
            self.close_starts.push(self.close_js.len() as u32);
            let (scratch, obstacles2, centres) = (&mut self.scratch, self.obstacles2, &self.obstacle_centres);
            scratch.clear();
            self.obstacle_grid.for_each_near(x, |k| {
                if centres
                    .get(k as usize)
                    .is_some_and(|o| o.distance_squared(x) <= obstacles2)
                {
                    scratch.push(k);
                }
            });
            scratch.sort_unstable();
            self.ks.extend_from_slice(scratch);
            self.k_starts.push(self.ks.len() as u32);
        }
    }

    /// Every listed pair (i, j), j > i: i ascending, then j ascending.
    pub fn for_each_pair(&self, mut f: impl FnMut(usize, usize)) {
        for (i, w) in self.starts.windows(2).enumerate() {
            if let Some(js) = self.js.get(w[0] as usize..w[1] as usize) {
                for &j in js {
                    f(i, j as usize);
                }
            }
        }
    }

    /// Every pair (i, j), j > i, listed within close reach, in the same
    /// order: every pair within `close_reach` now, and some beyond.
    pub fn for_each_close_pair(&self, mut f: impl FnMut(usize, usize)) {
        for (i, w) in self.close_starts.windows(2).enumerate() {
            if let Some(js) = self.close_js.get(w[0] as usize..w[1] as usize) {
                for &j in js {
                    f(i, j as usize);
                }
            }
        }
    }

    /// Every listed (robot, obstacle) pair: robots ascending, then
    /// obstacles ascending.
    pub fn for_each_obstacle(&self, mut f: impl FnMut(usize, usize)) {
        for (i, w) in self.k_starts.windows(2).enumerate() {
            if let Some(ks) = self.ks.get(w[0] as usize..w[1] as usize) {
                for &k in ks {
                    f(i, k as usize);
                }
            }
        }
    }

    /// Epochs begun so far.
    pub fn epochs(&self) -> u64 {
        self.epochs
    }

    /// Robot pairs listed in the current epoch.
    pub fn listed_pairs(&self) -> usize {
        self.js.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(s: &mut u64) -> f64 {
        *s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*s >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Along a random walk of a clustered swarm, the pairs within reach
    /// taken from the lists are exactly those of an all-pairs scan, in its
    /// order; the obstacles within reach of each robot likewise; epochs
    /// begin now and then, not every tick.
    #[test]
    fn listed_pairs_within_reach_are_an_all_pairs_scans() {
        let (reach, close, o_reach) = (1.0, 0.4, 0.3);
        let mut seed = 5u64;
        let obstacles: Vec<Obstacle> = (0..400)
            .map(|_| Obstacle {
                center: [0; 3].map(|_| lcg(&mut seed) * 12.0),
                radius: 0.0,
            })
            .collect();
        // half the swarm uniform, half in a dense cluster
        let mut x: Vec<DVec3> = (0..500)
            .map(|i| {
                let s = if i % 2 == 0 { 12.0 } else { 1.5 };
                DVec3::new(lcg(&mut seed), lcg(&mut seed), lcg(&mut seed)) * s
            })
            .collect();
        let v: Vec<DVec3> = (0..x.len())
            .map(|_| (DVec3::new(lcg(&mut seed), lcg(&mut seed), lcg(&mut seed)) - 0.5) * 0.02)
            .collect();
        let mut near = NearPairs::new(reach, close, o_reach, &obstacles);
        let (mut pairs_seen, mut obstacles_seen) = (0usize, 0usize);
        for _ in 0..300 {
            for (x, v) in x.iter_mut().zip(&v) {
                *x += *v;
            }
            near.update(&x);
            let mut want = Vec::new();
            for i in 0..x.len() {
                for j in (i + 1)..x.len() {
                    if x[i].distance_squared(x[j]) <= reach * reach {
                        want.push((i, j));
                    }
                }
            }
            let mut got = Vec::new();
            near.for_each_pair(|i, j| {
                if x[i].distance_squared(x[j]) <= reach * reach {
                    got.push((i, j));
                }
            });
            assert_eq!(got, want, "the pairs within reach, in all-pairs order");
            pairs_seen += want.len();
            let close_want: Vec<(usize, usize)> = want
                .iter()
                .copied()
                .filter(|&(i, j)| x[i].distance_squared(x[j]) <= close * close)
                .collect();
            let mut got = Vec::new();
            near.for_each_close_pair(|i, j| {
                if x[i].distance_squared(x[j]) <= close * close {
                    got.push((i, j));
                }
            });
            assert_eq!(got, close_want, "the pairs within close reach");
            let mut listed = 0;
            near.for_each_close_pair(|_, _| listed += 1);
            assert!(listed < near.listed_pairs(), "a shorter list");
            let mut want = Vec::new();
            for (i, xi) in x.iter().enumerate() {
                for (k, o) in obstacles.iter().enumerate() {
                    if DVec3::from_array(o.center).distance_squared(*xi) <= o_reach * o_reach {
                        want.push((i, k));
                    }
                }
            }
            let mut got = Vec::new();
            near.for_each_obstacle(|i, k| {
                if DVec3::from_array(obstacles[k].center).distance_squared(x[i]) <= o_reach * o_reach {
                    got.push((i, k));
                }
            });
            assert_eq!(got, want, "the obstacles within reach");
            obstacles_seen += want.len();
        }
        assert!(
            pairs_seen > 10_000 && obstacles_seen > 100,
            "{pairs_seen} pairs, {obstacles_seen} obstacles"
        );
        // an epoch lasts while the fastest robot covers half the skin
        let fastest = v.iter().map(|v| v.length()).fold(0.0, f64::max);
        let shortest = (0.125 / fastest).floor() as u64;
        assert!(shortest >= 5, "{fastest} m a tick");
        assert!(
            (2..=300 / shortest + 1).contains(&near.epochs()),
            "{} epochs in 300 ticks, each of {shortest} ticks at least",
            near.epochs()
        );
    }

    /// A position that is not finite starts an epoch each tick and is in
    /// no pair within reach; the others' pairs are still found.
    #[test]
    fn a_position_that_is_not_finite_is_in_no_pair() {
        let mut near = NearPairs::new(1.0, 1.0, 0.5, &[]);
        let x = [DVec3::ZERO, DVec3::new(0.5, 0.0, 0.0), DVec3::splat(f64::NAN)];
        for tick in 1..=3 {
            near.update(&x);
            assert_eq!(near.epochs(), tick);
            let mut got = Vec::new();
            near.for_each_pair(|i, j| {
                if x[i].distance_squared(x[j]) <= 1.0 {
                    got.push((i, j));
                }
            });
            assert_eq!(got, vec![(0, 1)]);
        }
    }
}
