//! A group of robots served together — one robot process, or the sim's
//! in-process controllers — with the robot side of fault injection: state
//! samples dropped or delayed per robot ([`crate::controller::faults::plan`]), stale,
//! duplicated and out-of-order samples recognised by their tick, delay
//! compensation, corrupted commands. The in-process run and the robot
//! processes run this same code, so a lockstep multi-process run with
//! faults gives the in-process run's bits.

use crate::controller::codec::{from_record, record, record_stride, to_sample, without_terms};
use crate::controller::faults::{classify, plan, Arrival, Detected, FaultRates, TickFaults};
use crate::controller::local::LocalController;
use crate::transport::auth::Key;
use crate::transport::{err, monotonic_ns, CommandLoan, CommandPublisher, Stopwatch, TransportError};
use glam::DVec3;
use gyroswarm_law::control::{Command, ControllerState};
use gyroswarm_law::dynamics::{step_zoh, State};
use gyroswarm_law::grid::GridView;
use gyroswarm_law::params::{Avoidance, LawParams};
use gyroswarm_law::DynamicsModel;
use shared_types::{
    CommandHeader, CommandSample, Obstacle, RobotSample, StateHeader, CMD_NO_INPUT, CMD_PREDICTED, CMD_ROUND,
};
use std::mem::MaybeUninit;

/// What a group serves and how.
#[derive(Debug, Clone)]
pub struct GroupConfig {
    /// First robot id served.
    pub first: u32,
    /// Robots served.
    pub count: u32,
    /// Robots N in the swarm.
    pub robots: usize,
    /// The run's seed (law perturbations and faults).
    pub seed: u64,
    /// The law's parameters, mass included.
    pub params: LawParams,
    /// The law.
    pub avoidance: Avoidance,
    /// The plant model (gravity compensation, prediction).
    pub model: DynamicsModel,
    /// Control period, s.
    pub dt: f64,
    /// RK4 substeps per period (prediction integrates as the physics does).
    pub substeps: u32,
    /// Faults injected on the robot side.
    pub faults: FaultRates,
    /// Time each robot's law (`compute_ns`) and stamp `sent_ns`.
    pub time_compute: bool,
    /// Send the law's terms with each command (`CMD_TERMS`: a trace or a
    /// recording reads them); without, u, δ, u^o and the timing only.
    pub terms: bool,
    /// Every robot's goal, by id (empty: no goals, rendezvous only).
    pub goals: Vec<[f64; 3]>,
}

impl GroupConfig {
    /// The length of the group's command records ([`record_stride`]): with
    /// the terms when it sends them, else with the estimator's message when
    /// the law runs the estimator, else the core. What a loan for its
    /// commands holds a robot.
    pub fn stride(&self) -> usize {
        record_stride(self.terms, self.params.uses_estimator())
    }
}

/// A state sample kept for delayed delivery.
#[derive(Debug, Clone)]
struct Slot {
    tick: Option<u64>,
    header: StateHeader,
    robots: Vec<RobotSample>,
}

/// Where a group puts its commands for one state sample, one a robot in
/// the order served: a `Vec` (the sim's in-process controllers, which
/// take them as they are), or [`Records`] written where they are sent from
/// (a [`Filling`] of the sample loaned from iceoryx2; a [`Records`]
/// buffer for Zenoh).
pub trait CommandSink {
    /// Empties it for a new state sample.
    fn clear(&mut self);
    /// Adds the next robot's command.
    fn push(&mut self, c: CommandSample);
    /// Once every command is in: stamps the send time `sent_ns` and, with
    /// a key, tags the sample ([`Key::seal`]). A `Vec` holds no tag: its
    /// commands stay in the process.
    fn seal(&mut self, sent_ns: u64, key: Option<&Key>);
}

impl CommandSink for Vec<CommandSample> {
    fn clear(&mut self) {
        Vec::clear(self);
    }
    fn push(&mut self, c: CommandSample) {
        Vec::push(self, c);
    }
    fn seal(&mut self, sent_ns: u64, key: Option<&Key>) {
        debug_assert!(
            key.is_none(),
            "a Vec of commands holds no tag: sign into Records or a Filling"
        );
        self.iter_mut().for_each(|c| c.sent_ns = sent_ns);
    }
}

/// Fills a loaned command sample's words from the start with records
/// ([`record`]: a command's first `stride` bytes), so that a command is
/// written once, where it is sent from, and tagged where it lies (before:
/// 272 bytes a command written into the loan, and the 104 the tag covers
/// copied out of it again into the tag's buffer). The words are
/// uninitialized until pushed; `len` counts the records written, and only
/// those are read.
#[derive(Debug)]
pub struct Filling<'a> {
    header: CommandHeader,
    words: &'a mut [MaybeUninit<u64>],
    stride: usize,
    len: usize,
}

impl<'a> Filling<'a> {
    /// Empty, over a loan's `words`, for records of `stride` bytes (one of
    /// the record lengths).
    pub fn new(words: &'a mut [MaybeUninit<u64>], stride: usize) -> Self {
        check_stride(stride);
        Filling {
            header: CommandHeader::default(),
            words,
            stride,
            len: 0,
        }
    }

    /// Whether every word has been written: then the loan holding them
    /// may be taken as initialized.
    pub fn is_full(&self) -> bool {
        self.len * self.stride / 8 == self.words.len()
    }

    /// The loan's header as [`CommandSink::seal`] made it.
    pub fn header(&self) -> CommandHeader {
        self.header
    }

    /// The records written since the last [`CommandSink::clear`].
    #[allow(unsafe_code)]
    pub fn records(&self) -> &[u8] {
        let written: *const [MaybeUninit<u64>] = &self.words[..self.len * self.stride / 8];
        // SAFETY: words[..len × stride / 8] were each written by `push`
        // since the last `clear` (which only lowers len), and nothing
        // un-writes a word; MaybeUninit<u64> has u64's layout.
        let words = unsafe { &*(written as *const [u64]) };
        bytemuck::cast_slice(words)
    }
}

impl CommandSink for Filling<'_> {
    fn clear(&mut self) {
        self.len = 0;
    }
    /// Panics past the words' end: a group pushes one command for each
    /// robot it serves, and the loan has room for that many.
    #[inline]
    fn push(&mut self, c: CommandSample) {
        let n = self.stride / 8;
        let at = self.len * n;
        let src: &[u64] = bytemuck::cast_slice(record(&c, self.stride));
        for (d, w) in self.words[at..at + n].iter_mut().zip(src) {
            d.write(*w);
        }
        self.len += 1;
    }
    fn seal(&mut self, sent_ns: u64, key: Option<&Key>) {
        self.header = sealed(sent_ns, self.stride, self.records(), key);
    }
}

/// The header of `records` (of `stride` bytes each) sent at `sent_ns`,
/// tagged when a key is given.
fn sealed(sent_ns: u64, stride: usize, records: &[u8], key: Option<&Key>) -> CommandHeader {
    let mut h = CommandHeader {
        sent_ns,
        stride: stride as u32,
        count: (records.len() / stride) as u32,
        mac: [0; 2],
    };
    if let Some(k) = key {
        k.seal(&mut h, records);
    }
    h
}

/// Panics unless `stride` is a record's length.
fn check_stride(stride: usize) {
    assert!(
        shared_types::RECORD_LENGTHS.contains(&stride),
        "a record length, not {stride}"
    );
}

/// Loans `count` records of `stride` bytes from `publisher`, has `write`
/// fill them, and gives the loan back initialized, its header sealed, if
/// every record was written (else None: the loan is dropped unsent, as for
/// a state not answered), with what `write` returned.
pub fn fill_loan<R>(
    publisher: &CommandPublisher,
    count: usize,
    stride: usize,
    write: impl FnOnce(&mut Filling<'_>) -> R,
) -> Result<(Option<CommandLoan>, R), TransportError> {
    let mut loan = publisher
        .loan_slice_uninit(count * stride / 8)
        .map_err(err("loan command"))?;
    let mut fill = Filling::new(loan.payload_mut(), stride);
    let r = write(&mut fill);
    let (full, header) = (fill.is_full(), fill.header());
    if !full {
        return Ok((None, r));
    }
    *loan.user_header_mut() = header;
    // SAFETY: every word of the loan was written (`Filling::is_full`: its
    // count of words written equals their number).
    #[allow(unsafe_code)]
    let loan = unsafe { loan.assume_init() };
    Ok((Some(loan), r))
}

/// A command sample's header and records in a buffer of its own (what a
/// Zenoh robot process sends), filled as a [`Filling`] fills a loan.
#[derive(Debug, Clone)]
pub struct Records {
    header: CommandHeader,
    words: Vec<u64>,
    stride: usize,
}

impl Records {
    /// Empty, for records of `stride` bytes and room for `count`.
    pub fn new(stride: usize, count: usize) -> Self {
        check_stride(stride);
        Records {
            header: CommandHeader::default(),
            words: Vec::with_capacity(count * stride / 8),
            stride,
        }
    }

    /// The header as sealed.
    pub fn header(&self) -> &CommandHeader {
        &self.header
    }

    /// The records pushed.
    pub fn records(&self) -> &[u8] {
        bytemuck::cast_slice(&self.words)
    }

    /// The records pushed, as the words a loan holds.
    pub fn words(&self) -> &[u64] {
        &self.words
    }

    /// The commands pushed, read back from their records (with the
    /// header's send time).
    pub fn commands(&self) -> impl Iterator<Item = CommandSample> + '_ {
        self.records()
            .chunks_exact(self.stride)
            .map(|r| from_record(r, self.header.sent_ns))
    }
}

impl CommandSink for Records {
    fn clear(&mut self) {
        self.words.clear();
    }
    fn push(&mut self, c: CommandSample) {
        self.words
            .extend_from_slice(bytemuck::cast_slice(record(&c, self.stride)));
    }
    fn seal(&mut self, sent_ns: u64, key: Option<&Key>) {
        self.header = sealed(sent_ns, self.stride, self.records(), key);
    }
}

/// The robots of one group with their controllers.
#[derive(Debug)]
pub struct RobotGroup {
    cfg: GroupConfig,
    local: LocalController,
    controllers: Vec<ControllerState>,
    key: Option<Key>,
    slots: Vec<Slot>,
    accepted: Vec<Option<u64>>,
    sent: Vec<(u64, DVec3)>,
    last_sent: Vec<DVec3>,
    scratch: Vec<RobotSample>,
    detected: Detected,
    /// Times each robot's compute in a fresh tick.
    watch: Stopwatch,
}

impl RobotGroup {
    /// A group among the static `obstacles`; commands are signed with `key`
    /// when given.
    pub fn new(cfg: GroupConfig, obstacles: Vec<Obstacle>, key: Option<Key>) -> Self {
        let count = cfg.count as usize;
        // enough history for the oldest state a robot may act on
        let h = if cfg.faults.state_faults() {
            cfg.faults.max_state_age as usize + 1
        } else {
            0
        };
        let slots = (0..h)
            .map(|_| Slot {
                tick: None,
                header: StateHeader::default(),
                robots: Vec::with_capacity(cfg.robots),
            })
            .collect();
        let mut local = LocalController::new(cfg.params, cfg.avoidance, cfg.model, obstacles);
        local.set_goals(cfg.goals.iter().map(|g| DVec3::from_array(*g)).collect());
        local.reserve_ids(cfg.first..cfg.first + cfg.count);
        RobotGroup {
            local,
            controllers: (0..cfg.count)
                .map(|j| ControllerState::new(cfg.seed, cfg.first + j))
                .collect(),
            key,
            slots,
            accepted: vec![None; count],
            sent: vec![(u64::MAX, DVec3::ZERO); count * h],
            last_sent: vec![DVec3::ZERO; count],
            scratch: Vec::with_capacity(if h > 0 { cfg.robots } else { 0 }),
            detected: Detected::default(),
            watch: Stopwatch::new(),
            cfg,
        }
    }

    /// What the group detected so far.
    pub fn detected(&self) -> Detected {
        self.detected
    }

    /// Answers the state sample `header` + `robots` (received `delivery_ns`
    /// after it was written): one command sample per robot served, pushed
    /// to `out` in id order. A robot with no usable state answers with
    /// [`CMD_NO_INPUT`] and u = 0.
    pub fn serve(
        &mut self,
        header: &StateHeader,
        robots: &[RobotSample],
        delivery_ns: u64,
        out: &mut impl CommandSink,
    ) {
        self.serve_in(None, header, robots, delivery_ns, out);
    }

    /// [`RobotGroup::serve`] with the sim's neighbourhood index of this
    /// state sample, when there is one (used only when the robots act on
    /// this sample: without state faults).
    pub fn serve_in(
        &mut self,
        index: Option<&GridView>,
        header: &StateHeader,
        robots: &[RobotSample],
        delivery_ns: u64,
        out: &mut impl CommandSink,
    ) {
        out.clear();
        if self.slots.is_empty() {
            self.serve_fresh(index, header, robots, delivery_ns, out);
        } else {
            self.serve_through_faults(header, robots, delivery_ns, out);
        }
        self.sign(out);
    }

    /// Answers an estimator round ([`shared_types::STATE_ROUND`]: the
    /// tick's positions with the neighbours' newest messages): each robot
    /// steps its estimator only and sends its message in a
    /// [`shared_types::CMD_ROUND`] sample (u = 0). A robot whose state this
    /// tick the fault plan drops or delays hears no round either: it
    /// answers [`CMD_NO_INPUT`] and its message holds.
    pub fn serve_round(
        &mut self,
        header: &StateHeader,
        robots: &[RobotSample],
        delivery_ns: u64,
        out: &mut impl CommandSink,
    ) {
        out.clear();
        // the grid query, not the lists: a round leaves the tick's epochs
        // (given by the sim or checked here) as they were
        self.local.begin_tick(robots);
        let faults = self.cfg.faults;
        for j in 0..self.cfg.count as usize {
            let id = self.cfg.first + j as u32;
            if faults.state_faults() {
                let f = plan(&faults, self.cfg.seed, id, header.tick);
                if f.drop_state || f.delay > 0 {
                    let mut s = to_sample(id, header.seq, &Command::zero(), 0, delivery_ns, header.tick);
                    without_terms(&mut s);
                    s.flags |= CMD_ROUND | CMD_NO_INPUT;
                    out.push(s);
                    continue;
                }
            }
            let t0 = self.now();
            let message = self.local.estimator_round(id, robots, &mut self.controllers[j]);
            let compute_ns = self.now().saturating_sub(t0);
            let c = Command {
                estimator: message,
                ..Command::zero()
            };
            let mut s = to_sample(id, header.seq, &c, compute_ns, delivery_ns, header.tick);
            without_terms(&mut s);
            s.flags |= CMD_ROUND;
            out.push(s);
        }
        self.sign(out);
    }

    /// No state faults: every robot answers this very sample.
    fn serve_fresh(
        &mut self,
        index: Option<&GridView>,
        header: &StateHeader,
        robots: &[RobotSample],
        delivery_ns: u64,
        out: &mut impl CommandSink,
    ) {
        let faults_any = self.cfg.faults.corrupt_commands > 0.0;
        if index.is_none() {
            self.local.begin_tick(robots);
        }
        self.local.begin_listed(robots, index.and_then(GridView::epoch));
        // one counter read a robot: a robot's compute runs from the end of
        // the one before it (its sample built and pushed) to the end of its
        // own law (two reads a robot were 6 % of a 1024-robot process);
        // counts become ns at the rate the clock shows until now (it holds
        // over a tick: no second pass over the samples)
        let timed = self.cfg.time_compute;
        let k = if timed { self.watch.ns_per_count() } else { 0.0 };
        let mut t0 = if timed { self.watch.read() } else { 0 };
        for j in 0..self.cfg.count as usize {
            let id = self.cfg.first + j as u32;
            let c = self
                .local
                .command_in(index, id, robots, header.globals, &mut self.controllers[j]);
            let compute_ns = if timed {
                let t1 = self.watch.read();
                // to the nearest ns (round() is a call into libm)
                let ns = (t1.saturating_sub(t0) as f64 * k + 0.5) as u64;
                t0 = t1;
                ns
            } else {
                0
            };
            self.last_sent[j] = c.u;
            let mut s = self.sample(id, header.seq, &c, compute_ns, delivery_ns, header.tick);
            if faults_any {
                corrupt(plan(&self.cfg.faults, self.cfg.seed, id, header.tick), &mut s);
            }
            out.push(s);
        }
    }

    /// State faults on: each robot acts on the youngest state its fault
    /// plan let through (predicted forward by its age when compensating),
    /// or answers "no input" when it has none young enough.
    fn serve_through_faults(
        &mut self,
        header: &StateHeader,
        robots: &[RobotSample],
        delivery_ns: u64,
        out: &mut impl CommandSink,
    ) {
        let h = self.slots.len() as u64;
        let k = header.tick;
        let slot = &mut self.slots[(k % h) as usize];
        slot.tick = Some(k);
        slot.header = *header;
        slot.robots.clear();
        slot.robots.extend_from_slice(robots);
        let faults = self.cfg.faults;
        // what the local's neighbourhood was last built from: (tick, predicted)
        let mut begun: Option<(u64, bool)> = None;
        for j in 0..self.cfg.count as usize {
            let id = self.cfg.first + j as u32;
            let f = plan(&faults, self.cfg.seed, id, k);
            let Some(s) = self.accept(j, f, k) else {
                self.detected.stale += 1;
                // the tick of the stale state it has, if any
                let stale = self.accepted[j].unwrap_or(k);
                let mut sample = self.sample(id, header.seq, &Command::zero(), 0, delivery_ns, stale);
                sample.flags |= CMD_NO_INPUT;
                corrupt(f, &mut sample);
                out.push(sample);
                continue;
            };
            let predict = k > s && faults.delay_compensation;
            let t0 = self.now();
            let c = self.command_from(j, id, s, k, predict, &mut begun);
            let compute_ns = self.now().saturating_sub(t0);
            self.sent[j * h as usize + (k % h) as usize] = (k, c.u);
            self.last_sent[j] = c.u;
            let mut sample = self.sample(id, header.seq, &c, compute_ns, delivery_ns, s);
            if predict {
                sample.flags |= CMD_PREDICTED;
            }
            corrupt(f, &mut sample);
            out.push(sample);
        }
    }

    /// The state robot `j` acts on at tick `k`: the one its fault plan `f`
    /// delivers now if it is new (duplicates and out-of-order samples are
    /// counted and ignored), else the last one it accepted — if that is
    /// not older than `max_state_age`.
    fn accept(&mut self, j: usize, f: TickFaults, k: u64) -> Option<u64> {
        let h = self.slots.len() as u64;
        if !f.drop_state {
            // before tick D the oldest sample there is, tick 0's, aged k
            let cand = k.saturating_sub(u64::from(f.delay));
            if self.slots[(cand % h) as usize].tick == Some(cand) && !(cand == 0 && self.accepted[j] == Some(0)) {
                match classify(self.accepted[j], cand) {
                    Arrival::Fresh => self.accepted[j] = Some(cand),
                    Arrival::Duplicate => self.detected.duplicates += 1,
                    Arrival::OutOfOrder => self.detected.out_of_order += 1,
                }
            }
        }
        let max_age = u64::from(self.cfg.faults.max_state_age);
        self.accepted[j].filter(|&s| k.saturating_sub(s) <= max_age)
    }

    /// Robot `j`'s command at tick `k` from the state of tick `s`: as it is,
    /// or (`predict`) with the others moved at constant velocity over its
    /// age and this robot integrated with the model and its own commands
    /// since. `begun` remembers which state the neighbourhoods were last
    /// built from.
    fn command_from(
        &mut self,
        j: usize,
        id: u32,
        s: u64,
        k: u64,
        predict: bool,
        begun: &mut Option<(u64, bool)>,
    ) -> Command {
        let h = self.slots.len() as u64;
        let si = (s % h) as usize;
        if !predict {
            let slot = &self.slots[si];
            if *begun != Some((s, false)) {
                self.local.begin_tick(&slot.robots);
                *begun = Some((s, false));
            }
            return self
                .local
                .command(id, &slot.robots, slot.header.globals, &mut self.controllers[j]);
        }
        if *begun != Some((s, true)) {
            // the others at constant velocity over the sample's age
            let tau = k.saturating_sub(s) as f64 * self.cfg.dt;
            self.scratch.clear();
            self.scratch.extend(self.slots[si].robots.iter().map(|r| {
                let mut r = *r;
                for a in 0..3 {
                    r.position[a] += r.velocity[a] * tau;
                }
                r
            }));
            self.local.begin_tick(&self.scratch);
            *begun = Some((s, true));
        }
        // this robot with the model and its own commands since
        let own = self.predict_own(j, id, si, s, k);
        let saved = self.scratch[id as usize];
        self.scratch[id as usize].position = own.x.to_array();
        self.scratch[id as usize].velocity = own.v.to_array();
        let globals = self.slots[si].header.globals;
        let c = self.local.command(id, &self.scratch, globals, &mut self.controllers[j]);
        self.scratch[id as usize] = saved;
        self.detected.predicted += 1;
        c
    }

    /// The command sample of robot `id`'s command `c`, with the law's terms
    /// when the group sends them.
    fn sample(
        &self,
        id: u32,
        seq: u64,
        c: &Command,
        compute_ns: u64,
        delivery_ns: u64,
        state_tick: u64,
    ) -> CommandSample {
        let mut s = to_sample(id, seq, c, compute_ns, delivery_ns, state_tick);
        if !self.cfg.terms {
            without_terms(&mut s);
        }
        s
    }

    fn now(&self) -> u64 {
        if self.cfg.time_compute {
            monotonic_ns()
        } else {
            0
        }
    }

    /// Robot `id`'s state at tick `k` from the sample of tick `s` (slot
    /// `si`), integrating the commands it sent at ticks s..k as the physics
    /// does (a tick it sent nothing holds the command before).
    fn predict_own(&self, j: usize, id: u32, si: usize, s: u64, k: u64) -> State {
        let h = self.slots.len();
        let r = &self.slots[si].robots[id as usize];
        let mut st = State {
            x: DVec3::from_array(r.position),
            v: DVec3::from_array(r.velocity),
        };
        // the command in force before tick s: the newest one sent before it
        // that is still in the ring
        let mut u = self.last_sent[j];
        for back in 1..=(h as u64).min(s) {
            let t = s - back;
            let e = self.sent[j * h + (t % h as u64) as usize];
            if e.0 == t {
                u = e.1;
                break;
            }
        }
        for t in s..k {
            let e = self.sent[j * h + (t % h as u64) as usize];
            if e.0 == t {
                u = e.1;
            }
            st = step_zoh(&self.cfg.model, st, u, self.cfg.dt, self.cfg.substeps);
        }
        st
    }

    /// Stamps the tick's send time and tags the commands (one tag for the
    /// sample) when the group has a key.
    fn sign(&self, out: &mut impl CommandSink) {
        out.seal(self.now(), self.key.as_ref());
    }

    /// The length of this group's command records
    /// ([`GroupConfig::stride`]).
    pub fn stride(&self) -> usize {
        self.cfg.stride()
    }
}

/// Corrupts a command's input when its tick's plan says so.
fn corrupt(f: TickFaults, s: &mut CommandSample) {
    if let Some(c) = f.corrupt {
        c.apply(&mut s.u);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gyroswarm_law::dynamics::Dynamics;
    use shared_types::{RobotStatus, SwarmGlobals};

    fn config(faults: FaultRates) -> GroupConfig {
        GroupConfig {
            first: 0,
            count: 1,
            robots: 1,
            seed: 3,
            params: LawParams {
                mass: 1.0,
                ..LawParams::default()
            },
            avoidance: Avoidance::Gyroscopic,
            model: DynamicsModel::Kristiansen {
                mass: 1.0,
                orbit_radius: 6.778e6,
            },
            dt: 0.01,
            substeps: 1,
            faults,
            time_compute: false,
            terms: true,
            goals: Vec::new(),
        }
    }

    /// One robot under the plant of its own model; the states it goes
    /// through and the group's counters.
    fn fly(faults: FaultRates, ticks: u64) -> (Vec<State>, Detected, u64) {
        let cfg = config(faults);
        let model = cfg.model;
        let mut g = RobotGroup::new(cfg, Vec::new(), None);
        let mut s = State {
            x: DVec3::new(1.0, -2.0, 0.5),
            v: DVec3::new(0.1, 0.05, -0.1),
        };
        let mut out = Vec::new();
        let mut states = Vec::new();
        let mut silent = 0;
        for k in 0..ticks {
            let h = StateHeader {
                seq: k + 1,
                tick: k,
                sim_time: k as f64 * 0.01,
                write_ns: 0,
                globals: SwarmGlobals::default(),
                robots: 1,
                flags: 0,
            };
            let robots = [RobotSample {
                position: s.x.to_array(),
                velocity: s.v.to_array(),
                fiedler: 0.0,
                id: 0,
                status: RobotStatus::Active.code(),
                estimator: Default::default(),
            }];
            g.serve(&h, &robots, 0, &mut out);
            assert_eq!(out.len(), 1);
            let u = if out[0].flags & CMD_NO_INPUT != 0 {
                silent += 1;
                model.gravity(s.x)
            } else {
                DVec3::from_array(out[0].u)
            };
            s = step_zoh(&model, s, u, 0.01, 1);
            states.push(s);
        }
        (states, g.detected(), silent)
    }

    fn bits(v: &[State]) -> Vec<[u64; 6]> {
        v.iter()
            .map(|s| {
                let (x, v) = (s.x.to_array(), s.v.to_array());
                [x[0], x[1], x[2], v[0], v[1], v[2]].map(f64::to_bits)
            })
            .collect()
    }

    /// Tick `k`'s state of one robot drifting along x.
    fn drifting(k: u64) -> (StateHeader, [RobotSample; 1]) {
        let h = StateHeader {
            seq: k + 1,
            tick: k,
            ..StateHeader::default()
        };
        let robots = [RobotSample {
            position: [1.0 + 0.01 * k as f64, -2.0, 0.5],
            velocity: [0.1, 0.05, -0.1],
            fiedler: 0.0,
            id: 0,
            status: RobotStatus::Active.code(),
            estimator: Default::default(),
        }];
        (h, robots)
    }

    /// Commands written in place into an uninitialized loan are the records
    /// a [`Records`] buffer holds, tagged alike, faults or not, with the
    /// terms and without; read back they are the commands a `Vec` takes
    /// (less what the record does not hold). A Filling is full only once
    /// every word is written.
    #[test]
    fn commands_filled_in_place_are_the_ones_pushed() {
        let key = Key::from_hex(&"ab".repeat(32)).unwrap();
        for faults in [
            FaultRates::default(),
            FaultRates {
                delay_state: 3,
                drop_state: 0.3,
                corrupt_commands: 0.2,
                ..FaultRates::default()
            },
        ] {
            for terms in [true, false] {
                let cfg = GroupConfig {
                    terms,
                    ..config(faults)
                };
                let mut by_vec = RobotGroup::new(cfg.clone(), Vec::new(), None);
                let mut by_records = RobotGroup::new(cfg.clone(), Vec::new(), Some(key.clone()));
                let mut in_place = RobotGroup::new(cfg, Vec::new(), Some(key.clone()));
                let stride = in_place.stride();
                assert_eq!(
                    stride,
                    if terms {
                        shared_types::RECORD_FULL
                    } else {
                        shared_types::RECORD_CORE
                    }
                );
                let mut v = Vec::new();
                let mut r = Records::new(stride, 1);
                let mut words = vec![MaybeUninit::<u64>::uninit(); stride / 8];
                for k in 0..100u64 {
                    let (h, robots) = drifting(k);
                    by_vec.serve(&h, &robots, 7, &mut v);
                    by_records.serve(&h, &robots, 7, &mut r);
                    let mut fill = Filling::new(&mut words, stride);
                    assert!(!fill.is_full());
                    in_place.serve(&h, &robots, 7, &mut fill);
                    assert!(fill.is_full());
                    assert_eq!(fill.records(), r.records(), "tick {k}");
                    assert_eq!(fill.records().len(), stride);
                    let header = fill.header();
                    fill.clear();
                    assert!(fill.records().is_empty() && !fill.is_full());
                    assert_eq!(header, *r.header(), "tick {k}");
                    assert_eq!((header.count, header.stride as usize), (1, stride));
                    assert!(key.verifies(&header, r.records()), "tick {k}: tagged");
                    let back: Vec<CommandSample> = r.commands().collect();
                    assert_eq!(
                        bytemuck::cast_slice::<_, u8>(&back),
                        bytemuck::cast_slice::<_, u8>(&v[..]),
                        "tick {k}"
                    );
                }
            }
        }
    }

    /// Without the terms a command carries the same input, δ, u^o, flags
    /// and timing, and zeros where the terms were; faults or not.
    #[test]
    fn commands_without_the_terms_carry_the_rest_unchanged() {
        use shared_types::CMD_TERMS;
        let (mut moved, mut silent) = (0, 0);
        for faults in [
            FaultRates::default(),
            FaultRates {
                delay_state: 3,
                drop_state: 0.3,
                ..FaultRates::default()
            },
            // mostly no state young enough: "no input" answers
            FaultRates {
                drop_state: 0.9,
                max_state_age: 1,
                ..FaultRates::default()
            },
        ] {
            let mut full = RobotGroup::new(config(faults), Vec::new(), None);
            let mut short = RobotGroup::new(
                GroupConfig {
                    terms: false,
                    ..config(faults)
                },
                Vec::new(),
                None,
            );
            let (mut a, mut b) = (Vec::new(), Vec::new());
            for k in 0..200u64 {
                let (h, robots) = drifting(k);
                full.serve(&h, &robots, 7, &mut a);
                short.serve(&h, &robots, 7, &mut b);
                let (x, y) = (a[0], b[0]);
                assert_eq!(x.flags & !CMD_TERMS, y.flags);
                assert_ne!(x.flags & CMD_TERMS, 0);
                let bits = |v: [f64; 3]| v.map(f64::to_bits);
                assert_eq!(bits(x.u), bits(y.u));
                assert_eq!(bits(x.uo), bits(y.uo));
                assert_eq!(x.delta.to_bits(), y.delta.to_bits());
                assert_eq!(
                    (x.seq, x.robot, x.state_tick, x.delivery_ns, x.estimator),
                    (y.seq, y.robot, y.state_tick, y.delivery_ns, y.estimator)
                );
                assert_eq!(
                    (y.ud, y.ua, y.b, y.gravity, y.active, y.gyro_case),
                    ([0.0; 3], [0.0; 3], [0.0; 3], [0.0; 3], 0, 0)
                );
                moved += usize::from(x.ud != [0.0; 3] && x.gravity != [0.0; 3]);
                silent += usize::from(y.flags & CMD_NO_INPUT != 0);
            }
        }
        assert!(moved > 300, "the full commands have terms: {moved}");
        assert!(silent > 100, "\"no input\" answers compared too: {silent}");
    }

    #[test]
    fn compensation_undoes_a_delay_exactly_when_the_model_is_the_plant() {
        let clean = fly(FaultRates::default(), 800).0;
        let delayed = |comp| {
            fly(
                FaultRates {
                    delay_state: 7,
                    drop_state: 0.3,
                    delay_compensation: comp,
                    ..FaultRates::default()
                },
                800,
            )
        };
        let (on, det_on, silent_on) = delayed(true);
        let (off, _, _) = delayed(false);
        assert_eq!(silent_on, 0);
        assert!(det_on.predicted > 700, "{det_on:?}");
        assert_eq!(
            bits(&on),
            bits(&clean),
            "own state predicted with the plant's model and inputs"
        );
        assert_ne!(bits(&off), bits(&clean), "uncompensated, the delay changes the flight");
        let gap = off
            .iter()
            .zip(&clean)
            .map(|(a, b)| a.x.distance(b.x))
            .fold(0.0, f64::max);
        assert!(gap > 1e-6, "{gap}");
    }

    #[test]
    fn random_delays_arrive_out_of_order_and_the_newest_is_kept() {
        let (_, det, silent) = fly(
            FaultRates {
                delay_state: 6,
                delay_random: true,
                ..FaultRates::default()
            },
            2000,
        );
        assert_eq!(silent, 0);
        assert!(det.out_of_order > 100, "{det:?}");
        assert!(det.duplicates > 100, "{det:?}");
    }

    #[test]
    fn a_robot_without_a_recent_state_proposes_nothing() {
        // every sample lost: nothing to act on, ever
        let (_, det, silent) = fly(
            FaultRates {
                drop_state: 1.0,
                ..FaultRates::default()
            },
            300,
        );
        assert_eq!(silent, 300);
        assert_eq!(det.stale, 300);
        // half lost, and an age limit of 2 ticks: some ticks are too old
        let (_, det, silent) = fly(
            FaultRates {
                drop_state: 0.5,
                max_state_age: 2,
                ..FaultRates::default()
            },
            4000,
        );
        // P(3 drops in a row) = 1/8
        let ratio = silent as f64 / 4000.0;
        assert!((ratio - 0.125).abs() < 0.03, "{ratio}");
        assert_eq!(det.stale, silent);
    }
}
