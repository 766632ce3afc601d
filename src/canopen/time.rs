//! Time as the sans-IO machines see it: a point on a monotonic clock ([`Monotonic`]) and a
//! span of microseconds ([`Micros`]).
//!
//! Every state machine here is given "now" by its caller — the wall clock of a tokio driver, the
//! bus-paced clock, or a virtual clock in lock-step — and never reads a clock itself. Those
//! clocks all count from their own start, not from 1970: a [`Monotonic`] is only comparable
//! with another from the same clock. Epoch timestamps (the kernel's receive time of a SocketCAN
//! frame as `BusEvent::Frame::timestamp_us` and candump files carry it, a log line's UTC time)
//! are a different thing and stay plain `u64` µs: none of them can be handed to a timer
//! without an explicit [`Monotonic::from_micros`], which is the point. Spans (periods,
//! timeouts) are plain [`Micros`]: an instant plus a span is an instant, an instant minus an
//! instant is a span.

use std::fmt;
use std::ops::{Add, AddAssign, Sub};

/// A span of time in microseconds: a period, a timeout, a delay.
pub type Micros = u64;

/// A point on a monotonic clock, in microseconds since that clock's start (the driver's start,
/// or 0 of a virtual clock). Not an epoch timestamp.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
#[serde(transparent)]
pub struct Monotonic(u64);

impl Monotonic {
    /// The clock's start.
    pub const ZERO: Monotonic = Monotonic(0);
    /// The latest representable instant (a deadline that never comes).
    pub const MAX: Monotonic = Monotonic(u64::MAX);

    /// The instant `us` microseconds after the clock's start.
    pub const fn from_micros(us: u64) -> Self {
        Self(us)
    }

    /// Microseconds since the clock's start.
    pub const fn as_micros(self) -> u64 {
        self.0
    }

    /// Seconds since the clock's start.
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-6
    }

    /// The span from `earlier` to `self`, zero if `earlier` is later (a deadline already due).
    pub const fn saturating_since(self, earlier: Monotonic) -> Micros {
        self.0.saturating_sub(earlier.0)
    }

    /// The span from `earlier` to `self`, `None` if `earlier` is later.
    pub const fn checked_since(self, earlier: Monotonic) -> Option<Micros> {
        self.0.checked_sub(earlier.0)
    }

    /// `span` before `self`, never before the clock's start.
    pub const fn saturating_earlier(self, span: Micros) -> Monotonic {
        Monotonic(self.0.saturating_sub(span))
    }

    /// `self` plus `span`, at most [`Monotonic::MAX`].
    pub const fn saturating_add(self, span: Micros) -> Monotonic {
        Monotonic(self.0.saturating_add(span))
    }
}

impl Add<Micros> for Monotonic {
    type Output = Monotonic;
    fn add(self, span: Micros) -> Monotonic {
        Monotonic(self.0 + span)
    }
}

impl AddAssign<Micros> for Monotonic {
    fn add_assign(&mut self, span: Micros) {
        self.0 += span;
    }
}

/// An instant less a span. Panics (in debug builds) before the clock's start, like `u64`;
/// [`Monotonic::saturating_earlier`] where that can happen.
impl Sub<Micros> for Monotonic {
    type Output = Monotonic;
    fn sub(self, span: Micros) -> Monotonic {
        Monotonic(self.0 - span)
    }
}

/// The span between two instants of the same clock. Panics (in debug builds) when `rhs` is
/// later, like `u64`; [`Monotonic::saturating_since`] where that can happen.
impl Sub<Monotonic> for Monotonic {
    type Output = Micros;
    fn sub(self, rhs: Monotonic) -> Micros {
        self.0 - rhs.0
    }
}

impl fmt::Display for Monotonic {
    /// Seconds with µs resolution: `12.345678 s`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{:06} s", self.0 / 1_000_000, self.0 % 1_000_000)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instants_and_spans() {
        let t = Monotonic::from_micros(1_500_000);
        assert_eq!((t + 500_000).as_micros(), 2_000_000);
        assert_eq!(t - Monotonic::from_micros(500_000), 1_000_000);
        assert_eq!(Monotonic::ZERO.saturating_since(t), 0);
        assert_eq!(t.checked_since(t + 1), None);
        assert_eq!(
            Monotonic::from_micros(3).saturating_earlier(5),
            Monotonic::ZERO
        );
        assert_eq!(Monotonic::MAX.saturating_add(1), Monotonic::MAX);
        assert_eq!(t.to_string(), "1.500000 s");
        assert_eq!(serde_json::to_string(&t).unwrap(), "1500000");
        assert!(t < t + 1);
    }
}
