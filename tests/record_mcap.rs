//! `--record FILE.mcap`: a short `urcan sim` recorded and read back with urcan's own MCAP
//! reader and ROS 2 decoders (every message decodes; the CAN channel is the candump log of the
//! same run frame for frame; joint names, frames and diagnostics as documented); a fault is
//! recorded and the file still closed; `urcan demo --serve` killed with SIGKILL leaves a file
//! that reads up to its last whole chunk, and stopped with SIGTERM a finished one.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use urcan::mcap::{read, Recording};
use urcan::ros2::msg::{CanFrameMsg, DiagnosticArray, JointState, PoseStamped};
use urcan::ros2::schema;
use urcan::ros2::Message;

const BIN: &str = env!("CARGO_BIN_EXE_urcan");
/// Generous: the machine running the tests may be slow and busy.
const LONG: Duration = Duration::from_secs(120);

struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> Self {
        let d = std::env::temp_dir().join(format!("urcan-record-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        Self(d)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn load(p: &Path) -> Recording {
    read(&std::fs::read(p).unwrap()).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Every message decodes as its channel's type; returns the decoded streams.
fn decode_all(
    r: &Recording,
) -> (
    Vec<JointState>,
    Vec<PoseStamped>,
    Vec<DiagnosticArray>,
    Vec<CanFrameMsg>,
) {
    fn dec<M: Message>(m: &urcan::mcap::reader::Message, topic: &str) -> M {
        M::decode(&m.data).unwrap_or_else(|e| panic!("{topic} message {}: {e}", m.sequence))
    }
    let mut out = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for m in &r.messages {
        let ch = &r.channels[&m.channel];
        let t = ch.topic.as_str();
        match r.schemas[&ch.schema].name.as_str() {
            "sensor_msgs/msg/JointState" => out.0.push(dec(m, t)),
            "geometry_msgs/msg/PoseStamped" => out.1.push(dec(m, t)),
            "diagnostic_msgs/msg/DiagnosticArray" => out.2.push(dec(m, t)),
            "can_msgs/msg/Frame" => out.3.push(dec(m, t)),
            other => panic!("unexpected schema {other}"),
        }
    }
    out
}

fn run_sim(dir: &Path, extra: &[&str]) -> (std::process::Output, PathBuf) {
    let mcap = dir.join("run.mcap");
    let o = Command::new(BIN)
        .args(["sim", "--plant", "fast", "--record"])
        .arg(&mcap)
        .args(extra)
        .output()
        .unwrap();
    (o, mcap)
}

#[test]
fn a_recorded_sim_reads_back_frame_for_frame() {
    let dir = TempDir::new("sim");
    let log = dir.0.join("run.log");
    let (o, mcap) = run_sim(
        &dir.0,
        &[
            "--trajectory",
            "hold",
            "--duration",
            "1.5",
            "--log",
            log.to_str().unwrap(),
        ],
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // Lossless on the virtual clock: nothing dropped, and the report says so.
    assert!(
        stdout.contains("dropped 0 telemetry snapshots, 0 frames"),
        "{stdout}"
    );
    let r = load(&mcap);
    assert_eq!(r.cut, None, "a finished file");
    assert_eq!(r.profile, "ros2");
    let topics: Vec<&str> = r.channels.values().map(|c| c.topic.as_str()).collect();
    assert_eq!(
        topics,
        [
            "/joint_states",
            "/urcan/tcp_pose",
            "/diagnostics",
            "/urcan/can"
        ]
    );
    for c in r.channels.values() {
        assert_eq!(c.encoding, "cdr");
        let s = &r.schemas[&c.schema];
        assert_eq!(s.encoding, "ros2msg");
        let desc = schema::lookup(&s.name).unwrap();
        assert_eq!(s.data, schema::msg_definition(desc).as_bytes());
    }
    let (js, poses, diags, frames) = decode_all(&r);
    // One joint state and one pose per computed cycle: ~1.5 s at 500 Hz, less the boot.
    assert_eq!(js.len(), poses.len());
    assert!(js.len() > 300, "{} joint states", js.len());
    let cfg = urcan::config::Config::preset("ur5").unwrap();
    for j in &js {
        assert_eq!(j.name, cfg.joint_names().to_vec());
        assert_eq!(
            (j.position.len(), j.velocity.len(), j.effort.len()),
            (6, 6, 6)
        );
    }
    assert!(poses.iter().all(|p| p.header.frame_id == "base"));
    // Holding the comfortable pose: the TCP is where forward kinematics puts it, a unit
    // quaternion.
    let last = poses.last().unwrap().pose;
    let q = last.orientation;
    assert!(((q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w) - 1.0).abs() < 1e-9);
    assert!((last.position.x.powi(2) + last.position.y.powi(2)).sqrt() > 0.1);
    // The CAN channel is the candump log of the same run, frame for frame, time for time.
    let lines: Vec<String> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    assert_eq!(frames.len(), lines.len());
    for (f, line) in frames.iter().zip(&lines) {
        let want = urcan::bus::candump::format_line(
            f.header.stamp.sec as u64 * 1_000_000 + f.header.stamp.nanosec as u64 / 1000,
            "vcan0",
            &urcan::canopen::CanFrame::new(f.id as u16, &f.data[..f.dlc as usize]).unwrap(),
        );
        assert_eq!(&want, line);
    }
    // Diagnostics: at 1 Hz and on each change, the master's phase first, then a status per
    // drive naming its CiA 402 state; the last says the run stopped with the drives off.
    assert!(diags.len() >= 3, "{} diagnostics", diags.len());
    for d in &diags {
        assert_eq!(d.status.len(), 7);
        assert_eq!(d.status[0].name, "urcan: master");
        assert!(d.status[0].values.iter().any(|kv| kv.key == "tpdo_missing"));
    }
    let end = diags.last().unwrap();
    assert_eq!(end.status[0].message, "stopped");
    assert!(
        end.status[1].name.contains("shoulder_pan_joint (node 1)"),
        "{:?}",
        end.status[1]
    );
    assert!(diags
        .iter()
        .any(|d| d.status[1].message == "operation_enabled"));
    // Log times never go back on any channel.
    for ch in r.channels.keys() {
        let t: Vec<u64> = r
            .messages
            .iter()
            .filter(|m| m.channel == *ch)
            .map(|m| m.log_time)
            .collect();
        assert!(t.windows(2).all(|w| w[0] <= w[1]), "channel {ch}");
    }
}

#[test]
fn a_fault_is_recorded_and_the_file_closed() {
    let dir = TempDir::new("fault");
    let (o, mcap) = run_sim(
        &dir.0,
        &[
            "--trajectory",
            "hold",
            "--controller",
            "sp",
            "--duration",
            "2.5",
            "--sensor-fault",
            "2@1.2:flipped",
        ],
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("FAULT"), "{stdout}");
    let r = load(&mcap);
    assert_eq!(
        r.cut, None,
        "closed with its summary and footer after the fault"
    );
    let (_, _, diags, _) = decode_all(&r);
    let faulted = diags
        .iter()
        .find(|d| d.status[0].level == urcan::ros2::msg::level::ERROR)
        .expect("a diagnostics message at ERROR");
    assert!(
        faulted.status[0].message.contains("node 2"),
        "{:?}",
        faulted.status[0]
    );
    let fault = faulted.status[0]
        .values
        .iter()
        .find(|kv| kv.key == "fault")
        .unwrap();
    assert_ne!(fault.value, "none");
}

/// `urcan demo --serve --record` (wall clock, in-process bus) until it answers on its socket
/// and has run a while.
fn serve(dir: &Path) -> (Child, PathBuf) {
    let mcap = dir.join("serve.mcap");
    let socket = dir.join("urcan.sock");
    let child = Command::new(BIN)
        .args(["demo", "--serve", "--socket"])
        .arg(&socket)
        .arg("--record")
        .arg(&mcap)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    // Running, then two seconds more: several chunks (one at least every 0.5 s) are closed.
    loop {
        let phase = urcan::api::client::Client::connect(&socket)
            .and_then(|mut c| c.status())
            .ok()
            .and_then(|s| s["phase"].as_str().map(str::to_string));
        if phase.as_deref() == Some("running") {
            break;
        }
        assert!(t0.elapsed() < LONG, "the demo never ran");
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_secs(2));
    (child, mcap)
}

fn signal(child: &Child, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill {sig}");
}

#[test]
fn after_sigkill_the_file_reads_to_its_last_whole_chunk() {
    let dir = TempDir::new("kill");
    let (mut child, mcap) = serve(&dir.0);
    signal(&child, "-KILL");
    child.wait().unwrap();
    let bytes = std::fs::read(&mcap).unwrap();
    let r = read(&bytes).unwrap();
    assert!(r.cut.is_some(), "no footer after a SIGKILL");
    assert!(r.chunks >= 2, "{} chunks", r.chunks);
    let (js, poses, diags, frames) = decode_all(&r);
    assert!(
        js.len() > 100 && poses.len() == js.len(),
        "{} joint states",
        js.len()
    );
    assert!(!diags.is_empty() && !frames.is_empty());
    // On the wall clock the times are dates (after 2020).
    assert!(
        js[0].header.stamp.sec > 1_577_836_800,
        "{:?}",
        js[0].header.stamp
    );
}

#[test]
fn sigterm_stops_the_arm_and_closes_the_file() {
    let dir = TempDir::new("term");
    let (mut child, mcap) = serve(&dir.0);
    signal(&child, "-TERM");
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        assert!(t0.elapsed() < LONG, "the demo did not stop");
        std::thread::sleep(Duration::from_millis(50));
    }
    let r = load(&mcap);
    assert_eq!(r.cut, None, "summary and footer written on a clean stop");
    let (_, _, diags, _) = decode_all(&r);
    assert_eq!(diags.last().unwrap().status[0].message, "stopped");
}

/// The project's Python venv (scripts/deps.sh creates it; `URCAN_VENV` moves it).
fn venv() -> PathBuf {
    std::env::var_os("URCAN_VENV").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join(".cache/venv"),
        PathBuf::from,
    )
}

/// The Python `mcap` reader and `mcap-ros2-support` decode every message of a recorded sim
/// with the schemas in the file (tests/python/mcap_check.py), and its CAN channel is the
/// candump log of the run.
#[test]
fn python_mcap_decodes_every_message() {
    let dir = TempDir::new("python");
    let log = dir.0.join("run.log");
    let (o, mcap) = run_sim(
        &dir.0,
        &[
            "--trajectory",
            "hold",
            "--duration",
            "1",
            "--log",
            log.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let check = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/mcap_check.py");
    let out = Command::new(venv().join("bin/python"))
        .arg(&check)
        .arg(&mcap)
        .arg(&log)
        .output()
        .expect("the venv's python (scripts/deps.sh)");
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("{}", String::from_utf8_lossy(&out.stdout));
}
