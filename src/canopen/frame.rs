//! The one CAN frame type of the sans-IO core: an 11-bit identifier and 0–8 data bytes.
//!
//! CANopen (CiA 301) runs on classic CAN base frames, so the core has no use for extended
//! identifiers, remote frames or CAN FD. Conversion to the socket library's frame type happens
//! only in `bus/`, which keeps this crate's protocol code buildable on any OS.

use std::fmt;

/// Largest valid 11-bit identifier.
pub const MAX_STD_ID: u16 = 0x7FF;

/// Why a frame could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The identifier does not fit in 11 bits.
    #[error("CAN identifier 0x{0:X} does not fit in 11 bits (max 0x7FF)")]
    IdOutOfRange(u32),
    /// More than eight data bytes were given.
    #[error("CAN frame data of {0} bytes is longer than 8")]
    TooLong(usize),
}

/// A classic CAN base frame: 11-bit identifier and 0–8 data bytes.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: u16,
    len: u8,
    data: [u8; 8],
}

impl CanFrame {
    /// Builds a frame, checking the identifier range and the data length.
    pub fn new(id: u16, data: &[u8]) -> Result<Self, FrameError> {
        if id > MAX_STD_ID {
            return Err(FrameError::IdOutOfRange(id as u32));
        }
        if data.len() > 8 {
            return Err(FrameError::TooLong(data.len()));
        }
        let mut buf = [0u8; 8];
        buf[..data.len()].copy_from_slice(data);
        Ok(Self {
            id,
            len: data.len() as u8,
            data: buf,
        })
    }

    /// Builds a frame from values the caller has already proven valid (protocol encoders whose
    /// identifiers are computed from a node id 1..=127 and whose payloads are fixed-size).
    ///
    /// # Panics
    /// If `id > 0x7FF` or `data.len() > 8`: that is a bug in the caller, not bad bus input.
    pub fn new_unchecked(id: u16, data: &[u8]) -> Self {
        Self::new(id, data).expect("protocol encoder built an invalid CAN frame")
    }

    /// The 11-bit identifier (COB-ID).
    pub fn id(&self) -> u16 {
        self.id
    }

    /// The data bytes (length = DLC).
    pub fn data(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }

    /// Data length code, 0–8.
    pub fn len(&self) -> usize {
        self.len as usize
    }

    /// True when the frame carries no data bytes.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "CanFrame({self})")
    }
}

/// candump's compact notation: `123#DEADBEEF`.
impl fmt::Display for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:03X}#", self.id)?;
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_out_of_range() {
        assert_eq!(
            CanFrame::new(0x800, &[]),
            Err(FrameError::IdOutOfRange(0x800))
        );
        assert_eq!(CanFrame::new(1, &[0; 9]), Err(FrameError::TooLong(9)));
    }

    #[test]
    fn display_is_candump_compact() {
        let f = CanFrame::new(0x181, &[0xDE, 0xAD, 0x01]).unwrap();
        assert_eq!(f.to_string(), "181#DEAD01");
        assert_eq!(CanFrame::new(0x80, &[]).unwrap().to_string(), "080#");
    }
}
