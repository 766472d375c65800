//! What λ₂ costs with a dense eigen-decomposition (nalgebra), against N:
//! `cargo run --release --example lambda2_cost`. Prints the median of a few
//! calls per N, for positions uniform in a cube at constant density.

use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use robot_process::connectivity::fiedler;
use robot_process::LawParams;
use std::time::Instant;

fn main() {
    let p = LawParams {
        comm_radius: 3.0,
        ..LawParams::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    println!("{:>6} {:>12}", "N", "median (ms)");
    for n in [16usize, 64, 256, 512, 1024] {
        // constant density: 4 robots per 10 m cube
        let side = 10.0 * (n as f64 / 4.0).cbrt();
        let xs: Vec<DVec3> = (0..n)
            .map(|_| DVec3::new(rng.random::<f64>(), rng.random::<f64>(), rng.random::<f64>()) * side)
            .collect();
        let mut v = vec![0.0; n];
        let reps = if n >= 512 { 3 } else { 15 };
        let mut times: Vec<f64> = (0..reps)
            .map(|_| {
                let t = Instant::now();
                std::hint::black_box(fiedler(&xs, &p, &mut v));
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        times.sort_by(f64::total_cmp);
        println!("{n:>6} {:>12.3}", times[times.len() / 2]);
    }
}
