//! Six CiA 402 drives over one coupled flexible-joint arm ([`plant::ArmPlant`]).
//!
//! Sans-IO: [`Emulator`] is fed frames and a monotonic time and returns the frames the drives
//! send. In lockstep (the default) the plant advances by exactly one communication cycle
//! period (0x1006, default `bus.sync_period_us`) each time a SYNC arrives, in RK4 sub-steps
//! ([`Emulator::substep_us`]: the solver's step, or the largest divisor of every drive tick
//! below it) with every drive's loop ticking at its own rate inside the period, so a run
//! is reproducible frame for frame whatever the host's speed. CST timing follows CiA 402:
//! TPDOs sent at SYNC n carry the state sampled at SYNC n (before the step), and a target
//! received between SYNC n and n+1 is applied from SYNC n+1.
//!
//! - [`plant`]: the physics, one coupled flexible-joint arm ([`Solver`]: reference or multirate).
//! - [`drive_loop`]: the loops inside a drive (joint-torque loop, CSP, CSV, stop ramp).
//! - [`node`]: one drive's CANopen stack.
//! - [`objects`]: its object dictionary.
//! - [`dictionary`]: where a drive's dictionary comes from (urcan's own, or a device's EDS) and
//!   what of the physics it carries.
//! - [`eds`]: the EDS generated from it (`config/drive.eds`).
//! - [`fault`]: deterministic fault injection ([`FaultPlan`]).
//! - [`lss`]: the drives' LSS slaves (CiA 305) and their stored node-ID and bit rate
//!   (`--unconfigured`).
//! - `serve` (feature `tokio`): the drives on a [`crate::bus::Bus`], run by the tokio driver
//!   ([`crate::driver::drive`]): `urcan emulate`, `urcan demo --serve`.

pub mod dictionary;
pub mod drive_loop;
pub mod eds;
pub mod fault;
pub mod lss;
pub mod node;
pub mod objects;
pub mod plant;
#[cfg(feature = "tokio")]
mod service;

use std::collections::VecDeque;
use std::fmt;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::canopen::cia402::{DriveState, ModeOfOperation};
use crate::canopen::cob;
use crate::canopen::emcy::codes;
use crate::canopen::nmt::NmtState;
use crate::canopen::sync::Sync;
use crate::canopen::{CanFrame, Micros, Monotonic, NodeId};
use crate::config::{Config, Joint};
use crate::units::{self, DriveScaling};

pub use dictionary::DriveDictionary;
pub use fault::FaultPlan;
pub use node::Node;
pub use plant::{ArmPlant, PlantState, Solver};
#[cfg(feature = "tokio")]
pub use service::{serve, serve_emulator, ServeError};

/// The reference solver's RK4 sub-step, µs. Divides every supported drive tick
/// (1000..=20000 Hz).
pub const SUBSTEP_US: u64 = 50;

fn gcd(mut a: u64, mut b: u64) -> u64 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}

/// Sensor noise (seeded, Gaussian).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    /// RNG seed.
    pub seed: u64,
    /// Joint-torque sensor noise, N·m (standard deviation, before quantisation).
    pub torque_std: f64,
    /// Motor encoder noise, counts (standard deviation).
    pub encoder_std: f64,
}

/// How the emulator runs.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorOptions {
    /// Node ids to emulate (`None`: every joint of the config). Joints without a drive stay
    /// braked.
    pub nodes: Option<Vec<u8>>,
    /// Advance the plant one period per SYNC (true) or only through [`Emulator::advance`]
    /// (the CLI's `--realtime`, which calls it from the wall clock).
    pub lockstep: bool,
    /// Link-side encoder (0x60E4:1) resolution, counts per link revolution; `None`: absent
    /// (reads 0).
    pub link_encoder_counts: Option<u32>,
    /// Sensor noise; `None`: ideal sensors (quantisation only).
    pub noise: Option<Noise>,
    /// Faults to inject.
    pub faults: FaultPlan,
    /// How the plant integrates: [`Solver::Reference`] for measurements, [`Solver::FAST`]
    /// where the host is too slow for the reference in real time (the vcan guest).
    pub solver: Solver,
    /// Where the arm is at power-on, at rest under gravity (`None`: all joints at 0, the arm
    /// stretched out horizontally).
    pub start_pose: Option<[f64; 6]>,
    /// `urcan emulate --clock sync`: in lock-step, the drives' timers on the SYNC-paced clock
    /// of `clock` instead of the process's wall clock — for a bus-paced master
    /// (`urcan run --pace bus`), whose heartbeats are on its virtual time. Off (the wall) for a
    /// master on the wall clock: there late SYNCs are the machine stalling, and a clock that
    /// slowed with them would space the drives' heartbeats out.
    pub sync_clock: bool,
    /// LSS: every drive has an LSS slave and powers on with the node-ID its memory holds
    /// (none: silent but for LSS). `None`: the drives are at their joints' node-IDs, no LSS.
    pub lss: Option<lss::LssOptions>,
}

impl Default for EmulatorOptions {
    fn default() -> Self {
        Self {
            nodes: None,
            lockstep: true,
            sync_clock: false,
            link_encoder_counts: None,
            noise: None,
            faults: FaultPlan::default(),
            solver: Solver::Reference,
            start_pose: None,
            lss: None,
        }
    }
}

/// What a drive reports at one instant, in drive units.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement {
    /// Joint-torque sensor, 0.01 N·m.
    pub torque_lsb: i16,
    /// Motor encoder, counts (N·θ/2π·counts per rev).
    pub motor_counts: i64,
    /// Link encoder, counts.
    pub link_counts: i64,
}

/// Something that happened to a drive, for the log the CLI prints.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// When, µs.
    pub time: Monotonic,
    /// Node id.
    pub node: u8,
    /// What.
    pub kind: EventKind,
}

/// Kinds of [`Event`].
#[derive(Debug, Clone, PartialEq)]
pub enum EventKind {
    /// NMT state change (boot-up included).
    Nmt {
        /// Before.
        from: NmtState,
        /// After.
        to: NmtState,
    },
    /// CiA 402 state change.
    Drive {
        /// Before.
        from: DriveState,
        /// After.
        to: DriveState,
    },
    /// Mode of operation changed.
    Mode(ModeOfOperation),
    /// EMCY sent (code 0 = error reset).
    Emcy {
        /// Error code.
        code: u16,
        /// Error register.
        register: u8,
    },
    /// The master's heartbeat stopped.
    HeartbeatLost {
        /// The master's node id.
        master: u8,
    },
    /// A malformed or unexpected frame (counted, never fatal).
    Protocol(String),
    /// A fault of the plan was injected.
    Injected(String),
    /// An LSS configuration took effect (stored, node-ID changed, bit rate switched).
    Lss(String),
}

impl fmt::Display for Event {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{:>10.6} s node {:>3}: ",
            self.time.as_secs_f64(),
            self.node
        )?;
        match &self.kind {
            EventKind::Nmt { from, to } => write!(f, "NMT {from:?} -> {to:?}"),
            EventKind::Drive { from, to } => write!(f, "CiA 402 {from:?} -> {to:?}"),
            EventKind::Mode(m) => write!(f, "mode of operation {} ({m:?})", m.as_i8()),
            EventKind::Emcy { code: 0, .. } => write!(f, "EMCY error reset"),
            EventKind::Emcy { code, register } => write!(
                f,
                "EMCY 0x{code:04X} ({}), error register 0x{register:02X}",
                crate::canopen::emcy::describe_error_code(*code)
            ),
            EventKind::HeartbeatLost { master } => {
                write!(f, "heartbeat of master {master} lost")
            }
            EventKind::Protocol(m) => write!(f, "protocol error: {m}"),
            EventKind::Injected(m) => write!(f, "injected fault: {m}"),
            EventKind::Lss(m) => write!(f, "LSS {m}"),
        }
    }
}

/// Counters for metrics and tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Stats {
    /// Frames received.
    pub rx: u64,
    /// Frames sent (after fault injection).
    pub tx: u64,
    /// SYNCs processed.
    pub syncs: u64,
    /// Frames dropped by fault injection.
    pub dropped: u64,
    /// Frames delayed by fault injection.
    pub delayed: u64,
    /// Protocol errors (bad DLC, malformed NMT/SYNC/heartbeat, SDO protocol).
    pub protocol_errors: u64,
}

#[derive(Debug, Clone)]
struct Noiser {
    rng: ChaCha8Rng,
    n: Noise,
}

impl Noiser {
    fn gauss(&mut self) -> f64 {
        // Box–Muller; one sample per call is plenty at these rates.
        let u1: f64 = self.rng.gen_range(f64::EPSILON..1.0);
        let u2: f64 = self.rng.gen();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// The emulator: drives, plant, fault injection.
#[derive(Debug, Clone)]
pub struct Emulator {
    cfg: Config,
    opts: EmulatorOptions,
    plant: ArmPlant,
    nodes: Vec<Node>,
    events: Vec<Event>,
    stats: Stats,
    rng: ChaCha8Rng,
    noise: Option<Noiser>,
    delayed: VecDeque<(Monotonic, CanFrame)>,
    plant_us: Micros,
    carry_us: Micros,
    /// Physics owed since the last SYNC, µs: stepped by [`Emulator::run_pending`] (or at the
    /// start of the next frame or poll), so that a SYNC's TPDOs leave before the plant computes.
    pending_step_us: Micros,
    reboots_done: Vec<bool>,
    faults_done: Vec<bool>,
    /// Per node: the sensor fault in force and, when frozen, the reading it froze at.
    sensor_faults: Vec<Option<(fault::SensorFaultKind, i16)>>,
    /// Which of the plan's pushes are on.
    pushes_on: Vec<bool>,
    sync_truth: Option<SyncTruth>,
    /// One node's outgoing frames before fault injection, reused (no allocation per call once
    /// it has grown).
    scratch: Vec<CanFrame>,
    /// The drives' LSS slaves (empty without [`EmulatorOptions::lss`]).
    lss: Vec<lss::LssDrive>,
    /// A drive stored its LSS configuration since [`Emulator::take_stored`] was last called.
    lss_stored: bool,
}

/// The true plant state at the last SYNC the drives sampled (before that period's physics):
/// what a run's tracking error is measured against, on any clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyncTruth {
    /// SYNCs seen so far, this one included.
    pub syncs: u64,
    /// The plant's state.
    pub state: PlantState,
    /// Joint (spring) torques, N·m.
    pub tau: [f64; 6],
}

impl Emulator {
    /// urcan's own drives for the joints of `cfg` (or the subset in `opts.nodes`) over one plant
    /// at rest at q = 0. Nothing is sent until [`Emulator::power_on`].
    pub fn new(cfg: &Config, opts: EmulatorOptions) -> Self {
        if let Some(o) = &opts.lss {
            let joints: Vec<usize> = Self::emulated(cfg, &opts).map(|(i, _)| i).collect();
            let (drives, nodes) = lss::build(cfg, &joints, o);
            let mut emu = Self::with_nodes(cfg, opts, nodes);
            emu.lss = drives;
            return emu;
        }
        let nodes = Self::emulated(cfg, &opts)
            .map(|(i, id)| Node::new(i, id, &cfg.joints[i], &cfg.bus))
            .collect();
        Self::with_nodes(cfg, opts, nodes)
    }

    /// Drives whose dictionaries come from `dictionary` (joint index, joint, node id → the
    /// drive's power-on dictionary): urcan's own ([`DriveDictionary::builtin`]) or a device's
    /// EDS ([`dictionary::drive_from_eds`]), per node. The first error is returned, naming
    /// the node.
    pub fn with_dictionaries(
        cfg: &Config,
        opts: EmulatorOptions,
        mut dictionary: impl FnMut(usize, &Joint, NodeId) -> Result<DriveDictionary, String>,
    ) -> Result<Self, String> {
        let mut nodes = Vec::new();
        for (i, id) in Self::emulated(cfg, &opts) {
            let j = &cfg.joints[i];
            let d = dictionary(i, j, id).map_err(|e| format!("node {}: {e}", id.get()))?;
            nodes.push(Node::with_dictionary(
                i,
                id,
                j,
                &cfg.bus,
                std::sync::Arc::new(d),
            ));
        }
        Ok(Self::with_nodes(cfg, opts, nodes))
    }

    /// The joints to emulate and their node ids.
    fn emulated<'a>(
        cfg: &'a Config,
        opts: &'a EmulatorOptions,
    ) -> impl Iterator<Item = (usize, NodeId)> + 'a {
        cfg.joints.iter().enumerate().filter_map(move |(i, j)| {
            if opts
                .nodes
                .as_ref()
                .is_some_and(|ns| !ns.contains(&j.node_id))
            {
                return None;
            }
            NodeId::new(j.node_id).ok().map(|id| (i, id))
        })
    }

    fn with_nodes(cfg: &Config, opts: EmulatorOptions, nodes: Vec<Node>) -> Self {
        let f = &opts.faults;
        let n_nodes = nodes.len();
        Self {
            cfg: cfg.clone(),
            plant: {
                let mut p = ArmPlant::new(cfg);
                p.set_solver(opts.solver);
                if let Some(q) = &opts.start_pose {
                    p.settle_at(q);
                }
                p
            },
            nodes,
            events: Vec::new(),
            stats: Stats::default(),
            rng: ChaCha8Rng::seed_from_u64(f.seed),
            noise: opts.noise.map(|n| Noiser {
                rng: ChaCha8Rng::seed_from_u64(n.seed),
                n,
            }),
            delayed: VecDeque::new(),
            plant_us: 0,
            carry_us: 0,
            pending_step_us: 0,
            reboots_done: vec![false; f.reboot.len()],
            faults_done: vec![false; f.drive_fault.len()],
            sensor_faults: vec![None; n_nodes],
            pushes_on: vec![false; f.push.len()],
            sync_truth: None,
            scratch: Vec::new(),
            lss: Vec::new(),
            lss_stored: false,
            opts,
        }
    }

    /// Powers every drive on: boot-up messages, Pre-operational, Switch on disabled.
    pub fn power_on(&mut self, now: Monotonic) -> Vec<CanFrame> {
        let mut out = Vec::new();
        for k in 0..self.nodes.len() {
            let mut o = std::mem::take(&mut self.scratch);
            self.nodes[k].power_on(now, &mut o, &mut self.events);
            self.emit(k, o, now, &mut out);
        }
        self.timers(now, &mut out);
        out
    }

    /// Everything a received frame causes (including the TPDOs after a SYNC and whatever
    /// timers were due at `now`).
    pub fn handle(&mut self, frame: &CanFrame, now: Monotonic) -> Vec<CanFrame> {
        let mut out = Vec::new();
        self.handle_into(frame, now, &mut out);
        out
    }

    /// [`Emulator::handle`] appending to a buffer the caller owns: once the buffers have grown
    /// to a cycle's frames, a SYNC allocates nothing in the emulator itself.
    pub fn handle_into(&mut self, frame: &CanFrame, now: Monotonic, out: &mut Vec<CanFrame>) {
        self.run_pending_into(out);
        self.stats.rx += 1;
        self.timers(now, out);
        let id = frame.id();
        if id == cob::SYNC {
            self.on_sync(frame, now, out);
        } else if id == crate::canopen::lss::MASTER_TO_SLAVE && !self.lss.is_empty() {
            self.on_lss(frame, now, out);
        } else {
            let renumbered = if id == cob::NMT && !self.lss.is_empty() {
                self.lss_nmt(frame, now, out)
            } else {
                Vec::new()
            };
            for k in 0..self.nodes.len() {
                if self.nodes[k].silent
                    || !Self::concerns(&self.nodes[k], id)
                    || renumbered.contains(&self.nodes[k].joint)
                {
                    continue;
                }
                let mut o = std::mem::take(&mut self.scratch);
                if let Err(e) = self.nodes[k].handle(frame, now, &mut o, &mut self.events) {
                    self.protocol_error(k, now, e);
                }
                self.emit(k, o, now, out);
            }
        }
        self.event_tpdos(now, out);
    }

    fn concerns(n: &Node, id: u16) -> bool {
        let node = u16::from(n.id().get());
        id == 0
            || (0x701..=0x77F).contains(&id)
            || id == 0x600 + node
            || (0x200..0x580).contains(&id)
    }

    fn protocol_error(&mut self, k: usize, now: Monotonic, e: String) {
        self.stats.protocol_errors += 1;
        self.events.push(Event {
            time: now,
            node: self.nodes[k].id().get(),
            kind: EventKind::Protocol(e),
        });
    }

    /// Timers due at `now`: heartbeats, consumer timeouts, SDO timeouts, event timers,
    /// scheduled faults, delayed frames.
    pub fn poll(&mut self, now: Monotonic) -> Vec<CanFrame> {
        let mut out = Vec::new();
        self.poll_into(now, &mut out);
        out
    }

    /// [`Emulator::poll`] appending to a buffer the caller owns.
    pub fn poll_into(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        self.run_pending_into(out);
        self.timers(now, out);
        self.event_tpdos(now, out);
    }

    /// When [`Emulator::poll`] must be called next.
    pub fn next_deadline(&self) -> Option<Monotonic> {
        let f = &self.opts.faults;
        let nodes = self.nodes.iter().filter_map(Node::next_deadline);
        let delayed = self.delayed.iter().map(|(t, _)| *t);
        let reboots = f
            .reboot
            .iter()
            .zip(&self.reboots_done)
            .filter(|(_, d)| !**d)
            .map(|(r, _)| r.at);
        let faults = f
            .drive_fault
            .iter()
            .zip(&self.faults_done)
            .filter(|(_, d)| !**d)
            .map(|(r, _)| r.at);
        nodes.chain(delayed).chain(reboots).chain(faults).min()
    }

    /// The plant (true angles, velocities, torques, currents).
    pub fn plant(&self) -> &ArmPlant {
        &self.plant
    }

    /// The plant, mutable (tests: clamps, external torques, parameters).
    pub fn plant_mut(&mut self) -> &mut ArmPlant {
        &mut self.plant
    }

    /// Replaces the plant state (tests, scenario set-up).
    pub fn set_plant_state(&mut self, s: PlantState) {
        self.plant.set_state(s);
    }

    /// The drives.
    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }

    /// The drive with node id `id`.
    pub fn node(&self, id: u8) -> Option<&Node> {
        self.nodes.iter().find(|n| n.id().get() == id)
    }

    /// Takes the events logged since the last call.
    pub fn take_events(&mut self) -> Vec<Event> {
        std::mem::take(&mut self.events)
    }

    /// The events logged and not yet taken.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// Counters.
    pub fn stats(&self) -> Stats {
        self.stats
    }

    /// The plant as the drives sampled it at the last SYNC.
    pub fn sync_truth(&self) -> Option<&SyncTruth> {
        self.sync_truth.as_ref()
    }

    /// Plant time, µs.
    pub fn plant_time_us(&self) -> Micros {
        self.plant_us
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// The options the emulator runs with.
    pub fn options(&self) -> &EmulatorOptions {
        &self.opts
    }

    /// What the drives do in place of objects their dictionaries lack, as log lines
    /// ("node N: …"), in node order; empty for urcan's own drives.
    pub fn notes(&self) -> Vec<String> {
        self.nodes
            .iter()
            .flat_map(|n| {
                let id = n.id().get();
                n.dictionary()
                    .notes
                    .iter()
                    .map(move |m| format!("node {id}: {m}"))
            })
            .collect()
    }

    /// The SYNC period the plant steps per SYNC, µs: the lowest-numbered drive's 0x1006 if
    /// set, else the config's.
    pub fn cycle_period_us(&self) -> Micros {
        let p = self.nodes.first().map_or(0, Node::cycle_period_us);
        Micros::from(if p == 0 {
            self.cfg.bus.sync_period_us
        } else {
            p
        })
    }

    /// What drive `k` measures now.
    fn measure(&mut self, k: usize) -> Measurement {
        let n = &self.nodes[k];
        let i = n.joint;
        let j = &self.cfg.joints[i];
        let s = self.plant.state();
        let tau = self.plant.joint_torque()[i];
        let scaling = DriveScaling::of_joint(j);
        let mut counts = scaling.theta_to_counts_exact(s.theta[i]);
        let mut t = tau;
        if let Some(nz) = self.noise.as_mut() {
            t += nz.n.torque_std * nz.gauss();
            counts += nz.n.encoder_std * nz.gauss();
        }
        let torque_lsb = match self.sensor_faults.get(k).copied().flatten() {
            None => DriveScaling::joint_torque_to_sensor(t),
            Some((fault::SensorFaultKind::Frozen, held)) => held,
            Some((fault::SensorFaultKind::Offset(x), _)) => {
                DriveScaling::joint_torque_to_sensor(t + x)
            }
            Some((fault::SensorFaultKind::Flipped, _)) => DriveScaling::joint_torque_to_sensor(-t),
            Some((fault::SensorFaultKind::Noisy(sd), _)) => {
                let u1: f64 = self.rng.gen_range(f64::EPSILON..1.0);
                let u2: f64 = self.rng.gen();
                let g = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
                DriveScaling::joint_torque_to_sensor(t + sd * g)
            }
        };
        Measurement {
            torque_lsb,
            motor_counts: units::encoder_sample(counts),
            link_counts: self
                .opts
                .link_encoder_counts
                .map_or(0, |c| units::link_encoder_counts(s.q[i], c)),
        }
    }

    fn on_sync(&mut self, frame: &CanFrame, now: Monotonic, out: &mut Vec<CanFrame>) {
        if let Err(e) = Sync::decode(frame) {
            // CiA 301: a SYNC of the wrong length is not processed; every drive reports it.
            for k in 0..self.nodes.len() {
                if self.nodes[k].silent {
                    continue;
                }
                self.protocol_error(k, now, format!("SYNC: {e}"));
                let mut o = std::mem::take(&mut self.scratch);
                self.nodes[k].raise_emcy_only(codes::SYNC_LENGTH, now, &mut o, &mut self.events);
                self.emit(k, o, now, out);
            }
            return;
        }
        self.stats.syncs += 1;
        self.sync_truth = Some(SyncTruth {
            syncs: self.stats.syncs,
            state: *self.plant.state(),
            tau: self.plant.joint_torque(),
        });
        for k in 0..self.nodes.len() {
            if self.nodes[k].silent {
                continue;
            }
            let m = self.measure(k);
            self.nodes[k].sample(&m, &self.plant);
            let mut o = std::mem::take(&mut self.scratch);
            self.nodes[k].on_sync(now, &mut o, &mut self.events);
            self.emit(k, o, now, out);
        }
        if self.opts.lockstep {
            // The period's physics runs after the TPDOs are sent (run_pending), with the targets
            // latched at this SYNC: same result, and the replies do not wait for the plant.
            self.pending_step_us += self.cycle_period_us();
        }
    }

    /// Steps the physics owed since the last SYNC (lock-step mode). Shells call it right after
    /// sending a SYNC's TPDOs; `handle` and `poll` call it first, so nothing sees a stale plant.
    pub fn run_pending(&mut self) -> Vec<CanFrame> {
        let mut out = Vec::new();
        self.run_pending_into(&mut out);
        out
    }

    /// [`Emulator::run_pending`] appending to a buffer the caller owns.
    pub fn run_pending_into(&mut self, out: &mut Vec<CanFrame>) {
        let p = std::mem::take(&mut self.pending_step_us);
        if p > 0 {
            self.step_plant(p, out);
        }
    }

    /// Advances the plant by `dt_us` (rounded down to whole sub-steps; the rest is carried
    /// to the next call), ticking the drives. For `--realtime`; in lockstep SYNC does this.
    pub fn advance(&mut self, dt_us: Micros) -> Vec<CanFrame> {
        let mut out = Vec::new();
        let total = dt_us + self.carry_us;
        self.carry_us = total % self.substep_us();
        self.step_plant(total - self.carry_us, &mut out);
        out
    }

    /// The plant's RK4 sub-step now, µs: the solver's step, reduced to the largest value that
    /// divides every drive's loop tick (so each tick falls on a sub-step boundary).
    pub fn substep_us(&self) -> u64 {
        self.nodes
            .iter()
            .fold(self.plant.solver().substep_us(), |h, n| gcd(h, n.tick_us()))
            .max(1)
    }

    fn step_plant(&mut self, dt_us: Micros, out: &mut Vec<CanFrame>) {
        let h = gcd(self.substep_us(), dt_us).max(1);
        let steps = dt_us / h;
        // Joints without a drive stay braked and unpowered.
        for i in 0..6 {
            if !self.nodes.iter().any(|n| n.joint == i) {
                self.plant.set_brake(i, true);
                self.plant.set_current_command(i, 0.0);
            }
        }
        for _ in 0..steps {
            let plant_us = self.plant_us;
            // The plant's clock, as an instant for the drives' timers.
            let t = Monotonic::from_micros(plant_us);
            for k in 0..self.nodes.len() {
                if plant_us % self.nodes[k].tick_us() == 0 {
                    let m = self.measure(k);
                    let mut o = std::mem::take(&mut self.scratch);
                    self.nodes[k].tick(t, &m, &mut self.plant, &mut o, &mut self.events);
                    // Frames a tick causes (EMCY reset…) leave at the tick's time on the
                    // plant clock; the caller's clock is not advanced inside a step.
                    self.emit(k, o, t, out);
                }
            }
            self.plant.step(h as f64 * 1e-6);
            self.plant_us += h;
        }
    }

    fn timers(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        self.inject(now, out);
        while let Some(&(t, f)) = self.delayed.front() {
            if t > now {
                break;
            }
            self.delayed.pop_front();
            self.stats.tx += 1;
            out.push(f);
        }
        for k in 0..self.nodes.len() {
            let mut o = std::mem::take(&mut self.scratch);
            self.nodes[k].poll(now, &mut o, &mut self.events);
            self.emit(k, o, now, out);
        }
    }

    fn event_tpdos(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        for k in 0..self.nodes.len() {
            let mut o = std::mem::take(&mut self.scratch);
            self.nodes[k].event_tpdos(now, &mut o);
            self.emit(k, o, now, out);
        }
    }

    fn find(&self, id: u8) -> Option<usize> {
        self.nodes.iter().position(|n| n.id().get() == id)
    }

    fn injected(&mut self, now: Monotonic, node: u8, what: String) {
        self.events.push(Event {
            time: now,
            node,
            kind: EventKind::Injected(what),
        });
    }

    fn inject(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        // By index into the plan (no copy of it per call: this runs on every frame).
        for idx in 0..self.opts.faults.silent.len() {
            let s = self.opts.faults.silent[idx];
            let Some(k) = self.find(s.node) else { continue };
            let on = now >= s.at && s.until.is_none_or(|u| now < u);
            if on != self.nodes[k].silent {
                self.nodes[k].silent = on;
                let what = if on { "falls silent" } else { "speaks again" };
                self.injected(now, s.node, what.into());
            }
        }
        for idx in 0..self.opts.faults.corrupt_pdo.len() {
            let c = self.opts.faults.corrupt_pdo[idx];
            let Some(k) = self.find(c.node) else { continue };
            if now >= c.at && self.nodes[k].corrupt_tpdo.is_none() {
                self.nodes[k].corrupt_tpdo = Some((c.tpdo, c.len));
                self.injected(
                    now,
                    c.node,
                    format!("TPDO{} sent with {} bytes", c.tpdo, c.len),
                );
            }
        }
        for idx in 0..self.opts.faults.sensor_fault.len() {
            let f = self.opts.faults.sensor_fault[idx];
            let Some(k) = self.find(f.node) else { continue };
            if now < f.at || self.sensor_faults[k].is_some() {
                continue;
            }
            // A frozen sensor keeps the reading of this instant.
            let held = self.measure(k).torque_lsb;
            self.sensor_faults[k] = Some((f.kind, held));
            self.injected(now, f.node, format!("torque sensor {}", f.kind));
        }
        let mut pushes_changed = false;
        for idx in 0..self.opts.faults.push.len() {
            let p = self.opts.faults.push[idx];
            let Some(k) = self.find(p.node) else { continue };
            let on = now >= p.at && now < p.until;
            if on != self.pushes_on[idx] {
                self.pushes_on[idx] = on;
                pushes_changed = true;
                let what = if on {
                    format!("pushed with {} N·m", p.torque_nm)
                } else {
                    "push ends".into()
                };
                self.injected(now, self.nodes[k].id().get(), what);
            }
        }
        if pushes_changed {
            // The sum of the pushes in force, on each joint's link.
            let mut tau = [0.0; 6];
            for (p, on) in self.opts.faults.push.iter().zip(&self.pushes_on) {
                if let (true, Some(k)) = (*on, self.find(p.node)) {
                    let j = self.nodes[k].joint;
                    if j < 6 {
                        tau[j] += p.torque_nm;
                    }
                }
            }
            self.plant.set_external_torque(tau);
        }
        for done in 0..self.opts.faults.reboot.len() {
            let r = self.opts.faults.reboot[done];
            if self.reboots_done[done] || now < r.at {
                continue;
            }
            self.reboots_done[done] = true;
            let Some(k) = self.find(r.node) else { continue };
            self.injected(now, r.node, "reboot".into());
            let mut o = std::mem::take(&mut self.scratch);
            self.nodes[k].power_on(now, &mut o, &mut self.events);
            self.emit(k, o, now, out);
        }
        for done in 0..self.opts.faults.drive_fault.len() {
            let f = self.opts.faults.drive_fault[done];
            if self.faults_done[done] || now < f.at {
                continue;
            }
            self.faults_done[done] = true;
            let Some(k) = self.find(f.node) else { continue };
            self.injected(now, f.node, format!("drive fault 0x{:04X}", f.code));
            let mut o = std::mem::take(&mut self.scratch);
            self.nodes[k].raise_fault(f.code, now, &mut o, &mut self.events);
            self.emit(k, o, now, out);
        }
    }

    /// Sends a node's frames through the fault plan: silence, drops, delays.
    fn emit(
        &mut self,
        k: usize,
        mut frames: Vec<CanFrame>,
        now: Monotonic,
        out: &mut Vec<CanFrame>,
    ) {
        let id = self.nodes[k].id().get();
        for f in frames.drain(..) {
            if self.nodes[k].silent {
                self.stats.dropped += 1;
                continue;
            }
            let p_drop: f64 = self
                .opts
                .faults
                .drop
                .iter()
                .filter(|d| d.node == id)
                .map(|d| d.fraction)
                .sum();
            if p_drop > 0.0 && self.rng.gen::<f64>() < p_drop {
                self.stats.dropped += 1;
                continue;
            }
            let delay = self
                .opts
                .faults
                .delay
                .iter()
                .find(|d| d.node == id)
                .copied();
            if let Some(d) = delay {
                if d.fraction > 0.0 && self.rng.gen::<f64>() < d.fraction {
                    self.stats.delayed += 1;
                    let at = now + d.delay_us;
                    let pos = self.delayed.partition_point(|(t, _)| *t <= at);
                    self.delayed.insert(pos, (at, f));
                    continue;
                }
            }
            self.stats.tx += 1;
            out.push(f);
        }
        self.scratch = frames;
    }
}

/// The drives as any driver runs them: on the virtual clock the deferred physics is part of the
/// same instant; the tokio driver ([`serve`]) runs it once the SYNC's TPDOs are sent.
impl crate::driver::Peer for Emulator {
    fn handle_into(&mut self, frame: &CanFrame, now: Monotonic, out: &mut Vec<CanFrame>) {
        Emulator::handle_into(self, frame, now, out)
    }
    fn deferred_into(&mut self, out: &mut Vec<CanFrame>) {
        self.run_pending_into(out)
    }
    fn poll_into(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        Emulator::poll_into(self, now, out)
    }
    fn next_deadline(&self) -> Option<Monotonic> {
        Emulator::next_deadline(self)
    }
}
