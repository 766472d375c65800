//! Connectivity maintenance, eqs (75)–(76).
//!
//! a_ij = exp(−‖x_i − x_j‖²/(2ν²)) within R_s, else 0; L = D − A;
//! U_c = K_c coth(λ₂ − ε); ∂λ₂/∂x_i = −(1/ν²) Σ_j a_ij (v_i − v_j)² (x_i − x_j)
//! with v the unit-norm Fiedler vector; u_c,i = −∂U_c/∂x_i
//! = K_c csch²(λ₂ − ε) ∂λ₂/∂x_i.
//!
//! λ₂ and v are global: [`fiedler`] computes them from the whole graph with
//! nalgebra's symmetric eigen-decomposition (the sim publishes them with the
//! state). The paper points to a decentralized estimator; that is a later step.

use crate::params::LawParams;
use glam::DVec3;
use nalgebra::{DMatrix, SymmetricEigen};

/// Edge weight a_ij of eq (75) for squared distance `d2`.
pub fn edge_weight(d2: f64, p: &LawParams) -> f64 {
    if d2 <= p.comm_radius * p.comm_radius {
        (-d2 / (2.0 * p.nu2())).exp()
    } else {
        0.0
    }
}

/// λ₂ − ε, floored at `lambda_floor` (the potential is undefined below ε).
fn margin(lambda2: f64, p: &LawParams) -> f64 {
    (lambda2 - p.epsilon).max(p.lambda_floor)
}

/// U_c = K_c coth(λ₂ − ε), J.
pub fn connectivity_potential(lambda2: f64, p: &LawParams) -> f64 {
    p.k_c / margin(lambda2, p).tanh()
}

/// u_c,i for robot i with Fiedler component `v_i`; `neighbours` yields
/// (x_j, v_j) of the other robots, N.
pub fn connectivity_force(
    x_i: DVec3,
    v_i: f64,
    lambda2: f64,
    neighbours: impl Iterator<Item = (DVec3, f64)>,
    p: &LawParams,
) -> DVec3 {
    let nu2 = p.nu2();
    let mut grad = DVec3::ZERO;
    for (x_j, v_j) in neighbours {
        let d = x_i - x_j;
        let a = edge_weight(d.length_squared(), p);
        if a > 0.0 {
            let dv = v_i - v_j;
            grad += a * dv * dv * d;
        }
    }
    let dlambda = -grad / nu2;
    let s = margin(lambda2, p).sinh();
    p.k_c / (s * s) * dlambda
}

/// λ₂ and the unit-norm Fiedler vector of the weighted Laplacian of the
/// swarm at `positions`, written into `fiedler_out` (same length). Returns
/// λ₂ (0 for a single robot).
pub fn fiedler(positions: &[DVec3], p: &LawParams, fiedler_out: &mut [f64]) -> f64 {
    let n = positions.len();
    if n < 2 {
        fiedler_out.iter_mut().for_each(|v| *v = 0.0);
        return 0.0;
    }
    let mut l = DMatrix::<f64>::zeros(n, n);
    for i in 0..n {
        for j in (i + 1)..n {
            let a = edge_weight(positions[i].distance_squared(positions[j]), p);
            l[(i, j)] = -a;
            l[(j, i)] = -a;
            l[(i, i)] += a;
            l[(j, j)] += a;
        }
    }
    let eig = SymmetricEigen::new(l);
    let mut order: [usize; 2] = [0, 1];
    // indices of the two smallest eigenvalues, first occurrence on ties
    let ev = &eig.eigenvalues;
    if ev[1] < ev[0] {
        order = [1, 0];
    }
    for k in 2..n {
        if ev[k] < ev[order[0]] {
            order = [k, order[0]];
        } else if ev[k] < ev[order[1]] {
            order[1] = k;
        }
    }
    let col = eig.eigenvectors.column(order[1]);
    let norm = col.norm();
    for (o, c) in fiedler_out.iter_mut().zip(col.iter()) {
        *o = if norm > 0.0 { c / norm } else { 0.0 };
    }
    ev[order[1]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lambda2_of_a_path_and_a_split_graph() {
        let p = LawParams {
            comm_radius: 1.5,
            ..LawParams::default()
        };
        let xs = [DVec3::ZERO, DVec3::X, DVec3::X * 2.0];
        let mut v = [0.0; 3];
        let l2 = fiedler(&xs, &p, &mut v);
        let a = edge_weight(1.0, &p);
        // path of 3 with equal weights a: eigenvalues 0, a, 3a.
        assert!((l2 - a).abs() < 1e-12, "{l2} vs {a}");
        assert!((v[0] + v[2]).abs() < 1e-12 && v[1].abs() < 1e-12);
        let split = [DVec3::ZERO, DVec3::X * 10.0, DVec3::X * 20.0];
        assert!(fiedler(&split, &p, &mut v).abs() < 1e-12);
    }

    #[test]
    fn gradient_matches_finite_differences_of_lambda2() {
        let p = LawParams {
            comm_radius: 3.0,
            ..LawParams::default()
        };
        let xs = [
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(1.2, 0.3, -0.2),
            DVec3::new(2.1, 1.0, 0.4),
            DVec3::new(0.5, 2.2, 0.9),
        ];
        let mut v = [0.0; 4];
        let l2 = fiedler(&xs, &p, &mut v);
        let nu2 = p.nu2();
        let mut grad = DVec3::ZERO;
        for j in 1..4 {
            let d = xs[0] - xs[j];
            grad += edge_weight(d.length_squared(), &p) * (v[0] - v[j]).powi(2) * d;
        }
        let analytic = -grad / nu2;
        let h = 1e-6;
        for axis in 0..3 {
            let mut plus = xs;
            let mut minus = xs;
            plus[0][axis] += h;
            minus[0][axis] -= h;
            let mut tmp = [0.0; 4];
            let fd = (fiedler(&plus, &p, &mut tmp) - fiedler(&minus, &p, &mut tmp)) / (2.0 * h);
            assert!(
                (fd - analytic[axis]).abs() < 1e-6,
                "axis {axis}: {fd} vs {}",
                analytic[axis]
            );
        }
        assert!(l2 > 0.0);
    }
}
