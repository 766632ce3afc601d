//! NMT: module control commands (master → slaves, COB-ID 0x000) and the slave state machine
//! (CiA 301 §7.3.2).
//!
//! The command frame is two bytes: command specifier, then node id (0 addresses every node).
//! The slave state machine is what the emulated drives run and what the master models to know
//! which services a node will answer in each state (a stopped node does not answer SDO, so an SDO
//! timeout there is expected, not a broken link).

use super::cob::{self, InvalidNodeId, NodeId};
use super::frame::CanFrame;

/// NMT command specifiers (CiA 301 table 43).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NmtCommandKind {
    /// 0x01: go to Operational.
    Start,
    /// 0x02: go to Stopped.
    Stop,
    /// 0x80: go to Pre-operational.
    EnterPreOperational,
    /// 0x81: reset application (and then communication).
    ResetNode,
    /// 0x82: reset communication parameters only.
    ResetCommunication,
}

impl NmtCommandKind {
    /// The command specifier byte.
    pub fn cs(self) -> u8 {
        match self {
            NmtCommandKind::Start => 0x01,
            NmtCommandKind::Stop => 0x02,
            NmtCommandKind::EnterPreOperational => 0x80,
            NmtCommandKind::ResetNode => 0x81,
            NmtCommandKind::ResetCommunication => 0x82,
        }
    }

    /// Parses a command specifier; anything else is reserved.
    pub fn from_cs(cs: u8) -> Option<Self> {
        Some(match cs {
            0x01 => NmtCommandKind::Start,
            0x02 => NmtCommandKind::Stop,
            0x80 => NmtCommandKind::EnterPreOperational,
            0x81 => NmtCommandKind::ResetNode,
            0x82 => NmtCommandKind::ResetCommunication,
            _ => return None,
        })
    }
}

/// A module-control command: what to do and to whom (`None` = all nodes, node byte 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct NmtCommand {
    /// The command.
    pub kind: NmtCommandKind,
    /// Addressed node, or `None` for the broadcast (node byte 0).
    pub target: Option<NodeId>,
}

/// Why an NMT frame could not be decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum NmtError {
    /// Not COB-ID 0x000.
    #[error("NMT command must use COB-ID 0x000, got 0x{0:03X}")]
    WrongId(u16),
    /// The command is exactly two bytes.
    #[error("NMT command must have 2 data bytes, got {0}")]
    WrongLength(usize),
    /// A command specifier CiA 301 does not define.
    #[error("NMT command specifier 0x{0:02X} is reserved")]
    ReservedCommand(u8),
    /// Node byte above 127.
    #[error("NMT command addresses an invalid node: {0}")]
    InvalidNode(#[from] InvalidNodeId),
}

impl NmtCommand {
    /// A command to one node.
    pub fn to_node(kind: NmtCommandKind, node: NodeId) -> Self {
        Self {
            kind,
            target: Some(node),
        }
    }

    /// A command to every node (node byte 0).
    pub fn broadcast(kind: NmtCommandKind) -> Self {
        Self { kind, target: None }
    }

    /// Whether the command concerns `node`.
    pub fn addresses(&self, node: NodeId) -> bool {
        self.target.is_none_or(|t| t == node)
    }

    /// `000#<cs><node>`.
    pub fn encode(&self) -> CanFrame {
        let node = self.target.map_or(0, NodeId::get);
        CanFrame::new_unchecked(cob::NMT, &[self.kind.cs(), node])
    }

    /// Decodes a module-control frame.
    pub fn decode(frame: &CanFrame) -> Result<Self, NmtError> {
        if frame.id() != cob::NMT {
            return Err(NmtError::WrongId(frame.id()));
        }
        let [cs, node] = frame.data() else {
            return Err(NmtError::WrongLength(frame.len()));
        };
        let kind = NmtCommandKind::from_cs(*cs).ok_or(NmtError::ReservedCommand(*cs))?;
        let target = match node {
            0 => None,
            n => Some(NodeId::new(*n)?),
        };
        Ok(Self { kind, target })
    }
}

/// NMT slave states, with the byte each reports in its heartbeat (CiA 301 table 45).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NmtState {
    /// Initialisation; seen on the bus only as the boot-up message (heartbeat byte 0x00).
    BootUp,
    /// 0x04.
    Stopped,
    /// 0x05.
    Operational,
    /// 0x7F.
    PreOperational,
}

impl NmtState {
    /// Heartbeat state byte (bit 7, the node-guarding toggle, is always 0 in a heartbeat).
    pub fn heartbeat_byte(self) -> u8 {
        match self {
            NmtState::BootUp => 0x00,
            NmtState::Stopped => 0x04,
            NmtState::Operational => 0x05,
            NmtState::PreOperational => 0x7F,
        }
    }

    /// Parses a heartbeat state byte; other values are reserved.
    pub fn from_heartbeat_byte(b: u8) -> Option<Self> {
        Some(match b {
            0x00 => NmtState::BootUp,
            0x04 => NmtState::Stopped,
            0x05 => NmtState::Operational,
            0x7F => NmtState::PreOperational,
            _ => return None,
        })
    }

    /// Which communication services a node offers in this state (CiA 301 table 44).
    pub fn allows(self, service: Service) -> bool {
        use NmtState as S;
        match service {
            Service::Pdo => self == S::Operational,
            Service::Sdo | Service::Sync | Service::Time | Service::Emcy => {
                matches!(self, S::PreOperational | S::Operational)
            }
            Service::BootUp => self == S::BootUp,
            Service::Nmt | Service::ErrorControl => {
                matches!(self, S::PreOperational | S::Operational | S::Stopped)
            }
        }
    }
}

/// Communication services, for [`NmtState::allows`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Service {
    /// Process data objects.
    Pdo,
    /// Service data objects.
    Sdo,
    /// SYNC consumption/production.
    Sync,
    /// TIME stamp.
    Time,
    /// Emergency messages.
    Emcy,
    /// The boot-up message.
    BootUp,
    /// Module control (NMT commands).
    Nmt,
    /// Heartbeat / node guarding.
    ErrorControl,
}

/// What the application must do after an NMT transition, beyond changing state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ResetScope {
    /// Reset the manufacturer- and profile-specific areas (0x2000–0x9FFF) and then the
    /// communication area: NMT reset node.
    Application,
    /// Reset the communication area (0x1000–0x1FFF) to its power-on values.
    Communication,
}

/// The effect of feeding a command (or power-on) to the slave.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NmtTransition {
    /// State before.
    pub from: NmtState,
    /// State after.
    pub to: NmtState,
    /// Set when the node went through initialisation: reset these objects.
    pub reset: Option<ResetScope>,
    /// The boot-up frame to send (`700+n#00`), set whenever initialisation completed.
    pub boot_up: Option<CanFrame>,
}

/// The NMT slave state machine of one node.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NmtSlave {
    node: NodeId,
    state: NmtState,
}

impl NmtSlave {
    /// A node that has just been powered on: in initialisation until [`NmtSlave::boot`].
    pub fn new(node: NodeId) -> Self {
        Self {
            node,
            state: NmtState::BootUp,
        }
    }

    /// The node id.
    pub fn node(&self) -> NodeId {
        self.node
    }

    /// Current state.
    pub fn state(&self) -> NmtState {
        self.state
    }

    /// Finishes initialisation: enters Pre-operational and returns the boot-up frame. Calling it
    /// again outside initialisation is a no-op that returns `None`, because CiA 301 sends
    /// boot-up only on leaving initialisation.
    pub fn boot(&mut self) -> Option<CanFrame> {
        if self.state != NmtState::BootUp {
            return None;
        }
        self.state = NmtState::PreOperational;
        Some(boot_up_frame(self.node))
    }

    /// Applies a command (already known to address this node or to be broadcast).
    /// Resets pass through initialisation and end in Pre-operational with a fresh boot-up frame.
    pub fn apply(&mut self, kind: NmtCommandKind) -> NmtTransition {
        let from = self.state;
        let (to, reset) = match kind {
            NmtCommandKind::Start => (NmtState::Operational, None),
            NmtCommandKind::Stop => (NmtState::Stopped, None),
            NmtCommandKind::EnterPreOperational => (NmtState::PreOperational, None),
            NmtCommandKind::ResetNode => (NmtState::PreOperational, Some(ResetScope::Application)),
            NmtCommandKind::ResetCommunication => {
                (NmtState::PreOperational, Some(ResetScope::Communication))
            }
        };
        // Still initialising: only a reset restarts initialisation; other commands are not
        // received (the NMT service is not yet up).
        if from == NmtState::BootUp && reset.is_none() {
            return NmtTransition {
                from,
                to: from,
                reset: None,
                boot_up: None,
            };
        }
        self.state = to;
        NmtTransition {
            from,
            to,
            reset,
            boot_up: reset.map(|_| boot_up_frame(self.node)),
        }
    }

    /// Feeds any frame; returns the transition if it was an NMT command for this node.
    /// Malformed NMT frames are reported as errors and leave the state unchanged.
    pub fn on_frame(&mut self, frame: &CanFrame) -> Result<Option<NmtTransition>, NmtError> {
        if frame.id() != cob::NMT {
            return Ok(None);
        }
        let cmd = NmtCommand::decode(frame)?;
        if !cmd.addresses(self.node) {
            return Ok(None);
        }
        Ok(Some(self.apply(cmd.kind)))
    }
}

/// The boot-up message: `700+n#00`.
pub fn boot_up_frame(node: NodeId) -> CanFrame {
    CanFrame::new_unchecked(cob::heartbeat_id(node), &[0x00])
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn n(v: u8) -> NodeId {
        NodeId::new(v).unwrap()
    }

    #[test]
    fn command_bytes_by_hand() {
        let f = NmtCommand::to_node(NmtCommandKind::Start, n(5)).encode();
        assert_eq!(f.to_string(), "000#0105");
        let f = NmtCommand::broadcast(NmtCommandKind::ResetNode).encode();
        assert_eq!(f.to_string(), "000#8100");
        let f = NmtCommand::to_node(NmtCommandKind::Stop, n(127)).encode();
        assert_eq!(f.to_string(), "000#027F");
        let f = NmtCommand::to_node(NmtCommandKind::EnterPreOperational, n(1)).encode();
        assert_eq!(f.to_string(), "000#8001");
        let f = NmtCommand::to_node(NmtCommandKind::ResetCommunication, n(6)).encode();
        assert_eq!(f.to_string(), "000#8206");
    }

    #[test]
    fn decode_by_hand() {
        let f = CanFrame::new(0, &[0x01, 0x05]).unwrap();
        assert_eq!(
            NmtCommand::decode(&f),
            Ok(NmtCommand::to_node(NmtCommandKind::Start, n(5)))
        );
        let f = CanFrame::new(0, &[0x82, 0x00]).unwrap();
        assert_eq!(
            NmtCommand::decode(&f),
            Ok(NmtCommand::broadcast(NmtCommandKind::ResetCommunication))
        );
    }

    #[test]
    fn malformed_commands() {
        let f = CanFrame::new(0, &[0x01]).unwrap();
        assert_eq!(NmtCommand::decode(&f), Err(NmtError::WrongLength(1)));
        let f = CanFrame::new(0, &[0x01, 0x05, 0x00]).unwrap();
        assert_eq!(NmtCommand::decode(&f), Err(NmtError::WrongLength(3)));
        let f = CanFrame::new(0, &[0x03, 0x05]).unwrap();
        assert_eq!(NmtCommand::decode(&f), Err(NmtError::ReservedCommand(0x03)));
        let f = CanFrame::new(0, &[0x01, 0x80]).unwrap();
        assert_eq!(
            NmtCommand::decode(&f),
            Err(NmtError::InvalidNode(InvalidNodeId(128)))
        );
        let f = CanFrame::new(0x001, &[0x01, 0x05]).unwrap();
        assert_eq!(NmtCommand::decode(&f), Err(NmtError::WrongId(1)));
    }

    #[test]
    fn state_bytes() {
        assert_eq!(NmtState::BootUp.heartbeat_byte(), 0x00);
        assert_eq!(NmtState::Stopped.heartbeat_byte(), 0x04);
        assert_eq!(NmtState::Operational.heartbeat_byte(), 0x05);
        assert_eq!(NmtState::PreOperational.heartbeat_byte(), 0x7F);
        assert_eq!(
            NmtState::from_heartbeat_byte(0x7F),
            Some(NmtState::PreOperational)
        );
        assert_eq!(NmtState::from_heartbeat_byte(0x01), None);
        assert_eq!(NmtState::from_heartbeat_byte(0x85), None);
    }

    #[test]
    fn slave_lifecycle() {
        let mut s = NmtSlave::new(n(1));
        assert_eq!(s.state(), NmtState::BootUp);
        // Commands other than resets are ignored while initialising.
        assert_eq!(s.apply(NmtCommandKind::Start).to, NmtState::BootUp);
        assert_eq!(s.boot().unwrap().to_string(), "701#00");
        assert_eq!(s.boot(), None);
        assert_eq!(s.state(), NmtState::PreOperational);

        let start = CanFrame::new(0, &[0x01, 0x01]).unwrap();
        let t = s.on_frame(&start).unwrap().unwrap();
        assert_eq!(
            (t.from, t.to, t.reset, t.boot_up),
            (NmtState::PreOperational, NmtState::Operational, None, None)
        );

        // Addressed to another node: ignored.
        let stop2 = CanFrame::new(0, &[0x02, 0x02]).unwrap();
        assert_eq!(s.on_frame(&stop2), Ok(None));
        assert_eq!(s.state(), NmtState::Operational);

        let stop_all = CanFrame::new(0, &[0x02, 0x00]).unwrap();
        s.on_frame(&stop_all).unwrap();
        assert_eq!(s.state(), NmtState::Stopped);

        let t = s.apply(NmtCommandKind::ResetCommunication);
        assert_eq!(t.to, NmtState::PreOperational);
        assert_eq!(t.reset, Some(ResetScope::Communication));
        assert_eq!(t.boot_up.unwrap().to_string(), "701#00");

        let t = s.apply(NmtCommandKind::ResetNode);
        assert_eq!(t.reset, Some(ResetScope::Application));
        assert_eq!(t.boot_up.unwrap().to_string(), "701#00");

        // Malformed NMT frame: error, state unchanged.
        let bad = CanFrame::new(0, &[0x77, 0x01]).unwrap();
        assert!(s.on_frame(&bad).is_err());
        assert_eq!(s.state(), NmtState::PreOperational);
        // Non-NMT frames are not NMT's business.
        assert_eq!(s.on_frame(&CanFrame::new(0x80, &[]).unwrap()), Ok(None));
    }

    #[test]
    fn services_per_state() {
        use NmtState::*;
        assert!(Operational.allows(Service::Pdo));
        assert!(!PreOperational.allows(Service::Pdo));
        assert!(!Stopped.allows(Service::Pdo));
        assert!(!Stopped.allows(Service::Sdo));
        assert!(PreOperational.allows(Service::Sdo));
        assert!(Operational.allows(Service::Sdo));
        assert!(Stopped.allows(Service::ErrorControl));
        assert!(Stopped.allows(Service::Nmt));
        assert!(!Stopped.allows(Service::Emcy));
        assert!(!Stopped.allows(Service::Sync));
        assert!(BootUp.allows(Service::BootUp));
        assert!(!Operational.allows(Service::BootUp));
    }

    fn any_kind() -> impl Strategy<Value = NmtCommandKind> {
        prop_oneof![
            Just(NmtCommandKind::Start),
            Just(NmtCommandKind::Stop),
            Just(NmtCommandKind::EnterPreOperational),
            Just(NmtCommandKind::ResetNode),
            Just(NmtCommandKind::ResetCommunication),
        ]
    }

    proptest! {
        #[test]
        fn encode_decode_identity(kind in any_kind(), node in 0u8..=127) {
            let cmd = NmtCommand { kind, target: NodeId::new(node).ok() };
            prop_assert_eq!(NmtCommand::decode(&cmd.encode()), Ok(cmd));
        }

        #[test]
        fn decode_never_panics(data in proptest::collection::vec(any::<u8>(), 0..=8)) {
            let f = CanFrame::new(0, &data).unwrap();
            let _ = NmtCommand::decode(&f);
        }
    }
}
