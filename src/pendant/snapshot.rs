//! The bridge's telemetry and configuration as the pendant reads them off the control socket:
//! typed, with defaults for anything missing, so a bridge that sends a field more or less still
//! draws (the status JSON is documented in docs/control-socket.md, not versioned).

use crate::config::Config;
use crate::control::JogLimits;
use serde::Deserialize;

/// A pose as the socket writes it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Deserialize)]
#[serde(default)]
pub struct Pose {
    /// Base frame, m.
    pub position: [f64; 3],
    /// Rotation vector, rad.
    pub rotvec: [f64; 3],
}

impl Pose {
    /// Roll, pitch, yaw (rad) of the orientation, R = Rz(yaw)·Ry(pitch)·Rx(roll): the RPY a UR
    /// pendant shows beside the rotation vector.
    pub fn rpy(&self) -> [f64; 3] {
        let r = nalgebra::Rotation3::new(nalgebra::Vector3::from(self.rotvec));
        let (roll, pitch, yaw) = r.euler_angles();
        [roll, pitch, yaw]
    }
}

/// One joint.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default)]
pub struct Joint {
    /// Link angle, rad.
    pub q: f64,
    /// Link velocity, rad/s.
    pub qd: f64,
    /// Joint torque from the sensor, N·m.
    pub tau: f64,
    /// Motor torque from isq, N·m (motor side).
    pub tau_m: f64,
    /// q-axis current, A.
    pub isq: f64,
    /// Reference link angle, rad.
    pub q_ref: f64,
    /// Torque sent, N·m.
    pub torque_cmd: f64,
    /// Clamped this cycle.
    pub saturated: bool,
    /// CiA 402 state name (`operation_enabled`, …).
    pub state: Option<String>,
    /// Statusword.
    pub statusword: Option<u16>,
}

/// A jog warning (`motion.jog.warnings[]`).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default)]
pub struct Warning {
    /// `singularity_approach`, `singularity_stop`, `joint_limit`, `workspace`, `deadman`,
    /// `lagging`, `unreachable`.
    pub kind: String,
    /// Which singularity.
    pub which: Option<String>,
    /// Its measure.
    pub measure: Option<f64>,
    /// Joint index 0..6.
    pub joint: Option<usize>,
    /// Workspace axis.
    pub axis: Option<String>,
    /// Why unreachable.
    pub reason: Option<String>,
}

impl Warning {
    /// For people, naming what the engine is doing about it.
    pub fn text(&self) -> String {
        let which = self.which.as_deref().unwrap_or("?");
        match self.kind.as_str() {
            "singularity_approach" => format!(
                "slowing: approaching the {which} singularity{}",
                self.measure.map_or(String::new(), |m| format!(" ({m:.3})"))
            ),
            "singularity_stop" => format!("stopped before the {which} singularity"),
            "joint_limit" => format!(
                "joint {} at its limit",
                self.joint.map_or("?".into(), |j| (j + 1).to_string())
            ),
            "workspace" => format!("workspace wall ({})", self.axis.as_deref().unwrap_or("?")),
            "deadman" => "deadman: no jog input, stopping".into(),
            "lagging" => "the arm lags the command: waiting".into(),
            "unreachable" => format!(
                "unreachable: {}",
                self.reason.as_deref().unwrap_or("IK failed")
            ),
            other => other.replace('_', " "),
        }
    }

    /// Singularity and joint-limit stops, as opposed to slowing down.
    pub fn is_stop(&self) -> bool {
        !matches!(self.kind.as_str(), "singularity_approach" | "lagging")
    }
}

/// The jog engine's report.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default)]
pub struct Jog {
    /// Commanded linear speed, m/s.
    pub linear_speed: f64,
    /// Commanded angular speed, rad/s.
    pub angular_speed: f64,
    /// Speed scale 0..1 (limits, singularities).
    pub speed_scale: f64,
    /// Active warnings.
    pub warnings: Vec<Warning>,
    /// At rest, nothing pending.
    pub idle: bool,
}

/// The motion layer.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default)]
pub struct Motion {
    /// `hold`, `move`, `path`, `jog`.
    pub source: String,
    /// Moving.
    pub busy: bool,
    /// Measured TCP speed, m/s.
    pub tcp_speed: f64,
    /// Commanded TCP pose.
    pub tcp_ref: Pose,
    /// The jog engine, when it is the source.
    pub jog: Option<Jog>,
    /// A latched controller fault.
    pub controller_fault: Option<String>,
}

/// Counters.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default)]
pub struct Stats {
    /// SYNCs sent.
    pub cycles: u64,
    /// TPDO1 missing.
    pub tpdo_missing: u64,
    /// EMCYs received.
    pub emcy: u64,
}

/// One telemetry snapshot (`status` result, `{"telemetry": …}` push).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default)]
pub struct Snapshot {
    /// Snapshot number.
    pub seq: u64,
    /// Bus time of the cycle, µs.
    pub at_us: u64,
    /// Master phase (`running`, `fault`, …).
    pub phase: String,
    /// Six joints.
    pub joints: Vec<Joint>,
    /// Measured TCP pose.
    pub tcp: Pose,
    /// Motion layer.
    pub motion: Motion,
    /// The latched fault, for people.
    pub fault_text: Option<String>,
    /// Counters.
    pub stats: Stats,
}

/// What `config` answers.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct BridgeInfo {
    /// The bridge's configuration.
    pub config: Config,
    /// Drives in CSP (RPDO2) rather than CST (RPDO1).
    pub csp: bool,
    /// The jog engine's limits.
    pub jog_limits: JogLimits,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What the server sends is what the pendant reads: the config round-trips exactly, and
    /// the status of a real telemetry snapshot parses with its numbers.
    #[test]
    fn reads_what_the_server_writes() {
        let cfg = Config::preset("ur5").unwrap();
        let info: BridgeInfo =
            serde_json::from_value(crate::api::server::bridge_info(&cfg, true)).unwrap();
        assert_eq!(info.config, cfg);
        assert!(info.csp);
        assert_eq!(info.jog_limits, JogLimits::default());
        let v = serde_json::json!({
            "seq": 7, "at_us": 123, "phase": "running", "fault_text": null,
            "joints": [{"q": 0.5, "qd": 0.1, "tau": 2.0, "tau_m": 0.02, "isq": 0.3,
                        "q_ref": 0.5001, "state": "operation_enabled", "statusword": 4663,
                        "theta": 0.5, "qd_ref": 0.0, "torque_cmd": 2.0, "saturated": false}],
            "tcp": {"position": [0.1, 0.2, 0.3], "rotvec": [0.0, 0.0, std::f64::consts::FRAC_PI_2]},
            "motion": {"source": "jog", "busy": true, "tcp_speed": 0.025,
                       "jog": {"warnings": [{"kind": "singularity_approach", "which": "wrist", "measure": 0.2}],
                               "idle": false, "speed_scale": 0.5}},
            "stats": {"cycles": 9, "emcy": 0}
        });
        let s: Snapshot = serde_json::from_value(v).unwrap();
        assert_eq!(s.joints[0].statusword, Some(4663));
        assert_eq!(
            s.motion.jog.as_ref().unwrap().warnings[0].which.as_deref(),
            Some("wrist")
        );
        let rpy = s.tcp.rpy();
        assert!(rpy[0].abs() < 1e-12 && rpy[1].abs() < 1e-12);
        assert!((rpy[2] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let w = &s.motion.jog.unwrap().warnings[0];
        assert!(
            w.text().contains("wrist singularity") && !w.is_stop(),
            "{}",
            w.text()
        );
        let stop = Warning {
            kind: "joint_limit".into(),
            joint: Some(2),
            ..Warning::default()
        };
        assert_eq!(stop.text(), "joint 3 at its limit");
        assert!(stop.is_stop());
    }
}
