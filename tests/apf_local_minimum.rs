//! Proves the paper's qualitative claim on a world built for it: the
//! printed APF (78) stalls in a local minimum short of rendezvous, with
//! u nearly cancelling u_d, while the gyroscopic law reaches rendezvous.

mod common;
use gyroswarm_law::Avoidance;
use sim_process::config::scenario::load;
use sim_process::engine::Simulation;
use sim_process::observe::NoSink;

#[test]
fn apf_stalls_where_the_gyroscopic_law_converges() {
    let base = load(&common::scenario_path("apf-local-minimum.toml"), &[]).unwrap();
    let run = |a: Avoidance| {
        let mut s = base.clone();
        s.avoidance = a;
        Simulation::new(&s, s.seed).unwrap().run(&mut NoSink)
    };
    let apf = run(Avoidance::Apf);
    let gyro = run(Avoidance::Gyroscopic);
    assert!(!apf.converged, "APF should stall: {apf:#?}");
    assert!(apf.final_max_speed_m_s < 1e-3, "stalled means at rest");
    assert!(apf.min_robot_robot_distance_m.unwrap() > 5.0, "still far apart");
    assert!(apf.distortion.mean.unwrap() < 0.1, "u nearly cancels u_d (Figure 1b)");
    assert!(gyro.converged, "{gyro:#?}");
    assert_eq!(gyro.collisions, 0);
    assert_eq!(apf.collisions, 0);
}
