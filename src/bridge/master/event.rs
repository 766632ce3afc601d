//! What the master reports: typed events, faults and refusals — `Display` for people,
//! `Serialize` for machines (the control socket, `--json`). Nobody has to parse a sentence to
//! learn which node failed or which abort code a drive sent.

use crate::bus::BusErrorKind;
use crate::canopen::sdo::SdoError;
use crate::canopen::Monotonic;
use serde::Serialize;
use std::fmt;

/// An SDO transfer that failed, as a fact rather than a sentence.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct SdoFailure {
    /// Server node.
    pub node: u8,
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// What went wrong.
    pub kind: SdoFailureKind,
}

/// Why an SDO transfer failed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SdoFailureKind {
    /// The device refused: CiA 301 abort code and its text.
    Aborted {
        /// Abort code.
        code: u32,
        /// CiA 301 description.
        text: String,
    },
    /// No answer within the SDO timeout.
    Timeout,
    /// The reply broke the protocol.
    Protocol {
        /// What was wrong.
        text: String,
    },
    /// Could not start (busy channel, bad node id, oversize data).
    NotStarted {
        /// Why.
        text: String,
    },
}

impl SdoFailure {
    /// From the client's error; `index`/`sub` fill in for errors that carry none.
    pub fn from_error(e: &SdoError, node: u8, index: u16, sub: u8) -> Self {
        let (node, index, sub, kind) = match e {
            SdoError::Aborted {
                node,
                index,
                sub,
                code,
            } => (
                *node,
                *index,
                *sub,
                SdoFailureKind::Aborted {
                    code: u32::from(*code),
                    text: code.description().to_string(),
                },
            ),
            SdoError::Timeout { node, index, sub } => {
                (*node, *index, *sub, SdoFailureKind::Timeout)
            }
            SdoError::Protocol {
                node,
                index,
                sub,
                error,
            } => (
                *node,
                *index,
                *sub,
                SdoFailureKind::Protocol {
                    text: error.to_string(),
                },
            ),
            other => (
                node,
                index,
                sub,
                SdoFailureKind::NotStarted {
                    text: other.to_string(),
                },
            ),
        };
        Self {
            node,
            index,
            sub,
            kind,
        }
    }

    /// True when the device answered (an abort), as opposed to a broken exchange.
    pub fn is_device_answer(&self) -> bool {
        matches!(self.kind, SdoFailureKind::Aborted { .. })
    }
}

impl fmt::Display for SdoFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let obj = format!("0x{:04X}:{:02X}", self.index, self.sub);
        match &self.kind {
            SdoFailureKind::Aborted { code, text } => write!(
                f,
                "node {}: SDO access to {obj} aborted by the device: 0x{code:08X} ({text})",
                self.node
            ),
            SdoFailureKind::Timeout => write!(
                f,
                "node {}: no SDO response for {obj} within the timeout",
                self.node
            ),
            SdoFailureKind::Protocol { text } => {
                write!(f, "node {}: SDO protocol error on {obj}: {text}", self.node)
            }
            SdoFailureKind::NotStarted { text } => {
                write!(
                    f,
                    "node {}: SDO transfer of {obj} not started: {text}",
                    self.node
                )
            }
        }
    }
}

/// Why a node's configuration failed.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ConfigFailure {
    /// The transfer failed (after the retries a broken exchange gets).
    Sdo {
        /// The failure.
        failure: SdoFailure,
    },
    /// An identity or profile check read a value it does not accept.
    Check {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// What the object is.
        what: String,
        /// What was wrong with the value.
        reason: String,
    },
    /// The drive's EDS does not offer what the controller needs (found before the bus was
    /// opened, see `bridge::drive_profile`).
    Profile {
        /// The refusal, naming the EDS file, the joint, the object and the controller.
        reason: String,
    },
    /// A written object read back different.
    ReadBack {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// Bytes written.
        wrote: Vec<u8>,
        /// Bytes read back.
        got: Vec<u8>,
    },
}

impl fmt::Display for ConfigFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigFailure::Sdo { failure } => write!(f, "{failure}"),
            ConfigFailure::Profile { reason } => write!(f, "{reason}"),
            ConfigFailure::Check {
                index,
                sub,
                what,
                reason,
            } => write!(f, "0x{index:04X}:{sub:02X} ({what}): {reason}"),
            ConfigFailure::ReadBack {
                index,
                sub,
                wrote,
                got,
            } => write!(
                f,
                "read-back of 0x{index:04X}:{sub:02X} gave {got:02X?}, wrote {wrote:02X?}"
            ),
        }
    }
}

/// A fault: the master quick-stopped every drive and latched it until `ResetFault`.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Fault {
    /// Nodes that sent no boot-up within the boot timeout.
    BootTimeout {
        /// The silent nodes.
        missing: Vec<u8>,
        /// The timeout, ms.
        timeout_ms: u32,
    },
    /// Drives that did not reach Operation enabled in time.
    EnableTimeout {
        /// (node, last statusword) of each late drive.
        nodes: Vec<(u8, Option<u16>)>,
        /// The timeout, ms.
        timeout_ms: u32,
    },
    /// A node's configuration over SDO failed.
    Configuration {
        /// The node.
        node: u8,
        /// Why.
        failure: ConfigFailure,
    },
    /// A drive's heartbeat stopped.
    HeartbeatLost {
        /// The node.
        node: u8,
        /// The consumer timeout, ms.
        timeout_ms: u32,
        /// Other nodes found silent (heartbeat lost or TPDO1 at the limit) within the
        /// heartbeat timeout of this fault, ascending: a bus or an emulator that went away
        /// takes every node with it, and the report names them all.
        #[serde(skip_serializing_if = "Vec::is_empty")]
        also: Vec<u8>,
    },
    /// A drive sent an emergency.
    Emcy {
        /// The node.
        node: u8,
        /// Emergency error code (CiA 301 / 402).
        code: u16,
        /// Error register 0x1001.
        register: u8,
        /// The code's meaning.
        description: String,
    },
    /// A drive's TPDO1 stayed away for `missed_tpdo_limit` cycles.
    TpdoMissing {
        /// The node.
        node: u8,
        /// Consecutive cycles without it.
        consecutive: u32,
        /// The configured limit.
        limit: u32,
        /// Other nodes silent too: at the limit in the same cycle, or found silent (heartbeat
        /// lost, TPDO1 at the limit) within the heartbeat timeout of this fault; ascending.
        #[serde(skip_serializing_if = "Vec::is_empty")]
        also: Vec<u8>,
    },
    /// A drive left Operation enabled while the controller was running.
    LeftOperationEnabled {
        /// The node.
        node: u8,
        /// Its statusword.
        statusword: u16,
        /// Its error code 0x603F.
        error_code: u16,
    },
    /// The master's CAN controller went bus-off: nothing it sends reaches the drives.
    BusOff,
    /// The controller refused its inputs or outputs (non-finite numbers).
    Controller {
        /// What it said.
        reason: String,
    },
    /// A drive in Operation enabled in CSP reported that it limited what the bridge commanded
    /// (statusword bit 11, internal limit active: a position target clamped to its software
    /// limits 0x607D, the target's rate to 0x607F, the motor's torque cut at its max speed
    /// 0x6080). The bridge's own checks should have stopped first; the drive is the second line
    /// of defence, and an arm whose drive overrides its master no longer follows the path.
    DriveLimited {
        /// The node.
        node: u8,
        /// Its statusword.
        statusword: u16,
    },
    /// A check of the bridge's supervisor (`[safety]`, [`crate::bridge::supervisor`]) tripped:
    /// the arm no longer follows, left its range, overspeeds, its torque sensor disagrees with
    /// the motor side, or a held joint moved.
    Supervision {
        /// The joint's node.
        node: u8,
        /// Which check.
        check: crate::bridge::supervisor::Check,
        /// The value that passed the limit (rad, rad/s or N·m, signed).
        value: f64,
        /// The limit.
        limit: f64,
        /// How long it had been beyond, ms.
        for_ms: u64,
    },
}

impl Fault {
    /// The node the fault is about, if one.
    pub fn node(&self) -> Option<u8> {
        match self {
            Fault::Configuration { node, .. }
            | Fault::HeartbeatLost { node, .. }
            | Fault::Emcy { node, .. }
            | Fault::TpdoMissing { node, .. }
            | Fault::LeftOperationEnabled { node, .. }
            | Fault::DriveLimited { node, .. }
            | Fault::Supervision { node, .. } => Some(*node),
            Fault::BootTimeout { .. }
            | Fault::EnableTimeout { .. }
            | Fault::BusOff
            | Fault::Controller { .. } => None,
        }
    }
}

/// "; node(s) 2, 3 silent too" after a watchdog fault that found more than one node silent.
fn also_silent(f: &mut fmt::Formatter<'_>, also: &[u8]) -> fmt::Result {
    if also.is_empty() {
        return Ok(());
    }
    write!(
        f,
        "; node(s) {} silent too",
        list(also.iter().map(u8::to_string))
    )
}

fn list(nodes: impl Iterator<Item = String>) -> String {
    nodes.collect::<Vec<_>>().join(", ")
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Fault::BootTimeout {
                missing,
                timeout_ms,
            } => write!(
                f,
                "boot-up timeout after {timeout_ms} ms: no boot-up from node(s) {}",
                list(missing.iter().map(u8::to_string))
            ),
            Fault::EnableTimeout { nodes, timeout_ms } => write!(
                f,
                "drives not in Operation enabled within {} ms: node(s) {}",
                timeout_ms,
                list(nodes.iter().map(|(n, sw)| format!(
                    "{n} (statusword {})",
                    sw.map_or("none".into(), |s| format!("0x{s:04X}"))
                )))
            ),
            Fault::Configuration { node, failure } => {
                write!(f, "node {node}: configuration failed: {failure}")
            }
            Fault::HeartbeatLost {
                node,
                timeout_ms,
                also,
            } => {
                write!(
                    f,
                    "heartbeat of node {node} lost (no heartbeat for {timeout_ms} ms)"
                )?;
                also_silent(f, also)
            }
            Fault::Emcy {
                node,
                code,
                register,
                description,
            } => write!(
                f,
                "node {node}: EMCY 0x{code:04X} ({description}), error register 0x{register:02X}"
            ),
            Fault::TpdoMissing {
                node,
                consecutive,
                limit,
                also,
            } => {
                write!(
                    f,
                    "node {node}: TPDO1 missing for {consecutive} consecutive cycles (limit {limit})"
                )?;
                also_silent(f, also)
            }
            Fault::LeftOperationEnabled {
                node,
                statusword,
                error_code,
            } => write!(
                f,
                "node {node} left Operation enabled (statusword 0x{statusword:04X}, error code 0x{error_code:04X})"
            ),
            Fault::DriveLimited { node, statusword } => write!(
                f,
                "node {node}: the drive limited the commanded target (statusword \
                 0x{statusword:04X}, bit 11 internal limit active: software position limits \
                 0x607D, max profile velocity 0x607F or max motor speed 0x6080)"
            ),
            Fault::BusOff => write!(
                f,
                "the master's CAN controller is bus-off (too many transmit errors); the drives \
                 are quick-stopped once the bus returns"
            ),
            Fault::Controller { reason } => write!(f, "controller: {reason}"),
            Fault::Supervision {
                node,
                check,
                value,
                limit,
                for_ms,
            } => write!(
                f,
                "node {node}: {} {value:.4} {unit} beyond the limit of {limit:.4} {unit} for \
                 {for_ms} ms ({})",
                check.what(),
                check.keys(),
                unit = check.unit()
            ),
        }
    }
}

/// What happened, without the time and node (those are in [`Event`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EventKind {
    /// NMT reset communication broadcast; waiting for boot-ups.
    NmtReset,
    /// A node's boot-up.
    BootUp,
    /// Every node booted; configuring.
    AllBooted,
    /// A boot-up during configuration: the node's configuration restarts.
    BootUpDuringConfiguration,
    /// A boot-up in a phase that does not expect one.
    BootUpIgnored,
    /// A drive rebooted while running: it is reconfigured while the others hold.
    DriveRebooted,
    /// An identity/profile check passed.
    Checked {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// What the object is.
        what: String,
    },
    /// A node's SDO plan completed and was read back.
    Configured {
        /// SDO transfers in the plan.
        transfers: usize,
    },
    /// A broken SDO exchange is retried.
    SdoRetry {
        /// The failure.
        failure: SdoFailure,
        /// Attempt number.
        attempt: u32,
        /// Attempts allowed.
        of: u32,
    },
    /// NMT start; SYNC running; enabling the drives.
    Started {
        /// SYNC period, µs.
        sync_period_us: u32,
    },
    /// NMT start of one recovered node.
    NodeStarted,
    /// Every drive in Operation enabled; the controller is in charge.
    Running,
    /// A drive's CiA 402 state changed.
    DriveState {
        /// Statusword.
        statusword: u16,
        /// Decoded state (None: an undefined bit pattern).
        state: Option<String>,
        /// Mode of operation display.
        mode: i8,
        /// Error code 0x603F.
        error_code: u16,
    },
    /// A node's heartbeat came back.
    HeartbeatResumed {
        /// NMT state it reports.
        state: String,
    },
    /// A node's NMT state changed.
    NmtState {
        /// Before.
        from: String,
        /// After.
        to: String,
    },
    /// A TPDO1 was missing at the cycle deadline (the first of a run of misses).
    TpdoMissing {
        /// Cycle number.
        cycle: u64,
        /// Time after SYNC at which the cycle was computed without it, µs.
        after_sync_us: u64,
    },
    /// The master latched a fault and quick-stops every drive.
    Fault {
        /// The fault.
        fault: Fault,
    },
    /// Another node found silent within the heartbeat timeout of a latched watchdog fault
    /// (heartbeat lost, TPDO1 missing): added to the fault, which is shown as it now reads.
    SilentToo {
        /// The latched fault, with this node in its `also` list.
        fault: Fault,
    },
    /// A supervision trip that only observing masters (`urcan tune`'s candidates, `urcan sim
    /// --observe-supervision`) log instead of faulting; the first of a run.
    SupervisionObserved {
        /// The fault it would have been.
        fault: Fault,
    },
    /// An operator reset the fault; booting again.
    FaultReset {
        /// The fault that was latched.
        was: Fault,
    },
    /// A command was accepted.
    Command {
        /// Its name.
        command: String,
    },
    /// A stop began: hold, quick stop, disable.
    StopRequested,
    /// Drives disabled (Switch on disabled), SYNC still running.
    Disabled,
    /// Drives disabled and pre-operational; their heartbeat consumers are being released.
    Releasing,
    /// A node did not confirm the heartbeat-consumer release.
    ReleaseFailed {
        /// Why.
        failure: SdoFailure,
    },
    /// Nodes that never answered the release.
    ReleaseTimeout {
        /// The nodes.
        nodes: Vec<u8>,
    },
    /// Stopped: drives disabled and pre-operational.
    Stopped,
    /// An emergency that does not fault (reset, or after the stop).
    Emcy {
        /// Code (0 = error reset).
        code: u16,
        /// Error register.
        register: u8,
        /// Meaning.
        description: String,
    },
    /// A frame that could not be decoded or did not belong here.
    ProtocolError {
        /// The frame, candump style.
        frame: String,
        /// What was wrong.
        reason: String,
    },
    /// A frame from a node that is not configured.
    UnknownNode {
        /// The frame, candump style.
        frame: String,
    },
    /// A drive lacks an object the run can do without: what the run rests on instead (one per
    /// object and drive, at start).
    DriveNote {
        /// The note.
        text: String,
    },
    /// The motion layer could not do what it was asked (planning, estimation).
    Motion {
        /// What it said.
        reason: String,
    },
    /// A condition the bus reported (a SocketCAN error frame, a receive overflow, a foreign
    /// frame) or a frame the transmit queue had no room for; see `Master::bus_condition`.
    Bus {
        /// What it was.
        condition: BusCondition,
        /// As the bus layer described it.
        text: String,
        /// Conditions of the same kind not reported since the last report (at most one
        /// report per kind per second; every one is counted in `Stats`).
        repeats: u64,
    },
}

/// The kinds of bus condition the master tells apart (`linux/can/error.h` classes, the
/// transmit queue, frames the CANopen core cannot represent). Each has its policy in
/// `Master::bus_condition`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BusCondition {
    /// An error counter reached the warning level (96).
    ErrorWarning,
    /// An error counter reached error-passive (128).
    ErrorPassive,
    /// The controller is back to error-active.
    ErrorActive,
    /// The controller went bus-off.
    BusOff,
    /// The controller was restarted after bus-off.
    Restarted,
    /// Frames were lost on reception (controller or socket queue).
    RxOverflow,
    /// The controller's transmit buffer overflowed.
    TxOverflow,
    /// The transmit queue was full: a frame of the master's was not sent.
    TxQueueFull,
    /// Arbitration lost (another node sent at the same time with a lower id).
    LostArbitration,
    /// Nobody acknowledged a transmitted frame.
    NoAck,
    /// A protocol violation (bit, stuff, form, CRC error).
    ProtocolViolation,
    /// The controller gave up transmitting a frame.
    TxTimeout,
    /// The transceiver reported a wiring problem.
    Transceiver,
    /// Any other bus error, error counters, unknown error classes.
    BusError,
    /// A frame the CANopen core cannot represent (extended id, remote, CAN FD).
    ForeignFrame,
}

impl BusCondition {
    /// Every condition, in declaration order (index = `self as usize`).
    pub const ALL: [BusCondition; 15] = [
        BusCondition::ErrorWarning,
        BusCondition::ErrorPassive,
        BusCondition::ErrorActive,
        BusCondition::BusOff,
        BusCondition::Restarted,
        BusCondition::RxOverflow,
        BusCondition::TxOverflow,
        BusCondition::TxQueueFull,
        BusCondition::LostArbitration,
        BusCondition::NoAck,
        BusCondition::ProtocolViolation,
        BusCondition::TxTimeout,
        BusCondition::Transceiver,
        BusCondition::BusError,
        BusCondition::ForeignFrame,
    ];

    /// The conditions one bus report stands for (a controller-status report may carry a
    /// warning, a passive level and an overflow at once).
    pub fn of(kind: &BusErrorKind) -> Vec<BusCondition> {
        use crate::bus::ControllerStatus as C;
        match kind {
            BusErrorKind::TxTimeout => vec![BusCondition::TxTimeout],
            BusErrorKind::LostArbitration { .. } => vec![BusCondition::LostArbitration],
            BusErrorKind::Controller(st) => {
                let mut v = Vec::new();
                for (bit, c) in [
                    (C::RX_OVERFLOW, BusCondition::RxOverflow),
                    (C::TX_OVERFLOW, BusCondition::TxOverflow),
                    (C::RX_WARNING | C::TX_WARNING, BusCondition::ErrorWarning),
                    (C::RX_PASSIVE | C::TX_PASSIVE, BusCondition::ErrorPassive),
                    (C::ACTIVE, BusCondition::ErrorActive),
                ] {
                    if st.0 & bit != 0 {
                        v.push(c);
                    }
                }
                if v.is_empty() {
                    v.push(BusCondition::BusError);
                }
                v
            }
            BusErrorKind::Protocol(_) => vec![BusCondition::ProtocolViolation],
            BusErrorKind::Transceiver { .. } => vec![BusCondition::Transceiver],
            BusErrorKind::NoAck => vec![BusCondition::NoAck],
            BusErrorKind::BusOff => vec![BusCondition::BusOff],
            BusErrorKind::Restarted => vec![BusCondition::Restarted],
            BusErrorKind::RxOverflow { .. } => vec![BusCondition::RxOverflow],
            BusErrorKind::Unsupported { .. } => vec![BusCondition::ForeignFrame],
            _ => vec![BusCondition::BusError],
        }
    }

    /// True for the conditions that mean frames were or may be lost.
    pub fn is_error(self) -> bool {
        matches!(
            self,
            BusCondition::ErrorPassive
                | BusCondition::BusOff
                | BusCondition::RxOverflow
                | BusCondition::TxOverflow
                | BusCondition::TxQueueFull
                | BusCondition::NoAck
                | BusCondition::TxTimeout
                | BusCondition::Transceiver
        )
    }
}

impl EventKind {
    /// True for faults and protocol errors (logged as errors).
    pub fn is_error(&self) -> bool {
        matches!(
            self,
            EventKind::Fault { .. }
                | EventKind::SilentToo { .. }
                | EventKind::DriveRebooted
                | EventKind::SdoRetry { .. }
                | EventKind::ReleaseFailed { .. }
                | EventKind::ReleaseTimeout { .. }
                | EventKind::ProtocolError { .. }
                | EventKind::UnknownNode { .. }
                | EventKind::Motion { .. }
        ) || matches!(self, EventKind::Emcy { code, .. } if *code != 0)
            || matches!(self, EventKind::Bus { condition, .. } if condition.is_error())
    }
}

impl fmt::Display for EventKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EventKind::NmtReset => write!(
                f,
                "NMT reset communication (all nodes); waiting for boot-ups"
            ),
            EventKind::BootUp => write!(f, "boot-up received"),
            EventKind::AllBooted => write!(f, "all nodes booted; configuring over SDO"),
            EventKind::BootUpDuringConfiguration => write!(
                f,
                "boot-up again during configuration: restarting its configuration"
            ),
            EventKind::BootUpIgnored => write!(f, "boot-up received (ignored in this phase)"),
            EventKind::DriveRebooted => write!(
                f,
                "drive rebooted mid-run: reconfiguring it while the others hold"
            ),
            EventKind::Checked { index, sub, what } => {
                write!(f, "0x{index:04X}:{sub:02X} {what} ok")
            }
            EventKind::Configured { transfers } => {
                write!(f, "configured and verified ({transfers} SDO transfers)")
            }
            EventKind::SdoRetry {
                failure,
                attempt,
                of,
            } => write!(f, "{failure}; retrying ({attempt} of {of})"),
            EventKind::Started { sync_period_us } => write!(
                f,
                "NMT start (all nodes); SYNC every {sync_period_us} us; enabling drives (CiA 402)"
            ),
            EventKind::NodeStarted => write!(f, "NMT start; enabling"),
            EventKind::Running => write!(f, "all drives in Operation enabled; controller running"),
            EventKind::DriveState {
                statusword,
                state,
                mode,
                error_code,
            } => write!(
                f,
                "statusword 0x{statusword:04X} ({}), mode {mode}, error code 0x{error_code:04X}",
                state.as_deref().unwrap_or("undefined")
            ),
            EventKind::HeartbeatResumed { state } => write!(f, "heartbeat resumed ({state})"),
            EventKind::NmtState { from, to } => write!(f, "NMT state {from} -> {to}"),
            EventKind::TpdoMissing {
                cycle,
                after_sync_us,
            } => write!(
                f,
                "TPDO1 missing at cycle {cycle} ({after_sync_us} µs after SYNC)"
            ),
            EventKind::Fault { fault } => write!(f, "FAULT: {fault}; quick stop of all drives"),
            EventKind::SilentToo { fault } => write!(f, "silent too; the fault now reads: {fault}"),
            EventKind::SupervisionObserved { fault } => {
                write!(f, "supervision observed, not acted on: {fault}")
            }
            EventKind::FaultReset { was } => write!(f, "fault reset by operator (was: {was})"),
            EventKind::Command { command } => write!(f, "command: {command}"),
            EventKind::StopRequested => {
                write!(f, "stop requested: holding, then quick stop and disable")
            }
            EventKind::Disabled => write!(f, "drives disabled (Switch on disabled); SYNC running"),
            EventKind::Releasing => write!(
                f,
                "drives disabled, NMT pre-operational; releasing their heartbeat consumers"
            ),
            EventKind::ReleaseFailed { failure } => {
                write!(f, "heartbeat consumer not released: {failure}")
            }
            EventKind::ReleaseTimeout { nodes } => write!(
                f,
                "no confirmation of the heartbeat-consumer release from node(s) {}",
                list(nodes.iter().map(u8::to_string))
            ),
            EventKind::Stopped => write!(f, "drives disabled, NMT pre-operational; stopped"),
            EventKind::Emcy { code: 0, .. } => write!(f, "EMCY error reset (0x0000)"),
            EventKind::Emcy {
                code,
                register,
                description,
            } => write!(
                f,
                "EMCY 0x{code:04X} ({description}), error register 0x{register:02X}"
            ),
            EventKind::ProtocolError { frame, reason } => write!(f, "frame {frame}: {reason}"),
            EventKind::UnknownNode { frame } => {
                write!(f, "frame {frame} from a node not in the configuration")
            }
            EventKind::Motion { reason } => write!(f, "motion: {reason}"),
            EventKind::DriveNote { text } => write!(f, "{text}"),
            EventKind::Bus {
                text, repeats: 0, ..
            } => write!(f, "bus: {text}"),
            EventKind::Bus { text, repeats, .. } => {
                write!(f, "bus: {text} ({repeats} more since the last report)")
            }
        }
    }
}

/// Something the master did or saw.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Event {
    /// Bus time, µs.
    pub at: Monotonic,
    /// Node concerned, if any.
    pub node: Option<u8>,
    /// What happened.
    #[serde(flatten)]
    pub kind: EventKind,
}

impl Event {
    /// True for faults and protocol errors.
    pub fn is_error(&self) -> bool {
        self.kind.is_error()
    }
}

impl fmt::Display for Event {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(n) = self.node {
            write!(f, "node {n}: ")?;
        }
        write!(f, "{}", self.kind)
    }
}

/// Why a command was not accepted.
#[derive(Debug, Clone, PartialEq, Serialize, thiserror::Error)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Refusal {
    /// The command makes no sense in the current phase.
    #[error("{command} refused: the master is {phase} (allowed when {allowed})")]
    Phase {
        /// The command.
        command: String,
        /// The phase it arrived in.
        phase: String,
        /// Phases that accept it.
        allowed: String,
    },
    /// The motion layer refused it (an unreachable target, a jog over a limit).
    #[error("{command} refused: {reason}")]
    Motion {
        /// The command.
        command: String,
        /// Why.
        reason: String,
    },
}
