//! Heartbeat (CiA 301 §7.2.8.3.2): the producer a node runs (0x1017) and the consumer the
//! master runs for each drive (0x1016).
//!
//! Heartbeat is how urcan knows a drive is alive: a missing heartbeat must stop the arm, so
//! the consumer reports a timeout as an event naming the node, once, and reports its
//! return separately. A boot-up message (state byte 0x00) means the node reset: its PDO
//! configuration is gone, so it is an event of its own, not just a state change.

use std::collections::BTreeMap;

use super::cob::{self, CobKind, InvalidNodeId, NodeId};
use super::frame::CanFrame;
use super::nmt::NmtState;
use super::{Micros, Monotonic};

/// A heartbeat (or boot-up) message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Heartbeat {
    /// The sender.
    pub node: NodeId,
    /// Its NMT state; `BootUp` for the boot-up message.
    pub state: NmtState,
}

/// Why a heartbeat frame or consumer entry is invalid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum HeartbeatError {
    /// Not in 0x701..=0x77F.
    #[error("COB-ID 0x{0:03X} is not a heartbeat id (0x701..=0x77F)")]
    WrongId(u16),
    /// Heartbeat is one byte.
    #[error("heartbeat from node {node} must have 1 data byte, got {len}")]
    WrongLength {
        /// The sender.
        node: u8,
        /// The DLC received.
        len: usize,
    },
    /// A state byte CiA 301 does not define (node-guarding toggle bit set, reserved value).
    #[error("heartbeat from node {node} has unknown state byte 0x{byte:02X}")]
    UnknownState {
        /// The sender.
        node: u8,
        /// The byte received.
        byte: u8,
    },
    /// A 0x1016 entry with an invalid node id.
    #[error("consumer heartbeat entry: {0}")]
    InvalidNode(#[from] InvalidNodeId),
}

impl Heartbeat {
    /// `700+n#<state>`.
    pub fn encode(&self) -> CanFrame {
        CanFrame::new_unchecked(cob::heartbeat_id(self.node), &[self.state.heartbeat_byte()])
    }

    /// Decodes a heartbeat or boot-up frame.
    pub fn decode(frame: &CanFrame) -> Result<Self, HeartbeatError> {
        let CobKind::Heartbeat(node) = CobKind::classify(frame.id()) else {
            return Err(HeartbeatError::WrongId(frame.id()));
        };
        let &[byte] = frame.data() else {
            return Err(HeartbeatError::WrongLength {
                node: node.get(),
                len: frame.len(),
            });
        };
        let state = NmtState::from_heartbeat_byte(byte).ok_or(HeartbeatError::UnknownState {
            node: node.get(),
            byte,
        })?;
        Ok(Self { node, state })
    }
}

/// Heartbeat producer (0x1017, period in ms; 0 disables it).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HeartbeatProducer {
    node: NodeId,
    period: Micros,
    deadline: Option<Monotonic>,
}

impl HeartbeatProducer {
    /// A producer whose first heartbeat is due one period after `now` (boot-up has just
    /// been sent and counts as the first sign of life).
    pub fn new(node: NodeId, period_ms: u16, now: Monotonic) -> Self {
        let mut p = Self {
            node,
            period: 0,
            deadline: None,
        };
        p.set_period(period_ms, now);
        p
    }

    /// Applies a write to 0x1017: the new period takes effect from `now`.
    pub fn set_period(&mut self, period_ms: u16, now: Monotonic) {
        self.period = Micros::from(period_ms) * 1000;
        self.deadline = (period_ms != 0).then(|| now.saturating_add(self.period));
    }

    /// When the next heartbeat is due, `None` if disabled.
    pub fn next_deadline(&self) -> Option<Monotonic> {
        self.deadline
    }

    /// Emits the heartbeat with the node's current `state` if due.
    pub fn poll(&mut self, now: Monotonic, state: NmtState) -> Option<CanFrame> {
        let d = self.deadline?;
        if now < d {
            return None;
        }
        // Drop missed beats rather than bursting; stay on the grid.
        let behind = (now - d) / self.period;
        self.deadline = Some(d.saturating_add((behind + 1).saturating_mul(self.period)));
        Some(
            Heartbeat {
                node: self.node,
                state,
            }
            .encode(),
        )
    }
}

/// One 0x1016 sub-entry: node in bits 16..23, heartbeat time in ms in bits 0..15.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ConsumerEntry {
    /// Monitored node.
    pub node: NodeId,
    /// Expected period plus margin, ms (> 0).
    pub time_ms: u16,
}

impl ConsumerEntry {
    /// Parses a 0x1016 value. `Ok(None)` for an unused entry (node 0 or time 0, as CiA 301
    /// says such entries are not used); bits 24..31 are reserved and ignored.
    pub fn from_u32(v: u32) -> Result<Option<Self>, HeartbeatError> {
        let node = ((v >> 16) & 0xFF) as u8;
        let time_ms = (v & 0xFFFF) as u16;
        if node == 0 || time_ms == 0 {
            return Ok(None);
        }
        Ok(Some(Self {
            node: NodeId::new(node)?,
            time_ms,
        }))
    }

    /// The 0x1016 value.
    pub fn to_u32(self) -> u32 {
        (u32::from(self.node.get()) << 16) | u32::from(self.time_ms)
    }
}

/// What the consumer observed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeartbeatEvent {
    /// The node sent its boot-up message: it has reset and needs configuring again.
    BootUp(NodeId),
    /// A heartbeat with a state different from the last one (`from = None` for the first).
    StateChanged {
        /// The node.
        node: NodeId,
        /// Previous state, if any heartbeat was seen before.
        from: Option<NmtState>,
        /// New state.
        to: NmtState,
    },
    /// No heartbeat within the configured time.
    Timeout {
        /// The silent node.
        node: NodeId,
        /// The last state it reported.
        last_state: Option<NmtState>,
    },
    /// A heartbeat arrived after a timeout.
    Resumed {
        /// The node.
        node: NodeId,
        /// Its state now.
        state: NmtState,
    },
}

#[derive(Debug, Clone, PartialEq, Eq)]
struct Monitor {
    timeout: Micros,
    state: Option<NmtState>,
    /// Armed deadline; `None` before the first heartbeat and after a reported timeout.
    deadline: Option<Monotonic>,
    timed_out: bool,
}

/// Heartbeat consumer for any number of nodes. Monitoring of a node starts with its first
/// heartbeat (CiA 301), so configuring a node that is not yet powered raises no timeout.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct HeartbeatConsumer {
    monitors: BTreeMap<NodeId, Monitor>,
}

impl HeartbeatConsumer {
    /// A consumer monitoring nobody.
    pub fn new() -> Self {
        Self::default()
    }

    /// Monitors (or re-configures) a node.
    pub fn add(&mut self, entry: ConsumerEntry) {
        self.monitors.insert(
            entry.node,
            Monitor {
                timeout: Micros::from(entry.time_ms) * 1000,
                state: None,
                deadline: None,
                timed_out: false,
            },
        );
    }

    /// Changes a monitored node's timeout, keeping what was seen of it: a deadline already
    /// armed stands, the next heartbeat arms the new one. For a drive whose producer period
    /// the master changes (0x1017) after it has started monitoring it.
    pub fn set_timeout(&mut self, node: NodeId, time_ms: u16) {
        if let Some(m) = self.monitors.get_mut(&node) {
            m.timeout = Micros::from(time_ms) * 1000;
        }
    }

    /// Stops monitoring a node.
    pub fn remove(&mut self, node: NodeId) {
        self.monitors.remove(&node);
    }

    /// The last state a node reported.
    pub fn state(&self, node: NodeId) -> Option<NmtState> {
        self.monitors.get(&node).and_then(|m| m.state)
    }

    /// Feeds a frame. Returns `Ok(None)` for frames that are not heartbeats or are from nodes
    /// not monitored; malformed heartbeats are errors.
    pub fn on_frame(
        &mut self,
        frame: &CanFrame,
        now: Monotonic,
    ) -> Result<Option<HeartbeatEvent>, HeartbeatError> {
        if !matches!(CobKind::classify(frame.id()), CobKind::Heartbeat(_)) {
            return Ok(None);
        }
        let hb = Heartbeat::decode(frame)?;
        let Some(m) = self.monitors.get_mut(&hb.node) else {
            return Ok(None);
        };
        if hb.state == NmtState::BootUp {
            m.state = Some(NmtState::BootUp);
            m.deadline = None;
            m.timed_out = false;
            return Ok(Some(HeartbeatEvent::BootUp(hb.node)));
        }
        m.deadline = Some(now.saturating_add(m.timeout));
        let from = m.state.replace(hb.state);
        if std::mem::take(&mut m.timed_out) {
            return Ok(Some(HeartbeatEvent::Resumed {
                node: hb.node,
                state: hb.state,
            }));
        }
        Ok(
            (from != Some(hb.state)).then_some(HeartbeatEvent::StateChanged {
                node: hb.node,
                from,
                to: hb.state,
            }),
        )
    }

    /// Reports every node whose deadline has passed, once per silence.
    pub fn poll(&mut self, now: Monotonic) -> Vec<HeartbeatEvent> {
        let mut events = Vec::new();
        for (&node, m) in &mut self.monitors {
            if m.deadline.is_some_and(|d| now >= d) {
                m.deadline = None;
                m.timed_out = true;
                events.push(HeartbeatEvent::Timeout {
                    node,
                    last_state: m.state,
                });
            }
        }
        events
    }

    /// Earliest armed deadline.
    pub fn next_deadline(&self) -> Option<Monotonic> {
        self.monitors.values().filter_map(|m| m.deadline).min()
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

    fn n(v: u8) -> NodeId {
        NodeId::new(v).unwrap()
    }
    fn frame(id: u16, data: &[u8]) -> CanFrame {
        CanFrame::new(id, data).unwrap()
    }

    /// A new timeout applies from the next heartbeat; the deadline already armed stands.
    #[test]
    fn a_changed_timeout_applies_from_the_next_heartbeat() {
        let mut c = HeartbeatConsumer::new();
        c.add(ConsumerEntry {
            node: n(2),
            time_ms: 3000,
        });
        let beat = frame(0x702, &[0x7F]);
        c.on_frame(&beat, at(0)).unwrap();
        c.set_timeout(n(2), 300);
        assert_eq!(c.next_deadline(), Some(at(3_000_000)));
        assert!(c.poll(at(1_000_000)).is_empty());
        c.on_frame(&beat, at(1_000_000)).unwrap();
        assert_eq!(c.next_deadline(), Some(at(1_300_000)));
        assert_eq!(c.poll(at(1_300_000)).len(), 1);
        assert_eq!(c.state(n(2)), Some(NmtState::PreOperational));
    }

    #[test]
    fn frames_by_hand() {
        let hb = Heartbeat {
            node: n(3),
            state: NmtState::PreOperational,
        };
        assert_eq!(hb.encode().to_string(), "703#7F");
        let boot = Heartbeat {
            node: n(1),
            state: NmtState::BootUp,
        };
        assert_eq!(boot.encode().to_string(), "701#00");
        assert_eq!(
            Heartbeat::decode(&frame(0x705, &[0x05])),
            Ok(Heartbeat {
                node: n(5),
                state: NmtState::Operational
            })
        );
        assert_eq!(
            Heartbeat::decode(&frame(0x77F, &[0x04])).unwrap().state,
            NmtState::Stopped
        );
    }

    #[test]
    fn malformed() {
        assert_eq!(
            Heartbeat::decode(&frame(0x703, &[])),
            Err(HeartbeatError::WrongLength { node: 3, len: 0 })
        );
        assert_eq!(
            Heartbeat::decode(&frame(0x703, &[0x7F, 0])),
            Err(HeartbeatError::WrongLength { node: 3, len: 2 })
        );
        assert_eq!(
            Heartbeat::decode(&frame(0x703, &[0x85])),
            Err(HeartbeatError::UnknownState {
                node: 3,
                byte: 0x85
            })
        );
        assert_eq!(
            Heartbeat::decode(&frame(0x700, &[0x05])),
            Err(HeartbeatError::WrongId(0x700))
        );
    }

    #[test]
    fn consumer_entry_format() {
        let e = ConsumerEntry::from_u32(0x0003_00C8).unwrap().unwrap();
        assert_eq!((e.node, e.time_ms), (n(3), 200));
        assert_eq!(e.to_u32(), 0x0003_00C8);
        assert_eq!(ConsumerEntry::from_u32(0x0000_00C8), Ok(None));
        assert_eq!(ConsumerEntry::from_u32(0x0003_0000), Ok(None));
        assert_eq!(
            ConsumerEntry::from_u32(0x0080_0064),
            Err(HeartbeatError::InvalidNode(InvalidNodeId(128)))
        );
    }

    #[test]
    fn producer_schedule() {
        let mut p = HeartbeatProducer::new(n(3), 100, at(0));
        assert_eq!(p.next_deadline(), Some(at(100_000)));
        assert_eq!(p.poll(at(99_999), NmtState::PreOperational), None);
        let f = p.poll(at(100_000), NmtState::PreOperational).unwrap();
        assert_eq!(f.to_string(), "703#7F");
        assert_eq!(p.next_deadline(), Some(at(200_000)));
        assert_eq!(
            p.poll(at(250_000), NmtState::Operational)
                .unwrap()
                .to_string(),
            "703#05"
        );
        assert_eq!(p.next_deadline(), Some(at(300_000)));
        p.set_period(0, at(300_000));
        assert_eq!(p.next_deadline(), None);
        assert_eq!(p.poll(at(1_000_000), NmtState::Operational), None);
    }

    #[test]
    fn consumer_events() {
        let mut c = HeartbeatConsumer::new();
        c.add(ConsumerEntry {
            node: n(2),
            time_ms: 150,
        });
        // Not yet heard: no deadline, no timeout.
        assert_eq!(c.next_deadline(), None);
        assert!(c.poll(at(10_000_000)).is_empty());

        assert_eq!(
            c.on_frame(&frame(0x702, &[0x00]), at(0)),
            Ok(Some(HeartbeatEvent::BootUp(n(2))))
        );
        assert_eq!(
            c.on_frame(&frame(0x702, &[0x7F]), at(1_000)),
            Ok(Some(HeartbeatEvent::StateChanged {
                node: n(2),
                from: Some(NmtState::BootUp),
                to: NmtState::PreOperational
            }))
        );
        assert_eq!(c.next_deadline(), Some(at(151_000)));
        assert_eq!(c.on_frame(&frame(0x702, &[0x7F]), at(100_000)), Ok(None));
        assert!(c.poll(at(249_999)).is_empty());
        assert_eq!(
            c.poll(at(250_000)),
            vec![HeartbeatEvent::Timeout {
                node: n(2),
                last_state: Some(NmtState::PreOperational)
            }]
        );
        // Reported once.
        assert!(c.poll(at(900_000)).is_empty());
        assert_eq!(
            c.on_frame(&frame(0x702, &[0x05]), at(1_000_000)),
            Ok(Some(HeartbeatEvent::Resumed {
                node: n(2),
                state: NmtState::Operational
            }))
        );
        assert_eq!(c.state(n(2)), Some(NmtState::Operational));
        // Unmonitored node and other frames are ignored; malformed heartbeats are errors.
        assert_eq!(c.on_frame(&frame(0x703, &[0x05]), at(0)), Ok(None));
        assert_eq!(c.on_frame(&frame(0x182, &[0x05]), at(0)), Ok(None));
        assert!(c.on_frame(&frame(0x702, &[0x05, 0x00]), at(0)).is_err());
    }

    fn any_state() -> impl Strategy<Value = NmtState> {
        prop_oneof![
            Just(NmtState::BootUp),
            Just(NmtState::Stopped),
            Just(NmtState::Operational),
            Just(NmtState::PreOperational),
        ]
    }

    proptest! {
        #[test]
        fn encode_decode_identity(node in 1u8..=127, state in any_state()) {
            let hb = Heartbeat { node: n(node), state };
            prop_assert_eq!(Heartbeat::decode(&hb.encode()), Ok(hb));
        }

        #[test]
        fn entry_roundtrip(node in 1u8..=127, t in 1u16..) {
            let e = ConsumerEntry { node: n(node), time_ms: t };
            prop_assert_eq!(ConsumerEntry::from_u32(e.to_u32()), Ok(Some(e)));
        }

        #[test]
        fn decode_never_panics(id in 0u16..=0x7FF, data in proptest::collection::vec(any::<u8>(), 0..=8)) {
            let _ = Heartbeat::decode(&CanFrame::new(id, &data).unwrap());
        }
    }
}
