//! ROS 2 messages without ROS: the CDR encoding ROS 2 middlewares put on the wire
//! ([`cdr`]), the messages urcan publishes and receives ([`msg`]), and their type descriptions
//! ([`schema`]: the `.msg` text a recording carries and the REP-2011 type hash a subscriber
//! must match). Pure: bytes in, bytes out; nothing here knows a transport.

pub mod cdr;
pub mod msg;
pub mod schema;
mod sha256;

/// The SHA-256 digest, for whoever else needs a stable digest of a name (the GIDs of
/// `crate::net::rmw`).
pub(crate) use sha256::sha256;

pub use cdr::{CdrError, CdrErrorKind};
pub use msg::Message;
