//! Linux SocketCAN through the `socketcan` crate's tokio socket.
//!
//! The socket is opened in CAN FD mode (`CAN_RAW_FD_FRAMES`) even though urcan sends only
//! classic frames: a classic socket would never see FD frames from a foreign device, and the
//! design rule is that frames the core cannot represent are reported, not invisible.

use std::collections::VecDeque;
use std::io;
use std::sync::Mutex;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use socketcan::tokio::CanFdSocket as AsyncFdSocket;
use socketcan::{
    CanAnyFrame, CanDataFrame, CanFilter, EmbeddedFrame, Frame, Socket, SocketOptions, StandardId,
};

use super::candump::raw_text;
use super::event::{decode_error_frame, err_class, BusErrorKind, BusEvent, UnsupportedKind};
use super::filter::IdFilter;
use super::BusError;
use crate::canopen::CanFrame;

/// `SO_MEMINFO` (include/uapi/asm-generic/socket.h; the value of every architecture urcan
/// builds for — alpha, mips, parisc and sparc number it differently). The libc crate does not
/// export it.
const SO_MEMINFO: libc::c_int = 55;
/// Fields of the `SO_MEMINFO` array (`SK_MEMINFO_VARS`, linux/sock_diag.h), the last of which
/// is `SK_MEMINFO_DROPS`.
const SK_MEMINFO_VARS: usize = 9;

/// `CAN_EFF_FLAG`: set in the id word of extended frames (and used in filter masks).
const CAN_EFF_FLAG: u32 = 0x8000_0000;

/// How a [`SocketCanBus`] is set up when opened.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SocketCanOptions {
    /// Receive this socket's own transmitted frames (`CAN_RAW_RECV_OWN_MSGS`). Off by default:
    /// a master does not want its own SYNC back. Other sockets on the host (candump, the
    /// emulator) see the frames regardless.
    pub recv_own: bool,
    /// Kernel acceptance filters; the default accepts everything.
    pub filters: Vec<IdFilter>,
    /// Error classes to receive as error frames (`CAN_RAW_ERR_FILTER`, `CAN_ERR_*` bits).
    /// Default: all of them, because a bus-off that nobody hears is how drives "hang".
    pub error_mask: u32,
    /// How long `send` keeps retrying while the transmit queue is full (`ENOBUFS`) before it
    /// reports [`BusError::TxBufferFull`]. Default 100 ms: 50 cycles at 500 Hz; a queue that
    /// stays full that long means the bus is saturated or nobody acknowledges, and the caller
    /// must hear about it rather than wait.
    pub send_timeout: Duration,
}

impl Default for SocketCanOptions {
    fn default() -> Self {
        Self {
            recv_own: false,
            filters: vec![IdFilter::ACCEPT_ALL],
            error_mask: err_class::CAN_ERR_MASK,
            send_timeout: Duration::from_millis(100),
        }
    }
}

/// A SocketCAN raw socket bound to one interface.
///
/// `send` and `recv` take `&self`, so one socket can be shared by a sending and a receiving
/// task (CAN_RAW sockets are safe for that; each frame is read by exactly one reader).
/// Must be opened inside a tokio runtime with I/O enabled.
#[derive(Debug)]
pub struct SocketCanBus {
    iface: String,
    sock: AsyncFdSocket,
    /// Events decoded from one kernel frame but not yet handed out (an error frame can report
    /// several conditions at once).
    pending: Mutex<VecDeque<BusEvent>>,
    send_timeout: Duration,
}

impl SocketCanBus {
    /// Opens `iface` with [`SocketCanOptions::default`].
    pub fn open(iface: &str) -> Result<Self, BusError> {
        Self::open_with(iface, &SocketCanOptions::default())
    }

    /// Opens `iface` and applies `opts`. The error names the interface and the likely cause:
    /// no such interface (with the commands to create a vcan), a kernel without CAN, an
    /// interface that is not CAN, or no tokio runtime.
    pub fn open_with(iface: &str, opts: &SocketCanOptions) -> Result<Self, BusError> {
        if tokio::runtime::Handle::try_current().is_err() {
            return Err(BusError::NoRuntime {
                iface: iface.to_owned(),
            });
        }
        let sock = AsyncFdSocket::open(iface).map_err(|e| classify_open_error(iface, e))?;
        let bus = Self {
            iface: iface.to_owned(),
            sock,
            pending: Mutex::new(VecDeque::new()),
            send_timeout: opts.send_timeout,
        };
        bus.set_recv_own(opts.recv_own)?;
        bus.set_filters(&opts.filters)?;
        bus.set_error_mask(opts.error_mask)?;
        // Kernel receive timestamps, as candump uses; without them we fall back to the time
        // of reading, which is later and jittery, so a failure here is not fatal.
        if let Err(e) = bus.sock.set_recv_timestamp(true) {
            tracing::warn!(iface, error = %e, "no kernel receive timestamps; using read time");
        }
        Ok(bus)
    }

    /// The interface name.
    pub fn interface(&self) -> &str {
        &self.iface
    }

    fn configure(&self, what: &'static str, r: io::Result<()>) -> Result<(), BusError> {
        r.map_err(|source| BusError::Configure {
            iface: self.iface.clone(),
            what,
            source,
        })
    }

    /// Replaces the kernel acceptance filters (`CAN_RAW_FILTER`). Filters match standard
    /// identifiers only; an empty list receives no frames at all (error frames still come
    /// through the error mask).
    pub fn set_filters(&self, filters: &[IdFilter]) -> Result<(), BusError> {
        let k: Vec<CanFilter> = filters.iter().map(|f| kernel_filter(*f)).collect();
        let r = if k.is_empty() {
            self.sock.set_filter_drop_all()
        } else if filters.contains(&IdFilter::ACCEPT_ALL) {
            // Truly everything, extended frames included, so foreign traffic is reported.
            self.sock.set_filter_accept_all()
        } else {
            self.sock.set_filters(&k)
        };
        self.configure("acceptance filters (CAN_RAW_FILTER)", r)
    }

    /// Enables or disables receiving own frames (`CAN_RAW_RECV_OWN_MSGS`).
    pub fn set_recv_own(&self, on: bool) -> Result<(), BusError> {
        let r = self.sock.set_recv_own_msgs(on);
        self.configure("own-frame loopback (CAN_RAW_RECV_OWN_MSGS)", r)
    }

    /// Sets which error classes arrive as error frames (`CAN_RAW_ERR_FILTER`).
    pub fn set_error_mask(&self, mask: u32) -> Result<(), BusError> {
        let r = self.sock.set_error_filter(mask & err_class::CAN_ERR_MASK);
        self.configure("error mask (CAN_RAW_ERR_FILTER)", r)
    }

    /// Sends one frame. A full transmit queue (`ENOBUFS`, which vcan and many drivers return
    /// instead of blocking) is retried with exponential backoff from 50 µs to 5 ms until
    /// `send_timeout`; a socket that is merely not writable is awaited by the reactor.
    pub async fn send(&self, frame: &CanFrame) -> Result<(), BusError> {
        let out = to_socketcan(frame);
        let start = tokio::time::Instant::now();
        let mut backoff = Duration::from_micros(50);
        loop {
            match self.sock.write_frame(&out).await {
                Ok(()) => return Ok(()),
                Err(e) if e.raw_os_error() == Some(libc::ENOBUFS) => {
                    let waited = start.elapsed();
                    if waited >= self.send_timeout {
                        return Err(BusError::TxBufferFull {
                            iface: self.iface.clone(),
                            frame: *frame,
                            waited,
                        });
                    }
                    tokio::time::sleep(backoff).await;
                    backoff = (backoff * 2).min(Duration::from_millis(5));
                }
                Err(e) if e.raw_os_error() == Some(libc::ENETDOWN) => {
                    return Err(BusError::InterfaceDown {
                        iface: self.iface.clone(),
                    })
                }
                Err(source) => {
                    return Err(BusError::Io {
                        iface: self.iface.clone(),
                        op: "sending",
                        source,
                    })
                }
            }
        }
    }

    /// Waits for the next event: a frame, a decoded error-frame condition, or a report of a
    /// frame the core cannot represent. Cancel-safe.
    pub async fn recv(&self) -> Result<BusEvent, BusError> {
        loop {
            if let Some(ev) = self.pending_lock().pop_front() {
                return Ok(ev);
            }
            let (frame, ts) = match self.sock.read_frame_with_timestamps().await {
                Ok(x) => x,
                Err(e) if e.raw_os_error() == Some(libc::ENETDOWN) => {
                    return Err(BusError::InterfaceDown {
                        iface: self.iface.clone(),
                    })
                }
                Err(source) => {
                    return Err(BusError::Io {
                        iface: self.iface.clone(),
                        op: "receiving",
                        source,
                    })
                }
            };
            let when = ts.socket.unwrap_or_else(SystemTime::now);
            let timestamp_us = when
                .duration_since(UNIX_EPOCH)
                .map(|d| u64::try_from(d.as_micros()).unwrap_or(u64::MAX))
                .unwrap_or(0);
            let mut events = events_from_socketcan(&frame, timestamp_us);
            if events.len() == 1 {
                return Ok(events.remove(0));
            }
            self.pending_lock().extend(events);
        }
    }

    /// Frames the kernel has dropped from this socket's receive queue since it was opened,
    /// because the queue was full (the reader fell behind). This is the socket's `sk_drops`
    /// counter — the number `SO_RXQ_OVFL` attaches to each received message — read with
    /// `getsockopt(SO_MEMINFO)`, so it costs one syscall when asked and nothing per frame.
    /// A dropped frame is lost without trace otherwise: an SDO request that never gets an
    /// answer, a SYNC whose TPDOs never go out.
    pub fn kernel_drops(&self) -> Result<u64, BusError> {
        use std::os::fd::AsRawFd;
        let mut info = [0u32; SK_MEMINFO_VARS];
        let mut len = std::mem::size_of_val(&info) as libc::socklen_t;
        // SAFETY: `info` is a writable buffer of `len` bytes that outlives the call, and the
        // descriptor belongs to the open socket `self.sock`.
        let rc = unsafe {
            libc::getsockopt(
                self.sock.as_raw_fd(),
                libc::SOL_SOCKET,
                SO_MEMINFO,
                info.as_mut_ptr().cast(),
                &mut len,
            )
        };
        if rc != 0 {
            return Err(BusError::Configure {
                iface: self.iface.clone(),
                what: "the receive-drop counter (SO_MEMINFO)",
                source: io::Error::last_os_error(),
            });
        }
        let drops = libc::SK_MEMINFO_DROPS as usize;
        if (len as usize) < (drops + 1) * std::mem::size_of::<u32>() {
            return Err(BusError::Configure {
                iface: self.iface.clone(),
                what: "the receive-drop counter (SO_MEMINFO: kernel returned too few fields)",
                source: io::Error::from(io::ErrorKind::InvalidData),
            });
        }
        Ok(u64::from(info[drops]))
    }

    /// Sets the socket's receive buffer (`SO_RCVBUF`; the kernel doubles it and applies its
    /// minimum). Tests use a small one to make the kernel drop frames on purpose.
    pub fn set_receive_buffer(&self, bytes: usize) -> Result<(), BusError> {
        use std::os::fd::AsRawFd;
        let v = libc::c_int::try_from(bytes).unwrap_or(libc::c_int::MAX);
        // SAFETY: `v` is a live c_int of the size passed; the descriptor is open.
        let rc = unsafe {
            libc::setsockopt(
                self.sock.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_RCVBUF,
                (&v as *const libc::c_int).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            )
        };
        let r = if rc == 0 {
            Ok(())
        } else {
            Err(io::Error::last_os_error())
        };
        self.configure("the receive buffer (SO_RCVBUF)", r)
    }

    fn pending_lock(&self) -> std::sync::MutexGuard<'_, VecDeque<BusEvent>> {
        self.pending.lock().unwrap_or_else(|p| p.into_inner())
    }
}

fn kernel_filter(f: IdFilter) -> CanFilter {
    // EFF flag in the mask: a standard-id filter must not pass extended frames whose low bits
    // happen to match. RTR is left out of the mask so a remote request for a watched id is
    // still received (and reported).
    CanFilter::new(u32::from(f.id), u32::from(f.mask) | CAN_EFF_FLAG)
}

fn to_socketcan(frame: &CanFrame) -> CanDataFrame {
    // `CanFrame` guarantees id <= 0x7FF and len <= 8, which are exactly the conditions under
    // which these constructors return Some; the fallback is unreachable but not a panic.
    StandardId::new(frame.id())
        .and_then(|id| CanDataFrame::new(id, frame.data()))
        .unwrap_or_default()
}

/// Converts one frame read from a SocketCAN socket into bus events: a data frame with an
/// 11-bit id becomes [`BusEvent::Frame`], an error frame becomes one event per condition it
/// reports, anything else an [`BusErrorKind::Unsupported`] naming the frame.
pub fn events_from_socketcan(frame: &CanAnyFrame, timestamp_us: u64) -> Vec<BusEvent> {
    let unsupported = |kind, description| {
        vec![BusEvent::Error(BusErrorKind::Unsupported {
            kind,
            description,
        })]
    };
    match frame {
        CanAnyFrame::Normal(f) => {
            if f.is_extended() {
                return unsupported(
                    UnsupportedKind::Extended,
                    raw_text(f.raw_id(), true, None, f.data()),
                );
            }
            match CanFrame::new(f.raw_id() as u16, f.data()) {
                Ok(frame) => vec![BusEvent::Frame {
                    frame,
                    timestamp_us,
                }],
                // Unreachable for a standard data frame; reported rather than dropped.
                Err(e) => unsupported(UnsupportedKind::Extended, e.to_string()),
            }
        }
        CanAnyFrame::Remote(f) => {
            let id = if f.is_extended() {
                format!("{:08X}", f.raw_id())
            } else {
                format!("{:03X}", f.raw_id())
            };
            unsupported(UnsupportedKind::Remote, format!("{id}#R{}", f.dlc()))
        }
        CanAnyFrame::Error(f) => decode_error_frame(f.id_word(), f.data())
            .into_iter()
            .map(BusEvent::Error)
            .collect(),
        CanAnyFrame::Fd(f) => unsupported(
            UnsupportedKind::Fd,
            raw_text(
                f.raw_id(),
                f.is_extended(),
                Some(f.flags().bits()),
                f.data(),
            ),
        ),
    }
}

/// Turns an open failure into the error a person can act on.
fn classify_open_error(iface: &str, source: io::Error) -> BusError {
    let iface_s = iface.to_owned();
    match source.raw_os_error() {
        Some(libc::EAFNOSUPPORT) | Some(libc::EPROTONOSUPPORT) => BusError::NoKernelCan {
            iface: iface_s,
            source,
        },
        Some(libc::ENODEV) | Some(libc::ENXIO) => {
            // if_nametoindex fails before any CAN socket exists, so probe CAN support on
            // its own: a CAN_RAW socket bound to "any interface" (index 0).
            if let Err(probe) = socketcan::CanSocket::open_iface(0) {
                if matches!(
                    probe.raw_os_error(),
                    Some(libc::EAFNOSUPPORT) | Some(libc::EPROTONOSUPPORT)
                ) {
                    return BusError::NoKernelCan {
                        iface: iface_s,
                        source: probe,
                    };
                }
            }
            if std::path::Path::new("/sys/class/net").join(iface).exists() {
                BusError::NotCan {
                    iface: iface_s,
                    source,
                }
            } else {
                BusError::NoSuchInterface {
                    iface: iface_s,
                    source,
                }
            }
        }
        _ => BusError::Open {
            iface: iface_s,
            source,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use socketcan::{CanErrorFrame, CanFdFrame, CanRemoteFrame, ExtendedId};

    #[test]
    fn data_frame_becomes_a_frame_event() {
        let f = to_socketcan(&CanFrame::new(0x181, &[1, 2, 3]).unwrap());
        let ev = events_from_socketcan(&CanAnyFrame::Normal(f), 42);
        assert_eq!(
            ev,
            vec![BusEvent::Frame {
                frame: CanFrame::new(0x181, &[1, 2, 3]).unwrap(),
                timestamp_us: 42
            }]
        );
    }

    #[test]
    fn constructed_error_frame_decodes() {
        let e = CanErrorFrame::new_error(
            err_class::CRTL | err_class::BUSOFF,
            &[0, 0x20, 0, 0, 0, 0, 0, 0],
        )
        .unwrap();
        let ev = events_from_socketcan(&CanAnyFrame::Error(e), 0);
        assert_eq!(
            ev,
            vec![
                BusEvent::Error(BusErrorKind::Controller(super::super::ControllerStatus(
                    0x20
                ))),
                BusEvent::Error(BusErrorKind::BusOff),
            ]
        );
    }

    #[test]
    fn unrepresentable_frames_are_reported() {
        let ext = CanDataFrame::new(ExtendedId::new(0x1ABC_DEF0).unwrap(), &[0xAA]).unwrap();
        let ev = events_from_socketcan(&CanAnyFrame::Normal(ext), 0);
        assert_eq!(
            ev,
            vec![BusEvent::Error(BusErrorKind::Unsupported {
                kind: UnsupportedKind::Extended,
                description: "1ABCDEF0#AA".into()
            })]
        );
        let rtr = CanRemoteFrame::new_remote(StandardId::new(0x701).unwrap(), 1).unwrap();
        let ev = events_from_socketcan(&CanAnyFrame::Remote(rtr), 0);
        assert!(
            matches!(&ev[0], BusEvent::Error(BusErrorKind::Unsupported { kind: UnsupportedKind::Remote, description }) if description == "701#R1"),
            "{ev:?}"
        );
        let fd = CanFdFrame::new(StandardId::new(0x123).unwrap(), &[0u8; 12]).unwrap();
        let ev = events_from_socketcan(&CanAnyFrame::Fd(fd), 0);
        assert!(
            matches!(&ev[0], BusEvent::Error(BusErrorKind::Unsupported { kind: UnsupportedKind::Fd, description }) if description.starts_with("123##")),
            "{ev:?}"
        );
    }

    #[test]
    fn kernel_filters_exclude_extended_frames() {
        let k = kernel_filter(IdFilter::exact(0x181));
        let raw: &libc::can_filter = k.as_ref();
        assert_eq!(raw.can_id, 0x181);
        assert_eq!(raw.can_mask, 0x7FF | CAN_EFF_FLAG);
    }

    #[test]
    fn open_without_runtime_is_an_error_not_a_panic() {
        let e = SocketCanBus::open("vcan0").unwrap_err();
        assert!(matches!(e, BusError::NoRuntime { .. }), "{e}");
    }

    #[tokio::test]
    async fn open_missing_interface_names_it_and_the_cause() {
        let e = SocketCanBus::open("urcan-nonexistent0").unwrap_err();
        let msg = e.to_string();
        eprintln!("{msg}");
        assert!(msg.contains("urcan-nonexistent0"), "{msg}");
        assert!(
            matches!(
                e,
                BusError::NoKernelCan { .. } | BusError::NoSuchInterface { .. }
            ),
            "{msg}"
        );
        if matches!(e, BusError::NoKernelCan { .. }) {
            assert!(msg.contains("scripts/vcan-tests.sh"), "{msg}");
        }
    }

    #[test]
    fn eafnosupport_is_kernel_without_can() {
        let e = classify_open_error("vcan0", io::Error::from_raw_os_error(libc::EAFNOSUPPORT));
        assert!(matches!(e, BusError::NoKernelCan { .. }));
        assert!(e
            .to_string()
            .contains("the kernel has no CAN support: see scripts/vcan-tests.sh"));
    }
}
