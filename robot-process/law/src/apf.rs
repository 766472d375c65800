//! The artificial-potential-field baseline, eq (78), implemented as printed.
//!
//! Q_i = Σ_{k∈S_i} K_p(⅓ d³ − R₀ ln d), d = ‖q_i − z_k‖, R₀ = 0.1 R, S_i the
//! obstacles within R. u^o_i = −∇Q_i. Note that ∂Q/∂d = K_p(d² − R₀/d)
//! vanishes at d = R₀^{1/3}: the printed field repels inside that distance
//! and *attracts* between it and R. We keep it so (docs/model.md#apf-baseline).

use glam::DVec3;

/// −∇ of one obstacle's term of Q_i, N. `n_hat` points from the robot to the
/// obstacle, `d` is the distance (floored by the caller to stay positive).
pub fn apf_term(k_p: f64, r0: f64, d: f64, n_hat: DVec3) -> DVec3 {
    // −∇_q Q = −K_p (d² − R₀/d) (q − z)/d = K_p (d² − R₀/d) n̂.
    k_p * (d * d - r0 / d) * n_hat
}

/// The potential of one obstacle's term, J (for energy bookkeeping).
pub fn apf_potential(k_p: f64, r0: f64, d: f64) -> f64 {
    k_p * (d * d * d / 3.0 - r0 * d.ln())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repels_inside_r0_cuberoot_attracts_outside() {
        let r0 = 0.05;
        let zero = r0_f64_cbrt(r0);
        assert!(apf_term(1.0, r0, zero * 0.9, DVec3::X).x < 0.0, "pushes away");
        assert!(apf_term(1.0, r0, zero * 1.1, DVec3::X).x > 0.0, "pulls in");
        assert!(apf_term(1.0, r0, zero, DVec3::X).x.abs() < 1e-15);
    }

    fn r0_f64_cbrt(r0: f64) -> f64 {
        r0.cbrt()
    }

    #[test]
    fn force_is_minus_gradient_of_potential() {
        let (k, r0, d, h) = (0.7, 0.05, 0.3, 1e-6);
        let dq = (apf_potential(k, r0, d + h) - apf_potential(k, r0, d - h)) / (2.0 * h);
        // moving toward the obstacle decreases d: F·n̂ = +dQ/dd.
        assert!((apf_term(k, r0, d, DVec3::X).x - dq).abs() < 1e-8);
    }
}
