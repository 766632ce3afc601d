//! The `[jog]` table: limits and singularity thresholds of jogging, as data. The jog engine
//! (`control::jog`) reads them; they live here so that the configuration schema depends on
//! nothing else of urcan's.

use serde::{Deserialize, Serialize};

/// A `[jog]` value out of its range: the field, the value and the rule it breaks.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("jog limit {field} = {value} {reason}")]
pub struct LimitError {
    /// Field of [`JogLimits`], e.g. `tcp_speed`.
    pub field: &'static str,
    /// The value.
    pub value: f64,
    /// The rule, e.g. "must be a finite number > 0".
    pub reason: &'static str,
}

/// Limits and thresholds of jogging. Deserialisable with defaults (a `[jog]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct JogLimits {
    /// Largest TCP linear speed a twist may ask for, m/s (0.25: ISO 10218-1 reduced speed).
    pub tcp_speed: f64,
    /// Largest angular speed a twist may ask for, rad/s.
    pub angular_speed: f64,
    /// TCP linear acceleration bound of the ramps, m/s².
    pub linear_acceleration: f64,
    /// Angular acceleration bound of the ramps, rad/s².
    pub angular_acceleration: f64,
    /// Fraction (0, 1] of each joint's configured velocity limit jogging may use.
    pub joint_velocity_fraction: f64,
    /// Fraction (0, 1] of each joint's configured acceleration limit jogging may use.
    pub joint_acceleration_fraction: f64,
    /// Dead-man: with no new input for this long (controller time), decelerate to rest, s
    /// (0.1: MoveIt Servo's `incoming_command_timeout`).
    pub input_timeout: f64,
    /// Jogging stops this far inside each joint's position limits, rad.
    pub joint_limit_margin: f64,
    /// Optional TCP box in the base frame, `[[xmin, xmax], [ymin, ymax], [zmin, zmax]]`, m.
    pub workspace: Option<[[f64; 2]; 3]>,
    /// Largest |commanded q − measured q| on any joint before the command waits, rad.
    pub lag_bound: f64,
    /// |sin q5| below which a Cartesian jog slows down.
    pub wrist_approach: f64,
    /// |sin q5| at which a Cartesian jog has stopped.
    pub wrist_stop: f64,
    /// |sin q3| below which a Cartesian jog slows down.
    pub elbow_approach: f64,
    /// |sin q3| at which a Cartesian jog has stopped.
    pub elbow_stop: f64,
    /// Wrist-centre distance (m) below which a Cartesian jog slows down.
    pub shoulder_approach: f64,
    /// Wrist-centre distance (m) at which a Cartesian jog has stopped.
    pub shoulder_stop: f64,
    /// Jacobian condition number above which a Cartesian jog slows down.
    pub condition_approach: f64,
    /// Jacobian condition number at which a Cartesian jog has stopped.
    pub condition_stop: f64,
}

impl Default for JogLimits {
    fn default() -> Self {
        Self {
            tcp_speed: 0.25,
            angular_speed: 1.0,
            linear_acceleration: 1.0,
            angular_acceleration: 4.0,
            joint_velocity_fraction: 0.5,
            joint_acceleration_fraction: 0.5,
            input_timeout: 0.1,
            joint_limit_margin: 0.05,
            workspace: None,
            lag_bound: 0.05,
            // ~14° and ~3° from the singular angle: UR's controller warns in about this band.
            wrist_approach: 0.25,
            wrist_stop: 0.05,
            elbow_approach: 0.25,
            elbow_stop: 0.05,
            shoulder_approach: 0.15,
            shoulder_stop: 0.05,
            // The named measures act first on the UR structure (the UR5 is at 200-240 at
            // |sin q5| or |sin q3| = 0.05, ~8 at the comfortable pose); the condition number is
            // the backstop for combinations of them.
            condition_approach: 150.0,
            condition_stop: 400.0,
        }
    }
}

impl JogLimits {
    /// Checks every number: finite, positive where it must be, stop thresholds inside the
    /// approach thresholds, a workspace box with min < max.
    pub fn validate(&self) -> Result<(), LimitError> {
        let bad = |field: &'static str, value: f64, reason: &'static str| {
            Err(LimitError {
                field,
                value,
                reason,
            })
        };
        let positive = [
            ("tcp_speed", self.tcp_speed),
            ("angular_speed", self.angular_speed),
            ("linear_acceleration", self.linear_acceleration),
            ("angular_acceleration", self.angular_acceleration),
            ("input_timeout", self.input_timeout),
            ("lag_bound", self.lag_bound),
            ("wrist_stop", self.wrist_stop),
            ("elbow_stop", self.elbow_stop),
            ("shoulder_stop", self.shoulder_stop),
        ];
        for (f, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(f, v, "must be a finite number > 0");
            }
        }
        for (f, v) in [
            ("joint_velocity_fraction", self.joint_velocity_fraction),
            (
                "joint_acceleration_fraction",
                self.joint_acceleration_fraction,
            ),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 1.0) {
                return bad(f, v, "must be in (0, 1]");
            }
        }
        if !(self.joint_limit_margin.is_finite() && self.joint_limit_margin >= 0.0) {
            return bad(
                "joint_limit_margin",
                self.joint_limit_margin,
                "must be a finite number >= 0",
            );
        }
        for (f, approach, stop, max) in [
            ("wrist_approach", self.wrist_approach, self.wrist_stop, 1.0),
            ("elbow_approach", self.elbow_approach, self.elbow_stop, 1.0),
            (
                "shoulder_approach",
                self.shoulder_approach,
                self.shoulder_stop,
                f64::INFINITY,
            ),
        ] {
            if !(approach.is_finite() && approach > stop && approach <= max) {
                return bad(
                    f,
                    approach,
                    "must be finite, greater than its stop threshold (and <= 1 for a sine)",
                );
            }
        }
        if !(self.condition_approach.is_finite() && self.condition_approach > 1.0) {
            return bad(
                "condition_approach",
                self.condition_approach,
                "must be a finite number > 1",
            );
        }
        if !(self.condition_stop.is_finite() && self.condition_stop > self.condition_approach) {
            return bad(
                "condition_stop",
                self.condition_stop,
                "must be finite and greater than condition_approach",
            );
        }
        if let Some(b) = &self.workspace {
            const NAMES: [&str; 3] = ["workspace[0]", "workspace[1]", "workspace[2]"];
            for (k, [lo, hi]) in b.iter().enumerate() {
                if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                    return bad(NAMES[k], *lo, "needs finite [min, max] with min < max");
                }
            }
        }
        Ok(())
    }
}
