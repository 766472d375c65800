//! A uniform grid over the static obstacles: a robot looks at the 27 cells
//! around its own, so it reads O(its neighbours), not O(all obstacles).
//!
//! Built once (obstacles are static); queries allocate nothing once the
//! caller's output buffer has grown, and return indices in ascending order,
//! so the law sums over the same obstacles in the same order as a scan of
//! the whole table would (results are bit-identical).

use glam::DVec3;
use shared_types::Obstacle;

/// Points bucketed by cell (the static obstacles, or the robots of a tick),
/// in a dense 3-D array over their bounding box (compressed rows), so a
/// cell is found in O(1).
#[derive(Debug, Clone, Default)]
pub struct ObstacleGrid {
    reach: f64,
    cell: f64,
    origin: DVec3,
    dims: [i64; 3],
    /// `start[c] .. start[c + 1]` indexes `items` for cell c.
    start: Vec<u32>,
    items: Vec<u32>,
    keys: Vec<u32>,
}

/// The same grid over moving points, rebuilt every tick in place.
pub type PointGrid = ObstacleGrid;

/// Most cells a grid allocates: 8 per point (plus a floor), at most 2
/// million; a larger box gets larger cells (still a correct superset for
/// every query), so a robot that flies far away cannot make a rebuild cost
/// more than O(N).
fn max_cells(points: usize) -> f64 {
    (8.0 * points as f64 + 4096.0).min(2_000_000.0)
}

impl ObstacleGrid {
    /// A grid whose cells are at least `reach` wide: every obstacle whose
    /// centre is within `reach` of a point lies in the 27 cells around it,
    /// which holds with `reach` ≥ sensing radius + obstacle radius + robot
    /// radius.
    pub fn new(obstacles: &[Obstacle], reach: f64) -> Self {
        let mut g = Self::with_cell(reach);
        g.rebuild(obstacles.iter().map(|o| DVec3::from_array(o.center)));
        g
    }

    /// An empty grid with cells at least `reach` wide.
    pub fn with_cell(reach: f64) -> Self {
        ObstacleGrid {
            reach: reach.max(1e-6),
            cell: reach.max(1e-6),
            ..Default::default()
        }
    }

    /// Re-buckets `points` (indexed in order); allocation-free once the
    /// buffers have grown (a counting sort over the cells).
    pub fn rebuild(&mut self, points: impl Iterator<Item = DVec3> + Clone) {
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        let mut count = 0usize;
        for x in points.clone() {
            lo = lo.min(x);
            hi = hi.max(x);
            count += 1;
        }
        if !lo.is_finite() {
            lo = DVec3::ZERO;
            hi = DVec3::ZERO;
        }
        let extent = (hi - lo).max(DVec3::splat(1e-9));
        let volume = extent.x * extent.y * extent.z;
        self.cell = self.reach.max((volume / max_cells(count)).cbrt());
        self.origin = lo;
        let d = (extent / self.cell).floor() + DVec3::ONE;
        self.dims = [d.x as i64, d.y as i64, d.z as i64];
        let ncells = (self.dims[0] * self.dims[1] * self.dims[2]) as usize;
        self.start.clear();
        self.start.resize(ncells + 1, 0);
        self.keys.clear();
        for x in points.clone() {
            let c = self.coords(x);
            let k = self.index(c).unwrap_or(0) as u32;
            self.keys.push(k);
            self.start[k as usize + 1] += 1;
        }
        for c in 0..ncells {
            self.start[c + 1] += self.start[c];
        }
        self.items.clear();
        self.items.resize(self.keys.len(), 0);
        // place in index order: items within a cell stay ascending
        for (i, &k) in self.keys.iter().enumerate() {
            let slot = &mut self.start[k as usize];
            self.items[*slot as usize] = i as u32;
            *slot += 1;
        }
        // `start[c]` now holds the end of cell c: shift back
        for c in (1..=ncells).rev() {
            self.start[c] = self.start[c - 1];
        }
        self.start[0] = 0;
    }

    fn coords(&self, x: DVec3) -> [i64; 3] {
        let c = ((x - self.origin) / self.cell).floor();
        [c.x as i64, c.y as i64, c.z as i64]
    }

    fn index(&self, c: [i64; 3]) -> Option<usize> {
        let [dx, dy, dz] = self.dims;
        if c[0] < 0 || c[1] < 0 || c[2] < 0 || c[0] >= dx || c[1] >= dy || c[2] >= dz {
            return None;
        }
        Some(((c[0] * dy + c[1]) * dz + c[2]) as usize)
    }

    /// Writes into `out` (cleared first), in ascending order, the indices of
    /// the points in the 27 cells around `x`.
    pub fn query(&self, x: DVec3, out: &mut Vec<u32>) {
        out.clear();
        if self.start.len() < 2 {
            return;
        }
        let c = self.coords(x);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(k) = self.index([c[0] + dx, c[1] + dy, c[2] + dz]) {
                        let (s, e) = (self.start[k] as usize, self.start[k + 1] as usize);
                        out.extend_from_slice(&self.items[s..e]);
                    }
                }
            }
        }
        out.sort_unstable();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn query_finds_every_obstacle_within_reach_in_order() {
        let mut obstacles = Vec::new();
        let mut s = 1u64;
        for _ in 0..2000 {
            let mut r = || {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 20.0
            };
            obstacles.push(Obstacle {
                center: [r(), r(), r()],
                radius: 0.0,
            });
        }
        let reach = 0.8;
        let g = ObstacleGrid::new(&obstacles, reach);
        let mut out = Vec::new();
        for q in [DVec3::ZERO, DVec3::new(3.3, -7.1, 9.9), DVec3::new(-9.99, 0.01, -0.4)] {
            g.query(q, &mut out);
            assert!(out.windows(2).all(|w| w[0] < w[1]), "ascending, no repeats");
            for (i, o) in obstacles.iter().enumerate() {
                if DVec3::from_array(o.center).distance(q) <= reach {
                    assert!(out.binary_search(&(i as u32)).is_ok(), "missed obstacle {i}");
                }
            }
            assert!(out.len() < obstacles.len() / 10, "a neighbourhood, not everything");
        }
    }
}

/// Each robot's neighbourhood among the swarm: the robots within
/// max(R_s, R + 2 r_robot) — every robot the law can use, in id order, so
/// the law gives the same bits as with the whole swarm.
#[derive(Debug, Clone, Default)]
pub struct Neighbourhood {
    grid: PointGrid,
    idx: Vec<u32>,
    buf: Vec<shared_types::RobotSample>,
}

/// Up to this many robots a robot scans the whole swarm (the law filters by
/// distance itself, so the result is the same).
pub const SMALL_SWARM: usize = 128;

/// The neighbourhood radius for parameters `p`, m.
pub fn neighbour_reach(p: &crate::LawParams) -> f64 {
    p.comm_radius.max(p.sensing_radius + 2.0 * p.robot_radius)
}

impl Neighbourhood {
    /// For parameters `p`.
    pub fn new(p: &crate::LawParams) -> Self {
        Neighbourhood {
            grid: PointGrid::with_cell(neighbour_reach(p)),
            idx: Vec::new(),
            buf: Vec::new(),
        }
    }

    /// Buckets this tick's robots (index = id); small swarms are not
    /// bucketed: scanning them is cheaper than a grid query.
    pub fn rebuild(&mut self, robots: &[shared_types::RobotSample]) {
        if robots.len() > SMALL_SWARM {
            self.grid.rebuild(robots.iter().map(|r| DVec3::from_array(r.position)));
        }
    }

    /// The robots near `x` (a superset of those within reach), in id order.
    /// When that is every robot, the swarm's own slice (no copy).
    pub fn gather<'a>(
        &'a mut self,
        x: DVec3,
        robots: &'a [shared_types::RobotSample],
    ) -> &'a [shared_types::RobotSample] {
        if robots.len() <= SMALL_SWARM {
            return robots;
        }
        self.grid.query(x, &mut self.idx);
        if self.idx.len() == robots.len() {
            return robots;
        }
        self.buf.clear();
        self.buf
            .extend(self.idx.iter().filter_map(|&i| robots.get(i as usize).copied()));
        &self.buf
    }
}
