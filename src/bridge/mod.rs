//! The master service: boot, configure, cyclic loop, watchdogs.
//!
//! - [`master`]: the CANopen master as a pure state machine (phases, commands, faults, telemetry).
//! - [`motion`]: the motion layer behind the master (estimator → reference → controller).
//! - [`plan`]: the SDO configuration each drive gets at boot.
//! - [`identity`]: the 0x1018 identity each joint's drive must report.
//! - [`pdo_map`]: the default cyclic PDO set, encoded and decoded.
//! - [`supervisor`]: the checks of `[safety]` (following error, position and speed limits,
//!   torque-sensor plausibility, standstill), pure, one call per computed cycle.
//! - [`plan_safety`]: the drives' own limits (0x6065/0x6066, 0x607D, 0x607F, 0x6080) in the plan.
//! - [`layout`]: one drive's cyclic layout (which object where in its PDOs), decoded and
//!   encoded by offsets.
//! - [`drive_profile`]: the boot plan and layout from what the controller needs and what the
//!   drive's EDS offers, checked before the bus is opened.
//! - [`budget`]: whether one cycle fits the bus's bit time.
//! - [`lateness`]: how late each SYNC leaves against its ideal grid (pure, in fixed memory).
//! - [`service`]: the master as a service of the tokio driver ([`crate::driver`]): `urcan run`,
//!   its signals, command inbox, status line and wall-clock figures.
//!
//! The closed loop of master and emulated drives (lock-step links, `sim`, `tune`, scripts)
//! is [`crate::harness`], above both this module and [`crate::emulator`].

pub mod budget;
pub mod drive_profile;
pub mod histogram;
pub mod identity;
pub mod lateness;
pub mod layout;
pub mod master;
pub mod motion;
pub mod pdo_map;
pub mod plan;
pub mod plan_safety;
#[cfg(feature = "tokio")]
pub mod service;
pub mod supervisor;
