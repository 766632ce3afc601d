//! The Zenoh session of a running bridge: the I/O around [`super::rmw`]'s mapping.
//!
//! The session lives on a thread of its own with its own tokio runtime, and reads the
//! master's [`TelemetrySlot`] at its own rate (a short lock and a clone, as the control
//! socket does): the cycle never waits on the network, whatever a subscriber, a router or the
//! link does. Publishers drop samples on a congested link instead of blocking
//! (`CongestionControl::Drop`), so a stalled subscriber slows nobody but itself.

use std::time::Duration;

use zenoh::qos::CongestionControl;

use super::options::NetOptions;
use super::rmw::{self, Attachment, EntityKind, Node, Qos, Topic};
use crate::bridge::master::{Telemetry, TelemetrySlot};
use crate::config::Config;
use crate::model::Arm;
use crate::record::convert;
use crate::ros2::schema;
use crate::ros2::Message;

/// What the session did, for the run's report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct NetSummary {
    /// `/joint_states` samples put.
    pub joint_states: u64,
    /// `/diagnostics` samples put.
    pub diagnostics: u64,
    /// `urcan/<arm>/status` samples put.
    pub status: u64,
}

/// A running Zenoh session of one bridge; [`NetBridge::stop`] ends it.
#[derive(Debug)]
pub struct NetBridge {
    zid: String,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<Result<NetSummary, String>>>,
}

/// One publisher of the ROS 2 graph: its Zenoh publisher, its token (kept alive) and its
/// attachment's sequence.
struct RosPublisher {
    publisher: zenoh::pubsub::Publisher<'static>,
    _token: zenoh::liveliness::LivelinessToken,
    gid: [u8; 16],
    seq: i64,
}

impl RosPublisher {
    async fn put(&mut self, payload: Vec<u8>) -> Result<(), String> {
        self.seq += 1;
        let a = Attachment {
            sequence_number: self.seq,
            source_timestamp: crate::record::wall_epoch_ns() as i64,
            source_gid: self.gid,
        };
        self.publisher
            .put(payload)
            .attachment(a.encode().to_vec())
            .await
            .map_err(|e| format!("zenoh: publishing on {}: {e}", self.publisher.key_expr()))
    }
}

impl NetBridge {
    /// Opens the session (on its own thread), declares the node, its publishers and their
    /// liveliness tokens, and starts publishing what `slot` holds. Returns once the session is
    /// open, or with the reason it could not be (a bad configuration, an endpoint in use).
    pub async fn start(
        opts: NetOptions,
        cfg: &Config,
        slot: TelemetrySlot,
    ) -> Result<Self, String> {
        let (ready_tx, ready_rx) = tokio::sync::oneshot::channel();
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel();
        let names = cfg.joint_names();
        let node_ids: [u8; 6] = std::array::from_fn(|j| cfg.joints[j].node_id);
        let arm = Arm::from_config(cfg);
        let thread = std::thread::Builder::new()
            .name("urcan-zenoh".into())
            .spawn(move || {
                let rt = tokio::runtime::Builder::new_multi_thread()
                    .worker_threads(1)
                    .thread_name("urcan-zenoh-rt")
                    .enable_all()
                    .build()
                    .map_err(|e| format!("zenoh: starting its runtime: {e}"))?;
                let ctx = Context {
                    names,
                    node_ids,
                    arm,
                    slot,
                };
                rt.block_on(session_main(opts, ctx, ready_tx, stop_rx))
            })
            .map_err(|e| format!("zenoh: starting its thread: {e}"))?;
        match ready_rx.await {
            Ok(zid) => Ok(Self {
                zid,
                stop: Some(stop_tx),
                thread: Some(thread),
            }),
            // The thread ended before the session was up: its result says why.
            Err(_) => Err(join(thread)
                .err()
                .unwrap_or_else(|| "zenoh: the session ended at its start".into())),
        }
    }

    /// The session's Zenoh id (as its tokens carry it).
    pub fn zid(&self) -> &str {
        &self.zid
    }

    /// Withdraws the tokens, closes the session and returns what it did.
    pub async fn stop(mut self) -> Result<NetSummary, String> {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        let thread = self.thread.take().expect("joined once");
        tokio::task::spawn_blocking(move || join(thread))
            .await
            .map_err(|e| format!("zenoh: {e}"))?
    }
}

impl Drop for NetBridge {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
    }
}

fn join(t: std::thread::JoinHandle<Result<NetSummary, String>>) -> Result<NetSummary, String> {
    t.join()
        .unwrap_or_else(|_| Err("zenoh: its thread panicked".into()))
}

struct Context {
    names: [String; 6],
    node_ids: [u8; 6],
    arm: Arm,
    slot: TelemetrySlot,
}

async fn declare(
    session: &zenoh::Session,
    node: &Node,
    id: u64,
    topic: &Topic,
    domain: u32,
) -> Result<RosPublisher, String> {
    let token = rmw::entity_token(node, id, EntityKind::Publisher, topic, &Qos::ROS_DEFAULT);
    let gid = rmw::gid(&token);
    let tok = session
        .liveliness()
        .declare_token(token.clone())
        .await
        .map_err(|e| format!("zenoh: declaring {token}: {e}"))?;
    let key = topic.keyexpr(domain);
    let publisher = session
        .declare_publisher(key.clone())
        .congestion_control(CongestionControl::Drop)
        .await
        .map_err(|e| format!("zenoh: declaring the publisher {key}: {e}"))?;
    Ok(RosPublisher {
        publisher,
        _token: tok,
        gid,
        seq: 0,
    })
}

async fn session_main(
    opts: NetOptions,
    ctx: Context,
    ready: tokio::sync::oneshot::Sender<String>,
    mut stop: tokio::sync::oneshot::Receiver<()>,
) -> Result<NetSummary, String> {
    let text = opts.session_config().to_string();
    let config =
        zenoh::Config::from_json5(&text).map_err(|e| format!("zenoh configuration: {e}"))?;
    let session = zenoh::open(config)
        .await
        .map_err(|e| format!("zenoh: opening the session: {e}"))?;
    let zid = session.zid().to_string();
    let node = Node::new(opts.domain, &zid, &opts.arm);
    let node_token = rmw::node_token(&node);
    let _node_token = session
        .liveliness()
        .declare_token(node_token.clone())
        .await
        .map_err(|e| format!("zenoh: declaring {node_token}: {e}"))?;
    let d = opts.domain;
    let tcp_topic = format!("/{}/tcp_pose", opts.arm);
    let mut joints = declare(
        &session,
        &node,
        1,
        &Topic::new("/joint_states", &schema::JOINT_STATE),
        d,
    )
    .await?;
    let mut tcp = declare(
        &session,
        &node,
        2,
        &Topic::new(&tcp_topic, &schema::POSE_STAMPED),
        d,
    )
    .await?;
    let mut diag = declare(
        &session,
        &node,
        3,
        &Topic::new("/diagnostics", &schema::DIAGNOSTIC_ARRAY),
        d,
    )
    .await?;
    let status_key = super::keyspace::status_key(&opts.arm);
    let status = session
        .declare_publisher(status_key.clone())
        .congestion_control(CongestionControl::Drop)
        .await
        .map_err(|e| format!("zenoh: declaring the publisher {status_key}: {e}"))?;
    let status_every = Duration::from_secs_f64(1.0 / super::keyspace::STATUS_HZ);
    let mut status_at: Option<tokio::time::Instant> = None;
    let _ = ready.send(zid);

    let epoch_ns = crate::record::wall_epoch_ns();
    let mut diagnostics = convert::Diagnostics::default();
    let mut summary = NetSummary::default();
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / opts.joint_states_hz));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_seq = 0;
    let result = loop {
        tokio::select! {
            _ = &mut stop => break Ok(()),
            _ = tick.tick() => {}
        }
        let Some(t) = ctx.slot.latest() else { continue };
        if t.seq == last_seq {
            continue;
        }
        last_seq = t.seq;
        let t: Telemetry = t.with_tcp(&ctx.arm);
        let t_ns = epoch_ns + t.at_us.as_micros() * 1000;
        let step = async {
            joints
                .put(convert::joint_state(&t, &ctx.names, t_ns).encode())
                .await?;
            summary.joint_states += 1;
            tcp.put(convert::tcp_pose(&t, t_ns).encode()).await?;
            if let Some(m) = diagnostics.due(&t, &ctx.node_ids, &ctx.names, t_ns) {
                diag.put(m.encode()).await?;
                summary.diagnostics += 1;
            }
            let now = tokio::time::Instant::now();
            if status_at.is_none_or(|at| now >= at + status_every) {
                status_at = Some(now);
                let json = crate::api::protocol::status_json(&t, &ctx.arm).to_string();
                status
                    .put(json)
                    .await
                    .map_err(|e| format!("zenoh: publishing on {status_key}: {e}"))?;
                summary.status += 1;
            }
            Ok::<_, String>(())
        };
        if let Err(e) = step.await {
            // Said now, not only at the end: the bridge runs on without the network.
            tracing::error!("{e}; the Zenoh session stops publishing");
            break Err(e);
        }
    };
    drop((joints, tcp, diag, status));
    let closed = session
        .close()
        .await
        .map_err(|e| format!("zenoh: closing the session: {e}"));
    result.and(closed).map(|_| summary)
}

/// Reads one `urcan/<arm>/status` sample (the bridge named `opts.arm`) over a client session
/// of its own, waiting at most `timeout`; the JSON as the control socket's `status` gives it.
pub fn read_status(opts: &NetOptions, timeout: Duration) -> Result<serde_json::Value, String> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .map_err(|e| format!("zenoh: starting its runtime: {e}"))?;
    let key = super::keyspace::status_key(&opts.arm);
    rt.block_on(async {
        let text = opts.client_config().to_string();
        let config =
            zenoh::Config::from_json5(&text).map_err(|e| format!("zenoh configuration: {e}"))?;
        let session = zenoh::open(config)
            .await
            .map_err(|e| format!("zenoh: opening the session: {e}"))?;
        let sub = session
            .declare_subscriber(key.clone())
            .await
            .map_err(|e| format!("zenoh: subscribing to {key}: {e}"))?;
        let sample = tokio::time::timeout(timeout, sub.recv_async()).await;
        let _ = session.close().await;
        let sample = sample
            .map_err(|_| {
                format!(
                    "no status on {key} within {:.1} s: is a bridge `--arm {}` reachable \
                     through the endpoints given?",
                    timeout.as_secs_f64(),
                    opts.arm
                )
            })?
            .map_err(|e| format!("zenoh: {key}: {e}"))?;
        let bytes = sample.payload().to_bytes();
        serde_json::from_slice(&bytes).map_err(|e| format!("{key}: not the status JSON: {e}"))
    })
}
