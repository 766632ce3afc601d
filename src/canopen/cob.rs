//! COB-IDs of the CiA 301 pre-defined connection set and the node-id newtype.
//!
//! The pre-defined connection set derives every identifier from a 4-bit function code and the
//! 7-bit node id (`id = function << 7 | node`). Classifying an id is therefore pure arithmetic,
//! which is what lets [`crate::canopen::decode_any`] route any frame without configuration.
//! Remapped COB-IDs (written to 0x1400/0x1800 sub 1) are the caller's business: they show up here
//! as whatever the default set says, or [`CobKind::Unknown`].

use std::fmt;

/// NMT module control (master → all), CiA 301 §7.2.8.3.1.
pub const NMT: u16 = 0x000;
/// SYNC (and EMCY base, 0x080 + node).
pub const SYNC: u16 = 0x080;
/// EMCY base: EMCY of node n is `0x080 + n`.
pub const EMCY_BASE: u16 = 0x080;
/// TIME stamp object.
pub const TIME: u16 = 0x100;
/// TPDO1..4 bases (device → master).
pub const TPDO_BASE: [u16; 4] = [0x180, 0x280, 0x380, 0x480];
/// RPDO1..4 bases (master → device).
pub const RPDO_BASE: [u16; 4] = [0x200, 0x300, 0x400, 0x500];
/// SDO server → client (the node answers on 0x580 + n).
pub const SDO_TX_BASE: u16 = 0x580;
/// SDO client → server (requests to the node on 0x600 + n).
pub const SDO_RX_BASE: u16 = 0x600;
/// NMT error control (heartbeat, boot-up, node guarding): 0x700 + n.
pub const HEARTBEAT_BASE: u16 = 0x700;

/// A CANopen node id, 1..=127. Zero is the NMT broadcast address, not a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct NodeId(u8);

/// A value that is not a valid node id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("node id {0} is out of range: CANopen node ids are 1..=127 (0 is broadcast)")]
pub struct InvalidNodeId(pub u32);

impl NodeId {
    /// Smallest valid node id.
    pub const MIN: u8 = 1;
    /// Largest valid node id.
    pub const MAX: u8 = 127;

    /// Checks the range 1..=127.
    pub fn new(id: u8) -> Result<Self, InvalidNodeId> {
        if (Self::MIN..=Self::MAX).contains(&id) {
            Ok(Self(id))
        } else {
            Err(InvalidNodeId(id as u32))
        }
    }

    /// The raw id.
    pub fn get(self) -> u8 {
        self.0
    }
}

impl TryFrom<u8> for NodeId {
    type Error = InvalidNodeId;
    fn try_from(v: u8) -> Result<Self, Self::Error> {
        Self::new(v)
    }
}

impl From<NodeId> for u8 {
    fn from(n: NodeId) -> u8 {
        n.0
    }
}

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "node {}", self.0)
    }
}

/// PDO number 1..=4 of the pre-defined connection set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("PDO number {0} is out of range: the pre-defined connection set has PDO 1..=4")]
pub struct InvalidPdoNumber(pub u8);

fn pdo_index(n: u8) -> Result<usize, InvalidPdoNumber> {
    if (1..=4).contains(&n) {
        Ok(n as usize - 1)
    } else {
        Err(InvalidPdoNumber(n))
    }
}

/// What an 11-bit identifier means in the pre-defined connection set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CobKind {
    /// 0x000.
    Nmt,
    /// 0x080.
    Sync,
    /// 0x081..=0x0FF.
    Emcy(NodeId),
    /// 0x100.
    Time,
    /// TPDO `n` (1..=4) of a node: 0x180/0x280/0x380/0x480 + node.
    Tpdo(u8, NodeId),
    /// RPDO `n` (1..=4) of a node: 0x200/0x300/0x400/0x500 + node.
    Rpdo(u8, NodeId),
    /// SDO response, server → client: 0x580 + node.
    SdoTx(NodeId),
    /// SDO request, client → server: 0x600 + node.
    SdoRx(NodeId),
    /// Heartbeat / boot-up / node guarding: 0x700 + node.
    Heartbeat(NodeId),
    /// Anything else (LSS 0x7E4/0x7E5, node 0 in a per-node range, ids beyond 0x77F, …).
    Unknown,
}

impl CobKind {
    /// Classifies an identifier. Ids above 0x7FF are `Unknown` rather than an error, so this
    /// never fails on bus input.
    pub fn classify(id: u16) -> Self {
        let func = id >> 7;
        let node = NodeId::new((id & 0x7F) as u8).ok();
        match (func, node) {
            (0x0, None) => CobKind::Nmt,
            (0x1, None) => CobKind::Sync,
            (0x1, Some(n)) => CobKind::Emcy(n),
            (0x2, None) => CobKind::Time,
            (0x3, Some(n)) => CobKind::Tpdo(1, n),
            (0x4, Some(n)) => CobKind::Rpdo(1, n),
            (0x5, Some(n)) => CobKind::Tpdo(2, n),
            (0x6, Some(n)) => CobKind::Rpdo(2, n),
            (0x7, Some(n)) => CobKind::Tpdo(3, n),
            (0x8, Some(n)) => CobKind::Rpdo(3, n),
            (0x9, Some(n)) => CobKind::Tpdo(4, n),
            (0xA, Some(n)) => CobKind::Rpdo(4, n),
            (0xB, Some(n)) => CobKind::SdoTx(n),
            (0xC, Some(n)) => CobKind::SdoRx(n),
            (0xE, Some(n)) => CobKind::Heartbeat(n),
            _ => CobKind::Unknown,
        }
    }

    /// The identifier of this kind (inverse of [`CobKind::classify`]); `None` for `Unknown` or
    /// a PDO number outside 1..=4.
    pub fn id(self) -> Option<u16> {
        Some(match self {
            CobKind::Nmt => NMT,
            CobKind::Sync => SYNC,
            CobKind::Time => TIME,
            CobKind::Emcy(n) => emcy_id(n),
            CobKind::Tpdo(p, n) => tpdo_id(p, n).ok()?,
            CobKind::Rpdo(p, n) => rpdo_id(p, n).ok()?,
            CobKind::SdoTx(n) => sdo_tx_id(n),
            CobKind::SdoRx(n) => sdo_rx_id(n),
            CobKind::Heartbeat(n) => heartbeat_id(n),
            CobKind::Unknown => return None,
        })
    }
}

/// EMCY COB-ID of a node: 0x080 + n.
pub fn emcy_id(node: NodeId) -> u16 {
    EMCY_BASE + node.0 as u16
}

/// TPDO `n` (1..=4) COB-ID of a node.
pub fn tpdo_id(n: u8, node: NodeId) -> Result<u16, InvalidPdoNumber> {
    Ok(TPDO_BASE[pdo_index(n)?] + node.0 as u16)
}

/// RPDO `n` (1..=4) COB-ID of a node.
pub fn rpdo_id(n: u8, node: NodeId) -> Result<u16, InvalidPdoNumber> {
    Ok(RPDO_BASE[pdo_index(n)?] + node.0 as u16)
}

/// SDO server → client COB-ID: 0x580 + n.
pub fn sdo_tx_id(node: NodeId) -> u16 {
    SDO_TX_BASE + node.0 as u16
}

/// SDO client → server COB-ID: 0x600 + n.
pub fn sdo_rx_id(node: NodeId) -> u16 {
    SDO_RX_BASE + node.0 as u16
}

/// Heartbeat / boot-up COB-ID: 0x700 + n.
pub fn heartbeat_id(node: NodeId) -> u16 {
    HEARTBEAT_BASE + node.0 as u16
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn n(v: u8) -> NodeId {
        NodeId::new(v).unwrap()
    }

    #[test]
    fn node_id_range() {
        assert_eq!(NodeId::new(0), Err(InvalidNodeId(0)));
        assert_eq!(NodeId::new(128), Err(InvalidNodeId(128)));
        assert_eq!(NodeId::new(1).unwrap().get(), 1);
        assert_eq!(NodeId::new(127).unwrap().get(), 127);
        assert!(InvalidNodeId(0).to_string().contains("1..=127"));
    }

    #[test]
    fn known_ids_by_hand() {
        assert_eq!(CobKind::classify(0x000), CobKind::Nmt);
        assert_eq!(CobKind::classify(0x080), CobKind::Sync);
        assert_eq!(CobKind::classify(0x082), CobKind::Emcy(n(2)));
        assert_eq!(CobKind::classify(0x100), CobKind::Time);
        assert_eq!(CobKind::classify(0x181), CobKind::Tpdo(1, n(1)));
        assert_eq!(CobKind::classify(0x285), CobKind::Tpdo(2, n(5)));
        assert_eq!(CobKind::classify(0x3FF), CobKind::Tpdo(3, n(127)));
        assert_eq!(CobKind::classify(0x481), CobKind::Tpdo(4, n(1)));
        assert_eq!(CobKind::classify(0x201), CobKind::Rpdo(1, n(1)));
        assert_eq!(CobKind::classify(0x306), CobKind::Rpdo(2, n(6)));
        assert_eq!(CobKind::classify(0x401), CobKind::Rpdo(3, n(1)));
        assert_eq!(CobKind::classify(0x501), CobKind::Rpdo(4, n(1)));
        assert_eq!(CobKind::classify(0x583), CobKind::SdoTx(n(3)));
        assert_eq!(CobKind::classify(0x603), CobKind::SdoRx(n(3)));
        assert_eq!(CobKind::classify(0x703), CobKind::Heartbeat(n(3)));
        // Node 0 in per-node ranges, LSS, reserved function 0xD, out of range.
        for id in [
            0x001, 0x180, 0x580, 0x700, 0x7E4, 0x7E5, 0x681, 0x800, 0xFFFF,
        ] {
            assert_eq!(CobKind::classify(id), CobKind::Unknown, "id {id:#x}");
        }
    }

    #[test]
    fn constructors_by_hand() {
        assert_eq!(tpdo_id(1, n(1)), Ok(0x181));
        assert_eq!(tpdo_id(4, n(127)), Ok(0x4FF));
        assert_eq!(rpdo_id(1, n(6)), Ok(0x206));
        assert_eq!(rpdo_id(0, n(6)), Err(InvalidPdoNumber(0)));
        assert_eq!(tpdo_id(5, n(6)), Err(InvalidPdoNumber(5)));
        assert_eq!(emcy_id(n(2)), 0x082);
        assert_eq!(sdo_tx_id(n(4)), 0x584);
        assert_eq!(sdo_rx_id(n(4)), 0x604);
        assert_eq!(heartbeat_id(n(3)), 0x703);
    }

    proptest! {
        #[test]
        fn classify_id_roundtrip(id in 0u16..=0x7FF) {
            if let Some(back) = CobKind::classify(id).id() {
                prop_assert_eq!(back, id);
            }
        }
    }
}
