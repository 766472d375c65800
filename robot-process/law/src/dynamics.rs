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
    /// g = m[[−n²,0,0],[0,−n²,0],[0,0,0]] x + m μ [(r_l+x)/r_f³ − 1/r_l², y/r_f³, z/r_f³].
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

/// One RK4 step of length `h` with `u` held.
pub fn rk4<D: Dynamics + ?Sized>(model: &D, s: State, u: DVec3, h: f64) -> State {
    let f = |x: DVec3, v: DVec3| (v, model.acceleration(x, v, u));
    let (k1x, k1v) = f(s.x, s.v);
    let (k2x, k2v) = f(s.x + 0.5 * h * k1x, s.v + 0.5 * h * k1v);
    let (k3x, k3v) = f(s.x + 0.5 * h * k2x, s.v + 0.5 * h * k2v);
    let (k4x, k4v) = f(s.x + h * k3x, s.v + h * k3v);
    State {
        x: s.x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x),
        v: s.v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v),
    }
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
}
