//! Proves fault injection, detection and coping end to end, with the real
//! binaries and real shared memory: a killed robot is lost, avoided and
//! leaves nothing behind; a restarted one rejoins within half a second; a stalled
//! one misses its deadlines and then recovers; dropped, delayed and
//! corrupted samples give the in-process run's bits in a lockstep
//! multi-process run and no corrupted input reaches the physics; a rogue
//! publisher on the same machine cannot command any robot, and a flood of
//! forged commands does not hold a realtime tick past its deadline; the
//! sweep writes its table.

mod common;
use common::*;
use std::sync::Mutex;
use std::time::Duration;

const T: Duration = Duration::from_secs(120);

/// Tests of this file run one at a time: the realtime ones measure deadlines and
/// start-up times, and every other one loads the machine (the sweep on all cores, the
/// rogue's spinning thread, the lockstep runs' processes). Beside the sweep a robot
/// process took up to 122 ms to rejoin (5 runs), alone at most 62 (13 runs).
static REALTIME: Mutex<()> = Mutex::new(());

fn paper_path() -> String {
    scenario_path("paper.toml").display().to_string()
}

/// Processes whose command line names a run of sim `pid` (its robot
/// processes carry the run's iceoryx2 prefix in their configuration).
fn robot_processes_of(pid: u32) -> Vec<u32> {
    let needle = format!("gyroswarm_{pid}_");
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        if let Ok(cmd) = std::fs::read(format!("/proc/{p}/cmdline")) {
            if String::from_utf8_lossy(&cmd).contains(&needle) && alive(p) {
                out.push(p);
            }
        }
    }
    out
}

/// Runs `sim-process ARGS` to the end; returns (exit code, sim pid).
fn run_sim(args: &[&str], dir: &std::path::Path) -> (Option<i32>, u32) {
    let mut child = spawn_sim(args, dir);
    let pid = child.id();
    let status = wait_with_timeout(&mut child, T);
    (status.code(), pid)
}

fn stderr_of(dir: &std::path::Path) -> String {
    std::fs::read_to_string(dir.join("stderr.txt")).unwrap_or_default()
}

#[test]
fn a_killed_robot_is_lost_avoided_and_leaves_nothing_behind() {
    let _one = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let d = tempfile::tempdir().unwrap();
    let p = paper_path();
    let out = d.path().display().to_string();
    let (code, pid) = run_sim(
        &[
            "run",
            &p,
            "--robots",
            "8",
            "--ticks",
            "3000",
            "--clock",
            "lockstep",
            "--kill-robot",
            "3@1500",
            "--out",
            &out,
        ],
        d.path(),
    );
    assert_eq!(code, Some(0), "{}", stderr_of(d.path()));
    let s = summary(d.path());
    assert_eq!(s["faults"]["robots_lost"], 1);
    assert_eq!(s["faults"]["robots_restarted"], 0);
    assert_eq!(s["collisions"], 0);
    assert_eq!(s["ticks"], 3000);
    // robot 3 got the brake from tick 1500 on, and nobody else anything but their own command
    assert_eq!(s["faults"]["fallback"], 1500);
    assert!(robot_processes_of(pid).is_empty(), "a robot process outlived the run");
    assert!(
        run_files_of(pid).is_empty(),
        "iceoryx2 files left: {:?}",
        run_files_of(pid)
    );
}

#[test]
fn a_restarted_robot_rejoins_within_half_a_second() {
    let _one = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let d = tempfile::tempdir().unwrap();
    let p = paper_path();
    let out = d.path().display().to_string();
    let (code, pid) = run_sim(
        &[
            "run",
            &p,
            "--robots",
            "4",
            "--ticks",
            "2000",
            "--rate-hz",
            "1000",
            "--deadline-us",
            "1000",
            "--kill-robot",
            "2@500",
            "--restart",
            "on-failure",
            "--out",
            &out,
        ],
        d.path(),
    );
    assert_eq!(code, Some(0), "{}", stderr_of(d.path()));
    let s = summary(d.path());
    assert_eq!(s["faults"]["robots_lost"], 1);
    assert_eq!(s["faults"]["robots_restarted"], 1);
    let rejoin = s["faults"]["rejoin_ms_max"]
        .as_f64()
        .expect("the restarted process said hello");
    let fallback = s["faults"]["fallback"].as_u64().unwrap();
    let missed = s["deadline"]["missed"].as_u64().unwrap();
    let skipped = s["deadline"]["skipped_periods"].as_u64().unwrap();
    eprintln!("rejoin {rejoin:.1} ms, fallback {fallback}, missed {missed}, skipped {skipped}");
    // From spawn to hello, on this 2-core machine (this test, and the same command
    // alone): 16-62 ms idle (13 runs), 19-120 with two busy loops beside it (8),
    // 18-139 beside a `cargo build` (15), 21-122 beside the sweep (5; now kept apart
    // by REALTIME). At most 500 ms.
    assert!(rejoin <= 500.0, "rejoined after {rejoin} ms");
    // Lost for the rejoin, not for the 1500 ticks left, whatever the load: the robot
    // is lost from tick 500 (killed and respawned in it) to the tick that reads its
    // hello. Ticks take distinct slots of the 1 ms grid and start less than a period
    // after their slot (the pacer skips, never bursts), so after tick 500 at most
    // rejoin/1 ms + 2 ticks start before the hello is read: with tick 500, at most
    // rejoin + 3 (+ 1 for the clocks). Measured: at most rejoin + 2. The rest of the
    // fallback is the deadlines the robots missed (9-104 idle, up to 374 beside a
    // build; the fallback itself reached 422, near the old bound of 500).
    let lost_ticks = fallback.saturating_sub(missed);
    assert!(
        lost_ticks <= (rejoin as u64) + 4,
        "{fallback} robot-ticks without the robot's own command, {missed} of them missed \
         deadlines: lost for {lost_ticks} ticks, rejoined after {rejoin} ms"
    );
    assert!(robot_processes_of(pid).is_empty());
    assert!(run_files_of(pid).is_empty());
}

#[test]
fn a_stalled_robot_misses_its_deadlines_then_recovers() {
    let _one = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let d = tempfile::tempdir().unwrap();
    let p = paper_path();
    let out = d.path().display().to_string();
    let (code, pid) = run_sim(
        &[
            "run",
            &p,
            "--robots",
            "2",
            "--ticks",
            "1000",
            "--rate-hz",
            "1000",
            "--deadline-us",
            "1000",
            "--stall-robot",
            "1@300:200",
            "--out",
            &out,
        ],
        d.path(),
    );
    assert_eq!(code, Some(0), "{}", stderr_of(d.path()));
    let s = summary(d.path());
    let missed = s["deadline"]["missed"].as_u64().unwrap();
    let skipped = s["deadline"]["skipped_periods"].as_u64().unwrap();
    eprintln!("missed {missed}, skipped {skipped}");
    // 200 ms at 1 kHz: the sim keeps its period (it does not wait for the stalled
    // robot), so each of the 200 periods of the stall is a tick the robot misses or a
    // period the sim skipped (a busy machine turns ticks into skipped periods: missed
    // > skipped failed once beside a build, 188 and 188; missed alone was 170 once
    // idle). Measured on this 2-core machine (this test, and the same command alone),
    // missed + skipped: 199-238 idle (13 runs), 250-330 with two busy loops (8),
    // 245-380 beside a build (15), 260-336 beside the sweep (5).
    assert!(missed + skipped >= 180, "missed {missed}, skipped {skipped}");
    // and the robot answers again after the stall: one that did not would miss all
    // 700 ticks from 300 on, whatever the load (measured: missed 170-195 idle, at most
    // 271 beside a build)
    assert!(missed <= 400, "missed {missed}");
    assert_eq!(s["faults"]["robots_lost"], 0);
    assert!(robot_processes_of(pid).is_empty());
}

/// A robot process stopped by `--stall-robot` when its sim is SIGKILLed is
/// continued and exits like the others (it asks for SIGCONT at its
/// parent's death: in a session of its own the kernel's rule for orphaned
/// process groups does not reach it); and the next run removes what the
/// dead one left.
#[test]
fn a_stalled_robot_exits_when_its_sim_is_killed() {
    let _one = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let d = tempfile::tempdir().unwrap();
    let p = paper_path();
    let out = d.path().join("run").display().to_string();
    let mut sim = spawn_sim(
        &[
            "run",
            &p,
            "--robots",
            "2",
            "--ticks",
            "100000",
            "--rate-hz",
            "500",
            "--stall-robot",
            "0@100:600000",
            "--out",
            &out,
        ],
        d.path(),
    );
    let pid = sim.id();
    let stopped = || {
        robot_processes_of(pid)
            .into_iter()
            .find(|k| stat_field(*k, 3).as_deref() == Some("T"))
    };
    let was_stopped = wait_until(Duration::from_secs(30), || stopped().is_some());
    let kids = robot_processes_of(pid);
    // the sim dies whatever was seen, so that no verdict leaves it running
    let _ = sim.kill();
    let _ = wait_with_timeout(&mut sim, Duration::from_secs(10));
    let gone = wait_until(Duration::from_secs(10), || kids.iter().all(|k| !alive(*k)));
    let left: Vec<(u32, Option<String>)> = kids.iter().map(|k| (*k, stat_field(*k, 3))).collect();
    for k in kids.iter().filter(|k| alive(**k)) {
        // one that exits meanwhile is no error
        if let Some(k) = rustix::process::Pid::from_raw(*k as i32) {
            let _ = rustix::process::kill_process(k, rustix::process::Signal::KILL);
        }
    }
    // the next run removes what the dead one left (before any verdict, so
    // that a failure leaves nothing behind either)
    let next = d.path().join("next").display().to_string();
    let o = sim_process(
        &[
            "run", &p, "--robots", "2", "--ticks", "20", "--clock", "lockstep", "--out", &next,
        ],
        T,
    );
    assert!(was_stopped, "a robot process stopped: {}", stderr_of(d.path()));
    assert!(
        gone,
        "robot processes (pid, state) still there 10 s after the sim died: {left:?}"
    );
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(run_files_of(pid).is_empty(), "the dead run's files removed");
}

fn fault_trace(dir: &std::path::Path, extra: &[&str]) -> Vec<u8> {
    let p = paper_path();
    let mut args = vec![
        "run",
        &p,
        "--robots",
        "5",
        "--ticks",
        "1500",
        "--drop-state",
        "0.3",
        "--delay-state",
        "4",
        "--delay-random",
        "--drop-commands",
        "0.1",
        "--corrupt-commands",
        "0.1",
    ];
    args.extend_from_slice(extra);
    trace_of(&args, dir, T)
}

#[test]
fn faults_are_seeded_and_the_same_in_processes_and_in_process() {
    let _one = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let d = tempfile::tempdir().unwrap();
    let inproc = fault_trace(&d.path().join("inproc"), &["--controllers", "inproc"]);
    let ipc = fault_trace(&d.path().join("ipc"), &lockstep_ipc("2"));
    assert!(
        ipc == inproc,
        "lockstep multi-process run with faults = in-process run, bit for bit"
    );
    let a = summary(&d.path().join("inproc"));
    let b = summary(&d.path().join("ipc"));
    assert_eq!(a["faults"], b["faults"]);
    let f = &a["faults"];
    for key in [
        "state_dropped",
        "state_delayed",
        "commands_dropped",
        "commands_rejected",
        "commands_predicted",
    ] {
        assert!(f[key].as_u64().unwrap() > 0, "{key} counted: {f}");
    }
    // the robots predict forward only what came late or not at all (a
    // dropped tick's command comes from the last state, predicted)
    let late = f["state_dropped"].as_u64().unwrap() + f["state_delayed"].as_u64().unwrap();
    assert!(f["commands_predicted"].as_u64().unwrap() <= late, "{f}");
    // 5 robots × 1500 ticks × 30 %: the drop counter is the plan's
    let dropped = f["state_dropped"].as_u64().unwrap() as f64;
    assert!((dropped / 7500.0 - 0.3).abs() < 0.03, "{dropped}");
    assert_eq!(b["faults"]["commands_unauthenticated"], 0);
    // no corrupted input reached the physics: every applied u is finite and small
    let text = String::from_utf8(inproc).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let (ux, uy, uz) = (col("u_x"), col("u_y"), col("u_z"));
    let mut rows = 0;
    for l in lines {
        let v: Vec<&str> = l.split(',').collect();
        let u: Vec<f64> = [ux, uy, uz].iter().map(|&c| v[c].parse::<f64>().unwrap()).collect();
        let norm = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
        assert!(norm.is_finite() && norm < 1e3, "applied u = {u:?}");
        rows += 1;
    }
    assert_eq!(rows, 7500);
}

#[test]
fn no_fault_at_any_rate_makes_a_run_fail() {
    let _one = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let d = tempfile::tempdir().unwrap();
    let p = paper_path();
    for (i, extra) in [
        ["--drop-state", "1.0", "--corrupt-commands", "1.0"],
        ["--delay-state", "50", "--drop-commands", "1.0"],
        ["--drop-state", "0.999", "--delay-compensation", "off"],
    ]
    .iter()
    .enumerate()
    {
        for controllers in ["inproc", "ipc"] {
            let dir = d.path().join(format!("{i}-{controllers}"));
            let out_dir = dir.display().to_string();
            let mut args = vec![
                "run",
                &p,
                "--robots",
                "3",
                "--ticks",
                "600",
                "--clock",
                "lockstep",
                "--controllers",
                controllers,
                "--out",
                &out_dir,
            ];
            args.extend_from_slice(extra);
            let out = sim_process(&args, T);
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(0), "{extra:?} {controllers}: {err}");
            assert!(!err.contains("panicked"), "{err}");
            let s = summary(&dir);
            assert_eq!(s["ticks"], 600);
            if extra.contains(&"off") {
                // without compensation nothing is predicted; with 99.9 %
                // of the states lost, robots soon have none young enough
                assert_eq!(s["faults"]["commands_predicted"], 0, "{controllers}");
                assert!(
                    s["faults"]["robot_no_input"].as_u64().unwrap() > 1000,
                    "{controllers}: {}",
                    s["faults"]
                );
            }
        }
    }
}

/// Sends `cmds` as one command sample of `stride`-byte records, with the
/// made-up tag `mac` (a rogue has no key).
fn send_forged(
    commands: &robot_process::transport::CommandPublisher,
    cmds: &[shared_types::CommandSample],
    stride: usize,
    mac: [u64; 2],
) {
    use robot_process::controller::group::{CommandSink, Records};
    let mut r = Records::new(stride, cmds.len());
    cmds.iter().for_each(|c| r.push(*c));
    r.seal(0, None);
    let mut s = commands.loan_slice(r.words().len()).unwrap();
    s.payload_mut().copy_from_slice(r.words());
    *s.user_header_mut() = shared_types::CommandHeader { mac, ..*r.header() };
    s.send().unwrap();
}

/// The rogue: same machine, same user; it finds the files of the run of
/// sim `pid` (once its `processes` robot processes are up) and opens its
/// services like a robot process would. It has no key.
fn rogue_services(
    pid: u32,
    processes: usize,
    robots: usize,
) -> (
    iceoryx2::prelude::Node<robot_process::transport::Ipc>,
    robot_process::transport::Services,
    robot_process::transport::Doorbell,
) {
    use robot_process::transport::{self, Limits, Services};
    assert!(
        wait_until(Duration::from_secs(30), || children_of(pid).len() == processes),
        "robot processes started"
    );
    let name = run_files_of(pid)
        .iter()
        .filter_map(|f| f.file_name().map(|n| n.to_string_lossy().into_owned()))
        .next()
        .expect("the run's files");
    let mut parts = name.splitn(4, '_');
    let prefix = format!(
        "{}_{}_{}_",
        parts.next().unwrap(),
        parts.next().unwrap(),
        parts.next().unwrap()
    );
    let config = transport::config(&prefix).unwrap();
    let node = transport::node(&config, "rogue").unwrap();
    let services = Services::open_or_create(&node, Limits { processes, robots }, false).unwrap();
    // the run's doorbell too: a rogue on the machine can ring it
    let bell = transport::Doorbell::open(&prefix).unwrap();
    (node, services, bell)
}

#[test]
fn a_rogue_publisher_cannot_command_any_robot() {
    let _one = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    use robot_process::transport;
    transport::quiet_logs();
    let d = tempfile::tempdir().unwrap();
    let p = paper_path();
    // the reference: the same run with nobody else on the machine
    let reference = d.path().join("reference");
    let r = reference.display().to_string();
    let args = |out: &str| -> Vec<String> {
        [
            "run", &p, "--robots", "4", "--ticks", "15000", "--clock", "lockstep", "--trace", "--out", out,
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    };
    let ra = args(&r);
    let ra: Vec<&str> = ra.iter().map(String::as_str).collect();
    let out = sim_process(&ra, T);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));

    let attacked = d.path().join("attacked");
    let a = attacked.display().to_string();
    let aa = args(&a);
    let aa: Vec<&str> = aa.iter().map(String::as_str).collect();
    let mut sim = spawn_sim(&aa, &attacked);
    let pid = sim.id();
    let (node, services, wake) = rogue_services(pid, 4, 4);
    let state = services.state.subscriber_builder().create().unwrap();
    // records as the run's own processes send them (with --trace: the terms)
    let commands = services.command_publisher(4, shared_types::RECORD_FULL).unwrap();
    let mut forged = 0u64;
    let started = std::time::Instant::now();
    while sim.try_wait().unwrap().is_none() && started.elapsed() < T {
        let mut latest = None;
        while let Ok(Some(s)) = state.receive() {
            latest = Some(s.user_header().seq);
        }
        let Some(seq) = latest else {
            std::thread::yield_now();
            continue;
        };
        // a command for every robot, answering the current tick, with a
        // tag made up (the rogue has no key)
        let cmds: Vec<_> = (0..4)
            .map(|j| {
                let mut c =
                    robot_process::controller::codec::to_sample(j, seq, &gyroswarm_law::Command::zero(), 0, 0, seq - 1);
                c.u = [0.5, -0.5, 0.5];
                c
            })
            .collect();
        send_forged(&commands, &cmds, shared_types::RECORD_FULL, [seq, 4]);
        wake.answered();
        forged += 1;
    }
    drop((state, commands, wake, services, node));
    let status = wait_with_timeout(&mut sim, T);
    assert_eq!(status.code(), Some(0), "{}", stderr_of(&attacked));
    assert!(forged > 100, "the rogue sent {forged} forged samples");
    let s = summary(&attacked);
    let rejected = s["faults"]["commands_unauthenticated"].as_u64().unwrap();
    assert!(rejected > 100, "forged commands seen and rejected: {rejected}");
    assert_eq!(s["faults"]["fallback"], 0, "no robot lost its own command");
    let want = std::fs::read(reference.join("trace.csv")).unwrap();
    let got = std::fs::read(attacked.join("trace.csv")).unwrap();
    assert!(got == want, "the attacked run's trace equals the reference bit for bit");
    assert!(run_files_of(pid).is_empty());
}

/// The flood test's deadline (`--deadline-us 2000`), ns.
const FLOOD_DEADLINE_NS: u64 = 2_000_000;

/// The flood test's runs: 16 robots, 4 per robot process, at 250 Hz with
/// the deadline half a period after the state. Robot 0's process is stopped
/// from tick 10 on, so every tick waits until its deadline and reads on
/// past it: where the bound on what is read after the deadline acts.
fn flood_run_args(p: &str, out: &std::path::Path) -> Vec<String> {
    let out = out.display().to_string();
    [
        "run",
        p,
        "--robots",
        "16",
        "--robots-per-process",
        "4",
        "--ticks",
        "750",
        "--rate-hz",
        "250",
        "--deadline-us",
        "2000",
        "--stall-robot",
        "0@10:60000",
        "--out",
        &out,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

/// Sleeps (then spins) until CLOCK_MONOTONIC reads `t_ns`.
fn sleep_until_ns(t_ns: u64) {
    let now = robot_process::transport::monotonic_ns();
    if t_ns > now + 150_000 {
        std::thread::sleep(Duration::from_nanos(t_ns - now - 100_000));
    }
    while robot_process::transport::monotonic_ns() < t_ns {
        std::hint::spin_loop();
    }
}

/// Whether process `pid` is running or runnable (not asleep).
fn running(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|st| st.rsplit_once(')').map(|r| r.1.trim_start().starts_with('R')))
        .unwrap_or(false)
}

/// A rogue of the flood test (one publisher of its own): from 20 µs before
/// each tick's deadline it sends forged samples as fast as it can, shaped
/// like a robot process's (one process's 4 commands answering the tick,
/// so the sim checks every tag), until the next state comes or the sim,
/// past the deadline, is seen asleep (it has left the tick: flooding on
/// would only take CPU from the next one). Stops at `until`; returns the
/// samples sent.
fn flood(pid: u32, salt: u64, until: std::time::Instant, stop: &std::sync::atomic::AtomicBool) -> u64 {
    use robot_process::transport::monotonic_ns;
    use std::sync::atomic::Ordering;
    let (node, services, wake) = rogue_services(pid, 4, 16);
    let state = services.state.subscriber_builder().create().unwrap();
    // records as the run's own processes send them (no trace, no
    // estimator: the core), so the sim checks every tag
    let commands = services.command_publisher(16, shared_types::RECORD_CORE).unwrap();
    let mut sent = 0u64;
    // the tick flooded: its seq and deadline
    let mut tick: Option<(u64, u64)> = None;
    let mut paused = true;
    while !stop.load(Ordering::Relaxed) && std::time::Instant::now() < until {
        if paused || sent.is_multiple_of(16) {
            let mut newest = None;
            while let Ok(Some(s)) = state.receive() {
                newest = Some(*s.user_header());
            }
            if let Some(h) = newest {
                let deadline = h.write_ns + FLOOD_DEADLINE_NS;
                sleep_until_ns(deadline - 20_000);
                tick = Some((h.seq, deadline));
                paused = false;
            }
        }
        let Some((seq, deadline)) = tick else {
            std::thread::sleep(Duration::from_micros(100));
            continue;
        };
        if paused {
            std::thread::sleep(Duration::from_micros(30));
            continue;
        }
        if sent.is_multiple_of(256) && monotonic_ns() > deadline + 50_000 && !running(pid) {
            paused = true;
            continue;
        }
        let first = (sent % 4) as u32 * 4;
        let cmds: Vec<_> = (0..4)
            .map(|j| {
                robot_process::controller::codec::to_sample(
                    first + j,
                    seq,
                    &gyroswarm_law::Command::zero(),
                    0,
                    0,
                    seq - 1,
                )
            })
            .collect();
        send_forged(&commands, &cmds, shared_types::RECORD_CORE, [seq, sent ^ salt]);
        if sent.is_multiple_of(8) {
            wake.answered();
        }
        sent += 1;
    }
    drop((state, commands, wake, services, node));
    sent
}

#[test]
fn a_flood_of_forged_commands_does_not_hold_a_realtime_tick() {
    use std::sync::atomic::{AtomicBool, Ordering};
    let _one = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    robot_process::transport::quiet_logs();
    let d = tempfile::tempdir().unwrap();
    let p = paper_path();
    let deadline = |dir: &std::path::Path| {
        let s = summary(dir);
        let d = &s["deadline"];
        (
            d["skipped_periods"].as_u64().unwrap(),
            d["missed_ratio"].as_f64().unwrap(),
            s["faults"]["commands_unauthenticated"].as_u64().unwrap(),
        )
    };
    // the reference: the same run with nobody else on the machine
    let reference = d.path().join("reference");
    let (code, _) = run_sim(
        &flood_run_args(&p, &reference)
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
        &reference,
    );
    assert_eq!(code, Some(0), "{}", stderr_of(&reference));
    let (ref_skipped, ref_missed, _) = deadline(&reference);

    // the same run flooded by two rogues (the command service has room for
    // two publishers besides the robot processes'), for at most 10 s
    let flooded = d.path().join("flooded");
    let mut sim = spawn_sim(
        &flood_run_args(&p, &flooded)
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
        &flooded,
    );
    let pid = sim.id();
    let stop = AtomicBool::new(false);
    let until = std::time::Instant::now() + Duration::from_secs(10);
    let (status, sent) = std::thread::scope(|scope| {
        let rogues: Vec<_> = (0..2u64)
            .map(|salt| {
                let stop = &stop;
                scope.spawn(move || flood(pid, salt << 63, until, stop))
            })
            .collect();
        let status = wait_with_timeout(&mut sim, T);
        stop.store(true, Ordering::Relaxed);
        let sent: u64 = rogues.into_iter().map(|r| r.join().unwrap()).sum();
        (status, sent)
    });
    assert_eq!(status.code(), Some(0), "{}", stderr_of(&flooded));
    let (skipped, missed, rejected) = deadline(&flooded);
    let ticks = summary(&flooded)["ticks"].as_u64().unwrap();
    assert_eq!(ticks, 750);
    let seen = format!(
        "reference: {ref_skipped} periods skipped, missed ratio {ref_missed:.4}; flooded: {skipped} skipped, \
         missed ratio {missed:.4}, {sent} forged samples sent, {rejected} forged commands rejected"
    );
    eprintln!("{seen}");
    assert!(sent > 100_000 && rejected > 10_000, "the flood reached the sim: {seen}");
    // Measured on a shared 2-core machine at load averages 4–9 (other
    // builds running), 750 ticks a run:
    // - undisturbed (54 runs): 0–10 periods skipped, missed ratio
    //   0.2467–0.274 (robots 0–3 stopped from tick 10 on: 0.2467 is the floor);
    // - flooded, with the bound (33 runs): 0–94 periods skipped (all but one
    //   ≤ 43), missed ratio 0.2467–0.289; 114–209 forged commands read a
    //   tick with the rogues starting 20 µs before the deadline as here (9
    //   runs; 115–237 in 24 runs starting 50 µs before);
    // - flooded, without it (forged samples not counted after the deadline;
    //   23 runs): 81–315 periods skipped, missed ratio 0.247–0.418;
    //   1448–2292 forged commands read a tick at 20 µs (6 runs; 1028–2651
    //   at 50 µs).
    // - with the doorbell (one wake-up per tick; 2026-12-16): missed ratio
    //   0.2587–0.3437 (5 runs) while the sim slept to the deadline when a
    //   process had not answered: it then read the answers in with the
    //   flood, whose samples iceoryx2 handed out first, and the budget ran
    //   out before the answers (late_commands 136–196); reading at a
    //   checkpoint (3/4 of the deadline) as well: 0.2467–0.2503 (6 runs,
    //   2 of them with rogues that never ring the doorbell).
    // The rogues take CPU the sim and its robots would have had, so a
    // flooded run may skip more periods than an undisturbed one even when
    // nothing holds a tick: the bounds leave room for that.
    assert!(skipped <= 150.max(4 * ref_skipped), "the flood held the sim: {seen}");
    assert!(
        missed <= ref_missed.max(0.26) + 0.05,
        "the flood cost robots their commands: {seen}"
    );
    // What the sim read of the flood: per tick, the two rogues' queues
    // (2 × 24 samples of 4 commands) left over from the last tick, the
    // 20 µs before the deadline, and 4 + 1 samples after it. A held tick
    // reads on for as long as the flood lasts.
    assert!(
        rejected <= 600 * ticks,
        "the sim read the flood past its deadline: {seen}"
    );
    assert!(run_files_of(pid).is_empty());
}

#[test]
fn the_sweep_writes_its_table_and_plots() {
    let _one = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let d = tempfile::tempdir().unwrap();
    let p = paper_path();
    let out = d.path().display().to_string();
    let o = sim_process(&["faults", &p, "--runs", "2", "--ticks", "400", "--out", &out], T);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("faults.json")).unwrap()).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 32);
    for key in [
        "setting",
        "runs",
        "collision_runs",
        "converged_runs",
        "min_distance_m",
        "distortion_mean",
        "missed_ratio",
    ] {
        assert!(rows.iter().all(|r| r.get(key).is_some()), "{key}");
    }
    for (kind, value) in [("drop_state", 0.5), ("delay_state", 10.0), ("drop_commands", 0.3)] {
        for comp in [false, true] {
            assert!(
                rows.iter().any(|r| r["kind"] == kind
                    && r["value"].as_f64() == Some(value)
                    && r["delay_compensation"] == comp),
                "{kind}={value} comp={comp}"
            );
        }
    }
    // command drop 30 %: 30 % of robot-ticks got the miss policy
    let r = rows
        .iter()
        .find(|r| r["kind"] == "drop_commands" && r["value"].as_f64() == Some(0.3))
        .unwrap();
    assert!((r["missed_ratio"].as_f64().unwrap() - 0.3).abs() < 0.05, "{r}");
    let md = std::fs::read_to_string(d.path().join("faults.md")).unwrap();
    assert!(md.contains("| state delay 3 ticks | on |"), "{md}");
    for kind in ["drop_state", "delay_state", "drop_commands"] {
        let svg = std::fs::read_to_string(d.path().join(format!("faults-{kind}.svg"))).unwrap();
        assert!(svg.contains("<svg") && svg.contains("compensation on"));
    }
}
