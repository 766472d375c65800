//! The contract between `sim-process` and `robot-process`.
//!
//! Everything here is plain data: `#[repr(C)]`, `Copy`, fixed-size fields and
//! no pointers (`ZeroCopySend`): the sim and the robot processes exchange
//! them in iceoryx2 shared memory as they are. No code here calls the
//! operating system.
//!
//! Units are SI throughout: metres, seconds, kilograms, newtons.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// A static obstacle of the world: a sphere of `radius` around `center`.
/// A point obstacle has `radius == 0`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ZeroCopySend)]
#[type_name("gyroswarm::Obstacle")]
pub struct Obstacle {
    /// Centre, m.
    pub center: [f64; 3],
    /// Radius, m (0 for a point obstacle).
    pub radius: f64,
}

const _: () = assert!(core::mem::size_of::<Obstacle>() == 32);
const _: () = assert!(core::mem::align_of::<Obstacle>() == 8);

/// What one robot's λ₂ estimator tells its neighbours each tick
/// (docs/model.md#estimator): its component x_i of the eigenvector estimate
/// and the two PI average-consensus states (ȳ¹ ≈ Ave(x), ȳ² ≈ Ave(x²),
/// each with its integral state w), and how many neighbours it counted.
/// It travels with the robot's command sample and reaches the neighbours
/// with the next state sample (a one-tick link).
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable,
)]
#[type_name("gyroswarm::EstimatorMessage")]
pub struct EstimatorMessage {
    /// x_i, the robot's component of the (unnormalised) eigenvector estimate.
    pub x: f64,
    /// ȳ¹_i ≈ Ave(x).
    pub y1: f64,
    /// The integral state of ȳ¹_i's PI consensus.
    pub w1: f64,
    /// ȳ²_i ≈ Ave(x²).
    pub y2: f64,
    /// The integral state of ȳ²_i's PI consensus.
    pub w2: f64,
    /// Neighbours the robot counted at its last update (for the Metropolis
    /// consensus weights).
    pub degree: u32,
    /// Estimator rounds done; 0: no message yet (ignored by the neighbours).
    pub rounds: u32,
}

const _: () = assert!(core::mem::size_of::<EstimatorMessage>() == 48);
const _: () = assert!(core::mem::align_of::<EstimatorMessage>() == 8);

/// What the sim knows of one robot at a tick, as another robot sees it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ZeroCopySend)]
#[type_name("gyroswarm::RobotSample")]
pub struct RobotSample {
    /// Position x_i, m.
    pub position: [f64; 3],
    /// Velocity x'_i, m/s.
    pub velocity: [f64; 3],
    /// This robot's component of the unit-norm Fiedler vector of the
    /// communication graph's weighted Laplacian (dimensionless).
    pub fiedler: f64,
    /// Robot index in the swarm.
    pub id: u32,
    /// [`RobotStatus`] as its `u32` code.
    pub status: u32,
    /// The robot's last estimator message (`rounds == 0`: none; always
    /// none when λ₂ is the sim's exact value).
    pub estimator: EstimatorMessage,
}

const _: () = assert!(core::mem::size_of::<RobotSample>() == 112);
const _: () = assert!(core::mem::align_of::<RobotSample>() == 8);

/// Lifecycle of a robot as the sim sees it.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum RobotStatus {
    /// Commanded normally.
    Active = 0,
    /// Its controller is gone; it still occupies space, so others avoid it.
    Lost = 1,
}

impl RobotStatus {
    /// The code stored in [`RobotSample::status`].
    pub const fn code(self) -> u32 {
        self as u32
    }
}

/// Swarm-wide quantities the sim computes from the whole state each tick and
/// publishes with it when the law uses the exact λ₂ (`law.lambda2 =
/// "exact"`); with the decentralized estimator they are NaN, so a law that
/// read them would fail loudly.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, ZeroCopySend)]
#[type_name("gyroswarm::SwarmGlobals")]
pub struct SwarmGlobals {
    /// Algebraic connectivity λ₂ of the weighted communication graph.
    pub lambda2: f64,
    /// Total desired potential U^d (rendezvous + connectivity), J.
    pub potential: f64,
}

const _: () = assert!(core::mem::size_of::<SwarmGlobals>() == 16);

/// Header of a state sample (iceoryx2 user header); the payload is a slice
/// of one [`RobotSample`] per robot, in robot-id order, sized at run time.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, ZeroCopySend)]
#[type_name("gyroswarm::StateHeader")]
pub struct StateHeader {
    /// Sequence number, +1 per sample sent (a reader spots gaps and repeats).
    pub seq: u64,
    /// Control tick k this state is the start of.
    pub tick: u64,
    /// Simulated time t_k, s.
    pub sim_time: f64,
    /// CLOCK_MONOTONIC when the sample was written, ns.
    pub write_ns: u64,
    /// λ₂ and U^d of the whole swarm.
    pub globals: SwarmGlobals,
    /// Number of robots N (the payload's length).
    pub robots: u32,
    /// [`STATE_STOP`] and friends.
    pub flags: u32,
}

const _: () = assert!(core::mem::size_of::<StateHeader>() == 56);
const _: () = assert!(core::mem::align_of::<StateHeader>() == 8);

/// [`StateHeader::flags`]: the run is over; robot processes exit.
pub const STATE_STOP: u32 = 1;
/// [`StateHeader::flags`]: an estimator round, not a control tick
/// (`law.estimator_rounds` > 1): the same positions as the tick's state,
/// the neighbours' newest messages; each robot steps its estimator only and
/// answers with a [`CMD_ROUND`] sample carrying its message.
pub const STATE_ROUND: u32 = 2;

/// Header of the neighbourhood index the sim writes with each state sample
/// of a large swarm: a uniform grid over the robots' positions. The
/// payload is `start ++ items` (`u32`): `start[c] .. start[c + 1]` indexes
/// `items` (robot ids, ascending within a cell) for cell c, cells in
/// row-major order of `dims`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, ZeroCopySend)]
#[type_name("gyroswarm::IndexHeader")]
pub struct IndexHeader {
    /// The state sample's sequence number this index belongs to.
    pub seq: u64,
    /// Corner of cell (0, 0, 0), m.
    pub origin: [f64; 3],
    /// The radius a query must cover, m (≤ `cell`).
    pub reach: f64,
    /// Cell side, m.
    pub cell: f64,
    /// Cells along x, y, z.
    pub dims: [i64; 3],
    /// Number of cells (the product of `dims`).
    pub cells: u32,
    /// Robots indexed (N).
    pub robots: u32,
    /// The neighbour lists' epoch of this state as the sim checked it (0:
    /// not checked; each robot process checks for itself). An epoch lasts
    /// while every robot stays within half the lists' skin of where it was
    /// at the epoch's first state.
    pub epoch: u64,
    /// 1: this state is the epoch's first (lists are built from it).
    pub epoch_start: u32,
    /// 0.
    pub reserved: u32,
}

const _: () = assert!(core::mem::size_of::<IndexHeader>() == 96);
const _: () = assert!(core::mem::align_of::<IndexHeader>() == 8);

/// One robot's answer to a state sample: the applied input, δ, u^o and
/// the timing the physics and the metrics need, the estimator's message
/// when the law runs the estimator, and — when [`CMD_TERMS`] is set — the
/// law's other terms, for traces and recordings (the sim asks for them
/// only when it writes one).
///
/// On the wire a command is a *record*: the first [`CommandHeader::stride`]
/// bytes of this struct ([`RECORD_CORE`], [`RECORD_ESTIMATOR`] or
/// [`RECORD_FULL`]: the core; with the message; with the message and the
/// terms), one after another in a command sample's payload, which one
/// [`CommandHeader`] heads and tags. The send time is the sample's
/// ([`CommandHeader::sent_ns`]), not the record's: `sent_ns` comes after
/// every field a record can hold.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("gyroswarm::CommandSample")]
pub struct CommandSample {
    /// The state sample's sequence number this answers.
    pub seq: u64,
    /// The robot commanded.
    pub robot: u32,
    /// [`CMD_HELLO`], [`CMD_SIGMA`], [`CMD_HAS_DELTA`], [`CMD_PREDICTED`],
    /// [`CMD_NO_INPUT`], [`CMD_FALLBACK`], [`CMD_TERMS`], [`CMD_ROUND`],
    /// [`CMD_ESTIMATOR`].
    pub flags: u32,
    /// u_i, N.
    pub u: [f64; 3],
    /// u^o_i, N (the run's figures plot its largest component).
    pub uo: [f64; 3],
    /// δ of eq (79) when [`CMD_HAS_DELTA`] is set.
    pub delta: f64,
    /// Time the law took with its neighbourhood lookup, ns (0 when not
    /// timed: the sim's in-process controllers unless it times the law).
    pub compute_ns: u64,
    /// CLOCK_MONOTONIC from the state's write to its receipt, ns.
    pub delivery_ns: u64,
    /// Tick of the state sample the law acted on (older than the tick
    /// answered when samples were dropped or delayed).
    pub state_tick: u64,
    /// The robot's estimator message after this tick's update (`rounds ==
    /// 0`: none), relayed by the sim to its neighbours with the next state
    /// ([`CMD_ESTIMATOR`]; else 0).
    pub estimator: EstimatorMessage,
    /// u^d_i, N ([`CMD_TERMS`]; else 0).
    pub ud: [f64; 3],
    /// σ u^a_i, N ([`CMD_TERMS`]; else 0).
    pub ua: [f64; 3],
    /// σ b_i, N ([`CMD_TERMS`]; else 0).
    pub b: [f64; 3],
    /// g(q_i), N ([`CMD_TERMS`]; else 0).
    pub gravity: [f64; 3],
    /// |A_i| or |S_i| ([`CMD_TERMS`]; else 0).
    pub active: u32,
    /// Which branch of eqs (29)–(33) produced u^g (0 none, 1..=5 as
    /// `GyroCase`; [`CMD_TERMS`], else 0).
    pub gyro_case: u32,
    /// CLOCK_MONOTONIC just before the robot process tags and sends the
    /// sample, ns (0 in process): a realtime sim takes a command as on time
    /// when this is within the deadline, however late it reads it. On the
    /// wire it is the sample's [`CommandHeader::sent_ns`].
    pub sent_ns: u64,
}

/// Where a [`CommandSample`]'s terms ([`CMD_TERMS`]) begin: they follow the
/// estimator message.
pub const COMMAND_TERMS_AT: usize = core::mem::offset_of!(CommandSample, ud);

/// Where a [`CommandSample`]'s estimator message ([`CMD_ESTIMATOR`]) begins:
/// the bytes before are the part every command carries.
pub const COMMAND_ESTIMATOR_AT: usize = core::mem::offset_of!(CommandSample, estimator);

/// A record of the core alone (u, u^o, δ, the flags and the timing): a run
/// without the estimator and without a trace.
pub const RECORD_CORE: usize = COMMAND_ESTIMATOR_AT;
/// A record with the estimator message: a run with the estimator.
pub const RECORD_ESTIMATOR: usize = COMMAND_TERMS_AT;
/// A record with the message and the terms: a run that writes a trace or
/// a recording.
pub const RECORD_FULL: usize = core::mem::offset_of!(CommandSample, sent_ns);

/// The lengths a record may have.
pub const RECORD_LENGTHS: [usize; 3] = [RECORD_CORE, RECORD_ESTIMATOR, RECORD_FULL];

const _: () = assert!(RECORD_CORE == 96 && RECORD_ESTIMATOR == 144 && RECORD_FULL == 248);
const _: () = assert!(COMMAND_ESTIMATOR_AT + core::mem::size_of::<EstimatorMessage>() == COMMAND_TERMS_AT);

const _: () = assert!(core::mem::size_of::<CommandSample>() == 256);
const _: () = assert!(core::mem::align_of::<CommandSample>() == 8);

/// Header of a command sample (iceoryx2 user header; on Zenoh the bytes
/// before the records): the payload is `count` records of `stride` bytes,
/// one a robot of the process, as 8-byte words.
#[repr(C)]
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable,
)]
#[type_name("gyroswarm::CommandHeader")]
pub struct CommandHeader {
    /// CLOCK_MONOTONIC just before the robot process tagged and sent the
    /// sample, ns: every command's [`CommandSample::sent_ns`].
    pub sent_ns: u64,
    /// Bytes a record: [`RECORD_CORE`], [`RECORD_ESTIMATOR`] or
    /// [`RECORD_FULL`].
    pub stride: u32,
    /// Records in the payload.
    pub count: u32,
    /// Keyed BLAKE3 of the records, the send time, the stride and the count
    /// under the key the launcher gave the process (first 16 bytes, little
    /// endian): the sim drops a sample whose tag does not verify.
    pub mac: [u64; 2],
}

const _: () = assert!(core::mem::size_of::<CommandHeader>() == 32);
const _: () = assert!(core::mem::align_of::<CommandHeader>() == 8);

/// [`CommandSample::flags`]: a robot process announcing itself (no command).
pub const CMD_HELLO: u32 = 1;
/// [`CommandSample::flags`]: σ_i = 1.
pub const CMD_SIGMA: u32 = 2;
/// [`CommandSample::flags`]: `delta` is defined.
pub const CMD_HAS_DELTA: u32 = 4;
/// [`CommandSample::flags`]: the state acted on was older than the tick
/// answered and was predicted forward by its age (delay compensation).
pub const CMD_PREDICTED: u32 = 8;
/// [`CommandSample::flags`]: the robot has no state recent enough to act on
/// (none yet, or older than its `max_state_age`); no input is proposed and
/// the sim applies its miss policy.
pub const CMD_NO_INPUT: u32 = 16;
/// [`CommandSample::flags`]: ORCA or the CBF found no input meeting every
/// constraint and sent the one whose worst violation is least.
pub const CMD_FALLBACK: u32 = 32;
/// [`CommandSample::flags`]: the law's terms (`ud`, `ua`, `b`, `gravity`,
/// `active`, `gyro_case`) are filled in (and travel: a record of
/// [`RECORD_FULL`]); without it they are 0 and a reader ignores them. A
/// record is tagged whole, whatever its flags.
pub const CMD_TERMS: u32 = 64;
/// [`CommandSample::flags`]: the answer to an estimator round
/// ([`STATE_ROUND`]): only `estimator` (and the timing) means anything; u is
/// 0 and is not a command.
pub const CMD_ROUND: u32 = 128;
/// [`CommandSample::flags`]: `estimator` holds a message (some byte of it is
/// not 0; it travels in a record of [`RECORD_ESTIMATOR`] or longer);
/// without it the message is all 0 (none: the estimator does not run, or
/// has sent nothing yet) and a reader takes it as all 0 whatever the
/// sample holds.
pub const CMD_ESTIMATOR: u32 = 256;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_codes_are_stable() {
        assert_eq!(RobotStatus::Active.code(), 0);
        assert_eq!(RobotStatus::Lost.code(), 1);
    }
}
