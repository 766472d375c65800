//! A robot's local controller: everything between a state and its command — the
//! obstacle grid, the tick's neighbourhoods, the observation — in one place,
//! so the robot process and the sim's in-process controllers cannot compute
//! different things.

use glam::DVec3;
use gyroswarm_law::control::{control, Command, ControllerState, Observation};
use gyroswarm_law::grid::grid_reach;
use gyroswarm_law::grid::{Grid, GridView, Neighbourhood};
use gyroswarm_law::params::{Avoidance, LawParams};
use gyroswarm_law::DynamicsModel;
use shared_types::{Obstacle, RobotSample, SwarmGlobals};

/// The law with the world it runs in; reusable buffers, no allocation once
/// they have grown.
#[derive(Debug, Clone)]
pub struct LocalController {
    params: LawParams,
    avoidance: Avoidance,
    model: DynamicsModel,
    obstacles: Vec<Obstacle>,
    grid: Grid,
    /// The grid's reach squared, a hair wider (rounding never drops an
    /// obstacle the law would use).
    reach2: f64,
    hood: Neighbourhood,
    nearby: Vec<u32>,
    goals: Vec<DVec3>,
}

impl LocalController {
    /// The law `avoidance` with `params` (mass included) for robots of
    /// `model` among the static `obstacles`.
    pub fn new(params: LawParams, avoidance: Avoidance, model: DynamicsModel, obstacles: Vec<Obstacle>) -> Self {
        let reach = grid_reach(&obstacles, &params);
        LocalController {
            grid: Grid::new(&obstacles, reach),
            reach2: reach * reach * (1.0 + 1e-9),
            hood: Neighbourhood::new(&params),
            nearby: Vec::with_capacity(obstacles.len().min(4096)),
            params,
            avoidance,
            model,
            obstacles,
            goals: Vec::new(),
        }
    }

    /// Gives robot id its goal `goals[id]` (empty: no goals, rendezvous only).
    pub fn set_goals(&mut self, goals: Vec<DVec3>) {
        self.goals = goals;
    }

    /// Starts a tick: buckets its robots (index = id).
    pub fn begin_tick(&mut self, robots: &[RobotSample]) {
        self.hood.rebuild(robots);
    }

    /// Robot `id`'s command for this tick's `robots` and `globals`.
    pub fn command(
        &mut self,
        id: u32,
        robots: &[RobotSample],
        globals: SwarmGlobals,
        ctrl: &mut ControllerState,
    ) -> Command {
        self.command_in(None, id, robots, globals, ctrl)
    }

    /// [`LocalController::command`] with the neighbours found through `index` (the
    /// sim's neighbourhood index of this state sample; then no
    /// [`LocalController::begin_tick`] is needed).
    pub fn command_in(
        &mut self,
        index: Option<&GridView>,
        id: u32,
        robots: &[RobotSample],
        globals: SwarmGlobals,
        ctrl: &mut ControllerState,
    ) -> Command {
        let me = &robots[id as usize];
        let x = DVec3::from_array(me.position);
        // the obstacles whose centre is within reach (no other can be in
        // range of the law: R + radius + robot radius ≤ reach), in index
        // order; filtered before the sort, which then sorts only these
        self.nearby.clear();
        let (nearby, obstacles, reach2) = (&mut self.nearby, &self.obstacles, self.reach2);
        self.grid.for_each_near(x, |k| {
            if obstacles
                .get(k as usize)
                .is_some_and(|o| DVec3::from_array(o.center).distance_squared(x) <= reach2)
            {
                nearby.push(k);
            }
        });
        self.nearby.sort_unstable();
        let obs = Observation {
            id,
            position: x,
            velocity: DVec3::from_array(me.velocity),
            fiedler: me.fiedler,
            globals,
            swarm_size: robots.len(),
            robots: self.hood.gather_in(index, x, robots),
            obstacles: &self.obstacles,
            nearby: &self.nearby,
            goal: self.goals.get(id as usize).copied(),
        };
        control(&obs, &self.params, self.avoidance, &self.model, ctrl)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gyroswarm_law::control::control;
    use rand::{Rng, SeedableRng};

    /// The grids only narrow what the law looks at: for a swarm big enough
    /// to be bucketed, every robot's command equals, bit for bit, the law
    /// run over the whole swarm and the whole obstacle table.
    #[test]
    fn neighbourhoods_give_the_bits_of_a_full_scan() {
        let p = LawParams {
            comm_radius: 1.5,
            sensing_radius: 0.6,
            braking_energy: gyroswarm_law::params::BrakingEnergy::OwnShare,
            connectivity: false,
            ..LawParams::default()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut pt = |side: f64| [0, 1, 2].map(|_| rng.random::<f64>() * side);
        let robots: Vec<RobotSample> = (0..400u32)
            .map(|id| RobotSample {
                position: pt(12.0),
                velocity: pt(0.4).map(|v| v - 0.2),
                fiedler: 0.0,
                id,
                status: 0,
                estimator: Default::default(),
            })
            .collect();
        let obstacles: Vec<Obstacle> = (0..3000)
            .map(|k| Obstacle {
                center: pt(12.0),
                radius: if k % 7 == 0 { 0.2 } else { 0.0 },
            })
            .collect();
        let model = DynamicsModel::Kristiansen {
            mass: 1.0,
            orbit_radius: 6.778e6,
        };
        let globals = SwarmGlobals::default();
        for avoidance in [Avoidance::Gyroscopic, Avoidance::Apf] {
            let mut local = LocalController::new(p, avoidance, model, obstacles.clone());
            local.begin_tick(&robots);
            let all: Vec<u32> = (0..obstacles.len() as u32).collect();
            let mut used = 0;
            for r in &robots {
                let mut a = ControllerState::new(1, r.id);
                let mut b = ControllerState::new(1, r.id);
                let got = local.command(r.id, &robots, globals, &mut a);
                let obs = Observation {
                    id: r.id,
                    position: DVec3::from_array(r.position),
                    velocity: DVec3::from_array(r.velocity),
                    fiedler: 0.0,
                    globals,
                    swarm_size: robots.len(),
                    robots: &robots,
                    obstacles: &obstacles,
                    nearby: &all,
                    goal: None,
                };
                let want = control(&obs, &p, avoidance, &model, &mut b);
                assert_eq!(got.u.to_array().map(f64::to_bits), want.u.to_array().map(f64::to_bits));
                assert_eq!(got, want);
                used += usize::from(got.active > 0);
            }
            assert!(used > 20, "{avoidance:?}: the test exercises avoidance ({used} robots)");
        }
    }
}
