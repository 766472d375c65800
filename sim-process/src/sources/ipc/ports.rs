//! The sim's ends of the transport: iceoryx2 shared memory with the run's
//! doorbell, or a Zenoh session (docs/zenoh.md). Both carry the same
//! samples; everything above them (the deadline, the on-time rule, the
//! tags, the miss policies, the launcher) is one code.

use super::collect::Published;
use super::{gone, run_err, unreachable_sample};
use crate::sources::{ControlInput, RunError};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use robot_process::transport::zenoh_link::{self, Keys};
use robot_process::transport::{
    self, err, CommandSubscriber, Doorbell, Ipc, Limits, ObstaclePublisher, Services, StatePublisher,
};
use shared_types::{CommandHeader, Obstacle, StateHeader, STATE_STOP};
use std::time::Instant;
use zenoh::handlers::{FifoChannelHandler, RingChannel, RingChannelHandler};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Sample;
use zenoh::Wait;

/// The sim's iceoryx2 ports (dropped before the run's files are removed).
pub(super) struct ShmPorts {
    state_pub: StatePublisher,
    /// The neighbourhood index (swarms above `grid::SMALL_SWARM` robots).
    index_pub: Option<robot_process::transport::IndexPublisher>,
    obstacle_pub: ObstaclePublisher,
    cmd_sub: CommandSubscriber,
    /// The wake-ups, one per tick each way.
    bell: Doorbell,
    _services: Services,
    _node: Node<Ipc>,
}

/// The sim's Zenoh session and its ports.
pub(super) struct ZenohPorts {
    state_pub: zenoh::pubsub::Publisher<'static>,
    cmd_sub: zenoh::pubsub::Subscriber<RingChannelHandler<Sample>>,
    _obstacles: zenoh::query::Queryable<()>,
    _configs: Vec<zenoh::query::Queryable<()>>,
    _alive: zenoh::liveliness::LivelinessToken,
    /// The robot processes' liveliness tokens coming and going.
    alive_sub: zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>,
    keys: Keys,
    session: zenoh::Session,
    /// The endpoint the session listens on.
    endpoint: String,
    /// A command sample received by a wait, not read yet.
    pending: Option<Sample>,
    /// The state's bytes, kept between ticks.
    buf: Vec<u8>,
    /// The last command sample's records, as words.
    cmds: Vec<u64>,
    /// The most commands one sample may carry (the largest process's robots).
    max_batch: usize,
}

/// Where the sim's samples go (one per run, never moved per tick: the
/// shared-memory ports stay inline, the hot path's, Zenoh's are boxed).
#[allow(clippy::large_enum_variant)]
pub(super) enum Ports {
    /// iceoryx2 shared memory.
    Shm(ShmPorts),
    /// Zenoh (boxed: the larger by far, and made once per run).
    Zenoh(Box<ZenohPorts>),
}

/// One command sample, as read: borrowed from shared memory, or decoded.
pub(super) enum Batch<'a> {
    Shm(iceoryx2::sample::Sample<Ipc, [u64], CommandHeader>),
    Wire(CommandHeader, &'a [u64]),
}

impl Batch<'_> {
    /// Its header (all 0: a sample that did not parse, which no process
    /// owns).
    pub(super) fn header(&self) -> CommandHeader {
        match self {
            Batch::Shm(s) => *s.user_header(),
            Batch::Wire(h, _) => *h,
        }
    }

    /// Its records, as sent (none: a sample that did not parse).
    pub(super) fn records(&self) -> &[u8] {
        match self {
            Batch::Shm(s) => bytemuck::cast_slice(s.payload()),
            Batch::Wire(_, w) => bytemuck::cast_slice(w),
        }
    }
}

impl Ports {
    /// The sim's node, services and ports for `n` robots in `procs`
    /// processes, with the static obstacles published once (the service
    /// keeps them as history for late joiners).
    pub(super) fn open_shm(
        config: &iceoryx2::config::Config,
        prefix: &str,
        n: usize,
        procs: usize,
        obstacles: &[Obstacle],
    ) -> Result<Self, RunError> {
        let node = transport::node(config, "sim").map_err(run_err)?;
        let limits = Limits {
            processes: procs,
            robots: n,
        };
        let services = Services::open_or_create(&node, limits, true).map_err(run_err)?;
        let state_pub = services.state_publisher(n).map_err(run_err)?;
        let index_pub = if n > gyroswarm_law::grid::SMALL_SWARM {
            Some(services.index_publisher(n).map_err(run_err)?)
        } else {
            None
        };
        let obstacle_pub = services
            .obstacles
            .publisher_builder()
            .initial_max_slice_len(obstacles.len().max(1))
            .create()
            .map_err(|e| run_err(err::<_>("obstacle publisher")(e)))?;
        let cmd_sub = services
            .commands
            .subscriber_builder()
            .create()
            .map_err(|e| run_err(err::<_>("command subscriber")(e)))?;
        let bell = Doorbell::create(prefix).map_err(run_err)?;
        let s = obstacle_pub
            .loan_slice_uninit(obstacles.len())
            .map_err(|e| run_err(err::<_>("loan obstacles")(e)))?;
        let s = s.write_from_slice(obstacles);
        s.send().map_err(|e| run_err(err::<_>("send obstacles")(e)))?;
        Ok(Ports::Shm(ShmPorts {
            state_pub,
            index_pub,
            obstacle_pub,
            cmd_sub,
            bell,
            _services: services,
            _node: node,
        }))
    }

    /// A Zenoh session listening on `listen` for run `run`'s robot
    /// processes (at most `max_batch` robots each, `procs` of them), with
    /// the obstacle table served to whoever asks, and each remote
    /// process's configuration (`configs`: first robot, JSON) to it.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn open_zenoh(
        run: &str,
        listen: &str,
        base: Option<&std::path::Path>,
        n: usize,
        procs: usize,
        max_batch: usize,
        obstacles: &[Obstacle],
        configs: Vec<(u32, String)>,
    ) -> Result<Self, RunError> {
        let keys = Keys::new(run);
        let session = zenoh_link::config(base, Some(listen), None)
            .and_then(zenoh_link::open)
            .map_err(|e| RunError(format!("zenoh: cannot listen on {listen}: {e}")))?;
        let state_pub = session
            .declare_publisher(keys.state())
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::RealTime)
            .express(true)
            .wait()
            .map_err(|e| run_err(err::<_>("zenoh state publisher")(e)))?;
        // as the shared-memory subscriber: the newest few per process kept
        let cmd_sub = session
            .declare_subscriber(keys.commands())
            .with(RingChannel::new(4 * procs + 8))
            .wait()
            .map_err(|e| run_err(err::<_>("zenoh command subscriber")(e)))?;
        let table = zenoh_link::encode_obstacles(obstacles);
        let key = keys.obstacles();
        let _obstacles = session
            .declare_queryable(keys.obstacles())
            .callback(move |q| {
                let _ = q.reply(key.clone(), &table[..]).wait();
            })
            .wait()
            .map_err(|e| run_err(err::<_>("zenoh obstacle queryable")(e)))?;
        let mut _configs = Vec::with_capacity(configs.len());
        for (first, json) in configs {
            let key = keys.config_of(first);
            let reply = key.clone();
            _configs.push(
                session
                    .declare_queryable(key)
                    .callback(move |q| {
                        let _ = q.reply(reply.clone(), json.as_bytes()).wait();
                    })
                    .wait()
                    .map_err(|e| run_err(err::<_>("zenoh configuration queryable")(e)))?,
            );
        }
        let _alive = session
            .liveliness()
            .declare_token(keys.sim_alive())
            .wait()
            .map_err(|e| run_err(err::<_>("zenoh liveliness token")(e)))?;
        let alive_sub = session
            .liveliness()
            .declare_subscriber(keys.alive())
            .wait()
            .map_err(|e| run_err(err::<_>("zenoh liveliness subscriber")(e)))?;
        Ok(Ports::Zenoh(Box::new(ZenohPorts {
            state_pub,
            cmd_sub,
            _obstacles,
            _configs,
            _alive,
            alive_sub,
            keys,
            session,
            endpoint: listen.to_string(),
            pending: None,
            buf: Vec::with_capacity(64 + 120 * n),
            cmds: Vec::with_capacity(max_batch * shared_types::RECORD_FULL / 8),
            max_batch,
        })))
    }

    /// Where a robot process on this machine reaches the sim: its Zenoh
    /// endpoint with a wildcard address made loopback (None: shared memory).
    pub(super) fn local_endpoint(&self) -> Option<String> {
        match self {
            Ports::Shm(_) => None,
            Ports::Zenoh(z) => Some(
                z.endpoint
                    .replace("/0.0.0.0:", "/127.0.0.1:")
                    .replace("/[::]:", "/[::1]:"),
            ),
        }
    }

    /// Adds to `out` the first robot of every robot process whose Zenoh
    /// liveliness token went since the last call (none over shared memory).
    pub(super) fn departed(&mut self, out: &mut Vec<u32>) {
        if let Ports::Zenoh(z) = self {
            while let Ok(Some(s)) = z.alive_sub.try_recv() {
                if s.kind() == zenoh::sample::SampleKind::Delete {
                    if let Some(first) = z.keys.first_of_alive(s.key_expr().as_str()) {
                        out.push(first);
                    }
                }
            }
        }
    }

    /// Lets subscribers that joined since get the obstacle history
    /// (shared memory; Zenoh serves it on request).
    pub(super) fn refresh_obstacles(&self) {
        if let Ports::Shm(p) = self {
            let _ = p.obstacle_pub.update_connections();
        }
    }

    /// Connects the state publisher to every subscriber there is now.
    pub(super) fn refresh_state(&self) {
        if let Ports::Shm(p) = self {
            let _ = p.state_pub.update_connections();
        }
    }

    /// Publishes this tick's state (and over shared memory, above the
    /// small-swarm size, the neighbourhood index before it, built in
    /// `hood`) and wakes the robot processes, of which `answering` are
    /// expected to answer. Returns when the state was written and
    /// published.
    pub(super) fn publish(
        &mut self,
        hood: &mut gyroswarm_law::grid::Neighbourhood,
        input: &ControlInput,
        seq: u64,
        answering: usize,
    ) -> Result<Published, RunError> {
        let n = input.samples.len();
        match self {
            Ports::Shm(p) => {
                // a round's robots query their own grid (no index)
                if let Some(ip) = p.index_pub.as_ref().filter(|_| !input.round) {
                    // the neighbourhood index of this state, before the
                    // state: built once here instead of once in every
                    // robot process
                    hood.rebuild(input.samples);
                    // and the lists' epoch, checked once here over the
                    // whole swarm instead of in every robot process
                    hood.begin_listed(input.samples);
                    let v = hood.grid().view().with_epoch(hood.epoch());
                    if v.words().len() <= gyroswarm_law::grid::index_words_max(n) {
                        let s = ip
                            .loan_slice_uninit(v.words().len())
                            .map_err(|e| run_err(err::<_>("loan index")(e)))?;
                        let mut s = s;
                        *s.user_header_mut() = v.header(seq);
                        // the grid's own buffer, in one copy
                        let s = s.write_from_slice(v.words());
                        s.send().map_err(|e| run_err(err::<_>("send index")(e)))?;
                    }
                }
                p.bell.expect(answering);
                let sample = p
                    .state_pub
                    .loan_slice_uninit(n)
                    .map_err(|e| run_err(err::<_>("loan state")(e)))?;
                let mut sample = sample;
                let write_ns = transport::monotonic_ns();
                *sample.user_header_mut() = input.header(seq, write_ns);
                let sample = sample.write_from_slice(input.samples);
                let written_ns = transport::monotonic_ns();
                sample.send().map_err(|e| run_err(err::<_>("send state")(e)))?;
                let at = Instant::now();
                let at_ns = transport::monotonic_ns();
                p.bell.ring_state();
                Ok(Published {
                    write_ns,
                    written_ns,
                    at,
                    at_ns,
                })
            }
            Ports::Zenoh(z) => {
                let write_ns = transport::monotonic_ns();
                zenoh_link::encode_state(&input.header(seq, write_ns), input.samples, &mut z.buf);
                let written_ns = transport::monotonic_ns();
                z.state_pub
                    .put(&z.buf[..])
                    .wait()
                    .map_err(|e| run_err(err::<_>("zenoh: send state")(e)))?;
                Ok(Published {
                    write_ns,
                    written_ns,
                    at: Instant::now(),
                    at_ns: transport::monotonic_ns(),
                })
            }
        }
    }

    /// The count of answers so far, read before the samples (see
    /// [`Doorbell`]; Zenoh's wait needs none).
    pub(super) fn answers(&self) -> u32 {
        match self {
            Ports::Shm(p) => p.bell.answers(),
            Ports::Zenoh(_) => 0,
        }
    }

    /// Whether [`Ports::all_answered`] can ever be true: the doorbell
    /// counts the answers; Zenoh has no count.
    pub(super) fn counts_answers(&self) -> bool {
        matches!(self, Ports::Shm(_))
    }

    /// Whether every robot process expected has answered (the doorbell's
    /// count; over Zenoh, never known).
    pub(super) fn all_answered(&self) -> bool {
        match self {
            Ports::Shm(p) => p.bell.all_answered(),
            Ports::Zenoh(_) => false,
        }
    }

    /// Sleeps until an answer may have come after count `seen`, or `until`.
    pub(super) fn wait_answers(&mut self, seen: u32, until: Instant) -> Result<(), RunError> {
        match self {
            Ports::Shm(p) => {
                p.bell.wait_answers(seen, until);
                Ok(())
            }
            Ports::Zenoh(z) => {
                if z.pending.is_none() {
                    z.pending = z
                        .cmd_sub
                        .recv_deadline(until)
                        .map_err(|e| run_err(err::<_>("zenoh: receive commands")(e)))?;
                }
                Ok(())
            }
        }
    }

    /// The next command sample waiting, if any.
    pub(super) fn next_batch(&mut self) -> Result<Option<Batch<'_>>, RunError> {
        match self {
            Ports::Shm(p) => Ok(p
                .cmd_sub
                .receive()
                .map_err(|e| run_err(err::<_>("receive commands")(e)))?
                .map(Batch::Shm)),
            Ports::Zenoh(z) => {
                let s = match z.pending.take() {
                    Some(s) => Some(s),
                    None => z
                        .cmd_sub
                        .try_recv()
                        .map_err(|e| run_err(err::<_>("zenoh: receive commands")(e)))?,
                };
                let Some(s) = s else {
                    return Ok(None);
                };
                let bytes = zenoh_link::payload(&s);
                let h = zenoh_link::decode_commands(&bytes, &mut z.cmds, z.max_batch).unwrap_or_else(|_| {
                    z.cmds.clear();
                    CommandHeader::default()
                });
                Ok(Some(Batch::Wire(h, &z.cmds)))
            }
        }
    }

    /// Tells the robot processes the run is over (sequence number `seq`,
    /// after `ticks` ticks).
    pub(super) fn stop(&mut self, seq: u64, ticks: u64) {
        let header = StateHeader {
            seq,
            tick: ticks,
            sim_time: 0.0,
            write_ns: transport::monotonic_ns(),
            globals: shared_types::SwarmGlobals {
                lambda2: 0.0,
                potential: 0.0,
            },
            robots: 0,
            flags: STATE_STOP,
        };
        match self {
            Ports::Shm(p) => {
                if let Ok(s) = p.state_pub.loan_slice_uninit(0) {
                    let mut s = s;
                    *s.user_header_mut() = header;
                    let s = s.write_from_fn(|_| unreachable_sample());
                    let _ = s.send();
                    p.bell.ring_state();
                }
            }
            Ports::Zenoh(z) => {
                zenoh_link::encode_state(&header, &[], &mut z.buf);
                // the one sample that must not be dropped under congestion
                let _ = z
                    .session
                    .put(z.keys.state(), &z.buf[..])
                    .congestion_control(CongestionControl::Block)
                    .priority(Priority::RealTime)
                    .wait();
            }
        }
    }
}

/// Ports that are gone (after shutdown).
pub(super) fn ports(p: &mut Option<Ports>) -> Result<&mut Ports, RunError> {
    p.as_mut().ok_or_else(gone)
}
