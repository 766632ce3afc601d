//! urcan on Zenoh: a bridge reachable from other machines, and a ROS 2 node without ROS.
//!
//! - [`rmw`] (pure): rmw_zenoh's mapping of the ROS 2 graph — key expressions, liveliness
//!   tokens, QoS text, the sample attachment — as strings and bytes, tested byte for byte;
//! - [`options`] (pure): `--zenoh` and its options checked, and the Zenoh configuration they
//!   make (peer mode, multicast scouting off unless configured, whether peers authenticate);
//! - [`keyspace`] (pure): urcan's own keys, `urcan/<arm>/status`;
//! - `session` (feature `zenoh`): the session on a thread of its own, publishing what the
//!   master's telemetry slot holds — the only module here that does I/O.
//!
//! The pure parts build without the `zenoh` crate (`cargo build --no-default-features --lib`).

pub mod keyspace;
pub mod options;
pub mod rmw;
#[cfg(feature = "zenoh")]
pub mod session;

pub use options::NetOptions;
#[cfg(feature = "zenoh")]
pub use session::{NetBridge, NetSummary};
