//! Robot processes on another host (docs/zenoh.md): the sim in one network
//! namespace, two robot processes started by hand in another, with their
//! key files, across a link that delays every packet by 2 ± 0.5 ms and drops
//! 1 % of them (`gyroswarm::netns`: netem where the kernel has it, else a
//! TUN wire in this process). The run completes, nothing collides, the
//! misses and late commands are counted, the round trip shows the link's
//! delay, and the namespaces and processes are gone afterwards — also when
//! an assertion fails (everything is owned by guards).
//!
//! A machine that cannot create namespaces runs the same over loopback and
//! says so on stderr and in the test's name of the result (`over loopback`).

mod common;
use common::*;
use gyroswarm::netns::{NetPair, Shape};
use std::process::{Child, Stdio};
use std::time::Duration;

/// Robot processes killed (and reaped) when dropped.
struct Procs(Vec<Child>);

impl Drop for Procs {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// `sim-process keys` for 8 robots in processes of 4 into `dir`, with
/// `extra` options.
fn keys_with(dir: &std::path::Path, extra: &[&str]) {
    let p = scenario_path("paper.toml").display().to_string();
    let d = dir.display().to_string();
    let mut args = vec!["keys", &p, "--robots", "8", "--robots-per-process", "4", "--out", &d];
    args.extend_from_slice(extra);
    let out = sim_process(&args, Duration::from_secs(60));
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
}

fn keys(dir: &std::path::Path) {
    keys_with(dir, &[]);
}

#[test]
fn eight_robots_in_two_remote_processes_across_a_lossy_link() {
    let d = tempfile::tempdir().unwrap();
    let key_dir = d.path().join("keys");
    keys(&key_dir);
    let shape = Shape {
        delay: Duration::from_millis(2),
        jitter: Duration::from_micros(500),
        loss: 0.01,
    };
    let pair = match NetPair::create(shape, 11) {
        Ok(p) => Some(p),
        Err(e) => {
            eprintln!("NOTE: no network namespaces here ({e}): this test runs over loopback, without delay or loss");
            None
        }
    };
    let (listen, connect) = match &pair {
        Some(p) => (format!("tcp/{}:7447", p.addr_a), format!("tcp/{}:7447", p.addr_a)),
        None => {
            let port = std::net::TcpListener::bind("127.0.0.1:0")
                .unwrap()
                .local_addr()
                .unwrap()
                .port();
            (format!("tcp/127.0.0.1:{port}"), format!("tcp/127.0.0.1:{port}"))
        }
    };
    let run_dir = d.path().join("run");
    let scenario = scenario_path("paper.toml").display().to_string();
    let args = [
        "run",
        scenario.as_str(),
        "--robots",
        "8",
        "--robots-per-process",
        "4",
        "--ticks",
        "1500",
        "--deadline-us",
        "8000",
        "--zenoh-listen",
        listen.as_str(),
        "--remote-keys",
        key_dir.to_str().unwrap(),
        "--out",
        run_dir.to_str().unwrap(),
    ];
    let sim_exe = bin("sim-process");
    let robot_exe = bin("robot-process");
    let mut sim = match &pair {
        Some(p) => NetPair::command(&p.a, &sim_exe),
        None => std::process::Command::new(&sim_exe),
    };
    std::fs::create_dir_all(&run_dir).unwrap();
    let sim = sim
        .args(args)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(d.path().join("sim.out")).unwrap())
        .stderr(std::fs::File::create(d.path().join("sim.err")).unwrap())
        .spawn()
        .unwrap();
    let mut sims = Procs(vec![sim]);
    let mut robots = Procs(Vec::new());
    for file in ["robots-0-3.key", "robots-4-7.key"] {
        let mut c = match &pair {
            Some(p) => NetPair::command(&p.b, &robot_exe),
            None => std::process::Command::new(&robot_exe),
        };
        let key = key_dir.join(file);
        let c = c
            .args(["--zenoh-connect", &connect, "--key-file", key.to_str().unwrap()])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(d.path().join(format!("{file}.err"))).unwrap())
            .spawn()
            .unwrap();
        robots.0.push(c);
    }
    let status = wait_with_timeout(&mut sims.0[0], Duration::from_secs(240));
    let err = std::fs::read_to_string(d.path().join("sim.err")).unwrap_or_default();
    assert!(status.success(), "sim-process: {status}: {err}");
    // the robot processes end with the run (the sim's stop sample): exit 0
    for r in &mut robots.0 {
        let mut code = None;
        wait_until(Duration::from_secs(15), || {
            code = r.try_wait().ok().flatten();
            code.is_some()
        });
        assert_eq!(
            code.map(|c| c.code()),
            Some(Some(0)),
            "a robot process ends with the run"
        );
    }
    let s = summary(&run_dir);
    assert_eq!(s["ticks"], 1500);
    assert_eq!(s["processes"], 2);
    assert_eq!(s["collisions"], 0, "{s}");
    assert_eq!(s["faults"]["robots_lost"], 0);
    assert_eq!(s["faults"]["commands_unauthenticated"], 0);
    let missed = s["deadline"]["missed"].as_u64().unwrap();
    let late = s["deadline"]["late_commands"].as_u64().unwrap();
    assert!(missed <= 1500 * 8 && late <= 1500 * 8, "missed {missed}, late {late}");
    let rt = s["latency_us"]["round_trip"]["p50"].as_f64().unwrap();
    if let Some(p) = &pair {
        // a round trip crosses the link twice: at least 2 × (2 − 0.5) ms
        assert!(
            rt >= 3000.0,
            "round trip p50 {rt} µs across a 2 ± 0.5 ms link ({:?})",
            p.kind
        );
        // ~60 of ~6000 packets dropped: TCP's retransmissions stall the
        // stream past the deadline (none would mean no loss was applied)
        assert!(
            missed > 0,
            "no command missed across a link that drops 1 % of its packets"
        );
        let (carried, dropped) = p.wire_counts();
        eprintln!(
            "across namespaces ({:?}): round trip p50 {rt} µs, missed {missed}, late {late}; wire carried {carried}, dropped {dropped}",
            p.kind
        );
    } else {
        eprintln!("over loopback: round trip p50 {rt} µs, missed {missed}, late {late}");
    }
    let names = pair.as_ref().map(|p| (p.a.clone(), p.b.clone()));
    drop(robots);
    drop(sims);
    drop(pair);
    if let Some((a, b)) = names {
        let list = std::process::Command::new("ip")
            .args(["netns", "list"])
            .output()
            .unwrap();
        let list = String::from_utf8_lossy(&list.stdout);
        assert!(!list.contains(&a) && !list.contains(&b), "namespaces removed: {list}");
    }
}

/// The sim of 8 robots in processes of 4 over loopback on `port`, every
/// process remote (the key files in `keys`); its stderr and run in `dir`.
fn remote_sim(dir: &std::path::Path, keys: &std::path::Path, port: u16, ticks: &str) -> Child {
    let scenario = scenario_path("paper.toml").display().to_string();
    let listen = format!("tcp/127.0.0.1:{port}");
    let out = dir.join("run");
    std::process::Command::new(bin("sim-process"))
        .args([
            "run",
            &scenario,
            "--robots",
            "8",
            "--robots-per-process",
            "4",
            "--ticks",
            ticks,
        ])
        .args(["--zenoh-listen", &listen, "--remote-keys", keys.to_str().unwrap()])
        .args(["--out", out.to_str().unwrap()])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("sim.err")).unwrap())
        .spawn()
        .unwrap()
}

fn remote_robot(keys: &std::path::Path, file: &str, port: u16) -> Child {
    std::process::Command::new(bin("robot-process"))
        .args(["--zenoh-connect", &format!("tcp/127.0.0.1:{port}")])
        .args(["--key-file", keys.join(file).to_str().unwrap()])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn a_killed_remote_process_has_its_robots_lost_beside_a_local_one() {
    let d = tempfile::tempdir().unwrap();
    let keys_dir = d.path().join("keys");
    // robots 0-3 remote; the sim starts a local process for 4-7 (same run)
    keys_with(&keys_dir, &["--remote", "0-3"]);
    let port = free_port();
    // 1500 ticks at the scenario's 100 Hz: 15 s; the remote process is
    // SIGKILLed about 4 s in
    let mut sim = Procs(vec![remote_sim(d.path(), &keys_dir, port, "1500")]);
    let mut robots = Procs(vec![remote_robot(&keys_dir, "robots-0-3.key", port)]);
    std::thread::sleep(Duration::from_secs(4));
    assert!(
        matches!(robots.0[0].try_wait(), Ok(None)),
        "the process ran until killed"
    );
    let _ = robots.0[0].kill();
    let _ = robots.0[0].wait();
    let status = wait_with_timeout(&mut sim.0[0], Duration::from_secs(120));
    let err = std::fs::read_to_string(d.path().join("sim.err")).unwrap_or_default();
    assert!(status.success(), "{status}: {err}");
    let s = summary(&d.path().join("run"));
    assert_eq!(s["faults"]["robots_lost"], 4, "its liveliness token went: {s}");
    assert_eq!(s["processes"], 2);
    assert_eq!(s["collisions"], 0);
    // the local process served to the end: at least 9/10 of its 4 robots'
    // 1500 ticks (the remote one's before the kill come on top)
    let taken = s["latency_us"]["robot_compute"]["count"].as_u64().unwrap();
    assert!(taken >= 4 * 1500 * 9 / 10, "commands taken {taken}");
    drop(robots);
}

#[test]
fn a_remote_process_that_never_joins_is_named_with_its_key_file() {
    let d = tempfile::tempdir().unwrap();
    let keys_dir = d.path().join("keys");
    keys(&keys_dir);
    let port = free_port();
    let mut sim = Procs(vec![remote_sim(d.path(), &keys_dir, port, "50")]);
    let _robots = Procs(vec![remote_robot(&keys_dir, "robots-0-3.key", port)]);
    let status = wait_with_timeout(&mut sim.0[0], Duration::from_secs(90));
    assert!(!status.success());
    let err = std::fs::read_to_string(d.path().join("sim.err")).unwrap_or_default();
    assert!(
        err.contains("robots 4..8 (remote, key file") && err.contains("robots-4-7.key") && !err.contains("robots 0..4"),
        "{err}"
    );
}

#[test]
fn a_remote_process_started_again_rejoins() {
    let d = tempfile::tempdir().unwrap();
    let keys_dir = d.path().join("keys");
    keys_with(&keys_dir, &["--remote", "0-3"]);
    let port = free_port();
    // 2000 ticks at 100 Hz: 20 s; the remote process is killed about 4 s
    // in and started again (same key file, as its host would) 2 s later
    let mut sim = Procs(vec![remote_sim(d.path(), &keys_dir, port, "2000")]);
    let mut first = Procs(vec![remote_robot(&keys_dir, "robots-0-3.key", port)]);
    std::thread::sleep(Duration::from_secs(4));
    assert!(matches!(first.0[0].try_wait(), Ok(None)), "ran until killed");
    drop(first);
    std::thread::sleep(Duration::from_secs(2));
    let _again = Procs(vec![remote_robot(&keys_dir, "robots-0-3.key", port)]);
    let status = wait_with_timeout(&mut sim.0[0], Duration::from_secs(120));
    let err = std::fs::read_to_string(d.path().join("sim.err")).unwrap_or_default();
    assert!(status.success(), "{status}: {err}");
    let s = summary(&d.path().join("run"));
    assert_eq!(s["faults"]["robots_lost"], 4, "lost when killed: {s}");
    let rejoin = s["faults"]["rejoin_ms_max"].as_f64();
    assert!(rejoin.is_some_and(|ms| ms > 0.0), "rejoined: {s}");
    // commanded again after the rejoin: the remote robots' commands taken
    // reach well past what they sent before the kill (≈ 4 × 400)
    let taken = s["latency_us"]["robot_compute"]["count"].as_u64().unwrap();
    eprintln!("rejoined after {rejoin:?} ms; commands taken {taken}");
    assert!(taken >= 4 * 2000 * 9 / 10 + 4 * 1000, "commands taken {taken}");
    assert_eq!(s["collisions"], 0);
}
