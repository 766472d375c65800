//! Proves that λ₂ and the Fiedler vector cost no allocation once the
//! solver's buffers have grown: the dense path (up to `DENSE_MAX` robots,
//! every tick of the paper's scenarios) and Lanczos (above it).

use glam::DVec3;
use gyroswarm_law::connectivity::{FiedlerSolver, DENSE_MAX};
use gyroswarm_law::LawParams;
use rand::{Rng, SeedableRng};
use robot_process::alloc_count::{thread_allocations, CountingAllocator};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// A connected swarm of `n` robots at constant density, and the same
/// swarm moved 1 mm.
fn two_swarms(n: usize) -> (Vec<DVec3>, Vec<DVec3>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(n as u64);
    let side = 10.0 * (n as f64 / 150.0).cbrt();
    let a: Vec<DVec3> = (0..n)
        .map(|_| DVec3::new(rng.random::<f64>(), rng.random::<f64>(), rng.random::<f64>()) * side)
        .collect();
    let b = a
        .iter()
        .enumerate()
        .map(|(i, x)| *x + DVec3::new((i as f64).sin(), (i as f64).cos(), 0.5) * 1e-3)
        .collect();
    (a, b)
}

#[test]
fn lambda2_allocates_nothing_in_steady_state() {
    let p = LawParams {
        comm_radius: 3.0,
        ..LawParams::default()
    };
    // dense (16 robots, 128) and Lanczos (300)
    for n in [16, DENSE_MAX, 300] {
        let (a, b) = two_swarms(n);
        let mut solver = FiedlerSolver::default();
        let mut v = vec![0.0; n];
        // warm-up: both graphs, so the buffers fit either
        let cold = solver.solve(&a, &p, &mut v);
        solver.solve(&b, &p, &mut v);
        assert!(cold > 1e-3, "N = {n}: a connected swarm (λ₂ = {cold})");
        let before = thread_allocations();
        let mut sum = 0.0;
        for k in 0..20 {
            sum += solver.solve(if k % 2 == 0 { &a } else { &b }, &p, &mut v);
        }
        let made = thread_allocations() - before;
        assert_eq!(made, 0, "N = {n}: {made} allocations in 20 solves");
        assert!(sum.is_finite() && sum > 0.0);
    }
}
