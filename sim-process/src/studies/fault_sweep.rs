//! Process faults (kill, stall, restart) as the launcher injects them, and
//! the fault sweep (`sim-process faults`, docs/model.md#run-files).

use crate::config::scenario::Scenario;
use crate::observe::summary::RunSummary;
use crate::studies::montecarlo::stats;
use rayon::prelude::*;
use robot_process::controller::faults::FaultRates;
use serde::Serialize;

/// One setting of the fault sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultSetting {
    /// `none`, `drop_state`, `delay_state` or `drop_commands`.
    pub kind: &'static str,
    /// The fault's value (a probability, or ticks).
    pub value: f64,
    /// Delay compensation on.
    pub delay_compensation: bool,
}

impl FaultSetting {
    /// E.g. `drop_state=0.3 comp=on`.
    pub fn name(&self) -> String {
        let comp = if self.delay_compensation { "on" } else { "off" };
        match self.kind {
            "none" => format!("none comp={comp}"),
            k => format!("{k}={} comp={comp}", self.value),
        }
    }

    /// `scn` with this setting's faults (and no others).
    pub fn apply(&self, scn: &Scenario) -> Scenario {
        let mut s = scn.clone();
        let keep_age = s.faults.max_state_age;
        s.faults = FaultRates {
            delay_compensation: self.delay_compensation,
            max_state_age: keep_age,
            ..FaultRates::default()
        };
        match self.kind {
            "drop_state" => s.faults.drop_state = self.value,
            "delay_state" => {
                s.faults.delay_state = self.value as u32;
                // a delayed sample must stay usable
                s.faults.max_state_age = keep_age.max(s.faults.delay_state);
            }
            "drop_commands" => s.faults.drop_commands = self.value,
            _ => {}
        }
        s
    }
}

/// The sweep's settings (docs/model.md#run-files): state drop 0/10/30/50 %, state delay 0/1/3/10
/// ticks, command drop 10/30/50 % — and harsher ones (90 and 99 % drops,
/// 30 and 100 ticks of delay) to find where the law stops coping, each with
/// delay compensation off and on.
pub fn sweep_settings() -> Vec<FaultSetting> {
    let mut out = Vec::new();
    for comp in [false, true] {
        let mut push = |kind, value| {
            out.push(FaultSetting {
                kind,
                value,
                delay_compensation: comp,
            })
        };
        push("none", 0.0);
        for p in [0.1, 0.3, 0.5, 0.9, 0.99] {
            push("drop_state", p);
        }
        for d in [1.0, 3.0, 10.0, 30.0, 100.0] {
            push("delay_state", d);
        }
        for p in [0.1, 0.3, 0.5, 0.9, 0.99] {
            push("drop_commands", p);
        }
    }
    out
}

/// One row of `faults.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultRow {
    /// The setting, e.g. `delay_state=3 comp=on`.
    pub setting: String,
    /// Its fault, value and compensation.
    #[serde(flatten)]
    pub which: FaultSetting,
    /// Runs.
    pub runs: usize,
    /// Runs with at least one collision.
    pub collision_runs: usize,
    /// Runs in which the exact λ₂ fell below ε (connectivity maintenance on).
    pub connectivity_lost_runs: usize,
    /// Runs that reached rendezvous.
    pub converged_runs: usize,
    /// Least clearance over all runs, m.
    pub min_distance_m: Option<f64>,
    /// Mean of the runs' δ.
    pub distortion_mean: Option<f64>,
    /// Median of the runs' δ.
    pub distortion_median: Option<f64>,
    /// Robot-ticks that got the miss policy instead of the robot's own
    /// command (dropped, rejected, no usable state, or late), over all runs.
    pub missed_ratio: f64,
    /// Median convergence time of the converged runs, s.
    pub median_convergence_time_s: Option<f64>,
}

/// Aggregates one setting's runs.
pub fn row(which: &FaultSetting, runs: &[&RunSummary]) -> FaultRow {
    let st = stats(runs);
    // `fallback` counts every robot-tick without a valid command of its own,
    // late ones included (a late robot's command is never applied): adding
    // `deadline.missed` would count those twice
    let fallback: u64 = runs.iter().map(|r| r.faults.fallback).sum();
    let robot_ticks: u64 = runs.iter().map(|r| r.ticks * r.robots as u64).sum();
    FaultRow {
        setting: which.name(),
        which: which.clone(),
        runs: runs.len(),
        collision_runs: st.collision_runs,
        connectivity_lost_runs: st.connectivity_lost_runs,
        converged_runs: st.converged_runs,
        min_distance_m: st.min_distance_m,
        distortion_mean: st.distortion_mean,
        distortion_median: st.distortion_median,
        missed_ratio: fallback as f64 / robot_ticks.max(1) as f64,
        median_convergence_time_s: st.median_convergence_time_s,
    }
}

/// Runs every setting `runs` times (seeds `scn.seed + r`: the same worlds
/// for every setting) with `run_one`, on all cores when `parallel`.
pub fn sweep<E: Send>(
    scn: &Scenario,
    runs: usize,
    parallel: bool,
    run_one: &(dyn Fn(&Scenario, u64) -> Result<RunSummary, E> + Sync),
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<FaultRow>, E> {
    let settings = sweep_settings();
    let jobs: Vec<(usize, u64)> = (0..settings.len())
        .flat_map(|k| (0..runs as u64).map(move |r| (k, r)))
        .collect();
    let one = |&(k, r): &(usize, u64)| {
        let s = settings[k].apply(scn);
        let out = run_one(&s, scn.seed.wrapping_add(r)).map(|sum| (k, sum));
        progress();
        out
    };
    let results: Result<Vec<(usize, RunSummary)>, E> = if parallel {
        jobs.par_iter().map(one).collect()
    } else {
        jobs.iter().map(one).collect()
    };
    let results = results?;
    Ok(settings
        .iter()
        .enumerate()
        .map(|(k, w)| {
            let mine: Vec<&RunSummary> = results.iter().filter(|r| r.0 == k).map(|r| &r.1).collect();
            row(w, &mine)
        })
        .collect())
}

fn cell(v: Option<f64>, digits: usize) -> String {
    v.map(|x| format!("{x:.digits$}")).unwrap_or_else(|| "–".to_string())
}

/// `faults.md`.
pub fn faults_md(scn: &Scenario, rows: &[FaultRow], controllers: &str) -> String {
    let mut s = format!(
        "# Fault sweep — scenario `{}`, law `{}`, λ₂ {}, {} runs per setting ({controllers}, miss policy `{}`)\n\n",
        scn.name,
        scn.law().name(),
        scn.law.lambda2.name(),
        rows.first().map_or(0, |r| r.runs),
        scn.runtime.miss_policy
    );
    s.push_str("| setting | compensation | collision runs | connectivity lost | converged | min distance (m) | δ mean | δ median | missed ratio | median convergence (s) |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        let what = match r.which.kind {
            "none" => "no fault".to_string(),
            "drop_state" => format!("state drop {:.0} %", r.which.value * 100.0),
            "delay_state" => format!("state delay {} ticks", r.which.value),
            "drop_commands" => format!("command drop {:.0} %", r.which.value * 100.0),
            k => k.to_string(),
        };
        s.push_str(&format!(
            "| {what} | {} | {} | {} | {}/{} | {} | {} | {} | {:.3} | {} |\n",
            if r.which.delay_compensation { "on" } else { "off" },
            r.collision_runs,
            r.connectivity_lost_runs,
            r.converged_runs,
            r.runs,
            cell(r.min_distance_m, 4),
            cell(r.distortion_mean, 4),
            cell(r.distortion_median, 4),
            r.missed_ratio,
            cell(r.median_convergence_time_s, 1),
        ));
    }
    s.push_str(
        "\nmissed ratio: robot-ticks that got the sim's miss policy instead of the robot's own command. \
         Connectivity lost: runs in which the exact λ₂ fell below ε. \
         Distances are surface to surface; a negative one is a contact.\n",
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::Simulation;
    use crate::observe::latency::{DeadlineReport, Histograms, IpcReport};
    use crate::observe::NoSink;
    use crate::sources::InProc;
    use crate::sources::{CommandSource, ControlInput, RunError};
    use gyroswarm_law::Command;

    /// The in-process law, but robot 1's commands of ticks 0..10 come in
    /// after the deadline: as `IpcSource` does with a late command, the
    /// robot gets no command (`got` stays false) and the deadline report
    /// counts a miss.
    struct LateSource {
        law: InProc,
        missed: u64,
    }

    impl CommandSource for LateSource {
        fn commands(&mut self, input: &ControlInput, out: &mut [Command], got: &mut [bool]) -> Result<(), RunError> {
            self.law.commands(input, out, got)?;
            if input.tick < 10 {
                got[1] = false;
                self.missed += 1;
            }
            Ok(())
        }

        fn finish(&mut self) -> Option<IpcReport> {
            Some(IpcReport {
                clock: "realtime".into(),
                processes: 4,
                deadline: DeadlineReport {
                    period_us: 10_000.0,
                    deadline_us: 5_000.0,
                    missed: self.missed,
                    missed_ratio: self.missed as f64 / 100.0,
                    skipped_periods: 0,
                    pacer_spin_us: 0.0,
                    late_commands: self.missed,
                },
                histograms: Histograms::default(),
                robots_lost: 0,
                robots_restarted: 0,
                unauthenticated: 0,
                rejoin_ms_max: None,
                tag_samples_helped: None,
            })
        }
    }

    #[test]
    fn a_late_command_counts_once_in_the_missed_ratio() {
        let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/paper.toml"));
        let mut scn = crate::config::scenario::load(path, &[]).unwrap();
        scn.ticks = Some(25);
        assert_eq!(scn.robots, 4);
        let mut sim = Simulation::new(&scn, scn.seed).unwrap();
        let law = InProc::new(&scn, scn.seed, sim.obstacles(), sim.goals(), false);
        sim.set_source(Box::new(LateSource { law, missed: 0 }));
        let run = sim.run(&mut NoSink);
        // 4 robots × 25 ticks; 10 late commands, each got the miss policy
        assert_eq!(run.ticks * run.robots as u64, 100);
        assert_eq!(run.faults.fallback, 10);
        assert_eq!(run.deadline.map(|d| d.missed), Some(10));
        let setting = FaultSetting {
            kind: "none",
            value: 0.0,
            delay_compensation: false,
        };
        let r = row(&setting, &[&run, &run]);
        // 20 of 200 robot-ticks went without their own command
        assert_eq!(r.missed_ratio, 0.1, "{r:?}");
    }
}
