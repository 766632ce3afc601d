//! The `[safety]` table: what the bridge's supervisor (`bridge::supervisor`) and the drives'
//! own limits (0x6065/0x6066, 0x607D, 0x607F/0x6080, written at boot) hold the arm to.
//!
//! Every check is always on: validation refuses a value that would switch one off (a zero or
//! non-finite window, a bound wider than the joint can ever move), because an arm that no
//! longer follows, leaves its range, overspeeds or believes a broken torque sensor must stop.
//! The defaults are what a UR5 ships with where UR publishes a figure (its joint speed limit
//! of 191 °/s is the 180 °/s joint speed plus `speed_tolerance_rad_s`; its position range is the
//! joints' ±2π) and urcan's choice, with the reason, where it does not.

use serde::{Deserialize, Serialize};

/// Supervision limits (`[safety]`); each key's doc says what it bounds and why its default.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Following error: while the master commands motion (running, jogging, moves, the stop's
    /// hold), a joint farther than this from its reference, rad, for `following_error_time_ms`
    /// faults the arm ("position deviates from path"). 0.5 rad is the tuner's divergence
    /// bound: no gains it accepts come near it; the jog's lag bound (0.05 rad) is the fine one.
    /// Also written to the drives' 0x6065 (in motor counts).
    pub following_error_window_rad: f64,
    /// How long a following error beyond the window is tolerated, ms (0x6066's meaning): an
    /// impulse the arm rides out within this is not a fault.
    pub following_error_time_ms: u32,
    /// The drives' software position limits (0x607D:01/02) lie this far outside the joints'
    /// `position_limits`, rad: the bridge stops at the joint limit, the drive clamps a target
    /// only if the bridge did not.
    pub drive_position_margin_rad: f64,
    /// A joint's speed limit is its `velocity_limit` plus this, rad/s (0.2 rad/s = 11.5 °/s:
    /// UR's 191 °/s over its 180 °/s joints). The drives get the same limit in 0x607F/0x6080.
    pub speed_tolerance_rad_s: f64,
    /// Low-pass cutoff of the supervised joint speed, Hz (over the estimator's own filter):
    /// one noisy sample is not an overspeed.
    pub speed_filter_hz: f64,
    /// How long the filtered speed may stay over the limit, ms.
    pub speed_time_ms: u32,
    /// Torque-sensor plausibility: the sensor's joint torque against the motor side (N·τm from
    /// the current, less the rotor's B·θ̈ and friction, through a momentum observer) may
    /// disagree by this fraction of the joint's `torque_limit` (0.1: 15 N·m on a 150 N·m joint),
    /// for `torque_sensor_time_ms`. Far above sensor noise and friction the model lacks.
    pub torque_sensor_bound_fraction: f64,
    /// How long the torque disagreement may stay beyond the bound, ms.
    pub torque_sensor_time_ms: u32,
    /// Bandwidth of the torque-sensor observer, Hz: the residual follows a sensor fault with
    /// this time constant and averages noise above it.
    pub torque_sensor_observer_hz: f64,
    /// Standstill: while the arm is held (the stop's quick stop and its end, a disabled arm on
    /// its brakes) a link that moves farther than this from where the hold began, rad, for
    /// `standstill_time_ms` faults (a slipping brake, a drive that lets go).
    pub standstill_window_rad: f64,
    /// How long a standstill violation is tolerated, ms.
    pub standstill_time_ms: u32,
    /// While stopping, the bridge commands at most this fraction of each joint's torque limit
    /// (the hold needs its gravity torque, not the full limit a collision could use).
    pub stop_torque_limit_fraction: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            following_error_window_rad: 0.5,
            following_error_time_ms: 20,
            drive_position_margin_rad: 0.05,
            speed_tolerance_rad_s: 0.2,
            speed_filter_hz: 20.0,
            speed_time_ms: 10,
            torque_sensor_bound_fraction: 0.1,
            torque_sensor_time_ms: 20,
            torque_sensor_observer_hz: 8.0,
            standstill_window_rad: 0.05,
            standstill_time_ms: 20,
            stop_torque_limit_fraction: 0.8,
        }
    }
}

/// The longest any supervision timer may be, ms: a check that waits longer is switched off in
/// all but name.
pub const MAX_TIME_MS: u32 = 1000;

/// Why a `[safety]` value is refused: (key without the table, value, reason).
pub type SafetyError = (&'static str, f64, &'static str);

impl SafetyConfig {
    /// Range checks of every key (the joint-dependent ones are in `config::validate`).
    pub fn check(&self) -> Result<(), SafetyError> {
        let pi = std::f64::consts::PI;
        for (key, v, lo, hi, why) in [
            (
                "following_error_window_rad",
                self.following_error_window_rad,
                0.0,
                pi,
                "must lie in (0, pi] rad: following-error supervision cannot be switched off",
            ),
            (
                "drive_position_margin_rad",
                self.drive_position_margin_rad,
                0.0,
                0.5,
                "must lie in (0, 0.5] rad beyond the joint limits",
            ),
            (
                "speed_tolerance_rad_s",
                self.speed_tolerance_rad_s,
                0.0,
                1.0,
                "must lie in (0, 1] rad/s over the joint's velocity_limit",
            ),
            (
                "speed_filter_hz",
                self.speed_filter_hz,
                0.0,
                1000.0,
                "must lie in (0, 1000] Hz",
            ),
            (
                "torque_sensor_bound_fraction",
                self.torque_sensor_bound_fraction,
                0.0,
                0.5,
                "must lie in (0, 0.5] of the torque limit: torque-sensor plausibility cannot be switched off",
            ),
            (
                "torque_sensor_observer_hz",
                self.torque_sensor_observer_hz,
                0.0,
                100.0,
                "must lie in (0, 100] Hz",
            ),
            (
                "standstill_window_rad",
                self.standstill_window_rad,
                0.0,
                0.5,
                "must lie in (0, 0.5] rad: standstill supervision cannot be switched off",
            ),
            (
                "stop_torque_limit_fraction",
                self.stop_torque_limit_fraction,
                0.0,
                1.0,
                "must lie in (0, 1] of the torque limit",
            ),
        ] {
            if !(v.is_finite() && v > lo && v <= hi) {
                return Err((key, v, why));
            }
        }
        for (key, v) in [
            ("following_error_time_ms", self.following_error_time_ms),
            ("speed_time_ms", self.speed_time_ms),
            ("torque_sensor_time_ms", self.torque_sensor_time_ms),
            ("standstill_time_ms", self.standstill_time_ms),
        ] {
            if v > MAX_TIME_MS {
                return Err((
                    key,
                    f64::from(v),
                    "must be 0..=1000 ms: a longer timer switches the check off in all but name",
                ));
            }
        }
        Ok(())
    }
}
