//! Sans-IO CANopen (CiA 301 communication, CiA 402 drive profile).
//!
//! Everything here is pure: state machines are fed frames and a monotonic time in microseconds
//! and return frames to send plus the next deadline. No sockets, no tokio, no wall clock.

pub mod abort;
pub mod cia402;
pub mod cob;
pub mod emcy;
pub mod frame;
pub mod heartbeat;
pub mod nmt;
pub mod od;
pub mod pdo;
pub mod sync;

pub use abort::AbortCode;
pub use cob::{CobKind, NodeId};
pub use frame::{CanFrame, FrameError};

/// Monotonic time in microseconds, supplied by the caller (a real clock in `bridge/`, a virtual
/// clock in lockstep simulation).
pub type Micros = u64;
