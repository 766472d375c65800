//! The robot-controller process, started by `sim-process run --controllers
//! ipc` with its configuration as JSON: `robot-process --config JSON`, and
//! its command key as one line of 64 hex digits on stdin (see
//! `robot_process::auth`).

use robot_process::alloc_count::{allocations, CountingAllocator};
use robot_process::runtime::{run_with, End, RobotConfig};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Counts heap allocations (one relaxed atomic add each), so that a test
/// can check the steady-state loop: with `GYROSWARM_ALLOC_REPORT=DIR` the
/// process writes `DIR/robot-FIRST.allocs` at exit: "ticks allocations",
/// both counted from the end of a 500-tick warm-up to the last tick served.
#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

const WARMUP: u64 = 500;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    let json = match args.as_slice() {
        [_, flag, json] if flag == "--config" => json,
        _ => {
            eprintln!(
                "robot-process: usage: robot-process --config JSON (it is started by `sim-process run --controllers ipc`)"
            );
            return ExitCode::from(2);
        }
    };
    let cfg: RobotConfig = match serde_json::from_str(json) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("robot-process: error: --config: {e}");
            return ExitCode::from(2);
        }
    };
    if let Err(e) = robot_process::auth::protect_process() {
        eprintln!("robot-process: error: cannot make the process non-dumpable: {e}");
        return ExitCode::from(1);
    }
    let mut line = String::new();
    let key = match std::io::stdin()
        .read_line(&mut line)
        .map_err(|e| e.to_string())
        .and_then(|_| robot_process::auth::Key::from_hex(&line).map_err(|e| e.to_string()))
    {
        Ok(k) => k,
        Err(e) => {
            eprintln!(
                "robot-process: error: no command key on stdin ({e}); robot processes are started by sim-process"
            );
            return ExitCode::from(2);
        }
    };
    line.clear();
    robot_process::transport::quiet_logs();
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    if let Err(e) = ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed)) {
        eprintln!("robot-process: error: cannot install the signal handler: {e}");
        return ExitCode::from(1);
    }
    let ids = format!("{}..{}", cfg.first, cfg.first + cfg.count);
    let mut at_warm = 0u64;
    let mut at_last = 0u64;
    let mut served = 0u64;
    let mut count = |ticks: u64| {
        served = ticks;
        at_last = allocations();
        if ticks == WARMUP {
            at_warm = at_last;
        }
    };
    let result = run_with(&cfg, &key, &stop, &mut count);
    if let Some(dir) = std::env::var_os("GYROSWARM_ALLOC_REPORT") {
        if served > WARMUP {
            let report = format!("{} {}\n", served - WARMUP, at_last - at_warm);
            let path = std::path::Path::new(&dir).join(format!("robot-{}.allocs", cfg.first));
            if let Err(e) = std::fs::write(&path, report) {
                eprintln!("robot-process {ids}: cannot write {}: {e}", path.display());
            }
        }
    }
    match result {
        Ok(End::Stopped) | Ok(End::Interrupted) => ExitCode::SUCCESS,
        Ok(End::SimGone) => {
            eprintln!("robot-process {ids}: the sim is gone; exiting");
            ExitCode::from(1)
        }
        Err(e) => {
            eprintln!("robot-process {ids}: error: {e}");
            ExitCode::from(1)
        }
    }
}
