//! The in-process simulation loop: globals (λ₂, Fiedler vector, U^d), the
//! law for every robot, metrics, then the physics over one held period.

pub mod helper;
pub mod oracle;
pub mod pairs;
pub mod physics;
pub mod screen;

use crate::config::scenario::Scenario;
use crate::config::MissPolicy;
use crate::engine::physics::{Physics, State};
use crate::observe::metrics::{self, Metrics};
use crate::observe::summary::Faults;
use crate::observe::summary::{Helpers, RunSummary};
use crate::observe::{Sink, TickView};
use crate::sources::InProc;
use crate::sources::{CommandSource, ControlInput, RunError};
use crate::world::{build, World, WorldError};
use glam::DVec3;
use gyroswarm_law::connectivity::{connectivity_potential, FiedlerSolver};
use gyroswarm_law::estimator::Gains;
use gyroswarm_law::rendezvous::pair_potential;
use gyroswarm_law::{Command, Dynamics, LawParams};
use robot_process::controller::faults::{plan, FaultRates};
use screen::{fallback, valid_input};
use shared_types::{EstimatorMessage, Obstacle, RobotSample, RobotStatus, SwarmGlobals};

/// Where a robot's last valid command is, for the `hold` policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LastValid {
    /// It has had none.
    Never,
    /// It was the last tick's command, in `prev` (every tick is screened).
    Prev,
    /// Copied to `last` (the robot has missed a tick since).
    Kept,
}

/// One run's simulation.
pub struct Simulation {
    scn: Scenario,
    seed: u64,
    params: LawParams,
    obstacles: Vec<Obstacle>,
    states: Vec<State>,
    positions: Vec<DVec3>,
    fiedler: Vec<f64>,
    lambda2: FiedlerSolver,
    /// Each robot's last estimator message, relayed to its neighbours with
    /// the next state (`lambda2 = estimated`).
    messages: Vec<EstimatorMessage>,
    /// The exact λ₂ off the control thread (large real-time swarms with the
    /// estimator), and the last value it gave.
    oracle: Option<oracle::Oracle>,
    last_exact: f64,
    samples: Vec<RobotSample>,
    source: Box<dyn CommandSource>,
    error: Option<RunError>,
    commands: Vec<Command>,
    /// The last tick's `commands` (the two buffers change places each
    /// tick): a robot's valid command is copied to `last` only when it
    /// misses the tick after, not every tick.
    prev: Vec<Command>,
    got: Vec<bool>,
    /// Each robot's last valid command, for the `hold` policy, where
    /// `last_at` says it is kept here.
    last: Vec<Command>,
    last_at: Vec<LastValid>,
    faults: Faults,
    rates: FaultRates,
    max_input: f64,
    tick: u64,
    metrics: Metrics,
    stopped_on_collision: bool,
    fail_on_collision: bool,
    interrupted: bool,
    /// The near pairs of a large swarm (U_r and the clearances), None
    /// where all pairs are summed.
    near: Option<pairs::NearPairs>,
    goals: Vec<DVec3>,
    /// The physics step (shared with a helper thread in a large swarm).
    physics: Physics,
}

/// Above this many robots U_r is summed over the near pairs' lists
/// ([`pairs::NearPairs`]) instead of all pairs: the same bits.
pub const LARGE_SWARM: usize = 256;

impl Simulation {
    /// Builds the world of `scn` for `seed`.
    pub fn new(scn: &Scenario, seed: u64) -> Result<Self, WorldError> {
        let World { obstacles, initial } = build(scn, seed)?;
        Ok(Self::with_world(scn, seed, obstacles, initial))
    }

    /// A simulation of a given world.
    pub fn with_world(scn: &Scenario, seed: u64, obstacles: Vec<Obstacle>, initial: Vec<State>) -> Self {
        let n = initial.len();
        let goals = crate::world::goals(scn, &initial);
        let source = Box::new(InProc::new(scn, seed, &obstacles, &goals, false));
        let mut metrics = Metrics::default();
        metrics.goals.clone_from(&goals);
        let r_robot = scn.law.robot_radius;
        let near = (n > LARGE_SWARM || !Metrics::all_pairs(n, obstacles.len())).then(|| {
            pairs::NearPairs::new(
                scn.law.comm_radius.max(metrics::robot_reach(r_robot)),
                metrics::robot_reach(r_robot),
                metrics::obstacle_reach(&obstacles, r_robot),
                &obstacles,
            )
        });

        Simulation {
            scn: scn.clone(),
            seed,
            params: scn.law_params(),
            obstacles,
            positions: initial.iter().map(|s| s.x).collect(),
            states: initial,
            fiedler: vec![0.0; n],
            lambda2: FiedlerSolver::default(),
            messages: vec![EstimatorMessage::default(); n],
            oracle: None,
            last_exact: f64::NAN,
            samples: Vec::with_capacity(n),
            source,
            error: None,
            commands: vec![Command::zero(); n],
            prev: vec![Command::zero(); n],
            got: vec![false; n],
            last: vec![Command::zero(); n],
            last_at: vec![LastValid::Never; n],
            faults: Faults::default(),
            rates: scn.faults,
            max_input: 0.0,
            tick: 0,
            metrics,
            goals,
            stopped_on_collision: false,
            fail_on_collision: false,
            interrupted: false,
            near,
            physics: Physics::new(scn.dynamics, scn.dt, scn.substeps, n),
        }
    }

    /// Times the in-process law (the summary's `law_ns_per_robot_tick`):
    /// call before the first step.
    pub fn time_law(&mut self) {
        self.source = Box::new(InProc::new(&self.scn, self.seed, &self.obstacles, &self.goals, true));
    }

    /// Each robot's goal by id (empty: rendezvous only).
    pub fn goals(&self) -> &[DVec3] {
        &self.goals
    }

    /// Takes the commands from `source` instead of the in-process law.
    pub fn set_source(&mut self, source: Box<dyn CommandSource>) {
        self.source = source;
    }

    /// Why the run stopped early, if the command source failed.
    pub fn error(&self) -> Option<&RunError> {
        self.error.as_ref()
    }

    /// Stops the run after the current tick (Ctrl-C).
    pub fn stop(&mut self) {
        self.interrupted = true;
    }

    /// Whether the run was stopped by [`Simulation::stop`].
    pub fn interrupted(&self) -> bool {
        self.interrupted
    }

    /// Stop at the first collision (`--fail-on-collision`).
    pub fn set_fail_on_collision(&mut self, on: bool) {
        self.fail_on_collision = on;
    }

    /// The static obstacles.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// The current states.
    pub fn states(&self) -> &[State] {
        &self.states
    }

    /// Simulated time of the next tick, s.
    pub fn time(&self) -> f64 {
        self.tick as f64 * self.scn.dt
    }

    /// Epochs of the near pairs' lists begun so far (0: all pairs are
    /// summed).
    pub fn near_pair_epochs(&self) -> u64 {
        self.near.as_ref().map_or(0, pairs::NearPairs::epochs)
    }

    /// The physics step's shares the helper thread integrated so far (0:
    /// no helper, [`physics::PARALLEL_MIN`]).
    pub fn physics_helped(&self) -> u64 {
        self.physics.helped()
    }

    /// The metrics so far.
    pub fn metrics(&self) -> &Metrics {
        &self.metrics
    }

    /// The robots' positions (and the near pairs' lists) of the current state.
    fn track_positions(&mut self) {
        for (x, s) in self.positions.iter_mut().zip(&self.states) {
            *x = s.x;
        }
        if let Some(near) = &mut self.near {
            near.update(&self.positions);
        }
    }

    /// λ₂, the Fiedler vector (into `self.fiedler`) and U^d of the current state.
    fn globals(&mut self) -> SwarmGlobals {
        self.track_positions();
        let p = &self.params;
        let n = self.positions.len();
        // λ₂ only when the law uses it: dense O(N³) up to 128 robots, then
        // Lanczos on the sparse Laplacian, warm-started from the last vector
        let lambda2 = if !p.connectivity {
            0.0
        } else if self.oracle.is_some() && self.tick > 0 {
            self.last_exact
        } else {
            self.lambda2.solve(&self.positions, p, &mut self.fiedler)
        };
        let rs2 = p.comm_radius * p.comm_radius;
        let mut potential = 0.0;
        let positions = &self.positions;
        let mut add = |i: usize, j: usize| {
            let d2 = positions[i].distance_squared(positions[j]);
            if d2 <= rs2 {
                potential += pair_potential(p.k_r, d2);
            }
        };
        match &self.near {
            // every pair within R_s, in all-pairs order: the same sum
            Some(near) if n > LARGE_SWARM => near.for_each_pair(add),
            _ => {
                for i in 0..n {
                    for j in (i + 1)..n {
                        add(i, j);
                    }
                }
            }
        }
        if p.connectivity && n >= 2 {
            potential += connectivity_potential(lambda2, p);
        }
        for (x, g) in self.positions.iter().zip(&self.goals) {
            potential += gyroswarm_law::control::goal_potential(p.k_goal, *x, *g);
        }
        SwarmGlobals { lambda2, potential }
    }

    /// Whether the exact λ₂ (for the metrics only) is solved off the
    /// control thread: the estimator runs, more than
    /// [`gyroswarm_law::connectivity::DENSE_MAX`] robots, robot processes on
    /// the wall clock.
    fn oracle_wanted(&self) -> bool {
        use crate::config::{Clock, Controllers};
        self.params.uses_estimator()
            && self.states.len() > gyroswarm_law::connectivity::DENSE_MAX
            && self.scn.controllers == Controllers::Ipc
            && self.scn.runtime.clock == Clock::Realtime
    }

    /// The metrics of one tick's exact λ₂ (t, λ₂, the estimate then; NaN:
    /// no estimate), solved on the control thread or (`from_oracle`, its
    /// least value kept here) by the oracle.
    fn observe_sample(&mut self, (t, exact, estimate): oracle::Sample, from_oracle: bool) {
        let p = &self.params;
        let estimate = (!estimate.0.is_nan()).then_some(estimate);
        // the error counts from the tick the law uses the estimate on
        // at tick k the law acts on k K + K − 1 rounds (K a tick)
        let tick = (t / self.scn.dt).round().max(0.0) as u64;
        let warm = (tick + 1) * u64::from(p.estimator_rounds.max(1)) > u64::from(p.estimator_warmup);
        let used = estimate.filter(|_| warm);
        if from_oracle {
            self.last_exact = exact;
            self.metrics.lambda2_min = self.metrics.lambda2_min.min(exact);
        }
        self.metrics
            .observe_lambda2(t, exact, estimate, used, p.epsilon, p.estimator_kappa);
    }

    /// The least and largest λ̂₂,i = κ (1 − ȳ²_i) over the robots' last
    /// messages (lost robots and robots with none yet are left out; (NaN,
    /// NaN) if none; (−∞, ∞), an undefined error, if one is not finite).
    fn estimate(&self) -> (f64, f64) {
        let g = Gains::of(&self.params);
        let lost = self.source.lost();
        let mut range = (f64::NAN, f64::NAN);
        for (i, m) in self.messages.iter().enumerate() {
            if m.rounds == 0 || lost.get(i).copied().unwrap_or(false) {
                continue;
            }
            let l = g.kappa * (1.0 - m.y2);
            if !l.is_finite() {
                return (f64::NEG_INFINITY, f64::INFINITY);
            }
            range = (l.min(range.0), l.max(range.1));
        }
        range
    }

    /// Between the controllers and the physics: the command faults of this
    /// tick, validation, and the miss policy for every robot without a
    /// valid command (a lost robot is braked to rest whatever the policy:
    /// its drive's fail-safe). Nothing invalid reaches the physics.
    fn screen_commands(&mut self) {
        let rt = &self.scn.runtime;
        let u_max = rt.u_max.get();
        let lost = self.source.lost();
        for i in 0..self.states.len() {
            let is_lost = lost.get(i).copied().unwrap_or(false);
            if self.rates.any() && !is_lost {
                let f = plan(&self.rates, self.seed, i as u32, self.tick);
                if self.rates.state_faults() {
                    self.faults.state_dropped += u64::from(f.drop_state);
                    self.faults.state_delayed += u64::from(!f.drop_state && f.delay > 0);
                }
                if self.got[i] && f.drop_command {
                    self.got[i] = false;
                    self.faults.commands_dropped += 1;
                }
            }
            if self.got[i] && !valid_input(&self.commands[i], u_max) {
                self.got[i] = false;
                self.faults.commands_rejected += 1;
            }
            if self.got[i] {
                // the message travels with the command it came with
                if self.commands[i].estimator.rounds > 0 {
                    self.messages[i] = self.commands[i].estimator;
                }
                self.last_at[i] = LastValid::Prev;
                self.max_input = self.max_input.max(self.commands[i].u.length());
            } else {
                let policy = if is_lost { MissPolicy::Brake } else { rt.miss_policy };
                if self.last_at[i] == LastValid::Prev {
                    // the tick before's command: kept from now on
                    self.last[i] = self.prev[i];
                    self.last_at[i] = LastValid::Kept;
                }
                let last = (self.last_at[i] == LastValid::Kept).then_some(&self.last[i]);
                let mut c = fallback(policy, &self.scn.dynamics, self.params.k_d, &self.states[i], last);
                // the actuator limit holds for the sim's own inputs too
                let norm = c.u.length();
                if norm.is_nan() || norm > u_max {
                    c.u = if norm.is_finite() {
                        c.u * (u_max / norm)
                    } else {
                        DVec3::ZERO
                    };
                }
                self.commands[i] = c;
                self.faults.fallback += 1;
            }
        }
    }

    /// Hands this tick's samples to the source, as an extra estimator
    /// round (`round`) or for the tick's commands, into `commands` and
    /// `got` (a round's answers there are overwritten by the command
    /// exchange that follows). False when the source failed.
    fn exchange(&mut self, published: SwarmGlobals, round: bool) -> bool {
        let input = ControlInput {
            tick: self.tick,
            t: self.time(),
            globals: published,
            samples: &self.samples,
            states: &self.states,
            obstacles: &self.obstacles,
            round,
        };
        self.got.fill(false);
        let done = if round {
            self.source.estimator_round(&input, &mut self.commands, &mut self.got)
        } else {
            self.source.commands(&input, &mut self.commands, &mut self.got)
        };
        if let Err(e) = done {
            self.error = Some(e);
            return false;
        }
        true
    }

    /// One extra estimator round on this tick's samples: the robots step
    /// their estimators on the newest messages, and each message that came
    /// (in time, from a live robot, not dropped by the command faults of
    /// this tick: the same plan as the tick's command) replaces the robot's
    /// in the samples; the others hold. False when the source failed.
    fn estimator_round(&mut self, published: SwarmGlobals) -> bool {
        if !self.exchange(published, true) {
            return false;
        }
        let lost = self.source.lost();
        for i in 0..self.states.len() {
            if lost.get(i).copied().unwrap_or(false) {
                continue;
            }
            let dropped = self.rates.any() && plan(&self.rates, self.seed, i as u32, self.tick).drop_command;
            let m = self.commands[i].estimator;
            if self.got[i] && !dropped && m.rounds > 0 {
                self.messages[i] = m;
                self.samples[i].estimator = m;
            } else {
                self.metrics.lambda2.round_messages_missed += 1;
            }
        }
        self.metrics.lambda2.round_messages += self.states.len() as u64 - lost.iter().filter(|l| **l).count() as u64;
        true
    }

    /// Runs one control tick; returns false once the run is over.
    pub fn step(&mut self, sink: &mut dyn Sink) -> bool {
        if self.is_finished() {
            return false;
        }
        if self.tick == 0 && self.oracle_wanted() {
            // if the thread cannot start, λ₂ is solved here every tick
            self.oracle = oracle::Oracle::start(self.states.len(), self.params).ok();
        }
        // this tick's commands go where the tick before last's were
        std::mem::swap(&mut self.commands, &mut self.prev);
        let globals = self.globals();
        if self.tick == 0 {
            self.last_exact = globals.lambda2;
        }
        let model = self.scn.dynamics;
        let kinetic: f64 = self.states.iter().map(|s| model.kinetic_energy(s.v)).sum();
        let energy = globals.potential + kinetic;
        self.samples.clear();
        let lost = self.source.lost();
        // with the estimator the law reads nothing global: what the sim
        // publishes of λ₂, v and U^d is NaN (a law that read it would fail)
        let estimated = self.params.uses_estimator();
        let published = if estimated {
            SwarmGlobals {
                lambda2: f64::NAN,
                potential: f64::NAN,
            }
        } else {
            globals
        };
        for (i, s) in self.states.iter().enumerate() {
            let status = if lost.get(i).copied().unwrap_or(false) {
                RobotStatus::Lost
            } else {
                RobotStatus::Active
            };
            self.samples.push(RobotSample {
                position: s.x.to_array(),
                velocity: s.v.to_array(),
                fiedler: if estimated { f64::NAN } else { self.fiedler[i] },
                id: i as u32,
                status: status.code(),
                estimator: self.messages[i],
            });
        }
        for _ in 0..self.params.extra_rounds() {
            if !self.estimator_round(published) {
                return false;
            }
        }
        // what the robots' laws act on this tick: the messages published
        // with this state (the robots' states after their last round)
        let estimate = estimated.then(|| self.estimate());
        if !self.exchange(published, false) {
            return false;
        }
        self.screen_commands();
        // the inputs are final: the helper (if any) integrates while the
        // tick is observed
        let commands = &self.commands;
        self.physics.begin(&self.states, |i| commands[i].u);
        let t = self.time();
        let distances = self.metrics.observe_state(
            &self.states,
            &self.obstacles,
            self.params.robot_radius,
            self.near.as_ref(),
        );
        self.metrics
            .observe_tick(t, &self.states, &self.commands, &self.scn.convergence);
        self.metrics.observe_energy(energy);
        if self.oracle.is_none() {
            self.metrics.lambda2_min = self.metrics.lambda2_min.min(globals.lambda2);
        }
        if self.params.connectivity && self.states.len() >= 2 {
            match (&self.oracle, estimate) {
                (Some(o), Some(e)) if self.tick > 0 => {
                    if let Some(sample) = o.offer(t, &self.positions, e) {
                        self.observe_sample(sample, true);
                    }
                }
                _ => {
                    let from_oracle = self.oracle.is_some();
                    self.observe_sample(
                        (t, globals.lambda2, estimate.unwrap_or((f64::NAN, f64::NAN))),
                        from_oracle,
                    );
                }
            }
        }
        sink.tick(&TickView {
            tick: self.tick,
            t,
            states: &self.states,
            commands: &self.commands,
            globals,
            energy,
            distances,
            answered: &self.got,
            lost: self.source.lost(),
            latency: self.source.tick_latency(),
            lambda2_estimate: estimate,
        });
        let commands = &self.commands;
        self.physics.finish(&mut self.states, |i| commands[i].u);
        self.tick += 1;
        if self.fail_on_collision && (distances.new_collisions.0 + distances.new_collisions.1) > 0 {
            self.stopped_on_collision = true;
        }
        true
    }

    /// Whether the run has done its ticks (or stopped at a collision).
    pub fn is_finished(&self) -> bool {
        self.stopped_on_collision || self.interrupted || self.error.is_some() || self.tick >= self.scn.total_ticks()
    }

    /// Runs to the end and summarizes.
    pub fn run(mut self, sink: &mut dyn Sink) -> RunSummary {
        while self.step(sink) {}
        self.finish()
    }

    /// Summarizes the run (the final state's distances included).
    pub fn finish(mut self) -> RunSummary {
        if let Some(sample) = self.oracle.take().and_then(oracle::Oracle::finish) {
            self.observe_sample(sample, true);
        }
        // the final state counts for distances and collisions too
        self.track_positions();
        self.metrics.observe_state(
            &self.states,
            &self.obstacles,
            self.params.robot_radius,
            self.near.as_ref(),
        );
        let final_max_speed = self.states.iter().map(|s| s.v.length()).fold(0.0, f64::max);
        let report = self.source.finish();
        let mut summary = RunSummary::from_metrics(
            &self.scn,
            self.seed,
            self.tick,
            &self.metrics,
            final_max_speed,
            self.stopped_on_collision,
        );
        summary.interrupted = self.interrupted;
        summary.max_input_n = self.max_input;
        summary.faults = self.faults;
        let flags = self.source.robot_flags();
        summary.faults.commands_predicted = flags.predicted;
        summary.faults.robot_no_input = flags.no_input;
        summary.law_fallbacks = flags.law_fallbacks;
        summary.law_ns_per_robot_tick = (flags.timed > 0).then(|| flags.compute_ns as f64 / flags.timed as f64);
        let robot_ticks = (self.tick * self.states.len() as u64).max(1);
        summary.faults.fallback_ratio = self.faults.fallback as f64 / robot_ticks as f64;
        summary.error = self.error.as_ref().map(|e| e.0.clone());
        let physics_shares = self.physics.shared().then(|| self.physics.helped());
        let tag_samples = report.as_ref().and_then(|r| r.tag_samples_helped);
        summary.helpers = (physics_shares.is_some() || tag_samples.is_some()).then_some(Helpers {
            physics_shares,
            tag_samples,
        });
        if let Some(r) = report {
            summary.faults.robots_lost = r.robots_lost;
            summary.faults.robots_restarted = r.robots_restarted;
            summary.faults.commands_unauthenticated = r.unauthenticated;
            summary.faults.rejoin_ms_max = r.rejoin_ms_max;
            summary.clock = Some(r.clock.clone());
            summary.processes = Some(r.processes);
            summary.deadline = Some(r.deadline);
            summary.latency_us = Some(r.latency());
            summary.ipc = Some(r);
        }
        summary
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observe::Sink;

    /// Each tick's published U^d and the positions it was computed from.
    struct Potentials(Vec<(f64, Vec<DVec3>)>);

    impl Sink for Potentials {
        fn tick(&mut self, view: &TickView) {
            self.0
                .push((view.globals.potential, view.states.iter().map(|s| s.x).collect()));
        }
    }

    /// Above LARGE_SWARM the published U^d (here U_r alone: no
    /// connectivity, no goals) is the all-pairs sum, bit for bit, through
    /// the epochs of the near pairs' lists.
    #[test]
    fn a_large_swarms_u_r_is_the_all_pairs_sum() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/swarm-1024.toml");
        let mut s = crate::config::scenario::load(&path, &[]).expect("swarm-1024.toml loads");
        s.robots = LARGE_SWARM + 44;
        s.controllers = crate::config::Controllers::Inproc;
        s.law.k_r *= 100.0; // the robots move: several epochs
        s.ticks = Some(1200);
        s.validate().expect("valid");
        assert!(!s.law.connectivity);
        let mut sim = Simulation::new(&s, 5).expect("world");
        assert!(sim.goals().is_empty());
        let mut sink = Potentials(Vec::new());
        while sim.step(&mut sink) {}
        assert!(sim.near_pair_epochs() >= 5, "{} epochs", sim.near_pair_epochs());
        let p = s.law_params();
        let rs2 = p.comm_radius * p.comm_radius;
        let mut in_range = 0usize;
        for (k, (published, x)) in sink.0.iter().enumerate() {
            let mut u = 0.0;
            for i in 0..x.len() {
                for j in (i + 1)..x.len() {
                    let d2 = x[i].distance_squared(x[j]);
                    if d2 <= rs2 {
                        u += pair_potential(p.k_r, d2);
                        in_range += 1;
                    }
                }
            }
            assert_eq!(published.to_bits(), u.to_bits(), "tick {k}: {published} against {u}");
        }
        assert!(in_range > 50_000, "{in_range} pair-ticks within R_s");
    }

    /// Answers robot 0 on the ticks `answers` says, with [`scripted`];
    /// the other robots always.
    struct Scripted {
        answers: Vec<bool>,
    }

    /// The command of tick `tick`: its tick (from 1) in every term it sets.
    fn scripted(tick: u64) -> Command {
        let k = tick as f64 + 1.0;
        let mut c = Command::zero();
        c.ud = DVec3::splat(k);
        c.ua = DVec3::new(0.0, k, 0.0);
        c.u = DVec3::new(k, 0.0, 0.0);
        c.sigma = true;
        c.delta = Some(k);
        c.active = tick as u32 + 1;
        c
    }

    impl CommandSource for Scripted {
        fn commands(&mut self, input: &ControlInput, out: &mut [Command], got: &mut [bool]) -> Result<(), RunError> {
            for (i, (c, g)) in out.iter_mut().zip(got.iter_mut()).enumerate() {
                if i > 0 || self.answers.get(input.tick as usize).copied().unwrap_or(false) {
                    *c = scripted(input.tick);
                    *g = true;
                }
            }
            Ok(())
        }
    }

    /// Robot 0's applied command each tick.
    struct Applied(Vec<Command>);

    impl Sink for Applied {
        fn tick(&mut self, view: &TickView) {
            self.0.push(view.commands[0]);
        }
    }

    /// `hold` applies a robot's last valid command, whole, on every tick it
    /// misses (one miss or several in a row), the newer one after it
    /// answers again, and brakes before its first: what copying every
    /// valid command every tick gave, with the copy made only at a miss.
    #[test]
    fn hold_applies_the_last_valid_command_through_every_miss() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper.toml");
        let mut s = crate::config::scenario::load(&path, &[]).expect("paper.toml loads");
        s.runtime.miss_policy = MissPolicy::Hold;
        s.controllers = crate::config::Controllers::Inproc;
        let answers = [false, false, true, false, true, true, false, false, false, true, false];
        s.ticks = Some(answers.len() as u64);
        s.validate().expect("valid");
        let mut sim = Simulation::new(&s, 3).expect("world");
        sim.set_source(Box::new(Scripted {
            answers: answers.to_vec(),
        }));
        let mut sink = Applied(Vec::new());
        while sim.step(&mut sink) {}
        assert_eq!(sink.0.len(), answers.len());
        let mut last = None;
        for (k, (c, &answered)) in sink.0.iter().zip(&answers).enumerate() {
            if answered {
                last = Some(k as u64);
            }
            match last {
                // every field of the last answer
                Some(t) => assert_eq!(*c, scripted(t), "tick {k}"),
                // braked: no desired control, no avoidance, no δ
                None => {
                    assert_eq!(
                        (c.ud, c.ua, c.delta, c.active),
                        (DVec3::ZERO, DVec3::ZERO, None, 0),
                        "tick {k}"
                    );
                    assert!(!c.sigma, "tick {k}");
                }
            }
        }
        assert_eq!(sim.faults.fallback, answers.iter().filter(|a| !**a).count() as u64);
    }
}
