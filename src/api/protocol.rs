//! Requests and replies of the control socket: one JSON object per line.
//!
//! ```text
//! → {"id": 1, "cmd": "jog", "linear": [0.05, 0, 0], "frame": "base"}
//! ← {"id": 1, "ok": true}
//! → {"id": 2, "cmd": "jog", "linear": [10, 0, 0]}
//! ← {"id": 2, "ok": false, "error": {"code": "refused", "message": "jog refused: linear speed 10 m/s exceeds …"}}
//! → {"id": 3, "cmd": "subscribe", "rate_hz": 20}
//! ← {"id": 3, "ok": true}
//! ← {"telemetry": {…}}            (pushed at the rate asked)
//! ← {"event": {…}}                (every master event, to subscribers)
//! → {"id": 4, "cmd": "subscribe_frames", "batch_ms": 50}
//! ← {"id": 4, "ok": true}
//! ← {"frames": [[t_us, cob_id, "hex"], …], "lost": 0}   (every frame on the bus, in batches)
//! ```
//!
//! Every request is checked here before anything moves: unknown commands and fields, missing
//! fields, wrong types, non-finite numbers, out-of-range joint numbers and rates are refused
//! with a message that names the field. Limits that depend on the arm (speeds, joint limits)
//! are checked by the motion layer, which refuses in the same way.

use serde::Serialize;
use serde_json::{Map, Value};

/// The longest request line accepted, bytes (a jog request is ~100).
pub const MAX_LINE: usize = 64 * 1024;

/// The fastest telemetry a subscriber may ask for, Hz.
pub const MAX_RATE_HZ: f64 = 1000.0;

/// Shortest and longest batch of relayed frames, ms (`subscribe_frames`). Below 10 ms a batch
/// would be a line per frame or two at the default rate; above a second the view lags.
pub const FRAME_BATCH_MS: std::ops::RangeInclusive<u64> = 10..=1000;

/// A jog frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Frame {
    /// The base frame (DH frame 0).
    Base,
    /// The tool (TCP) frame.
    Tool,
}

/// What a client asks for.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    /// The latest telemetry, with the TCP pose.
    Status,
    /// Push telemetry at `rate_hz` (0 stops) and every event.
    Subscribe {
        /// Rate, Hz.
        rate_hz: f64,
    },
    /// The configuration the bridge runs with (joint limits, bus, bus budget, jog limits).
    Config,
    /// Push every frame on the bus in batches of `batch_ms` (0 stops).
    SubscribeFrames {
        /// Batch period, ms: 0, or within [`FRAME_BATCH_MS`].
        batch_ms: u64,
    },
    /// Enable the drives.
    Enable,
    /// Disable the drives (brakes on; the bridge keeps running).
    Disable,
    /// Stop the arm and the bridge.
    Stop,
    /// Clear a latched fault.
    ResetFault,
    /// Cartesian jog: a twist, renewed by each request (the deadman).
    Jog {
        /// m/s.
        linear: [f64; 3],
        /// rad/s.
        angular: [f64; 3],
        /// Which frame the twist is in.
        frame: Frame,
    },
    /// Jog one joint instead of the tool.
    JogJoint {
        /// Joint number, 1..=6.
        joint: usize,
        /// rad/s.
        speed: f64,
    },
    /// End a jog (decelerate to standstill).
    JogStop,
    /// Joint move to a target.
    MoveJoints {
        /// Link angles, rad.
        target: [f64; 6],
        /// Exactly this long, s; or
        duration: Option<f64>,
        /// this fraction (0, 1] of the joint limits (default 0.25).
        speed: Option<f64>,
    },
    /// Straight line to a TCP pose.
    MovePose {
        /// m, base frame.
        position: [f64; 3],
        /// rad, rotation vector.
        rotvec: [f64; 3],
        /// TCP speed, m/s (default 0.1).
        speed: Option<f64>,
    },
}

impl Request {
    /// True for requests that move (or may move) the arm: one client at a time.
    pub fn commands_motion(&self) -> bool {
        !matches!(
            self,
            Request::Status
                | Request::Subscribe { .. }
                | Request::Config
                | Request::SubscribeFrames { .. }
        )
    }

    /// The command's name as it is written on the wire.
    pub fn name(&self) -> &'static str {
        match self {
            Request::Status => "status",
            Request::Subscribe { .. } => "subscribe",
            Request::Config => "config",
            Request::SubscribeFrames { .. } => "subscribe_frames",
            Request::Enable => "enable",
            Request::Disable => "disable",
            Request::Stop => "stop",
            Request::ResetFault => "reset_fault",
            Request::Jog { .. } => "jog",
            Request::JogJoint { .. } => "jog_joint",
            Request::JogStop => "jog_stop",
            Request::MoveJoints { .. } => "move_joints",
            Request::MovePose { .. } => "move_pose",
        }
    }
}

/// Why a line is not a valid request.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct BadRequest {
    /// The request's id, when it could be read (echoed in the reply).
    pub id: Option<Value>,
    /// The field at fault, if one.
    pub field: Option<String>,
    /// What was wrong, naming the field.
    pub message: String,
}

fn bad(id: &Option<Value>, field: Option<&str>, message: String) -> BadRequest {
    BadRequest {
        id: id.clone(),
        field: field.map(str::to_string),
        message,
    }
}

/// A parsed line: the id to echo and the request.
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope {
    /// The client's id (any JSON scalar), echoed in the reply.
    pub id: Option<Value>,
    /// What it asks.
    pub request: Request,
}

/// Fields each command accepts (besides `id` and `cmd`).
fn allowed(cmd: &str) -> Option<&'static [&'static str]> {
    Some(match cmd {
        "status" | "config" | "enable" | "disable" | "stop" | "reset_fault" | "jog_stop" => &[],
        "subscribe" => &["rate_hz"],
        "subscribe_frames" => &["batch_ms"],
        "jog" => &["linear", "angular", "frame"],
        "jog_joint" => &["joint", "speed"],
        "move_joints" => &["target", "duration", "speed"],
        "move_pose" => &["position", "rotvec", "speed"],
        _ => return None,
    })
}

const COMMANDS: &str = "status, subscribe, config, subscribe_frames, enable, disable, stop, reset_fault, jog, jog_joint, jog_stop, move_joints, move_pose";

struct Fields<'a> {
    obj: &'a Map<String, Value>,
    id: &'a Option<Value>,
    cmd: &'a str,
}

impl Fields<'_> {
    fn number(&self, key: &str) -> Result<Option<f64>, BadRequest> {
        match self.obj.get(key) {
            None | Some(Value::Null) => Ok(None),
            Some(Value::Number(n)) => match n.as_f64() {
                Some(x) if x.is_finite() => Ok(Some(x)),
                _ => Err(bad(
                    self.id,
                    Some(key),
                    format!("{}: field '{key}' is not a finite number", self.cmd),
                )),
            },
            Some(v) => Err(bad(
                self.id,
                Some(key),
                format!(
                    "{}: field '{key}' must be a number, got {}",
                    self.cmd,
                    kind(v)
                ),
            )),
        }
    }

    fn required(&self, key: &str) -> Result<f64, BadRequest> {
        self.number(key)?.ok_or_else(|| {
            bad(
                self.id,
                Some(key),
                format!("{}: field '{key}' is missing", self.cmd),
            )
        })
    }

    fn array<const N: usize>(
        &self,
        key: &str,
        required: bool,
    ) -> Result<Option<[f64; N]>, BadRequest> {
        let v = match self.obj.get(key) {
            None | Some(Value::Null) if !required => return Ok(None),
            None | Some(Value::Null) => {
                return Err(bad(
                    self.id,
                    Some(key),
                    format!("{}: field '{key}' is missing ({N} numbers)", self.cmd),
                ))
            }
            Some(v) => v,
        };
        let Value::Array(a) = v else {
            return Err(bad(
                self.id,
                Some(key),
                format!(
                    "{}: field '{key}' must be an array of {N} numbers, got {}",
                    self.cmd,
                    kind(v)
                ),
            ));
        };
        if a.len() != N {
            return Err(bad(
                self.id,
                Some(key),
                format!(
                    "{}: field '{key}' must have {N} numbers, got {}",
                    self.cmd,
                    a.len()
                ),
            ));
        }
        let mut out = [0.0; N];
        for (i, x) in a.iter().enumerate() {
            out[i] = match x.as_f64() {
                Some(f) if f.is_finite() => f,
                _ => {
                    return Err(bad(
                        self.id,
                        Some(key),
                        format!(
                            "{}: field '{key}'[{i}] is not a finite number ({})",
                            self.cmd, x
                        ),
                    ))
                }
            };
        }
        Ok(Some(out))
    }
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// Parses one request line (without its newline).
pub fn parse(line: &str) -> Result<Envelope, BadRequest> {
    if line.len() > MAX_LINE {
        return Err(bad(
            &None,
            None,
            format!(
                "request line of {} bytes is longer than {MAX_LINE}",
                line.len()
            ),
        ));
    }
    let v: Value = serde_json::from_str(line).map_err(|e| {
        bad(
            &None,
            None,
            format!("not JSON: {e} (one JSON object per line)"),
        )
    })?;
    let Value::Object(obj) = v else {
        return Err(bad(
            &None,
            None,
            format!("a request must be a JSON object, got {}", kind(&v)),
        ));
    };
    let id = match obj.get("id") {
        None => None,
        Some(v @ (Value::Number(_) | Value::String(_) | Value::Null)) => Some(v.clone()),
        Some(v) => {
            return Err(bad(
                &None,
                Some("id"),
                format!("field 'id' must be a number or a string, got {}", kind(v)),
            ))
        }
    };
    let cmd = match obj.get("cmd") {
        Some(Value::String(s)) => s.as_str(),
        Some(v) => {
            return Err(bad(
                &id,
                Some("cmd"),
                format!("field 'cmd' must be a string, got {}", kind(v)),
            ))
        }
        None => {
            return Err(bad(
                &id,
                Some("cmd"),
                format!("field 'cmd' is missing (one of {COMMANDS})"),
            ))
        }
    };
    let Some(fields) = allowed(cmd) else {
        return Err(bad(
            &id,
            Some("cmd"),
            format!("unknown command '{}' (one of {COMMANDS})", truncate(cmd)),
        ));
    };
    if let Some(k) = obj
        .keys()
        .find(|k| *k != "id" && *k != "cmd" && !fields.contains(&k.as_str()))
    {
        return Err(bad(
            &id,
            Some(k),
            format!(
                "{cmd}: unknown field '{}' (accepted: {})",
                truncate(k),
                if fields.is_empty() {
                    "none".to_string()
                } else {
                    fields.join(", ")
                }
            ),
        ));
    }
    let f = Fields {
        obj: &obj,
        id: &id,
        cmd,
    };
    let request = match cmd {
        "status" => Request::Status,
        "config" => Request::Config,
        "enable" => Request::Enable,
        "disable" => Request::Disable,
        "stop" => Request::Stop,
        "reset_fault" => Request::ResetFault,
        "jog_stop" => Request::JogStop,
        "subscribe" => {
            let rate_hz = f.number("rate_hz")?.unwrap_or(20.0);
            if !(0.0..=MAX_RATE_HZ).contains(&rate_hz) {
                return Err(bad(
                    &id,
                    Some("rate_hz"),
                    format!("subscribe: field 'rate_hz' = {rate_hz} outside 0..={MAX_RATE_HZ} Hz"),
                ));
            }
            Request::Subscribe { rate_hz }
        }
        "subscribe_frames" => {
            let ms = f.number("batch_ms")?.unwrap_or(50.0);
            if !(ms == 0.0 || (ms.fract() == 0.0 && FRAME_BATCH_MS.contains(&(ms as u64)))) {
                return Err(bad(
                    &id,
                    Some("batch_ms"),
                    format!(
                        "subscribe_frames: field 'batch_ms' = {ms} must be 0 (stop) or a whole number of ms in {}..={}",
                        FRAME_BATCH_MS.start(),
                        FRAME_BATCH_MS.end()
                    ),
                ));
            }
            Request::SubscribeFrames {
                batch_ms: ms as u64,
            }
        }
        "jog" => {
            let linear = f.array::<3>("linear", false)?.unwrap_or([0.0; 3]);
            let angular = f.array::<3>("angular", false)?.unwrap_or([0.0; 3]);
            if !obj.contains_key("linear") && !obj.contains_key("angular") {
                return Err(bad(
                    &id,
                    Some("linear"),
                    "jog: give 'linear' (m/s) and/or 'angular' (rad/s), 3 numbers each".into(),
                ));
            }
            let frame = match obj.get("frame") {
                None => Frame::Base,
                Some(Value::String(s)) if s == "base" => Frame::Base,
                Some(Value::String(s)) if s == "tool" => Frame::Tool,
                Some(v) => {
                    return Err(bad(
                        &id,
                        Some("frame"),
                        format!(
                            "jog: field 'frame' must be \"base\" or \"tool\", got {}",
                            truncate(&v.to_string())
                        ),
                    ))
                }
            };
            Request::Jog {
                linear,
                angular,
                frame,
            }
        }
        "jog_joint" => {
            let j = f.required("joint")?;
            if j.fract() != 0.0 || !(1.0..=6.0).contains(&j) {
                return Err(bad(
                    &id,
                    Some("joint"),
                    format!("jog_joint: field 'joint' = {j} must be a joint number 1..=6"),
                ));
            }
            Request::JogJoint {
                joint: j as usize,
                speed: f.required("speed")?,
            }
        }
        "move_joints" => {
            let target = f.array::<6>("target", true)?.expect("required");
            let duration = f.number("duration")?;
            let speed = f.number("speed")?;
            if duration.is_some() && speed.is_some() {
                return Err(bad(
                    &id,
                    Some("duration"),
                    "move_joints: give 'duration' or 'speed', not both".into(),
                ));
            }
            if let Some(d) = duration {
                if !(d > 0.0 && d <= 3600.0) {
                    return Err(bad(
                        &id,
                        Some("duration"),
                        format!("move_joints: field 'duration' = {d} s must be in (0, 3600]"),
                    ));
                }
            }
            if let Some(s) = speed {
                if !(s > 0.0 && s <= 1.0) {
                    return Err(bad(&id, Some("speed"), format!("move_joints: field 'speed' = {s} must be a fraction of the joint limits in (0, 1]")));
                }
            }
            Request::MoveJoints {
                target,
                duration,
                speed,
            }
        }
        "move_pose" => {
            let speed = f.number("speed")?;
            if let Some(s) = speed {
                if s <= 0.0 {
                    return Err(bad(
                        &id,
                        Some("speed"),
                        format!("move_pose: field 'speed' = {s} m/s must be > 0"),
                    ));
                }
            }
            Request::MovePose {
                position: f.array::<3>("position", true)?.expect("required"),
                rotvec: f.array::<3>("rotvec", true)?.expect("required"),
                speed,
            }
        }
        _ => unreachable!("allowed() knows every command"),
    };
    Ok(Envelope { id, request })
}

/// At most 64 characters of something a client sent, for messages.
fn truncate(s: &str) -> String {
    let mut t: String = s.chars().take(64).collect();
    if t.len() < s.len() {
        t.push('…');
    }
    t
}

/// An error code in a reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// The request is malformed (nothing was done).
    BadRequest,
    /// Understood, and refused by the bridge (phase, limits, reachability).
    Refused,
    /// Another client is commanding motion.
    Busy,
    /// The bridge has stopped or cannot answer.
    Unavailable,
}

/// The reply to one request.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Reply {
    /// The request's id.
    pub id: Option<Value>,
    /// Accepted?
    pub ok: bool,
    /// What the request returns (status).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub result: Option<Value>,
    /// Why not.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<ReplyError>,
}

/// Why a request was refused or failed: a class a program can act on and a text for people.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReplyError {
    /// Class.
    pub code: ErrorCode,
    /// For people.
    pub message: String,
    /// The field at fault, if one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
}

impl Reply {
    /// Success.
    pub fn ok(id: Option<Value>, result: Option<Value>) -> Self {
        Self {
            id,
            ok: true,
            result,
            error: None,
        }
    }

    /// Failure.
    pub fn err(id: Option<Value>, code: ErrorCode, message: String, field: Option<String>) -> Self {
        Self {
            id,
            ok: false,
            result: None,
            error: Some(ReplyError {
                code,
                message,
                field,
            }),
        }
    }

    /// The reply to a line that did not parse.
    pub fn bad_request(e: BadRequest) -> Self {
        Self::err(e.id, ErrorCode::BadRequest, e.message, e.field)
    }

    /// One line of JSON, newline included.
    pub fn to_line(&self) -> String {
        let mut s = serde_json::to_string(self).expect("serialisable");
        s.push('\n');
        s
    }
}

/// The status a client sees (the socket's `status` reply, the Zenoh bridge's
/// `urcan/<arm>/status`): the telemetry, with the TCP pose at the top. Pure, so every
/// transport shows the same JSON.
pub fn status_json(t: &crate::bridge::master::Telemetry, arm: &crate::model::Arm) -> Value {
    let t = &t.clone().with_tcp(arm);
    let mut v = serde_json::to_value(t).expect("serialisable");
    if let Value::Object(m) = &mut v {
        m.insert(
            "tcp".into(),
            serde_json::to_value(t.motion.tcp).expect("serialisable"),
        );
        m.insert(
            "fault_text".into(),
            t.fault
                .as_ref()
                .map_or(Value::Null, |f| Value::from(f.to_string())),
        );
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(line: &str) -> BadRequest {
        parse(line).expect_err(line)
    }

    #[test]
    fn parses_every_command() {
        assert_eq!(
            parse(r#"{"cmd":"status"}"#).unwrap().request,
            Request::Status
        );
        let e = parse(r#"{"id":7,"cmd":"jog","linear":[0.05,0,0],"frame":"tool"}"#).unwrap();
        assert_eq!(e.id, Some(Value::from(7)));
        assert_eq!(
            e.request,
            Request::Jog {
                linear: [0.05, 0.0, 0.0],
                angular: [0.0; 3],
                frame: Frame::Tool
            }
        );
        assert_eq!(
            parse(r#"{"cmd":"jog_joint","joint":3,"speed":-0.1}"#)
                .unwrap()
                .request,
            Request::JogJoint {
                joint: 3,
                speed: -0.1
            }
        );
        assert!(matches!(
            parse(r#"{"cmd":"move_joints","target":[0,-1.9,1.9,-1.57,-1.57,0],"duration":2}"#).unwrap().request,
            Request::MoveJoints { duration: Some(d), speed: None, .. } if d == 2.0
        ));
        assert!(matches!(
            parse(r#"{"cmd":"move_pose","position":[0.4,0.1,0.3],"rotvec":[0,3.14,0]}"#)
                .unwrap()
                .request,
            Request::MovePose { speed: None, .. }
        ));
        assert_eq!(
            parse(r#"{"cmd":"subscribe","rate_hz":50}"#)
                .unwrap()
                .request,
            Request::Subscribe { rate_hz: 50.0 }
        );
        for c in ["enable", "disable", "stop", "reset_fault", "jog_stop"] {
            parse(&format!(r#"{{"cmd":"{c}"}}"#)).unwrap();
        }
        assert_eq!(
            parse(r#"{"cmd":"config"}"#).unwrap().request,
            Request::Config
        );
        assert_eq!(
            parse(r#"{"cmd":"subscribe_frames"}"#).unwrap().request,
            Request::SubscribeFrames { batch_ms: 50 }
        );
        assert_eq!(
            parse(r#"{"cmd":"subscribe_frames","batch_ms":0}"#)
                .unwrap()
                .request,
            Request::SubscribeFrames { batch_ms: 0 }
        );
        // Reading the configuration or the bus never takes the motion ownership.
        assert!(!Request::Config.commands_motion());
        assert!(!Request::SubscribeFrames { batch_ms: 50 }.commands_motion());
    }

    #[test]
    fn bad_requests_name_the_field() {
        assert!(err("{not json").message.contains("not JSON"));
        assert!(err("[1,2]").message.contains("JSON object"));
        assert_eq!(err(r#"{"id":1}"#).field.as_deref(), Some("cmd"));
        let e = err(r#"{"id":"a","cmd":"fly"}"#);
        assert!(e.message.contains("unknown command 'fly'"), "{e}");
        assert_eq!(e.id, Some(Value::from("a")));
        let e = err(r#"{"cmd":"jog","linear":[1,2]}"#);
        assert_eq!(e.field.as_deref(), Some("linear"));
        assert!(e.message.contains("3 numbers"), "{e}");
        let e = err(r#"{"cmd":"jog","linear":[0,"x",0]}"#);
        assert!(e.message.contains("'linear'[1]"), "{e}");
        // JSON has no NaN or infinity; a number too large for f64 is not finite either.
        assert!(err(r#"{"cmd":"jog","linear":[NaN,0,0]}"#)
            .message
            .contains("not JSON"));
        let e = err(r#"{"cmd":"jog","linear":[1e999,0,0]}"#);
        assert!(
            e.message.contains("not JSON") || e.message.contains("finite"),
            "{e}"
        );
        let e = err(r#"{"cmd":"jog","linear":[0,0,0],"frame":"world"}"#);
        assert_eq!(e.field.as_deref(), Some("frame"));
        let e = err(r#"{"cmd":"jog","linear":[0,0,0],"speed":3}"#);
        assert!(e.message.contains("unknown field 'speed'"), "{e}");
        assert!(err(r#"{"cmd":"jog"}"#).message.contains("'linear'"));
        assert_eq!(
            err(r#"{"cmd":"jog_joint","joint":7,"speed":0.1}"#)
                .field
                .as_deref(),
            Some("joint")
        );
        assert_eq!(
            err(r#"{"cmd":"jog_joint","joint":2.5,"speed":0.1}"#)
                .field
                .as_deref(),
            Some("joint")
        );
        assert_eq!(
            err(r#"{"cmd":"jog_joint","joint":2}"#).field.as_deref(),
            Some("speed")
        );
        assert_eq!(
            err(r#"{"cmd":"subscribe","rate_hz":1e6}"#).field.as_deref(),
            Some("rate_hz")
        );
        for ms in ["5", "2000", "12.5", "-50"] {
            let e = err(&format!(r#"{{"cmd":"subscribe_frames","batch_ms":{ms}}}"#));
            assert_eq!(e.field.as_deref(), Some("batch_ms"), "{ms}: {e}");
        }
        assert!(err(r#"{"cmd":"config","verbose":true}"#)
            .message
            .contains("unknown field 'verbose'"));
        assert_eq!(
            err(r#"{"cmd":"move_joints","target":[0,0,0,0,0,0],"speed":2}"#)
                .field
                .as_deref(),
            Some("speed")
        );
        assert_eq!(
            err(r#"{"cmd":"move_pose","position":[0,0,0]}"#)
                .field
                .as_deref(),
            Some("rotvec")
        );
        assert_eq!(
            err(r#"{"cmd":"status","id":[1]}"#).field.as_deref(),
            Some("id")
        );
        let long = format!(r#"{{"cmd":"status","pad":"{}"}}"#, "x".repeat(MAX_LINE));
        assert!(err(&long).message.contains("longer than"));
    }

    #[test]
    fn replies_are_one_line_of_json() {
        let r = Reply::err(
            Some(Value::from(3)),
            ErrorCode::Refused,
            "no".into(),
            Some("linear".into()),
        );
        let l = r.to_line();
        assert!(l.ends_with('\n') && !l[..l.len() - 1].contains('\n'));
        let v: Value = serde_json::from_str(&l).unwrap();
        assert_eq!(v["ok"], false);
        assert_eq!(v["error"]["code"], "refused");
        assert_eq!(v["error"]["field"], "linear");
    }

    proptest::proptest! {
        /// Whatever the bytes, parsing never panics, and a rejection always says something.
        #[test]
        fn any_line_is_answered(s in ".{0,200}") {
            if let Err(e) = parse(&s) {
                proptest::prop_assert!(!e.message.is_empty());
            }
        }
    }
}
