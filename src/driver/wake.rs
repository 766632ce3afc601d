//! How the tokio driver ([`super::drive_timed`]) waits for a deadline: tokio's timer wheel, or
//! (feature `rt`, Linux) an absolute `CLOCK_MONOTONIC` timerfd in the same epoll as the bus.
//!
//! The wheel has millisecond granularity — a deadline can pass by up to a millisecond before
//! the loop wakes — and it follows tokio's clock, which tests pause. The timerfd wakes within
//! the kernel's timer slack and follows the real clock only, so it is for a cycle on the wall
//! clock, never for a test with paused time.

use tokio::time::Instant;

/// The driver's way of waiting for a deadline; see the module docs.
#[derive(Debug, Default)]
pub enum Wake {
    /// `tokio::time::sleep_until`: millisecond wheel, tokio's (pausable) clock.
    #[default]
    Tokio,
    /// An absolute monotonic timerfd, µs resolution.
    #[cfg(all(target_os = "linux", feature = "rt"))]
    Monotonic(super::rt::timer::MonotonicTimer),
}

impl Wake {
    /// The timerfd, registered with the current runtime.
    #[cfg(all(target_os = "linux", feature = "rt"))]
    pub fn monotonic() -> std::io::Result<Self> {
        super::rt::timer::MonotonicTimer::new().map(Self::Monotonic)
    }

    /// Which one, for reports: `tokio` or `timerfd`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Tokio => "tokio",
            #[cfg(all(target_os = "linux", feature = "rt"))]
            Self::Monotonic(_) => "timerfd",
        }
    }

    /// Waits until `at`. Cancel-safe.
    pub async fn until(&mut self, at: Instant) -> std::io::Result<()> {
        match self {
            Self::Tokio => {
                tokio::time::sleep_until(at).await;
                Ok(())
            }
            #[cfg(all(target_os = "linux", feature = "rt"))]
            Self::Monotonic(t) => t.sleep_until(at).await,
        }
    }
}
