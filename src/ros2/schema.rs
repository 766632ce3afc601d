//! The ROS 2 type descriptions of the messages in [`super::msg`], written once as data, and the
//! two things derived from them: the `.msg` text a recording carries as its `ros2msg` schema
//! (the type's definition, then each type it uses after a line of 80 `=` and `MSG: pkg/Name`,
//! as rosbag2 writes them), and the REP-2011 type hash (`RIHS01_` + the SHA-256 of the type
//! description in type_description_interfaces' canonical JSON form) that rmw implementations
//! put in their discovery data and that a subscriber must match.
//!
//! The hash is computed, not pasted, so a field written wrongly here shows as a hash that
//! differs from the one real ROS 2 interfaces have (the tests compare them with published
//! values).

use super::sha256::sha256;

/// A primitive field type: its `.msg` spelling and its type_description_interfaces
/// `FieldType` id.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Prim {
    /// `bool` (FIELD_TYPE_BOOLEAN).
    Bool,
    /// `byte` (FIELD_TYPE_BYTE).
    Byte,
    /// `char` (FIELD_TYPE_CHAR).
    Char,
    /// `uint8`.
    Uint8,
    /// `int32`.
    Int32,
    /// `uint32`.
    Uint32,
    /// `int64`.
    Int64,
    /// `float64` (FIELD_TYPE_DOUBLE).
    Float64,
    /// `string` (unbounded).
    String,
}

impl Prim {
    fn msg(self) -> &'static str {
        match self {
            Prim::Bool => "bool",
            Prim::Byte => "byte",
            Prim::Char => "char",
            Prim::Uint8 => "uint8",
            Prim::Int32 => "int32",
            Prim::Uint32 => "uint32",
            Prim::Int64 => "int64",
            Prim::Float64 => "float64",
            Prim::String => "string",
        }
    }

    /// type_description_interfaces/msg/FieldType's constants.
    fn id(self) -> u8 {
        match self {
            Prim::Uint8 => 3,
            Prim::Int32 => 6,
            Prim::Uint32 => 7,
            Prim::Int64 => 8,
            Prim::Float64 => 11,
            Prim::Char => 13,
            Prim::Bool => 15,
            Prim::Byte => 16,
            Prim::String => 17,
        }
    }
}

/// What a field holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ty {
    /// A primitive.
    Prim(Prim),
    /// Another message, by its full name (`std_msgs/msg/Header`).
    Nested(&'static str),
}

/// How many.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Card {
    /// One value.
    One,
    /// `T[N]`.
    Array(u32),
    /// `T[<=N]`.
    Bounded(u32),
    /// `T[]`.
    Seq,
}

/// One field of a message.
#[derive(Debug, Clone, Copy)]
pub struct Field {
    /// Its name.
    pub name: &'static str,
    /// Its element type.
    pub ty: Ty,
    /// Its cardinality.
    pub card: Card,
    /// Its default value as the `.msg` writes it (not part of the hash).
    pub default: Option<&'static str>,
}

/// A constant of a message (in the `.msg` text, not in the type description).
#[derive(Debug, Clone, Copy)]
pub struct Constant {
    /// Its type.
    pub ty: Prim,
    /// Its name.
    pub name: &'static str,
    /// Its value.
    pub value: &'static str,
}

/// A message type's description.
#[derive(Debug, Clone, Copy)]
pub struct TypeDesc {
    /// `pkg/msg/Name`.
    pub name: &'static str,
    /// Constants, in order.
    pub constants: &'static [Constant],
    /// Fields, in order.
    pub fields: &'static [Field],
}

const fn f(name: &'static str, ty: Ty, card: Card) -> Field {
    Field {
        name,
        ty,
        card,
        default: None,
    }
}

const fn p(name: &'static str, prim: Prim) -> Field {
    f(name, Ty::Prim(prim), Card::One)
}

const fn n(name: &'static str, ty: &'static str) -> Field {
    f(name, Ty::Nested(ty), Card::One)
}

const fn d(name: &'static str, default: &'static str) -> Field {
    Field {
        name,
        ty: Ty::Prim(Prim::Float64),
        card: Card::One,
        default: Some(default),
    }
}

/// builtin_interfaces/msg/Time.
pub const TIME: TypeDesc = TypeDesc {
    name: "builtin_interfaces/msg/Time",
    constants: &[],
    fields: &[p("sec", Prim::Int32), p("nanosec", Prim::Uint32)],
};
/// std_msgs/msg/Header.
pub const HEADER: TypeDesc = TypeDesc {
    name: "std_msgs/msg/Header",
    constants: &[],
    fields: &[
        n("stamp", "builtin_interfaces/msg/Time"),
        p("frame_id", Prim::String),
    ],
};
/// sensor_msgs/msg/JointState.
pub const JOINT_STATE: TypeDesc = TypeDesc {
    name: "sensor_msgs/msg/JointState",
    constants: &[],
    fields: &[
        n("header", "std_msgs/msg/Header"),
        f("name", Ty::Prim(Prim::String), Card::Seq),
        f("position", Ty::Prim(Prim::Float64), Card::Seq),
        f("velocity", Ty::Prim(Prim::Float64), Card::Seq),
        f("effort", Ty::Prim(Prim::Float64), Card::Seq),
    ],
};
/// geometry_msgs/msg/Point.
pub const POINT: TypeDesc = TypeDesc {
    name: "geometry_msgs/msg/Point",
    constants: &[],
    fields: &[
        p("x", Prim::Float64),
        p("y", Prim::Float64),
        p("z", Prim::Float64),
    ],
};
/// geometry_msgs/msg/Vector3.
pub const VECTOR3: TypeDesc = TypeDesc {
    name: "geometry_msgs/msg/Vector3",
    constants: &[],
    fields: POINT.fields,
};
/// geometry_msgs/msg/Quaternion (its defaults are the identity).
pub const QUATERNION: TypeDesc = TypeDesc {
    name: "geometry_msgs/msg/Quaternion",
    constants: &[],
    fields: &[d("x", "0"), d("y", "0"), d("z", "0"), d("w", "1")],
};
/// geometry_msgs/msg/Pose.
pub const POSE: TypeDesc = TypeDesc {
    name: "geometry_msgs/msg/Pose",
    constants: &[],
    fields: &[
        n("position", "geometry_msgs/msg/Point"),
        n("orientation", "geometry_msgs/msg/Quaternion"),
    ],
};
/// geometry_msgs/msg/PoseStamped.
pub const POSE_STAMPED: TypeDesc = TypeDesc {
    name: "geometry_msgs/msg/PoseStamped",
    constants: &[],
    fields: &[
        n("header", "std_msgs/msg/Header"),
        n("pose", "geometry_msgs/msg/Pose"),
    ],
};
/// geometry_msgs/msg/Twist.
pub const TWIST: TypeDesc = TypeDesc {
    name: "geometry_msgs/msg/Twist",
    constants: &[],
    fields: &[
        n("linear", "geometry_msgs/msg/Vector3"),
        n("angular", "geometry_msgs/msg/Vector3"),
    ],
};
/// geometry_msgs/msg/TwistStamped.
pub const TWIST_STAMPED: TypeDesc = TypeDesc {
    name: "geometry_msgs/msg/TwistStamped",
    constants: &[],
    fields: &[
        n("header", "std_msgs/msg/Header"),
        n("twist", "geometry_msgs/msg/Twist"),
    ],
};
/// control_msgs/msg/JointJog.
pub const JOINT_JOG: TypeDesc = TypeDesc {
    name: "control_msgs/msg/JointJog",
    constants: &[],
    fields: &[
        n("header", "std_msgs/msg/Header"),
        f("joint_names", Ty::Prim(Prim::String), Card::Seq),
        f("displacements", Ty::Prim(Prim::Float64), Card::Seq),
        f("velocities", Ty::Prim(Prim::Float64), Card::Seq),
        p("duration", Prim::Float64),
    ],
};
/// diagnostic_msgs/msg/KeyValue.
pub const KEY_VALUE: TypeDesc = TypeDesc {
    name: "diagnostic_msgs/msg/KeyValue",
    constants: &[],
    fields: &[p("key", Prim::String), p("value", Prim::String)],
};
/// diagnostic_msgs/msg/DiagnosticStatus.
pub const DIAGNOSTIC_STATUS: TypeDesc = TypeDesc {
    name: "diagnostic_msgs/msg/DiagnosticStatus",
    constants: &[
        Constant {
            ty: Prim::Byte,
            name: "OK",
            value: "0",
        },
        Constant {
            ty: Prim::Byte,
            name: "WARN",
            value: "1",
        },
        Constant {
            ty: Prim::Byte,
            name: "ERROR",
            value: "2",
        },
        Constant {
            ty: Prim::Byte,
            name: "STALE",
            value: "3",
        },
    ],
    fields: &[
        p("level", Prim::Byte),
        p("name", Prim::String),
        p("message", Prim::String),
        p("hardware_id", Prim::String),
        f(
            "values",
            Ty::Nested("diagnostic_msgs/msg/KeyValue"),
            Card::Seq,
        ),
    ],
};
/// diagnostic_msgs/msg/DiagnosticArray.
pub const DIAGNOSTIC_ARRAY: TypeDesc = TypeDesc {
    name: "diagnostic_msgs/msg/DiagnosticArray",
    constants: &[],
    fields: &[
        n("header", "std_msgs/msg/Header"),
        f(
            "status",
            Ty::Nested("diagnostic_msgs/msg/DiagnosticStatus"),
            Card::Seq,
        ),
    ],
};
/// can_msgs/msg/Frame.
pub const CAN_FRAME: TypeDesc = TypeDesc {
    name: "can_msgs/msg/Frame",
    constants: &[],
    fields: &[
        n("header", "std_msgs/msg/Header"),
        p("id", Prim::Uint32),
        p("is_rtr", Prim::Bool),
        p("is_extended", Prim::Bool),
        p("is_error", Prim::Bool),
        p("dlc", Prim::Uint8),
        f("data", Ty::Prim(Prim::Uint8), Card::Array(8)),
    ],
};
/// std_srvs/srv/Trigger_Request: an empty request gets rosidl's placeholder byte.
pub const TRIGGER_REQUEST: TypeDesc = TypeDesc {
    name: "std_srvs/srv/Trigger_Request",
    constants: &[],
    fields: &[p("structure_needs_at_least_one_member", Prim::Uint8)],
};
/// std_srvs/srv/Trigger_Response.
pub const TRIGGER_RESPONSE: TypeDesc = TypeDesc {
    name: "std_srvs/srv/Trigger_Response",
    constants: &[],
    fields: &[p("success", Prim::Bool), p("message", Prim::String)],
};
/// service_msgs/msg/ServiceEventInfo: what every service's event message carries.
pub const SERVICE_EVENT_INFO: TypeDesc = TypeDesc {
    name: "service_msgs/msg/ServiceEventInfo",
    constants: &[],
    fields: &[
        p("event_type", Prim::Uint8),
        n("stamp", "builtin_interfaces/msg/Time"),
        f("client_gid", Ty::Prim(Prim::Uint8), Card::Array(16)),
        p("sequence_number", Prim::Int64),
    ],
};
/// std_srvs/srv/Trigger_Event (generated by rosidl for every service: info, and at most one
/// request and one response).
pub const TRIGGER_EVENT: TypeDesc = TypeDesc {
    name: "std_srvs/srv/Trigger_Event",
    constants: &[],
    fields: &[
        n("info", "service_msgs/msg/ServiceEventInfo"),
        f(
            "request",
            Ty::Nested("std_srvs/srv/Trigger_Request"),
            Card::Bounded(1),
        ),
        f(
            "response",
            Ty::Nested("std_srvs/srv/Trigger_Response"),
            Card::Bounded(1),
        ),
    ],
};
/// std_srvs/srv/Trigger: a service is described as a type of three fields.
pub const TRIGGER: TypeDesc = TypeDesc {
    name: "std_srvs/srv/Trigger",
    constants: &[],
    fields: &[
        n("request_message", "std_srvs/srv/Trigger_Request"),
        n("response_message", "std_srvs/srv/Trigger_Response"),
        n("event_message", "std_srvs/srv/Trigger_Event"),
    ],
};

/// Every description, for name look-ups.
pub const ALL: &[TypeDesc] = &[
    TIME,
    HEADER,
    JOINT_STATE,
    POINT,
    VECTOR3,
    QUATERNION,
    POSE,
    POSE_STAMPED,
    TWIST,
    TWIST_STAMPED,
    JOINT_JOG,
    KEY_VALUE,
    DIAGNOSTIC_STATUS,
    DIAGNOSTIC_ARRAY,
    CAN_FRAME,
    TRIGGER_REQUEST,
    TRIGGER_RESPONSE,
    SERVICE_EVENT_INFO,
    TRIGGER_EVENT,
    TRIGGER,
];

/// The description named `name` (`pkg/msg/Name`).
pub fn lookup(name: &str) -> Option<&'static TypeDesc> {
    ALL.iter().find(|t| t.name == name)
}

fn nested_of(t: &TypeDesc) -> impl Iterator<Item = &'static TypeDesc> + '_ {
    t.fields.iter().filter_map(|f| match f.ty {
        Ty::Nested(n) => Some(lookup(n).unwrap_or_else(|| panic!("{n} is not described"))),
        Ty::Prim(_) => None,
    })
}

/// The types `t` uses, directly or not, each once, depth first in the order of the fields.
pub fn dependencies(t: &TypeDesc) -> Vec<&'static TypeDesc> {
    fn walk(t: &TypeDesc, out: &mut Vec<&'static TypeDesc>) {
        for dep in nested_of(t) {
            if !out.iter().any(|o| o.name == dep.name) {
                out.push(dep);
                walk(dep, out);
            }
        }
    }
    let mut out = Vec::new();
    walk(t, &mut out);
    out.retain(|d| d.name != t.name);
    out
}

/// `pkg/msg/Name` → `pkg/Name`, as `.msg` files and rosbag2's `MSG:` lines name types.
fn short(name: &str) -> String {
    let parts: Vec<&str> = name.split('/').collect();
    match parts.as_slice() {
        [pkg, _, ty] => format!("{pkg}/{ty}"),
        _ => name.to_string(),
    }
}

fn msg_lines(t: &TypeDesc, out: &mut String) {
    for c in t.constants {
        out.push_str(&format!("{} {}={}\n", c.ty.msg(), c.name, c.value));
    }
    for f in t.fields {
        let base = match f.ty {
            Ty::Prim(p) => p.msg().to_string(),
            Ty::Nested(n) => short(n),
        };
        let card = match f.card {
            Card::One => String::new(),
            Card::Array(n) => format!("[{n}]"),
            Card::Bounded(n) => format!("[<={n}]"),
            Card::Seq => "[]".to_string(),
        };
        out.push_str(&format!("{base}{card} {}", f.name));
        if let Some(v) = f.default {
            out.push_str(&format!(" {v}"));
        }
        out.push('\n');
    }
}

/// The `ros2msg` schema text of `t`: its definition, then each dependency's.
pub fn msg_definition(t: &TypeDesc) -> String {
    let mut out = String::new();
    msg_lines(t, &mut out);
    for dep in dependencies(t) {
        out.push_str(&"=".repeat(80));
        out.push('\n');
        out.push_str(&format!("MSG: {}\n", short(dep.name)));
        msg_lines(dep, &mut out);
    }
    out
}

fn json_str(s: &str, out: &mut String) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 || !c.is_ascii() => {
                out.push_str(&format!("\\u{:04x}", c as u32))
            }
            c => out.push(c),
        }
    }
    out.push('"');
}

fn json_type(t: &TypeDesc, out: &mut String) {
    out.push_str("{\"type_name\": ");
    json_str(t.name, out);
    out.push_str(", \"fields\": [");
    for (i, f) in t.fields.iter().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        let (base, nested) = match f.ty {
            Ty::Prim(p) => (p.id(), ""),
            Ty::Nested(n) => (1, n),
        };
        // FieldType: arrays add 48, bounded sequences 96, unbounded sequences 144.
        let (offset, capacity) = match f.card {
            Card::One => (0, 0),
            Card::Array(n) => (48, n),
            Card::Bounded(n) => (96, n),
            Card::Seq => (144, 0),
        };
        out.push_str("{\"name\": ");
        json_str(f.name, out);
        out.push_str(&format!(
            ", \"type\": {{\"type_id\": {}, \"capacity\": {capacity}, \"string_capacity\": 0, \"nested_type_name\": ",
            base + offset
        ));
        json_str(nested, out);
        out.push_str("}}");
    }
    out.push_str("]}");
}

/// The type description of `t` in the canonical form REP-2011 hashes: the JSON of
/// type_description_interfaces/msg/TypeDescription without default values, the referenced
/// types sorted by name, separators `", "` and `": "`, no other whitespace.
pub fn hashable_json(t: &TypeDesc) -> String {
    let mut refs = dependencies(t);
    refs.sort_by(|a, b| a.name.cmp(b.name));
    let mut out = String::from("{\"type_description\": ");
    json_type(t, &mut out);
    out.push_str(", \"referenced_type_descriptions\": [");
    for (i, r) in refs.iter().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        json_type(r, &mut out);
    }
    out.push_str("]}");
    out
}

/// The RIHS01 type hash of `t`: `RIHS01_` and 64 lowercase hex digits.
pub fn type_hash(t: &TypeDesc) -> String {
    let digest = sha256(hashable_json(t).as_bytes());
    let mut s = String::from("RIHS01_");
    for b in digest {
        s.push_str(&format!("{b:02x}"));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_state_definition_is_rosbag2_s() {
        assert_eq!(
            msg_definition(&JOINT_STATE),
            format!(
                "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n\
                 float64[] effort\n{eq}\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\n\
                 string frame_id\n{eq}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n",
                eq = "=".repeat(80)
            )
        );
    }

    #[test]
    fn every_nested_type_is_described() {
        for t in ALL {
            dependencies(t);
        }
    }
}
