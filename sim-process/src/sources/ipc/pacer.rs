//! Absolute-time pacing of a realtime loop.

use std::time::{Duration, Instant};

/// Absolute-time pacing of a realtime loop: tick k starts at epoch + k·T;
/// an overrun skips the periods it missed (counted), no catch-up burst.
#[derive(Debug, Clone)]
pub struct Pacer {
    epoch: Option<Instant>,
    period_ns: u64,
    next_slot: u64,
    /// Periods skipped because a tick overran.
    pub skipped: u64,
    /// Time spent spinning to the slots' starts, ns: the thread's CPU
    /// spent waiting, not working. Wall time: a spin preempted counts
    /// the time it was off the CPU too, so a thread's CPU less this is a
    /// lower bound of its work.
    pub spun_ns: u64,
}

impl Pacer {
    /// Pacing at `rate_hz` from the first [`Pacer::pace`].
    pub fn new(rate_hz: f64) -> Self {
        Pacer {
            epoch: None,
            period_ns: (1e9 / rate_hz).round().max(1.0) as u64,
            next_slot: 0,
            skipped: 0,
            spun_ns: 0,
        }
    }

    /// The period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// [`Pacer::spun_ns`] a tick over `ticks` ticks, µs.
    pub fn mean_spin_us(&self, ticks: u64) -> f64 {
        self.spun_ns as f64 / ticks.max(1) as f64 / 1e3
    }

    /// Sleeps until this tick's slot; returns how late it starts, ns.
    pub fn pace(&mut self) -> u64 {
        let epoch = *self.epoch.get_or_insert_with(Instant::now);
        let period = self.period_ns;
        let mut target = epoch + Duration::from_nanos(self.next_slot * period);
        let now = Instant::now();
        if now > target + Duration::from_nanos(period) {
            // overran: skip the missed periods, no catch-up burst
            let behind = (now - target).as_nanos() as u64 / period;
            self.skipped += behind;
            self.next_slot += behind;
            target = epoch + Duration::from_nanos(self.next_slot * period);
        }
        let now = Instant::now();
        if target > now {
            let wait = target - now;
            if wait > Duration::from_micros(200) {
                std::thread::sleep(wait - Duration::from_micros(100));
            }
            // from here to the slot's start (the loop ends one clock read
            // after it)
            let spin_from = Instant::now();
            while Instant::now() < target {
                std::hint::spin_loop();
            }
            self.spun_ns += target.saturating_duration_since(spin_from).as_nanos() as u64;
        }
        self.next_slot += 1;
        Instant::now().saturating_duration_since(target).as_nanos() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spin_counted_is_some_of_the_time_paced() {
        // 10 kHz: every wait is under the sleep's threshold, so each one
        // is spun through (but for a slot skipped when preempted)
        let mut p = Pacer::new(10_000.0);
        let t0 = Instant::now();
        let ticks = 50;
        for _ in 0..ticks {
            p.pace();
        }
        let elapsed = t0.elapsed().as_nanos() as u64;
        assert!(p.spun_ns > 0, "nothing spun in {ticks} paced slots");
        assert!(p.spun_ns <= elapsed, "spun {} ns in {elapsed} ns", p.spun_ns);
        // a slot's spin ends at its start, at most a period (100 µs) after
        // it began, however long the thread was preempted in it
        let mean = p.mean_spin_us(ticks);
        assert!(mean <= 100.0, "{mean} µs spun a tick");
        // the mean a tick, in µs: over the ticks it is the total
        let total_ns = mean * ticks as f64 * 1e3;
        assert!(
            (total_ns - p.spun_ns as f64).abs() < 1.0,
            "{mean} µs a tick, {} ns in all",
            p.spun_ns
        );
        // no tick run: the total, not a division by zero
        assert_eq!(p.mean_spin_us(0), p.spun_ns as f64 / 1e3);
        // 1 kHz: a wait over 200 µs is slept to 100 µs before its slot
        // (the sleep never ends early), a shorter one (after a preemption)
        // spun: at most 200 µs a slot is spun, never the sleep's
        let mut p = Pacer::new(1_000.0);
        for _ in 0..20 {
            p.pace();
        }
        assert!(p.spun_ns <= 20 * 200_000, "spun {} ns in 20 slots", p.spun_ns);
    }
}
