//! Proves on random states the invariants of docs/model.md#invariants: u^a·x' = 0 (26),
//! b·x' ≤ 0 (22), ‖u^a‖ = K_g whenever σ = 1 and u^t ≠ 0, and u^a along the
//! projection of u^t onto the plane ⊥ x' (25).

use glam::DVec3;
use gyroswarm_law::{control, Avoidance, ControllerState, DynamicsModel, LawParams, Observation};
use proptest::prelude::*;
use shared_types::{Obstacle, RobotSample, SwarmGlobals};

fn vec3(r: f64) -> impl Strategy<Value = DVec3> {
    (-r..r, -r..r, -r..r).prop_map(|(x, y, z)| DVec3::new(x, y, z))
}

fn sample(id: u32, x: DVec3, v: DVec3, f: f64) -> RobotSample {
    RobotSample {
        position: x.to_array(),
        velocity: v.to_array(),
        fiedler: f,
        id,
        status: 0,
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn gyroscopic_law_invariants(
        v in vec3(2.0),
        others in proptest::collection::vec((vec3(3.0), vec3(1.0)), 1..5),
        obstacles in proptest::collection::vec(vec3(0.8), 0..30),
        lambda2 in 0.02f64..3.0,
        potential in 0.0f64..50.0,
        fied in proptest::collection::vec(-1.0f64..1.0, 6),
    ) {
        let p = LawParams::default();
        let model = DynamicsModel::DoubleIntegrator { mass: 1.0, damping: 0.1 };
        let x = DVec3::ZERO;
        let mut robots = vec![sample(0, x, v, fied[0])];
        for (k, (xo, vo)) in others.iter().enumerate() {
            robots.push(sample(k as u32 + 1, *xo, *vo, fied[k + 1]));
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
        };
        let mut state = ControllerState::new(7, 0);
        let c = control(&obs, &p, Avoidance::Gyroscopic, &model, &mut state);
        let scale = 1.0 + c.ud.length() + c.b.length() + p.k_g;
        // (26): the gyroscopic force does no work.
        prop_assert!(c.ua.dot(v).abs() <= 1e-12 * scale * (1.0 + v.length()), "ua·v = {}", c.ua.dot(v));
        // (22): braking never adds energy.
        prop_assert!(c.b.dot(v) <= 1e-12 * scale * (1.0 + v.length()), "b·v = {}", c.b.dot(v));
        if c.sigma {
            if c.ud.length() > 0.0 {
                prop_assert!((c.ua.length() - p.k_g).abs() <= 1e-12 * p.k_g, "|ua| = {}", c.ua.length());
            }
            // (25): along the projection of u^t onto the plane ⊥ x'.
            if let Some(vh) = v.try_normalize() {
                let w = c.ud - c.ud.dot(vh) * vh;
                if w.length() > 1e-9 * c.ud.length() {
                    let expect = p.k_g * w.normalize();
                    prop_assert!((c.ua - expect).length() <= 1e-9 * p.k_g, "{} vs {}", c.ua, expect);
                }
            }
            prop_assert_eq!(c.uo, c.ua + c.b);
        } else {
            prop_assert_eq!(c.uo, DVec3::ZERO);
        }
        // (9) and (79).
        prop_assert_eq!(c.u, c.gravity + c.ud + c.uo);
        if let Some(d) = c.delta {
            prop_assert!((d - (c.ud + c.uo).length() / c.ud.length()).abs() <= 1e-12 * d.max(1.0));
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
