//! Every enumerated choice of a scenario, with the process-fault schedules
//! (`ID@TICK`, `ID@TICK:MS`): what the scenario file and the command line
//! configure, defined here so that the modules that use them depend on the
//! configuration and not the other way round.

use clap::ValueEnum;
use gyroswarm_law::{Activation, Avoidance};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

// Each choice has one set of names: the kebab-case of its variants, which
// both serde's `rename_all` and clap's `ValueEnum` derive (a test holds them
// equal). `Display` writes it, for the outputs.

/// Where the control law runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Controllers {
    /// In the sim's own process: the same controller code, no transport.
    Inproc,
    /// In robot processes the sim launches, over iceoryx2 shared memory.
    ///
    /// `robot-process` executables of `runtime.robots_per_process` robots
    /// each get the state and send their commands, paced by `runtime.clock`.
    Ipc,
}

/// How ticks are paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Clock {
    /// Absolute wall-clock pacing with a deadline.
    Realtime,
    /// Wait for every command; deterministic.
    Lockstep,
}

/// What carries the state and the commands between the sim and its robot
/// processes (`controllers = ipc`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Transport {
    /// iceoryx2 shared memory: every robot process on the sim's machine.
    #[default]
    Iceoryx2,
    /// Zenoh over TCP (docs/zenoh.md): the launcher's robot processes
    /// connect to the sim's endpoint as remote ones do.
    Zenoh,
}

/// What the sim applies to a robot without a valid command this tick: its
/// command missed the deadline, was dropped or rejected, or the robot
/// answered "no input". A lost robot is braked whatever the policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum MissPolicy {
    /// Keep applying the robot's last valid command (`brake` while it has none).
    ///
    /// A zero-order hold across the miss: what a motor driver does when its
    /// setpoint is not refreshed.
    Hold,
    /// Apply u = 0: thrusters off; gravity is not compensated.
    Zero,
    /// Apply u = g(q) − K_d x': gravity compensation and damping only, so the
    /// robot slows down on its own.
    Brake,
}

/// Whether the launcher restarts a robot process that died.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Restart {
    /// A dead process's robots stay lost (braked to rest) for the rest of the run.
    #[default]
    Never,
    /// The launcher starts a new process for them; they rejoin at its hello.
    OnFailure,
}

/// Writes `v`'s `ValueEnum` name.
fn write_name<T: ValueEnum>(v: &T, f: &mut fmt::Formatter<'_>) -> fmt::Result {
    match v.to_possible_value() {
        Some(p) => f.write_str(p.get_name()),
        None => Ok(()),
    }
}

macro_rules! display_by_name {
    ($($t:ty),+) => {$(
        impl fmt::Display for $t {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write_name(self, f)
            }
        }
    )+};
}

display_by_name!(Controllers, Clock, MissPolicy, Restart, Transport);

/// `ID@TICK`: SIGKILL the process serving robot ID at tick TICK.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct KillAt {
    /// Robot id.
    pub robot: u32,
    /// Tick.
    pub tick: u64,
}

/// `ID@TICK:MS`: SIGSTOP the process serving robot ID at tick TICK and
/// SIGCONT it MS milliseconds later.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct StallAt {
    /// Robot id.
    pub robot: u32,
    /// Tick.
    pub tick: u64,
    /// Stall length, ms.
    pub ms: u64,
}

fn id_at(s: &str, form: &str) -> Result<(u32, u64), String> {
    let (id, tick) = s.split_once('@').ok_or_else(|| format!("`{s}`: expected {form}"))?;
    let id = id.trim().parse::<u32>().map_err(|e| format!("`{s}`: robot id: {e}"))?;
    let tick = tick.trim().parse::<u64>().map_err(|e| format!("`{s}`: tick: {e}"))?;
    Ok((id, tick))
}

impl FromStr for KillAt {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (robot, tick) = id_at(s, "ID@TICK")?;
        Ok(KillAt { robot, tick })
    }
}

impl FromStr for StallAt {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (head, ms) = s
            .rsplit_once(':')
            .ok_or_else(|| format!("`{s}`: expected ID@TICK:MS"))?;
        let (robot, tick) = id_at(head, "ID@TICK:MS")?;
        let ms = ms
            .trim()
            .parse::<u64>()
            .map_err(|e| format!("`{s}`: milliseconds: {e}"))?;
        Ok(StallAt { robot, tick, ms })
    }
}

impl TryFrom<String> for KillAt {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl TryFrom<String> for StallAt {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<KillAt> for String {
    fn from(k: KillAt) -> String {
        format!("{}@{}", k.robot, k.tick)
    }
}

impl From<StallAt> for String {
    fn from(k: StallAt) -> String {
        format!("{}@{}:{}", k.robot, k.tick, k.ms)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// serde's name, clap's and Display's are one.
    fn same_names<T: ValueEnum + Serialize + fmt::Display>() {
        for v in T::value_variants() {
            let clap_name = v.to_possible_value().map(|p| p.get_name().to_string());
            let serde_name = serde_json::to_value(v)
                .ok()
                .and_then(|j| j.as_str().map(str::to_string));
            assert_eq!(clap_name, serde_name);
            assert_eq!(clap_name, Some(v.to_string()));
        }
    }

    #[test]
    fn choices_have_one_name_each() {
        same_names::<Controllers>();
        same_names::<Clock>();
        same_names::<MissPolicy>();
        same_names::<Restart>();
        same_names::<Transport>();
        same_names::<Goals>();
        for l in Law::value_variants() {
            assert_eq!(
                l.to_possible_value().map(|p| p.get_name().to_string()),
                Some(l.name().into())
            );
            assert_eq!(Law::of(l.avoidance(), l.activation()), *l);
        }
        assert_eq!(Restart::OnFailure.to_string(), "on-failure");
        assert_eq!(Clock::Lockstep.to_string(), "lockstep");
    }

    #[test]
    fn avoidance_names_agree() {
        use gyroswarm_law::Avoidance;
        for a in Avoidance::value_variants() {
            assert_eq!(
                a.to_possible_value().map(|p| p.get_name().to_string()).as_deref(),
                Some(a.name())
            );
            assert_eq!(
                serde_json::to_value(a)
                    .ok()
                    .and_then(|j| j.as_str().map(str::to_string))
                    .as_deref(),
                Some(a.name())
            );
        }
    }

    #[test]
    fn process_faults_parse_and_print() {
        let k: KillAt = "3@1500".parse().unwrap();
        assert_eq!(k, KillAt { robot: 3, tick: 1500 });
        assert_eq!(String::from(k), "3@1500");
        let s: StallAt = "2@100:250".parse().unwrap();
        assert_eq!(
            s,
            StallAt {
                robot: 2,
                tick: 100,
                ms: 250
            }
        );
        assert_eq!(String::from(s), "2@100:250");
        for bad in ["3", "x@1", "3@", "3@-1"] {
            assert!(bad.parse::<KillAt>().is_err(), "{bad}");
        }
        for bad in ["3@1", "3@1:x", "@1:5"] {
            assert!(bad.parse::<StallAt>().is_err(), "{bad}");
        }
    }
}

/// A goal for each robot besides the rendezvous (docs/model.md#goals).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Goals {
    /// No goal: the paper's task, rendezvous only.
    #[default]
    None,
    /// Each robot's goal is its antipode −x_i(0) through the world's centre:
    /// robots placed on a sphere swap sides (ORCA's symmetric deadlock).
    Antipodal,
}

impl fmt::Display for Goals {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write_name(self, f)
    }
}

/// A law as a study or a run names it: an avoidance law, and for the
/// gyroscopic one its activation (`--avoidance`, montecarlo's rows).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Law {
    /// The paper's law as printed (activation `printed`).
    Gyroscopic,
    /// The gyroscopic law with `activation = "approaching"`.
    GyroscopicApproaching,
    /// The artificial potential field of eq (78).
    Apf,
    /// ORCA-3D with a velocity-tracking force.
    Orca,
    /// The control-barrier-function filter.
    Cbf,
    /// No avoidance.
    None,
}

impl Law {
    /// Every law that avoids: montecarlo's default rows.
    pub const AVOIDING: [Law; 5] = [
        Law::Gyroscopic,
        Law::GyroscopicApproaching,
        Law::Apf,
        Law::Orca,
        Law::Cbf,
    ];

    /// The avoidance law.
    pub const fn avoidance(self) -> Avoidance {
        match self {
            Law::Gyroscopic | Law::GyroscopicApproaching => Avoidance::Gyroscopic,
            Law::Apf => Avoidance::Apf,
            Law::Orca => Avoidance::Orca,
            Law::Cbf => Avoidance::Cbf,
            Law::None => Avoidance::None,
        }
    }

    /// The gyroscopic law's activation (the others have none: `printed`).
    pub const fn activation(self) -> Activation {
        match self {
            Law::GyroscopicApproaching => Activation::Approaching,
            _ => Activation::Printed,
        }
    }

    /// The law of an avoidance law and an activation.
    pub const fn of(avoidance: Avoidance, activation: Activation) -> Law {
        match (avoidance, activation) {
            (Avoidance::Gyroscopic, Activation::Approaching) => Law::GyroscopicApproaching,
            (Avoidance::Gyroscopic, Activation::Printed) => Law::Gyroscopic,
            (Avoidance::Apf, _) => Law::Apf,
            (Avoidance::Orca, _) => Law::Orca,
            (Avoidance::Cbf, _) => Law::Cbf,
            (Avoidance::None, _) => Law::None,
        }
    }

    /// The name in outputs (summary.json, tables, legends), the same as on
    /// the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Law::GyroscopicApproaching => "gyroscopic-approaching",
            l => l.avoidance().name(),
        }
    }
}

impl fmt::Display for Law {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write_name(self, f)
    }
}
