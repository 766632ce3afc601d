//! The CANopen master as a pure state machine: boot, configure, enable, cycle, watchdogs, stop —
//! and the inbox through which a running cycle takes commands.
//!
//! It is fed received frames, commands and a monotonic time and returns frames to send; every
//! driver ([`crate::bridge::service`] on tokio, [`crate::harness::lockstep`] on the virtual clock)
//! runs this same code, so a simulated run exchanges the frames a real one does
//! (docs/architecture.md, "Clocks").
//!
//! Parts: [`boot`] runs each node's SDO plan; [`codec`] turns TPDOs into [`Measured`] and
//! [`DriveCommand`]s into RPDOs; this file is the supervisor: it owns the phases, the commands
//! and the whole fault policy. [`event`] holds what it reports, [`telemetry`] what it publishes
//! each cycle.
//!
//! Boot: NMT reset communication → every configured node's boot-up (timeout names the missing
//! ones) → per node, the SDO plan of [`super::plan`] (identity checks, PDOs, heartbeats, limits,
//! drive-loop parameters, read-back) → NMT start → SYNC and the CiA 402 sequencer over RPDO1
//! until every drive reports Operation enabled → the controller takes over, bumplessly, holding
//! the pose it found.
//!
//! Cycle: SYNC n → every drive's TPDO1 (state sampled at SYNC n) → controller → RPDO1 to every
//! drive before SYNC n + 1 (applied by the drives from SYNC n + 1). When a TPDO is missing by 3/4
//! of the period the cycle is computed with the last data and the miss counted;
//! `missed_tpdo_limit` consecutive misses, a heartbeat timeout, an EMCY or a drive leaving
//! Operation enabled quick-stops every drive and latches a [`Fault`] until [`Command::ResetFault`].
//! An unattended master ([`MasterOptions::unattended`]) stops the arm by itself once the
//! quick-stop time after a fault is over: nobody is there to reset it.

pub mod boot;
pub mod codec;
pub mod event;
mod supervise;
pub mod telemetry;

pub use codec::{DriveCommand, Measured};
pub use event::{
    BusCondition, ConfigFailure, Event, EventKind, Fault, Refusal, SdoFailure, SdoFailureKind,
};
pub use telemetry::{
    JointTelemetry, MotionStatus, TcpPose, Telemetry, TelemetrySlot, TelemetryTap,
};

use super::drive_profile::DriveProfile;
use super::layout::{CycleLayout, TxSample};
use super::plan::DriveSetup;
use crate::bus::BusErrorKind;
use crate::canopen::cia402::sequencer::{Progress, Sequencer};
use crate::canopen::cia402::word::{controlword as cw, DriveState};
use crate::canopen::emcy::Emcy;
use crate::canopen::heartbeat::{
    ConsumerEntry, HeartbeatConsumer, HeartbeatEvent, HeartbeatProducer,
};
use crate::canopen::nmt::{NmtCommand, NmtCommandKind, NmtState};
use crate::canopen::sdo::client::{ClientConfig, SdoClient};
use crate::canopen::sync::SyncProducer;
use crate::canopen::{CanFrame, CobKind, Micros, Monotonic, NodeId};
use crate::config::Config;
use crate::control::MotionCommand;
use crate::units::DriveScaling;
use boot::{NodeCtl, NodePhase};
use serde::Serialize;

/// The controller as the master sees it: the bridge's motion layer implements it.
///
/// `Send`, so that a master can be built on one thread and driven on another; cloneable
/// (through [`CloneController`], which every `Clone` controller has), so that a master can be
/// forked with its controller's state — what the `bus_peers` fuzz target does to start each
/// input from a booted pair instead of booting it again.
pub trait CycleController: Send + CloneController {
    /// Drive configuration this controller needs (mode, drive torque loop, CSP gains).
    fn setup(&self) -> DriveSetup;
    /// Called once with the first complete measurement, before enabling: the controller
    /// anchors its reference here (hold the pose found) so the first command is bumpless.
    fn start(&mut self, meas: &Measured, t: f64);
    /// One cycle: measurement at SYNC time `t` (s since start) → command.
    fn step(&mut self, meas: &Measured, t: f64) -> DriveCommand;
    /// Freeze the reference where it is (reboot recovery, stop request).
    fn hold(&mut self, t: f64);
    /// A motion command at controller time `t`; `Err` says why it is refused.
    fn command(&mut self, cmd: MotionCommand, t: f64) -> Result<(), String>;
    /// What the last cycle looked like.
    fn status(&self) -> &MotionStatus;
    /// Problems met since the last call (planning, estimation), for the event log.
    fn take_errors(&mut self) -> Vec<String>;
}

/// Overall phase of the master.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Not started yet ([`Master::start`] not called): frames are only observed.
    Idle,
    /// NMT reset sent; waiting for boot-ups.
    Booting,
    /// SDO configuration of the drives.
    Configuring,
    /// NMT started, SYNC running, CiA 402 sequencing.
    Enabling,
    /// Controller in charge.
    Running,
    /// A drive rebooted: it is brought back while the others hold.
    Recovering,
    /// Stop or disable requested: holding, then quick stop and disable.
    Stopping,
    /// Drives disabled (brakes on), NMT operational, SYNC and telemetry running: `Enable`
    /// brings them back.
    Disabled,
    /// Drives disabled and pre-operational.
    Stopped,
    /// A fault stopped the arm; [`Command::ResetFault`] is needed.
    Fault,
}

impl Phase {
    fn name(self) -> String {
        serde_json::to_value(self)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default()
    }
}

/// A command to a running master.
#[derive(Debug)]
pub enum Command {
    /// Enable the drives again after `Disable` (CiA 402 sequence; the controller re-anchors at
    /// the pose found, bumplessly).
    Enable,
    /// Hold, quick stop, disable the drives; SYNC and telemetry keep running.
    Disable,
    /// Hold, quick stop, disable, NMT pre-operational, release the heartbeat consumers.
    Stop,
    /// Clear a latched fault and boot again.
    ResetFault,
    /// Give the motion layer something to do (only while Running).
    Motion(MotionCommand),
}

impl Command {
    fn name(&self) -> String {
        match self {
            Command::Enable => "enable".into(),
            Command::Disable => "disable".into(),
            Command::Stop => "stop".into(),
            Command::ResetFault => "reset_fault".into(),
            Command::Motion(m) => m.name().into(),
        }
    }
}

/// Timings and policy of the supervisor, from the `[bus]` table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MasterOptions {
    /// A stop holds the reference this long before quick-stopping, µs.
    pub stop_hold_us: Micros,
    /// Quick stop lasts this long before the drives are disabled, µs.
    pub quick_stop_us: Micros,
    /// After a fault, an unattended master quick-stops this long before it stops, µs.
    pub fault_quick_stop_us: Micros,
    /// Every drive must reach Operation enabled within this, µs.
    pub enable_timeout_us: Micros,
    /// A stop waits this long for the heartbeat-consumer releases, µs.
    pub release_timeout_us: Micros,
    /// Nobody will reset a fault (a run with a duration, a simulation): after the quick-stop
    /// time the master stops the arm by itself and ends in Stopped with the fault kept.
    pub unattended: bool,
    /// The supervisor's trips are logged (`EventKind::SupervisionObserved`, the first of a
    /// run) instead of faulting the arm: for `urcan tune`, whose candidates are judged by its
    /// own bounds and whose gains and figures must not depend on the supervision, and for
    /// `urcan sim --observe-supervision`, which shows what an unsupervised arm does (whether a
    /// trip was a true one). Never for a master driving drives on a bus.
    pub observe_supervision: bool,
}

impl MasterOptions {
    /// From a validated configuration; attended.
    pub fn from_config(cfg: &Config) -> Self {
        let us = |ms: u32| ms as Micros * 1000;
        Self {
            stop_hold_us: us(cfg.bus.stop_hold_ms),
            quick_stop_us: us(cfg.bus.quick_stop_ms),
            fault_quick_stop_us: us(cfg.bus.fault_quick_stop_ms),
            enable_timeout_us: us(cfg.bus.enable_timeout_ms),
            release_timeout_us: us(cfg.bus.release_timeout_ms),
            unattended: false,
            observe_supervision: false,
        }
    }
}

/// Counters a status line reports.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Stats {
    /// SYNC frames sent.
    pub cycles: u64,
    /// Cycles computed with every TPDO1 present.
    pub complete_cycles: u64,
    /// TPDO1 missing at the cycle deadline (sum over nodes).
    pub tpdo_missing: u64,
    /// TPDO1 that arrived after their cycle was computed.
    pub tpdo_late: u64,
    /// Frames that could not be decoded or came from unknown nodes.
    pub protocol_errors: u64,
    /// EMCY frames received.
    pub emcy: u64,
    /// Conditions the bus reported (error frames, overflows, foreign frames), each counted.
    pub bus_conditions: u64,
    /// Times the master's controller went bus-off.
    pub bus_off: u64,
    /// Frames received lost before the master read them (overflow reports).
    pub rx_lost: u64,
    /// Frames of the master's not sent because the transmit queue was full.
    pub tx_dropped: u64,
    /// How late each SYNC left against its ideal grid, µs ([`super::lateness`]).
    pub sync_lateness: super::lateness::LatenessStats,
    /// Cycles computed with a joint's torque sensor at the end of its range (saturated: the
    /// joint's torque beyond what it measures).
    pub torque_sensor_saturated: u64,
}

/// Where a stop in progress ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StopTarget {
    /// Drives disabled, bus still operational.
    Disabled,
    /// Drives disabled and pre-operational, consumers released.
    Stopped,
}

/// A boxed copy of a controller, for [`Master`]'s `Clone`; implemented for every `Clone`
/// controller.
pub trait CloneController {
    /// A copy of this controller, state included.
    fn clone_box(&self) -> Box<dyn CycleController>;
}

impl<T: CycleController + Clone + 'static> CloneController for T {
    fn clone_box(&self) -> Box<dyn CycleController> {
        Box::new(self.clone())
    }
}

impl Clone for Box<dyn CycleController> {
    fn clone(&self) -> Self {
        self.clone_box()
    }
}

/// The master.
///
/// `Clone` forks it, state and timers included; the clone publishes its telemetry to the same
/// [`TelemetrySlot`] as the original, so a fork that runs on should get its own
/// ([`Master::telemetry_slot`] is what a reader holds).
#[derive(Clone)]
pub struct Master {
    cfg: Config,
    opts: MasterOptions,
    scaling: Vec<DriveScaling>,
    /// Each drive's cyclic layout (what its RPDO and TPDOs carry), from its profile.
    layouts: Vec<CycleLayout>,
    /// The profiles' notes (optional objects a drive lacks), logged at start.
    notes: Vec<(u8, String)>,
    /// Why the drives cannot run this controller, when a profile could not be made: the master
    /// then faults at start and sends nothing.
    refused: Option<(u8, String)>,
    nodes: Vec<NodeCtl>,
    sdo: SdoClient,
    hb: HeartbeatConsumer,
    /// Per node: the heartbeat timeout until its boot plan has written 0x1017 (the configured
    /// one, or longer for a drive whose power-on producer period is longer) — see
    /// [`Master::boot_heartbeat_timeout_ms`].
    hb_boot_ms: Vec<u16>,
    hb_out: Option<HeartbeatProducer>,
    sync: Option<SyncProducer>,
    phase: Phase,
    phase_deadline: Option<Monotonic>,
    ctl: Box<dyn CycleController>,
    setup: DriveSetup,
    started_ctl: bool,
    t0: Option<Monotonic>,
    cycle_sync_at: Monotonic,
    cycle_done: bool,
    events: Vec<Event>,
    stats: Stats,
    /// SYNC lateness against the producer's grid (its figures are copied into `stats`).
    lateness: super::lateness::SyncLateness,
    fault: Option<Fault>,
    fault_at: Option<Monotonic>,
    last_meas: Measured,
    stop_at: Option<Monotonic>,
    stop_target: StopTarget,
    /// The drives are disabled and pre-operational; their heartbeat consumers of this master
    /// are being switched off over SDO before the master leaves the bus.
    releasing: bool,
    telemetry: Telemetry,
    slot: TelemetrySlot,
    /// The controller reported bus-off and has not come back yet.
    bus_off: bool,
    /// Per [`BusCondition`]: when it was last reported, and how many since then.
    bus_reported: [(Option<Monotonic>, u64); BusCondition::ALL.len()],
    /// `[safety]`'s checks, one call per computed cycle (`supervise`).
    supervisor: crate::bridge::supervisor::Supervisor,
    /// A trip was logged in `observe_supervision` mode.
    observed_trip: bool,
}

impl Master {
    /// A master for the configured drives with a controller, attended, timings from `[bus]`.
    pub fn new(cfg: &Config, ctl: Box<dyn CycleController>) -> Self {
        Self::with_options(cfg, ctl, MasterOptions::from_config(cfg))
    }

    /// With explicit options (an unattended run, other timings). The drives' profiles are
    /// made from the configuration's EDS files ([`super::drive_profile::profiles`]); callers
    /// that open a bus check them first, so that a refusal comes before the bus is opened. One
    /// that gets here anyway makes a master that faults at start, naming it.
    pub fn with_options(cfg: &Config, ctl: Box<dyn CycleController>, opts: MasterOptions) -> Self {
        let setup = ctl.setup();
        match super::drive_profile::profiles(cfg, &setup) {
            Ok(p) => Self::with_profiles(cfg, ctl, opts, p),
            Err(e) => {
                let p = (0..cfg.joints.len())
                    .map(|j| DriveProfile::urcan(cfg, j, &setup))
                    .collect();
                let mut m = Self::with_profiles(cfg, ctl, opts, p);
                m.refused = Some((e.node, e.to_string()));
                m
            }
        }
    }

    /// With the drives' profiles (one per joint, in joint order) made by the caller.
    pub fn with_profiles(
        cfg: &Config,
        ctl: Box<dyn CycleController>,
        opts: MasterOptions,
        profiles: Vec<DriveProfile>,
    ) -> Self {
        let setup = ctl.setup();
        assert_eq!(profiles.len(), cfg.joints.len(), "one profile per joint");
        let layouts = profiles.iter().map(|p| p.layout.clone()).collect();
        let notes = profiles
            .iter()
            .flat_map(|p| p.notes.iter().map(move |n| (p.node, n.clone())))
            .collect();
        let hb_boot_ms: Vec<u16> = profiles
            .iter()
            .map(|p| Self::boot_heartbeat_timeout_ms(cfg, p.power_on_heartbeat_ms))
            .collect();
        let nodes = cfg
            .joints
            .iter()
            .zip(profiles)
            .map(|(jc, p)| {
                NodeCtl::new(
                    NodeId::new(jc.node_id).expect("validated config"),
                    p.plan,
                    Sequencer::new(opts.enable_timeout_us),
                )
            })
            .collect();
        let mut hb = HeartbeatConsumer::new();
        for (jc, &ms) in cfg.joints.iter().zip(&hb_boot_ms) {
            hb.add(ConsumerEntry {
                node: NodeId::new(jc.node_id).expect("validated"),
                time_ms: ms,
            });
        }
        Self {
            scaling: cfg.joints.iter().map(DriveScaling::of_joint).collect(),
            layouts,
            notes,
            refused: None,
            cfg: cfg.clone(),
            opts,
            nodes,
            sdo: SdoClient::with_config(ClientConfig {
                timeout: cfg.bus.sdo_timeout_ms as Micros * 1000,
                ..ClientConfig::default()
            }),
            hb,
            hb_boot_ms,
            hb_out: None,
            sync: None,
            phase: Phase::Idle,
            phase_deadline: None,
            ctl,
            setup,
            started_ctl: false,
            t0: None,
            cycle_sync_at: Monotonic::ZERO,
            cycle_done: true,
            events: Vec::new(),
            stats: Stats::default(),
            lateness: super::lateness::SyncLateness::new(Micros::from(cfg.bus.sync_period_us)),
            fault: None,
            fault_at: None,
            last_meas: Measured::default(),
            stop_at: None,
            stop_target: StopTarget::Stopped,
            releasing: false,
            telemetry: Telemetry {
                seq: 0,
                at_us: Monotonic::ZERO,
                phase: Phase::Idle,
                joints: Default::default(),
                stats: Stats::default(),
                fault: None,
                motion: MotionStatus::default(),
            },
            slot: TelemetrySlot::new(),
            bus_off: false,
            bus_reported: [(None, 0); BusCondition::ALL.len()],
            supervisor: crate::bridge::supervisor::Supervisor::new(cfg),
            observed_trip: false,
        }
    }

    fn heartbeat_timeout_ms(cfg: &Config) -> u32 {
        (cfg.bus.drive_heartbeat_ms as f64 * cfg.bus.heartbeat_timeout_factor).round() as u32
    }

    /// A drive's heartbeat timeout from its boot-up until its plan has written 0x1017: it
    /// still beats at its power-on period then (its EDS's 0x1017; MAB's MD drive 1000 ms
    /// against the 100 ms urcan writes), and a 300 ms watchdog would call it lost before the
    /// configuration reached it. The configured timeout, or the same factor of the power-on
    /// period where that is longer.
    fn boot_heartbeat_timeout_ms(cfg: &Config, power_on_ms: u16) -> u16 {
        let f = cfg.bus.heartbeat_timeout_factor;
        let boot = (f64::from(power_on_ms) * f).round() as u32;
        Self::heartbeat_timeout_ms(cfg)
            .max(boot)
            .min(u32::from(u16::MAX)) as u16
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The latched fault, if any (kept after an unattended stop).
    pub fn fault(&self) -> Option<&Fault> {
        self.fault.as_ref()
    }

    /// Counters.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// Every SYNC's lateness against its ideal grid (the run's exact percentiles).
    pub fn sync_lateness(&self) -> &super::histogram::Histogram {
        self.lateness.histogram()
    }

    /// The last measurement.
    pub fn measured(&self) -> &Measured {
        &self.last_meas
    }

    /// The options in force.
    pub fn options(&self) -> &MasterOptions {
        &self.opts
    }

    /// Says whether anybody will be there to reset a fault ([`MasterOptions::unattended`]).
    pub fn set_unattended(&mut self, unattended: bool) {
        self.opts.unattended = unattended;
    }

    /// The last cycle's snapshot (also published to [`Master::telemetry_slot`]).
    pub fn telemetry(&self) -> &Telemetry {
        &self.telemetry
    }

    /// A handle readers in other threads or tasks use to see each cycle's [`Telemetry`].
    pub fn telemetry_slot(&self) -> TelemetrySlot {
        self.slot.clone()
    }

    /// Seconds since the controller started (None before).
    pub fn control_time(&self, now: Monotonic) -> Option<f64> {
        self.t0.map(|t0| now.saturating_since(t0) as f64 * 1e-6)
    }

    /// While the current cycle still waits for some active drive's TPDO1: the time at which
    /// the master will call them missing (3/4 of the period after the SYNC). A bus-paced
    /// driver (`Pacing::Bus`) holds its clock before this instant
    /// until the frames are in, so a slow machine delays the cycle instead of losing it.
    pub fn tpdos_due_by(&self) -> Option<Monotonic> {
        let waiting = !self.cycle_done
            && self
                .nodes
                .iter()
                .any(|n| !n.fresh && matches!(n.phase, NodePhase::Started | NodePhase::Enabled));
        waiting.then(|| self.cycle_sync_at + self.late_after())
    }

    /// Last statusword of each node.
    pub fn statuswords(&self) -> Vec<Option<u16>> {
        self.nodes.iter().map(|n| n.statusword).collect()
    }

    /// Takes the events logged since the last call.
    pub fn drain_events(&mut self) -> Vec<Event> {
        std::mem::take(&mut self.events)
    }

    fn log(&mut self, at: Monotonic, node: Option<u8>, kind: EventKind) {
        self.events.push(Event { at, node, kind });
    }

    /// Starts the boot: NMT reset communication to all nodes.
    pub fn start(&mut self, now: Monotonic) -> Vec<CanFrame> {
        for (node, text) in std::mem::take(&mut self.notes) {
            self.log(now, Some(node), EventKind::DriveNote { text });
        }
        if let Some((node, reason)) = self.refused.clone() {
            self.enter_fault(
                now,
                Fault::Configuration {
                    node,
                    failure: ConfigFailure::Profile { reason },
                },
            );
            return Vec::new();
        }
        self.phase = Phase::Booting;
        self.phase_deadline = Some(now + self.cfg.bus.boot_timeout_ms as Micros * 1000);
        for n in &mut self.nodes {
            n.phase = NodePhase::WaitBootUp;
        }
        self.log(now, None, EventKind::NmtReset);
        vec![NmtCommand::broadcast(NmtCommandKind::ResetCommunication).encode()]
    }

    /// Takes a command at `now`. `Ok` holds the frames it causes at once (often none: most
    /// commands act through the following cycles); `Err` says why it makes no sense now.
    pub fn command(&mut self, cmd: Command, now: Monotonic) -> Result<Vec<CanFrame>, Refusal> {
        let name = cmd.name();
        let refuse = |phase: Phase, allowed: &str| {
            Err(Refusal::Phase {
                command: name.clone(),
                phase: phase.name(),
                allowed: allowed.to_string(),
            })
        };
        let out = match cmd {
            Command::Enable => match self.phase {
                Phase::Disabled => {
                    for n in &mut self.nodes {
                        n.seq.reset();
                    }
                    self.started_ctl = false;
                    self.phase = Phase::Enabling;
                    self.phase_deadline = Some(now + self.opts.enable_timeout_us);
                    Vec::new()
                }
                Phase::Running | Phase::Enabling => Vec::new(),
                p => return refuse(p, "disabled (or already running)"),
            },
            Command::Disable => match self.phase {
                Phase::Running | Phase::Recovering | Phase::Enabling => {
                    self.begin_stop(now, StopTarget::Disabled);
                    Vec::new()
                }
                Phase::Disabled => Vec::new(),
                Phase::Stopping if self.stop_target == StopTarget::Disabled => Vec::new(),
                p => return refuse(p, "running, enabling or recovering"),
            },
            Command::Stop => match self.phase {
                Phase::Running | Phase::Recovering | Phase::Enabling => {
                    self.begin_stop(now, StopTarget::Stopped);
                    Vec::new()
                }
                Phase::Stopping => {
                    self.stop_target = StopTarget::Stopped;
                    Vec::new()
                }
                Phase::Stopped => Vec::new(),
                Phase::Idle
                | Phase::Booting
                | Phase::Configuring
                | Phase::Disabled
                | Phase::Fault => self.finish_stop(now),
            },
            Command::ResetFault => {
                if self.fault.is_none() || !matches!(self.phase, Phase::Fault | Phase::Stopped) {
                    return refuse(self.phase, "a fault is latched");
                }
                self.reset_fault(now)
            }
            Command::Motion(m) => {
                if self.phase != Phase::Running {
                    return refuse(self.phase, "running");
                }
                let t = self.control_time(self.on_grid(now)).unwrap_or(0.0);
                self.ctl.command(m, t).map_err(|reason| Refusal::Motion {
                    command: name.clone(),
                    reason,
                })?;
                Vec::new()
            }
        };
        // A jog stream renews its request every few milliseconds: only the rest is logged.
        if name != "jog" {
            self.log(now, None, EventKind::Command { command: name });
        }
        Ok(out)
    }

    /// The instant a command takes effect from: the current cycle's SYNC while the cycle
    /// runs (the controller lives on the SYNC grid, and a command's exact arrival between two
    /// SYNCs must not change what the drives are sent: docs/architecture.md, "Clocks"), else
    /// `now`.
    fn on_grid(&self, now: Monotonic) -> Monotonic {
        if self.sync.is_some() {
            self.cycle_sync_at.min(now)
        } else {
            now
        }
    }

    fn begin_stop(&mut self, now: Monotonic, target: StopTarget) {
        let at = self.on_grid(now);
        let t = self.control_time(at).unwrap_or(0.0);
        self.ctl.hold(t);
        self.phase = Phase::Stopping;
        self.phase_deadline = None;
        self.stop_at = Some(at);
        self.stop_target = target;
        self.log(now, None, EventKind::StopRequested);
    }

    fn reset_fault(&mut self, now: Monotonic) -> Vec<CanFrame> {
        if let Some(was) = self.fault.take() {
            self.log(now, None, EventKind::FaultReset { was });
        }
        self.fault_at = None;
        self.sync = None;
        self.started_ctl = false;
        self.t0 = None;
        self.releasing = false;
        self.stop_at = None;
        for n in &mut self.nodes {
            n.seq.reset();
            n.consecutive_missing = 0;
            n.tpdo = None;
            n.statusword = None;
        }
        self.start(now)
    }

    pub(super) fn enter_fault(&mut self, now: Monotonic, fault: Fault) {
        if self.phase == Phase::Fault || self.fault.is_some() {
            if let Fault::HeartbeatLost { node, .. } | Fault::TpdoMissing { node, .. } = fault {
                self.note_silent(now, node);
            }
            return;
        }
        self.log(
            now,
            fault.node(),
            EventKind::Fault {
                fault: fault.clone(),
            },
        );
        self.fault = Some(fault);
        self.fault_at = Some(now);
        self.phase = Phase::Fault;
        self.phase_deadline = None;
        self.releasing = false;
    }

    /// A watchdog (heartbeat lost, TPDO1 at the limit) fired for `node` while a fault is
    /// latched. When that fault is itself a watchdog fault and this comes within the heartbeat
    /// timeout of it, the node is added to its `also` list (and logged): an emulator killed or a
    /// cable pulled silences every node at once, and the report names them all, not just the
    /// first to time out.
    fn note_silent(&mut self, now: Monotonic, id: u8) {
        let window = Micros::from(Self::heartbeat_timeout_ms(&self.cfg)) * 1000;
        if self.fault_at.is_none_or(|at| now > at + window) {
            return;
        }
        let Some(Fault::HeartbeatLost { node, also, .. } | Fault::TpdoMissing { node, also, .. }) =
            self.fault.as_mut()
        else {
            return;
        };
        if *node == id || also.contains(&id) {
            return;
        }
        also.push(id);
        also.sort_unstable();
        let kind = EventKind::SilentToo {
            fault: self.fault.clone().expect("latched"),
        };
        self.log(now, Some(id), kind);
        self.publish(now);
    }

    fn finish_stop(&mut self, now: Monotonic) -> Vec<CanFrame> {
        let mut out = Vec::new();
        for (j, n) in self.nodes.iter().enumerate() {
            out.push(codec::disable_frame(
                n.id.get(),
                j,
                &self.layouts[j].rx,
                &self.last_meas,
                &self.scaling[j],
            ));
        }
        // RPDO1 is synchronous: the drives act on it at the next SYNC, so one more goes out
        // before the drives are put pre-operational (where PDOs are no longer processed).
        if self.sync.is_some() {
            out.push(crate::canopen::sync::Sync { counter: None }.encode());
        }
        out.push(NmtCommand::broadcast(NmtCommandKind::EnterPreOperational).encode());
        self.sync = None;
        self.cycle_done = true;
        // A master that simply went silent would leave every drive to time out on its
        // heartbeat and fault (EMCY 0x8130) after a clean stop: switch the drives' consumer
        // of this master off first (0x1016:01 = 0), then stop. Drives that never booted have
        // nothing to release.
        let booted: Vec<usize> = (0..self.nodes.len())
            .filter(|&i| self.nodes[i].phase != NodePhase::WaitBootUp)
            .collect();
        if booted.is_empty() || self.phase == Phase::Idle {
            self.complete_stop(now);
            return out;
        }
        self.phase = Phase::Stopping;
        self.stop_target = StopTarget::Stopped;
        self.releasing = true;
        self.phase_deadline = Some(now + self.opts.release_timeout_us);
        self.begin_release(&booted, now, &mut out);
        self.log(now, None, EventKind::Releasing);
        out
    }

    /// The last step of a stop: every drive released (or given up on).
    pub(super) fn complete_stop(&mut self, now: Monotonic) {
        self.releasing = false;
        self.phase_deadline = None;
        self.phase = Phase::Stopped;
        self.log(now, None, EventKind::Stopped);
        self.publish(now);
    }

    /// Earliest time [`Master::poll_into`] must be called.
    pub fn next_deadline(&self) -> Option<Monotonic> {
        let fault_stop = (self.opts.unattended && self.phase == Phase::Fault && !self.bus_off)
            .then(|| self.fault_at.map(|t| t + self.opts.fault_quick_stop_us))
            .flatten();
        [
            self.sdo.next_deadline(),
            self.hb.next_deadline(),
            self.hb_out.as_ref().and_then(|h| h.next_deadline()),
            self.sync.as_ref().map(|s| s.next_deadline()),
            self.phase_deadline,
            (!self.cycle_done).then(|| self.cycle_sync_at + self.late_after()),
            fault_stop,
            self.nodes.iter().filter_map(|n| n.sdo_resume_at).min(),
        ]
        .into_iter()
        .flatten()
        .min()
    }

    fn late_after(&self) -> Micros {
        self.cfg.bus.sync_period_us as Micros * 3 / 4
    }

    pub(super) fn node_index(&self, id: u8) -> Option<usize> {
        self.nodes.iter().position(|n| n.id.get() == id)
    }

    /// Time-driven work: SYNC, heartbeats, timeouts, late cycles, phase deadlines, the
    /// unattended stop after a fault. The frames to send are appended to `out`, a buffer the
    /// caller owns and reuses (as smoltcp's interfaces take theirs): once it has grown to a
    /// cycle's frames, a running cycle allocates nothing (tests/alloc_free.rs).
    pub fn poll_into(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        let step = self.sdo.poll(now);
        self.on_sdo_step(step, now, out);
        self.resume_sdo(now, out);
        for ev in self.hb.poll(now) {
            if let HeartbeatEvent::Timeout { node, .. } = ev {
                if !matches!(self.phase, Phase::Stopped | Phase::Idle) && !self.releasing {
                    self.enter_fault(
                        now,
                        Fault::HeartbeatLost {
                            node: node.get(),
                            timeout_ms: Self::heartbeat_timeout_ms(&self.cfg),
                            also: Vec::new(),
                        },
                    );
                } else {
                    // After the stop began (the fault's own unattended stop included): only
                    // named, when it belongs to a latched watchdog fault.
                    self.note_silent(now, node.get());
                }
            }
        }
        if let Some(h) = self.hb_out.as_mut() {
            if let Some(f) = h.poll(now, NmtState::Operational) {
                out.push(f);
            }
        }
        if let Some(d) = self.phase_deadline {
            if now >= d {
                self.phase_deadline = None;
                self.on_phase_timeout(now);
            }
        }
        if self.opts.unattended
            && self.phase == Phase::Fault
            && !self.bus_off
            && self
                .fault_at
                .is_some_and(|t| now >= t + self.opts.fault_quick_stop_us)
        {
            // Nobody will reset the fault: finish the stop it began. The drives have had
            // quick stop for the quick-stop time; disable, pre-operational, release.
            out.extend(self.finish_stop(now));
            return;
        }
        if !self.cycle_done && now >= self.cycle_sync_at + self.late_after() {
            self.finish_cycle(now, out);
        }
        if let Some(sync) = self.sync.as_mut() {
            let due = sync.next_deadline();
            if let Some(f) = sync.poll(now) {
                self.lateness.record(due, now);
                self.stats.sync_lateness = self.lateness.stats();
                if !self.cycle_done {
                    self.finish_cycle(now, out);
                }
                out.push(f);
                self.stats.cycles += 1;
                self.cycle_sync_at = now;
                self.cycle_done = false;
                for n in &mut self.nodes {
                    n.fresh = false;
                }
            }
        }
    }

    fn on_phase_timeout(&mut self, now: Monotonic) {
        match self.phase {
            Phase::Booting => {
                let missing = self
                    .nodes
                    .iter()
                    .filter(|n| n.phase == NodePhase::WaitBootUp)
                    .map(|n| n.id.get())
                    .collect();
                self.enter_fault(
                    now,
                    Fault::BootTimeout {
                        missing,
                        timeout_ms: self.cfg.bus.boot_timeout_ms,
                    },
                );
            }
            Phase::Enabling | Phase::Recovering => {
                let nodes = self
                    .nodes
                    .iter()
                    .filter(|n| n.phase != NodePhase::Enabled)
                    .map(|n| (n.id.get(), n.statusword))
                    .collect();
                self.enter_fault(
                    now,
                    Fault::EnableTimeout {
                        nodes,
                        timeout_ms: (self.opts.enable_timeout_us / 1000) as u32,
                    },
                );
            }
            Phase::Stopping if self.releasing => {
                let nodes = self
                    .nodes
                    .iter()
                    .filter(|n| matches!(n.phase, NodePhase::Sdo { .. }))
                    .map(|n| n.id.get())
                    .collect();
                for i in 0..self.nodes.len() {
                    let id = self.nodes[i].id.get();
                    if matches!(self.nodes[i].phase, NodePhase::Sdo { .. }) {
                        let _ = self
                            .sdo
                            .cancel(id, crate::canopen::abort::AbortCode::Timeout);
                        self.nodes[i].phase = NodePhase::Configured;
                    }
                }
                self.log(now, None, EventKind::ReleaseTimeout { nodes });
                self.complete_stop(now);
            }
            _ => {}
        }
    }

    /// Handles one received frame, appending the frames it causes to `out` (a buffer the
    /// caller owns, as for [`Master::poll_into`]): the last TPDO1 of a cycle appends the
    /// cycle's RPDOs.
    pub fn handle_into(&mut self, frame: &CanFrame, now: Monotonic, out: &mut Vec<CanFrame>) {
        if self.bus_off {
            // A controller that receives is on the bus again (not every driver reports the
            // restart).
            self.bus_returned(
                now,
                "a frame was received: the CAN controller is back on the bus",
            );
        }
        match CobKind::classify(frame.id()) {
            CobKind::Heartbeat(node) => self.on_heartbeat(frame, node, now, out),
            CobKind::SdoTx(_) => {
                let step = self.sdo.handle(frame, now);
                self.on_sdo_step(step, now, out);
            }
            CobKind::Tpdo(1, node) => self.on_tpdo1(frame, node, now, out),
            CobKind::Tpdo(2, node) => self.on_tpdo2(frame, node, now),
            CobKind::Emcy(node) => self.on_emcy(frame, node, now),
            CobKind::Nmt | CobKind::Sync | CobKind::Rpdo(..) | CobKind::SdoRx(_) => {
                // Another master's traffic or our own echo: not ours to answer.
            }
            other => {
                // A frame of no service this master uses (a foreign device, a flood on a
                // high-priority id): a foreign frame, counted, and an event at most once a
                // second with the count of the rest, so a flood cannot flood the log too.
                self.stats.protocol_errors += 1;
                self.stats.bus_conditions += 1;
                self.report_bus(
                    BusCondition::ForeignFrame,
                    format!("foreign frame {frame} ({other:?})"),
                    now,
                );
            }
        }
    }

    /// A condition the bus reported (a SocketCAN error frame decoded by `bus`, a receive
    /// overflow, a frame the core cannot represent). The policy:
    ///
    /// - **bus-off**: a fault ([`Fault::BusOff`]) in every phase but Idle and Stopped. While
    ///   the bus is off nothing reaches the drives; once it returns (a restart report, or any
    ///   frame received) the fault's quick stop goes out with the next cycle, and an
    ///   unattended run counts its `fault_quick_stop_ms` from then, not from the bus-off.
    /// - **restarted / back to error-active**: an event; the bus is back.
    /// - **error warning, error passive, RX/TX overflow, lost arbitration, no ACK, protocol
    ///   violations, transceiver, foreign frames**: an event and a counter, nothing else.
    ///   What they cost the arm shows up as missing TPDOs and lost heartbeats, which have
    ///   watchdogs and limits of their own.
    ///
    /// Every condition is counted in [`Stats`]; events are at most one per kind per second,
    /// each carrying how many of its kind were not reported in between.
    pub fn bus_condition(&mut self, kind: &BusErrorKind, now: Monotonic) {
        for c in BusCondition::of(kind) {
            self.stats.bus_conditions += 1;
            match c {
                BusCondition::BusOff => {
                    self.stats.bus_off += 1;
                    self.bus_off = true;
                    self.log(
                        now,
                        None,
                        EventKind::Bus {
                            condition: c,
                            text: kind.to_string(),
                            repeats: 0,
                        },
                    );
                    if !matches!(self.phase, Phase::Idle | Phase::Stopped) {
                        self.enter_fault(now, Fault::BusOff);
                    }
                }
                BusCondition::Restarted | BusCondition::ErrorActive if self.bus_off => {
                    self.bus_returned(now, &kind.to_string());
                }
                _ => {
                    if let BusErrorKind::RxOverflow { dropped } = kind {
                        self.stats.rx_lost += dropped;
                    }
                    self.report_bus(c, kind.to_string(), now);
                }
            }
        }
    }

    /// A frame of the master's the transmit queue had no room for (the driver's short retry
    /// ran out): counted and reported, never resent — the next cycle sends fresh targets, and
    /// a lost SYNC or RPDO is what the drives' and the master's watchdogs are for.
    pub fn send_failed(&mut self, frame: &CanFrame, now: Monotonic) {
        self.stats.tx_dropped += 1;
        self.report_bus(
            BusCondition::TxQueueFull,
            format!("transmit queue full: {frame} not sent"),
            now,
        );
    }

    /// True while the controller is bus-off (reported, not yet back).
    pub fn is_bus_off(&self) -> bool {
        self.bus_off
    }

    fn bus_returned(&mut self, now: Monotonic, text: &str) {
        self.bus_off = false;
        self.log(
            now,
            None,
            EventKind::Bus {
                condition: BusCondition::Restarted,
                text: text.to_string(),
                repeats: 0,
            },
        );
        if self.phase == Phase::Fault {
            // The quick stop the fault commands reaches the drives only from now on.
            self.fault_at = Some(now);
        }
    }

    fn report_bus(&mut self, condition: BusCondition, text: String, now: Monotonic) {
        let (last, repeats) = &mut self.bus_reported[condition as usize];
        if last.is_some_and(|t| now < t + 1_000_000) {
            *repeats += 1;
            return;
        }
        let kind = EventKind::Bus {
            condition,
            text,
            repeats: std::mem::take(repeats),
        };
        *last = Some(now);
        self.log(now, None, kind);
    }

    /// Counts and logs a frame that could not be used.
    fn protocol_error(
        &mut self,
        now: Monotonic,
        node: Option<u8>,
        frame: &CanFrame,
        reason: String,
    ) {
        self.stats.protocol_errors += 1;
        let frame = frame.to_string();
        self.log(now, node, EventKind::ProtocolError { frame, reason });
    }

    fn known(&mut self, node: NodeId, frame: &CanFrame, now: Monotonic) -> Option<usize> {
        let i = self.node_index(node.get());
        if i.is_none() {
            self.stats.protocol_errors += 1;
            self.log(
                now,
                Some(node.get()),
                EventKind::UnknownNode {
                    frame: frame.to_string(),
                },
            );
        }
        i
    }

    fn on_heartbeat(
        &mut self,
        frame: &CanFrame,
        node: NodeId,
        now: Monotonic,
        out: &mut Vec<CanFrame>,
    ) {
        let Some(i) = self.known(node, frame, now) else {
            return;
        };
        match self.hb.on_frame(frame, now) {
            Ok(Some(HeartbeatEvent::BootUp(_))) => self.on_boot_up(i, now, out),
            Ok(Some(HeartbeatEvent::Resumed { node, state })) => self.log(
                now,
                Some(node.get()),
                EventKind::HeartbeatResumed {
                    state: format!("{state:?}"),
                },
            ),
            Ok(Some(HeartbeatEvent::StateChanged { node, from, to })) => self.log(
                now,
                Some(node.get()),
                EventKind::NmtState {
                    from: format!("{from:?}"),
                    to: format!("{to:?}"),
                },
            ),
            Ok(_) => {}
            Err(e) => {
                self.protocol_error(
                    now,
                    Some(node.get()),
                    frame,
                    format!("malformed heartbeat: {e}"),
                );
            }
        }
    }

    fn on_boot_up(&mut self, i: usize, now: Monotonic, out: &mut Vec<CanFrame>) {
        let id = self.nodes[i].id.get();
        // Back at its power-on heartbeat period until configured again.
        self.hb.set_timeout(self.nodes[i].id, self.hb_boot_ms[i]);
        match self.phase {
            Phase::Booting => {
                self.log(now, Some(id), EventKind::BootUp);
                self.begin_sdo(i, now, out);
                if self.nodes.iter().all(|n| n.phase != NodePhase::WaitBootUp) {
                    self.phase = Phase::Configuring;
                    self.phase_deadline = None;
                    self.log(now, None, EventKind::AllBooted);
                }
            }
            Phase::Configuring => {
                self.log(now, Some(id), EventKind::BootUpDuringConfiguration);
                self.begin_sdo(i, now, out);
            }
            Phase::Running | Phase::Enabling | Phase::Recovering => {
                let t = self.control_time(now).unwrap_or(0.0);
                self.ctl.hold(t);
                self.log(now, Some(id), EventKind::DriveRebooted);
                self.nodes[i].seq.reset();
                self.nodes[i].statusword = None;
                self.nodes[i].consecutive_missing = 0;
                self.begin_sdo(i, now, out);
                if self.phase == Phase::Running {
                    self.phase = Phase::Recovering;
                }
            }
            Phase::Idle | Phase::Fault | Phase::Stopping | Phase::Stopped | Phase::Disabled => {
                self.log(now, Some(id), EventKind::BootUpIgnored);
            }
        }
    }

    /// A node finished its SDO plan (configuration, or reconfiguration after a reboot).
    pub(super) fn on_configured(&mut self, i: usize, now: Monotonic, out: &mut Vec<CanFrame>) {
        let id = self.nodes[i].id;
        match self.phase {
            Phase::Configuring if self.nodes.iter().all(|n| n.phase == NodePhase::Configured) => {
                out.push(NmtCommand::broadcast(NmtCommandKind::Start).encode());
                for n in &mut self.nodes {
                    n.phase = NodePhase::Started;
                }
                self.hb_out = Some(HeartbeatProducer::new(
                    NodeId::new(self.cfg.bus.master_node_id).expect("validated"),
                    self.cfg.bus.master_heartbeat_ms,
                    now,
                ));
                self.sync = Some(
                    SyncProducer::new(self.cfg.bus.sync_period_us as Micros, 0, now)
                        .expect("validated period"),
                );
                self.phase = Phase::Enabling;
                self.phase_deadline = Some(now + self.opts.enable_timeout_us);
                self.log(
                    now,
                    None,
                    EventKind::Started {
                        sync_period_us: self.cfg.bus.sync_period_us,
                    },
                );
            }
            Phase::Recovering => {
                out.push(NmtCommand::to_node(NmtCommandKind::Start, id).encode());
                self.nodes[i].phase = NodePhase::Started;
                self.phase_deadline = Some(now + self.opts.enable_timeout_us);
                self.log(now, Some(id.get()), EventKind::NodeStarted);
            }
            _ => {}
        }
    }

    fn on_tpdo1(
        &mut self,
        frame: &CanFrame,
        node: NodeId,
        now: Monotonic,
        out: &mut Vec<CanFrame>,
    ) {
        let Some(i) = self.known(node, frame, now) else {
            return;
        };
        match self.layouts[i].tx.decode(node.get(), frame) {
            Ok(t) => {
                if self.cycle_done {
                    self.stats.tpdo_late += 1;
                }
                self.nodes[i].tpdo = Some(t);
                self.nodes[i].fresh = true;
                self.nodes[i].consecutive_missing = 0;
                if !self.cycle_done
                    && self.nodes.iter().all(|n| {
                        n.fresh || !matches!(n.phase, NodePhase::Started | NodePhase::Enabled)
                    })
                {
                    self.stats.complete_cycles += 1;
                    self.finish_cycle(now, out);
                }
            }
            Err(e) => {
                self.protocol_error(now, Some(node.get()), frame, e.to_string());
            }
        }
    }

    fn on_tpdo2(&mut self, frame: &CanFrame, node: NodeId, now: Monotonic) {
        let Some(i) = self.known(node, frame, now) else {
            return;
        };
        match self.layouts[i].status.decode(node.get(), frame) {
            Ok(t) => {
                let prev = self.nodes[i].statusword.replace(t.statusword);
                let st = DriveState::from_statusword(t.statusword);
                if prev.map(DriveState::from_statusword) != Some(st) {
                    self.log(
                        now,
                        Some(node.get()),
                        EventKind::DriveState {
                            statusword: t.statusword,
                            state: st.map(|s| format!("{s:?}")),
                            mode: t.mode,
                            error_code: t.error_code,
                        },
                    );
                }
                // In CSP bit 11 says the drive no longer follows the streamed target (clamped
                // to 0x607D or 0x607F, or its torque cut at 0x6080). In CST it is the motor-speed
                // limiter alone, which CiA 402 leaves to the drive and whose cause, an overspeed,
                // the supervisor's speed check faults on by itself.
                if self.phase == Phase::Running
                    && self.setup.mode == crate::canopen::cia402::word::ModeOfOperation::CSP
                    && st == Some(DriveState::OperationEnabled)
                    && t.statusword
                        & crate::canopen::cia402::word::statusword::INTERNAL_LIMIT_ACTIVE
                        != 0
                {
                    self.drive_limited(now, node.get(), t.statusword);
                }
                if self.phase == Phase::Running && st != Some(DriveState::OperationEnabled) {
                    self.enter_fault(
                        now,
                        Fault::LeftOperationEnabled {
                            node: node.get(),
                            statusword: t.statusword,
                            error_code: t.error_code,
                        },
                    );
                }
            }
            Err(e) => {
                self.protocol_error(now, Some(node.get()), frame, e.to_string());
            }
        }
    }

    fn on_emcy(&mut self, frame: &CanFrame, node: NodeId, now: Monotonic) {
        if self.known(node, frame, now).is_none() {
            return;
        }
        self.stats.emcy += 1;
        match Emcy::decode(frame) {
            Ok((_, e)) if e.is_reset() || matches!(self.phase, Phase::Stopped) => self.log(
                now,
                Some(node.get()),
                EventKind::Emcy {
                    code: e.code,
                    register: e.register,
                    description: e.description().to_string(),
                },
            ),
            Ok((_, e)) => self.enter_fault(
                now,
                Fault::Emcy {
                    node: node.get(),
                    code: e.code,
                    register: e.register,
                    description: e.description().to_string(),
                },
            ),
            Err(err) => {
                self.protocol_error(
                    now,
                    Some(node.get()),
                    frame,
                    format!("malformed EMCY: {err}"),
                );
            }
        }
    }

    fn finish_cycle(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        self.cycle_done = true;
        let active = |p: &NodePhase| matches!(p, NodePhase::Started | NodePhase::Enabled);
        let limit = self.cfg.bus.missed_tpdo_limit;
        let mut lost = None;
        let mut at_limit = 0usize;
        let mut missed = Vec::new();
        for n in &mut self.nodes {
            if active(&n.phase) && !n.fresh {
                self.stats.tpdo_missing += 1;
                n.consecutive_missing += 1;
                if n.consecutive_missing == 1 {
                    // The first of a run is logged (the limit, if reached, faults below).
                    missed.push(n.id.get());
                }
                if n.consecutive_missing >= limit {
                    at_limit += 1;
                    if lost.is_none() {
                        lost = Some((n.id.get(), n.consecutive_missing));
                    }
                }
            }
        }
        for id in missed {
            let kind = EventKind::TpdoMissing {
                cycle: self.stats.cycles,
                after_sync_us: now.saturating_since(self.cycle_sync_at),
            };
            self.log(now, Some(id), kind);
        }
        if let Some((node, consecutive)) = lost {
            // Every other node at the limit in the same cycle is named with the first (a
            // Vec only on the way into a fault: a running cycle allocates nothing).
            let also: Vec<u8> = if at_limit > 1 {
                self.nodes
                    .iter()
                    .filter(|n| {
                        active(&n.phase)
                            && !n.fresh
                            && n.consecutive_missing >= limit
                            && n.id.get() != node
                    })
                    .map(|n| n.id.get())
                    .collect()
            } else {
                Vec::new()
            };
            if matches!(
                self.phase,
                Phase::Running | Phase::Enabling | Phase::Stopping | Phase::Disabled
            ) {
                self.enter_fault(
                    now,
                    Fault::TpdoMissing {
                        node,
                        consecutive,
                        limit,
                        also,
                    },
                );
            } else if self.fault.is_some() {
                self.note_silent(now, node);
                for id in also {
                    self.note_silent(now, id);
                }
            }
        }
        // Fixed arrays, not Vecs: the cycle allocates nothing (six joints, as `Measured`).
        let mut tpdos: [Option<TxSample>; 6] = [None; 6];
        let mut fresh = [false; 6];
        for (j, n) in self.nodes.iter().take(6).enumerate() {
            tpdos[j] = n.tpdo;
            fresh[j] = n.fresh;
        }
        let n = self.nodes.len().min(6);
        let mut tx = [self.layouts[0].tx; 6];
        for (t, l) in tx.iter_mut().zip(&self.layouts) {
            *t = l.tx;
        }
        let Some(meas) = codec::measure(&tpdos[..n], &fresh[..n], &self.scaling, &tx[..n]) else {
            // Not every drive has reported yet: keep the drives where they are.
            for (j, n) in self.nodes.iter().enumerate() {
                if active(&n.phase) {
                    // In CSP the position target is the drive's own, where it reported one.
                    let mut m = Measured::default();
                    if let Some(t) = n.tpdo {
                        m.theta[j] = self.scaling[j].counts_to_theta(t.position);
                    }
                    out.push(codec::disable_frame(
                        n.id.get(),
                        j,
                        &self.layouts[j].rx,
                        &m,
                        &self.scaling[j],
                    ));
                }
            }
            return;
        };
        self.last_meas = meas;
        if meas.torque_saturated.iter().any(|s| *s) {
            self.stats.torque_sensor_saturated += 1;
        }
        let sync_at = self.cycle_sync_at;
        let phase = self.phase;
        let t0 = *self.t0.get_or_insert(sync_at);
        let t = sync_at.saturating_since(t0) as f64 * 1e-6;
        // Disabled drives get no controller: it re-anchors when they are enabled again.
        let controlling = phase != Phase::Disabled;
        if controlling && !self.started_ctl {
            self.ctl.start(&meas, t);
            self.started_ctl = true;
        }
        let cmd = if controlling {
            self.ctl.step(&meas, t)
        } else {
            DriveCommand::default()
        };
        for reason in self.ctl.take_errors() {
            self.log(now, None, EventKind::Motion { reason });
        }
        if let (Some(reason), Phase::Running) = (&self.ctl.status().controller_fault, phase) {
            let reason = reason.clone();
            self.enter_fault(now, Fault::Controller { reason });
        }
        self.supervise(now, sync_at, &meas, &cmd);
        let phase = self.phase;
        let stop_elapsed = self.stop_at.map(|s| sync_at.saturating_since(s));
        let quick_from = self.opts.stop_hold_us;
        let done_at = self.opts.stop_hold_us + self.opts.quick_stop_us;
        // Controlwords.
        let mut words = [cw::CMD_DISABLE_VOLTAGE; 6];
        let mut all_enabled = true;
        for (j, n) in self.nodes.iter_mut().enumerate() {
            words[j] = match (phase, &n.phase) {
                (Phase::Fault, _) => cw::CMD_QUICK_STOP,
                (Phase::Stopping, _) => {
                    if stop_elapsed.is_some_and(|e| e >= quick_from) {
                        cw::CMD_QUICK_STOP
                    } else {
                        cw::CMD_ENABLE_OPERATION
                    }
                }
                (Phase::Disabled, _) => cw::CMD_DISABLE_VOLTAGE,
                (_, NodePhase::Started) | (_, NodePhase::Enabled) => match n.statusword {
                    Some(sw) => {
                        let (w, p) = n.seq.step(sw, now);
                        if p == Progress::Reached {
                            n.phase = NodePhase::Enabled;
                        } else {
                            all_enabled = false;
                        }
                        w
                    }
                    None => {
                        all_enabled = false;
                        cw::CMD_SHUTDOWN
                    }
                },
                _ => {
                    all_enabled = false;
                    continue;
                }
            };
        }
        let quiet = matches!(phase, Phase::Fault | Phase::Disabled);
        // While stopping the bridge's limit is lowered (`safety.stop_torque_limit_fraction`):
        // a hold needs its gravity torque, not the full limit.
        let stop_fraction = if phase == Phase::Stopping {
            self.cfg.safety.stop_torque_limit_fraction
        } else {
            1.0
        };
        for (j, n) in self.nodes.iter().enumerate() {
            if !active(&n.phase) {
                continue;
            }
            out.push(codec::encode_targets(
                n.id.get(),
                words[j],
                j,
                &self.layouts[j].rx,
                &cmd,
                &meas,
                self.cfg.joints[j].torque_limit * stop_fraction,
                &self.scaling[j],
                quiet,
            ));
        }
        match phase {
            Phase::Enabling | Phase::Recovering if all_enabled => {
                self.phase = Phase::Running;
                self.phase_deadline = None;
                self.log(now, None, EventKind::Running);
            }
            Phase::Stopping if !self.releasing && stop_elapsed.is_some_and(|e| e >= done_at) => {
                match self.stop_target {
                    StopTarget::Stopped => out.extend(self.finish_stop(now)),
                    StopTarget::Disabled => {
                        self.phase = Phase::Disabled;
                        self.stop_at = None;
                        self.started_ctl = false;
                        self.log(now, None, EventKind::Disabled);
                    }
                }
            }
            _ => {}
        }
        self.publish(sync_at);
    }

    /// Builds this cycle's [`Telemetry`] and publishes it.
    fn publish(&mut self, at_us: Monotonic) {
        let status = self.ctl.status();
        let tel = &mut self.telemetry;
        tel.seq += 1;
        tel.at_us = at_us;
        tel.phase = self.phase;
        tel.stats.clone_from(&self.stats);
        if tel.fault != self.fault {
            tel.fault.clone_from(&self.fault);
        }
        for (j, n) in self.nodes.iter().enumerate() {
            let m = &self.last_meas;
            tel.joints[j] = JointTelemetry {
                q: status.estimate.q[j],
                qd: status.estimate.qd[j],
                theta: m.theta[j],
                tau: m.tau[j],
                tau_m: m.tau_m[j],
                isq: m.isq[j],
                q_ref: status.reference.q[j],
                qd_ref: status.reference.qd[j],
                torque_cmd: status.torque[j],
                saturated: status.saturated[j],
                statusword: n.statusword,
                state: n.statusword.and_then(DriveState::from_statusword),
            };
        }
        tel.motion.clone_from(status);
        self.slot.publish(tel);
    }

    /// Which drive setup the controller requested.
    pub fn setup(&self) -> &DriveSetup {
        &self.setup
    }

    /// Why the drives cannot run this controller (their EDS lacks what it needs), when that is
    /// so: a caller that opens a bus refuses the run with it first.
    pub fn refusal(&self) -> Option<&str> {
        self.refused.as_ref().map(|(_, r)| r.as_str())
    }

    /// Each drive's cyclic layout, in joint order.
    pub fn layouts(&self) -> &[CycleLayout] {
        &self.layouts
    }

    /// The bus budget of the drives' layouts.
    pub fn budget(&self) -> super::budget::Budget {
        super::budget::compute_layouts(&self.cfg, &self.layouts)
    }
}

/// The master as any driver runs it: the virtual clock ([`crate::harness::lockstep`]) or the
/// tokio driver (through [`crate::bridge::service`]).
impl crate::driver::Peer for Master {
    fn handle_into(&mut self, frame: &CanFrame, now: Monotonic, out: &mut Vec<CanFrame>) {
        Master::handle_into(self, frame, now, out)
    }
    fn poll_into(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        Master::poll_into(self, now, out)
    }
    fn next_deadline(&self) -> Option<Monotonic> {
        Master::next_deadline(self)
    }
    fn bus_condition(&mut self, kind: &BusErrorKind, now: Monotonic) {
        Master::bus_condition(self, kind, now)
    }
    fn send_failed(&mut self, frame: &CanFrame, now: Monotonic) {
        Master::send_failed(self, frame, now)
    }
    fn finished(&self) -> bool {
        self.phase() == Phase::Stopped
    }
    fn awaited_by(&self) -> Option<Monotonic> {
        self.tpdos_due_by()
    }
}
