//! Latency histograms (HdrHistogram) of a multi-process run, and what goes
//! into `summary.json`, the printed table, the `.hlog` files and the plot.

use hdrhistogram::Histogram;
use serde::Serialize;

/// One series' percentiles, µs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Percentiles {
    /// Values recorded (round_trip and tick_jitter of a realtime run with
    /// coordinated-omission fill-ins; the other series plain counts).
    pub count: u64,
    /// Median, µs.
    pub p50: f64,
    /// 90th percentile, µs.
    pub p90: f64,
    /// 99th, µs.
    pub p99: f64,
    /// 99.9th, µs.
    pub p999: f64,
    /// 99.99th, µs.
    pub p9999: f64,
    /// Maximum, µs.
    pub max: f64,
}

/// The four series.
#[derive(Debug, Clone)]
pub struct Histograms {
    /// State written → last command in.
    pub round_trip: Histogram<u64>,
    /// State written → robot received.
    pub state_delivery: Histogram<u64>,
    /// The sim's write of a tick's state into the transport's form (the
    /// copy into the loaned sample; the serialization), once a tick.
    pub state_write: Histogram<u64>,
    /// State delivery minus the tick's write: its bytes in the transport's
    /// form → robot received.
    pub state_handoff: Histogram<u64>,
    /// The least state hand-off of a tick (its first robot process to have
    /// the state), once a tick.
    pub state_handoff_first: Histogram<u64>,
    /// The law's compute time in a robot process.
    pub robot_compute: Histogram<u64>,
    /// Tick start − scheduled start (realtime clock).
    pub tick_jitter: Histogram<u64>,
    /// An extra estimator round's state written → its last answer in
    /// (`law.estimator_rounds` > 1; empty otherwise).
    pub estimator_round: Histogram<u64>,
}

#[allow(clippy::expect_used)]
fn hist() -> Histogram<u64> {
    // 1 ns .. 100 s at 3 significant digits: constant, valid bounds.
    Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("valid constant bounds")
}

impl Default for Histograms {
    fn default() -> Self {
        Histograms {
            round_trip: hist(),
            state_delivery: hist(),
            state_write: hist(),
            state_handoff: hist(),
            state_handoff_first: hist(),
            robot_compute: hist(),
            tick_jitter: hist(),
            estimator_round: hist(),
        }
    }
}

/// One tick of a multi-process run, as a recording shows it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TickLatency {
    /// State written to last command taken (or to the deadline, when some
    /// robot missed it), ns.
    pub round_trip_ns: u64,
    /// The longest state delivery among the commands taken, ns.
    pub state_delivery_max_ns: u64,
    /// Robots (not lost) without an on-time command this tick.
    pub missed: u32,
}

/// Percentiles of a histogram, µs.
pub fn percentiles(h: &Histogram<u64>) -> Percentiles {
    let q = |p: f64| h.value_at_quantile(p) as f64 / 1000.0;
    Percentiles {
        count: h.len(),
        p50: q(0.5),
        p90: q(0.9),
        p99: q(0.99),
        p999: q(0.999),
        p9999: q(0.9999),
        max: h.max() as f64 / 1000.0,
    }
}

/// `latency_us` of `summary.json`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LatencyReport {
    /// State written → last command in.
    pub round_trip: Percentiles,
    /// The law in the robot process.
    pub robot_compute: Percentiles,
    /// State written → robot received.
    pub state_delivery: Percentiles,
    /// The sim's write of the state into the transport's form, a tick.
    pub state_write: Percentiles,
    /// State delivery minus the tick's write.
    pub state_handoff: Percentiles,
    /// The least state hand-off of a tick.
    pub state_handoff_first: Percentiles,
    /// Tick start lateness (realtime clock only).
    pub tick_jitter: Percentiles,
    /// An extra estimator round, state written → last answer in
    /// (`law.estimator_rounds` > 1 only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub estimator_round: Option<Percentiles>,
}

/// `deadline` of `summary.json`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DeadlineReport {
    /// Control period, µs.
    pub period_us: f64,
    /// Deadline after the state is published, µs.
    pub deadline_us: f64,
    /// Robot commands that missed it.
    pub missed: u64,
    /// missed / (ticks × robots).
    pub missed_ratio: f64,
    /// Periods skipped because a tick overran (realtime clock).
    pub skipped_periods: u64,
    /// Mean time a tick's pacing spun to the slot's start, µs (wall time;
    /// CPU of the sim's main thread spent waiting; 0 with the lockstep
    /// clock).
    pub pacer_spin_us: f64,
    /// Authentic commands not taken: sent after the deadline, answering
    /// another tick, for a lost robot, or signed by a replaced process.
    pub late_commands: u64,
}

/// What a multi-process run adds to its summary.
#[derive(Debug, Clone)]
pub struct IpcReport {
    /// The clock.
    pub clock: String,
    /// Robot processes.
    pub processes: usize,
    /// Deadline figures.
    pub deadline: DeadlineReport,
    /// The histograms.
    pub histograms: Histograms,
    /// Robots whose process died during the run.
    pub robots_lost: u64,
    /// Robot processes the launcher restarted.
    pub robots_restarted: u64,
    /// Commands rejected because their tag did not verify.
    pub unauthenticated: u64,
    /// Longest start-to-hello of a restarted process, ms.
    pub rejoin_ms_max: Option<f64>,
    /// Command samples whose tags the sim's `tags` helper thread checked
    /// (`None`: the run had no such thread).
    pub tag_samples_helped: Option<u64>,
}

impl IpcReport {
    /// The summary's `latency_us`.
    pub fn latency(&self) -> LatencyReport {
        let h = &self.histograms;
        LatencyReport {
            round_trip: percentiles(&h.round_trip),
            robot_compute: percentiles(&h.robot_compute),
            state_delivery: percentiles(&h.state_delivery),
            state_write: percentiles(&h.state_write),
            state_handoff: percentiles(&h.state_handoff),
            state_handoff_first: percentiles(&h.state_handoff_first),
            tick_jitter: percentiles(&h.tick_jitter),
            estimator_round: (!h.estimator_round.is_empty()).then(|| percentiles(&h.estimator_round)),
        }
    }

    /// The series by name (`estimator_round` only when a run had extra
    /// estimator rounds).
    pub fn series(&self) -> Vec<(&'static str, &Histogram<u64>)> {
        let h = &self.histograms;
        let mut v = vec![
            ("round_trip", &h.round_trip),
            ("state_delivery", &h.state_delivery),
            ("robot_compute", &h.robot_compute),
            ("tick_jitter", &h.tick_jitter),
        ];
        if !h.estimator_round.is_empty() {
            v.push(("estimator_round", &h.estimator_round));
        }
        v
    }

    /// The table printed at the end of a run.
    pub fn table(&self) -> String {
        let mut s = String::from("  latency (µs)        count      p50      p90      p99    p99.9   p99.99      max\n");
        for (name, h) in self.series() {
            let p = percentiles(h);
            s.push_str(&format!(
                "  {name:<16} {:>8} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8.1}\n",
                p.count, p.p50, p.p90, p.p99, p.p999, p.p9999, p.max
            ));
        }
        let d = &self.deadline;
        s.push_str(&format!(
            "  deadline {:.0} µs, period {:.0} µs: {} missed ({:.2e}), {} periods skipped, {} late commands\n",
            d.deadline_us, d.period_us, d.missed, d.missed_ratio, d.skipped_periods, d.late_commands
        ));
        s
    }

    /// Writes `NAME.hlog` (HdrHistogram interval log of compressed V2
    /// histograms, as HdrHistogram's log readers expect) for each series.
    pub fn write_hlogs(&self, dir: &std::path::Path) -> std::io::Result<()> {
        use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
        use hdrhistogram::serialization::V2DeflateSerializer;
        for (name, h) in self.series() {
            let mut out = Vec::new();
            let mut ser = V2DeflateSerializer::new();
            let now = std::time::SystemTime::now();
            {
                let mut w = IntervalLogWriterBuilder::new()
                    .with_base_time(now)
                    .with_start_time(now)
                    .with_max_value_divisor(1000.0)
                    .add_comment(&format!("gyroswarm {name}, values in ns (max column in µs)"))
                    .begin_log_with(&mut out, &mut ser)
                    .map_err(std::io::Error::other)?;
                w.write_histogram(
                    h,
                    std::time::Duration::ZERO,
                    std::time::Duration::from_secs(1),
                    Tag::new(name),
                )
                .map_err(|e| std::io::Error::other(format!("{e:?}")))?;
            }
            std::fs::write(dir.join(format!("{name}.hlog")), out)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use base64::Engine;
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
    use hdrhistogram::serialization::Deserializer;

    /// The cookie of a compressed V2 histogram (`V2DeflateSerializer`), big
    /// endian: what the interval-log readers of HdrHistogram (Java
    /// `HistogramLogReader`, Python `hdrhistogram`) expect.
    const V2_COMPRESSED_COOKIE: u32 = 0x1c84_9314;

    #[test]
    fn hlogs_are_standard_interval_logs_of_compressed_v2_histograms() {
        let mut h = Histograms::default();
        // 1..=1000 µs, in ns; 7 µs for the other series, k + 1 times each
        for v in 1..=1000u64 {
            h.round_trip.record(v * 1000).unwrap();
        }
        for (k, s) in [&mut h.state_delivery, &mut h.robot_compute, &mut h.tick_jitter]
            .into_iter()
            .enumerate()
        {
            s.record_n(7000, k as u64 + 1).unwrap();
        }
        let report = IpcReport {
            clock: "realtime".into(),
            processes: 1,
            deadline: DeadlineReport {
                period_us: 1000.0,
                deadline_us: 1000.0,
                missed: 0,
                missed_ratio: 0.0,
                skipped_periods: 0,
                pacer_spin_us: 0.0,
                late_commands: 0,
            },
            histograms: h,
            robots_lost: 0,
            robots_restarted: 0,
            unauthenticated: 0,
            rejoin_ms_max: None,
            tag_samples_helped: None,
        };
        let dir = tempfile::tempdir().unwrap();
        report.write_hlogs(dir.path()).unwrap();
        for (name, want) in report.series() {
            let text = std::fs::read(dir.path().join(format!("{name}.hlog"))).unwrap();
            let mut intervals = 0;
            for entry in IntervalLogIterator::new(&text) {
                let LogEntry::Interval(i) = entry.unwrap() else {
                    continue;
                };
                intervals += 1;
                assert_eq!(i.tag().map(|t| t.as_str()), Some(name));
                let bytes = base64::engine::general_purpose::STANDARD
                    .decode(i.encoded_histogram())
                    .unwrap();
                let cookie = u32::from_be_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]);
                assert_eq!(
                    cookie, V2_COMPRESSED_COOKIE,
                    "{name}.hlog: cookie {cookie:#x}, not compressed V2 ({V2_COMPRESSED_COOKIE:#x})"
                );
                let got: Histogram<u64> = Deserializer::new().deserialize(&mut bytes.as_slice()).unwrap();
                assert_eq!(got.len(), want.len(), "{name}");
                assert_eq!(got.max(), want.max(), "{name}");
                for q in [0.5, 0.9, 0.99, 0.999] {
                    assert_eq!(got.value_at_quantile(q), want.value_at_quantile(q), "{name} q{q}");
                }
            }
            assert_eq!(intervals, 1, "{name}.hlog holds the run as one interval");
        }
        // the values themselves: 1..=1000 µs, and k + 1 values of 7 µs
        let rt = percentiles(&report.histograms.round_trip);
        assert_eq!(rt.count, 1000);
        assert!((rt.p50 - 500.0).abs() < 1.0 && (rt.max - 1000.0).abs() < 1.0, "{rt:?}");
        assert_eq!(report.histograms.tick_jitter.len(), 3);
    }
}
