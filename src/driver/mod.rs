//! Driving sans-IO peers: the one interface the master, the emulated drives and the SDO client
//! show to whatever moves their frames and time, and the one tokio loop that does it on a real
//! [`crate::bus::Bus`].
//!
//! - [`Peer`]: a sans-IO participant on the bus, as every driver sees it (pure). The lock-step
//!   virtual-clock driver ([`crate::harness::lockstep`]) and the wall link use it as it is; the
//!   tokio driver adds the side inputs of a long-running process ([`Service`]).
//! - [`sync_paced`]: the emulated drives' SYNC-paced clock (pure arithmetic).
//! - [`clock`] (feature `tokio`): the wall and bus-paced clock ([`clock::DriverClock`]).
//! - [`Wake`] (feature `tokio`): how the loop waits for a deadline — tokio's millisecond wheel,
//!   or an absolute monotonic timerfd in the bus's epoll ([`rt`], feature `rt`, Linux, with the
//!   cycle thread and its real-time settings).
//! - [`drive`] (feature `tokio`): the tokio loop over any [`Service`] with any [`Clock`]:
//!   biased frames-before-timers with a starvation guard, a full transmit queue counted (never
//!   waited for), the kernel's receive-drop counter read every second and at the end, a stop
//!   future and an optional inbox of side inputs. `bridge::service::run` (the master),
//!   `emulator::serve` (`urcan emulate`, `demo --serve`) and `urcan sdo` all run on it.
//!
//! This module sits below `bridge` and `emulator` (it depends on `bus` and `canopen` only), so
//! that neither of them needs the other, nor `harness`, to be driven.

#[cfg(feature = "tokio")]
pub mod clock;
#[cfg(all(target_os = "linux", feature = "rt"))]
pub mod rt;
#[cfg(feature = "tokio")]
mod run;
pub mod sync_paced;
#[cfg(feature = "tokio")]
mod wake;

#[cfg(feature = "tokio")]
pub use run::{drive, drive_timed, Clock, DriveError, Drove, Service, MAX_FRAMES_IN_ROW};
#[cfg(feature = "tokio")]
pub use wake::Wake;

use crate::bus::BusErrorKind;
use crate::canopen::{CanFrame, Monotonic};

/// A sans-IO participant on the bus: frames and a monotonic time (µs) in, frames out. Every
/// method that produces frames appends them to `out`, a buffer the driver owns and reuses, so a
/// driver's steady state allocates nothing for them (as smoltcp's interfaces take theirs).
///
/// The first four methods are what a closed loop on the virtual clock needs; the others have
/// defaults that ignore the event, because the virtual bus has no error frames, no transmit
/// queue and no end but the one its caller decides.
pub trait Peer {
    /// Frames caused by a received frame.
    fn handle_into(&mut self, frame: &CanFrame, now: Monotonic, out: &mut Vec<CanFrame>);
    /// Work a received frame started that may run once its replies are on the bus (the
    /// emulator's physics after a SYNC's TPDOs), and the frames it causes. A driver calls it
    /// right after it has sent what `handle_into` returned.
    fn deferred_into(&mut self, out: &mut Vec<CanFrame>) {
        let _ = out;
    }
    /// Time-driven frames.
    fn poll_into(&mut self, now: Monotonic, out: &mut Vec<CanFrame>);
    /// When `poll_into` must next be called.
    fn next_deadline(&self) -> Option<Monotonic>;
    /// The bus reported a condition (an error frame, bus-off, an overflow, a foreign frame).
    fn bus_condition(&mut self, kind: &BusErrorKind, now: Monotonic) {
        let _ = (kind, now);
    }
    /// The transmit queue refused `frame` (it stayed full for the socket's send timeout). The
    /// frame is lost: a cyclic peer must not wait for the queue, only count and report it.
    fn send_failed(&mut self, frame: &CanFrame, now: Monotonic) {
        let _ = (frame, now);
    }
    /// Nothing more to do: a driver stops driving a finished peer.
    fn finished(&self) -> bool {
        false
    }
    /// The instant at which frames this peer is waiting for would be counted missing, while it
    /// waits for any (the master: a cycle's outstanding TPDOs). A bus-paced clock does not pass
    /// it until they are in ([`clock::Pacing::Bus`]).
    fn awaited_by(&self) -> Option<Monotonic> {
        None
    }
}
