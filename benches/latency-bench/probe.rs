//! How often this machine takes a CPU away from a thread that never
//! yields: one thread pinned to each CPU reads the clock in a loop and
//! counts the gaps between two reads. Nothing of ours runs meanwhile, so a
//! gap is the kernel or, in a virtual machine, the host. A tick whose robots
//! are stranded on a CPU that is gone for more than the deadline misses it
//! whatever the transport; these counts are that floor.

use serde::Serialize;
use std::time::{Duration, Instant};

/// The gaps seen on one CPU.
#[derive(Debug, Clone, Default, Serialize)]
pub struct CpuGaps {
    pub cpu: usize,
    /// Whether the thread was pinned to `cpu` (else it ran anywhere).
    pub pinned: bool,
    pub seconds: f64,
    pub over_100us: u64,
    pub over_500us: u64,
    pub over_1ms: u64,
    pub max_us: f64,
}

impl CpuGaps {
    /// Counts the time between two reads of the clock.
    fn observe(&mut self, gap: Duration) {
        if gap > Duration::from_micros(100) {
            self.over_100us += 1;
            self.over_500us += u64::from(gap > Duration::from_micros(500));
            self.over_1ms += u64::from(gap > Duration::from_millis(1));
            self.max_us = self.max_us.max(gap.as_secs_f64() * 1e6);
        }
    }

    /// Adds another probe of the same CPU.
    pub fn add(&mut self, o: &CpuGaps) {
        self.pinned &= o.pinned;
        self.seconds += o.seconds;
        self.over_100us += o.over_100us;
        self.over_500us += o.over_500us;
        self.over_1ms += o.over_1ms;
        self.max_us = self.max_us.max(o.max_us);
    }
}

/// Spins on every CPU of `on` at once for `seconds`.
pub fn probe(on: &[usize], seconds: f64) -> Vec<CpuGaps> {
    std::thread::scope(|s| {
        let spinners: Vec<_> = on.iter().map(|&cpu| s.spawn(move || spin(cpu, seconds))).collect();
        spinners
            .into_iter()
            .zip(on)
            .map(|(h, &cpu)| {
                h.join().unwrap_or(CpuGaps {
                    cpu,
                    ..CpuGaps::default()
                })
            })
            .collect()
    })
}

fn spin(cpu: usize, seconds: f64) -> CpuGaps {
    let pinned = gyroswarm::affinity::pin(&[cpu]);
    let mut g = CpuGaps {
        cpu,
        pinned,
        seconds,
        ..CpuGaps::default()
    };
    let start = Instant::now();
    let end = start + Duration::from_secs_f64(seconds);
    let mut last = start;
    loop {
        let now = Instant::now();
        g.observe(now - last);
        last = now;
        if now >= end {
            break;
        }
    }
    g
}

/// The paragraph of `latency.md`.
pub fn markdown(gaps: &[CpuGaps]) -> String {
    let mut s = String::from(
        "\n## The machine's floor\n\n\
         A thread pinned to each CPU, spinning on the clock between the rounds (nothing else of this harness \
         running), lost its CPU this often:\n\n\
         | CPU | seconds | gaps > 100 µs /s | > 500 µs /s | > 1 ms /s | longest (µs) |\n|---|---|---|---|---|---|\n",
    );
    for g in gaps {
        let rate = |k: u64| k as f64 / g.seconds.max(1e-9);
        s.push_str(&format!(
            "| {}{} | {:.1} | {:.1} | {:.2} | {:.2} | {:.0} |\n",
            g.cpu,
            if g.pinned { "" } else { " (not pinned)" },
            g.seconds,
            rate(g.over_100us),
            rate(g.over_500us),
            rate(g.over_1ms),
            g.max_us
        ));
    }
    s.push_str(
        "\nA robot process queued on a CPU that is gone for longer than the deadline misses it, whatever the \
         transport.\n",
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_are_counted_by_length() {
        let mut g = CpuGaps::default();
        for us in [1, 99, 100, 101, 400, 501, 999, 1001, 4000] {
            g.observe(Duration::from_micros(us));
        }
        assert_eq!((g.over_100us, g.over_500us, g.over_1ms), (6, 4, 2));
        assert_eq!(g.max_us, 4000.0);
        let mut h = CpuGaps {
            pinned: true,
            seconds: 1.0,
            ..CpuGaps::default()
        };
        h.observe(Duration::from_millis(7));
        h.add(&g);
        assert_eq!((h.over_100us, h.over_1ms, h.max_us), (7, 3, 7000.0));
        assert!(!h.pinned, "an unpinned probe makes the sum unpinned");
    }

    #[test]
    fn a_probe_spins_for_its_time_on_every_cpu() {
        let on = gyroswarm::affinity::cpus();
        assert!(!on.is_empty());
        let t = Instant::now();
        let g = probe(&on, 0.05);
        assert!(t.elapsed() >= Duration::from_millis(50));
        assert_eq!(g.len(), on.len());
        let whole_us = t.elapsed().as_secs_f64() * 1e6;
        for (c, x) in g.iter().zip(&on) {
            assert_eq!(c.cpu, *x);
            assert!(c.pinned, "cpu {x} from sched_getaffinity could not be pinned to");
            assert!(c.over_1ms <= c.over_500us && c.over_500us <= c.over_100us);
            // no gap is longer than the whole probe
            assert!(c.max_us <= whole_us, "{} µs > {whole_us} µs", c.max_us);
        }
        let md = markdown(&g);
        assert_eq!(md.matches("\n| ").count(), on.len() + 1, "{md}");
    }
}
