//! The master service: boot, configure, cyclic loop, watchdogs.
//!
//! [`master`] is the pure state machine; [`plan`] and [`pdo_map`] say what goes on the wire;
//! [`budget`] checks that the cycle fits the bus.

pub mod budget;
pub mod lockstep;
pub mod master;
pub mod motion;
pub mod pdo_map;
pub mod plan;
pub mod script;
pub mod service;
pub mod sim;
pub mod tune;
#[cfg(target_os = "linux")]
pub mod wall;
