//! Reference trajectories q_d(t), q̇_d(t), q̈_d(t) for the six joints.
//!
//! - [`Trajectory::Hold`]: stand still.
//! - [`JointMove`]: a quintic in joint space from any state (q, q̇, q̈ matched, so switching into a
//!   move mid-motion is bumpless) to rest at a target; its duration follows from the joint
//!   velocity/acceleration limits or is given and checked.
//! - [`CartesianPath`]: the paper's Fig. 4 paths, a **circle** and a **sine**, traced by the tool
//!   with its orientation held fixed. Joint references come from the closed-form IK seeded with
//!   the previous sample (so the branch never changes), q̇_d = J⁻¹·ẋ_d and
//!   q̈_d = J⁻¹·(ẍ_d − J̇·q̇_d) with J̇·q̇_d by a central difference along q̇_d.
//!
//! ## Timing of the Cartesian paths
//! The path is a curve p(φ) in a phase φ; the phase rate ramps from 0 to ω = 2π/period with a
//! quintic smoothstep over `ramp_s` (rate, acceleration and jerk of φ are continuous and the
//! reference starts at zero velocity and acceleration), cruises, and ramps down over `ramp_s` to
//! rest exactly at φ = 2π·n, after which the path holds its end. Total time n·period + ramp.
//!
//! ## Defaults (documented choices)
//! - Comfortable pose [`COMFORTABLE_POSE`] q0 = [0, −1.9, 1.9, −1.57, −1.57, 0]: for the UR5 the
//!   upper arm leans back, the forearm is level and the tool points down about 0.35 m in front
//!   (−x) of the base, far from the shoulder (wrist centre 0.38 m off the base axis vs d4 =
//!   0.11 m), elbow (q3 = 1.9, not 0 or π) and wrist (q5 = −π/2, sin q5 = −1) singularities.
//! - Circle: radius 0.10 m in the vertical y–z plane in front of the robot (x constant), through
//!   the tool position at the seed, period 2 s (0.31 m/s), 2 revolutions, 1 s ramps: 5 s.
//! - Sine: the tool sweeps 0.3 m along +y while moving ±0.15 m along z, one sine period over the
//!   sweep, period 3 s, 1 s ramps: 4 s.
//!
//! The speed is checked along the whole path (every [`KNOT_STEP_S`]) against each joint's velocity
//! and acceleration limits, its position limits and a Jacobian condition-number bound; the first
//! violation is returned as a [`TrajectoryError`] naming the time and the reason.

use crate::control::JointParams;
use crate::model::ik::{self, IkError};
use crate::model::{Arm, Joints, Pose};
use nalgebra::{Matrix3, Vector3, Vector6};
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// The documented comfortable starting pose for the default paths (UR5 and similar).
pub const COMFORTABLE_POSE: Joints = [0.0, -1.9, 1.9, -1.57, -1.57, 0.0];

/// Spacing of the knots at which a Cartesian path is checked and whose joint angles seed the IK
/// of later samples, s.
pub const KNOT_STEP_S: f64 = 1e-3;

/// A path whose Jacobian condition number exceeds this somewhere is refused as too close to a
/// singularity (MoveIt Servo halts at 30 for jogging; a planned path can go nearer, but not much).
pub const MAX_CONDITION: f64 = 100.0;

/// Joint references at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Reference {
    /// Desired link angle q_d, rad.
    pub q: Joints,
    /// Desired link velocity q̇_d, rad/s.
    pub qd: Joints,
    /// Desired link acceleration q̈_d, rad/s².
    pub qdd: Joints,
    /// q_d one bus period later (what `pd-drive` streams, since the drive applies a target from
    /// the next SYNC); equals `q` when the caller does not look ahead.
    pub q_next: Joints,
}

impl Reference {
    /// Standing still at `q`.
    pub fn hold(q: Joints) -> Self {
        Self {
            q,
            qd: [0.0; 6],
            qdd: [0.0; 6],
            q_next: q,
        }
    }

    /// True when every number is finite.
    pub fn is_finite(&self) -> bool {
        [&self.q, &self.qd, &self.qdd, &self.q_next]
            .iter()
            .all(|a| a.iter().all(|x| x.is_finite()))
    }
}

/// Why a trajectory cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// No IK solution at some point of the path.
    #[error("path unreachable at t = {t:.4} s: {reason}")]
    Unreachable {
        /// Time along the path, s.
        t: f64,
        /// The IK's reason.
        reason: IkError,
    },
    /// Too close to a singularity.
    #[error("path too close to a singularity at t = {t:.4} s: Jacobian condition number {condition:.1} > {limit}")]
    Singular {
        /// Time along the path, s.
        t: f64,
        /// Condition number there.
        condition: f64,
        /// The bound.
        limit: f64,
    },
    /// The nearest IK solution jumped (a branch change the path cannot follow continuously).
    #[error("IK branch jump at t = {t:.4} s: joint {joint} moved {jump:.4} rad in one {KNOT_STEP_S} s step")]
    BranchJump {
        /// Time along the path, s.
        t: f64,
        /// Joint number 1..=6.
        joint: usize,
        /// Size of the jump, rad.
        jump: f64,
    },
    /// A joint leaves its position limits.
    #[error("joint {joint} at t = {t:.4} s: position {value:.4} rad outside the limits [{min:.4}, {max:.4}]")]
    PositionLimit {
        /// Time, s.
        t: f64,
        /// Joint number 1..=6.
        joint: usize,
        /// Position, rad.
        value: f64,
        /// Lower limit, rad.
        min: f64,
        /// Upper limit, rad.
        max: f64,
    },
    /// A joint would move faster than its velocity limit.
    #[error("joint {joint} at t = {t:.4} s: velocity {value:.4} rad/s exceeds the limit {limit:.4} rad/s (slow the path down)")]
    VelocityLimit {
        /// Time, s.
        t: f64,
        /// Joint number 1..=6.
        joint: usize,
        /// |q̇|, rad/s.
        value: f64,
        /// Limit, rad/s.
        limit: f64,
    },
    /// A joint would accelerate harder than its limit.
    #[error("joint {joint} at t = {t:.4} s: acceleration {value:.4} rad/s^2 exceeds the limit {limit:.4} rad/s^2 (slow the path down)")]
    AccelerationLimit {
        /// Time, s.
        t: f64,
        /// Joint number 1..=6.
        joint: usize,
        /// |q̈|, rad/s².
        value: f64,
        /// Limit, rad/s².
        limit: f64,
    },
    /// A parameter makes no sense.
    #[error("invalid trajectory parameter {name} = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What was expected.
        reason: &'static str,
    },
}

fn check_param(
    name: &'static str,
    value: f64,
    ok: bool,
    reason: &'static str,
) -> Result<(), TrajectoryError> {
    if value.is_finite() && ok {
        Ok(())
    } else {
        Err(TrajectoryError::InvalidParameter {
            name,
            value,
            reason,
        })
    }
}

/// How long a [`JointMove`] takes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum MoveTiming {
    /// As fast as this fraction (0, 1] of every joint's velocity and acceleration limit allows.
    LimitFraction(f64),
    /// Exactly this long, s; checked against the limits.
    Duration(f64),
}

/// A quintic per joint from (q0, q̇0, q̈0) to (q1, 0, 0) over `duration`.
#[derive(Debug, Clone, PartialEq)]
pub struct JointMove {
    /// Polynomial coefficients c0..c5 per joint in t (s).
    coeffs: [[f64; 6]; 6],
    target: Joints,
    duration: f64,
}

impl JointMove {
    /// Plans a move starting from the state in `from` (its q, q̇, q̈, so that the reference is
    /// continuous through a switch) to rest at `to`.
    pub fn plan(
        from: &Reference,
        to: &Joints,
        params: &JointParams,
        timing: MoveTiming,
    ) -> Result<Self, TrajectoryError> {
        if !from.is_finite() {
            return Err(TrajectoryError::InvalidParameter {
                name: "from",
                value: f64::NAN,
                reason: "start state must be finite",
            });
        }
        for (i, &x) in to.iter().enumerate() {
            let [lo, hi] = params.position_limits[i];
            if !(x.is_finite() && lo <= x && x <= hi) {
                return Err(TrajectoryError::PositionLimit {
                    t: 0.0,
                    joint: i + 1,
                    value: x,
                    min: lo,
                    max: hi,
                });
            }
        }
        let build = |t: f64| {
            let mut coeffs = [[0.0; 6]; 6];
            for i in 0..6 {
                coeffs[i] = quintic(from.q[i], from.qd[i], from.qdd[i], to[i], t);
            }
            JointMove {
                coeffs,
                target: *to,
                duration: t,
            }
        };
        match timing {
            MoveTiming::Duration(t) => {
                check_param("duration", t, t > 0.0, "must be > 0 s")?;
                let m = build(t);
                m.check_limits(params, 1.0)?;
                Ok(m)
            }
            MoveTiming::LimitFraction(f) => {
                check_param(
                    "limit_fraction",
                    f,
                    f > 0.0 && f <= 1.0,
                    "must be in (0, 1]",
                )?;
                // Rest to rest, a quintic peaks at 1.875·h/T in velocity and 5.7735·h/T² in
                // acceleration; from a moving start, lengthen until the samples fit.
                let mut t: f64 = 0.05;
                for i in 0..6 {
                    let h = (to[i] - from.q[i]).abs();
                    let v = f * params.velocity_limit[i];
                    let a = f * params.acceleration_limit[i];
                    t = t
                        .max(1.875 * h / v)
                        .max((5.773_502_691_896_258 * h / a).sqrt());
                }
                for _ in 0..200 {
                    let m = build(t);
                    match m.check_limits(params, f) {
                        Ok(()) => return Ok(m),
                        Err(e @ TrajectoryError::PositionLimit { .. }) => return Err(e),
                        Err(_) => t *= 1.05,
                    }
                }
                build(t).check_limits(params, f)?;
                Ok(build(t))
            }
        }
    }

    fn check_limits(&self, params: &JointParams, frac: f64) -> Result<(), TrajectoryError> {
        const N: usize = 400;
        for k in 0..=N {
            let t = self.duration * k as f64 / N as f64;
            let r = self.sample(t);
            for i in 0..6 {
                let [lo, hi] = params.position_limits[i];
                if r.q[i] < lo || r.q[i] > hi {
                    return Err(TrajectoryError::PositionLimit {
                        t,
                        joint: i + 1,
                        value: r.q[i],
                        min: lo,
                        max: hi,
                    });
                }
                let vl = frac * params.velocity_limit[i];
                if r.qd[i].abs() > vl * (1.0 + 1e-9) {
                    return Err(TrajectoryError::VelocityLimit {
                        t,
                        joint: i + 1,
                        value: r.qd[i].abs(),
                        limit: vl,
                    });
                }
                let al = frac * params.acceleration_limit[i];
                if r.qdd[i].abs() > al * (1.0 + 1e-9) {
                    return Err(TrajectoryError::AccelerationLimit {
                        t,
                        joint: i + 1,
                        value: r.qdd[i].abs(),
                        limit: al,
                    });
                }
            }
        }
        Ok(())
    }

    /// Duration of the move, s.
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// Where the move ends: the joint angles, rad.
    pub fn target(&self) -> &Joints {
        &self.target
    }

    /// The reference `t` seconds after the start (the target, at rest, after the end).
    pub fn sample(&self, t: f64) -> Reference {
        if t >= self.duration {
            return Reference::hold(self.target);
        }
        let t = t.max(0.0);
        let mut r = Reference::default();
        for i in 0..6 {
            let c = &self.coeffs[i];
            r.q[i] = c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))));
            r.qd[i] =
                c[1] + t * (2.0 * c[2] + t * (3.0 * c[3] + t * (4.0 * c[4] + t * 5.0 * c[5])));
            r.qdd[i] = 2.0 * c[2] + t * (6.0 * c[3] + t * (12.0 * c[4] + t * 20.0 * c[5]));
        }
        r.q_next = r.q;
        r
    }
}

/// Coefficients of the quintic with q(0) = q0, q̇(0) = v0, q̈(0) = a0, q(T) = q1, q̇(T) = q̈(T) = 0.
fn quintic(q0: f64, v0: f64, a0: f64, q1: f64, t: f64) -> [f64; 6] {
    let h = q1 - q0;
    let (t2, t3) = (t * t, t * t * t);
    [
        q0,
        v0,
        0.5 * a0,
        (20.0 * h - 12.0 * v0 * t - 3.0 * a0 * t2) / (2.0 * t3),
        (-30.0 * h + 16.0 * v0 * t + 3.0 * a0 * t2) / (2.0 * t3 * t),
        (12.0 * h - 6.0 * v0 * t - a0 * t2) / (2.0 * t3 * t2),
    ]
}

/// A base-frame coordinate axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// Base x.
    X,
    /// Base y.
    Y,
    /// Base z (up).
    Z,
}

impl Axis {
    fn unit(self) -> Vector3<f64> {
        match self {
            Axis::X => Vector3::x(),
            Axis::Y => Vector3::y(),
            Axis::Z => Vector3::z(),
        }
    }
}

/// A base-frame coordinate plane, spanned by (u, v) in this order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PathPlane {
    /// Horizontal, u = x, v = y.
    Xy,
    /// Vertical, u = x, v = z.
    Xz,
    /// Vertical, u = y, v = z: facing a UR whose tool works in front (−x) of its base.
    Yz,
}

impl PathPlane {
    fn axes(self) -> (Vector3<f64>, Vector3<f64>) {
        match self {
            PathPlane::Xy => (Vector3::x(), Vector3::y()),
            PathPlane::Xz => (Vector3::x(), Vector3::z()),
            PathPlane::Yz => (Vector3::y(), Vector3::z()),
        }
    }
}

/// The circle of Fig. 4.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CircleParams {
    /// Radius, m.
    pub radius: f64,
    /// Centre in the base frame, m; `None`: the circle passes through the tool position at the
    /// seed, with the centre `radius` back along the plane's u axis (so the path starts where
    /// the arm stands, moving along +v).
    pub centre: Option<[f64; 3]>,
    /// Plane of the circle.
    pub plane: PathPlane,
    /// Time of one revolution at cruise, s.
    pub period_s: f64,
    /// Number of revolutions (the path ends where it started).
    pub revolutions: u32,
    /// Duration of the smooth start and of the smooth stop, s.
    pub ramp_s: f64,
}

impl Default for CircleParams {
    fn default() -> Self {
        Self {
            radius: 0.10,
            centre: None,
            plane: PathPlane::Yz,
            period_s: 2.0,
            revolutions: 2,
            ramp_s: 1.0,
        }
    }
}

/// The sine of Fig. 4.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SineParams {
    /// Peak excursion along `excursion_axis`, m.
    pub amplitude: f64,
    /// Length of the sweep along `sweep_axis`, m (positive direction).
    pub sweep: f64,
    /// Axis of the sweep.
    pub sweep_axis: Axis,
    /// Axis of the sinusoidal excursion.
    pub excursion_axis: Axis,
    /// Time of one sine period at cruise, s.
    pub period_s: f64,
    /// Sine periods over the sweep.
    pub cycles: u32,
    /// Duration of the smooth start and of the smooth stop, s.
    pub ramp_s: f64,
}

impl Default for SineParams {
    fn default() -> Self {
        Self {
            amplitude: 0.15,
            sweep: 0.3,
            sweep_axis: Axis::Y,
            excursion_axis: Axis::Z,
            period_s: 3.0,
            cycles: 1,
            ramp_s: 1.0,
        }
    }
}

/// Phase timing: smoothstep ramp of the phase rate, cruise, symmetric ramp down.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Phase {
    omega: f64,
    ramp: f64,
    total: f64,
}

impl Phase {
    /// (φ, φ̇, φ̈) at time t.
    fn at(&self, t: f64) -> (f64, f64, f64) {
        let end = self.omega * (self.total - self.ramp);
        let ramp_in = |t: f64| {
            let x = t / self.ramp;
            let (x2, x3) = (x * x, x * x * x);
            let phi = self.omega * self.ramp * x2 * x2 * (2.5 - 3.0 * x + x2);
            let rate = self.omega * x3 * (10.0 - 15.0 * x + 6.0 * x2);
            let acc = self.omega * 30.0 * x2 * (1.0 - x) * (1.0 - x) / self.ramp;
            (phi, rate, acc)
        };
        if t <= 0.0 {
            (0.0, 0.0, 0.0)
        } else if t >= self.total {
            (end, 0.0, 0.0)
        } else if t < self.ramp {
            ramp_in(t)
        } else if t <= self.total - self.ramp {
            (
                self.omega * (0.5 * self.ramp + (t - self.ramp)),
                self.omega,
                0.0,
            )
        } else {
            let (p, r, a) = ramp_in(self.total - t);
            (end - p, r, -a)
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Shape {
    Circle {
        centre: Vector3<f64>,
        u: Vector3<f64>,
        v: Vector3<f64>,
        radius: f64,
    },
    Sine {
        start: Vector3<f64>,
        sweep: Vector3<f64>, // sweep vector per radian of phase
        excursion: Vector3<f64>,
    },
}

impl Shape {
    /// p(φ), p'(φ), p''(φ).
    fn at(&self, phi: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let (s, c) = phi.sin_cos();
        match *self {
            Shape::Circle {
                centre,
                u,
                v,
                radius,
            } => (
                centre + (u * c + v * s) * radius,
                (v * c - u * s) * radius,
                -(u * c + v * s) * radius,
            ),
            Shape::Sine {
                start,
                sweep,
                excursion,
            } => (
                start + sweep * phi + excursion * s,
                sweep + excursion * c,
                -excursion * s,
            ),
        }
    }
}

/// A Cartesian tool path with fixed orientation, checked and sampled through the closed-form IK.
#[derive(Debug, Clone)]
pub struct CartesianPath {
    arm: Arm,
    rotation: Matrix3<f64>,
    shape: Shape,
    phase: Phase,
    /// Joint angles every [`KNOT_STEP_S`] from t = 0: the IK seeds of later samples.
    knots: Vec<Joints>,
    end: Reference,
}

impl CartesianPath {
    /// A circle starting from the arm standing at `seed` (its tool orientation is kept).
    pub fn circle(
        arm: &Arm,
        params: &JointParams,
        seed: &Joints,
        p: &CircleParams,
    ) -> Result<Self, TrajectoryError> {
        check_param("radius", p.radius, p.radius > 0.0, "must be > 0 m")?;
        let (u, v) = p.plane.axes();
        let start = arm.fk(seed);
        let centre = match p.centre {
            Some(c) => {
                for x in c {
                    check_param("centre", x, true, "must be finite")?;
                }
                Vector3::from(c)
            }
            None => start.translation - u * p.radius,
        };
        let shape = Shape::Circle {
            centre,
            u,
            v,
            radius: p.radius,
        };
        let phase = Self::phase(p.period_s, p.revolutions, p.ramp_s)?;
        Self::build(arm, params, seed, start.rotation, shape, phase)
    }

    /// A sine starting at the tool position of the arm standing at `seed`.
    pub fn sine(
        arm: &Arm,
        params: &JointParams,
        seed: &Joints,
        p: &SineParams,
    ) -> Result<Self, TrajectoryError> {
        check_param(
            "amplitude",
            p.amplitude,
            p.amplitude >= 0.0,
            "must be >= 0 m",
        )?;
        check_param("sweep", p.sweep, true, "must be finite")?;
        if p.sweep_axis == p.excursion_axis {
            return Err(TrajectoryError::InvalidParameter {
                name: "excursion_axis",
                value: f64::NAN,
                reason: "must differ from sweep_axis",
            });
        }
        let phase = Self::phase(p.period_s, p.cycles, p.ramp_s)?;
        let start = arm.fk(seed);
        let total_phase = TAU * p.cycles as f64;
        let shape = Shape::Sine {
            start: start.translation,
            sweep: p.sweep_axis.unit() * (p.sweep / total_phase),
            excursion: p.excursion_axis.unit() * p.amplitude,
        };
        Self::build(arm, params, seed, start.rotation, shape, phase)
    }

    fn phase(period: f64, n: u32, ramp: f64) -> Result<Phase, TrajectoryError> {
        check_param("period_s", period, period > 0.0, "must be > 0 s")?;
        check_param("ramp_s", ramp, ramp > 0.0, "must be > 0 s")?;
        check_param("count", n as f64, n >= 1, "at least one period is needed")?;
        let cruise = period * n as f64 - ramp;
        check_param(
            "ramp_s",
            ramp,
            cruise >= 0.0,
            "the ramp must not be longer than count × period",
        )?;
        Ok(Phase {
            omega: TAU / period,
            ramp,
            total: period * n as f64 + ramp,
        })
    }

    fn build(
        arm: &Arm,
        params: &JointParams,
        seed: &Joints,
        rotation: Matrix3<f64>,
        shape: Shape,
        phase: Phase,
    ) -> Result<Self, TrajectoryError> {
        if !arm.is_ur_structure() {
            return Err(TrajectoryError::Unreachable {
                t: 0.0,
                reason: IkError::NotUrGeometry,
            });
        }
        let mut path = CartesianPath {
            arm: arm.clone(),
            rotation,
            shape,
            phase,
            knots: Vec::new(),
            end: Reference::default(),
        };
        let n = (phase.total / KNOT_STEP_S).ceil() as usize;
        path.knots.reserve(n + 1);
        let mut prev = *seed;
        for k in 0..=n {
            let t = (k as f64 * KNOT_STEP_S).min(phase.total);
            let r = path.solve(t, &prev)?;
            check_knot(arm, params, t, k, &prev, &r)?;
            path.knots.push(r.q);
            prev = r.q;
        }
        path.end = Reference::hold(prev);
        Ok(path)
    }

    /// Desired tool position, velocity and acceleration at time t (base frame).
    pub fn cartesian(&self, t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let (phi, rate, acc) = self.phase.at(t);
        let (p, dp, ddp) = self.shape.at(phi);
        (p, dp * rate, ddp * rate * rate + dp * acc)
    }

    /// Desired tool pose at time t.
    pub fn pose(&self, t: f64) -> Pose {
        Pose {
            rotation: self.rotation,
            translation: self.cartesian(t).0,
        }
    }

    /// IK and differential kinematics at t with a given seed.
    fn solve(&self, t: f64, seed: &Joints) -> Result<Reference, TrajectoryError> {
        let (p, v, a) = self.cartesian(t);
        let target = Pose {
            rotation: self.rotation,
            translation: p,
        };
        let sols = ik::solve_all_unchecked(&self.arm, &target, seed)
            .map_err(|reason| TrajectoryError::Unreachable { t, reason })?;
        let q = sols.best().q;
        let jac = self.arm.jacobian(&q);
        let lu = jac.lu();
        let xd = Vector6::new(v.x, v.y, v.z, 0.0, 0.0, 0.0);
        let singular = || TrajectoryError::Singular {
            t,
            condition: f64::INFINITY,
            limit: MAX_CONDITION,
        };
        let qd = lu.solve(&xd).ok_or_else(singular)?;
        // J̇·q̇ = d/dh J(q + h·q̇)·q̇ at h = 0, by a central difference.
        let h = 1e-6;
        let qdv: Joints = qd.into();
        let shift = |s: f64| -> Joints { std::array::from_fn(|i| q[i] + s * qdv[i]) };
        let jdot_qd =
            (self.arm.jacobian(&shift(h)) - self.arm.jacobian(&shift(-h))) * qd / (2.0 * h);
        let xdd = Vector6::new(a.x, a.y, a.z, 0.0, 0.0, 0.0);
        let qdd = lu.solve(&(xdd - jdot_qd)).ok_or_else(singular)?;
        Ok(Reference {
            q,
            qd: qdv,
            qdd: qdd.into(),
            q_next: q,
        })
    }

    /// Duration until the path is at rest at its end, s.
    pub fn duration(&self) -> f64 {
        self.phase.total
    }

    /// Joint reference at time t from the start (start pose before 0, end pose after the end).
    pub fn sample(&self, t: f64) -> Reference {
        if t >= self.phase.total {
            return self.end;
        }
        let k = ((t / KNOT_STEP_S).floor().max(0.0) as usize).min(self.knots.len() - 1);
        // The path was solved at every knot when it was built, so this cannot fail; the knot
        // itself (at rest if t < 0) is the fallback all the same.
        self.solve(t.max(0.0), &self.knots[k])
            .unwrap_or_else(|_| Reference::hold(self.knots[k]))
    }

    /// Joint angles at the start of the path.
    pub fn start_joints(&self) -> Joints {
        self.knots[0]
    }
}

/// The checks every knot of a Cartesian path passes: no IK jump from the previous knot (after the
/// first), position, velocity and acceleration limits, and the condition-number bound.
fn check_knot(
    arm: &Arm,
    params: &JointParams,
    t: f64,
    k: usize,
    prev: &Joints,
    r: &Reference,
) -> Result<(), TrajectoryError> {
    for i in 0..6 {
        // The seed only picks the branch of the first knot (the path may start away
        // from it, to be reached by a joint move); later knots must follow on.
        let jump = (r.q[i] - prev[i]).abs();
        let allowed = (3.0 * params.velocity_limit[i] * KNOT_STEP_S).max(0.05);
        if k > 0 && jump > allowed {
            return Err(TrajectoryError::BranchJump {
                t,
                joint: i + 1,
                jump,
            });
        }
        let [lo, hi] = params.position_limits[i];
        if r.q[i] < lo || r.q[i] > hi {
            return Err(TrajectoryError::PositionLimit {
                t,
                joint: i + 1,
                value: r.q[i],
                min: lo,
                max: hi,
            });
        }
        if r.qd[i].abs() > params.velocity_limit[i] {
            return Err(TrajectoryError::VelocityLimit {
                t,
                joint: i + 1,
                value: r.qd[i].abs(),
                limit: params.velocity_limit[i],
            });
        }
        if r.qdd[i].abs() > params.acceleration_limit[i] {
            return Err(TrajectoryError::AccelerationLimit {
                t,
                joint: i + 1,
                value: r.qdd[i].abs(),
                limit: params.acceleration_limit[i],
            });
        }
    }
    let cond = arm.condition_number(&r.q);
    if cond.is_nan() || cond > MAX_CONDITION {
        return Err(TrajectoryError::Singular {
            t,
            condition: cond,
            limit: MAX_CONDITION,
        });
    }
    Ok(())
}

/// Joint velocity and acceleration for a TCP twist `xd` = [v; ω] and its rate `xdd` at `q`:
/// q̇ = J⁻¹·xd, q̈ = J⁻¹·(xdd − J̇·q̇) with J̇·q̇ by a central difference along q̇.
fn differential(
    arm: &Arm,
    t: f64,
    q: Joints,
    xd: &Vector6<f64>,
    xdd: &Vector6<f64>,
) -> Result<Reference, TrajectoryError> {
    let lu = arm.jacobian(&q).lu();
    let singular = || TrajectoryError::Singular {
        t,
        condition: f64::INFINITY,
        limit: MAX_CONDITION,
    };
    let qd = lu.solve(xd).ok_or_else(singular)?;
    let h = 1e-6;
    let qdv: Joints = qd.into();
    let shift = |s: f64| -> Joints { std::array::from_fn(|i| q[i] + s * qdv[i]) };
    let jdot_qd = (arm.jacobian(&shift(h)) - arm.jacobian(&shift(-h))) * qd / (2.0 * h);
    let qdd = lu.solve(&(xdd - jdot_qd)).ok_or_else(singular)?;
    Ok(Reference {
        q,
        qd: qdv,
        qdd: qdd.into(),
        q_next: q,
    })
}

/// A straight-line TCP move from the arm at rest to a target pose.
///
/// The position runs along the segment and the orientation by slerp (a rotation about one fixed
/// axis, R(s) = R0·exp(s·φ)), both on one quintic time scaling s(τ) = 10x³ − 15x⁴ + 6x⁵, x = τ/T,
/// so the move starts and ends at rest with zero acceleration and the path is the same at any
/// speed. T is the shortest for which the peak speeds (1.875·L/T, 1.875·θ/T) stay within the
/// given maxima and every knot passes the joint limits (lengthened by 10 % steps until it does).
/// Joint references come from the closed-form IK at every [`KNOT_STEP_S`], seeded by the
/// previous knot, as for [`CartesianPath`].
#[derive(Debug, Clone)]
pub struct LinearMove {
    arm: Arm,
    p0: Vector3<f64>,
    delta: Vector3<f64>,
    r0: Matrix3<f64>,
    /// Rotation from start to target in the start's tool frame (axis·angle).
    phi: Vector3<f64>,
    duration: f64,
    knots: Vec<Joints>,
    end: Reference,
}

impl LinearMove {
    /// Plans the move from `from` (at rest; its q picks the IK branch) to `target`, with peak
    /// TCP speed `max_speed` (m/s) and peak angular speed `max_angular_speed` (rad/s).
    pub fn plan(
        arm: &Arm,
        params: &JointParams,
        from: &Reference,
        target: &Pose,
        max_speed: f64,
        max_angular_speed: f64,
    ) -> Result<Self, TrajectoryError> {
        check_param("max_speed", max_speed, max_speed > 0.0, "must be > 0 m/s")?;
        check_param(
            "max_angular_speed",
            max_angular_speed,
            max_angular_speed > 0.0,
            "must be > 0 rad/s",
        )?;
        if !from.is_finite() {
            return Err(TrajectoryError::InvalidParameter {
                name: "from",
                value: f64::NAN,
                reason: "start state must be finite",
            });
        }
        if let Some(v) = from.qd.iter().find(|v| v.abs() > 1e-9) {
            return Err(TrajectoryError::InvalidParameter {
                name: "from.qd",
                value: *v,
                reason: "a linear move starts from rest",
            });
        }
        for x in target.translation.iter().chain(target.rotation.iter()) {
            check_param("target", *x, true, "must be finite")?;
        }
        if !arm.is_ur_structure() {
            return Err(TrajectoryError::Unreachable {
                t: 0.0,
                reason: IkError::NotUrGeometry,
            });
        }
        let start = arm.fk(&from.q);
        let delta = target.translation - start.translation;
        let phi =
            crate::model::pose::matrix_to_rotvec(&(start.rotation.transpose() * target.rotation));
        let (len, angle) = (delta.norm(), phi.norm());
        let mut duration = (1.875 * len / max_speed)
            .max(1.875 * angle / max_angular_speed)
            .max(KNOT_STEP_S);
        let mut mv = LinearMove {
            arm: arm.clone(),
            p0: start.translation,
            delta,
            r0: start.rotation,
            phi,
            duration,
            knots: Vec::new(),
            end: Reference::hold(from.q),
        };
        // The target itself first: an unreachable target is reported as such, not as the first
        // knot on the way that fails.
        ik::solve_all_unchecked(arm, target, &from.q).map_err(|reason| {
            TrajectoryError::Unreachable {
                t: duration,
                reason,
            }
        })?;
        for _ in 0..60 {
            mv.duration = duration;
            match mv.build(params, &from.q) {
                Ok(()) => return Ok(mv),
                Err(TrajectoryError::VelocityLimit { .. })
                | Err(TrajectoryError::AccelerationLimit { .. }) => duration *= 1.1,
                Err(e) => return Err(e),
            }
        }
        mv.duration = duration;
        mv.build(params, &from.q)?;
        Ok(mv)
    }

    fn build(&mut self, params: &JointParams, seed: &Joints) -> Result<(), TrajectoryError> {
        let n = (self.duration / KNOT_STEP_S).ceil() as usize;
        self.knots.clear();
        self.knots.reserve(n + 1);
        let mut prev = *seed;
        for k in 0..=n {
            let t = (k as f64 * KNOT_STEP_S).min(self.duration);
            let r = self.solve(t, &prev)?;
            check_knot(&self.arm, params, t, k, &prev, &r)?;
            self.knots.push(r.q);
            prev = r.q;
        }
        self.end = Reference::hold(prev);
        Ok(())
    }

    /// Path parameter s, ṡ, s̈ at time t.
    fn timing(&self, t: f64) -> (f64, f64, f64) {
        let big_t = self.duration;
        let x = (t / big_t).clamp(0.0, 1.0);
        let (x2, x3) = (x * x, x * x * x);
        (
            x3 * (10.0 - 15.0 * x + 6.0 * x2),
            30.0 * x2 * (1.0 - x) * (1.0 - x) / big_t,
            60.0 * x * (1.0 - 3.0 * x + 2.0 * x2) / (big_t * big_t),
        )
    }

    /// Desired TCP pose at time t.
    pub fn pose(&self, t: f64) -> Pose {
        let (s, _, _) = self.timing(t);
        Pose {
            rotation: self.r0 * crate::model::pose::rotvec_to_matrix(&(self.phi * s)),
            translation: self.p0 + self.delta * s,
        }
    }

    fn solve(&self, t: f64, seed: &Joints) -> Result<Reference, TrajectoryError> {
        let (_, sd, sdd) = self.timing(t);
        let target = self.pose(t);
        let sols = ik::solve_all_unchecked(&self.arm, &target, seed)
            .map_err(|reason| TrajectoryError::Unreachable { t, reason })?;
        // ω = R(s)·φ·ṡ = R0·φ·ṡ: φ is the axis of R0ᵀR(s), which exp(s·φ) leaves unchanged.
        let w = self.r0 * self.phi;
        let xd = Vector6::new(
            self.delta.x * sd,
            self.delta.y * sd,
            self.delta.z * sd,
            w.x * sd,
            w.y * sd,
            w.z * sd,
        );
        let xdd = Vector6::new(
            self.delta.x * sdd,
            self.delta.y * sdd,
            self.delta.z * sdd,
            w.x * sdd,
            w.y * sdd,
            w.z * sdd,
        );
        differential(&self.arm, t, sols.best().q, &xd, &xdd)
    }

    /// Duration until at rest at the target, s.
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// Joint reference at time t (the start before 0, the target at rest after the end).
    pub fn sample(&self, t: f64) -> Reference {
        if t >= self.duration {
            return self.end;
        }
        let k = ((t / KNOT_STEP_S).floor().max(0.0) as usize).min(self.knots.len() - 1);
        // Every knot was solved when the move was planned, so this cannot fail; the knot itself
        // is the fallback all the same.
        self.solve(t.max(0.0), &self.knots[k])
            .unwrap_or_else(|_| Reference::hold(self.knots[k]))
    }
}

/// A reference generator.
#[derive(Debug, Clone)]
pub enum Trajectory {
    /// Stand still.
    Hold(Joints),
    /// Joint-space quintic.
    Move(Box<JointMove>),
    /// Circle or sine in Cartesian space.
    Path(Box<CartesianPath>),
    /// Straight TCP line to a pose.
    Linear(Box<LinearMove>),
}

impl Trajectory {
    /// The default circle from the arm at `seed`.
    pub fn circle(
        arm: &Arm,
        params: &JointParams,
        seed: &Joints,
        p: &CircleParams,
    ) -> Result<Self, TrajectoryError> {
        CartesianPath::circle(arm, params, seed, p).map(|c| Trajectory::Path(Box::new(c)))
    }

    /// The default sine from the arm at `seed`.
    pub fn sine(
        arm: &Arm,
        params: &JointParams,
        seed: &Joints,
        p: &SineParams,
    ) -> Result<Self, TrajectoryError> {
        CartesianPath::sine(arm, params, seed, p).map(|c| Trajectory::Path(Box::new(c)))
    }

    /// A joint move from the reference state `from` (bumpless) to rest at `to`.
    pub fn joint_move(
        from: &Reference,
        to: &Joints,
        params: &JointParams,
        timing: MoveTiming,
    ) -> Result<Self, TrajectoryError> {
        JointMove::plan(from, to, params, timing).map(|m| Trajectory::Move(Box::new(m)))
    }

    /// A straight TCP line from the arm at rest in `from` to `target` (position along the
    /// segment, orientation by slerp, quintic timing within `max_speed` m/s and
    /// `max_angular_speed` rad/s); see [`LinearMove`].
    pub fn linear_move(
        arm: &Arm,
        params: &JointParams,
        from: &Reference,
        target: &Pose,
        max_speed: f64,
        max_angular_speed: f64,
    ) -> Result<Self, TrajectoryError> {
        LinearMove::plan(arm, params, from, target, max_speed, max_angular_speed)
            .map(|l| Trajectory::Linear(Box::new(l)))
    }

    /// Reference `t` seconds after the trajectory's start (q_next = q).
    pub fn sample(&self, t: f64) -> Reference {
        match self {
            Trajectory::Hold(q) => Reference::hold(*q),
            Trajectory::Move(m) => m.sample(t),
            Trajectory::Path(p) => p.sample(t),
            Trajectory::Linear(l) => l.sample(t),
        }
    }

    /// Reference at `t` with `q_next` = q_d(t + period), for controllers that stream ahead.
    pub fn reference(&self, t: f64, period: f64) -> Reference {
        let mut r = self.sample(t);
        r.q_next = self.sample(t + period).q;
        r
    }

    /// Time at which the trajectory comes to rest for good, s (0 for a hold).
    pub fn duration(&self) -> f64 {
        match self {
            Trajectory::Hold(_) => 0.0,
            Trajectory::Move(m) => m.duration(),
            Trajectory::Path(p) => p.duration(),
            Trajectory::Linear(l) => l.duration(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn setup() -> (Arm, JointParams) {
        let cfg = Config::preset("ur5").unwrap();
        (Arm::from_config(&cfg), JointParams::from_config(&cfg))
    }

    /// q, q̇ continuous; q̇ and q̈ agree with central differences of q and q̇.
    fn check_consistent(tr: &Trajectory, t_end: f64) {
        let h = 1e-5;
        let mut t = 0.0;
        let mut prev = tr.sample(t);
        let step = 1e-3;
        while t < t_end + 0.2 {
            t += step;
            let r = tr.sample(t);
            for i in 0..6 {
                // Continuity: the step in q is what the velocity allows, in q̇ what q̈ allows.
                assert!(
                    (r.q[i] - prev.q[i]).abs() <= 4.0 * step + 1e-9,
                    "q jump t={t} j={i}"
                );
                assert!(
                    (r.qd[i] - prev.qd[i]).abs() <= 25.0 * step + 1e-9,
                    "qd jump t={t} j={i}"
                );
            }
            let (rp, rm) = (tr.sample(t + h), tr.sample(t - h));
            for i in 0..6 {
                let fd_v = (rp.q[i] - rm.q[i]) / (2.0 * h);
                let fd_a = (rp.qd[i] - rm.qd[i]) / (2.0 * h);
                assert!(
                    (fd_v - r.qd[i]).abs() < 1e-5,
                    "qd t={t} j={i}: {fd_v} vs {}",
                    r.qd[i]
                );
                assert!(
                    (fd_a - r.qdd[i]).abs() < 1e-3,
                    "qdd t={t} j={i}: {fd_a} vs {}",
                    r.qdd[i]
                );
            }
            prev = r;
        }
    }

    #[test]
    fn hold_is_constant() {
        let t = Trajectory::Hold(COMFORTABLE_POSE);
        assert_eq!(t.sample(3.0), Reference::hold(COMFORTABLE_POSE));
        assert_eq!(t.duration(), 0.0);
    }

    #[test]
    fn joint_move_rest_to_rest_respects_limits_and_is_smooth() {
        let (_, p) = setup();
        let from = Reference::hold(COMFORTABLE_POSE);
        let to = [0.5, -1.5, 1.5, -1.0, -1.2, 0.4];
        let m = JointMove::plan(&from, &to, &p, MoveTiming::LimitFraction(0.5)).unwrap();
        // Joint 1 moves 0.5 rad: the velocity-limited time is 1.875·0.5/(0.5·π) ≈ 0.597 s.
        assert!(
            m.duration() > 0.59 && m.duration() < 0.7,
            "{}",
            m.duration()
        );
        let tr = Trajectory::Move(Box::new(m.clone()));
        check_consistent(&tr, m.duration());
        assert_eq!(tr.sample(0.0).q, COMFORTABLE_POSE);
        assert_eq!(tr.sample(0.0).qd, [0.0; 6]);
        assert_eq!(tr.sample(m.duration() + 1.0), Reference::hold(to));
        let end = tr.sample(m.duration() - 1e-9);
        for i in 0..6 {
            assert!((end.q[i] - to[i]).abs() < 1e-9);
            assert!(end.qd[i].abs() < 1e-6);
        }
    }

    #[test]
    fn joint_move_from_motion_is_bumpless() {
        let (_, p) = setup();
        let mut from = Reference::hold(COMFORTABLE_POSE);
        from.qd = [0.3, -0.2, 0.1, 0.0, 0.5, -0.4];
        from.qdd = [1.0, 0.0, -2.0, 0.5, 0.0, 0.0];
        let to = [0.2, -1.7, 1.7, -1.4, -1.3, 0.2];
        let m = JointMove::plan(&from, &to, &p, MoveTiming::LimitFraction(1.0)).unwrap();
        let r = m.sample(0.0);
        for i in 0..6 {
            assert!((r.q[i] - from.q[i]).abs() < 1e-12);
            assert!((r.qd[i] - from.qd[i]).abs() < 1e-12);
            assert!((r.qdd[i] - from.qdd[i]).abs() < 1e-12);
        }
        check_consistent(&Trajectory::Move(Box::new(m.clone())), m.duration());
    }

    #[test]
    fn joint_move_too_fast_is_refused() {
        let (_, p) = setup();
        let from = Reference::hold(COMFORTABLE_POSE);
        let mut to = COMFORTABLE_POSE;
        to[0] += 2.0;
        let e = JointMove::plan(&from, &to, &p, MoveTiming::Duration(0.5)).unwrap_err();
        assert!(
            matches!(
                e,
                TrajectoryError::VelocityLimit { joint: 1, .. }
                    | TrajectoryError::AccelerationLimit { joint: 1, .. }
            ),
            "{e}"
        );
        let mut to = COMFORTABLE_POSE;
        to[2] = 7.0;
        assert!(matches!(
            JointMove::plan(&from, &to, &p, MoveTiming::LimitFraction(0.5)),
            Err(TrajectoryError::PositionLimit { joint: 3, .. })
        ));
    }

    fn check_path_fk(arm: &Arm, tr: &Trajectory) {
        let Trajectory::Path(path) = tr else { panic!() };
        let mut t = 0.0;
        while t <= path.duration() + 0.3 {
            let r = tr.sample(t);
            let want = path.pose(t);
            let got = arm.fk(&r.q);
            let (dp, dr) = got.error_to(&want);
            assert!(dp < 1e-9, "t={t}: position error {dp}");
            assert!(dr < 1e-9, "t={t}: orientation error {dr}");
            t += 0.0137;
        }
    }

    #[test]
    fn circle_fk_matches_path_and_is_smooth() {
        let (arm, p) = setup();
        let tr = Trajectory::circle(&arm, &p, &COMFORTABLE_POSE, &CircleParams::default()).unwrap();
        assert!((tr.duration() - 5.0).abs() < 1e-12);
        check_path_fk(&arm, &tr);
        check_consistent(&tr, tr.duration());
        // Starts at the seed, at rest; ends at rest where it started (whole revolutions).
        let r0 = tr.sample(0.0);
        for i in 0..6 {
            assert!((r0.q[i] - COMFORTABLE_POSE[i]).abs() < 1e-9);
            assert_eq!(r0.qd[i], 0.0);
        }
        let end = tr.sample(10.0);
        assert_eq!(end.qd, [0.0; 6]);
        let Trajectory::Path(path) = &tr else {
            panic!()
        };
        let (p_end, v_end, _) = path.cartesian(tr.duration());
        assert!((p_end - arm.fk(&COMFORTABLE_POSE).translation).norm() < 1e-12);
        assert_eq!(v_end.norm(), 0.0);
        // Cruise speed is 2π·r/period.
        let (_, v, _) = path.cartesian(2.5);
        assert!((v.norm() - TAU * 0.1 / 2.0).abs() < 1e-12);
        // The centre is 0.1 m back along y from the start; the circle lies in x = const.
        let (pm, _, _) = path.cartesian(1.7);
        assert!((pm.x - p_end.x).abs() < 1e-12);
    }

    #[test]
    fn sine_fk_matches_path_and_is_smooth() {
        let (arm, p) = setup();
        let tr = Trajectory::sine(&arm, &p, &COMFORTABLE_POSE, &SineParams::default()).unwrap();
        assert!((tr.duration() - 4.0).abs() < 1e-12);
        check_path_fk(&arm, &tr);
        check_consistent(&tr, tr.duration());
        let Trajectory::Path(path) = &tr else {
            panic!()
        };
        let p0 = arm.fk(&COMFORTABLE_POSE).translation;
        let (pe, _, _) = path.cartesian(tr.duration());
        assert!((pe - p0 - Vector3::new(0.0, 0.3, 0.0)).norm() < 1e-12);
        // The peak excursion is the amplitude.
        let mut zmax: f64 = 0.0;
        for k in 0..4000 {
            zmax = zmax.max((path.cartesian(k as f64 * 1e-3).0.z - p0.z).abs());
        }
        assert!((zmax - 0.15).abs() < 1e-4, "{zmax}");
    }

    #[test]
    fn too_fast_path_names_time_and_joint() {
        let (arm, p) = setup();
        let c = CircleParams {
            period_s: 0.3,
            ramp_s: 0.3,
            ..Default::default()
        };
        let e = Trajectory::circle(&arm, &p, &COMFORTABLE_POSE, &c).unwrap_err();
        assert!(
            matches!(
                e,
                TrajectoryError::VelocityLimit { .. } | TrajectoryError::AccelerationLimit { .. }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("t = "), "{e}");
    }

    #[test]
    fn unreachable_path_names_time_and_reason() {
        let (arm, p) = setup();
        let p0 = arm.fk(&COMFORTABLE_POSE).translation;
        // A 0.3 m circle in the x–z plane reaching 0.6 m further out than the start: the arm
        // stretches towards its elbow singularity and then out of reach. Whichever check fires
        // first near the stretch (the joint accelerations blow up there even at 6 cm/s), the
        // error names the time.
        let c = CircleParams {
            radius: 0.3,
            centre: Some([p0.x - 0.3, p0.y, p0.z]),
            plane: PathPlane::Xz,
            period_s: 30.0,
            revolutions: 1,
            ..Default::default()
        };
        let e = Trajectory::circle(&arm, &p, &COMFORTABLE_POSE, &c).unwrap_err();
        match &e {
            TrajectoryError::Unreachable { t, .. }
            | TrajectoryError::Singular { t, .. }
            | TrajectoryError::VelocityLimit { t, .. }
            | TrajectoryError::AccelerationLimit { t, .. } => {
                assert!(*t > 1.0 && *t < 31.0, "{e}")
            }
            other => panic!("{other}"),
        }
        assert!(e.to_string().contains("t = "), "{e}");
        // A circle whose start is out of reach fails at t = 0 with the IK's reason.
        let c = CircleParams {
            centre: Some([-2.0, 0.0, 0.5]),
            ..Default::default()
        };
        let e = Trajectory::circle(&arm, &p, &COMFORTABLE_POSE, &c).unwrap_err();
        assert!(
            matches!(
                e,
                TrajectoryError::Unreachable {
                    t: 0.0,
                    reason: IkError::OutOfReach { .. }
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn explicit_centre_starts_off_seed() {
        let (arm, p) = setup();
        let p0 = arm.fk(&COMFORTABLE_POSE).translation;
        let c = CircleParams {
            centre: Some([p0.x, p0.y, p0.z]),
            ..Default::default()
        };
        let tr = Trajectory::circle(&arm, &p, &COMFORTABLE_POSE, &c).unwrap();
        let Trajectory::Path(path) = &tr else {
            panic!()
        };
        // Starts 0.1 m along +y from the centre; reach it with a joint move first.
        let start = arm.fk(&path.start_joints()).translation;
        assert!((start - p0 - Vector3::new(0.1, 0.0, 0.0).yxz()).norm() < 1e-9);
        check_path_fk(&arm, &tr);
    }

    #[test]
    fn reference_looks_one_period_ahead() {
        let (_, p) = setup();
        let m = Trajectory::joint_move(
            &Reference::hold(COMFORTABLE_POSE),
            &[0.5, -1.5, 1.5, -1.0, -1.2, 0.4],
            &p,
            MoveTiming::Duration(2.0),
        )
        .unwrap();
        let r = m.reference(0.7, 0.002);
        assert_eq!(r.q_next, m.sample(0.702).q);
        assert_ne!(r.q_next, r.q);
    }

    #[test]
    fn bad_parameters_are_refused() {
        let (arm, p) = setup();
        let c = CircleParams {
            radius: -0.1,
            ..Default::default()
        };
        assert!(matches!(
            Trajectory::circle(&arm, &p, &COMFORTABLE_POSE, &c),
            Err(TrajectoryError::InvalidParameter { name: "radius", .. })
        ));
        let s = SineParams {
            period_s: 0.5,
            ramp_s: 1.0,
            ..Default::default()
        };
        assert!(matches!(
            Trajectory::sine(&arm, &p, &COMFORTABLE_POSE, &s),
            Err(TrajectoryError::InvalidParameter { name: "ramp_s", .. })
        ));
    }
    #[test]
    fn linear_move_is_straight_slerped_and_within_limits() {
        let (arm, p) = setup();
        let from = Reference::hold(COMFORTABLE_POSE);
        let start = arm.fk(&COMFORTABLE_POSE);
        let turn = crate::model::pose::rotvec_to_matrix(&Vector3::new(0.0, 0.3, 0.2));
        let target = Pose {
            rotation: start.rotation * turn,
            translation: start.translation + Vector3::new(0.05, 0.15, -0.1),
        };
        let tr = Trajectory::linear_move(&arm, &p, &from, &target, 0.1, 0.5).unwrap();
        let Trajectory::Linear(lm) = &tr else {
            panic!()
        };
        // Peak speed 1.875·L/T: L = 0.187 m at 0.1 m/s gives T = 3.5 s unless the joints need more.
        let len = 0.05f64.hypot(0.15).hypot(0.1);
        assert!(
            tr.duration() >= 1.875 * len / 0.1 - 1e-12,
            "{}",
            tr.duration()
        );
        check_consistent(&tr, tr.duration());
        let axis = Vector3::new(0.05, 0.15, -0.1) / len;
        let mut t = 0.0;
        while t <= tr.duration() + 0.2 {
            let r = tr.sample(t);
            let got = arm.fk(&r.q);
            // On the segment: the offset from the start is parallel to the line.
            let d = got.translation - start.translation;
            assert!(
                (d - axis * d.dot(&axis)).norm() < 1e-9,
                "t={t}: off the line"
            );
            let (dp, dr) = got.error_to(&lm.pose(t));
            assert!(dp < 1e-9 && dr < 1e-9, "t={t}: {dp} m {dr} rad");
            // Orientation turns about one fixed axis (slerp): R0ᵀR(t) ∝ exp(s·φ).
            let rel: Vector3<f64> =
                crate::model::pose::matrix_to_rotvec(&(start.rotation.transpose() * got.rotation));
            let phi: Vector3<f64> = Vector3::new(0.0, 0.3, 0.2);
            assert!(
                (rel - phi * (rel.norm() / phi.norm())).norm() < 1e-9,
                "t={t}"
            );
            t += 0.0173;
        }
        let (dp, dr) = arm.fk(&tr.sample(tr.duration() + 1.0).q).error_to(&target);
        assert!(dp < 1e-9 && dr < 1e-9);
        assert_eq!(tr.sample(tr.duration() + 1.0).qd, [0.0; 6]);
    }

    #[test]
    fn linear_move_refuses_unreachable_and_moving_starts() {
        let (arm, p) = setup();
        let from = Reference::hold(COMFORTABLE_POSE);
        let start = arm.fk(&COMFORTABLE_POSE);
        let far = Pose {
            rotation: start.rotation,
            translation: Vector3::new(-2.0, 0.0, 0.3),
        };
        let e = Trajectory::linear_move(&arm, &p, &from, &far, 0.1, 0.5).unwrap_err();
        assert!(
            matches!(
                e,
                TrajectoryError::Unreachable {
                    reason: IkError::OutOfReach { .. },
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("out of reach"), "{e}");
        // A target through the base axis passes the shoulder singularity on the way.
        let through = Pose {
            rotation: start.rotation,
            translation: Vector3::new(
                -start.translation.x,
                start.translation.y,
                start.translation.z,
            ),
        };
        let e = Trajectory::linear_move(&arm, &p, &from, &through, 0.1, 0.5).unwrap_err();
        assert!(
            matches!(
                e,
                TrajectoryError::Unreachable { .. }
                    | TrajectoryError::Singular { .. }
                    | TrajectoryError::BranchJump { .. }
            ),
            "{e}"
        );
        let mut moving = from;
        moving.qd[2] = 0.1;
        assert!(matches!(
            Trajectory::linear_move(&arm, &p, &moving, &start, 0.1, 0.5),
            Err(TrajectoryError::InvalidParameter {
                name: "from.qd",
                ..
            })
        ));
        assert!(matches!(
            Trajectory::linear_move(&arm, &p, &from, &start, 0.0, 0.5),
            Err(TrajectoryError::InvalidParameter {
                name: "max_speed",
                ..
            })
        ));
    }
}
