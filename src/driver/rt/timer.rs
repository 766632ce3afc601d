//! An absolute `CLOCK_MONOTONIC` timer of nanosecond resolution: a timerfd armed with
//! `TFD_TIMER_ABSTIME` and waited on through the runtime's reactor (`AsyncFd`).
//!
//! Absolute, so that a late wake-up does not delay the next deadline (the grid is the
//! master's, `SyncProducer` keeps it); a timerfd rather than `clock_nanosleep`, so that the
//! thread waiting for a deadline still receives frames: the timer and the CAN socket are in
//! the same epoll set.

use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};

use tokio::io::unix::AsyncFd;
use tokio::io::Interest;
use tokio::time::Instant;

/// The timer; see the module docs.
#[derive(Debug)]
pub struct MonotonicTimer {
    fd: AsyncFd<OwnedFd>,
}

/// `CLOCK_MONOTONIC` now.
fn monotonic_now() -> libc::timespec {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts
}

/// `ts` plus `ns` nanoseconds.
fn add_ns(ts: libc::timespec, ns: u128) -> libc::timespec {
    let total = ts.tv_nsec as u128 + ns;
    libc::timespec {
        tv_sec: ts.tv_sec + (total / 1_000_000_000) as libc::time_t,
        tv_nsec: (total % 1_000_000_000) as libc::c_long,
    }
}

/// The `CLOCK_MONOTONIC` time of `at`. `std::time::Instant` is `CLOCK_MONOTONIC` on Linux but
/// opaque, so the offset is taken from a pair of readings now: the error is the time between
/// the two (tens of ns). An instant already past maps to now (the timer fires at once).
fn timespec_of(at: Instant) -> libc::timespec {
    let std_now = std::time::Instant::now();
    let mono_now = monotonic_now();
    let ahead = at.into_std().saturating_duration_since(std_now);
    add_ns(mono_now, ahead.as_nanos())
}

impl MonotonicTimer {
    /// A disarmed timer, registered with the current runtime's reactor (call it inside the
    /// runtime that will wait on it: its epoll is the one the timer wakes).
    pub fn new() -> io::Result<Self> {
        // SAFETY: plain syscall; the returned descriptor is checked and then owned.
        let raw = unsafe {
            libc::timerfd_create(
                libc::CLOCK_MONOTONIC,
                libc::TFD_NONBLOCK | libc::TFD_CLOEXEC,
            )
        };
        if raw < 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: `raw` is a fresh descriptor nobody else owns.
        let owned = unsafe { OwnedFd::from_raw_fd(raw) };
        // SAFETY: an OwnedFd's descriptor is valid, open and the same for the OwnedFd's
        // whole life, which the AsyncFd owns.
        let fd = unsafe { AsyncFd::register_with_interest(owned, Interest::READABLE) }
            .map_err(io::Error::from)?;
        Ok(Self { fd })
    }

    /// Arms the timer for `at` (replacing any earlier setting and its pending expiry).
    fn arm(&self, at: Instant) -> io::Result<()> {
        let mut value = timespec_of(at);
        if value.tv_sec == 0 && value.tv_nsec == 0 {
            // A zero it_value disarms; the epoch itself is long past anyway.
            value.tv_nsec = 1;
        }
        let spec = libc::itimerspec {
            it_interval: libc::timespec {
                tv_sec: 0,
                tv_nsec: 0,
            },
            it_value: value,
        };
        // SAFETY: the descriptor is a timerfd we own; `spec` is valid for the call.
        let r = unsafe {
            libc::timerfd_settime(
                self.fd.as_raw_fd(),
                libc::TFD_TIMER_ABSTIME,
                &spec,
                std::ptr::null_mut(),
            )
        };
        if r < 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(())
    }

    /// Waits until `at`. Cancel-safe for `tokio::select!`: a dropped wait leaves the timer
    /// armed, and the next call re-arms it (which also clears an expiry nobody read).
    pub async fn sleep_until(&mut self, at: Instant) -> io::Result<()> {
        self.arm(at)?;
        loop {
            let mut guard = self.fd.readable().await?;
            let mut expirations = 0u64;
            // SAFETY: reading 8 bytes into a u64 from a timerfd we own.
            let n = unsafe {
                libc::read(
                    self.fd.as_raw_fd(),
                    (&mut expirations as *mut u64).cast(),
                    std::mem::size_of::<u64>(),
                )
            };
            if n == std::mem::size_of::<u64>() as isize {
                return Ok(());
            }
            let e = io::Error::last_os_error();
            if e.kind() == io::ErrorKind::WouldBlock {
                // Readiness left from an expiry the re-arm cleared: wait again.
                guard.clear_ready();
                continue;
            }
            return Err(e);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn nanoseconds_carry_into_seconds() {
        let t = add_ns(
            libc::timespec {
                tv_sec: 5,
                tv_nsec: 999_999_999,
            },
            2,
        );
        assert_eq!((t.tv_sec, t.tv_nsec), (6, 1));
        let t = add_ns(t, 3_000_000_000);
        assert_eq!((t.tv_sec, t.tv_nsec), (9, 1));
    }

    /// The timer wakes no earlier than its deadline, and a past deadline fires at once
    /// (asserted: the order and "not before", never how soon).
    #[tokio::test]
    async fn wakes_no_earlier_than_the_deadline() {
        let mut t = MonotonicTimer::new().unwrap();
        let at = Instant::now() + Duration::from_millis(3);
        t.sleep_until(at).await.unwrap();
        assert!(Instant::now() >= at);
        let past = Instant::now() - Duration::from_millis(1);
        t.sleep_until(past).await.unwrap();
    }

    /// A wait dropped before its deadline (a frame came first in `select!`) does not make the
    /// next wait return early, though its expiry came while nobody waited.
    #[tokio::test]
    async fn a_cancelled_wait_leaves_nothing_behind() {
        let mut t = MonotonicTimer::new().unwrap();
        let soon = Instant::now() + Duration::from_millis(1);
        tokio::select! {
            biased;
            _ = t.sleep_until(soon) => panic!("a deadline in the future fired at once"),
            _ = std::future::ready(()) => {}
        }
        std::thread::sleep(Duration::from_millis(3));
        let at = Instant::now() + Duration::from_millis(4);
        t.sleep_until(at).await.unwrap();
        assert!(Instant::now() >= at);
    }
}
