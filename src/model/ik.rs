//! Inverse kinematics: the closed-form solution of UR-structure arms (all up to eight branches)
//! and damped least squares for refinement and non-nominal geometry.
//!
//! ## Closed form (derived for standard DH with α = [π/2, 0, 0, π/2, −π/2, 0])
//! With z1 = [sin q1, −cos q1, 0] the common axis of joints 2–4 and p5 = p6 − d6·z6 the origin of
//! frame 5:
//! - z1·p5 = d4 gives q1 = φ + asin(d4/R) or φ + π − asin(d4/R), φ = atan2(p5y, p5x),
//!   R = |p5xy| (two shoulder branches; R < |d4| is unreachable, R = |d4| the shoulder singularity);
//! - z1·p6 = d4 + d6·cos q5 gives q5 = ±acos(·) (two wrist branches);
//! - z1 seen in frame 6 is [cos q6·sin q5, −sin q6·sin q5, cos q5], which gives q6 unless
//!   sin q5 = 0 (the wrist singularity: q6 is free and the seed's is kept);
//! - x4 in frame 1 is [cos q234, sin q234, 0], which gives q2 + q3 + q4;
//! - the planar 2R chain q2, q3 reaches the origin of frame 3 (two elbow branches; cos q3 = ±1 is
//!   the elbow singularity).
//!
//! ## Branch labels
//! Defined geometrically, so that a configuration can be classified without knowing how it was
//! found ([`classify`]): *shoulder* `right` when the wrist centre p5 lies ahead of the shoulder
//! along x1 (x1·p5 ≥ 0), else `left`; *elbow* `up` when the elbow lies above the line from the
//! shoulder to the wrist in the arm's plane, else `down`; *wrist* `noflip` when sin q5 ≥ 0, else
//! `flip`.

use super::kinematics::{Arm, Joints};
use super::pose::Pose;
use super::trig::{atan2_n, round_fast, sin_cos};
use nalgebra::{Matrix6, Vector6};
use serde::Serialize;
use std::f64::consts::{PI, TAU};

/// Shoulder branch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Shoulder {
    /// Wrist centre behind the shoulder along x1.
    Left,
    /// Wrist centre ahead of the shoulder along x1.
    Right,
}

/// Elbow branch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Elbow {
    /// Elbow above the shoulder–wrist line.
    Up,
    /// Elbow below it.
    Down,
}

/// Wrist branch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Wrist {
    /// sin q5 < 0.
    Flip,
    /// sin q5 ≥ 0.
    #[serde(rename = "noflip")]
    NoFlip,
}

/// One IK solution with its branch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IkSolution {
    /// Joint angles, rad, each chosen nearest the seed modulo 2π within the joint limits.
    pub q: Joints,
    /// Shoulder branch.
    pub shoulder: Shoulder,
    /// Elbow branch.
    pub elbow: Elbow,
    /// Wrist branch.
    pub wrist: Wrist,
}

/// Up to eight solutions, sorted by joint-space distance to the seed; no allocation.
#[derive(Debug, Clone, Copy)]
pub struct IkSolutions {
    sols: [IkSolution; 8],
    len: usize,
    /// Some solutions are at the wrist singularity (sin q5 = 0): their q6 is the seed's (only
    /// q4 + q6 is determined there).
    pub wrist_singular: bool,
}

impl IkSolutions {
    /// The solutions, nearest the seed first.
    pub fn as_slice(&self) -> &[IkSolution] {
        &self.sols[..self.len]
    }

    /// Number of solutions.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when there is none (never returned by [`solve_all`], which errors instead).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The nearest solution to the seed.
    pub fn best(&self) -> &IkSolution {
        &self.sols[0]
    }
}

/// Why a pose has no IK solution.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkError {
    /// A coordinate of the target or seed is NaN or infinite.
    #[error("target pose or seed contains a non-finite number")]
    NonFinite,
    /// The geometry is not UR-structured: use the numerical solver.
    #[error("closed-form IK needs UR geometry (alpha = [pi/2, 0, 0, pi/2, -pi/2, 0], a1 = a4 = a5 = a6 = 0, d2 = d3 = 0)")]
    NotUrGeometry,
    /// Wrist centre inside the cylinder of radius |d4| around the base axis.
    #[error("unreachable: the wrist centre is {radius:.6} m from the base axis, closer than the shoulder offset d4 = {d4:.6} m (shoulder singular region)")]
    ShoulderUnreachable {
        /// Horizontal distance of the wrist centre from the base axis, m.
        radius: f64,
        /// |d4|, m.
        d4: f64,
    },
    /// The wrist cannot produce the requested orientation at this position.
    #[error("unreachable: no wrist angle q5 gives this orientation at this position (|cos q5| = {cos_q5:.6} > 1)")]
    WristUnreachable {
        /// The |cos q5| that would be needed.
        cos_q5: f64,
    },
    /// The wrist is too far from (or too near to) the shoulder for the upper arm and forearm.
    #[error("out of reach: shoulder-to-wrist distance {distance:.6} m is outside [{min:.6}, {max:.6}] m (| |a2| - |a3| |, |a2| + |a3|)")]
    OutOfReach {
        /// Distance from joint 2 to the origin of frame 3, m.
        distance: f64,
        /// ||a2| − |a3||, m.
        min: f64,
        /// |a2| + |a3|, m.
        max: f64,
    },
    /// Solutions exist but every one violates a joint limit.
    #[error("{found} solution(s) exist but none lies within the joint limits")]
    OutsideLimits {
        /// Number of kinematic solutions found before the limit filter.
        found: usize,
    },
    /// Numerical IK did not converge.
    #[error("numerical IK did not converge: position error {position_error:.3e} m, orientation error {orientation_error:.3e} rad after {iterations} iterations")]
    NotConverged {
        /// Remaining position error, m.
        position_error: f64,
        /// Remaining orientation error, rad.
        orientation_error: f64,
        /// Iterations used.
        iterations: usize,
    },
}

/// Tolerance below which |sin q5| is treated as the wrist singularity.
pub const WRIST_SINGULAR_EPS: f64 = 1e-10;

#[inline(always)]
fn wrap_near(x: f64, seed: f64) -> f64 {
    let d = x - seed;
    seed + (d - TAU * round_fast(d * (1.0 / TAU)))
}

/// Brings each angle to the representative nearest the seed, then into the limits by ±2π steps;
/// `None` if no representative fits.
#[inline]
fn fit(q: &mut Joints, seed: &Joints, limits: &[[f64; 2]; 6]) -> bool {
    let mut v: Joints = std::array::from_fn(|i| wrap_near(q[i], seed[i]));
    let mut ok = true;
    for i in 0..6 {
        let [lo, hi] = limits[i];
        if !(v[i] >= lo && v[i] <= hi) {
            if v[i] < lo {
                v[i] += TAU * ((lo - v[i]) / TAU).ceil();
            } else if v[i] > hi {
                v[i] -= TAU * ((v[i] - hi) / TAU).ceil();
            }
            ok &= v[i] >= lo && v[i] <= hi;
        }
    }
    *q = v;
    ok
}

#[inline]
fn dist2(a: &Joints, b: &Joints) -> f64 {
    let mut s = 0.0;
    for i in 0..6 {
        let d = a[i] - b[i];
        s += d * d;
    }
    s
}

/// All closed-form solutions for a target tool pose, nearest the seed first.
pub fn solve_all(arm: &Arm, target: &Pose, seed: &Joints) -> Result<IkSolutions, IkError> {
    if !arm.is_ur_structure() {
        return Err(IkError::NotUrGeometry);
    }
    solve_all_unchecked(arm, target, seed)
}

type V = [f64; 3];

#[inline(always)]
fn comb(a: f64, x: &V, b: f64, y: &V, c: f64, z: &V) -> V {
    [
        a * x[0] + b * y[0] + c * z[0],
        a * x[1] + b * y[1] + c * z[1],
        a * x[2] + b * y[2] + c * z[2],
    ]
}

/// [`solve_all`] without the geometry check (the caller knows the arm is UR-structured).
///
/// Organised for throughput: the sines and cosines of both shoulder angles come from the
/// wrist centre's direction (no trigonometric call), those of q6 from the z1 components of x6
/// and y6, and every per-branch angle — q5 and q6 of both shoulders, then q2+q3+q4, q3, the
/// shoulder–wrist direction and the elbow offset of all four shoulder × wrist branches — is
/// taken in two batches of branch-free arctangents; the elbow branches share theirs (±q3,
/// base ∓ offset). Branches that turn out unreachable are computed with clamped values and
/// dropped afterwards, so the arithmetic does not branch on the pose.
pub fn solve_all_unchecked(
    arm: &Arm,
    target: &Pose,
    seed: &Joints,
) -> Result<IkSolutions, IkError> {
    let flange = match arm.tool_inverse() {
        Some(ti) => target.compose(ti),
        None => *target,
    };
    let r = &flange.rotation;
    let p = &flange.translation;
    if !(r.iter().all(|v| v.is_finite())
        && p.iter().all(|v| v.is_finite())
        && seed.iter().all(|v| v.is_finite()))
    {
        return Err(IkError::NonFinite);
    }
    let (d1, a2, a3, d4, d5, d6) = (arm.d[0], arm.a[1], arm.a[2], arm.d[3], arm.d[4], arm.d[5]);
    let x6: V = [r[(0, 0)], r[(1, 0)], r[(2, 0)]];
    let y6: V = [r[(0, 1)], r[(1, 1)], r[(2, 1)]];
    let z6: V = [r[(0, 2)], r[(1, 2)], r[(2, 2)]];
    let p = [p.x, p.y, p.z];
    let p5 = [p[0] - d6 * z6[0], p[1] - d6 * z6[1], p[2] - d6 * z6[2]];

    let rxy2 = p5[0] * p5[0] + p5[1] * p5[1];
    if rxy2 < d4 * d4 {
        return Err(IkError::ShoulderUnreachable {
            radius: rxy2.sqrt(),
            d4: d4.abs(),
        });
    }
    let rxy = rxy2.sqrt();
    let n_q1 = if (rxy2 - d4 * d4) <= 0.0 { 1 } else { 2 };
    // q1 = φ + asin(d4/R) or φ + π − asin(d4/R); their sines and cosines by angle sums.
    let sa = (d4 / rxy).clamp(-1.0, 1.0);
    let ca = ((1.0 - sa) * (1.0 + sa)).sqrt();
    let (sphi, cphi) = (p5[1] / rxy, p5[0] / rxy);
    let [phi, asn] = atan2_n(&[p5[1], sa], &[p5[0], ca]);
    let q1 = [phi + asn, phi + PI - asn];
    let s1 = [sphi * ca + cphi * sa, cphi * sa - sphi * ca];
    let c1 = [cphi * ca - sphi * sa, -(cphi * ca + sphi * sa)];

    // Per shoulder branch k: cos q5, and |sin q5| from z1·x6 = cos q6·sin q5 and
    // z1·y6 = −sin q6·sin q5 (accurate near the wrist singularity, where sqrt(1 − cos²) loses
    // half the digits).
    let mut c5 = [0.0; 2];
    let mut ok5 = [false; 2];
    let mut zx = [0.0; 2];
    let mut zy = [0.0; 2];
    let mut s5abs = [0.0; 2];
    for k in 0..2 {
        let c = (s1[k] * p[0] - c1[k] * p[1] - d4) / d6;
        ok5[k] = c.abs() <= 1.0 + 1e-12;
        c5[k] = c.clamp(-1.0, 1.0);
        zx[k] = s1[k] * x6[0] - c1[k] * x6[1];
        zy[k] = s1[k] * y6[0] - c1[k] * y6[1];
        s5abs[k] = (zx[k] * zx[k] + zy[k] * zy[k]).sqrt();
    }
    let [q5a0, q5a1, q6a0, q6a1] = atan2_n(
        &[s5abs[0], s5abs[1], -zy[0], -zy[1]],
        &[c5[0], c5[1], zx[0], zx[1]],
    );
    let (q5a, q6a) = ([q5a0, q5a1], [q6a0, q6a1]);
    let singular = [
        s5abs[0] <= WRIST_SINGULAR_EPS,
        s5abs[1] <= WRIST_SINGULAR_EPS,
    ];
    let seed6 = if singular[0] || singular[1] {
        sin_cos(seed[5])
    } else {
        (0.0, 1.0)
    };

    // Per shoulder × wrist branch m = 2k + w (w = 1: sin q5 < 0).
    let mut q5 = [0.0; 4];
    let mut s5 = [0.0; 4];
    let mut q6 = [0.0; 4];
    let mut px = [0.0; 4];
    let mut c3 = [0.0; 4];
    let mut s3abs = [0.0; 4];
    let mut ok3 = [false; 4];
    let mut ys = [0.0; 16];
    let mut xs = [0.0; 16];
    for m in 0..4 {
        let (k, flip) = (m / 2, m % 2 == 1);
        let sg = if flip { -1.0 } else { 1.0 };
        q5[m] = sg * q5a[k];
        s5[m] = sg * s5abs[k];
        let (s6, c6) = if singular[k] {
            q6[m] = seed[5];
            seed6
        } else {
            // Flipping the wrist turns q6 by π.
            q6[m] = q6a[k] + if flip { PI } else { 0.0 };
            let inv = sg / s5abs[k];
            (-zy[k] * inv, zx[k] * inv)
        };
        let (s1, c1, c5) = (s1[k], c1[k], c5[k]);
        // x4 = c5c6·x6 − c5s6·y6 − s5·z6 ; z4 = −s6·x6 − c6·y6.
        let x4 = comb(c5 * c6, &x6, -c5 * s6, &y6, -s5[m], &z6);
        let z4 = [
            -s6 * x6[0] - c6 * y6[0],
            -s6 * x6[1] - c6 * y6[1],
            -s6 * x6[2] - c6 * y6[2],
        ];
        // Origin of frame 3 relative to frame 1, in frame 1 (x1 horizontal, y1 = up).
        let p3 = [
            p5[0] - d5 * z4[0] - d4 * s1,
            p5[1] - d5 * z4[1] + d4 * c1,
            p5[2] - d5 * z4[2],
        ];
        px[m] = c1 * p3[0] + s1 * p3[1];
        let py = p3[2] - d1;
        let dd = px[m] * px[m] + py * py;
        let c = (dd - a2 * a2 - a3 * a3) / (2.0 * a2 * a3);
        ok3[m] = c.abs() <= 1.0 + 1e-12;
        let c = c.clamp(-1.0, 1.0);
        c3[m] = c;
        s3abs[m] = (1.0 - c * c).sqrt();
        // q2+q3+q4, acos(c3), the shoulder–wrist direction, the elbow offset.
        ys[m] = x4[2];
        xs[m] = c1 * x4[0] + s1 * x4[1];
        ys[4 + m] = ((1.0 - c) * (1.0 + c)).sqrt();
        xs[4 + m] = c;
        ys[8 + m] = py;
        xs[8 + m] = px[m];
        ys[12 + m] = a3 * s3abs[m];
        xs[12 + m] = a2 + a3 * c;
    }
    let ang = atan2_n(&ys, &xs);

    let mut out = IkSolutions {
        sols: [IkSolution {
            q: [0.0; 6],
            shoulder: Shoulder::Left,
            elbow: Elbow::Up,
            wrist: Wrist::NoFlip,
        }; 8],
        len: 0,
        wrist_singular: false,
    };
    let mut found = 0usize;
    let mut reach_err: Option<IkError> = None;
    let mut wrist_err: Option<IkError> = None;
    let (amin, amax) = ((a2.abs() - a3.abs()).abs(), a2.abs() + a3.abs());
    for k in 0..n_q1 {
        // Shoulder label: x1·p5 with x1 = [c1, s1, 0].
        let shoulder = if c1[k] * p5[0] + s1[k] * p5[1] >= 0.0 {
            Shoulder::Right
        } else {
            Shoulder::Left
        };
        if !ok5[k] {
            let c = (s1[k] * p[0] - c1[k] * p[1] - d4) / d6;
            wrist_err = Some(IkError::WristUnreachable { cos_q5: c.abs() });
            continue;
        }
        let n_q5 = if singular[k] { 1 } else { 2 };
        for m in 2 * k..2 * k + n_q5 {
            let wrist = if s5[m] >= 0.0 {
                Wrist::NoFlip
            } else {
                Wrist::Flip
            };
            if singular[k] {
                out.wrist_singular = true;
            }
            if !ok3[m] {
                let dd = (px[m] * px[m]) + {
                    let py = ys[8 + m];
                    py * py
                };
                reach_err = Some(IkError::OutOfReach {
                    distance: dd.sqrt(),
                    min: amin,
                    max: amax,
                });
                continue;
            }
            let (q234, q3a, base, off) = (ang[m], ang[4 + m], ang[8 + m], ang[12 + m]);
            let n_q3 = if s3abs[m] == 0.0 { 1 } else { 2 };
            for e in 0..n_q3 {
                let (q3, s3, q2) = if e == 0 {
                    (q3a, s3abs[m], base - off)
                } else {
                    (-q3a, -s3abs[m], base + off)
                };
                let q4 = q234 - q2 - q3;
                // Elbow above the shoulder–wrist line iff −a2·a3·sin q3·px > 0.
                let elbow = if -a2 * a3 * s3 * px[m] >= 0.0 {
                    Elbow::Up
                } else {
                    Elbow::Down
                };
                found += 1;
                let mut q = [q1[k], q2, q3, q4, q5[m], q6[m]];
                if fit(&mut q, seed, &arm.limits) {
                    out.sols[out.len] = IkSolution {
                        q,
                        shoulder,
                        elbow,
                        wrist,
                    };
                    out.len += 1;
                }
            }
        }
    }
    if out.len == 0 {
        return Err(if found > 0 {
            IkError::OutsideLimits { found }
        } else if let Some(e) = reach_err {
            e
        } else if let Some(e) = wrist_err {
            e
        } else {
            IkError::OutOfReach {
                distance: f64::NAN,
                min: amin,
                max: amax,
            }
        });
    }
    // Stable sort by distance to the seed (n ≤ 8): each solution's rank is the number of
    // solutions before it, counted without branches, then one scatter.
    let n = out.len;
    let mut keys = [f64::INFINITY; 8];
    for i in 0..n {
        keys[i] = dist2(&out.sols[i].q, seed);
    }
    let mut rank = [0usize; 8];
    for i in 0..n {
        for j in 0..n {
            rank[i] += usize::from(keys[j] < keys[i] || (keys[j] == keys[i] && j < i));
        }
    }
    let unsorted = out.sols;
    for i in 0..n {
        out.sols[rank[i]] = unsorted[i];
    }
    Ok(out)
}

/// Branch labels of a configuration, by the same geometric definitions the solver uses.
pub fn classify(arm: &Arm, q: &Joints) -> (Shoulder, Elbow, Wrist) {
    let f = arm.frames(q);
    let (s1, c1) = sin_cos(q[0]);
    let p5 = f[5].translation;
    let shoulder = if c1 * p5.x + s1 * p5.y >= 0.0 {
        Shoulder::Right
    } else {
        Shoulder::Left
    };
    let (s3, _) = sin_cos(q[2]);
    let p3 = f[3].translation;
    let px = c1 * p3.x + s1 * p3.y;
    let elbow = if -arm.a[1] * arm.a[2] * s3 * px >= 0.0 {
        Elbow::Up
    } else {
        Elbow::Down
    };
    let wrist = if sin_cos(q[4]).0 >= 0.0 {
        Wrist::NoFlip
    } else {
        Wrist::Flip
    };
    (shoulder, elbow, wrist)
}

/// Options of the damped-least-squares solver.
#[derive(Debug, Clone, Copy)]
pub struct DlsOptions {
    /// Maximum iterations.
    pub max_iterations: usize,
    /// Converged when the position error is below this, m.
    pub position_tolerance: f64,
    /// Converged when the orientation error is below this, rad.
    pub orientation_tolerance: f64,
    /// Damping λ of (JJᵀ + λ²I); scaled down as the error shrinks.
    pub damping: f64,
    /// Largest joint step per iteration, rad.
    pub max_step: f64,
}

impl Default for DlsOptions {
    fn default() -> Self {
        Self {
            max_iterations: 200,
            position_tolerance: 1e-12,
            orientation_tolerance: 1e-12,
            damping: 1e-2,
            max_step: 0.2,
        }
    }
}

/// Numerical IK by damped least squares (Levenberg–Marquardt-style damping that fades near the
/// solution, so it converges quadratically once close): Li, Wang & Cao's (2018, docs/control.md) "numerical iteration",
/// used to refine a closed-form answer and for geometry that is not nominal.
pub fn solve_dls(
    arm: &Arm,
    target: &Pose,
    seed: &Joints,
    opts: &DlsOptions,
) -> Result<(Joints, usize), IkError> {
    if !seed.iter().all(|v| v.is_finite())
        || !target.rotation.iter().all(|v| v.is_finite())
        || !target.translation.iter().all(|v| v.is_finite())
    {
        return Err(IkError::NonFinite);
    }
    let mut q = *seed;
    let mut pe = f64::INFINITY;
    let mut oe = f64::INFINITY;
    for it in 0..opts.max_iterations {
        let cur = arm.fk(&q);
        let dp = target.translation - cur.translation;
        let dr = super::pose::matrix_to_rotvec(&(target.rotation * cur.rotation.transpose()));
        pe = dp.norm();
        oe = dr.norm();
        if pe < opts.position_tolerance && oe < opts.orientation_tolerance {
            return Ok((q, it));
        }
        let e = Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z);
        let j = arm.jacobian(&q);
        let lambda = opts.damping * e.norm().min(1.0);
        let a = j * j.transpose() + Matrix6::identity() * (lambda * lambda);
        let Some(chol) = a.cholesky() else {
            break;
        };
        let dq = j.transpose() * chol.solve(&e);
        let scale = (opts.max_step / dq.amax()).min(1.0);
        for i in 0..6 {
            q[i] += scale * dq[i];
        }
    }
    Err(IkError::NotConverged {
        position_error: pe,
        orientation_error: oe,
        iterations: opts.max_iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn ur5() -> Arm {
        Arm::from_config(&Config::preset("ur5").unwrap())
    }

    #[test]
    fn finds_generating_configuration() {
        let arm = ur5();
        let q = [0.4, -1.2, 1.3, -0.9, 1.1, 0.3];
        let sols = solve_all(&arm, &arm.fk(&q), &[0.0; 6]).unwrap();
        assert_eq!(sols.len(), 8);
        assert!(sols.as_slice().iter().any(|s| dist2(&s.q, &q) < 1e-18));
        for s in sols.as_slice() {
            let (pe, oe) = arm.fk(&s.q).error_to(&arm.fk(&q));
            assert!(pe < 1e-12 && oe < 1e-12);
            assert_eq!(classify(&arm, &s.q), (s.shoulder, s.elbow, s.wrist));
        }
        // All eight branches distinct.
        let mut labels: Vec<_> = sols
            .as_slice()
            .iter()
            .map(|s| (s.shoulder as u8, s.elbow as u8, s.wrist as u8))
            .collect();
        labels.sort();
        labels.dedup();
        assert_eq!(labels.len(), 8);
    }

    #[test]
    fn seed_first_and_nearest_modulo_two_pi() {
        let arm = ur5();
        let q = [0.4, -1.2, 1.3, -0.9, 1.1, 0.3];
        let seed = [0.4 - TAU, -1.2, 1.3, -0.9 + TAU, 1.1, 0.3];
        let sols = solve_all(&arm, &arm.fk(&q), &seed).unwrap();
        assert!(dist2(&sols.best().q, &seed) < 1e-18);
    }

    #[test]
    fn wrist_singular_keeps_seed_q6() {
        let arm = ur5();
        let q = [0.4, -1.2, 1.3, -0.9, 0.0, 0.3];
        let seed = [0.0, 0.0, 0.0, 0.0, 0.0, 0.7];
        let sols = solve_all(&arm, &arm.fk(&q), &seed).unwrap();
        assert!(sols.wrist_singular);
        let mut singular = 0;
        for s in sols.as_slice() {
            if s.q[4].sin().abs() < 1e-9 {
                singular += 1;
                assert!((s.q[5] - 0.7).abs() < 1e-15);
            }
            let (pe, oe) = arm.fk(&s.q).error_to(&arm.fk(&q));
            assert!(pe < 1e-9 && oe < 1e-9, "{pe} {oe}");
        }
        assert!(singular >= 2, "{singular}");
    }

    #[test]
    fn unreachable_poses_say_why() {
        let arm = ur5();
        let far = Pose::from_position_rotvec([2.0, 0.0, 0.3], [0.0, 3.0, 0.0]);
        let e = solve_all(&arm, &far, &[0.0; 6]).unwrap_err();
        assert!(
            matches!(
                e,
                IkError::OutOfReach { .. } | IkError::WristUnreachable { .. }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("reach"));
        // Wrist centre on the base axis: inside the d4 cylinder.
        let axis = Pose::from_position_rotvec([0.0, 0.0, 0.5], [0.0, 0.0, 0.0]);
        let e = solve_all(&arm, &axis, &[0.0; 6]).unwrap_err();
        assert!(matches!(e, IkError::ShoulderUnreachable { .. }), "{e}");
        assert!(e.to_string().contains("d4"));
        let nan = Pose::from_position_rotvec([f64::NAN, 0.0, 0.5], [0.0, 0.0, 0.0]);
        assert_eq!(
            solve_all(&arm, &nan, &[0.0; 6]).unwrap_err(),
            IkError::NonFinite
        );
    }

    #[test]
    fn elbow_singular_returns_single_elbow() {
        let arm = ur5();
        let q = [0.4, -1.2, 0.0, -0.9, 1.1, 0.3];
        let sols = solve_all(&arm, &arm.fk(&q), &[0.0; 6]).unwrap();
        for s in sols.as_slice() {
            let (pe, oe) = arm.fk(&s.q).error_to(&arm.fk(&q));
            assert!(pe < 1e-7 && oe < 1e-9, "{pe} {oe}");
        }
        assert!(sols.as_slice().iter().any(|s| dist2(&s.q, &q) < 1e-10));
    }

    #[test]
    fn joint_limits_filter() {
        let mut arm = ur5();
        let q = [0.4, -1.2, 1.3, -0.9, 1.1, 0.3];
        arm.limits[2] = [0.0, PI];
        let sols = solve_all(&arm, &arm.fk(&q), &[0.0; 6]).unwrap();
        assert!(sols.as_slice().iter().all(|s| s.q[2] >= 0.0));
        assert_eq!(sols.len(), 4);
    }

    #[test]
    fn dls_converges_on_perturbed_geometry() {
        let cfg = Config::preset("ur5").unwrap();
        let mut k = cfg.kinematics.clone();
        k.a[1] += 0.002;
        k.alpha[2] += 0.001;
        k.d[1] += 0.0015;
        let arm = Arm::from_dh(k.d, k.a, k.alpha);
        assert!(!arm.is_ur_structure());
        let q = [0.4, -1.2, 1.3, -0.9, 1.1, 0.3];
        let target = arm.fk(&q);
        let seed = [0.45, -1.15, 1.25, -0.95, 1.05, 0.35];
        let (sol, _) = solve_dls(&arm, &target, &seed, &DlsOptions::default()).unwrap();
        let (pe, oe) = arm.fk(&sol).error_to(&target);
        assert!(pe < 1e-11 && oe < 1e-11, "{pe} {oe}");
    }
}
