//! How fast and how exact the decentralized λ₂ estimator is
//! (docs/model.md#estimator): `cargo run --release --example estimator_study`.
//!
//! The robots' own code (`gyroswarm_law::estimator::Estimator::update`, one
//! call per robot per round with its neighbours' messages of the last
//! round) on random geometric graphs in 3-D (R_s = 3 m, Δ = 0.01, the side
//! set for a mean degree of 10), gains by the scenario rule: κ = 3 λ₂
//! (static) or 2 × the cycle's largest λ₂ (moving), D = the largest
//! weighted degree. Prints two Markdown tables:
//!
//! 1. static graphs, 5 per N: rounds until every robot's λ̂₂ is within 5 %,
//!    the worst error after the budget, |cos(x, v₂)|;
//! 2. a breathing formation (every position scaled about the centroid by
//!    s(t) = 0.875 + 0.125 sin(2πt/T), dt = 0.01 s, from the connected draw
//!    at s = 1 down to 0.75; λ₂ swings by ×5.7–6 per cycle): the
//!    worst robot's error, mean and p95 over the second half of the run,
//!    against the period T, with 1 and 5 rounds per tick.

use glam::DVec3;
use gyroswarm_law::connectivity::{edge_weight, fiedler, FiedlerSolver};
use gyroswarm_law::estimator::{Estimator, Gains};
use gyroswarm_law::LawParams;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared_types::EstimatorMessage;

const RS: f64 = 3.0;

fn params(kappa: f64, degree: f64) -> LawParams {
    LawParams {
        comm_radius: RS,
        estimator_kappa: kappa,
        estimator_degree_bound: degree,
        ..LawParams::default()
    }
}

/// A connected graph (λ₂ > 1e-3): unit-cube points scaled to the side
/// that gives them a mean degree of 10 (every other robot for N ≤ 11); the
/// next draw of the stream while a draw is not connected.
fn graph(n: usize, seed: u64) -> Vec<DVec3> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    loop {
        let xs = draw(n, &mut rng);
        let mut v = vec![0.0; n];
        if exact(&xs, &mut FiedlerSolver::default(), &mut v) > 1e-3 {
            return xs;
        }
    }
}

fn draw(n: usize, rng: &mut ChaCha8Rng) -> Vec<DVec3> {
    let unit: Vec<DVec3> = (0..n)
        .map(|_| DVec3::new(rng.random(), rng.random(), rng.random()))
        .collect();
    let target = 10.0f64.min(n as f64 - 1.0);
    let mean_degree = |side: f64| {
        let mut pairs = 0usize;
        for i in 0..n {
            for j in 0..i {
                pairs += usize::from((unit[i] * side).distance_squared(unit[j] * side) <= RS * RS);
            }
        }
        2.0 * pairs as f64 / n as f64
    };
    let (mut lo, mut hi) = (1e-3, 100.0 * RS);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if mean_degree(mid) >= target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    unit.iter().map(|u| *u * lo).collect()
}

/// Candidate neighbours of each robot: everyone within `reach`.
fn candidates(xs: &[DVec3], reach: f64) -> Vec<Vec<usize>> {
    let mut c = vec![Vec::new(); xs.len()];
    for i in 0..xs.len() {
        for j in 0..xs.len() {
            if i != j && xs[i].distance_squared(xs[j]) <= reach * reach {
                c[i].push(j);
            }
        }
    }
    c
}

/// λ₂ and the unit Fiedler vector (dense to 128 robots, Lanczos above).
fn exact(xs: &[DVec3], solver: &mut FiedlerSolver, v: &mut [f64]) -> f64 {
    solver.solve(xs, &params(1.0, 1.0), v)
}

fn max_degree(xs: &[DVec3], near: &[Vec<usize>]) -> f64 {
    let p = params(1.0, 1.0);
    (0..xs.len())
        .map(|i| {
            near[i]
                .iter()
                .map(|&j| edge_weight(xs[i].distance_squared(xs[j]), &p))
                .sum::<f64>()
        })
        .fold(0.0, f64::max)
}

/// One round of every robot from the last round's messages.
fn round(
    est: &mut [Estimator],
    msgs: &mut Vec<EstimatorMessage>,
    xs: &[DVec3],
    near: &[Vec<usize>],
    g: &Gains,
    p: &LawParams,
) {
    msgs.clear();
    msgs.extend(est.iter().map(Estimator::message));
    for (i, e) in est.iter_mut().enumerate() {
        e.update(xs[i], near[i].iter().map(|&j| (xs[j], &msgs[j])), g, p);
    }
}

fn worst_error(est: &[Estimator], g: &Gains, lambda2: f64) -> f64 {
    est.iter()
        .map(|e| (e.lambda2(g) - lambda2).abs() / lambda2)
        .fold(0.0, f64::max)
}

fn percentile(mut v: Vec<f64>, q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn static_graphs() {
    println!("| N | λ₂ (5 graphs) | κ/λ₂ | rounds to 5 %: min–max (design study) | worst error after the budget | least abs cos(x, v₂) | budget |");
    println!("|---|---|---|---|---|---|---|");
    let theirs = ["33–165", "709–1271", "1278–7299", "5504–7604", "4933–5106"];
    for (k, n) in [4usize, 16, 64, 256, 1024].into_iter().enumerate() {
        let budget = [2_000, 6_000, 40_000, 40_000, 40_000][k];
        let (mut firsts, mut errs, mut coss, mut l2s) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for seed in 0..5u64 {
            let xs = graph(n, 100 + seed);
            let near = candidates(&xs, RS);
            let mut v = vec![0.0; n];
            let mut solver = FiedlerSolver::default();
            // the dense solve even above 128: exact to the last digits
            let lambda2 = if n <= 128 {
                exact(&xs, &mut solver, &mut v)
            } else {
                fiedler(&xs, &params(1.0, 1.0), &mut v)
            };
            let p = params(3.0 * lambda2, max_degree(&xs, &near));
            let g = Gains::of(&p);
            let mut est: Vec<Estimator> = (0..n as u32).map(|i| Estimator::new(seed, i)).collect();
            let mut msgs = Vec::with_capacity(n);
            let mut first = None;
            for r in 0..budget {
                round(&mut est, &mut msgs, &xs, &near, &g, &p);
                if first.is_none() && worst_error(&est, &g, lambda2) <= 0.05 {
                    first = Some(r + 1);
                }
            }
            let x: Vec<f64> = est.iter().map(|e| e.state.x).collect();
            let norm = x.iter().map(|a| a * a).sum::<f64>().sqrt();
            coss.push(x.iter().zip(&v).map(|(a, b)| a * b).sum::<f64>().abs() / norm);
            errs.push(worst_error(&est, &g, lambda2));
            firsts.push(first);
            l2s.push(lambda2);
        }
        let done: Vec<usize> = firsts.iter().flatten().copied().collect();
        let range = if done.is_empty() {
            "none".to_string()
        } else {
            format!(
                "{}–{}{}",
                done.iter().min().unwrap_or(&0),
                done.iter().max().unwrap_or(&0),
                if done.len() < firsts.len() {
                    format!(" ({} of 5 not within the budget)", firsts.len() - done.len())
                } else {
                    String::new()
                }
            )
        };
        println!(
            "| {n} | {:.3}–{:.3} | 3 | {range} ({}) | {:.1e} (worst of 5) | {:.6} | {budget} |",
            l2s.iter().copied().fold(f64::INFINITY, f64::min),
            l2s.iter().copied().fold(0.0, f64::max),
            theirs[k],
            errs.iter().copied().fold(0.0, f64::max),
            coss.iter().copied().fold(1.0, f64::min),
        );
    }
}

fn breathing() {
    println!();
    println!("| N | period T (s) | λ₂ range over the cycle | rounds per tick | worst-robot error: mean / p95 (second half) | design study mean |");
    println!("|---|---|---|---|---|---|");
    let theirs = |n: usize, t: f64, k: usize| match (n, t as u64, k) {
        (64, 600, 1) => "1–1.7 %",
        (64, 200, 1) => "2.7 %",
        (64, 60, 1) => "8 %",
        (64, 20, 1) => "20 %",
        (64, 60, 5) => "1.8 %",
        (256, 600, 1) => "5.6 %",
        (256, 200, 1) => "15.5 %",
        _ => "–",
    };
    let dt = 0.01;
    for n in [64usize, 256] {
        let base = graph(n, 7);
        let centre = base.iter().copied().sum::<DVec3>() / n as f64;
        let scale = |t: f64, period: f64| 0.875 + 0.125 * (2.0 * std::f64::consts::PI * t / period).sin();
        // within R_s at the smallest scale (0.75) means within R_s/0.75 at scale 1
        let near_all = candidates(&base, RS / 0.75);
        let periods: &[f64] = if n == 64 {
            &[20.0, 60.0, 200.0, 600.0]
        } else {
            &[200.0, 600.0]
        };
        for &period in periods {
            for k in [1usize, 5] {
                if n == 256 && k == 5 {
                    continue;
                }
                let ticks = (2.0 * period / dt) as usize;
                let mut solver = FiedlerSolver::default();
                let mut v = vec![0.0; n];
                // the cycle's λ₂ range (sampled), for κ
                let mut lmax: f64 = 0.0;
                let mut lmin = f64::INFINITY;
                for s in 0..40 {
                    let t = period * s as f64 / 40.0;
                    let xs: Vec<DVec3> = base.iter().map(|x| centre + (*x - centre) * scale(t, period)).collect();
                    let l = exact(&xs, &mut solver, &mut v);
                    lmax = lmax.max(l);
                    lmin = lmin.min(l);
                }
                let small: Vec<DVec3> = base.iter().map(|x| centre + (*x - centre) * 0.75).collect();
                let near_small = candidates(&small, RS);
                let p = params(2.0 * lmax, max_degree(&small, &near_small));
                let g = Gains::of(&p);
                let mut est: Vec<Estimator> = (0..n as u32).map(|i| Estimator::new(3, i)).collect();
                let mut msgs = Vec::with_capacity(n);
                let mut errs = Vec::new();
                let mut xs = base.clone();
                for tick in 0..ticks {
                    let t = tick as f64 * dt;
                    for (x, b) in xs.iter_mut().zip(&base) {
                        *x = centre + (*b - centre) * scale(t, period);
                    }
                    for _ in 0..k {
                        round(&mut est, &mut msgs, &xs, &near_all, &g, &p);
                    }
                    if tick >= ticks / 2 && tick % 10 == 0 {
                        let l = exact(&xs, &mut solver, &mut v);
                        errs.push(worst_error(&est, &g, l));
                    }
                }
                let mean = errs.iter().sum::<f64>() / errs.len() as f64;
                println!(
                    "| {n} | {period} | {lmin:.3}–{lmax:.3} | {k} | {:.1} % / {:.1} % | {} |",
                    100.0 * mean,
                    100.0 * percentile(errs, 0.95),
                    theirs(n, period, k)
                );
            }
        }
    }
}

fn main() {
    static_graphs();
    breathing();
}
