//! The same loop over Zenoh (docs/zenoh.md): what both sides of a run
//! share when its robot processes reach the sim over a network instead of
//! `/dev/shm` — the key expressions, the sessions' configurations and the
//! byte layout of the samples.
//!
//! | key | what | who writes |
//! |---|---|---|
//! | `gyroswarm/RUN/state` | [`StateHeader`] + `[RobotSample]` | the sim, every tick |
//! | `gyroswarm/RUN/obstacles` | `[Obstacle]`, a queryable (late joiners ask) | the sim answers |
//! | `gyroswarm/RUN/commands/FIRST` | `CommandHeader` and its records | the robot process serving robots FIRST.. |
//! | `gyroswarm/RUN/alive/sim` | a liveliness token | the sim, while it runs |
//! | `gyroswarm/RUN/alive/FIRST` | a liveliness token | each robot process, while it runs |
//! | `gyroswarm/RUN/config/FIRST` | a remote process's configuration (JSON), a queryable | the sim answers |
//!
//! RUN is the run's iceoryx2 file prefix (unique on the sim's machine), or
//! with remote processes the run name of their key files, so two runs on
//! one Zenoh network never meet. The samples are the very
//! `#[repr(C)]` types of shared memory, written with postcard (f64s as
//! their 8 bytes: lockstep over Zenoh replays the in-process run bit for
//! bit) into buffers kept between ticks. Sequence numbers, the deadline and
//! its on-time rule, the miss policies and the command tags are the shared
//! memory runtime's, unchanged.

use super::services::{err, TransportError};
use serde::{de::DeserializeOwned, Serialize};
use shared_types::{CommandHeader, RobotSample, StateHeader, RECORD_LENGTHS};
use std::time::Duration;
use zenoh::Wait;

/// The run's key expressions.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    root: String,
}

impl Keys {
    /// The keys of run `run` (its file prefix).
    pub fn new(run: &str) -> Self {
        Keys {
            root: format!("gyroswarm/{}", run.trim_end_matches('_')),
        }
    }
    /// The state, every tick.
    pub fn state(&self) -> String {
        format!("{}/state", self.root)
    }
    /// The obstacle table's queryable.
    pub fn obstacles(&self) -> String {
        format!("{}/obstacles", self.root)
    }
    /// The commands of the process whose first robot is `first`.
    pub fn commands_of(&self, first: u32) -> String {
        format!("{}/commands/{first}", self.root)
    }
    /// Every process's commands (the sim's subscription).
    pub fn commands(&self) -> String {
        format!("{}/commands/*", self.root)
    }
    /// The sim's liveliness token.
    pub fn sim_alive(&self) -> String {
        format!("{}/alive/sim", self.root)
    }
    /// The liveliness token of the process whose first robot is `first`.
    pub fn alive_of(&self, first: u32) -> String {
        format!("{}/alive/{first}", self.root)
    }
    /// Every liveliness token of the run (the sim's subscription).
    pub fn alive(&self) -> String {
        format!("{}/alive/*", self.root)
    }
    /// The first robot of the process whose token is `key`, if it is one.
    pub fn first_of_alive(&self, key: &str) -> Option<u32> {
        key.strip_prefix(&self.root)?.strip_prefix("/alive/")?.parse().ok()
    }
    /// The configuration a remote process asks the sim for.
    pub fn config_of(&self, first: u32) -> String {
        format!("{}/config/{first}", self.root)
    }
}

/// A Zenoh session's configuration: `base` (a Zenoh JSON5 configuration
/// file: TLS certificates, authentication) or Zenoh's defaults, then no
/// scouting (a run's peers are named, never discovered: nothing is sent to
/// a multicast group), and either listening on `listen` (the sim) or
/// connecting to `connect` (a robot process, in client mode).
pub fn config(
    base: Option<&std::path::Path>,
    listen: Option<&str>,
    connect: Option<&str>,
) -> Result<zenoh::Config, TransportError> {
    let mut c = match base {
        Some(p) => zenoh::Config::from_file(p).map_err(|e| TransportError {
            what: format!("zenoh configuration {}", p.display()),
            detail: e.to_string(),
        })?,
        None => zenoh::Config::default(),
    };
    let mut set = |k: &str, v: String| c.insert_json5(k, &v).map_err(err("zenoh configuration"));
    set("scouting/multicast/enabled", "false".into())?;
    set("scouting/gossip/enabled", "false".into())?;
    // a run's sessions are its own: no timestamps, no admin space
    set(
        "timestamping/enabled",
        r#"{ router: false, peer: false, client: false }"#.into(),
    )?;
    if let Some(l) = listen {
        set("mode", r#""peer""#.into())?;
        set("listen/endpoints", serde_json::json!([l]).to_string())?;
        set("connect/endpoints", "[]".into())?;
    }
    if let Some(e) = connect {
        set("mode", r#""client""#.into())?;
        set("connect/endpoints", serde_json::json!([e]).to_string())?;
        set("listen/endpoints", "[]".into())?;
    }
    Ok(c)
}

/// Opens a session with `config`.
pub fn open(config: zenoh::Config) -> Result<zenoh::Session, TransportError> {
    zenoh::open(config).wait().map_err(err("open a zenoh session"))
}

/// A free TCP port on 127.0.0.1 (for a local run's endpoint), from the
/// kernel.
pub fn free_loopback_port() -> Result<u16, TransportError> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").map_err(err("find a free port"))?;
    Ok(l.local_addr().map_err(err("find a free port"))?.port())
}

/// A sample's bytes could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("malformed {0} sample")]
pub struct Malformed(pub &'static str);

fn put<T: Serialize>(v: &T, buf: &mut Vec<u8>) {
    // postcard into a Vec cannot fail for these plain types
    let b = std::mem::take(buf);
    *buf = postcard::to_extend(v, b).unwrap_or_default();
}

fn take<T: DeserializeOwned>(bytes: &mut &[u8], what: &'static str) -> Result<T, Malformed> {
    let (v, rest) = postcard::take_from_bytes::<T>(bytes).map_err(|_| Malformed(what))?;
    *bytes = rest;
    Ok(v)
}

/// Writes a slice: its length, then each element.
fn put_slice<T: Serialize>(items: &[T], buf: &mut Vec<u8>) {
    put(&(items.len() as u32), buf);
    for x in items {
        put(x, buf);
    }
}

/// Reads a slice written by [`put_slice`] into `out` (cleared; no
/// allocation once `out` holds the largest slice seen). At most `max`
/// elements are accepted.
fn take_slice<T: DeserializeOwned>(
    mut bytes: &[u8],
    out: &mut Vec<T>,
    max: usize,
    what: &'static str,
) -> Result<(), Malformed> {
    out.clear();
    let n: u32 = take(&mut bytes, what)?;
    if n as usize > max {
        return Err(Malformed(what));
    }
    for _ in 0..n {
        out.push(take(&mut bytes, what)?);
    }
    if bytes.is_empty() {
        Ok(())
    } else {
        Err(Malformed(what))
    }
}

/// A state sample's bytes, into `buf` (cleared first).
pub fn encode_state(h: &StateHeader, robots: &[RobotSample], buf: &mut Vec<u8>) {
    buf.clear();
    put(h, buf);
    put_slice(robots, buf);
}

/// A state sample from its bytes: the header, and the robots into `robots`
/// (at most `max`).
pub fn decode_state(mut bytes: &[u8], robots: &mut Vec<RobotSample>, max: usize) -> Result<StateHeader, Malformed> {
    let h: StateHeader = take(&mut bytes, "state")?;
    take_slice(bytes, robots, max, "state")?;
    Ok(h)
}

/// A command sample's bytes, into `buf` (cleared first): its header's 32
/// bytes, then its records as they are (the bytes the tag covers; a
/// little-endian host's, as in shared memory).
pub fn encode_commands(h: &CommandHeader, records: &[u8], buf: &mut Vec<u8>) {
    buf.clear();
    buf.extend_from_slice(bytemuck::bytes_of(h));
    buf.extend_from_slice(records);
}

/// A command sample from its bytes: the header, and the records into
/// `words` (at most `max` records; the count, the stride and the length
/// must agree). Whether the tag holds is for the caller to check.
pub fn decode_commands(bytes: &[u8], words: &mut Vec<u64>, max: usize) -> Result<CommandHeader, Malformed> {
    let bad = Malformed("command");
    words.clear();
    let head = core::mem::size_of::<CommandHeader>();
    if bytes.len() < head {
        return Err(bad);
    }
    let h: CommandHeader = bytemuck::pod_read_unaligned(&bytes[..head]);
    let records = &bytes[head..];
    let (count, stride) = (h.count as usize, h.stride as usize);
    if count > max || !RECORD_LENGTHS.contains(&stride) || records.len() as u64 != h.count as u64 * stride as u64 {
        return Err(bad);
    }
    words.extend(
        records
            .chunks_exact(8)
            .map(|w| u64::from_le_bytes(w.try_into().unwrap_or_default())),
    );
    Ok(h)
}

/// The obstacle table's bytes.
pub fn encode_obstacles(obstacles: &[shared_types::Obstacle]) -> Vec<u8> {
    let mut buf = Vec::new();
    put_slice(obstacles, &mut buf);
    buf
}

/// The obstacle table from its bytes.
pub fn decode_obstacles(bytes: &[u8]) -> Result<Vec<shared_types::Obstacle>, Malformed> {
    let mut out = Vec::new();
    take_slice(bytes, &mut out, usize::MAX, "obstacle")?;
    Ok(out)
}

/// How long a robot process waits for one answer to a query to the sim.
pub const QUERY_TIMEOUT: Duration = Duration::from_millis(500);

/// The whole payload of a sample as one slice (a copy only when Zenoh
/// delivered it in fragments).
pub fn payload(s: &zenoh::sample::Sample) -> std::borrow::Cow<'_, [u8]> {
    s.payload().to_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::{EstimatorMessage, SwarmGlobals, RECORD_ESTIMATOR};

    fn robot(i: u32) -> RobotSample {
        RobotSample {
            position: [1.0 / 3.0, -0.0, f64::MIN_POSITIVE * i as f64],
            velocity: [f64::NAN, 1e300, -7.25],
            fiedler: 0.1 + i as f64,
            id: i,
            status: 3,
            estimator: EstimatorMessage {
                x: 2.5,
                rounds: i,
                ..Default::default()
            },
        }
    }

    #[test]
    fn a_state_comes_back_bit_for_bit_and_its_buffer_is_reused() {
        let h = StateHeader {
            seq: u64::MAX - 3,
            tick: 17,
            sim_time: 0.1 + 0.2,
            write_ns: 123_456_789,
            globals: SwarmGlobals {
                lambda2: f64::NAN,
                potential: 4.0,
            },
            robots: 5,
            flags: 0,
        };
        let robots: Vec<RobotSample> = (0..5).map(robot).collect();
        let mut buf = Vec::new();
        encode_state(&h, &robots, &mut buf);
        let mut out = Vec::with_capacity(5);
        let got = decode_state(&buf, &mut out, 5).unwrap();
        assert_eq!(got.seq, h.seq);
        assert_eq!(got.sim_time.to_bits(), h.sim_time.to_bits());
        assert!(got.globals.lambda2.is_nan());
        assert_eq!(out.len(), 5);
        for (a, b) in out.iter().zip(&robots) {
            for k in 0..3 {
                assert_eq!(a.position[k].to_bits(), b.position[k].to_bits());
                assert_eq!(a.velocity[k].to_bits(), b.velocity[k].to_bits());
            }
            assert_eq!(a.id, b.id);
            assert_eq!(a.estimator.rounds, b.estimator.rounds);
        }
        // the buffers do not grow on a second sample of the same size
        let (cap_buf, cap_out) = (buf.capacity(), out.capacity());
        encode_state(&h, &robots, &mut buf);
        decode_state(&buf, &mut out, 5).unwrap();
        assert_eq!((buf.capacity(), out.capacity()), (cap_buf, cap_out));
        // more robots than allowed, a cut sample, trailing bytes: malformed
        assert_eq!(decode_state(&buf, &mut out, 4), Err(Malformed("state")));
        assert_eq!(
            decode_state(&buf[..buf.len() - 1], &mut out, 5),
            Err(Malformed("state"))
        );
        let mut longer = buf.clone();
        longer.push(0);
        assert_eq!(decode_state(&longer, &mut out, 5), Err(Malformed("state")));
    }

    #[test]
    fn commands_and_obstacles_come_back() {
        use crate::controller::codec::record;
        let mut c = crate::controller::codec::to_sample(9, 44, &gyroswarm_law::Command::zero(), 0, 0, 0);
        c.u = [0.5, -1.0 / 7.0, 3.0];
        c.delta = 0.25;
        let records = [record(&c, RECORD_ESTIMATOR), record(&c, RECORD_ESTIMATOR)].concat();
        let h = CommandHeader {
            sent_ns: 12,
            stride: RECORD_ESTIMATOR as u32,
            count: 2,
            mac: [7, u64::MAX],
        };
        let mut buf = Vec::new();
        encode_commands(&h, &records, &mut buf);
        let mut words = Vec::new();
        assert_eq!(decode_commands(&buf, &mut words, 2), Ok(h));
        assert_eq!(bytemuck::cast_slice::<u64, u8>(&words), &records[..]);
        // more records than allowed, a cut sample, a count, a length or a
        // stride that do not agree: malformed
        assert!(decode_commands(&buf, &mut words, 1).is_err());
        assert!(decode_commands(&buf[..buf.len() - 8], &mut words, 2).is_err());
        assert!(decode_commands(&[0xff; 3], &mut words, 8).is_err());
        for bad in [
            CommandHeader { count: 3, ..h },
            CommandHeader {
                stride: 72,
                count: 4,
                ..h
            },
        ] {
            encode_commands(&bad, &records, &mut buf);
            assert!(decode_commands(&buf, &mut words, 8).is_err(), "{bad:?}");
        }
        let obs = [shared_types::Obstacle {
            center: [1.0, 2.0, 3.0],
            radius: 0.25,
        }];
        assert_eq!(decode_obstacles(&encode_obstacles(&obs)).unwrap(), obs.to_vec());
    }

    #[test]
    fn keys_are_the_runs_own() {
        let a = Keys::new("gyroswarm_12_0_");
        let b = Keys::new("gyroswarm_12_1_");
        assert_eq!(a.state(), "gyroswarm/gyroswarm_12_0/state");
        assert_ne!(a.state(), b.state());
        assert_eq!(a.commands_of(8), "gyroswarm/gyroswarm_12_0/commands/8");
        assert_eq!(a.first_of_alive(&a.alive_of(12)), Some(12));
        assert_eq!(a.first_of_alive(&a.sim_alive()), None);
        assert_eq!(a.first_of_alive(&b.alive_of(12)), None);
        for k in [
            a.state(),
            a.obstacles(),
            a.commands(),
            a.commands_of(3),
            a.sim_alive(),
            a.alive(),
            a.alive_of(4),
            a.config_of(4),
        ] {
            assert!(zenoh::key_expr::KeyExpr::try_from(k.clone()).is_ok(), "{k}");
        }
    }
}
