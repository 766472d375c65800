//! The benchmark world: `k` point obstacles all within the sensing radius
//! of a robot at the origin, and four robots. Shared by `benches/law.rs`
//! and `examples/law_calls.rs`.

use glam::DVec3;
use gyroswarm_law::{LawParams, Observation};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared_types::{Obstacle, RobotSample, SwarmGlobals};

/// `k` obstacles in range and four robots.
pub fn world(k: usize, p: &LawParams) -> (Vec<Obstacle>, Vec<RobotSample>) {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut obstacles = Vec::with_capacity(k);
    while obstacles.len() < k {
        let c = DVec3::new(
            rng.random::<f64>() - 0.5,
            rng.random::<f64>() - 0.5,
            rng.random::<f64>() - 0.5,
        ) * 1.2;
        let d = c.length() - p.robot_radius;
        if d > 0.02 && d < p.sensing_radius {
            obstacles.push(Obstacle {
                center: c.to_array(),
                radius: 0.0,
            });
        }
    }
    let robots = (0..4u32)
        .map(|i| RobotSample {
            position: [i as f64 * 1.5, 0.3 * i as f64, -0.2],
            velocity: [0.1, -0.05, 0.02],
            fiedler: 0.5 - 0.3 * i as f64,
            id: i,
            status: 0,
            estimator: Default::default(),
        })
        .collect();
    (obstacles, robots)
}

/// Robot 0 at the origin, moving, among `robots` and `obstacles` (all near).
pub fn observation<'a>(robots: &'a [RobotSample], obstacles: &'a [Obstacle], nearby: &'a [u32]) -> Observation<'a> {
    Observation {
        id: 0,
        position: DVec3::ZERO,
        velocity: DVec3::new(0.3, 0.2, -0.1),
        fiedler: 0.5,
        globals: SwarmGlobals {
            lambda2: 0.8,
            potential: 1.5,
        },
        swarm_size: 4,
        robots,
        obstacles,
        nearby,
        goal: None,
    }
}

/// A dense neighbourhood, as in swarm-1024-connected: robot 0 at the
/// origin (moving as [`observation`] has it) among `n` other robots
/// within R_s of it, uniform in the ball, two of them within the sensing
/// radius, each with an estimator message (so the connectivity gradient
/// and the estimator's round both use every neighbour); robot 0's own
/// estimator has run, past any warm-up.
#[allow(dead_code)] // examples/law_calls.rs uses only `world`
pub fn dense(n: usize, p: &LawParams) -> Vec<RobotSample> {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut robots = vec![RobotSample {
        position: [0.0; 3],
        velocity: [0.3, 0.2, -0.1],
        fiedler: 0.0,
        id: 0,
        status: 0,
        estimator: message(&mut rng),
    }];
    while robots.len() <= n {
        let c = DVec3::new(rng.random(), rng.random(), rng.random()) * 2.0 - DVec3::ONE;
        let c = c * p.comm_radius;
        let close = robots.len() <= 2;
        let d = c.length();
        let wanted = if close {
            d > 2.0 * p.robot_radius + 0.05 && d < p.sensing_radius
        } else {
            d > p.sensing_radius + 2.0 * p.robot_radius && d <= p.comm_radius
        };
        if wanted {
            robots.push(RobotSample {
                position: c.to_array(),
                velocity: [0.0, 0.01, 0.0],
                fiedler: 0.0,
                id: robots.len() as u32,
                status: 0,
                estimator: message(&mut rng),
            });
        }
    }
    robots
}

/// An estimator message with a state near a converged one.
fn message(rng: &mut ChaCha8Rng) -> shared_types::EstimatorMessage {
    let x = rng.random::<f64>() * 0.2 + 0.9;
    shared_types::EstimatorMessage {
        x,
        y1: 0.01,
        w1: 0.0,
        y2: 0.8,
        w2: 0.0,
        degree: 60,
        rounds: 5000,
    }
}
