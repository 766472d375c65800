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
