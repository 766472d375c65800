//! The whole control input of eq (9): u_i = g(q_i) + u^d_i + u^o_i, with
//! u^o_i = σ_i (u^a_i + b_i) (14) for the gyroscopic law, the APF force (78),
//! or the correction ORCA-3D or the CBF filter make to u^d (the modern
//! baselines, docs/model.md#orca, docs/model.md#cbf).
//!
//! [`control`] is pure: a function of an [`Observation`], the parameters and
//! the robot's own [`ControllerState`] (what the law remembers between ticks
//! and its seeded RNG), passed in explicitly. No IPC, no clock, no globals;
//! once the state's buffers have grown, no allocation.

use crate::active::{is_active, is_approaching, ActiveMemory, ObstacleKey};
use crate::apf::apf_term;
use crate::braking::braking_term;
use crate::cbf::{constraint, Barrier};
use crate::connectivity::{connectivity_force_of, connectivity_potential, edge_weight, gradient_term};
use crate::dynamics::Dynamics;
use crate::estimator::{Estimator, Gains, RoundSums};
use crate::geometry::clearance;
use crate::gyroscopic::{gyroscopic_force, GyroCase, GyroInput};
use crate::halfspace::Solver;
use crate::orca::{half_space, safe_velocity, Neighbour, OrcaInput};
use crate::params::{Activation, Avoidance, BrakingEnergy, LawParams};
use crate::rendezvous::{pair_potential, rendezvous_force_of};
use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared_types::{EstimatorMessage, Obstacle, RobotSample, RobotStatus, SwarmGlobals};

/// Smallest ‖n_ij‖ used in a division, m: a contact keeps finite forces.
pub const MIN_CLEARANCE: f64 = 1e-9;
/// ‖u_d‖ below which δ (79) is not defined.
pub const DELTA_MIN_UD: f64 = 1e-9;

/// What robot i knows at a tick.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// This robot's id (index in the swarm).
    pub id: u32,
    /// x_i, m.
    pub position: DVec3,
    /// x'_i, m/s.
    pub velocity: DVec3,
    /// This robot's Fiedler component (the sim's; read only with
    /// `lambda2 = exact`).
    pub fiedler: f64,
    /// λ₂ and U^d of the whole swarm (published by the sim; read only with
    /// `lambda2 = exact`).
    pub globals: SwarmGlobals,
    /// Number of robots N in the swarm.
    pub swarm_size: usize,
    /// The robots of its neighbourhood (it may contain robot i itself,
    /// which is skipped).
    pub robots: &'a [RobotSample],
    /// The world's static obstacle table.
    pub obstacles: &'a [Obstacle],
    /// Indices into `obstacles` of the ones near robot i.
    pub nearby: &'a [u32],
    /// Robot i's goal, m, where the task has one (`None`: rendezvous only).
    pub goal: Option<DVec3>,
}

/// What the law decided, with every term, for tracing and checks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// Desired control u^d_i (rendezvous + connectivity + damping), N.
    pub ud: DVec3,
    /// Gyroscopic force σ_i u^a_i, N.
    pub ua: DVec3,
    /// Braking force σ_i b_i, N.
    pub b: DVec3,
    /// Whole avoidance action u^o_i (ua + b, or the APF force), N.
    pub uo: DVec3,
    /// Gravity compensation g(q_i), N.
    pub gravity: DVec3,
    /// The input to apply, u_i = g + u^d + u^o, N.
    pub u: DVec3,
    /// σ_i of eq (7).
    pub sigma: bool,
    /// δ = ‖u^d + u^o‖/‖u^d‖ of eq (79), `None` where ‖u^d‖ ≤ 1e-9.
    pub delta: Option<f64>,
    /// |A_i| (gyroscopic), |S_i| (APF), or the constraints in range (ORCA,
    /// CBF).
    pub active: u32,
    /// Which branch of (29)–(33) produced u^g, when σ_i = 1.
    pub gyro_case: Option<GyroCase>,
    /// ORCA or the CBF found no input meeting every constraint and took
    /// the one whose worst violation is least.
    pub fallback: bool,
    /// The estimator's message after this tick's round (`rounds == 0`:
    /// none, with `lambda2 = exact`).
    pub estimator: EstimatorMessage,
}

impl Command {
    /// All terms zero (u = 0).
    pub fn zero() -> Self {
        Command {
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
            fallback: false,
            estimator: EstimatorMessage::default(),
        }
    }
}

/// What one robot's controller carries from tick to tick.
#[derive(Debug, Clone)]
pub struct ControllerState {
    /// Activation records of A_i, eqs (44)–(45).
    pub memory: ActiveMemory,
    /// ORCA's and the CBF's half-spaces and scratch space.
    pub solver: Solver,
    /// The decentralized λ₂ estimator (stepped with `lambda2 = estimated`).
    pub estimator: Estimator,
    rng: ChaCha8Rng,
}

impl ControllerState {
    /// State of robot `id` in a run seeded with `seed`. Each robot has its
    /// own RNG stream, so results do not depend on which process serves it.
    pub fn new(seed: u64, id: u32) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(u64::from(id) + 1);
        ControllerState {
            memory: ActiveMemory::with_capacity(64),
            solver: Solver::with_capacity(64),
            estimator: Estimator::new(seed, id),
            rng,
        }
    }

    fn random_unit(&mut self) -> DVec3 {
        loop {
            let v = DVec3::new(
                self.rng.random::<f64>() * 2.0 - 1.0,
                self.rng.random::<f64>() * 2.0 - 1.0,
                self.rng.random::<f64>() * 2.0 - 1.0,
            );
            let l2 = v.length_squared();
            if l2 > 1e-6 && l2 <= 1.0 {
                return v / l2.sqrt();
            }
        }
    }
}

fn others<'a>(obs: &'a Observation<'a>) -> impl Iterator<Item = &'a RobotSample> + 'a {
    obs.robots.iter().filter(move |r| r.id != obs.id)
}

fn is_connected_peer(r: &RobotSample) -> bool {
    r.status == RobotStatus::Active.code()
}

/// λ₂ and the Fiedler vector as robot i's law uses them this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Connectivity {
    /// The λ₂ the barrier acts on: the sim's exact value, or λ̂₂,i/(1 + e).
    pub lambda2: f64,
    /// Robot i's unit Fiedler component.
    pub v_i: f64,
    /// Estimated: neighbour j's component is x_j / `scale` (its message);
    /// `None` with the exact λ₂ (the sim's `fiedler` of each sample).
    pub scale: Option<f64>,
    /// Whether there is a Fiedler vector to take the gradient of (false
    /// with the estimator while ȳ² ≤ 0: λ₂ above κ, x decayed; the barrier
    /// is then far from acting anyway).
    pub gradient: bool,
    /// Whether the desired control acts (false while the estimator warms
    /// up: the robot holds still).
    pub ready: bool,
}

impl Connectivity {
    /// What robot i uses under `p.lambda2`: the sim's values, or its own
    /// estimator's (`est`) as it stands before this tick's round.
    pub fn of(obs: &Observation, p: &LawParams, est: &Estimator) -> Self {
        if !p.uses_estimator() {
            return Connectivity {
                lambda2: obs.globals.lambda2,
                v_i: obs.fiedler,
                scale: None,
                gradient: true,
                ready: true,
            };
        }
        let g = Gains::of(p);
        let scale = est.scale(obs.swarm_size);
        Connectivity {
            lambda2: est.lambda2(&g) / (1.0 + p.estimator_error_bound),
            v_i: scale.map_or(0.0, |s| est.state.x / s),
            scale,
            gradient: scale.is_some(),
            ready: est.state.rounds >= p.estimator_warmup,
        }
    }

    /// Robot j's Fiedler component as robot i's law uses it; None when j
    /// has sent no estimator message yet.
    fn component(&self, r: &RobotSample) -> Option<f64> {
        match self.scale {
            None => Some(r.fiedler),
            Some(s) => (r.estimator.rounds > 0).then(|| r.estimator.x / s),
        }
    }
}

/// Robot i's sums over its neighbours for one tick, from one pass over the
/// robots it sees ([`NeighbourSums::of`]): rendezvous, the connectivity
/// gradient, U^d's own share and the estimator's round each used to make a
/// pass of its own, and each edge weight's exponential was taken twice.
/// Each sum adds the same terms in the same order as its own pass did, so
/// the bits are the same.
#[derive(Debug, Clone, Copy)]
struct NeighbourSums {
    /// Σ (x_i − x_j) over the connected robots within R_s (eq 13).
    rendezvous: DVec3,
    /// Σ ½ K_r ‖x_i − x_j‖² over them (U^d's own share, eq 12).
    pairs: f64,
    /// Σ a_ij (v_i − v_j)² (x_i − x_j) over those with a Fiedler
    /// component (eq 76); summed only where u^d uses it.
    gradient: DVec3,
    /// The estimator's round (`lambda2 = estimated`).
    round: RoundSums,
    /// Indices in `robots` of the other robots, of any status, within
    /// R + 2 r_robot: the only ones the gyroscopic law's rejection test can
    /// pass; the first [`CLOSE_MAX`] of `n_close`.
    close: [u32; CLOSE_MAX],
    n_close: usize,
}

/// Robots the gyroscopic law's scan takes from [`NeighbourSums`]; with more
/// within R + 2 r_robot (one or two in swarm-1024-connected's gathered
/// swarm, against ~110 within R_s) it scans the whole neighbourhood.
const CLOSE_MAX: usize = 16;

impl NeighbourSums {
    /// The sums for robot i at this tick; with `est` (its estimator as it
    /// stands before this tick's round), the round's too.
    fn of(obs: &Observation, p: &LawParams, conn: &Connectivity, est: Option<&Estimator>) -> Self {
        let x = obs.position;
        let rs2 = p.comm_radius * p.comm_radius;
        let gradient = p.connectivity && conn.gradient && conn.ready;
        // as the gyroscopic law's rejection test has it
        let reach = p.sensing_radius + p.robot_radius + p.robot_radius;
        let close2 = reach * reach;
        let mut sums = NeighbourSums {
            rendezvous: DVec3::ZERO,
            // as f64's Sum starts
            pairs: -0.0,
            gradient: DVec3::ZERO,
            round: RoundSums::default(),
            close: [0; CLOSE_MAX],
            n_close: 0,
        };
        for (k, r) in obs.robots.iter().enumerate() {
            if r.id == obs.id {
                continue;
            }
            let x_j = DVec3::from_array(r.position);
            let d2 = x_j.distance_squared(x);
            if d2 <= close2 {
                if let Some(slot) = sums.close.get_mut(sums.n_close) {
                    *slot = k as u32;
                }
                sums.n_close += 1;
            }
            if !is_connected_peer(r) {
                continue;
            }
            if d2 <= rs2 {
                sums.rendezvous += x - x_j;
                sums.pairs += 0.5 * pair_potential(p.k_r, d2);
            }
            // a NaN distance counts for the estimator's degree, as in
            // Estimator::update; its weight is 0
            if d2 > rs2 || !(gradient || est.is_some()) {
                continue;
            }
            let a = edge_weight(d2, p);
            if gradient && a > 0.0 {
                if let Some(v_j) = conn.component(r) {
                    sums.gradient += gradient_term(x, conn.v_i, x_j, v_j, a);
                }
            }
            if let Some(est) = est {
                est.hear(&mut sums.round, a, &r.estimator);
            }
        }
        sums
    }
}

/// The desired control u^d_i (10)–(13), (75)–(77), with λ₂ and the Fiedler
/// vector from `conn`. While `conn` is not ready, only the damping −K_d x'.
pub fn desired(obs: &Observation, p: &LawParams, conn: &Connectivity) -> DVec3 {
    desired_from(obs, p, conn, &NeighbourSums::of(obs, p, conn, None))
}

/// [`desired`] from this tick's [`NeighbourSums`].
fn desired_from(obs: &Observation, p: &LawParams, conn: &Connectivity, sums: &NeighbourSums) -> DVec3 {
    let x = obs.position;
    if !conn.ready {
        return -p.k_d * obs.velocity;
    }
    let ur = rendezvous_force_of(p.k_r, sums.rendezvous);
    let mut uc = DVec3::ZERO;
    if p.connectivity && conn.gradient {
        uc = connectivity_force_of(sums.gradient, conn.lambda2, p);
    }
    let ug = obs.goal.map_or(DVec3::ZERO, |g| -p.k_goal * (x - g));
    ur + uc + ug - p.k_d * obs.velocity
}

/// ½ K_goal ‖x − goal‖², J: the goal's part of U^d_i.
pub fn goal_potential(k_goal: f64, x: DVec3, goal: DVec3) -> f64 {
    0.5 * k_goal * x.distance_squared(goal)
}

/// Robot i's own share U^d_i of eq (12), J: half of each of its rendezvous
/// pairs and 1/N of U_c (at the λ₂ `lambda2` its law uses).
pub fn own_share(obs: &Observation, p: &LawParams, lambda2: f64) -> f64 {
    // the pass without the gradient or a round: no edge weight is taken
    let pairs_only = Connectivity {
        lambda2,
        v_i: 0.0,
        scale: None,
        gradient: false,
        ready: false,
    };
    let sums = NeighbourSums::of(obs, p, &pairs_only, None);
    own_share_from(obs, p, lambda2, sums.pairs)
}

/// [`own_share`] from `pairs`, the sum of its rendezvous pairs' halves
/// ([`NeighbourSums`]).
fn own_share_from(obs: &Observation, p: &LawParams, lambda2: f64, pairs: f64) -> f64 {
    let x = obs.position;
    let mut own = pairs;
    if p.connectivity {
        own += connectivity_potential(lambda2, p) / obs.swarm_size.max(1) as f64;
    }
    if let Some(g) = obs.goal {
        own += goal_potential(p.k_goal, x, g);
    }
    own
}

fn is_connected_peer_ref(r: &&RobotSample) -> bool {
    is_connected_peer(r)
}

/// One round of robot i's λ₂ estimator from its neighbours' messages in
/// `obs` (the connected robots it sees; those beyond R_s are skipped):
/// the step `control` takes after the law, and the whole of an extra round
/// of `law.estimator_rounds`. Returns the message the neighbours get.
pub fn estimator_round(obs: &Observation, p: &LawParams, state: &mut ControllerState) -> EstimatorMessage {
    let heard = others(obs)
        .filter(is_connected_peer_ref)
        .map(|r| (DVec3::from_array(r.position), &r.estimator));
    state.estimator.update(obs.position, heard, &Gains::of(p), p);
    state.estimator.message()
}

/// u_i for robot i, eq (9).
pub fn control<D: Dynamics>(
    obs: &Observation,
    p: &LawParams,
    avoidance: Avoidance,
    model: &D,
    state: &mut ControllerState,
) -> Command {
    let gravity = model.gravity(obs.position);
    let conn = Connectivity::of(obs, p, &state.estimator);
    let sums = NeighbourSums::of(obs, p, &conn, p.uses_estimator().then_some(&state.estimator));
    let ud = desired_from(obs, p, &conn, &sums);
    let a = match avoidance {
        Avoidance::None => Avoiding::default(),
        Avoidance::Apf => apf(obs, p),
        Avoidance::Gyroscopic => gyroscopic(obs, p, ud, conn.lambda2, &sums, state),
        Avoidance::Orca => orca(obs, p, ud, model, &mut state.solver),
        Avoidance::Cbf => cbf(obs, p, ud, model, &mut state.solver),
    };
    let ud_norm = ud.length();
    let delta = (ud_norm > DELTA_MIN_UD).then(|| (ud + a.uo).length() / ud_norm);
    let estimator = if p.uses_estimator() {
        // estimator_round's round, from the neighbours the sums heard
        state.estimator.finish_round(sums.round, &Gains::of(p));
        state.estimator.message()
    } else {
        EstimatorMessage::default()
    };
    Command {
        ud,
        ua: a.ua,
        b: a.b,
        uo: a.uo,
        gravity,
        u: gravity + ud + a.uo,
        sigma: a.sigma,
        delta,
        active: a.active,
        gyro_case: a.gyro_case,
        fallback: a.fallback,
        estimator,
    }
}

/// The avoidance part of a command: u^o, and for the gyroscopic law its
/// terms.
#[derive(Debug, Clone, Copy, Default)]
struct Avoiding {
    ua: DVec3,
    b: DVec3,
    uo: DVec3,
    sigma: bool,
    active: u32,
    gyro_case: Option<GyroCase>,
    fallback: bool,
}

/// The APF force (78), summed over the obstacles and robots within R.
fn apf(obs: &Observation, p: &LawParams) -> Avoiding {
    let (x, r, rr) = (obs.position, p.sensing_radius, p.robot_radius);
    let mut a = Avoiding::default();
    let r0 = p.r0();
    let mut each = |c: crate::geometry::Clearance| {
        if c.dist <= r {
            a.uo += apf_term(p.k_p, r0, c.dist.max(MIN_CLEARANCE), c.dir);
            a.active += 1;
        }
    };
    for &k in obs.nearby {
        if let Some(o) = obs.obstacles.get(k as usize) {
            if let Some(c) = clearance(x, DVec3::from_array(o.center), o.radius, rr) {
                each(c);
            }
        }
    }
    for other in others(obs) {
        if let Some(c) = clearance(x, DVec3::from_array(other.position), rr, rr) {
            each(c);
        }
    }
    a
}

/// The gyroscopic law's avoidance σ_i (u^a_i + b_i) (14): braking summed over
/// the active obstacles and robots (19), then the gyroscopic force (33)
/// about their braking-weighted normal.
/// `lambda2` is the λ₂ the law uses (for Ū_i's share of U_c); with the
/// estimator, Ū_i is always the own share (U^d is global).
/// `sums`: this tick's, for the own share's rendezvous half-pairs and the
/// robots close enough to be active.
fn gyroscopic(
    obs: &Observation,
    p: &LawParams,
    ud: DVec3,
    lambda2: f64,
    sums: &NeighbourSums,
    state: &mut ControllerState,
) -> Avoiding {
    let (x, v, r, rr) = (obs.position, obs.velocity, p.sensing_radius, p.robot_radius);
    let mut a = Avoiding::default();
    let energy = if p.uses_estimator() {
        BrakingEnergy::OwnShare
    } else {
        p.braking_energy
    };
    let u_bar_now = match energy {
        BrakingEnergy::Total => obs.globals.potential,
        BrakingEnergy::OwnShare => own_share_from(obs, p, lambda2, sums.pairs),
    };
    let k_bar = p.k_bar();
    let mut n_i = DVec3::ZERO;
    let mem = &mut state.memory;
    mem.begin();
    let approaching = p.activation == Activation::Approaching;
    let mut each = |key: ObstacleKey, c: crate::geometry::Clearance| {
        let on = if approaching {
            is_approaching(v, &c, r)
        } else {
            is_active(v, &c, r)
        };
        if on {
            let dist = c.dist.max(MIN_CLEARANCE);
            let m = mem.touch(key, dist, u_bar_now, k_bar);
            a.b += braking_term(m.gamma, v, c.dir);
            n_i += m.gamma * c.dir;
            a.active += 1;
        }
    };
    // Cheap rejection before the square root: eq (5) needs
    // x'ᵀ(c − x) ≥ 0 and ‖c − x‖ ≤ R + radius + r_robot.
    let may_be_active = |center: DVec3, radius: f64| {
        let off = center - x;
        let reach = r + radius + rr;
        v.dot(off) >= 0.0 && off.length_squared() <= reach * reach
    };
    for &k in obs.nearby {
        if let Some(o) = obs.obstacles.get(k as usize) {
            let center = DVec3::from_array(o.center);
            if may_be_active(center, o.radius) {
                if let Some(c) = clearance(x, center, o.radius, rr) {
                    each(ObstacleKey::fixed(k), c);
                }
            }
        }
    }
    let mut robot = |other: &RobotSample| {
        let center = DVec3::from_array(other.position);
        if may_be_active(center, rr) {
            if let Some(c) = clearance(x, center, rr, rr) {
                each(ObstacleKey::robot(other.id), c);
            }
        }
    };
    // the others that can pass the test, in the same order; all of them
    // when too many were close to list
    match sums.close.get(..sums.n_close) {
        Some(close) => close
            .iter()
            .filter_map(|&k| obs.robots.get(k as usize))
            .for_each(&mut robot),
        None => others(obs).for_each(&mut robot),
    }
    mem.finish();
    a.sigma = a.active > 0;
    if a.sigma {
        let input = GyroInput {
            ut: ud,
            velocity: v,
            n_i,
            k_g: p.k_g,
            parallel_tol: p.parallel_tol,
            perturbation: p.perturbation,
        };
        let (g, case) = gyroscopic_force(&input, || state.random_unit());
        a.ua = g;
        a.gyro_case = Some(case);
        a.uo = a.ua + a.b;
    } else {
        a.b = DVec3::ZERO;
    }
    a
}

/// The obstacles and robots within R of robot i, with their centre,
/// velocity, radius and whether they avoid too (a robot that is not active
/// does not).
fn in_range<'a>(obs: &'a Observation<'a>, p: &'a LawParams) -> impl Iterator<Item = InRange> + 'a {
    let (x, rr, r) = (obs.position, p.robot_radius, p.sensing_radius);
    let fixed = obs.nearby.iter().filter_map(move |&k| {
        let o = obs.obstacles.get(k as usize)?;
        let center = DVec3::from_array(o.center);
        let c = clearance(x, center, o.radius, rr)?;
        (c.dist <= r).then_some(InRange {
            center,
            velocity: DVec3::ZERO,
            radius: o.radius,
            dist: c.dist,
            cooperates: false,
        })
    });
    let robots = others(obs).filter_map(move |o| {
        let center = DVec3::from_array(o.position);
        let c = clearance(x, center, rr, rr)?;
        (c.dist <= r).then_some(InRange {
            center,
            velocity: DVec3::from_array(o.velocity),
            radius: rr,
            dist: c.dist,
            cooperates: is_connected_peer(o),
        })
    });
    fixed.chain(robots)
}

struct InRange {
    center: DVec3,
    velocity: DVec3,
    radius: f64,
    dist: f64,
    cooperates: bool,
}

/// C(q, q') q' + D q': the model's own forces that u must also cancel to
/// set the acceleration.
fn drift<D: Dynamics>(model: &D, x: DVec3, v: DVec3) -> DVec3 {
    model.coriolis(x, v) + model.damping(v)
}

/// ORCA-3D (docs/model.md#orca): the safe velocity closest to where u^d
/// would take the robot in one period, and the force that reaches it.
fn orca<D: Dynamics>(obs: &Observation, p: &LawParams, ud: DVec3, model: &D, solver: &mut Solver) -> Avoiding {
    let (x, v) = (obs.position, obs.velocity);
    solver.clear();
    for o in in_range(obs, p) {
        let n = Neighbour {
            position: o.center,
            velocity: o.velocity,
            combined_radius: o.radius + p.robot_radius,
            responsibility: if o.cooperates { 0.5 } else { 1.0 },
            horizon: if o.cooperates || o.velocity != DVec3::ZERO {
                p.orca_horizon
            } else {
                p.orca_obstacle_horizon
            },
        };
        if let Some(h) = half_space(x, v, &n, p.dt) {
            solver.push(h);
        }
    }
    let mut a = Avoiding {
        active: solver.half_spaces().len() as u32,
        ..Avoiding::default()
    };
    let (m, f) = (model.mass(), drift(model, x, v));
    let preferred = v + p.dt * (ud - f) / m;
    if solver.admits(preferred) {
        return a; // the preferred velocity is safe: u = g + u^d
    }
    let s = safe_velocity(
        solver,
        &OrcaInput {
            preferred,
            max_speed: p.v_max,
        },
    );
    a.sigma = true;
    a.fallback = !s.feasible;
    a.uo = f + m * (s.velocity - v) / p.dt - ud;
    a
}

/// The CBF filter (docs/model.md#cbf): the net force closest to u^d's
/// that keeps every barrier within R, within ‖w‖ ≤ F_max.
fn cbf<D: Dynamics>(obs: &Observation, p: &LawParams, ud: DVec3, model: &D, solver: &mut Solver) -> Avoiding {
    let (x, v) = (obs.position, obs.velocity);
    let m = model.mass();
    solver.clear();
    for o in in_range(obs, p) {
        let b = Barrier {
            offset: x - o.center,
            relative_velocity: v - o.velocity,
            h: o.dist,
            share: if o.cooperates { 0.5 } else { 1.0 },
        };
        if let Some(h) = constraint(&b, p.cbf_pole, m) {
            solver.push(h);
        }
    }
    let mut a = Avoiding {
        active: solver.half_spaces().len() as u32,
        ..Avoiding::default()
    };
    let wd = ud - drift(model, x, v);
    if solver.admits(wd) {
        return a; // u^d keeps every barrier: u = g + u^d
    }
    let s = solver.solve(p.cbf_force_max, wd);
    a.sigma = true;
    a.fallback = !s.feasible;
    a.uo = s.point - wd;
    a
}

#[cfg(test)]
mod estimated_tests {
    use super::*;
    use crate::params::Lambda2Source;
    use crate::DynamicsModel;

    /// With the estimator the law reads nothing global: the sim's λ₂, U^d
    /// and Fiedler components may be anything, NaN included, and the
    /// command is the same to the bit.
    #[test]
    fn the_estimated_law_ignores_every_global() {
        let p = LawParams {
            lambda2: Lambda2Source::Estimated,
            estimator_degree_bound: 3.0,
            braking_energy: BrakingEnergy::Total,
            ..LawParams::default()
        };
        let model = DynamicsModel::DoubleIntegrator {
            mass: 1.0,
            damping: 0.0,
        };
        let sample = |id: u32, x: [f64; 3], fiedler: f64| RobotSample {
            position: x,
            velocity: [0.1, -0.05, 0.02],
            fiedler,
            id,
            status: 0,
            estimator: EstimatorMessage {
                x: 0.3 * f64::from(id) - 0.4,
                y1: 0.01,
                y2: 0.5,
                degree: 2,
                rounds: 7,
                ..EstimatorMessage::default()
            },
        };
        let run = |globals: SwarmGlobals, fiedler: f64| {
            let robots = [
                sample(0, [0.0, 0.0, 0.0], fiedler),
                sample(1, [1.0, 0.2, 0.0], fiedler),
                sample(2, [0.4, 0.3, 0.2], fiedler),
            ];
            let obstacles = [Obstacle {
                center: [0.3, 0.0, 0.0],
                radius: 0.0,
            }];
            let obs = Observation {
                id: 0,
                position: DVec3::ZERO,
                velocity: DVec3::new(0.1, -0.05, 0.02),
                fiedler,
                globals,
                swarm_size: 3,
                robots: &robots,
                obstacles: &obstacles,
                nearby: &[0],
                goal: None,
            };
            let mut state = ControllerState::new(1, 0);
            state.estimator.state = robots[0].estimator;
            control(&obs, &p, Avoidance::Gyroscopic, &model, &mut state)
        };
        let nan = SwarmGlobals {
            lambda2: f64::NAN,
            potential: f64::NAN,
        };
        let other = SwarmGlobals {
            lambda2: 0.7,
            potential: 12.0,
        };
        let a = run(nan, f64::NAN);
        let b = run(other, 0.25);
        assert!(a.u.is_finite() && a.sigma, "{a:?}");
        assert!(a.ud.length() > 0.0);
        assert_eq!(a.u.to_array().map(f64::to_bits), b.u.to_array().map(f64::to_bits));
        assert_eq!(a, b);
        // and the exact law does read them: NaN reaches its command
        let exact = LawParams {
            lambda2: Lambda2Source::Exact,
            ..p
        };
        let robots = [sample(0, [0.0; 3], f64::NAN), sample(1, [1.0, 0.2, 0.0], f64::NAN)];
        let obs = Observation {
            id: 0,
            position: DVec3::ZERO,
            velocity: DVec3::ZERO,
            fiedler: f64::NAN,
            globals: nan,
            swarm_size: 2,
            robots: &robots,
            obstacles: &[],
            nearby: &[],
            goal: None,
        };
        let c = control(
            &obs,
            &exact,
            Avoidance::Gyroscopic,
            &model,
            &mut ControllerState::new(1, 0),
        );
        assert!(c.u.is_nan(), "{c:?}");
    }
}

#[cfg(test)]
mod close_robot_tests {
    use super::*;
    use crate::DynamicsModel;

    /// The gyroscopic law's scan of the robots takes the close ones from
    /// the neighbourhood pass, or scans them all when more than
    /// [`CLOSE_MAX`] are close: both give the same command. Robots behind
    /// robot 0 (x'ᵀ(c − x) < 0) are never active, so adding enough of them
    /// to overflow the list changes nothing (rendezvous and connectivity
    /// off: they would count them).
    #[test]
    fn a_crowd_of_close_robots_is_scanned_whole_with_the_same_result() {
        let p = LawParams {
            k_r: 0.0,
            connectivity: false,
            ..LawParams::default()
        };
        let model = DynamicsModel::DoubleIntegrator {
            mass: 1.0,
            damping: 0.0,
        };
        let v = DVec3::new(0.3, 0.1, 0.0);
        let sample = |id: u32, x: DVec3| RobotSample {
            position: x.to_array(),
            velocity: [0.0; 3],
            fiedler: 0.0,
            id,
            status: 0,
            estimator: EstimatorMessage::default(),
        };
        // ahead of robot 0, within R: active
        let ahead: Vec<RobotSample> = (1..=4u32)
            .map(|i| {
                sample(
                    i,
                    DVec3::new(0.25 + 0.05 * f64::from(i), 0.1 * f64::from(i) - 0.25, 0.05),
                )
            })
            .collect();
        // behind it, as close: never active
        let behind: Vec<RobotSample> = (0..CLOSE_MAX as u32)
            .map(|i| {
                let a = f64::from(i) * 0.4;
                sample(10 + i, DVec3::new(-0.3, 0.3 * a.cos(), 0.3 * a.sin()))
            })
            .collect();
        let command = |robots: &[RobotSample]| {
            let obs = Observation {
                id: 0,
                position: DVec3::ZERO,
                velocity: v,
                fiedler: 0.0,
                globals: SwarmGlobals::default(),
                swarm_size: robots.len() + 1,
                robots,
                obstacles: &[],
                nearby: &[],
                goal: None,
            };
            let sums = NeighbourSums::of(&obs, &p, &Connectivity::of(&obs, &p, &Estimator::new(1, 0)), None);
            let mut state = ControllerState::new(1, 0);
            (
                control(&obs, &p, Avoidance::Gyroscopic, &model, &mut state),
                sums.n_close,
            )
        };
        let (listed, n_listed) = command(&ahead);
        let crowd: Vec<RobotSample> = ahead.iter().chain(&behind).copied().collect();
        let (scanned, n_crowd) = command(&crowd);
        assert_eq!(n_listed, ahead.len());
        assert!(n_crowd > CLOSE_MAX, "{n_crowd} close");
        assert_eq!(listed.active, 4, "every robot ahead is active");
        assert_eq!(listed.b, scanned.b);
        assert_eq!(listed.ua, scanned.ua);
        assert_eq!(listed.u, scanned.u);
        assert_eq!(listed.active, scanned.active);
    }
}
