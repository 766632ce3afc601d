//! Forward kinematics, the geometric Jacobian and its conditioning, for standard DH chains.
//!
//! Frame conventions follow UR's own table and controller: DH frame 0 is the base, DH frame 6 the
//! tool flange; T_{i-1,i} = Rz(q_i)·Tz(d_i)·Tx(a_i)·Rx(α_i). No extra base or flange rotation is
//! applied; a configured tool offset is appended after frame 6.

use super::pose::Pose;
use super::trig::{sin_cos, sin_cos_n};
use crate::config::Config;
use nalgebra::{Matrix3, Matrix6, Vector3};

/// Joint vector of the six-joint arm, rad.
pub type Joints = [f64; 6];

/// DH geometry of a six-joint arm with optional tool offset.
#[derive(Debug, Clone, PartialEq)]
pub struct Arm {
    /// d_i, m.
    pub d: [f64; 6],
    /// a_i, m.
    pub a: [f64; 6],
    /// α_i, rad.
    pub alpha: [f64; 6],
    ca: [f64; 6],
    sa: [f64; 6],
    tool: Option<Pose>,
    tool_inv: Option<Pose>,
    /// UR structure: FK takes the closed-form path.
    ur: bool,
    /// Joint position limits [min, max] per joint, rad.
    pub limits: [[f64; 2]; 6],
}

impl Arm {
    /// From raw DH parameters, without tool and with ±2π limits.
    pub fn from_dh(d: [f64; 6], a: [f64; 6], alpha: [f64; 6]) -> Self {
        let mut ca = [0.0; 6];
        let mut sa = [0.0; 6];
        for i in 0..6 {
            // Exact values for the common twists so that ±π/2 gives an exact 0 cosine.
            let (s, c) = alpha[i].sin_cos();
            ca[i] = if c.abs() < 1e-15 { 0.0 } else { c };
            sa[i] = if s.abs() < 1e-15 { 0.0 } else { s };
        }
        let two_pi = 2.0 * std::f64::consts::PI;
        Self {
            d,
            a,
            alpha,
            ca,
            sa,
            tool: None,
            tool_inv: None,
            ur: false,
            limits: [[-two_pi, two_pi]; 6],
        }
        .detect_structure()
    }

    fn detect_structure(mut self) -> Self {
        self.ur = self.is_ur_structure();
        self
    }

    /// From a validated configuration: geometry, tool and joint limits.
    pub fn from_config(cfg: &Config) -> Self {
        let k = &cfg.kinematics;
        let mut arm = Self::from_dh(k.d, k.a, k.alpha);
        if let Some(t) = k.tool {
            arm = arm.with_tool(Pose::from_position_rotvec(
                [t[0], t[1], t[2]],
                [t[3], t[4], t[5]],
            ));
        }
        for (l, j) in arm.limits.iter_mut().zip(&cfg.joints) {
            *l = j.position_limits;
        }
        arm
    }

    /// With a tool frame relative to the flange.
    pub fn with_tool(mut self, tool: Pose) -> Self {
        self.tool_inv = Some(tool.inverse());
        self.tool = Some(tool);
        self
    }

    /// Tool frame relative to the flange, if any.
    pub fn tool(&self) -> Option<&Pose> {
        self.tool.as_ref()
    }

    /// Inverse of the tool frame, used by IK to turn a tool pose into a flange pose.
    pub(crate) fn tool_inverse(&self) -> Option<&Pose> {
        self.tool_inv.as_ref()
    }

    /// Rotation and offset of DH frame i in frame i−1 for the given sin/cos of q_i.
    #[inline(always)]
    fn link(&self, i: usize, s: f64, c: f64) -> (Matrix3<f64>, Vector3<f64>) {
        let (ca, sa) = (self.ca[i], self.sa[i]);
        (
            Matrix3::new(c, -s * ca, s * sa, s, c * ca, -c * sa, 0.0, sa, ca),
            Vector3::new(self.a[i] * c, self.a[i] * s, self.d[i]),
        )
    }

    /// Pose of the flange (DH frame 6) in the base frame.
    #[inline]
    pub fn fk_flange(&self, q: &Joints) -> Pose {
        if self.ur {
            self.fk_flange_ur(q)
        } else {
            self.fk_flange_chain(q)
        }
    }

    /// Closed-form FK of UR-structured arms: joints 2–4 are parallel, so the arm is a planar
    /// 3R chain (angle sums q23, q234) between a base rotation and a two-axis wrist: six
    /// sine/cosine pairs in one branch-free pass and about a third of the general chain's
    /// arithmetic.
    #[inline]
    fn fk_flange_ur(&self, q: &Joints) -> Pose {
        // The angle sums of the parallel joints are taken before the sines, not formed from
        // products afterwards: fewer operations and one rounding less.
        let (s, c) = sin_cos_n(&[q[0], q[1], q[1] + q[2], q[1] + q[2] + q[3], q[4], q[5]]);
        let (s1, c1, s2, c2, s23, c23, s234, c234, s5, c5, s6, c6) = (
            s[0], c[0], s[1], c[1], s[2], c[2], s[3], c[3], s[4], c[4], s[5], c[5],
        );
        let (d1, a2, a3, d4, d5, d6) = (
            self.d[0], self.a[1], self.a[2], self.d[3], self.d[4], self.d[5],
        );
        // Frame 6 in frame 1 (x1 horizontal, y1 up, z1 the common axis of joints 2–4).
        let r1 = [
            c234 * c5 * c6 - s234 * s6,
            -c234 * c5 * s6 - s234 * c6,
            -c234 * s5,
        ];
        let r2 = [
            s234 * c5 * c6 + c234 * s6,
            -s234 * c5 * s6 + c234 * c6,
            -s234 * s5,
        ];
        let r3 = [s5 * c6, -s5 * s6, c5];
        let px = a2 * c2 + a3 * c23 - d6 * s5 * c234 + d5 * s234;
        let py = a2 * s2 + a3 * s23 - d6 * s5 * s234 - d5 * c234;
        let pz = d4 + d6 * c5;
        // Frame 1 in the base: rows [c1, 0, s1], [s1, 0, −c1], [0, 1, 0].
        Pose {
            rotation: Matrix3::new(
                c1 * r1[0] + s1 * r3[0],
                c1 * r1[1] + s1 * r3[1],
                c1 * r1[2] + s1 * r3[2],
                s1 * r1[0] - c1 * r3[0],
                s1 * r1[1] - c1 * r3[1],
                s1 * r1[2] - c1 * r3[2],
                r2[0],
                r2[1],
                r2[2],
            ),
            translation: Vector3::new(c1 * px + s1 * pz, s1 * px - c1 * pz, d1 + py),
        }
    }

    /// FK by composing the six DH transforms (any geometry).
    #[inline]
    pub fn fk_flange_chain(&self, q: &Joints) -> Pose {
        let mut r = Matrix3::identity();
        let mut p = Vector3::zeros();
        for i in 0..6 {
            let (s, c) = sin_cos(q[i]);
            let (ri, pi) = self.link(i, s, c);
            p += r * pi;
            r *= ri;
        }
        Pose {
            rotation: r,
            translation: p,
        }
    }

    /// Pose of the tool (the flange if no tool is configured) in the base frame.
    #[inline]
    pub fn fk(&self, q: &Joints) -> Pose {
        let f = self.fk_flange(q);
        match &self.tool {
            Some(t) => f.compose(t),
            None => f,
        }
    }

    /// Poses of DH frames 0..=6 in the base frame (index 0 is the identity).
    pub fn frames(&self, q: &Joints) -> [Pose; 7] {
        let mut out = [Pose::identity(); 7];
        let (sn, cs) = sin_cos_n(q);
        for i in 0..6 {
            let (ri, pi) = self.link(i, sn[i], cs[i]);
            let prev = out[i];
            out[i + 1] = Pose {
                rotation: prev.rotation * ri,
                translation: prev.translation + prev.rotation * pi,
            };
        }
        out
    }

    /// Geometric Jacobian at the tool point, in the base frame: rows 0..3 linear velocity, rows
    /// 3..6 angular velocity. Column i is [z_{i−1} × (p − o_{i−1}); z_{i−1}].
    pub fn jacobian(&self, q: &Joints) -> Matrix6<f64> {
        let frames = self.frames(q);
        let p = match &self.tool {
            Some(t) => frames[6].compose(t).translation,
            None => frames[6].translation,
        };
        let mut j = Matrix6::zeros();
        for i in 0..6 {
            let z = frames[i].rotation.column(2).into_owned();
            let v = z.cross(&(p - frames[i].translation));
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
            j.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
        }
        j
    }

    /// Yoshikawa manipulability sqrt(det(J·Jᵀ)) = |det J| for a square Jacobian.
    pub fn manipulability(&self, q: &Joints) -> f64 {
        self.jacobian(q).determinant().abs()
    }

    /// Condition number σmax/σmin of the Jacobian (∞ at a singularity). Used like MoveIt Servo
    /// to slow down and halt near singularities.
    pub fn condition_number(&self, q: &Joints) -> f64 {
        condition_number(&self.jacobian(q))
    }

    /// True when the geometry has UR's structure (three parallel middle axes, wrist offsets),
    /// which the closed-form IK requires.
    pub fn is_ur_structure(&self) -> bool {
        let h = std::f64::consts::FRAC_PI_2;
        let al_ok = [h, 0.0, 0.0, h, -h, 0.0]
            .iter()
            .zip(&self.alpha)
            .all(|(e, a)| (e - a).abs() < 1e-12);
        al_ok
            && self.a[0] == 0.0
            && self.a[3] == 0.0
            && self.a[4] == 0.0
            && self.a[5] == 0.0
            && self.d[1] == 0.0
            && self.d[2] == 0.0
            && self.a[1] != 0.0
            && self.a[2] != 0.0
            && self.d[5] != 0.0
    }
}

/// σmax/σmin of a 6×6 matrix; ∞ when singular.
pub fn condition_number(j: &Matrix6<f64>) -> f64 {
    let sv = j.singular_values();
    let max = sv.max();
    let min = sv.min();
    if min <= max * 1e-15 {
        f64::INFINITY
    } else {
        max / min
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn ur5() -> Arm {
        Arm::from_config(&Config::preset("ur5").unwrap())
    }

    #[test]
    fn ur5_zero_pose_matches_geometry() {
        // All joints at 0: the arm is stretched along −x (a2, a3 < 0), the wrist offsets d4 along
        // −y (z1 = −y at q1 = 0), d5 along z, d6 along −y.
        let arm = ur5();
        let p = arm.fk(&[0.0; 6]);
        let e = [-0.425 - 0.39225, -(0.10915 + 0.0823), 0.089159 - 0.09465];
        for k in 0..3 {
            assert!(
                (p.translation[k] - e[k]).abs() < 1e-12,
                "{:?}",
                p.translation
            );
        }
    }

    #[test]
    fn ur5_upright_pose() {
        // q2 = −π/2 points the upper arm and forearm straight up.
        let arm = ur5();
        let p = arm.fk(&[0.0, -FRAC_PI_2, 0.0, -FRAC_PI_2, 0.0, 0.0]);
        let z = 0.089159 + 0.425 + 0.39225 + 0.09465;
        assert!((p.translation[2] - z).abs() < 1e-12, "{:?}", p.translation);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let arm = ur5();
        let q = [0.3, -1.1, 1.4, -0.7, 0.9, 0.2];
        let j = arm.jacobian(&q);
        let h = 1e-6;
        for i in 0..6 {
            let mut qp = q;
            let mut qm = q;
            qp[i] += h;
            qm[i] -= h;
            let (pp, pm) = (arm.fk(&qp), arm.fk(&qm));
            let dv = (pp.translation - pm.translation) / (2.0 * h);
            let dr = pp.rotation * pm.rotation.transpose();
            let w = super::super::pose::matrix_to_rotvec(&dr) / (2.0 * h);
            for k in 0..3 {
                assert!((j[(k, i)] - dv[k]).abs() < 1e-7, "v col {i}");
                assert!((j[(k + 3, i)] - w[k]).abs() < 1e-7, "w col {i}");
            }
        }
    }

    #[test]
    fn singular_configuration_is_detected() {
        let arm = ur5();
        // q5 = 0 aligns joints 4 and 6: wrist singularity.
        let q = [0.3, -1.1, 1.4, -0.7, 0.0, 0.2];
        assert!(arm.condition_number(&q) > 1e8);
        assert!(arm.manipulability(&q) < 1e-12);
        let q = [0.3, -1.1, 1.4, -0.7, 0.9, 0.2];
        assert!(arm.condition_number(&q).is_finite());
        assert!(arm.manipulability(&q) > 1e-4);
    }

    #[test]
    fn closed_form_fk_equals_chain() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for (n, _) in crate::config::PRESETS {
            let arm = Arm::from_config(&Config::preset(n).unwrap());
            for _ in 0..2000 {
                let q: Joints = std::array::from_fn(|_| rng.gen_range(-7.0..7.0));
                let (a, b) = (arm.fk_flange(&q), arm.fk_flange_chain(&q));
                assert!((a.rotation - b.rotation).amax() < 1e-14);
                assert!((a.translation - b.translation).amax() < 1e-14);
            }
        }
    }

    #[test]
    fn presets_have_ur_structure() {
        for (n, _) in crate::config::PRESETS {
            assert!(Arm::from_config(&Config::preset(n).unwrap()).is_ur_structure());
        }
    }
}
