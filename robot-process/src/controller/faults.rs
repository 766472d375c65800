//! Fault injection, seeded and deterministic, and the detection of stale,
//! duplicated and out-of-order state samples.
//!
//! Which faults hit robot i at tick k is a pure function of (seed, i, k)
//! ([`plan`]): a counter-based draw from ChaCha8 (stream i, block k), so the
//! robot process, the in-process controllers and the sim's counters agree on
//! every fault without exchanging a word, however many ticks a process
//! happened to see.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// How often each fault strikes. All zero: no fault (the default).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultRates {
    /// Probability that robot i does not get tick k's state sample (it acts
    /// on the last sample it accepted). Default 0.
    pub drop_state: f64,
    /// Age in ticks of the state sample robot i gets at tick k (the sample
    /// of tick k − D). Default 0.
    pub delay_state: u32,
    /// Draw the delay uniformly from 0..=`delay_state` per robot and tick
    /// instead of using it as is; samples then arrive out of order and the
    /// robot keeps the newest. Default false.
    pub delay_random: bool,
    /// Probability that robot i's command of tick k is lost on its way to
    /// the sim (the sim's miss policy applies). Default 0.
    pub drop_commands: f64,
    /// Probability that robot i sends a corrupted u at tick k (NaN, ∞ or an
    /// absurd magnitude, in turn); the sim must reject it. Default 0.
    pub corrupt_commands: f64,
    /// Predict a delayed state forward by its age before computing u: the
    /// robot's own state with the dynamics model and its own past commands,
    /// the other robots at constant velocity. Default true.
    pub delay_compensation: bool,
    /// A robot does not act on a state older than this many ticks: it stays
    /// silent and the sim's miss policy applies. Default 50.
    pub max_state_age: u32,
}

impl Default for FaultRates {
    fn default() -> Self {
        FaultRates {
            drop_state: 0.0,
            delay_state: 0,
            delay_random: false,
            drop_commands: 0.0,
            corrupt_commands: 0.0,
            delay_compensation: true,
            max_state_age: 50,
        }
    }
}

impl FaultRates {
    /// Whether state samples can be dropped or delayed.
    pub fn state_faults(&self) -> bool {
        self.drop_state > 0.0 || self.delay_state > 0
    }

    /// Whether any fault is injected.
    pub fn any(&self) -> bool {
        self.state_faults() || self.drop_commands > 0.0 || self.corrupt_commands > 0.0
    }
}

/// How a corrupted command is corrupted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Corruption {
    /// u_x = NaN.
    NotANumber,
    /// u_y = +∞.
    Infinite,
    /// u = 1e12 N along x: finite, far beyond any actuator.
    Absurd,
}

impl Corruption {
    /// Applies the corruption to a command input u.
    pub fn apply(self, u: &mut [f64; 3]) {
        match self {
            Corruption::NotANumber => u[0] = f64::NAN,
            Corruption::Infinite => u[1] = f64::INFINITY,
            Corruption::Absurd => *u = [1e12, 0.0, 0.0],
        }
    }
}

/// The faults of one robot at one tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TickFaults {
    /// The state sample of this tick does not reach the robot.
    pub drop_state: bool,
    /// The robot gets the sample of `tick − delay` (when not dropped).
    pub delay: u32,
    /// The robot's command is lost before the sim sees it.
    pub drop_command: bool,
    /// The robot's command is corrupted.
    pub corrupt: Option<Corruption>,
}

/// Mixed into the seed so fault draws never coincide with the law's.
const FAULT_STREAM_SALT: u64 = 0x6661_756c_7473_2121;

/// The faults that strike robot `robot` at tick `tick` of a run seeded with
/// `seed` (pure; the same on every side of the run).
pub fn plan(r: &FaultRates, seed: u64, robot: u32, tick: u64) -> TickFaults {
    if !r.any() {
        return TickFaults::default();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ FAULT_STREAM_SALT);
    rng.set_stream(u64::from(robot));
    // 16 words (one ChaCha block) per tick; five f64 draws use ten of them
    rng.set_word_pos(u128::from(tick) * 16);
    let u_drop: f64 = rng.random();
    let u_delay: f64 = rng.random();
    let u_cmd: f64 = rng.random();
    let u_corrupt: f64 = rng.random();
    let u_kind: f64 = rng.random();
    let delay = if r.delay_random {
        ((u_delay * f64::from(r.delay_state + 1)) as u32).min(r.delay_state)
    } else {
        r.delay_state
    };
    let kind = match (u_kind * 3.0) as u32 {
        0 => Corruption::NotANumber,
        1 => Corruption::Infinite,
        _ => Corruption::Absurd,
    };
    let corrupt = (u_corrupt < r.corrupt_commands).then_some(kind);
    TickFaults {
        drop_state: u_drop < r.drop_state,
        delay,
        drop_command: u_cmd < r.drop_commands,
        corrupt,
    }
}

/// How a sample's sequence number relates to the newest one accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrival {
    /// Newer than anything accepted: use it.
    Fresh,
    /// The one already accepted, again.
    Duplicate,
    /// Older than one already accepted: it overtook nothing; ignore it.
    OutOfOrder,
}

/// Classifies sequence number `seq` against the newest accepted, `last`.
pub fn classify(last: Option<u64>, seq: u64) -> Arrival {
    match last {
        None => Arrival::Fresh,
        Some(l) if seq > l => Arrival::Fresh,
        Some(l) if seq == l => Arrival::Duplicate,
        Some(_) => Arrival::OutOfOrder,
    }
}

/// What the robot side detected. `stale` and `predicted` reach
/// `summary.json` as command flags (`robot_no_input`, `commands_predicted`);
/// `duplicates` and `out_of_order` are kept by the group and reported nowhere yet.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Detected {
    /// Samples seen twice.
    pub duplicates: u64,
    /// Samples older than one already accepted.
    pub out_of_order: u64,
    /// Robot-ticks with no command because the newest state was older than
    /// `max_state_age` (or no state had been accepted yet).
    pub stale: u64,
    /// Robot-ticks whose state was predicted forward by its age.
    pub predicted: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_rates_no_faults() {
        let r = FaultRates::default();
        for k in 0..100 {
            assert_eq!(plan(&r, 7, 3, k), TickFaults::default());
        }
    }

    #[test]
    fn plan_is_a_pure_function_with_the_asked_rates() {
        let r = FaultRates {
            drop_state: 0.3,
            delay_state: 4,
            delay_random: true,
            drop_commands: 0.1,
            corrupt_commands: 0.05,
            ..FaultRates::default()
        };
        let n = 20_000u64;
        let (mut drops, mut cmd, mut bad) = (0u64, 0u64, 0u64);
        let mut delays = [0u64; 5];
        for k in 0..n {
            let a = plan(&r, 11, 2, k);
            assert_eq!(a, plan(&r, 11, 2, k), "same inputs, same faults");
            drops += u64::from(a.drop_state);
            cmd += u64::from(a.drop_command);
            bad += u64::from(a.corrupt.is_some());
            delays[a.delay as usize] += 1;
        }
        let near = |count: u64, p: f64| ((count as f64 / n as f64) - p).abs() < 0.02;
        assert!(near(drops, 0.3), "{drops}");
        assert!(near(cmd, 0.1), "{cmd}");
        assert!(near(bad, 0.05), "{bad}");
        for d in delays {
            assert!(near(d, 0.2), "{delays:?}");
        }
        // other robots and seeds draw other faults
        let other: Vec<_> = (0..64).map(|k| plan(&r, 11, 3, k)).collect();
        let mine: Vec<_> = (0..64).map(|k| plan(&r, 11, 2, k)).collect();
        assert_ne!(other, mine);
    }

    #[test]
    fn sequence_numbers_classify() {
        assert_eq!(classify(None, 0), Arrival::Fresh);
        assert_eq!(classify(Some(4), 5), Arrival::Fresh);
        assert_eq!(classify(Some(4), 4), Arrival::Duplicate);
        assert_eq!(classify(Some(4), 2), Arrival::OutOfOrder);
    }

    #[test]
    fn corruptions_are_not_valid_inputs() {
        for c in [Corruption::NotANumber, Corruption::Infinite, Corruption::Absurd] {
            let mut u = [0.1, 0.2, 0.3];
            c.apply(&mut u);
            let norm = u.iter().map(|x| x * x).sum::<f64>().sqrt();
            assert!(!norm.is_finite() || norm > 1e9, "{c:?} gave {u:?}");
        }
    }
}
