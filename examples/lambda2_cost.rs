//! What λ₂ costs against N: the dense eigen-decomposition (faer's, on the
//! solver's kept workspace, beside nalgebra's `SymmetricEigen` of the same
//! Laplacian) and
//! the Lanczos solver on the sparse Laplacian, cold and warm-started from
//! the previous tick's Fiedler vector after the robots moved 1 mm:
//! `cargo run --release --example lambda2_cost`. Medians of a few calls,
//! positions uniform in a cube at constant density (R_s = 3 m, about 17
//! neighbours each, so the graph is connected and λ₂ > 0).

use glam::DVec3;
use gyroswarm_law::connectivity::{edge_weight, fiedler, FiedlerSolver, DENSE_MAX};
use gyroswarm_law::LawParams;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

fn median(mut t: Vec<f64>) -> f64 {
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

fn main() {
    let p = LawParams {
        comm_radius: 3.0,
        ..LawParams::default()
    };
    println!(
        "{:>6} {:>12} {:>14} {:>14} {:>14} {:>12} {:>12}",
        "N", "dense (ms)", "nalgebra (ms)", "lanczos cold", "lanczos warm", "warm steps", "λ₂ rel err"
    );
    for n in [16usize, 64, 128, 256, 512, 1024, 4096] {
        // constant density, a connected graph: 150 robots per 10 m cube
        // (about 17 neighbours within R_s)
        let side = 10.0 * (n as f64 / 150.0).cbrt();
        let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
        let xs: Vec<DVec3> = (0..n)
            .map(|_| DVec3::new(rng.random::<f64>(), rng.random::<f64>(), rng.random::<f64>()) * side)
            .collect();
        let moved: Vec<DVec3> = xs.iter().map(|x| *x + DVec3::splat(1e-3)).collect();
        let mut v = vec![0.0; n];
        let reps = if n >= 512 { 3 } else { 11 };
        let (dense_ms, exact) = if n <= 1024 {
            let t: Vec<f64> = (0..reps)
                .map(|_| {
                    let t = Instant::now();
                    std::hint::black_box(fiedler(&moved, &p, &mut v));
                    t.elapsed().as_secs_f64() * 1e3
                })
                .collect();
            (format!("{:.3}", median(t)), Some(fiedler(&moved, &p, &mut v)))
        } else {
            ("–".to_string(), None)
        };
        let nalgebra_ms = if n <= 1024 {
            let t: Vec<f64> = (0..reps)
                .map(|_| {
                    let t = Instant::now();
                    let mut l = nalgebra::DMatrix::<f64>::zeros(n, n);
                    for i in 0..n {
                        for j in (i + 1)..n {
                            let a = edge_weight(moved[i].distance_squared(moved[j]), &p);
                            l[(i, j)] = -a;
                            l[(j, i)] = -a;
                            l[(i, i)] += a;
                            l[(j, j)] += a;
                        }
                    }
                    std::hint::black_box(nalgebra::SymmetricEigen::new(l));
                    t.elapsed().as_secs_f64() * 1e3
                })
                .collect();
            format!("{:.3}", median(t))
        } else {
            "–".to_string()
        };
        if n <= DENSE_MAX {
            println!(
                "{n:>6} {dense_ms:>12} {nalgebra_ms:>14} {:>14} {:>14} {:>12} {:>12}",
                "(dense)", "(dense)", "–", "–"
            );
            continue;
        }
        let mut solver = FiedlerSolver::default();
        let cold: Vec<f64> = (0..reps)
            .map(|_| {
                let mut z = vec![0.0; n];
                let t = Instant::now();
                std::hint::black_box(solver.solve(&xs, &p, &mut z));
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        let mut prev = vec![0.0; n];
        solver.solve(&xs, &p, &mut prev);
        let mut lambda = 0.0;
        let warm: Vec<f64> = (0..reps)
            .map(|_| {
                let mut z = prev.clone();
                let t = Instant::now();
                lambda = solver.solve(&moved, &p, &mut z);
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        let err = match exact {
            // a disconnected draw: both are 0 to rounding
            Some(e) if e.abs() < 1e-9 => format!("abs {:.0e}", (lambda - e).abs()),
            Some(e) => format!("{:.1e}", ((lambda - e) / e).abs()),
            None => "–".to_string(),
        };
        println!(
            "{n:>6} {dense_ms:>12} {nalgebra_ms:>14} {:>11.3} ms {:>11.3} ms {:>12} {err:>12}",
            median(cold),
            median(warm),
            solver.steps
        );
    }
}
