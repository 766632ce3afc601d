//! The drives' LSS slaves (CiA 305): drives that come out of the box without a node-ID and
//! are given one (and a bit rate) over the bus (`urcan emulate --unconfigured`).
//!
//! Each emulated drive has an [`LssSlave`] with its own 128-bit address (urcan's vendor,
//! product and revision, and the drive's serial number, which is also its 0x1018:04). A drive
//! whose active node-ID is 0xFF has no CANopen [`Node`] at all: no boot-up, SDO, heartbeat or
//! PDO, only LSS. An NMT reset (to all nodes, or to the drive's node-ID) makes the pending
//! node-ID active: the drive's `Node` is then rebuilt at that node-ID and boots. What a store
//! wrote is the drive's non-volatile memory: [`Emulator::take_stored`] hands it to the shell,
//! which keeps it in a state file (`--state`, [`StateFile`]) so that the next power-on starts
//! from it. A drive whose stored bit rate is not the bus's cannot hear the bus: it stays off it.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::{objects, DriveDictionary, Emulator, Event, EventKind, Node};
use crate::canopen::lss::slave::{Effect, LssSlave, Stored};
use crate::canopen::lss::{self, Address};
use crate::canopen::nmt::{NmtCommand, NmtCommandKind};
use crate::canopen::od::comm::{self, Identity};
use crate::canopen::{CanFrame, Monotonic, NodeId};

/// `--unconfigured`: every drive has an LSS slave and powers on with what its memory holds.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LssOptions {
    /// Serial number of each joint's drive, by joint index (`None` or missing: the default,
    /// [`default_serial`]).
    pub serials: Vec<u32>,
    /// What each drive stored before (by serial number): the state file's content.
    pub memory: StateFile,
    /// Where the shell keeps `memory` across runs (`--state`; `None`: lost at exit).
    pub state_file: Option<std::path::PathBuf>,
}

/// The default serial number of joint `j`'s drive: distinct per joint, and with its high bits
/// set so that a fastscan has to search all 32 bits of it.
pub fn default_serial(j: usize) -> u32 {
    0x5552_0000 + 0x101 * (j as u32 + 1)
}

/// The drives' non-volatile LSS memory, by serial number (TOML: `[[drive]] serial, node_id,
/// bit_rate`).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateFile {
    /// One entry per drive that stored something.
    #[serde(default, rename = "drive")]
    pub drives: Vec<StoredDrive>,
}

/// One drive's stored LSS configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StoredDrive {
    /// The drive's serial number (0x1018:04).
    pub serial: u32,
    /// The stored node-ID (255: none).
    pub node_id: u8,
    /// The stored bit rate, bit/s (absent: the bus's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bit_rate: Option<u32>,
}

impl StateFile {
    /// Parses a state file's text; the error names what is wrong.
    pub fn parse(text: &str) -> Result<Self, String> {
        let s: StateFile = toml::from_str(text).map_err(|e| e.to_string())?;
        for d in &s.drives {
            if !((1..=127).contains(&d.node_id) || d.node_id == lss::UNCONFIGURED) {
                return Err(format!(
                    "drive serial 0x{:08X}: node_id {} (1..=127, or 255 for none)",
                    d.serial, d.node_id
                ));
            }
            if let Some(r) = d.bit_rate {
                if lss::bit_timing_index(r).is_none() {
                    return Err(format!(
                        "drive serial 0x{:08X}: bit_rate {r} is not in CiA 305's table",
                        d.serial
                    ));
                }
            }
        }
        Ok(s)
    }

    /// The file's text.
    pub fn to_text(&self) -> String {
        toml::to_string(self).expect("a state file serialises")
    }

    fn get(&self, serial: u32) -> Option<Stored> {
        self.drives
            .iter()
            .rev()
            .find(|d| d.serial == serial)
            .map(|d| Stored {
                node_id: d.node_id,
                bit_rate: d.bit_rate,
            })
    }

    fn put(&mut self, serial: u32, s: Stored) {
        self.drives.retain(|d| d.serial != serial);
        self.drives.push(StoredDrive {
            serial,
            node_id: s.node_id,
            bit_rate: s.bit_rate,
        });
        self.drives.sort_by_key(|d| d.serial);
    }
}

/// One drive's LSS side.
#[derive(Debug, Clone)]
pub(super) struct LssDrive {
    pub(super) joint: usize,
    slave: LssSlave,
    /// Its bit rate is not the bus's: it hears nothing and sends nothing.
    off_bus: bool,
}

impl LssDrive {
    fn serial(&self) -> u32 {
        self.slave.address().serial
    }
}

/// urcan's drive for `joint` at `id`, with `serial` in 0x1018:04 (the dictionary's default, so
/// that an NMT reset keeps it).
pub(super) fn node_with_serial(
    emu_cfg: &crate::config::Config,
    joint: usize,
    id: NodeId,
    serial: u32,
) -> Node {
    let j = &emu_cfg.joints[joint];
    let mut dict = DriveDictionary::builtin(j, id, &emu_cfg.bus);
    dict.od.insert(
        0x1018,
        comm::identity(Identity {
            vendor_id: objects::VENDOR_ID,
            product_code: objects::PRODUCT_CODE,
            revision: objects::REVISION,
            serial,
        }),
    );
    Node::with_dictionary(joint, id, j, &emu_cfg.bus, Arc::new(dict))
}

/// The LSS drives for `joints` and the `Node`s of those whose memory holds a node-ID.
pub(super) fn build(
    cfg: &crate::config::Config,
    joints: &[usize],
    o: &LssOptions,
) -> (Vec<LssDrive>, Vec<Node>) {
    let mut drives = Vec::new();
    let mut nodes = Vec::new();
    for &j in joints {
        let serial = o
            .serials
            .get(j)
            .copied()
            .unwrap_or_else(|| default_serial(j));
        let stored = o.memory.get(serial).unwrap_or(Stored {
            node_id: lss::UNCONFIGURED,
            bit_rate: None,
        });
        let rate = stored.bit_rate.unwrap_or(cfg.bus.bitrate);
        let address = Address {
            vendor: objects::VENDOR_ID,
            product: objects::PRODUCT_CODE,
            revision: objects::REVISION,
            serial,
        };
        let off_bus = rate != cfg.bus.bitrate;
        if let (Ok(id), false) = (NodeId::new(stored.node_id), off_bus) {
            nodes.push(node_with_serial(cfg, j, id, serial));
        }
        drives.push(LssDrive {
            joint: j,
            slave: LssSlave::new(address, stored.node_id, rate),
            off_bus,
        });
    }
    (drives, nodes)
}

impl Emulator {
    /// What the drives stored since the last call (the whole memory), for the shell to keep;
    /// `None` if nothing was stored.
    pub fn take_stored(&mut self) -> Option<StateFile> {
        if !std::mem::take(&mut self.lss_stored) {
            return None;
        }
        self.opts.lss.as_ref().map(|o| o.memory.clone())
    }

    /// The drives' non-volatile LSS memory as it is now (`None` without LSS).
    pub fn lss_memory(&self) -> Option<&StateFile> {
        self.opts.lss.as_ref().map(|o| &o.memory)
    }

    /// Each LSS drive's (joint index, serial, active node-ID) — 0xFF for one without.
    pub fn lss_drives(&self) -> Vec<(usize, u32, u8)> {
        self.lss
            .iter()
            .map(|d| (d.joint, d.serial(), d.slave.active_node_id()))
            .collect()
    }

    /// Restricts the bit rates joint `joint`'s drive accepts (tests: a drive that refuses).
    pub fn lss_restrict_bit_rates(&mut self, joint: usize, rates: &[u32]) {
        for d in self.lss.iter_mut().filter(|d| d.joint == joint) {
            d.slave = d.slave.clone().with_bit_rates(rates);
        }
    }

    fn lss_event(&mut self, now: Monotonic, k: usize, what: String) {
        let d = &self.lss[k];
        self.events.push(Event {
            time: now,
            node: d.slave.active_node_id(),
            kind: EventKind::Lss(format!("serial 0x{:08X}: {what}", d.serial())),
        });
    }

    /// A frame on 0x7E5: every drive on the bus answers for itself.
    pub(super) fn on_lss(&mut self, frame: &CanFrame, now: Monotonic, out: &mut Vec<CanFrame>) {
        if let Err(e) = lss::Request::decode(frame) {
            self.stats.protocol_errors += 1;
            self.events.push(Event {
                time: now,
                node: lss::UNCONFIGURED,
                kind: EventKind::Protocol(format!("LSS: {e}")),
            });
            return;
        }
        for k in 0..self.lss.len() {
            if self.lss[k].off_bus {
                continue;
            }
            let (answer, effect) = self.lss[k].slave.handle(frame);
            if let Some(a) = answer {
                self.stats.tx += 1;
                out.push(a);
            }
            match effect {
                Some(Effect::Stored(s)) => {
                    let serial = self.lss[k].serial();
                    if let Some(o) = self.opts.lss.as_mut() {
                        o.memory.put(serial, s);
                    }
                    self.lss_stored = true;
                    let rate = s
                        .bit_rate
                        .map_or(String::new(), |r| format!(", {} kbit/s", r / 1000));
                    self.lss_event(now, k, format!("stored node-ID {}{rate}", s.node_id));
                }
                Some(Effect::ActivateBitRate { bit_rate, delay_ms }) => {
                    let off = bit_rate != self.cfg.bus.bitrate;
                    self.lss_event(
                        now,
                        k,
                        format!(
                            "bit rate {} kbit/s after {delay_ms} ms{}",
                            bit_rate / 1000,
                            if off {
                                " (not the bus's: off the bus)"
                            } else {
                                ""
                            }
                        ),
                    );
                    if off {
                        self.lss[k].off_bus = true;
                        let joint = self.lss[k].joint;
                        self.nodes.retain(|n| n.joint != joint);
                    }
                }
                None => {}
            }
        }
    }

    /// An NMT reset reaching an LSS drive makes its pending node-ID active; where that
    /// changes its node-ID the drive's `Node` is rebuilt there (or removed, for 0xFF) and
    /// boots. Returns the joints so handled, whose old `Node` must not see the frame.
    pub(super) fn lss_nmt(
        &mut self,
        frame: &CanFrame,
        now: Monotonic,
        out: &mut Vec<CanFrame>,
    ) -> Vec<usize> {
        let Ok(c) = NmtCommand::decode(frame) else {
            return Vec::new();
        };
        if !matches!(
            c.kind,
            NmtCommandKind::ResetNode | NmtCommandKind::ResetCommunication
        ) {
            return Vec::new();
        }
        let mut handled = Vec::new();
        for k in 0..self.lss.len() {
            let d = &self.lss[k];
            let active = d.slave.active_node_id();
            let addressed = c.target.is_none_or(|t| t.get() == active);
            if d.off_bus || !addressed || d.slave.pending_node_id() == active {
                continue;
            }
            let (joint, serial) = (d.joint, d.serial());
            let new = self.lss[k].slave.reset_communication();
            self.nodes.retain(|n| n.joint != joint);
            handled.push(joint);
            self.lss_event(now, k, format!("node-ID {active} -> {new} at NMT reset"));
            if let Ok(id) = NodeId::new(new) {
                let mut node = node_with_serial(&self.cfg, joint, id, serial);
                let mut o = Vec::new();
                node.power_on(now, &mut o, &mut self.events);
                let at = self.nodes.partition_point(|n| n.joint < joint);
                self.nodes.insert(at, node);
                let k = at;
                self.emit(k, o, now, out);
            }
        }
        handled
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_file_round_trips_and_refuses_bad_values() {
        let mut s = StateFile::default();
        s.put(
            7,
            Stored {
                node_id: 3,
                bit_rate: Some(500_000),
            },
        );
        s.put(
            5,
            Stored {
                node_id: 255,
                bit_rate: None,
            },
        );
        s.put(
            7,
            Stored {
                node_id: 4,
                bit_rate: None,
            },
        );
        let text = s.to_text();
        assert_eq!(StateFile::parse(&text), Ok(s.clone()));
        assert_eq!(
            s.get(7),
            Some(Stored {
                node_id: 4,
                bit_rate: None
            })
        );
        let e = StateFile::parse("[[drive]]\nserial = 1\nnode_id = 0\n").unwrap_err();
        assert!(e.contains("node_id 0"), "{e}");
        let e = StateFile::parse("[[drive]]\nserial = 1\nnode_id = 3\nbit_rate = 100000\n")
            .unwrap_err();
        assert!(e.contains("bit_rate 100000"), "{e}");
        assert!(StateFile::parse("[[drive]]\nserial = 1\n").is_err());
    }

    #[test]
    fn default_serials_are_distinct() {
        let s: Vec<u32> = (0..6).map(default_serial).collect();
        let mut d = s.clone();
        d.dedup();
        assert_eq!(s, d);
    }
}
