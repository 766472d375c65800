//! The command line of SPEC §3. Exit codes: 0 success, 2 bad input (one
//! line naming the file, key and reason), 1 a run that failed.

use crate::engine::{Simulation, Sink, TickView};
use crate::montecarlo::{study, sweep_md, table_md, SweepEntry};
use crate::plots::{figures, xy_panels, Curve, RunPlot};
use crate::scenario::{load, Controllers, Scenario};
use crate::series::Series;
use crate::summary::RunSummary;
use crate::trace::TraceWriter;
use anyhow::{anyhow, Context};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use robot_process::Avoidance;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// gyroswarm physics process and launcher.
#[derive(Debug, Parser)]
#[command(name = "sim-process", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// One run: summary.json, plots, optionally trace.csv.
    Run(RunArgs),
    /// K seeded runs per strategy: montecarlo.json, table.md, figures.
    Montecarlo(McArgs),
    /// Validate only and print the resolved scenario.
    Check(CommonArgs),
}

#[derive(Debug, Args)]
struct CommonArgs {
    /// Scenario file (TOML).
    scenario: PathBuf,
    /// Number of robots N.
    #[arg(long)]
    robots: Option<u64>,
    /// Number of random point obstacles.
    #[arg(long)]
    obstacles: Option<u64>,
    /// RNG seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Simulated time to run, s.
    #[arg(long)]
    duration: Option<f64>,
    /// Run exactly T control ticks (overrides --duration).
    #[arg(long)]
    ticks: Option<u64>,
}

#[derive(Debug, Args)]
struct RunArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// Collision-avoidance law: gyroscopic | apf | none.
    #[arg(long)]
    avoidance: Option<String>,
    /// Where the law runs: inproc | ipc (ipc is not built yet).
    #[arg(long, default_value = "inproc")]
    controllers: String,
    /// Output folder (default runs/<timestamp>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also write trace.csv.
    #[arg(long)]
    trace: bool,
    /// Exit 1 at the first collision.
    #[arg(long)]
    fail_on_collision: bool,
}

#[derive(Debug, Args)]
struct McArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// Runs per strategy.
    #[arg(long, default_value_t = 100)]
    runs: usize,
    /// Comma list of laws.
    #[arg(long, default_value = "gyroscopic,apf")]
    avoidance: String,
    /// Repeat the study for each value of a numeric scenario key:
    /// KEY=V1,V2,… (may be given more than once).
    #[arg(long)]
    sweep: Vec<String>,
    /// Output folder (default runs/<timestamp>).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// A failure and the exit code it maps to.
enum Failure {
    BadInput(anyhow::Error),
    Failed(anyhow::Error),
}

impl<E: Into<anyhow::Error>> From<E> for Failure {
    fn from(e: E) -> Self {
        Failure::Failed(e.into())
    }
}

fn bad(e: impl Into<anyhow::Error>) -> Failure {
    Failure::BadInput(e.into())
}

/// Entry point of the binary.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    match dispatch(cli) {
        Ok(code) => code,
        Err(Failure::BadInput(e)) => {
            eprintln!("sim-process: error: {}", one_line(&e));
            ExitCode::from(2)
        }
        Err(Failure::Failed(e)) => {
            eprintln!("sim-process: error: {}", one_line(&e));
            ExitCode::from(1)
        }
    }
}

fn one_line(e: &anyhow::Error) -> String {
    format!("{e:#}").replace('\n', " ")
}

fn dispatch(cli: Cli) -> Result<ExitCode, Failure> {
    match cli.command {
        Command::Check(c) => {
            let scn = resolve(&c, &[])?;
            print!("{}", scn.to_toml());
            Ok(ExitCode::SUCCESS)
        }
        Command::Run(r) => run(r),
        Command::Montecarlo(m) => montecarlo(m),
    }
}

/// Loads the scenario with the command line's overrides and `extra` sets.
fn resolve(c: &CommonArgs, extra: &[(String, f64)]) -> Result<Scenario, Failure> {
    let mut sets: Vec<(String, f64)> = Vec::new();
    if let Some(v) = c.robots {
        sets.push(("robots".into(), v as f64));
    }
    if let Some(v) = c.obstacles {
        sets.push(("obstacles".into(), v as f64));
    }
    if let Some(v) = c.seed {
        if v > (1u64 << 53) {
            return Err(bad(anyhow!("--seed: at most 2^53 (got {v})")));
        }
        sets.push(("seed".into(), v as f64));
    }
    if let Some(v) = c.duration {
        sets.push(("duration".into(), v));
    }
    sets.extend_from_slice(extra);
    let mut scn = load(&c.scenario, &sets).map_err(bad)?;
    if let Some(t) = c.ticks {
        scn.ticks = Some(t);
    }
    scn.validate()
        .map_err(|e| bad(anyhow!("{}: command line: {e}", c.scenario.display())))?;
    Ok(scn)
}

fn parse_avoidance(s: &str) -> Result<Avoidance, Failure> {
    Avoidance::from_name(s.trim()).ok_or_else(|| {
        bad(anyhow!(
            "--avoidance: unknown law `{s}` (expected gyroscopic, apf or none)"
        ))
    })
}

fn out_dir(out: Option<PathBuf>) -> Result<PathBuf, Failure> {
    let dir = out.unwrap_or_else(|| {
        let stamp = humantime::format_rfc3339_seconds(std::time::SystemTime::now())
            .to_string()
            .replace(':', "-");
        PathBuf::from("runs").join(stamp)
    });
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create output folder {}", dir.display()))?;
    Ok(dir)
}

fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<(), Failure> {
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text + "\n").with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    let style = ProgressStyle::with_template("{msg} [{elapsed_precise}] {wide_bar} {pos}/{len} (eta {eta})")
        .unwrap_or_else(|_| ProgressStyle::default_bar());
    pb.set_style(style);
    pb.set_message(what.to_string());
    pb
}

/// Two sinks at once.
struct Both<'a>(&'a mut dyn Sink, &'a mut dyn Sink);

impl Sink for Both<'_> {
    fn tick(&mut self, v: &TickView) {
        self.0.tick(v);
        self.1.tick(v);
    }
}

struct NoTrace;
impl Sink for NoTrace {
    fn tick(&mut self, _v: &TickView) {}
}

/// Runs `scn` with `seed`, recording the plot series; `trace` gets every tick.
pub fn run_recorded(
    scn: &Scenario,
    seed: u64,
    trace: &mut dyn Sink,
    fail_on_collision: bool,
    progress: Option<&ProgressBar>,
) -> Result<(RunSummary, Series, Vec<shared_types::Obstacle>), crate::world::WorldError> {
    let mut sim = Simulation::new(scn, seed)?;
    sim.set_fail_on_collision(fail_on_collision);
    let ticks = scn.total_ticks();
    let mut series = Series::new((ticks / 500).max(1));
    let every = (ticks / 100).max(1);
    let mut k = 0u64;
    while sim.step(&mut Both(&mut series, trace)) {
        k += 1;
        if let Some(pb) = progress {
            if k.is_multiple_of(every) {
                pb.set_position(k);
            }
        }
    }
    for (p, s) in series.paths.iter_mut().zip(sim.states()) {
        p.push(s.x);
    }
    let obstacles = sim.obstacles().to_vec();
    Ok((sim.finish(), series, obstacles))
}

fn run(r: RunArgs) -> Result<ExitCode, Failure> {
    let mut scn = resolve(&r.common, &[])?;
    if let Some(a) = &r.avoidance {
        scn.avoidance = parse_avoidance(a)?;
    }
    scn.controllers = match r.controllers.as_str() {
        "inproc" => Controllers::Inproc,
        "ipc" => {
            return Err(bad(anyhow!(
                "--controllers ipc: the multi-process runtime is not built yet; use --controllers inproc"
            )))
        }
        other => {
            return Err(bad(anyhow!(
                "--controllers: unknown value `{other}` (expected inproc or ipc)"
            )))
        }
    };
    let dir = out_dir(r.out)?;
    let pb = bar(scn.total_ticks(), "run");
    let (summary, series, obstacles) = if r.trace {
        let path = dir.join("trace.csv");
        let file = std::fs::File::create(&path).with_context(|| format!("cannot create {}", path.display()))?;
        let mut tw = TraceWriter::new(std::io::BufWriter::new(file))?;
        let out = run_recorded(&scn, scn.seed, &mut tw, r.fail_on_collision, Some(&pb)).map_err(bad)?;
        tw.finish()
            .with_context(|| format!("cannot write {}", path.display()))?;
        out
    } else {
        run_recorded(&scn, scn.seed, &mut NoTrace, r.fail_on_collision, Some(&pb)).map_err(bad)?
    };
    pb.finish_and_clear();
    write_json(&dir.join("summary.json"), &summary)?;
    figures(
        &dir,
        &obstacles,
        &[RunPlot {
            label: scn.avoidance.name(),
            series: &series,
        }],
    )?;
    print_summary(&summary, &dir);
    if summary.stopped_on_collision {
        return Err(Failure::Failed(anyhow!(
            "collision at t = {:.3} s (--fail-on-collision)",
            summary.sim_time_s
        )));
    }
    Ok(ExitCode::SUCCESS)
}

fn opt(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.4}")).unwrap_or_else(|| "–".into())
}

fn print_summary(s: &RunSummary, dir: &Path) {
    println!(
        "{} / {} / {} robots / {} obstacles / {} ticks ({:.1} s)",
        s.scenario, s.avoidance, s.robots, s.obstacles, s.ticks, s.sim_time_s
    );
    println!(
        "  converged: {} (at {} s)   settled: {}   final max speed: {:.4} m/s",
        s.converged,
        opt(s.convergence_time_s),
        s.settled,
        s.final_max_speed_m_s
    );
    println!(
        "  distortion δ: {} ± {}   collisions: {}   min distance robot–obstacle {} m, robot–robot {} m",
        opt(s.distortion.mean),
        opt(s.distortion.std),
        s.collisions,
        opt(s.min_robot_obstacle_distance_m),
        opt(s.min_robot_robot_distance_m)
    );
    println!("  wrote {}", dir.display());
}

fn parse_sweep(s: &str) -> Result<(String, Vec<f64>), Failure> {
    let (k, vs) = s
        .split_once('=')
        .ok_or_else(|| bad(anyhow!("--sweep `{s}`: expected KEY=V1,V2,…")))?;
    let values: Result<Vec<f64>, _> = vs.split(',').map(|v| v.trim().parse::<f64>()).collect();
    let values = values.map_err(|e| bad(anyhow!("--sweep `{s}`: {e}")))?;
    if k.trim().is_empty() || values.is_empty() {
        return Err(bad(anyhow!("--sweep `{s}`: expected KEY=V1,V2,…")));
    }
    Ok((k.trim().to_string(), values))
}

fn montecarlo(m: McArgs) -> Result<ExitCode, Failure> {
    if m.runs == 0 {
        return Err(bad(anyhow!("--runs: must be at least 1")));
    }
    let strategies: Vec<Avoidance> = m.avoidance.split(',').map(parse_avoidance).collect::<Result<_, _>>()?;
    let sweeps: Vec<(String, Vec<f64>)> = m.sweep.iter().map(|s| parse_sweep(s)).collect::<Result<_, _>>()?;
    let scn = resolve(&m.common, &[])?;
    for (k, vs) in &sweeps {
        for v in vs {
            resolve(&m.common, &[(k.clone(), *v)])?;
        }
    }
    let dir = out_dir(m.out)?;
    let total = (strategies.len() * m.runs) as u64 * (1 + sweeps.iter().map(|s| s.1.len() as u64).sum::<u64>());
    let pb = bar(total, "montecarlo");
    let tick = || pb.inc(1);
    let started = std::time::Instant::now();
    let main_study = study(&scn, &strategies, m.runs, &tick).map_err(bad)?;
    let elapsed = started.elapsed();
    write_json(&dir.join("montecarlo.json"), &main_study)?;
    let table = table_md(&main_study);
    std::fs::write(dir.join("table.md"), &table).with_context(|| format!("cannot write {}", dir.display()))?;
    let mut entries = Vec::new();
    for (k, vs) in &sweeps {
        for v in vs {
            let s = resolve(&m.common, &[(k.clone(), *v)])?;
            let st = study(&s, &strategies, m.runs, &tick).map_err(bad)?;
            entries.push(SweepEntry {
                key: k.clone(),
                value: *v,
                strategies: st.strategies,
            });
        }
    }
    pb.finish_and_clear();
    if !sweeps.is_empty() {
        write_json(&dir.join("sweep.json"), &entries)?;
        std::fs::write(dir.join("sweep.md"), sweep_md(&entries, m.runs))
            .with_context(|| format!("cannot write {}", dir.display()))?;
        for (k, _) in &sweeps {
            sweep_plot(&dir.join(format!("sweep-{k}.svg")), k, &entries, &strategies)?;
        }
    }
    // Figures 1–5 from run 0's seed, both laws in the same world.
    let fig_dir = dir.join("figures");
    std::fs::create_dir_all(&fig_dir).with_context(|| format!("cannot create {}", fig_dir.display()))?;
    let mut recorded = Vec::new();
    let mut obstacles = Vec::new();
    for &a in &strategies {
        let mut s = scn.clone();
        s.avoidance = a;
        let (_, series, obs) = run_recorded(&s, s.seed, &mut NoTrace, false, None).map_err(bad)?;
        obstacles = obs;
        recorded.push((a, series));
    }
    let plots: Vec<RunPlot> = recorded
        .iter()
        .map(|(a, s)| RunPlot {
            label: a.name(),
            series: s,
        })
        .collect();
    figures(&fig_dir, &obstacles, &plots)?;
    print!("{table}");
    println!(
        "{} runs in {:.1} s on {} threads; wrote {}",
        main_study.per_run.len(),
        elapsed.as_secs_f64(),
        rayon::current_num_threads(),
        dir.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn sweep_plot(path: &Path, key: &str, entries: &[SweepEntry], strategies: &[Avoidance]) -> Result<(), Failure> {
    let mine: Vec<&SweepEntry> = entries.iter().filter(|e| e.key == key).collect();
    let curves = |f: fn(&crate::montecarlo::StrategyStats) -> Option<f64>| -> Vec<Curve> {
        strategies
            .iter()
            .map(|a| Curve {
                label: a.name(),
                points: mine
                    .iter()
                    .filter_map(|e| e.strategies.get(a.name()).and_then(f).map(|y| (e.value, y)))
                    .collect(),
            })
            .collect()
    };
    xy_panels(
        path,
        &format!("Sweep over {key}"),
        key,
        &[
            ("δ mean", curves(|s| s.distortion_mean)),
            ("δ median", curves(|s| s.distortion_median)),
            ("converged runs", curves(|s| Some(s.converged_runs as f64))),
            ("collision runs", curves(|s| Some(s.collision_runs as f64))),
            ("min distance (m)", curves(|s| s.min_distance_m)),
        ],
    )?;
    Ok(())
}
