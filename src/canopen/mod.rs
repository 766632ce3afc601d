//! Sans-IO CANopen (CiA 301 communication, CiA 402 drive profile).
//!
//! Everything here is pure: state machines are fed frames and a monotonic time in microseconds
//! and return frames to send plus the next deadline. No sockets, no tokio, no wall clock.

pub mod frame;
pub mod sdo;

pub use frame::{CanFrame, FrameError};

/// Monotonic time in microseconds, supplied by the caller (a real clock in `bridge/`, a virtual
/// clock in lockstep simulation).
pub type Micros = u64;
