//! Proves that the same seed gives a bit-identical trace (two separate
//! `sim-process` processes), and that another seed gives another one.

mod common;
use common::{scenario_path, sim_process};
use std::time::Duration;

fn trace(dir: &std::path::Path, seed: &str, avoidance: &str) -> Vec<u8> {
    let paper = scenario_path("paper.toml");
    let out = sim_process(
        &[
            "run",
            paper.to_str().unwrap(),
            "--controllers",
            "inproc",
            "--avoidance",
            avoidance,
            "--seed",
            seed,
            "--ticks",
            "2500",
            "--trace",
            "--out",
            dir.to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::read(dir.join("trace.csv")).unwrap()
}

#[test]
fn same_seed_same_trace_bit_for_bit() {
    let d = tempfile::tempdir().unwrap();
    for avoidance in ["gyroscopic", "apf"] {
        let a = trace(&d.path().join(format!("a-{avoidance}")), "42", avoidance);
        let b = trace(&d.path().join(format!("b-{avoidance}")), "42", avoidance);
        let c = trace(&d.path().join(format!("c-{avoidance}")), "43", avoidance);
        assert!(a.len() > 100_000, "a real trace");
        assert!(a == b, "same seed, different trace ({avoidance})");
        assert!(a != c, "another seed should give another trace ({avoidance})");
    }
}
