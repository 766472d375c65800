//! The robot-controller process, started by `sim-process run --controllers
//! ipc` with its configuration as JSON: `robot-process --config JSON`, and
//! its command key as one line of 64 hex digits on stdin (see
//! `robot_process::transport::auth`). The body is `robot_process::process::process_main`.

use robot_process::alloc_count::{allocations, CountingAllocator};
use robot_process::process::process_main;
use std::process::ExitCode;

/// Counts heap allocations (one relaxed atomic add each), so that a test
/// can check the steady-state loop: with `GYROSWARM_ALLOC_REPORT=DIR` the
/// process writes `DIR/robot-FIRST.allocs` at exit: "ticks allocations",
/// both counted from the end of a 500-tick warm-up to the last tick served.
#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

const WARMUP: u64 = 500;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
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
    let (code, cfg) = process_main("robot-process", &args, &mut count);
    if let (Some(dir), Some(cfg)) = (std::env::var_os("GYROSWARM_ALLOC_REPORT"), cfg) {
        if served > WARMUP {
            let report = format!("{} {}\n", served - WARMUP, at_last - at_warm);
            let path = std::path::Path::new(&dir).join(format!("robot-{}.allocs", cfg.first));
            if let Err(e) = std::fs::write(&path, report) {
                eprintln!("robot-process {}: cannot write {}: {e}", cfg.first, path.display());
            }
        }
    }
    code
}
