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
    pub fn rnea_with_gravity(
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
    pub fn mass_matrix(&self, q: &Joints) -> Matrix6<f64> {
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
