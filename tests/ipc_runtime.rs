//! Proves the multi-process runtime end to end, with the real binaries and
//! real iceoryx2 shared memory: lockstep runs reproduce the in-process trace
//! bit for bit; a realtime run writes its latency figures and counts on time no
//! more commands than the robot processes sent; at a generous deadline almost
//! none is missed; Ctrl-C and a killed sim leave no process and no iceoryx2
//! file; two runs at once do not interfere; `--rt-priority` runs under
//! SCHED_FIFO, or, where that is refused, says that it skipped it;
//! `--idle-latency-us` holds its request on the CPUs' idle states for the
//! run only, or, where it cannot, says so.

mod common;
use common::*;
use std::io::Write;
use std::sync::{RwLock, RwLockReadGuard};
use std::time::Duration;

const T: Duration = Duration::from_secs(120);

/// Every sim that starts removes the files of the runs whose sim is dead
/// (`transport::remove_stale_runs`), so the test that looks at a SIGKILLed sim's files
/// holds this alone, and every other test that starts a sim shares it (without
/// it: 2 failures in 4 full runs on the loaded development machine).
static SIMS: RwLock<()> = RwLock::new(());

fn starting_sims() -> RwLockReadGuard<'static, ()> {
    SIMS.read().unwrap_or_else(|e| e.into_inner())
}

fn paper_path() -> String {
    scenario_path("paper.toml").display().to_string()
}

fn trace_run(dir: &std::path::Path, extra: &[&str]) -> Vec<u8> {
    let p = paper_path();
    let mut args = vec!["run", &p, "--robots", "5", "--ticks", "1500"];
    args.extend_from_slice(extra);
    trace_of(&args, dir, T)
}

#[test]
fn lockstep_multiprocess_trace_equals_inprocess_bit_for_bit() {
    let _sims = starting_sims();
    let d = tempfile::tempdir().unwrap();
    let inproc = trace_run(&d.path().join("inproc"), &["--controllers", "inproc"]);
    let one = trace_run(&d.path().join("g1"), &["--controllers", "ipc", "--clock", "lockstep"]);
    let two = trace_run(&d.path().join("g2"), &lockstep_ipc("2"));
    assert!(inproc.len() > 100_000);
    assert!(one == inproc, "lockstep, one robot per process");
    assert!(two == inproc, "lockstep, two robots per process");
    let s: serde_json::Value = summary(&d.path().join("g2"));
    assert_eq!(s["processes"], 3);
    assert_eq!(s["clock"], "lockstep");
    assert_eq!(s["deadline"]["missed"], 0);
    // nothing paced
    assert_eq!(s["deadline"]["pacer_spin_us"], 0.0);
}

#[test]
fn lockstep_multiprocess_equals_inprocess_for_every_law() {
    let _sims = starting_sims();
    let d = tempfile::tempdir().unwrap();
    // the swap of 8 puts ORCA and the CBF to work (robots meet at the centre)
    let swap = scenario_path("antipodal-swap-8.toml");
    for law in ["gyroscopic-approaching", "orca", "cbf"] {
        let run = |name: &str, extra: &[&str]| {
            let mut args = vec!["run", swap.to_str().unwrap(), "--avoidance", law, "--ticks", "1500"];
            args.extend_from_slice(extra);
            trace_of(&args, &d.path().join(format!("{law}-{name}")), T)
        };
        let inproc = run("inproc", &["--controllers", "inproc"]);
        let ipc = run("ipc", &lockstep_ipc("3"));
        assert!(inproc.len() > 100_000);
        assert!(
            ipc == inproc,
            "{law}: lockstep over shared memory differs from in process"
        );
    }
}

#[test]
fn realtime_run_of_8_robots_writes_its_latency() {
    let _sims = starting_sims();
    let d = tempfile::tempdir().unwrap();
    let p = paper_path();
    let out_dir = d.path().display().to_string();
    // each robot process writes how many state samples it answered (ROBOT-FIRST.allocs:
    // "answered − 500, allocations", robot-process.rs)
    let reports = d.path().join("answered");
    std::fs::create_dir_all(&reports).unwrap();
    let out = sim_process_env(
        &[
            "run",
            &p,
            "--robots",
            "8",
            "--ticks",
            "1000",
            "--rate-hz",
            "500",
            "--deadline-us",
            "1500",
            "--out",
            &out_dir,
        ],
        &[("GYROSWARM_ALLOC_REPORT", &reports)],
        T,
    );
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("round_trip") && stdout.contains("p99.9"),
        "table printed: {stdout}"
    );
    let s: serde_json::Value = summary(d.path());
    assert_eq!(s["controllers"], "ipc");
    assert_eq!(s["processes"], 8);
    assert_eq!(s["ticks"], 1000);
    assert_eq!(s["deadline"]["period_us"], 2000.0);
    // paced: some of the waits are spun, never more than a period a tick
    let spin = s["deadline"]["pacer_spin_us"].as_f64().unwrap();
    assert!(spin > 0.0 && spin <= 2000.0, "pacer_spin_us {spin}");
    for series in ["round_trip", "robot_compute", "state_delivery", "tick_jitter"] {
        let l = &s["latency_us"][series];
        for k in ["count", "p50", "p90", "p99", "p999", "p9999", "max"] {
            assert!(l[k].is_number(), "{series}.{k} in {l}");
        }
        let hlog = std::fs::read_to_string(d.path().join(format!("{series}.hlog"))).unwrap();
        assert!(
            hlog.contains("#[") && hlog.lines().any(|l| l.starts_with("Tag=")),
            "{series}.hlog"
        );
    }
    // a round trip is at least the robots' compute: the series are real
    let rt = &s["latency_us"]["round_trip"];
    let rc = &s["latency_us"]["robot_compute"];
    assert!(rt["p50"].as_f64().unwrap() > rc["p50"].as_f64().unwrap());
    assert!(
        s["latency_us"]["state_delivery"]["count"].as_u64().unwrap() >= 1000,
        "robots answered"
    );
    // counted on the robots' side: no process answered more states than the sim
    // published, and every command the sim took on time is one a robot process sent
    let taken = s["latency_us"]["robot_compute"]["count"].as_u64().unwrap();
    let mut answered = 0;
    for first in 0..8 {
        let text = std::fs::read_to_string(reports.join(format!("robot-{first}.allocs")))
            .unwrap_or_else(|e| panic!("robot process {first} reported nothing (answered ≤ 500 states?): {e}"));
        let a = 500 + text.split_whitespace().next().unwrap().parse::<u64>().unwrap();
        assert!(a <= 1000, "robot process {first} answered {a} of 1000 states");
        answered += a;
    }
    assert!(
        taken <= answered,
        "the sim took {taken} commands on time, the robots sent {answered}"
    );
    assert!(std::fs::metadata(d.path().join("latency.svg")).unwrap().len() > 1000);
}

#[test]
fn at_a_generous_deadline_almost_no_command_is_missed() {
    let _sims = starting_sims();
    // 100 Hz with 9 ms to answer, against round trips of ~0.2 ms (p50): a rule that
    // judges on-time commands against the wrong deadline misses hundreds (deadline/100:
    // 505 of 1200). What a busy machine takes (2 cores): 0 missed of 1200 idle (3 runs),
    // 0-24 with two busy loops beside it (7 runs, 2 of them with the whole file), 0-8
    // with four (6 runs). At most 5 %.
    let d = tempfile::tempdir().unwrap();
    let p = paper_path();
    let out_dir = d.path().display().to_string();
    let out = sim_process(
        &[
            "run",
            &p,
            "--robots",
            "4",
            "--ticks",
            "300",
            "--rate-hz",
            "100",
            "--deadline-us",
            "9000",
            "--out",
            &out_dir,
        ],
        T,
    );
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let s: serde_json::Value = summary(d.path());
    assert_eq!(s["ticks"], 300);
    let missed = s["deadline"]["missed"].as_u64().unwrap();
    assert!(
        missed <= 60,
        "{missed} of 1200 commands missed a 9 ms deadline: {}",
        s["deadline"]
    );
}

#[test]
fn ctrl_c_leaves_no_process_and_no_file() {
    let _sims = starting_sims();
    let d = tempfile::tempdir().unwrap();
    let p = paper_path();
    let out_dir = d.path().join("run").display().to_string();
    let mut sim = spawn_sim(
        &[
            "run",
            &p,
            "--robots",
            "6",
            "--ticks",
            "200000",
            "--rate-hz",
            "500",
            "--out",
            &out_dir,
        ],
        d.path(),
    );
    let pid = sim.id();
    assert!(
        wait_until(Duration::from_secs(30), || children_of(pid).len() == 6),
        "robot processes started"
    );
    let kids = children_of(pid);
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        !run_files_of(pid).is_empty(),
        "the run has shared-memory files while it runs"
    );
    // each robot process leads a session, and so a process group, of its
    // own (robot_process::process::own_session), once it has started
    assert!(
        wait_until(Duration::from_secs(10), || kids
            .iter()
            .all(|k| group_and_session(*k) == Some((*k, *k)))),
        "robot processes in sessions of their own: {:?} (the sim's: {:?})",
        kids.iter().map(|k| group_and_session(*k)).collect::<Vec<_>>(),
        group_and_session(pid)
    );
    // and, where the kernel has autogroups, each has one of its own (the
    // kernel makes one a session; whether the scheduler uses it depends on
    // kernel.sched_autogroup_enabled and the cpu cgroup), none the sim's
    if let Some(sims) = autogroup_of(pid) {
        let theirs: std::collections::HashSet<String> = kids.iter().filter_map(|k| autogroup_of(*k)).collect();
        assert_eq!(theirs.len(), kids.len(), "an autogroup each: {theirs:?}");
        assert!(!theirs.contains(&sims), "none in the sim's {sims}");
    }
    // what a terminal does: SIGINT to the foreground process group
    signal_group(pid, "INT");
    let status = wait_with_timeout(&mut sim, Duration::from_secs(30));
    assert_eq!(
        status.code(),
        Some(130),
        "{}",
        std::fs::read_to_string(d.path().join("stderr.txt")).unwrap()
    );
    assert!(
        wait_until(Duration::from_secs(5), || kids.iter().all(|k| !alive(*k))),
        "robot processes gone"
    );
    assert_eq!(
        run_files_of(pid),
        Vec::<std::path::PathBuf>::new(),
        "no iceoryx2 file left"
    );
    let s: serde_json::Value = summary(&d.path().join("run"));
    assert_eq!(s["interrupted"], true);
    assert!(s["ticks"].as_u64().unwrap() > 0);
}

#[test]
fn robots_exit_when_the_sim_is_killed_and_the_next_run_cleans_up() {
    let _sims = SIMS.write().unwrap_or_else(|e| e.into_inner());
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
            "500",
            "--out",
            &out_dir,
        ],
        d.path(),
    );
    let pid = sim.id();
    assert!(wait_until(Duration::from_secs(30), || children_of(pid).len() == 3));
    let kids = children_of(pid);
    std::thread::sleep(Duration::from_millis(300));
    signal(pid, "KILL");
    let _ = wait_with_timeout(&mut sim, Duration::from_secs(10));
    assert!(
        wait_until(Duration::from_secs(10), || kids.iter().all(|k| !alive(*k))),
        "robot processes notice the dead sim and exit"
    );
    assert!(!run_files_of(pid).is_empty(), "a SIGKILLed sim leaves files behind");
    // the next run removes what the dead run left
    let next = d.path().join("next").display().to_string();
    let out = sim_process(
        &[
            "run", &p, "--robots", "2", "--ticks", "50", "--clock", "lockstep", "--out", &next,
        ],
        T,
    );
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(
        run_files_of(pid),
        Vec::<std::path::PathBuf>::new(),
        "stale files removed"
    );
}

#[test]
fn two_runs_at_once_do_not_interfere() {
    let _sims = starting_sims();
    let d = tempfile::tempdir().unwrap();
    let reference = trace_run(&d.path().join("ref"), &["--controllers", "inproc"]);
    let p = paper_path();
    let mut sims = Vec::new();
    for k in 0..2 {
        let dir = d.path().join(format!("run{k}"));
        let out = dir.display().to_string();
        sims.push((
            dir.clone(),
            spawn_sim(
                &[
                    "run", &p, "--robots", "5", "--ticks", "1500", "--trace", "--clock", "lockstep", "--out", &out,
                ],
                &dir,
            ),
        ));
    }
    for (dir, mut child) in sims {
        let pid = child.id();
        let status = wait_with_timeout(&mut child, T);
        assert!(
            status.success(),
            "{}",
            std::fs::read_to_string(dir.join("stderr.txt")).unwrap()
        );
        assert!(
            std::fs::read(dir.join("trace.csv")).unwrap() == reference,
            "{}",
            dir.display()
        );
        assert_eq!(
            run_files_of(pid),
            Vec::<std::path::PathBuf>::new(),
            "a normal exit leaves no iceoryx2 file"
        );
    }
}

#[test]
fn a_large_swarm_reads_the_sims_neighbourhood_index_and_keeps_the_bits() {
    let _sims = starting_sims();
    // above 128 robots the sim publishes the robots' grid with each state
    // and the robot processes query it instead of bucketing the swarm
    let d = tempfile::tempdir().unwrap();
    let p = scenario_path("swarm-1024.toml").display().to_string();
    let run = |dir: &std::path::Path, extra: &[&str]| -> Vec<u8> {
        let mut args = vec!["run", &p, "--robots", "200", "--ticks", "300"];
        args.extend_from_slice(extra);
        trace_of(&args, dir, T)
    };
    let inproc = run(&d.path().join("inproc"), &["--controllers", "inproc"]);
    let ipc = run(&d.path().join("ipc"), &lockstep_ipc("100"));
    assert!(inproc.len() > 1_000_000);
    assert!(ipc == inproc, "lockstep with the sim's index = in-process, bit for bit");
}

/// Field `k` of /proc/PID/stat as a number.
fn stat_number(pid: u32, k: usize) -> Option<u32> {
    stat_field(pid, k)?.parse().ok()
}

/// (policy, rt_priority) of a process, from /proc/PID/stat (fields 41, 40).
fn sched_of(pid: u32) -> Option<(u32, u32)> {
    Some((stat_number(pid, 41)?, stat_number(pid, 40)?))
}

/// (process group, session) of a process, from /proc/PID/stat (fields 5,
/// 6).
fn group_and_session(pid: u32) -> Option<(u32, u32)> {
    Some((stat_number(pid, 5)?, stat_number(pid, 6)?))
}

/// The autogroup a process is scheduled in (`/autogroup-N`), where the
/// kernel has autogroups.
fn autogroup_of(pid: u32) -> Option<String> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/autogroup")).ok()?;
    s.split_whitespace().next().map(str::to_string)
}

/// Starts `run paper.toml` of 3 robots in 3 robot processes at 1 kHz for
/// 4 000 ticks with `extra` options, its output in `dir`/run, and waits
/// (30 s at most) until its robot processes are up or it has ended: the
/// sim and its pid.
fn start_three_robots_realtime(dir: &std::path::Path, extra: &[&str]) -> (std::process::Child, u32) {
    let p = paper_path();
    let out_dir = dir.join("run").display().to_string();
    let mut args = vec![
        "run",
        p.as_str(),
        "--controllers",
        "ipc",
        "--robots",
        "3",
        "--ticks",
        "4000",
        "--rate-hz",
        "1000",
        "--deadline-us",
        "1000",
    ];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--out", &out_dir]);
    let mut sim = spawn_sim(&args, dir);
    let pid = sim.id();
    let started = wait_until(Duration::from_secs(30), || {
        children_of(pid).len() == 3 || sim.try_wait().ok().flatten().is_some()
    });
    assert!(started, "robot processes started, or the sim ended");
    (sim, pid)
}

#[test]
fn rt_priority_puts_the_sim_and_its_robot_processes_under_sched_fifo() {
    let _sims = starting_sims();
    let d = tempfile::tempdir().unwrap();
    let (mut sim, pid) = start_three_robots_realtime(d.path(), &["--rt-priority", "7"]);
    let kids = children_of(pid);
    let policies: Vec<Option<(u32, u32)>> = std::iter::once(pid).chain(kids.iter().copied()).map(sched_of).collect();
    let status = wait_with_timeout(&mut sim, Duration::from_secs(60));
    let stderr = std::fs::read_to_string(d.path().join("stderr.txt")).unwrap();
    if status.code() == Some(1) && stderr.contains("SCHED_FIFO was refused") {
        // an unprivileged machine: a clear error, before any robot process
        // (the folder is made after the refusal: nothing was written)
        assert!(kids.is_empty(), "no robot process started: {kids:?}");
        assert!(!d.path().join("run").exists(), "refused before anything was written");
        assert!(stderr.contains("CAP_SYS_NICE"), "{stderr}");
        // Said where it shows: libtest keeps a passing test's eprintln! to itself, not
        // what is written to stderr directly.
        let _ = writeln!(
            std::io::stderr(),
            "rt_priority_puts_the_sim_and_its_robot_processes_under_sched_fifo: SKIPPED the \
             SCHED_FIFO path: refused here (needs CAP_SYS_NICE or ulimit -r >= 7); tested only the refusal"
        );
        assert!(
            std::env::var_os("GYROSWARM_REQUIRE_RT").is_none_or(|v| v != "1"),
            "GYROSWARM_REQUIRE_RT=1 but SCHED_FIFO was refused: {stderr}"
        );
        return;
    }
    assert!(status.success(), "{stderr}");
    assert_eq!(kids.len(), 3);
    for (who, s) in policies.iter().enumerate() {
        // SCHED_FIFO = 1, at the priority asked for
        assert_eq!(*s, Some((1, 7)), "process {who} of [sim, robots…]: {policies:?}");
    }
    let s: serde_json::Value = summary(&d.path().join("run"));
    assert_eq!(s["scheduling"], "SCHED_FIFO 7");
    assert_eq!(s["ticks"], 4000);
    assert!(run_files_of(pid).is_empty(), "no iceoryx2 file left");
}

/// Whether process `pid` has `path` open.
fn holds_open(pid: u32, path: &str) -> bool {
    std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|fds| {
            fds.flatten()
                .any(|fd| std::fs::read_link(fd.path()).is_ok_and(|l| l == std::path::Path::new(path)))
        })
        .unwrap_or(false)
}

/// `--idle-latency-us 0` holds a PM QoS request for the run: while it
/// runs the sim has /dev/cpu_dma_latency open and the machine's limit is
/// 0 µs; summary.json says so; once the sim has exited the request is gone.
/// Where the file cannot be opened: a clear error before any robot process
/// starts (said where it shows, as for SCHED_FIFO).
#[test]
fn idle_latency_holds_the_cpus_wake_up_limit_for_the_run_only() {
    use sim_process::sources::ipc::sched::{idle_latency_now_us, CPU_LATENCY_QOS};
    let _sims = starting_sims();
    let before = idle_latency_now_us();
    let d = tempfile::tempdir().unwrap();
    let (mut sim, pid) = start_three_robots_realtime(d.path(), &["--idle-latency-us", "0"]);
    let kids = children_of(pid);
    let (held, during) = (holds_open(pid, CPU_LATENCY_QOS), idle_latency_now_us());
    let kids_held: Vec<bool> = kids.iter().map(|&k| holds_open(k, CPU_LATENCY_QOS)).collect();
    let status = wait_with_timeout(&mut sim, Duration::from_secs(60));
    let after = idle_latency_now_us();
    let stderr = std::fs::read_to_string(d.path().join("stderr.txt")).unwrap();
    if status.code() == Some(1) && stderr.contains(&format!("cannot open {CPU_LATENCY_QOS}")) {
        // the output folder is made after the request: nothing was written
        assert!(!d.path().join("run").exists(), "refused before anything was written");
        assert!(run_files_of(pid).is_empty(), "no iceoryx2 file left");
        assert!(stderr.contains("--idle-latency-us 0"), "{stderr}");
        assert!(stderr.contains("needs root or write access"), "{stderr}");
        let _ = writeln!(
            std::io::stderr(),
            "idle_latency_holds_the_cpus_wake_up_limit_for_the_run_only: SKIPPED the request: \
             {CPU_LATENCY_QOS} cannot be opened here; tested only the refusal"
        );
        return;
    }
    assert!(status.success(), "{stderr}");
    assert_eq!(kids.len(), 3);
    assert!(held, "the sim holds {CPU_LATENCY_QOS} open while it runs");
    assert!(
        kids_held.iter().all(|h| !h),
        "the robot processes do not inherit the request: {kids_held:?}"
    );
    // it could be opened for writing, so it can be read
    assert_eq!(during, Some(0), "the machine's limit while the run holds its request");
    let s: serde_json::Value = summary(&d.path().join("run"));
    assert_eq!(s["idle_latency_us"], 0);
    assert_eq!(s["ticks"], 4000);
    if before != Some(0) {
        // nothing else on the machine asked for 0 (no other test in this
        // binary makes the request; `cargo test` runs the binaries one
        // after another): the request went with the sim
        assert_ne!(after, Some(0), "the limit after the run (before it: {before:?})");
    }
    assert!(run_files_of(pid).is_empty(), "no iceoryx2 file left");
}
