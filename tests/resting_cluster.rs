//! Shows what the printed law does to a resting cluster (docs/model.md#collision-avoidance, "edge
//! behaviour at rest"): with x' = 0 every robot within R is active, braking
//! pushes with magnitude γ and the gyroscopic force never switches off, so
//! robots placed at rest closer than R do not stay at rest.

mod common;
use glam::DVec3;
use gyroswarm_law::{Avoidance, DynamicsModel};
use sim_process::engine::physics::State;
use sim_process::engine::Simulation;
use sim_process::observe::{Sink, TickView};

#[derive(Default)]
struct Watch {
    max_speed: f64,
    first_tick_braking: Option<f64>,
}

impl Sink for Watch {
    fn tick(&mut self, v: &TickView) {
        for s in v.states {
            self.max_speed = self.max_speed.max(s.v.length());
        }
        if v.tick == 0 {
            self.first_tick_braking = Some(v.commands[0].b.length());
        }
    }
}

#[test]
fn robots_at_rest_within_r_are_pushed_apart() {
    let mut s = common::paper();
    s.dynamics = DynamicsModel::DoubleIntegrator {
        mass: 1.0,
        damping: 0.0,
    };
    s.avoidance = Avoidance::Gyroscopic;
    s.robots = 2;
    s.obstacles = 0;
    s.duration = 30.0;
    s.validate().unwrap();
    let p = s.law_params();
    // clearance 0.2 m < R = 0.5 m, both at rest: the rendezvous is "reached"
    let initial = vec![
        State {
            x: DVec3::new(-0.15, 0.0, 0.0),
            v: DVec3::ZERO,
        },
        State {
            x: DVec3::new(0.15, 0.0, 0.0),
            v: DVec3::ZERO,
        },
    ];
    let mut sim = Simulation::with_world(&s, 3, Vec::new(), initial);
    let mut w = Watch::default();
    while sim.step(&mut w) {}
    let r = sim.finish();
    let clearance0 = 0.3 - 2.0 * p.robot_radius;
    // At rest β = −γ: braking has magnitude γ = 2(K̄ + Ū)/‖n⁰‖ ≥ 2K̄/‖n⁰‖.
    let gamma_floor = 2.0 * p.k_bar() / clearance0;
    assert!(
        w.first_tick_braking.unwrap() >= gamma_floor,
        "{:?} vs {gamma_floor}",
        w.first_tick_braking
    );
    // One held tick of that force already moves each robot by γ dt / m.
    let kick = gamma_floor * s.dt / p.mass;
    assert!(
        w.max_speed >= 0.9 * kick,
        "the resting pair was set moving: {} vs {kick}",
        w.max_speed
    );
    assert!(r.min_robot_robot_distance_m.unwrap() > 0.0);
    assert_eq!(r.collisions, 0);
    eprintln!(
        "max speed {} final max speed {} settled {}",
        w.max_speed, r.final_max_speed_m_s, r.settled
    );
}

/// The largest speed any robot reaches over a run of `scenarios/resting-cluster.toml` with `law`.
fn resting_cluster_max_speed(law: sim_process::config::Law) -> (f64, sim_process::observe::summary::RunSummary) {
    let mut s = sim_process::config::load(&common::scenario_path("resting-cluster.toml"), &[]).unwrap();
    s.set_law(law);
    assert!(s.duration >= 10.0, "the cluster must be watched for at least 10 s");
    let sim = Simulation::new(&s, s.seed).unwrap();
    let mut w = Watch::default();
    let r = sim.run(&mut w);
    (w.max_speed, r)
}

#[test]
fn a_cluster_at_rest_with_nothing_desired_stays_at_rest_unless_the_law_is_the_printed_one() {
    use sim_process::config::Law;
    // u_d = 0 at rest (no rendezvous, no goal) and everything within R:
    // the printed activation kicks the robots at once, ...
    let (printed, _) = resting_cluster_max_speed(Law::Gyroscopic);
    assert!(printed > 1e-3, "the printed law left the cluster at rest: {printed}");
    // ... the approaching activation, ORCA and the CBF leave it at rest
    for law in [Law::GyroscopicApproaching, Law::Orca, Law::Cbf] {
        let (v, r) = resting_cluster_max_speed(law);
        assert!(v < 1e-6, "{law}: a robot reached {v} m/s");
        assert_eq!(r.collisions, 0, "{law}");
        assert!(r.sim_time_s >= 10.0);
    }
}
