//! What the runtime costs as the swarm grows:
//! - the neighbourhood query (robots near a robot, obstacles near a robot)
//!   against N at constant density: it must stay flat; and the per-tick
//!   bucketing of the robots, O(N);
//! - the physics step (RK4 of eq 1 with u held) against N;
//! - a whole in-process tick (globals, the law for every robot, metrics,
//!   physics) of 1024 robots among 10 000 obstacles, on one core.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use glam::DVec3;
use gyroswarm_law::grid::{Grid, Neighbourhood};
use gyroswarm_law::{DynamicsModel, LawParams};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared_types::{Obstacle, RobotSample};
use sim_process::engine::physics::{step_zoh, State};
use sim_process::engine::Simulation;
use sim_process::observe::NoSink;
use std::hint::black_box;

/// Robots and obstacles as dense as in `scenarios/swarm-1024.toml` (1024
/// robots, 10 000 obstacles in a 40 m cube), for N robots.
fn swarm(n: usize) -> (Vec<RobotSample>, Vec<Obstacle>) {
    let side = 40.0 * (n as f64 / 1024.0).cbrt();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut p = || DVec3::new(rng.random::<f64>(), rng.random::<f64>(), rng.random::<f64>()) * side;
    let robots = (0..n as u32)
        .map(|id| RobotSample {
            position: p().to_array(),
            velocity: [0.0; 3],
            fiedler: 0.0,
            id,
            status: 0,
            estimator: Default::default(),
        })
        .collect();
    let obstacles = (0..n * 10_000 / 1024)
        .map(|_| Obstacle {
            center: p().to_array(),
            radius: 0.0,
        })
        .collect();
    (robots, obstacles)
}

/// 256 robots at least 4 m inside every face of the swarm's cube: their
/// neighbourhoods are whole, whatever N (no boundary effect).
fn interior(robots: &[RobotSample], n: usize) -> Vec<DVec3> {
    let side = 40.0 * (n as f64 / 1024.0).cbrt();
    robots
        .iter()
        .map(|r| DVec3::from_array(r.position))
        .filter(|x| x.min_element() > 4.0 && x.max_element() < side - 4.0)
        .take(256)
        .collect()
}

fn bench_neighbourhood(c: &mut Criterion) {
    let p = LawParams {
        comm_radius: 3.0,
        ..LawParams::default()
    };
    let mut g = c.benchmark_group("neighbourhood_query");
    for n in [1024usize, 4096, 16384, 65536] {
        let (robots, obstacles) = swarm(n);
        let probe = interior(&robots, n);
        assert_eq!(probe.len(), 256);
        let mut hood = Neighbourhood::new(&p);
        hood.rebuild(&robots);
        let grid = Grid::new(&obstacles, p.sensing_radius + p.robot_radius);
        let mut nearby = Vec::new();
        g.throughput(Throughput::Elements(probe.len() as u64));
        // 256 robots' two queries (robots near, obstacles near), at the same
        // density for every N: the cost per query must not grow with N
        g.bench_with_input(BenchmarkId::new("robots_and_obstacles", n), &n, |b, _| {
            b.iter(|| {
                let mut seen = 0usize;
                for &x in &probe {
                    seen += hood.gather(x, &robots).len();
                    grid.query(x, &mut nearby);
                    seen += nearby.len();
                }
                black_box(seen)
            })
        });
    }
    g.finish();
    let mut g = c.benchmark_group("neighbourhood_rebuild");
    for n in [1024usize, 4096, 16384, 65536] {
        let (robots, _) = swarm(n);
        let mut hood = Neighbourhood::new(&p);
        g.throughput(Throughput::Elements(n as u64));
        // bucketing a tick's robots: O(N), once per tick and process
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| hood.rebuild(black_box(&robots)))
        });
    }
    g.finish();
}

fn bench_physics(c: &mut Criterion) {
    let model = DynamicsModel::Kristiansen {
        mass: 1.0,
        orbit_radius: 6.778e6,
    };
    let mut g = c.benchmark_group("physics_step");
    for n in [64usize, 256, 1024, 4096] {
        let (robots, _) = swarm(n);
        let mut states: Vec<State> = robots
            .iter()
            .map(|r| State {
                x: DVec3::from_array(r.position),
                v: DVec3::new(0.01, -0.02, 0.005),
            })
            .collect();
        let u = DVec3::new(1e-3, 0.0, -1e-3);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                for s in states.iter_mut() {
                    *s = step_zoh(&model, *s, black_box(u), 0.004, 1);
                }
            })
        });
    }
    g.finish();
}

fn bench_tick(c: &mut Criterion) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/swarm-1024.toml");
    let mut scn = sim_process::config::scenario::load(
        std::path::Path::new(path),
        &[sim_process::config::Override::new("obstacles", 10_000_u64)],
    )
    .expect("scenarios/swarm-1024.toml loads");
    scn.controllers = sim_process::config::Controllers::Inproc;
    scn.ticks = Some(u64::MAX / 2);
    let mut sim = Simulation::new(&scn, scn.seed).expect("world");
    for _ in 0..200 {
        sim.step(&mut NoSink);
    }
    let mut g = c.benchmark_group("tick_inproc");
    g.sample_size(30);
    g.bench_function("1024_robots_10000_obstacles", |b| {
        b.iter(|| black_box(sim.step(&mut NoSink)))
    });
    g.finish();
}

criterion_group!(benches, bench_neighbourhood, bench_physics, bench_tick);
criterion_main!(benches);
