//! Eq. 17 of Li, Wang & Cao (2018; docs/control.md), per joint: the one implementation of the composite
//! (singular-perturbation) law, used by `sp` (slow part in the bridge, fast part in the drive's
//! torque loop), `sp-central` (both in the bridge), `sp-drive` (both in the drive) and the tests.
//!
//! ```text
//! slow:  τd = Kp·(q_d − q) + Kd·(q̇_d − q̇) + τ_ff          (τ_ff: g(q), or the rigid feed-forward)
//! fast:  τm = τd − Kτ·(τ − τd) − ε·Dτ·τ̇                     (N·τm, link side)
//! link:  q = θ − τ/K                                          (the spring, from θ and τ)
//! ```
//!
//! All torques are link side; ε·Dτ is stored as one number (see `config::control`).

/// Gains of eq. 17 for one joint.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Eq17 {
    /// Slow-part stiffness on the link angle, N·m/rad.
    pub kp: f64,
    /// Slow-part damping, N·m·s/rad.
    pub kd: f64,
    /// Torque feedback gain Kτ.
    pub k_tau: f64,
    /// Torque-rate damping ε·Dτ, s.
    pub d_tau: f64,
}

/// The fast part: the motor torque for a desired joint torque `tau_d` given the measured
/// joint torque `tau` and its rate `tau_dot`.
#[inline]
pub fn fast(tau_d: f64, tau: f64, tau_dot: f64, k_tau: f64, d_tau: f64) -> f64 {
    tau_d - k_tau * (tau - tau_d) - d_tau * tau_dot
}

/// The slow part: a PD on the link-angle error plus the feed-forward torque.
#[inline]
pub fn slow(kp: f64, kd: f64, e: f64, e_dot: f64, ff: f64) -> f64 {
    kp * e + kd * e_dot + ff
}

/// The link angle from the motor angle and the joint torque: q = θ − τ/K.
#[inline]
pub fn link_angle(theta: f64, tau: f64, stiffness: f64) -> f64 {
    theta - tau / stiffness
}

impl Eq17 {
    /// The slow part τd.
    #[inline]
    pub fn slow(&self, e: f64, e_dot: f64, ff: f64) -> f64 {
        slow(self.kp, self.kd, e, e_dot, ff)
    }

    /// The fast part for a given τd.
    #[inline]
    pub fn fast(&self, tau_d: f64, tau: f64, tau_dot: f64) -> f64 {
        fast(tau_d, tau, tau_dot, self.k_tau, self.d_tau)
    }

    /// The whole law: τd (clamped to ±`limit`, what the joint may carry) and then the motor
    /// torque. Returns (τd, τm).
    #[inline]
    pub fn torque(
        &self,
        e: f64,
        e_dot: f64,
        ff: f64,
        tau: f64,
        tau_dot: f64,
        limit: f64,
    ) -> (f64, f64) {
        let td = self.slow(e, e_dot, ff).clamp(-limit, limit);
        (td, self.fast(td, tau, tau_dot))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_part_signs_and_fixed_point() {
        // At τ = τd and τ̇ = 0 the motor torque is τd: the fast part only acts on the error.
        assert_eq!(fast(10.0, 10.0, 0.0, 3.0, 0.01), 10.0);
        // τ below τd: push harder, by Kτ times the error.
        assert_eq!(fast(10.0, 8.0, 0.0, 3.0, 0.0), 16.0);
        // A rising τ is damped.
        assert!(fast(10.0, 10.0, 100.0, 0.0, 0.01) < 10.0);
    }

    #[test]
    fn whole_law_clamps_the_desired_torque() {
        let l = Eq17 {
            kp: 1000.0,
            kd: 10.0,
            k_tau: 1.0,
            d_tau: 0.0,
        };
        let (td, tm) = l.torque(1.0, 0.0, 0.0, 0.0, 0.0, 150.0);
        assert_eq!(td, 150.0);
        assert_eq!(tm, 300.0);
        assert_eq!(link_angle(1.0, 500.0, 5e4), 1.0 - 0.01);
    }
}
