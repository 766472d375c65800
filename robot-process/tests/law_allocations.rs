//! Proves that the control law allocates nothing in steady state: after a
//! warm-up tick has grown the active-set buffers, thousands of calls with
//! obstacles entering and leaving the active set make no allocation —
//! for each law (the gyroscopic, the APF, ORCA and the CBF).

use glam::DVec3;
use gyroswarm_law::{control, Avoidance, ControllerState, DynamicsModel, LawParams, Observation};
use robot_process::alloc_count::{thread_allocations, CountingAllocator};
use shared_types::{Obstacle, RobotSample, SwarmGlobals};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn steady_state_law_does_not_allocate() {
    let p = LawParams::default();
    let model = DynamicsModel::Kristiansen {
        mass: 1.0,
        orbit_radius: 6.778e6,
    };
    let obstacles: Vec<Obstacle> = (0..150)
        .map(|k| {
            let a = k as f64 * 0.7;
            Obstacle {
                center: [0.4 * a.cos(), 0.4 * a.sin(), 0.3 * (a * 0.3).sin()],
                radius: 0.0,
            }
        })
        .collect();
    let nearby: Vec<u32> = (0..150).collect();
    let robots: Vec<RobotSample> = (0..4u32)
        .map(|i| RobotSample {
            position: [0.3 * i as f64, 0.0, 0.0],
            velocity: [0.0; 3],
            fiedler: 0.5 - 0.3 * i as f64,
            id: i,
            status: 0,
            estimator: Default::default(),
        })
        .collect();
    for avoidance in [Avoidance::Gyroscopic, Avoidance::Apf, Avoidance::Orca, Avoidance::Cbf] {
        let mut state = ControllerState::new(1, 0);
        let obs_at = |k: u64| {
            let t = k as f64 * 0.01;
            Observation {
                id: 0,
                position: DVec3::new(0.05 * t.sin(), 0.0, 0.0),
                // the velocity turns, so obstacles keep entering and leaving A_i
                velocity: DVec3::new(t.cos(), t.sin(), 0.2 * (3.0 * t).cos()),
                fiedler: 0.5,
                globals: SwarmGlobals {
                    lambda2: 0.5,
                    potential: 1.0,
                },
                swarm_size: 4,
                robots: &robots,
                obstacles: &obstacles,
                nearby: &nearby,
                goal: None,
            }
        };
        // warm-up: let the buffers grow to the largest active set
        for k in 0..700 {
            std::hint::black_box(control(&obs_at(k), &p, avoidance, &model, &mut state));
        }
        let before = thread_allocations();
        let mut sigma = 0;
        for k in 0..5000 {
            let c = control(&obs_at(k), &p, avoidance, &model, &mut state);
            // the APF has no σ: it acts on every obstacle in range
            sigma += u32::from(c.sigma || (avoidance == Avoidance::Apf && c.active > 0));
        }
        let after = thread_allocations();
        assert_eq!(after - before, 0, "{avoidance:?} allocated in steady state");
        // every law acted in the measured calls (the buffers were exercised)
        assert!(sigma > 0, "{avoidance:?} never acted");
    }
}
