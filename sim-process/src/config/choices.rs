//! Every enumerated choice of a scenario, with the process-fault schedules
//! (`ID@TICK`, `ID@TICK:MS`): what the scenario file and the command line
//! configure, defined here so that the modules that use them depend on the
//! configuration and not the other way round.

use serde::{Deserialize, Serialize};
use std::str::FromStr;

/// Where the control law runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Controllers {
    /// In the sim's own process.
    Inproc,
    /// In spawned robot processes over iceoryx2.
    Ipc,
}

impl Controllers {
    /// The name used on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Controllers::Inproc => "inproc",
            Controllers::Ipc => "ipc",
        }
    }
}

/// How ticks are paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Clock {
    /// Absolute wall-clock pacing with a deadline.
    Realtime,
    /// Wait for every command; deterministic.
    Lockstep,
}

impl Clock {
    /// The command-line name.
    pub const fn name(self) -> &'static str {
        match self {
            Clock::Realtime => "realtime",
            Clock::Lockstep => "lockstep",
        }
    }
}

/// What the sim applies for a robot whose command missed the deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MissPolicy {
    /// Keep applying the robot's last command (a zero-order hold across the
    /// miss: what a motor driver does when its setpoint is not refreshed).
    Hold,
    /// Apply u = 0: thrusters off; gravity is not compensated.
    Zero,
    /// Apply u = g(q) − K_d x': gravity compensation and damping only, so the
    /// robot slows down on its own.
    Brake,
}

impl MissPolicy {
    /// The command-line name.
    pub const fn name(self) -> &'static str {
        match self {
            MissPolicy::Hold => "hold",
            MissPolicy::Zero => "zero",
            MissPolicy::Brake => "brake",
        }
    }
}

/// Whether the launcher restarts a robot process that died.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Restart {
    /// A dead process's robots stay lost (braked to rest) for the rest of the run.
    #[default]
    Never,
    /// The launcher starts a new process for them; they rejoin at its hello.
    OnFailure,
}

impl Restart {
    /// The command-line name.
    pub const fn name(self) -> &'static str {
        match self {
            Restart::Never => "never",
            Restart::OnFailure => "on-failure",
        }
    }
}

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
