//! The wire codec: a [`Command`] as the [`CommandSample`] that crosses
//! shared memory, and back (exact: every f64 is copied); a sample as the
//! record that travels (its first bytes), and back.

use glam::DVec3;
use gyroswarm_law::gyroscopic::GyroCase;
use gyroswarm_law::Command;
use shared_types::{
    CommandSample, EstimatorMessage, CMD_ESTIMATOR, CMD_FALLBACK, CMD_HAS_DELTA, CMD_SIGMA, CMD_TERMS, RECORD_CORE,
    RECORD_ESTIMATOR, RECORD_FULL,
};

/// The [`CommandSample`] of a [`Command`], every term included
/// ([`CMD_TERMS`]; [`without_terms`] leaves them out), and its estimator
/// message flagged ([`CMD_ESTIMATOR`]) unless every byte of it is 0.
#[inline]
pub fn to_sample(id: u32, seq: u64, c: &Command, compute_ns: u64, delivery_ns: u64, state_tick: u64) -> CommandSample {
    let mut flags = CMD_TERMS;
    // by bits, not by value: -0.0 is a message, and one that reads back
    // as it was sent; six words OR-ed (byte by byte, the test cost ~150
    // instructions a robot, a third of what leaving the message untagged
    // saves)
    let words: [u64; 6] = bytemuck::cast(c.estimator);
    if words.iter().fold(0, |a, w| a | w) != 0 {
        flags |= CMD_ESTIMATOR;
    }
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
    }
}

/// The record length of a group's commands: with the terms when it sends
/// them (`terms`: a trace or a recording), else with the estimator's
/// message when the law runs the estimator, else the core.
pub fn record_stride(terms: bool, estimator: bool) -> usize {
    if terms {
        RECORD_FULL
    } else if estimator {
        RECORD_ESTIMATOR
    } else {
        RECORD_CORE
    }
}

/// A command's record: its first `stride` bytes (one of the record
/// lengths).
#[inline]
pub fn record(c: &CommandSample, stride: usize) -> &[u8] {
    &bytemuck::bytes_of(c)[..stride]
}

/// The command of a `record` (its length one of the record lengths), sent
/// at `sent_ns`: what the record does not hold is 0, and its flags for it
/// ([`CMD_ESTIMATOR`], [`CMD_TERMS`]) are cleared.
#[inline]
pub fn from_record(record: &[u8], sent_ns: u64) -> CommandSample {
    *RecordReader::default().read(record, sent_ns)
}

/// The sample without the law's terms (`ud`, `ua`, `b`, `gravity`,
/// `active`, `gyro_case` zeroed, [`CMD_TERMS`] cleared): what a run that
/// writes no trace or recording needs (its records are shorter than the
/// terms, [`record_stride`]).
pub fn without_terms(s: &mut CommandSample) {
    s.flags &= !CMD_TERMS;
    s.ud = [0.0; 3];
    s.ua = [0.0; 3];
    s.b = [0.0; 3];
    s.gravity = [0.0; 3];
    s.active = 0;
    s.gyro_case = 0;
}

/// [`from_record`] for one record after another without zeroing a whole
/// command each time: the bytes past a record stay 0 while the records
/// are as long (the sim reads thousands a tick; zeroing 256 bytes for each
/// of 96 cost more than the tag's copy it replaced).
#[derive(Debug, Clone)]
pub struct RecordReader {
    c: CommandSample,
    /// The bytes of `c` past this are 0.
    clean_from: usize,
}

impl Default for RecordReader {
    fn default() -> Self {
        RecordReader {
            c: bytemuck::Zeroable::zeroed(),
            clean_from: 0,
        }
    }
}

impl RecordReader {
    /// The command of `record` sent at `sent_ns` ([`from_record`]).
    #[inline]
    pub fn read(&mut self, record: &[u8], sent_ns: u64) -> &CommandSample {
        let len = record.len();
        let bytes = bytemuck::bytes_of_mut(&mut self.c);
        if len < self.clean_from {
            bytes[len..self.clean_from].fill(0);
        }
        bytes[..len].copy_from_slice(record);
        self.clean_from = len;
        if len < RECORD_ESTIMATOR {
            self.c.flags &= !CMD_ESTIMATOR;
        }
        if len < RECORD_FULL {
            self.c.flags &= !CMD_TERMS;
        }
        self.c.sent_ns = sent_ns;
        &self.c
    }
}

/// The [`Command`] of a [`CommandSample`] (exact: every f64 is copied);
/// without [`CMD_TERMS`], its terms are 0 whatever the sample holds, and
/// without [`CMD_ESTIMATOR`] its estimator message.
pub fn from_sample(s: &CommandSample) -> Command {
    let mut c = Command::zero();
    from_sample_into(s, &mut c);
    c
}

/// [`from_sample`] written into `out` where it lies, each field in place,
/// whatever `out` held before. The sim's collection writes a tick's
/// commands into its table this way: built by `from_sample` and then
/// assigned, each command was also copied whole (216 bytes, a `memcpy`
/// call). Written in place: 46 instructions a command fewer
/// (`benches/ir_sim_tick.sh`), and `memmove`, `from_sample` and
/// `Collect::offer` 11.6 → 10.0 % of the sim's main thread at swarm-1024,
/// 1 kHz (`perf record`, 2026-12-25).
#[inline]
pub fn from_sample_into(s: &CommandSample, out: &mut Command) {
    // every field named: a field added to Command cannot be left unwritten
    let Command {
        ud,
        ua,
        b,
        uo,
        gravity,
        u,
        sigma,
        delta,
        active,
        gyro_case,
        fallback,
        estimator,
    } = out;
    let terms = s.flags & CMD_TERMS != 0;
    let term = |v: [f64; 3]| if terms { DVec3::from_array(v) } else { DVec3::ZERO };
    *ud = term(s.ud);
    *ua = term(s.ua);
    *b = term(s.b);
    *uo = DVec3::from_array(s.uo);
    *gravity = term(s.gravity);
    *u = DVec3::from_array(s.u);
    *sigma = s.flags & CMD_SIGMA != 0;
    *delta = (s.flags & CMD_HAS_DELTA != 0).then_some(s.delta);
    *active = if terms { s.active } else { 0 };
    *gyro_case = match if terms { s.gyro_case } else { 0 } {
        1 => Some(GyroCase::NoDesire),
        2 => Some(GyroCase::Velocity),
        3 => Some(GyroCase::AtRest),
        4 => Some(GyroCase::Perturbed),
        5 => Some(GyroCase::Unconstrained),
        _ => None,
    };
    *fallback = s.flags & CMD_FALLBACK != 0;
    *estimator = if s.flags & CMD_ESTIMATOR != 0 {
        s.estimator
    } else {
        EstimatorMessage::default()
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use gyroswarm_law::control::Command;

    /// A command with every field away from its zero, so that a field
    /// [`from_sample_into`] left alone shows.
    fn full(k: f64) -> Command {
        Command {
            ud: DVec3::new(k, 2.0 * k, 3.0 * k),
            ua: DVec3::splat(-k),
            b: DVec3::new(0.5, k, -0.25),
            uo: DVec3::splat(7.0 * k),
            gravity: DVec3::new(0.0, 0.0, -9.81 * k),
            u: DVec3::new(-k, 0.125, k),
            sigma: true,
            delta: Some(1.5 * k),
            active: 3,
            gyro_case: Some(GyroCase::Perturbed),
            fallback: true,
            estimator: EstimatorMessage {
                x: k,
                y1: -k,
                w1: 0.5,
                y2: 2.0,
                w2: -0.75,
                degree: 4,
                rounds: 2,
            },
        }
    }

    /// `from_sample` as it was before [`from_sample_into`] (2026-12-25):
    /// the command built whole.
    fn built_whole(s: &CommandSample) -> Command {
        let terms = s.flags & CMD_TERMS != 0;
        let term = |v: [f64; 3]| if terms { DVec3::from_array(v) } else { DVec3::ZERO };
        Command {
            ud: term(s.ud),
            ua: term(s.ua),
            b: term(s.b),
            uo: DVec3::from_array(s.uo),
            gravity: term(s.gravity),
            u: DVec3::from_array(s.u),
            sigma: s.flags & CMD_SIGMA != 0,
            delta: (s.flags & CMD_HAS_DELTA != 0).then_some(s.delta),
            active: if terms { s.active } else { 0 },
            gyro_case: match if terms { s.gyro_case } else { 0 } {
                1 => Some(GyroCase::NoDesire),
                2 => Some(GyroCase::Velocity),
                3 => Some(GyroCase::AtRest),
                4 => Some(GyroCase::Perturbed),
                5 => Some(GyroCase::Unconstrained),
                _ => None,
            },
            fallback: s.flags & CMD_FALLBACK != 0,
            estimator: if s.flags & CMD_ESTIMATOR != 0 {
                s.estimator
            } else {
                EstimatorMessage::default()
            },
        }
    }

    /// Into a command that held another one, every kind of sample (with
    /// and without its terms, its estimator message, its δ, σ and
    /// fallback flags) reads back as the command built whole, bit for bit,
    /// and so does `from_sample`.
    #[test]
    fn from_sample_into_a_used_command_is_the_command_built_whole() {
        let mut samples = Vec::new();
        for c in [full(1.0), Command::zero()] {
            let s = to_sample(5, 9, &c, 11, 12, 13);
            samples.push(s);
            // the terms' bytes still there, their flag cleared
            let mut unflagged = s;
            unflagged.flags &= !CMD_TERMS;
            samples.push(unflagged);
            let mut bare = s;
            without_terms(&mut bare);
            samples.push(bare);
            let mut no_message = bare;
            no_message.flags &= !(CMD_ESTIMATOR | CMD_HAS_DELTA | CMD_SIGMA | CMD_FALLBACK);
            samples.push(no_message);
        }
        for s in &samples {
            let want = format!("{:?}", built_whole(s));
            let mut out = full(-3.0);
            from_sample_into(s, &mut out);
            assert_eq!(format!("{out:?}"), want, "flags {:#x}", s.flags);
            assert_eq!(format!("{:?}", from_sample(s)), want, "flags {:#x}", s.flags);
        }
        // the terms travel when flagged, and not otherwise, whatever the
        // bytes hold
        let (flagged, unflagged) = (from_sample(&samples[0]), from_sample(&samples[1]));
        assert_eq!(
            (flagged.ud, flagged.active, flagged.gyro_case),
            (full(1.0).ud, 3, Some(GyroCase::Perturbed))
        );
        assert_eq!(
            (unflagged.ud, unflagged.ua, unflagged.b, unflagged.gravity),
            (DVec3::ZERO, DVec3::ZERO, DVec3::ZERO, DVec3::ZERO)
        );
        assert_eq!((unflagged.active, unflagged.gyro_case), (0, None));
        assert_eq!(unflagged.u, full(1.0).u);
    }
}
