//! Rendezvous, eq (77).
//!
//! The paper prints U = Σ_i Σ_{j∈N_i} K_r (x_i − x_j); we read it as the
//! squared norm (docs/model.md#desired-control). Each pair appears twice in the sum, so the
//! potential whose gradient is the decentralized u_i of (13) is
//! U_r = ½ Σ_i Σ_{j∈N_i} K_r ‖x_i − x_j‖² = Σ_{pairs} K_r ‖x_i − x_j‖²,
//! u_r,i = −∂U_r/∂x_i = −2 K_r Σ_{j∈N_i} (x_i − x_j).
//! N_i: the robots within the communication radius R_s.

use glam::DVec3;

/// This robot's rendezvous force, N.
pub fn rendezvous_force(k_r: f64, x_i: DVec3, neighbours: impl Iterator<Item = DVec3>) -> DVec3 {
    let mut s = DVec3::ZERO;
    for x_j in neighbours {
        s += x_i - x_j;
    }
    rendezvous_force_of(k_r, s)
}

/// The rendezvous force from `sum` = Σ_{j∈N_i} (x_i − x_j), N.
pub fn rendezvous_force_of(k_r: f64, sum: DVec3) -> DVec3 {
    -2.0 * k_r * sum
}

/// One pair's contribution to U_r, J.
pub fn pair_potential(k_r: f64, d2: f64) -> f64 {
    k_r * d2
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pulls_toward_the_neighbours() {
        let f = rendezvous_force(0.5, DVec3::ZERO, [DVec3::X, DVec3::Y].into_iter());
        assert_eq!(f, DVec3::new(1.0, 1.0, 0.0));
    }
}
