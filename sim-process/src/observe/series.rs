//! Time series of a run kept for the plots of Figures 1–5 and the energy plot.

use super::{Sink, TickView};
use glam::DVec3;

/// What the plots need, recorded every tick (trajectories every `stride`).
#[derive(Debug, Clone, Default)]
pub struct Series {
    /// t, s.
    pub t: Vec<f64>,
    /// Mean δ over the robots with ‖u_d‖ > 1e-9 (NaN if none).
    pub delta: Vec<f64>,
    /// Per-axis maximum over robots of |u^o| (avoidance action), N.
    pub uo_max: Vec<[f64; 3]>,
    /// Least robot–obstacle clearance, m.
    pub min_robot_obstacle: Vec<f64>,
    /// Least robot–robot clearance, m.
    pub min_robot_robot: Vec<f64>,
    /// U^d + K, J.
    pub energy: Vec<f64>,
    /// The exact λ₂, and the least and largest λ̂₂ over the robots'
    /// estimators, every tick of a run with `lambda2 = estimated` (empty
    /// otherwise).
    pub lambda2: Vec<(f64, f64, f64)>,
    /// Positions of each robot, every `stride` ticks.
    pub paths: Vec<Vec<DVec3>>,
    /// Keep a trajectory point every this many ticks.
    pub stride: u64,
}

impl Series {
    /// An empty recorder keeping trajectory points every `stride` ticks.
    pub fn new(stride: u64) -> Self {
        Series {
            stride: stride.max(1),
            ..Default::default()
        }
    }
}

impl Sink for Series {
    fn tick(&mut self, v: &TickView) {
        self.t.push(v.t);
        let (mut sum, mut n) = (0.0, 0);
        let mut m = [0.0f64; 3];
        for c in v.commands {
            if let Some(d) = c.delta {
                sum += d;
                n += 1;
            }
            let a = c.uo.abs();
            m = [m[0].max(a.x), m[1].max(a.y), m[2].max(a.z)];
        }
        self.delta.push(if n > 0 { sum / n as f64 } else { f64::NAN });
        self.uo_max.push(m);
        self.min_robot_obstacle.push(v.distances.robot_obstacle);
        self.min_robot_robot.push(v.distances.robot_robot);
        self.energy.push(v.energy);
        if let Some((lo, hi)) = v.lambda2_estimate {
            self.lambda2.push((v.globals.lambda2, lo, hi));
        }
        if self.paths.is_empty() {
            self.paths = vec![Vec::new(); v.states.len()];
        }
        if v.tick.is_multiple_of(self.stride) {
            for (p, s) in self.paths.iter_mut().zip(v.states) {
                p.push(s.x);
            }
        }
    }
}
