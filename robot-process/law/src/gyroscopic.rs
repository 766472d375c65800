//! The gyroscopic force, eqs (24)–(33), with every pathological case.
//!
//! u^g_i = K_g w_i/‖w_i‖, w_i the orthogonal projection of u^t_i onto the
//! plane ⊥ φ_i: the force that does no work (26) and disturbs the desired
//! control least.

use glam::DVec3;

/// Which branch of eqs (29)–(33) produced the force.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GyroCase {
    /// ‖u^t‖ = 0: the robot is where it wants to be, u^g = 0 (33).
    NoDesire,
    /// φ = x' and ‖ψ‖ ≠ 0: the regular case (25).
    Velocity,
    /// x' = 0, so φ = n_i (30).
    AtRest,
    /// ‖ψ‖ = 0 (u^t ∥ φ): a perturbed ρ = u^t + small random vector (32).
    Perturbed,
    /// x' = 0 and n_i = 0: no direction to be orthogonal to, so any force
    /// does no work (pathological case 1); w = u^t.
    Unconstrained,
}

/// Inputs of eqs (29)–(33) for one robot.
#[derive(Debug, Clone, Copy)]
pub struct GyroInput {
    /// u^t_i, the translational desired control, N.
    pub ut: DVec3,
    /// x'_i, m/s.
    pub velocity: DVec3,
    /// n_i = Σ_j γ_ij n_ij/‖n_ij‖ of eq (29), N.
    pub n_i: DVec3,
    /// K_g, N.
    pub k_g: f64,
    /// ‖ψ‖ ≤ `parallel_tol`·‖u^t‖ counts as ‖ψ‖ = 0.
    pub parallel_tol: f64,
    /// Size of ρ − u^t relative to ‖u^t‖.
    pub perturbation: f64,
}

fn reject(a: DVec3, unit: DVec3) -> DVec3 {
    a - a.dot(unit) * unit
}

/// u^g_i of eq (33). `random_unit` is called only in the perturbed case and
/// must return a unit vector drawn from the run's seeded RNG.
pub fn gyroscopic_force(input: &GyroInput, random_unit: impl FnOnce() -> DVec3) -> (DVec3, GyroCase) {
    let ut = input.ut;
    let ut_norm = ut.length();
    if ut_norm == 0.0 {
        return (DVec3::ZERO, GyroCase::NoDesire);
    }
    let (phi_hat, case) = match input.velocity.try_normalize() {
        Some(v) => (v, GyroCase::Velocity),
        None => match input.n_i.try_normalize() {
            Some(n) => (n, GyroCase::AtRest),
            None => {
                return (input.k_g * ut / ut_norm, GyroCase::Unconstrained);
            }
        },
    };
    let psi = reject(ut, phi_hat);
    let psi_norm = psi.length();
    if psi_norm > input.parallel_tol * ut_norm {
        return (input.k_g * psi / psi_norm, case);
    }
    // Eq (32): perturb u^t; retry in the (measure-zero) event that the draw
    // is itself parallel to φ.
    let mut w = DVec3::ZERO;
    let mut draw = Some(random_unit);
    for attempt in 0..4 {
        let r = match (attempt, draw.take()) {
            (0, Some(f)) => f(),
            _ => phi_hat.any_orthonormal_vector(),
        };
        let rho = ut + input.perturbation * ut_norm * r;
        w = reject(rho, phi_hat);
        if w.length() > 0.0 {
            break;
        }
    }
    (input.k_g * w.normalize_or_zero(), GyroCase::Perturbed)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(ut: DVec3, v: DVec3, n_i: DVec3) -> GyroInput {
        GyroInput {
            ut,
            velocity: v,
            n_i,
            k_g: 2.0,
            parallel_tol: 1e-12,
            perturbation: 1e-3,
        }
    }

    fn never() -> DVec3 {
        unreachable!("no perturbation expected")
    }

    #[test]
    fn regular_case_is_the_normalized_projection() {
        let (u, case) = gyroscopic_force(&input(DVec3::new(1.0, 1.0, 0.0), DVec3::X, DVec3::ZERO), never);
        assert_eq!(case, GyroCase::Velocity);
        assert!((u - DVec3::new(0.0, 2.0, 0.0)).length() < 1e-15);
    }

    #[test]
    fn zero_desire_gives_zero_force() {
        let (u, case) = gyroscopic_force(&input(DVec3::ZERO, DVec3::X, DVec3::Y), never);
        assert_eq!((u, case), (DVec3::ZERO, GyroCase::NoDesire));
    }

    #[test]
    fn at_rest_uses_n_i() {
        let (u, case) = gyroscopic_force(&input(DVec3::new(1.0, 0.0, 3.0), DVec3::ZERO, DVec3::Z * 5.0), never);
        assert_eq!(case, GyroCase::AtRest);
        assert!((u - DVec3::new(2.0, 0.0, 0.0)).length() < 1e-15);
    }

    #[test]
    fn at_rest_without_obstacle_direction_follows_desire() {
        let (u, case) = gyroscopic_force(&input(DVec3::new(0.0, 3.0, 4.0), DVec3::ZERO, DVec3::ZERO), never);
        assert_eq!(case, GyroCase::Unconstrained);
        assert!((u - DVec3::new(0.0, 1.2, 1.6)).length() < 1e-15);
    }

    #[test]
    fn parallel_desire_is_perturbed_and_stays_orthogonal() {
        let v = DVec3::new(0.0, 0.0, -1.5);
        let (u, case) = gyroscopic_force(&input(DVec3::new(0.0, 0.0, 3.0), v, DVec3::ZERO), || {
            DVec3::new(0.6, 0.8, 0.0)
        });
        assert_eq!(case, GyroCase::Perturbed);
        assert!((u.length() - 2.0).abs() < 1e-12);
        assert!(u.dot(v).abs() < 1e-12);
        assert!((u.normalize() - DVec3::new(0.6, 0.8, 0.0)).length() < 1e-12);
    }

    #[test]
    fn perturbation_parallel_to_phi_falls_back_to_an_orthogonal_draw() {
        let v = DVec3::X;
        let (u, case) = gyroscopic_force(&input(DVec3::X, v, DVec3::ZERO), || DVec3::X);
        assert_eq!(case, GyroCase::Perturbed);
        assert!((u.length() - 2.0).abs() < 1e-12);
        assert!(u.dot(v).abs() < 1e-12);
    }
}
