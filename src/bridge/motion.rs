//! The bridge's motion layer: estimator → reference → controller, behind the master's
//! [`CycleController`] interface. One instance per run.
//!
//! At start it holds the pose it finds (bumpless), then plays its initial [`Program`]: an
//! optional joint move to the path's start, then the path, then a hold at the path's end. While
//! running, [`MotionCommand`]s replace what plays — a new program planned from the current
//! *reference* (so the switch is bumpless), or a streaming [`ReferenceSource`] (the jog engine)
//! asked for the next reference each cycle. What each cycle looked like goes out as a
//! [`MotionStatus`] in the master's telemetry; nothing is shared by reference with the caller.

use super::master::{CycleController, DriveCommand, Measured, MotionStatus};
use super::plan::DriveSetup;
use crate::canopen::cia402::word::ModeOfOperation;
use crate::config::Config;
use crate::control::estimator::{Estimator, RawSample};
use crate::control::jog::{JogEngine, JogInput, JogLimits};
use crate::control::trajectory::MoveTiming;
use crate::control::{
    Actuation, Controller, ControllerKind, JointMeasurements, JointParams, MotionCommand, Program,
    Reference, ReferenceSource, Trajectory,
};
use crate::model::{Arm, Joints};

/// The motion layer.
#[derive(Clone)]
pub struct Motion {
    ctl: Controller,
    est: Estimator,
    params: JointParams,
    arm: Arm,
    period: f64,
    /// The program to play once anchored (taken at the first start; a re-enable holds).
    program: Option<Program>,
    segments: Vec<(f64, Trajectory)>,
    stream: Option<Box<dyn ReferenceSource>>,
    /// The jog engine while jogging (a streaming source the motion layer owns, so that jog
    /// inputs can reach it).
    jog: Option<JogEngine>,
    jog_limits: JogLimits,
    last_t: Option<f64>,
    last_ref: Reference,
    status: MotionStatus,
    errors: Vec<String>,
    reported: Vec<String>,
}

impl Motion {
    /// A motion layer for `kind` with the configuration's gains.
    pub fn new(cfg: &Config, kind: ControllerKind, program: Program) -> Self {
        Self::with_gains(cfg, &cfg.control, kind, program)
    }

    /// With explicit gains (the tuner's candidates) instead of the configuration's.
    pub fn with_gains(
        cfg: &Config,
        gains: &crate::control::ControlConfig,
        kind: ControllerKind,
        program: Program,
    ) -> Self {
        let params = JointParams::from_config(cfg);
        let mut ctl = Controller::new(
            kind,
            gains,
            &params,
            crate::model::Dynamics::from_config(cfg),
        );
        ctl.reset();
        Self {
            est: Estimator::new(&params, &cfg.control.estimator),
            ctl,
            params,
            arm: Arm::from_config(cfg),
            period: cfg.bus.sync_period_us as f64 * 1e-6,
            program: Some(program),
            segments: Vec::new(),
            stream: None,
            jog: None,
            jog_limits: cfg.jog.clone(),
            last_t: None,
            last_ref: Reference::default(),
            status: MotionStatus {
                source: "hold",
                torque_feedback: kind.feeds_back_joint_torque(),
                ..MotionStatus::default()
            },
            errors: Vec::new(),
            reported: Vec::new(),
        }
    }

    fn segment(&self, t: f64) -> &(f64, Trajectory) {
        self.segments
            .iter()
            .rev()
            .find(|(s, _)| *s <= t)
            .or(self.segments.first())
            .expect("a hold segment exists from start")
    }

    fn planned(&self, t: f64) -> Reference {
        let (t0, tr) = self.segment(t);
        tr.reference((t - t0).max(0.0), self.period)
    }

    fn error(&mut self, e: String) {
        // Each distinct problem is reported once (an estimator failing every cycle would
        // otherwise flood the log).
        if !self.reported.contains(&e) {
            self.reported.push(e.clone());
            self.errors.push(e);
        }
    }

    /// Replaces everything after `t` by `tr` starting at `t`.
    fn play_from(&mut self, t: f64, tr: Trajectory) {
        self.segments.retain(|(s, _)| *s <= t);
        self.segments.push((t, tr));
        self.stream = None;
        self.jog = None;
    }

    /// Plans `program` from the current reference at time `t`.
    fn plan(&mut self, program: Program, t: f64) -> Result<(), String> {
        let from = self.last_ref;
        match program {
            Program::Hold => {
                self.play_from(t, Trajectory::Hold(from.q));
                self.status.path_window = None;
            }
            Program::MoveJoints { target, timing } => {
                check_target(&target, &self.params)?;
                let m = Trajectory::joint_move(&from, &target, &self.params, timing)
                    .map_err(|e| e.to_string())?;
                // A move rests at its target once it is over: no hold segment is needed.
                self.play_from(t, m);
                self.status.path_window = None;
            }
            Program::MovePose {
                position,
                rotvec,
                speed,
            } => {
                let target = crate::model::Pose::from_position_rotvec(position, rotvec);
                let m = Trajectory::linear_move(
                    &self.arm,
                    &self.params,
                    &from,
                    &target,
                    speed.min(self.jog_limits.tcp_speed),
                    self.jog_limits.angular_speed,
                )
                .map_err(|e| e.to_string())?;
                self.play_from(t, m);
                self.status.path_window = None;
            }
            Program::Path { path, settle_s } => {
                let start = path.sample(0.0).q;
                let mut t1 = t + settle_s;
                let far = from.q.iter().zip(&start).any(|(a, b)| (a - b).abs() > 1e-3);
                self.play_from(t, Trajectory::Hold(from.q));
                if far {
                    let m = Trajectory::joint_move(
                        &Reference::hold(from.q),
                        &start,
                        &self.params,
                        MoveTiming::LimitFraction(0.25),
                    )
                    .map_err(|e| format!("cannot plan the move to the path's start: {e}"))?;
                    let d = m.duration();
                    self.segments.push((t1, m));
                    t1 += d + 0.3;
                }
                let d = path.duration();
                self.segments.push((t1, path));
                self.status.path_window = Some((t1, t1 + d));
            }
        }
        Ok(())
    }
}

/// A joint target must be finite and inside the position limits.
fn check_target(target: &Joints, params: &JointParams) -> Result<(), String> {
    for (j, (&q, lim)) in target.iter().zip(&params.position_limits).enumerate() {
        if !q.is_finite() {
            return Err(format!("target joint {}: {q} is not a finite angle", j + 1));
        }
        if q < lim[0] || q > lim[1] {
            return Err(format!(
                "target joint {}: {q:.4} rad outside its limits [{:.4}, {:.4}] rad",
                j + 1,
                lim[0],
                lim[1]
            ));
        }
    }
    Ok(())
}

impl CycleController for Motion {
    fn setup(&self) -> DriveSetup {
        let mut s = DriveSetup::cst();
        s.kind = Some(self.ctl.kind());
        // The rate is the drive's tick for every loop it runs (CSP too); the τ̇ estimate only
        // matters to the torque loop.
        let o = self.ctl.config().torque_loop;
        s.loop_rate_hz = o.rate_hz;
        if let Some(l) = self.ctl.drive_torque_loop() {
            s.torque_loop = Some(std::array::from_fn(|j| (l.k_tau[j], l.d_tau[j])));
            s.tau_dot = (o.tau_dot, o.tau_dot_hz);
        }
        if let Some(p) = self.ctl.drive_position_loop() {
            s.mode = ModeOfOperation::CSP;
            s.csp_gains = Some(std::array::from_fn(|j| (p.kp[j], p.kd[j])));
        }
        if let Some(c) = self.ctl.drive_composite_loop() {
            s.mode = ModeOfOperation::CSP;
            s.composite = Some(std::array::from_fn(|j| (c.kp[j], c.kd[j], c.stiffness[j])));
        }
        if self.ctl.kind().is_position_mode() {
            s.mode = ModeOfOperation::CSP;
        }
        s
    }

    fn start(&mut self, meas: &Measured, t: f64) {
        self.est.reset();
        let raw = RawSample {
            theta: meas.theta,
            current: meas.isq,
            tau: Some(meas.tau),
            q_link: None,
        };
        let q0 = match self.est.update(&raw, self.period) {
            Ok(m) => m.q,
            Err(e) => {
                self.error(format!("first measurement unusable: {e}"));
                meas.theta
            }
        };
        self.est.reset();
        self.last_t = None;
        self.stream = None;
        self.segments = vec![(t, Trajectory::Hold(q0))];
        self.last_ref = Reference::hold(q0);
        self.status.path_window = None;
        if let Some(p) = self.program.take() {
            if let Err(e) = self.plan(p, t) {
                self.error(format!("{e}; holding"));
                self.segments = vec![(t, Trajectory::Hold(q0))];
            }
        }
    }

    fn step(&mut self, meas: &Measured, t: f64) -> DriveCommand {
        let dt = self.last_t.map_or(self.period, |l| (t - l).max(1e-6));
        self.last_t = Some(t);
        let raw = RawSample {
            theta: meas.theta,
            current: meas.isq,
            tau: Some(meas.tau),
            q_link: None,
        };
        let est = match self.est.update(&raw, dt) {
            Ok(m) => m,
            Err(e) => {
                self.error(format!("estimator: {e}"));
                // Non-finite measurements: the controller gets them and answers with its safe
                // command (zero torque / last position), latching a fault.
                JointMeasurements {
                    q: [f64::NAN; 6],
                    ..Default::default()
                }
            }
        };
        let source_ref: Option<&mut dyn ReferenceSource> =
            match (self.jog.as_mut(), self.stream.as_mut()) {
                (Some(j), _) => Some(j),
                (None, Some(s)) => Some(s.as_mut()),
                (None, None) => None,
            };
        let (r, source, busy) = match source_ref {
            Some(s) => {
                let r = s.next(t, dt, &self.last_ref, &est);
                let name = s.name();
                if !r.is_finite() {
                    self.error(format!("{name}: non-finite reference; holding"));
                    self.play_from(t, Trajectory::Hold(self.last_ref.q));
                    (self.planned(t), "hold", false)
                } else if s.is_idle() {
                    // At rest with nothing pending: an exact hold from here on.
                    self.play_from(t, Trajectory::Hold(r.q));
                    (Reference::hold(r.q), "hold", false)
                } else {
                    (r, name, true)
                }
            }
            None => {
                let (t0, tr) = self.segment(t);
                let (source, end) = match tr {
                    Trajectory::Hold(_) => ("hold", *t0),
                    Trajectory::Move(m) => ("move", t0 + m.duration()),
                    Trajectory::Path(p) => ("path", t0 + p.duration()),
                    Trajectory::Linear(l) => ("move_pose", t0 + l.duration()),
                };
                (self.planned(t), source, t < end)
            }
        };
        self.last_ref = r;
        let cmd = self.ctl.step(&est, &r, dt);
        let out = match cmd {
            Actuation::Torque { tau } => DriveCommand {
                torque: tau,
                position: None,
            },
            Actuation::Position {
                theta,
                torque_offset,
            } => DriveCommand {
                torque: [0.0; 6],
                position: Some((theta, torque_offset)),
            },
        };
        let saturated = self.ctl.saturated();
        let st = &mut self.status;
        st.t = t;
        st.reference = r;
        st.estimate = est;
        st.torque = match cmd {
            Actuation::Torque { tau } => tau,
            Actuation::Position { torque_offset, .. } => torque_offset,
        };
        st.source = source;
        st.busy = busy;
        st.saturated = saturated;
        if saturated.iter().any(|s| *s) {
            st.saturated_cycles += 1;
        }
        st.controller_fault = self.ctl.fault().map(|f| format!("{f:?}"));
        // Into the status's own buffers: the report costs no allocation per cycle.
        match (&self.jog, &mut st.jog) {
            (Some(j), Some(s)) => j.status_into(s),
            (Some(j), s) => *s = Some(j.status()),
            (None, s) => *s = None,
        }
        out
    }

    fn hold(&mut self, t: f64) {
        let q = self.last_ref.q;
        self.play_from(t, Trajectory::Hold(q));
        self.status.path_window = None;
    }

    fn command(&mut self, cmd: MotionCommand, t: f64) -> Result<(), String> {
        match cmd {
            MotionCommand::Program(p) => self.plan(p, t),
            MotionCommand::Stream(s) => {
                self.segments.retain(|(st, _)| *st <= t);
                self.jog = None;
                self.stream = Some(s);
                self.status.path_window = None;
                Ok(())
            }
            MotionCommand::Jog(input) => {
                if let Some(jog) = self.jog.as_mut() {
                    return jog.input(input, t).map_err(|e| e.to_string());
                }
                if matches!(input, JogInput::Stop) {
                    return Ok(());
                }
                // The engine starts at the reference in force, so the switch is bumpless (a
                // move under way hands over its state, velocity included). It is installed
                // only once it has accepted the input: a refused jog changes nothing.
                let mut e = JogEngine::new(
                    self.arm.clone(),
                    &self.params,
                    self.jog_limits.clone(),
                    &self.last_ref,
                )
                .map_err(|e| e.to_string())?;
                e.input(input, t).map_err(|e| e.to_string())?;
                self.segments.retain(|(st, _)| *st <= t);
                self.stream = None;
                self.status.path_window = None;
                self.jog = Some(e);
                Ok(())
            }
        }
    }

    fn status(&self) -> &MotionStatus {
        &self.status
    }

    fn take_errors(&mut self) -> Vec<String> {
        std::mem::take(&mut self.errors)
    }
}
