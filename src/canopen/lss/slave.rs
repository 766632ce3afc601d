//! The LSS slave: what a device does with LSS frames (the emulated drives run it).
//!
//! A slave has an *active* node-ID (what its CANopen stack uses; 0xFF: none, and then it is
//! silent but for LSS) and a *pending* one (what configure node-ID set; it becomes active at the
//! next NMT reset — [`LssSlave::reset_communication`]), a pending and an active bit rate, and
//! what it stored. Storing is reported to the owner ([`Effect::Stored`]), which keeps it as a
//! device keeps its non-volatile memory; the slave itself does no I/O.
//!
//! Fastscan and "identify non-configured" are answered only by a slave with neither an active
//! nor a pending node-ID, so that a master can configure one slave, send it back to waiting and
//! scan for the next without resetting the first.

use super::{
    bit_rate_of_index, Address, ErrorCode, Mode, Part, RemoteField, Request, Response,
    FASTSCAN_CONFIRM, UNCONFIGURED,
};
use crate::canopen::CanFrame;

/// What the slave keeps in non-volatile memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Stored {
    /// The stored node-ID (0xFF: none).
    pub node_id: u8,
    /// The stored bit rate, bit/s (`None`: the device's default).
    pub bit_rate: Option<u32>,
}

/// Something the owner of the slave must act on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Effect {
    /// Store configuration succeeded: keep this across power cycles.
    Stored(Stored),
    /// Activate bit timing: switch to `bit_rate` after `delay_ms`.
    ActivateBitRate {
        /// The new bit rate, bit/s.
        bit_rate: u32,
        /// The switch delay, ms.
        delay_ms: u16,
    },
}

/// The LSS slave of one device.
#[derive(Debug, Clone)]
pub struct LssSlave {
    address: Address,
    mode: Mode,
    active: u8,
    pending: u8,
    bit_rate: u32,
    pending_bit_rate: Option<u32>,
    /// The bit rates the device can run at (configure bit timing refuses others with error 1).
    supported: Vec<u32>,
    /// Whether the device can store its configuration (store refuses with error 1 if not).
    can_store: bool,
    /// Switch state selective: how many parts matched in a row so far.
    selective: usize,
    /// Identify remote slave: whether each field received so far matched.
    remote: [bool; 6],
    /// Fastscan: the part the slave compares next (`None`: not taking part).
    fastscan: Option<u8>,
}

impl LssSlave {
    /// A slave with `address`, powered on with the stored node-ID (0xFF: none) at `bit_rate`.
    pub fn new(address: Address, node_id: u8, bit_rate: u32) -> Self {
        Self {
            address,
            mode: Mode::Waiting,
            active: node_id,
            pending: node_id,
            bit_rate,
            pending_bit_rate: None,
            supported: super::BIT_TIMING_TABLE.iter().flatten().copied().collect(),
            can_store: true,
            selective: 0,
            remote: [false; 6],
            fastscan: None,
        }
    }

    /// Restricts the bit rates configure bit timing accepts.
    pub fn with_bit_rates(mut self, supported: &[u32]) -> Self {
        self.supported = supported.to_vec();
        self
    }

    /// A device without non-volatile memory for LSS (store answers error 1).
    pub fn without_store(mut self) -> Self {
        self.can_store = false;
        self
    }

    /// The device's LSS address.
    pub fn address(&self) -> Address {
        self.address
    }

    /// The LSS state.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The active node-ID (0xFF: none).
    pub fn active_node_id(&self) -> u8 {
        self.active
    }

    /// The node-ID that the next NMT reset makes active.
    pub fn pending_node_id(&self) -> u8 {
        self.pending
    }

    /// The bit rate the device runs at, bit/s.
    pub fn bit_rate(&self) -> u32 {
        self.bit_rate
    }

    /// NMT reset communication (or reset node): the pending node-ID becomes the active one.
    /// Returns the new active node-ID.
    pub fn reset_communication(&mut self) -> u8 {
        self.active = self.pending;
        self.active
    }

    fn non_configured(&self) -> bool {
        self.active == UNCONFIGURED && self.pending == UNCONFIGURED
    }

    /// Handles a frame on 0x7E5 (others, and malformed frames, are ignored: CiA 305 has no
    /// error answer). Returns the answer to send, and what the owner must do.
    pub fn handle(&mut self, frame: &CanFrame) -> (Option<CanFrame>, Option<Effect>) {
        let Ok(req) = Request::decode(frame) else {
            return (None, None);
        };
        let (resp, effect) = self.on_request(req);
        (resp.map(|r| r.encode()), effect)
    }

    fn on_request(&mut self, req: Request) -> (Option<Response>, Option<Effect>) {
        let configuring = self.mode == Mode::Configuration;
        // Any other service interrupts a switch state selective or identify remote sequence.
        if !matches!(req, Request::SwitchSelective(..)) {
            self.selective = 0;
        }
        match req {
            Request::SwitchGlobal(m) => {
                self.mode = m;
                (None, None)
            }
            Request::SwitchSelective(part, v) => {
                let expected = part.index();
                if expected == self.selective && self.address.parts()[expected] == v {
                    self.selective += 1;
                } else {
                    self.selective = usize::from(part == Part::Vendor && self.address.vendor == v);
                }
                if part == Part::Serial {
                    let hit = self.selective == 4;
                    self.selective = 0;
                    if hit {
                        self.mode = Mode::Configuration;
                        return (Some(Response::SwitchSelective), None);
                    }
                }
                (None, None)
            }
            Request::ConfigureNodeId(n) if configuring => {
                if (1..=127).contains(&n) || n == UNCONFIGURED {
                    self.pending = n;
                    (Some(Response::ConfigureNodeId(ErrorCode::OK)), None)
                } else {
                    (Some(Response::ConfigureNodeId(ErrorCode::code(1))), None)
                }
            }
            Request::ConfigureBitTiming { table, index } if configuring => {
                match bit_rate_of_index(index).filter(|r| table == 0 && self.supported.contains(r))
                {
                    Some(r) => {
                        self.pending_bit_rate = Some(r);
                        (Some(Response::ConfigureBitTiming(ErrorCode::OK)), None)
                    }
                    None => (Some(Response::ConfigureBitTiming(ErrorCode::code(1))), None),
                }
            }
            Request::ActivateBitTiming { delay_ms } if configuring => match self.pending_bit_rate {
                Some(r) => {
                    self.bit_rate = r;
                    (
                        None,
                        Some(Effect::ActivateBitRate {
                            bit_rate: r,
                            delay_ms,
                        }),
                    )
                }
                None => (None, None),
            },
            Request::Store if configuring => {
                if !self.can_store {
                    return (Some(Response::Store(ErrorCode::code(1))), None);
                }
                let s = Stored {
                    node_id: self.pending,
                    bit_rate: self.pending_bit_rate,
                };
                (
                    Some(Response::Store(ErrorCode::OK)),
                    Some(Effect::Stored(s)),
                )
            }
            Request::InquireIdentity(p) if configuring => (
                Some(Response::Identity(p, self.address.parts()[p.index()])),
                None,
            ),
            Request::InquireNodeId if configuring => (Some(Response::NodeId(self.active)), None),
            Request::IdentifyRemote(field, v) => {
                let a = self.address;
                let k = field as usize;
                self.remote[k] = match field {
                    RemoteField::Vendor => a.vendor == v,
                    RemoteField::Product => a.product == v,
                    RemoteField::RevisionLow => a.revision >= v,
                    RemoteField::RevisionHigh => a.revision <= v,
                    RemoteField::SerialLow => a.serial >= v,
                    RemoteField::SerialHigh => a.serial <= v,
                };
                if field == RemoteField::SerialHigh {
                    let hit = self.remote.iter().all(|m| *m);
                    self.remote = [false; 6];
                    if hit {
                        return (Some(Response::IdentifySlave), None);
                    }
                }
                (None, None)
            }
            Request::IdentifyNonConfigured if self.non_configured() => {
                (Some(Response::IdentifyNonConfiguredSlave), None)
            }
            Request::Fastscan {
                id,
                bit_checked,
                sub,
                next,
            } if self.non_configured() && self.mode == Mode::Waiting => {
                if bit_checked == FASTSCAN_CONFIRM {
                    self.fastscan = Some(0);
                    return (Some(Response::IdentifySlave), None);
                }
                if self.fastscan != Some(sub) {
                    return (None, None);
                }
                let mask = u32::MAX << bit_checked;
                if self.address.parts()[usize::from(sub)] & mask != id & mask {
                    return (None, None);
                }
                self.fastscan = Some(next);
                if bit_checked == 0 && next < sub {
                    // The whole address matched: this slave alone is now in configuration.
                    self.fastscan = None;
                    self.mode = Mode::Configuration;
                }
                (Some(Response::IdentifySlave), None)
            }
            // Configuration services outside configuration, identification services a
            // configured slave does not take part in: no answer, as CiA 305 says.
            _ => (None, None),
        }
    }
}
