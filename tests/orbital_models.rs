//! Proves the spacecraft models against independent solutions: `hill`
//! against the closed-form Clohessy–Wiltshire solution, and `kristiansen`
//! against two Kepler orbits propagated in the inertial frame.

use glam::DVec3;
use gyroswarm_law::dynamics::MU_EARTH;
use gyroswarm_law::DynamicsModel;
use sim_process::engine::physics::{rk4, step_zoh, State};

const R_ORBIT: f64 = 6.778e6;

/// Clohessy–Wiltshire closed form, x radial, y along-track, z normal.
fn cw(n: f64, s0: State, t: f64) -> State {
    let (x0, y0, z0) = (s0.x.x, s0.x.y, s0.x.z);
    let (u0, v0, w0) = (s0.v.x, s0.v.y, s0.v.z);
    let (s, c) = (n * t).sin_cos();
    State {
        x: DVec3::new(
            (4.0 - 3.0 * c) * x0 + s / n * u0 + 2.0 / n * (1.0 - c) * v0,
            6.0 * (s - n * t) * x0 + y0 - 2.0 / n * (1.0 - c) * u0 + (4.0 * s - 3.0 * n * t) / n * v0,
            z0 * c + w0 / n * s,
        ),
        v: DVec3::new(
            3.0 * n * s * x0 + c * u0 + 2.0 * s * v0,
            6.0 * n * (c - 1.0) * x0 - 2.0 * s * u0 + (4.0 * c - 3.0) * v0,
            -z0 * n * s + w0 * c,
        ),
    }
}

#[test]
fn hill_matches_clohessy_wiltshire_over_one_orbit() {
    let model = DynamicsModel::Hill {
        mass: 2.0,
        orbit_radius: R_ORBIT,
    };
    let n = model.mean_motion();
    let s0 = State {
        x: DVec3::new(10.0, -5.0, 3.0),
        v: DVec3::new(0.01, -0.02, 0.005),
    };
    let dt = 1.0;
    let period = 2.0 * std::f64::consts::PI / n;
    let steps = period.round() as u64;
    let mut s = s0;
    let mut worst = 0.0f64;
    for k in 1..=steps {
        s = step_zoh(&model, s, DVec3::ZERO, dt, 1);
        let exact = cw(n, s0, k as f64 * dt);
        worst = worst.max((s.x - exact.x).length());
    }
    // RK4's global error at n·dt = 1.1e-3 is O((n dt)^4) of the motion:
    // we state and check 1 µm over a whole orbit (~5550 s, ~100 m of drift).
    eprintln!("hill vs CW: {worst} m");
    assert!(worst < 1e-6, "max position error {worst} m");
    assert!((s.x - s0.x).length() > 10.0, "the test exercises real drift");
}

fn two_body(r: DVec3) -> DVec3 {
    -MU_EARTH * r / r.length().powi(3)
}

#[test]
fn kristiansen_matches_two_kepler_orbits() {
    let kris = DynamicsModel::Kristiansen {
        mass: 1.0,
        orbit_radius: R_ORBIT,
    };
    let hill = DynamicsModel::Hill {
        mass: 1.0,
        orbit_radius: R_ORBIT,
    };
    let n = kris.mean_motion();
    // A follower kilometres away, where the nonlinear terms matter.
    let rho0 = DVec3::new(5_000.0, -8_000.0, 3_000.0);
    let rho_v0 = DVec3::new(0.5, -1.0, 0.2);
    let omega = DVec3::new(0.0, 0.0, n);
    // Leader on the circular orbit at t = 0: LVLH axes coincide with inertial.
    let leader = |t: f64| {
        let (s, c) = (n * t).sin_cos();
        (
            DVec3::new(c, s, 0.0) * R_ORBIT,
            DVec3::new(-s, c, 0.0) * R_ORBIT * n,
            [DVec3::new(c, s, 0.0), DVec3::new(-s, c, 0.0), DVec3::Z],
        )
    };
    let (rl0, vl0, _) = leader(0.0);
    let mut rf = rl0 + rho0;
    let mut vf = vl0 + rho_v0 + omega.cross(rho0);
    let dt = 0.1;
    let steps = 6000; // 600 s
    let mut sk = State { x: rho0, v: rho_v0 };
    let mut sh = sk;
    for _ in 0..steps {
        // inertial RK4 of the follower
        let f = |r: DVec3, v: DVec3| (v, two_body(r));
        let (k1r, k1v) = f(rf, vf);
        let (k2r, k2v) = f(rf + 0.5 * dt * k1r, vf + 0.5 * dt * k1v);
        let (k3r, k3v) = f(rf + 0.5 * dt * k2r, vf + 0.5 * dt * k2v);
        let (k4r, k4v) = f(rf + dt * k3r, vf + dt * k3v);
        rf += dt / 6.0 * (k1r + 2.0 * k2r + 2.0 * k3r + k4r);
        vf += dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
        sk = rk4(&kris, sk, DVec3::ZERO, dt);
        sh = rk4(&hill, sh, DVec3::ZERO, dt);
    }
    let t = steps as f64 * dt;
    let (rl, vl, axes) = leader(t);
    let d = rf - rl;
    let rho = DVec3::new(d.dot(axes[0]), d.dot(axes[1]), d.dot(axes[2]));
    let dv = vf - vl;
    let w_inertial = DVec3::new(0.0, 0.0, n);
    let dv_rot = dv - w_inertial.cross(d);
    let rho_v = DVec3::new(dv_rot.dot(axes[0]), dv_rot.dot(axes[1]), dv_rot.dot(axes[2]));
    let err_k = (sk.x - rho).length();
    let err_kv = (sk.v - rho_v).length();
    let err_h = (sh.x - rho).length();
    // Stated bound: 1 mm (and 10 µm/s) after 600 s over ~10 km of motion;
    // the linear Hill model is off by metres here.
    eprintln!("kristiansen {err_k} m, {err_kv} m/s; hill {err_h} m");
    assert!(err_k < 1e-3, "kristiansen position error {err_k} m");
    assert!(err_kv < 1e-5, "kristiansen velocity error {err_kv} m/s");
    assert!(err_h > 100.0 * err_k, "hill error {err_h} m should be far larger");
}
