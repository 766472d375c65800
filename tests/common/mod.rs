//! Helpers shared by the end-to-end tests.
#![allow(dead_code)]

use sim_process::config::scenario::{load, Scenario};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The workspace's binaries, built once per test process with the same
/// profile as the test itself (a no-op when they are up to date), so a
/// test never runs a stale `sim-process` or `robot-process`.
pub fn bin(name: &str) -> PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    let dir = DIR.get_or_init(|| {
        let exe = std::env::current_exe().expect("current_exe");
        // target/<profile>/deps/<test>
        let profile_dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("target/<profile>")
            .to_path_buf();
        let profile = match profile_dir.file_name().and_then(|s| s.to_str()) {
            Some("debug") => "dev".to_string(),
            Some(p) => p.to_string(),
            None => "dev".to_string(),
        };
        let target_dir = profile_dir.parent().expect("target dir");
        let mut cargo = Command::new(env!("CARGO"));
        // the selection is `cargo test --workspace`'s (examples need the
        // dev-dependencies, as tests do), so the features unify as they
        // do for the tests and the dependencies built for them are reused;
        // `-p sim-process -p robot-process --bins` unified differently and
        // built Zenoh and about 150 crates a second time (about 8 min of CI);
        // a test run of one package (`cargo test -p X`) still unifies its
        // own way and may build some dependencies again
        // what cargo sets for a test is not set for a build from a shell: a
        // build script that watches one (ring's: CARGO_MANIFEST_DIR) would
        // rebuild its crate and all above it (rustls, zenoh, both binaries)
        // every time the two kinds of build alternate
        for (k, _) in std::env::vars_os() {
            let k = k.to_string_lossy().to_string();
            let set_for_tests = [
                "CARGO_MANIFEST_DIR",
                "CARGO_MANIFEST_PATH",
                "CARGO_CRATE_NAME",
                "CARGO_BIN_NAME",
                "CARGO_PRIMARY_PACKAGE",
                "CARGO_TARGET_TMPDIR",
                "CARGO_RUSTC_CURRENT_DIR",
            ];
            if set_for_tests.contains(&k.as_str()) || k.starts_with("CARGO_PKG_") || k.starts_with("CARGO_BIN_EXE_") {
                cargo.env_remove(&k);
            }
        }
        let status = cargo
            .args([
                "build",
                "--quiet",
                "--profile",
                &profile,
                "--workspace",
                "--bins",
                "--examples",
            ])
            .env("CARGO_TARGET_DIR", target_dir)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .status()
            .expect("run cargo build for the binaries");
        assert!(status.success(), "building the binaries failed");
        profile_dir
    });
    dir.join(name)
}

/// A scenario file of the repository.
pub fn scenario_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios").join(name)
}

/// `scenarios/paper.toml`, parsed and validated.
pub fn paper() -> Scenario {
    load(&scenario_path("paper.toml"), &[]).expect("paper.toml loads")
}

/// Runs the `sim-process` binary with a hard timeout; kills it on expiry.
pub fn sim_process(args: &[&str], timeout: Duration) -> Output {
    sim_process_env(args, &[], timeout)
}

/// [`sim_process`] with `env` added to its environment (and its robot processes').
pub fn sim_process_env(args: &[&str], env: &[(&str, &Path)], timeout: Duration) -> Output {
    let mut cmd = Command::new(bin("sim-process"));
    cmd.args(args).envs(env.iter().copied());
    output_with_timeout(cmd, timeout)
}

/// Runs `cmd` (stdin null, stdout and stderr captured) to its end, killed
/// and failed past `timeout`.
pub fn output_with_timeout(mut cmd: Command, timeout: Duration) -> Output {
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("spawn {cmd:?}: {e}"));
    let start = Instant::now();
    loop {
        match child.try_wait().expect("wait") {
            Some(_) => return child.wait_with_output().expect("output"),
            None if start.elapsed() > timeout => {
                let _ = child.kill();
                let out = child.wait_with_output().expect("output");
                panic!(
                    "{cmd:?} ran past its {timeout:?} timeout; stderr: {}",
                    String::from_utf8_lossy(&out.stderr)
                );
            }
            None => std::thread::sleep(Duration::from_millis(10)),
        }
    }
}

/// `sim-process ARGS --trace --out DIR` to its end (exit 0 required);
/// returns DIR/trace.csv.
pub fn trace_of(args: &[&str], dir: &Path, timeout: Duration) -> Vec<u8> {
    let d = dir.display().to_string();
    let mut all = args.to_vec();
    all.extend_from_slice(&["--trace", "--out", &d]);
    let out = sim_process(&all, timeout);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::read(dir.join("trace.csv")).unwrap()
}

/// The `summary.json` a run wrote into `dir`.
#[allow(dead_code)] // not every test file reads one
pub fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// The options of a lockstep run over robot processes of `g` robots each
/// (its trace is the in-process trace, bit for bit).
#[allow(dead_code)]
pub fn lockstep_ipc(g: &str) -> [&str; 6] {
    ["--controllers", "ipc", "--clock", "lockstep", "--robots-per-process", g]
}

/// Starts `sim-process` in the background (stdout/stderr to files in `dir`),
/// in a process group of its own, as a shell starts a foreground job.
pub fn spawn_sim(args: &[&str], dir: &Path) -> std::process::Child {
    use std::os::unix::process::CommandExt;
    std::fs::create_dir_all(dir).unwrap();
    Command::new(bin("sim-process"))
        .args(args)
        .process_group(0)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(dir.join("stdout.txt")).unwrap())
        .stderr(std::fs::File::create(dir.join("stderr.txt")).unwrap())
        .spawn()
        .expect("spawn sim-process")
}

/// Waits for a child with a hard timeout (kills it on expiry and panics).
pub fn wait_with_timeout(child: &mut std::process::Child, timeout: Duration) -> std::process::ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            let _ = child.wait();
            panic!("process {} ran past its {timeout:?} timeout", child.id());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Field `k` of /proc/PID/stat (1-based, as proc(5) counts: 3 the state,
/// 4 the parent, 5 the process group, 6 the session), for k ≥ 3; None for
/// a process that is gone.
pub fn stat_field(pid: u32, k: usize) -> Option<String> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // pid (comm) state ppid ...; comm may contain spaces: split after ')'
    let rest = stat.rsplit_once(')')?.1;
    rest.split_whitespace().nth(k.checked_sub(3)?).map(str::to_string)
}

/// Process ids whose parent is `pid` (from /proc).
pub fn children_of(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in entries.flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        if stat_field(p, 4).and_then(|s| s.parse::<u32>().ok()) == Some(pid) {
            out.push(p);
        }
    }
    out
}

/// Whether process `pid` exists (a zombie counts as gone).
pub fn alive(pid: u32) -> bool {
    stat_field(pid, 3).is_some_and(|s| s != "Z")
}

/// Sends `signal` (e.g. "INT", "KILL") to `pid` with kill(1).
pub fn signal(pid: u32, signal: &str) {
    send(&pid.to_string(), signal);
}

/// Sends `signal` to every process of group `pgid`, as a terminal's Ctrl-C does.
pub fn signal_group(pgid: u32, signal: &str) {
    send(&format!("-{pgid}"), signal);
}

fn send(target: &str, signal: &str) {
    let ok = Command::new("kill")
        .args([&format!("-{signal}"), "--", target])
        .status()
        .expect("kill(1)")
        .success();
    assert!(ok, "kill -{signal} -- {target}");
}

/// iceoryx2 files of the runs of sim process `pid`.
pub fn run_files_of(pid: u32) -> Vec<PathBuf> {
    robot_process::transport::run_files(&format!("gyroswarm_{pid}_"))
}

/// Polls `cond` every 10 ms until it holds or `timeout` passes.
pub fn wait_until(timeout: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    cond()
}
