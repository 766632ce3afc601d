//! The cycle codec: the drives' TPDO1s → one [`Measured`] in SI units, and the controller's
//! [`DriveCommand`] → RPDO1/RPDO2 in drive units, saturated to each joint's limit. Every unit
//! conversion goes through [`crate::units::DriveScaling`]; nothing here knows about phases.

use crate::bridge::pdo_map::{rpdo1, rpdo2, Tpdo1};
use crate::canopen::CanFrame;
use crate::units::DriveScaling;
use serde::Serialize;

/// Measurements of one cycle in SI units, as decoded from the drives' TPDO1.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Measured {
    /// Motor angle in link units θ = motor angle / N, rad.
    pub theta: [f64; 6],
    /// q-axis current, A.
    pub isq: [f64; 6],
    /// Motor torque τm = 1.5·np·Ψf·isq, N·m (motor side).
    pub tau_m: [f64; 6],
    /// Joint torque from the drive's sensor, N·m (link side).
    pub tau: [f64; 6],
    /// Which joints delivered fresh data this cycle.
    pub fresh: [bool; 6],
}

/// What the controller asks of the drives this cycle (link-side SI).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DriveCommand {
    /// CST target torque, N·m link side (τm·N, or τd when the drive's torque loop is on).
    pub torque: [f64; 6],
    /// CSP: target motor angle in link units, rad; and the torque offset, N·m.
    pub position: Option<([f64; 6], [f64; 6])>,
}

/// Builds a cycle's measurement from each joint's latest TPDO1 (`None` until every joint has
/// reported once); `fresh` says which arrived this cycle.
pub fn measure(
    tpdos: &[Option<Tpdo1>],
    fresh: &[bool],
    scaling: &[DriveScaling],
) -> Option<Measured> {
    let mut m = Measured::default();
    for j in 0..6.min(tpdos.len()) {
        let t = tpdos[j]?;
        let s = &scaling[j];
        m.theta[j] = s.counts_to_theta(t.position);
        m.isq[j] = s.permille_to_current(t.current);
        m.tau_m[j] = s.motor.motor_torque(m.isq[j]);
        m.tau[j] = DriveScaling::sensor_to_joint_torque(t.joint_torque);
        m.fresh[j] = fresh[j];
    }
    Some(m)
}

/// One joint's RPDO for this cycle: RPDO1 (controlword, target torque) in CST, RPDO2
/// (controlword, target position, torque offset) in CSP (`csp`). Torques are clamped to `limit`
/// (the drive enforces 0x6072 too); a non-finite torque becomes 0 and a missing or non-finite
/// position the measured one. `quiet` sends zero torque whatever the command (the fault
/// reaction owns the arm).
#[allow(clippy::too_many_arguments)]
pub fn encode_targets(
    node: u8,
    controlword: u16,
    j: usize,
    csp: bool,
    cmd: &DriveCommand,
    measured: &Measured,
    limit: f64,
    scaling: &DriveScaling,
    quiet: bool,
) -> CanFrame {
    let clamp = |x: f64| {
        if quiet || !x.is_finite() {
            0.0
        } else {
            x.clamp(-limit, limit)
        }
    };
    if !csp {
        return rpdo1(
            node,
            controlword,
            torque_permille(scaling, clamp(cmd.torque[j]), limit),
        );
    }
    let (p, off) = match cmd.position {
        Some((pos, off)) if pos[j].is_finite() => (pos[j], off[j]),
        Some((_, off)) => (measured.theta[j], off[j]),
        None => (measured.theta[j], 0.0),
    };
    rpdo2(
        node,
        controlword,
        scaling.theta_to_counts(p),
        torque_permille(scaling, clamp(off), limit),
    )
}

/// A torque already clamped to `limit` (N·m) → the RPDO's per mille of rated motor torque,
/// held within the limit's per mille rounded down (0x6072's). Rounding alone could command one
/// per mille above the limit (150 N·m is 2062.6 per mille: a clamped -150 N·m rounded to -2063,
/// seen on the wire during a bus flood).
fn torque_permille(scaling: &DriveScaling, tau: f64, limit: f64) -> i16 {
    let max = i16::try_from(scaling.max_torque_permille(limit)).unwrap_or(i16::MAX);
    scaling.link_torque_to_permille(tau).clamp(-max, max)
}

/// The RPDO that disables a drive (controlword Disable voltage, zero torque; in CSP the
/// position target is the measured one, so nothing jumps should the drive still act on it).
pub fn disable_frame(
    node: u8,
    j: usize,
    csp: bool,
    measured: &Measured,
    scaling: &DriveScaling,
) -> CanFrame {
    encode_targets(
        node,
        crate::canopen::cia402::word::controlword::CMD_DISABLE_VOLTAGE,
        j,
        csp,
        &DriveCommand::default(),
        measured,
        0.0,
        scaling,
        true,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A command at (and beyond) each joint's limit, in either direction, encodes to at most the
    /// limit's per mille rounded down, CST and CSP alike.
    #[test]
    fn a_torque_at_the_limit_never_encodes_above_it() {
        let cfg = crate::config::Config::preset("ur5").unwrap();
        for (j, joint) in cfg.joints.iter().enumerate() {
            let s = DriveScaling::of_joint(joint);
            let max = i32::from(s.max_torque_permille(joint.torque_limit));
            for tau in [joint.torque_limit, -joint.torque_limit, 1e9, -1e9] {
                let mut cmd = DriveCommand::default();
                cmd.torque[j] = tau;
                let m = Measured::default();
                let f = encode_targets(1, 0x0F, j, false, &cmd, &m, joint.torque_limit, &s, false);
                let pm = i32::from(i16::from_le_bytes([f.data()[2], f.data()[3]]));
                assert!(pm.abs() <= max, "joint {j}: {tau} N*m -> {pm}, limit {max}");
                cmd.position = Some(([0.0; 6], cmd.torque));
                let f = encode_targets(1, 0x0F, j, true, &cmd, &m, joint.torque_limit, &s, false);
                let d = f.data();
                let pm = i32::from(i16::from_le_bytes([d[d.len() - 2], d[d.len() - 1]]));
                assert!(
                    pm.abs() <= max,
                    "joint {j} CSP: {tau} N*m -> {pm}, limit {max}"
                );
            }
            // At the limit itself the command is the limit's per mille, not less.
            let mut cmd = DriveCommand::default();
            cmd.torque[j] = -joint.torque_limit;
            let f = encode_targets(
                1,
                0x0F,
                j,
                false,
                &cmd,
                &Measured::default(),
                joint.torque_limit,
                &s,
                false,
            );
            assert_eq!(
                i32::from(i16::from_le_bytes([f.data()[2], f.data()[3]])),
                -max
            );
        }
    }
}
