//! The cyclic PDO layout of one drive: where in its RPDO the controlword and the targets go,
//! and where in its TPDOs the measurements and the status come from. The layout is chosen per
//! drive from what the controller needs and what the drive's EDS offers
//! ([`super::drive_profile`]); urcan's own drive gets [`CycleLayout::urcan`], the fixed set of
//! [`super::pdo_map`], byte for byte.
//!
//! Decoding and encoding work on fixed offsets and stack buffers: a cycle allocates nothing.

use super::pdo_map::{PdoLengthError, RPDO1_MAP, RPDO2_MAP, TPDO1_MAP, TPDO2_MAP};
use crate::canopen::cia402::objects as o402;
use crate::canopen::CanFrame;

/// One signed integer field of a PDO: byte offset and width (8, 16 or 32 bits).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Field {
    /// Byte offset in the PDO.
    pub offset: u8,
    /// Width in bits: 8, 16 or 32.
    pub bits: u8,
}

impl Field {
    fn read(self, d: &[u8]) -> i32 {
        let o = usize::from(self.offset);
        match self.bits {
            8 => i32::from(d[o] as i8),
            16 => i32::from(i16::from_le_bytes([d[o], d[o + 1]])),
            _ => i32::from_le_bytes([d[o], d[o + 1], d[o + 2], d[o + 3]]),
        }
    }

    /// Whether a signed value read from this field is the end of its range (an INTEGER16
    /// sensor's −32768 or 32767): a sensor there is saturated, what it measures lies beyond.
    pub fn at_range_end(self, raw: i32) -> bool {
        let (lo, hi) = match self.bits {
            8 => (i32::from(i8::MIN), i32::from(i8::MAX)),
            16 => (i32::from(i16::MIN), i32::from(i16::MAX)),
            _ => (i32::MIN, i32::MAX),
        };
        raw <= lo || raw >= hi
    }

    fn read_unsigned(self, d: &[u8]) -> u32 {
        let o = usize::from(self.offset);
        match self.bits {
            8 => u32::from(d[o]),
            16 => u32::from(u16::from_le_bytes([d[o], d[o + 1]])),
            _ => u32::from_le_bytes([d[o], d[o + 1], d[o + 2], d[o + 3]]),
        }
    }

    /// Writes `v` (saturated to the field's width) at the field's place.
    fn write(self, b: &mut [u8; 8], v: i32) {
        let o = usize::from(self.offset);
        match self.bits {
            8 => b[o] = v.clamp(i8::MIN.into(), i8::MAX.into()) as i8 as u8,
            16 => b[o..o + 2]
                .copy_from_slice(&(v.clamp(i16::MIN.into(), i16::MAX.into()) as i16).to_le_bytes()),
            _ => b[o..o + 4].copy_from_slice(&v.to_le_bytes()),
        }
    }
}

/// Where the fields of a mapping are: the mapping entries (index, sub, bits) in order, each
/// object's field, and the PDO's length.
fn locate(entries: &[(u16, u8, u8)], index: u16, sub: u8) -> Option<Field> {
    let mut bits = 0u32;
    for &(i, s, b) in entries {
        if i == index && s == sub && matches!(b, 8 | 16 | 32) && bits % 8 == 0 {
            return Some(Field {
                offset: (bits / 8) as u8,
                bits: b,
            });
        }
        bits += u32::from(b);
    }
    None
}

fn byte_len(entries: &[(u16, u8, u8)]) -> u8 {
    entries
        .iter()
        .map(|e| u32::from(e.2))
        .sum::<u32>()
        .div_ceil(8) as u8
}

/// The RPDO a drive gets each cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RxLayout {
    /// RPDO number (1: COB-ID 0x200 + node, 2: 0x300 + node).
    pub pdo: u8,
    /// Data bytes.
    pub len: u8,
    /// Controlword 0x6040.
    pub controlword: Field,
    /// Target torque 0x6071 (CST), ‰ of rated torque.
    pub target_torque: Option<Field>,
    /// Target position 0x607A (CSP), counts.
    pub target_position: Option<Field>,
    /// Torque offset 0x60B2 (CSP), ‰ of rated torque; absent: no feed-forward reaches the drive.
    pub torque_offset: Option<Field>,
}

/// One drive's measurement as it came off the bus, in drive units.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TxSample {
    /// Position actual 0x6064, counts.
    pub position: i32,
    /// Velocity actual 0x606C, counts/s, where mapped.
    pub velocity: Option<i32>,
    /// Current actual 0x6078, ‰ of rated current, where mapped.
    pub current: Option<i16>,
    /// Torque actual 0x6077, ‰ of rated torque, where mapped (when 0x6078 is not).
    pub torque_actual: Option<i16>,
    /// The joint-torque source's raw value, where the drive has one.
    pub joint_torque: Option<i32>,
}

/// The cyclic measurement TPDO (TPDO1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TxLayout {
    /// Data bytes.
    pub len: u8,
    /// Position actual 0x6064 (always).
    pub position: Field,
    /// Velocity actual 0x606C.
    pub velocity: Option<Field>,
    /// Current actual 0x6078.
    pub current: Option<Field>,
    /// Torque actual 0x6077.
    pub torque_actual: Option<Field>,
    /// The joint-torque source and its scale, N·m (link side) per unit.
    pub joint_torque: Option<(Field, f64)>,
}

/// The status TPDO (TPDO2, on change).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatusLayout {
    /// Data bytes.
    pub len: u8,
    /// Statusword 0x6041 (always).
    pub statusword: Field,
    /// Modes of operation display 0x6061.
    pub mode: Option<Field>,
    /// Error code 0x603F.
    pub error_code: Option<Field>,
}

/// One status report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StatusSample {
    /// Statusword.
    pub statusword: u16,
    /// Modes of operation display (0 where not mapped).
    pub mode: i8,
    /// Error code 0x603F (0 where not mapped).
    pub error_code: u16,
}

/// A drive's whole cyclic layout, with the mapping entries (index, sub, bits) the boot plan
/// writes (or, where the drive's mapping is fixed, finds).
#[derive(Debug, Clone, PartialEq)]
pub struct CycleLayout {
    /// The RPDO.
    pub rx: RxLayout,
    /// The RPDO's mapping entries.
    pub rx_entries: Vec<(u16, u8, u8)>,
    /// The measurement TPDO.
    pub tx: TxLayout,
    /// Its mapping entries.
    pub tx_entries: Vec<(u16, u8, u8)>,
    /// The status TPDO.
    pub status: StatusLayout,
    /// Its mapping entries.
    pub status_entries: Vec<(u16, u8, u8)>,
}

impl RxLayout {
    /// From mapping entries; `None` without a controlword.
    pub fn from_entries(pdo: u8, entries: &[(u16, u8, u8)]) -> Option<Self> {
        Some(Self {
            pdo,
            len: byte_len(entries),
            controlword: locate(entries, o402::CONTROLWORD, 0).filter(|f| f.bits == 16)?,
            target_torque: locate(entries, o402::TARGET_TORQUE, 0).filter(|f| f.bits == 16),
            target_position: locate(entries, TARGET_POSITION, 0).filter(|f| f.bits == 32),
            torque_offset: locate(entries, TORQUE_OFFSET, 0).filter(|f| f.bits == 16),
        })
    }

    /// True when the drive gets position targets (CSP).
    pub fn csp(&self) -> bool {
        self.target_position.is_some()
    }

    /// The RPDO frame: controlword, and the targets the layout has (others are not sent).
    pub fn encode(
        &self,
        node: u8,
        controlword: u16,
        torque_permille: i16,
        position_counts: i32,
        offset_permille: i16,
    ) -> CanFrame {
        let mut b = [0u8; 8];
        let cw = usize::from(self.controlword.offset);
        b[cw..cw + 2].copy_from_slice(&controlword.to_le_bytes());
        if let Some(f) = self.target_torque {
            f.write(&mut b, torque_permille.into());
        }
        if let Some(f) = self.target_position {
            f.write(&mut b, position_counts);
        }
        if let Some(f) = self.torque_offset {
            f.write(&mut b, offset_permille.into());
        }
        let base = if self.pdo == 2 { 0x300 } else { 0x200 };
        CanFrame::new_unchecked(base + u16::from(node), &b[..usize::from(self.len)])
    }
}

/// Target position (CSP).
pub const TARGET_POSITION: u16 = 0x607A;
/// Torque offset (CSP).
pub const TORQUE_OFFSET: u16 = 0x60B2;
/// Error code.
pub const ERROR_CODE: u16 = 0x603F;

impl TxLayout {
    /// From mapping entries and the joint-torque source (index, sub, scale); `None` without a
    /// position.
    pub fn from_entries(entries: &[(u16, u8, u8)], torque: Option<(u16, u8, f64)>) -> Option<Self> {
        Some(Self {
            len: byte_len(entries),
            position: locate(entries, o402::POSITION_ACTUAL, 0).filter(|f| f.bits == 32)?,
            velocity: locate(entries, o402::VELOCITY_ACTUAL, 0).filter(|f| f.bits == 32),
            current: locate(entries, o402::CURRENT_ACTUAL, 0).filter(|f| f.bits == 16),
            torque_actual: locate(entries, o402::TORQUE_ACTUAL, 0).filter(|f| f.bits == 16),
            joint_torque: torque
                .and_then(|(i, s, scale)| locate(entries, i, s).map(|f| (f, scale))),
        })
    }

    /// Decodes a measurement TPDO; a length other than the mapping's is an error (the master
    /// counts it as missing).
    pub fn decode(&self, node: u8, f: &CanFrame) -> Result<TxSample, PdoLengthError> {
        let d = f.data();
        if d.len() != usize::from(self.len) {
            return Err(PdoLengthError {
                pdo: "TPDO1",
                node,
                expected: usize::from(self.len),
                got: d.len(),
            });
        }
        let narrow = |f: Field| f.read(d).clamp(i16::MIN.into(), i16::MAX.into()) as i16;
        Ok(TxSample {
            position: self.position.read(d),
            velocity: self.velocity.map(|f| f.read(d)),
            current: self.current.map(narrow),
            torque_actual: self.torque_actual.map(narrow),
            joint_torque: self.joint_torque.map(|(f, _)| f.read(d)),
        })
    }
}

impl StatusLayout {
    /// From mapping entries; `None` without a statusword.
    pub fn from_entries(entries: &[(u16, u8, u8)]) -> Option<Self> {
        Some(Self {
            len: byte_len(entries),
            statusword: locate(entries, o402::STATUSWORD, 0).filter(|f| f.bits == 16)?,
            mode: locate(entries, o402::MODES_OF_OPERATION_DISPLAY, 0).filter(|f| f.bits == 8),
            error_code: locate(entries, ERROR_CODE, 0).filter(|f| f.bits == 16),
        })
    }

    /// Decodes a status TPDO.
    pub fn decode(&self, node: u8, f: &CanFrame) -> Result<StatusSample, PdoLengthError> {
        let d = f.data();
        if d.len() != usize::from(self.len) {
            return Err(PdoLengthError {
                pdo: "TPDO2",
                node,
                expected: usize::from(self.len),
                got: d.len(),
            });
        }
        Ok(StatusSample {
            statusword: self.statusword.read_unsigned(d) as u16,
            mode: self.mode.map_or(0, |f| f.read(d) as i8),
            error_code: self.error_code.map_or(0, |f| f.read_unsigned(d) as u16),
        })
    }
}

impl CycleLayout {
    /// urcan's own drive: the fixed set of [`super::pdo_map`] (RPDO1 in CST, RPDO2 in CSP).
    pub fn urcan(csp: bool) -> Self {
        let (pdo, rx): (u8, &[(u16, u8, u8)]) = if csp {
            (2, &RPDO2_MAP)
        } else {
            (1, &RPDO1_MAP)
        };
        Self::from_entries(
            pdo,
            rx.to_vec(),
            TPDO1_MAP.to_vec(),
            TPDO2_MAP.to_vec(),
            Some((
                super::pdo_map::JOINT_TORQUE,
                0,
                crate::units::TORQUE_SENSOR_LSB,
            )),
        )
        .expect("the default set has every field")
    }

    /// From the three mappings; `None` when one lacks its mandatory object.
    pub fn from_entries(
        rx_pdo: u8,
        rx_entries: Vec<(u16, u8, u8)>,
        tx_entries: Vec<(u16, u8, u8)>,
        status_entries: Vec<(u16, u8, u8)>,
        torque: Option<(u16, u8, f64)>,
    ) -> Option<Self> {
        Some(Self {
            rx: RxLayout::from_entries(rx_pdo, &rx_entries)?,
            tx: TxLayout::from_entries(&tx_entries, torque)?,
            status: StatusLayout::from_entries(&status_entries)?,
            rx_entries,
            tx_entries,
            status_entries,
        })
    }

    /// True when the drive gets position targets (CSP).
    pub fn csp(&self) -> bool {
        self.rx.csp()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bridge::pdo_map::{rpdo1, rpdo2, Tpdo1, Tpdo2};

    /// The default layout sends and reads exactly the frames of the fixed set.
    #[test]
    fn urcan_layout_is_the_fixed_set_byte_for_byte() {
        let cst = CycleLayout::urcan(false);
        assert_eq!(
            cst.rx.encode(3, 0x000F, -2, 0, 0),
            rpdo1(3, 0x000F, -2),
            "RPDO1"
        );
        let csp = CycleLayout::urcan(true);
        assert_eq!(
            csp.rx.encode(4, 0x001F, 0, -123_456, 77),
            rpdo2(4, 0x001F, -123_456, 77)
        );
        let t = Tpdo1 {
            position: 0x0102_0304,
            current: 500,
            joint_torque: -1234,
        };
        let s = cst.tx.decode(1, &t.encode(1)).unwrap();
        assert_eq!(s.position, t.position);
        assert_eq!(s.current, Some(500));
        assert_eq!(s.joint_torque, Some(-1234));
        assert_eq!((s.velocity, s.torque_actual), (None, None));
        let f = CanFrame::new(0x281, &[0x27, 0x12, 0x0A, 0x00, 0x00]).unwrap();
        let st = cst.status.decode(1, &f).unwrap();
        let want = Tpdo2::decode(1, &f).unwrap();
        assert_eq!(
            (st.statusword, st.mode, st.error_code),
            (want.statusword, want.mode, want.error_code)
        );
        let short = CanFrame::new(0x181, &[0; 6]).unwrap();
        assert_eq!(
            cst.tx.decode(1, &short).unwrap_err().to_string(),
            "TPDO1 from node 1: expected 8 data bytes, got 6"
        );
    }

    /// A CSP-only drive without torque offset: 6-byte RPDO, position, velocity and torque
    /// actual in TPDO1, no joint torque.
    #[test]
    fn a_layout_without_offset_or_sensor_sends_and_reads_what_it_has() {
        let l = CycleLayout::from_entries(
            1,
            vec![(0x6040, 0, 16), (0x607A, 0, 32)],
            vec![(0x6064, 0, 32), (0x6077, 0, 16)],
            vec![(0x6041, 0, 16)],
            Some((0x2000, 0, 0.01)),
        )
        .unwrap();
        assert!(l.csp() && l.rx.torque_offset.is_none() && l.tx.joint_torque.is_none());
        let f = l.rx.encode(5, 0x000F, 99, 0x0A0B_0C0D, 99);
        assert_eq!(f.to_string(), "205#0F000D0C0B0A");
        let t = CanFrame::new(0x185, &[1, 0, 0, 0, 0xFE, 0xFF]).unwrap();
        let s = l.tx.decode(5, &t).unwrap();
        assert_eq!(
            (s.position, s.torque_actual, s.current),
            (1, Some(-2), None)
        );
        let st = l
            .status
            .decode(5, &CanFrame::new(0x285, &[0x37, 0x02]).unwrap())
            .unwrap();
        assert_eq!((st.statusword, st.mode, st.error_code), (0x0237, 0, 0));
        // No controlword or no position: no layout.
        assert!(RxLayout::from_entries(1, &[(0x6071, 0, 16)]).is_none());
        assert!(TxLayout::from_entries(&[(0x6078, 0, 16)], None).is_none());
    }
}
