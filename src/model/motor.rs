//! The motor law of a PMSM with field-oriented control, and the gear: the one place where q-axis
//! current, motor torque and link torque are converted into each other.
//!
//! With the d-axis current held at zero, the electromagnetic torque of a surface PMSM is
//! τm = 1.5 · np · Ψf · isq (amplitude-invariant Park transform, isq in peak amps). The harmonic
//! drive multiplies it by the ratio N on the link side (losses are modelled as friction elsewhere).

/// Torque constant kt = 1.5·np·Ψf in N·m per (peak) amp.
pub fn torque_constant(pole_pairs: u32, flux_linkage: f64) -> f64 {
    1.5 * pole_pairs as f64 * flux_linkage
}

/// A motor's electrical constants and gear, enough to convert between current and torque.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorLaw {
    /// Torque constant kt, N·m/A.
    pub kt: f64,
    /// Gear ratio N.
    pub gear_ratio: f64,
}

impl MotorLaw {
    /// From pole pairs, flux linkage and gear ratio.
    pub fn new(pole_pairs: u32, flux_linkage: f64, gear_ratio: f64) -> Self {
        Self {
            kt: torque_constant(pole_pairs, flux_linkage),
            gear_ratio,
        }
    }

    /// From one joint of the configuration.
    pub fn of_joint(j: &crate::config::Joint) -> Self {
        Self::new(j.pole_pairs, j.flux_linkage, j.gear_ratio)
    }

    /// Motor (rotor) torque from q-axis current: τm = 1.5·np·Ψf·isq.
    pub fn motor_torque(&self, isq: f64) -> f64 {
        self.kt * isq
    }

    /// q-axis current that produces a motor torque.
    pub fn current_for_motor_torque(&self, tau_m: f64) -> f64 {
        tau_m / self.kt
    }

    /// Link-side torque of a motor torque through the gear: N·τm.
    pub fn link_torque(&self, tau_m: f64) -> f64 {
        self.gear_ratio * tau_m
    }

    /// Motor torque needed for a link-side torque.
    pub fn motor_torque_for_link(&self, tau_link: f64) -> f64 {
        tau_link / self.gear_ratio
    }

    /// Link-side torque from q-axis current: N·1.5·np·Ψf·isq.
    pub fn link_torque_from_current(&self, isq: f64) -> f64 {
        self.link_torque(self.motor_torque(isq))
    }

    /// q-axis current for a link-side torque.
    pub fn current_for_link_torque(&self, tau_link: f64) -> f64 {
        self.current_for_motor_torque(self.motor_torque_for_link(tau_link))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn motor_law_matches_formula() {
        // np = 10, Ψf = 6 mWb: kt = 0.09 N·m/A; 8 A → 0.72 N·m; ×101 → 72.72 N·m.
        let m = MotorLaw::new(10, 0.006, 101.0);
        assert!((m.kt - 0.09).abs() < 1e-15);
        assert!((m.motor_torque(8.0) - 0.72).abs() < 1e-12);
        assert!((m.link_torque_from_current(8.0) - 72.72).abs() < 1e-9);
    }

    #[test]
    fn inverses_round_trip() {
        let m = MotorLaw::new(7, 0.0043, 121.0);
        for i in [-20.0, -1.5, 0.0, 0.3, 17.0] {
            assert!((m.current_for_link_torque(m.link_torque_from_current(i)) - i).abs() < 1e-12);
            assert!((m.current_for_motor_torque(m.motor_torque(i)) - i).abs() < 1e-12);
        }
    }
}
