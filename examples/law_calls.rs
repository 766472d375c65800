//! Calls the law N times on the benchmark world, for instruction counts
//! that do not depend on a noisy machine:
//! `valgrind --tool=callgrind target/release/examples/law_calls 150 gyroscopic 10000`
//! minus the same with 0 calls, divided by 10000.

#[path = "../benches/support/world.rs"]
mod world;

use glam::DVec3;
use gyroswarm_law::{control, Avoidance, ControllerState, DynamicsModel, LawParams};
use std::hint::black_box;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let k: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(150);
    let avoidance = args
        .get(2)
        .and_then(|s| <Avoidance as clap::ValueEnum>::from_str(s, false).ok())
        .unwrap_or(Avoidance::Gyroscopic);
    let calls: u64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(10_000);
    let p = LawParams::default();
    let model = DynamicsModel::Kristiansen {
        mass: 1.0,
        orbit_radius: 6.778e6,
    };
    let (obstacles, robots) = world::world(k, &p);
    let nearby: Vec<u32> = (0..k as u32).collect();
    let mut state = ControllerState::new(1, 0);
    let mut acc = DVec3::ZERO;
    for _ in 0..calls {
        let obs = world::observation(black_box(&robots), black_box(&obstacles), &nearby);
        acc += control(&obs, &p, avoidance, &model, &mut state).u;
    }
    println!("{acc}");
}
