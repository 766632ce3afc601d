//! Rigid-body dynamics of the six-link arm: τ = M(q)q̈ + C(q,q̇)q̇ + g(q).
//!
//! - [`Dynamics::rnea`]: recursive Newton–Euler in the DH link frames (forward pass for
//!   velocities and accelerations, backward pass for forces; gravity enters as a base
//!   acceleration of −g, so the same pass yields g(q)).
//! - [`Dynamics::mass_matrix`]: composite rigid bodies in the base frame — each joint's twist
//!   paired with the momentum of everything outboard of the later joint, M_ij = s_iᵀ·I^C_j·s_j.
//!
//! The payload is lumped into link 6 (its mass at its centre of mass, point inertia) when the
//! model is built, so neither algorithm pays for it per call. Fixed-size and allocation-free.

use super::kinematics::{Arm, Joints};
use super::trig::sin_cos;
use crate::config::Config;
use nalgebra::{Matrix3, Matrix6, Vector3};

/// Inertial parameters of one link in its DH frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkInertia {
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass in the link frame, m.
    pub com: Vector3<f64>,
    /// Inertia about the centre of mass, link-frame axes, kg·m².
    pub inertia: Matrix3<f64>,
}

/// The arm's rigid-body model.
#[derive(Debug, Clone, PartialEq)]
pub struct Dynamics {
    a: [f64; 6],
    d: [f64; 6],
    ca: [f64; 6],
    sa: [f64; 6],
    links: [LinkInertia; 6],
    /// Link 6 without payload, kept so the payload can be replaced.
    bare6: LinkInertia,
    /// Gravity in the base frame, m/s².
    pub gravity: Vector3<f64>,
    /// UR structure (α = [π/2, 0, 0, π/2, −π/2, 0], a1 = a4 = a5 = a6 = 0, d2 = d3 = 0): RNEA
    /// and the mass matrix take the specialised paths of [`ur`].
    ur: bool,
}

#[inline(always)]
fn rt(s: f64, c: f64, sa: f64, ca: f64, v: &Vector3<f64>) -> Vector3<f64> {
    // Rᵀ·v for R = Rz(q)·Rx(α).
    let t = -s * v.x + c * v.y;
    Vector3::new(c * v.x + s * v.y, ca * t + sa * v.z, -sa * t + ca * v.z)
}

#[inline(always)]
fn rmul(s: f64, c: f64, sa: f64, ca: f64, v: &Vector3<f64>) -> Vector3<f64> {
    // R·v for R = Rz(q)·Rx(α).
    let y = ca * v.y - sa * v.z;
    Vector3::new(c * v.x - s * y, s * v.x + c * y, sa * v.y + ca * v.z)
}

fn lump(link: &LinkInertia, mass: f64, com: Vector3<f64>) -> LinkInertia {
    if mass <= 0.0 {
        return *link;
    }
    let m = link.mass + mass;
    let c = (link.com * link.mass + com * mass) / m;
    let shift =
        |mm: f64, r: Vector3<f64>| (Matrix3::identity() * r.dot(&r) - r * r.transpose()) * mm;
    LinkInertia {
        mass: m,
        com: c,
        inertia: link.inertia + shift(link.mass, link.com - c) + shift(mass, com - c),
    }
}

impl Dynamics {
    /// From a validated configuration, including its payload.
    pub fn from_config(cfg: &Config) -> Self {
        let arm = Arm::from_config(cfg);
        let mut links = [LinkInertia {
            mass: 0.0,
            com: Vector3::zeros(),
            inertia: Matrix3::zeros(),
        }; 6];
        for (l, c) in links.iter_mut().zip(&cfg.links) {
            let [ixx, iyy, izz, ixy, ixz, iyz] = c.inertia;
            *l = LinkInertia {
                mass: c.mass,
                com: Vector3::from(c.com),
                inertia: Matrix3::new(ixx, ixy, ixz, ixy, iyy, iyz, ixz, iyz, izz),
            };
        }
        Self::new(&arm, links, Vector3::from(cfg.gravity))
            .with_payload(cfg.payload.mass, cfg.payload.com)
    }

    /// From geometry, link inertias and gravity (no payload).
    pub fn new(arm: &Arm, links: [LinkInertia; 6], gravity: Vector3<f64>) -> Self {
        let mut ca = [0.0; 6];
        let mut sa = [0.0; 6];
        for i in 0..6 {
            let (s, c) = arm.alpha[i].sin_cos();
            ca[i] = if c.abs() < 1e-15 { 0.0 } else { c };
            sa[i] = if s.abs() < 1e-15 { 0.0 } else { s };
        }
        Self {
            a: arm.a,
            d: arm.d,
            ca,
            sa,
            links,
            bare6: links[5],
            gravity,
            ur: arm.is_ur_structure(),
        }
    }

    /// The same model with a different payload at the flange (mass kg, centre of mass in DH
    /// frame 6).
    pub fn with_payload(mut self, mass: f64, com: [f64; 3]) -> Self {
        self.links[5] = lump(&self.bare6, mass, Vector3::from(com));
        self
    }

    /// The link inertias in use (link 6 includes the payload).
    pub fn links(&self) -> &[LinkInertia; 6] {
        &self.links
    }

    /// Inverse dynamics τ = M(q)q̈ + C(q,q̇)q̇ + g(q).
    pub fn rnea(&self, q: &Joints, qd: &Joints, qdd: &Joints) -> Joints {
        self.rnea_with_gravity(q, qd, qdd, &self.gravity)
    }

    /// Gravity torques g(q).
    pub fn gravity_torque(&self, q: &Joints) -> Joints {
        self.rnea_with_gravity(q, &[0.0; 6], &[0.0; 6], &self.gravity)
    }

    /// Coriolis and centrifugal torques C(q,q̇)q̇.
    pub fn coriolis_torque(&self, q: &Joints, qd: &Joints) -> Joints {
        self.rnea_with_gravity(q, qd, &[0.0; 6], &Vector3::zeros())
    }

    /// RNEA with an explicit gravity vector (zero for the velocity terms alone).
    #[inline]
    pub fn rnea_with_gravity(
        &self,
        q: &Joints,
        qd: &Joints,
        qdd: &Joints,
        gravity: &Vector3<f64>,
    ) -> Joints {
        if self.ur {
            ur::rnea(self, q, qd, qdd, gravity)
        } else {
            self.rnea_chain(q, qd, qdd, gravity)
        }
    }

    /// Whether the specialised UR paths are in use.
    pub fn is_ur_structure(&self) -> bool {
        self.ur
    }

    /// RNEA for any DH geometry: full rotations and lever arms at every link. The UR path is
    /// checked against it by tests.
    pub fn rnea_chain(
        &self,
        q: &Joints,
        qd: &Joints,
        qdd: &Joints,
        gravity: &Vector3<f64>,
    ) -> Joints {
        let mut sc = [(0.0, 0.0); 6];
        let mut w = [Vector3::zeros(); 6];
        let mut wd = [Vector3::zeros(); 6];
        let mut ac = [Vector3::zeros(); 6];
        let mut wp = Vector3::zeros();
        let mut wdp = Vector3::zeros();
        let mut ap = -gravity;
        for i in 0..6 {
            let (s, c) = sin_cos(q[i]);
            sc[i] = (s, c);
            let (sa, ca) = (self.sa[i], self.ca[i]);
            let r = Vector3::new(self.a[i], self.d[i] * sa, self.d[i] * ca);
            // ω_{i−1} + q̇ z and ω̇_{i−1} + q̈ z + q̇ ω_{i−1} × z, z = e_z.
            let wi = rt(s, c, sa, ca, &Vector3::new(wp.x, wp.y, wp.z + qd[i]));
            let wdi = rt(
                s,
                c,
                sa,
                ca,
                &Vector3::new(wdp.x + qd[i] * wp.y, wdp.y - qd[i] * wp.x, wdp.z + qdd[i]),
            );
            let ai = rt(s, c, sa, ca, &ap) + wdi.cross(&r) + wi.cross(&wi.cross(&r));
            let com = &self.links[i].com;
            ac[i] = ai + wdi.cross(com) + wi.cross(&wi.cross(com));
            w[i] = wi;
            wd[i] = wdi;
            wp = wi;
            wdp = wdi;
            ap = ai;
        }
        let mut tau = [0.0; 6];
        let mut f_next = Vector3::zeros();
        let mut n_next = Vector3::zeros();
        for i in (0..6).rev() {
            let l = &self.links[i];
            let (sa, ca) = (self.sa[i], self.ca[i]);
            let (rf, rn) = if i < 5 {
                let (s, c) = sc[i + 1];
                let (sa1, ca1) = (self.sa[i + 1], self.ca[i + 1]);
                (rmul(s, c, sa1, ca1, &f_next), rmul(s, c, sa1, ca1, &n_next))
            } else {
                (Vector3::zeros(), Vector3::zeros())
            };
            let r = Vector3::new(self.a[i], self.d[i] * sa, self.d[i] * ca);
            let f = rf + ac[i] * l.mass;
            let iw = l.inertia * w[i];
            let n =
                rn + (r + l.com).cross(&f) - l.com.cross(&rf) + l.inertia * wd[i] + w[i].cross(&iw);
            tau[i] = n.y * sa + n.z * ca;
            f_next = f;
            n_next = n;
        }
        tau
    }

    /// Joint-space mass matrix M(q), symmetric positive definite.
    #[inline]
    pub fn mass_matrix(&self, q: &Joints) -> Matrix6<f64> {
        if self.ur {
            ur::mass_matrix(self, q)
        } else {
            self.mass_matrix_chain(q)
        }
    }

    /// Mass matrix for any DH geometry (composite rigid bodies in the base frame, full 3×3
    /// products). The UR path is checked against it by tests.
    pub fn mass_matrix_chain(&self, q: &Joints) -> Matrix6<f64> {
        // Base-frame pose of each DH frame, and each link's mass, first moment and inertia about
        // the base origin.
        let mut rot = Matrix3::identity();
        let mut org = Vector3::zeros();
        let mut axis = [Vector3::zeros(); 6];
        let mut point = [Vector3::zeros(); 6];
        let mut m = [0.0; 6];
        let mut h = [Vector3::zeros(); 6];
        let mut jo = [Matrix3::zeros(); 6];
        for i in 0..6 {
            axis[i] = rot.column(2).into_owned();
            point[i] = org;
            let (s, c) = sin_cos(q[i]);
            let (sa, ca) = (self.sa[i], self.ca[i]);
            let ri = Matrix3::new(c, -s * ca, s * sa, s, c * ca, -c * sa, 0.0, sa, ca);
            org += rot * Vector3::new(self.a[i] * c, self.a[i] * s, self.d[i]);
            rot *= ri;
            let l = &self.links[i];
            let cw = org + rot * l.com;
            m[i] = l.mass;
            h[i] = cw * l.mass;
            jo[i] = rot * l.inertia * rot.transpose()
                + (Matrix3::identity() * cw.dot(&cw) - cw * cw.transpose()) * l.mass;
        }
        // Composites, outermost first.
        for i in (0..5).rev() {
            m[i] += m[i + 1];
            let hn = h[i + 1];
            h[i] += hn;
            let jn = jo[i + 1];
            jo[i] += jn;
        }
        let mut out = Matrix6::zeros();
        for j in 0..6 {
            let w = axis[j];
            let v = point[j].cross(&w);
            // Momentum of composite j moving with joint j's unit twist.
            let p = v * m[j] + w.cross(&h[j]);
            let l = jo[j] * w + h[j].cross(&v);
            for i in 0..=j {
                let wi = axis[i];
                let vi = point[i].cross(&wi);
                let mij = wi.dot(&l) + vi.dot(&p);
                out[(i, j)] = mij;
                out[(j, i)] = mij;
            }
        }
        out
    }

    /// Kinetic energy ½ q̇ᵀ M q̇, J.
    pub fn kinetic_energy(&self, q: &Joints, qd: &Joints) -> f64 {
        let v = nalgebra::Vector6::from_column_slice(qd);
        0.5 * (v.transpose() * self.mass_matrix(q) * v)[0]
    }

    /// Potential energy −Σ m_i g·c_i, J (zero at the base origin).
    pub fn potential_energy(&self, q: &Joints) -> f64 {
        let mut rot = Matrix3::identity();
        let mut org = Vector3::zeros();
        let mut e = 0.0;
        for i in 0..6 {
            let (s, c) = sin_cos(q[i]);
            let (sa, ca) = (self.sa[i], self.ca[i]);
            org += rot * Vector3::new(self.a[i] * c, self.a[i] * s, self.d[i]);
            rot *= Matrix3::new(c, -s * ca, s * sa, s, c * ca, -c * sa, 0.0, sa, ca);
            let l = &self.links[i];
            e -= l.mass * self.gravity.dot(&(org + rot * l.com));
        }
        e
    }

    /// Forward dynamics q̈ = M⁻¹(τ − C q̇ − g).
    pub fn forward(&self, q: &Joints, qd: &Joints, tau: &Joints) -> Joints {
        let bias = self.rnea(q, qd, &[0.0; 6]);
        let mut rhs = nalgebra::Vector6::zeros();
        for i in 0..6 {
            rhs[i] = tau[i] - bias[i];
        }
        let sol = self
            .mass_matrix(q)
            .cholesky()
            .expect("mass matrix of a physical arm is positive definite")
            .solve(&rhs);
        sol.into()
    }
}

/// RNEA and the mass matrix specialised to the UR structure. Every DH rotation is Rz(q)·Rx(α)
/// with α ∈ {π/2, 0, −π/2}, so Rx is a signed permutation (free) and Rz four products; every
/// link offset (a_i, d_i sin α_i, d_i cos α_i) has one non-zero component, so the lever-arm cross
/// products are two products each; the sines and cosines of all joints come from one
/// vectorisable pass. The general paths ([`Dynamics::rnea_chain`],
/// [`Dynamics::mass_matrix_chain`]) compute the same quantities for any DH geometry and check
/// these in the tests.
mod ur {
    use super::{Dynamics, Joints, LinkInertia};
    use crate::model::trig::sin_cos_n;
    use nalgebra::{Matrix3, Matrix6, Vector3};

    type V = [f64; 3];

    #[inline(always)]
    fn add(a: V, b: V) -> V {
        [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
    }
    #[inline(always)]
    fn scale(a: V, k: f64) -> V {
        [a[0] * k, a[1] * k, a[2] * k]
    }
    #[inline(always)]
    fn dot(a: V, b: V) -> f64 {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    }
    #[inline(always)]
    fn cross(a: V, b: V) -> V {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    }
    #[inline(always)]
    fn mat(m: &Matrix3<f64>, v: V) -> V {
        [
            m[(0, 0)] * v[0] + m[(0, 1)] * v[1] + m[(0, 2)] * v[2],
            m[(1, 0)] * v[0] + m[(1, 1)] * v[1] + m[(1, 2)] * v[2],
            m[(2, 0)] * v[0] + m[(2, 1)] * v[1] + m[(2, 2)] * v[2],
        ]
    }
    #[inline(always)]
    fn col(m: &Matrix3<f64>, j: usize) -> V {
        [m[(0, j)], m[(1, j)], m[(2, j)]]
    }
    /// Rz(q)·v.
    #[inline(always)]
    fn rz(s: f64, c: f64, v: V) -> V {
        [c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]]
    }
    /// Rz(q)ᵀ·v.
    #[inline(always)]
    fn rzt(s: f64, c: f64, v: V) -> V {
        [c * v[0] + s * v[1], c * v[1] - s * v[0], v[2]]
    }
    /// Rx(α)·v for α = π/2 (A = 1), 0 (A = 0), −π/2 (A = −1).
    #[inline(always)]
    fn rx<const A: i8>(v: V) -> V {
        match A {
            1 => [v[0], -v[2], v[1]],
            -1 => [v[0], v[2], -v[1]],
            _ => v,
        }
    }
    /// Rx(α)ᵀ·v.
    #[inline(always)]
    fn rxt<const A: i8>(v: V) -> V {
        match A {
            1 => [v[0], v[2], -v[1]],
            -1 => [v[0], -v[2], v[1]],
            _ => v,
        }
    }
    /// w × (r·e_X).
    #[inline(always)]
    fn cross_axis<const X: usize>(w: V, r: f64) -> V {
        match X {
            0 => [0.0, w[2] * r, -w[1] * r],
            1 => [-w[2] * r, 0.0, w[0] * r],
            _ => [w[1] * r, -w[0] * r, 0.0],
        }
    }

    /// Forward pass of link i: its angular velocity and acceleration and its origin's linear
    /// acceleration in frame i, from frame i−1's. The offset of frame i from frame i−1, in
    /// frame i, is r·e_X.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn forward<const A: i8, const X: usize>(
        (s, c): (f64, f64),
        r: f64,
        qd: f64,
        qdd: f64,
        wp: V,
        wdp: V,
        ap: V,
    ) -> (V, V, V) {
        let w = rxt::<A>(rzt(s, c, [wp[0], wp[1], wp[2] + qd]));
        let wd = rxt::<A>(rzt(
            s,
            c,
            [wdp[0] + qd * wp[1], wdp[1] - qd * wp[0], wdp[2] + qdd],
        ));
        let a = add(
            rxt::<A>(rzt(s, c, ap)),
            add(cross_axis::<X>(wd, r), cross(w, cross_axis::<X>(w, r))),
        );
        (w, wd, a)
    }

    /// Backward pass of link i: the force and moment link i−1 exerts on it (frame i) from the
    /// child's, already rotated into frame i, and the joint torque (the moment about z_{i−1}).
    #[inline(always)]
    fn backward<const A: i8, const X: usize>(
        l: &LinkInertia,
        r: f64,
        (w, wd, a): (V, V, V),
        rf: V,
        rn: V,
    ) -> (V, V, f64) {
        let com = [l.com.x, l.com.y, l.com.z];
        let ac = add(a, add(cross(wd, com), cross(w, cross(w, com))));
        let mac = scale(ac, l.mass);
        let f = add(rf, mac);
        let iw = mat(&l.inertia, w);
        let n = add(
            add(rn, scale(cross_axis::<X>(f, r), -1.0)),
            add(add(cross(com, mac), mat(&l.inertia, wd)), cross(w, iw)),
        );
        let tau = match A {
            1 => n[1],
            -1 => -n[1],
            _ => n[2],
        };
        (f, n, tau)
    }

    /// RNEA of a UR-structured arm; the same recursion as [`Dynamics::rnea_chain`].
    pub(super) fn rnea(
        dy: &Dynamics,
        q: &Joints,
        qd: &Joints,
        qdd: &Joints,
        gravity: &Vector3<f64>,
    ) -> Joints {
        let (s, c) = sin_cos_n(q);
        let sc = |i: usize| (s[i], c[i]);
        let (d1, a2, a3, d4, d5, d6) = (dy.d[0], dy.a[1], dy.a[2], dy.d[3], dy.d[4], dy.d[5]);
        let l = &dy.links;
        // Link 1: the base is at rest, so ω1 = q̇1·y1 and ω̇1 = q̈1·y1, parallel to its offset
        // d1·y1: only gravity (as a base acceleration −g) accelerates its origin.
        let w1 = [0.0, qd[0], 0.0];
        let wd1 = [0.0, qdd[0], 0.0];
        let a1 = rxt::<1>(rzt(s[0], c[0], [-gravity.x, -gravity.y, -gravity.z]));
        let k1 = (w1, wd1, a1);
        let k2 = forward::<0, 0>(sc(1), a2, qd[1], qdd[1], k1.0, k1.1, k1.2);
        let k3 = forward::<0, 0>(sc(2), a3, qd[2], qdd[2], k2.0, k2.1, k2.2);
        let k4 = forward::<1, 1>(sc(3), d4, qd[3], qdd[3], k3.0, k3.1, k3.2);
        let k5 = forward::<-1, 1>(sc(4), -d5, qd[4], qdd[4], k4.0, k4.1, k4.2);
        let k6 = forward::<0, 2>(sc(5), d6, qd[5], qdd[5], k5.0, k5.1, k5.2);
        let z = [0.0; 3];
        let (f6, n6, t6) = backward::<0, 2>(&l[5], d6, k6, z, z);
        let (f5, n5, t5) =
            backward::<-1, 1>(&l[4], -d5, k5, rz(s[5], c[5], f6), rz(s[5], c[5], n6));
        let (s4, c4) = (s[4], c[4]);
        let (f4, n4, t4) = backward::<1, 1>(
            &l[3],
            d4,
            k4,
            rz(s4, c4, rx::<-1>(f5)),
            rz(s4, c4, rx::<-1>(n5)),
        );
        let (s3, c3) = (s[3], c[3]);
        let (f3, n3, t3) = backward::<0, 0>(
            &l[2],
            a3,
            k3,
            rz(s3, c3, rx::<1>(f4)),
            rz(s3, c3, rx::<1>(n4)),
        );
        let (f2, n2, t2) = backward::<0, 0>(&l[1], a2, k2, rz(s[2], c[2], f3), rz(s[2], c[2], n3));
        let (_, _, t1) = backward::<1, 1>(&l[0], d1, k1, rz(s[1], c[1], f2), rz(s[1], c[1], n2));
        [t1, t2, t3, t4, t5, t6]
    }

    /// Mass matrix of a UR-structured arm by composite rigid bodies, in the coordinates of DH
    /// frame 1. M does not depend on q1, and in frame 1 nothing needs it: joint 1's axis is y1
    /// through the origin, joints 2–4 are z1 through points of the x1–y1 plane (their links
    /// rotate about z1 only, so their inertias need Rz products alone), and only the wrist's
    /// two links need a chain of rotations. Per joint j, M_ij = s_i·(I^C_j s_j), with I^C_j s_j
    /// formed from the composite mass, first moment, and the inertia of the composite applied
    /// to joint j's axis (summed link by link, so no 3×3 composite is ever built).
    pub(super) fn mass_matrix(dy: &Dynamics, q: &Joints) -> Matrix6<f64> {
        let (s, c) = sin_cos_n(&[q[1], q[1] + q[2], q[1] + q[2] + q[3], q[4], q[5]]);
        let (s2, c2, sb, cb, sw, cw, s5, c5, s6, c6) =
            (s[0], c[0], s[1], c[1], s[2], c[2], s[3], c[3], s[4], c[4]);
        let (a2, a3, d4, d5, d6) = (dy.a[1], dy.a[2], dy.d[3], dy.d[4], dy.d[5]);
        let l = &dy.links;
        let r2 = |v: V| rz(s2, c2, v);
        let r3 = |v: V| rz(sb, cb, v);
        let r4 = |v: V| rz(sw, cw, rx::<1>(v));
        let r5 = |v: V| r4(rz(s5, c5, rx::<-1>(v)));
        let r56 = |v: V| rz(s6, c6, v);
        // Origins of frames 1..=6 (frame 1's is 0) and the wrist axes z4, z5.
        let o2 = [a2 * c2, a2 * s2, 0.0];
        let o3 = [o2[0] + a3 * cb, o2[1] + a3 * sb, 0.0];
        let o4 = [o3[0], o3[1], d4];
        let z4 = [sw, -cw, 0.0];
        let o5 = [o4[0] + d5 * sw, o4[1] - d5 * cw, d4];
        let z5 = [-s5 * cw, -s5 * sw, c5];
        let o6 = add(o5, scale(z5, d6));
        let com = |k: usize| -> V { [l[k].com.x, l[k].com.y, l[k].com.z] };
        // Centres of mass in frame 1 and first moments.
        let cm = [
            com(0),
            add(o2, r2(com(1))),
            add(o3, r3(com(2))),
            add(o4, r4(com(3))),
            add(o5, r5(com(4))),
            add(o6, r5(r56(com(5)))),
        ];
        let h: [V; 6] = std::array::from_fn(|k| scale(cm[k], l[k].mass));
        // Link k's inertia about the origin applied to a direction w: R I Rᵀ w + (h·c) w − h (c·w).
        let par =
            |k: usize, w: V| -> V { add(scale(w, dot(h[k], cm[k])), scale(h[k], -dot(cm[k], w))) };
        let inr = |k: usize| &l[k].inertia;
        // The same for w = z1: (−hx cz, −hy cz, hx cx + hy cy).
        let par_z = |k: usize| -> V {
            let (hk, ck) = (h[k], cm[k]);
            [
                -hk[0] * ck[2],
                -hk[1] * ck[2],
                hk[0] * ck[0] + hk[1] * ck[1],
            ]
        };
        // Direction z1 (joints 2–4) seen in each link's frame: z1 in frames 2, 3; y4 in frame 4;
        // (s5, 0, c5) in frame 5; its Rz(q6)ᵀ in frame 6.
        let u6 = [c6 * s5, -s6 * s5, c5];
        let jz: [V; 5] = [
            add(r2(col(inr(1), 2)), par_z(1)),
            add(r3(col(inr(2), 2)), par_z(2)),
            add(r4(col(inr(3), 1)), par_z(3)),
            add(r5(mat(inr(4), [s5, 0.0, c5])), par_z(4)),
            add(r5(r56(mat(inr(5), u6))), par_z(5)),
        ];
        // Direction z4 (joint 5): −y5 in frame 5, (−s6, −c6, 0) in frame 6; z5 (joint 6): z6.
        let jz4 = add(
            r5(add(
                scale(col(inr(4), 1), -1.0),
                r56(mat(inr(5), [-s6, -c6, 0.0])),
            )),
            add(par(4, z4), par(5, z4)),
        );
        let jz5 = add(r5(r56(col(inr(5), 2))), par(5, z5));
        // M11: y1 (joint 1) in each link's frame, quadratic forms of the rotational inertias
        // plus the parallel-axis terms m (cx² + cz²).
        let quad = |k: usize, u: V| dot(u, mat(inr(k), u));
        let y5 = [c5 * sw, cw, -s5 * sw];
        let m11 = inr(0)[(1, 1)]
            + quad(1, [s2, c2, 0.0])
            + quad(2, [sb, cb, 0.0])
            + quad(3, [sw, 0.0, -cw])
            + quad(4, y5)
            + quad(5, rzt(s6, c6, y5))
            + (0..6)
                .map(|k| h[k][0] * cm[k][0] + h[k][2] * cm[k][2])
                .sum::<f64>();
        // Composites (links j..6), for j = 2..=6 (index 1..=5).
        let mut mc = [0.0; 6];
        let mut hc = [[0.0; 3]; 6];
        let mut jzc = [[0.0; 3]; 6];
        mc[5] = l[5].mass;
        hc[5] = h[5];
        jzc[5] = jz[4];
        for k in (1..5).rev() {
            mc[k] = mc[k + 1] + l[k].mass;
            hc[k] = add(hc[k + 1], h[k]);
            jzc[k] = add(jzc[k + 1], jz[k - 1]);
        }
        // Joint twists (axis w_j, v_j = point × w_j): joint 1 (y1 through the origin) and 2 (z1
        // through the origin) have v = 0; joints 2–4 share w = z1, so their rows need only the
        // z component of l_j and the x–y components of p_j.
        let v3 = [o2[1], -o2[0]];
        let v4 = [o3[1], -o3[0]];
        let v5 = cross(o4, z4);
        let v6 = cross(o5, z5);
        let mut out = Matrix6::zeros();
        out[(0, 0)] = m11;
        let mut put = |i: usize, j: usize, x: f64| {
            out[(i, j)] = x;
            out[(j, i)] = x;
        };
        // Joints 2–4: w = z1, p = m v + z1 × h, l = J z1 + h × v (v in the x–y plane).
        for (j, v) in [(1, [0.0, 0.0]), (2, v3), (3, v4)] {
            let (m, hh) = (mc[j], hc[j]);
            let p = [m * v[0] - hh[1], m * v[1] + hh[0]];
            let lj = add(
                jzc[j],
                [-hh[2] * v[1], hh[2] * v[0], hh[0] * v[1] - hh[1] * v[0]],
            );
            put(0, j, lj[1]);
            put(1, j, lj[2]);
            if j >= 2 {
                put(2, j, lj[2] + v3[0] * p[0] + v3[1] * p[1]);
            }
            if j == 3 {
                put(3, 3, lj[2] + v4[0] * p[0] + v4[1] * p[1]);
            }
        }
        // Joints 5 and 6.
        for (j, w, v, jw) in [(4, z4, v5, jz4), (5, z5, v6, jz5)] {
            let p = add(scale(v, mc[j]), cross(w, hc[j]));
            let lj = add(jw, cross(hc[j], v));
            put(0, j, lj[1]);
            put(1, j, lj[2]);
            put(2, j, lj[2] + v3[0] * p[0] + v3[1] * p[1]);
            put(3, j, lj[2] + v4[0] * p[0] + v4[1] * p[1]);
            put(4, j, dot(z4, lj) + dot(v5, p));
            if j == 5 {
                put(5, 5, dot(z5, lj) + dot(v6, p));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn ur5() -> Dynamics {
        Dynamics::from_config(&Config::preset("ur5").unwrap())
    }

    fn rand_q(rng: &mut impl Rng) -> Joints {
        std::array::from_fn(|_| rng.gen_range(-3.0..3.0))
    }

    #[test]
    fn mass_matrix_matches_rnea_columns() {
        // M's columns are RNEA with unit acceleration and no velocity or gravity: an independent
        // route to the same matrix.
        let dynm = ur5();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for _ in 0..50 {
            let q = rand_q(&mut rng);
            let m = dynm.mass_matrix(&q);
            for j in 0..6 {
                let mut e = [0.0; 6];
                e[j] = 1.0;
                let col = dynm.rnea_with_gravity(&q, &[0.0; 6], &e, &Vector3::zeros());
                for i in 0..6 {
                    assert!((m[(i, j)] - col[i]).abs() < 1e-12, "M[{i},{j}]");
                }
            }
        }
    }

    /// A UR-structured arm with full (non-diagonal) inertia tensors, off-axis centres of mass
    /// and a tilted gravity, so that every term of the specialised paths is exercised.
    fn random_ur(rng: &mut impl Rng, preset: &str) -> Dynamics {
        let cfg = Config::preset(preset).unwrap();
        let arm = Arm::from_config(&cfg);
        let links = std::array::from_fn(|_| {
            let a = Matrix3::from_fn(|_, _| rng.gen_range(-0.2..0.2));
            LinkInertia {
                mass: rng.gen_range(0.5..8.0),
                com: Vector3::from_fn(|_, _| rng.gen_range(-0.15..0.15)),
                inertia: a * a.transpose() + Matrix3::identity() * 1e-3,
            }
        });
        let g = Vector3::new(rng.gen_range(-2.0..2.0), rng.gen_range(-2.0..2.0), -9.81);
        Dynamics::new(&arm, links, g).with_payload(1.5, [0.01, -0.02, 0.05])
    }

    #[test]
    fn ur_paths_equal_general_chain() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for (name, _) in crate::config::PRESETS {
            for _ in 0..20 {
                let dynm = random_ur(&mut rng, name);
                assert!(dynm.is_ur_structure());
                for _ in 0..20 {
                    let q: Joints = std::array::from_fn(|_| rng.gen_range(-7.0..7.0));
                    let qd: Joints = std::array::from_fn(|_| rng.gen_range(-3.0..3.0));
                    let qdd: Joints = std::array::from_fn(|_| rng.gen_range(-10.0..10.0));
                    let a = dynm.rnea(&q, &qd, &qdd);
                    let b = dynm.rnea_chain(&q, &qd, &qdd, &dynm.gravity);
                    for i in 0..6 {
                        assert!(
                            (a[i] - b[i]).abs() < 1e-11 * (1.0 + b[i].abs()),
                            "{name} tau[{i}]"
                        );
                    }
                    let (ma, mb) = (dynm.mass_matrix(&q), dynm.mass_matrix_chain(&q));
                    assert!(
                        (ma - mb).amax() < 1e-12 * (1.0 + mb.amax()),
                        "{name}: {ma} vs {mb}"
                    );
                }
            }
        }
    }

    #[test]
    fn general_paths_serve_other_geometry() {
        let cfg = Config::preset("ur5").unwrap();
        let mut k = cfg.kinematics.clone();
        k.alpha[2] += 0.01;
        k.d[1] = 0.02;
        let arm = Arm::from_dh(k.d, k.a, k.alpha);
        let base = Dynamics::from_config(&cfg);
        let dynm = Dynamics::new(&arm, *base.links(), base.gravity);
        assert!(!dynm.is_ur_structure());
        let q = [0.3, -1.1, 1.4, -0.7, 0.9, 0.2];
        let m = dynm.mass_matrix(&q);
        assert_eq!(m, dynm.mass_matrix_chain(&q));
        for j in 0..6 {
            let mut e = [0.0; 6];
            e[j] = 1.0;
            let col = dynm.rnea_with_gravity(&q, &[0.0; 6], &e, &Vector3::zeros());
            for i in 0..6 {
                assert!((m[(i, j)] - col[i]).abs() < 1e-12, "M[{i},{j}]");
            }
        }
    }

    #[test]
    fn mass_matrix_is_symmetric_positive_definite() {
        for (name, _) in crate::config::PRESETS {
            let dynm = Dynamics::from_config(&Config::preset(name).unwrap())
                .with_payload(2.0, [0.0, 0.0, 0.05]);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
            for _ in 0..200 {
                let m = dynm.mass_matrix(&rand_q(&mut rng));
                assert!((m - m.transpose()).amax() < 1e-14);
                let eig = m.symmetric_eigenvalues();
                assert!(eig.min() > 0.0, "{name}: {eig}");
            }
        }
    }

    #[test]
    fn gravity_is_gradient_of_potential_energy() {
        let dynm = ur5().with_payload(3.0, [0.01, 0.02, 0.04]);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..100 {
            let q = rand_q(&mut rng);
            let g = dynm.gravity_torque(&q);
            let h = 1e-6;
            for i in 0..6 {
                let mut qp = q;
                let mut qm = q;
                qp[i] += h;
                qm[i] -= h;
                let dv = (dynm.potential_energy(&qp) - dynm.potential_energy(&qm)) / (2.0 * h);
                assert!(
                    (g[i] - dv).abs() < 1e-6,
                    "joint {i}: g = {} dV/dq = {dv}",
                    g[i]
                );
            }
        }
    }

    #[test]
    fn m_dot_minus_two_c_is_skew() {
        // With C from the Christoffel symbols, Ṁ − 2C is skew-symmetric; equivalently, for every
        // q̇: q̇ᵀ(Ṁ − 2C)q̇ = 0, i.e. q̇ᵀ C(q,q̇)q̇ = ½ q̇ᵀ Ṁ q̇. Checked with Ṁ by finite
        // differences along q̇ and C q̇ from RNEA.
        let dynm = ur5();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        for _ in 0..100 {
            let q = rand_q(&mut rng);
            let qd: Joints = std::array::from_fn(|_| rng.gen_range(-2.0..2.0));
            let h = 1e-6;
            let qp: Joints = std::array::from_fn(|i| q[i] + h * qd[i]);
            let qm: Joints = std::array::from_fn(|i| q[i] - h * qd[i]);
            let mdot = (dynm.mass_matrix(&qp) - dynm.mass_matrix(&qm)) / (2.0 * h);
            let v = nalgebra::Vector6::from_column_slice(&qd);
            let cq = nalgebra::Vector6::from_column_slice(&dynm.coriolis_torque(&q, &qd));
            let lhs = v.dot(&cq);
            let rhs = 0.5 * (v.transpose() * mdot * v)[0];
            assert!(
                (lhs - rhs).abs() < 1e-6 * (1.0 + rhs.abs()),
                "{lhs} vs {rhs}"
            );
        }
    }

    #[test]
    fn energy_is_conserved_without_forces() {
        // Unforced, undamped, with gravity: total energy stays constant over 10 s of RK4.
        let dynm = ur5().with_payload(1.0, [0.0, 0.0, 0.03]);
        let mut q: Joints = [0.2, -1.0, 1.2, -0.5, 0.8, 0.1];
        let mut qd: Joints = [0.3, -0.2, 0.4, 0.5, -0.6, 0.2];
        let e0 = dynm.kinetic_energy(&q, &qd) + dynm.potential_energy(&q);
        let dt = 2.5e-4;
        let zero = [0.0; 6];
        let f = |q: &Joints, qd: &Joints| dynm.forward(q, qd, &zero);
        for _ in 0..(10.0 / dt) as usize {
            let add = |a: &Joints, b: &Joints, s: f64| -> Joints {
                std::array::from_fn(|i| a[i] + s * b[i])
            };
            let k1v = f(&q, &qd);
            let k1q = qd;
            let (q2, v2) = (add(&q, &k1q, dt / 2.0), add(&qd, &k1v, dt / 2.0));
            let k2v = f(&q2, &v2);
            let k2q = v2;
            let (q3, v3) = (add(&q, &k2q, dt / 2.0), add(&qd, &k2v, dt / 2.0));
            let k3v = f(&q3, &v3);
            let k3q = v3;
            let (q4, v4) = (add(&q, &k3q, dt), add(&qd, &k3v, dt));
            let k4v = f(&q4, &v4);
            let k4q = v4;
            for i in 0..6 {
                q[i] += dt / 6.0 * (k1q[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i]);
                qd[i] += dt / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]);
            }
        }
        let e1 = dynm.kinetic_energy(&q, &qd) + dynm.potential_energy(&q);
        // Energy relative to the state's own scale (|PE| + KE), since PE's zero is arbitrary.
        let scale = dynm
            .potential_energy(&[0.2, -1.0, 1.2, -0.5, 0.8, 0.1])
            .abs()
            + dynm.kinetic_energy(
                &[0.2, -1.0, 1.2, -0.5, 0.8, 0.1],
                &[0.3, -0.2, 0.4, 0.5, -0.6, 0.2],
            );
        assert!(((e1 - e0) / scale).abs() < 1e-6, "e0 = {e0}, e1 = {e1}");
    }

    #[test]
    fn static_gravity_of_stretched_arm() {
        // Arm horizontal along −x (q = 0): shoulder torque is Σ m·g·(lever arm), computed by hand
        // from the link masses and COM positions, for links 2..6 about joint 2's axis (−y).
        let cfg = Config::preset("ur5").unwrap();
        let dynm = Dynamics::from_config(&cfg);
        let g = dynm.gravity_torque(&[0.0; 6]);
        // Joint 2 axis is z1 = [0, −1, 0] at q1 = 0; torque = −(Σ m x) g about −y ... compute
        // lever arms from FK frames instead of by hand to stay independent of RNEA.
        let arm = Arm::from_config(&cfg);
        let fr = arm.frames(&[0.0; 6]);
        let mut t = 0.0;
        for i in 1..6 {
            let c = fr[i + 1].translation + fr[i + 1].rotation * Vector3::from(cfg.links[i].com);
            let r = c - fr[1].translation;
            let force = Vector3::new(0.0, 0.0, -9.81 * cfg.links[i].mass);
            t += r.cross(&force).dot(&fr[1].rotation.column(2).into_owned());
        }
        // g(q) is the torque the motors must supply: minus the gravity moment.
        assert!((g[1] + t).abs() < 1e-10, "{} vs {}", g[1], -t);
    }
}
