//! The closed loop: the master and the emulated drives run together, above both
//! [`crate::bridge`] and [`crate::emulator`] (neither knows the other; this module knows both).
//!
//! - [`lockstep`]: the virtual-clock driver over the in-process `SyncBus`, of any
//!   [`crate::driver::Peer`] (the master and the emulator implement it beside their code).
//! - [`wall`]: the same peers on a SocketCAN interface and the wall clock (`demo --iface`).
//! - [`sim`]: one closed loop over either link, with metrics (`urcan sim`, `urcan demo`).
//! - [`disturb`]: the plant settings of a simulation (noise, friction, payload, impulse).
//! - [`torque_rig`]: one drive's joint-torque loop alone, link held (`urcan torque-loop`).
//! - [`tune`]: the gain search on the simulated closed loop (`urcan tune`).
//! - [`script`]: timed control-socket requests replayed on the virtual clock (`sim --script`).

pub mod disturb;
pub mod lockstep;
pub mod script;
pub mod sim;
pub mod torque_rig;
pub mod tune;
#[cfg(all(target_os = "linux", feature = "socketcan"))]
pub mod wall;
