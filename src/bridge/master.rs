//! The CANopen master as a pure state machine: boot, configure, enable, cycle, watchdogs, stop.
//!
//! It is fed received frames and a monotonic time and returns frames to send; the async shell
//! (`bridge::service`) and the lock-step simulator (`bridge::sim`) both drive this same code, so a
//! simulated run exchanges exactly the frames a real one does.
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
//! Operation enabled quick-stops every drive and latches a fault that a person must reset.

use super::pdo_map::{rpdo1, rpdo2, Tpdo1, Tpdo2};
use super::plan::{plan, DriveSetup, SdoStep};
use crate::canopen::cia402::sequencer::{Progress, Sequencer};
use crate::canopen::cia402::word::{controlword as cw, DriveState};
use crate::canopen::emcy::Emcy;
use crate::canopen::heartbeat::{
    ConsumerEntry, HeartbeatConsumer, HeartbeatEvent, HeartbeatProducer,
};
use crate::canopen::nmt::{NmtCommand, NmtCommandKind, NmtState};
use crate::canopen::sdo::client::{ClientConfig, ClientStep, Outcome, SdoClient};
use crate::canopen::sync::SyncProducer;
use crate::canopen::{CanFrame, CobKind, Micros, NodeId};
use crate::config::Config;
use crate::units::DriveScaling;
use serde::Serialize;

/// Measurements of one cycle in SI units, as decoded from the drives' TPDO1.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Measured {
    /// Motor angle in link units θ = motor angle / N, rad.
    pub theta: [f64; 6],
    /// q-axis current, A.
    pub isq: [f64; 6],
    /// Motor torque τm = 1.5·np·Ψf·isq, N·m (motor side).
    pub tau_m: [f64; 6],
    /// Joint torque from the drive's sensor, N·m (link side).
    pub tau: [f64; 6],
    /// Which joints delivered fresh data this cycle.
    pub fresh: [bool; 6],
}

/// What the controller asks of the drives this cycle (link-side SI).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DriveCommand {
    /// CST target torque, N·m link side (τm·N, or τd when the drive's torque loop is on).
    pub torque: [f64; 6],
    /// CSP: target motor angle in link units, rad; and the torque offset, N·m.
    pub position: Option<([f64; 6], [f64; 6])>,
}

/// The controller as the master sees it. Implemented by `control` adapters.
pub trait CycleController {
    /// Drive configuration this controller needs (mode, drive torque loop, CSP gains).
    fn setup(&self) -> DriveSetup;
    /// Called once with the first complete measurement, before enabling: the controller
    /// anchors its reference here (hold the pose found) so the first command is bumpless.
    fn start(&mut self, meas: &Measured, t: f64);
    /// One cycle: measurement at SYNC time `t` (s since start) → command.
    fn step(&mut self, meas: &Measured, t: f64) -> DriveCommand;
    /// Freeze the reference where it is (reboot recovery, stop request).
    fn hold(&mut self, t: f64);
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
    /// Stop requested: holding, then quick stop and disable.
    Stopping,
    /// Drives disabled and pre-operational.
    Stopped,
    /// A fault stopped the arm; [`Master::reset_fault`] is needed.
    Fault,
}

#[derive(Debug, Clone, PartialEq)]
enum NodePhase {
    WaitBootUp,
    Sdo { idx: usize, busy: bool },
    Configured,
    Started,
    Enabled,
}

#[derive(Debug)]
struct NodeCtl {
    id: NodeId,
    phase: NodePhase,
    plan: Vec<SdoStep>,
    retries: u32,
    seq: Sequencer,
    statusword: Option<u16>,
    tpdo: Option<Tpdo1>,
    fresh: bool,
    consecutive_missing: u32,
}

/// Something the master did or saw, for the log.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Event {
    /// Time, µs.
    pub at: Micros,
    /// Node concerned, if any.
    pub node: Option<u8>,
    /// What happened.
    pub text: String,
    /// True for faults and protocol errors.
    pub error: bool,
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
}

/// The master.
pub struct Master {
    cfg: Config,
    scaling: Vec<DriveScaling>,
    nodes: Vec<NodeCtl>,
    sdo: SdoClient,
    hb: HeartbeatConsumer,
    hb_out: Option<HeartbeatProducer>,
    sync: Option<SyncProducer>,
    phase: Phase,
    phase_deadline: Option<Micros>,
    ctl: Box<dyn CycleController>,
    setup: DriveSetup,
    started_ctl: bool,
    t0: Option<Micros>,
    cycle_sync_at: Micros,
    cycle_done: bool,
    events: Vec<Event>,
    stats: Stats,
    fault: Option<String>,
    last_meas: Measured,
    stop_at: Option<Micros>,
    /// The drives are disabled and pre-operational; their heartbeat consumers of this master
    /// are being switched off over SDO before the master leaves the bus.
    releasing: bool,
}

const ENABLE_TIMEOUT_US: Micros = 2_000_000;
/// How long a stop waits for the drives to confirm their heartbeat-consumer release.
const RELEASE_TIMEOUT_US: Micros = 500_000;

impl Master {
    /// A master for the configured drives with a controller.
    pub fn new(cfg: &Config, ctl: Box<dyn CycleController>) -> Self {
        let setup = ctl.setup();
        let nodes = cfg
            .joints
            .iter()
            .enumerate()
            .map(|(j, jc)| NodeCtl {
                id: NodeId::new(jc.node_id).expect("validated config"),
                phase: NodePhase::WaitBootUp,
                plan: plan(cfg, j, &setup),
                retries: 0,
                seq: Sequencer::new(ENABLE_TIMEOUT_US),
                statusword: None,
                tpdo: None,
                fresh: false,
                consecutive_missing: 0,
            })
            .collect();
        let mut hb = HeartbeatConsumer::new();
        let timeout_ms =
            (cfg.bus.drive_heartbeat_ms as f64 * cfg.bus.heartbeat_timeout_factor).round() as u16;
        for jc in &cfg.joints {
            hb.add(ConsumerEntry {
                node: NodeId::new(jc.node_id).expect("validated"),
                time_ms: timeout_ms,
            });
        }
        Self {
            scaling: cfg.joints.iter().map(DriveScaling::of_joint).collect(),
            cfg: cfg.clone(),
            nodes,
            sdo: SdoClient::with_config(ClientConfig {
                timeout: cfg.bus.sdo_timeout_ms as Micros * 1000,
                ..ClientConfig::default()
            }),
            hb,
            hb_out: None,
            sync: None,
            phase: Phase::Idle,
            phase_deadline: None,
            ctl,
            setup,
            started_ctl: false,
            t0: None,
            cycle_sync_at: 0,
            cycle_done: true,
            events: Vec::new(),
            stats: Stats::default(),
            fault: None,
            last_meas: Measured::default(),
            stop_at: None,
            releasing: false,
        }
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The latched fault, if any.
    pub fn fault(&self) -> Option<&str> {
        self.fault.as_deref()
    }

    /// Counters.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// The last measurement.
    pub fn measured(&self) -> &Measured {
        &self.last_meas
    }

    /// Seconds since the controller started (None before).
    pub fn control_time(&self, now: Micros) -> Option<f64> {
        self.t0.map(|t0| now.saturating_sub(t0) as f64 * 1e-6)
    }

    /// Last statusword of each node.
    pub fn statuswords(&self) -> Vec<Option<u16>> {
        self.nodes.iter().map(|n| n.statusword).collect()
    }

    /// Takes the events logged since the last call.
    pub fn drain_events(&mut self) -> Vec<Event> {
        std::mem::take(&mut self.events)
    }

    fn log(&mut self, at: Micros, node: Option<u8>, text: impl Into<String>, error: bool) {
        self.events.push(Event {
            at,
            node,
            text: text.into(),
            error,
        });
    }

    /// Starts the boot: NMT reset communication to all nodes.
    pub fn start(&mut self, now: Micros) -> Vec<CanFrame> {
        self.phase = Phase::Booting;
        self.phase_deadline = Some(now + self.cfg.bus.boot_timeout_ms as Micros * 1000);
        for n in &mut self.nodes {
            n.phase = NodePhase::WaitBootUp;
        }
        self.log(
            now,
            None,
            "NMT reset communication (all nodes); waiting for boot-ups",
            false,
        );
        vec![NmtCommand::broadcast(NmtCommandKind::ResetCommunication).encode()]
    }

    /// Asks for a controlled stop: hold, quick stop, disable, pre-operational.
    pub fn request_stop(&mut self, now: Micros) -> Vec<CanFrame> {
        match self.phase {
            Phase::Running | Phase::Recovering | Phase::Enabling => {
                let t = self.control_time(now).unwrap_or(0.0);
                self.ctl.hold(t);
                self.phase = Phase::Stopping;
                self.stop_at = Some(now);
                self.log(
                    now,
                    None,
                    "stop requested: holding, then quick stop and disable",
                    false,
                );
                Vec::new()
            }
            Phase::Stopped => Vec::new(),
            _ => self.finish_stop(now),
        }
    }

    /// Clears a latched fault and boots again from the start.
    pub fn reset_fault(&mut self, now: Micros) -> Vec<CanFrame> {
        if self.phase != Phase::Fault {
            return Vec::new();
        }
        let was = self.fault.take().unwrap_or_default();
        self.log(
            now,
            None,
            format!("fault reset by operator (was: {was})"),
            false,
        );
        self.sync = None;
        self.started_ctl = false;
        self.t0 = None;
        for n in &mut self.nodes {
            n.seq.reset();
            n.consecutive_missing = 0;
            n.tpdo = None;
        }
        self.start(now)
    }

    fn enter_fault(&mut self, now: Micros, node: Option<u8>, reason: String) {
        if self.phase == Phase::Fault {
            return;
        }
        self.log(
            now,
            node,
            format!("FAULT: {reason}; quick stop of all drives"),
            true,
        );
        self.fault = Some(reason);
        self.phase = Phase::Fault;
    }

    fn finish_stop(&mut self, now: Micros) -> Vec<CanFrame> {
        let mut out = Vec::new();
        for n in &self.nodes {
            out.push(rpdo1(n.id.get(), cw::CMD_DISABLE_VOLTAGE, 0));
        }
        // RPDO1 is synchronous: the drives act on it at the next SYNC, so one more goes out
        // before the drives are put pre-operational (where PDOs are no longer processed).
        if self.sync.is_some() {
            out.push(crate::canopen::sync::Sync { counter: None }.encode());
        }
        out.push(NmtCommand::broadcast(NmtCommandKind::EnterPreOperational).encode());
        self.sync = None;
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
        self.releasing = true;
        self.phase_deadline = Some(now + RELEASE_TIMEOUT_US);
        for i in booted {
            self.nodes[i].plan = vec![SdoStep::Write {
                index: 0x1016,
                sub: 1,
                data: 0u32.to_le_bytes().to_vec(),
            }];
            self.nodes[i].retries = 0;
            self.begin_sdo(i, now, &mut out);
        }
        self.log(
            now,
            None,
            "drives disabled, NMT pre-operational; releasing their heartbeat consumers",
            false,
        );
        out
    }

    /// The last step of a stop: every drive released (or given up on).
    fn complete_stop(&mut self, now: Micros) {
        self.releasing = false;
        self.phase_deadline = None;
        self.phase = Phase::Stopped;
        self.log(
            now,
            None,
            "drives disabled, NMT pre-operational; stopped",
            false,
        );
    }

    /// A node's release write completed (or failed: `err`); stops once all have.
    fn on_released(&mut self, i: usize, now: Micros, err: Option<String>) {
        let id = self.nodes[i].id.get();
        self.nodes[i].phase = NodePhase::Configured;
        if let Some(e) = err {
            self.log(
                now,
                Some(id),
                format!("heartbeat consumer not released: {e}"),
                true,
            );
        }
        if !self
            .nodes
            .iter()
            .any(|n| matches!(n.phase, NodePhase::Sdo { .. }))
        {
            self.complete_stop(now);
        }
    }

    /// Earliest time [`Master::poll`] must be called.
    pub fn next_deadline(&self) -> Option<Micros> {
        let mut d = [
            self.sdo.next_deadline(),
            self.hb.next_deadline(),
            self.hb_out.as_ref().and_then(|h| h.next_deadline()),
            self.sync.as_ref().map(|s| s.next_deadline()),
            self.phase_deadline,
            (!self.cycle_done).then(|| self.cycle_sync_at + self.late_after()),
        ];
        d.sort();
        d.into_iter().flatten().next()
    }

    fn late_after(&self) -> Micros {
        self.cfg.bus.sync_period_us as Micros * 3 / 4
    }

    fn node_index(&self, id: u8) -> Option<usize> {
        self.nodes.iter().position(|n| n.id.get() == id)
    }

    /// Time-driven work: SYNC, heartbeats, timeouts, late cycles, phase deadlines.
    pub fn poll(&mut self, now: Micros) -> Vec<CanFrame> {
        let mut out = Vec::new();
        let step = self.sdo.poll(now);
        self.on_sdo_step(step, now, &mut out);
        for ev in self.hb.poll(now) {
            if let HeartbeatEvent::Timeout { node, .. } = ev {
                if self.phase != Phase::Stopped {
                    self.enter_fault(
                        now,
                        Some(node.get()),
                        format!(
                            "heartbeat of node {} lost (no heartbeat for {} ms)",
                            node.get(),
                            (self.cfg.bus.drive_heartbeat_ms as f64
                                * self.cfg.bus.heartbeat_timeout_factor)
                                .round()
                        ),
                    );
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
        if !self.cycle_done && now >= self.cycle_sync_at + self.late_after() {
            self.finish_cycle(now, &mut out);
        }
        if let Some(sync) = self.sync.as_mut() {
            if let Some(f) = sync.poll(now) {
                if !self.cycle_done {
                    self.finish_cycle(now, &mut out);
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
        out
    }

    fn on_phase_timeout(&mut self, now: Micros) {
        match self.phase {
            Phase::Booting => {
                let missing: Vec<String> = self
                    .nodes
                    .iter()
                    .filter(|n| n.phase == NodePhase::WaitBootUp)
                    .map(|n| n.id.get().to_string())
                    .collect();
                self.enter_fault(
                    now,
                    None,
                    format!(
                        "boot-up timeout after {} ms: no boot-up from node(s) {}",
                        self.cfg.bus.boot_timeout_ms,
                        missing.join(", ")
                    ),
                );
            }
            Phase::Enabling | Phase::Recovering => {
                let slow: Vec<String> = self
                    .nodes
                    .iter()
                    .filter(|n| n.phase != NodePhase::Enabled)
                    .map(|n| {
                        format!(
                            "{} (statusword {})",
                            n.id.get(),
                            n.statusword.map_or("none".into(), |s| format!("0x{s:04X}"))
                        )
                    })
                    .collect();
                self.enter_fault(
                    now,
                    None,
                    format!(
                        "drives not in Operation enabled within {} s: node(s) {}",
                        ENABLE_TIMEOUT_US / 1_000_000,
                        slow.join(", ")
                    ),
                );
            }
            Phase::Stopping if self.releasing => {
                let late: Vec<String> = self
                    .nodes
                    .iter()
                    .filter(|n| matches!(n.phase, NodePhase::Sdo { .. }))
                    .map(|n| n.id.get().to_string())
                    .collect();
                self.log(
                    now,
                    None,
                    format!(
                        "no confirmation of the heartbeat-consumer release from node(s) {}",
                        late.join(", ")
                    ),
                    true,
                );
                self.complete_stop(now);
            }
            _ => {}
        }
    }

    /// Handles one received frame.
    pub fn handle(&mut self, frame: &CanFrame, now: Micros) -> Vec<CanFrame> {
        let mut out = Vec::new();
        match CobKind::classify(frame.id()) {
            CobKind::Heartbeat(node) => self.on_heartbeat(frame, node, now, &mut out),
            CobKind::SdoTx(_) => {
                let step = self.sdo.handle(frame, now);
                self.on_sdo_step(step, now, &mut out);
            }
            CobKind::Tpdo(1, node) => self.on_tpdo1(frame, node, now, &mut out),
            CobKind::Tpdo(2, node) => self.on_tpdo2(frame, node, now),
            CobKind::Emcy(node) => self.on_emcy(frame, node, now),
            CobKind::Nmt | CobKind::Sync | CobKind::Rpdo(..) | CobKind::SdoRx(_) => {
                // Another master's traffic or our own echo: not ours to answer.
            }
            other => {
                self.stats.protocol_errors += 1;
                self.log(
                    now,
                    None,
                    format!("unexpected frame {frame} ({other:?})"),
                    true,
                );
            }
        }
        out
    }

    fn known(&mut self, node: NodeId, frame: &CanFrame, now: Micros) -> Option<usize> {
        let i = self.node_index(node.get());
        if i.is_none() {
            self.stats.protocol_errors += 1;
            self.log(
                now,
                Some(node.get()),
                format!(
                    "frame {frame} from unknown node {} (not in the configuration)",
                    node.get()
                ),
                true,
            );
        }
        i
    }

    fn on_heartbeat(
        &mut self,
        frame: &CanFrame,
        node: NodeId,
        now: Micros,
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
                format!("heartbeat resumed ({state:?})"),
                false,
            ),
            Ok(Some(HeartbeatEvent::StateChanged { node, from, to })) => self.log(
                now,
                Some(node.get()),
                format!("NMT state {from:?} -> {to:?}"),
                false,
            ),
            Ok(_) => {}
            Err(e) => {
                self.stats.protocol_errors += 1;
                self.log(
                    now,
                    Some(node.get()),
                    format!("malformed heartbeat {frame}: {e}"),
                    true,
                );
            }
        }
    }

    fn on_boot_up(&mut self, i: usize, now: Micros, out: &mut Vec<CanFrame>) {
        let id = self.nodes[i].id.get();
        match self.phase {
            Phase::Booting => {
                self.log(now, Some(id), "boot-up received", false);
                self.begin_sdo(i, now, out);
                if self.nodes.iter().all(|n| n.phase != NodePhase::WaitBootUp) {
                    self.phase = Phase::Configuring;
                    self.phase_deadline = None;
                    self.log(now, None, "all nodes booted; configuring over SDO", false);
                }
            }
            Phase::Configuring => {
                self.log(
                    now,
                    Some(id),
                    "boot-up again during configuration: restarting its configuration",
                    false,
                );
                self.begin_sdo(i, now, out);
            }
            Phase::Running | Phase::Enabling | Phase::Recovering => {
                let t = self.control_time(now).unwrap_or(0.0);
                self.ctl.hold(t);
                self.log(
                    now,
                    Some(id),
                    "drive rebooted mid-run: reconfiguring it while the others hold",
                    true,
                );
                self.nodes[i].seq.reset();
                self.nodes[i].statusword = None;
                self.nodes[i].consecutive_missing = 0;
                self.begin_sdo(i, now, out);
                if self.phase == Phase::Running {
                    self.phase = Phase::Recovering;
                }
            }
            Phase::Idle | Phase::Fault | Phase::Stopping | Phase::Stopped => {
                self.log(
                    now,
                    Some(id),
                    "boot-up received (ignored in this phase)",
                    false,
                );
            }
        }
    }

    fn begin_sdo(&mut self, i: usize, now: Micros, out: &mut Vec<CanFrame>) {
        let id = self.nodes[i].id.get();
        if self.sdo.is_busy(id) {
            // The node reset under a running transfer: it has forgotten it, so no abort is sent.
            let _ = self
                .sdo
                .cancel(id, crate::canopen::abort::AbortCode::GeneralError);
        }
        self.nodes[i].phase = NodePhase::Sdo {
            idx: 0,
            busy: false,
        };
        self.advance_sdo(i, now, out);
    }

    /// Starts the node's next SDO step, or finishes its configuration.
    fn advance_sdo(&mut self, i: usize, now: Micros, out: &mut Vec<CanFrame>) {
        let NodePhase::Sdo { idx, busy: false } = self.nodes[i].phase else {
            return;
        };
        let id = self.nodes[i].id.get();
        if idx >= self.nodes[i].plan.len() {
            if self.releasing {
                self.on_released(i, now, None);
                return;
            }
            self.nodes[i].phase = NodePhase::Configured;
            self.log(
                now,
                Some(id),
                format!(
                    "configured and verified ({} SDO transfers)",
                    self.nodes[i].plan.len()
                ),
                false,
            );
            self.on_configured(i, now, out);
            return;
        }
        let r = match &self.nodes[i].plan[idx] {
            SdoStep::Check { index, sub, .. } | SdoStep::Verify { index, sub, .. } => {
                self.sdo.start_upload(id, *index, *sub, now)
            }
            SdoStep::Write { index, sub, data } => {
                self.sdo.start_download(id, *index, *sub, data, now)
            }
        };
        match r {
            Ok(f) => {
                out.push(f);
                self.nodes[i].phase = NodePhase::Sdo { idx, busy: true };
            }
            Err(e) => self.enter_fault(
                now,
                Some(id),
                format!("node {id}: cannot start SDO transfer: {e}"),
            ),
        }
    }

    fn on_sdo_step(&mut self, step: ClientStep, now: Micros, out: &mut Vec<CanFrame>) {
        out.extend(step.frames);
        for c in step.completions {
            let Some(i) = self.node_index(c.node) else {
                continue;
            };
            let NodePhase::Sdo { idx, busy: true } = self.nodes[i].phase else {
                continue;
            };
            let id = c.node;
            let step = self.nodes[i].plan[idx].clone();
            let ok = match (&step, c.result) {
                // A broken exchange (timeout, a stale answer from before a reset) is retried
                // twice; a device's refusal (an abort) is final.
                (_, Err(e)) if !e.is_device_answer() && self.nodes[i].retries < 2 => {
                    self.nodes[i].retries += 1;
                    self.log(
                        now,
                        Some(id),
                        format!("{e}; retrying ({} of 2)", self.nodes[i].retries),
                        true,
                    );
                    self.nodes[i].phase = NodePhase::Sdo { idx, busy: false };
                    self.advance_sdo(i, now, out);
                    continue;
                }
                (_, Err(e)) => Err(e.to_string()),
                (
                    SdoStep::Check {
                        index,
                        sub,
                        what,
                        check,
                    },
                    Ok(Outcome::Upload(data)),
                ) => check
                    .check(&data)
                    .map(|_| ())
                    .map_err(|m| format!("node {id}: 0x{index:04X}:{sub:02X} ({what}): {m}")),
                (
                    SdoStep::Verify {
                        index,
                        sub,
                        data: want,
                    },
                    Ok(Outcome::Upload(got)),
                ) => {
                    if &got == want {
                        Ok(())
                    } else {
                        Err(format!("node {id}: read-back of 0x{index:04X}:{sub:02X} gave {got:02X?}, wrote {want:02X?}"))
                    }
                }
                (SdoStep::Write { .. }, Ok(Outcome::Download)) => Ok(()),
                (_, Ok(o)) => Err(format!("node {id}: unexpected SDO outcome {o:?}")),
            };
            match ok {
                Ok(()) => {
                    self.nodes[i].retries = 0;
                    if let SdoStep::Check {
                        index, sub, what, ..
                    } = step
                    {
                        self.log(
                            now,
                            Some(id),
                            format!("0x{index:04X}:{sub:02X} {what} ok"),
                            false,
                        );
                    }
                    self.nodes[i].phase = NodePhase::Sdo {
                        idx: idx + 1,
                        busy: false,
                    };
                    self.advance_sdo(i, now, out);
                }
                Err(m) if self.releasing => self.on_released(i, now, Some(m)),
                Err(m) => {
                    self.nodes[i].phase = NodePhase::Sdo { idx, busy: false };
                    self.enter_fault(now, Some(id), format!("configuration failed: {m}"));
                }
            }
        }
    }

    fn on_configured(&mut self, i: usize, now: Micros, out: &mut Vec<CanFrame>) {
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
                self.phase_deadline = Some(now + ENABLE_TIMEOUT_US);
                self.log(
                    now,
                    None,
                    format!(
                        "NMT start (all nodes); SYNC every {} us; enabling drives (CiA 402)",
                        self.cfg.bus.sync_period_us
                    ),
                    false,
                );
            }
            Phase::Recovering => {
                out.push(NmtCommand::to_node(NmtCommandKind::Start, id).encode());
                self.nodes[i].phase = NodePhase::Started;
                self.phase_deadline = Some(now + ENABLE_TIMEOUT_US);
                self.log(now, Some(id.get()), "NMT start; enabling", false);
            }
            _ => {}
        }
    }

    fn on_tpdo1(&mut self, frame: &CanFrame, node: NodeId, now: Micros, out: &mut Vec<CanFrame>) {
        let Some(i) = self.known(node, frame, now) else {
            return;
        };
        match Tpdo1::decode(node.get(), frame) {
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
                self.stats.protocol_errors += 1;
                self.log(now, Some(node.get()), e.to_string(), true);
            }
        }
    }

    fn on_tpdo2(&mut self, frame: &CanFrame, node: NodeId, now: Micros) {
        let Some(i) = self.known(node, frame, now) else {
            return;
        };
        match Tpdo2::decode(node.get(), frame) {
            Ok(t) => {
                let prev = self.nodes[i].statusword.replace(t.statusword);
                if prev.map(DriveState::from_statusword)
                    != Some(DriveState::from_statusword(t.statusword))
                {
                    let st = DriveState::from_statusword(t.statusword);
                    self.log(
                        now,
                        Some(node.get()),
                        format!(
                            "statusword 0x{:04X} ({st:?}), mode {}, error code 0x{:04X}",
                            t.statusword, t.mode, t.error_code
                        ),
                        false,
                    );
                }
                if self.phase == Phase::Running
                    && DriveState::from_statusword(t.statusword)
                        != Some(DriveState::OperationEnabled)
                {
                    self.enter_fault(
                        now,
                        Some(node.get()),
                        format!(
                        "node {} left Operation enabled (statusword 0x{:04X}, error code 0x{:04X})",
                        node.get(), t.statusword, t.error_code
                    ),
                    );
                }
            }
            Err(e) => {
                self.stats.protocol_errors += 1;
                self.log(now, Some(node.get()), e.to_string(), true);
            }
        }
    }

    fn on_emcy(&mut self, frame: &CanFrame, node: NodeId, now: Micros) {
        if self.known(node, frame, now).is_none() {
            return;
        }
        self.stats.emcy += 1;
        match Emcy::decode(frame) {
            Ok((_, e)) if e.is_reset() => {
                self.log(now, Some(node.get()), "EMCY error reset (0x0000)", false)
            }
            Ok((_, e)) => {
                let text = format!(
                    "EMCY 0x{:04X} ({}), error register 0x{:02X}",
                    e.code,
                    e.description(),
                    e.register
                );
                if matches!(self.phase, Phase::Stopped) {
                    self.log(now, Some(node.get()), text, true);
                } else {
                    self.enter_fault(
                        now,
                        Some(node.get()),
                        format!("node {}: {text}", node.get()),
                    );
                }
            }
            Err(err) => {
                self.stats.protocol_errors += 1;
                self.log(
                    now,
                    Some(node.get()),
                    format!("malformed EMCY {frame}: {err}"),
                    true,
                );
            }
        }
    }

    /// Builds the cycle's measurement from the latest TPDO1s.
    fn measure(&mut self) -> Option<Measured> {
        let mut m = Measured::default();
        for (j, n) in self.nodes.iter().enumerate() {
            let t = n.tpdo?;
            let s = &self.scaling[j];
            m.theta[j] = s.counts_to_theta(t.position);
            m.isq[j] = s.permille_to_current(t.current);
            m.tau_m[j] = s.motor.motor_torque(m.isq[j]);
            m.tau[j] = DriveScaling::sensor_to_joint_torque(t.joint_torque);
            m.fresh[j] = n.fresh;
        }
        Some(m)
    }

    fn finish_cycle(&mut self, now: Micros, out: &mut Vec<CanFrame>) {
        self.cycle_done = true;
        let active = |p: &NodePhase| matches!(p, NodePhase::Started | NodePhase::Enabled);
        let limit = self.cfg.bus.missed_tpdo_limit;
        let mut lost = None;
        let mut missed = Vec::new();
        for n in &mut self.nodes {
            if active(&n.phase) && !n.fresh {
                self.stats.tpdo_missing += 1;
                n.consecutive_missing += 1;
                if n.consecutive_missing == 1 {
                    // The first of a run is logged (the limit, if reached, faults below).
                    missed.push(n.id.get());
                }
                if n.consecutive_missing >= limit && lost.is_none() {
                    lost = Some((n.id.get(), n.consecutive_missing));
                }
            }
        }
        for id in missed {
            let msg = format!(
                "TPDO1 missing at cycle {} ({} µs after SYNC)",
                self.stats.cycles,
                now.saturating_sub(self.cycle_sync_at)
            );
            self.log(now, Some(id), msg, false);
        }
        if let Some((id, k)) = lost {
            if matches!(
                self.phase,
                Phase::Running | Phase::Enabling | Phase::Stopping
            ) {
                self.enter_fault(
                    now,
                    Some(id),
                    format!("node {id}: TPDO1 missing for {k} consecutive cycles (limit {limit})"),
                );
            }
        }
        let Some(meas) = self.measure() else {
            // Not every drive has reported yet: keep the drives where they are.
            for n in &self.nodes {
                if active(&n.phase) {
                    out.push(rpdo1(n.id.get(), cw::CMD_DISABLE_VOLTAGE, 0));
                }
            }
            return;
        };
        self.last_meas = meas;
        let sync_at = self.cycle_sync_at;
        if !self.started_ctl {
            self.t0 = Some(sync_at);
            self.ctl.start(&meas, 0.0);
            self.started_ctl = true;
        }
        let t = self.control_time(sync_at).unwrap_or(0.0);
        let cmd = self.ctl.step(&meas, t);
        let phase = self.phase;
        // Controlwords.
        let mut words = [cw::CMD_DISABLE_VOLTAGE; 6];
        let mut all_enabled = true;
        for (j, n) in self.nodes.iter_mut().enumerate() {
            words[j] = match (phase, &n.phase) {
                (Phase::Fault, _) => cw::CMD_QUICK_STOP,
                (Phase::Stopping, _) => {
                    if self.stop_at.is_some_and(|s| now >= s + 300_000) {
                        cw::CMD_QUICK_STOP
                    } else {
                        cw::CMD_ENABLE_OPERATION
                    }
                }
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
        // Targets, saturated to each joint's limit (the drive enforces 0x6072 too).
        for (j, n) in self.nodes.iter().enumerate() {
            if !active(&n.phase) {
                continue;
            }
            let lim = self.cfg.joints[j].torque_limit;
            let s = &self.scaling[j];
            let quiet = matches!(phase, Phase::Fault);
            let tau = if quiet || !cmd.torque[j].is_finite() {
                0.0
            } else {
                cmd.torque[j].clamp(-lim, lim)
            };
            out.push(rpdo1(n.id.get(), words[j], s.link_torque_to_permille(tau)));
            if let Some((pos, off)) = cmd.position {
                let offset = if off[j].is_finite() {
                    off[j].clamp(-lim, lim)
                } else {
                    0.0
                };
                let p = if pos[j].is_finite() {
                    pos[j]
                } else {
                    meas.theta[j]
                };
                out.push(rpdo2(
                    n.id.get(),
                    s.theta_to_counts(p),
                    s.link_torque_to_permille(offset),
                ));
            }
        }
        match phase {
            Phase::Enabling | Phase::Recovering if all_enabled => {
                self.phase = Phase::Running;
                self.phase_deadline = None;
                self.log(
                    now,
                    None,
                    "all drives in Operation enabled; controller running",
                    false,
                );
            }
            Phase::Stopping
                if !self.releasing && self.stop_at.is_some_and(|s| now >= s + 400_000) =>
            {
                out.extend(self.finish_stop(now));
            }
            _ => {}
        }
    }

    /// Which drive setup the controller requested.
    pub fn setup(&self) -> &DriveSetup {
        &self.setup
    }
}
