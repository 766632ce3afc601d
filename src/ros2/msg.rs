//! The ROS 2 messages urcan publishes and receives, as plain structs with their CDR encoding
//! ([`Message::encode`]) and decoding ([`Message::decode`], every length and byte checked).
//! Field names and order are the ROS 2 definitions' (see [`super::schema`]), which is what
//! makes the bytes the same as rclcpp's.

use super::cdr::{CdrError, CdrReader, CdrWriter};

/// A message type: its full ROS 2 name and its CDR form.
pub trait Message: Sized {
    /// `pkg/msg/Name` (or `pkg/srv/Name_Request`).
    const TYPE_NAME: &'static str;
    /// Writes the fields (no header).
    fn write(&self, w: &mut CdrWriter);
    /// Reads the fields (no header).
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError>;

    /// The whole payload, encapsulation header included.
    fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.write(&mut w);
        w.into_bytes()
    }

    /// Decodes a whole payload; bytes beyond the message other than padding are an error.
    fn decode(payload: &[u8]) -> Result<Self, CdrError> {
        let short = Self::TYPE_NAME
            .rsplit('/')
            .next()
            .unwrap_or(Self::TYPE_NAME);
        let mut r = CdrReader::new(payload, short)?;
        let m = Self::read(&mut r)?;
        r.finish()?;
        Ok(m)
    }
}

/// builtin_interfaces/msg/Time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds, 0..1e9 (not checked on decode: ROS does not either).
    pub nanosec: u32,
}

impl Time {
    /// From nanoseconds since the clock's epoch (saturating at the `i32` seconds range).
    pub fn from_nanos(ns: u64) -> Self {
        Self {
            sec: (ns / 1_000_000_000).min(i32::MAX as u64) as i32,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
}

impl Message for Time {
    const TYPE_NAME: &'static str = "builtin_interfaces/msg/Time";
    fn write(&self, w: &mut CdrWriter) {
        w.i32(self.sec);
        w.u32(self.nanosec);
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            sec: r.i32("stamp.sec")?,
            nanosec: r.u32("stamp.nanosec")?,
        })
    }
}

/// std_msgs/msg/Header.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Header {
    /// When the data was sampled.
    pub stamp: Time,
    /// The frame the data is in.
    pub frame_id: String,
}

impl Message for Header {
    const TYPE_NAME: &'static str = "std_msgs/msg/Header";
    fn write(&self, w: &mut CdrWriter) {
        self.stamp.write(w);
        w.string(&self.frame_id);
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            stamp: Time::read(r)?,
            frame_id: r.string("header.frame_id")?,
        })
    }
}

/// sensor_msgs/msg/JointState.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointState {
    /// Stamp and frame.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// rad.
    pub position: Vec<f64>,
    /// rad/s.
    pub velocity: Vec<f64>,
    /// N·m.
    pub effort: Vec<f64>,
}

impl Message for JointState {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/JointState";
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.string_seq(&self.name);
        w.f64_seq(&self.position);
        w.f64_seq(&self.velocity);
        w.f64_seq(&self.effort);
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::read(r)?,
            name: r.string_seq("name")?,
            position: r.f64_seq("position")?,
            velocity: r.f64_seq("velocity")?,
            effort: r.f64_seq("effort")?,
        })
    }
}

/// geometry_msgs/msg/Vector3 (also the layout of Point).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

impl Vector3 {
    fn write(&self, w: &mut CdrWriter) {
        w.f64(self.x);
        w.f64(self.y);
        w.f64(self.z);
    }
    fn read(r: &mut CdrReader<'_>, field: &str) -> Result<Self, CdrError> {
        Ok(Self {
            x: r.f64(field)?,
            y: r.f64(field)?,
            z: r.f64(field)?,
        })
    }
}

/// geometry_msgs/msg/Quaternion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    /// The identity, as the message's default values say.
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

impl Quaternion {
    /// From a rotation vector (axis·angle, rad), the form urcan's telemetry carries: the one
    /// place that conversion is made.
    pub fn from_rotvec(v: [f64; 3]) -> Self {
        let angle = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if angle < 1e-12 {
            return Self::default();
        }
        let s = (angle / 2.0).sin() / angle;
        Self {
            x: v[0] * s,
            y: v[1] * s,
            z: v[2] * s,
            w: (angle / 2.0).cos(),
        }
    }
}

/// geometry_msgs/msg/Pose.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// geometry_msgs/Point, m.
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

/// geometry_msgs/msg/PoseStamped.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PoseStamped {
    /// Stamp and frame.
    pub header: Header,
    /// The pose in `header.frame_id`.
    pub pose: Pose,
}

impl Message for PoseStamped {
    const TYPE_NAME: &'static str = "geometry_msgs/msg/PoseStamped";
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        self.pose.position.write(w);
        let q = &self.pose.orientation;
        for x in [q.x, q.y, q.z, q.w] {
            w.f64(x);
        }
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        let header = Header::read(r)?;
        let position = Vector3::read(r, "pose.position")?;
        let orientation = Quaternion {
            x: r.f64("pose.orientation")?,
            y: r.f64("pose.orientation")?,
            z: r.f64("pose.orientation")?,
            w: r.f64("pose.orientation")?,
        };
        Ok(Self {
            header,
            pose: Pose {
                position,
                orientation,
            },
        })
    }
}

/// geometry_msgs/msg/Twist.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Twist {
    /// m/s.
    pub linear: Vector3,
    /// rad/s.
    pub angular: Vector3,
}

/// geometry_msgs/msg/TwistStamped.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TwistStamped {
    /// Stamp and frame (MoveIt Servo: the frame the twist is expressed in).
    pub header: Header,
    /// The twist.
    pub twist: Twist,
}

impl Message for TwistStamped {
    const TYPE_NAME: &'static str = "geometry_msgs/msg/TwistStamped";
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        self.twist.linear.write(w);
        self.twist.angular.write(w);
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::read(r)?,
            twist: Twist {
                linear: Vector3::read(r, "twist.linear")?,
                angular: Vector3::read(r, "twist.angular")?,
            },
        })
    }
}

/// control_msgs/msg/JointJog.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointJog {
    /// Stamp and frame.
    pub header: Header,
    /// The joints commanded (any subset, in any order).
    pub joint_names: Vec<String>,
    /// Position deltas, rad (or m), in `joint_names`' order.
    pub displacements: Vec<f64>,
    /// Velocities, rad/s (or m/s), in `joint_names`' order.
    pub velocities: Vec<f64>,
    /// Scales the velocities to a duration, s.
    pub duration: f64,
}

impl Message for JointJog {
    const TYPE_NAME: &'static str = "control_msgs/msg/JointJog";
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.string_seq(&self.joint_names);
        w.f64_seq(&self.displacements);
        w.f64_seq(&self.velocities);
        w.f64(self.duration);
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::read(r)?,
            joint_names: r.string_seq("joint_names")?,
            displacements: r.f64_seq("displacements")?,
            velocities: r.f64_seq("velocities")?,
            duration: r.f64("duration")?,
        })
    }
}

/// diagnostic_msgs/msg/KeyValue.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct KeyValue {
    /// Key.
    pub key: String,
    /// Value.
    pub value: String,
}

/// diagnostic_msgs/msg/DiagnosticStatus's `level` values.
pub mod level {
    /// OK.
    pub const OK: u8 = 0;
    /// WARN.
    pub const WARN: u8 = 1;
    /// ERROR.
    pub const ERROR: u8 = 2;
    /// STALE.
    pub const STALE: u8 = 3;
}

/// diagnostic_msgs/msg/DiagnosticStatus.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct DiagnosticStatus {
    /// [`level`]'s values.
    pub level: u8,
    /// What is reported on.
    pub name: String,
    /// Its state, in words.
    pub message: String,
    /// Which device.
    pub hardware_id: String,
    /// Figures.
    pub values: Vec<KeyValue>,
}

/// diagnostic_msgs/msg/DiagnosticArray.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct DiagnosticArray {
    /// Stamp.
    pub header: Header,
    /// One status per component.
    pub status: Vec<DiagnosticStatus>,
}

impl Message for DiagnosticArray {
    const TYPE_NAME: &'static str = "diagnostic_msgs/msg/DiagnosticArray";
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.count(self.status.len());
        for s in &self.status {
            w.u8(s.level);
            w.string(&s.name);
            w.string(&s.message);
            w.string(&s.hardware_id);
            w.count(s.values.len());
            for kv in &s.values {
                w.string(&kv.key);
                w.string(&kv.value);
            }
        }
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        let header = Header::read(r)?;
        // A status is at least a level byte, three strings and a count: 1 + 3·5 + 4 bytes.
        let n = r.count("status", 20)?;
        let mut status = Vec::with_capacity(n);
        for _ in 0..n {
            let level = r.u8("status.level")?;
            let name = r.string("status.name")?;
            let message = r.string("status.message")?;
            let hardware_id = r.string("status.hardware_id")?;
            let m = r.count("status.values", 10)?;
            let mut values = Vec::with_capacity(m);
            for _ in 0..m {
                values.push(KeyValue {
                    key: r.string("status.values.key")?,
                    value: r.string("status.values.value")?,
                });
            }
            status.push(DiagnosticStatus {
                level,
                name,
                message,
                hardware_id,
                values,
            });
        }
        Ok(Self { header, status })
    }
}

/// std_srvs/srv/Trigger's request: no fields, so ROS 2 gives it one byte
/// (`structure_needs_at_least_one_member`), which must be there on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TriggerRequest;

impl Message for TriggerRequest {
    const TYPE_NAME: &'static str = "std_srvs/srv/Trigger_Request";
    fn write(&self, w: &mut CdrWriter) {
        w.u8(0);
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        r.u8("structure_needs_at_least_one_member")?;
        Ok(Self)
    }
}

/// std_srvs/srv/Trigger's response.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct TriggerResponse {
    /// Whether the service did what it was asked.
    pub success: bool,
    /// Why not, or what it did.
    pub message: String,
}

impl Message for TriggerResponse {
    const TYPE_NAME: &'static str = "std_srvs/srv/Trigger_Response";
    fn write(&self, w: &mut CdrWriter) {
        w.bool(self.success);
        w.string(&self.message);
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            success: r.bool("success")?,
            message: r.string("message")?,
        })
    }
}

/// can_msgs/msg/Frame (ros2_socketcan's and ros_canopen's CAN frame message): how a recording
/// carries the bus, so any ROS 2 tool decodes it.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct CanFrameMsg {
    /// Bus time of the frame (candump's timestamp).
    pub header: Header,
    /// Identifier.
    pub id: u32,
    /// Remote request.
    pub is_rtr: bool,
    /// 29-bit identifier.
    pub is_extended: bool,
    /// Error frame.
    pub is_error: bool,
    /// Data length.
    pub dlc: u8,
    /// Data, zero-padded to 8.
    pub data: [u8; 8],
}

impl Message for CanFrameMsg {
    const TYPE_NAME: &'static str = "can_msgs/msg/Frame";
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.u32(self.id);
        w.bool(self.is_rtr);
        w.bool(self.is_extended);
        w.bool(self.is_error);
        w.u8(self.dlc);
        for b in self.data {
            w.u8(b);
        }
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        let header = Header::read(r)?;
        let id = r.u32("id")?;
        let is_rtr = r.bool("is_rtr")?;
        let is_extended = r.bool("is_extended")?;
        let is_error = r.bool("is_error")?;
        let dlc = r.u8("dlc")?;
        let mut data = [0u8; 8];
        for b in &mut data {
            *b = r.u8("data")?;
        }
        Ok(Self {
            header,
            id,
            is_rtr,
            is_extended,
            is_error,
            dlc,
            data,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn header(sec: i32, nanosec: u32, frame: &str) -> Header {
        Header {
            stamp: Time { sec, nanosec },
            frame_id: frame.into(),
        }
    }

    #[test]
    fn joint_state_bytes_are_rclcpp_s() {
        // Worked by hand from the CDR rules: header (8 + "base\0" as 4 + 5 bytes), then the
        // name sequence at offset 17 aligned to 20.
        let m = JointState {
            header: header(1, 2, "base"),
            name: vec!["j".into()],
            position: vec![0.5],
            velocity: vec![],
            effort: vec![],
        };
        let b = m.encode();
        let mut want = vec![0, 1, 0, 0];
        want.extend(1i32.to_le_bytes());
        want.extend(2u32.to_le_bytes());
        want.extend(5u32.to_le_bytes());
        want.extend(b"base\0");
        want.extend([0, 0, 0]); // align to 4 (payload offset 17 -> 20)
        want.extend(1u32.to_le_bytes());
        want.extend(2u32.to_le_bytes());
        want.extend(b"j\0");
        want.extend([0, 0]); // offset 30 -> 32
        want.extend(1u32.to_le_bytes());
        want.extend([0, 0, 0, 0]); // offset 36 -> 40 for the double
        want.extend(0.5f64.to_le_bytes());
        want.extend(0u32.to_le_bytes());
        want.extend(0u32.to_le_bytes());
        assert_eq!(b, want);
        assert_eq!(JointState::decode(&b).unwrap(), m);
    }

    #[test]
    fn trigger_request_is_one_byte() {
        assert_eq!(TriggerRequest.encode(), vec![0, 1, 0, 0, 0]);
        // rmw implementations pad the payload to a multiple of 4: accepted.
        TriggerRequest::decode(&[0, 1, 0, 0, 0, 0, 0, 0]).unwrap();
        assert!(TriggerRequest::decode(&[0, 1, 0, 0]).is_err());
    }

    #[test]
    fn quaternion_from_rotvec() {
        let q = Quaternion::from_rotvec([0.0, 0.0, std::f64::consts::PI]);
        assert!(q.z > 0.999_999 && q.w.abs() < 1e-9);
        assert_eq!(Quaternion::from_rotvec([0.0; 3]), Quaternion::default());
    }

    fn text() -> impl Strategy<Value = String> {
        "[a-z_/0-9µ]{0,12}"
    }

    prop_compose! {
        fn any_header()(sec in any::<i32>(), nanosec in any::<u32>(), frame in text()) -> Header {
            header(sec, nanosec, &frame)
        }
    }

    proptest! {
        #[test]
        fn twist_stamped_round_trips(h in any_header(), v in proptest::array::uniform6(-1e3f64..1e3)) {
            let m = TwistStamped { header: h, twist: Twist {
                linear: Vector3 { x: v[0], y: v[1], z: v[2] },
                angular: Vector3 { x: v[3], y: v[4], z: v[5] } } };
            prop_assert_eq!(TwistStamped::decode(&m.encode()).unwrap(), m);
        }

        #[test]
        fn joint_jog_round_trips(h in any_header(), names in proptest::collection::vec(text(), 0..7),
                                 d in proptest::collection::vec(-10f64..10.0, 0..7),
                                 v in proptest::collection::vec(-10f64..10.0, 0..7), dur in 0f64..5.0) {
            let m = JointJog { header: h, joint_names: names, displacements: d, velocities: v, duration: dur };
            prop_assert_eq!(JointJog::decode(&m.encode()).unwrap(), m);
        }

        #[test]
        fn every_message_round_trips(h in any_header(), names in proptest::collection::vec(text(), 0..7),
                                     x in proptest::collection::vec(-1e3f64..1e3, 7), ok in any::<bool>(),
                                     kv in proptest::collection::vec((text(), text()), 0..4), lvl in 0u8..4,
                                     id in 0u32..0x800, data in any::<[u8; 8]>()) {
            let js = JointState { header: h.clone(), name: names.clone(), position: x.clone(), velocity: x[..3].to_vec(), effort: vec![] };
            prop_assert_eq!(JointState::decode(&js.encode()).unwrap(), js);
            let ps = PoseStamped { header: h.clone(), pose: Pose {
                position: Vector3 { x: x[0], y: x[1], z: x[2] },
                orientation: Quaternion { x: x[3], y: x[4], z: x[5], w: x[6] } } };
            prop_assert_eq!(PoseStamped::decode(&ps.encode()).unwrap(), ps);
            let da = DiagnosticArray { header: h.clone(), status: names.iter().map(|n| DiagnosticStatus {
                level: lvl, name: n.clone(), message: n.clone(), hardware_id: String::new(),
                values: kv.iter().map(|(k, v)| KeyValue { key: k.clone(), value: v.clone() }).collect() }).collect() };
            prop_assert_eq!(DiagnosticArray::decode(&da.encode()).unwrap(), da);
            let tr = TriggerResponse { success: ok, message: names.join(",") };
            prop_assert_eq!(TriggerResponse::decode(&tr.encode()).unwrap(), tr);
            let f = CanFrameMsg { header: h, id, is_rtr: false, is_extended: false, is_error: false, dlc: 8, data };
            prop_assert_eq!(CanFrameMsg::decode(&f.encode()).unwrap(), f);
        }

        /// Any bytes at all: an error or a message, never a panic, and a message's encoding
        /// decodes back to the same bytes.
        #[test]
        fn decoders_take_any_bytes(b in proptest::collection::vec(any::<u8>(), 0..96)) {
            if let Ok(m) = TwistStamped::decode(&b) { let e = m.encode(); prop_assert_eq!(TwistStamped::decode(&e).unwrap().encode(), e); }
            if let Ok(m) = JointJog::decode(&b) { let e = m.encode(); prop_assert_eq!(JointJog::decode(&e).unwrap().encode(), e); }
            let _ = TriggerRequest::decode(&b);
        }
    }
}
