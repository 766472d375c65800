//! Proves the latency harness end to end: one invocation runs all three
//! transports (real processes, real iceoryx2 shared memory, real Unix
//! sockets) and writes latency.json (keys: docs/model.md#latency-harness), latency.md with
//! the ratios to gyroswarm, and the percentile plots; nothing is left in
//! /dev/shm or /tmp/iceoryx2.

use std::io::Write;
use std::process::Command;
use std::time::{Duration, Instant};

#[test]
fn one_invocation_measures_all_transports_and_writes_its_files() {
    let d = tempfile::tempdir().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_latency-bench"))
        .args([
            "--robots",
            "1,4",
            "--robots-per-process",
            "1,4",
            "--ticks",
            "400",
            "--rounds",
            "2",
            "--rate-hz",
            "500",
            "--probe-s",
            "0.2",
            "--pingpong-s",
            "0.3",
            "--out",
        ])
        .arg(d.path())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(180) {
            let _ = child.kill();
            panic!("latency-bench ran past its 180 s timeout");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("latency.json")).unwrap()).unwrap();
    let rows = rows.as_array().unwrap();
    // (1,1), (4,1), (4,4) × three transports
    assert_eq!(rows.len(), 9);
    for r in rows {
        for key in [
            "transport",
            "robots",
            "robots_per_process",
            "rate_hz",
            "ticks",
            "p50_us",
            "p90_us",
            "p99_us",
            "p999_us",
            "max_us",
            "missed_ratio",
            "state_delivery_p50_us",
            "state_delivery_p99_us",
            "state_write_p50_us",
            "state_handoff_p50_us",
            "state_handoff_p99_us",
            "state_handoff_first_p50_us",
        ] {
            assert!(r.get(key).is_some(), "{key} in {r}");
        }
        // every transport times the state's delivery, and it is part of the
        // round trip
        let (d50, d99) = (
            r["state_delivery_p50_us"].as_f64().unwrap(),
            r["state_delivery_p99_us"].as_f64().unwrap(),
        );
        assert!(d50 > 0.0 && d50 <= d99, "{r}");
        assert!(d50 <= r["max_us"].as_f64().unwrap(), "{r}");
        // delivery = the sim's write + the hand-off, command by command; a
        // tick's first hand-off is at most every other of that tick
        let f = |k: &str| r[k].as_f64().unwrap();
        let (w50, h50, h99, first) = (
            f("state_write_p50_us"),
            f("state_handoff_p50_us"),
            f("state_handoff_p99_us"),
            f("state_handoff_first_p50_us"),
        );
        assert!(w50 > 0.0 && h50 > 0.0 && first > 0.0, "{r}");
        assert!(h50 <= d50 && h99 <= d99 && h50 <= h99, "{r}");
        assert!(first <= h99, "{r}");
        assert_eq!(r["ticks"], 400, "{r}");
        let (p50, p99, max) = (
            r["p50_us"].as_f64().unwrap(),
            r["p99_us"].as_f64().unwrap(),
            r["max_us"].as_f64().unwrap(),
        );
        assert!(p50 > 0.0 && p50 <= p99 && p99 <= max, "{r}");
        // the JSON agrees with itself: the lost-period ratio from the row's own
        // counts (the formula is checked on hand-computed counts by the unit tests
        // in benches/latency-bench/main.rs)
        let (missed, lost) = (
            r["missed_ratio"].as_f64().unwrap(),
            r["lost_period_ratio"].as_f64().unwrap(),
        );
        let (t, skipped, n) = (
            r["ticks"].as_f64().unwrap(),
            r["skipped_periods"].as_f64().unwrap(),
            r["robots"].as_f64().unwrap(),
        );
        let want = (missed * t * n + skipped * n) / ((t + skipped) * n);
        assert!(
            (lost - want).abs() <= 1e-12,
            "lost-period ratio {lost}, from the counts {want}: {r}"
        );
    }
    for t in ["gyroswarm", "bare", "uds"] {
        assert_eq!(rows.iter().filter(|r| r["transport"] == t).count(), 3, "{t}");
    }
    let md = std::fs::read_to_string(d.path().join("latency.md")).unwrap();
    assert!(
        md.contains("p50 / gyroswarm") && md.contains("| 4 | 4 | 1 | uds |") && md.contains("hand-off p50 − first p50"),
        "{md}"
    );
    // the machine's floor: a spinner per CPU, 0.2 s before each of 2 rounds
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("machine.json")).unwrap()).unwrap();
    let cpus = m["cpu_gaps"].as_array().unwrap();
    assert!(!cpus.is_empty(), "{m}");
    for c in cpus {
        assert!((c["seconds"].as_f64().unwrap() - 0.4).abs() < 1e-9, "{c}");
        assert!(
            c["over_1ms"].as_u64().unwrap() <= c["over_100us"].as_u64().unwrap(),
            "{c}"
        );
    }
    assert!(md.contains("The machine's floor") && md.contains("> 1 ms /s"), "{md}");
    // the wake-up ping-pongs, over events and over the doorbell: 0.3 s
    // each, and each row against both
    for key in ["wake_up", "wake_up_futex"] {
        let w = &m[key];
        assert!(w["samples"].as_u64().unwrap() > 10, "{key}: {m}");
        let (w50, w99) = (
            w["one_way_p50_us"].as_f64().unwrap(),
            w["one_way_p99_us"].as_f64().unwrap(),
        );
        assert!(w50 > 0.0 && w50 <= w99, "{key}: {m}");
        assert!(
            (w["round_trip_p50_us"].as_f64().unwrap() - 2.0 * w50).abs() < 1e-9,
            "{key}: {m}"
        );
    }
    assert!(
        md.contains("## Wake-ups") && md.contains("P·w/CPUs, futex") && md.contains("| 4 | 4 | 1 | uds |"),
        "{md}"
    );
    // N = 1 and 4 at G = 1: the scaling plot against N (G = 4 has one N)
    let svg = std::fs::read_to_string(d.path().join("scaling-G1.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("state delivery") && svg.contains("uds"));
    assert!(!d.path().join("scaling-G4.svg").exists());
    for f in ["latency.svg", "latency-1x1.svg", "latency-4x1.svg", "latency-4x4.svg"] {
        let svg = std::fs::read_to_string(d.path().join(f)).unwrap();
        assert!(svg.contains("<svg") && svg.contains("bare"), "{f}");
    }
    let left = robot_process::transport::run_files(&format!("gyroswarm_{pid}_"));
    assert!(left.is_empty(), "iceoryx2 files left: {left:?}");
}

/// Runs latency-bench with `args` under a hard timeout; its exit status,
/// stderr and pid.
fn bench(args: &[&str], dir: &std::path::Path, timeout: Duration) -> (std::process::ExitStatus, String, u32) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_latency-bench"))
        .args(args)
        .arg("--out")
        .arg(dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > timeout {
            let _ = child.kill();
            let _ = child.wait();
            panic!("latency-bench {args:?} ran past its {timeout:?} timeout");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    (out.status, String::from_utf8_lossy(&out.stderr).into_owned(), pid)
}

/// A state frame larger than a socket's buffer, and answers that miss a
/// 1 ms deadline: the sim used to block writing the next state to a child
/// that was itself blocked writing answers the sim had stopped reading.
#[test]
fn uds_baseline_finishes_when_states_outgrow_the_socket_and_answers_come_late() {
    let d = tempfile::tempdir().unwrap();
    let (status, stderr, pid) = bench(
        &[
            "--robots",
            "4096",
            "--robots-per-process",
            "1024",
            "--transports",
            "uds",
            "--ticks",
            "30",
            "--rounds",
            "1",
            "--rate-hz",
            "1000",
            "--probe-s",
            "0",
            "--pingpong-s",
            "0",
        ],
        d.path(),
        Duration::from_secs(120),
    );
    assert!(status.success(), "{stderr}");
    assert!(!stderr.contains("uds child"), "children ended with errors: {stderr}");
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("latency.json")).unwrap()).unwrap();
    assert_eq!(rows[0]["transport"], "uds");
    assert_eq!(rows[0]["ticks"], 30);
    let left = robot_process::transport::run_files(&format!("gyroswarm_{pid}_"));
    assert!(left.is_empty(), "files left: {left:?}");
}

/// `latency-bench --uds-child`, its sim gone: after the handshake, and with
/// a state sent but its answer never read, the child exits (0, silently).
#[test]
fn a_uds_child_whose_sim_has_gone_exits() {
    use std::io::{Read, Write};
    use std::os::unix::net::UnixListener;
    let scn = sim_process::config::scenario::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/paper.toml"),
        &[],
    )
    .unwrap();
    let mut scn = scn;
    scn.robots = 4;
    let cfg = sim_process::sources::ipc::robot_config(&scn, 1, "", 0, 4, 1, &[]);
    let frame = |body: &[u8]| {
        let mut f = (body.len() as u32).to_le_bytes().to_vec();
        f.extend_from_slice(body);
        f
    };
    for send_state in [false, true] {
        let d = tempfile::tempdir().unwrap();
        let path = d.path().join("s.sock");
        let listener = UnixListener::bind(&path).unwrap();
        let mut child = Command::new(env!("CARGO_BIN_EXE_latency-bench"))
            .arg("--uds-child")
            .arg(&path)
            .arg(serde_json::to_string(&cfg).unwrap())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        listener.set_nonblocking(true).unwrap();
        let start = Instant::now();
        let (mut s, _) = loop {
            match listener.accept() {
                Ok(c) => break c,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock && start.elapsed() < Duration::from_secs(30) => {
                    std::thread::sleep(Duration::from_millis(5))
                }
                Err(e) => {
                    let _ = child.kill();
                    panic!("the uds child did not connect: {e}");
                }
            }
        };
        s.set_nonblocking(false).unwrap();
        let mut len = [0u8; 4];
        s.read_exact(&mut len).unwrap();
        let mut hello = vec![0; u32::from_le_bytes(len) as usize];
        s.read_exact(&mut hello).unwrap();
        let obstacles: Vec<shared_types::Obstacle> = Vec::new();
        s.write_all(&frame(&postcard::to_stdvec(&obstacles).unwrap())).unwrap();
        if send_state {
            let samples: Vec<shared_types::RobotSample> = (0..4)
                .map(|i| shared_types::RobotSample {
                    position: [i as f64, 0.0, 0.0],
                    velocity: [0.0; 3],
                    fiedler: 0.0,
                    id: i,
                    status: 0,
                    estimator: Default::default(),
                })
                .collect();
            let header = shared_types::StateHeader {
                seq: 1,
                tick: 0,
                sim_time: 0.0,
                write_ns: 1,
                globals: Default::default(),
                robots: 4,
                flags: 0,
            };
            s.write_all(&frame(&postcard::to_stdvec(&(header, samples)).unwrap()))
                .unwrap();
        }
        drop(s);
        drop(listener);
        let start = Instant::now();
        let status = loop {
            if let Some(st) = child.try_wait().unwrap() {
                break st;
            }
            if start.elapsed() > Duration::from_secs(20) {
                let _ = child.kill();
                let _ = child.wait();
                panic!("the uds child outlived its sim (state sent: {send_state})");
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        let mut err = String::new();
        child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
        assert!(status.success(), "state sent: {send_state}: {status:?} {err}");
        assert!(err.is_empty(), "state sent: {send_state}: {err}");
    }
}

/// `bare-uds`, the copying transport's floor, and `bare-futex`, the
/// doorbell's, run beside the other three in one invocation, time delivery
/// and round trip, and are plotted.
#[test]
fn bare_uds_and_bare_futex_run_beside_the_other_transports() {
    let d = tempfile::tempdir().unwrap();
    let (status, stderr, pid) = bench(
        &[
            "--robots",
            "4",
            "--robots-per-process",
            "2",
            "--transports",
            "gyroswarm,bare,uds,bare-uds,bare-futex",
            "--ticks",
            "300",
            "--rounds",
            "1",
            "--rate-hz",
            "500",
            "--probe-s",
            "0",
            "--pingpong-s",
            "0",
        ],
        d.path(),
        Duration::from_secs(120),
    );
    assert!(status.success(), "{stderr}");
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("latency.json")).unwrap()).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 5);
    let svg = std::fs::read_to_string(d.path().join("latency-4x2.svg")).unwrap();
    for t in ["bare-uds", "bare-futex"] {
        let r = rows.iter().find(|r| r["transport"] == t).expect("a row");
        assert_eq!(r["ticks"], 300, "{r}");
        assert_eq!(r["processes"], 2, "{r}");
        let (d50, p50) = (
            r["state_delivery_p50_us"].as_f64().unwrap(),
            r["p50_us"].as_f64().unwrap(),
        );
        assert!(d50 > 0.0 && d50 <= r["max_us"].as_f64().unwrap(), "{r}");
        assert!(p50 > 0.0, "{r}");
        // 300 ticks at 500 Hz on an idle or a busy machine: most robots in
        assert!(r["missed_ratio"].as_f64().unwrap() < 0.5, "{r}");
        assert!(svg.contains(t), "the per-configuration plot draws {t}");
    }
    // the law's time comes with the transports that run it, and is laid on
    // bare-futex's loop of the same configuration
    let compute = |t: &str| {
        let r = rows.iter().find(|r| r["transport"] == t).expect("a row");
        r["robot_compute_p50_us"].as_f64().unwrap()
    };
    assert!(compute("gyroswarm") > 0.0 && compute("uds") > 0.0);
    assert_eq!(
        (compute("bare"), compute("bare-futex"), compute("bare-uds")),
        (0.0, 0.0, 0.0)
    );
    let md = std::fs::read_to_string(d.path().join("latency.md")).unwrap();
    let law = md
        .split("## The law on top of the wake-ups")
        .nth(1)
        .unwrap_or_else(|| panic!("no law section: {md}"));
    assert!(law.contains("bare-futex + that"), "{law}");
    // a row for each transport with the law, none for the three without
    for t in ["gyroswarm", "uds"] {
        assert!(law.contains(&format!("| 4 | 2 | 2 | {t} |")), "{law}");
    }
    for t in ["bare", "bare-futex", "bare-uds"] {
        assert!(!law.contains(&format!("| 4 | 2 | 2 | {t} |")), "{law}");
    }
    let left = robot_process::transport::run_files(&format!("gyroswarm_{pid}_"));
    assert!(left.is_empty(), "iceoryx2 files or doorbells left: {left:?}");
}

/// `--idle-latency-us 0`: machine.json and latency.md say the invocation
/// held its CPUs' idle states to 0 µs; where /dev/cpu_dma_latency cannot
/// be opened, exit 1 with the reason, before anything runs; a value past
/// the kernel's range is bad input (exit 2).
#[test]
fn idle_latency_is_held_for_the_invocation_and_said_in_its_files() {
    let d = tempfile::tempdir().unwrap();
    // past the kernel's range: bad input, before anything runs
    let out = d.path().join("too-long");
    let (status, stderr, _) = bench(&["--idle-latency-us", "2000000001"], &out, Duration::from_secs(60));
    assert_eq!(status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--idle-latency-us: at most 2000000000"), "{stderr}");
    assert!(!out.exists(), "nothing made");
    let (status, stderr, _) = bench(
        &[
            "--robots",
            "4",
            "--robots-per-process",
            "4",
            "--transports",
            "bare",
            "--ticks",
            "200",
            "--rounds",
            "1",
            "--probe-s",
            "0",
            "--pingpong-s",
            "0",
            "--idle-latency-us",
            "0",
        ],
        d.path(),
        Duration::from_secs(120),
    );
    if status.code() == Some(1) && stderr.contains("cannot open /dev/cpu_dma_latency") {
        assert!(stderr.contains("needs root or write access"), "{stderr}");
        assert!(!d.path().join("latency.json").exists(), "nothing ran");
        assert!(!stderr.contains("round 1/1"), "no round ran: {stderr}");
        let _ = writeln!(
            std::io::stderr(),
            "idle_latency_is_held_for_the_invocation_and_said_in_its_files: SKIPPED the request: \
             /dev/cpu_dma_latency cannot be opened here; tested only the refusal"
        );
        return;
    }
    assert!(status.success(), "{stderr}");
    let machine: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("machine.json")).unwrap()).unwrap();
    assert_eq!(machine["idle_latency_us"], 0);
    assert_eq!(machine["wake_up"], serde_json::Value::Null, "no ping-pong ran");
    let md = std::fs::read_to_string(d.path().join("latency.md")).unwrap();
    assert!(md.contains("wake within 0 µs for the whole invocation"), "{md}");
}
