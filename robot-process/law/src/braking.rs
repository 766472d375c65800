//! The braking force, eqs (17)–(21), with γ_ij from eq (48).

use glam::DVec3;

/// γ_ij = 2 (K̄ + Ū_i) / ‖n⁰_ij‖, eq (48), N.
pub fn gamma(k_bar: f64, u_bar: f64, n0: f64) -> f64 {
    2.0 * (k_bar + u_bar) / n0
}

/// b^t_ij = β(v_ij) n_ij/‖n_ij‖ with β = −γ (v + e^{−v}), eqs (20)–(21),
/// where `v = x'ᵀ n̂_ij` ≥ 0 for an active obstacle and `n_hat` is the unit
/// vector toward the obstacle.
pub fn braking_term(gamma: f64, velocity: DVec3, n_hat: DVec3) -> DVec3 {
    let v = velocity.dot(n_hat);
    -gamma * (v + (-v).exp()) * n_hat
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn brakes_along_n_and_never_adds_energy() {
        let b = braking_term(2.0, DVec3::new(0.5, 0.3, 0.0), DVec3::X);
        assert!((b.x + 2.0 * (0.5 + (-0.5f64).exp())).abs() < 1e-15);
        assert_eq!((b.y, b.z), (0.0, 0.0));
        assert!(b.dot(DVec3::new(0.5, 0.3, 0.0)) <= 0.0);
        // At rest β = −γ (e⁰ = 1): it pushes away with magnitude γ.
        let rest = braking_term(3.0, DVec3::ZERO, DVec3::Y);
        assert_eq!(rest, DVec3::new(0.0, -3.0, 0.0));
        assert_eq!(gamma(1.0, 2.0, 0.5), 12.0);
    }
}
