//! The layout of a PDO as the dictionary stores it (0x1600../0x1A00.., CiA 301 §7.4.8.2):
//! direction, mapping entries and their validation against the dictionary's objects.
//!
//! It lives under `od` because the dictionary itself checks every write to a mapping parameter
//! (`comm::check_write`); packing and unpacking frames by a mapping is `canopen::pdo`'s, which
//! re-exports these types. So `od` needs nothing from `pdo`, and `pdo` builds on `od`.

use std::fmt;

use super::{DataType, ObjectDictionary};
use crate::canopen::abort::AbortCode;

/// PDO direction, seen from the device owning the dictionary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PdoDirection {
    /// Receive PDO: the device consumes it and writes mapped objects.
    Rx,
    /// Transmit PDO: the device produces it from mapped objects.
    Tx,
}

/// Largest PDO payload on classic CAN, in bits.
pub const MAX_PDO_BITS: u32 = 64;

/// One mapped object: `index << 16 | sub << 8 | bit length` in 0x1600/0x1A00.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MappingEntry {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// Length in bits.
    pub bits: u8,
}

impl MappingEntry {
    /// An entry.
    pub fn new(index: u16, sub: u8, bits: u8) -> Self {
        Self { index, sub, bits }
    }

    /// Parses a mapping-parameter value.
    pub fn from_u32(v: u32) -> Self {
        Self {
            index: (v >> 16) as u16,
            sub: (v >> 8) as u8,
            bits: v as u8,
        }
    }

    /// The mapping-parameter value.
    pub fn to_u32(self) -> u32 {
        (u32::from(self.index) << 16) | (u32::from(self.sub) << 8) | u32::from(self.bits)
    }

    /// Checks that the object exists, may be mapped in this direction, and that the bit length
    /// equals its type's size. Returns the type.
    pub fn validate(
        &self,
        od: &ObjectDictionary,
        dir: PdoDirection,
    ) -> Result<DataType, AbortCode> {
        let e = od.entry(self.index, self.sub)?;
        let access_ok = match dir {
            PdoDirection::Rx => e.access.writable(),
            PdoDirection::Tx => e.access.readable(),
        };
        if !e.pdo_mappable || !access_ok {
            return Err(AbortCode::CannotBeMapped);
        }
        let ty = e.data_type();
        match ty.bit_size() {
            None => Err(AbortCode::CannotBeMapped),
            Some(b) if b != u32::from(self.bits) => Err(AbortCode::GeneralParameterIncompatibility),
            Some(_) => Ok(ty),
        }
    }
}

impl fmt::Display for MappingEntry {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "0x{:04X}:{} ({} bits)", self.index, self.sub, self.bits)
    }
}

/// An ordered PDO mapping.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct PdoMapping {
    entries: Vec<MappingEntry>,
}

impl PdoMapping {
    /// A mapping (not yet validated).
    pub fn new(entries: Vec<MappingEntry>) -> Self {
        Self { entries }
    }

    /// Reads the mapping stored at `mapping_index` (0x1600.. / 0x1A00..), sub 0 entries.
    pub fn from_od(od: &ObjectDictionary, mapping_index: u16) -> Result<Self, AbortCode> {
        let n = od.get_u64(mapping_index, 0)? as u8;
        let entries = (1..=n)
            .map(|s| {
                od.get_u64(mapping_index, s)
                    .map(|v| MappingEntry::from_u32(v as u32))
            })
            .collect::<Result<_, _>>()?;
        Ok(Self { entries })
    }

    /// The entries in PDO order.
    pub fn entries(&self) -> &[MappingEntry] {
        &self.entries
    }

    /// Sum of the entries' bit lengths.
    pub fn total_bits(&self) -> u32 {
        self.entries.iter().map(|e| u32::from(e.bits)).sum()
    }

    /// PDO length in bytes.
    pub fn byte_len(&self) -> usize {
        self.total_bits().div_ceil(8) as usize
    }

    /// Validates every entry and the total length (≤ 64 bits, abort 0x06040042 otherwise).
    pub fn validate(&self, od: &ObjectDictionary, dir: PdoDirection) -> Result<(), AbortCode> {
        if self.entries.len() > 8 || self.total_bits() > MAX_PDO_BITS {
            return Err(AbortCode::MappingLengthExceeded);
        }
        for e in &self.entries {
            e.validate(od, dir)?;
        }
        Ok(())
    }
}
