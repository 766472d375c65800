//! `sim-process`: see `sim-process --help` and SPEC §3.

fn main() -> std::process::ExitCode {
    sim_process::cli::main()
}
