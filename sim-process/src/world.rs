//! The world: random point obstacles (seeded), hand-placed points and
//! spheres, and the robots' initial states.

use crate::config::scenario::Scenario;
use crate::engine::physics::State;
use glam::DVec3;
use gyroswarm_law::connectivity::fiedler;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared_types::Obstacle;

/// A world ready to run.
#[derive(Debug, Clone)]
pub struct World {
    /// Static obstacles: the random points first, then the hand-placed
    /// points, then the spheres.
    pub obstacles: Vec<Obstacle>,
    /// Initial state of each robot.
    pub initial: Vec<State>,
}

/// Why a world could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorldError {
    /// No random placement met the constraints.
    #[error(
        "could not place {robots} robots at least {separation} m apart, {clearance} m clear of obstacles \
         and connected (lambda2 > 2 epsilon) in {attempts} attempts: enlarge init_size or relax \
         init_min_separation, init_clearance, law.comm_radius"
    )]
    Placement {
        /// N.
        robots: usize,
        /// init_min_separation.
        separation: f64,
        /// init_clearance.
        clearance: f64,
        /// Attempts made.
        attempts: usize,
    },
}

const PLACEMENT_ATTEMPTS: usize = 20_000;

fn uniform(rng: &mut ChaCha8Rng, side: f64) -> DVec3 {
    DVec3::new(
        (rng.random::<f64>() - 0.5) * side,
        (rng.random::<f64>() - 0.5) * side,
        (rng.random::<f64>() - 0.5) * side,
    )
}

/// Surface-to-surface clearance between a robot at `x` and obstacle `o`.
pub fn obstacle_clearance(x: DVec3, o: &Obstacle, r_robot: f64) -> f64 {
    DVec3::from_array(o.center).distance(x) - o.radius - r_robot
}

/// Builds the world of `scn` for seed `seed` (the world's RNG is stream 0 of
/// the run's seed; the robots' controllers use streams 1..=N).
pub fn build(scn: &Scenario, seed: u64) -> Result<World, WorldError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(0);
    let mut obstacles = Vec::with_capacity(scn.obstacles + scn.points.len() + scn.spheres.len());
    for _ in 0..scn.obstacles {
        obstacles.push(Obstacle {
            center: uniform(&mut rng, scn.world_size.get()).to_array(),
            radius: 0.0,
        });
    }
    for p in &scn.points {
        obstacles.push(Obstacle {
            center: p.position.get(),
            radius: 0.0,
        });
    }
    for s in &scn.spheres {
        obstacles.push(Obstacle {
            center: s.center.get(),
            radius: s.radius.get(),
        });
    }
    if !scn.initial.is_empty() {
        let initial = scn
            .initial
            .iter()
            .map(|s| State {
                x: DVec3::from_array(s.position.get()),
                v: DVec3::from_array(s.velocity.get()),
            })
            .collect();
        return Ok(World { obstacles, initial });
    }
    let p = scn.law_params();
    let rr = p.robot_radius;
    let mut xs: Vec<DVec3> = Vec::with_capacity(scn.robots);
    let mut fied = vec![0.0; scn.robots];
    for _ in 0..PLACEMENT_ATTEMPTS {
        xs.clear();
        let mut ok = true;
        for _ in 0..scn.robots {
            let mut placed = false;
            for _ in 0..1000 {
                let x = uniform(&mut rng, scn.init_size.get());
                let clear = obstacles
                    .iter()
                    .all(|o| obstacle_clearance(x, o, rr) >= scn.init_clearance.get());
                let apart = xs
                    .iter()
                    .all(|y| y.distance(x) >= scn.init_min_separation.get().max(2.0 * rr));
                if clear && apart {
                    xs.push(x);
                    placed = true;
                    break;
                }
            }
            if !placed {
                ok = false;
                break;
            }
        }
        if !ok {
            continue;
        }
        // Connectivity maintenance needs a connected start (λ₂ > ε); without
        // it the rendezvous is local and the graph may start split.
        let connected = scn.robots < 2 || !p.connectivity || fiedler(&xs, &p, &mut fied) > 2.0 * p.epsilon;
        if connected {
            let initial = xs.iter().map(|&x| State { x, v: DVec3::ZERO }).collect();
            return Ok(World { obstacles, initial });
        }
    }
    Err(WorldError::Placement {
        robots: scn.robots,
        separation: scn.init_min_separation.get(),
        clearance: scn.init_clearance.get(),
        attempts: PLACEMENT_ATTEMPTS,
    })
}

/// Each robot's goal for the scenario's `goals`, by id (empty: none).
pub fn goals(scn: &Scenario, initial: &[State]) -> Vec<glam::DVec3> {
    match scn.goals {
        crate::config::Goals::None => Vec::new(),
        crate::config::Goals::Antipodal => initial.iter().map(|s| -s.x).collect(),
    }
}

/// `world.json` (docs/model.md#run-files): a run's world, enough for
/// another simulator to replay it, and for `run --world` to replay it here
/// bit for bit (serde_json writes each f64 so that it reads back exactly).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WorldFile {
    /// `gyroswarm-world/1`.
    pub format: String,
    /// The run's seed (faults and the robots' own streams use it).
    pub seed: u64,
    /// Robot radius r, m.
    pub robot_radius: f64,
    /// Static obstacles: centre and radius (0 for a point), m.
    pub obstacles: Vec<Obstacle>,
    /// Each robot's initial state, by id.
    pub robots: Vec<InitialState>,
    /// Each robot's goal by id (empty: rendezvous only).
    pub goals: Vec<[f64; 3]>,
    /// The resolved scenario the world was drawn from (for the reader;
    /// `run --world` takes its scenario from the command line).
    pub scenario: serde_json::Value,
}

/// One robot's initial state.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InitialState {
    /// Position, m.
    pub position: [f64; 3],
    /// Velocity, m/s.
    pub velocity: [f64; 3],
}

/// The format tag of [`WorldFile`].
pub const WORLD_FORMAT: &str = "gyroswarm-world/1";

impl WorldFile {
    /// The world a run of `scn` with `seed` starts from.
    pub fn new(scn: &Scenario, seed: u64, obstacles: &[Obstacle], initial: &[State]) -> Self {
        WorldFile {
            format: WORLD_FORMAT.to_string(),
            seed,
            robot_radius: scn.law.robot_radius,
            obstacles: obstacles.to_vec(),
            robots: initial
                .iter()
                .map(|s| InitialState {
                    position: s.x.to_array(),
                    velocity: s.v.to_array(),
                })
                .collect(),
            goals: goals(scn, initial).iter().map(|g| g.to_array()).collect(),
            scenario: serde_json::to_value(scn).unwrap_or(serde_json::Value::Null),
        }
    }

    /// The world to run, checked against the scenario that will run it.
    pub fn world(&self, scn: &Scenario) -> Result<World, String> {
        if self.format != WORLD_FORMAT {
            return Err(format!("format `{}`: expected `{WORLD_FORMAT}`", self.format));
        }
        if self.robots.len() != scn.robots {
            return Err(format!(
                "{} robots, but the scenario has {} (give --robots {})",
                self.robots.len(),
                scn.robots,
                self.robots.len()
            ));
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if let Some(k) = self
            .robots
            .iter()
            .position(|r| !finite(&r.position) || !finite(&r.velocity))
        {
            return Err(format!("robots[{k}]: position and velocity must be finite"));
        }
        if let Some(k) = self
            .obstacles
            .iter()
            .position(|o| !(finite(&o.center) && o.radius >= 0.0 && o.radius.is_finite()))
        {
            return Err(format!("obstacles[{k}]: centre finite and radius ≥ 0 required"));
        }
        Ok(World {
            obstacles: self.obstacles.clone(),
            initial: self
                .robots
                .iter()
                .map(|r| State {
                    x: DVec3::from_array(r.position),
                    v: DVec3::from_array(r.velocity),
                })
                .collect(),
        })
    }
}
