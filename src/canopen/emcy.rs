//! EMCY (CiA 301 §7.2.7): emergency frames and the meaning of their error codes.
//!
//! An EMCY is a device's own report of an error, sent once on each change of its error state,
//! so the master must keep the latest per node (error code 0x0000 clears it). The text table
//! resolves a code to its most specific known class, so a drive that sends a code this table
//! does not list exactly (say 0x2315) is still reported as "Current, device output side".

use super::cob::{self, NodeId};
use super::frame::CanFrame;

/// Error register bits (object 0x1001), also byte 2 of every EMCY.
pub mod error_register {
    /// Generic error: set whenever any error is present.
    pub const GENERIC: u8 = 0x01;
    /// Current.
    pub const CURRENT: u8 = 0x02;
    /// Voltage.
    pub const VOLTAGE: u8 = 0x04;
    /// Temperature.
    pub const TEMPERATURE: u8 = 0x08;
    /// Communication error (overrun, error state).
    pub const COMMUNICATION: u8 = 0x10;
    /// Device-profile specific.
    pub const DEVICE_PROFILE: u8 = 0x20;
    /// Manufacturer specific.
    pub const MANUFACTURER: u8 = 0x80;
}

/// Frequently used error codes (CiA 301 and CiA 402).
pub mod codes {
    /// Error reset or no error.
    pub const NO_ERROR: u16 = 0x0000;
    /// Generic error.
    pub const GENERIC: u16 = 0x1000;
    /// Current, device output side.
    pub const CURRENT_OUTPUT: u16 = 0x2300;
    /// Continuous over-current (device output side).
    pub const CONTINUOUS_OVER_CURRENT: u16 = 0x2310;
    /// DC link over-voltage.
    pub const DC_LINK_OVER_VOLTAGE: u16 = 0x3210;
    /// DC link under-voltage.
    pub const DC_LINK_UNDER_VOLTAGE: u16 = 0x3220;
    /// Excess temperature drive.
    pub const DRIVE_TEMPERATURE: u16 = 0x4310;
    /// Device hardware.
    pub const HARDWARE: u16 = 0x5000;
    /// Device software.
    pub const SOFTWARE: u16 = 0x6000;
    /// Sensor.
    pub const SENSOR: u16 = 0x7300;
    /// Incremental sensor 1 fault.
    pub const INCREMENTAL_SENSOR_1: u16 = 0x7305;
    /// Position sensor.
    pub const POSITION_SENSOR: u16 = 0x7320;
    /// CAN overrun (objects lost).
    pub const CAN_OVERRUN: u16 = 0x8110;
    /// CAN in error passive mode.
    pub const CAN_ERROR_PASSIVE: u16 = 0x8120;
    /// Life guard error or heartbeat error.
    pub const HEARTBEAT: u16 = 0x8130;
    /// Recovered from bus off.
    pub const BUS_OFF_RECOVERED: u16 = 0x8140;
    /// PDO not processed due to length error.
    pub const PDO_LENGTH_ERROR: u16 = 0x8210;
    /// PDO length exceeded.
    pub const PDO_LENGTH_EXCEEDED: u16 = 0x8220;
    /// Unexpected SYNC data length.
    pub const SYNC_LENGTH: u16 = 0x8240;
    /// RPDO timeout.
    pub const RPDO_TIMEOUT: u16 = 0x8250;
    /// Following error.
    pub const FOLLOWING_ERROR: u16 = 0x8611;
    /// Device specific.
    pub const DEVICE_SPECIFIC: u16 = 0xFF00;
}

/// An emergency message's payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Emcy {
    /// Emergency error code (0x0000 = error reset / no error).
    pub code: u16,
    /// The error register (0x1001) at the time of the event.
    pub register: u8,
    /// Manufacturer-specific error field.
    pub manufacturer: [u8; 5],
}

/// Why an EMCY frame could not be decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum EmcyError {
    /// Not in 0x081..=0x0FF.
    #[error("COB-ID 0x{0:03X} is not an EMCY id (0x081..=0x0FF)")]
    WrongId(u16),
    /// EMCY is always 8 bytes.
    #[error("EMCY from node {node} must have 8 data bytes, got {len}")]
    WrongLength {
        /// The sender.
        node: u8,
        /// The DLC received.
        len: usize,
    },
}

impl Emcy {
    /// An EMCY without manufacturer data.
    pub fn new(code: u16, register: u8) -> Self {
        Self {
            code,
            register,
            manufacturer: [0; 5],
        }
    }

    /// Error reset: "no error" with the error register the device now has.
    pub fn reset(register: u8) -> Self {
        Self::new(codes::NO_ERROR, register)
    }

    /// True for the error-reset message.
    pub fn is_reset(&self) -> bool {
        self.code == codes::NO_ERROR
    }

    /// `080+n#<code LE><register><5 manufacturer bytes>`.
    pub fn encode(&self, node: NodeId) -> CanFrame {
        let c = self.code.to_le_bytes();
        let m = self.manufacturer;
        CanFrame::new_unchecked(
            cob::emcy_id(node),
            &[c[0], c[1], self.register, m[0], m[1], m[2], m[3], m[4]],
        )
    }

    /// Decodes an EMCY frame, returning the sender and the payload.
    pub fn decode(frame: &CanFrame) -> Result<(NodeId, Self), EmcyError> {
        let cob::CobKind::Emcy(node) = cob::CobKind::classify(frame.id()) else {
            return Err(EmcyError::WrongId(frame.id()));
        };
        let &[c0, c1, register, m0, m1, m2, m3, m4] = frame.data() else {
            return Err(EmcyError::WrongLength {
                node: node.get(),
                len: frame.len(),
            });
        };
        Ok((
            node,
            Self {
                code: u16::from_le_bytes([c0, c1]),
                register,
                manufacturer: [m0, m1, m2, m3, m4],
            },
        ))
    }

    /// The meaning of the error code.
    pub fn description(&self) -> &'static str {
        describe_error_code(self.code)
    }
}

/// (code, mask, text): a code matches when `code & mask == entry & mask`; more mask bits mean a
/// more specific entry. CiA 301 table 21 classes plus CiA 402 (IEC 61800-7-201) drive codes.
const TABLE: &[(u16, u16, &str)] = &[
    (0x0000, 0xFF00, "Error reset or no error"),
    (0x1000, 0xF000, "Generic error"),
    (0x2000, 0xF000, "Current"),
    (0x2100, 0xFF00, "Current, device input side"),
    (0x2200, 0xFF00, "Current inside the device"),
    (0x2300, 0xFF00, "Current, device output side"),
    (0x2310, 0xFFFF, "Continuous over-current"),
    (0x2320, 0xFFFF, "Short circuit / earth leakage"),
    (0x2330, 0xFFFF, "Earth leakage"),
    (0x3000, 0xF000, "Voltage"),
    (0x3100, 0xFF00, "Mains voltage"),
    (0x3200, 0xFF00, "Voltage inside the device"),
    (0x3210, 0xFFFF, "DC link over-voltage"),
    (0x3220, 0xFFFF, "DC link under-voltage"),
    (0x3300, 0xFF00, "Output voltage"),
    (0x4000, 0xF000, "Temperature"),
    (0x4100, 0xFF00, "Ambient temperature"),
    (0x4200, 0xFF00, "Device temperature"),
    (0x4300, 0xFF00, "Drive temperature"),
    (0x4310, 0xFFFF, "Excess temperature drive"),
    (0x4320, 0xFFFF, "Too low temperature drive"),
    (0x5000, 0xF000, "Device hardware"),
    (0x6000, 0xF000, "Device software"),
    (0x6100, 0xFF00, "Internal software"),
    (0x6200, 0xFF00, "User software"),
    (0x6300, 0xFF00, "Data set"),
    (0x7000, 0xF000, "Additional modules"),
    (0x7100, 0xFF00, "Power"),
    (0x7121, 0xFFFF, "Motor blocked"),
    (0x7122, 0xFFFF, "Motor error or commutation malfunction"),
    (0x7300, 0xFF00, "Sensor"),
    (0x7305, 0xFFFF, "Incremental sensor 1 fault"),
    (0x7306, 0xFFFF, "Incremental sensor 2 fault"),
    (0x7320, 0xFFFF, "Position sensor"),
    (0x8000, 0xF000, "Monitoring"),
    (0x8100, 0xFF00, "Communication"),
    (0x8110, 0xFFFF, "CAN overrun (objects lost)"),
    (0x8120, 0xFFFF, "CAN in error passive mode"),
    (0x8130, 0xFFFF, "Life guard error or heartbeat error"),
    (0x8140, 0xFFFF, "Recovered from bus off"),
    (0x8150, 0xFFFF, "CAN-ID collision"),
    (0x8200, 0xFF00, "Protocol error"),
    (0x8210, 0xFFFF, "PDO not processed due to length error"),
    (0x8220, 0xFFFF, "PDO length exceeded"),
    (
        0x8230,
        0xFFFF,
        "DAM MPDO not processed, destination object not available",
    ),
    (0x8240, 0xFFFF, "Unexpected SYNC data length"),
    (0x8250, 0xFFFF, "RPDO timeout"),
    (0x8300, 0xFF00, "Torque control"),
    (0x8400, 0xFF00, "Velocity speed controller"),
    (0x8500, 0xFF00, "Position controller"),
    (0x8600, 0xFF00, "Positioning controller"),
    (0x8611, 0xFFFF, "Following error"),
    (0x8612, 0xFFFF, "Reference limit"),
    (0x9000, 0xF000, "External error"),
    (0xF000, 0xFF00, "Additional functions"),
    (0xFF00, 0xFF00, "Device specific"),
];

/// Text for an emergency error code: the most specific matching entry of CiA 301's classes and
/// CiA 402's drive codes, or "Unknown error code" when no class matches (e.g. 0xA000).
pub fn describe_error_code(code: u16) -> &'static str {
    TABLE
        .iter()
        .filter(|(c, m, _)| code & m == c & m)
        .max_by_key(|(_, m, _)| m.count_ones())
        .map_or("Unknown error code", |(_, _, t)| t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn n(v: u8) -> NodeId {
        NodeId::new(v).unwrap()
    }

    #[test]
    fn frames_by_hand() {
        let reg = error_register::GENERIC | error_register::CURRENT;
        let f = Emcy::new(codes::CONTINUOUS_OVER_CURRENT, reg).encode(n(2));
        assert_eq!(f.to_string(), "082#1023030000000000");
        let f = Emcy::reset(0).encode(n(6));
        assert_eq!(f.to_string(), "086#0000000000000000");
        let mut e = Emcy::new(0x8611, 0x21);
        e.manufacturer = [1, 2, 3, 4, 5];
        assert_eq!(e.encode(n(127)).to_string(), "0FF#1186210102030405");

        let f = CanFrame::new(0x083, &[0x10, 0x32, 0x05, 0, 0, 0, 0, 0xAA]).unwrap();
        let (node, e) = Emcy::decode(&f).unwrap();
        assert_eq!(node, n(3));
        assert_eq!(e.code, 0x3210);
        assert_eq!(e.register, 0x05);
        assert_eq!(e.manufacturer, [0, 0, 0, 0, 0xAA]);
        assert_eq!(e.description(), "DC link over-voltage");
    }

    #[test]
    fn malformed() {
        let f = CanFrame::new(0x082, &[0x10, 0x23, 0x03]).unwrap();
        assert_eq!(
            Emcy::decode(&f),
            Err(EmcyError::WrongLength { node: 2, len: 3 })
        );
        // 0x080 is SYNC, not EMCY of node 0.
        let f = CanFrame::new(0x080, &[0; 8]).unwrap();
        assert_eq!(Emcy::decode(&f), Err(EmcyError::WrongId(0x080)));
    }

    #[test]
    fn code_texts() {
        let cases = [
            (0x0000, "Error reset or no error"),
            (0x1000, "Generic error"),
            (0x2310, "Continuous over-current"),
            (0x2300, "Current, device output side"),
            (0x2315, "Current, device output side"),
            (0x2400, "Current"),
            (0x3210, "DC link over-voltage"),
            (0x3220, "DC link under-voltage"),
            (0x4310, "Excess temperature drive"),
            (0x5000, "Device hardware"),
            (0x6000, "Device software"),
            (0x7300, "Sensor"),
            (0x7305, "Incremental sensor 1 fault"),
            (0x7320, "Position sensor"),
            (0x8110, "CAN overrun (objects lost)"),
            (0x8120, "CAN in error passive mode"),
            (0x8130, "Life guard error or heartbeat error"),
            (0x8140, "Recovered from bus off"),
            (0x8210, "PDO not processed due to length error"),
            (0x8220, "PDO length exceeded"),
            (0x8611, "Following error"),
            (0xFF00, "Device specific"),
            (0xFF42, "Device specific"),
            (0xA000, "Unknown error code"),
        ];
        for (code, text) in cases {
            assert_eq!(describe_error_code(code), text, "code {code:#06x}");
        }
    }

    proptest! {
        #[test]
        fn encode_decode_identity(node in 1u8..=127, code: u16, register: u8, m: [u8; 5]) {
            let e = Emcy { code, register, manufacturer: m };
            prop_assert_eq!(Emcy::decode(&e.encode(n(node))), Ok((n(node), e)));
        }

        #[test]
        fn decode_never_panics(id in 0u16..=0x7FF, data in proptest::collection::vec(any::<u8>(), 0..=8)) {
            let _ = Emcy::decode(&CanFrame::new(id, &data).unwrap());
            let _ = describe_error_code(id);
        }
    }
}
