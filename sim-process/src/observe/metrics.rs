//! What a run measures: distortion δ (79), distances, collisions,
//! convergence and settling (docs/model.md#convergence), total energy U^d + K.

use crate::engine::pairs::NearPairs;
use crate::engine::physics::State;
use glam::DVec3;
use gyroswarm_law::Command;
use serde::Serialize;

/// Running mean and standard deviation, by Welford's algorithm: the
/// squared deviations are summed about the running mean, so a spread small
/// against the mean is not lost to cancellation (as in Σx²/n − m²).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Moments {
    /// Number of samples.
    pub count: u64,
    /// Mean of the samples so far (0 without samples).
    mean: f64,
    /// Sum of squared deviations from the mean.
    m2: f64,
}

impl Moments {
    /// Adds a sample.
    pub fn add(&mut self, v: f64) {
        self.count += 1;
        let d = v - self.mean;
        self.mean += d / self.count as f64;
        // d and v − (new mean) have the same sign: m2 never decreases
        self.m2 += d * (v - self.mean);
    }

    /// Mean (`None` without samples).
    pub fn mean(&self) -> Option<f64> {
        (self.count > 0).then_some(self.mean)
    }

    /// Population standard deviation (`None` without samples).
    pub fn std(&self) -> Option<f64> {
        (self.count > 0).then(|| (self.m2 / self.count as f64).sqrt())
    }

    /// Sample standard deviation, over n − 1 (`None` below two samples).
    pub fn sample_std(&self) -> Option<f64> {
        (self.count > 1).then(|| (self.m2 / (self.count - 1) as f64).sqrt())
    }
}

impl FromIterator<f64> for Moments {
    fn from_iter<I: IntoIterator<Item = f64>>(iter: I) -> Self {
        let mut m = Self::default();
        iter.into_iter().for_each(|v| m.add(v));
        m
    }
}

/// A contact between robot `robot` and obstacle `other` (static index, or
/// `u32::MAX - id` for a robot).
type Contact = (u32, u32);

/// Accumulates a run's metrics tick by tick; allocation-free once the
/// contact buffers have grown.
#[derive(Debug, Clone)]
pub struct Metrics {
    /// Least robot–obstacle clearance seen, m.
    pub min_robot_obstacle: f64,
    /// Least robot–robot clearance seen, m.
    pub min_robot_robot: f64,
    /// Robot–obstacle contacts begun.
    pub collisions_robot_obstacle: u64,
    /// Robot–robot contacts begun.
    pub collisions_robot_robot: u64,
    /// δ over the samples so far.
    pub delta: Moments,
    conv_since: Option<(f64, Moments)>,
    /// (time, δ up to then) at which rendezvous was reached.
    pub converged_at: Option<(f64, Moments)>,
    settle_since: Option<f64>,
    /// Time at which the swarm settled.
    pub settled_at: Option<f64>,
    /// First total energy, J.
    pub energy_first: Option<f64>,
    /// Last total energy, J.
    pub energy_last: f64,
    /// Sum of the tick-to-tick rises of total energy, J.
    pub energy_rise_total: f64,
    /// Largest tick-to-tick rise, J.
    pub energy_rise_max: f64,
    /// Least λ₂ seen.
    pub lambda2_min: f64,
    /// λ₂ against ε and, with the estimator, the estimate's error.
    pub lambda2: Lambda2Track,
    contacts: Vec<Contact>,
    contacts_next: Vec<Contact>,
    /// Each robot's goal (empty: rendezvous, converged near the centroid).
    pub goals: Vec<DVec3>,
}

/// The exact λ₂ over a run against ε, and the estimators' worst relative
/// error |λ̂₂,i − λ₂|/λ₂ tick by tick (docs/model.md#estimator).
#[derive(Debug, Clone)]
pub struct Lambda2Track {
    /// Ticks observed.
    pub ticks: u64,
    /// Ticks at which the exact λ₂ was below ε (connectivity lost, or as
    /// good as).
    pub below_epsilon_ticks: u64,
    /// When λ₂ first fell below ε, s.
    pub first_below_epsilon_s: Option<f64>,
    /// The worst robot's relative error per tick, in parts per 10⁹, over
    /// the ticks the law used the estimate (after its warm-up) with λ₂
    /// below κ (where it can be exact).
    pub error_ppb: hdrhistogram::Histogram<u64>,
    /// Ticks with an estimate and λ₂ ≥ κ: the estimate saturates at κ,
    /// below λ₂ (the barrier's safe side); not in `error_ppb`.
    pub saturated_ticks: u64,
    /// Largest worst-robot error, relative.
    pub error_max: f64,
    /// Ticks with an estimate whose error was not finite (λ₂ = 0, or a NaN).
    pub error_undefined: u64,
    /// When every robot's estimate was first within 5 % of λ₂, s.
    pub within_5pct_s: Option<f64>,
    /// Robot-rounds of the extra estimator rounds (`law.estimator_rounds`
    /// > 1), live robots only.
    pub round_messages: u64,
    /// Of those, the ones whose message did not come (late, dropped, no
    /// state): the robot's message held.
    pub round_messages_missed: u64,
}

/// Largest error the histogram resolves (relative); above it, clamped.
const ERROR_MAX_PPB: u64 = 1_000_000_000_000;

impl Default for Lambda2Track {
    #[allow(clippy::expect_used)]
    fn default() -> Self {
        Lambda2Track {
            ticks: 0,
            below_epsilon_ticks: 0,
            first_below_epsilon_s: None,
            // 3 significant digits from 1e-9 to 1000
            error_ppb: hdrhistogram::Histogram::new_with_bounds(1, ERROR_MAX_PPB, 3).expect("valid constant bounds"),
            error_max: 0.0,
            saturated_ticks: 0,
            error_undefined: 0,
            within_5pct_s: None,
            round_messages: 0,
            round_messages_missed: 0,
        }
    }
}

impl Lambda2Track {
    /// The worst robot's error at quantile `q` (relative), if any tick had an estimate.
    pub fn error_quantile(&self, q: f64) -> Option<f64> {
        (!self.error_ppb.is_empty()).then(|| self.error_ppb.value_at_quantile(q) as f64 * 1e-9)
    }
}

/// Above this many robot–obstacle (or robot–robot) pairs, distances are
/// taken over the near pairs' lists ([`NearPairs`]: the pairs within
/// [`robot_reach`] (the close list) and [`obstacle_reach`], and some
/// beyond): exact for contacts and for any minimum below the reach.
pub const ALL_PAIRS_LIMIT: usize = 50_000;
/// Least reach of the large-swarm distances, m.
pub const NEIGHBOURHOOD_CELL: f64 = 0.5;

/// Centre distance within which robot pairs count for the large-swarm
/// clearances, m.
pub fn robot_reach(r_robot: f64) -> f64 {
    NEIGHBOURHOOD_CELL.max(2.0 * r_robot)
}

/// Centre distance within which robot–obstacle pairs count for the
/// large-swarm clearances, m.
pub fn obstacle_reach(obstacles: &[shared_types::Obstacle], r_robot: f64) -> f64 {
    let max_r = obstacles.iter().map(|o| o.radius).fold(0.0, f64::max);
    NEIGHBOURHOOD_CELL.max(max_r + r_robot)
}

impl Metrics {
    /// Tick at `t`: the exact λ₂, the estimators' (least, largest) λ̂₂ if
    /// they run (`used`: the same once the law acts on it, after its
    /// warm-up), the ε of eq (76) and the estimator's κ.
    pub fn observe_lambda2(
        &mut self,
        t: f64,
        exact: f64,
        estimate: Option<(f64, f64)>,
        used: Option<(f64, f64)>,
        epsilon: f64,
        kappa: f64,
    ) {
        let l = &mut self.lambda2;
        l.ticks += 1;
        if exact.is_nan() || exact < epsilon {
            l.below_epsilon_ticks += 1;
            l.first_below_epsilon_s.get_or_insert(t);
        }
        let error = |(lo, hi): (f64, f64)| (exact - lo).abs().max((hi - exact).abs()) / exact;
        if let Some(e) = estimate.map(error) {
            if e <= 0.05 {
                l.within_5pct_s.get_or_insert(t);
            }
        }
        let Some(err) = used.map(error) else {
            return;
        };
        if exact >= kappa {
            l.saturated_ticks += 1;
        } else if err.is_finite() && exact > 0.0 {
            l.error_max = l.error_max.max(err);
            let ppb = (err * 1e9).round().clamp(1.0, ERROR_MAX_PPB as f64) as u64;
            l.error_ppb.saturating_record(ppb);
        } else {
            l.error_undefined += 1;
        }
    }
}

impl Default for Metrics {
    fn default() -> Self {
        Metrics {
            min_robot_obstacle: f64::INFINITY,
            min_robot_robot: f64::INFINITY,
            collisions_robot_obstacle: 0,
            collisions_robot_robot: 0,
            delta: Moments::default(),
            conv_since: None,
            converged_at: None,
            settle_since: None,
            settled_at: None,
            energy_first: None,
            energy_last: 0.0,
            energy_rise_total: 0.0,
            energy_rise_max: 0.0,
            lambda2_min: f64::INFINITY,
            lambda2: Lambda2Track::default(),
            contacts: Vec::with_capacity(16),
            contacts_next: Vec::with_capacity(16),
            goals: Vec::new(),
        }
    }
}

/// The clearances of one state.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Distances {
    /// Least robot–obstacle clearance, m.
    pub robot_obstacle: f64,
    /// Least robot–robot clearance, m.
    pub robot_robot: f64,
    /// New contacts begun (robot–obstacle, robot–robot).
    pub new_collisions: (u64, u64),
}

impl Metrics {
    /// Whether `robots` robots among `obstacles` obstacles are few enough
    /// for the clearances of all pairs each tick.
    pub fn all_pairs(robots: usize, obstacles: usize) -> bool {
        robots * obstacles <= ALL_PAIRS_LIMIT && robots * robots <= ALL_PAIRS_LIMIT
    }

    /// Distances and collisions of a state: over all pairs, or over `near`'s
    /// lists (kept up to this state) where [`Metrics::all_pairs`] says no.
    pub fn observe_state(
        &mut self,
        states: &[State],
        obstacles: &[shared_types::Obstacle],
        r_robot: f64,
        near: Option<&NearPairs>,
    ) -> Distances {
        let mut ro = f64::INFINITY;
        let mut rr = f64::INFINITY;
        self.contacts_next.clear();
        let n = states.len();
        match near {
            Some(near) if !Self::all_pairs(n, obstacles.len()) => {
                // a minimum is order-independent; contacts are sorted below
                let contacts = &mut self.contacts_next;
                near.for_each_obstacle(|i, k| {
                    if let (Some(s), Some(o)) = (states.get(i), obstacles.get(k)) {
                        let c = DVec3::from_array(o.center).distance(s.x) - o.radius - r_robot;
                        ro = ro.min(c);
                        if c < 0.0 {
                            contacts.push((i as u32, k as u32));
                        }
                    }
                });
                // the least √d² − 2r is √(least d²) − 2r, bit for bit (both
                // roundings are monotone): one root a tick, not one a pair
                let touch2 = 4.0 * r_robot * r_robot * (1.0 + 1e-6);
                let mut d2_min = f64::INFINITY;
                near.for_each_close_pair(|i, j| {
                    if let (Some(s), Some(t)) = (states.get(i), states.get(j)) {
                        let d2 = s.x.distance_squared(t.x);
                        d2_min = d2_min.min(d2);
                        if d2 <= touch2 && d2.sqrt() - 2.0 * r_robot < 0.0 {
                            contacts.push((i as u32, u32::MAX - j as u32));
                        }
                    }
                });
                rr = d2_min.sqrt() - 2.0 * r_robot;
            }
            _ => {
                for (i, s) in states.iter().enumerate() {
                    for (k, o) in obstacles.iter().enumerate() {
                        let c = DVec3::from_array(o.center).distance(s.x) - o.radius - r_robot;
                        ro = ro.min(c);
                        if c < 0.0 {
                            self.contacts_next.push((i as u32, k as u32));
                        }
                    }
                    for (j, t) in states.iter().enumerate().skip(i + 1) {
                        let c = s.x.distance(t.x) - 2.0 * r_robot;
                        rr = rr.min(c);
                        if c < 0.0 {
                            self.contacts_next.push((i as u32, u32::MAX - j as u32));
                        }
                    }
                }
            }
        }
        self.contacts_next.sort_unstable();
        let mut new = (0, 0);
        for c in &self.contacts_next {
            if self.contacts.binary_search(c).is_err() {
                if c.1 > u32::MAX / 2 {
                    new.1 += 1;
                } else {
                    new.0 += 1;
                }
            }
        }
        std::mem::swap(&mut self.contacts, &mut self.contacts_next);
        self.collisions_robot_obstacle += new.0;
        self.collisions_robot_robot += new.1;
        self.min_robot_obstacle = self.min_robot_obstacle.min(ro);
        self.min_robot_robot = self.min_robot_robot.min(rr);
        Distances {
            robot_obstacle: ro,
            robot_robot: rr,
            new_collisions: new,
        }
    }

    /// Convergence and settling of the state at time `t`, then δ of the
    /// commands computed from it (so the δ average stops where the
    /// convergence window begins).
    pub fn observe_tick(
        &mut self,
        t: f64,
        states: &[State],
        cmds: &[Command],
        c: &crate::config::scenario::Convergence,
    ) {
        let n = states.len().max(1) as f64;
        let centroid = states.iter().fold(DVec3::ZERO, |a, s| a + s.x) / n;
        // with goals: every robot near its own goal; else near the centroid
        let within = if self.goals.is_empty() {
            states.iter().all(|s| s.x.distance(centroid) <= c.converge_radius.get())
        } else {
            states
                .iter()
                .zip(&self.goals)
                .all(|(s, g)| s.x.distance(*g) <= c.converge_radius.get())
        };
        let slow = states.iter().all(|s| s.v.length() < c.converge_speed.get());
        if within {
            let since = *self.conv_since.get_or_insert((t, self.delta));
            if self.converged_at.is_none() && t - since.0 >= c.converge_hold.get() {
                self.converged_at = Some(since);
            }
        } else {
            self.conv_since = None;
        }
        if within && slow {
            let since = *self.settle_since.get_or_insert(t);
            if self.settled_at.is_none() && t - since >= c.converge_hold.get() {
                self.settled_at = Some(since);
            }
        } else {
            self.settle_since = None;
        }
        for cmd in cmds {
            if let Some(d) = cmd.delta {
                self.delta.add(d);
            }
        }
    }

    /// Total energy at a tick.
    pub fn observe_energy(&mut self, e: f64) {
        match self.energy_first {
            None => self.energy_first = Some(e),
            Some(_) => {
                let rise = e - self.energy_last;
                if rise > 0.0 {
                    self.energy_rise_total += rise;
                    self.energy_rise_max = self.energy_rise_max.max(rise);
                }
            }
        }
        self.energy_last = e;
    }

    /// δ of the run: until convergence, or over the whole run.
    pub fn distortion(&self) -> Moments {
        self.converged_at.map(|(_, m)| m).unwrap_or(self.delta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A clustered swarm among obstacles, moving, with contacts begun and
    /// ended: the near pairs' lists give all pairs' contacts and new
    /// collisions, and their minima wherever those are below the reach.
    #[test]
    fn near_pairs_give_the_all_pairs_clearances() {
        let r = 0.05;
        let mut seed = 3u64;
        let mut lcg = move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let obstacles: Vec<shared_types::Obstacle> = (0..300)
            .map(|k| shared_types::Obstacle {
                center: [lcg() * 6.0, lcg() * 6.0, lcg() * 6.0],
                radius: if k % 3 == 0 { 0.2 } else { 0.0 },
            })
            .collect();
        let mut states: Vec<State> = (0..400)
            .map(|i| State {
                x: DVec3::new(lcg(), lcg(), lcg()) * if i % 4 == 0 { 6.0 } else { 1.2 },
                v: (DVec3::new(lcg(), lcg(), lcg()) - 0.5) * 0.01,
            })
            .collect();
        assert!(!Metrics::all_pairs(states.len(), obstacles.len()));
        let mut near = NearPairs::new(1.0, robot_reach(r), obstacle_reach(&obstacles, r), &obstacles);
        let (mut all, mut listed) = (Metrics::default(), Metrics::default());
        let (mut below_reach, mut contacts) = ((0, 0), 0);
        for _ in 0..200 {
            for s in states.iter_mut() {
                s.x += s.v;
            }
            let x: Vec<DVec3> = states.iter().map(|s| s.x).collect();
            near.update(&x);
            let a = all.observe_state(&states, &obstacles, r, None);
            let b = listed.observe_state(&states, &obstacles, r, Some(&near));
            assert_eq!(a.new_collisions, b.new_collisions);
            assert_eq!(all.contacts, listed.contacts);
            contacts += all.contacts.len();
            // a clearance c is of a centre distance c + radius + r
            if a.robot_obstacle < obstacle_reach(&obstacles, r) - 0.2 - r {
                assert_eq!(a.robot_obstacle.to_bits(), b.robot_obstacle.to_bits());
                below_reach.0 += 1;
            }
            if a.robot_robot < robot_reach(r) - 2.0 * r {
                assert_eq!(a.robot_robot.to_bits(), b.robot_robot.to_bits());
                below_reach.1 += 1;
            }
        }
        assert_eq!(
            (all.collisions_robot_obstacle, all.collisions_robot_robot),
            (listed.collisions_robot_obstacle, listed.collisions_robot_robot)
        );
        assert!(all.collisions_robot_obstacle > 0 && all.collisions_robot_robot > 0 && contacts > 0);
        assert_eq!(below_reach, (200, 200), "every tick's minima are below the reach");
    }

    #[test]
    fn moments_keep_a_small_spread_on_a_large_mean() {
        // deviations −6, −3, 3, 6 about 1e9 + 10: Σd² = 90; Σx²/n − m²
        // loses it (−128 in doubles, shown as 0)
        let m: Moments = [4.0, 7.0, 13.0, 16.0].iter().map(|v| 1e9 + v).collect();
        assert_eq!(m.count, 4);
        assert_eq!(m.mean(), Some(1e9 + 10.0));
        let sample = m.sample_std().map(|s| s * s);
        let population = m.std().map(|s| s * s);
        assert!(sample.is_some_and(|v| (v - 30.0).abs() < 1e-9), "{sample:?}");
        assert!(population.is_some_and(|v| (v - 22.5).abs() < 1e-9), "{population:?}");
    }

    #[test]
    fn moments_of_few_samples() {
        let mut m = Moments::default();
        assert_eq!((m.mean(), m.std(), m.sample_std()), (None, None, None));
        m.add(2.5);
        assert_eq!((m.mean(), m.std(), m.sample_std()), (Some(2.5), Some(0.0), None));
        m.add(4.5);
        assert_eq!(
            (m.mean(), m.std(), m.sample_std()),
            (Some(3.5), Some(1.0), Some(2f64.sqrt()))
        );
        // the same value many times: no spread at all, exactly
        let flat: Moments = std::iter::repeat_n(0.1, 1000).collect();
        assert_eq!(flat.std(), Some(0.0));
    }
}
