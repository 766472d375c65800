//! A robot's local controller: everything between a state and its command — the
//! obstacle grid, the tick's neighbourhoods, the observation — in one place,
//! so the robot process and the sim's in-process controllers cannot compute
//! different things.

use glam::DVec3;
use gyroswarm_law::control::{control, estimator_round, Command, ControllerState, Observation};
use gyroswarm_law::grid::grid_reach;
use gyroswarm_law::grid::{Grid, GridView, Neighbourhood};
use gyroswarm_law::params::{Avoidance, LawParams};
use gyroswarm_law::DynamicsModel;
use shared_types::{Obstacle, RobotSample, SwarmGlobals};

/// Most obstacles a robot's candidate list holds; a robot with more within
/// the list's radius reads the grid every tick instead.
const LISTED: usize = 32;

/// A robot's obstacle candidates (a Verlet list): the obstacles whose
/// centre is within reach + skin of `anchor`, in index order, each with
/// its centre. While the robot stays within `skin` of `anchor`, every
/// obstacle within reach of it is in the list (the obstacles do not move),
/// so the grid is read only when the robot has moved that far. Each
/// candidate carries its centre, so the tick's filter does not read the
/// obstacle table (each centre read from it was a cache miss: that load
/// was 44 % of `command_in` with 1 024 robots in a process, 2026-12-20).
/// The first [`INLINE`] are in the list itself with their centres, which
/// the robots read one after another; the rest, rarely any, are ids in
/// [`LocalController`]'s `more`, whose centres are read from the table.
/// (All 32 inline with their centres made the list 1 064 bytes, and its
/// own load the miss; the rest with their centres would be 896 bytes for
/// each robot served, rarely used.)
#[derive(Debug, Clone, Copy)]
struct Listed {
    anchor: DVec3,
    kind: ListKind,
    near: [Candidate; INLINE],
}

/// Candidates a [`Listed`] holds itself (in swarm-1024, 2 000 obstacles in
/// a 40 m cube, 0.17 are expected within reach + skin = 1.1 m).
const INLINE: usize = 4;

const _: () = assert!(core::mem::size_of::<Listed>() == 32 + 32 * INLINE);

/// An obstacle of a [`Listed`]: its index and its centre.
#[derive(Debug, Clone, Copy, Default)]
struct Candidate {
    center: DVec3,
    id: u32,
}

/// What a robot's [`Listed`] holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ListKind {
    /// Nothing yet.
    Unbuilt,
    /// The first `n` of the robot's candidates.
    Listed(u32),
    /// More than [`LISTED`] candidates around `anchor`: while the robot is
    /// within the skin of it, the grid is read and filtered to the reach
    /// directly (no list is tried, nothing beyond the reach sorted).
    Crowded,
}

impl Default for Listed {
    fn default() -> Self {
        Listed {
            anchor: DVec3::ZERO,
            kind: ListKind::Unbuilt,
            near: [Candidate::default(); INLINE],
        }
    }
}

/// The law with the world it runs in; reusable buffers, no allocation once
/// they have grown.
#[derive(Debug, Clone)]
pub struct LocalController {
    params: LawParams,
    avoidance: Avoidance,
    model: DynamicsModel,
    obstacles: Vec<Obstacle>,
    /// The obstacles, bucketed for reach + skin.
    grid: Grid,
    /// The reach squared (R + largest obstacle radius + robot radius), a
    /// hair wider: rounding never drops an obstacle the law would use.
    reach2: f64,
    /// How far a robot may move before its list is rebuilt (= the reach),
    /// squared.
    skin2: f64,
    /// (reach + skin)², a hair wider.
    listed2: f64,
    /// Each robot's candidate list, by id − `base`.
    lists: Vec<Listed>,
    /// Each robot's candidates beyond its list's first [`INLINE`] (their
    /// indices), by id − `base`.
    more: Vec<[u32; LISTED - INLINE]>,
    /// The first id with a list ([`LocalController::reserve_ids`]; 0
    /// otherwise): a robot process keeps lists for its own robots only.
    base: usize,
    hood: Neighbourhood,
    nearby: Vec<u32>,
    goals: Vec<DVec3>,
}

impl LocalController {
    /// The law `avoidance` with `params` (mass included) for robots of
    /// `model` among the static `obstacles`.
    pub fn new(params: LawParams, avoidance: Avoidance, model: DynamicsModel, obstacles: Vec<Obstacle>) -> Self {
        let reach = grid_reach(&obstacles, &params);
        let skin = reach;
        LocalController {
            grid: Grid::new(&obstacles, reach + skin),
            reach2: reach * reach * (1.0 + 1e-9),
            skin2: skin * skin,
            listed2: (reach + skin) * (reach + skin) * (1.0 + 1e-9),
            lists: Vec::new(),
            more: Vec::new(),
            base: 0,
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

    /// Makes room now for the candidate lists of the robots `ids` (those
    /// served), instead of on their first tick: a process of 1 024 robots
    /// otherwise grew them, and faulted their pages in, within its first
    /// deadline. Before any robot was served, the lists start at
    /// `ids.start` (a robot below it then has none: the grid is read for
    /// it every tick).
    pub fn reserve_ids(&mut self, ids: std::ops::Range<u32>) {
        if self.lists.is_empty() {
            self.base = ids.start as usize;
        }
        let end = (ids.end as usize).saturating_sub(self.base);
        if self.lists.len() < end {
            self.lists.resize(end, Listed::default());
            self.more.resize(end, [0; LISTED - INLINE]);
        }
    }

    /// Starts a tick: buckets its robots (index = id). Neighbour lists are
    /// off until [`LocalController::begin_listed`].
    pub fn begin_tick(&mut self, robots: &[RobotSample]) {
        self.hood.rebuild(robots);
    }

    /// Every robot served from now on acts on this very state `robots`
    /// (no state faults): neighbours come from Verlet lists
    /// ([`Neighbourhood::begin_listed`]), with the same bits. `epoch`: the
    /// lists' epoch of this state and whether it is the epoch's first, as
    /// the sim checked it ([`Neighbourhood::begin_listed_given`]); None:
    /// checked here.
    pub fn begin_listed(&mut self, robots: &[RobotSample], epoch: Option<(u64, bool)>) {
        match epoch {
            Some((e, start)) => self.hood.begin_listed_given(robots, e, start, self.lists.len()),
            None => self.hood.begin_listed(robots),
        }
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
        self.obstacles_near(id, x);
        let obs = Observation {
            id,
            position: x,
            velocity: DVec3::from_array(me.velocity),
            fiedler: me.fiedler,
            globals,
            swarm_size: robots.len(),
            robots: self.hood.gather_listed(index, id, x, robots),
            obstacles: &self.obstacles,
            nearby: &self.nearby,
            goal: self.goals.get(id as usize).copied(),
        };
        control(&obs, &self.params, self.avoidance, &self.model, ctrl)
    }

    /// Robot `id`'s estimator round on `robots` (an extra round of
    /// `law.estimator_rounds`: its neighbourhood as the law would see it,
    /// the estimator stepped, nothing else), after [`Self::begin_tick`] on
    /// the same robots. Returns its message.
    pub fn estimator_round(
        &mut self,
        id: u32,
        robots: &[RobotSample],
        ctrl: &mut ControllerState,
    ) -> shared_types::EstimatorMessage {
        let me = &robots[id as usize];
        let x = DVec3::from_array(me.position);
        let obs = Observation {
            id,
            position: x,
            velocity: DVec3::from_array(me.velocity),
            fiedler: me.fiedler,
            globals: SwarmGlobals {
                lambda2: f64::NAN,
                potential: f64::NAN,
            },
            swarm_size: robots.len(),
            robots: self.hood.gather_listed(None, id, x, robots),
            obstacles: &self.obstacles,
            nearby: &[],
            goal: None,
        };
        estimator_round(&obs, &self.params, ctrl)
    }

    /// Into `nearby`, in index order: the obstacles whose centre is within
    /// reach of `x`, robot `id`'s position (no other can be in range of the
    /// law: R + radius + robot radius ≤ reach), from its candidate list
    /// while it is valid, else from the grid (the list rebuilt).
    fn obstacles_near(&mut self, id: u32, x: DVec3) {
        self.nearby.clear();
        let Some(i) = (id as usize).checked_sub(self.base) else {
            scan(&self.grid, &self.obstacles, x, self.reach2, &mut self.nearby);
            return;
        };
        if i >= self.lists.len() {
            // once per robot served, on its first tick, unless reserved
            self.reserve_ids(self.base as u32..id + 1);
        }
        let (obstacles, reach2) = (&self.obstacles, self.reach2);
        let list = &mut self.lists[i];
        let more = &mut self.more[i];
        let fresh = list.anchor.distance_squared(x) <= self.skin2;
        let nearby = &mut self.nearby;
        match (list.kind, fresh) {
            (ListKind::Listed(n), true) => {
                // the same distance as `within`'s, from the same centre
                let n = n as usize;
                nearby.extend(
                    list.near[..n.min(INLINE)]
                        .iter()
                        .filter(|c| c.center.distance_squared(x) <= reach2)
                        .map(|c| c.id),
                );
                let rest = &more[..n.saturating_sub(INLINE)];
                nearby.extend(rest.iter().copied().filter(|&k| within(obstacles, k, x, reach2)));
            }
            (ListKind::Crowded, true) => scan(&self.grid, obstacles, x, reach2, nearby),
            _ => {
                // rebuild: the candidates within reach + skin, filtered
                // before the sort, which then sorts only these
                scan(&self.grid, obstacles, x, self.listed2, nearby);
                list.anchor = x;
                list.kind = if nearby.len() <= LISTED {
                    for (c, &k) in list.near.iter_mut().zip(nearby.iter()) {
                        let center = obstacles
                            .get(k as usize)
                            .map_or(DVec3::NAN, |o| DVec3::from_array(o.center));
                        *c = Candidate { center, id: k };
                    }
                    if let Some(rest) = nearby.get(INLINE..) {
                        more[..rest.len()].copy_from_slice(rest);
                    }
                    ListKind::Listed(nearby.len() as u32)
                } else {
                    ListKind::Crowded
                };
                nearby.retain(|&k| within(obstacles, k, x, reach2));
            }
        }
    }
}

/// Into `nearby` (empty), in index order: the obstacles whose centre is
/// within `r2` (squared) of `x`, from `grid`.
fn scan(grid: &Grid, obstacles: &[Obstacle], x: DVec3, r2: f64, nearby: &mut Vec<u32>) {
    grid.for_each_near(x, |k| {
        if within(obstacles, k, x, r2) {
            nearby.push(k);
        }
    });
    nearby.sort_unstable();
}

/// Whether obstacle `k`'s centre is within `r2` (squared) of `x` (false
/// for an index not in the table).
fn within(obstacles: &[Obstacle], k: u32, x: DVec3, r2: f64) -> bool {
    obstacles
        .get(k as usize)
        .is_some_and(|o| DVec3::from_array(o.center).distance_squared(x) <= r2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use gyroswarm_law::control::control;
    use rand::{Rng, SeedableRng};

    /// A robot's obstacle candidates, from its list or from the grid, are
    /// at every step exactly the obstacles within reach in index order: on
    /// walks with steps from far below the skin to beyond it, through a
    /// sparse field and a cluster denser than a list holds.
    #[test]
    fn candidate_lists_give_what_a_scan_of_every_obstacle_gives() {
        let p = LawParams {
            sensing_radius: 0.5,
            ..LawParams::default()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut obstacles: Vec<Obstacle> = (0..2000)
            .map(|k| Obstacle {
                center: [0, 1, 2].map(|_| rng.random::<f64>() * 20.0 - 10.0),
                radius: if k % 5 == 0 { 0.3 } else { 0.0 },
            })
            .collect();
        // a cluster of 200 around (2, 2, 2): more than LISTED within reach + skin
        obstacles.extend((0..200).map(|_| Obstacle {
            center: [0, 1, 2].map(|_| 2.0 + rng.random::<f64>() * 0.6 - 0.3),
            radius: 0.0,
        }));
        let model = DynamicsModel::Kristiansen {
            mass: 1.0,
            orbit_radius: 6.778e6,
        };
        let mut local = LocalController::new(p, Avoidance::Gyroscopic, model, obstacles.clone());
        // the same with lists from id 3 on, as a robot process serving 3..10
        // keeps them: robot 0 has none, 3, 6 and 9 the lists 0, 3 and 6
        let mut based = LocalController::new(p, Avoidance::Gyroscopic, model, obstacles.clone());
        based.reserve_ids(3..10);
        assert_eq!(based.lists.len(), 7);
        let reach = grid_reach(&obstacles, &p);
        let (mut rebuilt, mut listed, mut crowded, mut crowded_kept) = (0, 0, 0, 0);
        // lists kept that hold more than INLINE (read partly from `more`)
        let mut long = 0;
        for (walk, step) in [0.004, 0.05, 0.3, 2.5].into_iter().enumerate() {
            let id = walk as u32 * 3;
            let mut x = DVec3::splat(-3.0);
            for _ in 0..3000 {
                let d = DVec3::from_array([0, 1, 2].map(|_| rng.random::<f64>() - 0.3));
                x = (x + d.normalize_or_zero() * step).clamp(DVec3::splat(-9.0), DVec3::splat(9.0));
                let before = local.lists.get(id as usize).map(|l| (l.anchor, l.kind));
                local.obstacles_near(id, x);
                let after = local.lists.get(id as usize).map(|l| (l.anchor, l.kind));
                let want: Vec<u32> = (0..obstacles.len() as u32)
                    .filter(|&k| {
                        DVec3::from_array(obstacles[k as usize].center).distance_squared(x)
                            <= reach * reach * (1.0 + 1e-9)
                    })
                    .collect();
                assert_eq!(local.nearby, want, "walk {walk} at {x}");
                based.obstacles_near(id, x);
                assert_eq!(based.nearby, want, "lists from id 3: walk {walk} at {x}");
                match after.map(|a| a.1) {
                    Some(ListKind::Crowded) if before == after => crowded_kept += 1,
                    Some(ListKind::Crowded) => crowded += 1,
                    Some(ListKind::Listed(n)) if before == after => {
                        listed += 1;
                        long += usize::from(n as usize > INLINE);
                    }
                    _ => rebuilt += 1,
                }
            }
            // the cluster itself
            local.obstacles_near(id, DVec3::splat(2.0));
            assert_eq!(
                local.lists[id as usize].kind,
                ListKind::Crowded,
                "the cluster overflows a list"
            );
            assert!(local.nearby.len() > LISTED);
        }
        assert_eq!(based.lists.len(), 7, "nothing grew for robot 0");
        assert!(based.lists[6].kind != ListKind::Unbuilt, "robot 9's list is the 7th");
        // every path was taken
        assert!(
            rebuilt > 100 && listed > 1000 && long > 100 && crowded > 0 && crowded_kept > 0,
            "{rebuilt} {listed} {long} {crowded} {crowded_kept}"
        );
    }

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
