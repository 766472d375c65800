//! Proves Theorem 1 on our code: with a damped double integrator the total
//! energy U^d + K does not grow along a run, and the rise that the held
//! (zero-order-hold) law can cause shrinks as dt shrinks.

mod common;
use gyroswarm_law::{Avoidance, DynamicsModel};
use sim_process::config::Positive;
use sim_process::engine::Simulation;
use sim_process::observe::summary::RunSummary;
use sim_process::observe::NoSink;

fn run(dt: f64) -> RunSummary {
    let mut s = common::paper();
    s.dynamics = DynamicsModel::DoubleIntegrator {
        mass: 1.0,
        damping: 0.3,
    };
    s.avoidance = Avoidance::Gyroscopic;
    s.robots = 4;
    s.obstacles = 60;
    s.world_size = Positive::try_from(6.0).unwrap();
    s.init_size = s.world_size;
    // every pair inside R_s all along, so U_r has no jumps from edges
    // entering the communication radius
    s.law.comm_radius = 50.0;
    s.dt = dt;
    s.duration = 40.0;
    s.ticks = None;
    s.validate().unwrap();
    Simulation::new(&s, 11).unwrap().run(&mut NoSink)
}

#[test]
fn energy_does_not_grow_and_held_law_rise_shrinks_with_dt() {
    let coarse = run(0.02);
    let fine = run(0.002);
    for r in [&coarse, &fine] {
        eprintln!(
            "dt run: E0 {} E_end {} rise total {} max {} collisions {}",
            r.energy.initial_j, r.energy.final_j, r.energy.rise_total_j, r.energy.rise_max_j, r.collisions
        );
        assert!(r.energy.final_j < r.energy.initial_j);
        assert_eq!(r.collisions, 0);
    }
    assert!(
        coarse.energy.rise_total_j > 0.0,
        "the coarse run exercises the held law"
    );
    assert!(
        fine.energy.rise_total_j < 0.5 * coarse.energy.rise_total_j,
        "rise {} (dt 0.002) vs {} (dt 0.02)",
        fine.energy.rise_total_j,
        coarse.energy.rise_total_j
    );
    // With dt → 0 the law is the continuous one: its energy never rises by
    // more than a small fraction of what it starts with.
    assert!(fine.energy.rise_total_j < 0.01 * fine.energy.initial_j);
}
