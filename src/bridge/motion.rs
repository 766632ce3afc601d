//! The bridge's motion layer: estimator → trajectory reference → controller, behind the
//! master's [`CycleController`] interface. One instance per run.
//!
//! At start it holds the pose it finds (bumpless), then plays its program: an optional joint
//! move to the path's start, then the path, then a hold at the path's end. A [`Probe`] shared
//! with the caller exposes each cycle's reference, estimate and command (for metrics, plots and
//! the status line) without the master knowing about it.

use super::master::{CycleController, DriveCommand, Measured};
use super::plan::DriveSetup;
use crate::canopen::cia402::word::ModeOfOperation;
use crate::config::Config;
use crate::control::estimator::{Estimator, RawSample};
use crate::control::trajectory::MoveTiming;
use crate::control::{
    Command, Controller, ControllerKind, JointMeasurements, JointParams, Reference, Trajectory,
};
use std::cell::RefCell;
use std::rc::Rc;

/// What one cycle looked like.
#[derive(Debug, Clone, Copy, Default)]
pub struct Sample {
    /// Controller time, s.
    pub t: f64,
    /// Reference used.
    pub reference: Reference,
    /// Estimate from the bus measurements.
    pub estimate: JointMeasurements,
    /// Torque sent (CST) or torque offset (CSP), N·m.
    pub torque: [f64; 6],
}

/// Shared view of the motion layer.
#[derive(Debug, Default)]
pub struct Probe {
    /// Latest cycle.
    pub last: Option<Sample>,
    /// Cycles so far.
    pub cycles: u64,
    /// Controller time at which the path starts and comes to rest (None before planning).
    pub path_window: Option<(f64, f64)>,
    /// Planning or estimation errors (reported once each).
    pub errors: Vec<String>,
    /// Cycles in which the controller clamped some joint to its torque limit.
    pub saturated_cycles: u64,
}

/// What to do after anchoring.
#[derive(Debug, Clone)]
pub enum Program {
    /// Hold the pose found.
    Hold,
    /// Hold for `settle_s`, move to the path's start (if not there), run the path, hold.
    Path {
        /// The path (its start pose is where the move goes).
        path: Trajectory,
        /// Hold before starting, s.
        settle_s: f64,
    },
}

/// The motion layer.
pub struct Motion {
    ctl: Controller,
    est: Estimator,
    params: JointParams,
    period: f64,
    program: Program,
    segments: Vec<(f64, Trajectory)>,
    last_t: Option<f64>,
    last_ref: Reference,
    probe: Rc<RefCell<Probe>>,
}

impl Motion {
    /// A motion layer for `kind` with the configuration's gains.
    pub fn new(cfg: &Config, kind: ControllerKind, program: Program) -> (Self, Rc<RefCell<Probe>>) {
        Self::with_gains(cfg, &cfg.control, kind, program)
    }

    /// With explicit gains (the tuner's candidates) instead of the configuration's.
    pub fn with_gains(
        cfg: &Config,
        gains: &crate::control::ControlConfig,
        kind: ControllerKind,
        program: Program,
    ) -> (Self, Rc<RefCell<Probe>>) {
        let params = JointParams::from_config(cfg);
        let mut ctl = Controller::new(
            kind,
            gains,
            &params,
            crate::model::Dynamics::from_config(cfg),
        );
        ctl.reset();
        let probe = Rc::new(RefCell::new(Probe::default()));
        (
            Self {
                est: Estimator::new(&params, &cfg.control.estimator),
                ctl,
                params,
                period: cfg.bus.sync_period_us as f64 * 1e-6,
                program,
                segments: Vec::new(),
                last_t: None,
                last_ref: Reference::default(),
                probe: probe.clone(),
            },
            probe,
        )
    }

    fn reference(&self, t: f64) -> Reference {
        let (t0, tr) = self
            .segments
            .iter()
            .rev()
            .find(|(s, _)| *s <= t)
            .or(self.segments.first())
            .expect("a hold segment exists from start");
        tr.reference((t - t0).max(0.0), self.period)
    }

    fn error(&self, e: String) {
        let mut p = self.probe.borrow_mut();
        if !p.errors.contains(&e) {
            tracing::error!("{e}");
            p.errors.push(e);
        }
    }
}

impl CycleController for Motion {
    fn setup(&self) -> DriveSetup {
        let mut s = DriveSetup::cst();
        if let Some(l) = self.ctl.drive_torque_loop() {
            s.torque_loop = Some(std::array::from_fn(|j| (l.k_tau[j], l.d_tau[j])));
        }
        if let Some(p) = self.ctl.drive_position_loop() {
            s.mode = ModeOfOperation::CSP;
            s.csp_gains = Some(std::array::from_fn(|j| (p.kp[j], p.kd[j])));
        }
        if self.ctl.kind() == ControllerKind::PdDrive {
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
        self.segments = vec![(t, Trajectory::Hold(q0))];
        self.last_ref = Reference::hold(q0);
        if let Program::Path { path, settle_s } = &self.program {
            let start = path.sample(0.0).q;
            let mut t1 = t + settle_s;
            let far = q0.iter().zip(&start).any(|(a, b)| (a - b).abs() > 1e-3);
            if far {
                match Trajectory::joint_move(
                    &Reference::hold(q0),
                    &start,
                    &self.params,
                    MoveTiming::LimitFraction(0.25),
                ) {
                    Ok(m) => {
                        let d = m.duration();
                        self.segments.push((t1, m));
                        t1 += d + 0.3;
                    }
                    Err(e) => {
                        self.error(format!(
                            "cannot plan the move to the path's start: {e}; holding"
                        ));
                        return;
                    }
                }
            }
            let d = path.duration();
            self.segments.push((t1, path.clone()));
            self.probe.borrow_mut().path_window = Some((t1, t1 + d));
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
        let r = self.reference(t);
        self.last_ref = r;
        let cmd = self.ctl.step(&est, &r, dt);
        let out = match cmd {
            Command::Torque { tau } => DriveCommand {
                torque: tau,
                position: None,
            },
            Command::Position {
                theta,
                torque_offset,
            } => DriveCommand {
                torque: [0.0; 6],
                position: Some((theta, torque_offset)),
            },
        };
        let mut p = self.probe.borrow_mut();
        p.cycles += 1;
        if self.ctl.saturated().iter().any(|s| *s) {
            p.saturated_cycles += 1;
        }
        p.last = Some(Sample {
            t,
            reference: r,
            estimate: est,
            torque: match cmd {
                Command::Torque { tau } => tau,
                Command::Position { torque_offset, .. } => torque_offset,
            },
        });
        out
    }

    fn hold(&mut self, t: f64) {
        let q = self.last_ref.q;
        self.segments.retain(|(s, _)| *s <= t);
        self.segments.push((t, Trajectory::Hold(q)));
        self.probe.borrow_mut().path_window = None;
    }
}
