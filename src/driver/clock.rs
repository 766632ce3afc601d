//! The wall and bus-paced clocks of the tokio driver ([`super::drive`]): when to wake for a
//! peer's next deadline, and what time to tell it. Written for the master (whose cycle they
//! pace), usable by any peer.
//!
//! Two pacings (docs/architecture.md, "Clocks"):
//! - [`Pacing::Wall`]: the master's time is the wall clock. What a real arm needs: the cycle
//!   runs at the period whatever happens, and a drive whose TPDO is late by 3/4 of the period
//!   is counted missing. On a machine too slow or too busy for the period, cycles are lost.
//! - [`Pacing::Bus`]: the master's time is virtual. It jumps to each deadline exactly (as on the
//!   virtual clock of [`crate::harness::lockstep`]), never runs ahead of the wall clock, and does not
//!   pass the instant at which a cycle's outstanding TPDOs would be missing until they have
//!   arrived over the real socket (or `stall_limit` of wall time has passed, so that a drive that
//!   really went silent is still detected). A slow machine then delays cycles instead of losing
//!   them, and the frames exchanged are those of the virtual-clock run: the tests between
//!   separate processes on vcan assert frames and figures, not the speed of the machine.
//!
//! Pure apart from reading the tokio clock (which tests can pause).

use crate::canopen::{Micros, Monotonic};
use std::time::Duration;
use tokio::time::Instant;

/// How the driver's time relates to the wall clock.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Pacing {
    /// Real time: what an arm needs.
    #[default]
    Wall,
    /// Virtual time paced by the bus: a cycle waits for its frames.
    Bus,
}

impl std::str::FromStr for Pacing {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "wall" => Ok(Self::Wall),
            "bus" => Ok(Self::Bus),
            _ => Err(format!("'{s}': expected wall or bus")),
        }
    }
}

impl std::fmt::Display for Pacing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Wall => "wall",
            Self::Bus => "bus",
        })
    }
}

/// How long a bus-paced cycle waits for a TPDO before the master is allowed to call it missing.
pub const DEFAULT_STALL_LIMIT: Duration = Duration::from_secs(1);

/// The driver's clock; see the module docs.
#[derive(Debug)]
pub struct DriverClock {
    pacing: Pacing,
    epoch: Instant,
    /// Bus pacing: the master's time.
    virt: Monotonic,
    /// Bus pacing: virtual time `anchor_virt` was reached at wall time `anchor_wall`; later
    /// deadlines are not reached before the same span of wall time has passed.
    anchor_wall: Instant,
    anchor_virt: Monotonic,
    /// Bus pacing: since when the clock has been held for a cycle's TPDOs.
    held_since: Option<Instant>,
    stall_limit: Duration,
    /// Bus pacing: cycles held for their TPDOs, and for how long in all.
    pub holds: u64,
    /// Total wall time spent holding.
    pub held_total: Duration,
    /// Holds that ran out (`stall_limit` passed without the frames).
    pub expired: u64,
}

impl DriverClock {
    /// A clock starting now at time 0.
    pub fn new(pacing: Pacing, stall_limit: Duration) -> Self {
        let now = Instant::now();
        Self {
            pacing,
            epoch: now,
            virt: Monotonic::ZERO,
            anchor_wall: now,
            anchor_virt: Monotonic::ZERO,
            held_since: None,
            stall_limit,
            holds: 0,
            held_total: Duration::ZERO,
            expired: 0,
        }
    }

    /// The pacing.
    pub fn pacing(&self) -> Pacing {
        self.pacing
    }

    /// The wall-clock instant of time 0.
    pub fn epoch(&self) -> Instant {
        self.epoch
    }

    /// The master's time now.
    pub fn now(&self) -> Monotonic {
        match self.pacing {
            Pacing::Wall => Monotonic::from_micros(self.epoch.elapsed().as_micros() as u64),
            Pacing::Bus => self.virt,
        }
    }

    /// The time to hand the master a received frame or a command with, given its next
    /// deadline. On bus pacing: the virtual time the wall clock has paced out since the last
    /// deadline, kept before `next_deadline` (which only [`DriverClock::fire`] reaches), so that
    /// a peer on its own wall clock (`urcan emulate`'s heartbeats) is not seen older than it
    /// is, and a frame never passes a deadline that was due before it.
    pub fn stamp(&mut self, next_deadline: Option<Monotonic>) -> Monotonic {
        match self.pacing {
            Pacing::Wall => self.now(),
            Pacing::Bus => {
                let paced =
                    self.anchor_virt + (Instant::now() - self.anchor_wall).as_micros() as Micros;
                let cap = next_deadline.map_or(Monotonic::MAX, |d| d.saturating_earlier(1));
                self.virt = paced.min(cap).max(self.virt);
                self.virt
            }
        }
    }

    /// When to wake for `deadline` (the master's next), given `due_by`
    /// ([`crate::bridge::master::Master::tpdos_due_by`], through [`super::Peer::awaited_by`]):
    /// the instant the current cycle's outstanding
    /// TPDOs would be missing, if any are outstanding.
    pub fn wake_at(&mut self, deadline: Option<Monotonic>, due_by: Option<Monotonic>) -> Instant {
        let Some(d) = deadline else {
            return Instant::now() + Duration::from_millis(50);
        };
        match self.pacing {
            Pacing::Wall => self.epoch + Duration::from_micros(d.as_micros()),
            Pacing::Bus => {
                if due_by.is_some_and(|due| d >= due) {
                    let since = *self.held_since.get_or_insert_with(|| {
                        self.holds += 1;
                        Instant::now()
                    });
                    return since + self.stall_limit;
                }
                self.release();
                self.anchor_wall + Duration::from_micros(d.saturating_since(self.anchor_virt))
            }
        }
    }

    /// Ends a hold: the cycle's frames are in (or the hold expired). Wall pacing resumes from
    /// here, without catching up the time held.
    fn release(&mut self) {
        if let Some(since) = self.held_since.take() {
            let now = Instant::now();
            self.held_total += now - since;
            self.anchor_wall = now;
            self.anchor_virt = self.virt;
        }
    }

    /// The wake-up for `deadline` came: the time to poll the master with. On bus pacing the
    /// clock jumps to the deadline exactly; a hold that ran out is counted.
    pub fn fire(&mut self, deadline: Option<Monotonic>) -> Monotonic {
        match self.pacing {
            Pacing::Wall => self.now(),
            Pacing::Bus => {
                if self.held_since.is_some() {
                    self.expired += 1;
                    self.release();
                }
                if let Some(d) = deadline {
                    self.virt = self.virt.max(d);
                }
                self.virt
            }
        }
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
    fn parses_and_prints() {
        for p in [Pacing::Wall, Pacing::Bus] {
            assert_eq!(p.to_string().parse::<Pacing>(), Ok(p));
        }
        assert!("fast"
            .parse::<Pacing>()
            .unwrap_err()
            .contains("wall or bus"));
    }

    #[tokio::test(start_paused = true)]
    async fn bus_pacing_jumps_to_deadlines_no_faster_than_the_wall() {
        let mut c = DriverClock::new(Pacing::Bus, DEFAULT_STALL_LIMIT);
        let t0 = c.epoch();
        let woke = c.wake_at(Some(at(2000)), None);
        assert_eq!(woke - t0, Duration::from_micros(2000));
        tokio::time::sleep_until(woke + Duration::from_micros(700)).await;
        // Woken late: the master still sees the deadline itself.
        assert_eq!(c.fire(Some(at(2000))), at(2000));
        assert_eq!(c.now(), at(2000));
        // No catch-up drift: the next deadline keeps to the original anchor.
        assert_eq!(
            c.wake_at(Some(at(4000)), None) - t0,
            Duration::from_micros(4000)
        );
    }

    #[tokio::test(start_paused = true)]
    async fn bus_pacing_holds_a_cycle_until_its_tpdos_or_the_limit() {
        let mut c = DriverClock::new(Pacing::Bus, Duration::from_millis(300));
        c.fire(Some(at(2000)));
        // The cycle's TPDOs are due by 3500: the deadline at 3500 is held...
        let held = c.wake_at(Some(at(3500)), Some(at(3500)));
        assert_eq!(held - Instant::now(), Duration::from_millis(300));
        tokio::time::sleep(Duration::from_millis(100)).await;
        // ... the same wake-up while still waiting ...
        assert_eq!(c.wake_at(Some(at(3500)), Some(at(3500))), held);
        assert_eq!(c.holds, 1);
        // ... the frames arrive: the next deadline is paced from now, not from the anchor.
        let next = c.wake_at(Some(at(4000)), None);
        assert_eq!(next - Instant::now(), Duration::from_micros(2000));
        assert_eq!(c.held_total, Duration::from_millis(100));
        assert_eq!(c.expired, 0);
        // A hold that runs out lets the master count the miss.
        c.fire(Some(at(4000)));
        let woke = c.wake_at(Some(at(5500)), Some(at(5500)));
        tokio::time::sleep_until(woke).await;
        assert_eq!(c.fire(Some(at(5500))), at(5500));
        assert_eq!(c.expired, 1);
    }

    #[tokio::test(start_paused = true)]
    async fn wall_pacing_is_the_wall() {
        let mut c = DriverClock::new(Pacing::Wall, DEFAULT_STALL_LIMIT);
        let t0 = c.epoch();
        assert_eq!(
            c.wake_at(Some(at(3000)), Some(at(1000))) - t0,
            Duration::from_micros(3000)
        );
        tokio::time::sleep(Duration::from_millis(5)).await;
        assert_eq!(c.fire(Some(at(3000))), at(5000));
    }
}
