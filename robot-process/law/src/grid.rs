//! A uniform grid over points — the static obstacles, or the robots of a
//! tick, rebuilt in place — so a robot reads O(its neighbours), not O(all).
//!
//! Built once for the obstacles, rebuilt in place for robots; queries allocate nothing once the
//! caller's output buffer has grown, and return indices in ascending order,
//! so the law sums over the same obstacles in the same order as a scan of
//! the whole table would (results are bit-identical).

use glam::DVec3;
use shared_types::Obstacle;

/// Points bucketed by cell (the static obstacles, or the robots of a tick),
/// in a dense 3-D array over their bounding box (compressed rows), so a
/// cell is found in O(1).
#[derive(Debug, Clone, Default)]
pub struct Grid {
    reach: f64,
    cell: f64,
    origin: DVec3,
    dims: [i64; 3],
    /// `start ++ items`, as the index publishes them: `start` (the first
    /// `cells + 1` words) is such that `start[c] .. start[c + 1]` indexes
    /// `items` (the rest, a point's index each) for cell c. One buffer, so
    /// the index is written out in one copy.
    words: Vec<u32>,
    cells: usize,
    keys: Vec<u32>,
}

/// Most cells a grid allocates: 8 per point (plus a floor), at most 2
/// million; a larger box gets larger cells (still a correct superset for
/// every query), so a robot that flies far away cannot make a rebuild cost
/// more than O(N).
fn max_cells(points: usize) -> f64 {
    (8.0 * points as f64 + 4096.0).min(2_000_000.0)
}

/// The [`GridView::words`] the neighbourhood index is sized for, `points`
/// points: the starts of `max_cells` cells and one more, and the points.
/// Rounding the dimensions up can give a grid a little larger; the sim does
/// not publish that one, and the robot processes bucket the swarm
/// themselves.
pub fn index_words_max(points: usize) -> usize {
    max_cells(points) as usize + 1 + points
}

impl Grid {
    /// A grid whose cells are at least `reach` wide: a query finds every
    /// obstacle whose centre is within `reach` of a point (in at most the
    /// 27 cells around it), so `reach` ≥ sensing radius + obstacle radius +
    /// robot radius serves the law.
    pub fn new(obstacles: &[Obstacle], reach: f64) -> Self {
        let mut g = Self::with_cell(reach);
        g.rebuild(obstacles.iter().map(|o| DVec3::from_array(o.center)));
        g
    }

    /// The reach the grid was made for, m.
    pub fn reach(&self) -> f64 {
        self.reach
    }

    /// An empty grid with cells at least `reach` wide.
    pub fn with_cell(reach: f64) -> Self {
        Grid {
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
        self.cells = ncells;
        self.words.clear();
        self.words.resize(ncells + 1 + count, 0);
        self.keys.clear();
        for x in points.clone() {
            let c = self.coords(x);
            let k = self.index(c).unwrap_or(0) as u32;
            self.keys.push(k);
            self.words[k as usize + 1] += 1;
        }
        let (start, items) = self.words.split_at_mut(ncells + 1);
        // the running sum in a register: `start[c + 1] += start[c]` made
        // each cell wait for the store of the one before
        let mut sum = 0u32;
        for s in start.iter_mut() {
            sum += *s;
            *s = sum;
        }
        // place in index order: items within a cell stay ascending
        for (i, &k) in self.keys.iter().enumerate() {
            let slot = &mut start[k as usize];
            items[*slot as usize] = i as u32;
            *slot += 1;
        }
        // `start[c]` now holds the end of cell c: shift back
        start.copy_within(..ncells, 1);
        start[0] = 0;
    }

    fn coords(&self, x: DVec3) -> [i64; 3] {
        cell_coords(self.origin, self.cell, x)
    }

    fn index(&self, c: [i64; 3]) -> Option<usize> {
        let [dx, dy, dz] = self.dims;
        if c[0] < 0 || c[1] < 0 || c[2] < 0 || c[0] >= dx || c[1] >= dy || c[2] >= dz {
            return None;
        }
        Some(((c[0] * dy + c[1]) * dz + c[2]) as usize)
    }

    /// The grid as plain data, to query or to publish.
    pub fn view(&self) -> GridView<'_> {
        GridView {
            reach: self.reach,
            cell: self.cell,
            origin: self.origin,
            dims: self.dims,
            words: &self.words,
            start: self.words.get(..self.cells + 1).unwrap_or(&[]),
            items: self.words.get(self.cells + 1..).unwrap_or(&[]),
            epoch: None,
        }
    }

    /// Writes into `out` (cleared first), in ascending order, the indices of
    /// the points in the cells around `x`: every point within `reach` of
    /// `x`, and some beyond.
    pub fn query(&self, x: DVec3, out: &mut Vec<u32>) {
        self.view().query(x, out);
    }

    /// Calls `f` with the index of each point of [`Grid::query`],
    /// in the grid's cell order (deterministic; no sort, no buffer).
    pub fn for_each_near(&self, x: DVec3, f: impl FnMut(u32)) {
        self.view().for_each_near(x, f);
    }

    /// [`Grid::for_each_near`] out to `r` instead of the reach
    /// ([`GridView::for_each_within`]).
    pub fn for_each_within(&self, x: DVec3, r: f64, f: impl FnMut(u32)) {
        self.view().for_each_within(x, r, f);
    }
}

fn cell_coords(origin: DVec3, cell: f64, x: DVec3) -> [i64; 3] {
    // floor by truncation (f64::floor is a libm call on baseline x86-64)
    let floor = |v: f64| {
        let t = v as i64;
        if (t as f64) > v {
            t - 1
        } else {
            t
        }
    };
    let c = (x - origin) / cell;
    [floor(c.x), floor(c.y), floor(c.z)]
}

/// A grid's cells, borrowed: the grid a process built itself, or the
/// neighbourhood index the sim publishes with each state sample.
#[derive(Debug, Clone, Copy)]
pub struct GridView<'a> {
    reach: f64,
    cell: f64,
    origin: DVec3,
    dims: [i64; 3],
    /// `start ++ items`.
    words: &'a [u32],
    /// `start[c] .. start[c + 1]` indexes `items` for cell c.
    start: &'a [u32],
    items: &'a [u32],
    /// The neighbour lists' epoch of the state indexed and whether the
    /// state is its first, when the publisher checked it.
    epoch: Option<(u64, bool)>,
}

impl<'a> GridView<'a> {
    /// The index as the sim publishes it: the header and `start ++ items`.
    /// None if the two do not fit together.
    pub fn from_index(h: &shared_types::IndexHeader, payload: &'a [u32]) -> Option<Self> {
        let cells = h.cells as usize;
        let dims_ok = h.dims.iter().all(|&d| d >= 1) && h.dims.iter().product::<i64>() == cells as i64;
        if !dims_ok || payload.len() != cells + 1 + h.robots as usize || !(h.cell >= h.reach && h.reach > 0.0) {
            return None;
        }
        let (start, items) = payload.split_at(cells + 1);
        Some(GridView {
            reach: h.reach,
            cell: h.cell,
            origin: DVec3::from_array(h.origin),
            dims: h.dims,
            words: payload,
            start,
            items,
            epoch: (h.epoch > 0).then_some((h.epoch, h.epoch_start == 1)),
        })
    }

    /// This view with the lists' epoch of the state it indexes
    /// ([`Neighbourhood::epoch`]), for publishing.
    pub fn with_epoch(self, epoch: Option<(u64, bool)>) -> Self {
        GridView { epoch, ..self }
    }

    /// The lists' epoch of the state indexed, and whether the state is its
    /// first, when the publisher checked it.
    pub fn epoch(&self) -> Option<(u64, bool)> {
        self.epoch
    }

    /// The header describing this grid (for publishing), with `seq`.
    pub fn header(&self, seq: u64) -> shared_types::IndexHeader {
        shared_types::IndexHeader {
            seq,
            origin: self.origin.to_array(),
            reach: self.reach,
            cell: self.cell,
            dims: self.dims,
            cells: (self.start.len().saturating_sub(1)) as u32,
            robots: self.items.len() as u32,
            epoch: self.epoch.map_or(0, |e| e.0),
            epoch_start: self.epoch.map_or(0, |e| u32::from(e.1)),
            reserved: 0,
        }
    }

    /// `start ++ items`, as the index publishes them.
    pub fn words(&self) -> &'a [u32] {
        self.words
    }

    /// Calls `f` with the range of `items` of each run of cells that the
    /// box [x − r, x + r] overlaps (at most 3 × 3 × 3 cells for `r` up to
    /// the reach, since cells are at least `reach` wide; fewer where cells
    /// are wider): one range per (x, y) column, its cells being consecutive
    /// in the layout.
    fn for_each_run(&self, x: DVec3, r: f64, mut f: impl FnMut(&[u32])) {
        if self.start.len() < 2 {
            return;
        }
        let lo = cell_coords(self.origin, self.cell, x - DVec3::splat(r));
        let hi = cell_coords(self.origin, self.cell, x + DVec3::splat(r));
        let [dx_n, dy_n, dz_n] = self.dims;
        let z0 = lo[2].max(0);
        let z1 = hi[2].min(dz_n - 1);
        if z0 > z1 {
            return;
        }
        for ix in lo[0].max(0)..=hi[0].min(dx_n - 1) {
            for iy in lo[1].max(0)..=hi[1].min(dy_n - 1) {
                let row = (ix * dy_n + iy) * dz_n;
                let s = self.start.get((row + z0) as usize);
                let e = self.start.get((row + z1 + 1) as usize);
                if let (Some(&s), Some(&e)) = (s, e) {
                    if let Some(run) = self.items.get(s as usize..e as usize) {
                        f(run);
                    }
                }
            }
        }
    }

    /// [`Grid::query`] on this view.
    pub fn query(&self, x: DVec3, out: &mut Vec<u32>) {
        out.clear();
        self.for_each_run(x, self.reach, |run| out.extend_from_slice(run));
        out.sort_unstable();
    }

    /// [`Grid::for_each_near`] on this view.
    pub fn for_each_near(&self, x: DVec3, f: impl FnMut(u32)) {
        self.for_each_within(x, self.reach, f);
    }

    /// Calls `f` with the index of each point in the cells that the box
    /// [x − r, x + r] overlaps: every point within `r` of `x`, and some
    /// beyond, for any `r` (beyond the reach, more than 27 cells).
    pub fn for_each_within(&self, x: DVec3, r: f64, mut f: impl FnMut(u32)) {
        self.for_each_run(x, r, |run| run.iter().for_each(|&i| f(i)));
    }
}

/// How far an obstacle's surface can be and still matter: R + its radius +
/// the robot's radius.
pub fn grid_reach(obstacles: &[Obstacle], p: &crate::LawParams) -> f64 {
    let max_r = obstacles.iter().map(|o| o.radius).fold(0.0, f64::max);
    p.sensing_radius + max_r + p.robot_radius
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
        let g = Grid::new(&obstacles, reach);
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

    /// `for_each_within` finds every point within `r` of a point, for `r`
    /// below, at and beyond the cells' width (more than the 27 cells
    /// around it), and reads fewer cells for a shorter `r`.
    #[test]
    fn within_finds_every_point_out_to_any_radius() {
        let mut s = 5u64;
        let mut r = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 20.0
        };
        let points: Vec<DVec3> = (0..3000).map(|_| DVec3::new(r(), r(), r())).collect();
        let mut g = Grid::with_cell(0.8);
        g.rebuild(points.iter().copied());
        assert!(
            (g.view().cell - 0.8).abs() < 1e-12,
            "cells of the reach: {}",
            g.view().cell
        );
        for q in [DVec3::ZERO, DVec3::new(3.3, -7.1, 9.9), DVec3::new(-9.99, 0.01, -0.4)] {
            let mut seen = Vec::new();
            for radius in [0.5, 0.8, 1.3, 2.1] {
                let mut found = Vec::new();
                g.for_each_within(q, radius, |i| found.push(i));
                found.sort_unstable();
                for (i, x) in points.iter().enumerate() {
                    if x.distance(q) <= radius {
                        assert!(
                            found.binary_search(&(i as u32)).is_ok(),
                            "r = {radius}: missed point {i}"
                        );
                    }
                }
                seen.push(found.len());
            }
            // beyond the reach the box takes more cells than the 27
            let mut near = 0;
            g.for_each_near(q, |_| near += 1);
            assert!(seen[3] > near && seen[0] <= near, "{seen:?} against {near}");
        }
    }
}

#[cfg(test)]
mod listed_tests {
    use super::*;
    use shared_types::RobotSample;

    fn lcg(s: &mut u64) -> f64 {
        *s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*s >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Robot `id` at `position` moving at `velocity` (m a tick).
    fn robot(id: u32, position: [f64; 3], velocity: [f64; 3]) -> RobotSample {
        RobotSample {
            position,
            velocity,
            fiedler: 0.0,
            id,
            status: 0,
            estimator: Default::default(),
        }
    }

    /// The parameters of the tests of given epochs: a reach of 1 m.
    fn given_params() -> crate::LawParams {
        crate::LawParams {
            comm_radius: 1.0,
            sensing_radius: 0.4,
            ..crate::LawParams::default()
        }
    }

    /// The robots within `reach` of `x`, in id order, from a scan of all.
    fn scan(robots: &[RobotSample], x: DVec3, reach: f64) -> Vec<u32> {
        robots
            .iter()
            .filter(|r| DVec3::from_array(r.position).distance_squared(x) <= reach * reach * (1.0 + 1e-9))
            .map(|r| r.id)
            .collect()
    }

    /// Lists under epochs another process checked (the sim's, published
    /// with the index) give what a scan gives: for a process that sees
    /// every state, one that misses some (an epoch's first among them), and
    /// one that switches now and then to checking for itself (a state sent
    /// without its epoch) and back.
    #[test]
    fn given_epochs_give_the_robots_a_scan_gives() {
        let p = given_params();
        let reach = neighbour_reach(&p);
        let n = 600u32;
        let mut seed = 11u64;
        let mut robots: Vec<RobotSample> = (0..n)
            .map(|id| {
                let position = [0; 3].map(|_| lcg(&mut seed) * 10.0);
                robot(id, position, [0; 3].map(|_| (lcg(&mut seed) - 0.5) * 0.04))
            })
            .collect();
        let mut sim = Neighbourhood::new(&p);
        // the robots each process serves: few enough to join an epoch late
        // with wider lists
        const SERVED: usize = 75;
        assert!(SERVED * JOIN_LATE_SHARE <= n as usize);
        // every state, some states, switching to its own check and back
        let mut procs = [Neighbourhood::new(&p), Neighbourhood::new(&p), Neighbourhood::new(&p)];
        let (mut sim_epochs, mut missed_starts, mut own_checks) = (0, 0, 0);
        let (mut listed, mut states) = ([0usize; 3], [0usize; 3]);
        let mut joined = [0usize; 3];
        for tick in 0..500u64 {
            for r in robots.iter_mut() {
                for a in 0..3 {
                    r.position[a] += r.velocity[a];
                }
            }
            sim.rebuild(&robots);
            sim.begin_listed(&robots);
            let Some(epoch) = sim.epoch() else {
                panic!("a swarm of {n} is checked")
            };
            sim_epochs += usize::from(epoch.1);
            let view = sim.grid().view().with_epoch(Some(epoch));
            for (k, hood) in procs.iter_mut().enumerate() {
                let served = match k {
                    0 => true,
                    _ => lcg(&mut seed) < 0.6,
                };
                if !served {
                    missed_starts += usize::from(epoch.1);
                    continue;
                }
                states[k] += 1;
                if k == 2 && tick % 23 < 4 {
                    own_checks += 1;
                    hood.begin_listed(&robots);
                } else {
                    let Some((e, start)) = view.epoch() else {
                        panic!("the view carries the epoch")
                    };
                    hood.begin_listed_given(&robots, e, start, SERVED);
                    // the epoch joined, after its first state too: no check
                    // of the swarm here (it would have kept the anchors)
                    assert!(
                        hood.anchors.is_empty(),
                        "process {k}, tick {tick}: checked the swarm itself"
                    );
                    joined[k] += usize::from(hood.joined && hood.epoch_start);
                }
                for id in (0..n).step_by(n as usize / SERVED) {
                    let x = DVec3::from_array(robots[id as usize].position);
                    let want = scan(&robots, x, reach);
                    let got: Vec<u32> = hood
                        .gather_listed(Some(&view), id, x, &robots)
                        .iter()
                        .map(|r| r.id)
                        .collect();
                    assert_eq!(got, want, "process {k}, tick {tick}, robot {id}");
                    // served from its list (not from the grid)
                    let used = hood.listing && hood.lists.get(id as usize).is_some_and(|l| l.epoch == hood.epoch);
                    listed[k] += usize::from(used);
                }
            }
        }
        assert!(sim_epochs > 3 && sim_epochs < 200, "{sim_epochs} epochs");
        assert!(missed_starts > 0 && own_checks > 20, "{missed_starts} {own_checks}");
        // epochs joined after their first state: never by the process that
        // sees every state; by the others, after a missed start or a check
        // of their own
        assert_eq!(joined[0], 0);
        assert!(joined[1] > 0 && joined[2] > 0, "{joined:?}");
        // lists serve nearly every robot of every state, after a missed
        // epoch start too: SERVED robots served per state
        for k in 0..3 {
            let share = listed[k] as f64 / (SERVED * states[k]) as f64;
            assert!(share > 0.9, "process {k}: lists served {share:.3} of the robots");
        }
    }

    /// A process that joins a given epoch after its first state lists,
    /// from the state it joins at, every robot that comes within reach
    /// later in the epoch. Two robots reach + 1.9 half-skins apart at the
    /// epoch's start move 0.99 of a half-skin each: apart (reach + 3.88
    /// half-skins, beyond a list of reach + skin) at the state the late
    /// process joins at, then within reach of each other; the sim's check
    /// sees no new epoch. A late process that serves more than
    /// 1/[`JOIN_LATE_SHARE`] of the swarm checks it itself instead.
    #[test]
    fn an_epoch_joined_late_lists_the_robots_that_come_within_reach() {
        let p = given_params();
        let reach = neighbour_reach(&p);
        let h = reach / 8.0;
        let d = reach + 1.9 * h;
        let n = 200u32;
        let at_rest = |id: u32, position: [f64; 3]| robot(id, position, [0.0; 3]);
        // the grid's cells: reach + skin (the swarm's box is small
        // enough that they are not widened)
        let cell = 1.25 * reach;
        // robots 0 and 1 on the x axis; robot 2 far from them, 0.99 cell
        // before robot 0's place at the join in x: the grid starts there,
        // so the 27 cells around robot 0 end 1.01 cells after it, short of
        // robot 1 (1.19 cells away); the others far from every robot
        let state = |a: f64, b: f64| -> Vec<RobotSample> {
            (0..n)
                .map(|id| match id {
                    0 => at_rest(0, [a, 0.0, 0.0]),
                    1 => at_rest(1, [b, 0.0, 0.0]),
                    2 => at_rest(2, [-0.99 * h - 0.99 * cell, 5.0 * reach, 5.0 * reach]),
                    _ => {
                        let k = f64::from(id);
                        let at = [(k % 6.0), (k / 6.0).floor() % 6.0, (k / 36.0).floor()];
                        at_rest(id, at.map(|c| 3.0 * reach * c + 5.0 * reach))
                    }
                })
                .collect()
        };
        let states = [
            state(0.0, d),
            state(-0.99 * h, d + 0.99 * h),
            state(0.99 * h, d - 0.99 * h),
        ];
        let mut sim = Neighbourhood::new(&p);
        let (mut on_time, mut late, mut late_many) =
            (Neighbourhood::new(&p), Neighbourhood::new(&p), Neighbourhood::new(&p));
        for (t, robots) in states.iter().enumerate() {
            sim.rebuild(robots);
            sim.begin_listed(robots);
            assert_eq!(sim.epoch(), Some((1, t == 0)), "state {t}: one epoch");
            assert!((sim.grid().view().cell - cell).abs() < 1e-12, "cells of reach + skin");
            let view = sim.grid().view().with_epoch(sim.epoch());
            let x = DVec3::from_array(robots[0].position);
            let want = scan(robots, x, reach);
            assert_eq!(want, if t == 2 { vec![0, 1] } else { vec![0] }, "state {t}");
            for (name, hood, served) in [
                ("on time", &mut on_time, 1),
                ("late", &mut late, n as usize / JOIN_LATE_SHARE),
                ("late, serving more", &mut late_many, n as usize / JOIN_LATE_SHARE + 1),
            ] {
                if t == 0 && name != "on time" {
                    continue;
                }
                hood.begin_listed_given(robots, 1, t == 0, served);
                // only the process that serves more checks the swarm itself
                // (and keeps the positions it checks against)
                assert_eq!(
                    !hood.anchors.is_empty(),
                    served * JOIN_LATE_SHARE > n as usize,
                    "{name}, state {t}"
                );
                let got: Vec<u32> = hood
                    .gather_listed(Some(&view), 0, x, robots)
                    .iter()
                    .map(|r| r.id)
                    .collect();
                assert_eq!(got, want, "{name}, state {t}");
                assert!(
                    hood.listing && hood.lists[0].epoch == hood.epoch,
                    "{name}, state {t}: served from a list"
                );
            }
        }
        assert!(late.joined && !on_time.joined && !late_many.joined);
    }

    /// A moving swarm, served with lists, through the sim's index and
    /// through its own grid, a robot first served in the middle of an
    /// epoch, and states served without lists in between: every robot's
    /// neighbours are at every tick exactly those within reach, in id order.
    #[test]
    fn lists_give_what_a_scan_of_the_swarm_gives() {
        let p = crate::LawParams {
            comm_radius: 1.5,
            ..crate::LawParams::default()
        };
        let reach = neighbour_reach(&p);
        // the last 140 in a cluster tighter than the reach: more candidates
        // than the fixed lists of 128 before held
        let n = 400 + 140;
        let mut seed = 3u64;
        let mut robots: Vec<RobotSample> = (0..n)
            .map(|id| {
                let position = if id < 400 {
                    [0; 3].map(|_| lcg(&mut seed) * 12.0)
                } else {
                    [0; 3].map(|_| 6.0 + lcg(&mut seed) * 0.5)
                };
                let speed = if id < 400 { 0.03 } else { 0.002 };
                robot(id, position, [0; 3].map(|_| (lcg(&mut seed) - 0.5) * speed))
            })
            .collect();
        let mut sim = Neighbourhood::new(&p);
        let mut with_index = Neighbourhood::new(&p);
        let mut own = Neighbourhood::new(&p);
        let (mut epochs, mut served, mut crowded) = (0, 0, 0);
        // robot 7 is first served on a state inside an epoch (not its first)
        let mut seven_from = None;
        for tick in 0..400u64 {
            for r in robots.iter_mut() {
                for a in 0..3 {
                    r.position[a] += r.velocity[a];
                }
            }
            sim.rebuild(&robots);
            let view = sim.grid().view();
            let plain = tick % 37 == 5; // now and then a state served without lists
            if plain {
                // as the fault path does: bucketing turns lists off
                with_index.rebuild(&robots);
                own.rebuild(&robots);
            } else {
                with_index.begin_listed(&robots);
                own.rebuild(&robots);
                own.begin_listed(&robots);
                epochs += usize::from(own.epoch_start);
                if tick >= 100 && seven_from.is_none() && !own.epoch_start && !with_index.epoch_start {
                    seven_from = Some(tick);
                }
            }
            for id in (0..n).filter(|&id| id != 7 || seven_from.is_some()) {
                let x = DVec3::from_array(robots[id as usize].position);
                let want = scan(&robots, x, reach);
                let a: Vec<u32> = with_index
                    .gather_listed(Some(&view), id, x, &robots)
                    .iter()
                    .map(|r| r.id)
                    .collect();
                let b: Vec<u32> = own.gather_listed(None, id, x, &robots).iter().map(|r| r.id).collect();
                assert_eq!(a, want, "index, tick {tick}, robot {id}");
                assert_eq!(b, want, "own grid, tick {tick}, robot {id}");
                served += 1;
                let list = own.lists[id as usize];
                crowded += usize::from(!plain && list.epoch == own.epoch && want.len() > 128 && list.len > 128);
            }
            // served from another slice than the one checked: no lists,
            // the same answer
            if !plain && tick % 50 == 0 {
                let copy = robots.clone();
                let x = DVec3::from_array(copy[3].position);
                let direct: Vec<u32> = with_index
                    .gather_in(Some(&view), x, &copy)
                    .iter()
                    .map(|r| r.id)
                    .collect();
                let other: Vec<u32> = with_index
                    .gather_listed(Some(&view), 3, x, &copy)
                    .iter()
                    .map(|r| r.id)
                    .collect();
                assert_eq!(other, direct);
            }
        }
        assert!(
            seven_from.is_some_and(|t| t < 300),
            "robot 7 joined mid-epoch: {seven_from:?}"
        );
        assert!(crowded > 1000, "robots listed with more than 128 candidates: {crowded}");
        // the lists were used, and renewed as the swarm moved
        assert!(epochs > 3 && epochs < 100, "{epochs} epochs");
        assert!(served > 100_000);
        assert!(
            own.lists.iter().filter(|l| l.epoch == own.epoch).count() > 300,
            "most robots listed this epoch"
        );
    }
}

/// Each robot's neighbourhood among the swarm: the robots within
/// max(R_s, R + 2 r_robot) — every robot the law can use, in id order, so
/// the law gives the same bits as with the whole swarm.
///
/// Robots of a state served without faults also keep Verlet lists
/// ([`Neighbourhood::begin_listed`], [`Neighbourhood::gather_listed`]):
/// each robot's candidates within reach + skin, built on the first state of
/// an epoch; an epoch lasts while every robot of the swarm stays within
/// half the skin of where it was at its start, so every robot within reach
/// of another is in the other's list. A process that joins an epoch the sim
/// checked ([`Neighbourhood::begin_listed_given`]) after its first state
/// builds its lists on the state it joins at, out to reach + 2 × skin:
/// every robot of every state of the epoch is within half the skin of where
/// it was at the start, so within a skin of where it was at the join, and
/// two robots within reach of each other were within reach + 2 × skin
/// there.
#[derive(Debug, Clone, Default)]
pub struct Neighbourhood {
    grid: Grid,
    reach2: f64,
    /// (reach + skin)², a hair wider.
    listed2: f64,
    /// reach + 2 × skin, a hair wider, and its square: the lists of an
    /// epoch joined after its first state.
    joined_r: f64,
    joined2: f64,
    /// (skin / 2)².
    half_skin2: f64,
    idx: Vec<u32>,
    buf: Vec<shared_types::RobotSample>,
    /// Every robot's position at the start of the epoch (empty while the
    /// epochs are given: [`Neighbourhood::begin_listed_given`]).
    anchors: Vec<DVec3>,
    /// The swarm's size at the epoch's start.
    swarm: usize,
    /// The given epoch the current one is (None: checked here).
    given: Option<u64>,
    /// The given epoch was joined after its first state: lists out to
    /// `joined_r`.
    joined: bool,
    epoch: u64,
    /// The current state is the epoch's first (lists are built from it).
    epoch_start: bool,
    /// Lists are used for the current state.
    listing: bool,
    /// Where the state begin_listed checked lies (lists serve only that
    /// slice).
    state_at: usize,
    /// Each robot's list, by id.
    lists: Vec<RobotList>,
    /// The current epoch's lists, one after another (emptied when an
    /// epoch's first list is made: older lists are never read). It only
    /// grows, so a robot of any density keeps a list (a fixed list of 128
    /// sent the densest robots of swarm-1024-connected, up to 215
    /// candidates, to a grid query every tick).
    pool: Vec<u32>,
    /// The epoch the pool's lists are of.
    pool_epoch: u64,
}

/// One robot's candidates for an epoch, in id order:
/// `pool[start..start + len]` of the [`Neighbourhood`] while `epoch` is
/// the current one.
#[derive(Debug, Clone, Copy, Default)]
struct RobotList {
    epoch: u64,
    start: u32,
    len: u32,
}

/// A process that joins a given epoch after its first state lists its
/// robots out to reach + 2 × skin when it serves at most this share of the
/// swarm (1/8), and else checks the whole swarm itself on every state
/// ([`Neighbourhood::begin_listed_given`]): the wider lists read ~1.7× the
/// candidates for each robot served, the check one position for each robot
/// of the swarm. `cargo bench --bench runtime -- 'robot_process_(64|256|1024)_of_1024/(serve|serve_joined_late|serve_own_check)$'`
/// with this share set to 1 (every group joins late with the wider lists),
/// five invocations in a busy hour, µs a state, joined late / checking
/// itself: 64 robots 28–46 / 46–53 (the wider lists faster in 5 of 5); 256
/// of them (three invocations) 164–185 / 110–170 and all 1 024 457–792 /
/// 442–665 (the check faster in 3 of 3 and 4 of 5).
pub const JOIN_LATE_SHARE: usize = 8;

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
        let reach = neighbour_reach(p);
        let skin = reach / 4.0;
        Neighbourhood {
            // the grid (and the index the sim publishes from it) finds every
            // robot within reach + skin, what a list needs
            grid: Grid::with_cell(reach + skin),
            // a hair wider than the reach: rounding never drops a robot the
            // law would use
            reach2: reach * reach * (1.0 + 1e-9),
            listed2: (reach + skin) * (reach + skin) * (1.0 + 1e-9),
            joined_r: (reach + 2.0 * skin) * (1.0 + 1e-9),
            joined2: (reach + 2.0 * skin) * (reach + 2.0 * skin) * (1.0 + 1e-9),
            half_skin2: skin * skin / 4.0,
            ..Default::default()
        }
    }

    /// Starts serving a state with lists: a new epoch if any robot has
    /// moved more than half the skin since the last one began (or the
    /// swarm's size changed, or a position is not finite). Until the next
    /// [`Neighbourhood::rebuild`], [`Neighbourhood::gather_listed`] uses the
    /// lists. Allocation-free once the swarm's size is known.
    pub fn begin_listed(&mut self, robots: &[shared_types::RobotSample]) {
        self.listing = robots.len() > SMALL_SWARM;
        self.state_at = robots.as_ptr() as usize;
        if !self.listing {
            return;
        }
        let h = self.half_skin2;
        // after given epochs the anchors are empty: a new epoch
        let moved = self.anchors.len() != robots.len()
            || self.anchors.iter().zip(robots).any(|(a, r)| {
                let d = a.distance_squared(DVec3::from_array(r.position));
                d > h || d.is_nan()
            });
        self.epoch_start = moved;
        self.given = None;
        if moved {
            self.joined = false;
            self.epoch += 1;
            self.swarm = robots.len();
            self.anchors.clear();
            self.anchors
                .extend(robots.iter().map(|r| DVec3::from_array(r.position)));
        }
    }

    /// [`Neighbourhood::begin_listed`] with the epoch another process
    /// checked on this very state by the same rule (the sim, once for every
    /// robot process: [`Neighbourhood::epoch`] there, published with the
    /// neighbourhood index): `epoch` and whether the state is its first;
    /// `served`: how many robots this process serves. A given epoch new here
    /// is a new one here too, its lists built from this state, and lasts as
    /// long as the given one; the check over the whole swarm is not made.
    /// Joined at its first state, the lists reach as far as the process's
    /// own epochs' (reach + skin). Joined after it (the first state missed,
    /// or served without its epoch) by a process that serves at most
    /// 1/[`JOIN_LATE_SHARE`] of the swarm, they reach out to reach + 2 × skin
    /// (see [`Neighbourhood`]); a process that serves more checks the swarm
    /// itself on every state until the next given epoch, as every process
    /// did before 2026-12-24 (in swarm-1024, whose robots never leave their
    /// first epoch, that was every tick of the run).
    pub fn begin_listed_given(&mut self, robots: &[shared_types::RobotSample], epoch: u64, start: bool, served: usize) {
        let known = self.given == Some(epoch) && self.swarm == robots.len();
        if !known && !start && served.saturating_mul(JOIN_LATE_SHARE) > robots.len() {
            self.begin_listed(robots);
            return;
        }
        self.listing = robots.len() > SMALL_SWARM;
        self.state_at = robots.as_ptr() as usize;
        if known || !self.listing {
            self.epoch_start = false;
            return;
        }
        // a number not used before: no list of an earlier epoch, given or
        // checked here, is taken for this one's
        self.epoch += 1;
        self.given = Some(epoch);
        self.joined = !start;
        self.swarm = robots.len();
        self.epoch_start = true;
        // the next check here starts an epoch of its own
        self.anchors.clear();
    }

    /// The epoch of the state [`Neighbourhood::begin_listed`] last checked
    /// and whether that state is its first (None before the first check,
    /// for a swarm served without lists, and after given epochs).
    pub fn epoch(&self) -> Option<(u64, bool)> {
        (self.listing && self.given.is_none() && self.epoch > 0).then_some((self.epoch, self.epoch_start))
    }

    /// The grid robots are bucketed in (the sim builds the same one to
    /// publish as the neighbourhood index).
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// Buckets this tick's robots (index = id); small swarms are not
    /// bucketed: scanning them is cheaper than a grid query.
    pub fn rebuild(&mut self, robots: &[shared_types::RobotSample]) {
        // a state bucketed here is not known to be an epoch's: no lists
        // until the next begin_listed
        self.listing = false;
        if robots.len() > SMALL_SWARM {
            self.grid.rebuild(robots.iter().map(|r| DVec3::from_array(r.position)));
        }
    }

    /// The robots within reach of `x`, in id order. When every robot is
    /// within reach, the swarm's own slice (no copy).
    pub fn gather<'a>(
        &'a mut self,
        x: DVec3,
        robots: &'a [shared_types::RobotSample],
    ) -> &'a [shared_types::RobotSample] {
        self.gather_in(None, x, robots)
    }

    /// [`Neighbourhood::gather`] through `index` (the sim's, for this very
    /// state sample) instead of this tick's own bucketing when given.
    pub fn gather_in<'a>(
        &'a mut self,
        index: Option<&GridView>,
        x: DVec3,
        robots: &'a [shared_types::RobotSample],
    ) -> &'a [shared_types::RobotSample] {
        if robots.len() <= SMALL_SWARM {
            return robots;
        }
        // the candidates within reach, then in id order: filtering before
        // the sort sorts the few robots within reach, not the 27 cells'
        // worth around them (the sort was most of a robot process's time
        // in a dense swarm)
        collect_within(&self.grid, index, x, robots, None, self.reach2, &mut self.idx);
        emit(&self.idx, &mut self.buf, robots)
    }

    /// [`Neighbourhood::gather_in`] for robot `id` at `x`, from its list
    /// while [`Neighbourhood::begin_listed`] says lists hold for this
    /// state: the same robots in the same order. `robots` must be the
    /// slice `begin_listed` was given, unchanged (another slice is served
    /// without lists); a state served otherwise must [`Neighbourhood::rebuild`].
    pub fn gather_listed<'a>(
        &'a mut self,
        index: Option<&GridView>,
        id: u32,
        x: DVec3,
        robots: &'a [shared_types::RobotSample],
    ) -> &'a [shared_types::RobotSample] {
        if !self.listing || robots.as_ptr() as usize != self.state_at || robots.len() != self.swarm {
            return self.gather_in(index, x, robots);
        }
        let i = id as usize;
        if i >= self.lists.len() {
            // once per robot served, on its first state
            self.lists.resize(i + 1, RobotList::default());
        }
        let within = |k: u32, r2: f64| {
            robots
                .get(k as usize)
                .is_some_and(|r| DVec3::from_array(r.position).distance_squared(x) <= r2)
        };
        let list = &mut self.lists[i];
        if list.epoch != self.epoch {
            if !self.epoch_start {
                // first served after the epoch began: no list this epoch
                return self.gather_in(index, x, robots);
            }
            let (r, r2) = if self.joined {
                (Some(self.joined_r), self.joined2)
            } else {
                (None, self.listed2)
            };
            collect_within(&self.grid, index, x, robots, r, r2, &mut self.idx);
            if self.pool_epoch != self.epoch {
                self.pool.clear();
                self.pool_epoch = self.epoch;
            }
            *list = RobotList {
                epoch: self.epoch,
                start: self.pool.len() as u32,
                len: self.idx.len() as u32,
            };
            self.pool.extend_from_slice(&self.idx);
        }
        let ids = &self.pool[list.start as usize..(list.start + list.len) as usize];
        let reach2 = self.reach2;
        self.idx.clear();
        self.idx.extend(ids.iter().copied().filter(|&k| within(k, reach2)));
        emit(&self.idx, &mut self.buf, robots)
    }
}

/// Into `idx` (cleared first), in id order: the robots within `r2` (a
/// squared distance) of `x`, from the sim's `index` or else `grid`, in the
/// cells out to `r` (None: the grid's reach, whose square `r2` exceeds at
/// most by the hair of rounding margin).
fn collect_within(
    grid: &Grid,
    index: Option<&GridView>,
    x: DVec3,
    robots: &[shared_types::RobotSample],
    r: Option<f64>,
    r2: f64,
    idx: &mut Vec<u32>,
) {
    idx.clear();
    let mut keep = |i: u32| {
        if robots
            .get(i as usize)
            .is_some_and(|r| DVec3::from_array(r.position).distance_squared(x) <= r2)
        {
            idx.push(i);
        }
    };
    match index {
        Some(v) => v.for_each_within(x, r.unwrap_or(v.reach), &mut keep),
        None => grid.for_each_within(x, r.unwrap_or(grid.reach), &mut keep),
    }
    idx.sort_unstable();
}

/// The robots `idx` (in id order) of `robots`: the swarm's own slice when
/// they are all of it, else copied into `buf`.
fn emit<'a>(
    idx: &[u32],
    buf: &'a mut Vec<shared_types::RobotSample>,
    robots: &'a [shared_types::RobotSample],
) -> &'a [shared_types::RobotSample] {
    if idx.len() == robots.len() {
        return robots;
    }
    buf.clear();
    buf.extend(idx.iter().filter_map(|&i| robots.get(i as usize)).copied());
    buf
}
