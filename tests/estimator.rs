//! Proves the decentralized λ₂ estimator end to end (docs/model.md#estimator):
//! with `--lambda2 estimated` a lockstep run of robot processes over real
//! iceoryx2 shared memory gives the in-process trace bit for bit; the law
//! reads nothing global (the sim publishes NaN for λ₂, v and U^d, and no
//! command is rejected); the robots hold still while the estimator warms up
//! and then act on it; the summary reports the estimate's error and that
//! connectivity held.

mod common;
use common::*;
use std::time::Duration;

const T: Duration = Duration::from_secs(120);

fn run(dir: &std::path::Path, extra: &[&str]) -> Vec<u8> {
    let p = scenario_path("paper.toml").display().to_string();
    let mut args = vec!["run", &p, "--ticks", "1500", "--lambda2", "estimated"];
    args.extend_from_slice(extra);
    trace_of(&args, dir, T)
}

fn column(header: &str, name: &str) -> usize {
    header.split(',').position(|c| c == name).unwrap()
}

#[test]
fn lockstep_robot_processes_give_the_in_process_bits_with_the_estimator() {
    let d = tempfile::tempdir().unwrap();
    let inproc = run(&d.path().join("inproc"), &["--controllers", "inproc"]);
    let ipc = run(&d.path().join("ipc"), &lockstep_ipc("2"));
    assert!(inproc.len() > 100_000);
    assert!(ipc == inproc, "lockstep over shared memory differs from in process");
    let p = scenario_path("paper.toml").display().to_string();
    let exact = trace_of(
        &["run", &p, "--ticks", "1500", "--controllers", "inproc"],
        &d.path().join("exact"),
        T,
    );
    assert!(exact != inproc, "the estimate changes the run");
    for dir in ["inproc", "ipc"] {
        let s = summary(&d.path().join(dir));
        // NaN globals would make every u NaN, and the sim would reject it
        assert_eq!(s["faults"]["commands_rejected"], 0, "{dir}");
        assert_eq!(s["faults"]["fallback"], 0, "{dir}");
        let l = &s["lambda2"];
        assert_eq!(l["source"], "estimated", "{dir}");
        assert_eq!(l["connectivity_lost"], false, "{dir}");
        let within = l["error"]["first_within_5pct_s"].as_f64().unwrap();
        assert!(within <= 5.0, "{dir}: every estimate within 5 % only at {within} s");
        assert!(l["error"]["p95"].as_f64().unwrap() < 0.5, "{dir}: {l}");
    }
}

/// `--estimator-rounds 2`: one exchange of messages only before each
/// command. Lockstep robot processes still give the in-process bits; every
/// round message came; and the estimate, two rounds a tick, is within 5 %
/// sooner than with one (the warm-up, 500 rounds, is 250 ticks).
#[test]
fn two_estimator_rounds_a_tick_converge_sooner_with_the_same_bits_in_robot_processes() {
    let d = tempfile::tempdir().unwrap();
    let two = ["--estimator-rounds", "2"];
    let inproc = run(
        &d.path().join("inproc"),
        &[&two[..], &["--controllers", "inproc"]].concat(),
    );
    let ipc = run(&d.path().join("ipc"), &[&two[..], &lockstep_ipc("2")].concat());
    let one = run(&d.path().join("one"), &["--controllers", "inproc"]);
    assert!(inproc.len() > 100_000);
    assert!(ipc == inproc, "lockstep over shared memory differs from in process");
    assert!(one != inproc, "the second round changes the run");
    let within = |dir: &str| {
        let s = summary(&d.path().join(dir));
        assert_eq!(s["faults"]["commands_rejected"], 0, "{dir}");
        assert_eq!(s["lambda2"]["connectivity_lost"], false, "{dir}");
        s["lambda2"]["error"]["first_within_5pct_s"].as_f64().unwrap()
    };
    for dir in ["inproc", "ipc"] {
        let r = &summary(&d.path().join(dir))["lambda2"]["rounds"];
        assert_eq!(r["per_tick"], 2, "{dir}: {r}");
        // one extra round a tick for each of the 4 robots
        assert_eq!(r["messages"], 4 * 1500, "{dir}: {r}");
        assert_eq!(r["missed"], 0, "{dir}: {r}");
    }
    assert!(summary(&d.path().join("one"))["lambda2"].get("rounds").is_none());
    let (t1, t2) = (within("one"), within("inproc"));
    assert!(
        t2 < 0.75 * t1,
        "within 5 % at {t2} s with 2 rounds a tick, {t1} s with 1"
    );
}

#[test]
fn the_robots_hold_still_while_the_estimator_warms_up() {
    let d = tempfile::tempdir().unwrap();
    let trace = String::from_utf8(run(&d.path().join("r"), &["--controllers", "inproc"])).unwrap();
    let mut lines = trace.lines();
    let header = lines.next().unwrap();
    let (t, vx, udx) = (column(header, "t"), column(header, "vx"), column(header, "ud_x"));
    let k_d = common::paper().law.k_d;
    let warmup = common::paper().law.estimator_warmup as f64 * common::paper().dt;
    assert!(warmup > 1.0, "the scenario warms up: {warmup} s");
    let (mut before, mut after_differs) = (0, 0);
    for row in lines {
        let f: Vec<&str> = row.split(',').collect();
        let time: f64 = f[t].parse().unwrap();
        let (v, ud): (f64, f64) = (f[vx].parse().unwrap(), f[udx].parse().unwrap());
        if time < warmup - 1e-9 {
            // only the damping: no rendezvous, no connectivity
            assert_eq!(
                ud.to_bits(),
                (-k_d * v).to_bits(),
                "t {time}: u_d,x {ud} while warming up"
            );
            before += 1;
        } else if ud.to_bits() != (-k_d * v).to_bits() {
            after_differs += 1;
        }
    }
    assert!(before >= 4 * 400, "{before} rows in the warm-up");
    assert!(after_differs > 1000, "the desired control acts after the warm-up");
}

/// Two rounds a tick above 128 robots (the sim's neighbourhood index for
/// the commands, the robots' own grids for the rounds) and with state
/// drops, random delays and command drops: lockstep robot processes still
/// give the in-process bits, and the faults take round messages too.
#[test]
fn estimator_rounds_with_faults_in_a_large_swarm_keep_the_bits() {
    let d = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(scenario_path("swarm-1024-connected.toml")).unwrap();
    let mut small = text.clone();
    // 200 robots at the scenario's density, warmed up within the run
    for (from, to) in [
        ("robots = 1024", "robots = 200"),
        ("init_size = 16.0", "init_size = 9.3"),
        ("estimator_warmup = 2500", "estimator_warmup = 200"),
    ] {
        assert!(small.contains(from), "{from}");
        small = small.replacen(from, to, 1);
    }
    assert!(small.contains("estimator_rounds = 2"));
    let path = d.path().join("small.toml");
    std::fs::write(&path, small).unwrap();
    let p = path.display().to_string();
    let run = |dir: &std::path::Path, extra: &[&str]| -> Vec<u8> {
        let mut args = vec![
            "run",
            &p,
            "--ticks",
            "300",
            "--drop-state",
            "0.2",
            "--delay-state",
            "3",
            "--delay-random",
            "--drop-commands",
            "0.1",
        ];
        args.extend_from_slice(extra);
        trace_of(&args, dir, T)
    };
    let inproc = run(&d.path().join("inproc"), &["--controllers", "inproc"]);
    let ipc = run(&d.path().join("ipc"), &lockstep_ipc("100"));
    assert!(inproc.len() > 1_000_000);
    assert!(
        ipc == inproc,
        "lockstep with rounds and faults = in-process, bit for bit"
    );
    let (a, b) = (summary(&d.path().join("inproc")), summary(&d.path().join("ipc")));
    assert_eq!(a["faults"], b["faults"]);
    assert_eq!(a["lambda2"]["rounds"], b["lambda2"]["rounds"]);
    let r = &a["lambda2"]["rounds"];
    assert_eq!(r["messages"], 200 * 300, "{r}");
    // a round is missed where the state was dropped or delayed, or the
    // tick's command dropped: about 1 − 0.8 · (1 − delayed) · 0.9 of them
    let missed = r["missed"].as_f64().unwrap() / 60_000.0;
    assert!(missed > 0.25 && missed < 0.9, "{r}");
    assert_eq!(b["faults"]["commands_unauthenticated"], 0);
}
