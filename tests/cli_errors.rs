//! Proves that bad input exits 2 with one line naming the file, the key and
//! the reason, and never panics.

mod common;
use common::{scenario_path, sim_process};
use std::time::Duration;

const T: Duration = Duration::from_secs(60);

fn bad_file(dir: &tempfile::TempDir, from: &str, to: &str) -> String {
    let text = std::fs::read_to_string(scenario_path("paper.toml")).unwrap();
    assert!(text.contains(from));
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
    path.display().to_string()
}

fn assert_bad_input(args: &[&str], must_contain: &[&str]) {
    let out = sim_process(args, T);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {err}");
    assert!(!err.contains("panicked"), "{err}");
    let line = err.trim_end();
    assert_eq!(line.lines().count(), 1, "one line, got: {err}");
    for m in must_contain {
        assert!(line.contains(m), "`{m}` missing from: {line}");
    }
}

#[test]
fn unknown_key_names_the_key_and_file() {
    let dir = tempfile::tempdir().unwrap();
    let f = bad_file(&dir, "sensing_radius =", "sensing_radios =");
    assert_bad_input(&["check", &f], &["bad.toml", "sensing_radios"]);
}

#[test]
fn out_of_range_value_names_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let f = bad_file(&dir, "k_g = 0.1", "k_g = -0.1");
    assert_bad_input(
        &["run", &f, "--out", dir.path().to_str().unwrap()],
        &["bad.toml", "law.k_g", "> 0"],
    );
}

#[test]
fn estimator_rounds_out_of_range_names_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let f = bad_file(&dir, "estimator_rounds = 1", "estimator_rounds = 17");
    assert_bad_input(&["check", &f], &["bad.toml", "law.estimator_rounds", "1..=16", "17"]);
    let paper = scenario_path("paper.toml").display().to_string();
    assert_bad_input(
        &["check", &paper, "--estimator-rounds", "0"],
        &["paper.toml", "law.estimator_rounds", "1..=16", "got 0"],
    );
}

#[test]
fn wrong_type_names_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let f = bad_file(&dir, "robots = 4", "robots = \"four\"");
    assert_bad_input(&["check", &f], &["bad.toml", "robots"]);
}

#[test]
fn missing_file_and_bad_options() {
    assert_bad_input(
        &["check", "/nonexistent/x.toml"],
        &["/nonexistent/x.toml", "cannot read"],
    );
    let paper = scenario_path("paper.toml");
    let p = paper.to_str().unwrap();
    assert_bad_input(&["run", p, "--avoidance", "vortex"], &["--avoidance", "vortex"]);
    assert_bad_input(
        &["montecarlo", p, "--runs", "2", "--sweep", "nope=1,2"],
        &["nope", "no such key"],
    );
    assert_bad_input(&["montecarlo", p, "--runs", "2", "--sweep", "obstacles"], &["--sweep"]);
    assert_bad_input(&["run", p, "--robots", "0"], &["robots"]);
    let out = sim_process(&["run", p, "--no-such-flag"], T);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn check_prints_the_resolved_scenario() {
    let paper = scenario_path("paper.toml");
    let out = sim_process(
        &[
            "check",
            paper.to_str().unwrap(),
            "--robots",
            "7",
            "--ticks",
            "10",
            "--dt",
            "0.004",
        ],
        T,
    );
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    let back: sim_process::config::scenario::Scenario = toml::from_str(&text).expect("check prints valid TOML");
    assert_eq!(back.robots, 7);
    assert_eq!(back.ticks, Some(10));
    assert_eq!(back.dt, 0.004);
    // a period that is not positive is refused, naming the key
    assert_bad_input(&["check", paper.to_str().unwrap(), "--dt", "0"], &["dt"]);
}

#[test]
fn bad_fault_options_name_the_key() {
    let p = scenario_path("paper.toml").display().to_string();
    assert_bad_input(
        &["run", &p, "--robots", "8", "--kill-robot", "99@10"],
        &["runtime.kill_robot", "robot 99 of 8"],
    );
    assert_bad_input(&["run", &p, "--drop-state", "2"], &["faults.drop_state", "probability"]);
    assert_bad_input(
        &["run", &p, "--controllers", "inproc", "--stall-robot", "1@5:10"],
        &["--controllers ipc"],
    );
    assert_bad_input(
        &["run", &p, "--delay-compensation", "maybe"],
        &["--delay-compensation", "maybe"],
    );
    assert_bad_input(&["run", &p, "--restart", "always"], &["--restart", "always"]);
    assert_bad_input(&["run", &p, "--rt-priority", "120"], &["runtime.rt_priority", "1..=99"]);
    assert_bad_input(
        &["run", &p, "--idle-latency-us", "2000000001"],
        &["runtime.idle_latency_us", "at most 2000000000"],
    );
    assert_bad_input(
        &["run", &p, "--idle-latency-us", "soon"],
        &["--idle-latency-us", "soon"],
    );
    assert_bad_input(&["faults", &p, "--runs", "0"], &["--runs"]);
    let bad_toml = tempfile::tempdir().unwrap();
    let f = bad_file(&bad_toml, "max_state_age = 50", "max_state_age = 5000");
    assert_bad_input(&["check", &f], &["bad.toml", "faults.max_state_age"]);
}

#[test]
fn seed_takes_any_u64() {
    let p = scenario_path("paper.toml").display().to_string();
    let out = sim_process(&["check", &p, "--seed", "18446744073709551615"], T);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.lines().any(|l| l == "seed = 18446744073709551615"), "{text}");
    let back: sim_process::config::scenario::Scenario = toml::from_str(&text).expect("check prints valid TOML");
    assert_eq!(back.seed, u64::MAX);
    assert_bad_input(
        &["montecarlo", &p, "--runs", "2", "--sweep", "seed=-1"],
        &["paper.toml", "seed", "u64", "-1"],
    );
}

#[test]
fn overrides_are_typed_by_their_key() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let p = scenario_path("paper.toml").display().to_string();
    for (sweep, must) in [
        ("robots=4,8.5", ["paper.toml", "robots", "is an integer; 8.5 is not"]),
        (
            "obstacles=4.0",
            ["paper.toml", "obstacles", "is an integer; 4.0 is not"],
        ),
        ("seed=1e300", ["paper.toml", "seed", "is an integer"]),
        ("law.nope=1", ["paper.toml", "law.nope", "no such key"]),
        ("name=1", ["paper.toml", "name", "not numeric"]),
        ("dt=abc", ["--sweep", "dt=abc", "`abc` is not a number"]),
    ] {
        assert_bad_input(
            &["montecarlo", &p, "--runs", "2", "--sweep", sweep, "--out", out],
            &must,
        );
    }
    assert_bad_input(&["check", &p, "--robots", "1.5"], &["--robots", "1.5"]);
    assert_bad_input(&["run", &p, "--kill-robot", "x", "--out", out], &["--kill-robot", "x"]);
    assert_bad_input(
        &["run", &p, "--clock", "sometimes", "--out", out],
        &["--clock", "sometimes"],
    );
}

#[test]
fn type_errors_name_the_exact_path() {
    let dir = tempfile::tempdir().unwrap();
    let f = bad_file(
        &dir,
        "[dynamics]",
        "points = [{position = [1.0, \"x\", 3.0]}]\n[dynamics]",
    );
    assert_bad_input(&["check", &f], &["bad.toml", "points[0].position[1]"]);
    let f = bad_file(
        &dir,
        "[dynamics]",
        "spheres = [{center = [0.0, 0.0, 0.0], radius = -1.0}]\n[dynamics]",
    );
    assert_bad_input(&["check", &f], &["bad.toml", "spheres[0].radius", "> 0"]);
    let f = bad_file(&dir, "world_size = 10.0", "world_size = -1.0");
    assert_bad_input(&["check", &f], &["bad.toml", "world_size", "> 0"]);
    let f = bad_file(&dir, "converge_hold = 5.0", "converge_hold = -5.0");
    assert_bad_input(&["check", &f], &["bad.toml", "convergence.converge_hold", ">= 0"]);
    let f = bad_file(&dir, "miss_policy = \"hold\"", "miss_policy = \"sometimes\"");
    assert_bad_input(&["check", &f], &["bad.toml", "runtime.miss_policy", "sometimes"]);
}

/// `sim` to be run as user nobody (`setpriv`).
fn as_nobody(sim: &std::path::Path) -> std::process::Command {
    let mut c = std::process::Command::new("setpriv");
    c.args(["--reuid=65534", "--regid=65534", "--clear-groups"]).arg(sim);
    c
}

/// A setting from the scenario that the machine refuses (the CPUs' idle
/// states, SCHED_FIFO) stops the run with exit 1 before anything is
/// written, and the message names the scenario's key and file, not an
/// option the user did not give. Both need a privilege: as root the run is
/// made as user nobody (`setpriv`); where that cannot be done (no setpriv,
/// no user nobody, a binary nobody cannot run), or the machine grants the
/// setting anyway (no refusal in the message), there is no refusal to
/// check and the test says so.
#[test]
fn a_refused_setting_from_the_scenario_names_its_key_and_file() {
    use std::os::unix::fs::PermissionsExt;
    let root = rustix::process::geteuid().is_root();
    let sim = common::bin("sim-process");
    if root {
        // setpriv's --version returns at once where it exists at all
        let found = std::process::Command::new("setpriv").arg("--version").output().is_ok();
        let mut c = as_nobody(&sim);
        c.arg("--help");
        if !found || !common::output_with_timeout(c, T).status.success() {
            eprintln!("skipped: cannot run sim-process as user nobody here (setpriv)");
            return;
        }
    }
    let dir = tempfile::tempdir().unwrap();
    // user nobody reads the scenario and looks for the output folder here
    std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(0o755)).unwrap();
    let text = std::fs::read_to_string(scenario_path("paper.toml")).unwrap();
    for (key, value, refusal) in [
        ("idle_latency_us", "0", "cannot open /dev/cpu_dma_latency"),
        ("rt_priority", "40", "SCHED_FIFO was refused"),
    ] {
        let path = dir.path().join(format!("{key}.toml"));
        std::fs::write(
            &path,
            text.replacen("[runtime]", &format!("[runtime]\n{key} = {value}"), 1),
        )
        .unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        let file = path.display().to_string();
        let out_dir = dir.path().join(format!("{key}-run"));
        let mut cmd = match root {
            true => as_nobody(&sim),
            false => std::process::Command::new(&sim),
        };
        cmd.args(["run", &file, "--robots", "2", "--ticks", "10", "--out"])
            .arg(&out_dir)
            .current_dir(dir.path());
        let out = common::output_with_timeout(cmd, T);
        let err = String::from_utf8_lossy(&out.stderr);
        if out.status.code() == Some(0) || !err.contains(refusal) {
            eprintln!("skipped {key}: the machine granted it to this user ({err})");
            continue;
        }
        assert_eq!(out.status.code(), Some(1), "{key}: {err}");
        assert!(
            err.contains(&format!("runtime.{key} = {value} in {file}: {refusal}")),
            "{key}: {err}"
        );
        assert!(
            !err.contains(&format!("--{}", key.replace('_', "-"))),
            "{key}: names an option: {err}"
        );
        assert!(!out_dir.exists(), "{key}: nothing written");
    }
}
