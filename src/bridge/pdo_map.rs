//! The default cyclic PDO set (docs/architecture.md, "CANopen map") as the bridge writes it to
//! each drive and decodes it from the bus.
//!
//! - RPDO1 (sync): controlword 0x6040 u16 + target torque 0x6071 i16 (4 bytes).
//! - RPDO2 (sync, CSP; RPDO1 is then disabled): controlword 0x6040 u16 + target position 0x607A
//!   i32 + torque offset 0x60B2 i16 (8 bytes). One frame per drive in either mode, so CSP fits
//!   the same bus budget as CST (two RPDOs per drive would need 88–107 % of 1 Mbit/s at 2 ms).
//! - TPDO1 (every SYNC): position actual 0x6064 i32 + current actual 0x6078 i16 + joint torque
//!   0x2000 i16 (8 bytes).
//! - TPDO2 (event-driven, inhibit time): statusword 0x6041 u16 + modes display 0x6061 i8 +
//!   error code 0x603F u16 (5 bytes).

use crate::canopen::CanFrame;

/// Joint-torque sensor object (manufacturer area), INTEGER16 in 0.01 N·m.
pub const JOINT_TORQUE: u16 = 0x2000;
/// Joint-torque loop parameters (RECORD): 1 enable, 2 Kτ, 3 Dτ (s), 4 loop rate (Hz), 5 τ̇ filter (Hz).
pub const TORQUE_LOOP: u16 = 0x2010;
/// Drive CSP position-loop gains (RECORD): 1 Kp (N·m/rad), 2 Kd (N·m·s/rad).
pub const CSP_GAINS: u16 = 0x2040;
/// Manufacturer object: the composite (eq. 17) loop of `sp-drive` (enable, Kp, Kd, nominal K).
pub const COMPOSITE_LOOP: u16 = 0x2050;

/// Mapping entries (index, sub, bits) of each default PDO.
pub const RPDO1_MAP: [(u16, u8, u8); 2] = [(0x6040, 0, 16), (0x6071, 0, 16)];
/// CSP: controlword and targets in one frame.
pub const RPDO2_MAP: [(u16, u8, u8); 3] = [(0x6040, 0, 16), (0x607A, 0, 32), (0x60B2, 0, 16)];
/// Cyclic measurements.
pub const TPDO1_MAP: [(u16, u8, u8); 3] = [(0x6064, 0, 32), (0x6078, 0, 16), (JOINT_TORQUE, 0, 16)];
/// Status, on change.
pub const TPDO2_MAP: [(u16, u8, u8); 3] = [(0x6041, 0, 16), (0x6061, 0, 8), (0x603F, 0, 16)];

/// TPDO1 contents in drive units.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Tpdo1 {
    /// Motor encoder counts.
    pub position: i32,
    /// ‰ of rated current.
    pub current: i16,
    /// 0.01 N·m.
    pub joint_torque: i16,
}

/// TPDO2 contents.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Tpdo2 {
    /// Statusword.
    pub statusword: u16,
    /// Modes of operation display.
    pub mode: i8,
    /// Error code 0x603F.
    pub error_code: u16,
}

/// Why a PDO could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{pdo} from node {node}: expected {expected} data bytes, got {got}")]
pub struct PdoLengthError {
    /// Which PDO.
    pub pdo: &'static str,
    /// Node id.
    pub node: u8,
    /// Expected DLC.
    pub expected: usize,
    /// Received DLC.
    pub got: usize,
}

impl Tpdo1 {
    /// Decodes the 8-byte default TPDO1.
    pub fn decode(node: u8, f: &CanFrame) -> Result<Self, PdoLengthError> {
        let d = f.data();
        if d.len() != 8 {
            return Err(PdoLengthError {
                pdo: "TPDO1",
                node,
                expected: 8,
                got: d.len(),
            });
        }
        Ok(Self {
            position: i32::from_le_bytes([d[0], d[1], d[2], d[3]]),
            current: i16::from_le_bytes([d[4], d[5]]),
            joint_torque: i16::from_le_bytes([d[6], d[7]]),
        })
    }

    /// Encodes (the emulator's side, and tests).
    pub fn encode(&self, node: u8) -> CanFrame {
        let mut b = [0u8; 8];
        b[..4].copy_from_slice(&self.position.to_le_bytes());
        b[4..6].copy_from_slice(&self.current.to_le_bytes());
        b[6..].copy_from_slice(&self.joint_torque.to_le_bytes());
        CanFrame::new_unchecked(0x180 + node as u16, &b)
    }
}

impl Tpdo2 {
    /// Decodes the 5-byte default TPDO2.
    pub fn decode(node: u8, f: &CanFrame) -> Result<Self, PdoLengthError> {
        let d = f.data();
        if d.len() != 5 {
            return Err(PdoLengthError {
                pdo: "TPDO2",
                node,
                expected: 5,
                got: d.len(),
            });
        }
        Ok(Self {
            statusword: u16::from_le_bytes([d[0], d[1]]),
            mode: d[2] as i8,
            error_code: u16::from_le_bytes([d[3], d[4]]),
        })
    }
}

/// RPDO1: controlword + target torque (‰).
pub fn rpdo1(node: u8, controlword: u16, target_torque: i16) -> CanFrame {
    let mut b = [0u8; 4];
    b[..2].copy_from_slice(&controlword.to_le_bytes());
    b[2..].copy_from_slice(&target_torque.to_le_bytes());
    CanFrame::new_unchecked(0x200 + node as u16, &b)
}

/// RPDO2 (CSP): controlword + target position (counts) + torque offset (‰).
pub fn rpdo2(node: u8, controlword: u16, target_position: i32, torque_offset: i16) -> CanFrame {
    let mut b = [0u8; 8];
    b[..2].copy_from_slice(&controlword.to_le_bytes());
    b[2..6].copy_from_slice(&target_position.to_le_bytes());
    b[6..].copy_from_slice(&torque_offset.to_le_bytes());
    CanFrame::new_unchecked(0x300 + node as u16, &b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn byte_exact() {
        // Controlword 0x000F, target torque −2 ‰ → 0F 00 FE FF on 0x203.
        assert_eq!(rpdo1(3, 0x000F, -2).to_string(), "203#0F00FEFF");
        // Position 0x01020304, current 500 ‰ (0x01F4), torque −1234 (0xFB2E).
        let f = CanFrame::new(0x181, &[0x04, 0x03, 0x02, 0x01, 0xF4, 0x01, 0x2E, 0xFB]).unwrap();
        let t = Tpdo1::decode(1, &f).unwrap();
        assert_eq!(
            t,
            Tpdo1 {
                position: 0x0102_0304,
                current: 500,
                joint_torque: -1234
            }
        );
        assert_eq!(t.encode(1), f);
        let s = CanFrame::new(0x281, &[0x27, 0x12, 0x0A, 0x00, 0x00]).unwrap();
        assert_eq!(
            Tpdo2::decode(1, &s).unwrap(),
            Tpdo2 {
                statusword: 0x1227,
                mode: 10,
                error_code: 0
            }
        );
        let bad = CanFrame::new(0x181, &[0; 6]).unwrap();
        assert_eq!(
            Tpdo1::decode(1, &bad).unwrap_err().to_string(),
            "TPDO1 from node 1: expected 8 data bytes, got 6"
        );
    }
}
