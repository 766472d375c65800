//! Robot dynamics M q'' + C(q,q') q' + D q' + g(q) = u, eq (1), translational
//! part (assumption 1: rotation is decoupled, eq (72)).
//!
//! The controller needs the same model as the physics: g(q) for gravity
//! compensation (§4 of the paper) and prediction of a delayed state
//! (`robot_process::controller::group`).
//! So the models live here and `sim-process` integrates them.

use glam::DVec3;
use serde::{Deserialize, Serialize};

/// Earth's gravitational parameter μ, m³/s².
pub const MU_EARTH: f64 = 3.986004418e14;
/// Earth's equatorial radius, m.
pub const EARTH_RADIUS: f64 = 6.378137e6;

/// A Lagrangian model with M = m·I (every model we ship; a user can add
/// another by implementing this trait).
pub trait Dynamics {
    /// m, kg.
    fn mass(&self) -> f64;
    /// C(q, q') q', N.
    fn coriolis(&self, x: DVec3, v: DVec3) -> DVec3;
    /// D q', N.
    fn damping(&self, v: DVec3) -> DVec3;
    /// g(q), N.
    fn gravity(&self, x: DVec3) -> DVec3;
    /// q'' for input u, m/s².
    fn acceleration(&self, x: DVec3, v: DVec3, u: DVec3) -> DVec3 {
        (u - self.coriolis(x, v) - self.damping(v) - self.gravity(x)) / self.mass()
    }
    /// Kinetic energy ½ m ‖x'‖², eq (34), J.
    fn kinetic_energy(&self, v: DVec3) -> f64 {
        0.5 * self.mass() * v.length_squared()
    }
}

/// The models a scenario can name (docs/model.md#dynamics).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "kebab-case", deny_unknown_fields)]
pub enum DynamicsModel {
    /// M = m I, C = 0, D = d I, g = 0.
    DoubleIntegrator {
        /// m, kg.
        mass: f64,
        /// d ≥ 0, N·s/m.
        damping: f64,
    },
    /// Clohessy–Wiltshire (Hill) about a circular orbit of radius
    /// `orbit_radius`: C = 2 m n S, g = m diag(−3n², 0, n²) x, D = 0.
    /// Frame: x radial, y along-track, z orbit normal.
    Hill {
        /// m, kg.
        mass: f64,
        /// Radius of the reference orbit, m.
        orbit_radius: f64,
    },
    /// Nonlinear relative orbital motion (Kristiansen et al. 2007, eqs 72–74)
    /// about a circular orbit: C = 2 m n S,
    /// g = m \[\[−n²,0,0\],\[0,−n²,0\],\[0,0,0\]\] x + m μ [(r_l+x)/r_f³ − 1/r_l², y/r_f³, z/r_f³].
    Kristiansen {
        /// m, kg.
        mass: f64,
        /// Radius r_l of the leader's circular orbit, m.
        orbit_radius: f64,
    },
}

impl DynamicsModel {
    /// Mean motion n = sqrt(μ/r³) of the reference orbit, rad/s (0 for the
    /// double integrator).
    pub fn mean_motion(&self) -> f64 {
        match *self {
            DynamicsModel::DoubleIntegrator { .. } => 0.0,
            DynamicsModel::Hill { orbit_radius, .. } | DynamicsModel::Kristiansen { orbit_radius, .. } => {
                (MU_EARTH / orbit_radius.powi(3)).sqrt()
            }
        }
    }

    /// The name used in scenario files.
    pub fn name(&self) -> &'static str {
        match self {
            DynamicsModel::DoubleIntegrator { .. } => "double-integrator",
            DynamicsModel::Hill { .. } => "hill",
            DynamicsModel::Kristiansen { .. } => "kristiansen",
        }
    }
}

/// S v for S = [[0,−1,0],[1,0,0],[0,0,0]].
fn skew_s(v: DVec3) -> DVec3 {
    DVec3::new(-v.y, v.x, 0.0)
}

impl Dynamics for DynamicsModel {
    fn mass(&self) -> f64 {
        match *self {
            DynamicsModel::DoubleIntegrator { mass, .. }
            | DynamicsModel::Hill { mass, .. }
            | DynamicsModel::Kristiansen { mass, .. } => mass,
        }
    }

    fn coriolis(&self, _x: DVec3, v: DVec3) -> DVec3 {
        match self {
            DynamicsModel::DoubleIntegrator { .. } => DVec3::ZERO,
            DynamicsModel::Hill { mass, .. } | DynamicsModel::Kristiansen { mass, .. } => {
                2.0 * mass * self.mean_motion() * skew_s(v)
            }
        }
    }

    fn damping(&self, v: DVec3) -> DVec3 {
        match *self {
            DynamicsModel::DoubleIntegrator { damping, .. } => damping * v,
            _ => DVec3::ZERO,
        }
    }

    fn gravity(&self, x: DVec3) -> DVec3 {
        match *self {
            DynamicsModel::DoubleIntegrator { .. } => DVec3::ZERO,
            DynamicsModel::Hill { mass, .. } => {
                let n2 = self.mean_motion().powi(2);
                mass * DVec3::new(-3.0 * n2 * x.x, 0.0, n2 * x.z)
            }
            DynamicsModel::Kristiansen { mass, orbit_radius } => {
                let n2 = self.mean_motion().powi(2);
                let rl = orbit_radius;
                let rf = DVec3::new(rl + x.x, x.y, x.z).length();
                let rf3 = rf * rf * rf;
                let lin = DVec3::new(-n2 * x.x, -n2 * x.y, 0.0);
                let grav = MU_EARTH * DVec3::new((rl + x.x) / rf3 - 1.0 / (rl * rl), x.y / rf3, x.z / rf3);
                mass * (lin + grav)
            }
        }
    }
}

// Integration of eq (1) with u held over a control period (zero-order
// hold) by classical RK4: the sim's physics, and the controller's
// prediction of a delayed state.

/// Position and velocity of one robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// x, m.
    pub x: DVec3,
    /// x', m/s.
    pub v: DVec3,
}

/// One RK4 step of length `h` with `u` held: `rk4_lanes` of one robot,
/// so that one robot at a time and [`step_zoh_all`]'s robots side by side
/// run the same operations.
pub fn rk4<D: Dynamics + ?Sized>(model: &D, s: State, u: DVec3, h: f64) -> State {
    let [s] = rk4_lanes(model, [s], [u], h);
    s
}

/// Advances one control period `dt` with `u` held, in `substeps` RK4 steps.
pub fn step_zoh<D: Dynamics + ?Sized>(model: &D, s: State, u: DVec3, dt: f64, substeps: u32) -> State {
    let n = substeps.max(1);
    let h = dt / f64::from(n);
    let mut s = s;
    for _ in 0..n {
        s = rk4(model, s, u, h);
    }
    s
}

/// Robots a [`step_zoh_all`] integrates side by side.
const LANES: usize = 4;

/// [`step_zoh`] of every robot, `states[i]` with `u(i)` held: the same
/// operations on each robot as [`step_zoh`] (the same bits), on
/// `LANES` (4) robots side by side. One robot's RK4 is a chain of dependent
/// operations (a square root and divisions in each acceleration, each stage
/// waiting for the last); the chains of robots side by side overlap, where
/// one robot at a time waited on its own.
pub fn step_zoh_all<D: Dynamics + ?Sized>(
    model: &D,
    states: &mut [State],
    u: impl Fn(usize) -> DVec3,
    dt: f64,
    substeps: u32,
) {
    let n = substeps.max(1);
    let h = dt / f64::from(n);
    let mut chunks = states.chunks_exact_mut(LANES);
    let mut first = 0;
    for chunk in &mut chunks {
        let us: [DVec3; LANES] = std::array::from_fn(|j| u(first + j));
        let mut s: [State; LANES] = std::array::from_fn(|j| chunk[j]);
        for _ in 0..n {
            s = rk4_lanes(model, s, us, h);
        }
        chunk.copy_from_slice(&s);
        first += LANES;
    }
    for (j, s) in chunks.into_remainder().iter_mut().enumerate() {
        *s = step_zoh(model, *s, u(first + j), dt, substeps);
    }
}

/// One RK4 step of `K` robots side by side, stage by stage: each robot's
/// operations are those of one robot alone (`K` = 1 is [`rk4`]), in the
/// same order.
fn rk4_lanes<D: Dynamics + ?Sized, const K: usize>(model: &D, s: [State; K], u: [DVec3; K], h: f64) -> [State; K] {
    use std::array::from_fn;
    let acc = |x: &[DVec3; K], v: &[DVec3; K]| -> [DVec3; K] { from_fn(|j| model.acceleration(x[j], v[j], u[j])) };
    let x0: [DVec3; K] = from_fn(|j| s[j].x);
    let v0: [DVec3; K] = from_fn(|j| s[j].v);
    let (k1x, k1v) = (v0, acc(&x0, &v0));
    let x1 = from_fn(|j| x0[j] + 0.5 * h * k1x[j]);
    let v1 = from_fn(|j| v0[j] + 0.5 * h * k1v[j]);
    let (k2x, k2v) = (v1, acc(&x1, &v1));
    let x2 = from_fn(|j| x0[j] + 0.5 * h * k2x[j]);
    let v2 = from_fn(|j| v0[j] + 0.5 * h * k2v[j]);
    let (k3x, k3v) = (v2, acc(&x2, &v2));
    let x3 = from_fn(|j| x0[j] + h * k3x[j]);
    let v3 = from_fn(|j| v0[j] + h * k3v[j]);
    let (k4x, k4v) = (v3, acc(&x3, &v3));
    from_fn(|j| State {
        x: x0[j] + h / 6.0 * (k1x[j] + 2.0 * k2x[j] + 2.0 * k3x[j] + k4x[j]),
        v: v0[j] + h / 6.0 * (k1v[j] + 2.0 * k2v[j] + 2.0 * k3v[j] + k4v[j]),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coriolis_does_no_work() {
        let m = DynamicsModel::Hill {
            mass: 3.0,
            orbit_radius: 6.778e6,
        };
        let v = DVec3::new(0.3, -1.2, 0.7);
        assert!(m.coriolis(DVec3::ZERO, v).dot(v).abs() < 1e-15);
        assert!((m.mean_motion() - 1.1314e-3).abs() < 1e-6);
    }

    #[test]
    fn kristiansen_linearizes_to_hill() {
        let (mass, r) = (2.0, 6.778e6);
        let h = DynamicsModel::Hill { mass, orbit_radius: r };
        let k = DynamicsModel::Kristiansen { mass, orbit_radius: r };
        let x = DVec3::new(3.0, -4.0, 2.0);
        let (gh, gk) = (h.gravity(x), k.gravity(x));
        // The difference is the Taylor remainder of μ r/‖r‖³, bounded by
        // 3 m n² ‖x‖²/r_l (≈ 3e-11 N here, a millionth of g itself).
        let n2 = h.mean_motion().powi(2);
        let bound = 3.0 * mass * n2 * x.length_squared() / r;
        assert!((gh - gk).length() <= bound, "{gh} vs {gk}, bound {bound}");
        assert!(bound < 1e-5 * gh.length());
    }

    #[test]
    fn side_by_side_gives_each_robot_the_bits_of_one_at_a_time() {
        let models = [
            DynamicsModel::DoubleIntegrator {
                mass: 1.5,
                damping: 0.3,
            },
            DynamicsModel::Hill {
                mass: 2.0,
                orbit_radius: 6.778e6,
            },
            DynamicsModel::Kristiansen {
                mass: 1.0,
                orbit_radius: 6.778e6,
            },
        ];
        // 11 robots: two chunks of lanes and a remainder of 3
        let states: Vec<State> = (0..11)
            .map(|i| {
                let f = f64::from(i);
                State {
                    x: DVec3::new(3.0 * f - 10.0, (f * 0.7).sin() * 20.0, -f),
                    v: DVec3::new(0.01 * f, -0.02, (f * 1.3).cos() * 0.1),
                }
            })
            .collect();
        let u = |i: usize| DVec3::new(1e-3 * i as f64, -2e-3, (i as f64).sqrt() * 1e-3);
        for m in models {
            for substeps in [1, 3] {
                let mut all = states.clone();
                step_zoh_all(&m, &mut all, u, 0.004, substeps);
                for (i, (a, s)) in all.iter().zip(&states).enumerate() {
                    let one = step_zoh(&m, *s, u(i), 0.004, substeps);
                    let bits = |s: &State| [s.x.to_array(), s.v.to_array()].map(|v| v.map(f64::to_bits));
                    assert_eq!(bits(a), bits(&one), "{} robot {i}, {substeps} substeps", m.name());
                    assert_ne!(a.x, s.x, "robot {i} moved");
                }
            }
        }
    }
}
