//! The six controllers (docs/architecture.md, "Control"), behind one [`Controller`].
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
//! | `sp-drive` | CSP | streamed as `pd-drive` (θ_target = q_d + τ_ff/K, offset τ_ff); the drive runs all of eq. 17 |
//!
//! Every `sp` variant computes eq. 17 with [`crate::control::eq17`], the one implementation.
//!
//! ## Why the slow/fast split (`sp`)
//! With K = Kε/ε² the elastic arm separates into a slow rigid model in q and a fast, lightly
//! damped oscillation of the joint torque τ (Li, Wang & Cao 2018, eq. 8–13; docs/control.md). Eq. 17 controls them apart:
//! τd is an ordinary rigid-arm law on (q, q̇) — it only needs the bus rate — while the torque
//! feedback −Kτ(τ − τd) − Dτ·τ̇ acts on the fast mode at 15–60 Hz and must run where τ is
//! measured, at the drive's 4 kHz, not behind a 2 ms bus period with a period of delay (that delay
//! costs 40–80° of phase at the joint modes, which is why `sp-central` gains little).
//!
//! ## What (I + Kτ)⁻¹ does
//! Substituting eq. 17 into the motor equation B·θ̈ + τ = τm and taking the quasi-steady state
//! gives (M(q) + (I + Kτ)⁻¹·B)·q̈ + C·q̇ + g = τd (eq. 16 with τs = (I + Kτ)τd/N): the rotor
//! inertia B = N²·Jm that the outer loop has to move is divided by (1 + Kτ). For the UR5's joints
//! 1–3, B ≈ 1.33 kg·m² is comparable to the link inertia, so Kτ = 1 halves the "motor
//! mass" the slow loop has to move, which is what lets its gains rise. Dτ damps the torque mode, whose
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

use crate::control::eq17;
use crate::control::{ControlConfig, ControllerKind, JointMeasurements, JointParams, Reference};
use crate::model::{Dynamics, Joints};
use serde::Serialize;

/// What a controller asks of the drives this cycle (the bridge encodes it into RPDOs). Named
/// apart from `bridge::master::Command` (requests to the master) and the CiA 402 controlword
/// `Command`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum Actuation {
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

impl Actuation {
    /// True when every number is finite.
    pub fn is_finite(&self) -> bool {
        match self {
            Actuation::Torque { tau } => tau.iter().all(|x| x.is_finite()),
            Actuation::Position {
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

/// Gains of the drives' composite loop (`sp-drive`, object 0x2050), written at boot; the fast
/// part's Kτ, Dτ go to the torque loop (0x2010) as for `sp`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DriveCompositeLoop {
    /// Slow-part stiffness on the link angle, N·m/rad.
    pub kp: Joints,
    /// Slow-part damping, N·m·s/rad.
    pub kd: Joints,
    /// Nominal joint stiffness the drive estimates q = θ − τ/K with, N·m/rad.
    pub stiffness: Joints,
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
    last: Option<Actuation>,
    saturated: [bool; 6],
    /// ∫e dt per joint (integral action), rad·s.
    integral: Joints,
}

/// Velocity scale of the friction feed-forward's tanh, rad/s.
pub const FRICTION_FF_VELOCITY: f64 = 0.005;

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
            integral: [0.0; 6],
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
    pub fn last_command(&self) -> Option<&Actuation> {
        self.last.as_ref()
    }

    /// Forgets the last command and any bumpless offset (a fresh start, e.g. after enabling).
    pub fn reset(&mut self) {
        self.last = None;
        self.bump = Bump::None;
        self.fault = None;
        self.integral = [0.0; 6];
    }

    /// The integral gains of the running controller.
    fn ki(&self) -> &Joints {
        match self.kind {
            ControllerKind::Pd => &self.cfg.pd.ki,
            ControllerKind::PdMotor => &self.cfg.pd_motor.ki,
            ControllerKind::Sp => &self.cfg.sp.ki,
            ControllerKind::SpCentral => &self.cfg.sp_central.ki,
            ControllerKind::PdDrive => &self.cfg.pd_drive.ki,
            ControllerKind::SpDrive => &self.cfg.sp_drive.ki,
        }
    }

    /// The error the running controller's proportional term acts on: the motor angle for
    /// `pd-motor` and `pd-drive` (toward q_d + g(q_d)/K), the link angle for the others.
    fn p_error(&self, m: &JointMeasurements, r: &Reference) -> Joints {
        match self.kind {
            ControllerKind::PdMotor | ControllerKind::PdDrive => {
                let gd = self.dynamics.gravity_torque(&r.q);
                std::array::from_fn(|i| r.q[i] + gd[i] / self.params.stiffness[i] - m.theta[i])
            }
            _ => std::array::from_fn(|i| r.q[i] - m.q[i]),
        }
    }

    /// Integral action and friction feed-forward, the same for every controller: what is added
    /// to the torque (CST) or the torque offset (CSP), N·m.
    fn extra_torque(&self, r: &Reference) -> Joints {
        let ki = self.ki();
        std::array::from_fn(|i| {
            let lim = self.cfg.integral_limit_fraction * self.params.torque_limit[i];
            let int = clamp(ki[i] * self.integral[i], lim);
            let fric = if self.cfg.friction_feed_forward {
                self.params.coulomb_friction[i] * (r.qd[i] / FRICTION_FF_VELOCITY).tanh()
            } else {
                0.0
            };
            int + fric
        })
    }

    /// Advances ∫e dt by one period (held while the last command was clamped, and within the
    /// anti-windup limit).
    fn integrate(&mut self, m: &JointMeasurements, r: &Reference, dt: f64) {
        let e = self.p_error(m, r);
        let ki = *self.ki();
        for i in 0..6 {
            if ki[i] <= 0.0 {
                self.integral[i] = 0.0;
                continue;
            }
            if self.saturated[i] {
                continue;
            }
            let lim = self.cfg.integral_limit_fraction * self.params.torque_limit[i] / ki[i];
            self.integral[i] = (self.integral[i] + e[i] * dt).clamp(-lim, lim);
        }
    }

    /// Switches to another controller; the first command after the switch equals the last one.
    pub fn switch_to(&mut self, kind: ControllerKind) {
        if kind != self.kind {
            self.kind = kind;
            self.integral = [0.0; 6];
            if self.last.is_some() {
                self.bump = Bump::Pending;
            }
        }
    }

    /// The drives' torque-loop gains when the running controller needs them (`sp`).
    pub fn drive_torque_loop(&self) -> Option<DriveTorqueLoop> {
        match self.kind {
            ControllerKind::Sp => Some(DriveTorqueLoop {
                k_tau: self.cfg.sp.k_tau,
                d_tau: self.cfg.sp.d_tau,
            }),
            ControllerKind::SpDrive => Some(DriveTorqueLoop {
                k_tau: self.cfg.sp_drive.k_tau,
                d_tau: self.cfg.sp_drive.d_tau,
            }),
            _ => None,
        }
    }

    /// The drives' composite-loop gains when the running controller needs them (`sp-drive`).
    pub fn drive_composite_loop(&self) -> Option<DriveCompositeLoop> {
        (self.kind == ControllerKind::SpDrive).then_some(DriveCompositeLoop {
            kp: self.cfg.sp_drive.kp,
            kd: self.cfg.sp_drive.kd,
            stiffness: self.params.stiffness,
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
    fn law(&self, m: &JointMeasurements, r: &Reference) -> Actuation {
        let k = &self.params.stiffness;
        let lim = &self.params.torque_limit;
        let extra = self.extra_torque(r);
        let pd = |kp: &Joints, kd: &Joints, ff: bool| -> Joints {
            let base = if ff {
                // M(q)q̈d + C(q,q̇d)q̇d + g(q) in one RNEA pass.
                self.dynamics.rnea(&m.q, &r.qd, &r.qdd)
            } else {
                self.dynamics.gravity_torque(&m.q)
            };
            std::array::from_fn(|i| {
                eq17::slow(
                    kp[i],
                    kd[i],
                    r.q[i] - m.q[i],
                    r.qd[i] - m.qd[i],
                    base[i] + extra[i],
                )
            })
        };
        match self.kind {
            ControllerKind::Pd => Actuation::Torque {
                tau: pd(&self.cfg.pd.kp, &self.cfg.pd.kd, self.cfg.feed_forward),
            },
            ControllerKind::PdMotor => {
                let g = if self.cfg.feed_forward {
                    self.dynamics.rnea(&m.q, &r.qd, &r.qdd)
                } else {
                    self.dynamics.gravity_torque(&m.q)
                };
                let gd = self.dynamics.gravity_torque(&r.q);
                let (kp, kd) = (&self.cfg.pd_motor.kp, &self.cfg.pd_motor.kd);
                Actuation::Torque {
                    tau: std::array::from_fn(|i| {
                        let theta_d = r.q[i] + gd[i] / k[i];
                        kp[i] * (theta_d - m.theta[i])
                            + kd[i] * (r.qd[i] - m.theta_d[i])
                            + g[i]
                            + extra[i]
                    }),
                }
            }
            ControllerKind::Sp => {
                let g = &self.cfg.sp;
                Actuation::Torque {
                    tau: pd(&g.kp, &g.kd, g.feed_forward || self.cfg.feed_forward),
                }
            }
            ControllerKind::SpCentral => {
                let g = &self.cfg.sp_central;
                let td = pd(&g.kp, &g.kd, g.feed_forward || self.cfg.feed_forward);
                Actuation::Torque {
                    tau: std::array::from_fn(|i| {
                        let td = clamp(td[i], lim[i]);
                        eq17::fast(td, m.tau[i], m.tau_d[i], g.k_tau[i], g.d_tau[i])
                    }),
                }
            }
            ControllerKind::PdDrive => {
                let gn = self.dynamics.gravity_torque(&r.q_next);
                let offset = if self.cfg.feed_forward {
                    self.dynamics.rnea(&r.q_next, &r.qd, &r.qdd)
                } else {
                    gn
                };
                Actuation::Position {
                    theta: std::array::from_fn(|i| r.q_next[i] + gn[i] / k[i]),
                    torque_offset: std::array::from_fn(|i| offset[i] + extra[i]),
                }
            }
            ControllerKind::SpDrive => {
                // As `pd-drive`, with the deflection of the whole offset, so that the drive's
                // link target θ − offset/K is q_d(t+T) itself.
                let base = if self.cfg.feed_forward || self.cfg.sp_drive.feed_forward {
                    self.dynamics.rnea(&r.q_next, &r.qd, &r.qdd)
                } else {
                    self.dynamics.gravity_torque(&r.q_next)
                };
                let offset: Joints = std::array::from_fn(|i| base[i] + extra[i]);
                Actuation::Position {
                    theta: std::array::from_fn(|i| r.q_next[i] + offset[i] / k[i]),
                    torque_offset: offset,
                }
            }
        }
    }

    /// Clamps a command to the limits and records which joints saturated.
    fn saturate(&mut self, c: Actuation) -> Actuation {
        let lim = self.params.torque_limit;
        let mut sat = [false; 6];
        let out = match c {
            Actuation::Torque { tau } => Actuation::Torque {
                tau: std::array::from_fn(|i| {
                    sat[i] = tau[i].abs() > lim[i];
                    clamp(tau[i], lim[i])
                }),
            },
            Actuation::Position {
                theta,
                torque_offset,
            } => Actuation::Position {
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
    fn safe(&self, m: &JointMeasurements, r: &Reference) -> Actuation {
        if self.kind.is_position_mode() {
            if let Some(c @ Actuation::Position { .. }) = self.last {
                return c;
            }
            // Nothing held yet: stay where the motor is (or where it was asked to be).
            let pick = |i: usize| {
                [m.theta[i], r.q_next[i], r.q[i]]
                    .into_iter()
                    .find(|x| x.is_finite())
                    .unwrap_or(0.0)
            };
            Actuation::Position {
                theta: std::array::from_fn(|i| {
                    let [lo, hi] = self.params.position_limits[i];
                    pick(i).clamp(lo, hi)
                }),
                torque_offset: [0.0; 6],
            }
        } else {
            Actuation::Torque { tau: [0.0; 6] }
        }
    }

    /// The torque the drives are producing under a previous command, for a bumpless anchor
    /// across modes (CSP → CST: what the drive's own PD made of the last position target).
    fn torque_of(&self, c: &Actuation, m: &JointMeasurements) -> Joints {
        match *c {
            Actuation::Torque { tau } => tau,
            Actuation::Position {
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
    pub fn step(&mut self, meas: &JointMeasurements, reference: &Reference, dt: f64) -> Actuation {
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
        self.integrate(meas, reference, dt);
        let raw = self.law(meas, reference);
        if !raw.is_finite() {
            self.fault = Some(ControlFault::NonFiniteOutput);
            let c = self.saturate(self.safe(meas, reference));
            self.last = Some(c);
            return c;
        }
        // On the first step after a switch the output is the anchor itself (exactly the last
        // command, or its cross-mode equivalent) and the offset is what separates it from the
        // new law; from then on the offset decays.
        let mut anchor: Option<Actuation> = None;
        if self.bump == Bump::Pending {
            let a = match (self.last, raw) {
                (None, _) => None,
                (Some(last), Actuation::Torque { .. }) => Some(Actuation::Torque {
                    tau: self.torque_of(&last, meas),
                }),
                (Some(last @ Actuation::Position { .. }), Actuation::Position { .. }) => Some(last),
                // CST → CSP: target the motor where it is, with the last torque as offset.
                (Some(Actuation::Torque { tau }), Actuation::Position { .. }) => {
                    Some(Actuation::Position {
                        theta: meas.theta,
                        torque_offset: tau,
                    })
                }
            };
            self.bump = match (a, raw) {
                (Some(Actuation::Torque { tau: at }), Actuation::Torque { tau }) => {
                    Bump::Torque(std::array::from_fn(|i| at[i] - tau[i]))
                }
                (
                    Some(Actuation::Position {
                        theta: at,
                        torque_offset: ao,
                    }),
                    Actuation::Position {
                        theta,
                        torque_offset,
                    },
                ) => Bump::Position {
                    theta: std::array::from_fn(|i| at[i] - theta[i]),
                    offset: std::array::from_fn(|i| ao[i] - torque_offset[i]),
                },
                _ => Bump::None,
            };
            anchor = a;
        }
        let with_bump = match (anchor, raw, self.bump) {
            (Some(a), _, _) => a,
            (None, Actuation::Torque { tau }, Bump::Torque(b)) => Actuation::Torque {
                tau: std::array::from_fn(|i| tau[i] + b[i]),
            },
            (
                None,
                Actuation::Position {
                    theta,
                    torque_offset,
                },
                Bump::Position { theta: bt, offset },
            ) => Actuation::Position {
                theta: std::array::from_fn(|i| theta[i] + bt[i]),
                torque_offset: std::array::from_fn(|i| torque_offset[i] + offset[i]),
            },
            (None, c, _) => c,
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::control::trajectory::COMFORTABLE_POSE as Q0;
    use crate::control::{Estimator, InstabilityDetector, RawSample};
    use nalgebra::Vector3;
    use proptest::prelude::*;

    fn setup() -> (Config, JointParams, Dynamics) {
        let cfg = Config::preset("ur5").unwrap();
        let p = JointParams::from_config(&cfg);
        let d = Dynamics::from_config(&cfg);
        (cfg, p, d)
    }

    fn ctl(kind: ControllerKind) -> (Controller, JointParams, Dynamics) {
        let (cfg, p, d) = setup();
        (Controller::new(kind, &cfg.control, &p, d.clone()), p, d)
    }

    fn torque(c: Actuation) -> Joints {
        match c {
            Actuation::Torque { tau } => tau,
            other => panic!("expected torque, got {other:?}"),
        }
    }

    #[test]
    fn gravity_compensation_at_zero_error() {
        for kind in ControllerKind::ALL {
            let (mut c, p, d) = ctl(kind);
            let g = d.gravity_torque(&Q0);
            // At rest at q = q_d with the joints carrying gravity: θ = q + g/K, τ = g.
            let m = JointMeasurements::at_rest(&Q0, &g, &p);
            let out = c.step(&m, &Reference::hold(Q0), 0.002);
            match out {
                Actuation::Torque { tau } => {
                    for i in 0..6 {
                        assert!(
                            (tau[i] - g[i]).abs() < 1e-9,
                            "{kind} joint {i}: {tau:?} vs {g:?}"
                        );
                    }
                }
                Actuation::Position {
                    theta,
                    torque_offset,
                } => {
                    assert!(kind.is_position_mode(), "{kind}");
                    for i in 0..6 {
                        assert!((torque_offset[i] - g[i]).abs() < 1e-12);
                        // The target includes the static deflection: the motor where it is.
                        assert!((theta[i] - m.theta[i]).abs() < 1e-12);
                    }
                }
            }
            assert_eq!(c.fault(), None);
        }
    }

    #[test]
    fn pd_sign_convention() {
        for kind in [
            ControllerKind::Pd,
            ControllerKind::PdMotor,
            ControllerKind::Sp,
            ControllerKind::SpCentral,
        ] {
            let (mut c, p, d) = ctl(kind);
            let g = d.gravity_torque(&Q0);
            let m = JointMeasurements::at_rest(&Q0, &g, &p);
            let mut r = Reference::hold(Q0);
            for i in 0..6 {
                r.q[i] += 1e-3; // reference ahead of the arm
            }
            let tau = torque(c.step(&m, &r, 0.002));
            for i in 0..6 {
                assert!(tau[i] > g[i], "{kind} joint {i}");
            }
            let mut r = Reference::hold(Q0);
            r.qd = [0.1; 6]; // reference moving, arm at rest
            let tau = torque(c.step(&m, &r, 0.002));
            for i in 0..6 {
                assert!(tau[i] > g[i], "{kind} joint {i} (velocity)");
            }
        }
        // pd-drive: reference ahead gives the motor target ahead.
        let (mut c, p, d) = ctl(ControllerKind::PdDrive);
        let m = JointMeasurements::at_rest(&Q0, &d.gravity_torque(&Q0), &p);
        let mut r = Reference::hold(Q0);
        r.q_next[2] += 1e-3;
        let Actuation::Position { theta, .. } = c.step(&m, &r, 0.002) else {
            panic!()
        };
        assert!(theta[2] > m.theta[2]);
    }

    #[test]
    fn outputs_saturate_at_limits() {
        for kind in ControllerKind::ALL {
            let (mut c, p, _) = ctl(kind);
            let m = JointMeasurements::at_rest(&Q0, &[0.0; 6], &p);
            let mut r = Reference::hold(Q0);
            for i in 0..6 {
                let s = if i % 2 == 0 { 1.0 } else { -1.0 };
                r.q[i] += s * 3.0;
                r.q_next[i] = r.q[i];
                r.qd[i] = s * 50.0;
            }
            match c.step(&m, &r, 0.002) {
                Actuation::Torque { tau } => {
                    for i in 0..6 {
                        let s = if i % 2 == 0 { 1.0 } else { -1.0 };
                        assert_eq!(tau[i], s * p.torque_limit[i], "{kind} joint {i}");
                    }
                    assert_eq!(c.saturated(), [true; 6]);
                }
                Actuation::Position {
                    theta,
                    torque_offset,
                } => {
                    for i in 0..6 {
                        let [lo, hi] = p.position_limits[i];
                        let defl = p.torque_limit[i] / p.stiffness[i];
                        assert!(theta[i] >= lo - defl && theta[i] <= hi + defl);
                        assert!(torque_offset[i].abs() <= p.torque_limit[i]);
                    }
                }
            }
        }
        // A target beyond the position limits is clamped.
        let (mut c, p, _) = ctl(ControllerKind::PdDrive);
        let m = JointMeasurements::at_rest(&Q0, &[0.0; 6], &p);
        let mut r = Reference::hold(Q0);
        r.q_next[0] = 100.0;
        let Actuation::Position { theta, .. } = c.step(&m, &r, 0.002) else {
            panic!()
        };
        assert!(theta[0] <= p.position_limits[0][1] + p.torque_limit[0] / p.stiffness[0]);
        assert!(c.saturated()[0]);
    }

    #[test]
    fn nan_input_gives_safe_output_and_latched_fault() {
        for kind in ControllerKind::ALL {
            let (mut c, p, d) = ctl(kind);
            let g = d.gravity_torque(&Q0);
            let good = JointMeasurements::at_rest(&Q0, &g, &p);
            let r = Reference::hold(Q0);
            let before = c.step(&good, &r, 0.002);
            let mut bad = good;
            bad.tau_d[3] = f64::NAN;
            let out = c.step(&bad, &r, 0.002);
            assert!(out.is_finite());
            assert_eq!(c.fault(), Some(ControlFault::NonFiniteMeasurement));
            match out {
                Actuation::Torque { tau } => assert_eq!(tau, [0.0; 6], "{kind}"),
                Actuation::Position { .. } => assert_eq!(out, before, "{kind} holds"),
            }
            // Latched: good input keeps the safe command until the fault is cleared.
            assert_eq!(c.step(&good, &r, 0.002), out);
            let mut bad_r = r;
            bad_r.qdd[0] = f64::INFINITY;
            c.clear_fault();
            assert!(c.step(&good, &bad_r, 0.002).is_finite());
            assert_eq!(c.fault(), Some(ControlFault::NonFiniteReference));
            c.clear_fault();
            assert!(c.step(&good, &r, f64::NAN).is_finite());
            assert_eq!(c.fault(), Some(ControlFault::BadTimeStep));
            // Cleared: the first command re-anchors on the safe one, then returns to the law.
            c.clear_fault();
            let first = c.step(&good, &r, 0.002);
            assert_eq!(first, out, "{kind}: bumpless from the safe command");
            let mut last = first;
            for _ in 0..500 {
                last = c.step(&good, &r, 0.002);
            }
            let want = c.law(&good, &r);
            match (last, want) {
                (Actuation::Torque { tau: a }, Actuation::Torque { tau: b }) => {
                    for i in 0..6 {
                        assert!((a[i] - b[i]).abs() < 1e-3, "{kind}");
                    }
                }
                (a, b) => assert_eq!(a, b),
            }
        }
    }

    #[test]
    fn overflowing_gains_never_give_nan() {
        let (cfg, p, d) = setup();
        let mut cc = cfg.control.clone();
        cc.pd.kp = [f64::MAX; 6];
        cc.pd.kd = [f64::MAX; 6];
        let mut c = Controller::new(ControllerKind::Pd, &cc, &p, d);
        let m = JointMeasurements::at_rest(&Q0, &[0.0; 6], &p);
        let mut r = Reference::hold(Q0);
        r.q[0] += 1e300;
        r.qd[0] = -1e300;
        let out = c.step(&m, &r, 0.002);
        assert!(out.is_finite());
        assert_eq!(c.fault(), Some(ControlFault::NonFiniteOutput));
    }

    #[test]
    fn sp_central_reduces_to_tau_d() {
        let (mut sp, p, _) = ctl(ControllerKind::Sp);
        let (mut spc, _, _) = ctl(ControllerKind::SpCentral);
        // Same outer gains in both, so τd is the same law.
        let mut cc = sp.config().clone();
        cc.sp_central.kp = cc.sp.kp;
        cc.sp_central.kd = cc.sp.kd;
        // No integral action: it would accumulate between the steps compared here.
        cc.sp.ki = [0.0; 6];
        cc.sp_central.ki = [0.0; 6];
        sp.set_config(&cc);
        spc.set_config(&cc);
        let mut m = JointMeasurements::at_rest(&Q0, &[0.0; 6], &p);
        m.q[1] -= 2e-3;
        m.qd[4] = 0.05;
        let r = Reference::hold(Q0);
        let td = torque(sp.step(&m, &r, 0.002));
        // τ = τd, τ̇ = 0: the torque feedback terms vanish.
        m.tau = td;
        m.tau_d = [0.0; 6];
        let tm = torque(spc.step(&m, &r, 0.002));
        for i in 0..6 {
            assert!((tm[i] - td[i]).abs() < 1e-9);
        }
        // τ below τd: torque feedback adds Kτ·(τd − τ); a rising τ is damped by ε·Dτ·τ̇.
        m.tau[1] = td[1] - 10.0;
        m.tau_d[1] = 100.0;
        let tm = torque(spc.step(&m, &r, 0.002));
        let g = &cc.sp_central;
        assert!((tm[1] - (td[1] + g.k_tau[1] * 10.0 - g.d_tau[1] * 100.0)).abs() < 1e-9);
    }

    #[test]
    fn sp_feed_forward_is_rigid_inverse_dynamics() {
        let (cfg, p, d) = setup();
        let mut cc = cfg.control.clone();
        cc.sp.feed_forward = true;
        // Rigid feed-forward alone: no friction feed-forward, no integral.
        cc.friction_feed_forward = false;
        cc.sp.ki = [0.0; 6];
        let mut c = Controller::new(ControllerKind::Sp, &cc, &p, d.clone());
        let r = Reference {
            q: Q0,
            qd: [0.1, -0.2, 0.3, 0.0, 0.1, 0.0],
            qdd: [1.0, 0.5, -0.5, 0.2, 0.0, 1.0],
            q_next: Q0,
        };
        let mut m = JointMeasurements::at_rest(&Q0, &[0.0; 6], &p);
        m.qd = r.qd;
        let tau = torque(c.step(&m, &r, 0.002));
        let want = d.rnea(&Q0, &r.qd, &r.qdd);
        for i in 0..6 {
            assert!((tau[i] - want[i]).abs() < 1e-9);
        }
    }

    #[test]
    fn drive_gains_are_exposed_for_the_split_controllers() {
        let (c, _, _) = ctl(ControllerKind::Sp);
        let l = c.drive_torque_loop().unwrap();
        assert_eq!(l.k_tau, c.config().sp.k_tau);
        assert_eq!(l.d_tau, c.config().sp.d_tau);
        assert!(c.drive_position_loop().is_none());
        let (c, _, _) = ctl(ControllerKind::PdDrive);
        assert_eq!(c.drive_position_loop().unwrap().kp, c.config().pd_drive.kp);
        assert!(c.drive_torque_loop().is_none());
        let (c, _, _) = ctl(ControllerKind::Pd);
        assert!(c.drive_torque_loop().is_none() && c.drive_position_loop().is_none());
    }

    #[test]
    fn bumpless_switch_between_controllers() {
        let (mut c, p, d) = ctl(ControllerKind::Pd);
        let g = d.gravity_torque(&Q0);
        let mut m = JointMeasurements::at_rest(&Q0, &g, &p);
        m.q[1] += 3e-3;
        m.qd[2] = 0.2;
        m.tau_d[1] = 500.0;
        let r = Reference::hold(Q0);
        let mut last = c.step(&m, &r, 0.002);
        for next in [
            ControllerKind::SpCentral,
            ControllerKind::PdMotor,
            ControllerKind::PdDrive,
            ControllerKind::Sp,
            ControllerKind::Pd,
        ] {
            let prev_kind = c.kind();
            c.switch_to(next);
            let first = c.step(&m, &r, 0.002);
            if prev_kind.is_position_mode() == next.is_position_mode() {
                assert_eq!(first, last, "{prev_kind} -> {next}");
            } else if let (
                Actuation::Torque { tau },
                Actuation::Position {
                    theta,
                    torque_offset,
                },
            ) = (last, first)
            {
                // CST → CSP: the motor held where it is, the last torque as the offset.
                assert_eq!(theta, m.theta);
                assert_eq!(torque_offset, tau);
            } else if let (Actuation::Position { .. }, Actuation::Torque { tau }) = (last, first) {
                // CSP → CST: the torque the drive's PD was producing.
                assert_eq!(tau, c.torque_of(&last, &m));
            }
            // The offset decays: after 1 s (10 time constants) the new law rules.
            let mut out = first;
            for _ in 0..500 {
                out = c.step(&m, &r, 0.002);
            }
            let want = c.saturate(c.law(&m, &r));
            match (out, want) {
                (Actuation::Torque { tau: a }, Actuation::Torque { tau: b }) => {
                    for i in 0..6 {
                        assert!((a[i] - b[i]).abs() < 1e-2 * (1.0 + b[i].abs()), "{next}");
                    }
                }
                (
                    Actuation::Position {
                        theta: a,
                        torque_offset: ao,
                    },
                    Actuation::Position {
                        theta: b,
                        torque_offset: bo,
                    },
                ) => {
                    for i in 0..6 {
                        assert!((a[i] - b[i]).abs() < 1e-5, "{next}");
                        assert!((ao[i] - bo[i]).abs() < 1e-2 * (1.0 + bo[i].abs()), "{next}");
                    }
                }
                other => panic!("{other:?}"),
            }
            last = out;
        }
    }

    fn arb_joints(r: f64) -> impl Strategy<Value = Joints> {
        proptest::array::uniform6(-r..r)
    }

    fn arb_kind() -> impl Strategy<Value = ControllerKind> {
        (0usize..ControllerKind::ALL.len()).prop_map(|i| ControllerKind::ALL[i])
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]
        #[test]
        fn never_nan_never_above_limits(
            kind in arb_kind(),
            q in arb_joints(7.0), qd in arb_joints(100.0), th in arb_joints(7.0),
            thd in arb_joints(100.0), tau in arb_joints(1e4), taud in arb_joints(1e6),
            rq in arb_joints(7.0), rqd in arb_joints(100.0), rqdd in arb_joints(1e3),
            rqn in arb_joints(7.0), dt in 1e-5f64..0.1, gain_scale in 0.0f64..100.0,
            nan_at in proptest::option::of(0usize..6),
        ) {
            let (cfg, p, d) = setup();
            let cc = cfg.control.bandwidth_scaled(gain_scale.sqrt());
            let mut c = Controller::new(kind, &cc, &p, d);
            let mut m = JointMeasurements {
                q, qd, theta: th, theta_d: thd, tau, tau_d: taud, tau_m: tau, current: [0.0; 6],
            };
            if let Some(j) = nan_at {
                m.q[j] = f64::NAN;
            }
            let r = Reference { q: rq, qd: rqd, qdd: rqdd, q_next: rqn };
            for _ in 0..3 {
                let out = c.step(&m, &r, dt);
                prop_assert!(out.is_finite());
                match out {
                    Actuation::Torque { tau } => for i in 0..6 {
                        prop_assert!(tau[i].abs() <= p.torque_limit[i]);
                    },
                    Actuation::Position { theta, torque_offset } => for i in 0..6 {
                        let [lo, hi] = p.position_limits[i];
                        let defl = p.torque_limit[i] / p.stiffness[i];
                        prop_assert!(theta[i] >= lo - defl && theta[i] <= hi + defl);
                        prop_assert!(torque_offset[i].abs() <= p.torque_limit[i]);
                    },
                }
            }
            prop_assert_eq!(c.fault().is_some(), nan_at.is_some());
        }
    }

    /// Six decoupled elastic joints (link inertia = the mass-matrix diagonal at the comfortable
    /// pose, the configured B, K, spring damping and viscous motor friction unknown to the
    /// controller; no gravity), the real estimator, one bus period of delay (a command computed
    /// from the samples of SYNC n acts from SYNC n+1), and for `sp`/`pd-drive` the drive's own
    /// loop at 4 kHz with a one-tick-delayed, low-passed τ̇ / θ̇. Semi-implicit Euler at 50 µs.
    /// Returns (max |e| over the last 0.5 s, detector verdict).
    fn simulate_step(kind: ControllerKind, cc: &ControlConfig, step: f64) -> (f64, bool) {
        let (cfg, p, d) = setup();
        let m_link: Joints = {
            let mm = d.mass_matrix(&Q0);
            std::array::from_fn(|i| mm[(i, i)])
        };
        let mut d0 = d;
        d0.gravity = Vector3::zeros();
        let mut c = Controller::new(kind, cc, &p, d0);
        let mut est = Estimator::new(&p, &cc.estimator);
        let mut det = InstabilityDetector::default();
        let (period, sub, drive_tick): (f64, f64, f64) = (0.002, 50e-6, 250e-6);
        let n_sub = (period / sub).round() as usize;
        let sub_per_tick = (drive_tick / sub).round() as usize;
        let (mut q, mut qd, mut th, mut thd) = ([0.0; 6], [0.0; 6], [0.0; 6], [0.0; 6]);
        let mut applied = Actuation::Torque { tau: [0.0; 6] };
        let mut pending = applied;
        let mut tau_m = [0.0; 6];
        let mut drive_taud = [crate::control::estimator::DiffFilter::new(1000.0); 6];
        let mut drive_taud_v = [0.0; 6];
        let mut prev_target: Option<Joints> = None;
        let mut target_rate = [0.0; 6];
        let mut worst: f64 = 0.0;
        let t_end = 2.0;
        let cycles = (t_end / period) as usize;
        let reference = Reference::hold([step; 6]);
        let spring = |q: &Joints, qd: &Joints, th: &Joints, thd: &Joints, i: usize| {
            cfg.joints[i].stiffness * (th[i] - q[i])
                + cfg.joints[i].spring_damping * (thd[i] - qd[i])
        };
        for n in 0..cycles {
            let t = n as f64 * period;
            // SYNC n: sample, then the command computed last cycle takes effect.
            let tau_s: Joints = std::array::from_fn(|i| cfg.joints[i].stiffness * (th[i] - q[i]));
            let raw = RawSample {
                theta: th,
                current: std::array::from_fn(|i| p.motor[i].current_for_link_torque(tau_m[i])),
                tau: Some(tau_s),
                q_link: None,
            };
            let meas = est.update(&raw, period).unwrap();
            if let Some(_why) = det.update(t, &reference, &meas) {
                return (f64::INFINITY, false);
            }
            if t > t_end - 0.5 {
                for i in 0..6 {
                    worst = worst.max((step - q[i]).abs());
                }
            }
            applied = pending;
            if let Actuation::Position { theta, .. } = applied {
                if let Some(pt) = prev_target {
                    target_rate = std::array::from_fn(|i| (theta[i] - pt[i]) / period);
                }
                prev_target = Some(theta);
            }
            pending = c.step(&meas, &reference, period);
            for s in 0..n_sub {
                if s % sub_per_tick == 0 {
                    // Drive tick: the drive's own loop from its sensors.
                    for i in 0..6 {
                        let tau_i = cfg.joints[i].stiffness * (th[i] - q[i]);
                        drive_taud_v[i] = drive_taud[i].update(tau_i, drive_tick);
                    }
                    tau_m = match applied {
                        Actuation::Torque { tau } => match c.drive_torque_loop() {
                            Some(l) => std::array::from_fn(|i| {
                                let tau_i = cfg.joints[i].stiffness * (th[i] - q[i]);
                                eq17::fast(tau[i], tau_i, drive_taud_v[i], l.k_tau[i], l.d_tau[i])
                            }),
                            None => tau,
                        },
                        Actuation::Position {
                            theta,
                            torque_offset,
                        } => match (c.drive_composite_loop(), c.drive_torque_loop()) {
                            (Some(g), Some(l)) => std::array::from_fn(|i| {
                                // sp-drive: eq. 17 on q = θ − τ/K, as the emulated drive does.
                                let k = g.stiffness[i];
                                let tau_i = cfg.joints[i].stiffness * (th[i] - q[i]);
                                let law = eq17::Eq17 {
                                    kp: g.kp[i],
                                    kd: g.kd[i],
                                    k_tau: l.k_tau[i],
                                    d_tau: l.d_tau[i],
                                };
                                let qe = eq17::link_angle(th[i], tau_i, k);
                                let qde = thd[i] - drive_taud_v[i] / k;
                                let qt = eq17::link_angle(theta[i], torque_offset[i], k);
                                law.torque(
                                    qt - qe,
                                    target_rate[i] - qde,
                                    torque_offset[i],
                                    tau_i,
                                    drive_taud_v[i],
                                    p.torque_limit[i],
                                )
                                .1
                            }),
                            _ => {
                                let g = c.drive_position_loop().unwrap();
                                std::array::from_fn(|i| {
                                    g.kp[i] * (theta[i] - th[i])
                                        + g.kd[i] * (target_rate[i] - thd[i])
                                        + torque_offset[i]
                                })
                            }
                        },
                    };
                    for i in 0..6 {
                        tau_m[i] = tau_m[i].clamp(-p.torque_limit[i], p.torque_limit[i]);
                    }
                }
                for i in 0..6 {
                    let ts = spring(&q, &qd, &th, &thd, i);
                    let qdd = ts / m_link[i];
                    let thdd = (tau_m[i] - ts - cfg.joints[i].viscous_friction * thd[i])
                        / p.reflected_inertia[i];
                    qd[i] += qdd * sub;
                    thd[i] += thdd * sub;
                    q[i] += qd[i] * sub;
                    th[i] += thd[i] * sub;
                }
            }
        }
        (worst, true)
    }

    #[test]
    fn pd_tracks_a_small_step_stably_on_a_delayed_elastic_plant() {
        let cc = ControlConfig::default();
        let (err, stable) = simulate_step(ControllerKind::Pd, &cc, 0.005);
        assert!(stable);
        assert!(err < 5e-5, "residual {err} rad after a 5 mrad step");
        // With every loop 20 % faster it still settles (the tuner's margin requirement).
        let (err, stable) = simulate_step(ControllerKind::Pd, &cc.bandwidth_scaled(1.2), 0.005);
        assert!(stable && err < 5e-5, "{err}");
    }

    #[test]
    fn every_default_controller_settles_with_margin() {
        let cc = ControlConfig::default();
        for kind in ControllerKind::ALL {
            for f in [1.0, 1.2] {
                let (err, stable) = simulate_step(kind, &cc.bandwidth_scaled(f), 0.005);
                assert!(stable, "{kind} x{f} unstable");
                assert!(err < 1e-4, "{kind} x{f}: residual {err}");
            }
        }
    }

    #[test]
    #[ignore]
    fn gain_grid() {
        let (_, _, d) = setup();
        let mm = d.mass_matrix(&Q0);
        eprintln!(
            "M diag {:?}",
            (0..6).map(|i| mm[(i, i)]).collect::<Vec<_>>()
        );
        let kind =
            ControllerKind::from_name(&std::env::var("KIND").unwrap_or("pd".into())).unwrap();
        let wrist = std::env::var("WRIST").is_ok();
        for kp in [100.0, 300.0, 1000.0, 2000.0, 3000.0, 5000.0] {
            for kd in [5.0, 10.0, 20.0, 40.0, 60.0] {
                let mut cc = ControlConfig::default();
                let g = if wrist {
                    crate::control::PdGains {
                        kp: [3000.0, 3000.0, 3000.0, kp, kp, kp],
                        kd: [40.0, 40.0, 40.0, kd, kd, kd],
                        ki: [0.0; 6],
                    }
                } else {
                    crate::control::PdGains {
                        kp: [kp, kp, kp, 300.0, 300.0, 300.0],
                        kd: [kd, kd, kd, 20.0, 20.0, 20.0],
                        ki: [0.0; 6],
                    }
                };
                cc.pd = g;
                cc.pd_motor = g;
                cc.sp.kp = g.kp;
                cc.sp.kd = g.kd;
                cc.sp_central.kp = g.kp;
                cc.sp_central.kd = g.kd;
                let (e1, s1) = simulate_step(kind, &cc, 0.005);
                let (e2, s2) = simulate_step(kind, &cc.bandwidth_scaled(1.2), 0.005);
                eprintln!("kp {kp} kd {kd}: {e1:.2e} {s1} | x1.2 {e2:.2e} {s2}");
            }
        }
    }

    #[test]
    #[ignore]
    fn sp_central_grid() {
        for kt in [0.0, 0.05, 0.1, 0.25, 0.5] {
            for dt in [0.0, 0.0005, 0.001, 0.002] {
                let mut cc = ControlConfig::default();
                cc.sp_central.k_tau = [kt; 6];
                cc.sp_central.d_tau = [dt; 6];
                let (e1, s1) = simulate_step(ControllerKind::SpCentral, &cc, 0.005);
                let (e2, s2) =
                    simulate_step(ControllerKind::SpCentral, &cc.bandwidth_scaled(1.2), 0.005);
                eprintln!("kt {kt} dt {dt}: {e1:.2e} {s1} | x1.2 {e2:.2e} {s2}");
            }
        }
    }

    #[test]
    fn the_simulation_detects_instability() {
        // Sanity of the harness: PD on the link angle with 30× the bandwidth does not settle
        // (it diverges or ends in a saturated limit cycle).
        let cc = ControlConfig::default().bandwidth_scaled(30.0);
        let (err, stable) = simulate_step(ControllerKind::Pd, &cc, 0.005);
        assert!(!stable || err > 1e-2, "{err}");
    }
}
