//! How late each SYNC leaves against its ideal grid, measured as cyclictest measures wake-up
//! latency: the time the SYNC was produced minus the time it was due. Pure: the times are the
//! master's (on the wall clock, the wake-up's real lateness; on a virtual or bus-paced clock,
//! which jumps to each deadline exactly, 0).
//!
//! The grid is the SYNC producer's own (`SyncProducer` advances its deadline by whole periods,
//! so a late SYNC does not move the next one): lateness does not accumulate, unlike the period
//! jitter (SYNC-to-SYNC interval minus the period), which a single late SYNC counts twice.

use super::histogram::Histogram;
use crate::canopen::{Micros, Monotonic};
use serde::Serialize;

/// The figures of [`SyncLateness`] as the master's counters carry them (in the control
/// socket's status, `urcan run --json`): the count, the last and largest lateness exactly, the
/// median and 99th percentile as of the last refresh (once a second of SYNCs, so that a cycle
/// costs a few integer operations, not a walk of the histogram).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct LatenessStats {
    /// SYNCs measured.
    pub count: u64,
    /// The last SYNC's lateness, µs.
    pub last_us: Micros,
    /// Median, µs (as of the last refresh).
    pub p50_us: f64,
    /// 99th percentile, µs (as of the last refresh).
    pub p99_us: f64,
    /// Largest, µs.
    pub max_us: Micros,
}

/// SYNC lateness in fixed memory; see the module docs.
#[derive(Debug, Clone)]
pub struct SyncLateness {
    hist: Histogram,
    stats: LatenessStats,
    /// SYNCs between refreshes of the percentiles.
    refresh_every: u64,
}

impl SyncLateness {
    /// For a SYNC period of `period_us`.
    pub fn new(period_us: Micros) -> Self {
        Self {
            hist: Histogram::new(),
            stats: LatenessStats::default(),
            refresh_every: (1_000_000 / period_us.max(1)).max(1),
        }
    }

    /// A SYNC due at `due` was produced at `sent`.
    pub fn record(&mut self, due: Monotonic, sent: Monotonic) {
        let late = sent.saturating_since(due);
        self.hist.record(late as f64);
        let s = &mut self.stats;
        s.count += 1;
        s.last_us = late;
        s.max_us = s.max_us.max(late);
        if s.count % self.refresh_every == 0 {
            self.refresh();
        }
    }

    /// Brings the percentiles up to date.
    fn refresh(&mut self) {
        self.stats.p50_us = self.hist.quantile(0.5);
        self.stats.p99_us = self.hist.quantile(0.99);
    }

    /// The figures (percentiles as of the last refresh).
    pub fn stats(&self) -> LatenessStats {
        self.stats
    }

    /// Every lateness recorded (exact percentiles for a final report).
    pub fn histogram(&self) -> &Histogram {
        &self.hist
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(us: u64) -> Monotonic {
        Monotonic::from_micros(us)
    }

    #[test]
    fn counts_what_it_is_fed() {
        let mut l = SyncLateness::new(2000);
        for (due, sent) in [(2000, 2000), (4000, 4030), (6000, 6900), (8000, 8002)] {
            l.record(at(due), at(sent));
        }
        let s = l.stats();
        assert_eq!(s.count, 4);
        assert_eq!(s.last_us, 2);
        assert_eq!(s.max_us, 900);
        let h = l.histogram();
        assert_eq!(h.count(), 4);
        assert_eq!(h.max(), 900.0);
        assert_eq!(h.quantile(0.0), 0.0);
        assert_eq!(h.quantile(1.0 / 3.0), 2.0);
        // An early production (a clock that reads before the deadline) is on time, not negative.
        l.record(at(10_000), at(9_990));
        assert_eq!(l.stats().last_us, 0);
    }

    #[test]
    fn percentiles_refresh_once_a_second_of_syncs() {
        // 500 SYNCs a second at 2 ms.
        let mut l = SyncLateness::new(2000);
        for i in 0..499 {
            l.record(at(i * 2000), at(i * 2000 + 10));
        }
        assert_eq!(l.stats().p50_us, 0.0, "not refreshed yet");
        l.record(at(499 * 2000), at(499 * 2000 + 10));
        assert_eq!(l.stats().p50_us, 10.0);
        assert_eq!(l.stats().p99_us, 10.0);
    }
}
