//! `urcan demo --serve --zenoh` seen from other processes. As a ROS 2 node on rmw_zenoh:
//! tests/python/zenoh/ros2_check.py (the Python `eclipse-zenoh` package and rosbags'
//! typestore, nothing of urcan's) finds the node and its publishers in the liveliness tokens,
//! checks their type hashes against rosbags' own, and decodes `/joint_states`,
//! `/<arm>/tcp_pose` and `/diagnostics` with their attachments. As urcan: `urcan status --zenoh
//! ARM` reads the socket's status JSON from `urcan/<arm>/status`. Loopback only (127.0.0.1), no
//! CAN interface (the demo's in-process bus). Bad `--zenoh` options are refused by name.

// Without the `zenoh` feature only the refusal test runs; the rigs below serve the others.
#![cfg_attr(not(feature = "zenoh"), allow(dead_code, unused_imports))]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_urcan");
/// Generous: the machine running the tests may be slow and busy.
const LONG: Duration = Duration::from_secs(120);

/// The project's Python venv (scripts/deps.sh creates it; `URCAN_VENV` moves it).
fn venv() -> PathBuf {
    std::env::var_os("URCAN_VENV").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join(".cache/venv"),
        PathBuf::from,
    )
}

/// A port on 127.0.0.1 that was free a moment ago.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

struct Demo {
    child: Child,
    dir: PathBuf,
}

impl Drop for Demo {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// `urcan demo --serve --zenoh` listening on `endpoint`, once it runs.
fn demo(tag: &str, extra: &[&str]) -> Demo {
    let dir = std::env::temp_dir().join(format!("urcan-zenoh-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let socket = dir.join("urcan.sock");
    let child = Command::new(BIN)
        .args(["demo", "--serve", "--socket"])
        .arg(&socket)
        .arg("--zenoh")
        .args(extra)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("stderr")).unwrap())
        .spawn()
        .unwrap();
    let mut d = Demo { child, dir };
    let t0 = Instant::now();
    loop {
        let phase = urcan::api::client::Client::connect(&socket)
            .and_then(|mut c| c.status())
            .ok()
            .and_then(|s| s["phase"].as_str().map(str::to_string));
        if phase.as_deref() == Some("running") {
            return d;
        }
        if let Some(st) = d.child.try_wait().unwrap() {
            let err = std::fs::read_to_string(d.dir.join("stderr")).unwrap_or_default();
            panic!("the demo ended ({st}) before running: {err}");
        }
        assert!(t0.elapsed() < LONG, "the demo never ran");
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[cfg(feature = "zenoh")]
#[test]
fn ros2_and_urcan_clients_read_the_bridge_over_zenoh() {
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let d = demo("ros2", &["--zenoh-listen", &endpoint, "--arm", "cell_a"]);
    let check = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/zenoh/ros2_check.py");
    let out = Command::new(venv().join("bin/python"))
        .arg(&check)
        .args(["--connect", &endpoint, "--arm", "cell_a", "--samples", "50"])
        .output()
        .expect("the venv's python (scripts/deps.sh)");
    let stderr = std::fs::read_to_string(d.dir.join("stderr")).unwrap_or_default();
    assert!(
        out.status.success(),
        "{}\n{}\nbridge: {stderr}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    // The start says what the network may do: no authentication configured here.
    assert!(
        stderr.contains("telemetry only, every command from the network is refused"),
        "{stderr}"
    );

    // urcan's own client, another process: the status JSON of the control socket.
    let out = Command::new(BIN)
        .args(["status", "--zenoh", "cell_a", "--zenoh-connect", &endpoint])
        .args(["--json", "--timeout", "60"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(s["phase"], "running", "{s}");
    assert_eq!(s["joints"].as_array().map(Vec::len), Some(6), "{s}");
    assert!(s["tcp"]["position"][0].is_f64(), "{s}");
    // A bridge of another name is not there: a clear error, not a hang.
    let out = Command::new(BIN)
        .args(["status", "--zenoh", "cell_b", "--zenoh-connect", &endpoint])
        .args(["--timeout", "2"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("no status on urcan/cell_b/status within 2.0 s"),
        "{e}"
    );
}

#[cfg(feature = "zenoh")]
#[test]
fn bad_zenoh_options_are_refused_by_name() {
    let run = |args: &[&str]| {
        let out = Command::new(BIN).args(args).output().unwrap();
        assert!(!out.status.success(), "{args:?} was accepted");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let e = run(&["demo", "--serve", "--zenoh", "--arm", "9x"]);
    assert!(e.contains("--arm \"9x\""), "{e}");
    let e = run(&[
        "demo",
        "--serve",
        "--zenoh",
        "--zenoh-listen",
        "udp/127.0.0.1:1",
    ]);
    assert!(e.contains("--zenoh-listen udp/127.0.0.1:1"), "{e}");
    let e = run(&["demo", "--serve", "--zenoh", "--ros-domain", "300"]);
    assert!(e.contains("--ros-domain 300"), "{e}");
    let e = run(&["demo", "--zenoh"]);
    assert!(e.contains("add --serve"), "{e}");
    let e = run(&[
        "demo",
        "--serve",
        "--zenoh",
        "--zenoh-config",
        "/nonexistent/zenoh.json5",
    ]);
    assert!(e.contains("--zenoh-config /nonexistent/zenoh.json5"), "{e}");
}

/// A binary built without the `zenoh` feature (the default) refuses `--zenoh` everywhere it is
/// accepted, saying how to build one that has it, before any bus is opened.
#[cfg(not(feature = "zenoh"))]
#[test]
fn without_the_feature_zenoh_is_refused_saying_how_to_build_it() {
    for args in [
        &["demo", "--serve", "--zenoh"][..],
        &["run", "--iface", "vcan-none", "--zenoh"][..],
        &[
            "status",
            "--zenoh",
            "urcan",
            "--zenoh-connect",
            "tcp/127.0.0.1:7447",
        ][..],
    ] {
        let out = Command::new(BIN).args(args).output().unwrap();
        assert!(!out.status.success(), "{args:?} was accepted");
        let e = String::from_utf8_lossy(&out.stderr);
        assert!(e.contains("--features zenoh"), "{args:?}: {e}");
    }
}
