//! Each law's known failure, in the scenarios that show it (README,
//! "Where each law fails"): ORCA (and the CBF) deadlock in the exactly
//! symmetric antipodal swap, where the gyroscopic law gets through; the
//! CBF's QP becomes infeasible in a dense cluster with a tight force bound,
//! and the robot still gets a defined input, counted as a fallback.

mod common;
use sim_process::config::{load, Law};
use sim_process::engine::Simulation;
use sim_process::observe::summary::RunSummary;
use sim_process::observe::NoSink;

fn run(file: &str, law: Law) -> RunSummary {
    let mut s = load(&common::scenario_path(file), &[]).unwrap();
    s.set_law(law);
    Simulation::new(&s, s.seed).unwrap().run(&mut NoSink)
}

#[test]
fn orca_and_the_cbf_deadlock_in_the_symmetric_swap_the_gyroscopic_law_gets_through() {
    for n in [2, 8] {
        let file = format!("antipodal-swap-{n}.toml");
        let g = run(&file, Law::Gyroscopic);
        assert!(g.converged, "{file}: gyroscopic did not reach the goals: {g:?}");
        assert_eq!(g.collisions, 0, "{file}");
        for law in [Law::Orca, Law::Cbf] {
            let r = run(&file, law);
            // stopped short of the goals, not moving, not in contact
            assert!(!r.converged, "{file}: {law} reached the goals");
            assert!(
                r.final_max_speed_m_s < 1e-3,
                "{file}: {law} still moving: {}",
                r.final_max_speed_m_s
            );
            assert_eq!(r.collisions, 0, "{file}: {law}");
        }
    }
}

#[test]
fn the_cbf_qp_becomes_infeasible_in_a_dense_cluster_and_falls_back() {
    let r = run("cbf-dense-cluster.toml", Law::Cbf);
    assert!(r.law_fallbacks > 0, "no infeasible tick: {r:?}");
    // every fallback input reached the physics: finite and within u_max
    assert_eq!(r.faults.commands_rejected, 0);
    assert!(r.max_input_n.is_finite());
    // the same world with the rule's bound (8 N) is feasible throughout
    let mut s = load(&common::scenario_path("cbf-dense-cluster.toml"), &[]).unwrap();
    s.law.cbf_force_max = 8.0;
    let wide = Simulation::new(&s, s.seed).unwrap().run(&mut NoSink);
    assert!(
        wide.law_fallbacks < r.law_fallbacks,
        "{} vs {}",
        wide.law_fallbacks,
        r.law_fallbacks
    );
}
