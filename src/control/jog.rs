//! The jog engine: live Cartesian (twist) and joint jogging as a [`ReferenceSource`].
//!
//! Pure code: no I/O, no clocks. A client sends [`JogInput`]s (a twist in the base or tool frame,
//! one joint's speed, or stop) stamped with controller time; the master asks once per bus cycle
//! for the next [`Reference`].
//!
//! ## How a step is made
//! The engine keeps its own *commanded* TCP pose and joint angles and integrates from them, never
//! from the measured arm (integrating from the measurement feeds tracking error back into the
//! command and drifts — moveit2 #3728, #1857). The motion is always `s · ξ` where ξ is the
//! requested twist (or joint speed) and the scalar `s ≥ 0` is the speed scale. Every limit acts on
//! `s` only, so a limit slows the whole motion down and never bends its direction.
//!
//! Each cycle:
//! 1. **Probe.** The pose one period ahead at full requested speed is solved by the closed-form
//!    IK seeded with the commanded joints, keeping the branch the motion started on (a branch
//!    flip is refused). Its joint step gives `g`, the joint velocity per unit of `s`, and the
//!    probe's singularity measures give their rate of change along the motion.
//! 2. **Soft bounds** (where `s` should go): 1 while an input is live, 0 after `Stop`, after the
//!    dead-man timeout or while a new direction waits for the old one to ramp out; in a
//!    singularity's approach zone `s` is scaled by the remaining fraction of the zone, and every
//!    "wall" — singularity stop thresholds, joint limits minus the margin, the workspace box —
//!    caps `s` by the speed from which it can still be braked to rest before the wall at the
//!    available deceleration (`s²/2a + s·dt ≤ distance`, planned at 80 % of it). A bound applies
//!    only while the motion *approaches* its wall (the measure decreases), so leaving is always
//!    at full speed. The lag bound is reactive instead: the arm normally follows the command, so
//!    only a lag beyond the bound makes `s` go to 0 (past the bound by the braking distance),
//!    unless the motion itself reduces the lag. Singularities limit Cartesian jogs only: a joint
//!    jog has none to fear (it is limited by the joint limits, the workspace box and the lag).
//! 3. **Hard bounds** (how fast `s` may change): the Cartesian linear and angular acceleration,
//!    each joint's velocity limit and each joint's acceleration limit on the *actual* joint
//!    velocity change `s_new·g − q̇_prev` — this is what keeps joint velocity free of steps even
//!    where `g` changes fast near a singularity.
//! 4. **Commit.** The pose at `s_new` is solved again (or the probe reused at full speed) and
//!    becomes the commanded state; `q̇` is the joint step over the period, `q̈` its change,
//!    `q_next` the commanded angles one period ahead.
//!
//! Anything that fails (IK, a branch flip) brakes in joint space at the joint acceleration limits
//! along the current joint velocity and then holds the last valid pose, with a warning: the output
//! is never NaN.

use super::stream::ReferenceSource;
use super::trajectory::{Axis, Reference};
use super::{JointMeasurements, JointParams};
use crate::model::ik::{self, IkError, Shoulder, Wrist};
use crate::model::pose::rotation_angle;
use crate::model::{Arm, Joints};
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

pub use crate::config::jog::{JogLimits, LimitError};

/// Frame in which a twist's components are given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JogFrame {
    /// The robot's base frame (DH frame 0).
    #[default]
    Base,
    /// The commanded TCP frame (what `Arm::fk` returns, tool included): axes turn with the tool.
    Tool,
}

/// What a client asks for.
///
/// JSON: `{"kind":"twist","linear":[0.05,0,0],"angular":[0,0,0],"frame":"base"}`,
/// `{"kind":"joint","joint":2,"speed":-0.1}`, `{"kind":"stop"}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum JogInput {
    /// Move the TCP: linear velocity of the TCP point (m/s) and angular velocity about it (rad/s).
    Twist {
        /// Linear velocity, m/s.
        #[serde(default)]
        linear: [f64; 3],
        /// Angular velocity, rad/s (rotation about the TCP point).
        #[serde(default)]
        angular: [f64; 3],
        /// Frame of both vectors.
        #[serde(default)]
        frame: JogFrame,
    },
    /// Move one joint; the others stay exactly where they are.
    Joint {
        /// Joint index 0..6.
        joint: usize,
        /// Speed, rad/s.
        speed: f64,
    },
    /// Decelerate to standstill.
    Stop,
}

impl JogInput {
    /// Parses one JSON command; the error names the field that is wrong (e.g. an unknown
    /// `frame`).
    pub fn from_json(text: &str) -> Result<Self, JogError> {
        // serde cannot track the path inside an internally tagged enum: name `frame` here.
        if let Ok(v) = serde_json::from_str::<serde_json::Value>(text) {
            if let Some(f) = v.get("frame") {
                if !matches!(f.as_str(), Some("base" | "tool")) {
                    return Err(JogError::Parse(format!(
                        "frame: unknown frame {f}, expected \"base\" or \"tool\""
                    )));
                }
            }
        }
        let de = &mut serde_json::Deserializer::from_str(text);
        serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            JogError::Parse(if path == "." {
                e.inner().to_string()
            } else {
                format!("{path}: {}", e.inner())
            })
        })
    }
}

/// A kinematic singularity of the UR structure (or, `Condition`, a combination the three named
/// measures do not see, caught by the Jacobian's condition number).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Singularity {
    /// q5 → 0 or π: axes 4 and 6 align; measure |sin q5|.
    Wrist,
    /// q3 → 0 or π: arm stretched or folded; measure |sin q3|.
    Elbow,
    /// Wrist centre in the plane of axes 1 and 2; measure: its distance from that plane,
    /// i.e. from axis 1 once the shoulder offset d4 is taken out (|x1·p5|, m).
    Shoulder,
    /// Jacobian condition number (measure 1/cond).
    Condition,
}

const SINGULARITIES: [Singularity; 4] = [
    Singularity::Wrist,
    Singularity::Elbow,
    Singularity::Shoulder,
    Singularity::Condition,
];

/// (approach, stop) of each singularity measure, as "goodness" values that shrink towards
/// the singularity (the condition number as its inverse).
fn thresholds(l: &JogLimits) -> [(f64, f64); 4] {
    [
        (l.wrist_approach, l.wrist_stop),
        (l.elbow_approach, l.elbow_stop),
        (l.shoulder_approach, l.shoulder_stop),
        (1.0 / l.condition_approach, 1.0 / l.condition_stop),
    ]
}

/// Why a jog input, limit set or start was refused. Every message names the field and the bound.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum JogError {
    /// A number in the request is NaN or infinite.
    #[error("{field} = {value} is not a finite number")]
    NonFinite {
        /// Field, e.g. `linear[1]`.
        field: String,
        /// The value.
        value: f64,
    },
    /// A requested speed above its limit (refused, not clipped: nothing moves).
    #[error("{quantity} {value} {unit} exceeds the {limit_name} {limit} {unit} (field `{field}`)")]
    OverLimit {
        /// Field, e.g. `linear`.
        field: String,
        /// What was measured, e.g. "linear speed".
        quantity: String,
        /// The requested value.
        value: f64,
        /// Unit of value and limit.
        unit: &'static str,
        /// Name of the limit, e.g. "TCP speed limit".
        limit_name: &'static str,
        /// The limit.
        limit: f64,
    },
    /// Joint index outside 0..6.
    #[error("joint = {joint} is out of range: joints are numbered 0..6 (0 to 5)")]
    JointIndex {
        /// The index given.
        joint: usize,
    },
    /// A jog limit makes no sense.
    #[error("invalid jog limit {field} = {value}: {reason}")]
    InvalidLimit {
        /// Field of [`JogLimits`].
        field: &'static str,
        /// Its value.
        value: f64,
        /// What was expected.
        reason: &'static str,
    },
    /// The start state cannot be jogged from.
    #[error("cannot start jogging: {0}")]
    Start(String),
    /// A JSON command did not parse.
    #[error("invalid jog command: {0}")]
    Parse(String),
}

impl From<LimitError> for JogError {
    fn from(e: LimitError) -> Self {
        JogError::InvalidLimit {
            field: e.field,
            value: e.value,
            reason: e.reason,
        }
    }
}

/// Something the engine is doing about a limit, reported in [`JogStatus`].
#[derive(Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum JogWarning {
    /// Inside a singularity's approach zone: Cartesian speed is scaled down while approaching.
    SingularityApproach {
        /// Which one.
        which: Singularity,
        /// Its measure now (|sin q5|, |sin q3|, metres, or the condition number).
        measure: f64,
    },
    /// Motion towards this singularity is stopped (at or braking to its stop threshold).
    SingularityStop {
        /// Which one.
        which: Singularity,
    },
    /// Braking for (or stopped at) this joint's limit minus the margin; `joint` is 0..6.
    JointLimit {
        /// Joint index 0..6.
        joint: usize,
    },
    /// Braking for (or stopped at) a wall of the workspace box.
    Workspace {
        /// Axis of the wall.
        axis: Axis,
    },
    /// No input for longer than the timeout: decelerating or stopped.
    Deadman,
    /// The arm lags the command by more than the lag bound (or the measurement is not finite):
    /// the command waits.
    Lagging,
    /// The IK could not follow (unreachable, branch flip, jump): braked and holding.
    Unreachable {
        /// Why.
        reason: String,
    },
}

impl Clone for JogWarning {
    fn clone(&self) -> Self {
        match self {
            JogWarning::SingularityApproach { which, measure } => JogWarning::SingularityApproach {
                which: *which,
                measure: *measure,
            },
            JogWarning::SingularityStop { which } => JogWarning::SingularityStop { which: *which },
            JogWarning::JointLimit { joint } => JogWarning::JointLimit { joint: *joint },
            JogWarning::Workspace { axis } => JogWarning::Workspace { axis: *axis },
            JogWarning::Deadman => JogWarning::Deadman,
            JogWarning::Lagging => JogWarning::Lagging,
            JogWarning::Unreachable { reason } => JogWarning::Unreachable {
                reason: reason.clone(),
            },
        }
    }

    /// Reuses the reason's buffer when both are `Unreachable` (telemetry copies the status
    /// every cycle: no allocation while the warning stands).
    fn clone_from(&mut self, source: &Self) {
        match (self, source) {
            (JogWarning::Unreachable { reason: to }, JogWarning::Unreachable { reason: from }) => {
                to.clone_from(from)
            }
            (to, from) => *to = from.clone(),
        }
    }
}

/// What the engine reports for telemetry and the control socket.
///
/// `Clone::clone_from` copies field by field into the existing buffers (the warnings' Vec and
/// strings), so the master's per-cycle copy into its telemetry allocates nothing.
#[derive(Debug, PartialEq, Default, Serialize)]
pub struct JogStatus {
    /// Commanded TCP position, base frame, m.
    pub position: [f64; 3],
    /// Commanded TCP orientation, rotation vector, rad.
    pub rotvec: [f64; 3],
    /// Commanded joint angles, rad.
    pub joints: Joints,
    /// Commanded TCP linear speed over the last period, m/s.
    pub linear_speed: f64,
    /// Commanded TCP angular speed over the last period, rad/s.
    pub angular_speed: f64,
    /// Current speed scale along the requested motion, 0..1.
    pub speed_scale: f64,
    /// |sin q5|, |sin q3|, wrist-centre distance (m), condition number at the commanded joints.
    pub wrist: f64,
    /// See `wrist`.
    pub elbow: f64,
    /// See `wrist`.
    pub shoulder: f64,
    /// See `wrist`.
    pub condition: f64,
    /// Active warnings.
    pub warnings: Vec<JogWarning>,
    /// The input being executed (or waiting for the previous one to ramp out); `None` when idle.
    pub input: Option<JogInput>,
    /// At rest with nothing pending.
    pub idle: bool,
}

impl Clone for JogStatus {
    fn clone(&self) -> Self {
        let mut s = Self::default();
        s.clone_from(self);
        s
    }

    fn clone_from(&mut self, source: &Self) {
        // Exhaustive: a new field must be copied here too.
        let Self {
            position,
            rotvec,
            joints,
            linear_speed,
            angular_speed,
            speed_scale,
            wrist,
            elbow,
            shoulder,
            condition,
            warnings,
            input,
            idle,
        } = source;
        self.position = *position;
        self.rotvec = *rotvec;
        self.joints = *joints;
        self.linear_speed = *linear_speed;
        self.angular_speed = *angular_speed;
        self.speed_scale = *speed_scale;
        self.wrist = *wrist;
        self.elbow = *elbow;
        self.shoulder = *shoulder;
        self.condition = *condition;
        self.warnings.clone_from(warnings);
        self.input = *input;
        self.idle = *idle;
    }
}

/// A motion the engine can execute: a twist at unit scale, or one joint's speed.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    Twist {
        linear: Vector3<f64>,
        angular: Vector3<f64>,
        frame: JogFrame,
    },
    Joint {
        joint: usize,
        speed: f64,
    },
}

impl Motion {
    /// `k > 0` with `other = k · self` (same direction, new magnitude), if there is one.
    fn ratio_to(&self, other: &Motion) -> Option<f64> {
        match (self, other) {
            (
                Motion::Twist {
                    linear: l0,
                    angular: a0,
                    frame: f0,
                },
                Motion::Twist {
                    linear: l1,
                    angular: a1,
                    frame: f1,
                },
            ) if f0 == f1 => {
                let n0 = l0.norm_squared() + a0.norm_squared();
                let k = (l0.dot(l1) + a0.dot(a1)) / n0;
                let res = (l1 - l0 * k).norm_squared() + (a1 - a0 * k).norm_squared();
                let n1 = l1.norm_squared() + a1.norm_squared();
                (k > 0.0 && res <= 1e-24 * n1).then_some(k)
            }
            (
                Motion::Joint {
                    joint: j0,
                    speed: s0,
                },
                Motion::Joint {
                    joint: j1,
                    speed: s1,
                },
            ) if j0 == j1 && s0 * s1 > 0.0 => Some(s1 / s0),
            _ => None,
        }
    }
}

/// Why a step could not follow the requested motion.
#[derive(Debug, Clone, PartialEq)]
enum Failure {
    Ik(IkError),
    BranchFlip,
    Jump {
        joint: usize,
        size: f64,
    },
    /// No speed scale keeps every joint within its velocity and acceleration limits.
    Infeasible,
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Failure::Ik(e) => write!(f, "{e}"),
            Failure::BranchFlip => write!(
                f,
                "the only IK solutions ahead are on another shoulder/elbow/wrist branch"
            ),
            Failure::Infeasible => write!(
                f,
                "the joint velocities along this motion turn faster than the acceleration limits allow"
            ),
            Failure::Jump { joint, size } => write!(
                f,
                "the IK solution ahead jumps {size:.3} rad on joint {joint} in one period"
            ),
        }
    }
}

/// Warnings of the last step, kept as flags so that a step allocates nothing.
#[derive(Debug, Clone, Default)]
struct Flags {
    approach: [bool; 4],
    stop: [bool; 4],
    joint_limit: [bool; 6],
    workspace: [bool; 3],
    deadman: bool,
    lagging: bool,
    failure: Option<Failure>,
}

/// Planned braking uses this fraction of the available deceleration, so that the hard
/// acceleration bounds always leave room to follow the braking curve.
const BRAKE_FRACTION: f64 = 0.8;

/// A joint step larger than this in one period at full requested speed is an IK discontinuity,
/// not motion, rad.
const MAX_PROBE_JUMP: f64 = 0.1;

/// Stop thresholds are approached only to within this fraction of the approach zone, so that
/// the motion actually comes to rest instead of creeping towards the threshold forever.
const STOP_DEADBAND: f64 = 0.02;

/// The live jog engine. See the module documentation.
#[derive(Debug, Clone)]
pub struct JogEngine {
    arm: Arm,
    limits: JogLimits,
    thresholds: [(f64, f64); 4],
    /// Jogging's share of each joint's velocity and acceleration limit.
    vel_limit: Joints,
    acc_limit: Joints,
    /// Position limits with the margin taken off.
    soft_lo: Joints,
    soft_hi: Joints,
    /// Commanded joints at the instant of the next output.
    q: Joints,
    /// Joint velocity of the last output period.
    qd: Joints,
    /// Commanded TCP pose at the instant of the next output (integrated, not measured).
    p: Vector3<f64>,
    rot: UnitQuaternion<f64>,
    /// Singularity goodness measures at `q` (|sin q5|, |sin q3|, |x1·p5|, 1/cond).
    meas: [f64; 4],
    /// Speed scale along `motion`.
    s: f64,
    motion: Option<Motion>,
    /// A new direction waiting for the current motion to ramp out.
    pending: Option<Motion>,
    /// The input being executed (for status).
    input: Option<JogInput>,
    /// Stop requested: ramp out and forget the motion.
    stopped: bool,
    /// Controller time of the last accepted input, s.
    t_input: f64,
    /// IK branch the current Cartesian motion started on, as the signs of the singularity
    /// measures (see [`branch_of`]).
    branch: [bool; 3],
    flags: Flags,
    lin_speed: f64,
    ang_speed: f64,
}

/// Integrates the TCP pose for `h` seconds of a unit-scale twist. Base frame: the TCP point moves
/// with `linear` and the orientation turns about the TCP point, `R' = exp(ω h)·R`. Tool frame: the
/// axes turn with the tool, `R' = R·exp(ω h)`, and the point's velocity `R(τ)·v` is integrated
/// exactly (`p' = p + R·J(ω h)·v h`, J the SO(3) left Jacobian), so a tool-frame jog with both
/// parts is the exact constant-body-velocity motion.
fn advance(
    motion: &Motion,
    p: &Vector3<f64>,
    rot: &UnitQuaternion<f64>,
    h: f64,
) -> (Vector3<f64>, UnitQuaternion<f64>) {
    let Motion::Twist {
        linear,
        angular,
        frame,
    } = motion
    else {
        return (*p, *rot);
    };
    let turning = angular.x != 0.0 || angular.y != 0.0 || angular.z != 0.0;
    match frame {
        JogFrame::Base => {
            let r = if turning {
                UnitQuaternion::from_scaled_axis(angular * h) * rot
            } else {
                *rot
            };
            (p + linear * h, r)
        }
        JogFrame::Tool => {
            if !turning {
                return (p + rot * (linear * h), *rot);
            }
            let phi = angular * h;
            let th2 = phi.norm_squared();
            let (c1, c2) = if th2 < 1e-8 {
                (0.5 - th2 / 24.0, 1.0 / 6.0 - th2 / 120.0)
            } else {
                let th = th2.sqrt();
                ((1.0 - th.cos()) / th2, (th - th.sin()) / (th2 * th))
            };
            let pv = phi.cross(linear);
            let jv = linear + pv * c1 + phi.cross(&pv) * c2;
            (
                p + rot * (jv * h),
                rot * UnitQuaternion::from_scaled_axis(phi),
            )
        }
    }
}

/// Singularity goodness measures: |sin q5|, |sin q3|, |x1·p5| (the wrist centre's distance from
/// the plane of axes 1 and 2, closed form `a2·c2 + a3·c23 + d5·s234` in frame 1) and 1/cond(J).
fn measures(arm: &Arm, q: &Joints) -> [f64; 4] {
    let c2 = q[1].cos();
    let c23 = (q[1] + q[2]).cos();
    let s234 = (q[1] + q[2] + q[3]).sin();
    let x1p5 = arm.a[1] * c2 + arm.a[2] * c23 + arm.d[4] * s234;
    let cond = arm.condition_number(q);
    [
        q[4].sin().abs(),
        q[2].sin().abs(),
        x1p5.abs(),
        if cond.is_finite() { 1.0 / cond } else { 0.0 },
    ]
}

/// The IK branch as the signs of x1·p5 (shoulder), sin q3 (elbow) and sin q5 (wrist): a branch
/// can only change where one of them passes through zero, i.e. through its singularity. The
/// shoulder and wrist signs are exactly `ik::classify`'s labels; its elbow label also flips when
/// the elbow passes over the shoulder's vertical (it includes the sign of the elbow's x1
/// coordinate), which is no singularity and which a Cartesian jog may cross, so the elbow is
/// taken as the sign of sin q3 instead.
fn branch_of(arm: &Arm, q: &Joints) -> [bool; 3] {
    let x1p5 = arm.a[1] * q[1].cos()
        + arm.a[2] * (q[1] + q[2]).cos()
        + arm.d[4] * (q[1] + q[2] + q[3]).sin();
    [x1p5 >= 0.0, q[2].sin() >= 0.0, q[4].sin() >= 0.0]
}

/// The same for one IK solution from its labels and angles.
fn branch_of_solution(s: &ik::IkSolution) -> [bool; 3] {
    [
        s.shoulder == Shoulder::Right,
        s.q[2].sin() >= 0.0,
        s.wrist == Wrist::NoFlip,
    ]
}

/// Largest speed scale from which the motion can be braked to rest within `dist` (in seconds of
/// motion at unit scale) at deceleration `a` (scale per second), one period of reaction
/// included: `s²/(2a) + s·dt ≤ dist`.
fn brake(dist: f64, a: f64, dt: f64) -> f64 {
    if dist.is_nan() || dist <= 0.0 {
        0.0
    } else if a.is_infinite() || dist.is_infinite() {
        f64::INFINITY
    } else {
        a * ((dt * dt + 2.0 * dist / a).sqrt() - dt)
    }
}

fn max_abs_diff(a: &Joints, b: &Joints) -> f64 {
    let mut m: f64 = 0.0;
    for i in 0..6 {
        m = m.max((a[i] - b[i]).abs());
    }
    m
}

impl JogEngine {
    /// An engine at rest at `start.q_next` (the point the next output must begin from; equal
    /// to `start.q` for a hold). The arm must have UR structure (closed-form IK); the start must
    /// be finite, within the position limits and at rest.
    pub fn new(
        arm: Arm,
        params: &JointParams,
        limits: JogLimits,
        start: &Reference,
    ) -> Result<Self, JogError> {
        limits.validate()?;
        if !arm.is_ur_structure() {
            return Err(JogError::Start(IkError::NotUrGeometry.to_string()));
        }
        if !start.is_finite() {
            return Err(JogError::Start(
                "the start reference has a non-finite number".into(),
            ));
        }
        let q = start.q_next;
        for i in 0..6 {
            let [lo, hi] = params.position_limits[i];
            if q[i] < lo || q[i] > hi {
                return Err(JogError::Start(format!(
                    "joint {i} at {:.4} rad is outside its limits [{lo:.4}, {hi:.4}]",
                    q[i]
                )));
            }
            if start.qd[i].abs() > 1e-6 {
                return Err(JogError::Start(format!(
                    "joint {i} moves at {} rad/s: jogging starts from rest",
                    start.qd[i]
                )));
            }
            if !(params.velocity_limit[i] > 0.0 && params.acceleration_limit[i] > 0.0) {
                return Err(JogError::Start(format!(
                    "joint {i} has a non-positive velocity or acceleration limit"
                )));
            }
        }
        let m = limits.joint_limit_margin;
        let pose = arm.fk(&q);
        let meas = measures(&arm, &q);
        let branch = branch_of(&arm, &q);
        Ok(Self {
            thresholds: thresholds(&limits),
            vel_limit: std::array::from_fn(|i| {
                params.velocity_limit[i] * limits.joint_velocity_fraction
            }),
            acc_limit: std::array::from_fn(|i| {
                params.acceleration_limit[i] * limits.joint_acceleration_fraction
            }),
            soft_lo: std::array::from_fn(|i| params.position_limits[i][0] + m),
            soft_hi: std::array::from_fn(|i| params.position_limits[i][1] - m),
            q,
            qd: [0.0; 6],
            p: pose.translation,
            rot: UnitQuaternion::from_matrix(&pose.rotation),
            meas,
            s: 0.0,
            motion: None,
            pending: None,
            input: None,
            stopped: false,
            t_input: f64::NEG_INFINITY,
            branch,
            flags: Flags::default(),
            lin_speed: 0.0,
            ang_speed: 0.0,
            arm,
            limits,
        })
    }

    /// The limits in force.
    pub fn limits(&self) -> &JogLimits {
        &self.limits
    }

    /// Commanded joint angles at the instant of the next output.
    pub fn commanded_joints(&self) -> Joints {
        self.q
    }

    /// Commanded TCP pose (integrated; FK of the commanded joints agrees to IK precision).
    pub fn commanded_pose(&self) -> crate::model::Pose {
        crate::model::Pose {
            rotation: *self.rot.to_rotation_matrix().matrix(),
            translation: self.p,
        }
    }

    /// Takes a client request at controller time `t` (s). Refused — with nothing changed, not
    /// even the dead-man's clock — if a number is not finite, a speed is above its limit (not
    /// clipped: a client asking for 10 m/s has a bug to be told about) or the joint index is out
    /// of range. A request in the direction already moving only changes the speed (no ramp
    /// through zero); any other direction waits until the current motion has ramped out.
    pub fn input(&mut self, input: JogInput, t: f64) -> Result<(), JogError> {
        if !t.is_finite() {
            return Err(JogError::NonFinite {
                field: "t".into(),
                value: t,
            });
        }
        let motion = self.validate(&input)?;
        match motion {
            None => {
                self.stopped = true;
                self.pending = None;
            }
            Some(m) => {
                self.stopped = false;
                match self.motion {
                    Some(cur) if self.moving() => {
                        if let Some(k) = cur.ratio_to(&m) {
                            // Same direction: keep the actual velocity continuous, then let the
                            // ramp take it to the new request.
                            self.s /= k;
                            self.motion = Some(m);
                            self.pending = None;
                        } else {
                            self.pending = Some(m);
                        }
                    }
                    _ => self.start_motion(m),
                }
            }
        }
        self.t_input = t;
        self.input = Some(input);
        Ok(())
    }

    fn moving(&self) -> bool {
        self.s > 0.0 || self.qd.iter().any(|&v| v != 0.0)
    }

    fn start_motion(&mut self, m: Motion) {
        self.motion = Some(m);
        self.pending = None;
        self.s = 0.0;
        // A Cartesian motion keeps the branch it starts on (joint jogs may have changed it).
        self.branch = branch_of(&self.arm, &self.q);
    }

    /// `None` for a stop (or a zero request), the motion otherwise.
    fn validate(&self, input: &JogInput) -> Result<Option<Motion>, JogError> {
        const LIN: [&str; 3] = ["linear[0]", "linear[1]", "linear[2]"];
        const ANG: [&str; 3] = ["angular[0]", "angular[1]", "angular[2]"];
        match *input {
            JogInput::Stop => Ok(None),
            JogInput::Twist {
                linear,
                angular,
                frame,
            } => {
                for k in 0..3 {
                    if !linear[k].is_finite() {
                        return Err(JogError::NonFinite {
                            field: LIN[k].into(),
                            value: linear[k],
                        });
                    }
                    if !angular[k].is_finite() {
                        return Err(JogError::NonFinite {
                            field: ANG[k].into(),
                            value: angular[k],
                        });
                    }
                }
                let (l, a) = (Vector3::from(linear), Vector3::from(angular));
                if l.norm() > self.limits.tcp_speed {
                    return Err(JogError::OverLimit {
                        field: "linear".into(),
                        quantity: "linear speed".into(),
                        value: l.norm(),
                        unit: "m/s",
                        limit_name: "TCP speed limit",
                        limit: self.limits.tcp_speed,
                    });
                }
                if a.norm() > self.limits.angular_speed {
                    return Err(JogError::OverLimit {
                        field: "angular".into(),
                        quantity: "angular speed".into(),
                        value: a.norm(),
                        unit: "rad/s",
                        limit_name: "angular speed limit",
                        limit: self.limits.angular_speed,
                    });
                }
                if l.norm_squared() + a.norm_squared() == 0.0 {
                    return Ok(None);
                }
                Ok(Some(Motion::Twist {
                    linear: l,
                    angular: a,
                    frame,
                }))
            }
            JogInput::Joint { joint, speed } => {
                if joint >= 6 {
                    return Err(JogError::JointIndex { joint });
                }
                if !speed.is_finite() {
                    return Err(JogError::NonFinite {
                        field: "speed".into(),
                        value: speed,
                    });
                }
                if speed.abs() > self.vel_limit[joint] {
                    return Err(JogError::OverLimit {
                        field: "speed".into(),
                        quantity: format!("joint {joint} speed"),
                        value: speed.abs(),
                        unit: "rad/s",
                        limit_name: "joint velocity limit for jogging",
                        limit: self.vel_limit[joint],
                    });
                }
                if speed == 0.0 {
                    return Ok(None);
                }
                Ok(Some(Motion::Joint { joint, speed }))
            }
        }
    }

    /// The engine's state for telemetry.
    pub fn status(&self) -> JogStatus {
        let mut s = JogStatus::default();
        self.status_into(&mut s);
        s
    }

    /// [`JogEngine::status`] written into an existing status, reusing its buffers (the warnings'
    /// Vec and an `Unreachable` reason's string): the motion layer's per-cycle report
    /// allocates nothing once they have grown.
    pub fn status_into(&self, s: &mut JogStatus) {
        // An `Unreachable` reason's buffer, kept for this cycle's.
        let mut reason = String::new();
        for w in s.warnings.drain(..) {
            if let JogWarning::Unreachable { reason: r } = w {
                reason = r;
            }
        }
        let warnings = &mut s.warnings;
        let f = &self.flags;
        for k in 0..4 {
            if f.approach[k] {
                warnings.push(JogWarning::SingularityApproach {
                    which: SINGULARITIES[k],
                    measure: self.measure_value(k),
                });
            }
        }
        for k in 0..4 {
            if f.stop[k] {
                warnings.push(JogWarning::SingularityStop {
                    which: SINGULARITIES[k],
                });
            }
        }
        for (joint, &on) in f.joint_limit.iter().enumerate() {
            if on {
                warnings.push(JogWarning::JointLimit { joint });
            }
        }
        for (k, &on) in f.workspace.iter().enumerate() {
            if on {
                warnings.push(JogWarning::Workspace {
                    axis: [Axis::X, Axis::Y, Axis::Z][k],
                });
            }
        }
        if f.deadman {
            warnings.push(JogWarning::Deadman);
        }
        if f.lagging {
            warnings.push(JogWarning::Lagging);
        }
        if let Some(e) = &f.failure {
            use std::fmt::Write;
            reason.clear();
            let _ = write!(reason, "{e}");
            warnings.push(JogWarning::Unreachable { reason });
        }
        s.position = self.p.into();
        s.rotvec = self.rot.scaled_axis().into();
        s.joints = self.q;
        s.linear_speed = self.lin_speed;
        s.angular_speed = self.ang_speed;
        s.speed_scale = self.s.clamp(0.0, 1.0);
        s.wrist = self.meas[0];
        s.elbow = self.meas[1];
        s.shoulder = self.meas[2];
        s.condition = self.measure_value(3);
        s.input = self.input;
        s.idle = self.is_idle();
    }

    /// The measure in its natural unit (the condition number rather than its inverse).
    fn measure_value(&self, k: usize) -> f64 {
        if k == 3 {
            if self.meas[3] > 0.0 {
                1.0 / self.meas[3]
            } else {
                f64::INFINITY
            }
        } else {
            self.meas[k]
        }
    }

    /// If the master commanded something other than what this engine produced last (it held,
    /// or another source ran), continue from what it commanded, from rest, instead of jumping.
    fn resync(&mut self, last: &Reference) {
        if !last.is_finite() || max_abs_diff(&last.q_next, &self.q) <= 1e-9 {
            return;
        }
        self.q = last.q_next;
        self.qd = last.qd;
        self.s = 0.0;
        let pose = self.arm.fk(&self.q);
        self.p = pose.translation;
        self.rot = UnitQuaternion::from_matrix(&pose.rotation);
        self.meas = measures(&self.arm, &self.q);
        self.branch = branch_of(&self.arm, &self.q);
    }

    /// Where `s` should go, before the limits: 1 while a motion is live, else 0.
    fn goal(&mut self, t: f64) -> f64 {
        if self.motion.is_none() || self.stopped || self.pending.is_some() {
            return 0.0;
        }
        if t - self.t_input > self.limits.input_timeout {
            self.flags.deadman = true;
            return 0.0;
        }
        1.0
    }

    /// The unit-scale step of the motion: joint angles, TCP pose and measures one period ahead.
    fn probe(
        &self,
        motion: &Motion,
        h: f64,
    ) -> Result<(Joints, Vector3<f64>, UnitQuaternion<f64>), Failure> {
        match motion {
            Motion::Joint { joint, speed } => {
                let mut q = self.q;
                q[*joint] += speed * h;
                let pose = self.arm.fk(&q);
                Ok((
                    q,
                    pose.translation,
                    UnitQuaternion::from_matrix(&pose.rotation),
                ))
            }
            Motion::Twist { .. } => {
                let (p, rot) = advance(motion, &self.p, &self.rot, h);
                let q = self.solve(&p, &rot)?;
                Ok((q, p, rot))
            }
        }
    }

    /// IK of a TCP pose: the solution nearest the commanded joints on the motion's branch.
    fn solve(&self, p: &Vector3<f64>, rot: &UnitQuaternion<f64>) -> Result<Joints, Failure> {
        let target = crate::model::Pose {
            rotation: *rot.to_rotation_matrix().matrix(),
            translation: *p,
        };
        let sols = ik::solve_all_unchecked(&self.arm, &target, &self.q).map_err(Failure::Ik)?;
        let sol = sols
            .as_slice()
            .iter()
            .find(|s| branch_of_solution(s) == self.branch)
            .ok_or(Failure::BranchFlip)?;
        for i in 0..6 {
            let size = (sol.q[i] - self.q[i]).abs();
            if size > MAX_PROBE_JUMP {
                return Err(Failure::Jump { joint: i, size });
            }
        }
        Ok(sol.q)
    }

    /// One period: see the module documentation.
    fn step(&mut self, t: f64, dt: f64, measured: &JointMeasurements) -> Reference {
        self.flags = Flags::default();
        if self.s <= 0.0 && !self.qd.iter().any(|&v| v != 0.0) {
            if let Some(m) = self.pending.take() {
                self.start_motion(m);
            }
        }
        let goal = self.goal(t);
        let Some(motion) = self.motion else {
            return self.commit(self.q, self.p, self.rot, 0.0, dt, None);
        };
        let probe = match self.probe(&motion, dt) {
            Ok(p) => p,
            Err(e) => return self.emergency(e, dt),
        };
        let (q1, p1, rot1) = probe;
        let g: Joints = std::array::from_fn(|i| (q1[i] - self.q[i]) / dt);
        let cartesian = matches!(motion, Motion::Twist { .. });
        let meas1 = if cartesian {
            Some(measures(&self.arm, &q1))
        } else {
            None
        };

        // Deceleration available, in scale per second, and the Cartesian rate bound.
        let mut a_cart = f64::INFINITY;
        if let Motion::Twist {
            linear, angular, ..
        } = &motion
        {
            let (vl, va) = (linear.norm(), angular.norm());
            if vl > 0.0 {
                a_cart = a_cart.min(self.limits.linear_acceleration / vl);
            }
            if va > 0.0 {
                a_cart = a_cart.min(self.limits.angular_acceleration / va);
            }
        }
        let mut a_s = a_cart;
        for i in 0..6 {
            if g[i] != 0.0 {
                a_s = a_s.min(self.acc_limit[i] / g[i].abs());
            }
        }
        let a_brake = a_s * BRAKE_FRACTION;

        // Soft bounds.
        let mut soft = goal;
        if let Some(m1) = &meas1 {
            for k in 0..4 {
                let (approach, stop) = self.thresholds[k];
                let m = self.meas[k];
                if m < approach {
                    self.flags.approach[k] = true;
                }
                if m1[k] < m {
                    let rate = (m - m1[k]) / dt;
                    let zone = ((m - stop) / (approach - stop)).clamp(0.0, 1.0);
                    let room = (m - stop - STOP_DEADBAND * (approach - stop)) / rate;
                    let bound = zone.min(brake(room, a_brake, dt));
                    if bound < 1e-9 {
                        self.flags.stop[k] = true;
                    }
                    soft = soft.min(bound);
                }
            }
        }
        for i in 0..6 {
            let room = if g[i] > 0.0 {
                (self.soft_hi[i] - self.q[i]) / g[i]
            } else if g[i] < 0.0 {
                (self.q[i] - self.soft_lo[i]) / -g[i]
            } else {
                continue;
            };
            let bound = brake(room, a_brake, dt);
            if bound < 1.0 {
                self.flags.joint_limit[i] = true;
            }
            soft = soft.min(bound);
        }
        if let Some(b) = &self.limits.workspace {
            for k in 0..3 {
                let v = (p1[k] - self.p[k]) / dt;
                let room = if v > 0.0 {
                    (b[k][1] - self.p[k]) / v
                } else if v < 0.0 {
                    (self.p[k] - b[k][0]) / -v
                } else {
                    continue;
                };
                let bound = brake(room, a_brake, dt);
                if bound < 1.0 {
                    self.flags.workspace[k] = true;
                }
                soft = soft.min(bound);
            }
        }
        // Lag: reactive, not predictive — the arm normally follows, so only a lag beyond the
        // bound makes the command wait (motion that reduces the lag is still allowed).
        if measured.q.iter().all(|x| x.is_finite()) {
            let lag = max_abs_diff(&self.q, &measured.q);
            if lag > self.limits.lag_bound && max_abs_diff(&q1, &measured.q) >= lag {
                self.flags.lagging = true;
                soft = 0.0;
            }
        } else {
            self.flags.lagging = true;
            soft = 0.0;
        }

        // Hard bounds on the new scale, then commit.
        let Some(mut s_new) = self.scale_within(soft, &g, a_cart, dt) else {
            return self.emergency(Failure::Infeasible, dt);
        };
        if s_new == 0.0 {
            return self.commit(self.q, self.p, self.rot, 0.0, dt, None);
        }
        if s_new == 1.0 {
            return self.commit(q1, p1, rot1, 1.0, dt, meas1);
        }
        match motion {
            Motion::Joint { joint, speed } => {
                let mut q = self.q;
                q[joint] += speed * s_new * dt;
                let pose = self.arm.fk(&q);
                let rot = UnitQuaternion::from_matrix(&pose.rotation);
                self.commit(q, pose.translation, rot, s_new, dt, None)
            }
            Motion::Twist { .. } => {
                // The joint step is not exactly linear in the step length: re-derive g from the
                // step actually taken (a secant at this length) and re-bound, until it settles.
                let mut sol = None;
                for _ in 0..12 {
                    let (p, rot) = advance(&motion, &self.p, &self.rot, s_new * dt);
                    let q = match self.solve(&p, &rot) {
                        Ok(q) => q,
                        Err(e) => return self.emergency(e, dt),
                    };
                    sol = Some((q, p, rot));
                    let g2: Joints = std::array::from_fn(|i| (q[i] - self.q[i]) / (s_new * dt));
                    let Some(s2) = self.scale_within(soft, &g2, a_cart, dt) else {
                        return self.emergency(Failure::Infeasible, dt);
                    };
                    if s2 == 0.0 {
                        s_new = 0.0;
                        sol = None;
                        break;
                    }
                    if (s2 - s_new).abs() <= 1e-12 * s_new {
                        break;
                    }
                    s_new = s2;
                    sol = None;
                }
                match sol {
                    Some((q, p, rot)) => self.commit(q, p, rot, s_new, dt, None),
                    None if s_new == 0.0 || self.s == 0.0 => {
                        self.commit(self.q, self.p, self.rot, 0.0, dt, None)
                    }
                    None => {
                        let (p, rot) = advance(&motion, &self.p, &self.rot, s_new * dt);
                        match self.solve(&p, &rot) {
                            Ok(q) => self.commit(q, p, rot, s_new, dt, None),
                            Err(e) => self.emergency(e, dt),
                        }
                    }
                }
            }
        }
    }

    /// The new speed scale: `soft` clamped into what the Cartesian rate bound, each joint's
    /// velocity limit and each joint's acceleration limit on `s·g − q̇_prev` allow.
    fn scale_within(&self, soft: f64, g: &Joints, a_cart: f64, dt: f64) -> Option<f64> {
        let (mut lo, mut hi) = (0.0f64, f64::INFINITY);
        if a_cart.is_finite() {
            lo = lo.max(self.s - a_cart * dt);
            hi = hi.min(self.s + a_cart * dt);
        }
        for i in 0..6 {
            if g[i] == 0.0 {
                continue;
            }
            hi = hi.min(self.vel_limit[i] / g[i].abs());
            let (a, b) = (
                (self.qd[i] - self.acc_limit[i] * dt) / g[i],
                (self.qd[i] + self.acc_limit[i] * dt) / g[i],
            );
            let (a, b) = if g[i] > 0.0 { (a, b) } else { (b, a) };
            lo = lo.max(a);
            hi = hi.min(b);
        }
        if lo.is_nan() || hi.is_nan() || lo > hi {
            // No scale keeps every joint's velocity and acceleration in bounds (the joint
            // velocity direction turns too fast): the caller brakes in joint space.
            return None;
        }
        let mut s_new = soft.clamp(lo, hi);
        if !s_new.is_finite() {
            s_new = 0.0;
        }
        // Creeping at a scale that moves no joint by a representable amount is rest.
        let gmax = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if s_new < self.s && s_new * gmax * dt < 1e-13 && lo <= 0.0 {
            s_new = 0.0;
        }
        Some(s_new)
    }

    /// Makes (q, p, rot) the commanded state one period ahead and returns the reference for now.
    fn commit(
        &mut self,
        q: Joints,
        p: Vector3<f64>,
        rot: UnitQuaternion<f64>,
        s: f64,
        dt: f64,
        meas: Option<[f64; 4]>,
    ) -> Reference {
        let qd: Joints = std::array::from_fn(|i| (q[i] - self.q[i]) / dt);
        let qdd: Joints = std::array::from_fn(|i| (qd[i] - self.qd[i]) / dt);
        let out = Reference {
            q: self.q,
            qd,
            qdd,
            q_next: q,
        };
        self.lin_speed = (p - self.p).norm() / dt;
        self.ang_speed = if rot == self.rot {
            0.0
        } else {
            rotation_angle(&(rot * self.rot.inverse()).to_rotation_matrix().into_inner()) / dt
        };
        if q != self.q {
            self.meas = meas.unwrap_or_else(|| measures(&self.arm, &q));
        }
        self.q = q;
        self.qd = qd;
        self.p = p;
        self.rot = rot;
        self.s = s;
        if s == 0.0 && !qd.iter().any(|&v| v != 0.0) && self.pending.is_none() {
            // At rest: a stopped or timed-out motion is over.
            if self.stopped || self.flags.deadman {
                self.motion = None;
                self.input = None;
                self.stopped = false;
            }
        }
        out
    }

    /// The motion cannot be followed: brake in joint space along the current joint velocity
    /// (every joint scaled by the same factor, the largest deceleration every joint's limit
    /// allows), then hold. The commanded pose becomes FK of the joints.
    fn emergency(&mut self, failure: Failure, dt: f64) -> Reference {
        let mut c: f64 = 1.0;
        for i in 0..6 {
            if self.qd[i] != 0.0 {
                c = c.min(self.acc_limit[i] * dt / self.qd[i].abs());
            }
        }
        let keep = (1.0 - c).max(0.0);
        let q: Joints = std::array::from_fn(|i| self.q[i] + keep * self.qd[i] * dt);
        let pose = self.arm.fk(&q);
        let rot = UnitQuaternion::from_matrix(&pose.rotation);
        self.flags.failure = Some(failure);
        let s = if keep > 0.0 { self.s * keep } else { 0.0 };
        self.commit(q, pose.translation, rot, s, dt, None)
    }
}

impl ReferenceSource for JogEngine {
    fn next(
        &mut self,
        t: f64,
        dt: f64,
        last: &Reference,
        measured: &JointMeasurements,
    ) -> Reference {
        if !(dt.is_finite() && dt > 0.0 && t.is_finite()) {
            // A caller bug; holding is the only thing that cannot make it worse.
            self.qd = [0.0; 6];
            self.s = 0.0;
            return Reference::hold(self.q);
        }
        self.resync(last);
        let r = self.step(t, dt, measured);
        if r.is_finite() {
            r
        } else {
            self.qd = [0.0; 6];
            self.s = 0.0;
            Reference::hold(r.q)
        }
    }

    fn is_idle(&self) -> bool {
        self.motion.is_none()
            && self.pending.is_none()
            && self.s == 0.0
            && !self.qd.iter().any(|&v| v != 0.0)
    }

    fn name(&self) -> &'static str {
        "jog"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::control::trajectory::COMFORTABLE_POSE;
    use crate::model::Pose;
    use proptest::prelude::*;

    const DT: f64 = 0.002;

    fn setup() -> (Arm, JointParams) {
        let cfg = Config::preset("ur5").unwrap();
        (Arm::from_config(&cfg), JointParams::from_config(&cfg))
    }

    fn engine_at(q: Joints, limits: JogLimits) -> JogEngine {
        let (arm, params) = setup();
        JogEngine::new(arm, &params, limits, &Reference::hold(q)).unwrap()
    }

    /// One cycle as the master sees it.
    #[derive(Debug, Clone)]
    struct Sample {
        t: f64,
        r: Reference,
        /// Commanded pose after the step (belongs to `r.q_next`).
        pose: Pose,
        status: JogStatus,
    }

    /// Runs `steps` cycles from `t0`; `input(k, t)` may send a request before cycle k; the arm
    /// tracks perfectly (measured = the reference of the previous cycle) unless `held` is given.
    fn drive(
        e: &mut JogEngine,
        t0: f64,
        steps: usize,
        mut input: impl FnMut(usize, f64) -> Option<JogInput>,
        held: Option<Joints>,
    ) -> Vec<Sample> {
        let (_, params) = setup();
        let mut last = Reference::hold(e.commanded_joints());
        let mut out = Vec::with_capacity(steps);
        for k in 0..steps {
            let t = t0 + k as f64 * DT;
            if let Some(i) = input(k, t) {
                e.input(i, t).unwrap();
            }
            let q_meas = held.unwrap_or(last.q);
            let m = JointMeasurements::at_rest(&q_meas, &[0.0; 6], &params);
            let r = e.next(t, DT, &last, &m);
            assert!(r.is_finite(), "t={t}: {r:?}");
            out.push(Sample {
                t,
                r,
                pose: e.commanded_pose(),
                status: e.status(),
            });
            last = r;
        }
        out
    }

    /// Refreshes `input` every 10 cycles (50 Hz, inside the dead-man timeout) up to cycle `until`.
    fn every(input: JogInput, until: usize) -> impl FnMut(usize, f64) -> Option<JogInput> {
        move |k, _| (k < until && k % 10 == 0).then_some(input)
    }

    fn twist(linear: [f64; 3], angular: [f64; 3], frame: JogFrame) -> JogInput {
        JogInput::Twist {
            linear,
            angular,
            frame,
        }
    }

    /// Joint velocity within the jog limit and its change per cycle within accel·dt, every
    /// cycle; returns the largest velocity step seen relative to accel·dt.
    fn check_joint_limits(e: &JogEngine, run: &[Sample], prev: Joints) -> f64 {
        let mut qd_prev = prev;
        let mut worst: f64 = 0.0;
        for s in run {
            for i in 0..6 {
                assert!(
                    s.r.qd[i].abs() <= e.vel_limit[i] * (1.0 + 1e-9),
                    "t={} joint {i}: velocity {} > {}",
                    s.t,
                    s.r.qd[i],
                    e.vel_limit[i]
                );
                let step = (s.r.qd[i] - qd_prev[i]).abs();
                let allowed = e.acc_limit[i] * DT;
                worst = worst.max(step / allowed);
                assert!(
                    step <= allowed * (1.0 + 1e-6) + 1e-12,
                    "t={} joint {i}: velocity step {step} > accel·dt {allowed}",
                    s.t
                );
            }
            qd_prev = s.r.qd;
        }
        worst
    }

    /// TCP speed from successive commanded poses never above the limits.
    fn check_tcp_speed(e: &JogEngine, start: &Pose, run: &[Sample]) -> f64 {
        let mut prev = *start;
        let mut vmax: f64 = 0.0;
        for s in run {
            let (dp, dr) = prev.error_to(&s.pose);
            let (v, w) = (dp / DT, dr / DT);
            vmax = vmax.max(v);
            assert!(
                v <= e.limits.tcp_speed * (1.0 + 1e-9),
                "t={}: TCP speed {v} m/s",
                s.t
            );
            assert!(
                w <= e.limits.angular_speed * (1.0 + 1e-9),
                "t={}: angular speed {w} rad/s",
                s.t
            );
            prev = s.pose;
        }
        vmax
    }

    /// FK of every commanded q_next agrees with the integrated commanded pose.
    fn check_fk_tracks(arm: &Arm, run: &[Sample], tol: f64) {
        for s in run {
            let (dp, dr) = arm.fk(&s.r.q_next).error_to(&s.pose);
            assert!(
                dp < tol && dr < tol,
                "t={}: FK off by {dp} m, {dr} rad",
                s.t
            );
        }
    }

    fn has(status: &JogStatus, f: impl Fn(&JogWarning) -> bool) -> bool {
        status.warnings.iter().any(f)
    }

    /// The tool-frame twist that moves joint `j` alone at `rate` rad/s from `q`: a single joint
    /// turning is a constant body twist (everything beyond the joint is rigid), so jogging it
    /// drives exactly that joint towards its singularity.
    fn joint_twist(arm: &Arm, q: &Joints, j: usize, rate: f64) -> JogInput {
        let jac = arm.jacobian(q);
        let r = arm.fk(q).rotation.transpose();
        let v = r * Vector3::new(jac[(0, j)], jac[(1, j)], jac[(2, j)]) * rate;
        let w = r * Vector3::new(jac[(3, j)], jac[(4, j)], jac[(5, j)]) * rate;
        // Within the request limits (0.25 m/s, 1 rad/s) with some room.
        let k = (0.2 / v.norm()).min(0.9 / w.norm()).min(1.0);
        twist((v * k).into(), (w * k).into(), JogFrame::Tool)
    }

    fn negate(i: JogInput) -> JogInput {
        match i {
            JogInput::Twist {
                linear,
                angular,
                frame,
            } => twist(linear.map(|x| -x), angular.map(|x| -x), frame),
            other => other,
        }
    }

    #[test]
    fn ten_back_and_forth_jogs_return_to_the_start() {
        let (arm, _) = setup();
        let mut e = engine_at(COMFORTABLE_POSE, JogLimits::default());
        let start = e.commanded_pose();
        // Each leg: the request for 1 s, then `Stop` and 0.1 s to ramp out. (Reversing without
        // the stop is allowed too, but then every leg after the first starts only once its
        // predecessor has ramped out — one ramp-down later — so the first leg is longer by
        // v²/a = 2.5 mm: the motion is right, the test would not be.)
        let (leg, gap) = (500, 50);
        let period = leg + gap;
        let run = drive(
            &mut e,
            0.0,
            20 * period,
            |k, _| {
                let sign = if (k / period) % 2 == 0 { 1.0 } else { -1.0 };
                match k % period {
                    n if n < leg && n % 10 == 0 => {
                        Some(twist([0.05 * sign, 0.0, 0.0], [0.0; 3], JogFrame::Base))
                    }
                    n if n == leg => Some(JogInput::Stop),
                    _ => None,
                }
            },
            None,
        );
        assert!(e.is_idle());
        // It really moved: each leg covers ~45 mm.
        let xmax = run
            .iter()
            .map(|s| s.pose.translation.x)
            .fold(f64::MIN, f64::max);
        assert!(xmax - start.translation.x > 0.04, "{xmax}");
        let (dp, dr) = e.commanded_pose().error_to(&start);
        assert!(
            dp < 1e-4 && dr < 1e-4,
            "back at start within {dp} m, {dr} rad"
        );
        // Translation never touched the orientation.
        for s in &run {
            assert!(s.pose.error_to(&start).1 < 1e-9);
        }
        check_fk_tracks(&arm, &run, 1e-9);
        check_joint_limits(&e, &run, [0.0; 6]);
        check_tcp_speed(&e, &start, &run);
    }

    #[test]
    fn rotation_about_tool_z_keeps_the_tcp_and_translation_keeps_orientation() {
        let (arm, _) = setup();
        let mut e = engine_at(COMFORTABLE_POSE, JogLimits::default());
        let start = e.commanded_pose();
        let spin = twist([0.0; 3], [0.0, 0.0, 0.8], JogFrame::Tool);
        let run = drive(&mut e, 0.0, 1200, every(spin, 1000), None);
        let mut turned = 0.0f64;
        for s in &run {
            let (dp, dr) = s.pose.error_to(&start);
            assert!(dp < 1e-6, "t={}: TCP moved {dp} m", s.t);
            turned = turned.max(dr);
            // It turns about the tool's own z axis: that axis stays put.
            let z = s.pose.rotation.column(2) - start.rotation.column(2);
            assert!(z.norm() < 1e-9);
        }
        assert!(turned > 0.7, "{turned}");
        check_fk_tracks(&arm, &run, 1e-9);
        check_joint_limits(&e, &run, [0.0; 6]);

        // A tool-frame translation keeps the orientation and moves along the tool's axes.
        let mut e = engine_at(COMFORTABLE_POSE, JogLimits::default());
        let slide = twist([0.03, 0.02, -0.04], [0.0; 3], JogFrame::Tool);
        let run = drive(&mut e, 0.0, 800, every(slide, 600), None);
        let moved = e.commanded_pose().translation - start.translation;
        let dir = start.rotation * Vector3::new(0.03, 0.02, -0.04).normalize();
        assert!(moved.norm() > 0.04);
        assert!((moved - dir * moved.dot(&dir)).norm() < 1e-12);
        for s in &run {
            assert!(s.pose.error_to(&start).1 < 1e-9);
            assert!(arm.fk(&s.r.q_next).error_to(&start).1 < 1e-9);
        }
    }

    #[test]
    fn joint_jog_moves_one_joint_only() {
        let mut e = engine_at(COMFORTABLE_POSE, JogLimits::default());
        let j = JogInput::Joint {
            joint: 3,
            speed: -0.4,
        };
        let run = drive(&mut e, 0.0, 600, every(j, 400), None);
        for s in &run {
            for i in [0, 1, 2, 4, 5] {
                assert_eq!(s.r.q[i], COMFORTABLE_POSE[i]);
                assert_eq!(s.r.q_next[i], COMFORTABLE_POSE[i]);
                assert_eq!(s.r.qd[i], 0.0);
            }
        }
        assert!(COMFORTABLE_POSE[3] - e.commanded_joints()[3] > 0.25);
        check_joint_limits(&e, &run, [0.0; 6]);
        assert!(e.is_idle());
        // The commanded pose follows the joint (FK), ready for a Cartesian jog from there.
        let (arm, _) = setup();
        let (dp, dr) = arm.fk(&e.commanded_joints()).error_to(&e.commanded_pose());
        assert!(dp < 1e-12 && dr < 1e-12);
    }

    #[test]
    fn requests_above_the_limits_are_refused_naming_field_and_limit() {
        let mut e = engine_at(COMFORTABLE_POSE, JogLimits::default());
        let before = e.status();
        let err = e
            .input(twist([10.0, 0.0, 0.0], [0.0; 3], JogFrame::Base), 0.0)
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "linear speed 10 m/s exceeds the TCP speed limit 0.25 m/s (field `linear`)"
        );
        let err = e
            .input(twist([0.0; 3], [0.0, 3.0, 0.0], JogFrame::Tool), 0.0)
            .unwrap_err();
        assert!(
            err.to_string()
                .starts_with("angular speed 3 rad/s exceeds the angular speed limit 1 rad/s"),
            "{err}"
        );
        let err = e
            .input(
                JogInput::Joint {
                    joint: 2,
                    speed: 3.0,
                },
                0.0,
            )
            .unwrap_err();
        assert!(
            err.to_string()
                .contains("joint 2 speed 3 rad/s exceeds the joint velocity limit"),
            "{err}"
        );
        assert_eq!(e.status(), before);
        let run = drive(&mut e, 0.0, 50, |_, _| None, None);
        assert!(run.iter().all(|s| s.r.q_next == COMFORTABLE_POSE));
    }

    #[test]
    fn non_finite_and_out_of_range_inputs_are_refused() {
        let mut e = engine_at(COMFORTABLE_POSE, JogLimits::default());
        // Moving, so that "nothing changes" means the motion goes on as it was.
        drive(
            &mut e,
            0.0,
            100,
            every(twist([0.05, 0.0, 0.0], [0.0; 3], JogFrame::Base), 100),
            None,
        );
        let before = e.status();
        let cases = [
            (
                twist([0.0, f64::NAN, 0.0], [0.0; 3], JogFrame::Base),
                0.2,
                "linear[1] = NaN is not a finite number",
            ),
            (
                twist([0.0; 3], [0.0, 0.0, f64::INFINITY], JogFrame::Tool),
                0.2,
                "angular[2] = inf is not a finite number",
            ),
            (
                JogInput::Joint {
                    joint: 6,
                    speed: 0.1,
                },
                0.2,
                "joint = 6 is out of range",
            ),
            (
                JogInput::Joint {
                    joint: 1,
                    speed: f64::NEG_INFINITY,
                },
                0.2,
                "speed = -inf is not a finite number",
            ),
            (JogInput::Stop, f64::NAN, "t = NaN is not a finite number"),
        ];
        for (input, t, msg) in cases {
            let err = e.input(input, t).unwrap_err();
            assert!(err.to_string().starts_with(msg), "{err} vs {msg}");
            assert_eq!(e.status(), before);
        }
        // An unknown frame in JSON is refused naming the field.
        let err = JogInput::from_json(r#"{"kind":"twist","linear":[0.1,0,0],"frame":"world"}"#)
            .unwrap_err();
        assert!(err.to_string().contains("frame"), "{err}");
        assert!(matches!(
            JogInput::from_json(r#"{"kind":"joint","joint":2,"speed":-0.1}"#),
            Ok(JogInput::Joint { joint: 2, .. })
        ));
        assert_eq!(
            JogInput::from_json(r#"{"kind":"twist","linear":[0.1,0,0],"frame":"tool"}"#).unwrap(),
            twist([0.1, 0.0, 0.0], [0.0; 3], JogFrame::Tool)
        );
        assert_eq!(
            JogInput::from_json(r#"{"kind":"stop"}"#).unwrap(),
            JogInput::Stop
        );
    }

    #[test]
    fn tcp_speed_ramps_within_the_limit_and_direction_changes_never_bend() {
        let (arm, _) = setup();
        let mut e = engine_at(COMFORTABLE_POSE, JogLimits::default());
        let start = e.commanded_pose();
        let x = twist([0.25, 0.0, 0.0], [0.0; 3], JogFrame::Base);
        let y = twist([0.0, -0.2, 0.0], [0.0; 3], JogFrame::Base);
        let run = drive(
            &mut e,
            0.0,
            700,
            |k, _| (k % 10 == 0 && k < 600).then_some(if k < 300 { x } else { y }),
            None,
        );
        let vmax = check_tcp_speed(&e, &start, &run);
        assert!(
            vmax > 0.2499,
            "reached the requested speed: {vmax} {:?}",
            run[290].status
        );
        check_joint_limits(&e, &run, [0.0; 6]);
        check_fk_tracks(&arm, &run, 1e-9);
        let a = e.limits.linear_acceleration;
        let mut prev = start.translation;
        let mut v_prev = Vector3::zeros();
        for s in &run {
            let v = (s.pose.translation - prev) / DT;
            // Along x, or along y, never between: the ramp goes through zero.
            assert!(v.x.abs() < 1e-12 || v.y.abs() < 1e-12, "t={}: {v:?}", s.t);
            assert!(v.z.abs() < 1e-12);
            assert!(
                (v - v_prev).norm() <= a * DT * (1.0 + 1e-9) + 1e-12,
                "t={}",
                s.t
            );
            prev = s.pose.translation;
            v_prev = v;
        }
    }

    /// Jogs with `input` until at rest, then back out; checks the measure `k` never reaches its
    /// stop threshold, the stop is reported as `which`, limits held throughout, and the way out
    /// runs at full speed.
    fn singularity_case(q0: Joints, input: JogInput, which: Singularity) {
        let (arm, _) = setup();
        let limits = JogLimits::default();
        let k = SINGULARITIES.iter().position(|&s| s == which).unwrap();
        let (approach, stop) = thresholds(&limits)[k];
        let mut e = engine_at(q0, limits);
        assert!(
            e.meas[k] > approach,
            "start outside the zone: {}",
            e.meas[k]
        );
        let start = e.commanded_pose();
        let run = drive(&mut e, 0.0, 4000, every(input, 4000), None);
        for s in &run {
            let m = measures(&arm, &s.r.q_next)[k];
            assert!(
                m > stop,
                "t={}: {which:?} measure {m} reached the stop {stop}",
                s.t
            );
        }
        let last = run.last().unwrap();
        assert_eq!(last.r.qd, [0.0; 6], "came to rest");
        assert!(
            e.meas[k] < stop + 0.1 * (approach - stop),
            "stopped near the threshold: {} {:?}",
            e.meas[k],
            last.status
        );
        assert!(
            has(&last.status, |w| *w
                == JogWarning::SingularityStop { which }),
            "{:?}",
            last.status.warnings
        );
        assert!(has(&last.status, |w| matches!(w,
            JogWarning::SingularityApproach { which: w, .. } if *w == which)));
        // It slowed down in the approach zone before stopping: below full speed while the
        // measure was inside the zone, and the stop is not a step (bounded joint acceleration).
        let in_zone: Vec<&Sample> = run
            .iter()
            .filter(|s| measures(&arm, &s.r.q)[k] < approach - 0.1 * (approach - stop))
            .collect();
        assert!(!in_zone.is_empty());
        assert!(in_zone.iter().all(|s| s.status.speed_scale < 1.0));
        assert!(
            run.iter().any(|s| s.status.speed_scale == 1.0),
            "full speed outside the zone"
        );
        check_joint_limits(&e, &run, [0.0; 6]);
        check_tcp_speed(&e, &start, &run);
        check_fk_tracks(&arm, &run, 1e-8);
        // Back out: the measure grows and the motion runs at the full requested speed.
        let qd_end = last.r.qd;
        let back = drive(&mut e, 8.0, 600, every(negate(input), 600), None);
        check_joint_limits(&e, &back, qd_end);
        assert!(
            back.iter().any(|s| s.status.speed_scale == 1.0),
            "full speed on the way out: {:?}",
            back.iter()
                .map(|s| s.status.speed_scale)
                .fold(0.0, f64::max)
        );
        assert!(e.meas[k] > stop + 0.5 * (approach - stop));
    }

    #[test]
    fn wrist_singularity_slows_stops_and_lets_go() {
        let (arm, _) = setup();
        let mut q = COMFORTABLE_POSE;
        q[4] = -0.6;
        singularity_case(q, joint_twist(&arm, &q, 4, 0.8), Singularity::Wrist);
    }

    #[test]
    fn elbow_singularity_slows_stops_and_lets_go() {
        let (arm, _) = setup();
        let mut q = COMFORTABLE_POSE;
        q[2] = 0.6;
        singularity_case(q, joint_twist(&arm, &q, 2, -0.6), Singularity::Elbow);
    }

    #[test]
    fn shoulder_singularity_slows_stops_and_lets_go() {
        let (arm, _) = setup();
        let q = COMFORTABLE_POSE;
        // Joint 2 turning back (q2 decreasing) swings the wrist centre over the shoulder.
        singularity_case(q, joint_twist(&arm, &q, 1, -0.4), Singularity::Shoulder);
    }

    #[test]
    fn ik_failure_holds_with_a_warning_and_lets_go() {
        // The arm stretched (q3 = 1 mrad), asked to reach further out along the forearm: the
        // IK has no solution one period ahead, so the engine holds (it is at rest: nothing to
        // brake) and says why; the opposite request moves.
        let (arm, _) = setup();
        let mut q = COMFORTABLE_POSE;
        q[2] = 1e-3;
        let f = arm.frames(&q);
        let out: Vector3<f64> = (f[3].translation - f[1].translation).normalize() * 0.1;
        let mut e = engine_at(q, JogLimits::default());
        let run = drive(
            &mut e,
            0.0,
            100,
            every(twist(out.into(), [0.0; 3], JogFrame::Base), 100),
            None,
        );
        let last = run.last().unwrap();
        assert!(
            has(&last.status, |w| matches!(
                w,
                JogWarning::Unreachable { .. }
            )),
            "{:?}",
            last.status.warnings
        );
        assert!(run.iter().all(|s| s.r.q_next == q && s.r.qd == [0.0; 6]));
        // The way out of a stretched arm is a joint jog (a Cartesian jog inward from 1 mrad of
        // the stretch needs joint rates ~1/sin q3 times the TCP speed; see the report).
        let unbend = JogInput::Joint {
            joint: 2,
            speed: 0.3,
        };
        let back = drive(&mut e, 1.0, 300, every(unbend, 300), None);
        assert!(max_abs_diff(&back.last().unwrap().r.q_next, &q) > 0.05);
        assert!(!has(&back.last().unwrap().status, |w| matches!(
            w,
            JogWarning::Unreachable { .. }
        )));
        check_joint_limits(&e, &back, [0.0; 6]);
    }

    #[test]
    fn joint_limit_stops_at_the_margin() {
        let limits = JogLimits::default();
        let margin = limits.joint_limit_margin;
        let (_, params) = setup();
        let hi = params.position_limits[0][1];
        let mut q = COMFORTABLE_POSE;
        q[0] = hi - 0.4;
        // Joint jog into the limit.
        let mut e = engine_at(q, limits.clone());
        let j = JogInput::Joint {
            joint: 0,
            speed: 1.5,
        };
        let run = drive(&mut e, 0.0, 1500, every(j, 1500), None);
        check_joint_limits(&e, &run, [0.0; 6]);
        let top = run.iter().map(|s| s.r.q_next[0]).fold(f64::MIN, f64::max);
        assert!(top <= hi - margin + 1e-12, "overshoot: {top}");
        assert!(top > hi - margin - 1e-3, "stopped early: {top}");
        assert_eq!(run.last().unwrap().r.qd, [0.0; 6]);
        assert!(has(&run.last().unwrap().status, |w| *w
            == JogWarning::JointLimit { joint: 0 }));
        // A Cartesian jog that turns joint 1 stops there too.
        let (arm, _) = setup();
        let mut e = engine_at(q, limits);
        let run = drive(
            &mut e,
            0.0,
            2500,
            every(joint_twist(&arm, &q, 0, 0.9), 2500),
            None,
        );
        check_joint_limits(&e, &run, [0.0; 6]);
        let top = run.iter().map(|s| s.r.q_next[0]).fold(f64::MIN, f64::max);
        assert!(
            top <= hi - margin + 1e-9 && top > hi - margin - 1e-3,
            "{top}"
        );
    }

    #[test]
    fn workspace_box_stops_the_tcp_inside() {
        let p0 = {
            let (arm, _) = setup();
            arm.fk(&COMFORTABLE_POSE).translation
        };
        let limits = JogLimits {
            workspace: Some([[-1.0, 1.0], [-1.0, p0.y + 0.03], [-1.0, 1.0]]),
            ..Default::default()
        };
        let mut e = engine_at(COMFORTABLE_POSE, limits);
        let run = drive(
            &mut e,
            0.0,
            1000,
            every(twist([0.0, 0.2, 0.0], [0.0; 3], JogFrame::Base), 1000),
            None,
        );
        let ymax = run
            .iter()
            .map(|s| s.pose.translation.y)
            .fold(f64::MIN, f64::max);
        assert!(
            ymax <= p0.y + 0.03 && ymax > p0.y + 0.029,
            "{}",
            ymax - p0.y
        );
        assert!(has(&run.last().unwrap().status, |w| *w
            == JogWarning::Workspace { axis: Axis::Y }));
        check_joint_limits(&e, &run, [0.0; 6]);
    }

    #[test]
    fn deadman_and_stop_decelerate_to_rest_in_time() {
        let limits = JogLimits::default();
        let (timeout, a) = (limits.input_timeout, limits.linear_acceleration);
        let v = 0.1;
        let mut e = engine_at(COMFORTABLE_POSE, limits.clone());
        // Inputs every 10 ms until t0 = 0.5 s, then nothing.
        let run = drive(
            &mut e,
            0.0,
            600,
            |k, _| {
                (k <= 250 && k % 5 == 0).then_some(twist([v, 0.0, 0.0], [0.0; 3], JogFrame::Base))
            },
            None,
        );
        let t0 = 0.5;
        let rest = run
            .iter()
            .find(|s| s.t > t0 && s.status.linear_speed == 0.0)
            .expect("came to rest");
        assert!(
            rest.t <= t0 + timeout + v / a + 2.0 * DT,
            "rest at {}",
            rest.t
        );
        // ...by decelerating, not by a step: still moving a while after the timeout.
        let after = run.iter().find(|s| s.t > t0 + timeout + 0.02).unwrap();
        assert!(after.status.linear_speed > 0.0);
        assert!(has(&after.status, |w| *w == JogWarning::Deadman));
        check_joint_limits(&e, &run, [0.0; 6]);
        assert!(e.is_idle());

        // Stop: decelerates from the next cycle on and is at rest after v/a.
        let mut e = engine_at(COMFORTABLE_POSE, limits);
        let run = drive(
            &mut e,
            0.0,
            400,
            |k, _| match k {
                0..=199 if k % 10 == 0 => Some(twist([v, 0.0, 0.0], [0.0; 3], JogFrame::Base)),
                200 => Some(JogInput::Stop),
                _ => None,
            },
            None,
        );
        let s200 = &run[200];
        assert!(
            (s200.status.linear_speed - (v - a * DT)).abs() < 1e-9,
            "{}",
            s200.status.linear_speed
        );
        let rest = run
            .iter()
            .find(|s| s.t >= 0.4 && s.status.linear_speed == 0.0)
            .unwrap();
        assert!(rest.t <= 0.4 + v / a + DT + 1e-9, "{}", rest.t);
        check_joint_limits(&e, &run, [0.0; 6]);
        assert!(e.is_idle());
    }

    #[test]
    fn lag_bound_stops_the_command_until_the_arm_catches_up() {
        let limits = JogLimits::default();
        let bound = limits.lag_bound;
        let mut e = engine_at(COMFORTABLE_POSE, limits);
        let x = twist([0.1, 0.0, 0.0], [0.0; 3], JogFrame::Base);
        let run = drive(&mut e, 0.0, 1500, every(x, 1500), Some(COMFORTABLE_POSE));
        // Past the bound by at most the braking distance: 0.1 m/s at 1 m/s² is 5 mm of TCP,
        // well under 0.02 rad of any joint here.
        for s in &run {
            assert!(max_abs_diff(&s.r.q_next, &COMFORTABLE_POSE) <= bound + 0.02);
        }
        let last = run.last().unwrap();
        assert_eq!(last.r.qd, [0.0; 6], "the command waits");
        assert!(max_abs_diff(&last.r.q_next, &COMFORTABLE_POSE) > bound);
        assert!(has(&last.status, |w| *w == JogWarning::Lagging));
        check_joint_limits(&e, &run, [0.0; 6]);
        // The arm catches up (perfect tracking from here): the jog goes on.
        let q_wait = last.r.q_next;
        let more = drive(&mut e, 3.0, 300, every(x, 300), None);
        assert!(max_abs_diff(&more.last().unwrap().r.q_next, &q_wait) > 0.01);
    }

    #[test]
    fn limits_validate_and_deserialise_with_defaults() {
        assert_eq!(JogLimits::default().validate(), Ok(()));
        let l: JogLimits =
            toml::from_str("tcp_speed = 0.1\nworkspace = [[-1, 1], [-1, 1], [0, 1]]").unwrap();
        assert_eq!(l.tcp_speed, 0.1);
        assert_eq!(l.input_timeout, 0.1);
        assert_eq!(l.validate(), Ok(()));
        assert!(toml::from_str::<JogLimits>("tcp_sped = 0.1").is_err());
        let bad = JogLimits {
            wrist_stop: 0.3,
            ..Default::default()
        };
        let e = bad.validate().unwrap_err();
        assert!(e.to_string().contains("wrist_approach"), "{e}");
        let bad = JogLimits {
            tcp_speed: f64::NAN,
            ..Default::default()
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("tcp_speed = NaN"));
        let bad = JogLimits {
            workspace: Some([[0.0, 1.0], [1.0, -1.0], [0.0, 1.0]]),
            ..Default::default()
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("workspace[1]"));
    }

    #[test]
    fn status_serialises_warnings_and_input() {
        let mut e = engine_at(COMFORTABLE_POSE, JogLimits::default());
        let x = twist([0.05, 0.0, 0.0], [0.0; 3], JogFrame::Base);
        drive(&mut e, 0.0, 100, every(x, 100), None);
        let j = serde_json::to_value(e.status()).unwrap();
        assert_eq!(j["input"]["kind"], "twist");
        assert_eq!(j["input"]["frame"], "base");
        assert!(j["position"].as_array().unwrap().len() == 3);
        assert_eq!(e.name(), "jog");
        let w = serde_json::to_value(JogWarning::SingularityStop {
            which: Singularity::Wrist,
        })
        .unwrap();
        assert_eq!(
            w.to_string(),
            r#"{"kind":"singularity_stop","which":"wrist"}"#
        );
    }

    #[test]
    fn start_must_be_valid() {
        let (arm, params) = setup();
        let mut moving = Reference::hold(COMFORTABLE_POSE);
        moving.qd[0] = 0.5;
        assert!(JogEngine::new(arm.clone(), &params, JogLimits::default(), &moving).is_err());
        let mut nan = Reference::hold(COMFORTABLE_POSE);
        nan.q_next[2] = f64::NAN;
        assert!(JogEngine::new(arm, &params, JogLimits::default(), &nan).is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn random_jogs_stay_finite_within_limits_and_on_the_commanded_pose(
            q in prop::array::uniform6(-2.5f64..2.5),
            lin in prop::array::uniform3(-1.0f64..1.0),
            ang in prop::array::uniform3(-1.0f64..1.0),
            v in 0.0f64..0.25,
            w in 0.0f64..1.0,
            tool in any::<bool>(),
        ) {
            let (arm, _) = setup();
            let limits = JogLimits::default();
            let m = measures(&arm, &q);
            // Reachable and comfortably away from every singularity at the start.
            prop_assume!(m.iter().zip(thresholds(&limits)).all(|(m, (a, _))| *m > a));
            let (l, a) = (Vector3::from(lin), Vector3::from(ang));
            prop_assume!(l.norm() > 1e-3 && a.norm() > 1e-3);
            let frame = if tool { JogFrame::Tool } else { JogFrame::Base };
            let input = twist((l.normalize() * v).into(), (a.normalize() * w).into(), frame);
            let mut e = engine_at(q, limits);
            let run = drive(&mut e, 0.0, 400, every(input, 300), None);
            check_joint_limits(&e, &run, [0.0; 6]);
            let start = arm.fk(&q);
            check_tcp_speed(&e, &start, &run);
            check_fk_tracks(&arm, &run, 1e-8);
        }
    }
}
