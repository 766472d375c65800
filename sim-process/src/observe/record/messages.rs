//! What a recording holds, channel by channel (docs/recording.md): Foxglove's
//! own `SceneUpdate` for the 3-D view, and our per-tick messages as
//! protobuf with their schema in the file, so a viewer plots any field
//! without our code.

pub use super::frame::RobotStatus;
use super::frame::{Frame, RobotFrame};
use foxglove::messages::{
    ArrowPrimitive, Color, Duration as FgDuration, Pose, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive,
    Timestamp, Vector3,
};
use glam::{DQuat, DVec3};
use shared_types::Obstacle;

/// The scene: robots as spheres, velocity and u as arrows (foxglove.SceneUpdate).
pub const SCENE: &str = "/scene";
/// The obstacles, once, at t = 0 (foxglove.SceneUpdate).
pub const OBSTACLES: &str = "/obstacles";
/// Every robot's state and the terms of its law ([`Robots`]).
pub const ROBOTS: &str = "/robots";
/// The swarm's globals and clearances ([`Swarm`]).
pub const SWARM: &str = "/swarm";
/// The tick's latency, multi-process runs only ([`Latency`]).
pub const LATENCY: &str = "/latency";

/// The frame every entity is drawn in.
pub const FRAME_ID: &str = "world";

/// Seconds of velocity one arrow shows (an arrow of length |v| · 1 s).
pub const VELOCITY_ARROW_S: f64 = 1.0;
/// Metres of arrow per newton of u.
pub const FORCE_ARROW_M_PER_N: f64 = 0.5;
/// Diameter a point obstacle is drawn with, m.
pub const POINT_OBSTACLE_DIAMETER: f64 = 0.1;

/// A vector in the world frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, foxglove::Encode)]
pub struct Vec3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

impl From<DVec3> for Vec3 {
    fn from(v: DVec3) -> Self {
        Vec3 { x: v.x, y: v.y, z: v.z }
    }
}

/// One robot at one tick.
#[derive(Debug, Clone, Default, PartialEq, foxglove::Encode)]
pub struct Robot {
    /// Robot id.
    pub id: u32,
    /// Position x_i, m.
    pub position: Vec3,
    /// Velocity ẋ_i, m/s.
    pub velocity: Vec3,
    /// Desired control u^d_i, N.
    pub ud: Vec3,
    /// Gyroscopic force σ_i u^a_i, N.
    pub ua: Vec3,
    /// Braking force σ_i b_i, N.
    pub b: Vec3,
    /// Whole avoidance action u^o_i, N.
    pub uo: Vec3,
    /// The input applied, N.
    pub u: Vec3,
    /// σ_i.
    pub sigma: bool,
    /// δ_i = ‖u^d + u^o‖/‖u^d‖ (absent where ‖u^d‖ ≤ 1e-9).
    pub delta: Option<f64>,
    /// What became of it.
    pub status: RobotStatus,
}

/// `/robots`: every robot at one tick (`robots[i]` is robot i).
#[derive(Debug, Clone, Default, PartialEq, foxglove::Encode)]
pub struct Robots {
    /// Tick k.
    pub tick: u64,
    /// One per robot, by id.
    pub robots: Vec<Robot>,
}

/// `/swarm`: the swarm at one tick.
#[derive(Debug, Clone, Default, PartialEq, foxglove::Encode)]
pub struct Swarm {
    /// Tick k.
    pub tick: u64,
    /// Simulated time t_k, s (also the message's log time).
    pub t: f64,
    /// Wall-clock time the sim saw this tick, ns since the Unix epoch.
    pub wall_time_ns: u64,
    /// λ₂ of the communication graph (0 when the law does not use it).
    pub lambda2: f64,
    /// U^d, J.
    pub potential: f64,
    /// U^d + kinetic energy, J.
    pub energy: f64,
    /// Least robot–obstacle clearance, m.
    pub min_clearance_obstacle: f64,
    /// Least robot–robot clearance, m.
    pub min_clearance_robot: f64,
    /// Robots avoiding (σ = 1) on a command of their own: `Avoiding` and
    /// `Braking`.
    pub avoiding: u32,
    /// Robots with a braking force.
    pub braking: u32,
    /// Robots without a valid command of their own.
    pub missed: u32,
    /// Robots whose controller is gone.
    pub lost: u32,
}

/// `/latency`: one tick of a multi-process run.
#[derive(Debug, Clone, Default, PartialEq, foxglove::Encode)]
pub struct Latency {
    /// Tick k.
    pub tick: u64,
    /// State written to last command taken (or to the deadline), µs.
    pub round_trip_us: f64,
    /// Longest state delivery among the commands taken, µs.
    pub state_delivery_max_us: f64,
    /// Robots (not lost) that missed the deadline.
    pub missed: u32,
}

fn vector3(v: DVec3) -> Vector3 {
    Vector3 { x: v.x, y: v.y, z: v.z }
}

fn color(rgba: [f64; 4]) -> Color {
    Color {
        r: rgba[0],
        g: rgba[1],
        b: rgba[2],
        a: rgba[3],
    }
}

fn status_color(s: RobotStatus) -> Color {
    color(match s {
        RobotStatus::Free => [0.20, 0.45, 0.90, 1.0],
        RobotStatus::Avoiding => [1.00, 0.75, 0.10, 1.0],
        RobotStatus::Braking => [1.00, 0.45, 0.05, 1.0],
        RobotStatus::Missed => [0.90, 0.10, 0.10, 1.0],
        RobotStatus::Lost => [0.55, 0.55, 0.55, 1.0],
    })
}

fn pose(at: DVec3, rotation: DQuat) -> Pose {
    Pose {
        position: Some(vector3(at)),
        orientation: Some(Quaternion {
            x: rotation.x,
            y: rotation.y,
            z: rotation.z,
            w: rotation.w,
        }),
    }
}

/// An arrow from `from` along `v` (Foxglove draws arrows along the pose's +x).
fn arrow(from: DVec3, v: DVec3, rgba: [f64; 4]) -> Option<ArrowPrimitive> {
    let len = v.length();
    if len <= 1e-9 || !len.is_finite() {
        return None;
    }
    let rotation = DQuat::from_rotation_arc(DVec3::X, v / len);
    let head = (0.25 * len).min(0.2);
    Some(ArrowPrimitive {
        pose: Some(pose(from, rotation)),
        shaft_length: (len - head).max(0.0),
        shaft_diameter: 0.03,
        head_length: head,
        head_diameter: 0.08,
        color: Some(color(rgba)),
    })
}

/// Simulated time as a foxglove timestamp.
pub fn timestamp(t_ns: u64) -> Timestamp {
    Timestamp::new((t_ns / 1_000_000_000) as u32, (t_ns % 1_000_000_000) as u32)
}

/// Rewrites `scene` (kept between ticks) to show `frame`'s robots.
pub fn fill_scene(scene: &mut SceneUpdate, frame: &Frame, t_ns: u64, robot_radius: f64) {
    if scene.entities.is_empty() {
        scene.entities.push(SceneEntity {
            frame_id: FRAME_ID.to_string(),
            id: "robots".to_string(),
            ..Default::default()
        });
    }
    let e = &mut scene.entities[0];
    e.timestamp = Some(timestamp(t_ns));
    e.spheres.clear();
    e.arrows.clear();
    let d = 2.0 * robot_radius;
    for r in &frame.robots {
        e.spheres.push(SpherePrimitive {
            pose: Some(pose(r.x, DQuat::IDENTITY)),
            size: Some(Vector3 { x: d, y: d, z: d }),
            color: Some(status_color(r.status)),
        });
        e.arrows
            .extend(arrow(r.x, r.v * VELOCITY_ARROW_S, [0.1, 0.8, 0.3, 1.0]));
        e.arrows
            .extend(arrow(r.x, r.u * FORCE_ARROW_M_PER_N, [0.85, 0.15, 0.6, 1.0]));
    }
}

/// The obstacles as one entity that stays (lifetime 0: until replaced).
pub fn obstacle_scene(obstacles: &[Obstacle]) -> SceneUpdate {
    let spheres = obstacles
        .iter()
        .map(|o| {
            let d = if o.radius > 0.0 {
                2.0 * o.radius
            } else {
                POINT_OBSTACLE_DIAMETER
            };
            SpherePrimitive {
                pose: Some(pose(DVec3::from_array(o.center), DQuat::IDENTITY)),
                size: Some(Vector3 { x: d, y: d, z: d }),
                color: Some(color([0.25, 0.25, 0.25, 0.8])),
            }
        })
        .collect();
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![SceneEntity {
            timestamp: Some(timestamp(0)),
            frame_id: FRAME_ID.to_string(),
            id: "obstacles".to_string(),
            lifetime: Some(FgDuration::new(0, 0)),
            spheres,
            ..Default::default()
        }],
    }
}

fn robot(id: usize, r: &RobotFrame) -> Robot {
    Robot {
        id: id as u32,
        position: r.x.into(),
        velocity: r.v.into(),
        ud: r.ud.into(),
        ua: r.ua.into(),
        b: r.b.into(),
        uo: r.uo.into(),
        u: r.u.into(),
        sigma: r.sigma,
        delta: r.delta,
        status: r.status,
    }
}

/// Rewrites `out` (kept between ticks) with `frame`'s robots.
pub fn fill_robots(out: &mut Robots, frame: &Frame) {
    out.tick = frame.tick;
    out.robots.clear();
    out.robots
        .extend(frame.robots.iter().enumerate().map(|(i, r)| robot(i, r)));
}

/// The swarm message of `frame`.
pub fn swarm(frame: &Frame) -> Swarm {
    let mut count = [0u32; 5];
    for r in &frame.robots {
        count[r.status as usize] += 1;
    }
    let n = |s: RobotStatus| count[s as usize];
    Swarm {
        tick: frame.tick,
        t: frame.t,
        wall_time_ns: frame.wall_ns,
        lambda2: frame.globals.lambda2,
        potential: frame.globals.potential,
        energy: frame.energy,
        min_clearance_obstacle: frame.distances.robot_obstacle,
        min_clearance_robot: frame.distances.robot_robot,
        avoiding: n(RobotStatus::Avoiding) + n(RobotStatus::Braking),
        braking: n(RobotStatus::Braking),
        missed: n(RobotStatus::Missed),
        lost: n(RobotStatus::Lost),
    }
}

/// The latency message of `frame`, for a multi-process run.
pub fn latency(frame: &Frame) -> Option<Latency> {
    frame.latency.map(|l| Latency {
        tick: frame.tick,
        round_trip_us: l.round_trip_ns as f64 / 1e3,
        state_delivery_max_us: l.state_delivery_max_ns as f64 / 1e3,
        missed: l.missed,
    })
}
