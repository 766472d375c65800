//! The loop over Zenoh (docs/zenoh.md), end to end with the real binaries
//! and real TCP on loopback: lockstep over Zenoh replays the in-process
//! trace bit for bit; a realtime run counts its deadline as over shared
//! memory; a robot process killed mid-run has its robots marked lost; the
//! robot processes exit when the sim is killed; a large swarm has the
//! physics' helper thread and no `tags` helper; nothing is left behind.

mod common;
use common::*;
use std::time::Duration;

const T: Duration = Duration::from_secs(180);

/// The realtime run counts its misses: the large swarm's 9 processes take
/// turns with it, not the machine's CPUs at the same time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn paper_path() -> String {
    scenario_path("paper.toml").display().to_string()
}

#[test]
fn lockstep_over_zenoh_equals_inprocess_bit_for_bit() {
    let d = tempfile::tempdir().unwrap();
    let p = paper_path();
    let run = |name: &str, extra: &[&str]| {
        let mut args = vec!["run", p.as_str(), "--robots", "5", "--ticks", "1500"];
        args.extend_from_slice(extra);
        trace_of(&args, &d.path().join(name), T)
    };
    let inproc = run("inproc", &["--controllers", "inproc"]);
    let mut z = lockstep_ipc("2").to_vec();
    z.extend_from_slice(&["--transport", "zenoh"]);
    let zenoh = run("zenoh", &z);
    assert!(inproc.len() > 100_000);
    assert!(zenoh == inproc, "lockstep over Zenoh differs from in process");
    let s = summary(&d.path().join("zenoh"));
    assert_eq!(s["processes"], 3);
    assert_eq!(s["deadline"]["missed"], 0);
    assert_eq!(s["faults"]["commands_unauthenticated"], 0);
}

#[test]
fn a_realtime_run_over_zenoh_counts_its_deadline_and_loses_a_killed_process() {
    let _turn = one_at_a_time();
    let d = tempfile::tempdir().unwrap();
    let p = paper_path();
    let out_dir = d.path().display().to_string();
    // 4 robots in 2 processes at 200 Hz with 4 ms to answer; the process of
    // robot 2 is killed at tick 300 (1.5 s in)
    let out = sim_process(
        &[
            "run",
            &p,
            "--robots",
            "4",
            "--robots-per-process",
            "2",
            "--ticks",
            "1000",
            "--rate-hz",
            "200",
            "--deadline-us",
            "4000",
            "--transport",
            "zenoh",
            "--kill-robot",
            "2@300",
            "--out",
            &out_dir,
        ],
        T,
    );
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let s = summary(d.path());
    assert_eq!(s["controllers"], "ipc");
    assert_eq!(s["processes"], 2);
    assert_eq!(s["ticks"], 1000);
    assert_eq!(s["faults"]["robots_lost"], 2, "the killed process's two robots: {s}");
    assert_eq!(s["faults"]["commands_unauthenticated"], 0);
    // the two surviving robots answered (state delivery is counted on their side)
    let delivered = s["latency_us"]["state_delivery"]["count"].as_u64().unwrap();
    assert!(delivered >= 1000, "state deliveries {delivered}");
    // the two lost robots' 700 ticks after the kill are lost, not missed:
    // counting them as missed would give at least 1400
    let missed = s["deadline"]["missed"].as_u64().unwrap();
    assert!(missed < 700 * 2, "missed {missed}");
    let rt = &s["latency_us"]["round_trip"];
    assert!(rt["p50"].as_f64().unwrap() > 0.0, "{rt}");
}

#[test]
fn robot_processes_over_zenoh_exit_when_the_sim_is_killed() {
    let d = tempfile::tempdir().unwrap();
    let p = paper_path();
    let out_dir = d.path().join("run").display().to_string();
    let mut sim = spawn_sim(
        &[
            "run",
            &p,
            "--robots",
            "3",
            "--ticks",
            "200000",
            "--rate-hz",
            "200",
            "--transport",
            "zenoh",
            "--out",
            &out_dir,
        ],
        d.path(),
    );
    let pid = sim.id();
    assert!(wait_until(Duration::from_secs(60), || children_of(pid).len() == 3));
    let kids = children_of(pid);
    std::thread::sleep(Duration::from_millis(500));
    signal(pid, "KILL");
    let _ = wait_with_timeout(&mut sim, Duration::from_secs(10));
    let gone = wait_until(Duration::from_secs(15), || kids.iter().all(|k| !alive(*k)));
    for k in &kids {
        if alive(*k) {
            signal(*k, "KILL");
        }
    }
    assert!(gone, "robot processes notice the dead sim and exit");
}

#[test]
fn a_bad_zenoh_endpoint_is_a_clear_error() {
    let p = paper_path();
    let out = sim_process(
        &[
            "run",
            &p,
            "--robots",
            "2",
            "--ticks",
            "10",
            "--zenoh-listen",
            "udp/1.2.3.4",
        ],
        T,
    );
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("runtime.zenoh_listen") && err.contains("tcp/ADDR:PORT"),
        "{err}"
    );
}

/// Over Zenoh no tick is known to be all in at once, so the sim has no
/// `tags` helper there (summary.json's `helpers.tag_samples` is null, not
/// a count of 0: until e71aa77 the thread was started and never called);
/// the physics' helper is the same as over shared memory.
#[test]
fn a_large_swarm_over_zenoh_has_the_physics_helper_and_no_tags_helper() {
    let _turn = one_at_a_time();
    let d = tempfile::tempdir().unwrap();
    let p = scenario_path("swarm-1024.toml").display().to_string();
    let robots = sim_process::engine::physics::PARALLEL_MIN.to_string();
    let out_dir = d.path().display().to_string();
    let mut args = vec!["run", p.as_str(), "--robots", &robots, "--ticks", "100"];
    args.extend_from_slice(&lockstep_ipc("64"));
    args.extend_from_slice(&["--transport", "zenoh", "--out", &out_dir]);
    let out = sim_process(&args, T);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let s = summary(d.path());
    assert_eq!(s["processes"], 8);
    if sim_process::engine::physics::spare_cpu() {
        let h = &s["helpers"];
        assert!(h["physics_shares"].is_u64(), "no physics helper: {h}");
        assert!(h["tag_samples"].is_null(), "a tags helper over Zenoh: {h}");
    } else {
        assert!(
            s["helpers"].is_null(),
            "one CPU, yet a helper thread ran: {}",
            s["helpers"]
        );
    }
}
