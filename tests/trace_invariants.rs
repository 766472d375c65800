//! Proves that every row of a `--trace` satisfies (22) b·x' ≤ 0, (26) u^a·x' = 0,
//! ‖u^a‖ = K_g and (25) as the projection (u^a/K_g is the unit vector ⊥ x' that disturbs
//! u^t least), δ = 1 where σ = 0, and, with connectivity off, that u_d, u and δ (79) agree
//! with what this test computes from the rows of the same tick alone
//! (docs/model.md#desired-control, #distortion): u_d,i = −2K_r Σ_{j∈N_i} (x_i − x_j) − K_d x'_i,
//! u_i = g(x_i) + u_d,i + u_o,i with u_o = u^a + b for the gyroscopic law.

mod common;
use common::{scenario_path, sim_process};
use glam::DVec3;
use gyroswarm_law::{Dynamics, LawParams};
use std::time::Duration;

struct Row {
    t: String,
    robot: usize,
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
        t: f[0].to_string(),
        robot: f[1].parse().unwrap(),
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

/// `scenarios/paper.toml` with `connectivity` set, written into `dir`.
fn paper_with_connectivity(dir: &std::path::Path, on: bool) -> std::path::PathBuf {
    let text = std::fs::read_to_string(scenario_path("paper.toml")).unwrap();
    assert_eq!(
        text.matches("connectivity = true").count(),
        1,
        "paper.toml's [law] connectivity"
    );
    let path = dir.join(format!("paper-connectivity-{on}.toml"));
    std::fs::write(
        &path,
        text.replace("connectivity = true", &format!("connectivity = {on}")),
    )
    .unwrap();
    path
}

fn run_trace(dir: &std::path::Path, scenario: &std::path::Path, avoidance: &str) -> String {
    let out = sim_process(
        &[
            "run",
            scenario.to_str().unwrap(),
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

/// u_d of robot `i` from the states of its tick, without connectivity, and the size of its
/// terms (for a tolerance). No robot is lost in these runs, so N_i is every other robot
/// within R_s.
fn u_d_of(tick: &[Row], i: usize, p: &LawParams) -> (DVec3, f64) {
    let xi = tick[i].x;
    let mut sum = DVec3::ZERO;
    let mut size = p.k_d * tick[i].v.length();
    for (j, r) in tick.iter().enumerate() {
        let d = xi - r.x;
        if j != i && d.length() <= p.comm_radius {
            sum += d;
            size += 2.0 * p.k_r * d.length();
        }
    }
    (-2.0 * p.k_r * sum - p.k_d * tick[i].v, size)
}

#[test]
fn every_trace_row_satisfies_the_paper_identities() {
    let d = tempfile::tempdir().unwrap();
    let mut neighbours_out_of_range = 0;
    for connectivity in [true, false] {
        let path = paper_with_connectivity(d.path(), connectivity);
        let scn = sim_process::config::scenario::load(&path, &[]).unwrap();
        assert_eq!(scn.law.connectivity, connectivity);
        let (p, model, n) = (scn.law, scn.dynamics, scn.robots);
        let k_g = p.k_g;
        for avoidance in ["gyroscopic", "apf"] {
            let text = run_trace(&d.path().join(format!("{avoidance}-{connectivity}")), &path, avoidance);
            let mut lines = text.lines();
            assert_eq!(lines.next(), Some(sim_process::observe::trace::HEADER));
            let rows: Vec<Row> = lines.map(parse).collect();
            assert_eq!(rows.len(), 4 * 4000, "one row per robot per tick");
            let (mut active, mut regular, mut k) = (0, 0, 0u64);
            for tick in rows.chunks(n) {
                for (i, r) in tick.iter().enumerate() {
                    assert_eq!((r.robot, &r.t), (i, &tick[0].t), "the rows of a tick, in robot order");
                }
                for (i, r) in tick.iter().enumerate() {
                    k += 1;
                    let scale = 1.0 + r.ud.length() + r.b.length() + k_g;
                    let vs = 1.0 + r.v.length();
                    assert!(r.ua.dot(r.v).abs() <= 1e-12 * scale * vs, "(26) {i} at {}", r.t);
                    assert!(r.b.dot(r.v) <= 1e-12 * scale * vs, "(22) {i} at {}", r.t);
                    if r.delta.is_none() {
                        assert!(
                            r.ud.length() <= 1e-9,
                            "δ missing only where ‖u_d‖ ≤ 1e-9: {i} at {}",
                            r.t
                        );
                    }
                    let g = model.gravity(r.x);
                    // u^t: this test's u_d where it has one (connectivity off), else the trace's
                    let ut = if connectivity {
                        r.ud
                    } else {
                        let (ud, size) = u_d_of(tick, i, &p);
                        assert!(
                            (r.ud - ud).length() <= 1e-12 * (size + 1e-300),
                            "u_d {} vs {ud}: {i} at {}",
                            r.ud,
                            r.t
                        );
                        neighbours_out_of_range += tick.iter().filter(|o| o.x.distance(r.x) > p.comm_radius).count();
                        // (9): the applied u is g + this u_d + the avoidance terms, nothing else
                        let uo = if avoidance == "gyroscopic" { r.ua + r.b } else { r.uo };
                        let scale = scale + g.length() + uo.length();
                        assert!((r.u - (g + ud + uo)).length() <= 1e-12 * scale, "(9) {i} at {}", r.t);
                        if let Some(delta) = r.delta {
                            let want = (r.u - g).length();
                            assert!(
                                (delta * ud.length() - want).abs() <= 1e-12 * scale,
                                "(79) {i} at {}",
                                r.t
                            );
                        }
                        ud
                    };
                    if avoidance != "gyroscopic" {
                        continue;
                    }
                    if !r.sigma {
                        assert_eq!((r.ua, r.b), (DVec3::ZERO, DVec3::ZERO), "σ = 0: {i} at {}", r.t);
                        if r.delta.is_some() {
                            assert_eq!(r.delta, Some(1.0), "σ = 0: δ = 1 exactly: {i} at {}", r.t);
                        }
                        continue;
                    }
                    active += 1;
                    assert!(
                        (r.ua.length() - k_g).abs() <= 1e-12 * k_g,
                        "‖u^a‖ = K_g: {i} at {}",
                        r.t
                    );
                    let Some(vh) = r.v.try_normalize() else { continue };
                    let psi2 = ut.length_squared() - ut.dot(vh).powi(2);
                    if psi2 <= (1e-6 * ut.length()).powi(2) {
                        continue;
                    }
                    // (25): u^a·u^t = K_g ‖ψ‖, and no unit ŵ ⊥ x' does better
                    regular += 1;
                    let along = r.ua.dot(ut);
                    assert!(along >= 0.0, "(25) {i} at {}", r.t);
                    assert!(
                        ((along / k_g).powi(2) - psi2).abs() <= 1e-12 * ut.length_squared(),
                        "(25) u^a·u^t = {along} vs K_g‖ψ‖ = {}: {i} at {}",
                        k_g * psi2.sqrt(),
                        r.t
                    );
                    let (e1, e2) = vh.any_orthonormal_pair();
                    for q in 0..4u64 {
                        // angles spread by the golden ratio over rows and draws
                        let a = std::f64::consts::TAU * ((k * 4 + q) as f64 * 0.618_033_988_749_895).fract();
                        let w = a.cos() * e1 + a.sin() * e2;
                        assert!(
                            along >= k_g * w.dot(ut) - 1e-12 * k_g * ut.length(),
                            "(25) ŵ = {w} does better: {i} at {}",
                            r.t
                        );
                    }
                }
            }
            if avoidance == "gyroscopic" {
                assert!(
                    active > 0 && regular > 0,
                    "the run exercised the law ({active}, {regular})"
                );
            }
        }
    }
    assert!(
        neighbours_out_of_range > 0,
        "some robot was outside another's R_s: N_i was a choice"
    );
}
