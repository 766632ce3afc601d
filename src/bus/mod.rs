//! The only I/O to CAN: Linux SocketCAN, an in-process bus, and candump log files.
//!
//! - `socket` (Linux only): `SocketCanBus`, SocketCAN through the `socketcan` crate's tokio socket.
//! - `inprocess`: [`InProcessBus`], the in-process hub with a tokio clock and async receive.
//! - [`sync`]: [`SyncBus`], the clock-free core of the in-process bus (lock-step simulation).
//! - `event`: [`BusEvent`] and [`BusErrorKind`], what a bus hands to its reader besides frames.
//! - `filter`: [`IdFilter`], acceptance filters with the kernel's semantics.
//! - [`candump`]: candump log files (`-L` writer, reader for candump's formats).
//!
//! # Why an enum and not a trait
//! Callers (the bridge, the emulator shell, tests) hold a [`Bus`] and call `send`/`recv`
//! without caring which kind it is. There are exactly two kinds, both known here, so a closed
//! `enum` is the simplest thing that works:
//! - `async fn` in a trait is not object-safe, so a trait would force every caller to be
//!   generic (`impl<B: CanBus>` spreading through the bridge) or to box futures on every frame;
//!   an enum is a concrete type with plain `async fn`s and one `match` per call.
//! - The SocketCAN variant exists only on Linux (`#[cfg]` on one variant), and the rest of the
//!   crate still builds on any OS.
//! - The lockstep simulation does not go through `Bus` at all: it uses the synchronous
//!   [`SyncBus`] directly, because it runs on a virtual clock without a runtime.
//!
//! # Events versus errors
//! [`Bus::recv`] returns `Ok(BusEvent)` for everything that happened *on the bus*, including
//! error frames, bus-off and frames the core cannot represent ([`BusErrorKind`]); it returns
//! `Err(BusError)` only when the link itself is broken (socket I/O failure, interface down).
//! That keeps "the bus says something is wrong" apart from "we cannot talk to the bus".

pub mod candump;
mod event;
mod filter;
#[cfg(feature = "tokio")]
mod inprocess;
#[cfg(all(target_os = "linux", feature = "socketcan"))]
mod socket;
pub mod sync;

use std::io;
use std::time::Duration;

pub use event::{
    decode_error_frame, err_class, BusErrorKind, BusEvent, ControllerStatus, ProtocolViolation,
    UnsupportedKind,
};
pub use filter::IdFilter;
#[cfg(feature = "tokio")]
pub use inprocess::{InProcessBus, InProcessEndpoint};
#[cfg(all(target_os = "linux", feature = "socketcan"))]
pub use socket::{events_from_socketcan, SocketCanBus, SocketCanOptions};
pub use sync::{SyncBus, SyncEndpoint};

use crate::canopen::CanFrame;

/// The link to a bus is broken or could not be set up. Conditions reported by the bus itself
/// are [`BusErrorKind`] events instead.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BusError {
    /// `AF_CAN` sockets are not available.
    #[error(
        "cannot open CAN interface '{iface}': the kernel has no CAN support: see \
         scripts/vcan-tests.sh (runs the tests in a guest kernel with vcan) ({source})"
    )]
    NoKernelCan {
        /// Interface that was asked for.
        iface: String,
        /// The OS error (usually EAFNOSUPPORT).
        source: io::Error,
    },
    /// No network interface of that name.
    #[error(
        "cannot open CAN interface '{iface}': no such interface; for a virtual bus run \
         `sudo modprobe vcan && sudo ip link add {iface} type vcan && sudo ip link set {iface} up` \
         ({source})"
    )]
    NoSuchInterface {
        /// Interface that was asked for.
        iface: String,
        /// The OS error (usually ENODEV).
        source: io::Error,
    },
    /// The interface exists but is not a CAN interface.
    #[error(
        "cannot open CAN interface '{iface}': it exists but is not a CAN interface ({source})"
    )]
    NotCan {
        /// Interface that was asked for.
        iface: String,
        /// The OS error.
        source: io::Error,
    },
    /// Any other failure to open.
    #[error("cannot open CAN interface '{iface}': {source}")]
    Open {
        /// Interface that was asked for.
        iface: String,
        /// The OS error.
        source: io::Error,
    },
    /// A SocketCAN bus was opened outside a tokio runtime.
    #[error(
        "cannot open CAN interface '{iface}': no tokio runtime (open the bus inside the runtime, \
         with I/O enabled)"
    )]
    NoRuntime {
        /// Interface that was asked for.
        iface: String,
    },
    /// A socket option could not be set.
    #[error("cannot configure {what} on CAN interface '{iface}': {source}")]
    Configure {
        /// Interface.
        iface: String,
        /// Which option.
        what: &'static str,
        /// The OS error.
        source: io::Error,
    },
    /// The transmit queue stayed full (`ENOBUFS`) for the whole send timeout.
    #[error(
        "sending {frame} on '{iface}' failed: transmit queue still full after {waited:?} \
         (bus saturated, or no other node acknowledging)"
    )]
    TxBufferFull {
        /// Interface.
        iface: String,
        /// The frame that could not be sent.
        frame: CanFrame,
        /// How long it was retried.
        waited: Duration,
    },
    /// The interface is down.
    #[error("CAN interface '{iface}' is down (bring it up: `ip link set {iface} up`)")]
    InterfaceDown {
        /// Interface.
        iface: String,
    },
    /// Other socket I/O failure.
    #[error("I/O error on CAN interface '{iface}' while {op}: {source}")]
    Io {
        /// Interface.
        iface: String,
        /// "sending" or "receiving".
        op: &'static str,
        /// The OS error.
        source: io::Error,
    },
}

/// A connection to a CAN bus: real SocketCAN or the in-process bus. See the module docs for
/// why this is an enum.
#[cfg(feature = "tokio")]
#[derive(Debug)]
pub enum Bus {
    /// A SocketCAN raw socket (Linux only).
    #[cfg(all(target_os = "linux", feature = "socketcan"))]
    Socket(SocketCanBus),
    /// An endpoint of an [`InProcessBus`].
    InProcess(InProcessEndpoint),
}

#[cfg(feature = "tokio")]
impl Bus {
    /// Opens a SocketCAN interface with default options.
    #[cfg(all(target_os = "linux", feature = "socketcan"))]
    pub fn socketcan(iface: &str) -> Result<Self, BusError> {
        SocketCanBus::open(iface).map(Bus::Socket)
    }

    /// Sends one frame. SocketCAN retries a full transmit queue until its send timeout; the
    /// in-process bus fails only when a test asked it to
    /// ([`InProcessEndpoint::tx_refusals`]).
    pub async fn send(&self, frame: &CanFrame) -> Result<(), BusError> {
        match self {
            #[cfg(all(target_os = "linux", feature = "socketcan"))]
            Bus::Socket(s) => s.send(frame).await,
            Bus::InProcess(e) => e.try_send(frame),
        }
    }

    /// Waits for the next event (frame or bus condition). Cancel-safe, so it can sit in a
    /// `tokio::select!` next to a deadline.
    pub async fn recv(&self) -> Result<BusEvent, BusError> {
        match self {
            #[cfg(all(target_os = "linux", feature = "socketcan"))]
            Bus::Socket(s) => s.recv().await,
            Bus::InProcess(e) => Ok(e.recv().await),
        }
    }

    /// Frames the kernel dropped from this endpoint's receive queue because it was full
    /// ([`SocketCanBus::kernel_drops`]); `None` for the in-process bus, whose queues are
    /// unbounded and drop nothing.
    pub fn kernel_drops(&self) -> Option<Result<u64, BusError>> {
        match self {
            #[cfg(all(target_os = "linux", feature = "socketcan"))]
            Bus::Socket(s) => Some(s.kernel_drops()),
            Bus::InProcess(_) => None,
        }
    }

    /// Replaces the acceptance filters.
    pub fn set_filters(&self, filters: &[IdFilter]) -> Result<(), BusError> {
        match self {
            #[cfg(all(target_os = "linux", feature = "socketcan"))]
            Bus::Socket(s) => s.set_filters(filters),
            Bus::InProcess(e) => {
                e.set_filters(filters);
                Ok(())
            }
        }
    }

    /// Enables or disables receiving own frames.
    pub fn set_recv_own(&self, on: bool) -> Result<(), BusError> {
        match self {
            #[cfg(all(target_os = "linux", feature = "socketcan"))]
            Bus::Socket(s) => s.set_recv_own(on),
            Bus::InProcess(e) => {
                e.set_recv_own(on);
                Ok(())
            }
        }
    }

    /// A name for messages: the interface name, or the endpoint name.
    pub fn name(&self) -> String {
        match self {
            #[cfg(all(target_os = "linux", feature = "socketcan"))]
            Bus::Socket(s) => s.interface().to_owned(),
            Bus::InProcess(e) => e.name(),
        }
    }
}

#[cfg(feature = "tokio")]
impl From<InProcessEndpoint> for Bus {
    fn from(e: InProcessEndpoint) -> Self {
        Bus::InProcess(e)
    }
}

#[cfg(all(target_os = "linux", feature = "socketcan"))]
impl From<SocketCanBus> for Bus {
    fn from(s: SocketCanBus) -> Self {
        Bus::Socket(s)
    }
}

#[cfg(all(test, feature = "tokio"))]
mod tests {
    use super::*;

    /// Generic caller code: an echo node that works on either kind of bus.
    async fn echo_once(bus: &Bus) -> Result<(), BusError> {
        if let BusEvent::Frame { frame, .. } = bus.recv().await? {
            let reply = CanFrame::new(frame.id() + 1, frame.data()).unwrap();
            bus.send(&reply).await?;
        }
        Ok(())
    }

    #[tokio::test]
    async fn enum_is_usable_generically() {
        let hub = InProcessBus::new();
        let a: Bus = hub.endpoint("master").into();
        let b: Bus = hub.endpoint("drive").into();
        a.send(&CanFrame::new(0x600, &[0x40]).unwrap())
            .await
            .unwrap();
        echo_once(&b).await.unwrap();
        match a.recv().await.unwrap() {
            BusEvent::Frame { frame, .. } => assert_eq!(frame.id(), 0x601),
            e => panic!("{e:?}"),
        }
        a.set_filters(&[IdFilter::exact(0x700)]).unwrap();
        a.set_recv_own(false).unwrap();
        assert_eq!(b.name(), "drive");
    }
}
