//! A run with its robot processes on "another host" (docs/zenoh.md): the
//! sim in one network namespace, the robot processes in another, started by
//! hand with their key files, across a link that delays and drops packets
//! (`gyroswarm::netns`: netem where the kernel has it, else a TUN wire in
//! this process). Needs root. Prints the run's figures and leaves its
//! folder; the namespaces and processes are removed at the end.
//!
//! ```sh
//! cargo build --release
//! cargo run --release --example two_hosts -- --out runs/two-hosts \
//!     --delay-us 2000 --jitter-us 500 --loss 0.01 --delay-compensation on
//! ```

use anyhow::{anyhow, Context, Result};
use clap::Parser;
use gyroswarm::netns::{NetPair, Shape};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

#[derive(Debug, Parser)]
struct Args {
    /// The scenario.
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/paper.toml"))]
    scenario: PathBuf,
    /// Robots N.
    #[arg(long, default_value_t = 8)]
    robots: usize,
    /// Robots per remote process.
    #[arg(long, default_value_t = 4)]
    robots_per_process: usize,
    /// Ticks (default: the scenario's duration).
    #[arg(long)]
    ticks: Option<u64>,
    /// The deadline, µs (default: the scenario's).
    #[arg(long)]
    deadline_us: Option<u64>,
    /// Delay compensation in the robot processes: on or off.
    #[arg(long, default_value = "on")]
    delay_compensation: String,
    /// One-way delay of the link, µs.
    #[arg(long, default_value_t = 2000)]
    delay_us: u64,
    /// Its jitter (uniform, ±), µs.
    #[arg(long, default_value_t = 500)]
    jitter_us: u64,
    /// The probability that it drops a packet.
    #[arg(long, default_value_t = 0.01)]
    loss: f64,
    /// The run's folder (created; must not hold a run already).
    #[arg(long)]
    out: PathBuf,
}

struct Kill(Vec<Child>);

impl Drop for Kill {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn main() -> Result<()> {
    let a = Args::parse();
    let bin = std::env::current_exe()?
        .parent()
        .and_then(|p| p.parent())
        .map(|p| p.to_path_buf())
        .ok_or_else(|| anyhow!("no target folder"))?;
    let (sim_exe, robot_exe) = (bin.join("sim-process"), bin.join("robot-process"));
    if !sim_exe.is_file() || !robot_exe.is_file() {
        return Err(anyhow!("build the binaries first: cargo build --release"));
    }
    std::fs::create_dir_all(&a.out)?;
    let keys = a.out.join("keys");
    let n = a.robots.to_string();
    let g = a.robots_per_process.to_string();
    let scenario = a.scenario.display().to_string();
    let st = Command::new(&sim_exe)
        .args(["keys", &scenario, "--robots", &n, "--robots-per-process", &g, "--out"])
        .arg(&keys)
        .status()?;
    if !st.success() {
        return Err(anyhow!("sim-process keys failed"));
    }
    let shape = Shape {
        delay: Duration::from_micros(a.delay_us),
        jitter: Duration::from_micros(a.jitter_us),
        loss: a.loss,
    };
    let pair = NetPair::create(shape, 1).map_err(|e| anyhow!("network namespaces: {e}"))?;
    let endpoint = format!("tcp/{}:7447", pair.addr_a);
    let run = a.out.join("run");
    let mut sim = NetPair::command(&pair.a, &sim_exe);
    sim.args(["run", &scenario, "--robots", &n, "--robots-per-process", &g])
        .args(["--zenoh-listen", &endpoint, "--remote-keys"])
        .arg(&keys)
        .args(["--delay-compensation", &a.delay_compensation, "--out"])
        .arg(&run);
    if let Some(t) = a.ticks {
        sim.args(["--ticks", &t.to_string()]);
    }
    if let Some(d) = a.deadline_us {
        sim.args(["--deadline-us", &d.to_string()]);
    }
    let mut procs = Kill(vec![sim.stdin(Stdio::null()).spawn().context("start the sim")?]);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&keys)?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "key"))
        .collect();
    files.sort();
    for f in &files {
        let c = NetPair::command(&pair.b, &robot_exe)
            .args(["--zenoh-connect", &endpoint, "--key-file"])
            .arg(f)
            .stdin(Stdio::null())
            .spawn()
            .context("start a robot process")?;
        procs.0.push(c);
    }
    let started = Instant::now();
    let status = procs.0[0].wait()?;
    let wall = started.elapsed();
    for c in &mut procs.0[1..] {
        let t = Instant::now();
        while c.try_wait()?.is_none() && t.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    drop(procs);
    let (carried, dropped) = pair.wire_counts();
    let kind = pair.kind;
    drop(pair);
    if !status.success() {
        return Err(anyhow!("the sim failed: {status}"));
    }
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run.join("summary.json"))?)?;
    let rt = &s["latency_us"]["round_trip"];
    println!(
        "link {kind:?} {} ± {} µs, loss {}; delay compensation {}; {} robots in {} remote processes; {:.0} s",
        a.delay_us,
        a.jitter_us,
        a.loss,
        a.delay_compensation,
        a.robots,
        files.len(),
        wall.as_secs_f64()
    );
    println!(
        "ticks {}, converged {} ({} s), collisions {}, robots lost {}",
        s["ticks"], s["converged"], s["convergence_time_s"], s["collisions"], s["faults"]["robots_lost"]
    );
    println!(
        "deadline {} µs: missed {} (ratio {:.3e}), late commands {}, skipped periods {}",
        s["deadline"]["deadline_us"],
        s["deadline"]["missed"],
        s["deadline"]["missed_ratio"].as_f64().unwrap_or(f64::NAN),
        s["deadline"]["late_commands"],
        s["deadline"]["skipped_periods"]
    );
    println!(
        "round trip µs: p50 {} p90 {} p99 {} p99.9 {} max {}",
        rt["p50"], rt["p90"], rt["p99"], rt["p999"], rt["max"]
    );
    if kind == gyroswarm::netns::Kind::TunWire {
        println!("wire: {carried} packets carried, {dropped} dropped");
    }
    Ok(())
}
