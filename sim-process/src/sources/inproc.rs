//! The law in the sim's own process (`--controllers inproc`).

use super::{CommandSource, ControlInput, RobotFlags, RunError};
use crate::config::Scenario;
use gyroswarm_law::Command;
use robot_process::controller::codec::from_sample;
use robot_process::controller::group::{GroupConfig, RobotGroup};
use shared_types::{CommandSample, Obstacle, CMD_NO_INPUT};

/// The law in the sim's own process: the same [`RobotGroup`] as a robot
/// process runs (faults and delay compensation included), serving every
/// robot, so lockstep runs give the same bits.
pub struct InProc {
    group: RobotGroup,
    answers: Vec<CommandSample>,
    flags: RobotFlags,
}

/// The group serving robots `first .. first + count` of a run of `scn`.
pub fn group_config(scn: &Scenario, seed: u64, first: u32, count: u32) -> GroupConfig {
    GroupConfig {
        first,
        count,
        robots: scn.robots,
        seed,
        params: scn.law_params(),
        avoidance: scn.avoidance,
        model: scn.dynamics,
        dt: scn.dt,
        substeps: scn.substeps,
        faults: scn.faults,
        time_compute: false,
        terms: scn.runtime.law_terms,
        goals: Vec::new(),
    }
}

impl InProc {
    /// Controllers for the robots of a run seeded with `seed`; with `timed`,
    /// each robot's law is timed for the summary's `law_ns_per_robot_tick`
    /// (one read a robot in a tick without state faults, two in the
    /// others and in estimator rounds: docs/model.md, "Latency series";
    /// nothing else changes).
    pub fn new(scn: &Scenario, seed: u64, obstacles: &[Obstacle], goals: &[glam::DVec3], timed: bool) -> Self {
        let cfg = GroupConfig {
            time_compute: timed,
            goals: goals.iter().map(|g| g.to_array()).collect(),
            ..group_config(scn, seed, 0, scn.robots as u32)
        };
        InProc {
            group: RobotGroup::new(cfg, obstacles.to_vec(), None),
            answers: Vec::with_capacity(scn.robots),
            flags: RobotFlags::default(),
        }
    }
}

impl CommandSource for InProc {
    fn commands(&mut self, input: &ControlInput, out: &mut [Command], got: &mut [bool]) -> Result<(), RunError> {
        let header = input.header(input.tick + 1, 0);
        self.group.serve(&header, input.samples, 0, &mut self.answers);
        for a in &self.answers {
            let i = a.robot as usize;
            self.flags.count(a);
            if a.flags & CMD_NO_INPUT == 0 {
                out[i] = from_sample(a);
                got[i] = true;
            }
        }
        Ok(())
    }

    fn estimator_round(&mut self, input: &ControlInput, out: &mut [Command], got: &mut [bool]) -> Result<(), RunError> {
        let header = input.header(input.tick + 1, 0);
        self.group.serve_round(&header, input.samples, 0, &mut self.answers);
        for a in &self.answers {
            if a.flags & CMD_NO_INPUT == 0 {
                let i = a.robot as usize;
                out[i] = from_sample(a);
                got[i] = true;
            }
        }
        Ok(())
    }

    fn robot_flags(&self) -> RobotFlags {
        self.flags
    }
}
