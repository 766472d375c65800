//! Proves on random states what the law must satisfy, each against something this file
//! computes on its own from the observation (docs/model.md#desired-control,
//! #collision-avoidance, #distortion), never by calling or retyping the law's code:
//! u_d from the rendezvous sum over N_i and the damping (connectivity off), σ_i and |A_i|
//! from the obstacles and robots, u = g + u_d + u^a + b (and u = g + u_d when σ = 0),
//! δ = 1 when σ = 0, u^a·x' = 0 (26), b·x' ≤ 0 (22), ‖u^a‖ = K_g, a single active
//! obstacle's braking along −n̂ with ‖b‖ ≥ γ, and (25) by the property that makes it the
//! projection: among the unit vectors ⊥ x', u^a/K_g is the one that disturbs u^t least.
//! Hand-built states check u_d and δ (79) against closed forms.

use glam::DVec3;
use gyroswarm_law::gyroscopic::GyroCase;
use gyroswarm_law::{control, Avoidance, ControllerState, Dynamics, DynamicsModel, LawParams, Observation};
use proptest::prelude::*;
use shared_types::{Obstacle, RobotSample, RobotStatus, SwarmGlobals};

fn vec3(r: f64) -> impl Strategy<Value = DVec3> {
    (-r..r, -r..r, -r..r).prop_map(|(x, y, z)| DVec3::new(x, y, z))
}

fn sample(id: u32, x: DVec3, v: DVec3, f: f64) -> RobotSample {
    RobotSample {
        position: x.to_array(),
        velocity: v.to_array(),
        fiedler: f,
        id,
        status: RobotStatus::Active.code(),
        estimator: Default::default(),
    }
}

fn lost(mut s: RobotSample) -> RobotSample {
    s.status = RobotStatus::Lost.code();
    s
}

/// u_d of robot `robots[0]` with connectivity off, docs/model.md#desired-control:
/// −2 K_r Σ_{j ∈ N_i} (x_i − x_j) − K_d x'_i, N_i the other robots within R_s that are
/// not lost. Returns it with the size of its terms (for a tolerance).
fn u_d_without_connectivity(robots: &[RobotSample], p: &LawParams) -> (DVec3, f64) {
    let xi = DVec3::from_array(robots[0].position);
    let vi = DVec3::from_array(robots[0].velocity);
    let mut sum = DVec3::ZERO;
    let mut size = p.k_d * vi.length();
    for r in &robots[1..] {
        let d = xi - DVec3::from_array(r.position);
        if r.status == RobotStatus::Active.code() && d.length() <= p.comm_radius {
            sum += d;
            size += 2.0 * p.k_r * d.length();
        }
    }
    (-2.0 * p.k_r * sum - p.k_d * vi, size)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn gyroscopic_law_invariants(
        v in vec3(2.0),
        others in proptest::collection::vec((vec3(3.0), vec3(1.0), 0u8..4), 1..5),
        obstacles in proptest::collection::vec(vec3(0.8), 0..30),
        lambda2 in 0.02f64..3.0,
        potential in 0.0f64..50.0,
        fied in proptest::collection::vec(-1.0f64..1.0, 6),
        connectivity in any::<bool>(),
        angles in proptest::collection::vec(0.0f64..std::f64::consts::TAU, 4),
    ) {
        let p = LawParams {
            connectivity,
            // smaller than the spread of the others (up to 5.2 m away), so N_i is a real choice
            comm_radius: 3.5,
            ..LawParams::default()
        };
        let model = DynamicsModel::DoubleIntegrator { mass: 1.0, damping: 0.1 };
        let x = DVec3::ZERO;
        let mut robots = vec![sample(0, x, v, fied[0])];
        for (k, (xo, vo, status)) in others.iter().enumerate() {
            let s = sample(k as u32 + 1, *xo, *vo, fied[k + 1]);
            // one in four is lost: an obstacle, not a neighbour
            robots.push(if *status == 0 { lost(s) } else { s });
        }
        let obs_table: Vec<Obstacle> = obstacles
            .iter()
            .map(|c| Obstacle { center: c.to_array(), radius: 0.0 })
            .collect();
        let nearby: Vec<u32> = (0..obs_table.len() as u32).collect();
        let obs = Observation {
            id: 0,
            position: x,
            velocity: v,
            fiedler: fied[0],
            globals: SwarmGlobals { lambda2, potential },
            swarm_size: robots.len(),
            robots: &robots,
            obstacles: &obs_table,
            nearby: &nearby,
            goal: None,
        };
        let mut state = ControllerState::new(7, 0);
        let c = control(&obs, &p, Avoidance::Gyroscopic, &model, &mut state);
        let scale = 1.0 + c.ud.length() + c.b.length() + p.k_g;
        // (26): the gyroscopic force does no work.
        prop_assert!(c.ua.dot(v).abs() <= 1e-12 * scale * (1.0 + v.length()), "ua·v = {}", c.ua.dot(v));
        // (22): braking never adds energy.
        prop_assert!(c.b.dot(v) <= 1e-12 * scale * (1.0 + v.length()), "b·v = {}", c.b.dot(v));

        // (5)-(7) from the inputs: an obstacle (static, or another robot, lost or not) is
        // active iff its clearance is ≤ R and x'·(c − x) ≥ 0.
        let rr = p.robot_radius;
        let mut active = Vec::new(); // (n̂, ‖n⁰‖) of each active obstacle
        let centres = obstacles.iter().map(|c| (*c, 0.0)).chain(others.iter().map(|o| (o.0, rr)));
        for (centre, radius) in centres {
            let off = centre - x;
            // coincident centres: no n̂, so no obstacle (docs/model.md#collision-avoidance)
            if off.length() <= 1e-12 {
                continue;
            }
            if off.length() - radius - rr <= p.sensing_radius && v.dot(off) >= 0.0 {
                active.push((off.normalize(), off.length() - radius - rr));
            }
        }
        let sigma = !active.is_empty();
        prop_assert_eq!(c.active as usize, active.len());
        prop_assert_eq!(c.sigma, sigma);

        let g = model.gravity(x);
        // u^t: this test's u_d where it has one (connectivity off), else the law's
        let ut = if connectivity {
            c.ud
        } else {
            let (ud, size) = u_d_without_connectivity(&robots, &p);
            prop_assert!((c.ud - ud).length() <= 1e-12 * (size + 1e-300), "u_d {} vs {}", c.ud, ud);
            ud
        };
        if !sigma {
            prop_assert_eq!((c.ua, c.b), (DVec3::ZERO, DVec3::ZERO));
            // (79): nothing added, nothing distorted
            if ut.length() > 1e-6 {
                prop_assert_eq!(c.delta, Some(1.0));
            }
        }
        if !connectivity {
            // (9) with this test's u_d: nothing else enters u
            prop_assert!((c.u - (g + ut + c.ua + c.b)).length() <= 1e-12 * scale, "u = {}", c.u);
            if let Some(d) = c.delta {
                // (79) from the applied u and this test's u_d
                prop_assert!((d * ut.length() - (c.u - g).length()).abs() <= 1e-12 * scale, "δ = {}", d);
            }
        }
        if !sigma {
            return Ok(());
        }
        // a single active obstacle: b = β n̂ with β = −γ (v + e^{−v}) ≤ −γ, where
        // γ = 2 (K̄ + U^d)/‖n⁰‖ (48) and v + e^{−v} ∈ [1, 1 + v] for v ≥ 0
        if let [(n_hat, n0)] = active[..] {
            let gamma = 2.0 * (0.5 * p.mass * p.v_max * p.v_max + potential) / n0.max(1e-9);
            let nb = c.b.length();
            prop_assert!((c.b + nb * n_hat).length() <= 1e-12 * nb, "b = {} not along −n̂ = {}", c.b, -n_hat);
            prop_assert!(nb >= gamma * (1.0 - 1e-12), "‖b‖ = {} < γ = {}", nb, gamma);
            prop_assert!(nb <= gamma * (1.0 + v.length()) * (1.0 + 1e-12), "‖b‖ = {}, γ = {}", nb, gamma);
        }
        if ut.length() > 0.0 {
            prop_assert!((c.ua.length() - p.k_g).abs() <= 1e-12 * p.k_g, "|ua| = {}", c.ua.length());
        }
        // (25) regular case (x' ≠ 0, u^t well away from ∥ x'): among the unit vectors ŵ ⊥ x',
        // u^a/K_g maximizes ŵ·u^t, and the maximum is ‖ψ‖ = √(‖u^t‖² − (u^t·x̂')²).
        let vh = v.normalize();
        let psi2 = ut.length_squared() - ut.dot(vh).powi(2);
        if psi2 > (1e-6 * ut.length()).powi(2) {
            prop_assert_eq!(c.gyro_case, Some(GyroCase::Velocity));
            let along = c.ua.dot(ut);
            prop_assert!(along >= 0.0, "u^a·u^t = {}", along);
            prop_assert!(
                ((along / p.k_g).powi(2) - psi2).abs() <= 1e-12 * ut.length_squared(),
                "u^a·u^t = {} vs K_g‖ψ‖ = {}", along, p.k_g * psi2.sqrt()
            );
            let (e1, e2) = vh.any_orthonormal_pair();
            for a in &angles {
                let w = a.cos() * e1 + a.sin() * e2;
                prop_assert!(along >= p.k_g * w.dot(ut) - 1e-12 * p.k_g * ut.length(), "ŵ = {} does better", w);
            }
        }
    }

    #[test]
    fn braking_term_never_adds_energy(gamma in 0.0f64..100.0, v in vec3(5.0), n in vec3(1.0)) {
        prop_assume!(n.length() > 1e-6);
        let nh = n.normalize();
        // an active obstacle: x'ᵀ n ≥ 0
        let v = if v.dot(nh) < 0.0 { -v } else { v };
        let b = gyroswarm_law::braking::braking_term(gamma, v, nh);
        prop_assert!(b.dot(v) <= 0.0);
    }
}

fn observe<'a>(
    robots: &'a [RobotSample],
    obstacles: &'a [Obstacle],
    nearby: &'a [u32],
    potential: f64,
) -> Observation<'a> {
    Observation {
        id: 0,
        position: DVec3::from_array(robots[0].position),
        velocity: DVec3::from_array(robots[0].velocity),
        fiedler: robots[0].fiedler,
        globals: SwarmGlobals {
            lambda2: 1.0,
            potential,
        },
        swarm_size: robots.len(),
        robots,
        obstacles,
        nearby,
        goal: None,
    }
}

#[test]
fn u_d_in_closed_form_two_robots_at_rest_and_one_moving_alone() {
    // K_r = 0.005, K_d = 0.4, R_s = 6, R = 0.5, connectivity off
    let p = LawParams {
        connectivity: false,
        ..LawParams::default()
    };
    let model = DynamicsModel::DoubleIntegrator {
        mass: 1.0,
        damping: 0.0,
    };
    // robots at ∓1.5 x̂ at rest, a third 7 m away (outside R_s): u_d,0 = −2 K_r (x_0 − x_1)
    // = −2·0.005·(−3 x̂) = 0.03 x̂; 2.9 m of clearance, so nothing is active
    let robots = [
        sample(0, DVec3::new(-1.5, 0.0, 0.0), DVec3::ZERO, 0.0),
        sample(1, DVec3::new(1.5, 0.0, 0.0), DVec3::ZERO, 0.0),
        sample(2, DVec3::new(-1.5, 7.0, 0.0), DVec3::ZERO, 0.0),
    ];
    let c = control(
        &observe(&robots, &[], &[], 0.1),
        &p,
        Avoidance::Gyroscopic,
        &model,
        &mut ControllerState::new(1, 0),
    );
    assert!((c.ud - DVec3::new(0.03, 0.0, 0.0)).length() < 1e-16, "{}", c.ud);
    assert!(!c.sigma);
    assert_eq!(c.u, c.ud, "no gravity, no avoidance");
    assert_eq!(c.delta, Some(1.0), "σ = 0: δ = 1 exactly");

    // moving at v with its only neighbours lost (2 m away) or out of R_s (6.5 m):
    // u_d = −K_d v = −0.4 (0.5, −0.25, 1) = (−0.2, 0.1, −0.4)
    let v = DVec3::new(0.5, -0.25, 1.0);
    let robots = [
        sample(0, DVec3::ZERO, v, 0.0),
        lost(sample(1, DVec3::new(2.0, 0.0, 0.0), DVec3::ZERO, 0.0)),
        sample(2, DVec3::new(0.0, 6.5, 0.0), DVec3::ZERO, 0.0),
    ];
    let c = control(
        &observe(&robots, &[], &[], 0.1),
        &p,
        Avoidance::Gyroscopic,
        &model,
        &mut ControllerState::new(1, 0),
    );
    assert!((c.ud - DVec3::new(-0.2, 0.1, -0.4)).length() < 1e-16, "{}", c.ud);
    assert_eq!((c.sigma, c.delta), (false, Some(1.0)));
}

#[test]
fn delta_in_closed_form_at_rest_next_to_one_obstacle() {
    // docs/model.md#distortion. At rest, a point obstacle at 0.3 x̂ (clearance n⁰ = 0.25 with
    // r_robot = 0.05) is active. With U^d = 2, K̄ = 0.5: γ = 2 (0.5 + 2)/0.25 = 20, b = −20 x̂.
    // A neighbour at −3 ŷ gives u_d = −2·0.005·3 ŷ = −0.03 ŷ ⊥ n̂, so u^a = K_g û_d = −0.1 ŷ and
    // δ = √((‖u_d‖ + K_g)² + γ²)/‖u_d‖ = √(0.13² + 20²)/0.03 = 666.680749851248.
    let p = LawParams {
        connectivity: false,
        ..LawParams::default()
    };
    let model = DynamicsModel::DoubleIntegrator {
        mass: 1.0,
        damping: 0.0,
    };
    let robots = [
        sample(0, DVec3::ZERO, DVec3::ZERO, 0.0),
        sample(1, DVec3::new(0.0, -3.0, 0.0), DVec3::ZERO, 0.0),
    ];
    let obstacles = [Obstacle {
        center: [0.3, 0.0, 0.0],
        radius: 0.0,
    }];
    let c = control(
        &observe(&robots, &obstacles, &[0], 2.0),
        &p,
        Avoidance::Gyroscopic,
        &model,
        &mut ControllerState::new(1, 0),
    );
    assert!(c.sigma);
    assert!((c.u - DVec3::new(-20.0, -0.13, 0.0)).length() < 1e-12, "{}", c.u);
    let delta = c.delta.unwrap();
    assert!((delta - 666.680749851248).abs() < 1e-9, "δ = {delta}");
}

#[test]
fn active_obstacle_at_rest_brakes_with_gamma_and_steers_by_n_i() {
    // At rest (docs/model.md#collision-avoidance): x' = 0 makes every obstacle within R
    // active, braking pushes with magnitude γ and u^g uses φ = n_i.
    let p = LawParams::default();
    let model = DynamicsModel::DoubleIntegrator {
        mass: 1.0,
        damping: 0.0,
    };
    let robots = [
        sample(0, DVec3::ZERO, DVec3::ZERO, 0.5),
        sample(1, DVec3::new(3.0, 1.0, 0.0), DVec3::ZERO, -0.5),
    ];
    let obstacles = [Obstacle {
        center: [0.3, 0.0, 0.0],
        radius: 0.0,
    }];
    let obs = Observation {
        id: 0,
        position: DVec3::ZERO,
        velocity: DVec3::ZERO,
        fiedler: 0.5,
        globals: SwarmGlobals {
            lambda2: 1.0,
            potential: 2.0,
        },
        swarm_size: 2,
        robots: &robots,
        obstacles: &obstacles,
        nearby: &[0],
        goal: None,
    };
    let mut state = ControllerState::new(1, 0);
    let c = control(&obs, &p, Avoidance::Gyroscopic, &model, &mut state);
    assert!(c.sigma);
    let n0 = 0.3 - p.robot_radius;
    let gamma = 2.0 * (p.k_bar() + 2.0) / n0;
    assert!((c.b - DVec3::new(-gamma, 0.0, 0.0)).length() < 1e-12, "{}", c.b);
    assert_eq!(c.gyro_case, Some(gyroswarm_law::gyroscopic::GyroCase::AtRest));
    assert!(c.ua.x.abs() < 1e-15, "u^g ⊥ n_i = x̂: {}", c.ua);
}
