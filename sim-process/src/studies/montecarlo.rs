//! Monte-Carlo studies (Table 1) and sweeps over a scenario key.

use crate::config::scenario::Scenario;
use crate::config::Law;
use crate::engine::Simulation;
use crate::observe::metrics::Moments;
use crate::observe::summary::RunSummary;
use crate::observe::NoSink;
use crate::world::WorldError;
use rayon::prelude::*;
use serde::Serialize;

/// The paper's Table 1: (strategy, δ mean, δ std).
pub const PAPER_TABLE1: [(&str, f64, f64); 2] = [("gyroscopic", 1.0851, 0.1020), ("apf", 1.3650, 0.4184)];

/// One strategy's row of the study.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StrategyStats {
    /// Runs done.
    pub runs: usize,
    /// Mean over runs of each run's δ (runs without a δ are left out).
    pub distortion_mean: Option<f64>,
    /// Sample standard deviation over runs of each run's δ.
    pub distortion_std: Option<f64>,
    /// Median over runs of each run's δ (robust to the odd near-collision).
    pub distortion_median: Option<f64>,
    /// Runs that reached rendezvous.
    pub converged_runs: usize,
    /// Runs that also settled.
    pub settled_runs: usize,
    /// Runs with at least one collision.
    pub collision_runs: usize,
    /// Least clearance (robot–obstacle or robot–robot) over all runs, m.
    pub min_distance_m: Option<f64>,
    /// Runs in which the exact λ₂ fell below ε (or reached 0), with
    /// connectivity maintenance.
    pub connectivity_lost_runs: usize,
    /// Median over runs of each run's 95th-percentile estimator error
    /// (relative, ticks with λ₂ < κ; `lambda2 = estimated` only).
    pub lambda2_error_p95: Option<f64>,
    /// Largest estimator error over all runs (relative, λ₂ < κ).
    pub lambda2_error_max: Option<f64>,
    /// Least robot–obstacle clearance over all runs, m.
    pub min_robot_obstacle_m: Option<f64>,
    /// Least robot–robot clearance over all runs, m.
    pub min_robot_robot_m: Option<f64>,
    /// Median convergence time of the converged runs, s.
    pub median_convergence_time_s: Option<f64>,
    /// Commands, over all runs, for which ORCA or the CBF took its fallback.
    pub law_fallbacks: u64,
    /// Runs with at least one such command.
    pub fallback_runs: usize,
    /// Median over runs of each run's mean time of one robot's law (with its
    /// neighbourhood lookup), µs, timed where the law ran. The machine's,
    /// not the law's: it varies from one invocation to the next.
    pub us_per_robot_tick: Option<f64>,
}

/// `montecarlo.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Study {
    /// Scenario name.
    pub scenario: String,
    /// Runs per strategy.
    pub runs: usize,
    /// Seed of run 0 (run r uses seed + r).
    pub seed: u64,
    /// Strategy name → its row, in the order asked for.
    #[serde(serialize_with = "in_order")]
    pub strategies: Vec<(String, StrategyStats)>,
    /// Every run's summary.
    pub per_run: Vec<RunSummary>,
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

fn min_of(v: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    v.flatten().reduce(f64::min)
}

/// Aggregates one strategy's runs.
pub fn stats(runs: &[&RunSummary]) -> StrategyStats {
    let d: Vec<f64> = runs.iter().filter_map(|r| r.distortion.mean).collect();
    let m: Moments = d.iter().copied().collect();
    StrategyStats {
        runs: runs.len(),
        distortion_mean: m.mean(),
        // sample standard deviation; 0 for a single run
        distortion_std: m.mean().map(|_| m.sample_std().unwrap_or(0.0)),
        distortion_median: median(d.clone()),
        converged_runs: runs.iter().filter(|r| r.converged).count(),
        settled_runs: runs.iter().filter(|r| r.settled).count(),
        collision_runs: runs.iter().filter(|r| r.collisions > 0).count(),
        min_distance_m: min_of(runs.iter().map(|r| r.min_distance_m())),
        connectivity_lost_runs: runs
            .iter()
            .filter(|r| r.lambda2.is_some_and(|l| l.connectivity_lost))
            .count(),
        lambda2_error_p95: median(runs.iter().filter_map(|r| r.lambda2?.error?.p95).collect()),
        lambda2_error_max: runs.iter().filter_map(|r| Some(r.lambda2?.error?.max)).reduce(f64::max),
        min_robot_obstacle_m: min_of(runs.iter().map(|r| r.min_robot_obstacle_distance_m)),
        min_robot_robot_m: min_of(runs.iter().map(|r| r.min_robot_robot_distance_m)),
        median_convergence_time_s: median(runs.iter().filter_map(|r| r.convergence_time_s).collect()),
        law_fallbacks: runs.iter().map(|r| r.law_fallbacks).sum(),
        fallback_runs: runs.iter().filter(|r| r.law_fallbacks > 0).count(),
        us_per_robot_tick: median(runs.iter().filter_map(|r| r.law_ns_per_robot_tick).collect()).map(|ns| ns / 1e3),
    }
}

/// Runs `runs` seeded runs of each strategy (seeds `scn.seed + r`, the same
/// worlds for every strategy) on all cores; `progress` is called after
/// each run.
pub fn study(
    scn: &Scenario,
    strategies: &[Law],
    runs: usize,
    progress: &(dyn Fn() + Sync),
) -> Result<Study, WorldError> {
    let jobs: Vec<(Law, u64)> = strategies
        .iter()
        .flat_map(|&a| (0..runs as u64).map(move |r| (a, r)))
        .collect();
    let results: Result<Vec<RunSummary>, WorldError> = jobs
        .par_iter()
        .map(|&(a, r)| {
            let mut s = scn.clone();
            s.set_law(a);
            let seed = scn.seed.wrapping_add(r);
            let mut sim = Simulation::new(&s, seed)?;
            sim.time_law();
            let summary = sim.run(&mut NoSink);
            progress();
            Ok(summary)
        })
        .collect();
    let per_run = results?;
    // rows in the order asked for (a BTreeMap would sort them by name)
    let mut strategies_out = Vec::new();
    for &a in strategies {
        let rows: Vec<&RunSummary> = per_run.iter().filter(|r| r.avoidance == a.name()).collect();
        strategies_out.push((a.name().to_string(), stats(&rows)));
    }
    Ok(Study {
        scenario: scn.name.clone(),
        runs,
        seed: scn.seed,
        strategies: strategies_out,
        per_run,
    })
}

fn fmt(v: Option<f64>, digits: usize) -> String {
    v.map(|x| format!("{x:.digits$}")).unwrap_or_else(|| "–".to_string())
}

/// A clearance, m: fixed digits, or where it is nonzero but rounds to zero
/// (a contact of 1e-7 m), in scientific notation so that its sign and size
/// show.
fn fmt_dist(v: Option<f64>, digits: usize) -> String {
    match v {
        Some(x) if x != 0.0 && x.abs() < 0.5 * 10f64.powi(-(digits as i32)) => format!("{x:.1e}"),
        _ => fmt(v, digits),
    }
}

/// `table.md`: Table 1 with both laws beside the paper's rows.
pub fn table_md(study: &Study) -> String {
    let mut s = format!(
        "# Table 1 — distortion over {} runs (scenario `{}`, seeds {}..{})\n\n",
        study.runs,
        study.scenario,
        study.seed,
        study.seed + study.runs as u64 - 1
    );
    s.push_str(
        "| strategy | δ mean | δ std | δ median | paper δ mean | paper δ std | converged | settled | collision runs | connectivity lost | λ̂₂ error p95 | min robot–obstacle (m) | min robot–robot (m) | median convergence (s) | fallback runs | µs per robot per tick |\n",
    );
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for (name, st) in &study.strategies {
        let paper = PAPER_TABLE1.iter().find(|p| p.0 == name);
        s.push_str(&format!(
            "| {name} | {} | {} | {} | {} | {} | {}/{} | {}/{} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            fmt(st.distortion_mean, 4),
            fmt(st.distortion_std, 4),
            fmt(st.distortion_median, 4),
            paper.map(|p| format!("{:.4}", p.1)).unwrap_or_else(|| "–".into()),
            paper.map(|p| format!("{:.4}", p.2)).unwrap_or_else(|| "–".into()),
            st.converged_runs,
            st.runs,
            st.settled_runs,
            st.runs,
            st.collision_runs,
            st.connectivity_lost_runs,
            fmt(st.lambda2_error_p95, 4),
            fmt_dist(st.min_robot_obstacle_m, 4),
            fmt_dist(st.min_robot_robot_m, 4),
            fmt(st.median_convergence_time_s, 1),
            st.fallback_runs,
            fmt(st.us_per_robot_tick, 3),
        ));
    }
    s.push_str(
        "\nδ: each run's mean of ‖u_d + u_o‖/‖u_d‖ over robots and ticks until rendezvous (or the end), \
         then mean and sample standard deviation over runs. Distances are surface to surface \
         (a collision is a clearance below 0). Fallback runs: runs in which ORCA or the CBF met a tick with \
         no input satisfying every constraint. Connectivity lost: runs in which the exact λ₂ fell below ε. \
         λ̂₂ error p95: with `lambda2 = estimated`, the median over runs of each run's 95th percentile \
         of the worst robot's |λ̂₂ − λ₂|/λ₂ (ticks with λ₂ < κ). µs per robot per tick: median over runs of the law's time \
         with its neighbourhood lookup, timed where it ran (this machine's, and not reproducible bit for bit).\n",
    );
    s
}

/// One value of a sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepEntry {
    /// The swept key.
    pub key: String,
    /// Its value.
    pub value: f64,
    /// Strategy name → its row, in the order asked for.
    #[serde(serialize_with = "in_order")]
    pub strategies: Vec<(String, StrategyStats)>,
}

/// A list of (name, row) as a JSON object keyed by name, in list order.
fn in_order<S: serde::Serializer>(rows: &[(String, StrategyStats)], s: S) -> Result<S::Ok, S::Error> {
    use serde::ser::SerializeMap;
    let mut m = s.serialize_map(Some(rows.len()))?;
    for (k, v) in rows {
        m.serialize_entry(k, v)?;
    }
    m.end()
}

/// `sweep.md`.
pub fn sweep_md(entries: &[SweepEntry], runs: usize) -> String {
    let mut s = format!("# Sweep ({runs} runs per strategy and value, the same worlds for every strategy)\n\n");
    s.push_str(
        "| key | value | strategy | δ mean | δ std | δ median | converged | settled | collision runs | min distance (m) |\n",
    );
    s.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
    for e in entries {
        for (name, st) in &e.strategies {
            s.push_str(&format!(
                "| {} | {} | {name} | {} | {} | {} | {}/{} | {}/{} | {} | {} |\n",
                e.key,
                e.value,
                fmt(st.distortion_mean, 3),
                fmt(st.distortion_std, 3),
                fmt(st.distortion_median, 3),
                st.converged_runs,
                st.runs,
                st.settled_runs,
                st.runs,
                st.collision_runs,
                fmt_dist(st.min_distance_m, 3),
            ));
        }
    }
    s
}
