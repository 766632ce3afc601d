//! SDO abort codes (CiA 301 §7.2.4.3.17, table 22).
//!
//! Shared by the object dictionary (which produces them) and the SDO client/server (which puts
//! them on the wire as a little-endian u32). An abort is a device's *answer*, not a broken link,
//! so it is kept as a value type; a code this table does not know is still carried intact as
//! [`AbortCode::Other`] so nothing a device says is lost.

use std::fmt;

macro_rules! abort_codes {
    ($( $(#[$m:meta])* $name:ident = $code:literal, $text:literal; )*) => {
        /// An SDO abort code. `Other` keeps codes outside CiA 301's table (manufacturer codes,
        /// newer revisions) representable. Equality and hashing go by the wire value, so a
        /// hand-built `Other(0x0602_0000)` equals `ObjectDoesNotExist`.
        #[derive(Debug, Clone, Copy)]
        pub enum AbortCode {
            $( $(#[$m])* #[doc = $text] $name, )*
            /// A code not in CiA 301's table.
            Other(u32),
        }

        impl AbortCode {
            /// Every code CiA 301 defines, in table order.
            pub const ALL: &'static [AbortCode] = &[$(AbortCode::$name,)*];

            /// Maps a wire value to a code; unknown values become [`AbortCode::Other`].
            pub fn from_u32(v: u32) -> Self {
                match v {
                    $( $code => AbortCode::$name, )*
                    other => AbortCode::Other(other),
                }
            }

            /// The wire value.
            pub fn as_u32(self) -> u32 {
                match self {
                    $( AbortCode::$name => $code, )*
                    AbortCode::Other(v) => v,
                }
            }

            /// CiA 301's description of the code.
            pub fn description(self) -> &'static str {
                match self {
                    $( AbortCode::$name => $text, )*
                    AbortCode::Other(_) => "Unknown abort code",
                }
            }
        }
    };
}

abort_codes! {
    ToggleBitNotAlternated = 0x0503_0000, "Toggle bit not alternated";
    SdoProtocolTimedOut = 0x0504_0000, "SDO protocol timed out";
    InvalidCommandSpecifier = 0x0504_0001, "Client/server command specifier not valid or unknown";
    InvalidBlockSize = 0x0504_0002, "Invalid block size (block mode only)";
    InvalidSequenceNumber = 0x0504_0003, "Invalid sequence number (block mode only)";
    CrcError = 0x0504_0004, "CRC error (block mode only)";
    OutOfMemory = 0x0504_0005, "Out of memory";
    UnsupportedAccess = 0x0601_0000, "Unsupported access to an object";
    ReadWriteOnly = 0x0601_0001, "Attempt to read a write only object";
    WriteReadOnly = 0x0601_0002, "Attempt to write a read only object";
    ObjectDoesNotExist = 0x0602_0000, "Object does not exist in the object dictionary";
    CannotMapToPdo = 0x0604_0041, "Object cannot be mapped to the PDO";
    PdoLengthExceeded = 0x0604_0042, "The number and length of the objects to be mapped would exceed PDO length";
    GeneralParameterIncompatibility = 0x0604_0043, "General parameter incompatibility reason";
    GeneralInternalIncompatibility = 0x0604_0047, "General internal incompatibility in the device";
    HardwareError = 0x0606_0000, "Access failed due to a hardware error";
    LengthMismatch = 0x0607_0010, "Data type does not match, length of service parameter does not match";
    LengthTooHigh = 0x0607_0012, "Data type does not match, length of service parameter too high";
    LengthTooLow = 0x0607_0013, "Data type does not match, length of service parameter too low";
    SubIndexDoesNotExist = 0x0609_0011, "Sub-index does not exist";
    InvalidValue = 0x0609_0030, "Invalid value for parameter (download only)";
    ValueTooHigh = 0x0609_0031, "Value of parameter written too high (download only)";
    ValueTooLow = 0x0609_0032, "Value of parameter written too low (download only)";
    MaxLessThanMin = 0x0609_0036, "Maximum value is less than minimum value";
    ResourceNotAvailable = 0x060A_0023, "Resource not available: SDO connection";
    GeneralError = 0x0800_0000, "General error";
    CannotStore = 0x0800_0020, "Data cannot be transferred or stored to the application";
    CannotStoreLocalControl = 0x0800_0021, "Data cannot be transferred or stored to the application because of local control";
    CannotStoreDeviceState = 0x0800_0022, "Data cannot be transferred or stored to the application because of the present device state";
    NoObjectDictionary = 0x0800_0023, "Object dictionary dynamic generation fails or no object dictionary is present";
    NoDataAvailable = 0x0800_0024, "No data available";
}

impl PartialEq for AbortCode {
    fn eq(&self, other: &Self) -> bool {
        self.as_u32() == other.as_u32()
    }
}

impl Eq for AbortCode {}

impl std::hash::Hash for AbortCode {
    fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
        self.as_u32().hash(state);
    }
}

impl From<u32> for AbortCode {
    fn from(v: u32) -> Self {
        Self::from_u32(v)
    }
}

impl From<AbortCode> for u32 {
    fn from(c: AbortCode) -> u32 {
        c.as_u32()
    }
}

/// `0x06020000 (Object does not exist in the object dictionary)`.
impl fmt::Display for AbortCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "0x{:08X} ({})", self.as_u32(), self.description())
    }
}

impl std::error::Error for AbortCode {}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn known_codes_by_hand() {
        assert_eq!(
            AbortCode::from_u32(0x0602_0000),
            AbortCode::ObjectDoesNotExist
        );
        assert_eq!(AbortCode::SubIndexDoesNotExist.as_u32(), 0x0609_0011);
        assert_eq!(AbortCode::CannotStoreDeviceState.as_u32(), 0x0800_0022);
        assert_eq!(AbortCode::PdoLengthExceeded.as_u32(), 0x0604_0042);
        assert_eq!(AbortCode::ALL.len(), 31);
        assert_eq!(
            AbortCode::WriteReadOnly.to_string(),
            "0x06010002 (Attempt to write a read only object)"
        );
    }

    #[test]
    fn unknown_code_is_kept() {
        let c = AbortCode::from_u32(0x1234_5678);
        assert_eq!(c, AbortCode::Other(0x1234_5678));
        assert_eq!(c.as_u32(), 0x1234_5678);
        assert_eq!(c.description(), "Unknown abort code");
        assert_eq!(AbortCode::Other(0x0602_0000), AbortCode::ObjectDoesNotExist);
    }

    #[test]
    fn table_codes_are_distinct() {
        for (i, a) in AbortCode::ALL.iter().enumerate() {
            for b in &AbortCode::ALL[i + 1..] {
                assert_ne!(a.as_u32(), b.as_u32());
            }
        }
    }

    proptest! {
        #[test]
        fn u32_roundtrip(v: u32) {
            prop_assert_eq!(AbortCode::from_u32(v).as_u32(), v);
        }
    }
}
