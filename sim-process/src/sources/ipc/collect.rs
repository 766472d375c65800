//! Collecting one tick's commands against its deadline: the rules every
//! multi-process transport shares (the sim's iceoryx2 source here, and the
//! latency harness's Unix-socket baseline), so that they count alike.
//!
//! - **On time**: a command is on time when its robot process *sent* it
//!   within the deadline (`CommandSample::sent_ns`, CLOCK_MONOTONIC), however
//!   late the sim gets to read it (docs/model.md#deadlines).
//! - **First answer wins**: a robot's first on-time answer to this tick's
//!   sequence number is taken, later ones are ignored.
//! - **Flood bound**: after the deadline, at most P + 1 more samples are read
//!   in all (P robot processes) — counting every sample read, authentic,
//!   stale or forged — so no flood can hold the tick.

use crate::observe::latency::Histograms;
use gyroswarm_law::Command;
use robot_process::controller::codec::from_sample_into;
use robot_process::transport::monotonic_ns;
use shared_types::{CommandSample, CMD_NO_INPUT};
use std::time::{Duration, Instant};

/// Where between the state's publication and the deadline the sim looks
/// at the answers that are in even if the last one has not come.
pub const CHECKPOINT: f64 = 0.75;

/// What became of a command offered to [`Collect::offer`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offer {
    /// Taken: the robot's first on-time answer to this tick.
    Taken,
    /// Not taken: sent after the deadline, answering another tick, or for
    /// a robot the caller refused.
    Late,
    /// The robot had already answered this tick.
    Again,
}

/// When a state went out: the times [`Collect::begin`] takes.
#[derive(Debug, Clone, Copy)]
pub struct Published {
    /// CLOCK_MONOTONIC just before the state was written into the
    /// transport (the sample's `write_ns`), ns.
    pub write_ns: u64,
    /// CLOCK_MONOTONIC once its bytes were in the transport's form (copied
    /// into the loaned sample; serialized), before they were sent, ns.
    pub written_ns: u64,
    /// When it was published (sent, before the wake-up).
    pub at: Instant,
    /// The same, CLOCK_MONOTONIC, ns.
    pub at_ns: u64,
}

impl Published {
    /// All at `ns` / `at`: a state whose write took no time.
    pub fn at(at: Instant, ns: u64) -> Self {
        Published {
            write_ns: ns,
            written_ns: ns,
            at,
            at_ns: ns,
        }
    }
}

/// One tick's collection (buffers kept between ticks: no allocation once
/// built).
#[derive(Debug, Clone)]
pub struct Collect {
    answered: Vec<bool>,
    answers: usize,
    seq: u64,
    realtime: bool,
    write_ns: u64,
    /// The state's write into the transport's form, ns.
    written_for_ns: u64,
    last_in_ns: u64,
    /// A command of the sample being read was taken.
    taken_in_sample: bool,
    deadline: Instant,
    checkpoint: Instant,
    deadline_ns: u64,
    after_deadline: usize,
    flood_budget: usize,
    delivery_max_ns: u64,
    /// The least state hand-off of the answers taken with a histogram.
    handoff_min_ns: u64,
    /// The compute and delivery (ns) of the answers taken with a
    /// histogram this tick, for [`Collect::record_tick`] (at most one a
    /// robot: no allocation once built).
    timed: Vec<(u64, u64)>,
}

impl Collect {
    /// For `robots` robots whose answers come in at most `processes`
    /// authentic samples an exchange (the flood budget: robot processes ×
    /// exchanges a tick).
    pub fn new(robots: usize, processes: usize) -> Self {
        Collect {
            answered: vec![false; robots],
            answers: 0,
            seq: 0,
            realtime: false,
            write_ns: 0,
            written_for_ns: 0,
            last_in_ns: 0,
            taken_in_sample: false,
            deadline: Instant::now(),
            checkpoint: Instant::now(),
            deadline_ns: 0,
            after_deadline: 0,
            flood_budget: processes,
            delivery_max_ns: 0,
            handoff_min_ns: u64::MAX,
            timed: Vec::with_capacity(robots),
        }
    }

    /// Starts the tick whose state (sequence number `seq`) went out as
    /// `p` says, with `deadline` after its publication (enforced only when
    /// `realtime`).
    pub fn begin(&mut self, seq: u64, realtime: bool, p: &Published, deadline: Duration) {
        self.answered.fill(false);
        self.answers = 0;
        self.seq = seq;
        self.realtime = realtime;
        self.write_ns = p.write_ns;
        self.written_for_ns = p.written_ns.saturating_sub(p.write_ns);
        self.last_in_ns = p.write_ns;
        self.taken_in_sample = false;
        self.deadline = p.at + deadline;
        self.checkpoint = p.at + deadline.mul_f64(CHECKPOINT);
        self.deadline_ns = p.at_ns + deadline.as_nanos() as u64;
        self.after_deadline = 0;
        self.delivery_max_ns = 0;
        self.handoff_min_ns = u64::MAX;
        self.timed.clear();
    }

    /// When the tick's deadline falls.
    pub fn deadline(&self) -> Instant {
        self.deadline
    }

    /// Until when a sim still waiting for answers may sleep, at `now`: the
    /// checkpoint, then the deadline. The sim is woken by the last answer
    /// it expects; when one does not come (a stalled process), it still
    /// reads what is in at the checkpoint instead of everything at the
    /// deadline, where a flood's samples, which iceoryx2 may hand out
    /// first, would take the budget the answers need (docs/model.md#wake-ups).
    pub fn sleep_until(&self, now: Instant) -> Instant {
        if now < self.checkpoint {
            self.checkpoint
        } else {
            self.deadline
        }
    }

    /// Whether a sample sent at `sent_ns` (0: unknown, then judged by when
    /// it is read) missed the deadline. Never in lockstep.
    pub fn sent_late(&self, sent_ns: u64) -> bool {
        self.realtime
            && match sent_ns {
                0 => Instant::now() > self.deadline,
                t => t > self.deadline_ns,
            }
    }

    /// Offers command `c`, sent late if `sent_late`, refused if `refuse`
    /// (its robot is lost): a taken command goes into `out`/`got` (unless it
    /// says "no input"), and, if `timed` (an estimator round's answers are
    /// not the tick's), its compute and delivery times go into the
    /// histograms at [`Collect::record_tick`]: after the tick's last
    /// answer, so that the round trip does not hold three histogram
    /// records a command (until 2026-12-22 it did; docs/performance.md, "One hash
    /// for a short sample, and the histograms after the round trip").
    pub fn offer(
        &mut self,
        c: &CommandSample,
        sent_late: bool,
        refuse: bool,
        out: &mut [Command],
        got: &mut [bool],
        timed: bool,
    ) -> Offer {
        let i = c.robot as usize;
        if c.seq != self.seq || i >= self.answered.len() || refuse || sent_late {
            return Offer::Late;
        }
        if self.answered[i] {
            return Offer::Again;
        }
        self.answered[i] = true;
        self.answers += 1;
        self.taken_in_sample = true;
        if c.flags & CMD_NO_INPUT == 0 {
            from_sample_into(c, &mut out[i]);
            got[i] = true;
        }
        if timed {
            self.timed.push((c.compute_ns, c.delivery_ns));
            let handoff = c.delivery_ns.saturating_sub(self.written_for_ns).max(1);
            self.handoff_min_ns = self.handoff_min_ns.min(handoff);
        }
        self.delivery_max_ns = self.delivery_max_ns.max(c.delivery_ns);
        Offer::Taken
    }

    /// Ends the sample whose commands were offered: if one was taken, the
    /// tick's last answer came in now (one clock read a sample, not one a
    /// command; the round trip ends after the sample's last command rather
    /// than at the last one taken: the rest of the sample's commands
    /// later). Call it after each sample's offers; a sample not ended
    /// ends when the round trip is read.
    pub fn end_sample(&mut self) {
        if self.taken_in_sample {
            self.last_in_ns = monotonic_ns();
            self.taken_in_sample = false;
        }
    }

    /// Counts one sample read, whatever became of it; true when the tick
    /// must stop reading (past the deadline and the flood budget spent).
    pub fn flooded(&mut self) -> bool {
        if !self.realtime || Instant::now() < self.deadline {
            return false;
        }
        self.after_deadline += 1;
        self.after_deadline > self.flood_budget
    }

    /// Robots that answered this tick.
    pub fn answers(&self) -> usize {
        self.answers
    }

    /// The longest state delivery of the answers taken this tick, ns.
    pub fn delivery_max_ns(&self) -> u64 {
        self.delivery_max_ns
    }

    /// The state hand-off of the first robot process to have the state
    /// this tick (the least among the answers offered with a histogram):
    /// the transport's own, before any process waits behind another's
    /// work for a CPU. None when none was.
    pub fn handoff_first_ns(&self) -> Option<u64> {
        (self.handoff_min_ns != u64::MAX).then_some(self.handoff_min_ns)
    }

    /// Records the tick into `hist`: the compute, delivery and hand-off of
    /// each answer taken with `timed` (once: they are then gone), its
    /// state's write and its first hand-off (if any answer was taken).
    /// Call it once a tick, after the exchange that carries the tick's
    /// commands and before the next [`Collect::begin`] (which clears them).
    pub fn record_tick(&mut self, hist: &mut Histograms) {
        // the answers of one sample (one process's robots) share their
        // delivery: each run of equal deliveries is recorded as one value
        // with its count, the same histogram as one record an answer
        for run in self.timed.chunk_by(|a, b| a.1 == b.1) {
            for &(compute_ns, _) in run {
                // 0: no law ran (a "no input" answer, a baseline's zero
                // command), so there is no compute to count
                if compute_ns > 0 {
                    let _ = hist.robot_compute.record(compute_ns);
                }
            }
            let (delivery_ns, n) = (run[0].1, run.len() as u64);
            let _ = hist.state_delivery.record_n(delivery_ns.max(1), n);
            let handoff = delivery_ns.saturating_sub(self.written_for_ns).max(1);
            let _ = hist.state_handoff.record_n(handoff, n);
        }
        self.timed.clear();
        let _ = hist.state_write.record(self.written_for_ns.max(1));
        if let Some(first) = self.handoff_first_ns() {
            let _ = hist.state_handoff_first.record(first);
        }
    }

    /// Which robots answered this tick.
    pub fn answered(&self) -> &[bool] {
        &self.answered
    }

    /// The tick's round trip, ns: from the state's write to the last answer
    /// taken, or to now when fewer than `expected` answered (a tick with
    /// misses lasted until the deadline).
    pub fn round_trip_ns(&self, expected: usize) -> u64 {
        // a sample whose answer was taken but not ended (no end_sample)
        // ends now: later than it came in, never before
        let end = if self.answers < expected || self.taken_in_sample {
            monotonic_ns()
        } else {
            self.last_in_ns
        };
        end.saturating_sub(self.write_ns).max(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(robot: u32, seq: u64, sent_ns: u64) -> CommandSample {
        let mut c = robot_process::controller::codec::to_sample(robot, seq, &Command::zero(), 0, 0, 0);
        c.sent_ns = sent_ns;
        c
    }

    #[test]
    fn first_on_time_answer_of_this_tick_is_taken() {
        let mut c = Collect::new(3, 3);
        let mut out = [Command::zero(); 3];
        let mut got = [false; 3];
        let mut h = Histograms::default();
        let now = Instant::now();
        c.begin(
            7,
            true,
            &Published {
                write_ns: 100,
                written_ns: 100,
                at: now,
                at_ns: 1_000,
            },
            Duration::from_millis(10),
        );
        // 1_000 + 10 ms = 10_001_000 ns is the deadline
        assert_eq!(
            c.offer(&cmd(0, 7, 10_001_000), false, false, &mut out, &mut got, true),
            Offer::Taken
        );
        assert_eq!(
            c.offer(&cmd(0, 7, 5_000), false, false, &mut out, &mut got, true),
            Offer::Again
        );
        assert_eq!(
            c.offer(&cmd(1, 6, 5_000), false, false, &mut out, &mut got, true),
            Offer::Late
        );
        assert!(c.sent_late(10_001_001));
        assert!(!c.sent_late(10_001_000));
        assert_eq!(
            c.offer(&cmd(2, 7, 5_000), false, true, &mut out, &mut got, true),
            Offer::Late
        );
        assert_eq!(c.answers(), 1);
        assert_eq!(c.answered(), &[true, false, false]);
        assert_eq!(got, [true, false, false]);
        // only the answer taken is recorded
        c.record_tick(&mut h);
        assert_eq!(h.state_delivery.len(), 1);
    }

    /// A state written from 1 000 to 1 400 ns and published at 1 500.
    fn written_in_400_ns() -> Published {
        Published {
            write_ns: 1_000,
            written_ns: 1_400,
            at: Instant::now(),
            at_ns: 1_500,
        }
    }

    /// A command's hand-off is its delivery less the tick's write, and the
    /// tick's first is the least of those taken with a histogram; a new
    /// tick starts without one.
    #[test]
    fn the_handoff_is_the_delivery_less_the_write() {
        let mut c = Collect::new(3, 3);
        let (mut out, mut got, mut h) = ([Command::zero(); 3], [false; 3], Histograms::default());
        let p = written_in_400_ns();
        c.begin(2, false, &p, Duration::from_millis(10));
        assert_eq!(c.handoff_first_ns(), None);
        for (robot, delivery) in [(0, 900), (1, 700), (2, 300)] {
            let mut s = cmd(robot, 2, 0);
            s.delivery_ns = delivery;
            // robot 2's without a histogram (an estimator round's answer)
            assert_eq!(c.offer(&s, false, false, &mut out, &mut got, robot != 2), Offer::Taken);
        }
        assert_eq!(h.state_delivery.len(), 0, "recorded after the tick's last answer");
        assert_eq!(c.handoff_first_ns(), Some(300));
        c.record_tick(&mut h);
        assert_eq!(h.state_delivery.len(), 2);
        assert_eq!((h.state_handoff.min(), h.state_handoff.max()), (300, 500));
        assert_eq!(h.state_write.len(), 1);
        assert_eq!((h.state_write.min(), h.state_handoff_first.min()), (400, 300));
        c.record_tick(&mut h);
        assert_eq!(h.state_delivery.len(), 2, "an answer is recorded once");
        assert_eq!(h.state_write.len(), 2);
        c.begin(3, false, &p, Duration::from_millis(10));
        assert_eq!(c.handoff_first_ns(), None);
        // a tick begun before the last was recorded does not record its answers
        assert_eq!(
            c.offer(&cmd(0, 3, 0), false, false, &mut out, &mut got, true),
            Offer::Taken
        );
        c.begin(4, false, &p, Duration::from_millis(10));
        c.record_tick(&mut h);
        assert_eq!(h.state_delivery.len(), 2);
    }

    /// The answers of a tick are recorded as one record each would record
    /// them, runs of equal deliveries (one process's robots) included.
    #[test]
    fn runs_of_one_delivery_record_what_one_record_an_answer_does() {
        let deliveries = [900, 900, 900, 700, 700, 900, 300, 300, 300, 300];
        let n = deliveries.len();
        let mut c = Collect::new(n, n);
        let (mut out, mut got, mut h) = (vec![Command::zero(); n], vec![false; n], Histograms::default());
        let p = written_in_400_ns();
        c.begin(5, false, &p, Duration::from_millis(10));
        let mut one_by_one = Histograms::default();
        for (robot, &delivery) in deliveries.iter().enumerate() {
            let mut s = cmd(robot as u32, 5, 0);
            s.delivery_ns = delivery;
            s.compute_ns = 100 + robot as u64;
            assert_eq!(c.offer(&s, false, false, &mut out, &mut got, true), Offer::Taken);
            one_by_one.robot_compute.record(s.compute_ns).unwrap();
            one_by_one.state_delivery.record(delivery).unwrap();
            one_by_one
                .state_handoff
                .record(delivery.saturating_sub(400).max(1))
                .unwrap();
        }
        c.record_tick(&mut h);
        for (a, b, what) in [
            (&h.robot_compute, &one_by_one.robot_compute, "compute"),
            (&h.state_delivery, &one_by_one.state_delivery, "delivery"),
            (&h.state_handoff, &one_by_one.state_handoff, "hand-off"),
        ] {
            assert_eq!(a.len(), n as u64, "{what}");
            assert_eq!(a, b, "{what}");
            assert_eq!(
                a.iter_recorded()
                    .map(|v| (v.value_iterated_to(), v.count_at_value()))
                    .collect::<Vec<_>>(),
                b.iter_recorded()
                    .map(|v| (v.value_iterated_to(), v.count_at_value()))
                    .collect::<Vec<_>>(),
                "{what}"
            );
        }
        assert_eq!((h.state_delivery.count_at(900), h.state_handoff.count_at(500)), (4, 4));
    }

    /// A command's compute is counted only when a law ran for it: one
    /// that says 0 (a "no input" answer, a baseline's zero command) is
    /// taken with its delivery but adds no compute.
    #[test]
    fn an_untimed_command_adds_no_compute() {
        let mut c = Collect::new(2, 2);
        let (mut out, mut got, mut h) = ([Command::zero(); 2], [false; 2], Histograms::default());
        let p = written_in_400_ns();
        c.begin(4, false, &p, Duration::from_millis(10));
        for (robot, compute) in [(0, 0), (1, 750)] {
            let mut s = cmd(robot, 4, 0);
            s.compute_ns = compute;
            s.delivery_ns = 800;
            assert_eq!(c.offer(&s, false, false, &mut out, &mut got, true), Offer::Taken);
        }
        c.record_tick(&mut h);
        assert_eq!(h.state_delivery.len(), 2);
        assert_eq!(h.robot_compute.len(), 1);
        assert_eq!((h.robot_compute.min(), h.robot_compute.max()), (750, 750));
    }

    /// The round trip ends when the sample of the last answer taken has
    /// been read (one clock read a sample); a sample with nothing taken
    /// does not move it.
    #[test]
    fn the_round_trip_ends_with_the_last_sample_taken() {
        let mut c = Collect::new(2, 1);
        let (mut out, mut got) = ([Command::zero(); 2], [false; 2]);
        let t0 = monotonic_ns();
        c.begin(3, false, &Published::at(Instant::now(), t0), Duration::from_millis(10));
        assert_eq!(
            c.offer(&cmd(0, 3, 0), false, false, &mut out, &mut got, true),
            Offer::Taken
        );
        std::thread::sleep(Duration::from_millis(2));
        c.end_sample();
        let rt = c.round_trip_ns(1);
        assert!(rt >= 2_000_000 && rt <= monotonic_ns() - t0, "{rt} ns");
        std::thread::sleep(Duration::from_millis(2));
        assert_eq!(
            c.offer(&cmd(0, 3, 0), false, false, &mut out, &mut got, true),
            Offer::Again
        );
        c.end_sample();
        assert_eq!(c.round_trip_ns(1), rt, "nothing taken: the round trip stays");
        // a sample not ended ends when the round trip is read
        let t0 = monotonic_ns();
        c.begin(4, false, &Published::at(Instant::now(), t0), Duration::from_millis(10));
        assert_eq!(
            c.offer(&cmd(1, 4, 0), false, false, &mut out, &mut got, true),
            Offer::Taken
        );
        std::thread::sleep(Duration::from_millis(2));
        assert!(c.round_trip_ns(1) >= 2_000_000);
    }

    #[test]
    fn the_sim_sleeps_to_the_checkpoint_then_to_the_deadline() {
        let mut c = Collect::new(1, 1);
        let t0 = Instant::now();
        c.begin(1, true, &Published::at(t0, 0), Duration::from_millis(4));
        assert_eq!(c.sleep_until(t0), t0 + Duration::from_millis(3));
        assert_eq!(
            c.sleep_until(t0 + Duration::from_millis(3)),
            t0 + Duration::from_millis(4)
        );
        assert_eq!(c.deadline(), t0 + Duration::from_millis(4));
    }

    #[test]
    fn the_flood_budget_counts_every_sample_after_the_deadline() {
        let mut c = Collect::new(4, 2);
        let past = Instant::now() - Duration::from_millis(50);
        c.begin(1, true, &Published::at(past, 0), Duration::from_millis(1));
        assert!(!c.flooded());
        assert!(!c.flooded());
        assert!(
            c.flooded(),
            "the third sample past the deadline of a 2-process run stops the tick"
        );
        // before the deadline, and in lockstep, nothing is bounded
        c.begin(2, true, &Published::at(Instant::now(), 0), Duration::from_secs(60));
        assert!((0..100).all(|_| !c.flooded()));
        c.begin(3, false, &Published::at(past, 0), Duration::from_millis(1));
        assert!((0..100).all(|_| !c.flooded()));
    }
}
