//! SYNC (CiA 301 §7.2.5): producer and decoder.
//!
//! SYNC paces every cyclic PDO on the bus and, in urcan, the emulator's lockstep physics, so the
//! producer keeps a drift-free schedule (`deadline += period`) rather than re-arming from the
//! time it was polled. With a counter overflow (0x1019) of 2..=240 the frame carries a 1-byte
//! counter 1..=overflow; with 0 it is empty.

use super::cob;
use super::frame::CanFrame;
use super::{Micros, Monotonic};

/// Largest counter overflow value CiA 301 allows in 0x1019.
pub const MAX_COUNTER_OVERFLOW: u8 = 240;

/// A decoded SYNC frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Sync {
    /// The counter (1..=240) if the producer uses one.
    pub counter: Option<u8>,
}

/// Why a SYNC frame or producer configuration is invalid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SyncError {
    /// Not COB-ID 0x080.
    #[error("SYNC must use COB-ID 0x080, got 0x{0:03X}")]
    WrongId(u16),
    /// SYNC has 0 bytes, or 1 with a counter.
    #[error("SYNC must have 0 or 1 data bytes, got {0}")]
    WrongLength(usize),
    /// A counter byte of 0 or above 240.
    #[error("SYNC counter {0} is out of range 1..=240")]
    CounterOutOfRange(u8),
    /// 0x1019 value 1 or above 240 (reserved).
    #[error("SYNC counter overflow {0} is reserved: use 0 (no counter) or 2..=240")]
    InvalidOverflow(u8),
    /// A producer with period 0 would emit forever at one instant.
    #[error("SYNC period must be positive (0x1006 = 0 means SYNC is not produced)")]
    ZeroPeriod,
}

impl Sync {
    /// `080#` or `080#<counter>`.
    pub fn encode(&self) -> CanFrame {
        match self.counter {
            Some(c) => CanFrame::new_unchecked(cob::SYNC, &[c]),
            None => CanFrame::new_unchecked(cob::SYNC, &[]),
        }
    }

    /// Decodes a SYNC frame; a DLC other than 0 or 1 is an error (CiA 301 says consumers shall
    /// reject it, and EMCY 0x8240 reports it).
    pub fn decode(frame: &CanFrame) -> Result<Self, SyncError> {
        if frame.id() != cob::SYNC {
            return Err(SyncError::WrongId(frame.id()));
        }
        match frame.data() {
            [] => Ok(Sync { counter: None }),
            [c @ 1..=MAX_COUNTER_OVERFLOW] => Ok(Sync { counter: Some(*c) }),
            [c] => Err(SyncError::CounterOutOfRange(*c)),
            d => Err(SyncError::WrongLength(d.len())),
        }
    }
}

/// SYNC producer: emits one frame per period at drift-free deadlines.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SyncProducer {
    period: Micros,
    overflow: u8,
    counter: u8,
    deadline: Monotonic,
}

impl SyncProducer {
    /// A producer whose first SYNC is due at `first`. `overflow` is 0x1019 (0 = no counter).
    pub fn new(period: Micros, overflow: u8, first: Monotonic) -> Result<Self, SyncError> {
        if period == 0 {
            return Err(SyncError::ZeroPeriod);
        }
        if overflow == 1 || overflow > MAX_COUNTER_OVERFLOW {
            return Err(SyncError::InvalidOverflow(overflow));
        }
        Ok(Self {
            period,
            overflow,
            counter: 1,
            deadline: first,
        })
    }

    /// The period in µs.
    pub fn period(&self) -> Micros {
        self.period
    }

    /// When the next SYNC is due.
    pub fn next_deadline(&self) -> Monotonic {
        self.deadline
    }

    /// Emits the SYNC if it is due. If the caller fell more than a period behind, missed
    /// SYNCs are dropped (a burst of SYNCs would only overload the bus) and the schedule resumes
    /// on the original grid.
    pub fn poll(&mut self, now: Monotonic) -> Option<CanFrame> {
        if now < self.deadline {
            return None;
        }
        let frame = Sync {
            counter: (self.overflow != 0).then_some(self.counter),
        }
        .encode();
        if self.overflow != 0 {
            self.counter = if self.counter >= self.overflow {
                1
            } else {
                self.counter + 1
            };
        }
        let behind = (now - self.deadline) / self.period;
        self.deadline = self
            .deadline
            .saturating_add((behind + 1).saturating_mul(self.period));
        Some(frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// An instant `us` µs after time 0.
    fn at(us: u64) -> Monotonic {
        Monotonic::from_micros(us)
    }

    #[test]
    fn frames_by_hand() {
        assert_eq!(Sync { counter: None }.encode().to_string(), "080#");
        assert_eq!(Sync { counter: Some(3) }.encode().to_string(), "080#03");
        let f = CanFrame::new(0x80, &[0xF0]).unwrap();
        assert_eq!(Sync::decode(&f), Ok(Sync { counter: Some(240) }));
    }

    #[test]
    fn malformed() {
        let f = CanFrame::new(0x80, &[1, 2]).unwrap();
        assert_eq!(Sync::decode(&f), Err(SyncError::WrongLength(2)));
        let f = CanFrame::new(0x80, &[0]).unwrap();
        assert_eq!(Sync::decode(&f), Err(SyncError::CounterOutOfRange(0)));
        let f = CanFrame::new(0x80, &[241]).unwrap();
        assert_eq!(Sync::decode(&f), Err(SyncError::CounterOutOfRange(241)));
        let f = CanFrame::new(0x81, &[]).unwrap();
        assert_eq!(Sync::decode(&f), Err(SyncError::WrongId(0x81)));
        assert_eq!(SyncProducer::new(0, 0, at(0)), Err(SyncError::ZeroPeriod));
        assert_eq!(
            SyncProducer::new(1, 1, at(0)),
            Err(SyncError::InvalidOverflow(1))
        );
        assert_eq!(
            SyncProducer::new(1, 241, at(0)),
            Err(SyncError::InvalidOverflow(241))
        );
    }

    #[test]
    fn producer_without_counter() {
        let mut p = SyncProducer::new(2000, 0, at(1000)).unwrap();
        assert_eq!(p.poll(at(999)), None);
        assert_eq!(p.poll(at(1000)).unwrap().to_string(), "080#");
        assert_eq!(p.next_deadline(), at(3000));
        assert_eq!(p.poll(at(2999)), None);
        // Late by 500 µs: still on the 2 ms grid afterwards.
        assert!(p.poll(at(3500)).is_some());
        assert_eq!(p.next_deadline(), at(5000));
        // Late by more than two periods: one SYNC, then back on the grid.
        assert!(p.poll(at(10_100)).is_some());
        assert_eq!(p.next_deadline(), at(11_000));
        assert_eq!(p.poll(at(10_200)), None);
    }

    #[test]
    fn producer_counter_wraps_at_overflow() {
        let mut p = SyncProducer::new(10, 3, at(0)).unwrap();
        let got: Vec<String> = (0..7)
            .map(|i| p.poll(at(i * 10)).unwrap().to_string())
            .collect();
        assert_eq!(
            got,
            ["080#01", "080#02", "080#03", "080#01", "080#02", "080#03", "080#01"]
        );
    }

    proptest! {
        #[test]
        fn encode_decode_identity(c in proptest::option::of(1u8..=240)) {
            let s = Sync { counter: c };
            prop_assert_eq!(Sync::decode(&s.encode()), Ok(s));
        }

        #[test]
        fn decode_never_panics(data in proptest::collection::vec(any::<u8>(), 0..=8)) {
            let _ = Sync::decode(&CanFrame::new(0x80, &data).unwrap());
        }
    }
}
