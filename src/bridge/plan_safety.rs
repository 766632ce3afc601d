//! The drives' own supervision limits, appended to each drive's boot plan: the second line of
//! defence behind the bridge's `supervisor` (a drive that clamps a bad target or faults on a
//! following error does so even when the bridge or the bus has failed).
//!
//! - 0x6065/0x6066 following error window and time out: `safety.following_error_window_rad`
//!   (link side, in motor counts) and `following_error_time_ms` — CiA 402 supervises it in the
//!   position modes (CSP here), with EMCY 0x8611;
//! - 0x607D:01/02 software position limits: the joint's `position_limits` widened by
//!   `safety.drive_position_margin_rad` (motor counts, θ = q + τ/K lies within that margin);
//! - 0x607F max profile velocity (motor counts/s) and 0x6080 max motor speed (rpm): the
//!   joint's speed limit, `velocity_limit + safety.speed_tolerance_rad_s`, rounded down.
//!
//! Every object here is optional for a drive described by its EDS (a drive without one gets
//! nothing written for it); urcan's emulated drive has them all.

use super::plan::{DriveSetup, SdoStep};
use crate::canopen::cia402::objects as o402;
use crate::config::Config;
use crate::units::DriveScaling;

/// The writes of joint `j`'s safety objects (read back with the rest of the plan).
pub fn safety_steps(cfg: &Config, j: usize, _setup: &DriveSetup) -> Vec<SdoStep> {
    let joint = &cfg.joints[j];
    let s = &cfg.safety;
    let sc = DriveScaling::of_joint(joint);
    let w = |index: u16, sub: u8, data: &[u8]| SdoStep::Write {
        index,
        sub,
        data: data.to_vec(),
    };
    let margin = s.drive_position_margin_rad;
    let speed = joint.velocity_limit + s.speed_tolerance_rad_s;
    let time_ms = u16::try_from(s.following_error_time_ms).unwrap_or(u16::MAX);
    vec![
        w(
            o402::FOLLOWING_ERROR_WINDOW,
            0,
            &sc.window_to_counts(s.following_error_window_rad)
                .to_le_bytes(),
        ),
        w(o402::FOLLOWING_ERROR_TIMEOUT, 0, &time_ms.to_le_bytes()),
        w(
            o402::SOFTWARE_POSITION_LIMIT,
            1,
            &sc.theta_to_counts(joint.position_limits[0] - margin)
                .to_le_bytes(),
        ),
        w(
            o402::SOFTWARE_POSITION_LIMIT,
            2,
            &sc.theta_to_counts(joint.position_limits[1] + margin)
                .to_le_bytes(),
        ),
        w(
            o402::MAX_PROFILE_VELOCITY,
            0,
            &sc.speed_to_counts_per_s(speed).to_le_bytes(),
        ),
        w(
            o402::MAX_MOTOR_SPEED,
            0,
            &sc.speed_to_motor_rpm(speed).to_le_bytes(),
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ur5_limits_in_drive_units() {
        let cfg = Config::preset("ur5").unwrap();
        let steps = safety_steps(&cfg, 1, &DriveSetup::cst());
        let get = |i: u16, s: u8| {
            steps
                .iter()
                .find_map(|st| match st {
                    SdoStep::Write { index, sub, data } if *index == i && *sub == s => {
                        Some(data.clone())
                    }
                    _ => None,
                })
                .unwrap()
        };
        let u32_of = |d: Vec<u8>| u32::from_le_bytes(d.try_into().unwrap());
        let i32_of = |d: Vec<u8>| i32::from_le_bytes(d.try_into().unwrap());
        // 0.5 rad link = 0.5 · 101 / 2π · 131072 counts.
        assert_eq!(u32_of(get(0x6065, 0)), 1_053_468);
        assert_eq!(get(0x6066, 0), 20u16.to_le_bytes());
        // ±(2π + 0.05) rad.
        assert_eq!(i32_of(get(0x607D, 1)), -13_343_619);
        assert_eq!(i32_of(get(0x607D, 2)), 13_343_619);
        // 3.141593 + 0.2 rad/s: 7 040 524 counts/s, 3 222 rpm at the motor.
        assert_eq!(u32_of(get(0x607F, 0)), 7_040_524);
        assert_eq!(u32_of(get(0x6080, 0)), 3_222);
    }
}
