//! The robot-controller process. Its multi-process runtime (iceoryx2 shared
//! memory, started by `sim-process run --controllers ipc`) is not built yet;
//! until then the same law runs inside `sim-process --controllers inproc`.

fn main() {
    eprintln!(
        "robot-process: the multi-process runtime is not built yet; run the law in-process with \
         `sim-process run SCENARIO --controllers inproc`"
    );
    std::process::exit(2);
}
