//! Layer Setting Services (CiA 305): finding devices by their 128-bit identity and giving them
//! a node-ID and a bit rate over the bus, before they have a node-ID of their own.
//!
//! Every LSS frame has eight data bytes: a command specifier, then its parameters, the rest
//! reserved (sent as 0). The master sends on COB-ID 0x7E5, every slave answers on 0x7E4 — one
//! identifier for all slaves, which is why the protocol first narrows the bus down to one slave
//! in the configuration state (switch state selective, or fastscan) before it configures it.
//!
//! - [`Request`] / [`Response`]: the frames, encoded and decoded byte for byte (this module).
//! - [`master`]: the sans-IO master: one service at a time, its timeouts, and fastscan.
//! - [`slave`]: the sans-IO slave the emulated drives run.

pub mod master;
pub mod slave;

use std::fmt;

use super::frame::CanFrame;

/// COB-ID of every master → slave LSS frame.
pub const MASTER_TO_SLAVE: u16 = 0x7E5;
/// COB-ID of every slave → master LSS frame.
pub const SLAVE_TO_MASTER: u16 = 0x7E4;
/// The node-ID of a device that has none ("not configured"), and the value that unconfigures
/// one when it is given as a new node-ID.
pub const UNCONFIGURED: u8 = 0xFF;

/// The bit rates of CiA 305's standard bit timing table (table selector 0), bit/s, by index;
/// index 5 is reserved and index 9 is automatic bit rate detection (no rate of its own).
pub const BIT_TIMING_TABLE: [Option<u32>; 10] = [
    Some(1_000_000),
    Some(800_000),
    Some(500_000),
    Some(250_000),
    Some(125_000),
    None,
    Some(50_000),
    Some(20_000),
    Some(10_000),
    None,
];

/// The standard table's index of `bitrate`, if it has one.
pub fn bit_timing_index(bitrate: u32) -> Option<u8> {
    BIT_TIMING_TABLE
        .iter()
        .position(|r| *r == Some(bitrate))
        .map(|i| i as u8)
}

/// The bit rate at `index` of the standard table.
pub fn bit_rate_of_index(index: u8) -> Option<u32> {
    BIT_TIMING_TABLE.get(usize::from(index)).copied().flatten()
}

/// The LSS address of a device: its 0x1018 identity, sub-indices 1..=4.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, serde::Serialize)]
pub struct Address {
    /// 0x1018:01.
    pub vendor: u32,
    /// 0x1018:02.
    pub product: u32,
    /// 0x1018:03.
    pub revision: u32,
    /// 0x1018:04.
    pub serial: u32,
}

impl Address {
    /// The four parts in LSS order (fastscan's LSSSub 0..=3).
    pub fn parts(&self) -> [u32; 4] {
        [self.vendor, self.product, self.revision, self.serial]
    }

    /// From the four parts in LSS order.
    pub fn from_parts(p: [u32; 4]) -> Self {
        Self {
            vendor: p[0],
            product: p[1],
            revision: p[2],
            serial: p[3],
        }
    }
}

impl fmt::Display for Address {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "vendor 0x{:08X} product 0x{:08X} revision 0x{:08X} serial 0x{:08X}",
            self.vendor, self.product, self.revision, self.serial
        )
    }
}

/// The two LSS states of a slave.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    /// LSS waiting (0): only identification services are answered.
    Waiting,
    /// LSS configuration (1): node-ID, bit timing, store and inquiry are answered.
    Configuration,
}

impl Mode {
    fn byte(self) -> u8 {
        match self {
            Mode::Waiting => 0,
            Mode::Configuration => 1,
        }
    }
}

/// One part of the address, for the services that send or ask for one at a time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Part {
    /// Vendor-ID.
    Vendor,
    /// Product code.
    Product,
    /// Revision number.
    Revision,
    /// Serial number.
    Serial,
}

impl Part {
    /// All four, in LSS order.
    pub const ALL: [Part; 4] = [Part::Vendor, Part::Product, Part::Revision, Part::Serial];

    /// The part's position in [`Address::parts`].
    pub fn index(self) -> usize {
        self as usize
    }

    fn name(self) -> &'static str {
        match self {
            Part::Vendor => "vendor-ID",
            Part::Product => "product code",
            Part::Revision => "revision number",
            Part::Serial => "serial number",
        }
    }
}

impl fmt::Display for Part {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The fields of "identify remote slave": an exact vendor and product, and a range of revision
/// and serial numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RemoteField {
    /// 0x46: vendor-ID.
    Vendor,
    /// 0x47: product code.
    Product,
    /// 0x48: lowest revision number.
    RevisionLow,
    /// 0x49: highest revision number.
    RevisionHigh,
    /// 0x4A: lowest serial number.
    SerialLow,
    /// 0x4B: highest serial number; the slaves answer after this one.
    SerialHigh,
}

impl RemoteField {
    /// In the order the master sends them.
    pub const ALL: [RemoteField; 6] = [
        RemoteField::Vendor,
        RemoteField::Product,
        RemoteField::RevisionLow,
        RemoteField::RevisionHigh,
        RemoteField::SerialLow,
        RemoteField::SerialHigh,
    ];
}

/// Command specifiers (CiA 305), master → slave and slave → master.
pub mod cs {
    /// Switch state global.
    pub const SWITCH_GLOBAL: u8 = 0x04;
    /// Configure node-ID (request and response).
    pub const CONFIGURE_NODE_ID: u8 = 0x11;
    /// Configure bit timing parameters (request and response).
    pub const CONFIGURE_BIT_TIMING: u8 = 0x13;
    /// Activate bit timing parameters.
    pub const ACTIVATE_BIT_TIMING: u8 = 0x15;
    /// Store configuration (request and response).
    pub const STORE: u8 = 0x17;
    /// Switch state selective: vendor-ID, product code, revision, serial (0x40..=0x43).
    pub const SWITCH_SELECTIVE_VENDOR: u8 = 0x40;
    /// Switch state selective: the serial number, after which the addressed slave answers.
    pub const SWITCH_SELECTIVE_SERIAL: u8 = 0x43;
    /// Switch state selective: the slave's answer.
    pub const SWITCH_SELECTIVE_RESPONSE: u8 = 0x44;
    /// Identify remote slave: vendor, product, revision low/high, serial low/high (0x46..=0x4B).
    pub const IDENTIFY_REMOTE_VENDOR: u8 = 0x46;
    /// Identify remote slave, the last field (serial number high).
    pub const IDENTIFY_REMOTE_SERIAL_HIGH: u8 = 0x4B;
    /// Identify non-configured remote slave.
    pub const IDENTIFY_NON_CONFIGURED: u8 = 0x4C;
    /// Identify slave (the answer to identify remote slave and to fastscan).
    pub const IDENTIFY_SLAVE: u8 = 0x4F;
    /// Identify non-configured slave (the answer to 0x4C).
    pub const IDENTIFY_NON_CONFIGURED_SLAVE: u8 = 0x50;
    /// Fastscan.
    pub const FASTSCAN: u8 = 0x51;
    /// Inquire identity: vendor-ID, product code, revision, serial (0x5A..=0x5D; request and
    /// response).
    pub const INQUIRE_VENDOR: u8 = 0x5A;
    /// Inquire node-ID (request and response).
    pub const INQUIRE_NODE_ID: u8 = 0x5E;
}

/// Fastscan's BitChecked value that resets every non-configured slave's scan and asks whether
/// any is there at all.
pub const FASTSCAN_CONFIRM: u8 = 0x80;

/// A master → slave LSS frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Request {
    /// 0x04: every slave to waiting or configuration.
    SwitchGlobal(Mode),
    /// 0x40..=0x43: one part of the address of the slave to put in configuration.
    SwitchSelective(Part, u32),
    /// 0x11: the node-ID to take at the next NMT reset (1..=127, or 0xFF to unconfigure).
    ConfigureNodeId(u8),
    /// 0x13: the bit timing to take when activated or at power-on.
    ConfigureBitTiming {
        /// Table selector (0: CiA 305's standard table).
        table: u8,
        /// Index in that table.
        index: u8,
    },
    /// 0x15: switch to the configured bit timing after `delay_ms`, twice (once to stop sending,
    /// once to start on the new rate).
    ActivateBitTiming {
        /// The switch delay, ms.
        delay_ms: u16,
    },
    /// 0x17: store the configured node-ID and bit timing in non-volatile memory.
    Store,
    /// 0x5A..=0x5D: one part of the slave's address.
    InquireIdentity(Part),
    /// 0x5E: the slave's active node-ID.
    InquireNodeId,
    /// 0x46..=0x4B: one field of the address range to identify.
    IdentifyRemote(RemoteField, u32),
    /// 0x4C: does any slave have neither an active nor a pending node-ID?
    IdentifyNonConfigured,
    /// 0x51: does any non-configured slave have bits 31..=`bit_checked` of address part `sub`
    /// equal to those of `id`? `next` is the part it is to compare next after a match.
    Fastscan {
        /// IDNumber: the bits found so far.
        id: u32,
        /// BitChecked: 0..=31, or [`FASTSCAN_CONFIRM`].
        bit_checked: u8,
        /// LSSSub: the part compared, 0..=3.
        sub: u8,
        /// LSSNext: the part compared next, 0..=3.
        next: u8,
    },
}

/// A slave → master LSS frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Response {
    /// 0x44: the addressed slave is in configuration.
    SwitchSelective,
    /// 0x11: configure node-ID's result.
    ConfigureNodeId(ErrorCode),
    /// 0x13: configure bit timing's result.
    ConfigureBitTiming(ErrorCode),
    /// 0x17: store configuration's result.
    Store(ErrorCode),
    /// 0x5A..=0x5D: one part of the address.
    Identity(Part, u32),
    /// 0x5E: the active node-ID (0xFF: none).
    NodeId(u8),
    /// 0x4F: a slave matches (identify remote slave, or a fastscan step).
    IdentifySlave,
    /// 0x50: a non-configured slave is there.
    IdentifyNonConfiguredSlave,
}

/// A configuration service's result: byte 1 the error code (0 success), byte 2 the
/// manufacturer's own code where byte 1 is 0xFF.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ErrorCode {
    /// Error code (0: success).
    pub code: u8,
    /// Specific error (meaningful only where `code` is 0xFF).
    pub specific: u8,
}

impl ErrorCode {
    /// Success.
    pub const OK: ErrorCode = ErrorCode {
        code: 0,
        specific: 0,
    };

    /// An error code without a specific one.
    pub fn code(code: u8) -> Self {
        Self { code, specific: 0 }
    }

    /// True for success.
    pub fn is_ok(&self) -> bool {
        self.code == 0
    }
}

/// What CiA 305 says an error code of `service` means.
pub fn error_meaning(service: Service, e: ErrorCode) -> String {
    let defined = match (service, e.code) {
        (_, 0) => Some("success"),
        (Service::ConfigureNodeId, 1) => Some("node-ID out of range"),
        (Service::ConfigureBitTiming, 1) => Some("bit timing not supported"),
        (Service::Store, 1) => Some("storing the configuration is not supported"),
        (Service::Store, 2) => Some("storage media access error"),
        _ => None,
    };
    match (defined, e.code) {
        (Some(d), _) => d.to_string(),
        (None, 0xFF) => format!(
            "implementation-specific error, specific code 0x{:02X}",
            e.specific
        ),
        (None, c) => format!("error code {c}, reserved by CiA 305"),
    }
}

/// The LSS services, for messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Service {
    /// Switch state global.
    SwitchGlobal,
    /// Switch state selective.
    SwitchSelective,
    /// Configure node-ID.
    ConfigureNodeId,
    /// Configure bit timing parameters.
    ConfigureBitTiming,
    /// Activate bit timing parameters.
    ActivateBitTiming,
    /// Store configuration.
    Store,
    /// Inquire identity.
    InquireIdentity,
    /// Inquire node-ID.
    InquireNodeId,
    /// Identify remote slave.
    IdentifyRemote,
    /// Identify non-configured remote slave.
    IdentifyNonConfigured,
    /// Fastscan.
    Fastscan,
}

impl fmt::Display for Service {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Service::SwitchGlobal => "switch state global",
            Service::SwitchSelective => "switch state selective",
            Service::ConfigureNodeId => "configure node-ID",
            Service::ConfigureBitTiming => "configure bit timing",
            Service::ActivateBitTiming => "activate bit timing",
            Service::Store => "store configuration",
            Service::InquireIdentity => "inquire identity",
            Service::InquireNodeId => "inquire node-ID",
            Service::IdentifyRemote => "identify remote slave",
            Service::IdentifyNonConfigured => "identify non-configured remote slave",
            Service::Fastscan => "fastscan",
        })
    }
}

/// Why an LSS frame could not be decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum LssFrameError {
    /// Not the COB-ID of the direction decoded.
    #[error("LSS frame on COB-ID 0x{got:03X}, expected 0x{want:03X}")]
    WrongId {
        /// The frame's id.
        got: u16,
        /// The direction's id.
        want: u16,
    },
    /// Every LSS frame has eight data bytes.
    #[error("LSS frame with {0} data bytes, CiA 305 frames have 8")]
    WrongLength(usize),
    /// A command specifier CiA 305 does not define for this direction.
    #[error("LSS command specifier 0x{0:02X} is not defined for this direction")]
    UnknownCommand(u8),
    /// Switch state global with a mode other than 0 or 1.
    #[error("LSS switch state global to mode {0}: only 0 (waiting) and 1 (configuration) exist")]
    BadMode(u8),
    /// Fastscan with BitChecked other than 0..=31 and 0x80, or LSSSub/LSSNext above 3.
    #[error("LSS fastscan with BitChecked {bit_checked}, LSSSub {sub}, LSSNext {next} (BitChecked 0..=31 or 0x80, LSSSub/LSSNext 0..=3)")]
    BadFastscan {
        /// BitChecked.
        bit_checked: u8,
        /// LSSSub.
        sub: u8,
        /// LSSNext.
        next: u8,
    },
}

fn u32_at(d: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([d[i], d[i + 1], d[i + 2], d[i + 3]])
}

fn frame(id: u16, bytes: [u8; 8]) -> CanFrame {
    CanFrame::new_unchecked(id, &bytes)
}

fn with_u32(cs: u8, v: u32) -> [u8; 8] {
    let b = v.to_le_bytes();
    [cs, b[0], b[1], b[2], b[3], 0, 0, 0]
}

fn payload(f: &CanFrame, want: u16) -> Result<&[u8], LssFrameError> {
    if f.id() != want {
        return Err(LssFrameError::WrongId { got: f.id(), want });
    }
    if f.len() != 8 {
        return Err(LssFrameError::WrongLength(f.len()));
    }
    Ok(f.data())
}

impl Request {
    /// The frame, on 0x7E5, eight bytes.
    pub fn encode(&self) -> CanFrame {
        let b = match *self {
            Request::SwitchGlobal(m) => [cs::SWITCH_GLOBAL, m.byte(), 0, 0, 0, 0, 0, 0],
            Request::SwitchSelective(p, v) => with_u32(cs::SWITCH_SELECTIVE_VENDOR + p as u8, v),
            Request::ConfigureNodeId(n) => [cs::CONFIGURE_NODE_ID, n, 0, 0, 0, 0, 0, 0],
            Request::ConfigureBitTiming { table, index } => {
                [cs::CONFIGURE_BIT_TIMING, table, index, 0, 0, 0, 0, 0]
            }
            Request::ActivateBitTiming { delay_ms } => {
                let d = delay_ms.to_le_bytes();
                [cs::ACTIVATE_BIT_TIMING, d[0], d[1], 0, 0, 0, 0, 0]
            }
            Request::Store => [cs::STORE, 0, 0, 0, 0, 0, 0, 0],
            Request::InquireIdentity(p) => [cs::INQUIRE_VENDOR + p as u8, 0, 0, 0, 0, 0, 0, 0],
            Request::InquireNodeId => [cs::INQUIRE_NODE_ID, 0, 0, 0, 0, 0, 0, 0],
            Request::IdentifyRemote(field, v) => {
                with_u32(cs::IDENTIFY_REMOTE_VENDOR + field as u8, v)
            }
            Request::IdentifyNonConfigured => [cs::IDENTIFY_NON_CONFIGURED, 0, 0, 0, 0, 0, 0, 0],
            Request::Fastscan {
                id,
                bit_checked,
                sub,
                next,
            } => {
                let mut b = with_u32(cs::FASTSCAN, id);
                b[5] = bit_checked;
                b[6] = sub;
                b[7] = next;
                b
            }
        };
        frame(MASTER_TO_SLAVE, b)
    }

    /// Decodes a master → slave frame (what a slave receives).
    pub fn decode(f: &CanFrame) -> Result<Self, LssFrameError> {
        let d = payload(f, MASTER_TO_SLAVE)?;
        Ok(match d[0] {
            cs::SWITCH_GLOBAL => Request::SwitchGlobal(match d[1] {
                0 => Mode::Waiting,
                1 => Mode::Configuration,
                m => return Err(LssFrameError::BadMode(m)),
            }),
            c @ 0x40..=0x43 => {
                Request::SwitchSelective(Part::ALL[usize::from(c - 0x40)], u32_at(d, 1))
            }
            cs::CONFIGURE_NODE_ID => Request::ConfigureNodeId(d[1]),
            cs::CONFIGURE_BIT_TIMING => Request::ConfigureBitTiming {
                table: d[1],
                index: d[2],
            },
            cs::ACTIVATE_BIT_TIMING => Request::ActivateBitTiming {
                delay_ms: u16::from_le_bytes([d[1], d[2]]),
            },
            cs::STORE => Request::Store,
            c @ 0x5A..=0x5D => Request::InquireIdentity(Part::ALL[usize::from(c - 0x5A)]),
            cs::INQUIRE_NODE_ID => Request::InquireNodeId,
            c @ 0x46..=0x4B => {
                Request::IdentifyRemote(RemoteField::ALL[usize::from(c - 0x46)], u32_at(d, 1))
            }
            cs::IDENTIFY_NON_CONFIGURED => Request::IdentifyNonConfigured,
            cs::FASTSCAN => {
                let (bit_checked, sub, next) = (d[5], d[6], d[7]);
                if !(bit_checked <= 31 || bit_checked == FASTSCAN_CONFIRM) || sub > 3 || next > 3 {
                    return Err(LssFrameError::BadFastscan {
                        bit_checked,
                        sub,
                        next,
                    });
                }
                Request::Fastscan {
                    id: u32_at(d, 1),
                    bit_checked,
                    sub,
                    next,
                }
            }
            c => return Err(LssFrameError::UnknownCommand(c)),
        })
    }
}

impl Response {
    /// The frame, on 0x7E4, eight bytes.
    pub fn encode(&self) -> CanFrame {
        let err = |c: u8, e: ErrorCode| [c, e.code, e.specific, 0, 0, 0, 0, 0];
        let b = match *self {
            Response::SwitchSelective => [cs::SWITCH_SELECTIVE_RESPONSE, 0, 0, 0, 0, 0, 0, 0],
            Response::ConfigureNodeId(e) => err(cs::CONFIGURE_NODE_ID, e),
            Response::ConfigureBitTiming(e) => err(cs::CONFIGURE_BIT_TIMING, e),
            Response::Store(e) => err(cs::STORE, e),
            Response::Identity(p, v) => with_u32(cs::INQUIRE_VENDOR + p as u8, v),
            Response::NodeId(n) => [cs::INQUIRE_NODE_ID, n, 0, 0, 0, 0, 0, 0],
            Response::IdentifySlave => [cs::IDENTIFY_SLAVE, 0, 0, 0, 0, 0, 0, 0],
            Response::IdentifyNonConfiguredSlave => {
                [cs::IDENTIFY_NON_CONFIGURED_SLAVE, 0, 0, 0, 0, 0, 0, 0]
            }
        };
        frame(SLAVE_TO_MASTER, b)
    }

    /// Decodes a slave → master frame (what the master receives).
    pub fn decode(f: &CanFrame) -> Result<Self, LssFrameError> {
        let d = payload(f, SLAVE_TO_MASTER)?;
        let e = ErrorCode {
            code: d[1],
            specific: d[2],
        };
        Ok(match d[0] {
            cs::SWITCH_SELECTIVE_RESPONSE => Response::SwitchSelective,
            cs::CONFIGURE_NODE_ID => Response::ConfigureNodeId(e),
            cs::CONFIGURE_BIT_TIMING => Response::ConfigureBitTiming(e),
            cs::STORE => Response::Store(e),
            c @ 0x5A..=0x5D => Response::Identity(Part::ALL[usize::from(c - 0x5A)], u32_at(d, 1)),
            cs::INQUIRE_NODE_ID => Response::NodeId(d[1]),
            cs::IDENTIFY_SLAVE => Response::IdentifySlave,
            cs::IDENTIFY_NON_CONFIGURED_SLAVE => Response::IdentifyNonConfiguredSlave,
            c => return Err(LssFrameError::UnknownCommand(c)),
        })
    }
}

/// An LSS frame of either direction, decoded (what `urcan decode` and the fuzz set call).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LssFrame {
    /// Master → slave.
    Request(Request),
    /// Slave → master.
    Response(Response),
}

/// Decodes a frame on 0x7E5 or 0x7E4.
pub fn decode(f: &CanFrame) -> Result<LssFrame, LssFrameError> {
    if f.id() == SLAVE_TO_MASTER {
        Response::decode(f).map(LssFrame::Response)
    } else {
        Request::decode(f).map(LssFrame::Request)
    }
}

impl fmt::Display for Request {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Request::SwitchGlobal(Mode::Waiting) => write!(f, "switch state global: waiting"),
            Request::SwitchGlobal(Mode::Configuration) => {
                write!(f, "switch state global: configuration")
            }
            Request::SwitchSelective(p, v) => write!(f, "switch state selective: {p} 0x{v:08X}"),
            Request::ConfigureNodeId(n) => write!(f, "configure node-ID {n}"),
            Request::ConfigureBitTiming { table, index } => {
                write!(f, "configure bit timing: table {table} index {index}")?;
                match (table, bit_rate_of_index(*index)) {
                    (0, Some(r)) => write!(f, " ({} kbit/s)", r / 1000),
                    _ => Ok(()),
                }
            }
            Request::ActivateBitTiming { delay_ms } => {
                write!(f, "activate bit timing after {delay_ms} ms")
            }
            Request::Store => write!(f, "store configuration"),
            Request::InquireIdentity(p) => write!(f, "inquire {p}"),
            Request::InquireNodeId => write!(f, "inquire node-ID"),
            Request::IdentifyRemote(field, v) => {
                write!(f, "identify remote slave: {field:?} 0x{v:08X}")
            }
            Request::IdentifyNonConfigured => write!(f, "identify non-configured remote slave"),
            Request::Fastscan {
                id,
                bit_checked,
                sub,
                next,
            } => {
                if *bit_checked == FASTSCAN_CONFIRM {
                    write!(f, "fastscan: reset, any non-configured slave?")
                } else {
                    write!(
                        f,
                        "fastscan: {} bits 31..{bit_checked} = 0x{id:08X}, next {}",
                        Part::ALL[usize::from(*sub & 3)],
                        Part::ALL[usize::from(*next & 3)]
                    )
                }
            }
        }
    }
}

impl fmt::Display for Response {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Response::SwitchSelective => {
                write!(f, "switch state selective: slave in configuration")
            }
            Response::ConfigureNodeId(e) => write!(
                f,
                "configure node-ID: {}",
                error_meaning(Service::ConfigureNodeId, *e)
            ),
            Response::ConfigureBitTiming(e) => write!(
                f,
                "configure bit timing: {}",
                error_meaning(Service::ConfigureBitTiming, *e)
            ),
            Response::Store(e) => write!(
                f,
                "store configuration: {}",
                error_meaning(Service::Store, *e)
            ),
            Response::Identity(p, v) => write!(f, "{p} 0x{v:08X}"),
            Response::NodeId(UNCONFIGURED) => write!(f, "node-ID 0xFF (not configured)"),
            Response::NodeId(n) => write!(f, "node-ID {n}"),
            Response::IdentifySlave => write!(f, "identify slave (a slave matches)"),
            Response::IdentifyNonConfiguredSlave => {
                write!(f, "identify non-configured slave (one is there)")
            }
        }
    }
}

impl fmt::Display for LssFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LssFrame::Request(r) => write!(f, "LSS master: {r}"),
            LssFrame::Response(r) => write!(f, "LSS slave: {r}"),
        }
    }
}

#[cfg(test)]
mod tests;
