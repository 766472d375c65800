//! Connectivity maintenance, eqs (75)–(76).
//!
//! a_ij = exp(−‖x_i − x_j‖²/(2ν²)) within R_s, else 0; L = D − A;
//! U_c = K_c coth(λ₂ − ε); ∂λ₂/∂x_i = −(1/ν²) Σ_j a_ij (v_i − v_j)² (x_i − x_j)
//! with v the unit-norm Fiedler vector; u_c,i = −∂U_c/∂x_i
//! = K_c csch²(λ₂ − ε) ∂λ₂/∂x_i.
//!
//! λ₂ and v are global. With `lambda2 = exact` the sim computes them from
//! the whole graph and publishes them with the state; with `estimated`
//! each robot's [`crate::estimator`] provides them. [`fiedler`] is the dense symmetric
//! eigen-decomposition (O(N³)); [`FiedlerSolver`] switches above
//! [`DENSE_MAX`] robots to Lanczos iterations on the sparse Laplacian,
//! warm-started from the last Fiedler vector (O(edges · steps)). Both
//! eigenproblems (the dense Laplacian, Lanczos' tridiagonal T) are faer's,
//! sequential, on a workspace kept between calls.

use crate::grid::Grid;
use crate::params::LawParams;
use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::evd::{self, ComputeEigenvectors};
use faer::{ColMut, ColRef, MatMut, MatRef, Par};
use glam::DVec3;

/// Edge weight a_ij of eq (75) for squared distance `d2`.
pub fn edge_weight(d2: f64, p: &LawParams) -> f64 {
    if d2 <= p.comm_radius * p.comm_radius {
        (-d2 / (2.0 * p.nu2())).exp()
    } else {
        0.0
    }
}

/// λ₂ − ε, floored at `lambda_floor` (the potential is undefined below ε);
/// NaN for a NaN λ₂ (`f64::max` would hide it behind the floor).
fn margin(lambda2: f64, p: &LawParams) -> f64 {
    if lambda2.is_nan() {
        return f64::NAN;
    }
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
    let mut grad = DVec3::ZERO;
    for (x_j, v_j) in neighbours {
        let a = edge_weight((x_i - x_j).length_squared(), p);
        if a > 0.0 {
            grad += gradient_term(x_i, v_i, x_j, v_j, a);
        }
    }
    connectivity_force_of(grad, lambda2, p)
}

/// Neighbour j's term of Σ_j a_ij (v_i − v_j)² (x_i − x_j), the sum
/// [`connectivity_force_of`] takes; a_ij as [`edge_weight`] gives it.
pub fn gradient_term(x_i: DVec3, v_i: f64, x_j: DVec3, v_j: f64, a_ij: f64) -> DVec3 {
    let d = x_i - x_j;
    let dv = v_i - v_j;
    a_ij * dv * dv * d
}

/// u_c,i from `grad` = Σ_j a_ij (v_i − v_j)² (x_i − x_j) over the
/// neighbours (each term from [`gradient_term`]), N.
pub fn connectivity_force_of(grad: DVec3, lambda2: f64, p: &LawParams) -> DVec3 {
    let dlambda = -grad / p.nu2();
    let s = margin(lambda2, p).sinh();
    p.k_c / (s * s) * dlambda
}

/// The real symmetric eigenproblem on buffers kept between calls, so λ₂
/// can be computed every tick without allocating: faer's
/// `self_adjoint_evd` (Householder tridiagonalisation, then implicit QR or,
/// from 128 on, divide and conquer) and `tridiagonal_self_adjoint_evd` (a
/// tridiagonal matrix such as Lanczos' T skips the reduction), sequential.
/// Eigenvalues come out ascending, eigenvector k in column k. The buffers
/// only grow: a solve of an order met before allocates nothing.
#[derive(Debug, Clone, Default)]
struct SymEigen {
    n: usize,
    /// n × n, column-major: the symmetric matrix (its lower half is read).
    a: Vec<f64>,
    /// n × n, column-major: the eigenvectors.
    u: Vec<f64>,
    /// The eigenvalues, ascending.
    s: Vec<f64>,
    work: Workspace,
}

/// faer's scratch memory, grown to the largest request so far.
#[derive(Default)]
struct Workspace(Option<MemBuffer>);

impl Workspace {
    /// A stack that holds `req`, reallocated only if the kept one is too small.
    fn stack(&mut self, req: StackReq) -> &mut MemStack {
        if !self.0.as_mut().is_some_and(|b| MemStack::new(b).can_hold(req)) {
            self.0 = None;
        }
        MemStack::new(self.0.get_or_insert_with(|| MemBuffer::new(req)))
    }
}

impl Clone for Workspace {
    /// An empty workspace: scratch holds nothing between calls, so the
    /// clone's first solve grows its own.
    fn clone(&self) -> Self {
        Self(None)
    }
}

impl std::fmt::Debug for Workspace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let bytes = self.0.as_ref().map_or(0, |b| b.len());
        f.debug_tuple("Workspace").field(&bytes).finish()
    }
}

impl SymEigen {
    /// Sizes the outputs for order `n` and returns faer's scratch for it
    /// (enough for either decomposition).
    fn prepare(&mut self, n: usize) -> StackReq {
        self.n = n;
        self.u.clear();
        self.u.resize(n * n, 0.0);
        self.s.clear();
        self.s.resize(n, 0.0);
        evd::self_adjoint_evd_scratch::<f64>(n, ComputeEigenvectors::Yes, Par::Seq, Default::default())
    }

    /// The n × n matrix to decompose, zeroed: fill it symmetrically (then
    /// row- and column-major are the same), then call
    /// [`SymEigen::decompose`].
    fn matrix(&mut self, n: usize) -> &mut [f64] {
        self.n = n;
        self.a.clear();
        self.a.resize(n * n, 0.0);
        &mut self.a
    }

    /// Decomposes the matrix given to [`SymEigen::matrix`]. False if it is
    /// not finite or the iteration did not converge.
    fn decompose(&mut self) -> bool {
        let n = self.n;
        // faer would iterate to its limit on a NaN before giving up
        if !self.a.iter().all(|x| x.is_finite()) {
            return false;
        }
        let req = self.prepare(n);
        if n == 0 {
            return true;
        }
        evd::self_adjoint_evd(
            MatRef::from_column_major_slice(&self.a, n, n),
            ColMut::from_slice_mut(&mut self.s).as_diagonal_mut(),
            Some(MatMut::from_column_major_slice_mut(&mut self.u, n, n)),
            Par::Seq,
            self.work.stack(req),
            Default::default(),
        )
        .is_ok()
    }

    /// Decomposes the symmetric tridiagonal matrix with diagonal `diag` and
    /// off-diagonal `off` (`off[i]` joins i and i + 1; `diag.len() - 1` of
    /// them are used). False if they are not finite, too few, or the
    /// iteration did not converge.
    fn tridiagonal(&mut self, diag: &[f64], off: &[f64]) -> bool {
        let n = diag.len();
        let Some(off) = off.get(..n.saturating_sub(1)) else {
            return false;
        };
        if !diag.iter().chain(off).all(|x| x.is_finite()) {
            return false;
        }
        let req = self.prepare(n);
        if n == 0 {
            return true;
        }
        evd::tridiagonal_self_adjoint_evd(
            ColRef::from_slice(diag).as_diagonal(),
            ColRef::from_slice(off).as_diagonal(),
            ColMut::from_slice_mut(&mut self.s).as_diagonal_mut(),
            Some(MatMut::from_column_major_slice_mut(&mut self.u, n, n)),
            Par::Seq,
            self.work.stack(req),
            Default::default(),
        )
        .is_ok()
    }

    /// The k-th eigenvalue, ascending.
    fn value(&self, k: usize) -> f64 {
        self.s[k]
    }

    /// The k-th eigenvector (unit norm).
    fn vector(&self, k: usize) -> &[f64] {
        &self.u[k * self.n..(k + 1) * self.n]
    }
}

/// λ₂ and the unit-norm Fiedler vector of the weighted Laplacian of the
/// swarm at `positions`, written into `fiedler_out` (same length). Returns
/// λ₂ (0 for a single robot). Dense: O(N³), for small swarms; allocates
/// its workspace (a [`FiedlerSolver`] keeps it).
pub fn fiedler(positions: &[DVec3], p: &LawParams, fiedler_out: &mut [f64]) -> f64 {
    dense_fiedler(&mut SymEigen::default(), positions, p, fiedler_out)
}

/// [`fiedler`] on a kept workspace.
fn dense_fiedler(eig: &mut SymEigen, positions: &[DVec3], p: &LawParams, fiedler_out: &mut [f64]) -> f64 {
    let n = positions.len();
    if n < 2 {
        fiedler_out.iter_mut().for_each(|v| *v = 0.0);
        return 0.0;
    }
    let l = eig.matrix(n);
    for i in 0..n {
        for j in (i + 1)..n {
            let a = edge_weight(positions[i].distance_squared(positions[j]), p);
            l[i * n + j] = -a;
            l[j * n + i] = -a;
            l[i * n + i] += a;
            l[j * n + j] += a;
        }
    }
    if !eig.decompose() {
        fiedler_out.iter_mut().for_each(|v| *v = f64::NAN);
        return f64::NAN;
    }
    // ascending: λ₁ = 0 (the constant vector), then λ₂
    let k = 1;
    let v = eig.vector(k);
    let norm = dot(v, v).sqrt();
    for (o, x) in fiedler_out.iter_mut().zip(v) {
        *o = if norm > 0.0 { x / norm } else { 0.0 };
    }
    eig.value(k)
}

/// Up to this many robots [`FiedlerSolver`] uses the dense [`fiedler`].
pub const DENSE_MAX: usize = 128;

/// Most Lanczos steps per solve.
pub const LANCZOS_MAX_STEPS: usize = 120;

/// A solve stops when the Ritz pair's residual ‖L v − λ v‖ is below this
/// fraction of λ: λ₂ is then good to about its square (1e-10), the vector to
/// about 1e-5 over the relative gap.
pub const RESIDUAL_TOL: f64 = 1e-5;

/// ... or when λ changed by less than this fraction over the last 5 steps.
pub const VALUE_TOL: f64 = 1e-10;

/// λ₂ and the Fiedler vector, tick after tick: dense for small swarms,
/// Lanczos with full reorthogonalisation on the sparse weighted Laplacian
/// for large ones, started from the previous tick's vector (the graph moves
/// little between ticks, so few steps are needed). Deterministic; its
/// buffers are kept between calls.
#[derive(Debug, Clone, Default)]
pub struct FiedlerSolver {
    grid: Grid,
    row: Vec<u32>,
    col: Vec<u32>,
    weight: Vec<f64>,
    degree: Vec<f64>,
    basis: Vec<f64>,
    w: Vec<f64>,
    alpha: Vec<f64>,
    beta: Vec<f64>,
    ritz_y: Vec<f64>,
    eig: SymEigen,
    /// Lanczos steps of the last solve (0 when dense).
    pub steps: usize,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// y = L x for the Laplacian in compressed rows.
fn apply(row: &[u32], col: &[u32], weight: &[f64], degree: &[f64], x: &[f64], y: &mut [f64]) {
    for (i, yi) in y.iter_mut().enumerate() {
        let (s, e) = (row[i] as usize, row[i + 1] as usize);
        let mut acc = degree[i] * x[i];
        for k in s..e {
            acc -= weight[k] * x[col[k] as usize];
        }
        *yi = acc;
    }
}

impl FiedlerSolver {
    /// λ₂ of the swarm at `positions`; `fiedler_io` holds the previous unit
    /// Fiedler vector (or zeros) on entry and the new one on return.
    pub fn solve(&mut self, positions: &[DVec3], p: &LawParams, fiedler_io: &mut [f64]) -> f64 {
        let n = positions.len();
        if n <= DENSE_MAX {
            self.steps = 0;
            return dense_fiedler(&mut self.eig, positions, p, fiedler_io);
        }
        self.laplacian(positions, p);
        self.lanczos(fiedler_io)
    }

    /// The weighted graph in compressed rows (edges within R_s, via a grid).
    fn laplacian(&mut self, positions: &[DVec3], p: &LawParams) {
        let n = positions.len();
        if self.grid.reach() != p.comm_radius {
            self.grid = Grid::with_cell(p.comm_radius);
        }
        self.grid.rebuild(positions.iter().copied());
        self.row.clear();
        self.col.clear();
        self.weight.clear();
        self.degree.clear();
        self.degree.resize(n, 0.0);
        self.row.push(0);
        for (i, &x) in positions.iter().enumerate() {
            let (col, weight, degree) = (&mut self.col, &mut self.weight, &mut self.degree);
            self.grid.for_each_near(x, |j| {
                if j as usize != i {
                    let a = edge_weight(x.distance_squared(positions[j as usize]), p);
                    if a > 0.0 {
                        col.push(j);
                        weight.push(a);
                        degree[i] += a;
                    }
                }
            });
            self.row.push(self.col.len() as u32);
        }
    }

    fn lanczos(&mut self, v: &mut [f64]) -> f64 {
        let n = v.len();
        let m_max = LANCZOS_MAX_STEPS.min(n - 1);
        self.basis.clear();
        self.basis.resize((m_max + 1) * n, 0.0);
        self.w.clear();
        self.w.resize(n, 0.0);
        self.alpha.clear();
        self.beta.clear();
        // start: the previous vector, or a fixed non-constant one
        let mean = v.iter().sum::<f64>() / n as f64;
        let q0 = &mut self.basis[..n];
        q0.iter_mut().zip(v.iter()).for_each(|(q, x)| *q = x - mean);
        if dot(q0, q0) < 1e-20 {
            q0.iter_mut()
                .enumerate()
                .for_each(|(i, q)| *q = ((i as f64) * 0.7548776662).sin());
            let m = q0.iter().sum::<f64>() / n as f64;
            q0.iter_mut().for_each(|x| *x -= m);
        }
        let norm = dot(q0, q0).sqrt();
        q0.iter_mut().for_each(|q| *q /= norm);
        let mut best = (f64::INFINITY, 0usize);
        let mut steps = 0;
        for j in 0..m_max {
            steps = j + 1;
            let (head, tail) = self.basis.split_at_mut((j + 1) * n);
            let qj = &head[j * n..];
            let mut w = std::mem::take(&mut self.w);
            apply(&self.row, &self.col, &self.weight, &self.degree, qj, &mut w);
            let a = dot(qj, &w);
            self.alpha.push(a);
            // full reorthogonalisation (twice is enough), and against 1
            for _ in 0..2 {
                for i in 0..=j {
                    let qi = &head[i * n..(i + 1) * n];
                    let c = dot(qi, &w);
                    w.iter_mut().zip(qi).for_each(|(x, q)| *x -= c * q);
                }
                let m = w.iter().sum::<f64>() / n as f64;
                w.iter_mut().for_each(|x| *x -= m);
            }
            let b = dot(&w, &w).sqrt();
            let next = &mut tail[..n];
            if b > 1e-14 {
                next.iter_mut().zip(&w).for_each(|(q, x)| *q = x / b);
            }
            self.w = w;
            // converged when the Ritz pair's residual is small: every 5 steps
            let done = b <= 1e-14;
            if done || (j + 1) % 5 == 0 || j + 1 == m_max {
                let (theta, s_last) = self.ritz(j + 1, None);
                let scale = theta.abs().max(1e-6);
                // converged: a small residual, or (for a cluster of nearly
                // equal eigenvalues, where the vector is any of the
                // cluster's) a value that no longer moves
                let settled = (theta - best.0).abs() <= VALUE_TOL * scale;
                best = (theta, j + 1);
                if done || (b * s_last).abs() <= RESIDUAL_TOL * scale || settled {
                    break;
                }
            }
            self.beta.push(b);
        }
        self.steps = steps;
        let k = best.1;
        let mut y = std::mem::take(&mut self.ritz_y);
        y.clear();
        y.resize(k, 0.0);
        let (theta, _) = self.ritz(k, Some(&mut y));
        v.iter_mut().for_each(|x| *x = 0.0);
        for (i, yi) in y.iter().enumerate() {
            let qi = &self.basis[i * n..(i + 1) * n];
            v.iter_mut().zip(qi).for_each(|(x, q)| *x += yi * q);
        }
        self.ritz_y = y;
        let norm = dot(v, v).sqrt();
        if norm > 0.0 {
            v.iter_mut().for_each(|x| *x /= norm);
        }
        theta
    }

    /// The smallest eigenvalue of the k × k tridiagonal matrix and the last
    /// component of its eigenvector (its coefficients into `y` if given).
    fn ritz(&mut self, k: usize, y: Option<&mut [f64]>) -> (f64, f64) {
        if !self
            .eig
            .tridiagonal(&self.alpha[..k], &self.beta[..k.saturating_sub(1)])
        {
            return (f64::NAN, f64::NAN);
        }
        // ascending: the smallest first
        let at = 0;
        let s = self.eig.vector(at);
        if let Some(y) = y {
            y.copy_from_slice(s);
        }
        (self.eig.value(at), s[k - 1])
    }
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

    fn random_symmetric(n: usize, seed: u64) -> nalgebra::DMatrix<f64> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut m = nalgebra::DMatrix::<f64>::zeros(n, n);
        for i in 0..n {
            for j in i..n {
                let x = rng.random::<f64>() * 2.0 - 1.0;
                m[(i, j)] = x;
                m[(j, i)] = x;
            }
        }
        m
    }

    /// A V = V Λ, VᵀV = I, Λ ascending, and the spectrum is nalgebra's.
    fn check(m: &nalgebra::DMatrix<f64>, eig: &SymEigen) {
        let n = m.nrows();
        let scale = m.norm().max(1.0);
        for k in 0..n {
            let lambda = eig.value(k);
            if k > 0 {
                assert!(eig.value(k - 1) <= lambda, "n {n}: not ascending at {k}");
            }
            for r in 0..n {
                let av: f64 = (0..n).map(|c| m[(r, c)] * eig.vector(k)[c]).sum();
                assert!(
                    (av - lambda * eig.vector(k)[r]).abs() < 1e-12 * scale,
                    "n {n}, pair {k}, row {r}"
                );
            }
            for j in 0..n {
                let d = dot(eig.vector(k), eig.vector(j));
                let want = if j == k { 1.0 } else { 0.0 };
                assert!((d - want).abs() < 1e-12, "n {n}: v{k}·v{j} = {d}");
            }
        }
        let mut theirs: Vec<f64> = nalgebra::SymmetricEigen::new(m.clone())
            .eigenvalues
            .iter()
            .copied()
            .collect();
        theirs.sort_by(f64::total_cmp);
        for (k, b) in theirs.iter().enumerate() {
            let a = eig.value(k);
            assert!((a - b).abs() < 1e-12 * scale, "n {n}: {a} vs nalgebra {b}");
        }
    }

    #[test]
    fn dense_decompositions_agree_with_nalgebra() {
        // both sides of faer's switch to divide and conquer at 128
        let mut eig = SymEigen::default();
        for (n, seed) in [(1, 1), (2, 2), (3, 3), (7, 4), (40, 5), (127, 6), (128, 7), (129, 8)] {
            let m = random_symmetric(n, seed);
            let a = eig.matrix(n);
            for r in 0..n {
                for c in 0..n {
                    a[r * n + c] = m[(r, c)];
                }
            }
            assert!(eig.decompose());
            check(&m, &eig);
        }
    }

    #[test]
    fn tridiagonal_decompositions_agree_with_nalgebra() {
        use rand::{Rng, SeedableRng};
        let mut eig = SymEigen::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for n in [1usize, 2, 5, 60, 120, 130] {
            let diag: Vec<f64> = (0..n).map(|_| rng.random::<f64>() * 4.0).collect();
            let off: Vec<f64> = (0..n.saturating_sub(1)).map(|_| rng.random::<f64>()).collect();
            let mut m = nalgebra::DMatrix::<f64>::zeros(n, n);
            for i in 0..n {
                m[(i, i)] = diag[i];
                if i + 1 < n {
                    m[(i, i + 1)] = off[i];
                    m[(i + 1, i)] = off[i];
                }
            }
            assert!(eig.tridiagonal(&diag, &off));
            check(&m, &eig);
        }
    }

    #[test]
    fn repeated_eigenvalues_and_a_zero_matrix() {
        // the Laplacian of K4: 0 once, 4 three times
        let mut eig = SymEigen::default();
        let a = eig.matrix(4);
        for r in 0..4 {
            for c in 0..4 {
                a[r * 4 + c] = if r == c { 3.0 } else { -1.0 };
            }
        }
        assert!(eig.decompose());
        assert!(eig.value(0).abs() < 1e-12);
        assert!((1..4).all(|k| (eig.value(k) - 4.0).abs() < 1e-12));
        eig.matrix(3);
        assert!(eig.decompose());
        assert!((0..3).all(|k| eig.value(k) == 0.0));
    }

    #[test]
    fn non_finite_input_is_reported() {
        let mut eig = SymEigen::default();
        let a = eig.matrix(3);
        a.copy_from_slice(&[1.0, f64::NAN, 0.0, f64::NAN, 2.0, 1.0, 0.0, 1.0, 3.0]);
        assert!(!eig.decompose());
        assert!(!eig.tridiagonal(&[1.0, 2.0], &[f64::NAN]));
        assert!(!eig.tridiagonal(&[1.0, f64::INFINITY], &[0.5]));
        assert!(!eig.tridiagonal(&[1.0, 2.0, 3.0], &[0.5]), "too few off-diagonals");
        assert!(
            eig.tridiagonal(&[1.0, 2.0], &[0.5, f64::NAN]),
            "off[n-1] is not part of the matrix"
        );
        // a NaN edge weight (a NaN parameter) gives NaN, not a vector
        let p = LawParams {
            comm_radius: 3.0,
            delta: f64::NAN,
            ..LawParams::default()
        };
        let mut v = [0.0; 3];
        let xs = [DVec3::ZERO, DVec3::X, DVec3::X * 2.0];
        assert!(fiedler(&xs, &p, &mut v).is_nan());
        assert!(v.iter().all(|x| x.is_nan()));
    }

    /// A connected geometric graph of `n` robots (constant density).
    fn swarm(n: usize, seed: u64) -> Vec<DVec3> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let side = 10.0 * (n as f64 / 150.0).cbrt();
        (0..n)
            .map(|_| DVec3::new(rng.random::<f64>(), rng.random::<f64>(), rng.random::<f64>()) * side)
            .collect()
    }

    #[test]
    fn lanczos_gives_the_dense_lambda2_and_fiedler_vector() {
        let p = LawParams {
            comm_radius: 3.0,
            ..LawParams::default()
        };
        let xs = swarm(300, 4);
        let mut dense = vec![0.0; xs.len()];
        let want = fiedler(&xs, &p, &mut dense);
        assert!(want > 1e-3, "connected: λ₂ = {want}");
        let mut solver = FiedlerSolver::default();
        let mut v = vec![0.0; xs.len()];
        let got = solver.solve(&xs, &p, &mut v);
        assert!(
            (got - want).abs() <= 1e-9 * want,
            "cold start: {got} vs {want} in {} steps",
            solver.steps
        );
        let align = dot(&v, &dense).abs();
        assert!(align > 1.0 - 1e-6, "cold start: |v·v_dense| = {align}");
        let cold = solver.steps;
        // the robots move a little; warm-started from the last vector
        let moved: Vec<DVec3> = xs
            .iter()
            .enumerate()
            .map(|(i, x)| *x + DVec3::new((i as f64).sin(), (i as f64).cos(), 0.5) * 1e-3)
            .collect();
        let want = fiedler(&moved, &p, &mut dense);
        let got = solver.solve(&moved, &p, &mut v);
        assert!((got - want).abs() <= 1e-9 * want, "warm start: {got} vs {want}");
        assert!(dot(&v, &dense).abs() > 1.0 - 1e-6);
        assert!(solver.steps < cold, "warm start {} steps, cold {cold}", solver.steps);
    }

    #[test]
    fn the_fiedler_vectors_sign_changes_nothing() {
        // eigenvectors have no sign: a warm start from −v gives λ₂ to the
        // bit and −v', and the force depends on (v_i − v_j)² only
        let p = LawParams {
            comm_radius: 3.0,
            ..LawParams::default()
        };
        let xs = swarm(300, 4);
        let mut solver = FiedlerSolver::default();
        let mut v = vec![0.0; xs.len()];
        solver.solve(&xs, &p, &mut v);
        let moved: Vec<DVec3> = xs.iter().map(|x| *x + DVec3::splat(1e-3)).collect();
        let mut plus = v.clone();
        let mut minus: Vec<f64> = v.iter().map(|x| -x).collect();
        let a = solver.solve(&moved, &p, &mut plus);
        let b = solver.solve(&moved, &p, &mut minus);
        assert_eq!(a.to_bits(), b.to_bits());
        assert!(plus.iter().zip(&minus).all(|(x, y)| *x == -*y));
        let small = swarm(12, 5);
        let mut v = vec![0.0; small.len()];
        let l2 = fiedler(&small, &p, &mut v);
        assert!((dot(&v, &v) - 1.0).abs() < 1e-12, "unit norm");
        assert!(v.iter().sum::<f64>().abs() < 1e-12, "orthogonal to 1");
        let force = |v: &[f64]| {
            connectivity_force(
                small[0],
                v[0],
                l2,
                small.iter().zip(v).skip(1).map(|(x, f)| (*x, *f)),
                &p,
            )
        };
        let flipped: Vec<f64> = v.iter().map(|x| -x).collect();
        assert_eq!(force(&v), force(&flipped));
        assert!(force(&v).length() > 0.0);
    }

    #[test]
    fn small_swarms_stay_dense_and_exact() {
        let p = LawParams {
            comm_radius: 3.0,
            ..LawParams::default()
        };
        let xs = swarm(DENSE_MAX, 2);
        let mut a = vec![0.0; xs.len()];
        let mut b = vec![0.0; xs.len()];
        let mut solver = FiedlerSolver::default();
        assert_eq!(
            solver.solve(&xs, &p, &mut a).to_bits(),
            fiedler(&xs, &p, &mut b).to_bits()
        );
        assert_eq!(solver.steps, 0);
        assert_eq!(a, b);
    }
}
