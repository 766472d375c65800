//! The iceoryx2 services between `sim-process` and `robot-process`, shared
//! by both sides so that names and limits cannot drift apart.
//!
//! | service | pattern | payload | who writes |
//! |---|---|---|---|
//! | `gyroswarm/state` | publish–subscribe | [`StateHeader`] + `[RobotSample]` | the sim, every tick |
//! | `gyroswarm/obstacles` | publish–subscribe, history 1 | `[Obstacle]` | the sim, once (late joiners get it) |
//! | `gyroswarm/index` | publish–subscribe | [`IndexHeader`] + `[u32]` | the sim, every tick of a swarm above 128 robots: the robots' grid |
//! | `gyroswarm/commands` | publish–subscribe | `[u64]` (records, `CommandHeader`) | each robot process, every tick |
//! | `gyroswarm/state-ready` | event | – | the harness's `bare`: the sim wakes the robot processes |
//! | `gyroswarm/commands-ready` | event | – | the harness's `bare`: a robot process wakes the sim |
//!
//! The loop itself wakes over the run's [`Doorbell`](super::doorbell)
//! instead (one futex wake for every robot process, one for the sim); the
//! two events stay for the harness's iceoryx2-event baseline and cost
//! nothing while unused.
//! Every run uses its own iceoryx2 file prefix (`Config::global.prefix`), so
//! two runs, or parallel tests, never meet.

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shared_types::{CommandHeader, IndexHeader, Obstacle, RobotSample, StateHeader};

/// The iceoryx2 service variant we use: inter-process.
pub type Ipc = ipc::Service;
/// The state publisher's type.
pub type StatePublisher = Publisher<Ipc, [RobotSample], StateHeader>;
/// The state subscriber's type.
pub type StateSubscriber = Subscriber<Ipc, [RobotSample], StateHeader>;
/// The obstacle publisher's type.
pub type ObstaclePublisher = Publisher<Ipc, [Obstacle], ()>;
/// The obstacle subscriber's type.
pub type ObstacleSubscriber = Subscriber<Ipc, [Obstacle], ()>;
/// The neighbourhood index publisher's type.
pub type IndexPublisher = Publisher<Ipc, [u32], IndexHeader>;
/// The neighbourhood index subscriber's type.
pub type IndexSubscriber = Subscriber<Ipc, [u32], IndexHeader>;
/// The command publisher's type.
pub type CommandPublisher = Publisher<Ipc, [u64], CommandHeader>;
/// A command sample loaned from the command publisher, being written.
pub type CommandLoan = iceoryx2::sample_mut::SampleMut<Ipc, [u64], CommandHeader>;
/// The command subscriber's type.
pub type CommandSubscriber = Subscriber<Ipc, [u64], CommandHeader>;

/// Something in the transport failed; the message says what and where.
#[derive(Debug, thiserror::Error)]
#[error("iceoryx2: {what}: {detail}")]
pub struct TransportError {
    /// What we were doing.
    pub what: String,
    /// iceoryx2's error.
    pub detail: String,
}

/// Wraps an iceoryx2 error with what we were doing.
pub fn err<E: core::fmt::Debug>(what: &str) -> impl FnOnce(E) -> TransportError + '_ {
    move |e| TransportError {
        what: what.to_string(),
        detail: format!("{e:?}"),
    }
}

/// Limits of the services, derived from the swarm (iceoryx2's defaults —
/// 8 subscribers, 2 publishers, 20 nodes — are too small for a swarm).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Robot processes.
    pub processes: usize,
    /// Robots N.
    pub robots: usize,
}

impl Limits {
    fn nodes(&self) -> usize {
        self.processes + 4
    }
}

/// iceoryx2 configuration with the run's own file prefix. Built from the
/// defaults, so no config file is looked up (and none is reported missing).
pub fn config(prefix: &str) -> Result<Config, TransportError> {
    let mut c = Config::default();
    c.global.prefix = FileName::new(prefix.as_bytes()).map_err(err("file prefix"))?;
    Ok(c)
}

/// Quiet iceoryx2's own logging: our errors say what failed.
pub fn quiet_logs() {
    set_log_level(LogLevel::Error);
}

/// A node of this run (no signal handler of iceoryx2's own: we use ctrlc).
pub fn node(config: &Config, name: &str) -> Result<Node<Ipc>, TransportError> {
    let name = NodeName::new(name).map_err(err("node name"))?;
    NodeBuilder::new()
        .config(config)
        .name(&name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(err("create node"))
}

fn service_name(s: &str) -> Result<ServiceName, TransportError> {
    ServiceName::new(s).map_err(err("service name"))
}

/// All ports of one side, opened or created with the same limits.
pub struct Services {
    /// `gyroswarm/state`.
    pub state: iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, [RobotSample], StateHeader>,
    /// `gyroswarm/obstacles`.
    pub obstacles: iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, [Obstacle], ()>,
    /// `gyroswarm/index`.
    pub index: iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, [u32], IndexHeader>,
    /// `gyroswarm/commands`.
    pub commands: iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, [u64], CommandHeader>,
    /// `gyroswarm/state-ready`.
    pub state_ready: iceoryx2::service::port_factory::event::PortFactory<Ipc>,
    /// `gyroswarm/commands-ready`.
    pub commands_ready: iceoryx2::service::port_factory::event::PortFactory<Ipc>,
}

impl Services {
    /// Creates (the sim) or opens (a robot process) the services.
    pub fn open_or_create(node: &Node<Ipc>, limits: Limits, create: bool) -> Result<Self, TransportError> {
        let procs = limits.processes.max(1);
        let nodes = limits.nodes();
        macro_rules! finish {
            ($b:expr, $what:expr) => {
                if create {
                    $b.create().map_err(err($what))?
                } else {
                    $b.open().map_err(err($what))?
                }
            };
        }
        // what the sim writes every tick for every robot process: one
        // publisher (the sim's, created before any robot process, so no
        // other process can publish), no history, the newest few kept
        macro_rules! per_tick {
            ($name:expr, $payload:ty, $header:ty, $what:expr) => {
                finish!(
                    node.service_builder(&service_name($name)?)
                        .publish_subscribe::<$payload>()
                        .user_header::<$header>()
                        .max_publishers(1)
                        .max_subscribers(procs + 2)
                        .max_nodes(nodes)
                        .history_size(0)
                        .subscriber_max_buffer_size(4)
                        .subscriber_max_borrowed_samples(2)
                        .enable_safe_overflow(true),
                    $what
                )
            };
        }
        let state = per_tick!("gyroswarm/state", [RobotSample], StateHeader, "state service");
        let obstacles = finish!(
            node.service_builder(&service_name("gyroswarm/obstacles")?)
                .publish_subscribe::<[Obstacle]>()
                .max_publishers(1)
                .max_subscribers(procs + 2)
                .max_nodes(nodes)
                .history_size(1)
                .subscriber_max_buffer_size(1)
                .enable_safe_overflow(true),
            "obstacle service"
        );
        let index = per_tick!("gyroswarm/index", [u32], IndexHeader, "index service");
        let commands = finish!(
            node.service_builder(&service_name("gyroswarm/commands")?)
                .publish_subscribe::<[u64]>()
                .user_header::<CommandHeader>()
                .max_publishers(procs + 2)
                .max_subscribers(2)
                .max_nodes(nodes)
                .history_size(0)
                .subscriber_max_buffer_size(4 * procs + 8)
                .enable_safe_overflow(true),
            "command service"
        );
        let state_ready = finish!(
            node.service_builder(&service_name("gyroswarm/state-ready")?)
                .event()
                .max_notifiers(2)
                .max_listeners(procs + 2)
                .max_nodes(nodes),
            "state-ready event"
        );
        let commands_ready = finish!(
            node.service_builder(&service_name("gyroswarm/commands-ready")?)
                .event()
                .max_notifiers(procs + 2)
                .max_listeners(2)
                .max_nodes(nodes),
            "commands-ready event"
        );
        Ok(Services {
            state,
            obstacles,
            index,
            commands,
            state_ready,
            commands_ready,
        })
    }

    /// The sim's state publisher, for `robots` robots.
    pub fn state_publisher(&self, robots: usize) -> Result<StatePublisher, TransportError> {
        self.state
            .publisher_builder()
            .initial_max_slice_len(robots.max(1))
            .max_loaned_samples(2)
            .create()
            .map_err(err("state publisher"))
    }

    /// The sim's index publisher for `robots` robots.
    pub fn index_publisher(&self, robots: usize) -> Result<IndexPublisher, TransportError> {
        self.index
            .publisher_builder()
            .initial_max_slice_len(gyroswarm_law::grid::index_words_max(robots))
            .max_loaned_samples(2)
            .create()
            .map_err(err("index publisher"))
    }

    /// A robot process's command publisher, for `robots` robots' records
    /// of `stride` bytes.
    pub fn command_publisher(&self, robots: usize, stride: usize) -> Result<CommandPublisher, TransportError> {
        self.commands
            .publisher_builder()
            .initial_max_slice_len((robots * stride / 8).max(1))
            .max_loaned_samples(2)
            .create()
            .map_err(err("command publisher"))
    }

    /// A notifier on an event service.
    pub fn notifier(
        f: &iceoryx2::service::port_factory::event::PortFactory<Ipc>,
    ) -> Result<Notifier<Ipc>, TransportError> {
        f.notifier_builder().create().map_err(err("notifier"))
    }

    /// A listener on an event service.
    pub fn listener(
        f: &iceoryx2::service::port_factory::event::PortFactory<Ipc>,
    ) -> Result<Listener<Ipc>, TransportError> {
        f.listener_builder().create().map_err(err("listener"))
    }
}
