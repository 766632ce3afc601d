//! The master service: boot, configure, cyclic loop, watchdogs.
//!
//! - [`master`]: the CANopen master as a pure state machine (phases, commands, faults, telemetry).
//! - [`motion`]: the motion layer behind the master (estimator → reference → controller).
//! - [`plan`]: the SDO configuration each drive gets at boot.
//! - [`pdo_map`]: the default cyclic PDO set, encoded and decoded.
//! - [`budget`]: whether one cycle fits the bus's bit time.
//! - [`lockstep`]: sans-IO peers on a virtual clock over the in-process `SyncBus`.
//! - [`wall`]: the same peers on a SocketCAN interface and the wall clock (`demo --iface`).
//! - [`service`]: the tokio shell of `urcan run`: a real clock, a `Bus`, signals, the inbox.
//! - [`sim`]: one closed loop (master + emulator) over either link, with metrics.
//! - [`tune`]: the gain search on the simulated closed loop.

pub mod budget;
#[cfg(feature = "tokio")]
pub mod clock;
pub mod disturb;
pub mod lockstep;
pub mod master;
pub mod motion;
pub mod pdo_map;
pub mod plan;
pub mod script;
#[cfg(feature = "tokio")]
pub mod service;
pub mod sim;
pub mod tune;
#[cfg(all(target_os = "linux", feature = "socketcan"))]
pub mod wall;
