//! Communication-area objects (0x1000–0x1FFF): builders and the CiA 301 rules for writing them.
//!
//! The rules matter because a master that reconfigures PDOs in the wrong order gets aborts
//! from real drives; the emulator enforces the same order (CiA 301 §7.5.2.35/36):
//! invalidate the PDO (COB-ID bit 31), set mapping sub 0 to 0, write entries, write sub 0 = n
//! (which validates the mapping), validate the PDO.

use super::{Access, Entry, Object, ObjectDictionary, ObjectKind, Value};
use crate::canopen::abort::AbortCode;
use crate::canopen::cob::{self, NodeId};
use crate::canopen::od::mapping::{MappingEntry, PdoDirection, PdoMapping};

/// COB-ID bit 31: the PDO (or EMCY, SYNC consumer) is not valid.
pub const COB_ID_INVALID: u32 = 1 << 31;
/// TPDO COB-ID bit 30: no RTR allowed. SYNC COB-ID (0x1005) bit 30: this node produces SYNC.
pub const COB_ID_BIT30: u32 = 1 << 30;
/// COB-ID bit 29: 29-bit identifier (unsupported: urcan is classic 11-bit CAN only).
pub const COB_ID_EXTENDED: u32 = 1 << 29;

/// Identity object 0x1018.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Identity {
    /// Sub 1, CiA-assigned vendor id.
    pub vendor_id: u32,
    /// Sub 2.
    pub product_code: u32,
    /// Sub 3.
    pub revision: u32,
    /// Sub 4.
    pub serial: u32,
}

fn u8e(name: &'static str, access: Access, v: u8) -> Entry {
    Entry::new(name, access, Value::Unsigned8(v))
}
fn u16e(name: &'static str, access: Access, v: u16) -> Entry {
    Entry::new(name, access, Value::Unsigned16(v))
}
fn u32e(name: &'static str, access: Access, v: u32) -> Entry {
    Entry::new(name, access, Value::Unsigned32(v))
}

/// 0x1000 device type (CiA 402 drives: 0x00020192 = profile 402, servo).
pub fn device_type(v: u32) -> Object {
    Object::var(u32e("Device type", Access::Const, v))
}

/// 0x1001 error register (read only, mappable).
pub fn error_register() -> Object {
    Object::var(u8e("Error register", Access::Ro, 0).mappable())
}

/// 0x1003 pre-defined error field with room for `capacity` (1..=254) errors. Sub 0 counts the
/// errors recorded; writing 0 clears the history.
pub fn pre_defined_error_field(capacity: u8) -> Object {
    let capacity = capacity.clamp(1, 254);
    Object::compound(
        "Pre-defined error field",
        ObjectKind::Array,
        Some(u8e("Number of errors", Access::Rw, 0).limits(None, Some(Value::Unsigned8(capacity)))),
        (1..=capacity).map(|i| (i, u32e("Standard error field", Access::Ro, 0))),
    )
}

/// 0x1005 COB-ID SYNC (bit 30 = this node generates SYNC).
pub fn cob_id_sync(v: u32) -> Object {
    Object::var(u32e("COB-ID SYNC", Access::Rw, v))
}

/// 0x1006 communication cycle period in µs (0 = no SYNC produced).
pub fn communication_cycle_period(us: u32) -> Object {
    Object::var(u32e("Communication cycle period", Access::Rw, us))
}

/// 0x1008 manufacturer device name.
pub fn device_name(name: &str) -> Object {
    Object::var(Entry::new(
        "Manufacturer device name",
        Access::Const,
        Value::VisibleString(name.into()),
    ))
}

/// 0x1016 consumer heartbeat time with `entries` sub-entries (0x1016 format, see
/// [`crate::canopen::heartbeat::ConsumerEntry`]).
pub fn consumer_heartbeat(entries: &[u32]) -> Object {
    Object::compound(
        "Consumer heartbeat time",
        ObjectKind::Array,
        None,
        entries.iter().enumerate().map(|(i, &v)| {
            (
                (i + 1) as u8,
                u32e("Consumer heartbeat time", Access::Rw, v),
            )
        }),
    )
}

/// 0x1017 producer heartbeat time in ms.
pub fn producer_heartbeat(ms: u16) -> Object {
    Object::var(u16e("Producer heartbeat time", Access::Rw, ms))
}

/// 0x1018 identity object.
pub fn identity(id: Identity) -> Object {
    Object::compound(
        "Identity object",
        ObjectKind::Record,
        None,
        [
            (1, u32e("Vendor-ID", Access::Ro, id.vendor_id)),
            (2, u32e("Product code", Access::Ro, id.product_code)),
            (3, u32e("Revision number", Access::Ro, id.revision)),
            (4, u32e("Serial number", Access::Ro, id.serial)),
        ],
    )
}

/// 0x1019 synchronous counter overflow value (0 = no counter, 2..=240).
pub fn sync_counter_overflow(v: u8) -> Object {
    Object::var(u8e("Synchronous counter overflow value", Access::Rw, v))
}

/// Index of the communication parameter of PDO `n` (1..=4): 0x1400+n−1 / 0x1800+n−1.
pub fn pdo_comm_index(dir: PdoDirection, n: u8) -> u16 {
    let base = match dir {
        PdoDirection::Rx => 0x1400,
        PdoDirection::Tx => 0x1800,
    };
    base + u16::from(n.saturating_sub(1))
}

/// Index of the mapping parameter of PDO `n` (1..=4): 0x1600+n−1 / 0x1A00+n−1.
pub fn pdo_mapping_index(dir: PdoDirection, n: u8) -> u16 {
    pdo_comm_index(dir, n) + 0x200
}

/// Which PDO, if any, a communication or mapping index belongs to: (direction, is_mapping).
fn pdo_of_index(index: u16) -> Option<(PdoDirection, bool)> {
    match index {
        0x1400..=0x15FF => Some((PdoDirection::Rx, false)),
        0x1600..=0x17FF => Some((PdoDirection::Rx, true)),
        0x1800..=0x19FF => Some((PdoDirection::Tx, false)),
        0x1A00..=0x1BFF => Some((PdoDirection::Tx, true)),
        _ => None,
    }
}

/// PDO communication parameter (0x1400.. RPDO / 0x1800.. TPDO) of PDO `n` (1..=4) with the
/// pre-defined COB-ID, initially not valid (the master configures and then validates it),
/// transmission type 255, no inhibit time, no event timer. TPDOs have bit 30 set: urcan
/// does not answer remote frames.
pub fn pdo_comm(dir: PdoDirection, n: u8, node: NodeId) -> Object {
    let (id, extra, name) = match dir {
        PdoDirection::Rx => (
            cob::rpdo_id(n, node).unwrap_or(0),
            0,
            "RPDO communication parameter",
        ),
        PdoDirection::Tx => (
            cob::tpdo_id(n, node).unwrap_or(0),
            COB_ID_BIT30,
            "TPDO communication parameter",
        ),
    };
    let mut subs = vec![
        (
            1,
            u32e("COB-ID", Access::Rw, COB_ID_INVALID | extra | u32::from(id)),
        ),
        (2, u8e("Transmission type", Access::Rw, 255)),
    ];
    if dir == PdoDirection::Tx {
        subs.push((3, u16e("Inhibit time", Access::Rw, 0)));
    }
    subs.push((5, u16e("Event timer", Access::Rw, 0)));
    Object::compound(name, ObjectKind::Record, None, subs)
}

/// PDO mapping parameter with 8 empty entries and sub 0 = 0.
pub fn pdo_mapping(dir: PdoDirection, n: u8) -> Object {
    let name = match dir {
        PdoDirection::Rx => "RPDO mapping parameter",
        PdoDirection::Tx => "TPDO mapping parameter",
    };
    let _ = n;
    Object::compound(
        name,
        ObjectKind::Record,
        Some(
            u8e("Number of mapped objects", Access::Rw, 0).limits(None, Some(Value::Unsigned8(8))),
        ),
        (1..=8).map(|i| (i, u32e("Mapped object", Access::Rw, 0))),
    )
}

/// Adds the mandatory and the usual optional communication objects of a CiA 301 slave:
/// 0x1000, 0x1001, 0x1003 (8 errors), 0x1005, 0x1006, 0x1008, 0x1016 (`consumers` entries),
/// 0x1017, 0x1018, 0x1019 and four RPDOs and TPDOs.
pub fn install_communication_objects(
    od: &mut ObjectDictionary,
    node: NodeId,
    device_type_value: u32,
    name: &str,
    ident: Identity,
    consumers: usize,
) {
    od.insert(0x1000, device_type(device_type_value));
    od.insert(0x1001, error_register());
    od.insert(0x1003, pre_defined_error_field(8));
    od.insert(0x1005, cob_id_sync(u32::from(cob::SYNC)));
    od.insert(0x1006, communication_cycle_period(0));
    od.insert(0x1008, device_name(name));
    od.insert(0x1016, consumer_heartbeat(&vec![0; consumers]));
    od.insert(0x1017, producer_heartbeat(0));
    od.insert(0x1018, identity(ident));
    od.insert(0x1019, sync_counter_overflow(0));
    for n in 1..=4 {
        for dir in [PdoDirection::Rx, PdoDirection::Tx] {
            od.insert(pdo_comm_index(dir, n), pdo_comm(dir, n, node));
            od.insert(pdo_mapping_index(dir, n), pdo_mapping(dir, n));
        }
    }
}

/// CiA 301 restricted COB-IDs, which no PDO may use (§7.3.5).
fn is_restricted(id: u32) -> bool {
    matches!(id, 0x000..=0x07F | 0x101..=0x180 | 0x581..=0x5FF | 0x601..=0x67F | 0x6E0..=0x6FF | 0x701..=0x77F | 0x780..=0x7FF)
}

/// An 11-bit COB-ID value: bit 29 and bits 11..=28 must be clear.
fn check_11bit(v: u32) -> Result<(), AbortCode> {
    if v & COB_ID_EXTENDED != 0 || v & 0x1FFF_F800 != 0 {
        return Err(AbortCode::InvalidValue);
    }
    Ok(())
}

fn pdo_is_valid(od: &ObjectDictionary, comm_index: u16) -> bool {
    od.get_u64(comm_index, 1)
        .is_ok_and(|v| v & u64::from(COB_ID_INVALID) == 0)
}

/// CiA 301 rules checked before a bus write to the communication area is stored.
pub(super) fn check_write(
    od: &ObjectDictionary,
    index: u16,
    sub: u8,
    v: &Value,
) -> Result<(), AbortCode> {
    let raw = v.as_u64().unwrap_or(0);
    if let Some((dir, is_mapping)) = pdo_of_index(index) {
        return if is_mapping {
            check_mapping_write(od, dir, index, sub, raw)
        } else {
            check_comm_write(od, dir, index, sub, raw)
        };
    }
    match (index, sub) {
        (0x1003, 0) if raw != 0 => Err(AbortCode::InvalidValue),
        (0x1005, 0) => check_11bit(raw as u32),
        (0x1016, s) if s > 0 => {
            let node = (raw >> 16) & 0xFF;
            if node > u64::from(NodeId::MAX) {
                return Err(AbortCode::InvalidValue);
            }
            let active = node != 0 && raw & 0xFFFF != 0;
            let obj = od.object(index).ok_or(AbortCode::ObjectDoesNotExist)?;
            let clash = obj.sub_indices().filter(|&o| o != 0 && o != s).any(|o| {
                od.get_u64(index, o)
                    .is_ok_and(|w| (w >> 16) & 0xFF == node && w & 0xFFFF != 0)
            });
            if active && clash {
                return Err(AbortCode::GeneralParameterIncompatibility);
            }
            Ok(())
        }
        (0x1019, 0) => {
            if od.get_u64(0x1006, 0).is_ok_and(|p| p != 0) {
                return Err(AbortCode::CannotStoreDeviceState);
            }
            if raw == 1 || raw > 240 {
                return Err(AbortCode::InvalidValue);
            }
            Ok(())
        }
        _ => Ok(()),
    }
}

fn check_comm_write(
    od: &ObjectDictionary,
    dir: PdoDirection,
    index: u16,
    sub: u8,
    raw: u64,
) -> Result<(), AbortCode> {
    let valid_now = pdo_is_valid(od, index);
    match sub {
        1 => {
            let new = raw as u32;
            check_11bit(new)?;
            if dir == PdoDirection::Tx && new & COB_ID_BIT30 == 0 {
                // RTR-triggered TPDOs are not supported.
                return Err(AbortCode::InvalidValue);
            }
            let new_valid = new & COB_ID_INVALID == 0;
            let old = od.get_u64(index, 1)? as u32;
            if valid_now && new_valid && (old & 0x7FF) != (new & 0x7FF) {
                // The identifier may only change while the PDO does not exist.
                return Err(AbortCode::InvalidValue);
            }
            if new_valid && is_restricted(new & 0x7FF) {
                return Err(AbortCode::InvalidValue);
            }
            Ok(())
        }
        2 if (241..=253).contains(&raw) => Err(AbortCode::InvalidValue),
        3 if valid_now => Err(AbortCode::CannotStoreDeviceState),
        _ => Ok(()),
    }
}

fn check_mapping_write(
    od: &ObjectDictionary,
    dir: PdoDirection,
    index: u16,
    sub: u8,
    raw: u64,
) -> Result<(), AbortCode> {
    if pdo_is_valid(od, index - 0x200) {
        return Err(AbortCode::CannotStoreDeviceState);
    }
    if sub == 0 {
        let n = raw as u8;
        let mut entries = Vec::with_capacity(n.into());
        for s in 1..=n {
            entries.push(MappingEntry::from_u32(od.get_u64(index, s)? as u32));
        }
        return PdoMapping::new(entries).validate(od, dir);
    }
    if od.get_u64(index, 0)? != 0 {
        return Err(AbortCode::CannotStoreDeviceState);
    }
    if raw == 0 {
        return Ok(());
    }
    MappingEntry::from_u32(raw as u32)
        .validate(od, dir)
        .map(|_| ())
}

/// Side effects of a bus write, applied just before the value is stored.
pub(super) fn apply_write(od: &mut ObjectDictionary, index: u16, sub: u8, _v: &Value) {
    if (index, sub) == (0x1003, 0) {
        clear_errors(od);
    }
}

fn clear_errors(od: &mut ObjectDictionary) {
    let subs: Vec<u8> = od
        .object(0x1003)
        .map(|o| o.sub_indices().filter(|&s| s != 0).collect())
        .unwrap_or_default();
    for s in subs {
        let _ = od.set(0x1003, s, Value::Unsigned32(0));
    }
}

/// Records an error in 0x1003: newest at sub 1, older ones shifted up, the oldest dropped when
/// full. `value` is the error code in bits 0..15 and manufacturer information in bits 16..31.
pub fn push_error(od: &mut ObjectDictionary, value: u32) -> Result<(), AbortCode> {
    let obj = od.object(0x1003).ok_or(AbortCode::ObjectDoesNotExist)?;
    let capacity = obj.sub_indices().filter(|&s| s != 0).count() as u8;
    let count = od.get_u64(0x1003, 0)? as u8;
    for s in (1..capacity).rev() {
        let older = od.get(0x1003, s)?.clone();
        od.set(0x1003, s + 1, older)?;
    }
    od.set(0x1003, 1, Value::Unsigned32(value))?;
    od.set(
        0x1003,
        0,
        Value::Unsigned8(count.saturating_add(1).min(capacity)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn od() -> ObjectDictionary {
        let mut od = ObjectDictionary::new();
        let node = NodeId::new(2).unwrap();
        let ident = Identity {
            vendor_id: 0x1234,
            product_code: 0x402,
            revision: 1,
            serial: 42,
        };
        install_communication_objects(&mut od, node, 0x0002_0192, "urcan drive", ident, 2);
        od.insert(
            0x6040,
            Object::var(Entry::new("Controlword", Access::Rw, Value::Unsigned16(0)).mappable()),
        );
        od.insert(
            0x6041,
            Object::var(Entry::new("Statusword", Access::Ro, Value::Unsigned16(0)).mappable()),
        );
        od.insert(
            0x6071,
            Object::var(Entry::new("Target torque", Access::Rw, Value::Integer16(0)).mappable()),
        );
        od.insert(
            0x6064,
            Object::var(Entry::new("Position actual", Access::Ro, Value::Integer32(0)).mappable()),
        );
        od.insert(
            0x6502,
            Object::var(Entry::new(
                "Supported modes",
                Access::Const,
                Value::Unsigned32(0),
            )),
        );
        od
    }

    fn w32(od: &mut ObjectDictionary, i: u16, s: u8, v: u32) -> Result<(), AbortCode> {
        od.write(i, s, &v.to_le_bytes())
    }

    #[test]
    fn builders_by_hand() {
        let mut od = od();
        assert_eq!(od.read(0x1000, 0), Ok(vec![0x92, 0x01, 0x02, 0x00]));
        assert_eq!(od.read(0x1008, 0), Ok(b"urcan drive".to_vec()));
        assert_eq!(od.read(0x1018, 0), Ok(vec![4]));
        assert_eq!(od.read(0x1018, 4), Ok(vec![42, 0, 0, 0]));
        // RPDO1 of node 2: 0x202, not valid.
        assert_eq!(od.read(0x1400, 1), Ok(vec![0x02, 0x02, 0x00, 0x80]));
        // TPDO1 of node 2: 0x182, no RTR, not valid.
        assert_eq!(od.read(0x1800, 1), Ok(vec![0x82, 0x01, 0x00, 0xC0]));
        assert_eq!(od.read(0x1A03, 0), Ok(vec![0]));
        assert_eq!(od.read(0x1800, 4), Err(AbortCode::SubIndexDoesNotExist));
        assert_eq!(od.read(0x1800, 0), Ok(vec![5]));
        assert_eq!(
            od.write(0x1018, 1, &[0; 4]),
            Err(AbortCode::WriteOfReadOnly)
        );
    }

    #[test]
    fn mapping_procedure() {
        let mut od = od();
        let sw = MappingEntry::new(0x6041, 0, 16).to_u32();
        let pos = MappingEntry::new(0x6064, 0, 32).to_u32();
        // PDO invalid and sub 0 = 0: entries may be written.
        assert_eq!(w32(&mut od, 0x1A00, 1, sw), Ok(()));
        assert_eq!(w32(&mut od, 0x1A00, 2, pos), Ok(()));
        assert_eq!(od.write(0x1A00, 0, &[2]), Ok(()));
        // sub 0 ≠ 0: entries are locked.
        assert_eq!(
            w32(&mut od, 0x1A00, 1, pos),
            Err(AbortCode::CannotStoreDeviceState)
        );
        // Validate the PDO; now even sub 0 is locked.
        assert_eq!(w32(&mut od, 0x1800, 1, 0x4000_0182), Ok(()));
        assert_eq!(
            od.write(0x1A00, 0, &[0]),
            Err(AbortCode::CannotStoreDeviceState)
        );
        // Changing the id of a valid PDO is refused; invalidating it is fine.
        assert_eq!(
            w32(&mut od, 0x1800, 1, 0x4000_0183),
            Err(AbortCode::InvalidValue)
        );
        assert_eq!(
            od.write(0x1800, 3, &[10, 0]),
            Err(AbortCode::CannotStoreDeviceState)
        );
        assert_eq!(w32(&mut od, 0x1800, 1, 0xC000_0182), Ok(()));
        assert_eq!(od.write(0x1800, 3, &[10, 0]), Ok(()));
    }

    #[test]
    fn mapping_errors() {
        let mut od = od();
        // Not mappable, missing, write-only direction, wrong length.
        let e = |i, s, b| MappingEntry::new(i, s, b).to_u32();
        assert_eq!(
            w32(&mut od, 0x1A00, 1, e(0x6502, 0, 32)),
            Err(AbortCode::CannotBeMapped)
        );
        assert_eq!(
            w32(&mut od, 0x1A00, 1, e(0x7000, 0, 32)),
            Err(AbortCode::ObjectDoesNotExist)
        );
        assert_eq!(
            w32(&mut od, 0x1600, 1, e(0x6041, 0, 16)),
            Err(AbortCode::CannotBeMapped)
        );
        assert_eq!(
            w32(&mut od, 0x1A00, 1, e(0x6041, 0, 8)),
            Err(AbortCode::GeneralParameterIncompatibility)
        );
        // Three 32-bit objects exceed 64 bits: caught when sub 0 is written.
        for s in 1..=3 {
            assert_eq!(w32(&mut od, 0x1A00, s, e(0x6064, 0, 32)), Ok(()));
        }
        assert_eq!(
            od.write(0x1A00, 0, &[3]),
            Err(AbortCode::MappingLengthExceeded)
        );
        assert_eq!(od.write(0x1A00, 0, &[2]), Ok(()));
        assert_eq!(od.write(0x1A01, 0, &[9]), Err(AbortCode::ValueTooHigh));
    }

    #[test]
    fn cob_id_and_transmission_rules() {
        let mut od = od();
        assert_eq!(od.write(0x1800, 2, &[241]), Err(AbortCode::InvalidValue));
        assert_eq!(od.write(0x1800, 2, &[253]), Err(AbortCode::InvalidValue));
        for t in [0, 1, 240, 254, 255] {
            assert_eq!(od.write(0x1800, 2, &[t]), Ok(()));
        }
        // 29-bit, RTR allowed on a TPDO, restricted ids.
        assert_eq!(
            w32(&mut od, 0x1400, 1, 0x2000_0202),
            Err(AbortCode::InvalidValue)
        );
        assert_eq!(
            w32(&mut od, 0x1800, 1, 0x0000_0182),
            Err(AbortCode::InvalidValue)
        );
        assert_eq!(
            w32(&mut od, 0x1400, 1, 0x0000_0602),
            Err(AbortCode::InvalidValue)
        );
        assert_eq!(
            w32(&mut od, 0x1400, 1, 0x0000_0702),
            Err(AbortCode::InvalidValue)
        );
        assert_eq!(w32(&mut od, 0x1400, 1, 0x0000_0202), Ok(()));
        assert_eq!(
            w32(&mut od, 0x1005, 0, 0x2000_0080),
            Err(AbortCode::InvalidValue)
        );
    }

    #[test]
    fn heartbeat_consumer_and_sync_rules() {
        let mut od = od();
        assert_eq!(w32(&mut od, 0x1016, 1, 0x0001_0064), Ok(()));
        assert_eq!(
            w32(&mut od, 0x1016, 2, 0x0001_00C8),
            Err(AbortCode::GeneralParameterIncompatibility)
        );
        assert_eq!(w32(&mut od, 0x1016, 2, 0x0003_00C8), Ok(()));
        assert_eq!(
            w32(&mut od, 0x1016, 2, 0x0080_00C8),
            Err(AbortCode::InvalidValue)
        );

        assert_eq!(od.write(0x1019, 0, &[1]), Err(AbortCode::InvalidValue));
        assert_eq!(od.write(0x1019, 0, &[241]), Err(AbortCode::InvalidValue));
        assert_eq!(od.write(0x1019, 0, &[16]), Ok(()));
        assert_eq!(w32(&mut od, 0x1006, 0, 2000), Ok(()));
        assert_eq!(
            od.write(0x1019, 0, &[8]),
            Err(AbortCode::CannotStoreDeviceState)
        );
    }

    #[test]
    fn error_history() {
        let mut od = od();
        push_error(&mut od, 0x2310).unwrap();
        push_error(&mut od, 0x0001_3210).unwrap();
        assert_eq!(od.read(0x1003, 0), Ok(vec![2]));
        assert_eq!(od.read(0x1003, 1), Ok(vec![0x10, 0x32, 0x01, 0x00]));
        assert_eq!(od.read(0x1003, 2), Ok(vec![0x10, 0x23, 0x00, 0x00]));
        for _ in 0..20 {
            push_error(&mut od, 0x8130).unwrap();
        }
        assert_eq!(od.read(0x1003, 0), Ok(vec![8]));
        assert_eq!(od.write(0x1003, 0, &[1]), Err(AbortCode::InvalidValue));
        assert_eq!(od.write(0x1003, 0, &[0]), Ok(()));
        assert_eq!(od.read(0x1003, 0), Ok(vec![0]));
        assert_eq!(od.read(0x1003, 1), Ok(vec![0; 4]));
    }
}
