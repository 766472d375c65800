//! The control law per robot with 1, 10 and 150 obstacles in range, every
//! law; and the per-obstacle kernel (clearance, eq 5, braking 20–21) in
//! glam's DVec3 against nalgebra's Vector3, to back the choice of glam.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use glam::DVec3;
use gyroswarm_law::{control, Avoidance, ControllerState, DynamicsModel, Lambda2Source, LawParams};
use std::hint::black_box;

#[path = "support/world.rs"]
mod world;
use world::{dense, world};

fn bench_law(c: &mut Criterion) {
    let p = LawParams::default();
    let model = DynamicsModel::Kristiansen {
        mass: 1.0,
        orbit_radius: 6.778e6,
    };
    let mut g = c.benchmark_group("law_per_robot");
    for k in [1usize, 10, 150] {
        let (obstacles, robots) = world(k, &p);
        let nearby: Vec<u32> = (0..k as u32).collect();
        for avoidance in [Avoidance::Gyroscopic, Avoidance::Apf, Avoidance::Orca, Avoidance::Cbf] {
            let mut state = ControllerState::new(1, 0);
            g.bench_with_input(BenchmarkId::new(avoidance.name(), k), &k, |b, _| {
                b.iter(|| {
                    let obs = world::observation(black_box(&robots), black_box(&obstacles), &nearby);
                    black_box(control(&obs, &p, avoidance, &model, &mut state))
                })
            });
        }
    }
    g.finish();
}

/// The gyroscopic law on its own λ₂ estimate in a dense neighbourhood
/// (swarm-1024-connected: ~28 neighbours within R_s at the start, up to
/// ~110 as the swarm gathers), with 5 obstacles in range: the
/// neighbour-by-neighbour work (rendezvous, connectivity gradient, U^d's
/// own share, the estimator's round, the robots in R) that the obstacle
/// counts above leave out.
fn bench_dense(c: &mut Criterion) {
    let p = LawParams {
        comm_radius: 3.0,
        connectivity: true,
        lambda2: Lambda2Source::Estimated,
        estimator_kappa: 0.15,
        estimator_degree_bound: 16.0,
        estimator_warmup: 0,
        ..LawParams::default()
    };
    let model = DynamicsModel::Kristiansen {
        mass: 1.0,
        orbit_radius: 6.778e6,
    };
    let (obstacles, _) = world(5, &p);
    let nearby: Vec<u32> = (0..5).collect();
    let mut g = c.benchmark_group("law_dense");
    for n in [30usize, 110] {
        let robots = dense(n, &p);
        let mut state = ControllerState::new(1, 0);
        state.estimator.state = robots[0].estimator;
        let own = state.estimator.state;
        g.bench_with_input(BenchmarkId::new("gyroscopic_estimated", n), &n, |b, _| {
            b.iter(|| {
                // the same round every iteration, not a drifting one
                state.estimator.state = own;
                let mut obs = world::observation(black_box(&robots), black_box(&obstacles), &nearby);
                obs.swarm_size = 1024;
                black_box(control(&obs, &p, Avoidance::Gyroscopic, &model, &mut state))
            })
        });
    }
    g.finish();
}

fn kernel_glam(x: DVec3, v: DVec3, obs: &[[f64; 3]], r: f64, rr: f64, gamma: f64) -> DVec3 {
    let mut b = DVec3::ZERO;
    for o in obs {
        let off = DVec3::from_array(*o) - x;
        let d = off.length();
        let dir = off / d;
        if d - rr <= r && v.dot(dir) >= 0.0 {
            let vn = v.dot(dir);
            b -= gamma * (vn + (-vn).exp()) * dir;
        }
    }
    b
}

fn kernel_nalgebra(
    x: nalgebra::Vector3<f64>,
    v: nalgebra::Vector3<f64>,
    obs: &[[f64; 3]],
    r: f64,
    rr: f64,
    gamma: f64,
) -> nalgebra::Vector3<f64> {
    let mut b = nalgebra::Vector3::zeros();
    for o in obs {
        let off = nalgebra::Vector3::from(*o) - x;
        let d = off.norm();
        let dir = off / d;
        if d - rr <= r && v.dot(&dir) >= 0.0 {
            let vn = v.dot(&dir);
            b -= gamma * (vn + (-vn).exp()) * dir;
        }
    }
    b
}

fn bench_vector_libs(c: &mut Criterion) {
    let p = LawParams::default();
    let (obstacles, _) = world(150, &p);
    let pts: Vec<[f64; 3]> = obstacles.iter().map(|o| o.center).collect();
    let mut g = c.benchmark_group("vector_kernel_150");
    g.bench_function("glam_dvec3", |b| {
        b.iter(|| {
            black_box(kernel_glam(
                DVec3::ZERO,
                DVec3::new(0.3, 0.2, -0.1),
                black_box(&pts),
                0.5,
                0.05,
                2.0,
            ))
        })
    });
    g.bench_function("nalgebra_vector3", |b| {
        b.iter(|| {
            black_box(kernel_nalgebra(
                nalgebra::Vector3::zeros(),
                nalgebra::Vector3::new(0.3, 0.2, -0.1),
                black_box(&pts),
                0.5,
                0.05,
                2.0,
            ))
        })
    });
    g.finish();
}

criterion_group!(benches, bench_law, bench_dense, bench_vector_libs);
criterion_main!(benches);
