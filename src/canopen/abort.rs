//! SDO abort codes (CiA 301, table "SDO abort codes").
//!
//! An abort code is a *device's answer*: the server (or client) tells its peer why a transfer
//! ended. It is kept apart from link failures (timeouts, malformed frames) in
//! `SdoError` (in `canopen::sdo`). Codes this crate does not know are preserved verbatim as
//! [`AbortCode::Other`], because manufacturers do send private codes and a log line that
//! hides the number is useless for a support call.

use std::fmt;

macro_rules! abort_codes {
    ($( $(#[$meta:meta])* $name:ident = $code:literal, $text:literal; )*) => {
        /// Every SDO abort code defined by CiA 301, plus [`AbortCode::Other`] for the rest.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum AbortCode {
            $( $(#[$meta])* #[doc = concat!("`", stringify!($code), "`: ", $text, ".")] $name, )*
            /// A code CiA 301 does not define (manufacturer-specific or garbage), kept as sent.
            Other(u32),
        }

        impl AbortCode {
            /// All codes defined by CiA 301, in table order (useful for exhaustive tests).
            pub const ALL: &'static [AbortCode] = &[$(AbortCode::$name),*];

            /// Maps a wire value to a code; unknown values become [`AbortCode::Other`].
            pub const fn from_u32(code: u32) -> Self {
                match code {
                    $( $code => AbortCode::$name, )*
                    other => AbortCode::Other(other),
                }
            }

            /// The 32-bit wire value (sent little-endian in bytes 4..8 of the abort frame).
            pub const fn as_u32(self) -> u32 {
                match self {
                    $( AbortCode::$name => $code, )*
                    AbortCode::Other(code) => code,
                }
            }

            /// CiA 301's description of the code, for messages a person reads.
            pub const fn description(self) -> &'static str {
                match self {
                    $( AbortCode::$name => $text, )*
                    AbortCode::Other(_) => "unknown abort code",
                }
            }
        }
    };
}

abort_codes! {
    ToggleBitNotAlternated = 0x0503_0000, "toggle bit not alternated";
    Timeout = 0x0504_0000, "SDO protocol timed out";
    InvalidCommandSpecifier = 0x0504_0001, "client/server command specifier not valid or unknown";
    InvalidBlockSize = 0x0504_0002, "invalid block size (block mode only)";
    InvalidSequenceNumber = 0x0504_0003, "invalid sequence number (block mode only)";
    CrcError = 0x0504_0004, "CRC error (block mode only)";
    OutOfMemory = 0x0504_0005, "out of memory";
    UnsupportedAccess = 0x0601_0000, "unsupported access to an object";
    ReadOfWriteOnly = 0x0601_0001, "attempt to read a write-only object";
    WriteOfReadOnly = 0x0601_0002, "attempt to write a read-only object";
    ObjectDoesNotExist = 0x0602_0000, "object does not exist in the object dictionary";
    CannotBeMapped = 0x0604_0041, "object cannot be mapped to the PDO";
    MappingLengthExceeded = 0x0604_0042,
        "the number and length of the objects to be mapped would exceed the PDO length";
    GeneralParameterIncompatibility = 0x0604_0043, "general parameter incompatibility reason";
    GeneralInternalIncompatibility = 0x0604_0047, "general internal incompatibility in the device";
    HardwareError = 0x0606_0000, "access failed due to a hardware error";
    LengthMismatch = 0x0607_0010,
        "data type does not match, length of service parameter does not match";
    LengthTooHigh = 0x0607_0012, "data type does not match, length of service parameter too high";
    LengthTooLow = 0x0607_0013, "data type does not match, length of service parameter too low";
    SubIndexDoesNotExist = 0x0609_0011, "sub-index does not exist";
    InvalidValue = 0x0609_0030, "invalid value for parameter (download only)";
    ValueTooHigh = 0x0609_0031, "value of parameter written too high (download only)";
    ValueTooLow = 0x0609_0032, "value of parameter written too low (download only)";
    MaxLessThanMin = 0x0609_0036, "maximum value is less than minimum value";
    ResourceNotAvailable = 0x060A_0023, "resource not available: SDO connection";
    GeneralError = 0x0800_0000, "general error";
    CannotStore = 0x0800_0020, "data cannot be transferred or stored to the application";
    CannotStoreLocalControl = 0x0800_0021,
        "data cannot be transferred or stored to the application because of local control";
    CannotStoreDeviceState = 0x0800_0022,
        "data cannot be transferred or stored to the application because of the present device state";
    NoObjectDictionary = 0x0800_0023,
        "object dictionary dynamic generation fails or no object dictionary is present";
    NoDataAvailable = 0x0800_0024, "no data available";
}

impl From<u32> for AbortCode {
    fn from(code: u32) -> Self {
        AbortCode::from_u32(code)
    }
}

impl From<AbortCode> for u32 {
    fn from(code: AbortCode) -> Self {
        code.as_u32()
    }
}

/// `0x06020000 (object does not exist in the object dictionary)`: the number first, because
/// that is what device manuals index by, then the text, because that is what people read.
impl fmt::Display for AbortCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "0x{:08X} ({})", self.as_u32(), self.description())
    }
}

impl std::error::Error for AbortCode {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_31_cia301_codes_roundtrip() {
        assert_eq!(AbortCode::ALL.len(), 31);
        for &code in AbortCode::ALL {
            assert_eq!(AbortCode::from_u32(code.as_u32()), code);
            assert!(!matches!(code, AbortCode::Other(_)));
            assert_ne!(code.description(), "unknown abort code");
        }
        let mut values: Vec<u32> = AbortCode::ALL.iter().map(|c| c.as_u32()).collect();
        values.sort_unstable();
        values.dedup();
        assert_eq!(values.len(), 31, "duplicate wire values");
    }

    #[test]
    fn spot_check_values_from_cia301() {
        assert_eq!(AbortCode::ToggleBitNotAlternated.as_u32(), 0x0503_0000);
        assert_eq!(
            AbortCode::from_u32(0x0504_0001),
            AbortCode::InvalidCommandSpecifier
        );
        assert_eq!(
            AbortCode::from_u32(0x0602_0000),
            AbortCode::ObjectDoesNotExist
        );
        assert_eq!(
            AbortCode::from_u32(0x0609_0011),
            AbortCode::SubIndexDoesNotExist
        );
        assert_eq!(
            AbortCode::from_u32(0x060A_0023),
            AbortCode::ResourceNotAvailable
        );
        assert_eq!(AbortCode::from_u32(0x0800_0024), AbortCode::NoDataAvailable);
    }

    #[test]
    fn unknown_codes_are_kept() {
        let c = AbortCode::from_u32(0x1234_5678);
        assert_eq!(c, AbortCode::Other(0x1234_5678));
        assert_eq!(c.as_u32(), 0x1234_5678);
        assert_eq!(c.to_string(), "0x12345678 (unknown abort code)");
    }

    #[test]
    fn display_names_number_and_text() {
        assert_eq!(
            AbortCode::ObjectDoesNotExist.to_string(),
            "0x06020000 (object does not exist in the object dictionary)"
        );
    }
}
