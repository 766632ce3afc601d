//! The pendant's connections: the control socket (a reader thread turning lines into
//! [`Incoming`] messages, requests written from the UI thread) and, with `--iface`, a SocketCAN
//! reader thread. Threads, not async: the UI loop polls the terminal and drains one channel,
//! and a socket that blocks never freezes the screen.

use super::snapshot::{BridgeInfo, Snapshot};
use crate::api::protocol::{Frame, Request};
use crate::api::tap::{parse_frames, TappedFrame};
use serde_json::{json, Value};
use std::collections::HashMap;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::sync::mpsc::Sender;
use std::time::Duration;

/// Telemetry rate the pendant subscribes at, Hz (it redraws at 25 Hz; the plots get 30 points
/// a second).
pub const TELEMETRY_HZ: f64 = 30.0;

/// Batch period of relayed frames, ms.
pub const FRAME_BATCH_MS: u64 = 50;

/// What the threads hand to the UI.
#[derive(Debug, Clone, PartialEq)]
pub enum Incoming {
    /// A telemetry push.
    Telemetry(Box<Snapshot>),
    /// A master event: its kind and text.
    Event {
        /// `fault`, `running`, ….
        kind: String,
        /// For people.
        text: String,
    },
    /// Frames and how many were lost before them.
    Frames(Vec<TappedFrame>, u64),
    /// The reply to request `id`.
    Reply {
        /// Its id.
        id: u64,
        /// Accepted.
        ok: bool,
        /// Error code when refused.
        code: String,
        /// Error message when refused.
        message: String,
    },
    /// The socket closed or failed: the pendant must quit (the bridge's deadman stops a jog).
    Closed(String),
    /// The CAN interface could not be read.
    BusError(String),
}

/// Reads one line from the bridge (pure).
pub fn parse_line(line: &str) -> Option<Incoming> {
    let v: Value = serde_json::from_str(line).ok()?;
    if let Some(t) = v.get("telemetry") {
        return serde_json::from_value(t.clone())
            .ok()
            .map(|s| Incoming::Telemetry(Box::new(s)));
    }
    if let Some(e) = v.get("event") {
        return Some(Incoming::Event {
            kind: e["kind"].as_str().unwrap_or("").to_string(),
            text: v["text"].as_str().unwrap_or("").to_string(),
        });
    }
    if v.get("frames").is_some() {
        return parse_frames(&v)
            .ok()
            .map(|(f, lost)| Incoming::Frames(f, lost));
    }
    let id = v.get("id")?.as_u64()?;
    Some(Incoming::Reply {
        id,
        ok: v["ok"] == true,
        code: v["error"]["code"].as_str().unwrap_or("").to_string(),
        message: v["error"]["message"].as_str().unwrap_or("").to_string(),
    })
}

/// One request line, as [`crate::api::protocol::parse`] reads it back.
pub fn request_line(id: u64, req: &Request) -> String {
    let mut v = json!({ "id": id, "cmd": req.name() });
    let fields = match req {
        Request::Subscribe { rate_hz } => json!({ "rate_hz": rate_hz }),
        Request::SubscribeFrames { batch_ms } => json!({ "batch_ms": batch_ms }),
        Request::Jog {
            linear,
            angular,
            frame,
        } => json!({
            "linear": linear,
            "angular": angular,
            "frame": match frame { Frame::Base => "base", Frame::Tool => "tool" },
        }),
        Request::JogJoint { joint, speed } => json!({ "joint": joint, "speed": speed }),
        Request::MoveJoints {
            target,
            duration,
            speed,
        } => json!({ "target": target, "duration": duration, "speed": speed }),
        Request::MovePose {
            position,
            rotvec,
            speed,
        } => json!({ "position": position, "rotvec": rotvec, "speed": speed }),
        _ => json!({}),
    };
    if let (Value::Object(m), Value::Object(f)) = (&mut v, fields) {
        m.extend(f);
    }
    let mut s = v.to_string();
    s.push('\n');
    s
}

/// The writing half of the connection and what each outstanding request was.
pub struct Link {
    writer: UnixStream,
    next_id: u64,
    pending: HashMap<u64, &'static str>,
}

/// A connected bridge, before the reader thread starts.
pub struct Connected {
    /// The writing half.
    pub link: Link,
    /// The bridge's configuration.
    pub info: BridgeInfo,
    /// Its status right now (None while it boots).
    pub status: Option<Snapshot>,
    reader: BufReader<UnixStream>,
}

fn io(path: &Path, e: impl std::fmt::Display) -> String {
    format!("control socket {}: {e}", path.display())
}

/// Reads lines until the reply to `id`: its `result`, or the error.
fn wait_reply(r: &mut BufReader<UnixStream>, id: u64, path: &Path) -> Result<Value, String> {
    loop {
        let mut line = String::new();
        if r.read_line(&mut line).map_err(|e| io(path, e))? == 0 {
            return Err(io(path, "the bridge closed the connection"));
        }
        let Ok(v) = serde_json::from_str::<Value>(&line) else {
            continue;
        };
        if v.get("id") != Some(&Value::from(id)) {
            continue;
        }
        if v["ok"] == true {
            return Ok(v.get("result").cloned().unwrap_or(Value::Null));
        }
        return Err(v["error"]["message"]
            .as_str()
            .unwrap_or("refused")
            .to_string());
    }
}

impl Connected {
    /// Connects, reads the configuration and the status, and subscribes to telemetry and
    /// events (and to frames when `relay`). Everything here happens before the terminal is
    /// taken over, so a failure prints as a plain error.
    pub fn open(path: &Path, relay: bool) -> Result<(Self, Option<String>), String> {
        let s = UnixStream::connect(path).map_err(|e| {
            format!(
                "no urcan bridge at {} ({e}); start one with `urcan run --iface …` or `urcan demo --serve`, or pass --socket",
                path.display()
            )
        })?;
        let _ = s.set_write_timeout(Some(Duration::from_secs(2)));
        let _ = s.set_read_timeout(Some(Duration::from_secs(10)));
        let writer = s.try_clone().map_err(|e| io(path, e))?;
        let mut reader = BufReader::new(s);
        let mut link = Link {
            writer,
            next_id: 1,
            pending: HashMap::new(),
        };
        let id = link.send(&Request::Config)?;
        let info = wait_reply(&mut reader, id, path)
            .and_then(|v| serde_json::from_value::<BridgeInfo>(v).map_err(|e| io(path, e)))
            .map_err(|e| format!("asking the bridge for its configuration: {e}"))?;
        let id = link.send(&Request::Status)?;
        let status = wait_reply(&mut reader, id, path)
            .ok()
            .and_then(|v| serde_json::from_value(v).ok());
        let id = link.send(&Request::Subscribe {
            rate_hz: TELEMETRY_HZ,
        })?;
        wait_reply(&mut reader, id, path)?;
        let mut relay_error = None;
        if relay {
            let id = link.send(&Request::SubscribeFrames {
                batch_ms: FRAME_BATCH_MS,
            })?;
            relay_error = wait_reply(&mut reader, id, path).err();
        }
        link.pending.clear();
        // From here the reader thread waits as long as the bridge is quiet.
        let _ = reader.get_ref().set_read_timeout(None);
        Ok((
            Self {
                link,
                info,
                status,
                reader,
            },
            relay_error,
        ))
    }

    /// Starts the reader thread; returns the writing half.
    pub fn start(self, tx: Sender<Incoming>) -> Link {
        let mut reader = self.reader;
        std::thread::Builder::new()
            .name("urcan-pendant-socket".into())
            .spawn(move || {
                let mut line = String::new();
                loop {
                    line.clear();
                    let why = match reader.read_line(&mut line) {
                        Ok(0) => "the bridge closed the connection".to_string(),
                        Ok(_) => {
                            if let Some(m) = parse_line(&line) {
                                if tx.send(m).is_err() {
                                    return;
                                }
                            }
                            continue;
                        }
                        Err(e) => e.to_string(),
                    };
                    let _ = tx.send(Incoming::Closed(why));
                    return;
                }
            })
            .expect("spawning the socket reader thread");
        self.link
    }
}

impl Link {
    /// Sends a request; returns its id. A write error means the connection is gone.
    pub fn send(&mut self, req: &Request) -> Result<u64, String> {
        let id = self.next_id;
        self.next_id += 1;
        self.writer
            .write_all(request_line(id, req).as_bytes())
            .map_err(|e| format!("writing to the bridge: {e}"))?;
        self.pending.insert(id, req.name());
        if self.pending.len() > 10_000 {
            // Replies that never came (cannot happen with a well-behaved bridge): forget the
            // oldest rather than grow.
            let oldest = *self.pending.keys().min().expect("non-empty");
            self.pending.remove(&oldest);
        }
        Ok(id)
    }

    /// The command a reply answers (once).
    pub fn answered(&mut self, id: u64) -> Option<&'static str> {
        self.pending.remove(&id)
    }
}

/// Reads `iface` (SocketCAN) on a thread of its own and hands frames to the UI in batches.
#[cfg(target_os = "linux")]
pub fn spawn_iface(iface: String, tx: Sender<Incoming>) {
    use crate::bus::{Bus, BusErrorKind, BusEvent};
    let _ = std::thread::Builder::new()
        .name("urcan-pendant-can".into())
        .spawn(move || {
            let rt = match tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            {
                Ok(rt) => rt,
                Err(e) => {
                    let _ = tx.send(Incoming::BusError(format!("tokio runtime: {e}")));
                    return;
                }
            };
            rt.block_on(async move {
                let bus = match Bus::socketcan(&iface) {
                    Ok(b) => b,
                    Err(e) => {
                        let _ = tx.send(Incoming::BusError(e.to_string()));
                        return;
                    }
                };
                let mut tick = tokio::time::interval(Duration::from_millis(FRAME_BATCH_MS));
                let (mut batch, mut lost) = (Vec::new(), 0u64);
                loop {
                    tokio::select! {
                        ev = bus.recv() => match ev {
                            Ok(BusEvent::Frame { frame, timestamp_us }) => {
                                batch.push(TappedFrame { t_us: timestamp_us, frame });
                            }
                            Ok(BusEvent::Error(BusErrorKind::RxOverflow { dropped })) => lost += dropped,
                            Ok(BusEvent::Error(_)) => {}
                            Err(e) => {
                                let _ = tx.send(Incoming::BusError(e.to_string()));
                                return;
                            }
                        },
                        _ = tick.tick() => {
                            if !batch.is_empty() || lost > 0 {
                                let m = Incoming::Frames(std::mem::take(&mut batch), lost);
                                lost = 0;
                                if tx.send(m).is_err() {
                                    return;
                                }
                            }
                        }
                    }
                }
            });
        });
}

/// SocketCAN exists only on Linux.
#[cfg(not(target_os = "linux"))]
pub fn spawn_iface(iface: String, tx: Sender<Incoming>) {
    let _ = tx.send(Incoming::BusError(format!(
        "--iface {iface}: SocketCAN needs Linux"
    )));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::api::protocol::parse;

    /// Every request the pendant sends is one the server parses back to the same request.
    #[test]
    fn requests_round_trip_through_the_protocol_parser() {
        let reqs = [
            Request::Status,
            Request::Config,
            Request::Subscribe { rate_hz: 30.0 },
            Request::SubscribeFrames { batch_ms: 50 },
            Request::Enable,
            Request::Disable,
            Request::ResetFault,
            Request::JogStop,
            Request::Jog {
                linear: [0.025, 0.0, 0.0],
                angular: [0.0, 0.0, -0.1],
                frame: Frame::Tool,
            },
            Request::JogJoint {
                joint: 6,
                speed: -0.2,
            },
        ];
        for (i, r) in reqs.iter().enumerate() {
            let line = request_line(i as u64, r);
            assert!(line.ends_with('\n'));
            let env = parse(line.trim_end()).unwrap_or_else(|e| panic!("{line}: {e}"));
            assert_eq!(&env.request, r);
            assert_eq!(env.id, Some(Value::from(i as u64)));
        }
    }

    #[test]
    fn parses_every_kind_of_line() {
        match parse_line(r#"{"telemetry": {"seq": 3, "phase": "running"}}"#) {
            Some(Incoming::Telemetry(s)) => assert_eq!((s.seq, s.phase.as_str()), (3, "running")),
            m => panic!("{m:?}"),
        }
        assert_eq!(
            parse_line(r#"{"event": {"kind": "fault", "at": 1}, "text": "node 4: fault"}"#),
            Some(Incoming::Event {
                kind: "fault".into(),
                text: "node 4: fault".into()
            })
        );
        match parse_line(r#"{"frames": [[5, 128, ""]], "lost": 2}"#) {
            Some(Incoming::Frames(f, 2)) => assert_eq!(f[0].frame.id(), 0x080),
            m => panic!("{m:?}"),
        }
        assert_eq!(
            parse_line(
                r#"{"id": 9, "ok": false, "error": {"code": "busy", "message": "another"}}"#
            ),
            Some(Incoming::Reply {
                id: 9,
                ok: false,
                code: "busy".into(),
                message: "another".into()
            })
        );
        assert_eq!(parse_line("not json"), None);
        assert_eq!(parse_line(r#"{"something": 1}"#), None);
    }
}
