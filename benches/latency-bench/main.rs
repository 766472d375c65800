//! `latency-bench` (docs/model.md#latency-harness): the round trip of a tick — state
//! written → last command in — for several transports run by the same
//! harness in one invocation, configurations interleaved in rounds so the
//! machine's drift hits all of them alike:
//!
//! - `gyroswarm`: the real sim/robot loop (sim-process's simulation and
//!   IPC runtime; the robot side is `robot_process::process::process_main`,
//!   the very body of the `robot-process` binary, run from this executable);
//! - `bare`: the same fan-out/fan-in over the same iceoryx2 services with no
//!   law, validation, physics or logging, woken by iceoryx2's datagram
//!   events — the transport's floor as iceoryx2 0.10 wakes;
//! - `bare-futex` (on request): `bare` woken by the loop's doorbell (one
//!   shared futex per direction, as `gyroswarm` wakes);
//! - `uds`: the same simulation and controllers with the state serialized to
//!   every process over Unix domain sockets;
//! - `bare-uds` (on request): `bare`'s fan-out/fan-in, no law, over `uds`'s
//!   sockets — the copying transport's floor, to compare with `bare`;
//! - `zenoh` (on request): `gyroswarm` over Zenoh, TCP on loopback
//!   (docs/zenoh.md);
//! - `zenoh-netns` (on request, root): `zenoh` with the robot processes in a
//!   network namespace of their own, across a link shaped by
//!   `--netns-delay-us`, `--netns-jitter-us` and `--netns-loss`
//!   (`gyroswarm::netns`).
//!
//! Writes `DIR/latency.json`, `DIR/latency.md` (ratios to `gyroswarm`),
//! `DIR/latency.svg` and one percentile plot per configuration.

mod bare;
mod pingpong;
mod probe;
mod uds;

use anyhow::{anyhow, Context, Result};
use clap::Parser;
use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};
use sim_process::cli::ipc_options;
use sim_process::config::scenario::{load, Scenario};
use sim_process::config::Clock;
use sim_process::config::Controllers;
use sim_process::engine::Simulation;
use sim_process::observe::NoSink;
use sim_process::sources::ipc::{robot_config, IpcOptions, IpcSource};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// Round-trip latency of the gyroswarm loop beside its baselines.
#[derive(Debug, Parser)]
#[command(name = "latency-bench", about)]
struct Args {
    /// Swarm sizes N.
    #[arg(long, value_delimiter = ',', default_value = "1,4,16,64,256,1024")]
    robots: Vec<usize>,
    /// Robots per process G (a combination with G > N, or more than
    /// --max-processes processes, is left out).
    #[arg(long, value_delimiter = ',', default_value = "1,8,64")]
    robots_per_process: Vec<usize>,
    /// Processes P instead of --robots-per-process: every N with ⌈N/P⌉
    /// robots per process, which is P processes where P divides N (fewer
    /// otherwise; each row gives its count). The scaling sweep:
    /// `--processes 16`.
    #[arg(long, value_delimiter = ',', conflicts_with = "robots_per_process")]
    processes: Vec<usize>,
    /// Control ticks per second; the deadline is one period. One value for
    /// every N, or one per --robots entry (lower rates for large N).
    #[arg(long, value_delimiter = ',', default_value = "1000")]
    rate_hz: Vec<f64>,
    /// Ticks per configuration and transport (100 000 puts 100 samples
    /// beyond p99.9). One value for every N, or one per --robots entry.
    #[arg(long, value_delimiter = ',', default_value = "100000")]
    ticks: Vec<u64>,
    /// Transports: gyroswarm, bare, bare-futex, uds, bare-uds, zenoh,
    /// zenoh-netns.
    #[arg(long, value_delimiter = ',', default_value = "gyroswarm,bare,uds")]
    transports: Vec<String>,
    /// `zenoh-netns`: one-way delay of the link to the robots' namespace, µs.
    #[arg(long, default_value_t = 0)]
    netns_delay_us: u64,
    /// `zenoh-netns`: its jitter (uniform, ±), µs.
    #[arg(long, default_value_t = 0)]
    netns_jitter_us: u64,
    /// `zenoh-netns`: the probability that it drops a packet.
    #[arg(long, default_value_t = 0.0)]
    netns_loss: f64,
    /// Rounds the ticks are split into (configurations interleaved).
    #[arg(long, default_value_t = 5)]
    rounds: u64,
    /// Leave out configurations with more robot processes than this.
    #[arg(long, default_value_t = 64)]
    max_processes: usize,
    /// The world and law (N is overridden).
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/swarm-1024.toml"))]
    scenario: PathBuf,
    /// Seconds before each round that a thread pinned to each CPU spins
    /// on the clock, counting how often the machine takes the CPU away
    /// (`machine.json`, latency.md); 0: no probe.
    #[arg(long, default_value_t = 1.0)]
    probe_s: f64,
    /// Seconds of each two-process ping-pong (over iceoryx2 events, then
    /// over the loop's doorbell), once before the first round: the one-way
    /// wake-up this machine can do (`machine.json`'s `wake_up` and
    /// `wake_up_futex`, latency.md); 0: none.
    #[arg(long, default_value_t = 1.0)]
    pingpong_s: f64,
    /// Keep the CPUs' idle states, for the whole invocation, to those that
    /// wake within US µs (0: idle CPUs poll): the PM QoS request
    /// `sim-process run --idle-latency-us` makes (needs root or write
    /// access to /dev/cpu_dma_latency). `machine.json`'s
    /// `idle_latency_us`; latency.md says it.
    #[arg(long, value_name = "US")]
    idle_latency_us: Option<u32>,
    /// Run nothing: draw the scaling plots again from `OUT/latency.json`.
    #[arg(long)]
    replot: bool,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

/// One transport's round trips over a configuration.
pub struct Measured {
    hist: Histogram<u64>,
    /// State delivery per robot command taken: the robot's receipt of the
    /// state minus its write, ns.
    delivery: Histogram<u64>,
    /// The sim's one write of each tick's state into the transport's form
    /// (bare: the copy into the loaned sample; uds: the serialization), ns.
    write: Histogram<u64>,
    /// State hand-off per robot command taken: its state delivery minus
    /// the tick's write, ns (what the transport adds once the state's
    /// bytes are where it sends them from).
    handoff: Histogram<u64>,
    /// The least hand-off of each tick (its first process to have the
    /// state: the transport's own, before any process waits for a CPU
    /// behind another's work), ns.
    handoff_first: Histogram<u64>,
    /// Each robot's law with its neighbourhood lookup, per command taken
    /// (the command's `compute_ns`; empty for the transports without the
    /// law), ns.
    compute: Histogram<u64>,
    missed: u64,
    robot_ticks: u64,
    ticks: u64,
    skipped: u64,
}

#[allow(clippy::expect_used)]
fn new_hist() -> Histogram<u64> {
    // 1 ns .. 100 s, 3 significant digits: constant, valid bounds
    Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("valid constant bounds")
}

impl Measured {
    fn new() -> Self {
        Measured {
            hist: new_hist(),
            delivery: new_hist(),
            write: new_hist(),
            handoff: new_hist(),
            handoff_first: new_hist(),
            compute: new_hist(),
            missed: 0,
            robot_ticks: 0,
            ticks: 0,
            skipped: 0,
        }
    }

    /// One tick's round trip (ns), corrected for coordinated omission at
    /// the period, and the robots that missed it.
    fn record(&mut self, rt_ns: u64, period_ns: u64, missed: u64) {
        let _ = self.hist.record_correct(rt_ns.max(1), period_ns);
        self.missed += missed;
        self.ticks += 1;
    }

    fn add(&mut self, o: &Measured, robots: usize) {
        let _ = self.hist.add(&o.hist);
        let _ = self.delivery.add(&o.delivery);
        let _ = self.write.add(&o.write);
        let _ = self.handoff.add(&o.handoff);
        let _ = self.handoff_first.add(&o.handoff_first);
        let _ = self.compute.add(&o.compute);
        self.missed += o.missed;
        self.ticks += o.ticks;
        self.robot_ticks += o.ticks * robots as u64;
        self.skipped += o.skipped;
    }
}

/// A row of `latency.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Row {
    transport: String,
    robots: usize,
    robots_per_process: usize,
    processes: usize,
    rate_hz: f64,
    ticks: u64,
    p50_us: f64,
    p90_us: f64,
    p99_us: f64,
    p999_us: f64,
    p9999_us: f64,
    max_us: f64,
    missed_ratio: f64,
    skipped_periods: u64,
    /// Robot-periods without an on-time command: the missed commands and
    /// every robot of every skipped period, over all periods × N. A
    /// transport that stalls skips periods instead of missing deadlines;
    /// this counts both.
    lost_period_ratio: f64,
    /// Samples above p99.9 (at least 100 for a p99.9 to trust).
    samples_beyond_p999: u64,
    /// State delivery (a robot's receipt of the state minus its write),
    /// over every command taken, µs (0 in files written before it was).
    #[serde(default)]
    state_delivery_p50_us: f64,
    /// See `state_delivery_p50_us`.
    #[serde(default)]
    state_delivery_p99_us: f64,
    /// The sim's write of a tick's state into the transport's form (bare,
    /// gyroswarm: the copy into the loaned sample; uds, bare-uds: the
    /// serialization), once a tick, µs (0 in files written before it was).
    #[serde(default)]
    state_write_p50_us: f64,
    /// State hand-off: a command's state delivery minus its tick's write,
    /// µs — what the transport adds once the state's bytes are where it
    /// sends them from (0 in files written before it was).
    #[serde(default)]
    state_handoff_p50_us: f64,
    /// See `state_handoff_p50_us`.
    #[serde(default)]
    state_handoff_p99_us: f64,
    /// A tick's least hand-off (its first process to have the state: the
    /// transport alone, no process yet waiting behind another's work for a
    /// CPU), p50 over ticks, µs (0 in files written before it was).
    #[serde(default)]
    state_handoff_first_p50_us: f64,
    /// A robot's law with its neighbourhood lookup (the commands'
    /// `compute_ns`), p50 over the commands taken, µs; 0 for the
    /// transports without the law (and in files written before it was).
    #[serde(default)]
    robot_compute_p50_us: f64,
}

/// `--rate-hz` or `--ticks` for the `i`-th of `robots` swarm sizes: its
/// one value, or the `i`-th.
fn per_n<T: Copy>(values: &[T], i: usize) -> T {
    if values.len() == 1 {
        values[0]
    } else {
        values[i]
    }
}

/// The base scenario at `n` robots: above the base's N, its world and the
/// cube the robots start in grow by (n/N)^(1/3) and the obstacles by n/N,
/// so that robots and obstacles keep the base's densities (swarm-1024's
/// 40 m cube cannot hold 65 536 robots 1 m apart).
fn scaled_world(base: &Scenario, n: usize) -> Result<Scenario> {
    let mut s = base.clone();
    s.robots = n;
    if n > base.robots && base.robots > 0 {
        let ratio = n as f64 / base.robots as f64;
        let grow = ratio.cbrt();
        s.world_size = positive(base.world_size.get() * grow)?;
        s.init_size = positive(base.init_size.get() * grow)?;
        s.obstacles = (base.obstacles as f64 * ratio).round() as usize;
    }
    Ok(s)
}

fn positive(v: f64) -> Result<sim_process::config::Positive> {
    sim_process::config::Positive::try_from(v).map_err(|e| anyhow!("{e}"))
}

fn scenario_for(base: &Scenario, n: usize, g: usize, rate_hz: f64, ticks: u64) -> Result<Scenario> {
    let mut s = scaled_world(base, n)?;
    s.initial.clear();
    s.ticks = Some(ticks);
    s.controllers = Controllers::Ipc;
    s.runtime.clock = Clock::Realtime;
    s.runtime.rate_hz = rate_hz;
    s.runtime.deadline_us = (1e6 / rate_hz).round() as u64;
    s.runtime.robots_per_process = g;
    s.validate().map_err(|e| anyhow!("{e}"))?;
    Ok(s)
}

fn from_report(r: &sim_process::observe::latency::IpcReport, ticks: u64) -> Measured {
    Measured {
        hist: r.histograms.round_trip.clone(),
        delivery: r.histograms.state_delivery.clone(),
        write: r.histograms.state_write.clone(),
        handoff: r.histograms.state_handoff.clone(),
        handoff_first: r.histograms.state_handoff_first.clone(),
        compute: r.histograms.robot_compute.clone(),
        missed: r.deadline.missed,
        robot_ticks: 0,
        ticks,
        skipped: r.deadline.skipped_periods,
    }
}

/// The robot processes' configurations of a `uds` or `bare-uds` run.
fn uds_configs(scn: &Scenario, goals: &[glam::DVec3]) -> Vec<robot_process::process::RobotConfig> {
    let (n, g) = (scn.robots, scn.runtime.robots_per_process);
    let procs = n.div_ceil(g);
    (0..procs)
        .map(|p| {
            let (first, count) = ((p * g) as u32, g.min(n - p * g) as u32);
            robot_config(scn, scn.seed, "", first, count, procs, goals)
        })
        .collect()
}

fn run_one(transport: &str, scn: &Scenario, exe: &Path, link: gyroswarm::netns::Shape) -> Result<Measured> {
    let (n, g) = (scn.robots, scn.runtime.robots_per_process);
    let ticks = scn.total_ticks();
    match transport {
        "bare" => bare::run(n, g, scn.runtime.rate_hz, ticks, exe, bare::Wakeup::Events),
        "bare-futex" => bare::run(n, g, scn.runtime.rate_hz, ticks, exe, bare::Wakeup::Futex),
        "bare-uds" => {
            let r = uds::run_bare(uds_configs(scn, &[]), scn.runtime.rate_hz, ticks, exe)?;
            Ok(from_report(&r, ticks))
        }
        "gyroswarm" | "uds" | "zenoh" | "zenoh-netns" => {
            let mut sim = Simulation::new(scn, scn.seed)?;
            // the robots' namespace of `zenoh-netns`, removed after the run
            let mut pair = None;
            if transport != "uds" {
                let mut opts = IpcOptions {
                    robot_exe: exe.to_path_buf(),
                    ..ipc_options(scn)
                };
                if transport != "gyroswarm" {
                    opts.transport = sim_process::config::Transport::Zenoh;
                }
                if transport == "zenoh-netns" {
                    let p = gyroswarm::netns::NetPair::to_here(link, scn.seed)
                        .map_err(|e| anyhow!("zenoh-netns needs network namespaces (root): {e}"))?;
                    let port = std::net::TcpListener::bind((p.addr_a, 0))?.local_addr()?.port();
                    opts.zenoh_listen = Some(format!("tcp/{}:{port}", p.addr_a));
                    opts.robot_netns = Some(p.b.clone());
                    pair = Some(p);
                }
                let src =
                    IpcSource::launch(scn, scn.seed, sim.obstacles(), sim.goals(), opts).map_err(|e| anyhow!("{e}"))?;
                sim.set_source(Box::new(src));
            } else {
                let cfgs = uds_configs(scn, sim.goals());
                let src = uds::UdsSource::launch(cfgs, sim.obstacles(), scn.runtime.rate_hz, exe, false)?;
                sim.set_source(Box::new(src));
            }
            let summary = sim.run(&mut NoSink);
            drop(pair);
            if let Some(e) = &summary.error {
                return Err(anyhow!("{transport}: {e}"));
            }
            let r = summary
                .ipc
                .as_ref()
                .ok_or_else(|| anyhow!("{transport}: no latency report"))?;
            Ok(from_report(r, summary.ticks))
        }
        t => Err(anyhow!(
            "--transports: unknown transport `{t}` (expected gyroswarm, bare, bare-futex, uds, bare-uds, zenoh, zenoh-netns)"
        )),
    }
}

/// `scaling-G{g}.svg` for every G, and `scaling-P{p}.svg` for every
/// process count P, run at two or more N: round trip, state delivery and
/// its hand-off against N, one curve per transport, log–log.
fn scaling_plots(dir: &Path, rows: &[Row], transports: &[String]) -> Result<()> {
    type Key = fn(&Row) -> usize;
    let groups: [(&str, Key, &str); 2] = [
        ("G", |r| r.robots_per_process, "robots per process"),
        ("P", |r| r.processes, "processes"),
    ];
    for (tag, key, what) in groups {
        let mut ks: Vec<usize> = rows.iter().map(key).collect();
        ks.sort_unstable();
        ks.dedup();
        for k in ks {
            let mine: Vec<&Row> = rows.iter().filter(|r| key(r) == k).collect();
            scaling_plot(
                &dir.join(format!("scaling-{tag}{k}.svg")),
                &format!("Against N, {tag} = {k} {what}"),
                &mine,
                transports,
            )?;
        }
    }
    Ok(())
}

/// One scaling plot of `mine`, if it holds two or more N.
fn scaling_plot(path: &Path, title: &str, mine: &[&Row], transports: &[String]) -> Result<()> {
    use sim_process::report::plots::{loglog_panels, Curve};
    let mut ns: Vec<usize> = mine.iter().map(|r| r.robots).collect();
    ns.sort_unstable();
    ns.dedup();
    if ns.len() < 2 {
        return Ok(());
    }
    let curves = |f: fn(&Row) -> f64| -> Vec<Curve> {
        transports
            .iter()
            .map(|t| Curve {
                label: t,
                points: mine
                    .iter()
                    .filter(|r| &r.transport == t)
                    .map(|r| (r.robots as f64, f(r)))
                    .collect(),
            })
            .collect()
    };
    loglog_panels(
        path,
        title,
        "N (robots)",
        &[
            ("round trip p50 (µs)", curves(|r| r.p50_us)),
            ("round trip p99 (µs)", curves(|r| r.p99_us)),
            ("state delivery p50 (µs)", curves(|r| r.state_delivery_p50_us)),
            ("state delivery p99 (µs)", curves(|r| r.state_delivery_p99_us)),
            (
                "state hand-off p50 (µs): delivery − the sim's write",
                curves(|r| r.state_handoff_p50_us),
            ),
            (
                "first process's hand-off p50 (µs)",
                curves(|r| r.state_handoff_first_p50_us),
            ),
        ],
    )?;
    Ok(())
}

/// latency.md's wake-up section: the one-way wake-up w of a two-process
/// ping-pong over each mechanism, and each row's round trip against P
/// wake-ups in series spread over the CPUs (P·w/CPUs): how far a tick is
/// from waking each of its robot processes once, as fast as this machine
/// wakes one.
fn wake_up_markdown(events: &pingpong::WakeUp, futex: &pingpong::WakeUp, rows: &[Row], cpus: usize) -> String {
    let mut md = format!(
        "\n## Wake-ups\n\nTwo processes waking each other, one-way wake-up w: over iceoryx2's datagram events (select(2) on the \
         listener, as `bare` waits) p50 {:.1} µs, p99 {:.1} µs ({} ping-pongs); over the loop's doorbell (a shared futex, as `gyroswarm` \
         and `bare-futex` wait) p50 {:.1} µs, p99 {:.1} µs ({} ping-pongs). A tick wakes its P robot processes once each; P·w/CPUs is that \
         many wake-ups in series, {cpus} at a time. A ratio below 1 means the wake-ups overlap more than that (a wake does not wait for the \
         woken process to run): w is a latency, not a cost.\n\n\
         | N | G | processes | transport | p50 | P·w/CPUs, events | p50 / that | P·w/CPUs, futex | p50 / that |\n\
         |---|---|---|---|---|---|---|---|---|\n",
        events.one_way_p50_us,
        events.one_way_p99_us,
        events.samples,
        futex.one_way_p50_us,
        futex.one_way_p99_us,
        futex.samples
    );
    for r in rows {
        let series = |w: &pingpong::WakeUp| r.processes as f64 * w.one_way_p50_us / cpus as f64;
        let (se, sf) = (series(events), series(futex));
        md.push_str(&format!(
            "| {} | {} | {} | {} | {:.1} | {:.1} | {:.2} | {:.1} | {:.2} |\n",
            r.robots,
            r.robots_per_process,
            r.processes,
            r.transport,
            r.p50_us,
            se,
            r.p50_us / se.max(1e-9),
            sf,
            r.p50_us / sf.max(1e-9)
        ));
    }
    md
}

/// latency.md's law section: each row with the law beside what the same
/// configuration's `bare-futex` (the same wake-ups, no law) took plus its
/// robots' law spread over the CPUs (N × compute p50 / CPUs) — what the
/// loop would take if it added only the law to bare-futex's; an estimate,
/// not a bound (the law can fill a CPU that the wake-ups leave idle).
/// Empty when no row has both.
fn law_floor_markdown(rows: &[Row], cpus: usize) -> String {
    let mut body = String::new();
    for r in rows.iter().filter(|r| r.robot_compute_p50_us > 0.0) {
        let same = |t: &str| {
            // (the same N may run at two rates: the same rate too)
            rows.iter().find(|b| {
                b.transport == t
                    && b.robots == r.robots
                    && b.robots_per_process == r.robots_per_process
                    && b.rate_hz == r.rate_hz
            })
        };
        let Some(futex) = same("bare-futex") else {
            continue;
        };
        let law = r.robots as f64 * r.robot_compute_p50_us / cpus as f64;
        let floor = futex.p50_us + law;
        let of_bare = same("bare").map_or("–".to_string(), |b| format!("{:.2}", floor / b.p50_us.max(1e-9)));
        body.push_str(&format!(
            "| {} | {} | {} | {} | {:.1} | {:.1} | {:.2} | {:.1} | {:.1} | {:.2} | {} |\n",
            r.robots,
            r.robots_per_process,
            r.processes,
            r.transport,
            r.p50_us,
            futex.p50_us,
            r.robot_compute_p50_us,
            law,
            floor,
            r.p50_us / floor.max(1e-9),
            of_bare,
        ));
    }
    if body.is_empty() {
        return body;
    }
    format!(
        "\n## The law on top of the wake-ups\n\nWhat a row with the law would take if it added only its robots' law to \
         `bare-futex`'s loop of the same N and G (the same wake-ups, no law): bare-futex p50 + N × robot compute p50 / \
         {cpus} CPUs. Robot compute is the commands' `compute_ns`, p50 over those taken: a robot's law with its \
         neighbourhood lookup (with more than one robot a process, also the write of the command before it). An estimate, not a bound: the law can fill a CPU the wake-ups leave idle. Whatever the row takes above it \
         is the rest of its work (the tag and its check, the command's write, the served bookkeeping, the transport); \
         that / bare p50 is the least ratio to `bare` this estimate leaves.\n\n\
         | N | G | processes | transport | p50 | bare-futex p50 | robot compute p50 | N × compute / CPUs | bare-futex + that | p50 / that | that / bare p50 |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n{body}"
    )
}

fn row(transport: &str, n: usize, g: usize, rate_hz: f64, m: &Measured) -> Row {
    let q = |p: f64| m.hist.value_at_quantile(p) as f64 / 1e3;
    let p999 = m.hist.value_at_quantile(0.999);
    let beyond: u64 = m
        .hist
        .iter_recorded()
        .filter(|v| v.value_iterated_to() > p999)
        .map(|v| v.count_at_value())
        .sum();
    Row {
        transport: transport.to_string(),
        robots: n,
        robots_per_process: g,
        processes: n.div_ceil(g),
        rate_hz,
        ticks: m.ticks,
        p50_us: q(0.5),
        p90_us: q(0.9),
        p99_us: q(0.99),
        p999_us: q(0.999),
        p9999_us: q(0.9999),
        max_us: m.hist.max() as f64 / 1e3,
        missed_ratio: m.missed as f64 / m.robot_ticks.max(1) as f64,
        skipped_periods: m.skipped,
        lost_period_ratio: (m.missed + m.skipped * n as u64) as f64
            / (m.robot_ticks + m.skipped * n as u64).max(1) as f64,
        samples_beyond_p999: beyond,
        state_delivery_p50_us: m.delivery.value_at_quantile(0.5) as f64 / 1e3,
        state_delivery_p99_us: m.delivery.value_at_quantile(0.99) as f64 / 1e3,
        state_write_p50_us: m.write.value_at_quantile(0.5) as f64 / 1e3,
        state_handoff_p50_us: m.handoff.value_at_quantile(0.5) as f64 / 1e3,
        state_handoff_p99_us: m.handoff.value_at_quantile(0.99) as f64 / 1e3,
        state_handoff_first_p50_us: m.handoff_first.value_at_quantile(0.5) as f64 / 1e3,
        robot_compute_p50_us: if m.compute.is_empty() {
            0.0
        } else {
            m.compute.value_at_quantile(0.5) as f64 / 1e3
        },
    }
}

fn markdown(rows: &[Row], rounds: u64) -> String {
    let mut s = String::from(
        "# Round-trip latency: state written → last command in (µs)\n\n\
         | N | G | processes | transport | ticks | p50 | p90 | p99 | p99.9 | max | missed ratio | skipped periods | lost-period ratio | p50 / gyroswarm | p99 / gyroswarm |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let base = rows.iter().find(|b| {
            b.transport == "gyroswarm" && b.robots == r.robots && b.robots_per_process == r.robots_per_process
        });
        let ratio = |f: fn(&Row) -> f64| base.map_or("–".to_string(), |b| format!("{:.2}", f(r) / f(b)));
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2e} | {} | {:.2e} | {} | {} |\n",
            r.robots,
            r.robots_per_process,
            r.processes,
            r.transport,
            r.ticks,
            r.p50_us,
            r.p90_us,
            r.p99_us,
            r.p999_us,
            r.max_us,
            r.missed_ratio,
            r.skipped_periods,
            r.lost_period_ratio,
            ratio(|r| r.p50_us),
            ratio(|r| r.p99_us),
        ));
    }
    s.push_str(
        "\n## State delivery: the sim's write, then the hand-off (µs)\n\n\
         Delivery runs from just before the sim writes the state into the transport's form (the copy into \
         the loaned sample; the serialization) to a robot process having it, per command taken. \
         Hand-off = delivery − that tick's write. First = a tick's least hand-off (its first process to \
         have the state: the transport alone), p50 over ticks. Hand-off p50 − first p50 is what the other \
         processes take on top of it: over shared memory, waiting behind the others' work for a CPU \
         (inferred); over the sockets, also the sim's writes to the sockets before theirs.\n\n\
         | N | G | rate (Hz) | transport | delivery p50 | delivery p99 | write p50 | hand-off p50 | hand-off p99 | first p50 | hand-off p50 − first p50 |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |\n",
            r.robots,
            r.robots_per_process,
            r.rate_hz,
            r.transport,
            r.state_delivery_p50_us,
            r.state_delivery_p99_us,
            r.state_write_p50_us,
            r.state_handoff_p50_us,
            r.state_handoff_p99_us,
            r.state_handoff_first_p50_us,
            r.state_handoff_p50_us - r.state_handoff_first_p50_us,
        ));
    }
    s.push_str(&format!(
        "\nEach configuration ran in {rounds} rounds, interleaved with the others; round trips are corrected for \
         coordinated omission at the period (HdrHistogram `record_correct`). The deadline is one period; \
         missed ratio = robot commands not in by it / (ticks × N); a tick that overran makes the loop skip the periods it ran into \
         (no catch-up burst), and the lost-period ratio counts those too: (missed + skipped × N) / ((ticks + skipped) × N).\n"
    ));
    s
}

fn main() -> ExitCode {
    let argv: Vec<String> = std::env::args().collect();
    // every transport's children are scheduled as gyroswarm's robot
    // processes are, each in a session of its own (`own_session`): the
    // comparison stays transport against transport
    let child = |body: &dyn Fn() -> ExitCode| {
        let _ = robot_process::process::own_session();
        body()
    };
    match argv.get(1).map(String::as_str) {
        // the robot side of `gyroswarm`: exactly the robot-process binary's body
        Some("--config") => return robot_process::process::process_main("latency-bench", &argv, &mut |_| {}).0,
        Some("--bare-child") if argv.len() == 3 => return child(&|| bare::child(&argv[2])),
        Some("--uds-child") if argv.len() == 4 => return child(&|| uds::child(&argv[2], &argv[3], false)),
        Some("--uds-bare-child") if argv.len() == 4 => return child(&|| uds::child(&argv[2], &argv[3], true)),
        Some("--pingpong-child") if argv.len() == 4 => return child(&|| pingpong::child(&argv[2], &argv[3])),
        _ => {}
    }
    let args = Args::parse();
    // bad input: exit 2 with one line, as sim-process does
    let base = match check(&args) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("latency-bench: error: {e:#}");
            return ExitCode::from(2);
        }
    };
    match bench(args, base) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("latency-bench: error: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// The options and the scenario, checked before anything runs.
fn check(a: &Args) -> Result<Scenario> {
    for (what, len) in [("--rate-hz", a.rate_hz.len()), ("--ticks", a.ticks.len())] {
        if len != 1 && len != a.robots.len() {
            return Err(anyhow!(
                "{what}: one value, or one per --robots entry ({} of them; got {len})",
                a.robots.len()
            ));
        }
    }
    if let Some(t) = a.ticks.iter().find(|t| a.rounds == 0 || **t < a.rounds) {
        return Err(anyhow!("--ticks must be at least --rounds (got {t} and {})", a.rounds));
    }
    if !(a.pingpong_s.is_finite() && (0.0..=600.0).contains(&a.pingpong_s)) {
        return Err(anyhow!("--pingpong-s: must be in [0, 600] (got {})", a.pingpong_s));
    }
    if let Some(us) = a
        .idle_latency_us
        .filter(|&us| us > sim_process::sources::ipc::sched::IDLE_LATENCY_MAX_US)
    {
        return Err(anyhow!(
            "--idle-latency-us: at most {} (got {us})",
            sim_process::sources::ipc::sched::IDLE_LATENCY_MAX_US
        ));
    }
    if !(a.probe_s.is_finite() && (0.0..=600.0).contains(&a.probe_s)) {
        return Err(anyhow!("--probe-s: must be in [0, 600] (got {})", a.probe_s));
    }
    if !(a.netns_loss.is_finite() && (0.0..1.0).contains(&a.netns_loss)) {
        return Err(anyhow!("--netns-loss: a probability in [0, 1) (got {})", a.netns_loss));
    }
    if a.netns_jitter_us > a.netns_delay_us {
        return Err(anyhow!("--netns-jitter-us: at most --netns-delay-us"));
    }
    if let Some(r) = a
        .rate_hz
        .iter()
        .find(|r| !(r.is_finite() && **r > 0.0 && **r <= 100_000.0))
    {
        return Err(anyhow!("--rate-hz: must be in (0, 100000] (got {r})"));
    }
    for t in &a.transports {
        if ![
            "gyroswarm",
            "bare",
            "bare-futex",
            "uds",
            "bare-uds",
            "zenoh",
            "zenoh-netns",
        ]
        .contains(&t.as_str())
        {
            return Err(anyhow!(
                "--transports: unknown transport `{t}` (expected gyroswarm, bare, bare-futex, uds, bare-uds, zenoh, zenoh-netns)"
            ));
        }
    }
    if a.robots.contains(&0) || a.robots_per_process.contains(&0) || a.processes.contains(&0) {
        return Err(anyhow!("--robots, --robots-per-process and --processes: at least 1"));
    }
    let base = load(&a.scenario, &[]).map_err(|e| anyhow!("{e}"))?;
    // every N's scenario, before anything runs (e.g. more robots than a run
    // takes)
    for (i, &n) in a.robots.iter().enumerate() {
        scenario_for(&base, n, n, per_n(&a.rate_hz, i), per_n(&a.ticks, i)).with_context(|| format!("--robots {n}"))?;
    }
    Ok(base)
}

/// `--replot`: the scaling plots of the rows in `dir/latency.json`, one
/// curve per transport in the order they first appear.
fn replot(dir: &Path) -> Result<()> {
    let path = dir.join("latency.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("read {}", path.display()))?;
    let rows: Vec<Row> = serde_json::from_str(&text).with_context(|| format!("parse {}", path.display()))?;
    let mut transports: Vec<String> = Vec::new();
    for r in &rows {
        if !transports.contains(&r.transport) {
            transports.push(r.transport.clone());
        }
    }
    scaling_plots(dir, &rows, &transports)?;
    println!("replotted {}", dir.display());
    Ok(())
}

/// The configurations (N, G, the index of N in `--robots`): every N with
/// every G of `--robots-per-process`, or with ⌈N/P⌉ for every P of
/// `--processes`; those with G > N or more than `--max-processes`
/// processes left out, repeats once.
fn configurations(a: &Args) -> Vec<(usize, usize, usize)> {
    let mut configs: Vec<(usize, usize, usize)> = Vec::new();
    for (i, &n) in a.robots.iter().enumerate() {
        let gs: Vec<usize> = if a.processes.is_empty() {
            a.robots_per_process.clone()
        } else {
            a.processes.iter().map(|&p| n.div_ceil(p.min(n))).collect()
        };
        for g in gs {
            if g <= n && n.div_ceil(g) <= a.max_processes && !configs.contains(&(n, g, i)) {
                configs.push((n, g, i));
            }
        }
    }
    configs
}

fn bench(a: Args, base: Scenario) -> Result<()> {
    if a.replot {
        return replot(&a.out);
    }
    robot_process::transport::quiet_logs();
    let exe = std::env::current_exe().context("where is this executable")?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("create {}", a.out.display()))?;
    let configs = configurations(&a);
    if configs.is_empty() {
        return Err(anyhow!(
            "no configuration: every G exceeds N or needs more than --max-processes"
        ));
    }
    let link = gyroswarm::netns::Shape {
        delay: std::time::Duration::from_micros(a.netns_delay_us),
        jitter: std::time::Duration::from_micros(a.netns_jitter_us),
        loss: a.netns_loss,
    };
    let mut total: Vec<Vec<Measured>> = configs
        .iter()
        .map(|_| a.transports.iter().map(|_| Measured::new()).collect())
        .collect();
    // held to the end of the invocation (the ping-pongs and probes too)
    let idle_latency = a
        .idle_latency_us
        .map(|us| sim_process::sources::ipc::sched::IdleLatency::hold(us, &format!("--idle-latency-us {us}")))
        .transpose()
        .map_err(|e| anyhow!("{e}"))?;
    let started = Instant::now();
    let steps = a.rounds as usize * configs.len() * a.transports.len();
    let mut step = 0;
    let wake_up = if a.pingpong_s > 0.0 {
        let mut both = Vec::new();
        for (what, wakeup) in [("events", bare::Wakeup::Events), ("futex", bare::Wakeup::Futex)] {
            let w = pingpong::run(&exe, a.pingpong_s, wakeup).with_context(|| format!("the ping-pong ({what})"))?;
            eprintln!(
                "[{:.0} s] ping-pong over {what}: one-way wake-up p50 {:.1} µs over {} samples",
                started.elapsed().as_secs_f64(),
                w.one_way_p50_us,
                w.samples
            );
            both.push(w);
        }
        let futex = both.pop();
        both.pop().zip(futex)
    } else {
        None
    };
    let cpus = gyroswarm::affinity::cpus();
    let mut machine: Vec<probe::CpuGaps> = Vec::new();
    for round in 0..a.rounds {
        if a.probe_s > 0.0 {
            let g = probe::probe(&cpus, a.probe_s);
            if machine.is_empty() {
                machine = g;
            } else {
                machine.iter_mut().zip(&g).for_each(|(m, g)| m.add(g));
            }
            let over: u64 = machine.iter().map(|g| g.over_1ms).sum();
            eprintln!(
                "[{:.0} s] probe before round {}: {over} gaps > 1 ms on {} CPUs so far",
                started.elapsed().as_secs_f64(),
                round + 1,
                cpus.len()
            );
        }
        for (ci, &(n, g, i)) in configs.iter().enumerate() {
            let per_round = per_n(&a.ticks, i).div_ceil(a.rounds);
            let scn = scenario_for(&base, n, g, per_n(&a.rate_hz, i), per_round)?;
            for (ti, t) in a.transports.iter().enumerate() {
                step += 1;
                let m = run_one(t, &scn, &exe, link).with_context(|| format!("{t}, N = {n}, G = {g}"))?;
                let p50 = m.hist.value_at_quantile(0.5) as f64 / 1e3;
                total[ci][ti].add(&m, n);
                eprintln!(
                    "[{step}/{steps}, {:.0} s] round {}/{}: {t:<9} N = {n:<4} G = {g:<3} p50 {p50:.1} µs, missed {}",
                    started.elapsed().as_secs_f64(),
                    round + 1,
                    a.rounds,
                    m.missed
                );
            }
        }
    }
    let mut rows = Vec::new();
    for (ci, &(n, g, i)) in configs.iter().enumerate() {
        for (ti, t) in a.transports.iter().enumerate() {
            rows.push(row(t, n, g, per_n(&a.rate_hz, i), &total[ci][ti]));
        }
    }
    std::fs::write(a.out.join("latency.json"), serde_json::to_string_pretty(&rows)? + "\n")?;
    let mut md = markdown(&rows, a.rounds);
    if let Some(l) = &idle_latency {
        md.push_str(&format!(
            "\nThe CPUs' idle states were kept to those that wake within {} µs for the whole invocation (`--idle-latency-us`: a PM QoS request on /dev/cpu_dma_latency).\n",
            l.us()
        ));
    }
    if !machine.is_empty() || wake_up.is_some() || idle_latency.is_some() {
        std::fs::write(
            a.out.join("machine.json"),
            serde_json::to_string_pretty(&serde_json::json!({
                "cpu_gaps": machine,
                "wake_up": wake_up.as_ref().map(|w| &w.0),
                "wake_up_futex": wake_up.as_ref().map(|w| &w.1),
                "idle_latency_us": idle_latency.as_ref().map(|l| l.us()),
            }))? + "\n",
        )?;
    }
    if !machine.is_empty() {
        md.push_str(&probe::markdown(&machine));
    }
    if let Some((events, futex)) = &wake_up {
        md.push_str(&wake_up_markdown(events, futex, &rows, cpus.len().max(1)));
    }
    md.push_str(&law_floor_markdown(&rows, cpus.len().max(1)));
    std::fs::write(a.out.join("latency.md"), &md)?;
    let mut all = Vec::new();
    for (ci, &(n, g, _)) in configs.iter().enumerate() {
        let series: Vec<(String, &Histogram<u64>)> = a
            .transports
            .iter()
            .enumerate()
            .map(|(ti, t)| (t.clone(), &total[ci][ti].hist))
            .collect();
        sim_process::report::plots::percentile_plot(
            &a.out.join(format!("latency-{n}x{g}.svg")),
            &format!("Round trip by percentile (µs), N = {n}, G = {g}"),
            &series,
        )?;
        for (ti, t) in a.transports.iter().enumerate() {
            all.push((format!("{t} {n}/{g}"), &total[ci][ti].hist));
        }
    }
    sim_process::report::plots::percentile_plot(&a.out.join("latency.svg"), "Round trip by percentile (µs)", &all)?;
    scaling_plots(&a.out, &rows, &a.transports)?;
    print!("{md}");
    println!("wrote {} in {:.0} s", a.out.display(), started.elapsed().as_secs_f64());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `ticks` ticks of `n` robots with the given missed commands per tick, and `skipped`
    /// skipped periods, through the same `record`/`add` as a run.
    fn measured(n: usize, missed: &[u64], skipped: u64) -> Measured {
        let mut one = Measured::new();
        for (k, m) in missed.iter().enumerate() {
            one.record(10_000 + k as u64, 2_000_000, *m);
        }
        one.skipped = skipped;
        let mut all = Measured::new();
        all.add(&one, n);
        all
    }

    #[test]
    fn lost_periods_count_the_missed_commands_and_every_robot_of_a_skipped_period() {
        // 10 ticks of 4 robots, 3 commands missed, 2 periods skipped:
        // missed ratio 3/40 = 0.075; lost-period ratio (3 + 2·4)/((10 + 2)·4) = 11/48
        let m = measured(4, &[1, 0, 2, 0, 0, 0, 0, 0, 0, 0], 2);
        let r = row("gyroswarm", 4, 2, 500.0, &m);
        assert_eq!((r.ticks, r.skipped_periods, r.processes), (10, 2, 2));
        assert!((r.missed_ratio - 0.075).abs() < 1e-15, "{}", r.missed_ratio);
        assert!(
            (r.lost_period_ratio - 0.229_166_666_666_666_66).abs() < 1e-15,
            "{}",
            r.lost_period_ratio
        );
    }

    fn args(extra: &[&str]) -> Args {
        let mut argv = vec!["latency-bench", "--out", "/nonexistent/latency"];
        argv.extend_from_slice(extra);
        Args::parse_from(argv)
    }

    #[test]
    fn rates_and_ticks_are_one_value_or_one_per_n() {
        let ok = args(&[
            "--robots",
            "256,4096",
            "--rate-hz",
            "500,50",
            "--ticks",
            "2000,200",
            "--processes",
            "16",
        ]);
        assert!(check(&ok).is_ok());
        assert_eq!((per_n(&ok.rate_hz, 1), per_n(&ok.ticks, 0)), (50.0, 2000));
        let one = args(&["--robots", "256,4096", "--rate-hz", "100"]);
        assert_eq!(per_n(&one.rate_hz, 1), 100.0);
        for bad in [
            &["--robots", "256,4096", "--rate-hz", "500,50,5"][..],
            &["--robots", "256,4096", "--ticks", "10,20,30"],
            &["--robots", "256", "--processes", "0"],
            &["--robots", "256", "--rate-hz", "0"],
            &["--robots", "256", "--ticks", "3", "--rounds", "5"],
            &["--robots", "1000000"],
        ] {
            let e = check(&args(bad)).err();
            assert!(e.is_some(), "{bad:?} was accepted");
        }
    }

    #[test]
    fn processes_give_each_n_its_robots_per_process() {
        // 256 = 16 × 16; 100 robots in 16 processes of 7 (15 processes: the
        // row says so); 8 robots: one each; a repeated N with its own rate
        // stays
        let a = args(&[
            "--robots",
            "256,100,8,256",
            "--processes",
            "16",
            "--rate-hz",
            "500,500,500,50",
        ]);
        assert_eq!(
            configurations(&a),
            vec![(256, 16, 0), (100, 7, 1), (8, 1, 2), (256, 16, 3)]
        );
        let g = args(&[
            "--robots",
            "16,256",
            "--robots-per-process",
            "1,64",
            "--max-processes",
            "16",
        ]);
        assert_eq!(configurations(&g), vec![(16, 1, 0), (256, 64, 1)]);
        assert!(Args::try_parse_from([
            "latency-bench",
            "--out",
            "x",
            "--processes",
            "16",
            "--robots-per-process",
            "4"
        ])
        .is_err());
    }

    #[test]
    fn a_larger_swarm_gets_a_world_of_the_same_densities() {
        let base = load(
            Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/swarm-1024.toml")),
            &[],
        )
        .unwrap();
        let same = scaled_world(&base, 1024).unwrap();
        assert_eq!(
            (same.world_size, same.init_size, same.obstacles),
            (base.world_size, base.init_size, base.obstacles)
        );
        let small = scaled_world(&base, 256).unwrap();
        assert_eq!((small.world_size, small.obstacles), (base.world_size, base.obstacles));
        let big = scaled_world(&base, 65_536).unwrap();
        let density = |s: &Scenario| s.robots as f64 / s.init_size.get().powi(3);
        let obstacles = |s: &Scenario| s.obstacles as f64 / s.world_size.get().powi(3);
        assert_eq!(big.robots, 65_536);
        assert!((density(&big) / density(&base) - 1.0).abs() < 1e-9);
        assert!((obstacles(&big) / obstacles(&base) - 1.0).abs() < 1e-9);
        assert!(big.validate().is_ok());
    }

    #[test]
    fn replot_draws_a_plot_per_process_count_from_latency_json() {
        // 4 robots in 2 processes and 8 in 2: one P = 2 plot, and no G plot
        // (each G has one N)
        let d = tempfile::tempdir().unwrap();
        let mut m = measured(4, &[0, 1, 0, 0], 0);
        // state deliveries of 150 µs (a log-log panel leaves out zeros)
        m.delivery.record(150_000).unwrap();
        let rows: Vec<Row> = [(4, 2), (8, 4)]
            .iter()
            .flat_map(|&(n, g)| ["bare", "gyroswarm"].map(|t| row(t, n, g, 500.0, &m)))
            .collect();
        std::fs::write(d.path().join("latency.json"), serde_json::to_string(&rows).unwrap()).unwrap();
        replot(d.path()).unwrap();
        assert!(d.path().join("scaling-P2.svg").is_file());
        assert!(!d.path().join("scaling-G2.svg").exists() && !d.path().join("scaling-G4.svg").exists());
        let svg = std::fs::read_to_string(d.path().join("scaling-P2.svg")).unwrap();
        assert!(
            svg.contains("gyroswarm") && svg.contains("state delivery p99"),
            "{}",
            &svg[..svg.len().min(400)]
        );
    }

    #[test]
    fn without_skipped_periods_the_lost_ratio_is_the_missed_ratio() {
        // 8 ticks of 1 robot, 2 missed: both 2/8
        let m = measured(1, &[0, 1, 0, 0, 1, 0, 0, 0], 0);
        let r = row("bare", 1, 1, 500.0, &m);
        assert_eq!((r.missed_ratio, r.lost_period_ratio), (0.25, 0.25));
    }

    #[test]
    fn the_law_is_laid_on_bare_futex_of_the_same_configuration() {
        // 16 × 1 on 2 CPUs: gyroswarm 110 µs with a law of 1 µs a robot,
        // bare-futex 100 µs, bare 200 µs: 100 + 16 · 1 / 2 = 108 µs, 1.02
        // of it, 0.54 of bare (the histograms' values to 3 digits)
        let with = |t: &str, p50_ns: u64, compute_ns: &[u64]| {
            let mut m = measured(16, &[0], 0);
            m.hist.reset();
            m.hist.record(p50_ns).unwrap();
            for &c in compute_ns {
                m.compute.record(c).unwrap();
            }
            row(t, 16, 1, 1000.0, &m)
        };
        let g = with("gyroswarm", 110_000, &[900, 1_000, 1_100]);
        assert!(
            (g.robot_compute_p50_us - 1.0).abs() < 1e-3,
            "{}",
            g.robot_compute_p50_us
        );
        let futex = with("bare-futex", 100_000, &[]);
        assert_eq!(futex.robot_compute_p50_us, 0.0, "no law, no compute");
        let bare = with("bare", 200_000, &[]);
        let md = law_floor_markdown(&[g.clone(), bare.clone(), futex.clone()], 2);
        assert!(md.contains("## The law on top of the wake-ups"), "{md}");
        let line = md
            .lines()
            .find(|l| l.starts_with("| 16 | 1 | 16 | gyroswarm |"))
            .expect("gyroswarm's row");
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        // p50, bare-futex p50, compute, N × compute / CPUs, the sum, p50 / sum, sum / bare
        assert_eq!(
            &cells[5..12],
            ["110.0", "100.0", "1.00", "8.0", "108.0", "1.02", "0.54"],
            "{line}"
        );
        // the transports without the law have no row
        assert_eq!(md.lines().filter(|l| l.starts_with("| 16 |")).count(), 1, "{md}");
        // without bare-futex beside it there is nothing to lay the law on,
        // nor with one of the same N and G at another rate
        let mut slower = futex.clone();
        slower.rate_hz = 500.0;
        assert_eq!(law_floor_markdown(&[g.clone(), bare.clone(), slower], 2), "");
        assert_eq!(law_floor_markdown(&[g, bare], 2), "");
    }
}
