//! Proves the pathological case (32) end to end: two robots head-on with
//! exactly aligned velocities (u^t ∥ x') are deflected by the seeded
//! perturbation, do not collide, and both reach rendezvous.

mod common;
use glam::DVec3;
use gyroswarm_law::gyroscopic::GyroCase;
use gyroswarm_law::{Avoidance, DynamicsModel};
use sim_process::engine::physics::State;
use sim_process::engine::Simulation;
use sim_process::observe::{Sink, TickView};

#[derive(Default)]
struct Cases {
    perturbed: u64,
    off_axis: f64,
}

impl Sink for Cases {
    fn tick(&mut self, v: &TickView) {
        self.perturbed += v
            .commands
            .iter()
            .filter(|c| c.gyro_case == Some(GyroCase::Perturbed))
            .count() as u64;
        for s in v.states {
            self.off_axis = self.off_axis.max(s.x.y.hypot(s.x.z));
        }
    }
}

#[test]
fn head_on_robots_are_deflected_and_meet() {
    let mut s = common::paper();
    s.dynamics = DynamicsModel::DoubleIntegrator {
        mass: 1.0,
        damping: 0.0,
    };
    s.avoidance = Avoidance::Gyroscopic;
    s.robots = 2;
    s.obstacles = 0;
    s.duration = 90.0;
    s.validate().unwrap();
    let initial = vec![
        State {
            x: DVec3::new(-3.0, 0.0, 0.0),
            v: DVec3::new(0.3, 0.0, 0.0),
        },
        State {
            x: DVec3::new(3.0, 0.0, 0.0),
            v: DVec3::new(-0.3, 0.0, 0.0),
        },
    ];
    let mut sim = Simulation::with_world(&s, 5, Vec::new(), initial);
    let mut cases = Cases::default();
    while sim.step(&mut cases) {}
    let r = sim.finish();
    assert!(cases.perturbed > 0, "the aligned case (32) was reached");
    assert!(cases.off_axis > 0.0, "the perturbation took them off the axis");
    assert_eq!(r.collisions, 0);
    assert!(r.min_robot_robot_distance_m.unwrap() > 0.0);
    assert!(r.converged, "{r:#?}");
}
