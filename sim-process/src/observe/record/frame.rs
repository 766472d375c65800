//! One tick as the control thread hands it to the recorder: plain values
//! copied into a buffer taken from a pool (no allocation once the pool is
//! built), so the tick pays a copy and nothing else.

use crate::observe::latency::TickLatency;
use crate::observe::metrics::Distances;
use crate::observe::TickView;
use glam::DVec3;
use shared_types::SwarmGlobals;

/// What became of a robot this tick; the sphere's colour in the scene, and
/// an enum of the `/robots` schema.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, foxglove::Encode)]
pub enum RobotStatus {
    /// σ = 0: the desired control alone (blue).
    #[default]
    Free,
    /// σ = 1, no braking force (amber).
    Avoiding,
    /// σ = 1 with a braking force (orange).
    Braking,
    /// No valid command of its own: the miss policy's input (red).
    Missed,
    /// Its controller is gone: braked to rest (grey).
    Lost,
}

/// One robot of a frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RobotFrame {
    /// Position, m.
    pub x: DVec3,
    /// Velocity, m/s.
    pub v: DVec3,
    /// u^d, N.
    pub ud: DVec3,
    /// σ u^a, N.
    pub ua: DVec3,
    /// σ b, N.
    pub b: DVec3,
    /// u^o, N.
    pub uo: DVec3,
    /// u, N.
    pub u: DVec3,
    /// σ.
    pub sigma: bool,
    /// δ.
    pub delta: Option<f64>,
    /// Status.
    pub status: RobotStatus,
}

/// One tick.
#[derive(Debug, Clone, Default)]
pub struct Frame {
    /// Tick k.
    pub tick: u64,
    /// t_k, s.
    pub t: f64,
    /// Wall-clock time, ns since the Unix epoch.
    pub wall_ns: u64,
    /// λ₂ and U^d.
    pub globals: SwarmGlobals,
    /// U^d + K, J.
    pub energy: f64,
    /// Clearances.
    pub distances: Distances,
    /// Latency of a multi-process tick.
    pub latency: Option<TickLatency>,
    /// One per robot.
    pub robots: Vec<RobotFrame>,
}

impl Frame {
    /// An empty frame with room for `robots` robots.
    pub fn with_capacity(robots: usize) -> Self {
        Frame {
            robots: Vec::with_capacity(robots),
            ..Default::default()
        }
    }

    /// Copies `v` in (no allocation while `v` has at most the robots this
    /// frame was built for).
    pub fn fill(&mut self, v: &TickView, wall_ns: u64) {
        self.tick = v.tick;
        self.t = v.t;
        self.wall_ns = wall_ns;
        self.globals = v.globals;
        self.energy = v.energy;
        self.distances = v.distances;
        self.latency = v.latency;
        self.robots.clear();
        for (i, (s, c)) in v.states.iter().zip(v.commands).enumerate() {
            let status = if v.lost.get(i).copied().unwrap_or(false) {
                RobotStatus::Lost
            } else if !v.answered.get(i).copied().unwrap_or(true) {
                RobotStatus::Missed
            } else if c.sigma && c.b != DVec3::ZERO {
                RobotStatus::Braking
            } else if c.sigma {
                RobotStatus::Avoiding
            } else {
                RobotStatus::Free
            };
            self.robots.push(RobotFrame {
                x: s.x,
                v: s.v,
                ud: c.ud,
                ua: c.ua,
                b: c.b,
                uo: c.uo,
                u: c.u,
                sigma: c.sigma,
                delta: c.delta,
                status,
            });
        }
    }
}
