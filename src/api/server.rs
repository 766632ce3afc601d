//! The control socket's server: a Unix socket (mode 0600) inside `urcan run` and
//! `urcan demo --serve`, one task per client, feeding the master's command inbox and reading
//! its telemetry slot.
//!
//! Rules: any number of clients may read (`status`, `subscribe`); one at a time may command
//! motion — the first to send a motion request owns motion until it disconnects. A client that
//! sends and never reads cannot hold up anything: pushed telemetry and events go through a
//! bounded queue and are dropped (counted) when it is full, and replies wait only in that
//! client's own task. A client that disconnects while jogging stops its jog (the engine's
//! deadman would stop it anyway, 100 ms later). Relayed bus frames (`subscribe_frames`) are
//! batched on a thread of their own per client ([`super::tap::relay`]) into the same queue.

use super::protocol::{parse, ErrorCode, Reply, Request, MAX_LINE};
use super::to_command;
use crate::bridge::master::{Command, Event, TelemetrySlot};
use crate::bridge::service::{CommandSender, Request as MasterRequest};
use crate::control::MotionCommand;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::{UnixListener, UnixStream};
use tokio::sync::{broadcast, mpsc};

/// Queue of lines to one client; beyond it pushed lines are dropped.
const CLIENT_QUEUE: usize = 256;

/// What the server needs of the bridge.
#[derive(Clone)]
pub struct Bridge {
    /// The master's inbox.
    pub commands: CommandSender,
    /// Its telemetry.
    pub telemetry: TelemetrySlot,
    /// Its events.
    pub events: broadcast::Sender<Event>,
    /// The arm's kinematics, for the TCP pose in status replies.
    pub arm: crate::model::Arm,
    /// The reply to `config` ([`bridge_info`]), computed once.
    pub info: Value,
    /// Every frame on the bus, for `subscribe_frames` (None: this bridge relays none).
    pub frames: Option<super::tap::FrameTap>,
}

/// What `config` answers: the configuration the bridge runs with (joint limits, bus timing:
/// a client scales, bounds and decodes with the same numbers), whether the drives run CSP, the
/// bus budget `urcan busload` computes for that mode, and the jog limits of the motion layer
/// (`JogLimits::default()`, which `bridge::motion` installs; there is no `[jog]` table yet).
pub fn bridge_info(cfg: &crate::config::Config, csp: bool) -> Value {
    serde_json::json!({
        "config": cfg,
        "csp": csp,
        "budget": crate::bridge::budget::compute(cfg, csp),
        "jog_limits": crate::control::JogLimits::default(),
    })
}

/// A bound control socket; the file is removed when it is dropped.
pub struct Server {
    listener: UnixListener,
    path: PathBuf,
}

impl Server {
    /// What [`Server::bind`] would refuse, checked without binding: a socket in use by a
    /// running urcan, a directory that does not exist, a path too long for a Unix socket
    /// address. For callers that open other things first (`urcan run` opens the interface).
    pub fn check_path(path: &Path) -> Result<(), String> {
        // sun_path holds 108 bytes, the terminating NUL included.
        let len = path.as_os_str().len();
        if len >= 108 {
            return Err(format!(
                "control socket path {} is {len} bytes; a Unix socket path must be shorter \
                 than 108",
                path.display()
            ));
        }
        if path.exists() && std::os::unix::net::UnixStream::connect(path).is_ok() {
            return Err(format!(
                "control socket {} is in use by a running urcan (stop it first, or pass --socket)",
                path.display()
            ));
        }
        if let Some(dir) = path.parent() {
            if !dir.as_os_str().is_empty() && !dir.is_dir() {
                return Err(format!(
                    "control socket directory {} does not exist",
                    dir.display()
                ));
            }
        }
        Ok(())
    }

    /// Binds `path` with mode 0600. A socket file that no process answers on (left by a
    /// crash) is removed first; one that answers belongs to a live instance: refused.
    pub fn bind(path: &Path) -> Result<Self, String> {
        if path.exists() {
            match std::os::unix::net::UnixStream::connect(path) {
                Ok(_) => {
                    return Err(format!(
                        "control socket {} is in use by a running urcan (stop it first, or pass --socket)",
                        path.display()
                    ))
                }
                Err(_) => std::fs::remove_file(path)
                    .map_err(|e| format!("removing stale socket {}: {e}", path.display()))?,
            }
        }
        if let Some(dir) = path.parent() {
            if !dir.as_os_str().is_empty() && !dir.exists() {
                return Err(format!(
                    "control socket directory {} does not exist",
                    dir.display()
                ));
            }
        }
        // Create it unreachable for others from the first instant: umask 0177 around bind.
        #[allow(unsafe_code)]
        let old = unsafe { libc::umask(0o177) };
        let r = UnixListener::bind(path);
        #[allow(unsafe_code)]
        unsafe {
            libc::umask(old)
        };
        let listener = r.map_err(|e| format!("binding control socket {}: {e}", path.display()))?;
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600))
            .map_err(|e| format!("chmod 0600 {}: {e}", path.display()))?;
        Ok(Self {
            listener,
            path: path.to_path_buf(),
        })
    }

    /// Where it listens.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Accepts clients until the task is dropped.
    pub async fn serve(self, bridge: Bridge) {
        let owner = Arc::new(Mutex::new(None::<u64>));
        let next_id = AtomicU64::new(1);
        loop {
            match self.listener.accept().await {
                Ok((stream, _)) => {
                    let id = next_id.fetch_add(1, Ordering::Relaxed);
                    tokio::spawn(client(stream, id, bridge.clone(), owner.clone()));
                }
                Err(e) => {
                    tracing::warn!("control socket {}: accept: {e}", self.path.display());
                    tokio::time::sleep(std::time::Duration::from_millis(50)).await;
                }
            }
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Reads one line of at most [`MAX_LINE`] bytes. `Ok(None)` at end of stream; an overlong
/// line is consumed to its newline and reported as `Err(len)`.
async fn read_line<R: tokio::io::AsyncBufRead + Unpin>(
    r: &mut R,
    buf: &mut Vec<u8>,
) -> std::io::Result<Option<Result<(), usize>>> {
    buf.clear();
    let mut total = 0usize;
    loop {
        let chunk = r.fill_buf().await?;
        if chunk.is_empty() {
            return Ok(if total == 0 {
                None
            } else if total > MAX_LINE {
                Some(Err(total))
            } else {
                Some(Ok(()))
            });
        }
        let (take, done) = match chunk.iter().position(|&b| b == b'\n') {
            Some(i) => (i + 1, true),
            None => (chunk.len(), false),
        };
        if total + take <= MAX_LINE + 1 {
            buf.extend_from_slice(&chunk[..take]);
        }
        total += take;
        r.consume(take);
        if done {
            if buf.last() == Some(&b'\n') {
                buf.pop();
            }
            return Ok(Some(if total > MAX_LINE + 1 {
                Err(total)
            } else {
                Ok(())
            }));
        }
    }
}

pub use super::protocol::status_json;

/// Sends a command to the master and waits for its answer.
pub async fn ask(commands: &CommandSender, command: Command) -> Result<(), (ErrorCode, String)> {
    let (tx, rx) = tokio::sync::oneshot::channel();
    commands
        .send(MasterRequest { command, reply: tx })
        .await
        .map_err(|_| (ErrorCode::Unavailable, "the bridge has stopped".to_string()))?;
    match rx.await {
        Ok(Ok(())) => Ok(()),
        Ok(Err(refusal)) => Err((ErrorCode::Refused, refusal.to_string())),
        Err(_) => Err((ErrorCode::Unavailable, "the bridge has stopped".to_string())),
    }
}

async fn client(stream: UnixStream, me: u64, bridge: Bridge, owner: Arc<Mutex<Option<u64>>>) {
    let (rd, mut wr) = stream.into_split();
    let (tx, mut rx) = mpsc::channel::<String>(CLIENT_QUEUE);
    let writer = tokio::spawn(async move {
        while let Some(line) = rx.recv().await {
            if wr.write_all(line.as_bytes()).await.is_err() {
                break;
            }
        }
    });
    let mut rd = BufReader::new(rd);
    let mut buf = Vec::new();
    let mut pusher: Option<tokio::task::JoinHandle<()>> = None;
    // The frame relay's stop flag (its thread ends at the next batch once set).
    let mut relay: Option<Arc<AtomicBool>> = None;
    let mut jogging = false;
    loop {
        let line = match read_line(&mut rd, &mut buf).await {
            Ok(Some(Ok(()))) => String::from_utf8_lossy(&buf).into_owned(),
            Ok(Some(Err(len))) => {
                let r = Reply::err(
                    None,
                    ErrorCode::BadRequest,
                    format!("request line of {len} bytes is longer than {MAX_LINE}"),
                    None,
                );
                if tx.send(r.to_line()).await.is_err() {
                    break;
                }
                continue;
            }
            Ok(None) | Err(_) => break,
        };
        if line.trim().is_empty() {
            continue;
        }
        let reply = match parse(&line) {
            Err(e) => Reply::bad_request(e),
            Ok(env) => {
                let id = env.id.clone();
                match &env.request {
                    Request::Status => match bridge.telemetry.latest() {
                        Some(t) => Reply::ok(id, Some(status_json(&t, &bridge.arm))),
                        None => Reply::err(
                            id,
                            ErrorCode::Unavailable,
                            "no telemetry yet: the bridge is still booting".into(),
                            None,
                        ),
                    },
                    Request::Subscribe { rate_hz } => {
                        if let Some(p) = pusher.take() {
                            p.abort();
                        }
                        if *rate_hz > 0.0 {
                            pusher = Some(tokio::spawn(push(
                                *rate_hz,
                                bridge.telemetry.clone(),
                                bridge.events.subscribe(),
                                tx.clone(),
                                bridge.arm.clone(),
                            )));
                        }
                        Reply::ok(id, None)
                    }
                    Request::Config => Reply::ok(id, Some(bridge.info.clone())),
                    Request::SubscribeFrames { batch_ms } => match &bridge.frames {
                        None => Reply::err(
                            id,
                            ErrorCode::Unavailable,
                            "subscribe_frames: this bridge relays no frames (open the CAN interface itself, e.g. `urcan pendant --iface …`)".into(),
                            None,
                        ),
                        Some(tap) => {
                            if let Some(stop) = relay.take() {
                                stop.store(true, Ordering::Relaxed);
                            }
                            if *batch_ms > 0 {
                                let stop = Arc::new(AtomicBool::new(false));
                                let (rx, tx, s) = (tap.subscribe(), tx.clone(), stop.clone());
                                let batch = std::time::Duration::from_millis(*batch_ms);
                                let spawned = std::thread::Builder::new()
                                    .name(format!("urcan-frames-{me}"))
                                    .spawn(move || super::tap::relay(rx, tx, batch, s));
                                match spawned {
                                    Ok(_) => {
                                        relay = Some(stop);
                                        Reply::ok(id, None)
                                    }
                                    Err(e) => Reply::err(
                                        id,
                                        ErrorCode::Unavailable,
                                        format!("subscribe_frames: no relay thread: {e}"),
                                        None,
                                    ),
                                }
                            } else {
                                Reply::ok(id, None)
                            }
                        }
                    },
                    req => {
                        let mine = {
                            let mut o = owner.lock().unwrap_or_else(|p| p.into_inner());
                            match *o {
                                None => {
                                    *o = Some(me);
                                    true
                                }
                                Some(x) => x == me,
                            }
                        };
                        if !mine {
                            Reply::err(id, ErrorCode::Busy, format!("{}: another client is commanding motion (one at a time; reading is always allowed)", req.name()), None)
                        } else {
                            let cmd = to_command(req).expect("a motion request maps to a command");
                            match ask(&bridge.commands, cmd).await {
                                Ok(()) => {
                                    jogging = matches!(
                                        req,
                                        Request::Jog { .. } | Request::JogJoint { .. }
                                    );
                                    Reply::ok(id, None)
                                }
                                Err((code, message)) => Reply::err(id, code, message, None),
                            }
                        }
                    }
                }
            }
        };
        if tx.send(reply.to_line()).await.is_err() {
            break;
        }
    }
    if let Some(p) = pusher {
        p.abort();
    }
    if let Some(stop) = relay {
        stop.store(true, Ordering::Relaxed);
    }
    let was_owner = {
        let mut o = owner.lock().unwrap_or_else(|p| p.into_inner());
        let w = *o == Some(me);
        if w {
            *o = None;
        }
        w
    };
    if was_owner && jogging {
        let _ = ask(
            &bridge.commands,
            Command::Motion(MotionCommand::Jog(crate::control::jog::JogInput::Stop)),
        )
        .await;
    }
    drop(tx);
    let _ = writer.await;
    // Drain whatever the client sent after closing its write side.
    let _ = rd.read_to_end(&mut Vec::new()).await;
}

/// Pushes telemetry at `rate_hz` and every event; drops lines when the client's queue is full.
async fn push(
    rate_hz: f64,
    slot: TelemetrySlot,
    mut events: broadcast::Receiver<Event>,
    tx: mpsc::Sender<String>,
    arm: crate::model::Arm,
) {
    let mut tick = tokio::time::interval(std::time::Duration::from_secs_f64(1.0 / rate_hz));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut seen = 0u64;
    loop {
        tokio::select! {
            _ = tick.tick() => {
                if let Some(t) = slot.latest() {
                    if t.seq != seen {
                        seen = t.seq;
                        let line = format!("{}\n", serde_json::json!({ "telemetry": status_json(&t, &arm) }));
                        if let Err(mpsc::error::TrySendError::Closed(_)) = tx.try_send(line) {
                            return;
                        }
                    }
                }
            }
            ev = events.recv() => match ev {
                Ok(e) => {
                    let line = format!("{}\n", serde_json::json!({ "event": e, "text": e.to_string() }));
                    if let Err(mpsc::error::TrySendError::Closed(_)) = tx.try_send(line) {
                        return;
                    }
                }
                Err(broadcast::error::RecvError::Lagged(_)) => {}
                Err(broadcast::error::RecvError::Closed) => return,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `config` answers what the bridge runs with; a bridge without a frame tap refuses
    /// `subscribe_frames` as unavailable and says where frames can be had instead.
    #[tokio::test(flavor = "current_thread")]
    async fn config_and_a_bridge_without_a_tap() {
        let dir = std::env::temp_dir().join(format!(
            "urcan-server-test-{}-{}",
            std::process::id(),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("s.sock");
        let server = Server::bind(&path).unwrap();
        let cfg = crate::config::Config::preset("ur5").unwrap();
        let (commands, _inbox) = crate::bridge::service::inbox();
        let bridge = Bridge {
            commands,
            telemetry: TelemetrySlot::new(),
            events: broadcast::channel(4).0,
            arm: crate::model::Arm::from_config(&cfg),
            info: bridge_info(&cfg, false),
            frames: None,
        };
        let task = tokio::spawn(server.serve(bridge));
        let (r, mut w) = UnixStream::connect(&path).await.unwrap().into_split();
        let mut lines = BufReader::new(r).lines();
        w.write_all(b"{\"id\":1,\"cmd\":\"config\"}\n{\"id\":2,\"cmd\":\"subscribe_frames\"}\n")
            .await
            .unwrap();
        let mut replies = Vec::new();
        for _ in 0..2 {
            let l = lines.next_line().await.unwrap().unwrap();
            replies.push(serde_json::from_str::<Value>(&l).unwrap());
        }
        let (a, b) = (&replies[0], &replies[1]);
        assert_eq!(a["result"]["config"]["name"], "UR5", "{a}");
        assert_eq!(a["result"]["budget"]["frames_per_cycle"], 13, "{a}");
        assert_eq!(b["error"]["code"], "unavailable", "{b}");
        assert!(
            b["error"]["message"].as_str().unwrap().contains("--iface"),
            "{b}"
        );
        task.abort();
        let _ = task.await;
        let _ = std::fs::remove_dir_all(&dir);
    }
}
