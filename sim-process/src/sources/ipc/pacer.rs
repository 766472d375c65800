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
}

impl Pacer {
    /// Pacing at `rate_hz` from the first [`Pacer::pace`].
    pub fn new(rate_hz: f64) -> Self {
        Pacer {
            epoch: None,
            period_ns: (1e9 / rate_hz).round().max(1.0) as u64,
            next_slot: 0,
            skipped: 0,
        }
    }

    /// The period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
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
            while Instant::now() < target {
                std::hint::spin_loop();
            }
        }
        self.next_slot += 1;
        Instant::now().saturating_duration_since(target).as_nanos() as u64
    }
}
