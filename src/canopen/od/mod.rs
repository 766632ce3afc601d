//! The object dictionary (CiA 301 §7.4): typed entries addressed by (index, sub-index).
//!
//! Both sides use it: the emulated drive serves SDO requests and PDOs from it, the master
//! keeps a model of each drive's dictionary. Reads and writes from the bus go through
//! [`ObjectDictionary::read`] / [`ObjectDictionary::write`], which enforce access rights,
//! types, limits and the CiA 301 rules for communication objects and answer with an
//! [`AbortCode`]; the device's own application uses [`ObjectDictionary::set`], which bypasses
//! access rights (a read-only statusword is written by the drive itself) but not types.

pub mod comm;
pub mod mapping;
mod value;

pub use comm::Identity;
pub use value::{DataType, Value};

use std::borrow::Cow;
use std::collections::BTreeMap;

use crate::canopen::abort::AbortCode;

/// Access rights of an entry, seen from the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Access {
    /// Read only (may change, e.g. statusword).
    Ro,
    /// Write only.
    Wo,
    /// Read/write.
    Rw,
    /// Constant (read only, never changes).
    Const,
}

impl Access {
    /// Readable over SDO (and mappable into a TPDO).
    pub fn readable(self) -> bool {
        !matches!(self, Access::Wo)
    }

    /// Writable over SDO (and mappable into an RPDO).
    pub fn writable(self) -> bool {
        matches!(self, Access::Wo | Access::Rw)
    }
}

/// One sub-object: its type, rights, limits, default and current value.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// Parameter name, for messages. A `Cow`: almost every name is a literal, and a
    /// dictionary is cloned whenever an emulator is forked, so literals are not copied.
    pub name: Cow<'static, str>,
    /// Access rights.
    pub access: Access,
    /// Whether a PDO may map it.
    pub pdo_mappable: bool,
    /// Lower limit (same type as the value).
    pub min: Option<Value>,
    /// Upper limit (same type as the value).
    pub max: Option<Value>,
    /// Power-on / reset value.
    pub default: Value,
    value: Value,
}

impl Entry {
    /// An entry holding `default`, not mappable, without limits.
    pub fn new(name: impl Into<Cow<'static, str>>, access: Access, default: Value) -> Self {
        Self {
            name: name.into(),
            access,
            pdo_mappable: false,
            min: None,
            max: None,
            value: default.clone(),
            default,
        }
    }

    /// Marks the entry PDO-mappable.
    pub fn mappable(mut self) -> Self {
        self.pdo_mappable = true;
        self
    }

    /// Sets limits (values must be of the entry's type).
    pub fn limits(mut self, min: Option<Value>, max: Option<Value>) -> Self {
        self.min = min;
        self.max = max;
        self
    }

    /// The entry's data type.
    pub fn data_type(&self) -> DataType {
        self.default.data_type()
    }

    /// The current value.
    pub fn value(&self) -> &Value {
        &self.value
    }

    /// Checks type and limits of a candidate value.
    fn check(&self, v: &Value) -> Result<(), AbortCode> {
        if v.data_type() != self.data_type() {
            return Err(AbortCode::LengthMismatch);
        }
        if self.min.as_ref().is_some_and(|m| v < m) {
            return Err(AbortCode::ValueTooLow);
        }
        if self.max.as_ref().is_some_and(|m| v > m) {
            return Err(AbortCode::ValueTooHigh);
        }
        Ok(())
    }
}

/// Object code (CiA 301 table 42).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ObjectKind {
    /// A single value at sub-index 0.
    Var,
    /// Sub 0 = highest sub-index, subs 1.. of one type.
    Array,
    /// Sub 0 = highest sub-index, subs 1.. of any types.
    Record,
}

/// An object: one index with its sub-entries.
#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    /// Object name, for messages (a `Cow` as [`Entry::name`]).
    pub name: Cow<'static, str>,
    /// VAR, ARRAY or RECORD.
    pub kind: ObjectKind,
    subs: Subs,
}

/// An object's sub-entries, sorted by sub-index. A sorted `Vec`, not a `BTreeMap`: objects
/// have one to a few dozen entries, and a B-tree leaf reserves room for eleven — a drive's
/// dictionary was 97 KiB that way, and cloning one (an emulator fork) took 28 µs.
#[derive(Debug, Clone, PartialEq)]
struct Subs(Vec<(u8, Entry)>);

impl Subs {
    fn from_entries(entries: impl IntoIterator<Item = (u8, Entry)>) -> Self {
        let mut v: Vec<(u8, Entry)> = Vec::new();
        for (sub, e) in entries {
            match v.binary_search_by_key(&sub, |(s, _)| *s) {
                // A later entry for the same sub-index replaces the earlier, as a map's would.
                Ok(i) => v[i].1 = e,
                Err(i) => v.insert(i, (sub, e)),
            }
        }
        v.shrink_to_fit();
        Self(v)
    }

    fn get(&self, sub: u8) -> Option<&Entry> {
        let i = self.0.binary_search_by_key(&sub, |(s, _)| *s).ok()?;
        Some(&self.0[i].1)
    }

    fn get_mut(&mut self, sub: u8) -> Option<&mut Entry> {
        let i = self.0.binary_search_by_key(&sub, |(s, _)| *s).ok()?;
        Some(&mut self.0[i].1)
    }

    fn keys(&self) -> impl Iterator<Item = u8> + '_ {
        self.0.iter().map(|(s, _)| *s)
    }

    fn values_mut(&mut self) -> impl Iterator<Item = &mut Entry> + '_ {
        self.0.iter_mut().map(|(_, e)| e)
    }
}

impl Object {
    /// A VAR object.
    pub fn var(entry: Entry) -> Self {
        Self {
            name: entry.name.clone(),
            kind: ObjectKind::Var,
            subs: Subs(vec![(0, entry)]),
        }
    }

    /// An ARRAY or RECORD object from its entries 1..; sub 0 (UNSIGNED8 "highest sub-index
    /// supported") is added as a constant unless `sub0` provides it (e.g. a writable count).
    pub fn compound(
        name: impl Into<Cow<'static, str>>,
        kind: ObjectKind,
        sub0: Option<Entry>,
        entries: impl IntoIterator<Item = (u8, Entry)>,
    ) -> Self {
        let entries: Vec<(u8, Entry)> = entries.into_iter().filter(|(s, _)| *s != 0).collect();
        let highest = entries.iter().map(|(s, _)| *s).max().unwrap_or(0);
        let sub0 = sub0.unwrap_or_else(|| {
            Entry::new(
                "Highest sub-index supported",
                Access::Const,
                Value::Unsigned8(highest),
            )
        });
        Self {
            name: name.into(),
            kind,
            subs: Subs::from_entries(std::iter::once((0, sub0)).chain(entries)),
        }
    }

    /// A sub-entry.
    pub fn entry(&self, sub: u8) -> Option<&Entry> {
        self.subs.get(sub)
    }

    /// Sub-indices present.
    pub fn sub_indices(&self) -> impl Iterator<Item = u8> + '_ {
        self.subs.keys()
    }
}

/// The dictionary: objects by index.
#[derive(Debug, Clone, Default)]
pub struct ObjectDictionary {
    objects: BTreeMap<u16, Object>,
    /// Bumped by every mutable access, so that change-of-state PDOs need not re-pack an
    /// unchanged dictionary to find out.
    generation: u64,
}

/// Two dictionaries are equal when their objects are; the history counter is not content.
impl PartialEq for ObjectDictionary {
    fn eq(&self, other: &Self) -> bool {
        self.objects == other.objects
    }
}

impl ObjectDictionary {
    /// An empty dictionary.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds or replaces an object.
    pub fn insert(&mut self, index: u16, object: Object) {
        self.generation += 1;
        self.objects.insert(index, object);
    }

    /// The object at `index`, if the dictionary has one.
    pub fn object(&self, index: u16) -> Option<&Object> {
        self.objects.get(&index)
    }

    /// Indices present, ascending.
    pub fn indices(&self) -> impl Iterator<Item = u16> + '_ {
        self.objects.keys().copied()
    }

    /// A sub-entry, or the abort code a client would get for it.
    pub fn entry(&self, index: u16, sub: u8) -> Result<&Entry, AbortCode> {
        self.objects
            .get(&index)
            .ok_or(AbortCode::ObjectDoesNotExist)?
            .subs
            .get(sub)
            .ok_or(AbortCode::SubIndexDoesNotExist)
    }

    /// A counter that changes whenever any value may have changed (not only when one did).
    pub fn generation(&self) -> u64 {
        self.generation
    }

    fn entry_mut(&mut self, index: u16, sub: u8) -> Result<&mut Entry, AbortCode> {
        self.generation += 1;
        self.objects
            .get_mut(&index)
            .ok_or(AbortCode::ObjectDoesNotExist)?
            .subs
            .get_mut(sub)
            .ok_or(AbortCode::SubIndexDoesNotExist)
    }

    /// The current value, regardless of access rights (for the local application).
    pub fn get(&self, index: u16, sub: u8) -> Result<&Value, AbortCode> {
        self.entry(index, sub).map(Entry::value)
    }

    /// Convenience: an unsigned value widened to u64.
    pub fn get_u64(&self, index: u16, sub: u8) -> Result<u64, AbortCode> {
        self.get(index, sub)?
            .as_u64()
            .ok_or(AbortCode::GeneralParameterIncompatibility)
    }

    /// A read from the bus (SDO upload): little-endian bytes, or the abort code.
    pub fn read(&self, index: u16, sub: u8) -> Result<Vec<u8>, AbortCode> {
        let e = self.entry(index, sub)?;
        if !e.access.readable() {
            return Err(AbortCode::ReadOfWriteOnly);
        }
        Ok(e.value.to_bytes())
    }

    /// A write from the bus (SDO download): checks access, length, limits and CiA 301's rules
    /// for communication objects, then stores.
    pub fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), AbortCode> {
        let e = self.entry(index, sub)?;
        if !e.access.writable() {
            return Err(AbortCode::WriteOfReadOnly);
        }
        let v = Value::from_bytes(e.data_type(), data)?;
        e.check(&v)?;
        comm::check_write(self, index, sub, &v)?;
        comm::apply_write(self, index, sub, &v);
        self.entry_mut(index, sub)?.value = v;
        Ok(())
    }

    /// Whether `value` could be stored at (index, sub): type and limits, not access rights.
    pub fn check(&self, index: u16, sub: u8, value: &Value) -> Result<(), AbortCode> {
        self.entry(index, sub)?.check(value)
    }

    /// A write by the local application: type and limits are checked, access rights are not.
    pub fn set(&mut self, index: u16, sub: u8, value: Value) -> Result<(), AbortCode> {
        let e = self.entry_mut(index, sub)?;
        e.check(&value)?;
        e.value = value;
        Ok(())
    }

    /// Restores defaults of every object whose index is in `range` (NMT resets:
    /// 0x1000..=0x1FFF for reset communication, 0x2000..=0x9FFF for reset application).
    pub fn restore_defaults(&mut self, range: std::ops::RangeInclusive<u16>) {
        self.generation += 1;
        for (_, obj) in self.objects.range_mut(range) {
            for e in obj.subs.values_mut() {
                e.value = e.default.clone();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn od() -> ObjectDictionary {
        let mut od = ObjectDictionary::new();
        od.insert(
            0x6040,
            Object::var(Entry::new("Controlword", Access::Rw, Value::Unsigned16(0)).mappable()),
        );
        od.insert(
            0x6041,
            Object::var(Entry::new("Statusword", Access::Ro, Value::Unsigned16(0)).mappable()),
        );
        od.insert(
            0x2000,
            Object::var(Entry::new("Secret", Access::Wo, Value::Unsigned8(0))),
        );
        od.insert(
            0x6072,
            Object::var(
                Entry::new("Max torque", Access::Rw, Value::Unsigned16(1000))
                    .limits(Some(Value::Unsigned16(10)), Some(Value::Unsigned16(3000))),
            ),
        );
        od.insert(
            0x6502,
            Object::var(Entry::new(
                "Supported modes",
                Access::Const,
                Value::Unsigned32(0x380),
            )),
        );
        od.insert(
            0x2100,
            Object::compound(
                "Gains",
                ObjectKind::Record,
                None,
                [
                    (1, Entry::new("K tau", Access::Rw, Value::Real32(0.0))),
                    (3, Entry::new("D tau", Access::Rw, Value::Real32(0.0))),
                ],
            ),
        );
        od
    }

    #[test]
    fn read_write_and_aborts() {
        let mut od = od();
        assert_eq!(od.write(0x6040, 0, &[0x0F, 0x00]), Ok(()));
        assert_eq!(od.read(0x6040, 0), Ok(vec![0x0F, 0x00]));
        assert_eq!(od.read(0x6502, 0), Ok(vec![0x80, 0x03, 0, 0]));
        assert_eq!(od.read(0x1234, 0), Err(AbortCode::ObjectDoesNotExist));
        assert_eq!(od.read(0x6040, 1), Err(AbortCode::SubIndexDoesNotExist));
        assert_eq!(od.read(0x2000, 0), Err(AbortCode::ReadOfWriteOnly));
        assert_eq!(
            od.write(0x6041, 0, &[0, 0]),
            Err(AbortCode::WriteOfReadOnly)
        );
        assert_eq!(
            od.write(0x6502, 0, &[0; 4]),
            Err(AbortCode::WriteOfReadOnly)
        );
        assert_eq!(od.write(0x6040, 0, &[0]), Err(AbortCode::LengthTooLow));
        assert_eq!(od.write(0x6040, 0, &[0; 3]), Err(AbortCode::LengthTooHigh));
        assert_eq!(
            od.write(0x6072, 0, &[0xB9, 0x0B]),
            Err(AbortCode::ValueTooHigh)
        );
        assert_eq!(od.write(0x6072, 0, &[9, 0]), Err(AbortCode::ValueTooLow));
        assert_eq!(od.write(0x6072, 0, &[0xB8, 0x0B]), Ok(()));
        // The application may write its read-only statusword, but only with the right type.
        assert_eq!(od.set(0x6041, 0, Value::Unsigned16(0x0237)), Ok(()));
        assert_eq!(od.read(0x6041, 0), Ok(vec![0x37, 0x02]));
        assert_eq!(
            od.set(0x6041, 0, Value::Unsigned32(1)),
            Err(AbortCode::LengthMismatch)
        );
    }

    #[test]
    fn record_sub0_is_highest_subindex() {
        let od = od();
        assert_eq!(od.read(0x2100, 0), Ok(vec![3]));
        assert_eq!(od.read(0x2100, 2), Err(AbortCode::SubIndexDoesNotExist));
        assert_eq!(
            od.object(0x2100).unwrap().sub_indices().collect::<Vec<_>>(),
            [0, 1, 3]
        );
    }

    #[test]
    fn restore_defaults_by_range() {
        let mut od = od();
        od.write(0x6040, 0, &[0x0F, 0x00]).unwrap();
        od.restore_defaults(0x1000..=0x1FFF);
        assert_eq!(od.read(0x6040, 0), Ok(vec![0x0F, 0x00]));
        od.restore_defaults(0x2000..=0x9FFF);
        assert_eq!(od.read(0x6040, 0), Ok(vec![0, 0]));
    }
}
