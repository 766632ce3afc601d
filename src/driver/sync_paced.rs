//! The emulated drives' clock in `urcan emulate --clock sync` (lock-step): paced by the SYNCs.
//! One of the tokio driver's clocks ([`super::Clock::SyncPaced`]); the arithmetic is here, pure,
//! so that it builds and is tested without tokio.
//!
//! In lock-step the plant advances one SYNC period per SYNC, whatever the wall clock does. The
//! drives' other timers (heartbeat production, the consumer timeout of the master's heartbeat,
//! SDO timeouts) must run on the same time, or a master that is slower than the period (a
//! bus-paced `urcan run --pace bus` on a busy machine) is seen to lose its heartbeat that it
//! sends in time by its own clock. So, once SYNCs arrive, this clock advances exactly one
//! period per SYNC; between two SYNCs it follows the wall clock for at most one period (less
//! one µs); and when SYNCs stop for longer than [`SYNC_GONE`] it follows the wall again, so that
//! a master that went away is still detected. Before the first SYNC it is the wall clock.
//!
//! Against a master on the wall clock (an arm), SYNCs come once per period and this clock is
//! the wall clock to within one period.
//!
//! Pure: the wall time comes in as an argument.

use crate::canopen::{Micros, Monotonic};

/// How long without a SYNC before the clock follows the wall again, µs.
pub const SYNC_GONE: Micros = 1_000_000;

/// See the module docs.
#[derive(Debug, Clone)]
pub struct SyncPacedClock {
    period: Micros,
    /// The clock's time and the wall time at the last SYNC.
    last_sync: Option<(Monotonic, Monotonic)>,
    /// The last time handed out (the clock never goes back).
    last: Monotonic,
}

impl SyncPacedClock {
    /// A clock for a SYNC period of `period` µs.
    pub fn new(period: Micros) -> Self {
        Self {
            period: period.max(1),
            last_sync: None,
            last: Monotonic::ZERO,
        }
    }

    /// The time at wall time `wall`.
    pub fn now(&mut self, wall: Monotonic) -> Monotonic {
        let t = match self.last_sync {
            None => wall,
            Some((t, w)) => {
                let since = wall.saturating_since(w);
                let within = since.min(self.period - 1);
                t + within + since.saturating_sub(SYNC_GONE.max(self.period))
            }
        };
        self.last = self.last.max(t);
        self.last
    }

    /// A SYNC arrived at wall time `wall`: the time it happens at.
    pub fn on_sync(&mut self, wall: Monotonic) -> Monotonic {
        let now = self.now(wall);
        let t = match self.last_sync {
            Some((t, w)) if wall.saturating_since(w) < SYNC_GONE.max(self.period) => {
                now.max(t + self.period)
            }
            _ => now,
        };
        self.last_sync = Some((t, wall));
        self.last = t;
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An instant `us` µs after time 0.
    fn at(us: u64) -> Monotonic {
        Monotonic::from_micros(us)
    }

    #[test]
    fn wall_clock_before_any_sync() {
        let mut c = SyncPacedClock::new(2000);
        assert_eq!(c.now(at(123_456)), at(123_456));
    }

    #[test]
    fn one_period_per_sync_when_syncs_come_slowly() {
        let mut c = SyncPacedClock::new(2000);
        assert_eq!(c.on_sync(at(10_000)), at(10_000));
        // Between SYNCs: the wall, for at most a period.
        assert_eq!(c.now(at(10_500)), at(10_500));
        assert_eq!(c.now(at(15_000)), at(11_999));
        // SYNCs every 5 ms of wall: the clock still advances 2 ms per SYNC.
        assert_eq!(c.on_sync(at(15_000)), at(12_000));
        assert_eq!(c.on_sync(at(20_000)), at(14_000));
        assert_eq!(c.now(at(20_700)), at(14_700));
    }

    #[test]
    fn syncs_on_time_keep_the_wall() {
        let mut c = SyncPacedClock::new(2000);
        let mut t = Monotonic::ZERO;
        for k in 0..100u64 {
            t = c.on_sync(at(50_000 + 2000 * k));
        }
        assert_eq!(t, at(50_000 + 2000 * 99));
    }

    #[test]
    fn follows_the_wall_again_when_syncs_stop_and_never_goes_back() {
        let mut c = SyncPacedClock::new(2000);
        c.on_sync(at(0));
        assert_eq!(c.now(at(500_000)), at(1999));
        let late = c.now(at(3_000_000));
        assert_eq!(late, at(1999) + 2_000_000);
        assert!(c.now(at(3_000_001)) > late);
        // A SYNC after the gap starts from the clock's time, not below it.
        let s = c.on_sync(at(3_000_010));
        assert!(s >= late, "{s} < {late}");
    }
}
