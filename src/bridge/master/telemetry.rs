//! The master's state once per cycle, for readers in other threads and tasks (the control
//! socket, the pendant, a simulation's metrics): a [`Telemetry`] snapshot published into a
//! [`TelemetrySlot`] that any number of `Send` readers can look at without holding up the
//! cycle (a reader that is slow only sees fewer snapshots).

use super::event::Fault;
use super::{Phase, Stats};
use crate::canopen::cia402::word::DriveState;
use crate::canopen::Monotonic;
use crate::control::{JogStatus, Reference};
use serde::Serialize;
use std::sync::{Arc, Mutex, OnceLock};

/// A TCP (or flange) pose as UR writes it.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct TcpPose {
    /// Position in the base frame, m.
    pub position: [f64; 3],
    /// Orientation as a rotation vector (axis·angle), rad.
    pub rotvec: [f64; 3],
}

/// One joint in one cycle, SI units, link side.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct JointTelemetry {
    /// Estimated link angle q = θ − τ/K, rad.
    pub q: f64,
    /// Estimated link velocity, rad/s.
    pub qd: f64,
    /// Motor angle in link units, rad.
    pub theta: f64,
    /// Joint torque from the sensor, N·m.
    pub tau: f64,
    /// Motor torque from the q-axis current, N·m (motor side).
    pub tau_m: f64,
    /// q-axis current, A.
    pub isq: f64,
    /// Reference link angle, rad.
    pub q_ref: f64,
    /// Reference link velocity, rad/s.
    pub qd_ref: f64,
    /// Torque sent (CST target or CSP offset), N·m.
    pub torque_cmd: f64,
    /// Whether the controller clamped this joint's torque this cycle.
    pub saturated: bool,
    /// Last statusword (None before the first TPDO2).
    pub statusword: Option<u16>,
    /// The drive's CiA 402 state decoded from it.
    pub state: Option<DriveState>,
}

/// What the motion layer reports each cycle.
///
/// `Clone::clone_from` copies field by field into the existing buffers (the jog report's), so
/// the master's per-cycle copy into its telemetry and the slot allocate nothing.
#[derive(Debug, PartialEq, Default, Serialize)]
pub struct MotionStatus {
    /// Controller time of the cycle, s.
    pub t: f64,
    /// The reference commanded.
    #[serde(skip)]
    pub reference: Reference,
    /// The estimate it was computed from.
    #[serde(skip)]
    pub estimate: crate::control::JointMeasurements,
    /// Torque sent per joint (CST target or CSP offset), N·m.
    #[serde(skip)]
    pub torque: [f64; 6],
    /// What produces the reference: "hold", "move", "path", or a streaming source's name.
    pub source: &'static str,
    /// True while a move, path or stream is under way (not holding at rest).
    pub busy: bool,
    /// Measured TCP pose (from the estimated link angles); filled in by [`Telemetry::with_tcp`].
    pub tcp: TcpPose,
    /// Commanded TCP pose (from the reference).
    pub tcp_ref: TcpPose,
    /// Measured TCP speed, m/s.
    pub tcp_speed: f64,
    /// Which joints the controller clamped this cycle.
    pub saturated: [bool; 6],
    /// Cycles in which some joint was clamped, so far.
    pub saturated_cycles: u64,
    /// Controller time at which the current path starts and comes to rest.
    pub path_window: Option<(f64, f64)>,
    /// The jog engine's report, when it is the source.
    pub jog: Option<JogStatus>,
    /// A latched controller fault (non-finite input or output).
    pub controller_fault: Option<String>,
    /// The controller feeds the joint-torque sensor back (its plausibility is supervised).
    #[serde(skip)]
    pub torque_feedback: bool,
}

impl Clone for MotionStatus {
    fn clone(&self) -> Self {
        let mut s = Self::default();
        s.clone_from(self);
        s
    }

    fn clone_from(&mut self, source: &Self) {
        // Exhaustive: a new field must be copied here too.
        let Self {
            t,
            reference,
            estimate,
            torque,
            source: src,
            busy,
            tcp,
            tcp_ref,
            tcp_speed,
            saturated,
            saturated_cycles,
            path_window,
            jog,
            controller_fault,
            torque_feedback,
        } = source;
        self.t = *t;
        self.reference = *reference;
        self.estimate = *estimate;
        self.torque = *torque;
        self.source = src;
        self.busy = *busy;
        self.tcp = *tcp;
        self.tcp_ref = *tcp_ref;
        self.tcp_speed = *tcp_speed;
        self.saturated = *saturated;
        self.saturated_cycles = *saturated_cycles;
        self.path_window = *path_window;
        self.jog.clone_from(jog);
        self.controller_fault.clone_from(controller_fault);
        self.torque_feedback = *torque_feedback;
    }
}

/// The master's state after a cycle.
///
/// `Clone::clone_from` copies field by field (the motion report's buffers are reused):
/// publishing into a [`TelemetrySlot`] that already holds a snapshot allocates nothing.
#[derive(Debug, PartialEq, Serialize)]
pub struct Telemetry {
    /// Snapshot number (one per computed cycle).
    pub seq: u64,
    /// Bus time of the cycle's SYNC, µs.
    pub at_us: Monotonic,
    /// Phase after the cycle.
    pub phase: Phase,
    /// Per joint.
    pub joints: [JointTelemetry; 6],
    /// Counters.
    pub stats: Stats,
    /// The latched fault, if any.
    pub fault: Option<Fault>,
    /// The motion layer.
    pub motion: MotionStatus,
}

impl Clone for Telemetry {
    fn clone(&self) -> Self {
        Self {
            seq: self.seq,
            at_us: self.at_us,
            phase: self.phase,
            joints: self.joints,
            stats: self.stats.clone(),
            fault: self.fault.clone(),
            motion: self.motion.clone(),
        }
    }

    fn clone_from(&mut self, source: &Self) {
        // Exhaustive: a new field must be copied here too.
        let Self {
            seq,
            at_us,
            phase,
            joints,
            stats,
            fault,
            motion,
        } = source;
        self.seq = *seq;
        self.at_us = *at_us;
        self.phase = *phase;
        self.joints = *joints;
        self.stats.clone_from(stats);
        if self.fault != *fault {
            self.fault.clone_from(fault);
        }
        self.motion.clone_from(motion);
    }
}

impl Telemetry {
    /// Fills in the TCP fields of [`MotionStatus`] (measured and commanded pose, measured TCP
    /// speed) from the joint states. Done by the reader, not in the cycle: forward kinematics
    /// and a Jacobian per cycle cost little natively but ~0.1 ms where floating point is
    /// emulated (the vcan guest), and most cycles nobody looks.
    pub fn with_tcp(mut self, arm: &crate::model::Arm) -> Self {
        let m = &mut self.motion;
        let pose = |q: &[f64; 6]| {
            let p = arm.fk(q);
            TcpPose {
                position: p.position(),
                rotvec: p.rotvec(),
            }
        };
        if m.estimate.q.iter().all(|x| x.is_finite()) {
            m.tcp = pose(&m.estimate.q);
        }
        if m.reference.q.iter().all(|x| x.is_finite()) {
            m.tcp_ref = pose(&m.reference.q);
        }
        m.tcp_speed = if m.estimate.is_finite() {
            let jac = arm.jacobian(&m.estimate.q);
            (jac.fixed_view::<3, 6>(0, 0) * nalgebra::Vector6::from(m.estimate.qd)).norm()
        } else {
            0.0
        };
        self
    }
}

/// Called with every snapshot the master publishes, on the cycle's thread: a recorder's hook.
/// It must not block or do real work (a clone and a `try_send` into a bounded channel is the
/// intended use); the slot calls it after releasing its lock.
pub type TelemetryTap = Arc<dyn Fn(&Telemetry) + Send + Sync>;

#[derive(Default)]
struct SlotInner {
    latest: Mutex<Option<Telemetry>>,
    tap: OnceLock<TelemetryTap>,
}

/// Where the master publishes its latest [`Telemetry`]; cheap to clone, `Send + Sync`.
#[derive(Clone, Default)]
pub struct TelemetrySlot(Arc<SlotInner>);

impl std::fmt::Debug for TelemetrySlot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TelemetrySlot")
            .field("seq", &self.seq())
            .field("tapped", &self.0.tap.get().is_some())
            .finish()
    }
}

impl TelemetrySlot {
    /// A new, empty slot.
    pub fn new() -> Self {
        Self::default()
    }

    /// Replaces the snapshot (the cycle's side: a short lock, never a wait on a reader's work),
    /// then hands it to the tap, if one is set.
    pub fn publish(&self, t: &Telemetry) {
        {
            let mut g = self.0.latest.lock().unwrap_or_else(|p| p.into_inner());
            match g.as_mut() {
                Some(old) => old.clone_from(t),
                None => *g = Some(t.clone()),
            }
        }
        if let Some(tap) = self.0.tap.get() {
            tap(t);
        }
    }

    /// Sets the hook every later snapshot is handed to (one per slot; a second is refused).
    pub fn set_tap(&self, tap: TelemetryTap) -> Result<(), &'static str> {
        self.0
            .tap
            .set(tap)
            .map_err(|_| "the telemetry slot already has a tap")
    }

    /// The latest snapshot, if any.
    pub fn latest(&self) -> Option<Telemetry> {
        self.0
            .latest
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// The latest snapshot's number (0 before the first).
    pub fn seq(&self) -> u64 {
        self.0
            .latest
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .as_ref()
            .map_or(0, |t| t.seq)
    }
}
