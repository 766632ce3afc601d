//! CiA 306 electronic data sheets (EDS) and device configuration files (DCF): a drive's
//! object dictionary as its vendor describes it, read into typed sections and written back.
//!
//! - [`parse`] / [`load`]: the text (or a file, at most [`MAX_BYTES`]) into an [`Eds`]. Every
//!   section is accounted for: [FileInfo], [DeviceInfo], \[DummyUsage\], the three object lists,
//!   each object `[XXXX]` and its `[XXXXsubY]` sections, CompactSubObj arrays with their
//!   `[XXXXName]`/`[XXXXValue]`, `[XXXXObjectLinks]`, \[DeviceComissioning\]; any other section
//!   (\[Comments\], \[Tools\], modular-device sections) is kept as it is written
//!   ([`Eds::other_sections`]) and written back, and a key an entry does not interpret is kept
//!   in its `extra` list. A malformed file is an [`EdsError`] naming file:line and what is
//!   wrong — a duplicate section or key, an object listed but without a section (or the other
//!   way round), a sub-index beyond SubNumber, a number that does not parse or does not fit its
//!   DataType, binary data — never a panic and never a section dropped.
//! - [`EdsVar::default_value`] and friends: a raw value resolved for a node id into urcan's
//!   [`Value`] (decimal, `0x` hex, leading-`0` octal, `$NODEID+…`/`…+$NODEID`, reals, strings).
//! - [`write`](fn@write) / [`write_dcf`]: the text back; a DCF is the EDS with a ParameterValue for each
//!   value written to the drive and \[DeviceComissioning\] NodeID/Baudrate.
//!
//! urcan reads EDS files with its own parser on a small INI layer ([`ini`]) rather than a crate:
//! docs/architecture.md ("EDS files") says why.

pub mod ini;
pub mod number;
mod read;
mod write;

#[cfg(test)]
mod tests;

use std::collections::BTreeMap;
use std::path::Path;

pub use crate::canopen::od::Value;
pub use write::{write, write_dcf};

/// The largest EDS/DCF urcan reads: vendors' complete files are 100–600 KiB; anything far
/// larger is not a data sheet.
pub const MAX_BYTES: usize = 4 * 1024 * 1024;

/// A malformed EDS: where and what.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{file}:{line}: {message}")]
pub struct EdsError {
    /// The file, as given to [`parse`] or [`load`].
    pub file: String,
    /// 1-based line (0 when the file could not be read at all).
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

/// A parsed EDS or DCF.
#[derive(Debug, Clone, PartialEq)]
pub struct Eds {
    /// The file name given to [`parse`], for messages.
    pub file: String,
    /// [FileInfo].
    pub file_info: FileInfo,
    /// [DeviceInfo].
    pub device_info: DeviceInfo,
    /// \[DummyUsage\]: data type index (0x0001..=0x0007) → whether it may be mapped as a dummy.
    pub dummy_usage: BTreeMap<u16, bool>,
    /// \[DeviceComissioning\] (CiA 306's spelling), in a DCF.
    pub commissioning: Option<Commissioning>,
    /// Every object, by index.
    pub objects: BTreeMap<u16, EdsObject>,
    /// \[MandatoryObjects\], in file order.
    pub mandatory: Vec<u16>,
    /// \[OptionalObjects\], in file order.
    pub optional: Vec<u16>,
    /// \[ManufacturerObjects\], in file order.
    pub manufacturer: Vec<u16>,
    /// Sections urcan does not interpret (\[Comments\], \[Tools\], …), as written.
    pub other_sections: Vec<ini::Section>,
    /// What is inconsistent but readable (an object list whose SupportedObjects disagrees with
    /// its entries), each naming file:line; `urcan` prints them. Not part of the written file.
    pub warnings: Vec<EdsError>,
}

/// [FileInfo]: the file's own description, keys as written, in file order.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FileInfo {
    /// (key, value) pairs.
    pub pairs: Vec<(String, String)>,
}

impl FileInfo {
    /// The value of `key` (case-insensitive).
    pub fn get(&self, key: &str) -> Option<&str> {
        self.pairs
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(key))
            .map(|(_, v)| v.as_str())
    }
}

/// [DeviceInfo]: who made the device and what its communication can do.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct DeviceInfo {
    /// VendorName.
    pub vendor_name: Option<String>,
    /// VendorNumber (0x1018:01).
    pub vendor_number: Option<u32>,
    /// ProductName.
    pub product_name: Option<String>,
    /// ProductNumber (0x1018:02).
    pub product_number: Option<u32>,
    /// RevisionNumber (0x1018:03).
    pub revision_number: Option<u32>,
    /// OrderCode.
    pub order_code: Option<String>,
    /// The bit rates marked supported (`BaudRate_N=1`), kbit/s, ascending.
    pub baud_rates: Vec<u32>,
    /// The `BaudRate_N` keys marked unsupported (`=0`), kbit/s, so that they are written back.
    pub baud_rates_unsupported: Vec<u32>,
    /// SimpleBootUpSlave.
    pub simple_boot_up_slave: bool,
    /// SimpleBootUpMaster.
    pub simple_boot_up_master: bool,
    /// Granularity: the mapping granularity in bits (0: no mapping, 8: byte-wise, 1: bit-wise).
    pub granularity: u8,
    /// DynamicChannelsSupported (CiA 302-4).
    pub dynamic_channels_supported: u8,
    /// NrOfRXPDO.
    pub nr_of_rx_pdo: u16,
    /// NrOfTXPDO.
    pub nr_of_tx_pdo: u16,
    /// LSS_Supported.
    pub lss_supported: bool,
    /// Other keys (GroupMessaging, CompactPDO, …) as written.
    pub extra: Vec<(String, String)>,
}

/// \[DeviceComissioning\] of a DCF: how this device is configured on its network.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Commissioning {
    /// NodeID.
    pub node_id: Option<u8>,
    /// NodeName.
    pub node_name: Option<String>,
    /// Baudrate, kbit/s.
    pub baudrate: Option<u32>,
    /// NetNumber.
    pub net_number: Option<u32>,
    /// NetworkName.
    pub network_name: Option<String>,
    /// CANopenManager.
    pub canopen_manager: Option<bool>,
    /// LSS_SerialNumber.
    pub lss_serial_number: Option<u32>,
    /// Other keys as written.
    pub extra: Vec<(String, String)>,
}

/// Object code of CiA 301 table 42 as CiA 306's ObjectType gives it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ObjectType {
    /// 0x0, NULL.
    Null,
    /// 0x2, DOMAIN.
    Domain,
    /// 0x5, DEFTYPE.
    DefType,
    /// 0x6, DEFSTRUCT.
    DefStruct,
    /// 0x7, VAR (the default when ObjectType is absent).
    Var,
    /// 0x8, ARRAY.
    Array,
    /// 0x9, RECORD.
    Record,
}

impl ObjectType {
    /// The object code.
    pub fn code(self) -> u8 {
        match self {
            ObjectType::Null => 0x0,
            ObjectType::Domain => 0x2,
            ObjectType::DefType => 0x5,
            ObjectType::DefStruct => 0x6,
            ObjectType::Var => 0x7,
            ObjectType::Array => 0x8,
            ObjectType::Record => 0x9,
        }
    }

    /// Inverse of [`ObjectType::code`].
    pub fn from_code(c: u32) -> Option<Self> {
        Some(match c {
            0x0 => ObjectType::Null,
            0x2 => ObjectType::Domain,
            0x5 => ObjectType::DefType,
            0x6 => ObjectType::DefStruct,
            0x7 => ObjectType::Var,
            0x8 => ObjectType::Array,
            0x9 => ObjectType::Record,
            _ => return None,
        })
    }

    /// Whether the object has sub-index sections (ARRAY, RECORD, DEFSTRUCT) rather than a
    /// value of its own.
    pub fn has_subs(self) -> bool {
        matches!(
            self,
            ObjectType::Array | ObjectType::Record | ObjectType::DefStruct
        )
    }
}

/// One object `[XXXX]` with its sub-entries.
#[derive(Debug, Clone, PartialEq)]
pub struct EdsObject {
    /// Index.
    pub index: u16,
    /// ParameterName.
    pub name: String,
    /// ObjectType.
    pub object_type: ObjectType,
    /// SubNumber (ARRAY/RECORD/DEFSTRUCT): the number of sub-indices, sub 0 included.
    pub sub_number: Option<u8>,
    /// CompactSubObj (ARRAY): subs 1..=N described once in the object's section.
    pub compact_sub_obj: Option<u8>,
    /// ObjFlags (bit 0: refuse write on download, bit 1: refuse read on scan).
    pub obj_flags: u32,
    /// A VAR's (DOMAIN's, DEFTYPE's) own value: sub 0.
    pub var: Option<EdsVar>,
    /// ARRAY/RECORD/DEFSTRUCT sub-entries (CompactSubObj expanded).
    pub subs: BTreeMap<u8, EdsVar>,
    /// `[XXXXObjectLinks]`: the objects this one is linked to.
    pub links: Vec<u16>,
    /// Keys of an ARRAY/RECORD header urcan does not interpret, as written (for a VAR they are
    /// in its [`EdsVar::extra`]).
    pub extra: Vec<(String, String)>,
    /// 1-based line of the `[XXXX]` header.
    pub line: usize,
}

/// One value-carrying entry: a VAR object or a sub-index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EdsVar {
    /// ParameterName.
    pub name: String,
    /// DataType: the CiA 301 type index (0x0007 = UNSIGNED32, 0x0009 = VISIBLE_STRING,
    /// 0x000F = DOMAIN, …).
    pub data_type: u16,
    /// AccessType.
    pub access: AccessType,
    /// PDOMapping.
    pub pdo_mapping: bool,
    /// DefaultValue, raw text (absent: none given).
    pub default: Option<String>,
    /// ParameterValue (a DCF's configured value), raw text.
    pub parameter_value: Option<String>,
    /// LowLimit, raw text.
    pub low_limit: Option<String>,
    /// HighLimit, raw text.
    pub high_limit: Option<String>,
    /// ObjFlags.
    pub obj_flags: u32,
    /// Keys urcan does not interpret (Denotation, UploadFile, …), as written.
    pub extra: Vec<(String, String)>,
    /// 1-based line of the entry's section header.
    pub line: usize,
}

/// AccessType (case-insensitive in the file).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AccessType {
    /// ro: read only, may change.
    Ro,
    /// wo: write only.
    Wo,
    /// rw: read and write.
    Rw,
    /// rwr: read and write, mappable into a TPDO (read from the bus).
    Rwr,
    /// rww: read and write, mappable into an RPDO (written from the bus).
    Rww,
    /// const: read only, never changes.
    Const,
}

impl AccessType {
    /// Readable over SDO.
    pub fn readable(self) -> bool {
        !matches!(self, AccessType::Wo)
    }

    /// Writable over SDO.
    pub fn writable(self) -> bool {
        matches!(
            self,
            AccessType::Wo | AccessType::Rw | AccessType::Rwr | AccessType::Rww
        )
    }

    /// The text CiA 306 writes.
    pub fn as_str(self) -> &'static str {
        match self {
            AccessType::Ro => "ro",
            AccessType::Wo => "wo",
            AccessType::Rw => "rw",
            AccessType::Rwr => "rwr",
            AccessType::Rww => "rww",
            AccessType::Const => "const",
        }
    }

    /// Parses an AccessType (case-insensitive).
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s.trim().to_ascii_lowercase().as_str() {
            "ro" => AccessType::Ro,
            "wo" => AccessType::Wo,
            "rw" => AccessType::Rw,
            "rwr" => AccessType::Rwr,
            "rww" => AccessType::Rww,
            "const" => AccessType::Const,
            _ => return None,
        })
    }
}

impl Eds {
    /// The entry at (index, sub): a VAR object is sub 0.
    pub fn var(&self, index: u16, sub: u8) -> Option<&EdsVar> {
        let o = self.objects.get(&index)?;
        match &o.var {
            Some(v) if sub == 0 => Some(v),
            Some(_) => None,
            None => o.subs.get(&sub),
        }
    }

    /// Whether (index, sub) exists.
    pub fn has(&self, index: u16, sub: u8) -> bool {
        self.var(index, sub).is_some()
    }

    /// The object at `index`.
    pub fn object(&self, index: u16) -> Option<&EdsObject> {
        self.objects.get(&index)
    }
}

impl EdsVar {
    /// DefaultValue resolved for `node_id` as urcan's value type for DataType: decimal, `0x`
    /// hex, leading-`0` octal, `$NODEID+…`, reals (also as a `0x` bit pattern), strings, hex
    /// octets for OCTET_STRING and DOMAIN, UNICODE_STRING as its UTF-16LE octets. An absent or
    /// empty DefaultValue is zero (an empty string). Types urcan has no value for (INTEGER24,
    /// TIME_OF_DAY, complex types) are an error.
    pub fn default_value(&self, node_id: u8) -> Result<Value, String> {
        number::value(self.data_type, self.default.as_deref(), node_id)
    }

    /// The value configured for the device: ParameterValue where the file (a DCF) gives one,
    /// else DefaultValue, resolved as [`EdsVar::default_value`].
    pub fn configured_value(&self, node_id: u8) -> Result<Value, String> {
        match &self.parameter_value {
            Some(p) => number::value(self.data_type, Some(p), node_id),
            None => self.default_value(node_id),
        }
    }

    /// LowLimit resolved for `node_id`.
    pub fn low_value(&self, node_id: u8) -> Result<Option<Value>, String> {
        self.limit(self.low_limit.as_deref(), node_id)
    }

    /// HighLimit resolved for `node_id`.
    pub fn high_value(&self, node_id: u8) -> Result<Option<Value>, String> {
        self.limit(self.high_limit.as_deref(), node_id)
    }

    fn limit(&self, t: Option<&str>, node_id: u8) -> Result<Option<Value>, String> {
        match t {
            Some(t) if !t.trim().is_empty() => {
                number::value(self.data_type, Some(t), node_id).map(Some)
            }
            _ => Ok(None),
        }
    }

    /// The DataType's CiA 301 name.
    pub fn type_name(&self) -> &'static str {
        number::kind(self.data_type).1
    }
}

/// Parses EDS/DCF text; `file` names it in errors (and in [`Eds::file`]).
pub fn parse(text: &str, file: &str) -> Result<Eds, EdsError> {
    if text.len() > MAX_BYTES {
        return Err(too_large(file, text.as_bytes()));
    }
    read::eds(ini::sections(text, file)?, file)
}

fn too_large(file: &str, head: &[u8]) -> EdsError {
    let upto = &head[..head.len().min(MAX_BYTES)];
    EdsError {
        file: file.to_string(),
        line: upto.iter().filter(|b| **b == b'\n').count() + 1,
        message: format!(
            "the file is larger than {} MiB: not an EDS (read up to here)",
            MAX_BYTES >> 20
        ),
    }
}

/// Reads and parses the file at `path` (at most [`MAX_BYTES`]; it must be UTF-8 text).
pub fn load(path: &Path) -> Result<Eds, EdsError> {
    use std::io::Read;
    let file = path.display().to_string();
    let io = |e: std::io::Error| EdsError {
        file: file.clone(),
        line: 0,
        message: format!("cannot read: {e}"),
    };
    let f = std::fs::File::open(path).map_err(io)?;
    let mut bytes = Vec::new();
    f.take(MAX_BYTES as u64 + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() > MAX_BYTES {
        return Err(too_large(&file, &bytes));
    }
    let text = match std::str::from_utf8(&bytes) {
        Ok(t) => t,
        Err(e) => {
            let at = e.valid_up_to();
            let line = bytes[..at].iter().filter(|b| **b == b'\n').count() + 1;
            return Err(EdsError {
                file,
                line,
                message: format!(
                    "byte 0x{:02X} at offset {at} is not UTF-8: binary data or a legacy encoding (convert the file to UTF-8)",
                    bytes[at]
                ),
            });
        }
    };
    parse(text, &file)
}
