//! Where an emulated drive's object dictionary comes from, and what of the emulator's physics
//! it carries.
//!
//! urcan's own drive is [`objects::drive_od`]. The drive does not assume its objects: a
//! [`Node`](super::Node) wires the plant to the CiA 402 objects its dictionary has and to no
//! other, reads its loop parameters from urcan's manufacturer objects only where the dictionary
//! is urcan's ([`DriveDictionary::urcan_objects`]), and serves no more PDOs than the device
//! has. Whatever the emulator does instead for a missing object is said once, in
//! [`DriveDictionary::notes`], for the log.

use crate::canopen::od::ObjectDictionary;
use crate::canopen::NodeId;
use crate::config::{BusConfig, Joint};
use crate::emulator::objects;

/// A drive's power-on dictionary and what the emulator serves of it.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveDictionary {
    /// The dictionary at power-on; its defaults are what the NMT resets restore.
    pub od: ObjectDictionary,
    /// The manufacturer area 0x2000–0x5FFF is urcan's (0x1018:1 is [`objects::VENDOR_ID`]):
    /// the joint-torque sensor 0x2000 and the loop records 0x2010, 0x2040, 0x2050 are wired to
    /// the physics. In another vendor's dictionary the same indices mean something else and are
    /// plain storage.
    pub urcan_objects: bool,
    /// Receive PDOs the device has (NrOfRXPDO): RPDO n is served for n up to this.
    pub rx_pdos: u16,
    /// Transmit PDOs the device has (NrOfTXPDO).
    pub tx_pdos: u16,
    /// What the emulator does in place of objects the dictionary lacks, one line each.
    pub notes: Vec<String>,
}

impl DriveDictionary {
    /// urcan's own drive for joint `j` at `node` ([`objects::drive_od`]): every object the
    /// physics uses, four PDOs each way, nothing to say.
    pub fn builtin(j: &Joint, node: NodeId, bus: &BusConfig) -> Self {
        Self {
            od: objects::drive_od(j, node, bus),
            urcan_objects: true,
            rx_pdos: 4,
            tx_pdos: 4,
            notes: Vec::new(),
        }
    }
}
