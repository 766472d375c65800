//! Proves with a counting global allocator that a steady-state tick of the
//! sim allocates nothing of its own — in process, and driving real robot
//! processes over shared memory (lockstep) — and that a robot process's
//! steady-state loop does too (its binary counts allocations and reports
//! them with `GYROSWARM_ALLOC_REPORT`). Over iceoryx2 0.10 each loaned
//! sample makes one 48-byte allocation inside iceoryx2 (the sample's
//! `Rc`-shared state, `SampleMutUninit` → `ChunkMutSharedState`), found with
//! a backtrace from this allocator: the sim loans one state sample a tick
//! and a robot process one command sample, so at most one allocation a tick
//! is iceoryx2's and none is ours.
//! Connectivity maintenance is on: λ₂ and the Fiedler vector are computed
//! every tick on the solver's kept buffers (faer's eigen-decomposition on a
//! workspace kept by `FiedlerSolver`).

mod common;
use gyroswarm_law::Avoidance;
use robot_process::alloc_count::{thread_allocations, CountingAllocator};
use sim_process::cli::ipc_options;
use sim_process::config::scenario::load;
use sim_process::config::Clock;
use sim_process::engine::Simulation;
use sim_process::observe::NoSink;
use sim_process::sources::ipc::{IpcOptions, IpcSource};
use std::time::Duration;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// The allocator counts every thread: tests of this file take turns.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn scenario() -> sim_process::config::scenario::Scenario {
    let mut s = common::paper();
    assert!(s.law.connectivity, "the paper's scenario maintains connectivity");
    s.avoidance = Avoidance::Gyroscopic;
    s.robots = 6;
    s.ticks = Some(100_000);
    s.validate().unwrap();
    s
}

/// swarm-1024.toml's world with `robots` robots, in process.
fn swarm_in_process(robots: usize) -> sim_process::config::scenario::Scenario {
    let mut s = load(&common::scenario_path("swarm-1024.toml"), &[]).unwrap();
    s.robots = robots;
    s.controllers = sim_process::config::Controllers::Inproc;
    s.ticks = Some(100_000);
    s
}

/// Runs `n` ticks, each one that must not end the run.
fn steps(sim: &mut Simulation, n: usize) {
    for _ in 0..n {
        assert!(sim.step(&mut NoSink), "{:?}", sim.error());
    }
}

fn steady_state_allocations(sim: &mut Simulation) -> u64 {
    steps(sim, 1500);
    let before = thread_allocations();
    steps(sim, 3000);
    thread_allocations() - before
}

#[test]
fn in_process_tick_allocates_nothing() {
    let _turn = one_at_a_time();
    let s = scenario();
    let mut sim = Simulation::new(&s, 3).unwrap();
    assert_eq!(steady_state_allocations(&mut sim), 0);
}

/// A swarm above `LARGE_SWARM`, among 2000 obstacles: U_r and the
/// clearances come from the near pairs' lists, rebuilt at each epoch on
/// the buffers of the last one — nothing allocated in steady state.
#[test]
fn in_process_tick_of_a_large_swarm_allocates_nothing() {
    let _turn = one_at_a_time();
    let mut s = swarm_in_process(sim_process::engine::LARGE_SWARM + 44);
    // a hundred times the rendezvous gain: the robots move far enough for
    // new epochs within the ticks counted (6 of them: ticks 1000–2000 hold
    // the 7th to the 12th; the swarm clusters, and later epochs are rare)
    s.law.k_r *= 100.0;
    s.validate().unwrap();
    let mut sim = Simulation::new(&s, 3).unwrap();
    steps(&mut sim, 1000);
    let (epochs, before) = (sim.near_pair_epochs(), thread_allocations());
    steps(&mut sim, 1000);
    let allocated = thread_allocations() - before;
    let epochs = sim.near_pair_epochs() - epochs;
    assert_eq!(allocated, 0, "{allocated} allocations in 1000 ticks");
    assert!(epochs >= 5, "{epochs} epochs begun in the ticks counted");
}

/// From `PARALLEL_MIN` robots the physics step is shared with a helper
/// thread: the control thread hands each step over (copies into kept
/// buffers, a wake-up) and takes it back with nothing allocated. The
/// helper's own loop allocates nothing either (it integrates in place);
/// this counts the control thread's.
#[test]
fn in_process_tick_with_the_physics_helper_allocates_nothing() {
    let _turn = one_at_a_time();
    let s = swarm_in_process(sim_process::engine::physics::PARALLEL_MIN);
    s.validate().unwrap();
    let mut sim = Simulation::new(&s, 3).unwrap();
    steps(&mut sim, 200);
    let (helped, before) = (sim.physics_helped(), thread_allocations());
    steps(&mut sim, 500);
    let allocated = thread_allocations() - before;
    assert_eq!(allocated, 0, "{allocated} allocations in 500 ticks");
    if sim_process::engine::physics::spare_cpu() {
        assert!(sim.physics_helped() > helped, "the helper took no share in 500 ticks");
    }
}

/// With `--lambda2 estimated` every robot's estimator round runs in the law
/// each tick, its message relayed by the sim, with one round a tick and with
/// two (`law.estimator_rounds`: an extra exchange of messages only): still
/// nothing allocated.
#[test]
fn in_process_tick_with_the_estimator_allocates_nothing() {
    let _turn = one_at_a_time();
    for rounds in [1, 2] {
        let mut s = scenario();
        s.law.lambda2 = gyroswarm_law::Lambda2Source::Estimated;
        s.law.estimator_degree_bound = 5.0;
        s.law.estimator_rounds = rounds;
        s.validate().unwrap();
        let mut sim = Simulation::new(&s, 3).unwrap();
        assert_eq!(steady_state_allocations(&mut sim), 0, "{rounds} rounds a tick");
    }
}

/// The metrics' λ₂ solver off the control thread: offering it snapshots
/// allocates nothing on the offering thread, whether the solver is idle or
/// busy, once its one spare buffer exists.
#[test]
fn offering_the_oracle_snapshots_allocates_nothing() {
    use sim_process::engine::oracle::Oracle;
    let _turn = one_at_a_time();
    let xs: Vec<glam::DVec3> = (0..300)
        .map(|i| glam::DVec3::new((i % 10) as f64, ((i / 10) % 10) as f64, (i / 100) as f64))
        .collect();
    let oracle = Oracle::start(xs.len(), common::paper().law_params()).unwrap();
    let mut solved = 0;
    let before = thread_allocations();
    for k in 0..20_000 {
        solved += usize::from(oracle.offer(k as f64, &xs, (0.1, 0.2)).is_some());
        if k % 100 == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let allocated = thread_allocations() - before;
    drop(oracle);
    assert_eq!(allocated, 0);
    assert!(solved > 0, "the solver answered");
}

/// A recorded tick (`--record`): the control thread copies the tick into a
/// pooled frame and hands it to the writer thread; it allocates nothing,
/// whether it waits for a free frame (lossless, in process) or not.
#[test]
fn recorded_tick_allocates_nothing_on_the_control_thread() {
    use sim_process::observe::record::{RecordOptions, Recorder};
    use sim_process::observe::Sink;
    let _turn = one_at_a_time();
    let s = scenario();
    let d = tempfile::tempdir().unwrap();
    for lossless in [true, false] {
        let mut sim = Simulation::new(&s, 3).unwrap();
        let mut rec = Recorder::start(RecordOptions {
            path: Some(d.path().join(format!("lossless-{lossless}.mcap"))),
            live: None,
            every: 1,
            lossless,
            period: None,
            robots: s.robots,
            robot_radius: s.law.robot_radius,
            obstacles: sim.obstacles().to_vec(),
            metadata: Default::default(),
            // few enough that the lossless tick waits for the writer
            pool_frames: 4,
        })
        .unwrap();
        let sink: &mut dyn Sink = &mut rec;
        for _ in 0..1500 {
            assert!(sim.step(sink));
        }
        let before = thread_allocations();
        for _ in 0..3000 {
            assert!(sim.step(sink));
        }
        assert_eq!(thread_allocations() - before, 0, "lossless {lossless}");
        let report = rec.finish().unwrap();
        assert_eq!(report.frames + report.dropped_frames, 4500);
        if lossless {
            assert_eq!(report.dropped_frames, 0);
        }
    }
}

/// `s` in lockstep (no pacing, no deadline), its robots in robot
/// processes of `group` robots, started within 20 s and each tick answered
/// within 20 s.
fn in_robot_processes(s: &sim_process::config::scenario::Scenario, group: usize) -> Simulation {
    let mut sim = Simulation::new(s, 3).unwrap();
    let opts = IpcOptions {
        clock: Clock::Lockstep,
        robots_per_process: group,
        startup_timeout: Duration::from_secs(20),
        lockstep_timeout: Duration::from_secs(20),
        robot_exe: common::bin("robot-process"),
        ..ipc_options(s)
    };
    let src = IpcSource::launch(s, 3, sim.obstacles(), sim.goals(), opts).unwrap();
    sim.set_source(Box::new(src));
    sim
}

#[test]
fn multi_process_tick_allocates_nothing_of_its_own_in_the_sim() {
    let _turn = one_at_a_time();
    let mut sim = in_robot_processes(&scenario(), 2);
    let n = steady_state_allocations(&mut sim);
    let summary = sim.finish();
    assert_eq!(summary.processes, Some(3));
    assert!(
        n <= 3000,
        "the sim allocated {n} times in 3000 steady-state ticks (iceoryx2's loans: at most 3000)"
    );
}

/// A multi-process run of [`PARALLEL_MIN`] robots (swarm-1024.toml's
/// world, 8 processes): the sim checks the command samples' tags with its
/// helper thread (the samples copied into kept buffers, a wake-up) and
/// steps the physics with the other; it allocates nothing of its own
/// (the build before the tags' helper counted the same 1000 here:
/// iceoryx2's loans). Where the machine has a second CPU, the summary
/// shows that both helpers took work (a run without them would pass the
/// count alone).
///
/// [`PARALLEL_MIN`]: sim_process::engine::physics::PARALLEL_MIN
#[test]
fn multi_process_tick_with_the_helpers_allocates_nothing_of_its_own_in_the_sim() {
    let _turn = one_at_a_time();
    let mut s = load(&common::scenario_path("swarm-1024.toml"), &[]).unwrap();
    s.robots = sim_process::engine::physics::PARALLEL_MIN;
    s.ticks = Some(100_000);
    s.validate().unwrap();
    let mut sim = in_robot_processes(&s, s.runtime.robots_per_process);
    steps(&mut sim, 200);
    let before = thread_allocations();
    steps(&mut sim, 500);
    let n = thread_allocations() - before;
    let summary = sim.finish();
    assert_eq!(summary.processes, Some(8));
    if sim_process::engine::physics::spare_cpu() {
        let h = summary.helpers.expect("512 robots on two CPUs have the helper threads");
        assert!(
            h.tag_samples.is_some_and(|n| n > 0),
            "the tags' helper checked nothing: {h:?}"
        );
        assert!(
            h.physics_shares.is_some_and(|n| n > 0),
            "the physics' helper took nothing: {h:?}"
        );
    } else {
        assert_eq!(summary.helpers, None, "one CPU, yet a helper thread ran");
    }
    // a swarm this large has its neighbourhood index published with each
    // state: two loans a tick
    assert!(
        n <= 1000,
        "the sim allocated {n} times in 500 steady-state ticks (iceoryx2's loans of the state and the index: at most 1000)"
    );
}

/// Runs `sim-process run SCENARIO ARGS` in lockstep for 3000 ticks with
/// the robot processes counting, and checks each report.
fn robot_allocations(scenario: &str, args: &[&str], firsts: &[u32]) {
    let d = tempfile::tempdir().unwrap();
    let reports = d.path().join("allocs");
    std::fs::create_dir_all(&reports).unwrap();
    let path = common::scenario_path(scenario);
    let out = d.path().join("run");
    let status = std::process::Command::new(common::bin("sim-process"))
        .args(["run", path.to_str().unwrap()])
        .args(args)
        .args(["--ticks", "3000", "--clock", "lockstep", "--out", out.to_str().unwrap()])
        .env("GYROSWARM_ALLOC_REPORT", &reports)
        .stdout(std::process::Stdio::null())
        .spawn()
        .map(|mut c| common::wait_with_timeout(&mut c, Duration::from_secs(120)))
        .unwrap();
    assert!(status.success());
    for first in firsts {
        let text = std::fs::read_to_string(reports.join(format!("robot-{first}.allocs"))).unwrap();
        let v: Vec<u64> = text.split_whitespace().map(|x| x.parse().unwrap()).collect();
        let (ticks, allocs) = (v[0], v[1]);
        assert_eq!(ticks, 2500, "ticks after the warm-up");
        assert!(
            allocs <= ticks,
            "robot process {first}: {allocs} allocations in {ticks} ticks (iceoryx2's loans: at most {ticks})"
        );
    }
}

#[test]
fn robot_process_loop_allocates_nothing_of_its_own() {
    let _turn = one_at_a_time();
    robot_allocations("paper.toml", &["--robots", "4", "--robots-per-process", "2"], &[0, 2]);
}

#[test]
fn robot_process_loop_with_the_sims_index_allocates_nothing_of_its_own() {
    let _turn = one_at_a_time();
    // 200 robots: the sim publishes the neighbourhood index, the robot
    // processes read it
    robot_allocations(
        "swarm-1024.toml",
        &["--robots", "200", "--robots-per-process", "100"],
        &[0, 100],
    );
}
