//! Proves the latency harness end to end: one invocation runs all three
//! transports (real processes, real iceoryx2 shared memory, real Unix
//! sockets) and writes latency.json (keys: docs/model.md#latency-harness), latency.md with
//! the ratios to gyroswarm, and the percentile plots; nothing is left in
//! /dev/shm or /tmp/iceoryx2.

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
        ] {
            assert!(r.get(key).is_some(), "{key} in {r}");
        }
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
        md.contains("p50 / gyroswarm") && md.contains("| 4 | 4 | 1 | uds |"),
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
    for f in ["latency.svg", "latency-1x1.svg", "latency-4x1.svg", "latency-4x4.svg"] {
        let svg = std::fs::read_to_string(d.path().join(f)).unwrap();
        assert!(svg.contains("<svg") && svg.contains("bare"), "{f}");
    }
    let left = robot_process::transport::run_files(&format!("gyroswarm_{pid}_"));
    assert!(left.is_empty(), "iceoryx2 files left: {left:?}");
}
