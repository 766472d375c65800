//! The decentralized λ₂ estimator the paper points to after eq (76): the
//! power iteration of Yang, Freeman, Gordon, Lynch, Srinivasa and Sukthankar
//! (Automatica 46(2), 2010) with PI dynamic average consensus (Freeman, Yang,
//! Lynch 2006), as Sabattini et al. (IJRR 2013) use it for connectivity
//! maintenance; docs/model.md#estimator says how we discretise it.
//!
//! Each robot keeps x_i (its component of the eigenvector estimate) and two
//! PI consensus estimators ȳ¹_i ≈ Ave(x), ȳ²_i ≈ Ave(x²), each with an
//! integral state w. One round, forward Euler with per-round gains
//! a = h k₂, b = h k₁ = h k₃ = h γ, K_P = h K_P, K_I = h K_I:
//!
//! - x⁺ = x − b ȳ¹ − a Σ_j a_ij (x − x_j) − b (ȳ² − 1) x
//! - ȳ⁺ = ȳ + b (α − ȳ) − K_P Σ_j c_ij (ȳ − ȳ_j) + K_I Σ_j c_ij (w − w_j),
//!   w⁺ = w − K_I Σ_j c_ij (ȳ − ȳ_j), with α = x for ȳ¹ and x² for ȳ²
//!
//! with a_ij the edge weights of eq (75) and c_ij = 1/(1 + max(n_i, n_j))
//! the Metropolis weights of the unweighted graph (n the neighbour counts
//! the robots published). At a fixed point the consensus averages are
//! exact and x is a Laplacian eigenvector: L x = λ x with
//! λ = κ (1 − ȳ²), κ = k₃/k₂, and ‖x‖² = N ȳ², so λ̂₂,i = κ (1 − ȳ²_i) and
//! the unit Fiedler component is x_i / √(N ȳ²_i). Everything a round reads
//! is the robot's own state and its neighbours' messages of the last tick
//! ([`EstimatorMessage`]); a_ij and c_ij come out the same bits at both ends
//! (the positions both read are the same sample's, the counts published).
//!
//! Pure: no allocation, no I/O; the state lives in the robot's
//! [`crate::ControllerState`].

use crate::connectivity::edge_weight;
use crate::params::LawParams;
use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared_types::EstimatorMessage;

/// The cap on b = h k₁: at 0.15 (the design study's) a dense 16-robot
/// graph's estimate converged to 5e-5 and then diverged (a slow oscillation
/// of the mean mode against the consensus' lag); 0.08 held in every case of
/// the stability sweep (docs/model.md#estimator).
pub const B_MAX: f64 = 0.08;

/// Per-round gains, from [`LawParams`] by the rule of docs/model.md#estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// a = h k₂: the Laplacian step of every robot no denser than D
    /// ([`Gains::x_step`] is a robot's own).
    pub a: f64,
    /// b = h k₁ = h k₃ = h γ = a κ.
    pub b: f64,
    /// h K_P of the consensus.
    pub kp: f64,
    /// h K_I of the consensus.
    pub ki: f64,
    /// κ = k₃/k₂: the estimate's ceiling (λ̂₂ ≤ κ; it saturates there when
    /// the true λ₂ is above).
    pub kappa: f64,
}

impl Gains {
    /// a = min(0.9/D, [`B_MAX`]/κ) with D = `estimator_degree_bound`,
    /// b = a κ, K_P = 1, K_I = 0.6; a robot denser than D steps x with
    /// [`Gains::x_step`].
    pub fn of(p: &LawParams) -> Self {
        let kappa = p.estimator_kappa;
        let a = (STEP_DEGREE / p.estimator_degree_bound).min(B_MAX / kappa);
        Gains {
            a,
            b: a * kappa,
            kp: 1.0,
            ki: 0.6,
            kappa,
        }
    }

    /// Robot i's x-step (a_i, b_i) at weighted degree `weighted` = Σ_j a_ij
    /// over the neighbours it heard: (a, b) while a · weighted ≤
    /// [`STEP_DEGREE`] (every robot of a graph no denser than
    /// `estimator_degree_bound`), else a_i = 0.9/weighted and b_i = a_i κ.
    /// b_i/a_i = κ either way, so a fixed point is the same (L x = λ x with
    /// λ = κ (1 − ȳ²)) whatever steps the robots take; the consensus keeps
    /// the common b, so its averages stay unweighted.
    pub fn x_step(&self, weighted: f64) -> (f64, f64) {
        if self.a * weighted <= STEP_DEGREE {
            (self.a, self.b)
        } else {
            let a = STEP_DEGREE / weighted;
            (a, a * self.kappa)
        }
    }
}

/// The most a robot's x-step may weigh its neighbours: a_i · Σ_j a_ij ≤
/// 0.9 for every robot puts every eigenvalue of diag(a_i) L in [0, 1.8]
/// (Gershgorin: row i's disc is centred at a_i Σ_j a_ij with that radius),
/// inside the 2 that forward Euler allows.
pub const STEP_DEGREE: f64 = 0.9;

/// A round's sums over the neighbours heard so far ([`Estimator::hear`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct RoundSums {
    lap: f64,
    d1: f64,
    e1: f64,
    d2: f64,
    e2: f64,
    weighted: f64,
    degree: u32,
}

/// One robot's estimator: its own state, which is also the message it
/// publishes after each round.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimator {
    /// The state after the last round (`rounds` counts them).
    pub state: EstimatorMessage,
}

impl Estimator {
    /// Robot `id`'s estimator in a run seeded with `seed`: x ~ U(−1, 1)
    /// from its own stream, ȳ¹ = x, ȳ² = x², w = 0, no round done.
    pub fn new(seed: u64, id: u32) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6c61_6d62_6461_3221);
        rng.set_stream(u64::from(id) + 1);
        let x = rng.random::<f64>() * 2.0 - 1.0;
        Estimator {
            state: EstimatorMessage {
                x,
                y1: x,
                w1: 0.0,
                y2: x * x,
                w2: 0.0,
                degree: 0,
                rounds: 0,
            },
        }
    }

    /// The message the neighbours get (the state after the last round).
    pub fn message(&self) -> EstimatorMessage {
        self.state
    }

    /// λ̂₂,i = κ (1 − ȳ²_i).
    pub fn lambda2(&self, g: &Gains) -> f64 {
        g.kappa * (1.0 - self.state.y2)
    }

    /// √(N ȳ²_i): x_j divided by it is robot j's unit Fiedler component as
    /// robot i estimates it. None while ȳ²_i is not positive.
    pub fn scale(&self, swarm_size: usize) -> Option<f64> {
        let s2 = swarm_size as f64 * self.state.y2;
        (s2 > 0.0 && s2.is_finite()).then(|| s2.sqrt())
    }

    /// One round at position `x_i` from the neighbours' last messages:
    /// `neighbours` yields (x_j, message_j) of the other robots the law sees
    /// (any distance: those beyond R_s are skipped; those within it count
    /// for the degree, and for the sums once they have sent a message).
    pub fn update<'m>(
        &mut self,
        x_i: DVec3,
        neighbours: impl Iterator<Item = (DVec3, &'m EstimatorMessage)>,
        g: &Gains,
        p: &LawParams,
    ) {
        let rs2 = p.comm_radius * p.comm_radius;
        let mut sums = RoundSums::default();
        for (x_j, m) in neighbours {
            let dist2 = x_i.distance_squared(x_j);
            if dist2 > rs2 {
                continue;
            }
            self.hear(&mut sums, edge_weight(dist2, p), m);
        }
        self.finish_round(sums, g);
    }

    /// Adds neighbour j, within R_s with edge weight `a_ij` ([`edge_weight`])
    /// and its last message `m`, to a round's `sums`: it counts for the
    /// degree, and for the sums once it has sent a message. A round is
    /// [`Estimator::hear`] for each neighbour in turn, then
    /// [`Estimator::finish_round`] (the law hears them in its own pass
    /// over the neighbourhood).
    pub fn hear(&self, sums: &mut RoundSums, a_ij: f64, m: &EstimatorMessage) {
        let s = &self.state;
        // the degree is the graph's; a neighbour's terms need its message
        sums.degree += 1;
        if m.rounds == 0 {
            return;
        }
        sums.weighted += a_ij;
        sums.lap += a_ij * (s.x - m.x);
        let c = 1.0 / (1.0 + f64::from(s.degree.max(m.degree)));
        sums.d1 += c * (s.y1 - m.y1);
        sums.e1 += c * (s.w1 - m.w1);
        sums.d2 += c * (s.y2 - m.y2);
        sums.e2 += c * (s.w2 - m.w2);
    }

    /// Ends the round whose neighbours [`Estimator::hear`] added to `sums`.
    pub fn finish_round(&mut self, sums: RoundSums, g: &Gains) {
        let s = self.state;
        let RoundSums {
            lap,
            d1,
            e1,
            d2,
            e2,
            weighted,
            degree,
        } = sums;
        let (a, b) = g.x_step(weighted);
        let next = EstimatorMessage {
            x: s.x - b * s.y1 - a * lap - b * (s.y2 - 1.0) * s.x,
            y1: s.y1 + g.b * (s.x - s.y1) - g.kp * d1 + g.ki * e1,
            w1: s.w1 - g.ki * d1,
            y2: s.y2 + g.b * (s.x * s.x - s.y2) - g.kp * d2 + g.ki * e2,
            w2: s.w2 - g.ki * d2,
            degree,
            rounds: s.rounds.saturating_add(1),
        };
        let finite = [next.x, next.y1, next.w1, next.y2, next.w2]
            .iter()
            .all(|v| v.is_finite());
        // a diverged state (a neighbour's NaN, or gains past their bound)
        // starts over from zero rather than spread through the swarm; the
        // neighbours' terms pull it back
        self.state = if finite {
            next
        } else {
            EstimatorMessage {
                degree,
                rounds: next.rounds,
                ..EstimatorMessage::default()
            }
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::connectivity::fiedler;
    use nalgebra::{DMatrix, DVector};

    fn params(rs: f64, kappa: f64, degree: f64) -> LawParams {
        LawParams {
            comm_radius: rs,
            estimator_kappa: kappa,
            estimator_degree_bound: degree,
            ..LawParams::default()
        }
    }

    /// A connected random geometric graph of `n` robots in a cube whose
    /// side is set so that the mean degree is ≈ 10 (every other robot for
    /// n ≤ 11), as in the design study.
    fn swarm(n: usize, seed: u64, rs: f64) -> Vec<DVec3> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let unit: Vec<DVec3> = (0..n)
            .map(|_| DVec3::new(rng.random(), rng.random(), rng.random()))
            .collect();
        let rs2 = rs * rs;
        let mean_degree = |side: f64| {
            let pairs = (0..n)
                .flat_map(|i| (0..i).map(move |j| (i, j)))
                .filter(|&(i, j)| (unit[i] * side).distance_squared(unit[j] * side) <= rs2)
                .count();
            2.0 * pairs as f64 / n as f64
        };
        let target = 10.0f64.min(n as f64 - 1.0);
        // the largest side with the target mean degree (bisection)
        let (mut lo, mut hi) = (1e-3, 100.0 * rs);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if mean_degree(mid) >= target {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        unit.iter().map(|u| *u * lo).collect()
    }

    /// Every robot's round over the whole swarm (messages of the last round).
    fn round(est: &mut [Estimator], xs: &[DVec3], g: &Gains, p: &LawParams) {
        let msgs: Vec<EstimatorMessage> = est.iter().map(Estimator::message).collect();
        for (i, e) in est.iter_mut().enumerate() {
            let others = xs
                .iter()
                .zip(&msgs)
                .enumerate()
                .filter(move |(j, _)| *j != i)
                .map(|(_, (x, m))| (*x, m));
            e.update(xs[i], others, g, p);
        }
    }

    /// The same iteration in matrix form: the reference the per-robot code
    /// must agree with.
    struct Reference {
        x: DVector<f64>,
        y1: DVector<f64>,
        w1: DVector<f64>,
        y2: DVector<f64>,
        w2: DVector<f64>,
        lap: DMatrix<f64>,
        cons: DMatrix<f64>,
    }

    impl Reference {
        fn new(est: &[Estimator], xs: &[DVec3], p: &LawParams) -> Self {
            let n = xs.len();
            let col = |f: fn(&EstimatorMessage) -> f64| DVector::from_iterator(n, est.iter().map(|e| f(&e.state)));
            let rs2 = p.comm_radius * p.comm_radius;
            let adj = |i: usize, j: usize| i != j && xs[i].distance_squared(xs[j]) <= rs2;
            let deg: Vec<f64> = (0..n).map(|i| (0..n).filter(|&j| adj(i, j)).count() as f64).collect();
            let mut lap = DMatrix::zeros(n, n);
            let mut cons = DMatrix::zeros(n, n);
            for i in 0..n {
                for j in 0..n {
                    if adj(i, j) {
                        let a = edge_weight(xs[i].distance_squared(xs[j]), p);
                        lap[(i, j)] -= a;
                        lap[(i, i)] += a;
                        let c = 1.0 / (1.0 + deg[i].max(deg[j]));
                        cons[(i, j)] -= c;
                        cons[(i, i)] += c;
                    }
                }
            }
            Reference {
                x: col(|m| m.x),
                y1: col(|m| m.y1),
                w1: col(|m| m.w1),
                y2: col(|m| m.y2),
                w2: col(|m| m.w2),
                lap,
                cons,
            }
        }

        fn round(&mut self, g: &Gains, with_consensus_degrees: bool) {
            let cons = if with_consensus_degrees {
                self.cons.clone()
            } else {
                DMatrix::zeros(self.x.len(), self.x.len())
            };
            let one = DVector::from_element(self.x.len(), 1.0);
            let x2 = self.x.component_mul(&self.x);
            let nx =
                &self.x - g.b * &self.y1 - g.a * (&self.lap * &self.x) - g.b * (&self.y2 - &one).component_mul(&self.x);
            let ny1 = &self.y1 + g.b * (&self.x - &self.y1) - g.kp * (&cons * &self.y1) + g.ki * (&cons * &self.w1);
            let nw1 = &self.w1 - g.ki * (&cons * &self.y1);
            let ny2 = &self.y2 + g.b * (&x2 - &self.y2) - g.kp * (&cons * &self.y2) + g.ki * (&cons * &self.w2);
            let nw2 = &self.w2 - g.ki * (&cons * &self.y2);
            (self.x, self.y1, self.w1, self.y2, self.w2) = (nx, ny1, nw1, ny2, nw2);
        }
    }

    fn worst_error(est: &[Estimator], g: &Gains, lambda2: f64) -> f64 {
        est.iter()
            .map(|e| (e.lambda2(g) - lambda2).abs() / lambda2)
            .fold(0.0, f64::max)
    }

    /// Largest neighbour-weight sum: the weighted degree D the gain rule needs.
    fn max_degree(xs: &[DVec3], p: &LawParams) -> f64 {
        xs.iter()
            .map(|x| xs.iter().map(|y| edge_weight(x.distance_squared(*y), p)).sum::<f64>() - 1.0)
            .fold(0.0, f64::max)
    }

    #[test]
    fn per_robot_rounds_agree_with_the_matrix_form() {
        let rs = 3.0;
        let xs = swarm(40, 7, rs);
        let mut v = vec![0.0; xs.len()];
        let lambda2 = fiedler(&xs, &params(rs, 1.0, 1.0), &mut v);
        let p = params(rs, 3.0 * lambda2, max_degree(&xs, &params(rs, 1.0, 1.0)));
        let g = Gains::of(&p);
        let mut est: Vec<Estimator> = (0..xs.len() as u32).map(|i| Estimator::new(11, i)).collect();
        // the first round counts degrees (no message yet): no neighbour terms
        let mut reference = Reference::new(&est, &xs, &p);
        reference.lap.fill(0.0);
        reference.round(&g, false);
        round(&mut est, &xs, &g, &p);
        let mut reference = Reference {
            lap: Reference::new(&est, &xs, &p).lap,
            cons: Reference::new(&est, &xs, &p).cons,
            ..reference
        };
        let mut worst = 0.0f64;
        for _ in 0..3000 {
            reference.round(&g, true);
            round(&mut est, &xs, &g, &p);
            for (i, e) in est.iter().enumerate() {
                let s = e.state;
                for (a, b) in [
                    (s.x, reference.x[i]),
                    (s.y1, reference.y1[i]),
                    (s.w1, reference.w1[i]),
                    (s.y2, reference.y2[i]),
                    (s.w2, reference.w2[i]),
                ] {
                    worst = worst.max((a - b).abs());
                }
            }
        }
        let size = est.iter().map(|e| e.state.x.abs()).fold(0.0, f64::max);
        assert!(worst < 1e-12, "per-robot vs matrix form: {worst:e}, |x| up to {size}");
    }

    /// Rounds until every robot's λ̂₂ is within 5 % (None: not within
    /// `budget`), the worst error after `budget` rounds, λ₂, the estimators
    /// and the least worst error on the way.
    fn converge_tracked(
        xs: &[DVec3],
        seed: u64,
        kappa_over: f64,
        budget: usize,
    ) -> (Option<usize>, f64, f64, Vec<Estimator>, f64) {
        let rs = 3.0;
        let probe = params(rs, 1.0, 1.0);
        let mut v = vec![0.0; xs.len()];
        let lambda2 = fiedler(xs, &probe, &mut v);
        let p = params(rs, kappa_over * lambda2, max_degree(xs, &probe));
        let g = Gains::of(&p);
        let mut est: Vec<Estimator> = (0..xs.len() as u32).map(|i| Estimator::new(seed, i)).collect();
        let (mut first, mut least) = (None, f64::INFINITY);
        for k in 0..budget {
            round(&mut est, xs, &g, &p);
            let e = worst_error(&est, &g, lambda2);
            least = least.min(e);
            if first.is_none() && e <= 0.05 {
                first = Some(k + 1);
            }
        }
        (first, worst_error(&est, &g, lambda2), lambda2, est, least)
    }

    fn converge(xs: &[DVec3], seed: u64, kappa_over: f64, budget: usize) -> (Option<usize>, f64, f64, Vec<Estimator>) {
        let (first, end, lambda2, est, _) = converge_tracked(xs, seed, kappa_over, budget);
        (first, end, lambda2, est)
    }

    #[test]
    fn static_graphs_converge_to_the_exact_lambda2_and_fiedler_vector() {
        // budgets: 2× the worst of the stability sweep's 30 graphs at κ = 3λ₂
        // (417 rounds at N = 4, 772 at N = 16); exact after twice that
        for (n, budget) in [(4usize, 850usize), (16, 1600)] {
            for seed in 0..5 {
                let xs = swarm(n, 100 + seed, 3.0);
                let (first, err, lambda2, est) = converge(&xs, seed, 3.0, 2 * budget);
                assert!(
                    first.is_some_and(|k| k <= budget),
                    "N {n} seed {seed}: 5 % after {first:?} rounds"
                );
                let mut v = vec![0.0; n];
                fiedler(&xs, &params(3.0, 1.0, 1.0), &mut v);
                let x: Vec<f64> = est.iter().map(|e| e.state.x).collect();
                let norm = x.iter().map(|a| a * a).sum::<f64>().sqrt();
                let cos = x.iter().zip(&v).map(|(a, b)| a * b).sum::<f64>().abs() / norm;
                assert!(err < 1e-3, "N {n} seed {seed}: λ₂ {lambda2}, worst error {err:e}");
                assert!(cos > 0.999, "N {n} seed {seed}: |cos(x, v₂)| = {cos}");
            }
        }
    }

    #[test]
    fn no_divergence_over_many_graphs_gains_and_starts() {
        // 20 graphs × 3 initial estimates for N = 4 and 16 at κ/λ₂ = 1.5, 3, 5:
        // the error ends small and no larger than 10× its least (1e-9 floor)
        for n in [4usize, 16] {
            for kappa_over in [1.5, 3.0, 5.0] {
                for graph in 0..20u64 {
                    let xs = swarm(n, 1000 + graph, 3.0);
                    for start in 0..3u64 {
                        let (_, end, least) = run_rounds(&xs, 7 * graph + start, kappa_over, 6000);
                        assert!(
                            end.is_finite() && end <= (10.0 * least).max(1e-9) && end < 1e-3,
                            "N {n} κ/λ₂ {kappa_over} graph {graph} start {start}: error {end:e} (least {least:e})"
                        );
                    }
                }
            }
        }
    }

    /// `rounds` rounds from the estimates seeded by `seed`: (rounds to 5 %,
    /// final worst error, least worst error).
    fn run_rounds(xs: &[DVec3], seed: u64, kappa_over: f64, rounds: usize) -> (Option<usize>, f64, f64) {
        let (first, end, _, _, least) = converge_tracked(xs, seed, kappa_over, rounds);
        (first, end, least)
    }

    #[test]
    fn the_estimate_saturates_at_kappa_and_stays_finite() {
        // κ below the true λ₂: x decays to 0, ȳ² to 0, λ̂₂ to κ (the safe side)
        let xs = swarm(16, 3, 3.0);
        let (_, _, lambda2, est) = converge(&xs, 1, 0.5, 10_000);
        let g = Gains::of(&params(3.0, 0.5 * lambda2, 1.0));
        for e in &est {
            let l = e.lambda2(&g);
            assert!(
                l.is_finite() && l <= g.kappa * (1.0 + 1e-9) && l >= 0.98 * g.kappa,
                "{l} vs κ {}",
                g.kappa
            );
        }
    }

    /// A dense core (48 robots in a 1.2 m cube, weighted degrees up to ≈ 38) with
    /// a sparse tail (a chain of 4 robots 2 m apart leading away from it):
    /// λ₂ is the tail's, small, while the core is many times denser than the
    /// tail — the shape of a contracting swarm with stragglers.
    fn core_and_tail() -> Vec<DVec3> {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut xs: Vec<DVec3> = (0..48)
            .map(|_| DVec3::new(rng.random(), rng.random(), rng.random()) * 1.2)
            .collect();
        xs.extend((1..=4).map(|k| DVec3::new(1.2 + 2.0 * f64::from(k), 0.6, 0.6)));
        xs
    }

    /// `rounds` rounds at κ = `kappa` and degree bound `degree`: the worst
    /// error after each round, against the exact λ₂, λ₂, its Fiedler
    /// vector, and the estimators.
    fn rounds_at(xs: &[DVec3], kappa: f64, degree: f64, rounds: usize) -> (Vec<f64>, f64, Vec<f64>, Vec<Estimator>) {
        let p = params(3.0, kappa, degree);
        let g = Gains::of(&p);
        let mut v = vec![0.0; xs.len()];
        let lambda2 = fiedler(xs, &p, &mut v);
        let mut est: Vec<Estimator> = (0..xs.len() as u32).map(|i| Estimator::new(3, i)).collect();
        let errors = (0..rounds)
            .map(|_| {
                round(&mut est, xs, &g, &p);
                worst_error(&est, &g, lambda2)
            })
            .collect();
        (errors, lambda2, v, est)
    }

    #[test]
    fn a_core_denser_than_the_degree_bound_still_converges_exactly() {
        let xs = core_and_tail();
        let probe = params(3.0, 1.0, 1.0);
        let core = max_degree(&xs[..48], &probe);
        // D a quarter of the core's degree: with one step a = 0.9/D for all,
        // the core is unstable (a λ_max ≥ a · its degree = 3.6 > 2; the
        // estimate never comes within 5 %); robot by robot a_i Σ_j a_ij ≤ 0.9
        let degree = core / 4.0;
        // and the tail's robots, their edges to the core counted, below D:
        // both steps are taken
        let tail = (48..xs.len())
            .map(|i| {
                (0..xs.len())
                    .filter(|&j| j != i)
                    .map(|j| edge_weight(xs[i].distance_squared(xs[j]), &probe))
                    .sum::<f64>()
            })
            .fold(0.0, f64::max);
        assert!(tail < degree, "core {core}, tail {tail}");
        let lambda2 = fiedler(&xs, &probe, &mut vec![0.0; xs.len()]);
        let (errors, _, v, est) = rounds_at(&xs, 3.0 * lambda2, degree, 60_000);
        let first = errors.iter().position(|e| *e <= 0.05);
        let end = errors[errors.len() - 1];
        // measured: 5 % after 22 469 rounds, 7.2e-5 after 60 000
        assert!(
            first.is_some() && end < 1e-3,
            "λ₂ {lambda2}: 5 % after {first:?}, end {end:e}"
        );
        let x: Vec<f64> = est.iter().map(|e| e.state.x).collect();
        let norm = x.iter().map(|a| a * a).sum::<f64>().sqrt();
        let cos = x.iter().zip(&v).map(|(a, b)| a * b).sum::<f64>().abs() / norm;
        assert!(cos > 0.999_99, "|cos(x, v₂)| = {cos}");
    }

    #[test]
    fn a_dense_swarm_beyond_the_degree_bound_saturates_at_kappa() {
        // the core alone, shrunk to a 0.72 m cube (weighted degrees ≈ 43), κ
        // far below λ₂ and D = 16, as swarm-1024-connected's robots have once
        // they have gathered: the estimate settles at κ and stays finite
        let xs: Vec<DVec3> = core_and_tail().into_iter().take(48).map(|x| x * 0.6).collect();
        let (errors, lambda2, _, est) = rounds_at(&xs, 0.15, 16.0, 5_000);
        assert!(lambda2 > 10.0 * 0.15, "λ₂ {lambda2}");
        let g = Gains::of(&params(3.0, 0.15, 16.0));
        // every round: 0 ≤ λ̂₂ < 2 λ₂ (a diverging state passes through
        // ȳ² ≫ 1 before it starts over from zero, at λ̂₂ = κ)
        let worst = errors.iter().fold(0.0f64, |a, e| a.max(*e));
        assert!(worst <= 1.0, "worst error {worst:e} (λ₂ {lambda2})");
        for e in &est {
            let s = e.state;
            assert!([s.x, s.y1, s.w1, s.y2, s.w2].iter().all(|v| v.is_finite()), "{s:?}");
            let l = e.lambda2(&g);
            assert!(
                l <= g.kappa * (1.0 + 1e-9) && l >= 0.98 * g.kappa,
                "{l} vs κ {}",
                g.kappa
            );
        }
    }

    #[test]
    fn a_neighbours_nan_does_not_spread() {
        let p = params(3.0, 1.0, 4.0);
        let g = Gains::of(&p);
        let mut e = Estimator::new(1, 0);
        let mut bad = Estimator::new(1, 1).message();
        bad.rounds = 1;
        bad.x = f64::NAN;
        bad.y2 = f64::INFINITY;
        e.update(DVec3::ZERO, std::iter::once((DVec3::X, &bad)), &g, &p);
        let s = e.state;
        assert!([s.x, s.y1, s.w1, s.y2, s.w2].iter().all(|v| v.is_finite()), "{s:?}");
        assert_eq!((s.degree, s.rounds), (1, 1));
    }

    #[test]
    fn a_lone_robot_has_no_neighbours_and_no_nan() {
        let p = params(3.0, 1.0, 4.0);
        let g = Gains::of(&p);
        let mut e = Estimator::new(1, 0);
        let far = Estimator::new(1, 1).message();
        for _ in 0..10_000 {
            e.update(DVec3::ZERO, std::iter::once((DVec3::X * 10.0, &far)), &g, &p);
        }
        assert_eq!(e.state.degree, 0);
        assert!(e.lambda2(&g).is_finite());
        assert_eq!(e.state.rounds, 10_000);
    }
}
