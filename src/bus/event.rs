//! What a bus hands to its reader: frames, and everything else that happened on the wire.
//!
//! CAN controllers report more than frames: error frames, bus-off, error-passive transitions,
//! receive overflows. The CANopen layers must see those (a drive that went bus-off is not the
//! same as a drive that stopped answering), so they are events in the same stream as frames,
//! never panics and never silently dropped. The same goes for frames the core cannot represent
//! (extended identifiers, remote frames, CAN FD): they are reported with a description, so a
//! foreign device on the bus is visible instead of mysteriously ignored.

use std::fmt;

use crate::canopen::CanFrame;

/// One thing received from a bus.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BusEvent {
    /// A classic base frame, with the time it was received.
    Frame {
        /// The frame.
        frame: CanFrame,
        /// Receive time in microseconds on the bus's own clock: wall-clock µs since the UNIX
        /// epoch for SocketCAN (the kernel's receive timestamp, as `candump -L` prints it),
        /// µs since the bus was created for the in-process bus. Compare timestamps only
        /// between events from the same bus.
        timestamp_us: u64,
    },
    /// Anything that is not a representable frame: a controller/bus condition or a frame the
    /// core has no type for.
    Error(BusErrorKind),
}

/// Kinds of frame that exist on CAN but not in the CANopen core's [`CanFrame`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum UnsupportedKind {
    /// 29-bit identifier (CAN 2.0B).
    Extended,
    /// Remote transmission request.
    Remote,
    /// CAN FD frame.
    Fd,
}

impl fmt::Display for UnsupportedKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            UnsupportedKind::Extended => "extended-id frame",
            UnsupportedKind::Remote => "remote (RTR) frame",
            UnsupportedKind::Fd => "CAN FD frame",
        })
    }
}

/// Controller status bits of a SocketCAN error frame (`data[1]`, `CAN_ERR_CRTL_*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct ControllerStatus(pub u8);

impl ControllerStatus {
    /// RX buffer overflow: frames were lost in the controller.
    pub const RX_OVERFLOW: u8 = 0x01;
    /// TX buffer overflow.
    pub const TX_OVERFLOW: u8 = 0x02;
    /// Receive error counter reached the warning level (≥ 96).
    pub const RX_WARNING: u8 = 0x04;
    /// Transmit error counter reached the warning level (≥ 96).
    pub const TX_WARNING: u8 = 0x08;
    /// Receive error counter reached error-passive (≥ 128).
    pub const RX_PASSIVE: u8 = 0x10;
    /// Transmit error counter reached error-passive (≥ 128).
    pub const TX_PASSIVE: u8 = 0x20;
    /// Recovered to error-active.
    pub const ACTIVE: u8 = 0x40;

    const NAMES: [(u8, &'static str); 7] = [
        (Self::RX_OVERFLOW, "RX buffer overflow"),
        (Self::TX_OVERFLOW, "TX buffer overflow"),
        (Self::RX_WARNING, "RX error warning"),
        (Self::TX_WARNING, "TX error warning"),
        (Self::RX_PASSIVE, "RX error passive"),
        (Self::TX_PASSIVE, "TX error passive"),
        (Self::ACTIVE, "back to error active"),
    ];

    /// True when every bit of `flag` is set.
    pub fn contains(self, flag: u8) -> bool {
        self.0 & flag == flag
    }
}

impl fmt::Display for ControllerStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0 == 0 {
            return f.write_str("unspecified");
        }
        let mut first = true;
        for (bit, name) in Self::NAMES {
            if self.0 & bit != 0 {
                if !first {
                    f.write_str(", ")?;
                }
                f.write_str(name)?;
                first = false;
            }
        }
        let unknown = self.0 & !0x7F;
        if unknown != 0 {
            if !first {
                f.write_str(", ")?;
            }
            write!(f, "unknown bits 0x{unknown:02X}")?;
        }
        Ok(())
    }
}

/// Protocol violation details of a SocketCAN error frame (`data[2]` type bits, `data[3]`
/// location code, `CAN_ERR_PROT_*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct ProtocolViolation {
    /// `CAN_ERR_PROT_*` type bits.
    pub kind: u8,
    /// `CAN_ERR_PROT_LOC_*` location code.
    pub location: u8,
}

impl ProtocolViolation {
    const KINDS: [(u8, &'static str); 8] = [
        (0x01, "single bit error"),
        (0x02, "frame format error"),
        (0x04, "bit stuffing error"),
        (0x08, "unable to send dominant bit"),
        (0x10, "unable to send recessive bit"),
        (0x20, "bus overload"),
        (0x40, "active error announcement"),
        (0x80, "error on transmission"),
    ];

    /// Name of the bit position where the violation happened (`CAN_ERR_PROT_LOC_*`).
    pub fn location_name(&self) -> &'static str {
        match self.location {
            0x00 => "unspecified location",
            0x03 => "start of frame",
            0x02 => "ID bits 28-21",
            0x06 => "ID bits 20-18",
            0x04 => "substitute RTR",
            0x05 => "identifier extension",
            0x07 => "ID bits 17-13",
            0x0F => "ID bits 12-5",
            0x0E => "ID bits 4-0",
            0x0C => "RTR bit",
            0x0D => "reserved bit 1",
            0x09 => "reserved bit 0",
            0x0B => "data length code",
            0x0A => "data section",
            0x08 => "CRC sequence",
            0x18 => "CRC delimiter",
            0x19 => "ACK slot",
            0x1B => "ACK delimiter",
            0x1A => "end of frame",
            0x12 => "intermission",
            _ => "unknown location",
        }
    }
}

impl fmt::Display for ProtocolViolation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut first = true;
        for (bit, name) in Self::KINDS {
            if self.kind & bit != 0 {
                if !first {
                    f.write_str(", ")?;
                }
                f.write_str(name)?;
                first = false;
            }
        }
        if first {
            f.write_str("unspecified violation")?;
        }
        write!(f, " at {}", self.location_name())?;
        if self.location_name() == "unknown location" {
            write!(f, " (0x{:02X})", self.location)?;
        }
        Ok(())
    }
}

/// A bus or controller condition, or a received frame the core cannot represent.
///
/// The SocketCAN variants follow `linux/can/error.h`; one kernel error frame can carry
/// several classes at once and then decodes to several kinds (see [`decode_error_frame`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum BusErrorKind {
    /// The controller gave up transmitting a frame (`CAN_ERR_TX_TIMEOUT`).
    #[error("transmit timeout in the CAN controller")]
    TxTimeout,
    /// Arbitration lost (`CAN_ERR_LOSTARB`); `bit` is the bit position if the driver knows it.
    #[error("lost arbitration{}", .bit.map(|b| format!(" at bit {b}")).unwrap_or_default())]
    LostArbitration {
        /// Bit position, if known.
        bit: Option<u8>,
    },
    /// Controller status change (`CAN_ERR_CRTL`): warning / passive levels, buffer overflows.
    #[error("CAN controller problem: {0}")]
    Controller(ControllerStatus),
    /// Protocol violation seen by the controller (`CAN_ERR_PROT`).
    #[error("CAN protocol violation: {0}")]
    Protocol(ProtocolViolation),
    /// Transceiver problem (`CAN_ERR_TRX`), raw `CAN_ERR_TRX_*` status byte.
    #[error("CAN transceiver problem (status 0x{status:02X}): check wiring and termination")]
    Transceiver {
        /// `data[4]` of the error frame.
        status: u8,
    },
    /// No other node acknowledged a transmitted frame (`CAN_ERR_ACK`): nobody else is on the
    /// bus, or the bit rate is wrong.
    #[error("no acknowledgement on transmission: no other node on the bus, or wrong bit rate")]
    NoAck,
    /// The controller went bus-off (`CAN_ERR_BUSOFF`): it no longer sends or receives until
    /// restarted.
    #[error("controller is bus-off (too many transmit errors); it needs a restart")]
    BusOff,
    /// Generic bus error (`CAN_ERR_BUSERROR`).
    #[error("CAN bus error")]
    BusError,
    /// The controller was restarted after bus-off (`CAN_ERR_RESTARTED`).
    #[error("CAN controller restarted")]
    Restarted,
    /// Error counters reported with an error frame (`CAN_ERR_CNT`, kernel ≥ 5.x).
    #[error("error counters: TX {tx}, RX {rx}")]
    ErrorCounters {
        /// Transmit error counter.
        tx: u8,
        /// Receive error counter.
        rx: u8,
    },
    /// Error class bits this code does not know.
    #[error("unknown CAN error class bits 0x{bits:08X}")]
    UnknownErrorClass {
        /// The unknown bits of the error frame's id word.
        bits: u32,
    },
    /// A frame was received that the core's [`CanFrame`] cannot represent.
    #[error("received a {kind} the CANopen core cannot represent: {description}")]
    Unsupported {
        /// What kind of frame it was.
        kind: UnsupportedKind,
        /// The frame in candump notation, e.g. `1ABCDEF0#0011` or `123#R`.
        description: String,
    },
    /// The endpoint's receive queue was full and frames were lost.
    #[error("receive queue overflow: {dropped} frame(s) lost because the reader fell behind")]
    RxOverflow {
        /// Frames lost since the last report.
        dropped: u64,
    },
}

/// Error-class bits of a SocketCAN error frame's id word (`CAN_ERR_*`, `linux/can/error.h`).
pub mod err_class {
    /// Error flag in the id word of an error frame.
    pub const CAN_ERR_FLAG: u32 = 0x2000_0000;
    /// Mask of the error-class bits.
    pub const CAN_ERR_MASK: u32 = 0x1FFF_FFFF;
    /// TX timeout.
    pub const TX_TIMEOUT: u32 = 0x001;
    /// Lost arbitration (data\[0\]).
    pub const LOSTARB: u32 = 0x002;
    /// Controller problems (data\[1\]).
    pub const CRTL: u32 = 0x004;
    /// Protocol violations (data\[2\], data\[3\]).
    pub const PROT: u32 = 0x008;
    /// Transceiver status (data\[4\]).
    pub const TRX: u32 = 0x010;
    /// No ACK on transmission.
    pub const ACK: u32 = 0x020;
    /// Bus off.
    pub const BUSOFF: u32 = 0x040;
    /// Bus error.
    pub const BUSERROR: u32 = 0x080;
    /// Controller restarted.
    pub const RESTARTED: u32 = 0x100;
    /// TX/RX error counters in data\[6\], data\[7\].
    pub const CNT: u32 = 0x200;
    /// Every class this module decodes.
    pub const KNOWN: u32 = 0x3FF;
}

/// Decodes a SocketCAN error frame (id word with or without `CAN_ERR_FLAG`, and its 8 data
/// bytes; shorter data is zero-padded) into every condition it reports, in the order of the
/// class bits.
///
/// Pure and OS-independent, so it is tested everywhere and also used by the candump reader
/// for logged error frames. Never returns an empty list: an error frame with no class bits
/// decodes to an [`BusErrorKind::UnknownErrorClass`] with bits 0.
pub fn decode_error_frame(id_word: u32, data: &[u8]) -> Vec<BusErrorKind> {
    use err_class::*;
    let mut d = [0u8; 8];
    let n = data.len().min(8);
    d[..n].copy_from_slice(&data[..n]);
    let bits = id_word & CAN_ERR_MASK;
    let mut out = Vec::new();
    if bits & TX_TIMEOUT != 0 {
        out.push(BusErrorKind::TxTimeout);
    }
    if bits & LOSTARB != 0 {
        // data[0] = 0 means "unspecified" in error.h.
        out.push(BusErrorKind::LostArbitration {
            bit: (d[0] != 0).then_some(d[0]),
        });
    }
    if bits & CRTL != 0 {
        out.push(BusErrorKind::Controller(ControllerStatus(d[1])));
    }
    if bits & PROT != 0 {
        out.push(BusErrorKind::Protocol(ProtocolViolation {
            kind: d[2],
            location: d[3],
        }));
    }
    if bits & TRX != 0 {
        out.push(BusErrorKind::Transceiver { status: d[4] });
    }
    if bits & ACK != 0 {
        out.push(BusErrorKind::NoAck);
    }
    if bits & BUSOFF != 0 {
        out.push(BusErrorKind::BusOff);
    }
    if bits & BUSERROR != 0 {
        out.push(BusErrorKind::BusError);
    }
    if bits & RESTARTED != 0 {
        out.push(BusErrorKind::Restarted);
    }
    if bits & CNT != 0 {
        out.push(BusErrorKind::ErrorCounters { tx: d[6], rx: d[7] });
    }
    let unknown = bits & !KNOWN;
    if unknown != 0 || out.is_empty() {
        out.push(BusErrorKind::UnknownErrorClass { bits: unknown });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decodes_multiple_classes_in_bit_order() {
        let kinds = decode_error_frame(
            err_class::CAN_ERR_FLAG | err_class::CRTL | err_class::BUSOFF | err_class::CNT,
            &[0, ControllerStatus::TX_PASSIVE, 0, 0, 0, 0, 200, 3],
        );
        assert_eq!(
            kinds,
            vec![
                BusErrorKind::Controller(ControllerStatus(ControllerStatus::TX_PASSIVE)),
                BusErrorKind::BusOff,
                BusErrorKind::ErrorCounters { tx: 200, rx: 3 },
            ]
        );
        assert_eq!(
            kinds[0].to_string(),
            "CAN controller problem: TX error passive"
        );
    }

    #[test]
    fn protocol_violation_is_described() {
        let kinds = decode_error_frame(err_class::PROT, &[0, 0, 0x04, 0x0A]);
        assert_eq!(
            kinds[0].to_string(),
            "CAN protocol violation: bit stuffing error at data section"
        );
    }

    #[test]
    fn every_class_bit_decodes() {
        for bit in 0..10 {
            let kinds = decode_error_frame(1 << bit, &[5, 1, 1, 3, 4, 0, 1, 2]);
            assert_eq!(kinds.len(), 1, "bit {bit}");
            assert!(!matches!(kinds[0], BusErrorKind::UnknownErrorClass { .. }));
            assert!(!kinds[0].to_string().is_empty());
        }
        assert_eq!(
            decode_error_frame(err_class::LOSTARB, &[]),
            vec![BusErrorKind::LostArbitration { bit: None }]
        );
    }

    #[test]
    fn unknown_and_empty_classes_are_reported_not_dropped() {
        assert_eq!(
            decode_error_frame(err_class::CAN_ERR_FLAG, &[]),
            vec![BusErrorKind::UnknownErrorClass { bits: 0 }]
        );
        let kinds = decode_error_frame(0x1000 | err_class::ACK, &[]);
        assert_eq!(
            kinds,
            vec![
                BusErrorKind::NoAck,
                BusErrorKind::UnknownErrorClass { bits: 0x1000 }
            ]
        );
    }

    #[test]
    fn controller_status_lists_flags() {
        assert_eq!(ControllerStatus(0).to_string(), "unspecified");
        assert_eq!(
            ControllerStatus(0x81).to_string(),
            "RX buffer overflow, unknown bits 0x80"
        );
    }

    /// Raw error frames as the kernel's CAN drivers emit them (`can_change_state`,
    /// `can_bus_off`, `can_restart`, arbitration and ACK errors): each decodes to its kind.
    #[test]
    fn kernel_error_frames_decode_to_typed_kinds() {
        use err_class::*;
        let f = CAN_ERR_FLAG;
        let st = |b| BusErrorKind::Controller(ControllerStatus(b));
        let cases: Vec<(u32, [u8; 8], Vec<BusErrorKind>)> = vec![
            // Error warning: TX counter 96, RX 10.
            (
                f | CRTL | CNT,
                [0, ControllerStatus::TX_WARNING, 0, 0, 0, 0, 96, 10],
                vec![st(0x08), BusErrorKind::ErrorCounters { tx: 96, rx: 10 }],
            ),
            // Error passive on receive.
            (
                f | CRTL | CNT,
                [0, ControllerStatus::RX_PASSIVE, 0, 0, 0, 0, 0, 128],
                vec![st(0x10), BusErrorKind::ErrorCounters { tx: 0, rx: 128 }],
            ),
            (f | BUSOFF, [0; 8], vec![BusErrorKind::BusOff]),
            (f | RESTARTED, [0; 8], vec![BusErrorKind::Restarted]),
            (
                f | CRTL,
                [0, ControllerStatus::RX_OVERFLOW, 0, 0, 0, 0, 0, 0],
                vec![st(0x01)],
            ),
            (
                f | CRTL,
                [0, ControllerStatus::TX_OVERFLOW, 0, 0, 0, 0, 0, 0],
                vec![st(0x02)],
            ),
            (
                f | LOSTARB,
                [12, 0, 0, 0, 0, 0, 0, 0],
                vec![BusErrorKind::LostArbitration { bit: Some(12) }],
            ),
            // No ACK, reported by most drivers together with a bus error.
            (
                f | ACK | BUSERROR,
                [0; 8],
                vec![BusErrorKind::NoAck, BusErrorKind::BusError],
            ),
        ];
        for (id, data, want) in cases {
            assert_eq!(
                decode_error_frame(id, &data),
                want,
                "0x{id:08X} {data:02X?}"
            );
        }
        assert!(st(0x08).to_string().contains("TX error warning"));
        assert!(st(0x10).to_string().contains("RX error passive"));
    }
}
