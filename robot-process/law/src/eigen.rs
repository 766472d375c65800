//! The symmetric eigenproblem on buffers kept between calls, so λ₂ can be
//! computed every tick without allocating: Householder reduction to
//! tridiagonal form and the implicit QL algorithm with eigenvectors (the
//! EISPACK routines tred2 and tql2, in the form JAMA gives them). A
//! tridiagonal matrix (Lanczos' T) skips the reduction.

/// Iterations of the QL algorithm per eigenvalue before it gives up
/// (it needs one or two; EISPACK allows 30).
const MAX_ITER: usize = 30;

/// Eigenvalues and eigenvectors of a real symmetric matrix.
#[derive(Debug, Clone, Default)]
pub struct SymEigen {
    n: usize,
    /// n × n: the (symmetric) matrix on entry; after, eigenvector k in
    /// row k. The routines are EISPACK's on the transpose, so that the
    /// inner loops run along memory.
    v: Vec<f64>,
    /// The eigenvalues after a decomposition.
    d: Vec<f64>,
    e: Vec<f64>,
}

impl SymEigen {
    /// The n × n matrix to decompose, row-major and zeroed: fill it
    /// symmetrically, then call [`SymEigen::decompose`].
    pub fn matrix(&mut self, n: usize) -> &mut [f64] {
        self.n = n;
        self.v.clear();
        self.v.resize(n * n, 0.0);
        self.d.clear();
        self.d.resize(n, 0.0);
        self.e.clear();
        self.e.resize(n, 0.0);
        &mut self.v
    }

    /// Decomposes the matrix given to [`SymEigen::matrix`]. False if the QL
    /// iteration did not converge (non-finite input).
    pub fn decompose(&mut self) -> bool {
        if self.n == 0 {
            return true;
        }
        self.tred2();
        self.tql2()
    }

    /// Decomposes the symmetric tridiagonal matrix with diagonal `diag` and
    /// off-diagonal `off` (`off[i]` joins i and i + 1; `diag.len() - 1` of
    /// them are used). False if the QL iteration did not converge.
    pub fn tridiagonal(&mut self, diag: &[f64], off: &[f64]) -> bool {
        let n = diag.len();
        self.matrix(n);
        // the QL iteration would take a NaN off-diagonal for a split
        if !diag.iter().chain(&off[..n.saturating_sub(1)]).all(|x| x.is_finite()) {
            return false;
        }
        for i in 0..n {
            self.v[i * n + i] = 1.0;
            self.d[i] = diag[i];
            if i > 0 {
                self.e[i] = off[i - 1];
            }
        }
        if n == 0 {
            return true;
        }
        self.tql2()
    }

    /// The order of the matrix.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether the matrix is empty.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The k-th eigenvalue (in no particular order).
    pub fn value(&self, k: usize) -> f64 {
        self.d[k]
    }

    /// The k-th eigenvector (unit norm).
    pub fn vector(&self, k: usize) -> &[f64] {
        &self.v[k * self.n..(k + 1) * self.n]
    }

    /// The indices of the two smallest eigenvalues, the first occurrence on
    /// ties (n ≥ 2).
    pub fn two_smallest(&self) -> [usize; 2] {
        let ev = &self.d;
        let mut order = if ev[1] < ev[0] { [1, 0] } else { [0, 1] };
        for (k, &x) in ev.iter().enumerate().skip(2) {
            if x < ev[order[0]] {
                order = [k, order[0]];
            } else if x < ev[order[1]] {
                order[1] = k;
            }
        }
        order
    }

    /// The index of the smallest eigenvalue, the first on ties (n ≥ 1).
    pub fn smallest(&self) -> usize {
        let mut at = 0;
        for (k, &x) in self.d.iter().enumerate().skip(1) {
            if x < self.d[at] {
                at = k;
            }
        }
        at
    }

    /// Householder reduction to tridiagonal form: d the diagonal, e the
    /// off-diagonal (e[i] joins i − 1 and i), v the accumulated transform.
    #[allow(clippy::needless_range_loop)] // the indices are EISPACK's
    fn tred2(&mut self) {
        let n = self.n;
        let (v, d, e) = (&mut self.v, &mut self.d, &mut self.e);
        // element (r, c) of EISPACK's V is stored at (c, r)
        let at = |r: usize, c: usize| c * n + r;
        for j in 0..n {
            d[j] = v[at(n - 1, j)];
        }
        for i in (1..n).rev() {
            let mut scale = 0.0;
            let mut h = 0.0;
            for k in 0..i {
                scale += d[k].abs();
            }
            if scale == 0.0 {
                e[i] = d[i - 1];
                for j in 0..i {
                    d[j] = v[at(i - 1, j)];
                    v[at(i, j)] = 0.0;
                    v[at(j, i)] = 0.0;
                }
            } else {
                for k in 0..i {
                    d[k] /= scale;
                    h += d[k] * d[k];
                }
                let mut f = d[i - 1];
                let mut g = h.sqrt();
                if f > 0.0 {
                    g = -g;
                }
                e[i] = scale * g;
                h -= f * g;
                d[i - 1] = f - g;
                for j in 0..i {
                    e[j] = 0.0;
                }
                for j in 0..i {
                    f = d[j];
                    v[at(j, i)] = f;
                    g = e[j] + v[at(j, j)] * f;
                    for k in (j + 1)..i {
                        g += v[at(k, j)] * d[k];
                        e[k] += v[at(k, j)] * f;
                    }
                    e[j] = g;
                }
                f = 0.0;
                for j in 0..i {
                    e[j] /= h;
                    f += e[j] * d[j];
                }
                let hh = f / (h + h);
                for j in 0..i {
                    e[j] -= hh * d[j];
                }
                for j in 0..i {
                    f = d[j];
                    g = e[j];
                    for k in j..i {
                        v[at(k, j)] -= f * e[k] + g * d[k];
                    }
                    d[j] = v[at(i - 1, j)];
                    v[at(i, j)] = 0.0;
                }
            }
            d[i] = h;
        }
        for i in 0..n - 1 {
            v[at(n - 1, i)] = v[at(i, i)];
            v[at(i, i)] = 1.0;
            let h = d[i + 1];
            if h != 0.0 {
                for k in 0..=i {
                    d[k] = v[at(k, i + 1)] / h;
                }
                for j in 0..=i {
                    let mut g = 0.0;
                    for k in 0..=i {
                        g += v[at(k, i + 1)] * v[at(k, j)];
                    }
                    for k in 0..=i {
                        v[at(k, j)] -= g * d[k];
                    }
                }
            }
            for k in 0..=i {
                v[at(k, i + 1)] = 0.0;
            }
        }
        for j in 0..n {
            d[j] = v[at(n - 1, j)];
            v[at(n - 1, j)] = 0.0;
        }
        v[at(n - 1, n - 1)] = 1.0;
        e[0] = 0.0;
    }

    /// The implicit QL algorithm on (d, e), accumulating into v.
    fn tql2(&mut self) -> bool {
        let n = self.n;
        let (v, d, e) = (&mut self.v, &mut self.d, &mut self.e);
        for i in 1..n {
            e[i - 1] = e[i];
        }
        e[n - 1] = 0.0;
        let mut f = 0.0;
        let mut tst1: f64 = 0.0;
        let eps = f64::EPSILON;
        for l in 0..n {
            tst1 = tst1.max(d[l].abs() + e[l].abs());
            let mut m = l;
            while m < n - 1 && e[m].abs() > eps * tst1 {
                m += 1;
            }
            if m > l {
                let mut iter = 0;
                loop {
                    iter += 1;
                    if iter > MAX_ITER {
                        return false;
                    }
                    let mut g = d[l];
                    let mut p = (d[l + 1] - g) / (2.0 * e[l]);
                    let mut r = p.hypot(1.0);
                    if p < 0.0 {
                        r = -r;
                    }
                    d[l] = e[l] / (p + r);
                    d[l + 1] = e[l] * (p + r);
                    let dl1 = d[l + 1];
                    let mut h = g - d[l];
                    for x in d.iter_mut().skip(l + 2) {
                        *x -= h;
                    }
                    f += h;
                    p = d[m];
                    let mut c = 1.0;
                    let mut c2 = c;
                    let mut c3 = c;
                    let el1 = e[l + 1];
                    let mut s = 0.0;
                    let mut s2 = 0.0;
                    for i in (l..m).rev() {
                        c3 = c2;
                        c2 = c;
                        s2 = s;
                        g = c * e[i];
                        h = c * p;
                        r = p.hypot(e[i]);
                        e[i + 1] = s * r;
                        s = e[i] / r;
                        c = p / r;
                        p = c * d[i] - s * g;
                        d[i + 1] = h + s * (c * g + s * d[i]);
                        // the rotation of eigenvector rows i and i + 1
                        let (lo, hi) = v.split_at_mut((i + 1) * n);
                        let (vi, vj) = (&mut lo[i * n..], &mut hi[..n]);
                        for (a, b) in vi.iter_mut().zip(vj.iter_mut()) {
                            let t = *b;
                            *b = s * *a + c * t;
                            *a = c * *a - s * t;
                        }
                    }
                    p = -s * s2 * c3 * el1 * e[l] / dl1;
                    e[l] = s * p;
                    d[l] = c * p;
                    // converged (a NaN ends it too; it is reported below)
                    if e[l].abs() <= eps * tst1 || e[l].is_nan() {
                        break;
                    }
                }
            }
            d[l] += f;
            e[l] = 0.0;
        }
        d.iter().all(|x| x.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, SymmetricEigen};
    use rand::{Rng, SeedableRng};

    fn random_symmetric(n: usize, seed: u64) -> DMatrix<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut m = DMatrix::<f64>::zeros(n, n);
        for i in 0..n {
            for j in i..n {
                let x = rng.random::<f64>() * 2.0 - 1.0;
                m[(i, j)] = x;
                m[(j, i)] = x;
            }
        }
        m
    }

    /// A V = V Λ, VᵀV = I, and the spectrum is nalgebra's.
    fn check(m: &DMatrix<f64>, eig: &SymEigen) {
        let n = m.nrows();
        let scale = m.norm().max(1.0);
        for k in 0..n {
            let lambda = eig.value(k);
            for r in 0..n {
                let av: f64 = (0..n).map(|c| m[(r, c)] * eig.vector(k)[c]).sum();
                assert!(
                    (av - lambda * eig.vector(k)[r]).abs() < 1e-12 * scale,
                    "n {n}, pair {k}, row {r}"
                );
            }
            for j in 0..n {
                let dot: f64 = eig.vector(k).iter().zip(eig.vector(j)).map(|(a, b)| a * b).sum();
                let want = if j == k { 1.0 } else { 0.0 };
                assert!((dot - want).abs() < 1e-12, "n {n}: v{k}·v{j} = {dot}");
            }
        }
        let mut ours: Vec<f64> = (0..n).map(|k| eig.value(k)).collect();
        let mut theirs: Vec<f64> = SymmetricEigen::new(m.clone()).eigenvalues.iter().copied().collect();
        ours.sort_by(f64::total_cmp);
        theirs.sort_by(f64::total_cmp);
        for (a, b) in ours.iter().zip(&theirs) {
            assert!((a - b).abs() < 1e-12 * scale, "n {n}: {a} vs nalgebra {b}");
        }
    }

    #[test]
    fn dense_decompositions_agree_with_nalgebra() {
        let mut eig = SymEigen::default();
        for (n, seed) in [(1, 1), (2, 2), (3, 3), (7, 4), (40, 5), (129, 6)] {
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
        let mut eig = SymEigen::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for n in [1usize, 2, 5, 60, 120] {
            let diag: Vec<f64> = (0..n).map(|_| rng.random::<f64>() * 4.0).collect();
            let off: Vec<f64> = (0..n.saturating_sub(1)).map(|_| rng.random::<f64>()).collect();
            let mut m = DMatrix::<f64>::zeros(n, n);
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
        let s = eig.smallest();
        assert!(eig.value(s).abs() < 1e-12);
        let [a0, a1] = eig.two_smallest();
        assert_eq!(a0, s);
        assert!((eig.value(a1) - 4.0).abs() < 1e-12);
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
        assert!(
            eig.tridiagonal(&[1.0, 2.0], &[0.5, f64::NAN]),
            "off[n-1] is not part of the matrix"
        );
    }
}
