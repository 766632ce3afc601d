//! Acceptance filters with the kernel's semantics, shared by both bus implementations.

/// An acceptance filter on 11-bit identifiers: a frame passes when
/// `frame_id & mask == id & mask`, exactly as a SocketCAN `CAN_RAW_FILTER` entry.
///
/// A receiver with several filters accepts a frame matching any of them; an empty list
/// accepts nothing (as the kernel does), and the default is a single accept-all filter.
/// Only standard identifiers are filtered: on SocketCAN the filter is installed with the
/// extended-frame flag in its mask, so a filtered socket never sees extended frames (an
/// unfiltered one reports them as [`BusErrorKind::Unsupported`](super::BusErrorKind)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct IdFilter {
    /// Identifier bits to compare.
    pub id: u16,
    /// Which bits of the identifier are compared (0x7FF = exact match).
    pub mask: u16,
}

impl IdFilter {
    /// Accepts every frame.
    pub const ACCEPT_ALL: IdFilter = IdFilter { id: 0, mask: 0 };

    /// Accepts exactly `id`.
    pub fn exact(id: u16) -> Self {
        Self {
            id: id & 0x7FF,
            mask: 0x7FF,
        }
    }

    /// Accepts `id` with the bits of `mask` compared.
    pub fn new(id: u16, mask: u16) -> Self {
        Self {
            id: id & 0x7FF,
            mask: mask & 0x7FF,
        }
    }

    /// True when a frame with identifier `id` passes this filter.
    pub fn matches(&self, id: u16) -> bool {
        id & self.mask == self.id & self.mask
    }
}

/// True when `id` passes any filter of the list (an empty list passes nothing).
pub fn accepts(filters: &[IdFilter], id: u16) -> bool {
    filters.iter().any(|f| f.matches(id))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_semantics() {
        // All TPDO1s of nodes 0..=0x7F: 0x180..0x1FF.
        let f = IdFilter::new(0x180, 0x780);
        assert!(f.matches(0x181) && f.matches(0x1FF));
        assert!(!f.matches(0x201) && !f.matches(0x080));
        assert!(IdFilter::ACCEPT_ALL.matches(0x7FF));
        assert!(IdFilter::exact(0x701).matches(0x701));
        assert!(!IdFilter::exact(0x701).matches(0x702));
        assert!(!accepts(&[], 0x100));
        assert!(accepts(&[IdFilter::exact(1), IdFilter::exact(2)], 2));
    }
}
