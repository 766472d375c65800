//! Proves that every row of a `--trace` satisfies (22) b·x' ≤ 0, (26)
//! u^a·x' = 0, the direction of (25) and (79) δ = ‖u_d + u_o‖/‖u_d‖ to
//! floating-point precision, and that u = g(x) + u_d + u_o, recomputed from
//! the row with the scenario's dynamics model.

mod common;
use common::{scenario_path, sim_process};
use glam::DVec3;
use gyroswarm_law::Dynamics;
use std::time::Duration;

struct Row {
    x: DVec3,
    v: DVec3,
    ud: DVec3,
    ua: DVec3,
    b: DVec3,
    uo: DVec3,
    u: DVec3,
    sigma: bool,
    delta: Option<f64>,
}

fn parse(line: &str) -> Row {
    let f: Vec<&str> = line.split(',').collect();
    assert_eq!(f.len(), 25, "{line}");
    let n = |i: usize| f[i].parse::<f64>().unwrap();
    let v3 = |i: usize| DVec3::new(n(i), n(i + 1), n(i + 2));
    Row {
        x: v3(2),
        v: v3(5),
        ud: v3(8),
        ua: v3(11),
        b: v3(14),
        uo: v3(17),
        u: v3(20),
        sigma: f[23] == "1",
        delta: (!f[24].is_empty()).then(|| n(24)),
    }
}

fn run_trace(dir: &std::path::Path, avoidance: &str) -> String {
    let paper = scenario_path("paper.toml");
    let out = sim_process(
        &[
            "run",
            paper.to_str().unwrap(),
            "--controllers",
            "inproc",
            "--avoidance",
            avoidance,
            "--duration",
            "40",
            "--trace",
            "--out",
            dir.to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::read_to_string(dir.join("trace.csv")).unwrap()
}

#[test]
fn every_trace_row_satisfies_the_paper_identities() {
    let scn = common::paper();
    let k_g = scn.law.k_g;
    let model = scn.dynamics;
    let d = tempfile::tempdir().unwrap();
    for avoidance in ["gyroscopic", "apf"] {
        let text = run_trace(&d.path().join(avoidance), avoidance);
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some(sim_process::observe::trace::HEADER));
        let (mut rows, mut active, mut regular) = (0, 0, 0);
        for line in lines {
            let r = parse(line);
            rows += 1;
            let scale = 1.0 + r.ud.length() + r.b.length() + k_g;
            let vs = 1.0 + r.v.length();
            assert!(r.ua.dot(r.v).abs() <= 1e-12 * scale * vs, "(26) {line}");
            assert!(r.b.dot(r.v) <= 1e-12 * scale * vs, "(22) {line}");
            assert_eq!(r.u, model.gravity(r.x) + r.ud + r.uo, "(9) {line}");
            if let Some(delta) = r.delta {
                let want = (r.ud + r.uo).length() / r.ud.length();
                assert!((delta - want).abs() <= 1e-12 * want.max(1.0), "(79) {line}");
            } else {
                assert!(r.ud.length() <= 1e-9, "δ missing only where ‖u_d‖ ≤ 1e-9: {line}");
            }
            if avoidance == "gyroscopic" {
                assert_eq!(r.uo, r.ua + r.b, "{line}");
                if r.sigma {
                    active += 1;
                    assert!((r.ua.length() - k_g).abs() <= 1e-12 * k_g, "‖u^a‖ = K_g: {line}");
                    if let Some(vh) = r.v.try_normalize() {
                        let w = r.ud - r.ud.dot(vh) * vh;
                        if w.length() > 1e-9 * r.ud.length() {
                            regular += 1;
                            let want = k_g * w.normalize();
                            assert!((r.ua - want).length() <= 1e-9 * k_g, "direction of (25): {line}");
                        }
                    }
                } else {
                    assert_eq!(r.uo, DVec3::ZERO, "σ = 0: no avoidance: {line}");
                }
            }
        }
        assert_eq!(rows, 4 * 4000, "one row per robot per tick");
        if avoidance == "gyroscopic" {
            assert!(
                active > 0 && regular > 0,
                "the run exercised the law ({active}, {regular})"
            );
        }
    }
}
