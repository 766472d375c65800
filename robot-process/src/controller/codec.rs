//! The wire codec: a [`Command`] as the [`CommandSample`] that crosses
//! shared memory, and back (exact: every f64 is copied).

use glam::DVec3;
use gyroswarm_law::gyroscopic::GyroCase;
use gyroswarm_law::Command;
use shared_types::{CommandSample, CMD_FALLBACK, CMD_HAS_DELTA, CMD_SIGMA};

/// The [`CommandSample`] of a [`Command`].
pub fn to_sample(id: u32, seq: u64, c: &Command, compute_ns: u64, delivery_ns: u64, state_tick: u64) -> CommandSample {
    let mut flags = 0;
    if c.sigma {
        flags |= CMD_SIGMA;
    }
    if c.delta.is_some() {
        flags |= CMD_HAS_DELTA;
    }
    if c.fallback {
        flags |= CMD_FALLBACK;
    }
    CommandSample {
        seq,
        robot: id,
        flags,
        u: c.u.to_array(),
        ud: c.ud.to_array(),
        ua: c.ua.to_array(),
        b: c.b.to_array(),
        uo: c.uo.to_array(),
        gravity: c.gravity.to_array(),
        delta: c.delta.unwrap_or(f64::NAN),
        compute_ns,
        delivery_ns,
        active: c.active,
        gyro_case: match c.gyro_case {
            None => 0,
            Some(GyroCase::NoDesire) => 1,
            Some(GyroCase::Velocity) => 2,
            Some(GyroCase::AtRest) => 3,
            Some(GyroCase::Perturbed) => 4,
            Some(GyroCase::Unconstrained) => 5,
        },
        state_tick,
        sent_ns: 0,
        estimator: c.estimator,
        mac: [0; 2],
    }
}

/// The [`Command`] of a [`CommandSample`] (exact: every f64 is copied).
pub fn from_sample(s: &CommandSample) -> Command {
    Command {
        ud: DVec3::from_array(s.ud),
        ua: DVec3::from_array(s.ua),
        b: DVec3::from_array(s.b),
        uo: DVec3::from_array(s.uo),
        gravity: DVec3::from_array(s.gravity),
        u: DVec3::from_array(s.u),
        sigma: s.flags & CMD_SIGMA != 0,
        delta: (s.flags & CMD_HAS_DELTA != 0).then_some(s.delta),
        active: s.active,
        gyro_case: match s.gyro_case {
            1 => Some(GyroCase::NoDesire),
            2 => Some(GyroCase::Velocity),
            3 => Some(GyroCase::AtRest),
            4 => Some(GyroCase::Perturbed),
            5 => Some(GyroCase::Unconstrained),
            _ => None,
        },
        fallback: s.flags & CMD_FALLBACK != 0,
        estimator: s.estimator,
    }
}
