//! Telemetry → ROS 2 messages, pure: what `/joint_states`, `/<arm>/tcp_pose` and
//! `/diagnostics` carry, computed from one [`Telemetry`] snapshot (with its TCP filled in by
//! `Telemetry::with_tcp`), and when a diagnostics message is due.

use crate::bridge::master::{Phase, Telemetry};
use crate::canopen::cia402::word::DriveState;
use crate::canopen::CanFrame;
use crate::ros2::msg::{
    level, CanFrameMsg, DiagnosticArray, DiagnosticStatus, Header, JointState, KeyValue, Pose,
    PoseStamped, Quaternion, Time, Vector3,
};

/// Diagnostics are sent at least this often (ns of bus time), and on every change.
pub const DIAGNOSTICS_PERIOD_NS: u64 = 1_000_000_000;

fn header(t_ns: u64, frame: &str) -> Header {
    Header {
        stamp: Time::from_nanos(t_ns),
        frame_id: frame.to_string(),
    }
}

/// sensor_msgs/JointState: link angle, link velocity, joint torque (the sensor's), per joint.
pub fn joint_state(t: &Telemetry, names: &[String; 6], t_ns: u64) -> JointState {
    JointState {
        header: header(t_ns, ""),
        name: names.to_vec(),
        position: t.joints.iter().map(|j| j.q).collect(),
        velocity: t.joints.iter().map(|j| j.qd).collect(),
        effort: t.joints.iter().map(|j| j.tau).collect(),
    }
}

/// geometry_msgs/PoseStamped of the measured TCP in frame `base`.
pub fn tcp_pose(t: &Telemetry, t_ns: u64) -> PoseStamped {
    let p = t.motion.tcp.position;
    PoseStamped {
        header: header(t_ns, "base"),
        pose: Pose {
            position: Vector3 {
                x: p[0],
                y: p[1],
                z: p[2],
            },
            orientation: Quaternion::from_rotvec(t.motion.tcp.rotvec),
        },
    }
}

/// can_msgs/Frame of one classic frame at bus time `t_ns`.
pub fn can_frame(f: &CanFrame, t_ns: u64) -> CanFrameMsg {
    let mut data = [0u8; 8];
    data[..f.len()].copy_from_slice(f.data());
    CanFrameMsg {
        header: header(t_ns, "can"),
        id: f.id() as u32,
        is_rtr: false,
        is_extended: false,
        is_error: false,
        dlc: f.len() as u8,
        data,
    }
}

fn name<T: serde::Serialize + std::fmt::Debug>(v: &T) -> String {
    serde_json::to_value(v)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_else(|| format!("{v:?}"))
}

/// What makes a diagnostics message due besides the period.
#[derive(Debug, Clone, PartialEq)]
struct Shown {
    phase: Phase,
    fault: Option<String>,
    states: [Option<DriveState>; 6],
}

/// Decides when `/diagnostics` is sent and builds it.
#[derive(Debug, Default)]
pub struct Diagnostics {
    last: Option<(Shown, u64)>,
}

impl Diagnostics {
    /// The diagnostics for `t` if one is due: the first snapshot, a change of phase, fault or
    /// any drive's CiA 402 state, or [`DIAGNOSTICS_PERIOD_NS`] since the last one.
    pub fn due(
        &mut self,
        t: &Telemetry,
        node_ids: &[u8; 6],
        names: &[String; 6],
        t_ns: u64,
    ) -> Option<DiagnosticArray> {
        let shown = Shown {
            phase: t.phase,
            fault: t.fault.as_ref().map(|f| f.to_string()),
            states: std::array::from_fn(|j| t.joints[j].state),
        };
        let due = match &self.last {
            None => true,
            Some((s, at)) => *s != shown || t_ns.saturating_sub(*at) >= DIAGNOSTICS_PERIOD_NS,
        };
        if !due {
            return None;
        }
        let msg = diagnostics(t, &shown, node_ids, names, t_ns);
        self.last = Some((shown, t_ns));
        Some(msg)
    }
}

fn kv(key: &str, value: impl ToString) -> KeyValue {
    KeyValue {
        key: key.to_string(),
        value: value.to_string(),
    }
}

fn diagnostics(
    t: &Telemetry,
    shown: &Shown,
    node_ids: &[u8; 6],
    names: &[String; 6],
    t_ns: u64,
) -> DiagnosticArray {
    let phase = name(&t.phase);
    let lvl = match (t.phase, &shown.fault) {
        (_, Some(_)) | (Phase::Fault, _) => level::ERROR,
        (Phase::Running | Phase::Disabled | Phase::Stopped, None) => level::OK,
        _ => level::WARN,
    };
    let mut values = vec![kv("phase", &phase)];
    values.push(kv("fault", shown.fault.as_deref().unwrap_or("none")));
    // Every counter of the cycle statistics, by its own name, so a new one shows up here too.
    if let Ok(serde_json::Value::Object(m)) = serde_json::to_value(&t.stats) {
        values.extend(m.iter().map(|(k, v)| kv(k, v)));
    }
    values.push(kv("saturated_cycles", t.motion.saturated_cycles));
    let mut status = vec![DiagnosticStatus {
        level: lvl,
        name: "urcan: master".into(),
        message: match &shown.fault {
            Some(f) => format!("{phase}: {f}"),
            None => phase.clone(),
        },
        hardware_id: "urcan".into(),
        values,
    }];
    for j in 0..6 {
        let state = t.joints[j].state;
        let state_name = state.map_or_else(|| "unknown".to_string(), |s| name(&s));
        let lvl = match state {
            Some(DriveState::Fault | DriveState::FaultReactionActive) => level::ERROR,
            Some(DriveState::OperationEnabled) => level::OK,
            None => level::STALE,
            Some(_) => level::WARN,
        };
        status.push(DiagnosticStatus {
            level: lvl,
            name: format!("urcan: {} (node {})", names[j], node_ids[j]),
            message: state_name.clone(),
            hardware_id: format!("canopen node {}", node_ids[j]),
            values: vec![
                kv("cia402_state", state_name),
                kv(
                    "statusword",
                    t.joints[j]
                        .statusword
                        .map_or_else(|| "none".to_string(), |w| format!("{w:#06x}")),
                ),
                kv("saturated", t.joints[j].saturated),
            ],
        });
    }
    DiagnosticArray {
        header: header(t_ns, ""),
        status,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bridge::master::{MotionStatus, Stats};
    use crate::canopen::Monotonic;

    fn tel(phase: Phase, state: Option<DriveState>) -> Telemetry {
        let mut t = Telemetry {
            seq: 1,
            at_us: Monotonic::ZERO,
            phase,
            joints: Default::default(),
            stats: Stats::default(),
            fault: None,
            motion: MotionStatus::default(),
        };
        for j in &mut t.joints {
            j.state = state;
            j.q = 0.5;
            j.tau = -2.0;
        }
        t
    }

    #[test]
    fn diagnostics_at_1_hz_and_on_change() {
        let names = crate::config::Config::preset("ur5").unwrap().joint_names();
        let nodes = [1, 2, 3, 4, 5, 6];
        let mut d = Diagnostics::default();
        let on = Some(DriveState::OperationEnabled);
        let first = d.due(&tel(Phase::Running, on), &nodes, &names, 0).unwrap();
        assert_eq!(first.status.len(), 7);
        assert_eq!(
            (first.status[0].level, first.status[0].message.as_str()),
            (level::OK, "running")
        );
        assert_eq!(first.status[3].name, "urcan: elbow_joint (node 3)");
        assert_eq!(first.status[3].message, "operation_enabled");
        // Nothing new: not before a second has passed.
        assert!(d
            .due(&tel(Phase::Running, on), &nodes, &names, 999_999_999)
            .is_none());
        assert!(d
            .due(&tel(Phase::Running, on), &nodes, &names, 1_000_000_000)
            .is_some());
        // A drive's state changes: at once.
        let mut t = tel(Phase::Running, on);
        t.joints[4].state = Some(DriveState::Fault);
        let m = d.due(&t, &nodes, &names, 1_000_000_001).unwrap();
        assert_eq!(m.status[5].level, level::ERROR);
        assert_eq!(m.status[5].message, "fault");
        // A phase change too.
        assert!(d
            .due(&tel(Phase::Stopping, on), &nodes, &names, 1_000_000_002)
            .is_some());
    }

    #[test]
    fn joint_state_is_link_angle_velocity_and_joint_torque() {
        let names = crate::config::Config::preset("ur5").unwrap().joint_names();
        let js = joint_state(&tel(Phase::Running, None), &names, 1_500_000_000);
        assert_eq!(
            js.header.stamp,
            Time {
                sec: 1,
                nanosec: 500_000_000
            }
        );
        assert_eq!(js.position, vec![0.5; 6]);
        assert_eq!(js.effort, vec![-2.0; 6]);
        let f = can_frame(&CanFrame::new(0x181, &[1, 2]).unwrap(), 7);
        assert_eq!((f.id, f.dlc, f.data), (0x181, 2, [1, 2, 0, 0, 0, 0, 0, 0]));
    }
}
