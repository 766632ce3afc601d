//! # urcan
//!
//! A CANopen master and drive emulator for a six-joint, UR-geometry arm with elastic
//! (harmonic-drive) joints.
//!
//! ## CAN and CANopen in one paragraph
//! CAN is a multi-master broadcast bus: every frame carries an 11-bit identifier (lower wins
//! arbitration) and 0–8 data bytes. CANopen (CiA 301) assigns identifiers by function and node id
//! (COB-IDs): NMT 0x000 starts and stops nodes, SYNC 0x080 paces cyclic traffic, PDOs
//! (0x180–0x57F) carry process data without protocol overhead, SDOs (0x580/0x600 + node) read and
//! write a node's object dictionary, heartbeats (0x700 + node) prove a node is alive. CiA 402 is the
//! drive profile on top: a state machine driven by the controlword (0x6040), reported in the
//! statusword (0x6041), and modes such as cyclic synchronous torque (CST, 10).
//!
//! ## Map
//! - [`config`]: the robot and drive configuration, loaded from TOML and validated.
//! - [`model`]: pure robot math — DH kinematics, analytic and numeric IK, Jacobian, dynamics, motor law.
//! - [`canopen`]: sans-IO protocol code.
//! - [`emulator`]: six CiA 402 drives over one coupled flexible-joint arm plant (pure core).
//! - [`bus`]: the only I/O to CAN — SocketCAN, the in-process bus (async and lockstep), candump logs.
//! - [`driver`]: the sans-IO peer trait and the one tokio driver that runs any peer on a bus.
//! - [`control`]: trajectories, estimator, PD and singular-perturbation controllers, jog, metrics.
//! - [`bridge`]: the master (pure state machine), its motion layer, and its tokio driver.
//! - [`harness`]: master and emulated drives in one closed loop: lock-step and wall-clock links, `sim`, `tune`, scripts.
//! - [`api`]: the control socket (protocol, server, client) of a running bridge.
//! - [`commands`]: one function per CLI subcommand.
//! - `pendant` (Unix): `urcan pendant`, the terminal teach pendant and bus monitor.
//! - [`ros2`]: ROS 2 messages without ROS — CDR, the message types, their `.msg` texts and type hashes.
//! - [`mcap`]: the MCAP container (writer and reader) recordings are written in.
//! - [`record`]: `--record`: a run's telemetry and frames as ROS 2 messages in an MCAP file, on a thread of its own.
//! - [`units`]: drive units (counts, ‰ of rated current and torque, sensor LSB) ↔ SI.
//! - [`bench`](mod@bench): the in-process timings behind `urcan bench`.
//! - [`logging`]: the binary's log lines on stderr (`URCAN_LOG`, UTC timestamps, colour only on a terminal).
//! - `progress` (feature `cli`): progress bars and plain progress lines of long work on stderr.
//!
//! The architecture — layers, the data flow of one cycle, the clocks — is in
//! docs/architecture.md.
//!
//! ## Example: the master and six emulated drives on the lock-step bus
//!
//! Both are sans-IO peers ([`driver::Peer`]): frames and the time go in, frames come out. The
//! lock-step link delivers every frame before the clock moves on, so this run is exactly what
//! `urcan sim` does, on the virtual clock: boot (NMT, SDO configuration read back, CiA 402
//! enable), then the `sp` controller holding the arm against gravity.
//!
//! ```
//! use urcan::bridge::master::{Master, Phase};
//! use urcan::bridge::motion::Motion;
//! use urcan::canopen::Monotonic;
//! use urcan::config::Config;
//! use urcan::control::{ControllerKind, Program};
//! use urcan::emulator::{Emulator, EmulatorOptions};
//! use urcan::harness::lockstep::{Lockstep, Peer};
//!
//! let cfg = Config::preset("ur5")?;
//! let motion = Motion::new(&cfg, ControllerKind::Sp, Program::Hold);
//! let mut master = Master::new(&cfg, Box::new(motion));
//! let mut drives = Emulator::new(&cfg, EmulatorOptions::default());
//! let mut bus = Lockstep::new(2, false);
//! bus.inject(1, &drives.power_on(Monotonic::ZERO));
//! bus.inject(0, &master.start(Monotonic::ZERO));
//!
//! // One second of bus time, one SYNC period (2 ms) at a time.
//! let mut t = Monotonic::ZERO;
//! while t < Monotonic::from_micros(1_000_000) {
//!     t += 2000;
//!     let mut peers: [&mut dyn Peer; 2] = [&mut master, &mut drives];
//!     while bus.step(&mut peers, t) {}
//! }
//! assert_eq!(master.phase(), Phase::Running, "{:?}", master.fault());
//! let shoulder = &master.telemetry().joints[1];
//! assert!((shoulder.q - shoulder.q_ref).abs() < 0.01, "holding within 10 mrad");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

// Every public item says what it is for: the API is read by people wiring urcan into their own
// code, and `cargo doc` is where they read it.
#![warn(missing_docs)]
// Joint loops index several fixed-size arrays in lock-step (q[i], limits[i], links[i]); an index
// reads more plainly there than zipped iterators.
#![allow(clippy::needless_range_loop)]

pub mod api;
pub mod bench;
pub mod bridge;
pub mod bus;
pub mod canopen;
#[cfg(feature = "cli")]
pub mod commands;
pub mod config;
pub mod control;
pub mod driver;
pub mod emulator;
pub mod harness;
pub mod logging;
pub mod mcap;
pub mod model;
pub mod net;
#[cfg(all(unix, feature = "cli"))]
pub mod pendant;
#[cfg(feature = "cli")]
pub mod progress;
pub mod record;
pub mod ros2;
pub mod units;
