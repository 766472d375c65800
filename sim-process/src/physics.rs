//! Integration of eq (1): the input u computed at tick k is held over
//! [t_k, t_k + dt) (zero-order hold, as on a digital controller) and the
//! interval is integrated with classical RK4, in `substeps` equal steps.

use glam::DVec3;
use robot_process::Dynamics;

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
    use robot_process::DynamicsModel;

    #[test]
    fn constant_force_is_integrated_exactly() {
        let m = DynamicsModel::DoubleIntegrator {
            mass: 2.0,
            damping: 0.0,
        };
        let s = step_zoh(
            &m,
            State {
                x: DVec3::ZERO,
                v: DVec3::X,
            },
            DVec3::new(0.0, 4.0, 0.0),
            0.5,
            3,
        );
        // x = v t + ½ (u/m) t²
        assert!((s.x - DVec3::new(0.5, 0.25, 0.0)).length() < 1e-14);
        assert!((s.v - DVec3::new(1.0, 1.0, 0.0)).length() < 1e-14);
    }
}
