//! The master service: boot, configure, cyclic loop, watchdogs.
//!
//! - [`master`]: the CANopen master as a pure state machine (phases, commands, faults, telemetry).
//! - [`motion`]: the motion layer behind the master (estimator → reference → controller).
//! - [`plan`]: the SDO configuration each drive gets at boot.
//! - [`pdo_map`]: the default cyclic PDO set, encoded and decoded.
//! - [`budget`]: whether one cycle fits the bus's bit time.
//! - [`clock`]: the tokio driver's clock (wall or bus-paced).
//! - [`service`]: the tokio shell of `urcan run`: a real clock, a `Bus`, signals, the inbox.
//!
//! The closed loop of master and emulated drives (lock-step links, `sim`, `tune`, scripts)
//! is [`crate::harness`], above both this module and [`crate::emulator`].

pub mod budget;
#[cfg(feature = "tokio")]
pub mod clock;
pub mod master;
pub mod motion;
pub mod pdo_map;
pub mod plan;
#[cfg(feature = "tokio")]
pub mod service;
