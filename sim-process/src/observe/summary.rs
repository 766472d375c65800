//! `summary.json` of one run (docs/model.md#run-files).

use crate::config::scenario::Scenario;
use crate::observe::metrics::Metrics;
use serde::Serialize;

/// Mean and standard deviation of δ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Distortion {
    /// Mean δ over robots and ticks until convergence (or the end); null
    /// when ‖u_d‖ was never above 1e-9.
    pub mean: Option<f64>,
    /// Its standard deviation over those samples.
    pub std: Option<f64>,
    /// Number of (robot, tick) samples.
    pub samples: u64,
}

/// Total energy U^d + K over the run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Energy {
    /// At tick 0, J.
    pub initial_j: f64,
    /// At the last tick, J.
    pub final_j: f64,
    /// Sum of the tick-to-tick rises (the held law's discretization), J.
    pub rise_total_j: f64,
    /// Largest tick-to-tick rise, J.
    pub rise_max_j: f64,
}

/// λ₂ over a run with connectivity maintenance (docs/model.md#estimator).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Lambda2Report {
    /// Where the law's λ₂ came from: `exact` or `estimated`.
    pub source: &'static str,
    /// Least exact λ₂ seen.
    pub min: Option<f64>,
    /// Ticks whose exact λ₂ was solved (every tick, but in a real-time run
    /// of more than 128 robots with the estimator: those the metrics'
    /// solver had time for).
    pub sampled_ticks: u64,
    /// The exact λ₂ fell below ε at some tick (or reached 0).
    pub connectivity_lost: bool,
    /// Ticks it was below ε.
    pub below_epsilon_ticks: u64,
    /// When it first was, s.
    pub first_below_epsilon_s: Option<f64>,
    /// The estimate's error (`estimated` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<EstimateError>,
    /// The extra estimator rounds (`law.estimator_rounds` > 1).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rounds: Option<RoundsReport>,
}

/// The extra estimator rounds of a run (`law.estimator_rounds` = K > 1):
/// K − 1 message exchanges before each tick's command.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RoundsReport {
    /// K.
    pub per_tick: u32,
    /// Robot-rounds of the extra rounds (live robots).
    pub messages: u64,
    /// Of those, the messages that did not come (late, dropped, no state):
    /// the robot's message held.
    pub missed: u64,
}

/// The worst robot's relative error |λ̂₂,i − λ₂|/λ₂, over the ticks at
/// which the law used the estimate (after `law.estimator_warmup`) and
/// λ₂ < κ (above κ the estimate saturates at κ, on the safe side: those
/// ticks are counted apart).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EstimateError {
    /// Median over ticks.
    pub median: Option<f64>,
    /// 95th percentile over ticks.
    pub p95: Option<f64>,
    /// Largest.
    pub max: f64,
    /// First time every robot was within 5 %, s (null: never), warm-up
    /// included.
    pub first_within_5pct_s: Option<f64>,
    /// Ticks where the error was undefined (λ₂ = 0).
    pub undefined_ticks: u64,
    /// Ticks with λ₂ ≥ κ (the estimate at most κ).
    pub saturated_ticks: u64,
}

/// Fault counters (docs/model.md#run-files), counted by the sim.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Faults {
    /// State samples dropped.
    pub state_dropped: u64,
    /// State samples delayed.
    pub state_delayed: u64,
    /// Commands dropped.
    pub commands_dropped: u64,
    /// Commands rejected by validation.
    pub commands_rejected: u64,
    /// Robots whose process died.
    pub robots_lost: u64,
    /// Robot processes restarted.
    pub robots_restarted: u64,
    /// Commands whose tag did not verify under the key of the process
    /// serving that robot (not from the process launched for it).
    pub commands_unauthenticated: u64,
    /// Robot-ticks whose command a robot computed from a delayed state
    /// predicted forward by its age (delay compensation).
    pub commands_predicted: u64,
    /// Robot-ticks a robot answered "no input": no usable state (none yet,
    /// or older than max_state_age). They get the miss policy.
    pub robot_no_input: u64,
    /// Robot-ticks that got the miss policy (late, dropped, rejected, no
    /// usable state, lost), not the robot's own command.
    pub fallback: u64,
    /// `fallback` / (ticks × robots).
    pub fallback_ratio: f64,
    /// Longest time from starting a replacement robot process to its
    /// hello, ms (null when none was restarted).
    pub rejoin_ms_max: Option<f64>,
}

/// One run's results, SI units.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    /// Scenario name.
    pub scenario: String,
    /// Seed.
    pub seed: u64,
    /// Avoidance law.
    pub avoidance: String,
    /// Where the law ran.
    pub controllers: String,
    /// Dynamics model.
    pub dynamics: String,
    /// N.
    pub robots: usize,
    /// Static obstacles (random points, placed points and spheres).
    pub obstacles: usize,
    /// Ticks run.
    pub ticks: u64,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// Rendezvous reached (docs/model.md#convergence).
    pub converged: bool,
    /// Start of the convergence window, s.
    pub convergence_time_s: Option<f64>,
    /// Converged and every speed below `converge_speed` for the hold time.
    pub settled: bool,
    /// Start of the settling window, s.
    pub settle_time_s: Option<f64>,
    /// Largest speed at the end, m/s.
    pub final_max_speed_m_s: f64,
    /// Contacts begun (robot–obstacle + robot–robot).
    pub collisions: u64,
    /// Robot–obstacle contacts begun.
    pub collisions_robot_obstacle: u64,
    /// Robot–robot contacts begun.
    pub collisions_robot_robot: u64,
    /// Least surface-to-surface robot–obstacle distance, m.
    pub min_robot_obstacle_distance_m: Option<f64>,
    /// Least surface-to-surface robot–robot distance, m.
    pub min_robot_robot_distance_m: Option<f64>,
    /// δ of eq (79).
    pub distortion: Distortion,
    /// U^d + K.
    pub energy: Energy,
    /// Least λ₂ seen.
    pub lambda2_min: Option<f64>,
    /// λ₂ against ε, and the estimator's error (runs with connectivity
    /// maintenance).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lambda2: Option<Lambda2Report>,
    /// The run stopped at its first collision (`--fail-on-collision`).
    pub stopped_on_collision: bool,
    /// Largest ‖u‖ that reached the physics from a controller, N.
    pub max_input_n: f64,
    /// Fault counters.
    pub faults: Faults,
    /// Commands for which ORCA or the CBF found no input meeting every
    /// constraint and took its fallback (robot-ticks).
    pub law_fallbacks: u64,
    /// Mean time of one robot's law with its neighbourhood lookup, ns,
    /// timed where the law ran (not deterministic: it is the machine's).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub law_ns_per_robot_tick: Option<f64>,
    /// Stopped by Ctrl-C (SIGINT/SIGTERM) before its end.
    pub interrupted: bool,
    /// Why the run stopped early, if its runtime failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// `realtime` or `lockstep` (ipc runs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub clock: Option<String>,
    /// Robot processes (ipc runs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub processes: Option<usize>,
    /// The sim's scheduling policy (`run`): `SCHED_OTHER`, `SCHED_FIFO 50`;
    /// robot processes started by it have the same.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scheduling: Option<String>,
    /// The CPUs' idle-state latency the run held them to, µs
    /// (`--idle-latency-us`; absent: as the machine had them).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub idle_latency_us: Option<u32>,
    /// What `--record`/`--live` did (docs/recording.md).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<crate::observe::record::RecordReport>,
    /// The work the sim's helper threads took (runs that had one).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub helpers: Option<Helpers>,
    /// Deadline figures (ipc runs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub deadline: Option<crate::observe::latency::DeadlineReport>,
    /// Latency percentiles, µs (ipc runs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency_us: Option<crate::observe::latency::LatencyReport>,
    /// The histograms themselves (for `.hlog` files and plots).
    #[serde(skip)]
    pub ipc: Option<crate::observe::latency::IpcReport>,
}

/// The work the sim's helper threads took over a run (docs/performance.md, "The
/// physics step shared with a helper thread" and "The tags checked on two
/// threads"): a run has them from 512 robots on a machine with a second
/// CPU, except a study's runs on its worker pool. A count is `None` where
/// the run had no such thread (`tags`: shared-memory `ipc` runs only), and
/// 0 where it had one that never took anything (the sim did all of it
/// first); it is read when the run ends, without waiting for the helper
/// (a share it was still on may be missing).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Helpers {
    /// Shares of up to 64 robots the `physics` thread integrated (one the
    /// sim integrated again after its 20 µs wait counts too).
    pub physics_shares: Option<u64>,
    /// Command samples whose tags the `tags` thread checked.
    pub tag_samples: Option<u64>,
}

fn lambda2_report(scn: &Scenario, m: &Metrics) -> Option<Lambda2Report> {
    let l = &m.lambda2;
    if !scn.law.connectivity || l.ticks == 0 {
        return None;
    }
    let estimated = scn.law.lambda2 == gyroswarm_law::Lambda2Source::Estimated;
    Some(Lambda2Report {
        source: scn.law.lambda2.name(),
        min: finite(m.lambda2_min),
        sampled_ticks: l.ticks,
        connectivity_lost: l.below_epsilon_ticks > 0,
        below_epsilon_ticks: l.below_epsilon_ticks,
        first_below_epsilon_s: l.first_below_epsilon_s,
        error: estimated.then(|| EstimateError {
            median: l.error_quantile(0.5),
            p95: l.error_quantile(0.95),
            max: l.error_max,
            first_within_5pct_s: l.within_5pct_s,
            undefined_ticks: l.error_undefined,
            saturated_ticks: l.saturated_ticks,
        }),
        rounds: (estimated && scn.law.estimator_rounds > 1).then_some(RoundsReport {
            per_tick: scn.law.estimator_rounds,
            messages: l.round_messages,
            missed: l.round_messages_missed,
        }),
    })
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

impl RunSummary {
    /// Builds the summary from a run's metrics.
    pub fn from_metrics(
        scn: &Scenario,
        seed: u64,
        ticks: u64,
        m: &Metrics,
        final_max_speed: f64,
        stopped_on_collision: bool,
    ) -> Self {
        let d = m.distortion();
        RunSummary {
            scenario: scn.name.clone(),
            seed,
            avoidance: scn.law().name().to_string(),
            controllers: scn.controllers.to_string(),
            dynamics: scn.dynamics.name().to_string(),
            robots: scn.robots,
            obstacles: scn.obstacles + scn.points.len() + scn.spheres.len(),
            ticks,
            sim_time_s: ticks as f64 * scn.dt,
            converged: m.converged_at.is_some(),
            convergence_time_s: m.converged_at.map(|c| c.0),
            settled: m.settled_at.is_some(),
            settle_time_s: m.settled_at,
            final_max_speed_m_s: final_max_speed,
            collisions: m.collisions_robot_obstacle + m.collisions_robot_robot,
            collisions_robot_obstacle: m.collisions_robot_obstacle,
            collisions_robot_robot: m.collisions_robot_robot,
            min_robot_obstacle_distance_m: finite(m.min_robot_obstacle),
            min_robot_robot_distance_m: finite(m.min_robot_robot),
            distortion: Distortion {
                mean: d.mean(),
                std: d.std(),
                samples: d.count,
            },
            energy: Energy {
                initial_j: m.energy_first.unwrap_or(0.0),
                final_j: m.energy_last,
                rise_total_j: m.energy_rise_total,
                rise_max_j: m.energy_rise_max,
            },
            lambda2_min: finite(m.lambda2_min),
            lambda2: lambda2_report(scn, m),
            stopped_on_collision,
            max_input_n: 0.0,
            faults: Faults::default(),
            law_fallbacks: 0,
            law_ns_per_robot_tick: None,
            interrupted: false,
            error: None,
            clock: None,
            processes: None,
            scheduling: None,
            idle_latency_us: None,
            recording: None,
            helpers: None,
            deadline: None,
            latency_us: None,
            ipc: None,
        }
    }

    /// Least clearance of either kind, m.
    pub fn min_distance_m(&self) -> Option<f64> {
        match (self.min_robot_obstacle_distance_m, self.min_robot_robot_distance_m) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }
}
