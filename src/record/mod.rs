//! `--record FILE.mcap`: a run's telemetry and every CAN frame as ROS 2 messages in an MCAP
//! file that Foxglove, rosbag2 and any MCAP reader open.
//!
//! | topic | type | what |
//! |---|---|---|
//! | `/joint_states` | sensor_msgs/msg/JointState | every cycle: the config's joint names, link angle, velocity, joint torque |
//! | `/<arm>/tcp_pose` | geometry_msgs/msg/PoseStamped | every cycle: the measured TCP in frame `base` |
//! | `/diagnostics` | diagnostic_msgs/msg/DiagnosticArray | at 1 Hz and on every change: phase, fault, cycle statistics, each drive's CiA 402 state |
//! | `/<arm>/can` | can_msgs/msg/Frame | every frame on the bus, stamped with its bus time (candump's timestamp) |
//!
//! Schemas are `ros2msg` (the `.msg` texts of [`crate::ros2::schema`]), messages `cdr`.
//!
//! Why it cannot hold up the cycle: the cycle's side ([`Recorder::telemetry_tap`],
//! [`FrameSink::offer`]) is a clone and a `try_send` into a bounded channel; a full channel
//! drops the record and counts it ([`RecordSummary`] says how many of each). On the virtual
//! clock (`urcan sim`, `urcan demo`) no cycle has a deadline, so there the recorder is
//! lossless ([`RecordOptions::lossless`]): a full channel makes the simulation wait for the
//! writer instead, and the file holds every snapshot and frame. Everything else —
//! forward kinematics for the TCP, CDR encoding, the file — runs on the recorder's own thread.
//! Chunks are closed every [`CHUNK_INTERVAL`] or [`CHUNK_BYTES`], whichever comes first, so a
//! process killed outright leaves a file readable up to at most that much before the kill;
//! [`Recorder::finish`] (and dropping the recorder) closes the file with its summary and
//! footer.

pub mod convert;

use crate::bridge::master::{Telemetry, TelemetryTap};
use crate::canopen::CanFrame;
use crate::config::Config;
use crate::mcap::McapWriter;
use crate::model::Arm;
use crate::ros2::schema::{self, TypeDesc};
use crate::ros2::Message;
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Records the channel holds: ~1 s of the default 500 Hz cycle's frames and snapshots.
pub const CHANNEL_CAPACITY: usize = 16 * 1024;
/// A chunk is closed once it holds this many bytes.
pub const CHUNK_BYTES: usize = 256 * 1024;
/// A chunk is closed at least this often (wall time), which bounds what a kill loses.
pub const CHUNK_INTERVAL: Duration = Duration::from_millis(500);
/// The arm's name in topic names until a run is given another.
pub const ARM_NAME: &str = "urcan";

enum Record {
    Telemetry(Box<Telemetry>),
    Frame {
        t_us: u64,
        frame: CanFrame,
    },
    /// The next records are a new run whose clock starts again at 0 (`urcan demo`'s runs):
    /// its times are laid after everything written so far.
    Restart,
    Stop,
}

/// How many records of each kind the full channel dropped.
#[derive(Debug, Default)]
struct Dropped {
    telemetry: AtomicU64,
    frames: AtomicU64,
}

/// What a recording holds, for the run's report.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct RecordSummary {
    /// The file.
    pub path: PathBuf,
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
    /// Telemetry snapshots the full channel dropped (their joint states, poses, diagnostics).
    pub dropped_telemetry: u64,
    /// Frames the full channel dropped.
    pub dropped_frames: u64,
    /// Bytes written.
    pub bytes: u64,
}

impl std::fmt::Display for RecordSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let total: u64 = self.messages.values().sum();
        write!(f, "recorded {}: {total} messages (", self.path.display())?;
        for (i, (t, n)) in self.messages.iter().enumerate() {
            write!(f, "{}{t} {n}", if i > 0 { ", " } else { "" })?;
        }
        write!(
            f,
            "), {} bytes; dropped {} telemetry snapshots, {} frames",
            self.bytes, self.dropped_telemetry, self.dropped_frames
        )
    }
}

/// The cycle's side of the frame channel: cheap to clone, never blocks.
#[derive(Clone)]
pub struct FrameSink {
    tx: SyncSender<Record>,
    dropped: Arc<Dropped>,
    lossless: bool,
}

impl FrameSink {
    /// Offers a frame seen at bus time `t_us` (µs, the telemetry's clock); dropped and counted
    /// if the recorder is behind.
    pub fn offer(&self, t_us: u64, frame: &CanFrame) {
        let r = Record::Frame {
            t_us,
            frame: *frame,
        };
        if !offer(&self.tx, r, self.lossless) {
            self.dropped.frames.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Counts `n` frames the bus reader itself lost (its socket's queue overflowed), so the
    /// summary's count of dropped frames is the whole of what the file lacks.
    pub fn lost(&self, n: u64) {
        self.dropped.frames.fetch_add(n, Ordering::Relaxed);
    }
}

/// `try_send`, or `send` where the recording is lossless; false if the record was not taken.
fn offer(tx: &SyncSender<Record>, r: Record, lossless: bool) -> bool {
    if lossless {
        tx.send(r).is_ok()
    } else {
        tx.try_send(r).is_ok()
    }
}

/// A recording under way; [`Recorder::finish`] ends it (dropping it does too).
pub struct Recorder {
    tx: SyncSender<Record>,
    dropped: Arc<Dropped>,
    lossless: bool,
    epoch_ns: u64,
    thread: Option<JoinHandle<Result<BTreeMap<String, u64>, String>>>,
    path: PathBuf,
}

/// What the recorder needs to know of the arm.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// Topic prefix of the arm's own topics.
    pub arm_name: String,
    /// Added to every bus time (ns): 0 on the virtual clock; the wall time at the start of a
    /// run on the wall clock, so a recording's times are dates.
    pub epoch_ns: u64,
    /// Wait for room in the channel instead of dropping: only where nothing has a deadline
    /// (the virtual clock).
    pub lossless: bool,
}

impl Default for RecordOptions {
    fn default() -> Self {
        Self {
            arm_name: ARM_NAME.to_string(),
            epoch_ns: 0,
            lossless: false,
        }
    }
}

/// The wall time now, ns since the Unix epoch (0 if the clock is before it).
pub fn wall_epoch_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

struct Channels {
    joint_states: u16,
    tcp_pose: u16,
    diagnostics: u16,
    can: u16,
    topics: [String; 4],
}

impl Recorder {
    /// Creates `path` (refusing a name without `.mcap`), writes the header, schemas and
    /// channels, and starts the writer thread.
    pub fn start(path: &Path, cfg: &Config, opts: RecordOptions) -> Result<Self, String> {
        if path.extension().and_then(|e| e.to_str()) != Some("mcap") {
            return Err(format!(
                "--record {}: the file name must end in .mcap",
                path.display()
            ));
        }
        let file =
            std::fs::File::create(path).map_err(|e| format!("--record {}: {e}", path.display()))?;
        let mut w = McapWriter::new(
            BufWriter::with_capacity(1 << 16, file),
            "ros2",
            concat!("urcan ", env!("CARGO_PKG_VERSION")),
            CHUNK_BYTES,
        )
        .map_err(|e| format!("--record {}: {e}", path.display()))?;
        let topics = [
            "/joint_states".to_string(),
            format!("/{}/tcp_pose", opts.arm_name),
            "/diagnostics".to_string(),
            format!("/{}/can", opts.arm_name),
        ];
        let descs: [&TypeDesc; 4] = [
            &schema::JOINT_STATE,
            &schema::POSE_STAMPED,
            &schema::DIAGNOSTIC_ARRAY,
            &schema::CAN_FRAME,
        ];
        let mut ids = [0u16; 4];
        for (k, d) in descs.iter().enumerate() {
            let s = w
                .add_schema(d.name, "ros2msg", schema::msg_definition(d).as_bytes())
                .and_then(|s| w.add_channel(s, &topics[k], "cdr"))
                .map_err(|e| format!("--record {}: {e}", path.display()))?;
            ids[k] = s;
        }
        let ch = Channels {
            joint_states: ids[0],
            tcp_pose: ids[1],
            diagnostics: ids[2],
            can: ids[3],
            topics,
        };
        let (tx, rx) = mpsc::sync_channel(CHANNEL_CAPACITY);
        let names = cfg.joint_names();
        let node_ids: [u8; 6] = std::array::from_fn(|j| cfg.joints[j].node_id);
        let arm = Arm::from_config(cfg);
        let display = path.display().to_string();
        let thread = std::thread::Builder::new()
            .name("urcan-record".into())
            .spawn(move || {
                write_loop(rx, w, ch, names, node_ids, arm, opts.epoch_ns)
                    .map_err(|e| format!("--record {display}: {e}"))
            })
            .map_err(|e| format!("--record: starting the writer thread: {e}"))?;
        Ok(Self {
            tx,
            dropped: Arc::default(),
            lossless: opts.lossless,
            epoch_ns: opts.epoch_ns,
            thread: Some(thread),
            path: path.to_path_buf(),
        })
    }

    /// The hook for a [`crate::bridge::master::TelemetrySlot`]: every snapshot is cloned into
    /// the channel, or dropped and counted.
    pub fn telemetry_tap(&self) -> TelemetryTap {
        let tx = self.tx.clone();
        let dropped = self.dropped.clone();
        let lossless = self.lossless;
        Arc::new(move |t: &Telemetry| {
            if !offer(&tx, Record::Telemetry(Box::new(t.clone())), lossless) {
                dropped.telemetry.fetch_add(1, Ordering::Relaxed);
            }
        })
    }

    /// Where the run's frames go.
    pub fn frames(&self) -> FrameSink {
        FrameSink {
            tx: self.tx.clone(),
            dropped: self.dropped.clone(),
            lossless: self.lossless,
        }
    }

    /// The epoch the recording's times count from, ns since the Unix epoch (0: the virtual
    /// clock).
    pub fn epoch_ns(&self) -> u64 {
        self.epoch_ns
    }

    /// Marks the start of another run on a clock that starts at 0 again.
    pub fn restart(&self) {
        // Off the cycle (between runs): waiting for room is fine.
        let _ = self.tx.send(Record::Restart);
    }

    fn stop(&mut self) -> Result<RecordSummary, String> {
        let thread = self
            .thread
            .take()
            .ok_or_else(|| "the recording was already finished".to_string())?;
        // Blocking send: the records queued before it are written first.
        let _ = self.tx.send(Record::Stop);
        let messages = thread.join().map_err(|_| {
            format!(
                "--record {}: the writer thread panicked",
                self.path.display()
            )
        })??;
        let bytes = std::fs::metadata(&self.path).map_or(0, |m| m.len());
        Ok(RecordSummary {
            path: self.path.clone(),
            messages,
            dropped_telemetry: self.dropped.telemetry.load(Ordering::Relaxed),
            dropped_frames: self.dropped.frames.load(Ordering::Relaxed),
            bytes,
        })
    }

    /// Writes what is queued, the summary and the footer, and closes the file.
    pub fn finish(mut self) -> Result<RecordSummary, String> {
        self.stop()
    }
}

impl Drop for Recorder {
    /// A recording abandoned by an error path is still closed properly.
    fn drop(&mut self) {
        if self.thread.is_some() {
            if let Err(e) = self.stop() {
                tracing::warn!("{e}");
            }
        }
    }
}

fn write_loop<W: std::io::Write>(
    rx: Receiver<Record>,
    w: McapWriter<W>,
    ch: Channels,
    names: [String; 6],
    node_ids: [u8; 6],
    arm: Arm,
    epoch_ns: u64,
) -> std::io::Result<BTreeMap<String, u64>> {
    let mut w = w;
    let mut counts = [0u64; 4];
    let mut seq = [0u32; 4];
    let mut diag = convert::Diagnostics::default();
    let mut base_ns = epoch_ns;
    let mut last_ns = epoch_ns;
    let mut chunk_opened = Instant::now();
    let mut emit = |w: &mut McapWriter<W>, k: usize, channel: u16, t_ns: u64, data: &[u8]| {
        counts[k] += 1;
        seq[k] = seq[k].wrapping_add(1);
        w.write_message(channel, seq[k], t_ns, t_ns, data)
    };
    loop {
        let r = match rx.recv_timeout(CHUNK_INTERVAL) {
            Ok(r) => Some(r),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => Some(Record::Stop),
        };
        match r {
            Some(Record::Telemetry(t)) => {
                let t_ns = base_ns + t.at_us.as_micros() * 1000;
                last_ns = last_ns.max(t_ns);
                let t = t.with_tcp(&arm);
                let js = convert::joint_state(&t, &names, t_ns).encode();
                emit(&mut w, 0, ch.joint_states, t_ns, &js)?;
                let pose = convert::tcp_pose(&t, t_ns).encode();
                emit(&mut w, 1, ch.tcp_pose, t_ns, &pose)?;
                if let Some(d) = diag.due(&t, &node_ids, &names, t_ns) {
                    emit(&mut w, 2, ch.diagnostics, t_ns, &d.encode())?;
                }
            }
            Some(Record::Frame { t_us, frame }) => {
                let t_ns = base_ns + t_us * 1000;
                last_ns = last_ns.max(t_ns);
                let m = convert::can_frame(&frame, t_ns).encode();
                emit(&mut w, 3, ch.can, t_ns, &m)?;
            }
            Some(Record::Restart) => {
                w.flush_chunk()?;
                chunk_opened = Instant::now();
                base_ns = last_ns + 1_000_000;
                diag = convert::Diagnostics::default();
            }
            Some(Record::Stop) => break,
            None => {}
        }
        if chunk_opened.elapsed() >= CHUNK_INTERVAL {
            w.flush_chunk()?;
            chunk_opened = Instant::now();
        }
    }
    w.finish()?;
    Ok(ch
        .topics
        .iter()
        .zip(counts)
        .map(|(t, n)| (t.clone(), n))
        .collect())
}
