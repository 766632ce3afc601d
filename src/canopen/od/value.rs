//! CiA 301 data types and typed values, with their little-endian wire encoding.

use crate::canopen::abort::AbortCode;

/// Basic data types with their CiA 301 object-dictionary codes (table 44, index 0x0001..).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DataType {
    /// 0x0001.
    Boolean,
    /// 0x0002.
    Integer8,
    /// 0x0003.
    Integer16,
    /// 0x0004.
    Integer32,
    /// 0x0005.
    Unsigned8,
    /// 0x0006.
    Unsigned16,
    /// 0x0007.
    Unsigned32,
    /// 0x0008.
    Real32,
    /// 0x0009.
    VisibleString,
    /// 0x000A.
    OctetString,
    /// 0x000F.
    Domain,
    /// 0x0011.
    Real64,
    /// 0x0015.
    Integer64,
    /// 0x001B.
    Unsigned64,
}

impl DataType {
    /// The CiA 301 data type code (the index of its definition in the OD).
    pub fn code(self) -> u16 {
        match self {
            DataType::Boolean => 0x0001,
            DataType::Integer8 => 0x0002,
            DataType::Integer16 => 0x0003,
            DataType::Integer32 => 0x0004,
            DataType::Unsigned8 => 0x0005,
            DataType::Unsigned16 => 0x0006,
            DataType::Unsigned32 => 0x0007,
            DataType::Real32 => 0x0008,
            DataType::VisibleString => 0x0009,
            DataType::OctetString => 0x000A,
            DataType::Domain => 0x000F,
            DataType::Real64 => 0x0011,
            DataType::Integer64 => 0x0015,
            DataType::Unsigned64 => 0x001B,
        }
    }

    /// Inverse of [`DataType::code`] (for EDS files).
    pub fn from_code(code: u16) -> Option<Self> {
        Some(match code {
            0x0001 => DataType::Boolean,
            0x0002 => DataType::Integer8,
            0x0003 => DataType::Integer16,
            0x0004 => DataType::Integer32,
            0x0005 => DataType::Unsigned8,
            0x0006 => DataType::Unsigned16,
            0x0007 => DataType::Unsigned32,
            0x0008 => DataType::Real32,
            0x0009 => DataType::VisibleString,
            0x000A => DataType::OctetString,
            0x000F => DataType::Domain,
            0x0011 => DataType::Real64,
            0x0015 => DataType::Integer64,
            0x001B => DataType::Unsigned64,
            _ => return None,
        })
    }

    /// Size in bits as mapped into a PDO (BOOLEAN is one bit), `None` for variable-size types.
    pub fn bit_size(self) -> Option<u32> {
        Some(match self {
            DataType::Boolean => 1,
            DataType::Integer8 | DataType::Unsigned8 => 8,
            DataType::Integer16 | DataType::Unsigned16 => 16,
            DataType::Integer32 | DataType::Unsigned32 | DataType::Real32 => 32,
            DataType::Integer64 | DataType::Unsigned64 | DataType::Real64 => 64,
            DataType::VisibleString | DataType::OctetString | DataType::Domain => return None,
        })
    }

    /// Size in bytes in an SDO transfer, `None` for variable-size types.
    pub fn byte_size(self) -> Option<usize> {
        self.bit_size().map(|b| b.div_ceil(8) as usize)
    }
}

/// A typed value. Variants of the same type compare numerically (used for min/max limits).
#[derive(Debug, Clone, PartialEq, PartialOrd)]
pub enum Value {
    /// BOOLEAN.
    Boolean(bool),
    /// INTEGER8.
    Integer8(i8),
    /// INTEGER16.
    Integer16(i16),
    /// INTEGER32.
    Integer32(i32),
    /// INTEGER64.
    Integer64(i64),
    /// UNSIGNED8.
    Unsigned8(u8),
    /// UNSIGNED16.
    Unsigned16(u16),
    /// UNSIGNED32.
    Unsigned32(u32),
    /// UNSIGNED64.
    Unsigned64(u64),
    /// REAL32.
    Real32(f32),
    /// REAL64.
    Real64(f64),
    /// VISIBLE_STRING (ASCII).
    VisibleString(String),
    /// OCTET_STRING.
    OctetString(Vec<u8>),
    /// DOMAIN.
    Domain(Vec<u8>),
}

impl Value {
    /// The value's data type.
    pub fn data_type(&self) -> DataType {
        match self {
            Value::Boolean(_) => DataType::Boolean,
            Value::Integer8(_) => DataType::Integer8,
            Value::Integer16(_) => DataType::Integer16,
            Value::Integer32(_) => DataType::Integer32,
            Value::Integer64(_) => DataType::Integer64,
            Value::Unsigned8(_) => DataType::Unsigned8,
            Value::Unsigned16(_) => DataType::Unsigned16,
            Value::Unsigned32(_) => DataType::Unsigned32,
            Value::Unsigned64(_) => DataType::Unsigned64,
            Value::Real32(_) => DataType::Real32,
            Value::Real64(_) => DataType::Real64,
            Value::VisibleString(_) => DataType::VisibleString,
            Value::OctetString(_) => DataType::OctetString,
            Value::Domain(_) => DataType::Domain,
        }
    }

    /// The little-endian wire bytes of a value of at most 8 bytes, zero-extended into a u64
    /// (what a PDO packs, without allocating); `None` for strings and domains.
    pub fn to_le_u64(&self) -> Option<u64> {
        Some(match self {
            Value::Boolean(b) => u64::from(*b),
            Value::Integer8(v) => u64::from(*v as u8),
            Value::Integer16(v) => u64::from(*v as u16),
            Value::Integer32(v) => u64::from(*v as u32),
            Value::Integer64(v) => *v as u64,
            Value::Unsigned8(v) => u64::from(*v),
            Value::Unsigned16(v) => u64::from(*v),
            Value::Unsigned32(v) => u64::from(*v),
            Value::Unsigned64(v) => *v,
            Value::Real32(v) => u64::from(v.to_bits()),
            Value::Real64(v) => v.to_bits(),
            Value::VisibleString(_) | Value::OctetString(_) | Value::Domain(_) => return None,
        })
    }

    /// Little-endian wire bytes (BOOLEAN as one byte 0/1).
    pub fn to_bytes(&self) -> Vec<u8> {
        match self {
            Value::Boolean(b) => vec![u8::from(*b)],
            Value::Integer8(v) => v.to_le_bytes().to_vec(),
            Value::Integer16(v) => v.to_le_bytes().to_vec(),
            Value::Integer32(v) => v.to_le_bytes().to_vec(),
            Value::Integer64(v) => v.to_le_bytes().to_vec(),
            Value::Unsigned8(v) => v.to_le_bytes().to_vec(),
            Value::Unsigned16(v) => v.to_le_bytes().to_vec(),
            Value::Unsigned32(v) => v.to_le_bytes().to_vec(),
            Value::Unsigned64(v) => v.to_le_bytes().to_vec(),
            Value::Real32(v) => v.to_le_bytes().to_vec(),
            Value::Real64(v) => v.to_le_bytes().to_vec(),
            Value::VisibleString(s) => s.as_bytes().to_vec(),
            Value::OctetString(b) | Value::Domain(b) => b.clone(),
        }
    }

    /// Parses wire bytes as `ty`. A fixed-size type must get exactly its size (SDO aborts
    /// 0x06070012 / 0x06070013 otherwise); a VISIBLE_STRING must be ASCII.
    pub fn from_bytes(ty: DataType, b: &[u8]) -> Result<Self, AbortCode> {
        if let Some(n) = ty.byte_size() {
            if b.len() > n {
                return Err(AbortCode::LengthTooHigh);
            }
            if b.len() < n {
                return Err(AbortCode::LengthTooLow);
            }
        }
        fn arr<const N: usize>(b: &[u8]) -> [u8; N] {
            let mut a = [0u8; N];
            a.copy_from_slice(&b[..N]);
            a
        }
        Ok(match ty {
            DataType::Boolean => match b[0] {
                0 => Value::Boolean(false),
                1 => Value::Boolean(true),
                _ => return Err(AbortCode::InvalidValue),
            },
            DataType::Integer8 => Value::Integer8(i8::from_le_bytes(arr(b))),
            DataType::Integer16 => Value::Integer16(i16::from_le_bytes(arr(b))),
            DataType::Integer32 => Value::Integer32(i32::from_le_bytes(arr(b))),
            DataType::Integer64 => Value::Integer64(i64::from_le_bytes(arr(b))),
            DataType::Unsigned8 => Value::Unsigned8(b[0]),
            DataType::Unsigned16 => Value::Unsigned16(u16::from_le_bytes(arr(b))),
            DataType::Unsigned32 => Value::Unsigned32(u32::from_le_bytes(arr(b))),
            DataType::Unsigned64 => Value::Unsigned64(u64::from_le_bytes(arr(b))),
            DataType::Real32 => Value::Real32(f32::from_le_bytes(arr(b))),
            DataType::Real64 => Value::Real64(f64::from_le_bytes(arr(b))),
            DataType::VisibleString => {
                if !b.is_ascii() {
                    return Err(AbortCode::InvalidValue);
                }
                Value::VisibleString(b.iter().map(|&c| c as char).collect())
            }
            DataType::OctetString => Value::OctetString(b.to_vec()),
            DataType::Domain => Value::Domain(b.to_vec()),
        })
    }

    /// The value as u64 if it is an unsigned integer (convenience for communication objects).
    pub fn as_u64(&self) -> Option<u64> {
        match *self {
            Value::Unsigned8(v) => Some(v.into()),
            Value::Unsigned16(v) => Some(v.into()),
            Value::Unsigned32(v) => Some(v.into()),
            Value::Unsigned64(v) => Some(v),
            _ => None,
        }
    }

    /// The value as i64 if it is an integer type of at most 32 bits or INTEGER64.
    pub fn as_i64(&self) -> Option<i64> {
        match *self {
            Value::Integer8(v) => Some(v.into()),
            Value::Integer16(v) => Some(v.into()),
            Value::Integer32(v) => Some(v.into()),
            Value::Integer64(v) => Some(v),
            Value::Unsigned8(v) => Some(v.into()),
            Value::Unsigned16(v) => Some(v.into()),
            Value::Unsigned32(v) => Some(v.into()),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The allocation-free PDO path packs exactly the wire bytes.
        #[test]
        fn le_u64_is_the_wire_bytes(x in any::<u64>(), f in any::<f64>()) {
            let vals = [
                Value::Boolean(x & 1 == 1),
                Value::Integer8(x as i8),
                Value::Integer16(x as i16),
                Value::Integer32(x as i32),
                Value::Integer64(x as i64),
                Value::Unsigned8(x as u8),
                Value::Unsigned16(x as u16),
                Value::Unsigned32(x as u32),
                Value::Unsigned64(x),
                Value::Real32(f as f32),
                Value::Real64(f),
            ];
            for v in vals {
                let mut b = [0u8; 8];
                let w = v.to_bytes();
                b[..w.len()].copy_from_slice(&w);
                prop_assert_eq!(v.to_le_u64(), Some(u64::from_le_bytes(b)), "{:?}", v);
            }
            prop_assert_eq!(Value::VisibleString("ab".into()).to_le_u64(), None);
        }
    }

    #[test]
    fn wire_bytes_by_hand() {
        assert_eq!(
            Value::Unsigned32(0x1234_5678).to_bytes(),
            [0x78, 0x56, 0x34, 0x12]
        );
        assert_eq!(Value::Integer16(-2).to_bytes(), [0xFE, 0xFF]);
        assert_eq!(Value::Real32(1.0).to_bytes(), [0x00, 0x00, 0x80, 0x3F]);
        assert_eq!(Value::Boolean(true).to_bytes(), [0x01]);
        assert_eq!(
            Value::from_bytes(DataType::Integer32, &[0xFF, 0xFF, 0xFF, 0xFF]),
            Ok(Value::Integer32(-1))
        );
    }

    #[test]
    fn length_checks() {
        assert_eq!(
            Value::from_bytes(DataType::Unsigned16, &[1, 2, 3]),
            Err(AbortCode::LengthTooHigh)
        );
        assert_eq!(
            Value::from_bytes(DataType::Unsigned16, &[1]),
            Err(AbortCode::LengthTooLow)
        );
        assert_eq!(
            Value::from_bytes(DataType::Boolean, &[2]),
            Err(AbortCode::InvalidValue)
        );
        assert_eq!(
            Value::from_bytes(DataType::VisibleString, &[0xC3, 0xA9]),
            Err(AbortCode::InvalidValue)
        );
        assert_eq!(
            Value::from_bytes(DataType::VisibleString, b"arm"),
            Ok(Value::VisibleString("arm".into()))
        );
    }

    #[test]
    fn codes_roundtrip() {
        for code in 0..0x30u16 {
            if let Some(t) = DataType::from_code(code) {
                assert_eq!(t.code(), code);
            }
        }
        assert_eq!(DataType::Unsigned64.code(), 0x1B);
    }
}
