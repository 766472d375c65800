//! The robot-controller process, started by `sim-process run --controllers
//! ipc` with its configuration as JSON: `robot-process --config JSON`.

use robot_process::runtime::{run, End, RobotConfig};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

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
    robot_process::transport::quiet_logs();
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    if let Err(e) = ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed)) {
        eprintln!("robot-process: error: cannot install the signal handler: {e}");
        return ExitCode::from(1);
    }
    let ids = format!("{}..{}", cfg.first, cfg.first + cfg.count);
    match run(&cfg, &stop) {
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
