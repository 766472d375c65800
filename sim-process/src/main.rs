//! `sim-process`: see `sim-process --help` and README.md ("Two commands").

fn main() -> std::process::ExitCode {
    sim_process::cli::main()
}
