//! A uniform grid over the static obstacles: a robot looks at the 27 cells
//! around its own, so it reads O(its neighbours), not O(all obstacles).
//!
//! Built once (obstacles are static); queries allocate nothing once the
//! caller's output buffer has grown, and return indices in ascending order,
//! so the law sums over the same obstacles in the same order as a scan of
//! the whole table would (results are bit-identical).

use glam::DVec3;
use shared_types::Obstacle;

/// Obstacles bucketed by cell.
#[derive(Debug, Clone, Default)]
pub struct ObstacleGrid {
    cell: f64,
    /// (cell key, start, end) into `items`, sorted by key.
    cells: Vec<(u64, u32, u32)>,
    items: Vec<u32>,
}

const BIAS: i64 = 1 << 20;

fn key(c: [i64; 3]) -> u64 {
    let f = |v: i64| ((v + BIAS).clamp(0, (1 << 21) - 1)) as u64;
    (f(c[0]) << 42) | (f(c[1]) << 21) | f(c[2])
}

impl ObstacleGrid {
    /// A grid whose cells are `reach` wide: every obstacle whose surface is
    /// within `reach` of a point lies in the 27 cells around it, provided
    /// `reach` ≥ sensing radius + obstacle radius + robot radius.
    pub fn new(obstacles: &[Obstacle], reach: f64) -> Self {
        let cell = reach.max(1e-6);
        let mut keyed: Vec<(u64, u32)> = obstacles
            .iter()
            .enumerate()
            .map(|(i, o)| (key(Self::coords(cell, DVec3::from_array(o.center))), i as u32))
            .collect();
        keyed.sort_unstable();
        let mut cells: Vec<(u64, u32, u32)> = Vec::new();
        for (pos, &(k, _)) in keyed.iter().enumerate() {
            match cells.last_mut() {
                Some(last) if last.0 == k => last.2 = pos as u32 + 1,
                _ => cells.push((k, pos as u32, pos as u32 + 1)),
            }
        }
        ObstacleGrid {
            cell,
            cells,
            items: keyed.into_iter().map(|(_, i)| i).collect(),
        }
    }

    fn coords(cell: f64, x: DVec3) -> [i64; 3] {
        let c = (x / cell).floor();
        [c.x as i64, c.y as i64, c.z as i64]
    }

    /// Writes into `out` (cleared first), in ascending order, the indices of
    /// the obstacles in the 27 cells around `x`.
    pub fn query(&self, x: DVec3, out: &mut Vec<u32>) {
        out.clear();
        let c = Self::coords(self.cell, x);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let k = key([c[0] + dx, c[1] + dy, c[2] + dz]);
                    if let Ok(i) = self.cells.binary_search_by(|e| e.0.cmp(&k)) {
                        let (_, s, e) = self.cells[i];
                        out.extend_from_slice(&self.items[s as usize..e as usize]);
                    }
                }
            }
        }
        out.sort_unstable();
    }

    /// Cell size, m.
    pub fn cell(&self) -> f64 {
        self.cell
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
