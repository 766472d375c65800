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
        // β = −γ (v + e^{−v}) at γ = 2, v = 0.5: −2 (0.5 + 0.6065306597126334)
        assert!((b.x + 2.213061319425267).abs() < 1e-15, "{}", b.x);
        assert_eq!((b.y, b.z), (0.0, 0.0));
        assert!(b.dot(DVec3::new(0.5, 0.3, 0.0)) <= 0.0);
        // At rest β = −γ (e⁰ = 1): it pushes away with magnitude γ.
        let rest = braking_term(3.0, DVec3::ZERO, DVec3::Y);
        assert_eq!(rest, DVec3::new(0.0, -3.0, 0.0));
        assert_eq!(gamma(1.0, 2.0, 0.5), 12.0);
    }

    #[test]
    fn a_robot_heading_at_an_obstacle_under_braking_alone_stops_before_it() {
        // Theorem 2 in one dimension: m = 1, speed v₀ ≤ v_max toward an obstacle n⁰ away,
        // u = b alone while the obstacle is active (v ≥ 0), γ = 2 (K̄ + Ū)/n⁰ (48). As
        // v + e^{−v} ≥ 1, braking takes at least γ of energy per metre and γ of momentum per
        // second, so it stops within d ≤ E(t₀)/γ = n⁰ ½ v₀²/(2 (K̄ + Ū)) ≤ n⁰/2 (E(t₀) ≤ K̄)
        // and within t ≤ v₀/γ.
        let (k_bar, n0) = (0.5, 0.25); // v_max = 1
        assert_eq!(gamma(k_bar, 0.0, n0), 4.0);
        for (v0, u_bar) in [(1.0, 0.0), (0.5, 0.0), (1.0, 2.0)] {
            let g = gamma(k_bar, u_bar, n0);
            let acc = |v: f64| braking_term(g, DVec3::new(v, 0.0, 0.0), DVec3::X).x;
            // RK4 on (x, v) until v ≤ 0 (then the obstacle is no longer active)
            let (mut x, mut v, mut t, dt) = (0.0f64, v0, 0.0f64, 1e-5);
            while v > 0.0 && t < 1.0 {
                let (k1x, k1v) = (v, acc(v));
                let (k2x, k2v) = (v + 0.5 * dt * k1v, acc(v + 0.5 * dt * k1v));
                let (k3x, k3v) = (v + 0.5 * dt * k2v, acc(v + 0.5 * dt * k2v));
                let (k4x, k4v) = (v + dt * k3v, acc(v + dt * k3v));
                x += dt / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
                v += dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
                t += dt;
            }
            let d_max = n0 * 0.5 * v0 * v0 / (2.0 * (k_bar + u_bar));
            assert!(
                v <= 0.0 && t <= v0 * n0 / (2.0 * (k_bar + u_bar)) + dt,
                "v₀ = {v0}: not stopped at t = {t}"
            );
            assert!(
                x <= d_max && x < n0,
                "v₀ = {v0}, Ū = {u_bar}: stopped after {x} m > {d_max} m"
            );
        }
    }
}
