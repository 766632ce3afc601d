//! Control: trajectories, state estimation, the five controllers and tracking metrics.
//!
//! Pure code: no I/O, no clocks. Time comes in as seconds (`t`, `dt`); the bridge owns the
//! cycle and the emulator (or a real arm) owns the plant.
//!
//! - [`trajectory`]: planned references (hold, joint moves, straight lines, circle and sine).
//! - [`program`]: [`Program`] and [`MotionCommand`], what a running cycle is asked to do.
//! - [`stream`]: [`ReferenceSource`], live references asked for once per cycle.
//! - [`jog`]: the Cartesian and joint jog engine, a [`ReferenceSource`].
//! - [`estimator`]: joint state (q, q̇, τ, τ̇) from the TPDO measurements.
//! - [`controllers`]: the controllers behind one [`Controller`].
//! - [`eq17`]: the composite law of eq. 17, the one implementation every `sp` variant uses.
//! - [`metrics`]: tracking metrics and the tuner's instability detector.
//!
//! ## Data flow per bus cycle
//! ```text
//! TPDOs (θ, isq, τ) ─► Estimator ─► JointMeasurements ─┐
//!                                                      ├─► Controller::step ─► Actuation ─► RPDOs
//! Trajectory::reference(t, T) ─────► Reference ────────┘                     (CST torque / CSP position)
//!  or ReferenceSource (jog engine)
//! each cycle: Metrics::record(t, reference, measurements)
//! ```
//!
//! ## Conventions
//! Every angle, velocity and torque here is link side: the motor angle θ is the rotor angle
//! divided by the gear ratio N, the motor torque is N·τm (what the gear delivers to the joint
//! before the spring). So the motor equation reads B·θ̈ + τ = τm − friction with B = N²·Jm and
//! the spring τ = K(θ − q). Positive error (reference ahead of the measurement) gives positive
//! torque.

pub mod controllers;
pub mod eq17;
pub mod estimator;
pub mod jog;
pub mod metrics;
pub mod program;
pub mod stream;
pub mod trajectory;

/// The `[control]` table lives with the rest of the configuration schema (`config` depends on
/// nothing of urcan's); the controllers read it.
pub use crate::config::control::{
    ControlConfig, ControllerKind, EstimatorConfig, PdGains, SpGains,
};
pub use controllers::{Actuation, ControlFault, Controller};
pub use estimator::{Estimator, EstimatorError, RawSample};
pub use jog::{
    JogEngine, JogError, JogFrame, JogInput, JogLimits, JogStatus, JogWarning, Singularity,
};
pub use metrics::{Instability, InstabilityDetector, Metrics, TrackingResult};
pub use program::{MotionCommand, Program};
pub use stream::ReferenceSource;
pub use trajectory::{
    CircleParams, JointMove, PathPlane, Reference, SineParams, Trajectory, TrajectoryError,
};

use crate::config::Config;
use crate::model::Joints;

/// Per-joint plant constants the controllers and the estimator need (nominal values, from the
/// configuration; friction is deliberately absent — it belongs to the plant).
#[derive(Debug, Clone, PartialEq)]
pub struct JointParams {
    /// Joint stiffness K, N·m/rad.
    pub stiffness: Joints,
    /// Link-side torque limit, N·m: nothing any controller commands exceeds it.
    pub torque_limit: Joints,
    /// Reflected rotor inertia B = N²·Jm, kg·m².
    pub reflected_inertia: Joints,
    /// Link position limits [min, max], rad.
    pub position_limits: [[f64; 2]; 6],
    /// Link velocity limits, rad/s.
    pub velocity_limit: Joints,
    /// Link acceleration limits, rad/s².
    pub acceleration_limit: Joints,
    /// Current ↔ torque conversion per joint.
    pub motor: [crate::model::motor::MotorLaw; 6],
    /// The identified Coulomb friction, N·m: what friction feed-forward uses (the plant's
    /// static friction and Stribeck part are not known to the controllers).
    pub coulomb_friction: Joints,
}

impl JointParams {
    /// From a validated configuration.
    pub fn from_config(cfg: &Config) -> Self {
        let j = |f: &dyn Fn(&crate::config::Joint) -> f64| -> Joints {
            std::array::from_fn(|i| f(&cfg.joints[i]))
        };
        Self {
            stiffness: j(&|j| j.stiffness),
            torque_limit: j(&|j| j.torque_limit),
            reflected_inertia: j(&|j| j.reflected_inertia()),
            position_limits: std::array::from_fn(|i| cfg.joints[i].position_limits),
            velocity_limit: j(&|j| j.velocity_limit),
            acceleration_limit: j(&|j| j.acceleration_limit),
            motor: std::array::from_fn(|i| crate::model::motor::MotorLaw::of_joint(&cfg.joints[i])),
            coulomb_friction: j(&|j| j.coulomb_friction),
        }
    }
}

/// What the estimator knows about the arm at one sample, link side.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointMeasurements {
    /// Link angle q = θ − τ/K, rad.
    pub q: Joints,
    /// Link velocity (filtered difference of q), rad/s.
    pub qd: Joints,
    /// Motor angle θ (rotor angle / N), rad.
    pub theta: Joints,
    /// Motor velocity (filtered difference of θ), rad/s.
    pub theta_d: Joints,
    /// Joint (spring) torque τ, N·m.
    pub tau: Joints,
    /// Joint torque rate (filtered difference of τ), N·m/s.
    pub tau_d: Joints,
    /// Motor torque at the link side N·kt·isq, N·m.
    pub tau_m: Joints,
    /// q-axis current, A.
    pub current: Joints,
}

impl JointMeasurements {
    /// The state of an arm at rest at link angle `q` with joint torques `tau` and stiffness `k`
    /// (θ = q + τ/K, all rates zero, motor torque = τ). Handy for tests and for anchoring.
    pub fn at_rest(q: &Joints, tau: &Joints, params: &JointParams) -> Self {
        Self {
            q: *q,
            theta: std::array::from_fn(|i| q[i] + tau[i] / params.stiffness[i]),
            tau: *tau,
            tau_m: *tau,
            current: std::array::from_fn(|i| params.motor[i].current_for_link_torque(tau[i])),
            ..Default::default()
        }
    }

    /// True when every field is a finite number.
    pub fn is_finite(&self) -> bool {
        [
            &self.q,
            &self.qd,
            &self.theta,
            &self.theta_d,
            &self.tau,
            &self.tau_d,
            &self.tau_m,
            &self.current,
        ]
        .iter()
        .all(|a| a.iter().all(|x| x.is_finite()))
    }
}
