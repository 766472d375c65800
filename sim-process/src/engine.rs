//! The in-process simulation loop: globals (λ₂, Fiedler vector, U^d), the
//! law for every robot, metrics, then the physics over one held period.

use crate::metrics::{Distances, Metrics};
use crate::physics::{step_zoh, State};
use crate::scenario::Scenario;
use crate::summary::RunSummary;
use crate::world::{build, World, WorldError};
use glam::DVec3;
use robot_process::connectivity::{connectivity_potential, fiedler};
use robot_process::rendezvous::pair_potential;
use robot_process::{control, Avoidance, Command, ControllerState, Dynamics, LawParams, Observation};
use shared_types::{Obstacle, RobotSample, RobotStatus, SwarmGlobals};

/// What a sink sees of one tick.
#[derive(Debug, Clone, Copy)]
pub struct TickView<'a> {
    /// Tick index k.
    pub tick: u64,
    /// t_k, s.
    pub t: f64,
    /// The states the commands were computed from.
    pub states: &'a [State],
    /// The commands.
    pub commands: &'a [Command],
    /// λ₂ and U^d.
    pub globals: SwarmGlobals,
    /// U^d + K, J.
    pub energy: f64,
    /// Clearances of this state.
    pub distances: Distances,
}

/// Receives every tick (a trace writer, a plot recorder).
pub trait Sink {
    /// Called once per tick, after the commands are computed and before
    /// the physics step.
    fn tick(&mut self, view: &TickView);
}

/// A sink that keeps nothing.
pub struct NoSink;

impl Sink for NoSink {
    fn tick(&mut self, _view: &TickView) {}
}

/// One run's simulation.
pub struct Simulation {
    scn: Scenario,
    seed: u64,
    params: LawParams,
    obstacles: Vec<Obstacle>,
    nearby: Vec<u32>,
    states: Vec<State>,
    positions: Vec<DVec3>,
    fiedler: Vec<f64>,
    samples: Vec<RobotSample>,
    controllers: Vec<ControllerState>,
    commands: Vec<Command>,
    tick: u64,
    metrics: Metrics,
    stopped_on_collision: bool,
    fail_on_collision: bool,
}

impl Simulation {
    /// Builds the world of `scn` for `seed`.
    pub fn new(scn: &Scenario, seed: u64) -> Result<Self, WorldError> {
        let World { obstacles, initial } = build(scn, seed)?;
        Ok(Self::with_world(scn, seed, obstacles, initial))
    }

    /// A simulation of a given world.
    pub fn with_world(scn: &Scenario, seed: u64, obstacles: Vec<Obstacle>, initial: Vec<State>) -> Self {
        let n = initial.len();
        let nearby = (0..obstacles.len() as u32).collect();
        let zero = Command {
            ud: DVec3::ZERO,
            ua: DVec3::ZERO,
            b: DVec3::ZERO,
            uo: DVec3::ZERO,
            gravity: DVec3::ZERO,
            u: DVec3::ZERO,
            sigma: false,
            delta: None,
            active: 0,
            gyro_case: None,
        };
        Simulation {
            scn: scn.clone(),
            seed,
            params: scn.law_params(),
            obstacles,
            nearby,
            positions: initial.iter().map(|s| s.x).collect(),
            states: initial,
            fiedler: vec![0.0; n],
            samples: Vec::with_capacity(n),
            controllers: (0..n as u32).map(|i| ControllerState::new(seed, i)).collect(),
            commands: vec![zero; n],
            tick: 0,
            metrics: Metrics::default(),
            stopped_on_collision: false,
            fail_on_collision: false,
        }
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

    /// The metrics so far.
    pub fn metrics(&self) -> &Metrics {
        &self.metrics
    }

    /// λ₂, the Fiedler vector (into `self.fiedler`) and U^d of the current state.
    fn globals(&mut self) -> SwarmGlobals {
        let p = &self.params;
        for (x, s) in self.positions.iter_mut().zip(&self.states) {
            *x = s.x;
        }
        let n = self.positions.len();
        let lambda2 = fiedler(&self.positions, p, &mut self.fiedler);
        let rs2 = p.comm_radius * p.comm_radius;
        let mut potential = 0.0;
        for i in 0..n {
            for j in (i + 1)..n {
                let d2 = self.positions[i].distance_squared(self.positions[j]);
                if d2 <= rs2 {
                    potential += pair_potential(p.k_r, d2);
                }
            }
        }
        if p.connectivity && n >= 2 {
            potential += connectivity_potential(lambda2, p);
        }
        SwarmGlobals { lambda2, potential }
    }

    /// Runs one control tick; returns false once the run is over.
    pub fn step(&mut self, sink: &mut dyn Sink) -> bool {
        if self.is_finished() {
            return false;
        }
        let globals = self.globals();
        let model = self.scn.dynamics;
        let kinetic: f64 = self.states.iter().map(|s| model.kinetic_energy(s.v)).sum();
        let energy = globals.potential + kinetic;
        self.samples.clear();
        for (i, s) in self.states.iter().enumerate() {
            self.samples.push(RobotSample {
                position: s.x.to_array(),
                velocity: s.v.to_array(),
                fiedler: self.fiedler[i],
                id: i as u32,
                status: RobotStatus::Active.code(),
            });
        }
        let n = self.states.len();
        for i in 0..n {
            let s = self.states[i];
            let obs = Observation {
                id: i as u32,
                position: s.x,
                velocity: s.v,
                fiedler: self.fiedler[i],
                globals,
                swarm_size: n,
                robots: &self.samples,
                obstacles: &self.obstacles,
                nearby: &self.nearby,
            };
            self.commands[i] = control(&obs, &self.params, self.scn.avoidance, &model, &mut self.controllers[i]);
        }
        let t = self.time();
        let distances = self
            .metrics
            .observe_state(&self.states, &self.obstacles, self.params.robot_radius);
        self.metrics
            .observe_tick(t, &self.states, &self.commands, &self.scn.convergence);
        self.metrics.observe_energy(energy);
        self.metrics.lambda2_min = self.metrics.lambda2_min.min(globals.lambda2);
        sink.tick(&TickView {
            tick: self.tick,
            t,
            states: &self.states,
            commands: &self.commands,
            globals,
            energy,
            distances,
        });
        for (s, c) in self.states.iter_mut().zip(&self.commands) {
            *s = step_zoh(&model, *s, c.u, self.scn.dt, self.scn.substeps);
        }
        self.tick += 1;
        if self.scn_fail_on_collision() && (distances.new_collisions.0 + distances.new_collisions.1) > 0 {
            self.stopped_on_collision = true;
        }
        true
    }

    fn scn_fail_on_collision(&self) -> bool {
        self.fail_on_collision
    }

    /// Whether the run has done its ticks (or stopped at a collision).
    pub fn is_finished(&self) -> bool {
        self.stopped_on_collision || self.tick >= self.scn.total_ticks()
    }

    /// Runs to the end and summarizes.
    pub fn run(mut self, sink: &mut dyn Sink) -> RunSummary {
        while self.step(sink) {}
        self.finish()
    }

    /// Summarizes the run (the final state's distances included).
    pub fn finish(mut self) -> RunSummary {
        let final_distances = self
            .metrics
            .observe_state(&self.states, &self.obstacles, self.params.robot_radius);
        let _ = final_distances;
        let final_max_speed = self.states.iter().map(|s| s.v.length()).fold(0.0, f64::max);
        RunSummary::from_metrics(
            &self.scn,
            self.seed,
            self.tick,
            &self.metrics,
            final_max_speed,
            self.stopped_on_collision,
        )
    }

    /// The avoidance law of this run.
    pub fn avoidance(&self) -> Avoidance {
        self.scn.avoidance
    }
}
