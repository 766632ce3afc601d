//! Sans-IO CANopen (CiA 301 communication, CiA 402 drive profile).
//!
//! Everything here is pure: state machines are fed frames and a monotonic time in microseconds
//! and return frames to send plus the next deadline. No sockets, no tokio, no wall clock.
//!
//! - [`frame`]: [`CanFrame`], the one frame type of the core (11-bit id, 0–8 bytes).
//! - [`cob`]: COB-IDs of the pre-defined connection set, [`NodeId`].
//! - [`nmt`]: NMT commands and the slave state machine.
//! - [`sync`]: SYNC encode/decode and producer.
//! - [`heartbeat`]: heartbeat producer and consumer.
//! - [`lss`]: Layer Setting Services (CiA 305): LSS master with fastscan, LSS slave.
//! - [`emcy`]: emergency frames and error codes.
//! - [`od`]: the object dictionary and the communication objects with CiA 301's write rules.
//! - [`abort`]: the SDO abort codes.
//! - [`pdo`]: mappings, packing, TPDO scheduling.
//! - [`sdo`]: SDO client and server (expedited, segmented, block), codec.
//! - [`cia402`]: drive state machine (drive side) and enable sequencer (master side).
//! - [`decode`]: [`decode_any`], one fuzzable entry point for every frame.
//! - [`eds`]: CiA 306 EDS/DCF files: read, resolve values, write a DCF.

pub mod abort;
pub mod cia402;
pub mod cob;
pub mod decode;
pub mod eds;
pub mod emcy;
pub mod frame;
pub mod heartbeat;
pub mod lss;
pub mod nmt;
pub mod od;
pub mod pdo;
pub mod sdo;
pub mod sync;
pub mod time;

pub use abort::AbortCode;
pub use cob::{CobKind, NodeId};
pub use decode::{decode_any, DecodeError, Decoded};
pub use frame::{CanFrame, FrameError};

pub use time::{Micros, Monotonic};
