//! Cross-checks our ORCA-3D (`orca::half_space` per neighbour, then
//! `orca::safe_velocity`) against dodgy_3d, an independent f32 Rust port of
//! RVO2-3D, on seeded random agent-only cases: one robot and 1–8
//! neighbouring agents (none exactly on the cone's axis: the inputs are
//! random), random velocities, preferred velocity, v_max, τ and time step.
//!
//! The inputs are drawn as f32 and handed to us converted exactly to f64, so
//! the two see the same numbers and differ only by dodgy's f32 arithmetic.
//! Three checks per case, each within a tolerance sized to f32 rounding:
//!
//! 1. every half-space: ours against dodgy's plane (its `debug` feature);
//! 2. the solve alone: our `Solver` on dodgy's own planes against dodgy's
//!    velocity;
//! 3. end to end: our velocity against dodgy's.
//!
//! **Responsibility.** RVO2-3D (Agent.cc, computeNewVelocity) always takes
//! `plane.point = velocity_ + 0.5 * u`, and so do we with responsibility ½.
//! dodgy_3d (lib.rs, get_plane_for_neighbour) takes the share
//! r_self/(r_self + r_other) only while the relative velocity is inside the
//! velocity obstacle (or the two overlap) and the whole of u (1) when it is
//! outside: there its half-space reaches the obstacle's boundary instead of
//! half-way to it. That is dodgy's departure from RVO2-3D (and from the ORCA
//! paper), not ours; we match it here by giving our `half_space`
//! responsibility 1 exactly where dodgy does (outside the obstacle: our own
//! half-space at ½ does not exclude the current velocity, and no overlap),
//! and ½ (dodgy's 1/(1+1)) elsewhere. The test also counts how many answers
//! RVO2-3D's constant ½ would change.
//!
//! **Tolerances.** f32's unit ε₃₂ = 2⁻²³ ≈ 1.2e-7. The one ill-conditioned
//! step is the cone's tangent, t = (b + √(b² − a c))/a: the discriminant
//! |p×v|² r²/(|p|² − r²) is a difference of terms of size |p|²|v|², so its
//! relative rounding error is ≈ ε₃₂ κ with κ = 2(|p|² − r²)/(r² sin²θ) +
//! (|p|²/r²)(1 + |p|²/(|p|² − r²)) (θ the angle between the relative
//! position p and velocity v), which the normal and offset inherit; the
//! cut-off sphere's and the overlap's normal w/‖w‖ have κ = (‖v‖ + ‖p‖/h)/‖w‖
//! (h = τ or the time step). The solve then divides by the sine of the angle
//! between two binding constraints where it intersects them (a gain g, see
//! [`binding`]). Each check allows a small constant times these first-order
//! estimates (`PLANE_C`, `LP_C`, `E2E_C`, with the worst measured fraction
//! printed); near the cone's axis κ grows as 1/sin²θ, f32 is no longer
//! accurate there, and the end-to-end bound says so (its quantiles are
//! printed; at most 5% of the cases may have one above 1e-2 of the scale).

use dodgy_3d::{Agent, AvoidanceOptions, Vec3};
use glam::DVec3;
use gyroswarm_law::halfspace::{HalfSpace, Solver};
use gyroswarm_law::orca::{half_space, safe_velocity, Neighbour, OrcaInput, OrcaVelocity};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::borrow::Cow;

const EPS32: f64 = f32::EPSILON as f64;
/// A half-space's normal within PLANE_C ε₃₂ (1 + κ) of dodgy's, its offset
/// n̂·point within PLANE_C ε₃₂ (1 + κ) S_k (S_k: the size of the velocities
/// it is computed from, [`condition`]). Measured worst: 0.6 ε₃₂ (1 + κ).
const PLANE_C: f64 = 4.0;
/// The solve alone, on dodgy's planes: within LP_C ε₃₂ S (1 + g), S the
/// largest of v_max, ‖v_pref‖ and the planes' points (f32's incremental LP
/// chains some tens of operations through three levels). Measured worst:
/// 3.3 ε₃₂ S (1 + g).
const LP_C: f64 = 16.0;
/// End to end: within E2E_C ε₃₂ S (1 + g)(1 + κ_max), κ_max over the binding
/// half-spaces, S the largest of v_max, ‖v_pref‖ and the S_k. Measured
/// worst: 0.8 ε₃₂ S (1 + g)(1 + κ_max).
const E2E_C: f64 = 4.0;
const CASES: usize = 20_000;

fn in_ball(rng: &mut ChaCha8Rng, r: f32) -> [f32; 3] {
    loop {
        let v: [f32; 3] = [
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ];
        if v.iter().map(|x| x * x).sum::<f32>() <= 1.0 {
            return v.map(|x| x * r);
        }
    }
}

fn f64v(a: Vec3) -> DVec3 {
    let [x, y, z] = a.to_array();
    DVec3::new(f64::from(x), f64::from(y), f64::from(z))
}

struct Case {
    me: Agent,
    neighbours: Vec<Agent>,
    preferred: Vec3,
    max_speed: f32,
    horizon: f32,
    time_step: f32,
}

/// Neighbours within 4 m at random velocities, and half of them within 2 m
/// on a collision course: their velocity relative to ours points at them,
/// off their centre by 0.3–0.9 of the combined radius, so that our relative
/// velocity is inside their velocity obstacle without being near its axis
/// (where f32 loses the cone's tangent: module doc).
fn case(rng: &mut ChaCha8Rng) -> Case {
    let agent = |rng: &mut ChaCha8Rng, centre: Vec3, spread: f32| Agent {
        position: centre + Vec3::from_array(in_ball(rng, spread)),
        velocity: Vec3::from_array(in_ball(rng, 2.0)),
        radius: rng.random_range(0.1..0.5),
        avoidance_responsibility: 1.0,
    };
    let me = agent(rng, Vec3::ZERO, 1.0);
    let k = rng.random_range(1..=8usize);
    let neighbours = (0..k)
        .map(|_| {
            if rng.random_bool(0.5) {
                return agent(rng, me.position, 4.0);
            }
            let mut n = agent(rng, me.position, 2.0);
            let p = n.position - me.position;
            let e1 = p.any_orthonormal_vector();
            let e2 = p.normalize_or_zero().cross(e1);
            let phi: f32 = rng.random_range(0.0..std::f32::consts::TAU);
            let across = phi.cos() * e1 + phi.sin() * e2;
            let aim = p + rng.random_range(0.3..0.9) * (me.radius + n.radius) * across;
            n.velocity = me.velocity - rng.random_range(0.2..3.0) * aim.normalize_or_zero();
            n
        })
        .collect();
    Case {
        me,
        neighbours,
        preferred: Vec3::from_array(in_ball(rng, 3.0)),
        max_speed: rng.random_range(0.5..3.0),
        horizon: rng.random_range(0.5..5.0),
        time_step: rng.random_range(0.01..0.2),
    }
}

/// Which of RVO2-3D's three constructions a neighbour takes.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Branch {
    Cone,
    CutOff,
    Overlap,
}

/// The construction, its condition κ and the size S_k of what it is
/// computed from (module doc), in f64 from the inputs.
fn condition(x: DVec3, v: DVec3, n: &Neighbour, dt: f64) -> (Branch, f64, f64) {
    let p = n.position - x;
    let rv = v - n.velocity;
    let (p2, r) = (p.length_squared(), n.combined_radius);
    let r2 = r * r;
    let size = |h: f64| v.length() + rv.length() + (p.length() + r) / h;
    if p2 <= r2 {
        let w = rv - p / dt;
        return (Branch::Overlap, (rv.length() + p.length() / dt) / w.length(), size(dt));
    }
    let w = rv - p / n.horizon;
    let dot = w.dot(p);
    if dot < 0.0 && dot * dot > r2 * w.length_squared() {
        let kappa = (rv.length() + p.length() / n.horizon) / w.length();
        (Branch::CutOff, kappa, size(n.horizon))
    } else {
        let sin2 = p.cross(rv).length_squared() / (p2 * rv.length_squared());
        let kappa = 2.0 * (p2 - r2) / (r2 * sin2) + p2 / r2 * (1.0 + p2 / (p2 - r2));
        (Branch::Cone, kappa, size(n.horizon))
    }
}

/// Which half-spaces bind at the solution `sol` (those within their
/// `slack` of the binding level: 0, or where infeasible the largest
/// violation) and the gain of rounding through the solve there: 1/sin of
/// the smallest angle between two binding constraints (two planes, parallel
/// or antiparallel, or a plane and the ball's normal where ‖w‖ = R), which
/// the incremental LP divides by when it intersects them; 0 if fewer than
/// two bind.
fn binding(planes: &[HalfSpace], slacks: &[f64], sol: &OrcaVelocity, radius: f64) -> (f64, Vec<bool>) {
    let w = sol.velocity;
    let level = if sol.feasible {
        0.0
    } else {
        planes.iter().map(|h| h.violation(w)).fold(f64::NEG_INFINITY, f64::max)
    };
    let binds: Vec<bool> = planes
        .iter()
        .zip(slacks)
        .map(|(h, s)| h.violation(w) >= level - s)
        .collect();
    let mut normals: Vec<DVec3> = planes
        .iter()
        .zip(&binds)
        .filter(|(_, &b)| b)
        .map(|(h, _)| h.normal)
        .collect();
    // the ball's circle on a plane (feasible); where infeasible the ball
    // meets the equal-violation planes of RVO2-3D's linearProgram4, not
    // these, and a lone plane beyond the ball gives w = R n̂: no division
    let ball_slack = slacks.iter().copied().fold(0.0, f64::max);
    if sol.feasible && w.length() >= radius - ball_slack {
        normals.push(-w.normalize_or_zero());
    }
    let mut gain = 0.0f64;
    for (i, a) in normals.iter().enumerate() {
        for b in &normals[..i] {
            gain = gain.max(1.0 / a.cross(*b).length());
        }
    }
    (gain, binds)
}

#[test]
fn orca_matches_dodgy_3d() {
    let mut rng = ChaCha8Rng::seed_from_u64(0x000d_d93d);
    let mut solver = Solver::with_capacity(8);
    let mut branches = [0usize; 3];
    let (mut inside, mut outside) = (0usize, 0usize);
    let (mut feasible, mut infeasible) = (0usize, 0usize);
    let (mut agreed, mut rvo2_half_differs) = (0usize, 0usize);
    let mut bounds = Vec::with_capacity(CASES);
    let (mut worst_plane, mut worst_lp, mut worst_e2e) = (0.0f64, 0.0f64, 0.0f64);
    for index in 0..CASES {
        let c = case(&mut rng);
        let cows: Vec<Cow<'_, Agent>> = c.neighbours.iter().map(Cow::Borrowed).collect();
        let options = AvoidanceOptions {
            time_horizon: c.horizon,
        };
        let (theirs, planes) =
            c.me.compute_avoiding_velocity_with_debug(&cows, c.preferred, c.max_speed, c.time_step, &options);
        let theirs = f64v(theirs);
        let x = f64v(c.me.position);
        let v = f64v(c.me.velocity);
        let dt = f64::from(c.time_step);
        let input = OrcaInput {
            preferred: f64v(c.preferred),
            max_speed: f64::from(c.max_speed),
        };
        let ctx = || {
            format!(
                "case {index}: me {:?} neighbours {:?} pref {} vmax {} tau {} dt {}",
                c.me, c.neighbours, c.preferred, c.max_speed, c.horizon, c.time_step
            )
        };

        // 1. the half-spaces
        solver.clear();
        let mut halves = Vec::with_capacity(c.neighbours.len());
        let mut matched = Vec::with_capacity(c.neighbours.len());
        let mut errors = Vec::with_capacity(c.neighbours.len());
        let mut scale = input.max_speed.max(input.preferred.length());
        for (n, plane) in c.neighbours.iter().zip(&planes) {
            let mut nb = Neighbour {
                position: f64v(n.position),
                velocity: f64v(n.velocity),
                combined_radius: f64::from(c.me.radius) + f64::from(n.radius),
                responsibility: 0.5,
                horizon: f64::from(c.horizon),
            };
            let half = half_space(x, v, &nb, dt).unwrap();
            halves.push(half);
            let (branch, kappa, size) = condition(x, v, &nb, dt);
            branches[branch as usize] += 1;
            // dodgy's share: ½ inside the obstacle or overlapping, 1 outside
            let mut h = half;
            if branch != Branch::Overlap && half.violation(v) <= 0.0 {
                outside += 1;
                nb.responsibility = 1.0;
                h = half_space(x, v, &nb, dt).unwrap();
            } else {
                inside += 1;
            }
            let (tn, tp) = (f64v(plane.normal), f64v(plane.point));
            let bound = PLANE_C * EPS32 * (1.0 + kappa);
            let dn = (h.normal - tn).length();
            let doff = (h.normal.dot(h.point) - tn.dot(tp)).abs();
            assert!(
                dn <= bound && doff <= bound * size,
                "{}: {branch:?} κ {kappa:e}: ours {h:?} dodgy {plane:?}: |Δn| {dn:e} |Δoffset| {doff:e}",
                ctx()
            );
            worst_plane = worst_plane.max((dn / bound).max(doff / (bound * size)));
            errors.push((kappa, bound * size));
            matched.push(h);
            scale = scale.max(size);
            solver.push(h);
        }
        let ours = safe_velocity(&mut solver, &input);
        if ours.feasible {
            feasible += 1;
        } else {
            infeasible += 1;
        }

        // 2. the solve alone, on dodgy's planes
        solver.clear();
        let mut lp_scale = input.max_speed.max(input.preferred.length());
        for plane in &planes {
            let h = HalfSpace {
                point: f64v(plane.point),
                normal: f64v(plane.normal),
            };
            lp_scale = lp_scale.max(h.point.length());
            solver.push(h);
        }
        let on_theirs = safe_velocity(&mut solver, &input);
        let slacks: Vec<f64> = errors.iter().map(|(_, e)| e + LP_C * EPS32 * lp_scale).collect();
        let (gain, _) = binding(solver.half_spaces(), &slacks, &on_theirs, input.max_speed);
        let bound = LP_C * EPS32 * lp_scale * (1.0 + gain);
        let err = (on_theirs.velocity - theirs).length();
        assert!(
            err <= bound,
            "{}: our solve on dodgy's planes {on_theirs:?}, dodgy {theirs:?}: |Δ| {err:e} > {bound:e} (gain {gain})",
            ctx()
        );
        worst_lp = worst_lp.max(err / bound);

        // 3. end to end: the errors of the planes that bind, through the
        // solve's gain
        let slacks: Vec<f64> = errors.iter().map(|(_, e)| 2.0 * e + LP_C * EPS32 * scale).collect();
        let (gain, bound_kappa) = binding(&matched, &slacks, &ours, input.max_speed);
        let kappa_max = errors
            .iter()
            .zip(&bound_kappa)
            .filter(|(_, &b)| b)
            .map(|((k, _), _)| *k)
            .fold(0.0, f64::max);
        let bound = E2E_C * EPS32 * scale * (1.0 + gain) * (1.0 + kappa_max);
        let err = (ours.velocity - theirs).length();
        assert!(
            err <= bound,
            "{}: ours {ours:?} dodgy {theirs:?}: |Δ| {err:e} > {bound:e} (gain {gain}, κ_max {kappa_max:e})",
            ctx()
        );
        worst_e2e = worst_e2e.max(err / bound);
        agreed += 1;
        bounds.push(bound / scale);

        // RVO2-3D's constant ½: how often dodgy's share changes the answer
        solver.clear();
        for h in &halves {
            solver.push(*h);
        }
        if (safe_velocity(&mut solver, &input).velocity - theirs).length() > bound {
            rvo2_half_differs += 1;
        }
    }
    bounds.sort_by(f64::total_cmp);
    let quantile = |q: f64| bounds[((bounds.len() - 1) as f64 * q) as usize];
    // a bound above 1e-2 of the scale no longer tells a wrong plane from f32 rounding
    let weak = bounds.iter().filter(|&&b| b > 1e-2).count();
    eprintln!(
        "orca vs dodgy_3d, {CASES} cases: {agreed} agreed; end-to-end bound / scale: median {:.1e}, 90% {:.1e}, \
         99% {:.1e}, above 1e-2 in {weak}; feasible {feasible}, infeasible (least-worst) {infeasible}; \
         half-spaces: cone {}, cut-off sphere {}, overlap {}; inside the obstacle {inside}, outside {outside}; \
         worst |Δ| / bound: planes {worst_plane:.3}, solve alone {worst_lp:.3}, end to end {worst_e2e:.3}; \
         RVO2-3D's constant ½ would change dodgy's answer in {rvo2_half_differs}",
        quantile(0.5),
        quantile(0.9),
        quantile(0.99),
        branches[0],
        branches[1],
        branches[2]
    );
    assert!(infeasible >= 50, "too few infeasible cases: {infeasible}");
    assert!(feasible >= CASES / 2, "too few feasible cases: {feasible}");
    assert!(
        branches.iter().all(|&b| b >= 100),
        "a construction is barely exercised: {branches:?}"
    );
    assert!(inside >= 1000 && outside >= 1000, "inside {inside}, outside {outside}");
    assert!(weak <= CASES / 20, "too many weakly checked cases: {weak}");
}
