//! PDOs (CiA 301 §7.2.2): packing frames to and from the object dictionary by a mapping, and
//! the TPDO transmission scheduler. The mapping types themselves ([`PdoMapping`],
//! [`MappingEntry`], [`PdoDirection`]) are defined in `od::mapping`, below this module, because
//! the dictionary validates writes to its mapping parameters; they are re-exported here.
//!
//! A PDO is a bare ≤ 8-byte frame whose layout is only known from its mapping, so packing is
//! done bit by bit (LSB first, CiA 301 §7.2.2.1) and the mapping is validated once, when the
//! master writes it, not on every frame.

use super::abort::AbortCode;
pub use super::od::mapping::{MappingEntry, PdoDirection, PdoMapping, MAX_PDO_BITS};
use super::od::{ObjectDictionary, Value};
use super::{Micros, Monotonic};

/// Why a received PDO could not be applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PdoError {
    /// Fewer bytes than the mapping needs (EMCY 0x8210).
    #[error("PDO has {got} bytes, its mapping needs {expected}")]
    TooShort {
        /// Bytes the mapping needs.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
    /// More bytes than mapped (EMCY 0x8220).
    #[error("PDO has {got} bytes, its mapping has only {expected}")]
    TooLong {
        /// Bytes the mapping needs.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
    /// A mapped object refused the value or is missing.
    #[error("PDO object 0x{index:04X}:{sub}: {code}")]
    Object {
        /// Index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// Why.
        code: AbortCode,
    },
    /// A transmission type CiA 301 reserves (241..=253 here).
    #[error("PDO transmission type {0} is reserved or unsupported")]
    InvalidTransmissionType(u8),
}

impl PdoError {
    /// The EMCY error code a device reports for this error, if any.
    pub fn emcy_code(&self) -> Option<u16> {
        match self {
            PdoError::TooShort { .. } => Some(0x8210),
            PdoError::TooLong { .. } => Some(0x8220),
            _ => None,
        }
    }
}

fn mask(bits: u32) -> u64 {
    if bits >= 64 {
        u64::MAX
    } else {
        (1u64 << bits) - 1
    }
}

impl PdoMapping {
    /// Builds the PDO payload from the dictionary's current values into `out` (bytes past the
    /// payload are zero) and returns its length, [`PdoMapping::byte_len`]: no allocation, so a
    /// drive's SYNC can pack every TPDO into a stack buffer. Assumes a mapping validated for
    /// [`PdoDirection::Tx`]; a missing object or an over-long mapping is reported, never a
    /// panic.
    pub fn pack(&self, od: &ObjectDictionary, out: &mut [u8; 8]) -> Result<usize, PdoError> {
        self.check_length()?;
        let mut whole = 0u64;
        let mut offset = 0u32;
        for e in self.entries() {
            let v = od.get(e.index, e.sub).map_err(|code| PdoError::Object {
                index: e.index,
                sub: e.sub,
                code,
            })?;
            if v.data_type().bit_size() != Some(u32::from(e.bits)) {
                return Err(PdoError::Object {
                    index: e.index,
                    sub: e.sub,
                    code: AbortCode::GeneralParameterIncompatibility,
                });
            }
            // Every type with a bit size fits in 64 bits; `to_le_u64` covers them all.
            let raw = v.to_le_u64().ok_or(PdoError::Object {
                index: e.index,
                sub: e.sub,
                code: AbortCode::CannotBeMapped,
            })?;
            let bits = u32::from(e.bits);
            // checked: a zero-length entry may sit at offset 64.
            whole |= (raw & mask(bits)).checked_shl(offset).unwrap_or(0);
            offset += bits;
        }
        *out = whole.to_le_bytes();
        Ok(self.byte_len())
    }

    /// At most 8 entries and 64 bits (what [`PdoMapping::validate`] enforces), checked again
    /// when packing and unpacking a mapping nobody validated.
    fn check_length(&self) -> Result<(), PdoError> {
        if self.entries().len() > 8 || self.total_bits() > MAX_PDO_BITS {
            return Err(PdoError::Object {
                index: 0,
                sub: 0,
                code: AbortCode::MappingLengthExceeded,
            });
        }
        Ok(())
    }

    /// Decodes a received PDO into the dictionary. All values are checked before any is
    /// stored, so a refused PDO leaves the dictionary unchanged: one pass decodes and checks
    /// every entry, a second decodes again and stores (no buffer of values, no allocation).
    pub fn unpack(&self, od: &mut ObjectDictionary, data: &[u8]) -> Result<(), PdoError> {
        self.unpack_checked(od, data, |_, _, _, _| Ok(()))
    }

    /// [`PdoMapping::unpack`] with a device's own rules on top of the dictionary's type and
    /// range checks: `check(od, index, sub, value)` sees every decoded value in the first
    /// pass, so a value the device refuses through an SDO (a mode 0x6502 does not list) is
    /// refused the same way when it arrives in a PDO, and nothing of that PDO is stored.
    pub fn unpack_checked(
        &self,
        od: &mut ObjectDictionary,
        data: &[u8],
        check: impl Fn(&ObjectDictionary, u16, u8, &Value) -> Result<(), AbortCode>,
    ) -> Result<(), PdoError> {
        let expected = self.byte_len();
        if data.len() < expected {
            return Err(PdoError::TooShort {
                expected,
                got: data.len(),
            });
        }
        if data.len() > expected || expected > 8 {
            return Err(PdoError::TooLong {
                expected,
                got: data.len(),
            });
        }
        self.check_length()?;
        let mut b = [0u8; 8];
        b[..data.len()].copy_from_slice(data);
        let whole = u64::from_le_bytes(b);
        let mut offset = 0u32;
        for e in self.entries() {
            let v = Self::decode(od, e, whole, offset)?;
            od.check(e.index, e.sub, &v).map_err(|code| e.error(code))?;
            check(od, e.index, e.sub, &v).map_err(|code| e.error(code))?;
            offset += u32::from(e.bits);
        }
        let mut offset = 0u32;
        for e in self.entries() {
            let v = Self::decode(od, e, whole, offset)?;
            od.set(e.index, e.sub, v).map_err(|code| e.error(code))?;
            offset += u32::from(e.bits);
        }
        Ok(())
    }

    /// The value of entry `e`, whose bits start at `offset` in the payload `whole`.
    fn decode(
        od: &ObjectDictionary,
        e: &MappingEntry,
        whole: u64,
        offset: u32,
    ) -> Result<Value, PdoError> {
        let ty = od
            .entry(e.index, e.sub)
            .map_err(|code| e.error(code))?
            .data_type();
        let bits = u32::from(e.bits);
        if ty.bit_size() != Some(bits) {
            return Err(e.error(AbortCode::GeneralParameterIncompatibility));
        }
        let raw = whole.checked_shr(offset).unwrap_or(0) & mask(bits);
        let n = ty.byte_size().ok_or(e.error(AbortCode::CannotBeMapped))?;
        Value::from_bytes(ty, &raw.to_le_bytes()[..n]).map_err(|code| e.error(code))
    }
}

impl MappingEntry {
    fn error(&self, code: AbortCode) -> PdoError {
        PdoError::Object {
            index: self.index,
            sub: self.sub,
            code,
        }
    }
}

/// When a TPDO is sent, from its transmission type (0x1800 sub 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Transmission {
    /// 0: at the next SYNC after an event (change of data).
    SyncAcyclic,
    /// 1..=240: at every n-th SYNC.
    SyncCyclic(u8),
    /// 254 (manufacturer event) / 255 (profile event): on change, limited by the inhibit
    /// time, and at least every event-timer period if one is set.
    Event,
}

impl Transmission {
    /// Parses a transmission type (RTR types 252/253 and reserved 241..=251 are refused).
    pub fn from_type(t: u8) -> Result<Self, PdoError> {
        match t {
            0 => Ok(Transmission::SyncAcyclic),
            1..=240 => Ok(Transmission::SyncCyclic(t)),
            254 | 255 => Ok(Transmission::Event),
            _ => Err(PdoError::InvalidTransmissionType(t)),
        }
    }
}

/// The transmit decision of one TPDO, as a pure state machine: the caller feeds SYNCs and the
/// current packed payload, and sends when told to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TpdoScheduler {
    transmission: Transmission,
    inhibit: Micros,
    event_timer: Micros,
    sync_count: u8,
    /// The last payload sent (bytes, length), for change-of-state detection; a fixed buffer,
    /// so a send allocates nothing.
    last_sent: Option<([u8; 8], u8)>,
    event_pending: bool,
    inhibit_until: Monotonic,
    timer_deadline: Option<Monotonic>,
}

impl TpdoScheduler {
    /// From 0x1800 sub 2 (type), sub 3 (inhibit, 100 µs units), sub 5 (event timer, ms).
    /// `now` starts the event timer.
    pub fn new(
        transmission_type: u8,
        inhibit_100us: u16,
        event_timer_ms: u16,
        now: Monotonic,
    ) -> Result<Self, PdoError> {
        let event_timer = Micros::from(event_timer_ms) * 1000;
        let transmission = Transmission::from_type(transmission_type)?;
        Ok(Self {
            transmission,
            inhibit: Micros::from(inhibit_100us) * 100,
            event_timer,
            sync_count: 0,
            last_sent: None,
            event_pending: false,
            inhibit_until: Monotonic::ZERO,
            timer_deadline: (transmission == Transmission::Event && event_timer > 0)
                .then(|| now.saturating_add(event_timer)),
        })
    }

    /// The transmission type.
    pub fn transmission(&self) -> Transmission {
        self.transmission
    }

    /// Flags an application event (e.g. a manufacturer-specific trigger, type 254/0).
    pub fn request(&mut self) {
        self.event_pending = true;
    }

    /// Whether `data` differs from the last payload sent (a payload over 8 bytes, which no
    /// classic-CAN PDO has, always counts as changed).
    fn changed(&self, data: &[u8]) -> bool {
        match &self.last_sent {
            Some((b, n)) => data.len() > 8 || &b[..usize::from(*n)] != data,
            None => true,
        }
    }

    fn record(&mut self, now: Monotonic, data: &[u8]) {
        let n = data.len().min(8);
        let mut b = [0u8; 8];
        b[..n].copy_from_slice(&data[..n]);
        self.last_sent = Some((b, n as u8));
        self.event_pending = false;
        self.inhibit_until = now.saturating_add(self.inhibit);
        if self.event_timer > 0 && self.transmission == Transmission::Event {
            self.timer_deadline = Some(now.saturating_add(self.event_timer));
        }
    }

    /// A SYNC was received; `data` is the payload sampled now. True = send it now.
    pub fn on_sync(&mut self, now: Monotonic, data: &[u8]) -> bool {
        let send = match self.transmission {
            Transmission::SyncAcyclic => self.event_pending || self.changed(data),
            Transmission::SyncCyclic(n) => {
                self.sync_count += 1;
                if self.sync_count >= n {
                    self.sync_count = 0;
                    true
                } else {
                    false
                }
            }
            Transmission::Event => false,
        };
        if send {
            self.record(now, data);
        }
        send
    }

    /// Event-driven check with the current payload (call when data may have changed and at
    /// [`TpdoScheduler::next_deadline`]). True = send it now.
    pub fn poll(&mut self, now: Monotonic, data: &[u8]) -> bool {
        if self.transmission != Transmission::Event {
            return false;
        }
        if self.changed(data) {
            self.event_pending = true;
        }
        let timer_due = self.timer_deadline.is_some_and(|d| now >= d);
        let due = self.event_pending || timer_due;
        if due && now >= self.inhibit_until {
            self.record(now, data);
            return true;
        }
        false
    }

    /// When [`TpdoScheduler::poll`] next needs calling even without new data: the event
    /// timer, or the end of the inhibit time if a change is waiting behind it.
    pub fn next_deadline(&self) -> Option<Monotonic> {
        if self.transmission != Transmission::Event {
            return None;
        }
        let inhibit = self.event_pending.then_some(self.inhibit_until);
        match (inhibit, self.timer_deadline) {
            (Some(a), Some(b)) => Some(a.min(b).max(self.inhibit_until)),
            (a, b) => a.or(b.map(|b| b.max(self.inhibit_until))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::canopen::od::{Access, Entry, Object};
    use proptest::prelude::*;

    /// An instant `us` µs after time 0.
    fn at(us: u64) -> Monotonic {
        Monotonic::from_micros(us)
    }

    fn var(od: &mut ObjectDictionary, index: u16, v: Value) {
        od.insert(
            index,
            Object::var(Entry::new("x", Access::Rw, v).mappable()),
        );
    }

    /// `pack` into a fresh buffer, the payload as a Vec (tests compare whole payloads).
    fn packed(m: &PdoMapping, od: &ObjectDictionary) -> Result<Vec<u8>, PdoError> {
        let mut b = [0xEEu8; 8];
        let n = m.pack(od, &mut b)?;
        Ok(b[..n].to_vec())
    }

    fn rpdo1_od() -> ObjectDictionary {
        let mut od = ObjectDictionary::new();
        var(&mut od, 0x6040, Value::Unsigned16(0));
        var(&mut od, 0x6071, Value::Integer16(0));
        od
    }

    #[test]
    fn pack_by_hand() {
        let mut od = rpdo1_od();
        od.set(0x6040, 0, Value::Unsigned16(0x000F)).unwrap();
        od.set(0x6071, 0, Value::Integer16(-100)).unwrap();
        let m = PdoMapping::new(vec![
            MappingEntry::new(0x6040, 0, 16),
            MappingEntry::new(0x6071, 0, 16),
        ]);
        assert_eq!(MappingEntry::new(0x6040, 0, 16).to_u32(), 0x6040_0010);
        assert_eq!(m.validate(&od, PdoDirection::Rx), Ok(()));
        assert_eq!(packed(&m, &od), Ok(vec![0x0F, 0x00, 0x9C, 0xFF]));
        // The bytes past the payload are zeroed.
        let mut b = [0xEEu8; 8];
        assert_eq!(m.pack(&od, &mut b), Ok(4));
        assert_eq!(b, [0x0F, 0x00, 0x9C, 0xFF, 0, 0, 0, 0]);

        let mut other = rpdo1_od();
        m.unpack(&mut other, &[0x06, 0x00, 0xE8, 0x03]).unwrap();
        assert_eq!(other.get(0x6040, 0), Ok(&Value::Unsigned16(6)));
        assert_eq!(other.get(0x6071, 0), Ok(&Value::Integer16(1000)));
    }

    #[test]
    fn bit_granular_packing() {
        let mut od = ObjectDictionary::new();
        var(&mut od, 0x2000, Value::Boolean(true));
        var(&mut od, 0x2001, Value::Unsigned8(0xAB));
        var(&mut od, 0x2002, Value::Boolean(true));
        let m = PdoMapping::new(vec![
            MappingEntry::new(0x2000, 0, 1),
            MappingEntry::new(0x2001, 0, 8),
            MappingEntry::new(0x2002, 0, 1),
        ]);
        // bit 0 = 1; bits 1..8 = 0xAB; bit 9 = 1 → 0x357 LE.
        assert_eq!(m.byte_len(), 2);
        assert_eq!(packed(&m, &od), Ok(vec![0x57, 0x03]));
    }

    #[test]
    fn unpack_errors_leave_od_unchanged() {
        let mut od = rpdo1_od();
        let m = PdoMapping::new(vec![
            MappingEntry::new(0x6040, 0, 16),
            MappingEntry::new(0x6071, 0, 16),
        ]);
        let e = m.unpack(&mut od, &[1, 2, 3]).unwrap_err();
        assert_eq!(
            e,
            PdoError::TooShort {
                expected: 4,
                got: 3
            }
        );
        assert_eq!(e.emcy_code(), Some(0x8210));
        let e = m.unpack(&mut od, &[1, 2, 3, 4, 5]).unwrap_err();
        assert_eq!(e.emcy_code(), Some(0x8220));
        // Second value out of limits: the first is not stored either.
        od.insert(
            0x6071,
            Object::var(
                Entry::new("Target torque", Access::Rw, Value::Integer16(0))
                    .mappable()
                    .limits(Some(Value::Integer16(-1000)), Some(Value::Integer16(1000))),
            ),
        );
        let e = m.unpack(&mut od, &[0x0F, 0x00, 0xE9, 0x03]).unwrap_err();
        assert_eq!(
            e,
            PdoError::Object {
                index: 0x6071,
                sub: 0,
                code: AbortCode::ValueTooHigh
            }
        );
        assert_eq!(od.get(0x6040, 0), Ok(&Value::Unsigned16(0)));
        // Missing object.
        let bad = PdoMapping::new(vec![MappingEntry::new(0x7777, 0, 8)]);
        assert!(matches!(
            bad.unpack(&mut od, &[0]),
            Err(PdoError::Object { .. })
        ));
        assert!(packed(&bad, &od).is_err());
    }

    #[test]
    fn validation() {
        let od = rpdo1_od();
        let long = PdoMapping::new(vec![MappingEntry::new(0x6040, 0, 16); 5]);
        assert_eq!(
            long.validate(&od, PdoDirection::Tx),
            Err(AbortCode::MappingLengthExceeded)
        );
        let wrong = PdoMapping::new(vec![MappingEntry::new(0x6040, 0, 32)]);
        assert_eq!(
            wrong.validate(&od, PdoDirection::Tx),
            Err(AbortCode::GeneralParameterIncompatibility)
        );
        let mut od8 = rpdo1_od();
        var(&mut od8, 0x2000, Value::Unsigned64(u64::MAX));
        let full = PdoMapping::new(vec![
            MappingEntry::new(0x2000, 0, 64),
            MappingEntry::new(0x2000, 0, 0),
        ]);
        assert!(packed(&full, &od8).is_err());
        // Nine one-bit entries fit in 64 bits but not in a mapping: refused both ways.
        var(&mut od8, 0x2001, Value::Boolean(true));
        let nine = PdoMapping::new(vec![MappingEntry::new(0x2001, 0, 1); 9]);
        assert_eq!(
            nine.validate(&od8, PdoDirection::Tx),
            Err(AbortCode::MappingLengthExceeded)
        );
        assert!(packed(&nine, &od8).is_err());
        assert!(nine.unpack(&mut od8, &[0x01, 0x01]).is_err());
        assert!(full.unpack(&mut od8, &[0; 8]).is_err());
        let sub = PdoMapping::new(vec![MappingEntry::new(0x6040, 1, 16)]);
        assert_eq!(
            sub.validate(&od, PdoDirection::Tx),
            Err(AbortCode::SubIndexDoesNotExist)
        );
    }

    #[test]
    fn cyclic_sync_schedule() {
        let mut s = TpdoScheduler::new(3, 0, 0, at(0)).unwrap();
        let sent: Vec<bool> = (0..7).map(|i| s.on_sync(at(i * 2000), &[1])).collect();
        assert_eq!(sent, [false, false, true, false, false, true, false]);
        assert!(!s.poll(at(100_000), &[2]));
        assert_eq!(s.next_deadline(), None);

        let mut every = TpdoScheduler::new(1, 0, 0, at(0)).unwrap();
        assert!((0..5).all(|i| every.on_sync(at(i), &[0])));
    }

    #[test]
    fn acyclic_sync_schedule() {
        let mut s = TpdoScheduler::new(0, 0, 0, at(0)).unwrap();
        assert!(s.on_sync(at(0), &[1]));
        assert!(!s.on_sync(at(1), &[1]));
        assert!(s.on_sync(at(2), &[2]));
        s.request();
        assert!(s.on_sync(at(3), &[2]));
        // Compared by length as well as bytes: a shorter or longer payload is a change.
        assert!(s.on_sync(at(4), &[2, 0]));
        assert!(s.on_sync(at(5), &[2]));
        assert!(!s.on_sync(at(6), &[2]));
        assert!(s.on_sync(at(7), &[]));
        assert!(!s.on_sync(at(8), &[]));
    }

    #[test]
    fn event_schedule_with_inhibit_and_timer() {
        // Inhibit 10 ms (100 × 100 µs), event timer 50 ms.
        let mut s = TpdoScheduler::new(255, 100, 50, at(0)).unwrap();
        assert_eq!(s.next_deadline(), Some(at(50_000)));
        assert!(s.poll(at(1_000), &[1]), "first payload is a change");
        assert!(!s.poll(at(2_000), &[1]), "unchanged");
        assert!(!s.poll(at(5_000), &[2]), "changed but inhibited");
        assert_eq!(s.next_deadline(), Some(at(11_000)));
        assert!(s.poll(at(11_000), &[2]));
        assert_eq!(s.next_deadline(), Some(at(61_000)));
        assert!(!s.poll(at(60_999), &[2]));
        assert!(s.poll(at(61_000), &[2]), "event timer");
        assert!(
            !s.on_sync(at(61_500), &[3]),
            "SYNC does not trigger event PDOs"
        );
        assert!(matches!(
            TpdoScheduler::new(252, 0, 0, at(0)),
            Err(PdoError::InvalidTransmissionType(252))
        ));
        assert!(TpdoScheduler::new(241, 0, 0, at(0)).is_err());
    }

    fn any_value() -> impl Strategy<Value = Value> {
        prop_oneof![
            any::<bool>().prop_map(Value::Boolean),
            any::<i8>().prop_map(Value::Integer8),
            any::<u8>().prop_map(Value::Unsigned8),
            any::<i16>().prop_map(Value::Integer16),
            any::<u16>().prop_map(Value::Unsigned16),
            any::<i32>().prop_map(Value::Integer32),
            any::<u32>().prop_map(Value::Unsigned32),
            any::<u32>().prop_map(|b| Value::Real32(f32::from_bits(b))),
            any::<i64>().prop_map(Value::Integer64),
            any::<u64>().prop_map(Value::Unsigned64),
            any::<u64>().prop_map(|b| Value::Real64(f64::from_bits(b))),
        ]
    }

    proptest! {
        #[test]
        fn pack_unpack_roundtrip(values in proptest::collection::vec(any_value(), 1..=8)) {
            // Keep a prefix that fits into 64 bits.
            let mut total = 0;
            let values: Vec<Value> = values
                .into_iter()
                .take_while(|v| {
                    total += v.data_type().bit_size().unwrap();
                    total <= 64
                })
                .collect();
            prop_assume!(!values.is_empty());
            let mut src = ObjectDictionary::new();
            let mut dst = ObjectDictionary::new();
            let mut entries = Vec::new();
            for (i, v) in values.iter().enumerate() {
                let index = 0x2000 + i as u16;
                var(&mut src, index, v.clone());
                // Destination starts from a zero of the same type.
                let zero = Value::from_bytes(v.data_type(), &vec![0; v.data_type().byte_size().unwrap()]).unwrap();
                var(&mut dst, index, zero);
                entries.push(MappingEntry::new(index, 0, v.data_type().bit_size().unwrap() as u8));
            }
            let m = PdoMapping::new(entries);
            prop_assert_eq!(m.validate(&src, PdoDirection::Tx), Ok(()));
            prop_assert_eq!(m.validate(&dst, PdoDirection::Rx), Ok(()));
            let data = packed(&m, &src).unwrap();
            prop_assert!(data.len() <= 8);
            prop_assert_eq!(data.len(), m.byte_len());
            m.unpack(&mut dst, &data).unwrap();
            for (i, v) in values.iter().enumerate() {
                prop_assert_eq!(dst.get(0x2000 + i as u16, 0).unwrap().to_bytes(), v.to_bytes());
            }
        }

        #[test]
        fn unpack_never_panics(raw in proptest::collection::vec(any::<u32>(), 0..=8),
                               data in proptest::collection::vec(any::<u8>(), 0..=8)) {
            let mut od = rpdo1_od();
            let m = PdoMapping::new(raw.into_iter().map(MappingEntry::from_u32).collect());
            let _ = m.unpack(&mut od, &data);
            let _ = packed(&m, &od);
        }
    }
}
