//! SDO (service data object, CiA 301 §7.2.4): confirmed read/write of a node's object
//! dictionary, one client ↔ one server per channel.
//!
//! Sans-IO like the rest of [`crate::canopen`]: [`SdoClient`] and [`SdoServer`] are state
//! machines fed frames and a monotonic time ([`Micros`](crate::canopen::Micros)); they return frames to send, results
//! or events, and the next deadline. The caller owns sockets and clocks.
//!
//! - [`codec`]: byte-exact encode/decode of every SDO frame, CRC-16 for block transfer.
//! - [`server`]: the drive side; reaches the object dictionary through [`ObjectAccess`].
//! - [`client`]: the master side; one transfer at a time per server node.
//! - [`abort`]: the CiA 301 abort codes.
//!
//! Errors keep a device's answer ([`SdoError::Aborted`], an abort code) apart from a broken
//! link ([`SdoError::Timeout`]) and from a peer speaking bad protocol
//! ([`SdoError::Protocol`]), because the remedies differ: fix the request, check the wiring,
//! or report the peer's bug.

pub mod abort;
pub mod client;
pub mod codec;
pub mod server;

#[cfg(test)]
mod tests;

pub use abort::AbortCode;
pub use client::{ClientConfig, ClientStep, Completion, Outcome, SdoClient};
pub use codec::{
    crc16, BlockSegment, CodecError, InitiateData, Mux, Request, Response, SegmentData,
};
pub use server::{ObjectAccess, SdoServer, ServerConfig, ServerEvent, ServerStep};

/// Something the peer did wrong on the wire, in terms a person can act on.
///
/// Shared by client and server: both detect the same classes of error. Each maps to the
/// abort code CiA 301 prescribes ([`ProtocolError::abort_code`]), which is what goes back on
/// the bus.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProtocolError {
    /// The frame could not be decoded at all (wrong DLC, reserved command specifier, …).
    #[error(transparent)]
    Codec(#[from] CodecError),
    /// A well-formed frame that does not fit the transfer state (e.g. a download segment
    /// while an upload runs, or any segment while idle).
    #[error("unexpected SDO command 0x{command:02X} (expected {expected})")]
    Unexpected {
        /// Byte 0 of the offending frame.
        command: u8,
        /// What the state machine was waiting for.
        expected: &'static str,
    },
    /// The response names another object than the request (another client on the channel?).
    #[error("response is for {got}, request was for {expected}")]
    WrongMux {
        /// Object of the request.
        expected: Mux,
        /// Object named in the response.
        got: Mux,
    },
    /// Toggle bit did not alternate.
    #[error("toggle bit not alternated (expected t={expected})")]
    Toggle {
        /// Toggle value expected.
        expected: u8,
    },
    /// The indicated size and the bytes actually transferred differ.
    #[error("size indicated as {indicated} bytes but {received} bytes transferred")]
    SizeMismatch {
        /// Size announced in the initiate frame.
        indicated: u32,
        /// Bytes received (so far, if more than indicated).
        received: usize,
    },
    /// More data than this side is configured to buffer.
    #[error("transfer of {size} bytes exceeds the limit of {limit} bytes")]
    TooLarge {
        /// Size announced or reached.
        size: u64,
        /// Configured limit.
        limit: usize,
    },
    /// Block-transfer CRC mismatch.
    #[error(
        "block transfer CRC mismatch: peer sent 0x{received:04X}, data gives 0x{computed:04X}"
    )]
    Crc {
        /// CRC in the end frame.
        received: u16,
        /// CRC of the data received.
        computed: u16,
    },
    /// A block-transfer sequence number out of order where it cannot be recovered.
    #[error("block sequence number {got} where {expected} was expected")]
    Sequence {
        /// Expected sequence number.
        expected: u8,
        /// Received sequence number.
        got: u8,
    },
}

impl ProtocolError {
    /// The abort code CiA 301 prescribes for this error, sent to the peer.
    pub fn abort_code(&self) -> AbortCode {
        match self {
            ProtocolError::Codec(e) => e.abort_code(),
            ProtocolError::Unexpected { .. } => AbortCode::InvalidCommandSpecifier,
            // No specific code exists for a response to the wrong object; "general error"
            // tells the server to drop whatever it thinks is going on.
            ProtocolError::WrongMux { .. } => AbortCode::GeneralError,
            ProtocolError::Toggle { .. } => AbortCode::ToggleBitNotAlternated,
            ProtocolError::SizeMismatch { .. } => AbortCode::LengthMismatch,
            ProtocolError::TooLarge { .. } => AbortCode::OutOfMemory,
            ProtocolError::Crc { .. } => AbortCode::CrcError,
            ProtocolError::Sequence { .. } => AbortCode::InvalidSequenceNumber,
        }
    }
}

/// Why a client transfer failed. Every message names the node and the object.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SdoError {
    /// The device answered with an abort: the request was understood and refused.
    #[error("node {node}: SDO access to 0x{index:04X}:{sub:02X} aborted by the device: {code}")]
    Aborted {
        /// Server node id.
        node: u8,
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// The device's reason.
        code: AbortCode,
    },
    /// No (complete) answer in time: a link, power or node-id problem, not a refusal.
    #[error("node {node}: no SDO response for 0x{index:04X}:{sub:02X} within the timeout")]
    Timeout {
        /// Server node id.
        node: u8,
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
    },
    /// The device's reply broke the protocol; the client sent an abort.
    #[error("node {node}: SDO protocol error on 0x{index:04X}:{sub:02X}: {error}")]
    Protocol {
        /// Server node id.
        node: u8,
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// What was wrong.
        error: ProtocolError,
    },
    /// A transfer to this node is already running (one at a time per server).
    #[error("node {node}: SDO transfer of 0x{index:04X}:{sub:02X} still running")]
    Busy {
        /// Server node id.
        node: u8,
        /// Object of the running transfer.
        index: u16,
        /// Sub-index of the running transfer.
        sub: u8,
    },
    /// Node ids are 1..=127.
    #[error("invalid CANopen node id {0} (must be 1..=127)")]
    InvalidNode(u8),
    /// SDO sizes are 32-bit.
    #[error("node {node}: {len} bytes for 0x{index:04X}:{sub:02X} exceed the SDO size limit")]
    DataTooLong {
        /// Server node id.
        node: u8,
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// Bytes requested.
        len: usize,
    },
}

impl SdoError {
    /// True if the device refused (an abort code), as opposed to link or protocol trouble.
    pub fn is_device_answer(&self) -> bool {
        matches!(self, SdoError::Aborted { .. })
    }
}

/// Counts of what happened on one side of an SDO channel, for logs and health displays.
///
/// Kept as plain counters (not a log) so a bridge can export them cheaply and a test can
/// assert that an error was seen, not silently dropped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SdoCounters {
    /// Transfers finished successfully.
    pub completed: u64,
    /// Abort frames sent (for any reason).
    pub aborts_sent: u64,
    /// Abort frames received from the peer.
    pub aborts_received: u64,
    /// Transfers ended by timeout.
    pub timeouts: u64,
    /// Frames with DLC ≠ 8.
    pub wrong_length: u64,
    /// Frames with reserved/unknown command specifiers, or commands that did not fit the state.
    pub invalid_command: u64,
    /// Toggle-bit errors.
    pub toggle_errors: u64,
    /// Responses naming another object than the request.
    pub wrong_mux: u64,
    /// Size indication vs. transferred bytes mismatches, and oversize transfers.
    pub size_errors: u64,
    /// Block-transfer CRC, sequence-number and block-size errors.
    pub block_errors: u64,
    /// Frames that arrived with no transfer to belong to (late answers after a timeout…).
    pub unexpected: u64,
    /// Transfers dropped because the peer started a new one (server only).
    pub superseded: u64,
}

impl SdoCounters {
    /// Counts one protocol error under its class.
    pub fn record(&mut self, error: &ProtocolError) {
        let slot = match error {
            ProtocolError::Codec(CodecError::WrongLength(_)) => &mut self.wrong_length,
            ProtocolError::Codec(CodecError::UnknownCommand(_))
            | ProtocolError::Unexpected { .. } => &mut self.invalid_command,
            ProtocolError::Codec(_)
            | ProtocolError::Crc { .. }
            | ProtocolError::Sequence { .. } => &mut self.block_errors,
            ProtocolError::Toggle { .. } => &mut self.toggle_errors,
            ProtocolError::WrongMux { .. } => &mut self.wrong_mux,
            ProtocolError::SizeMismatch { .. } | ProtocolError::TooLarge { .. } => {
                &mut self.size_errors
            }
        };
        *slot += 1;
    }

    /// Total protocol errors of all classes.
    pub fn protocol_errors(&self) -> u64 {
        self.wrong_length
            + self.invalid_command
            + self.toggle_errors
            + self.wrong_mux
            + self.size_errors
            + self.block_errors
    }
}

/// Checks a CANopen node id (1..=127).
pub(crate) fn valid_node(node: u8) -> bool {
    (1..=127).contains(&node)
}
