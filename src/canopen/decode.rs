//! One entry point that classifies and decodes any frame: for logging, `candump`-style
//! inspection, and fuzzing (it must return an error, never panic, whatever the bytes).
//!
//! LSS frames (0x7E4/0x7E5) are decoded whole. SDO, PDO and TIME frames are returned raw: an SDO needs the client/server state to
//! interpret, a PDO needs its mapping. The SDO module will add a decoded variant here.

use super::cob::{CobKind, NodeId};
use super::emcy::{Emcy, EmcyError};
use super::frame::CanFrame;
use super::heartbeat::{Heartbeat, HeartbeatError};
use super::lss::{self, LssFrame, LssFrameError};
use super::nmt::{NmtCommand, NmtError};
use super::sync::{Sync, SyncError};

/// A classified, and where possible decoded, frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decoded {
    /// NMT module control.
    Nmt(NmtCommand),
    /// SYNC.
    Sync(Sync),
    /// Emergency from a node.
    Emcy(NodeId, Emcy),
    /// Heartbeat or boot-up.
    Heartbeat(Heartbeat),
    /// TIME stamp, undecoded.
    Time(CanFrame),
    /// TPDO `n` of a node (pre-defined connection set), payload undecoded.
    Tpdo(u8, NodeId, CanFrame),
    /// RPDO `n` of a node, payload undecoded.
    Rpdo(u8, NodeId, CanFrame),
    /// SDO response (server → client, 0x580 + n), undecoded.
    SdoTx(NodeId, CanFrame),
    /// SDO request (client → server, 0x600 + n), undecoded.
    SdoRx(NodeId, CanFrame),
    /// LSS (CiA 305, 0x7E5 master → slave, 0x7E4 slave → master).
    Lss(LssFrame),
    /// Not in the pre-defined connection set.
    Unknown(CanFrame),
}

/// Why a frame of a known kind could not be decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Malformed NMT.
    #[error(transparent)]
    Nmt(#[from] NmtError),
    /// Malformed SYNC.
    #[error(transparent)]
    Sync(#[from] SyncError),
    /// Malformed EMCY.
    #[error(transparent)]
    Emcy(#[from] EmcyError),
    /// Malformed heartbeat.
    #[error(transparent)]
    Heartbeat(#[from] HeartbeatError),
    /// Malformed LSS.
    #[error(transparent)]
    Lss(#[from] LssFrameError),
}

/// Classifies `frame` by its COB-ID and decodes the services that need no context.
pub fn decode_any(frame: &CanFrame) -> Result<Decoded, DecodeError> {
    let f = *frame;
    if matches!(f.id(), lss::MASTER_TO_SLAVE | lss::SLAVE_TO_MASTER) {
        return Ok(Decoded::Lss(lss::decode(frame)?));
    }
    Ok(match CobKind::classify(frame.id()) {
        CobKind::Nmt => Decoded::Nmt(NmtCommand::decode(frame)?),
        CobKind::Sync => Decoded::Sync(Sync::decode(frame)?),
        CobKind::Emcy(_) => {
            let (node, e) = Emcy::decode(frame)?;
            Decoded::Emcy(node, e)
        }
        CobKind::Heartbeat(_) => Decoded::Heartbeat(Heartbeat::decode(frame)?),
        CobKind::Time => Decoded::Time(f),
        CobKind::Tpdo(n, node) => Decoded::Tpdo(n, node, f),
        CobKind::Rpdo(n, node) => Decoded::Rpdo(n, node, f),
        CobKind::SdoTx(node) => Decoded::SdoTx(node, f),
        CobKind::SdoRx(node) => Decoded::SdoRx(node, f),
        CobKind::Unknown => Decoded::Unknown(f),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::canopen::nmt::{NmtCommandKind, NmtState};
    use proptest::prelude::*;

    fn frame(id: u16, data: &[u8]) -> CanFrame {
        CanFrame::new(id, data).unwrap()
    }
    fn n(v: u8) -> NodeId {
        NodeId::new(v).unwrap()
    }

    #[test]
    fn classifies_by_hand() {
        assert_eq!(
            decode_any(&frame(0x000, &[0x01, 0x05])),
            Ok(Decoded::Nmt(NmtCommand::to_node(
                NmtCommandKind::Start,
                n(5)
            )))
        );
        assert_eq!(
            decode_any(&frame(0x080, &[])),
            Ok(Decoded::Sync(Sync { counter: None }))
        );
        assert_eq!(
            decode_any(&frame(0x703, &[0x7F])),
            Ok(Decoded::Heartbeat(Heartbeat {
                node: n(3),
                state: NmtState::PreOperational
            }))
        );
        let e = frame(0x082, &[0x10, 0x23, 0x03, 0, 0, 0, 0, 0]);
        assert_eq!(
            decode_any(&e),
            Ok(Decoded::Emcy(n(2), Emcy::new(0x2310, 0x03)))
        );
        let t = frame(0x181, &[1, 2, 3, 4, 5, 6, 7, 8]);
        assert_eq!(decode_any(&t), Ok(Decoded::Tpdo(1, n(1), t)));
        let r = frame(0x206, &[0x0F, 0, 0, 0]);
        assert_eq!(decode_any(&r), Ok(Decoded::Rpdo(1, n(6), r)));
        let s = frame(0x601, &[0x40, 0x41, 0x60, 0, 0, 0, 0, 0]);
        assert_eq!(decode_any(&s), Ok(Decoded::SdoRx(n(1), s)));
        let s = frame(0x581, &[0x4B, 0x41, 0x60, 0, 0x37, 0x02, 0, 0]);
        assert_eq!(decode_any(&s), Ok(Decoded::SdoTx(n(1), s)));
        let lss = frame(0x7E5, &[0x11, 7, 0, 0, 0, 0, 0, 0]);
        assert_eq!(
            decode_any(&lss),
            Ok(Decoded::Lss(LssFrame::Request(
                lss::Request::ConfigureNodeId(7)
            )))
        );
        assert!(matches!(
            decode_any(&frame(0x7E4, &[0x4F])),
            Err(DecodeError::Lss(LssFrameError::WrongLength(1)))
        ));
    }

    #[test]
    fn malformed_is_typed_error() {
        assert!(matches!(
            decode_any(&frame(0x000, &[0x01])),
            Err(DecodeError::Nmt(NmtError::WrongLength(1)))
        ));
        assert!(matches!(
            decode_any(&frame(0x000, &[0x55, 0x01])),
            Err(DecodeError::Nmt(NmtError::ReservedCommand(0x55)))
        ));
        assert!(matches!(
            decode_any(&frame(0x000, &[0x01, 0xFF])),
            Err(DecodeError::Nmt(NmtError::InvalidNode(_)))
        ));
        assert!(matches!(
            decode_any(&frame(0x080, &[1, 2])),
            Err(DecodeError::Sync(SyncError::WrongLength(2)))
        ));
        assert!(matches!(
            decode_any(&frame(0x081, &[1])),
            Err(DecodeError::Emcy(_))
        ));
        assert!(matches!(
            decode_any(&frame(0x701, &[])),
            Err(DecodeError::Heartbeat(_))
        ));
        // Error messages name the node.
        let msg = decode_any(&frame(0x705, &[1, 2])).unwrap_err().to_string();
        assert!(msg.contains("node 5"), "{msg}");
    }

    proptest! {
        #[test]
        fn never_panics(id in 0u16..=0x7FF, data in proptest::collection::vec(any::<u8>(), 0..=8)) {
            let f = CanFrame::new(id, &data).unwrap();
            let _ = decode_any(&f);
        }
    }
}
