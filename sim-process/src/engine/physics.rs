//! Integration of eq (1): the input u computed at tick k is held over
//! [t_k, t_k + dt) (zero-order hold, as on a digital controller) and the
//! interval is integrated with classical RK4, in `substeps` equal steps.

pub use gyroswarm_law::dynamics::{rk4, step_zoh, step_zoh_all, State};

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;
    use gyroswarm_law::DynamicsModel;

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
