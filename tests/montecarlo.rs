//! Proves that `montecarlo` writes Table 1 with every law (by default the
//! five that avoid, in the order named) beside the paper's rows, the sweep
//! files and the figures, and that no gyroscopic run collides.

mod common;
use common::{scenario_path, sim_process};
use std::time::Duration;

#[test]
fn montecarlo_and_sweep_write_their_files() {
    let d = tempfile::tempdir().unwrap();
    let paper = scenario_path("paper.toml");
    let out = sim_process(
        &[
            "montecarlo",
            paper.to_str().unwrap(),
            "--runs",
            "4",
            "--duration",
            "30",
            "--sweep",
            "sensing_radius=0.3,0.6",
            "--sweep",
            "obstacles=50",
            "--out",
            d.path().to_str().unwrap(),
        ],
        Duration::from_secs(300),
    );
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let mc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("montecarlo.json")).unwrap()).unwrap();
    assert_eq!(mc["runs"], 4);
    let laws = ["gyroscopic", "gyroscopic-approaching", "apf", "orca", "cbf"];
    assert_eq!(mc["strategies"].as_object().unwrap().len(), laws.len());
    for law in laws {
        let s = &mc["strategies"][law];
        for key in [
            "distortion_mean",
            "distortion_std",
            "converged_runs",
            "settled_runs",
            "collision_runs",
            "min_distance_m",
            "us_per_robot_tick",
        ] {
            assert!(!s[key].is_null(), "{law}.{key} in {s}");
        }
    }
    assert_eq!(mc["strategies"]["gyroscopic"]["collision_runs"], 0);
    assert_eq!(mc["per_run"].as_array().unwrap().len(), 5 * 4);
    let table = std::fs::read_to_string(d.path().join("table.md")).unwrap();
    let rows: Vec<&str> = table
        .lines()
        .filter_map(|l| l.strip_prefix("| "))
        .filter_map(|l| l.split(' ').next())
        .filter(|w| laws.contains(w))
        .collect();
    assert_eq!(rows, laws, "rows in the order asked for:\n{table}");
    for needle in [
        "gyroscopic-approaching",
        "orca",
        "cbf",
        "apf",
        "1.0851",
        "0.1020",
        "1.3650",
        "0.4184",
    ] {
        assert!(table.contains(needle), "{needle} missing from table.md:\n{table}");
    }
    let sweep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("sweep.json")).unwrap()).unwrap();
    let entries = sweep.as_array().unwrap();
    assert_eq!(entries.len(), 3);
    assert_eq!(entries[0]["key"], "sensing_radius");
    assert_eq!(entries[1]["value"], 0.6);
    assert_eq!(entries[2]["key"], "obstacles");
    for e in entries {
        assert_eq!(e["strategies"]["gyroscopic"]["collision_runs"], 0, "{e}");
    }
    let md = std::fs::read_to_string(d.path().join("sweep.md")).unwrap();
    for t in [&md, &table] {
        let widths: Vec<usize> = t
            .lines()
            .filter(|l| l.starts_with('|'))
            .map(|l| l.matches('|').count())
            .collect();
        assert!(widths.windows(2).all(|w| w[0] == w[1]), "ragged table:\n{t}");
    }
    assert_eq!(
        md.lines()
            .filter(|l| l.starts_with("| sensing_radius") || l.starts_with("| obstacles"))
            .count(),
        3 * 5
    );
    for f in [
        "sweep-sensing_radius.svg",
        "sweep-obstacles.svg",
        "figures/trajectories.svg",
        "figures/distortion.svg",
        "figures/control_amplitude.svg",
        "figures/min_distance.svg",
        "figures/energy.svg",
    ] {
        let meta = std::fs::metadata(d.path().join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(meta.len() > 1000, "{f} is too small");
    }
}
