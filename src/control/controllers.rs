//! The five controllers of DESIGN.md "Control", behind one [`Controller`].
//!
//! All torques are link side (N·m after the gear; the motor torque of eq. 17 is N·τm here).
//!
//! | kind | mode | law (per joint, e = q_d − q) |
//! |---|---|---|
//! | `pd` | CST | τ = Kp·e + Kd·ė + g(q) |
//! | `pd-motor` | CST | τ = Kp·(θ_d − θ) + Kd·(q̇_d − θ̇) + g(q), θ_d = q_d + g(q_d)/K |
//! | `sp` | CST | τd = Kp·e + Kd·ė + g(q) [+ M(q)q̈_d + C(q,q̇_d)q̇_d]; the drive closes τm = τd − Kτ(τ − τd) − Dτ·τ̇ |
//! | `sp-central` | CST | τm = τd − Kτ(τ − τd) − ε·Dτ·τ̇, τd as in `sp`, all at the bus rate |
//! | `pd-drive` | CSP | θ_target = q_d(t+T) + g(q_d(t+T))/K, torque offset g(q_d(t+T)); the drive's PD |
//!
//! ## Why the slow/fast split (`sp`)
//! With K = Kε/ε² the elastic arm separates into a slow rigid model in q and a fast, lightly
//! damped oscillation of the joint torque τ (seed paper eq. 8–13). Eq. 17 controls them apart:
//! τd is an ordinary rigid-arm law on (q, q̇) — it only needs the bus rate — while the torque
//! feedback −Kτ(τ − τd) − Dτ·τ̇ acts on the fast mode at 15–60 Hz and must run where τ is
//! measured, at the drive's 4 kHz, not behind a 2 ms bus period with a period of delay (that delay
//! costs 40–80° of phase at the joint modes, which is why `sp-central` gains little).
//!
//! ## What (I + Kτ)⁻¹ does
//! Substituting eq. 17 into the motor equation B·θ̈ + τ = τm and taking the quasi-steady state
//! gives (M(q) + (I + Kτ)⁻¹·B)·q̈ + C·q̇ + g = τd (eq. 16 with τs = (I + Kτ)τd/N): the rotor
//! inertia B = N²·Jm that the outer loop has to move is divided by (1 + Kτ). For the UR5's joints
//! 1–3, B ≈ 1.33 kg·m² is comparable to the link inertia, so Kτ = 3 removes most of the "motor
//! mass" from the slow loop, which is what lets its gains rise. Dτ damps the torque mode, whose
//! frequency √(K(1 + Kτ)/B) rises with Kτ.
//!
//! ## Safety
//! Every torque leaving a controller is clamped to the joint's torque limit; a position target to
//! the position limits widened by the deflection at the torque limit. A non-finite input (or an
//! output that overflows) latches a [`ControlFault`] and the controller returns its safe command
//! until [`Controller::clear_fault`]: zero torque for the CST controllers (the bridge's fault
//! reaction — quick stop, brakes — owns the arm from there; a controller that keeps pushing torque
//! computed from garbage is worse), and the last good position target for `pd-drive` (holding
//! where it was, as a CSP drive does). Never NaN.
//!
//! ## Bumpless switching
//! After [`Controller::switch_to`] (or [`Controller::clear_fault`]) the first step measures the
//! difference between the last command sent and the new law's output, adds it so that the first
//! command equals the last, and lets it decay with `bumpless_time_constant_s`.

use crate::control::{ControlConfig, ControllerKind, JointMeasurements, JointParams, Reference};
use crate::model::{Dynamics, Joints};
use serde::Serialize;

/// What the bridge sends to the drives.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum Command {
    /// CST: link-side torque targets, N·m (the bridge converts to ‰ of rated torque).
    Torque {
        /// Target torque per joint, N·m.
        tau: Joints,
    },
    /// CSP: motor-side position targets in link units and a gravity torque offset.
    Position {
        /// Target motor angle θ (rotor angle / N), rad.
        theta: Joints,
        /// Torque offset, N·m.
        torque_offset: Joints,
    },
}

impl Command {
    /// True when every number is finite.
    pub fn is_finite(&self) -> bool {
        match self {
            Command::Torque { tau } => tau.iter().all(|x| x.is_finite()),
            Command::Position {
                theta,
                torque_offset,
            } => theta
                .iter()
                .chain(torque_offset.iter())
                .all(|x| x.is_finite()),
        }
    }
}

/// Why a controller fell back to its safe command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, thiserror::Error)]
pub enum ControlFault {
    /// A measurement was NaN or infinite.
    #[error("non-finite measurement")]
    NonFiniteMeasurement,
    /// The reference was NaN or infinite.
    #[error("non-finite reference")]
    NonFiniteReference,
    /// The time step was not a positive finite number.
    #[error("bad time step")]
    BadTimeStep,
    /// The law produced a non-finite number (gains far out of range).
    #[error("non-finite controller output")]
    NonFiniteOutput,
}

/// Gains of the drives' joint-torque loop (`sp`), to be written to the drives at boot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DriveTorqueLoop {
    /// Kτ per joint.
    pub k_tau: Joints,
    /// Dτ per joint, s.
    pub d_tau: Joints,
}

/// Gains of the drives' position loop (`pd-drive`), to be written to the drives at boot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DrivePositionLoop {
    /// N·m/rad on the motor angle (link units).
    pub kp: Joints,
    /// N·m·s/rad.
    pub kd: Joints,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Bump {
    None,
    Pending,
    Torque(Joints),
    Position { theta: Joints, offset: Joints },
}

/// One of the five controllers, with its gains, the plant constants it needs and its state
/// (last command, bumpless offset, fault latch).
#[derive(Debug, Clone)]
pub struct Controller {
    kind: ControllerKind,
    cfg: ControlConfig,
    params: JointParams,
    dynamics: Dynamics,
    fault: Option<ControlFault>,
    bump: Bump,
    last: Option<Command>,
    saturated: [bool; 6],
}

fn clamp(x: f64, lim: f64) -> f64 {
    x.clamp(-lim, lim)
}

impl Controller {
    /// A controller of `kind` with gains from `cfg`.
    pub fn new(
        kind: ControllerKind,
        cfg: &ControlConfig,
        params: &JointParams,
        dynamics: Dynamics,
    ) -> Self {
        Self {
            kind,
            cfg: cfg.clone(),
            params: params.clone(),
            dynamics,
            fault: None,
            bump: Bump::None,
            last: None,
            saturated: [false; 6],
        }
    }

    /// From a validated configuration: its `[control]` gains and the controller it names.
    pub fn from_config(cfg: &crate::config::Config) -> Self {
        Self::new(
            cfg.control.controller,
            &cfg.control,
            &JointParams::from_config(cfg),
            Dynamics::from_config(cfg),
        )
    }

    /// The running controller.
    pub fn kind(&self) -> ControllerKind {
        self.kind
    }

    /// The gains in use.
    pub fn config(&self) -> &ControlConfig {
        &self.cfg
    }

    /// Replaces the gains (the tuner's entry point). The drive-side gains take effect only once
    /// the bridge writes them to the drives.
    pub fn set_config(&mut self, cfg: &ControlConfig) {
        self.cfg = cfg.clone();
    }

    /// The latched fault, if any.
    pub fn fault(&self) -> Option<ControlFault> {
        self.fault
    }

    /// Clears the fault; the next step re-anchors bumplessly from the safe command.
    pub fn clear_fault(&mut self) {
        if self.fault.take().is_some() {
            self.bump = Bump::Pending;
        }
    }

    /// Which joints the last step clamped to their limit.
    pub fn saturated(&self) -> [bool; 6] {
        self.saturated
    }

    /// The last command returned.
    pub fn last_command(&self) -> Option<&Command> {
        self.last.as_ref()
    }

    /// Forgets the last command and any bumpless offset (a fresh start, e.g. after enabling).
    pub fn reset(&mut self) {
        self.last = None;
        self.bump = Bump::None;
        self.fault = None;
    }

    /// Switches to another controller; the first command after the switch equals the last one.
    pub fn switch_to(&mut self, kind: ControllerKind) {
        if kind != self.kind {
            self.kind = kind;
            if self.last.is_some() {
                self.bump = Bump::Pending;
            }
        }
    }

    /// The drives' torque-loop gains when the running controller needs them (`sp`).
    pub fn drive_torque_loop(&self) -> Option<DriveTorqueLoop> {
        (self.kind == ControllerKind::Sp).then_some(DriveTorqueLoop {
            k_tau: self.cfg.sp.k_tau,
            d_tau: self.cfg.sp.d_tau,
        })
    }

    /// The drives' position-loop gains when the running controller needs them (`pd-drive`).
    pub fn drive_position_loop(&self) -> Option<DrivePositionLoop> {
        (self.kind == ControllerKind::PdDrive).then_some(DrivePositionLoop {
            kp: self.cfg.pd_drive.kp,
            kd: self.cfg.pd_drive.kd,
        })
    }

    /// The law's output without the bumpless offset and without saturation.
    fn law(&self, m: &JointMeasurements, r: &Reference) -> Command {
        let k = &self.params.stiffness;
        let lim = &self.params.torque_limit;
        let pd = |kp: &Joints, kd: &Joints, ff: bool| -> Joints {
            let base = if ff {
                // M(q)q̈d + C(q,q̇d)q̇d + g(q) in one RNEA pass.
                self.dynamics.rnea(&m.q, &r.qd, &r.qdd)
            } else {
                self.dynamics.gravity_torque(&m.q)
            };
            std::array::from_fn(|i| {
                kp[i] * (r.q[i] - m.q[i]) + kd[i] * (r.qd[i] - m.qd[i]) + base[i]
            })
        };
        match self.kind {
            ControllerKind::Pd => Command::Torque {
                tau: pd(&self.cfg.pd.kp, &self.cfg.pd.kd, false),
            },
            ControllerKind::PdMotor => {
                let g = self.dynamics.gravity_torque(&m.q);
                let gd = self.dynamics.gravity_torque(&r.q);
                let (kp, kd) = (&self.cfg.pd_motor.kp, &self.cfg.pd_motor.kd);
                Command::Torque {
                    tau: std::array::from_fn(|i| {
                        let theta_d = r.q[i] + gd[i] / k[i];
                        kp[i] * (theta_d - m.theta[i]) + kd[i] * (r.qd[i] - m.theta_d[i]) + g[i]
                    }),
                }
            }
            ControllerKind::Sp => {
                let g = &self.cfg.sp;
                Command::Torque {
                    tau: pd(&g.kp, &g.kd, g.feed_forward),
                }
            }
            ControllerKind::SpCentral => {
                let g = &self.cfg.sp_central;
                let td = pd(&g.kp, &g.kd, g.feed_forward);
                Command::Torque {
                    tau: std::array::from_fn(|i| {
                        let td = clamp(td[i], lim[i]);
                        td - g.k_tau[i] * (m.tau[i] - td) - g.d_tau[i] * m.tau_d[i]
                    }),
                }
            }
            ControllerKind::PdDrive => {
                let gn = self.dynamics.gravity_torque(&r.q_next);
                Command::Position {
                    theta: std::array::from_fn(|i| r.q_next[i] + gn[i] / k[i]),
                    torque_offset: gn,
                }
            }
        }
    }

    /// Clamps a command to the limits and records which joints saturated.
    fn saturate(&mut self, c: Command) -> Command {
        let lim = self.params.torque_limit;
        let mut sat = [false; 6];
        let out = match c {
            Command::Torque { tau } => Command::Torque {
                tau: std::array::from_fn(|i| {
                    sat[i] = tau[i].abs() > lim[i];
                    clamp(tau[i], lim[i])
                }),
            },
            Command::Position {
                theta,
                torque_offset,
            } => Command::Position {
                theta: std::array::from_fn(|i| {
                    let [lo, hi] = self.params.position_limits[i];
                    let defl = lim[i] / self.params.stiffness[i];
                    let (lo, hi) = (lo - defl, hi + defl);
                    sat[i] |= theta[i] < lo || theta[i] > hi;
                    theta[i].clamp(lo, hi)
                }),
                torque_offset: std::array::from_fn(|i| {
                    sat[i] |= torque_offset[i].abs() > lim[i];
                    clamp(torque_offset[i], lim[i])
                }),
            },
        };
        self.saturated = sat;
        out
    }

    /// The safe command after a fault.
    fn safe(&self, m: &JointMeasurements, r: &Reference) -> Command {
        if self.kind.is_position_mode() {
            if let Some(c @ Command::Position { .. }) = self.last {
                return c;
            }
            // Nothing held yet: stay where the motor is (or where it was asked to be).
            let pick = |i: usize| {
                [m.theta[i], r.q_next[i], r.q[i]]
                    .into_iter()
                    .find(|x| x.is_finite())
                    .unwrap_or(0.0)
            };
            Command::Position {
                theta: std::array::from_fn(|i| {
                    let [lo, hi] = self.params.position_limits[i];
                    pick(i).clamp(lo, hi)
                }),
                torque_offset: [0.0; 6],
            }
        } else {
            Command::Torque { tau: [0.0; 6] }
        }
    }

    /// The torque the drives are producing under a previous command, for a bumpless anchor
    /// across modes (CSP → CST: what the drive's own PD made of the last position target).
    fn torque_of(&self, c: &Command, m: &JointMeasurements) -> Joints {
        match *c {
            Command::Torque { tau } => tau,
            Command::Position {
                theta,
                torque_offset,
            } => {
                let g = &self.cfg.pd_drive;
                std::array::from_fn(|i| {
                    g.kp[i] * (theta[i] - m.theta[i]) - g.kd[i] * m.theta_d[i] + torque_offset[i]
                })
            }
        }
    }

    /// One control cycle: measurements at SYNC n, reference for the command applied from SYNC
    /// n+1, `dt` the period since the previous step, s.
    pub fn step(&mut self, meas: &JointMeasurements, reference: &Reference, dt: f64) -> Command {
        let fault = if !meas.is_finite() {
            Some(ControlFault::NonFiniteMeasurement)
        } else if !reference.is_finite() {
            Some(ControlFault::NonFiniteReference)
        } else if !(dt.is_finite() && dt > 0.0) {
            Some(ControlFault::BadTimeStep)
        } else {
            None
        };
        if self.fault.is_none() {
            self.fault = fault;
        }
        if self.fault.is_some() {
            let c = self.saturate(self.safe(meas, reference));
            self.last = Some(c);
            return c;
        }
        let raw = self.law(meas, reference);
        if !raw.is_finite() {
            self.fault = Some(ControlFault::NonFiniteOutput);
            let c = self.saturate(self.safe(meas, reference));
            self.last = Some(c);
            return c;
        }
        if self.bump == Bump::Pending {
            self.bump = match (self.last, raw) {
                (None, _) => Bump::None,
                (Some(last), Command::Torque { tau }) => {
                    let t_last = self.torque_of(&last, meas);
                    Bump::Torque(std::array::from_fn(|i| t_last[i] - tau[i]))
                }
                (
                    Some(Command::Position {
                        theta: lt,
                        torque_offset: lo,
                    }),
                    Command::Position {
                        theta,
                        torque_offset,
                    },
                ) => Bump::Position {
                    theta: std::array::from_fn(|i| lt[i] - theta[i]),
                    offset: std::array::from_fn(|i| lo[i] - torque_offset[i]),
                },
                (
                    Some(Command::Torque { tau: lt }),
                    Command::Position {
                        theta,
                        torque_offset,
                    },
                ) => Bump::Position {
                    // CST → CSP: target the motor where it is, with the last torque as offset.
                    theta: std::array::from_fn(|i| meas.theta[i] - theta[i]),
                    offset: std::array::from_fn(|i| lt[i] - torque_offset[i]),
                },
            };
        }
        let with_bump = match (raw, self.bump) {
            (Command::Torque { tau }, Bump::Torque(b)) => Command::Torque {
                tau: std::array::from_fn(|i| tau[i] + b[i]),
            },
            (
                Command::Position {
                    theta,
                    torque_offset,
                },
                Bump::Position { theta: bt, offset },
            ) => Command::Position {
                theta: std::array::from_fn(|i| theta[i] + bt[i]),
                torque_offset: std::array::from_fn(|i| torque_offset[i] + offset[i]),
            },
            (c, _) => c,
        };
        // Decay the offset for the next cycle.
        let decay = (-dt / self.cfg.bumpless_time_constant_s).exp();
        self.bump = match self.bump {
            Bump::Torque(b) => Bump::Torque(b.map(|x| x * decay)),
            Bump::Position { theta, offset } => Bump::Position {
                theta: theta.map(|x| x * decay),
                offset: offset.map(|x| x * decay),
            },
            b => b,
        };
        let out = self.saturate(with_bump);
        if !out.is_finite() {
            self.fault = Some(ControlFault::NonFiniteOutput);
            let c = self.saturate(self.safe(meas, reference));
            self.last = Some(c);
            return c;
        }
        self.last = Some(out);
        out
    }
}
