//! What the runtime costs as the swarm grows:
//! - the neighbourhood query (robots near a robot, obstacles near a robot)
//!   against N at constant density: it must stay flat; and the per-tick
//!   bucketing of the robots, O(N);
//! - the physics step (RK4 of eq 1 with u held) against N, one robot at a
//!   time and side by side as the sim steps them;
//! - a whole in-process tick (globals, the law for every robot, metrics,
//!   physics) of 1024 robots among 10 000 obstacles, on one core;
//! - a robot process's tick without the transport (the sim's index with
//!   its lists' epoch, the lookups, the law, the command samples, the tag)
//!   beside the law alone on the same neighbourhoods: what the work around
//!   the law costs (docs/performance.md, "Where a robot process's time goes"); for the
//!   whole swarm in one process, the same with the caches evicted before
//!   each call (what a process finds after its sleep).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use glam::DVec3;
use gyroswarm_law::grid::{Grid, Neighbourhood};
use gyroswarm_law::{DynamicsModel, LawParams};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared_types::{Obstacle, RobotSample};
use sim_process::engine::physics::{step_zoh, step_zoh_all, State};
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

/// Robots at swarm-1024's density, moving, for the physics step.
fn physics_states(n: usize) -> Vec<State> {
    let (robots, _) = swarm(n);
    robots
        .iter()
        .map(|r| State {
            x: DVec3::from_array(r.position),
            v: DVec3::new(0.01, -0.02, 0.005),
        })
        .collect()
}

fn bench_physics(c: &mut Criterion) {
    let model = DynamicsModel::Kristiansen {
        mass: 1.0,
        orbit_radius: 6.778e6,
    };
    let u = DVec3::new(1e-3, 0.0, -1e-3);
    let mut g = c.benchmark_group("physics_step");
    for n in [64usize, 256, 1024, 4096] {
        let mut states = physics_states(n);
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
    // the sim's step: the same robots side by side (the same bits)
    let mut g = c.benchmark_group("physics_step_side_by_side");
    for n in [64usize, 256, 1024, 4096] {
        let mut states = physics_states(n);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| step_zoh_all(&model, &mut states, |_| black_box(u), 0.004, 1))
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

/// The 64 robots of swarm-1024's 8th robot process (448..512) after 200
/// ticks in process: what their robot process does for a state, but the
/// transport and the wake-up (`serve`: lookups through the sim's index,
/// the law, the command records without the law's terms written into a
/// buffer as into a loan, the clock reads, the tag over them), the same
/// with the terms filled in and tagged as for a trace
/// (`serve_with_terms`), without the tag and the clock reads
/// (`serve_untimed_unsigned`), `serve` on a state sample just written by
/// a thread on the other CPU, as the sim writes it
/// (`serve_state_written_elsewhere`), and the law alone on neighbourhoods
/// found beforehand (`law`). Per robot. `serve` in a process that missed
/// the lists' epoch's first state: joined late, with wider lists
/// (`serve_joined_late`, only for a group of at most
/// 1/`JOIN_LATE_SHARE` of the swarm, which is what joins so), and
/// checking the swarm itself on every state (`serve_own_check`). Then the
/// same for all 1 024 robots in
/// one process (`robot_process_1024_of_1024`): the law on every robot's
/// own neighbourhood, as a process serving the whole swarm has it, where
/// the 64 robots' loop repeats 64 neighbourhoods the branch predictor
/// and the caches can hold; and for all 1 024, `serve` and `law` again
/// with the caches evicted before each call (`robot_process_1024_of_1024_cold`):
/// what a running process has after its sleep. And for a quarter of the
/// swarm, robots 256..512 (`robot_process_256_of_1024`). With
/// `gyroswarm_law::grid::JOIN_LATE_SHARE` set to 1, every group joins
/// late with the wider lists: how the share was chosen.
fn bench_robot_process(c: &mut Criterion) {
    bench_robot_group(c, 448, 64);
    bench_robot_group(c, 0, 1024);
    bench_robot_group(c, 256, 256);
}

/// [`bench_robot_process`] for robots `first..first + count` of swarm-1024.
fn bench_robot_group(c: &mut Criterion, first: u32, count: u32) {
    use gyroswarm_law::control::{control, ControllerState, Observation};
    use robot_process::controller::group::{GroupConfig, Records, RobotGroup};
    use robot_process::transport::auth::Key;
    use shared_types::{RobotStatus, StateHeader, SwarmGlobals};
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/swarm-1024.toml");
    let mut scn = sim_process::config::scenario::load(std::path::Path::new(path), &[]).expect("swarm-1024 loads");
    scn.controllers = sim_process::config::Controllers::Inproc;
    scn.ticks = Some(u64::MAX / 2);
    let mut sim = Simulation::new(&scn, scn.seed).expect("world");
    for _ in 0..200 {
        sim.step(&mut NoSink);
    }
    let robots: Vec<RobotSample> = sim
        .states()
        .iter()
        .enumerate()
        .map(|(id, s)| RobotSample {
            position: s.x.to_array(),
            velocity: s.v.to_array(),
            fiedler: 0.0,
            id: id as u32,
            status: RobotStatus::Active.code(),
            estimator: Default::default(),
        })
        .collect();
    let obstacles = sim.obstacles().to_vec();
    let header = StateHeader {
        seq: 201,
        tick: 200,
        sim_time: sim.time(),
        write_ns: 0,
        globals: SwarmGlobals::default(),
        robots: robots.len() as u32,
        flags: 0,
    };
    // the sim's index of this state, with the lists' epoch it checked
    let params = scn.law_params();
    let mut sim_hood = Neighbourhood::new(&params);
    sim_hood.rebuild(&robots);
    sim_hood.begin_listed(&robots);
    let view = sim_hood.grid().view().with_epoch(sim_hood.epoch());
    // terms: false as in a run that writes no trace or recording
    let cfg = |timed, terms| GroupConfig {
        time_compute: timed,
        terms,
        goals: sim.goals().iter().map(|g| g.to_array()).collect(),
        ..sim_process::sources::inproc::group_config(&scn, scn.seed, first, count)
    };
    let key = Key::random().expect("a key");
    let mut signed = RobotGroup::new(cfg(true, false), obstacles.clone(), Some(key.clone()));
    let mut traced = RobotGroup::new(cfg(true, true), obstacles.clone(), Some(key));
    let mut plain = RobotGroup::new(cfg(false, false), obstacles.clone(), None);
    let mut out = Vec::with_capacity(count as usize);
    // the law's own inputs, found once: the robots and obstacles in reach
    let reach = gyroswarm_law::grid::neighbour_reach(&params);
    let obstacle_reach = gyroswarm_law::grid::grid_reach(&obstacles, &params);
    let hoods: Vec<(Vec<RobotSample>, Vec<u32>)> = (first..first + count)
        .map(|id| {
            let x = DVec3::from_array(robots[id as usize].position);
            let near = |p: [f64; 3], r: f64| DVec3::from_array(p).distance_squared(x) <= r * r * (1.0 + 1e-9);
            let rs = robots.iter().filter(|r| near(r.position, reach)).copied().collect();
            let os = (0..obstacles.len() as u32)
                .filter(|&k| near(obstacles[k as usize].center, obstacle_reach))
                .collect();
            (rs, os)
        })
        .collect();
    let goals = sim.goals();
    let observe = |j: usize| {
        let me = &robots[first as usize + j];
        Observation {
            id: me.id,
            position: DVec3::from_array(me.position),
            velocity: DVec3::from_array(me.velocity),
            fiedler: me.fiedler,
            globals: header.globals,
            swarm_size: robots.len(),
            robots: &hoods[j].0,
            obstacles: &obstacles,
            nearby: &hoods[j].1,
            goal: goals.get(me.id as usize).copied(),
        }
    };
    let mut states: Vec<ControllerState> = (first..first + count)
        .map(|id| ControllerState::new(scn.seed, id))
        .collect();
    let mut g = c.benchmark_group(format!("robot_process_{count}_of_{}", robots.len()));
    g.throughput(Throughput::Elements(u64::from(count)));
    for (name, group) in [
        ("serve", &mut signed),
        ("serve_with_terms", &mut traced),
        ("serve_untimed_unsigned", &mut plain),
    ] {
        // the records a robot process writes into its loan and tags there
        let mut records = Records::new(group.stride(), count as usize);
        g.bench_function(name, |b| {
            b.iter(|| {
                group.serve_in(Some(&view), &header, &robots, 0, &mut records);
                black_box(records.header());
            })
        });
    }
    // `serve` in a process that missed the epoch's first state: lists out
    // to reach + 2 × skin from the state it joined at
    // (`serve_joined_late`, for a group of at most 1/JOIN_LATE_SHARE of
    // the swarm: a larger one checks the swarm itself), and without the
    // epoch (the index sent without it), a check of the whole swarm for
    // every state (`serve_own_check`: what a process that missed the first
    // state did until 2026-12-24, and a larger one still does)
    let late_view = view.with_epoch(view.epoch().map(|(e, _)| (e, false)));
    let unchecked_view = view.with_epoch(None);
    let joins = count as usize * gyroswarm_law::grid::JOIN_LATE_SHARE <= robots.len();
    let late_cases = [("serve_joined_late", &late_view), ("serve_own_check", &unchecked_view)];
    for (name, v) in late_cases.into_iter().skip(usize::from(!joins)) {
        let mut group = RobotGroup::new(cfg(true, false), obstacles.clone(), Some(Key::random().expect("a key")));
        let mut records = Records::new(group.stride(), count as usize);
        g.bench_function(name, |b| {
            b.iter(|| {
                group.serve_in(Some(v), &header, &robots, 0, &mut records);
                black_box(records.header());
            })
        });
    }
    // `serve` as a running robot process has it: the state sample just
    // written by the sim on the other core (each of its lines a miss here)
    let mut records = Records::new(signed.stride(), count as usize);
    written_elsewhere(&mut g, "serve_state_written_elsewhere", &robots, |robots| {
        signed.serve_in(Some(&view), &header, robots, 0, &mut records);
        black_box(records.header());
    });
    // the law on every robot of the group, as `law` and the cold `law` run it
    let law_all = |states: &mut [ControllerState]| {
        for (j, st) in states.iter_mut().enumerate() {
            black_box(control(&observe(j), &params, scn.avoidance, &scn.dynamics, st));
        }
    };
    g.bench_function("law", |b| b.iter(|| law_all(&mut states)));
    g.finish();
    if count as usize == robots.len() {
        // both again after the caches are evicted, as a robot process
        // finds them after its sleep on a shared machine
        let mut g = c.benchmark_group(format!("robot_process_{count}_of_{}_cold", robots.len()));
        g.throughput(Throughput::Elements(u64::from(count)));
        g.sample_size(20);
        let mut evict = Evict::new();
        let mut records = Records::new(signed.stride(), count as usize);
        evict.bench(&mut g, "serve", || {
            signed.serve_in(Some(&view), &header, &robots, 0, &mut records);
            black_box(records.header());
        });
        evict.bench(&mut g, "law", || law_all(&mut states));
        g.finish();
    }
    // the law alone gives the serve's commands (the same inputs)
    let mut fresh: Vec<ControllerState> = (first..first + count)
        .map(|id| ControllerState::new(scn.seed, id))
        .collect();
    let mut check = RobotGroup::new(cfg(false, false), obstacles.clone(), None);
    check.serve_in(Some(&view), &header, &robots, 0, &mut out);
    for (j, c) in out.iter().enumerate() {
        let u = control(&observe(j), &params, scn.avoidance, &scn.dynamics, &mut fresh[j])
            .u
            .to_array();
        assert_eq!(u.map(f64::to_bits), c.u.map(f64::to_bits), "robot {}", c.robot);
    }
}

/// Benchmarks `serve` on a copy of `robots` that a thread on another CPU
/// writes again before each call: the state sample as a robot process
/// finds it, just written by the sim on its own core, each of its lines a
/// miss on this one (unless the two CPUs are SMT siblings sharing their
/// caches). Only the robots are written again: the index and the header
/// stay warm, as they do not in a running process. Only `serve` is timed.
/// The two threads are pinned to the first two CPUs this one may run on,
/// and this one is given back its CPUs after; with fewer than two both
/// share one, and the state is warm.
fn written_elsewhere(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: &str,
    robots: &[RobotSample],
    mut serve: impl FnMut(&[RobotSample]),
) {
    use gyroswarm::affinity::{cpus, pin};
    use std::sync::{mpsc, Arc, Mutex};
    let mine = cpus();
    let state = Arc::new(Mutex::new(robots.to_vec()));
    let (go, wake) = mpsc::sync_channel::<()>(0);
    let (done, written) = mpsc::sync_channel::<()>(0);
    let writer = {
        let (state, template, cpu) = (Arc::clone(&state), robots.to_vec(), mine.get(1).copied());
        let name = name.to_string();
        std::thread::spawn(move || {
            if let Some(c) = cpu.filter(|&c| !pin(&[c])) {
                eprintln!("{name}: not pinned to CPU {c}: the figures are noisier");
            }
            while wake.recv().is_ok() {
                state.lock().expect("the state").copy_from_slice(&template);
                if done.send(()).is_err() {
                    break;
                }
            }
        })
    };
    if mine.len() >= 2 && !pin(&mine[..1]) {
        eprintln!("{name}: not pinned to CPU {}: the figures are noisier", mine[0]);
    }
    g.bench_function(name, |b| {
        b.iter_custom(|iters| {
            let mut spent = std::time::Duration::ZERO;
            for _ in 0..iters {
                go.send(()).expect("the writer waits");
                written.recv().expect("the writer wrote");
                let s = state.lock().expect("the state");
                let t0 = std::time::Instant::now();
                serve(&s);
                spent += t0.elapsed();
            }
            spent
        })
    });
    drop(go);
    writer.join().expect("the writer ends");
    // back to the CPUs it had: the benches after this one run unpinned
    if !pin(&mine) {
        eprintln!("{name}: its CPUs {mine:?} not given back");
    }
}

/// A buffer twice the size of the last-level cache (from sysfs; 32 MiB if
/// it cannot be read) whose every line is read and written before each
/// timed call: the caller's data are evicted from L1d, L2 and L3, and most
/// of its TLB entries (code in L1i may stay), as a robot process finds
/// them after sleeping through the sim's tick and the other processes' (on
/// a host shared with other machines, theirs too). Only the call is timed,
/// but each pays the sweep: a group of these runs several times its
/// measurement time.
struct Evict(Vec<u64>);

impl Evict {
    fn new() -> Self {
        let l3 = std::fs::read_to_string("/sys/devices/system/cpu/cpu0/cache/index3/size")
            .ok()
            .and_then(|s| s.trim().strip_suffix('K').and_then(|k| k.parse::<usize>().ok()))
            .map_or(32 << 20, |k| k << 10);
        Evict(vec![0; 2 * l3 / 8])
    }

    fn evict(&mut self) {
        // one word a 64-byte line
        for w in self.0.iter_mut().step_by(8) {
            *w = w.wrapping_add(1);
        }
        black_box(&mut self.0);
    }

    fn bench(
        &mut self,
        g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
        name: &str,
        mut call: impl FnMut(),
    ) {
        g.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let mut spent = std::time::Duration::ZERO;
                for _ in 0..iters {
                    self.evict();
                    let t0 = std::time::Instant::now();
                    call();
                    spent += t0.elapsed();
                }
                spent
            })
        });
    }
}

criterion_group!(
    benches,
    bench_neighbourhood,
    bench_physics,
    bench_tick,
    bench_robot_process
);
criterion_main!(benches);
