//! Serving robots: everything between a state and a robot's command — the
//! obstacle grid, the tick's neighbourhoods, the observation — in one place,
//! so the robot process and the sim's in-process controllers cannot compute
//! different things.

use crate::grid::{Neighbourhood, ObstacleGrid};
use crate::law::{control, Command, ControllerState, Observation};
use crate::params::{Avoidance, LawParams};
use crate::runtime::grid_reach;
use crate::DynamicsModel;
use glam::DVec3;
use shared_types::{Obstacle, RobotSample, SwarmGlobals};

/// The law with the world it runs in; reusable buffers, no allocation once
/// they have grown.
#[derive(Debug, Clone)]
pub struct Server {
    params: LawParams,
    avoidance: Avoidance,
    model: DynamicsModel,
    obstacles: Vec<Obstacle>,
    grid: ObstacleGrid,
    hood: Neighbourhood,
    nearby: Vec<u32>,
}

impl Server {
    /// The law `avoidance` with `params` (mass included) for robots of
    /// `model` among the static `obstacles`.
    pub fn new(params: LawParams, avoidance: Avoidance, model: DynamicsModel, obstacles: Vec<Obstacle>) -> Self {
        Server {
            grid: ObstacleGrid::new(&obstacles, grid_reach(&obstacles, &params)),
            hood: Neighbourhood::new(&params),
            nearby: Vec::with_capacity(obstacles.len().min(4096)),
            params,
            avoidance,
            model,
            obstacles,
        }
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
        let me = &robots[id as usize];
        let x = DVec3::from_array(me.position);
        self.grid.query(x, &mut self.nearby);
        let obs = Observation {
            id,
            position: x,
            velocity: DVec3::from_array(me.velocity),
            fiedler: me.fiedler,
            globals,
            swarm_size: robots.len(),
            robots: self.hood.gather(x, robots),
            obstacles: &self.obstacles,
            nearby: &self.nearby,
        };
        control(&obs, &self.params, self.avoidance, &self.model, ctrl)
    }
}
