//! The cycle codec: the drives' TPDO1s → one [`Measured`] in SI units, and the controller's
//! [`DriveCommand`] → each drive's RPDO in drive units, saturated to each joint's limit, both
//! by the drive's [`crate::bridge::layout`] (what its PDOs carry). Every unit conversion goes
//! through [`crate::units::DriveScaling`]; nothing here knows about phases.

use crate::bridge::layout::{RxLayout, TxLayout, TxSample};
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
    /// Joint torque from the drive's sensor, N·m (link side); 0 for a joint without one.
    pub tau: [f64; 6],
    /// Which joints delivered fresh data this cycle.
    pub fresh: [bool; 6],
    /// Which joints have a joint-torque sensor in their TPDO. Without one `tau` is 0, so the
    /// estimator's link angle q = θ − τ/K is the motor angle: a motor-side estimate (N·τm)
    /// would carry friction and the rotor's acceleration into the link angle.
    pub torque_sensor: [bool; 6],
    /// Which joints' torque sensors read the end of their range this cycle (saturated: the
    /// joint's torque lies beyond what the sensor measures, so `tau` is not the torque).
    pub torque_saturated: [bool; 6],
    /// Velocity actual 0x606C in link units (motor velocity / N), rad/s, where mapped.
    pub velocity: [Option<f64>; 6],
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
/// reported once); `fresh` says which arrived this cycle, `layouts` what each drive's TPDO1
/// carries. Current comes from 0x6078, else from torque actual 0x6077 through the motor law,
/// else it is 0 (a drive that reports neither: the controllers that use τm see none).
pub fn measure(
    tpdos: &[Option<TxSample>],
    fresh: &[bool],
    scaling: &[DriveScaling],
    layouts: &[TxLayout],
) -> Option<Measured> {
    let mut m = Measured::default();
    for j in 0..6.min(tpdos.len()) {
        let t = tpdos[j]?;
        let s = &scaling[j];
        m.theta[j] = s.counts_to_theta(t.position);
        match (t.current, t.torque_actual) {
            (Some(c), _) => {
                m.isq[j] = s.permille_to_current(c);
                m.tau_m[j] = s.motor.motor_torque(m.isq[j]);
            }
            (None, Some(pm)) => {
                m.tau_m[j] = s.permille_to_motor_torque(pm);
                m.isq[j] = s.motor.current_for_motor_torque(m.tau_m[j]);
            }
            (None, None) => {}
        }
        if let (Some(raw), Some((field, scale))) = (t.joint_torque, layouts[j].joint_torque) {
            m.tau[j] = DriveScaling::raw_to_joint_torque(raw, scale);
            m.torque_sensor[j] = true;
            m.torque_saturated[j] = field.at_range_end(raw);
        }
        m.velocity[j] = t.velocity.map(|v| s.counts_per_s_to_omega(v));
        m.fresh[j] = fresh[j];
    }
    Some(m)
}

/// One joint's RPDO for this cycle by its layout `rx`: controlword and target torque in CST;
/// controlword, target position and (where the drive has it) torque offset in CSP. Torques
/// are clamped to `limit` (the drive enforces 0x6072 too); a non-finite torque becomes 0 and a
/// missing or non-finite position the measured one. `quiet` sends zero torque whatever the
/// command (the fault reaction owns the arm).
#[allow(clippy::too_many_arguments)]
pub fn encode_targets(
    node: u8,
    controlword: u16,
    j: usize,
    rx: &RxLayout,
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
    if !rx.csp() {
        return rx.encode(
            node,
            controlword,
            torque_permille(scaling, clamp(cmd.torque[j]), limit),
            0,
            0,
        );
    }
    let (p, off) = match cmd.position {
        Some((pos, off)) if pos[j].is_finite() => (pos[j], off[j]),
        Some((_, off)) => (measured.theta[j], off[j]),
        None => (measured.theta[j], 0.0),
    };
    rx.encode(
        node,
        controlword,
        0,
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
    rx: &RxLayout,
    measured: &Measured,
    scaling: &DriveScaling,
) -> CanFrame {
    encode_targets(
        node,
        crate::canopen::cia402::word::controlword::CMD_DISABLE_VOLTAGE,
        j,
        rx,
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
        let (cst, csp) = (
            crate::bridge::layout::CycleLayout::urcan(false).rx,
            crate::bridge::layout::CycleLayout::urcan(true).rx,
        );
        for (j, joint) in cfg.joints.iter().enumerate() {
            let s = DriveScaling::of_joint(joint);
            let max = i32::from(s.max_torque_permille(joint.torque_limit));
            for tau in [joint.torque_limit, -joint.torque_limit, 1e9, -1e9] {
                let mut cmd = DriveCommand::default();
                cmd.torque[j] = tau;
                let m = Measured::default();
                let f = encode_targets(1, 0x0F, j, &cst, &cmd, &m, joint.torque_limit, &s, false);
                let pm = i32::from(i16::from_le_bytes([f.data()[2], f.data()[3]]));
                assert!(pm.abs() <= max, "joint {j}: {tau} N*m -> {pm}, limit {max}");
                cmd.position = Some(([0.0; 6], cmd.torque));
                let f = encode_targets(1, 0x0F, j, &csp, &cmd, &m, joint.torque_limit, &s, false);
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
                &cst,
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
