//! The control socket against a real bridge and six emulated drives in one process (in-process
//! bus, emulator in lock-step: the plant advances one period per SYNC, so a slow machine
//! changes timing, not physics), through a real Unix socket in a temp directory.
//!
//! One bridge is shared by the steps of `control_socket_against_a_running_bridge` (a boot costs
//! seconds); each step asserts with a message naming it. Timeouts are generous (tens of
//! seconds): the tests assert behaviour, not the machine's speed.
#![cfg(unix)]

use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use urcan::api::client::{Client, ClientError};
use urcan::bridge::master::Master;
use urcan::bridge::motion::Motion;
use urcan::bus::{Bus, InProcessBus};
use urcan::config::Config;
use urcan::control::{ControllerKind, Program};

const BOOT_TIMEOUT: Duration = Duration::from_secs(30);
const REST_TIMEOUT: Duration = Duration::from_secs(30);

/// A unique directory under the temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> Self {
        static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let t = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos();
        let p = std::env::temp_dir().join(format!(
            "urcan-socktest-{tag}-{}-{n}-{t}",
            std::process::id()
        ));
        std::fs::create_dir_all(&p).unwrap();
        Self(p)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

type BridgeThread = std::thread::JoinHandle<Result<urcan::bridge::service::RunReport, String>>;

/// Emulator (lock-step) + bridge with its control socket at `socket` and a frame tap on the
/// bus (as `urcan demo --serve`), in a background thread, until a `stop` request.
fn start_bridge(socket: &Path) -> BridgeThread {
    let socket = socket.to_path_buf();
    std::thread::spawn(move || {
        let mut cfg = Config::preset("ur5").map_err(|e| e.to_string())?;
        // The bridge and the drives run on the wall clock beside the rest of `cargo test`; a
        // loaded machine stalls for hundreds of ms (a drive saw the master's heartbeat lost,
        // EMCY 0x8130, at load 8). This test is of the socket, not of the machine: heartbeats
        // time out after 20 periods and TPDO1 may be missing for 1000 cycles.
        cfg.bus.heartbeat_timeout_factor = 20.0;
        cfg.bus.missed_tpdo_limit = 1000;
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| e.to_string())?;
        rt.block_on(async {
            let bus = InProcessBus::with_capacity(1 << 16);
            let emu_end: Bus = bus.endpoint("emulator").into();
            let master_end: Bus = bus.endpoint("master").into();
            let tap = urcan::api::tap::channel();
            let fwd = tokio::spawn(urcan::api::tap::forward(
                bus.endpoint("tap").into(),
                tap.clone(),
            ));
            let emu_opts = urcan::emulator::EmulatorOptions {
                lockstep: true,
                start_pose: Some(urcan::control::trajectory::COMFORTABLE_POSE),
                ..urcan::emulator::EmulatorOptions::default()
            };
            let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
            let cfg2 = cfg.clone();
            let emu = async move {
                let mut sink = Vec::new();
                urcan::emulator::serve(&emu_end, &cfg2, emu_opts, &mut sink, async {
                    let _ = stop_rx.await;
                })
                .await
            };
            let motion = Motion::new(&cfg, ControllerKind::Pd, Program::Hold);
            let master = Master::new(&cfg, Box::new(motion));
            let bridge = async {
                let r = urcan::commands::run::serve_bridge_tapped(
                    &cfg,
                    master,
                    master_end,
                    None,
                    Some(&socket),
                    false,
                    urcan::driver::clock::Pacing::Wall,
                    Some(tap),
                )
                .await;
                let _ = stop_tx.send(());
                r
            };
            let (r, e) = tokio::join!(bridge, emu);
            fwd.abort();
            e.map_err(|e| format!("emulator: {e}"))?;
            r.map_err(|e| format!("bridge: {e}"))
        })
    })
}

fn connect(path: &Path) -> Client {
    let t0 = Instant::now();
    loop {
        match Client::connect(path) {
            Ok(c) => return c,
            Err(e) if t0.elapsed() < BOOT_TIMEOUT => {
                let _ = e;
                std::thread::sleep(Duration::from_millis(50));
            }
            Err(e) => panic!("connecting to {}: {e}", path.display()),
        }
    }
}

fn status(c: &mut Client) -> Value {
    c.status().expect("status")
}

fn wait_phase(c: &mut Client, phase: &str) -> Value {
    let t0 = Instant::now();
    loop {
        if let Ok(s) = c.status() {
            if s["phase"] == phase {
                return s;
            }
            assert!(
                t0.elapsed() < BOOT_TIMEOUT,
                "phase {phase} not reached in {BOOT_TIMEOUT:?}; last status {s}"
            );
        } else {
            assert!(
                t0.elapsed() < BOOT_TIMEOUT,
                "no telemetry in {BOOT_TIMEOUT:?}"
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Polls until `motion.busy` is false and the TCP is at rest (< 1 mm/s).
fn wait_rest(c: &mut Client, what: &str) -> Value {
    let t0 = Instant::now();
    loop {
        let s = status(c);
        assert_ne!(s["phase"], "fault", "{what}: the bridge faulted: {s}");
        if s["motion"]["busy"] == false && speed(&s) < 1e-3 {
            return s;
        }
        assert!(
            t0.elapsed() < REST_TIMEOUT,
            "{what}: not at rest after {REST_TIMEOUT:?}: {s}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn vec_of(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("not an array: {v}"))
        .iter()
        .map(|x| x.as_f64().unwrap_or_else(|| panic!("not a number: {x}")))
        .collect()
}

fn tcp(s: &Value) -> [f64; 3] {
    let p = vec_of(&s["tcp"]["position"]);
    [p[0], p[1], p[2]]
}

fn q(s: &Value) -> [f64; 6] {
    let js = s["joints"].as_array().expect("joints");
    let mut q = [0.0; 6];
    for (i, j) in js.iter().enumerate() {
        q[i] = j["q"].as_f64().expect("q");
    }
    q
}

fn speed(s: &Value) -> f64 {
    s["motion"]["tcp_speed"].as_f64().expect("motion.tcp_speed")
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// A motion request from a client that has just become the only commander: the server frees
/// a departed owner when it has read that client's end of stream, which may be a moment after
/// the drop, so `busy` is retried for a while (nothing else is).
fn command(c: &mut Client, cmd: &str, fields: Value) -> Result<Value, ClientError> {
    let t0 = Instant::now();
    loop {
        match c.request(cmd, fields.clone()) {
            Err(ClientError::Refused { code, .. })
                if code == "busy" && t0.elapsed() < Duration::from_secs(20) =>
            {
                std::thread::sleep(Duration::from_millis(20));
            }
            r => return r,
        }
    }
}

/// A raw line connection, for bytes the client would never send.
struct Raw {
    r: BufReader<UnixStream>,
    w: UnixStream,
}

impl Raw {
    fn new(path: &Path) -> Self {
        let s = UnixStream::connect(path).expect("connect");
        s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
        Self {
            w: s.try_clone().unwrap(),
            r: BufReader::new(s),
        }
    }

    fn send(&mut self, bytes: &[u8]) {
        self.w.write_all(bytes).expect("write");
    }

    /// The next line that is a reply (pushed telemetry and events skipped).
    fn reply(&mut self) -> Value {
        loop {
            let mut l = String::new();
            let n = self.r.read_line(&mut l).expect("read a reply");
            assert!(n > 0, "the server closed the connection");
            let v: Value = serde_json::from_str(&l).unwrap_or_else(|e| panic!("{e}: {l}"));
            if v.get("ok").is_some() {
                return v;
            }
        }
    }

    fn ask(&mut self, line: &str) -> Value {
        self.send(line.as_bytes());
        self.send(b"\n");
        self.reply()
    }
}

#[test]
fn control_socket_against_a_running_bridge() {
    let dir = TempDir::new("main");
    let sock = dir.0.join("urcan.sock");
    let th = start_bridge(&sock);
    let mut c = connect(&sock);
    let s = wait_phase(&mut c, "running");
    // Let the controller settle at the start pose before anything measures travel.
    let _ = wait_rest(&mut c, "boot");

    // --- 8a. the socket file is 0600 while running; a second server is refused.
    {
        use std::os::unix::fs::{FileTypeExt, PermissionsExt};
        let m = std::fs::metadata(&sock).expect("socket file exists while running");
        assert!(
            m.file_type().is_socket(),
            "8: {} is a socket",
            sock.display()
        );
        assert_eq!(m.permissions().mode() & 0o777, 0o600, "8: socket mode 0600");
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let r = rt.block_on(async { urcan::api::server::Server::bind(&sock).map(|_| ()) });
        let e = r.expect_err("8: binding a second server on a live socket is refused");
        assert!(e.contains("in use"), "8: message says in use: {e}");
        assert!(
            sock.exists(),
            "8: the refused bind left the live socket alone"
        );
        assert_eq!(status(&mut c)["phase"], "running", "8: still running");
    }

    // --- 1. status JSON.
    {
        assert!(s["phase"].is_string(), "1: phase: {s}");
        let p = vec_of(&s["tcp"]["position"]);
        assert_eq!(p.len(), 3, "1: tcp.position has 3 numbers: {s}");
        assert!(
            p.iter().all(|x| x.is_finite() && x.abs() < 2.0),
            "1: tcp.position in m: {p:?}"
        );
        assert_eq!(vec_of(&s["tcp"]["rotvec"]).len(), 3, "1: tcp.rotvec");
        let js = s["joints"].as_array().expect("1: joints");
        assert_eq!(js.len(), 6, "1: six joints");
        for (i, j) in js.iter().enumerate() {
            for k in ["q", "qd", "tau", "tau_m", "isq"] {
                assert!(j[k].is_number(), "1: joint {} field {k}: {j}", i + 1);
            }
            assert!(
                j["statusword"].is_number(),
                "1: joint {} statusword: {j}",
                i + 1
            );
            assert!(j["state"].is_string(), "1: joint {} state: {j}", i + 1);
        }
        assert!(s["seq"].is_number() && s["motion"].is_object(), "1: {s}");
    }

    // --- 2. bad requests: answered, named, harmless; the connection survives.
    {
        let before = tcp(&status(&mut c));
        let mut raw = Raw::new(&sock);
        let big = format!(r#"{{"cmd":"status","pad":"{}"}}"#, "x".repeat(1024 * 1024));
        let cases: Vec<(&str, String, &str)> = vec![
            ("malformed JSON", "{not json".into(), "not JSON"),
            ("an array", "[1,2]".into(), "JSON object"),
            ("missing cmd", r#"{"id":1}"#.into(), "'cmd'"),
            ("unknown command", r#"{"id":2,"cmd":"fly"}"#.into(), "'fly'"),
            (
                "unknown field",
                r#"{"cmd":"jog","linear":[0,0,0],"speed":3}"#.into(),
                "'speed'",
            ),
            (
                "linear with 2 numbers",
                r#"{"cmd":"jog","linear":[1,2]}"#.into(),
                "'linear'",
            ),
            (
                "a non-number in linear",
                r#"{"cmd":"jog","linear":[0,"x",0]}"#.into(),
                "'linear'[1]",
            ),
            ("1e999", r#"{"cmd":"jog","linear":[1e999,0,0]}"#.into(), ""),
            (
                "unknown frame",
                r#"{"cmd":"jog","linear":[0,0,0],"frame":"world"}"#.into(),
                "'frame'",
            ),
            (
                "jog at 10 m/s",
                r#"{"cmd":"jog","linear":[10,0,0]}"#.into(),
                "0.25",
            ),
            (
                "jog_joint joint 7",
                r#"{"cmd":"jog_joint","joint":7,"speed":0.1}"#.into(),
                "'joint'",
            ),
            ("a 1 MiB line", big, "longer than"),
        ];
        for (what, line, needle) in &cases {
            let r = raw.ask(line);
            assert_eq!(r["ok"], false, "2: {what}: refused: {r}");
            let msg = r["error"]["message"].as_str().unwrap_or("");
            assert!(!msg.is_empty(), "2: {what}: a message: {r}");
            assert!(
                msg.contains(needle),
                "2: {what}: message names {needle}: {r}"
            );
            if *what == "1e999" {
                assert!(
                    msg.contains("not JSON") || msg.contains("finite"),
                    "2: 1e999: {r}"
                );
            }
            if *what == "jog at 10 m/s" {
                assert_eq!(r["error"]["code"], "refused", "2: {what}: {r}");
                assert!(msg.contains("linear"), "2: {what}: names the field: {r}");
            } else {
                assert_eq!(r["error"]["code"], "bad_request", "2: {what}: {r}");
            }
            if what.contains("unknown command") {
                assert_eq!(r["id"], 2, "2: the id is echoed: {r}");
            }
            let st = raw.ask(r#"{"cmd":"status"}"#);
            assert_eq!(
                st["ok"], true,
                "2: after {what}: status on the same connection"
            );
        }
        // An empty line is ignored: the next reply is the status's.
        raw.send(b"\n\n   \n");
        let st = raw.ask(r#"{"id":"after-empty","cmd":"status"}"#);
        assert_eq!(st["id"], "after-empty", "2: empty lines got no reply: {st}");
        assert_eq!(st["ok"], true);
        let after = tcp(&st["result"]);
        assert!(
            dist(before, after) < 0.5e-3,
            "2: the arm did not move: {before:?} -> {after:?}"
        );
        drop(raw);
    }

    // --- 3. one motion owner at a time; reading always allowed.
    {
        let mut a = connect(&sock);
        let mut b = connect(&sock);
        command(&mut a, "jog_stop", json!({})).expect("3: first client takes motion");
        match b.request("jog_stop", json!({})) {
            Err(ClientError::Refused { code, message }) => {
                assert_eq!(code, "busy", "3: second commander is busy: {message}")
            }
            r => panic!("3: second commander should be busy, got {r:?}"),
        }
        match b.request("enable", json!({})) {
            Err(ClientError::Refused { code, .. }) => assert_eq!(code, "busy", "3: enable"),
            r => panic!("3: enable from the second client should be busy, got {r:?}"),
        }
        b.status().expect("3: status is always allowed");
        b.request("subscribe", json!({"rate_hz": 10}))
            .expect("3: subscribe is always allowed");
        b.request("subscribe", json!({"rate_hz": 0}))
            .expect("3: unsubscribe");
        drop(a);
        command(&mut b, "jog_stop", json!({}))
            .expect("3: after the owner disconnects the second may command");
    }

    // --- 4. subscribe pushes telemetry; a subscriber that never reads holds up nothing.
    {
        let mut raw = Raw::new(&sock);
        let r = raw.ask(r#"{"id":1,"cmd":"subscribe","rate_hz":50}"#);
        assert_eq!(r["ok"], true, "4: subscribe: {r}");
        let mut seqs = Vec::new();
        let t0 = Instant::now();
        while seqs.len() < 5 {
            let mut l = String::new();
            raw.r.read_line(&mut l).expect("4: a pushed line");
            let v: Value = serde_json::from_str(&l).expect("4: JSON line");
            if let Some(t) = v.get("telemetry") {
                assert!(t["phase"].is_string() && t["tcp"].is_object(), "4: {t}");
                seqs.push(t["seq"].as_u64().expect("4: seq"));
            }
            assert!(t0.elapsed() < Duration::from_secs(30), "4: too few pushes");
        }
        assert!(
            seqs.windows(2).all(|w| w[1] > w[0]),
            "4: each push is a newer snapshot: {seqs:?}"
        );
        drop(raw);

        let mut hog = Raw::new(&sock);
        hog.send(b"{\"cmd\":\"subscribe\",\"rate_hz\":1000}\n");
        // Never read from it; meanwhile the bridge must keep cycling.
        let mut other = connect(&sock);
        let mut last = status(&mut other)["seq"].as_u64().unwrap();
        for i in 0..10 {
            std::thread::sleep(Duration::from_millis(200));
            let st = status(&mut other);
            assert_eq!(st["phase"], "running", "4: bridge running with a hog: {st}");
            let seq = st["seq"].as_u64().unwrap();
            assert!(seq > last, "4: seq advances ({i}): {last} -> {seq}");
            last = seq;
        }
        drop(hog);
    }

    // --- 10. config; every frame of the bus relayed; a frame subscriber that never reads holds
    // up nothing.
    {
        let mut r = Raw::new(&sock);
        let v = r.ask(r#"{"id":1,"cmd":"config"}"#);
        assert_eq!(v["ok"], true, "10: config: {v}");
        let res = &v["result"];
        assert_eq!(res["config"]["name"], "UR5", "10: the bridge's config");
        assert_eq!(res["csp"], false, "10: pd runs CST");
        assert_eq!(
            res["budget"]["frames_per_cycle"], 13,
            "10: busload's budget"
        );
        assert_eq!(res["jog_limits"]["tcp_speed"], 0.25, "10: jog limits");
        let lim = vec_of(&res["config"]["joints"][0]["position_limits"]);
        assert!(
            lim.len() == 2 && lim[0] < lim[1],
            "10: joint limits {lim:?}"
        );

        let mut hog = Raw::new(&sock);
        hog.send(b"{\"cmd\":\"subscribe_frames\",\"batch_ms\":10}\n");
        let mut f = Raw::new(&sock);
        let v = f.ask(r#"{"id":2,"cmd":"subscribe_frames","batch_ms":50}"#);
        assert_eq!(v["ok"], true, "10: subscribe_frames: {v}");
        let mut counts = std::collections::BTreeMap::<u64, u64>::new();
        let (mut lost, mut first, mut last) = (0u64, None, 0u64);
        let mut other = connect(&sock);
        let seq0 = status(&mut other)["seq"].as_u64().unwrap();
        let t0 = Instant::now();
        // A second of bus time, whatever the machine's speed.
        while first.is_none_or(|f0: u64| last < f0 + 1_000_000) {
            assert!(t0.elapsed() < Duration::from_secs(60), "10: frames stopped");
            let mut l = String::new();
            f.r.read_line(&mut l).expect("10: a frames line");
            let v: Value = serde_json::from_str(&l).unwrap();
            lost += v["lost"].as_u64().unwrap_or(0);
            for fr in v["frames"].as_array().expect("10: frames lines only") {
                let t = fr[0].as_u64().unwrap();
                first.get_or_insert(t);
                last = last.max(t);
                *counts.entry(fr[1].as_u64().unwrap()).or_default() += 1;
            }
        }
        let seq1 = status(&mut other)["seq"].as_u64().unwrap();
        assert!(
            seq1 > seq0,
            "10: the cycle goes on with a frame hog: {seq0} -> {seq1}"
        );
        assert_eq!(lost, 0, "10: a client that reads loses nothing");
        let syncs = counts.get(&0x080).copied().unwrap_or(0);
        assert!(syncs > 50, "10: SYNCs relayed: {counts:?}");
        for n in 1..=6u64 {
            for id in [0x180 + n, 0x200 + n] {
                let c = counts.get(&id).copied().unwrap_or(0);
                assert!(
                    c.abs_diff(syncs) <= 2,
                    "10: 0x{id:03X} once per SYNC: {c} vs {syncs} SYNCs"
                );
            }
        }
        // batch_ms 0 stops the relay (one batch may still be on its way).
        let v = f.ask(r#"{"id":3,"cmd":"subscribe_frames","batch_ms":0}"#);
        assert_eq!(v["ok"], true, "10: stop: {v}");
        std::thread::sleep(Duration::from_millis(300));
        f.r.get_ref()
            .set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
        let mut quiet = false;
        for _ in 0..20 {
            let mut l = String::new();
            if f.r.read_line(&mut l).is_err() {
                quiet = true;
                break;
            }
        }
        assert!(quiet, "10: no more frames after batch_ms 0");
        drop(hog);
    }

    // --- 5. a jog streamed for 1 s moves the TCP along +X; speed stays within the limit.
    {
        let mut j = connect(&sock);
        let mut obs = connect(&sock);
        let before_st = wait_rest(&mut j, "5: before");
        let before = tcp(&before_st);
        let v = 0.05;
        let fields = json!({"linear": [v, 0.0, 0.0], "frame": "base"});
        command(&mut j, "jog", fields.clone()).expect("5: first jog accepted");
        let t0 = Instant::now();
        let mut max_speed: f64 = 0.0;
        let mut samples = 0;
        let mut last_sample = Instant::now();
        while t0.elapsed() < Duration::from_secs(1) {
            j.request("jog", fields.clone()).expect("5: jog renewed");
            if last_sample.elapsed() > Duration::from_millis(25) {
                last_sample = Instant::now();
                let st = status(&mut obs);
                max_speed = max_speed.max(speed(&st));
                samples += 1;
            }
            std::thread::sleep(Duration::from_millis(4));
        }
        j.request("jog_stop", json!({})).expect("5: jog_stop");
        let streamed = t0.elapsed().as_secs_f64();
        // Sample the deceleration too.
        let t1 = Instant::now();
        loop {
            let st = status(&mut obs);
            max_speed = max_speed.max(speed(&st));
            samples += 1;
            assert_ne!(st["phase"], "fault", "5: fault: {st}");
            if st["motion"]["busy"] == false {
                break;
            }
            assert!(t1.elapsed() < REST_TIMEOUT, "5: still busy: {st}");
            std::thread::sleep(Duration::from_millis(20));
        }
        let after_st = wait_rest(&mut obs, "5: after");
        let after = tcp(&after_st);
        let d = [
            after[0] - before[0],
            after[1] - before[1],
            after[2] - before[2],
        ];
        eprintln!(
            "5: travel [{:.2}, {:.2}, {:.2}] mm in {streamed:.3} s, max TCP speed {max_speed:.4} m/s ({samples} samples)",
            d[0] * 1e3,
            d[1] * 1e3,
            d[2] * 1e3
        );
        // The commanded travel (the reference's TCP, `motion.tcp_ref`) is what the jog engine
        // integrated over the cycles the bridge ran while the jog was live. On a quiet machine
        // that is v × the streaming time; on a loaded one the client's renewals, its jog_stop
        // and the bridge's cycles are all late by different amounts (56.7 mm measured once at
        // load 8 for 1.002 s streamed), so the commanded travel is bounded by the bridge's own
        // clock — never faster than v over the master time between the two status reads — and
        // the measured TCP must have followed it.
        let ref_pos = |st: &Value| {
            let p = vec_of(&st["motion"]["tcp_ref"]["position"]);
            [p[0], p[1], p[2]]
        };
        let (rb, ra) = (ref_pos(&before_st), ref_pos(&after_st));
        let c = [ra[0] - rb[0], ra[1] - rb[1], ra[2] - rb[2]];
        let master_s = (after_st["at_us"].as_f64().expect("at_us")
            - before_st["at_us"].as_f64().expect("at_us"))
            * 1e-6;
        eprintln!(
            "5: commanded [{:.2}, {:.2}, {:.2}] mm over {master_s:.3} s of master time",
            c[0] * 1e3,
            c[1] * 1e3,
            c[2] * 1e3
        );
        assert!(
            c[0] >= 0.2 * v * streamed && c[0] <= v * master_s + 1e-4,
            "5: commanded +X travel {:.2} mm: expected at least {:.2} mm and at most v × {master_s:.3} s",
            c[0] * 1e3,
            0.2 * v * streamed * 1e3
        );
        assert!(c[1].hypot(c[2]) < 1e-4, "5: commanded off axis {c:?}");
        assert!(
            dist(after, ra) < 2e-3 && (d[0] - c[0]).abs() < 2e-3,
            "5: measured travel {d:?} did not follow the commanded {c:?}"
        );
        assert!(
            d[1].hypot(d[2]) < 2e-3,
            "5: off-axis travel {:.2} mm, {:.2} mm",
            d[1] * 1e3,
            d[2] * 1e3
        );
        // The engine limits the commanded TCP speed to 0.25 m/s; the measured speed comes from
        // the estimated link angles of elastic joints, which may ring slightly above the
        // reference: 10 % margin.
        assert!(samples > 5, "5: sampled the speed {samples} times");
        assert!(
            max_speed <= 0.25 * 1.1,
            "5: measured TCP speed {max_speed} m/s over 0.25·1.1"
        );
        assert!(
            max_speed > 0.5 * v,
            "5: the jog was seen moving ({max_speed} m/s)"
        );
    }

    // --- 6. deadman: a client dropped mid-jog leaves the arm at standstill.
    {
        let before = tcp(&wait_rest(&mut c, "6: before"));
        let mut raw = Raw::new(&sock);
        let line = b"{\"cmd\":\"jog\",\"linear\":[0,0.05,0],\"frame\":\"base\"}\n";
        // The first request must be accepted (retry while a previous owner is being freed).
        let t0 = Instant::now();
        loop {
            raw.send(line);
            let r = raw.reply();
            if r["ok"] == true {
                break;
            }
            assert_eq!(r["error"]["code"], "busy", "6: first jog: {r}");
            assert!(t0.elapsed() < Duration::from_secs(20), "6: busy too long");
            std::thread::sleep(Duration::from_millis(20));
        }
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_millis(500) {
            raw.send(line);
            std::thread::sleep(Duration::from_millis(4));
        }
        let mid = status(&mut c);
        assert_eq!(
            mid["motion"]["busy"], true,
            "6: jogging before the drop: {mid}"
        );
        drop(raw);
        let t1 = Instant::now();
        let mut saw_stop_sign = false;
        let rest = loop {
            let st = status(&mut c);
            assert_ne!(st["phase"], "fault", "6: fault: {st}");
            let warn = st["motion"]["jog"]["warnings"].to_string();
            if warn.to_lowercase().contains("deadman")
                || st["motion"]["source"] == "hold"
                || st["motion"]["jog"]["input"].to_string().contains("top")
            {
                saw_stop_sign = true;
            }
            if st["motion"]["busy"] == false && speed(&st) < 1e-3 {
                break st;
            }
            assert!(
                t1.elapsed() < REST_TIMEOUT,
                "6: no standstill after the drop: {st}"
            );
            std::thread::sleep(Duration::from_millis(10));
        };
        assert!(
            saw_stop_sign || rest["motion"]["source"] == "hold",
            "6: a deadman warning or source hold shows the stop: {rest}"
        );
        let moved = tcp(&rest)[1] - before[1];
        eprintln!(
            "6: +Y travel {:.2} mm, standstill {:.2} s after the drop, stop sign seen: {saw_stop_sign}",
            moved * 1e3,
            t1.elapsed().as_secs_f64()
        );
        assert!(
            moved > 5e-3 && moved < 0.1,
            "6: moved {:.1} mm in +Y, then stopped",
            moved * 1e3
        );
    }

    // --- 7. moves.
    {
        let mut m = connect(&sock);
        let s0 = wait_rest(&mut m, "7: before");
        let mut target = q(&s0);
        target[0] += 0.1;
        command(
            &mut m,
            "move_joints",
            json!({"target": target, "duration": 1.0}),
        )
        .expect("7: move_joints accepted");
        std::thread::sleep(Duration::from_millis(100));
        let s1 = wait_rest(&mut m, "7: move_joints");
        let got = q(&s1);
        for i in 0..6 {
            assert!(
                (got[i] - target[i]).abs() < 2e-3,
                "7: joint {} at {} vs target {} (2 mrad)",
                i + 1,
                got[i],
                target[i]
            );
        }

        let mut bad = got;
        bad[1] = 100.0;
        match m.request("move_joints", json!({"target": bad, "duration": 1.0})) {
            Err(ClientError::Refused { code, message }) => {
                assert_eq!(code, "refused", "7: {message}");
                assert!(message.contains("joint 2"), "7: names the joint: {message}");
            }
            r => panic!("7: a target outside the limits should be refused: {r:?}"),
        }

        let p0 = tcp(&s1);
        let rot = vec_of(&s1["tcp"]["rotvec"]);
        let goal = [p0[0], p0[1], p0[2] + 0.03];
        m.request("move_pose", json!({"position": goal, "rotvec": rot}))
            .expect("7: move_pose accepted");
        std::thread::sleep(Duration::from_millis(100));
        let s2 = wait_rest(&mut m, "7: move_pose");
        let p2 = tcp(&s2);
        assert!(
            dist(p2, goal) < 2e-3,
            "7: TCP {p2:?} within 2 mm of {goal:?} ({:.2} mm)",
            dist(p2, goal) * 1e3
        );
    }

    // --- 9. disable, enable, stop.
    {
        let mut p = connect(&sock);
        command(&mut p, "disable", json!({})).expect("9: disable");
        wait_phase(&mut p, "disabled");
        p.request("enable", json!({})).expect("9: enable");
        wait_phase(&mut p, "running");
        p.request("stop", json!({})).expect("9: stop");
        drop(p);
        drop(c);
        let t0 = Instant::now();
        while !th.is_finished() {
            assert!(
                t0.elapsed() < Duration::from_secs(30),
                "9: bridge still running 30 s after stop"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        let r = th.join().expect("9: bridge thread panicked");
        let report = r.expect("9: the serving thread returns Ok");
        assert!(report.fault.is_none(), "9: no fault: {report:?}");
        assert!(!sock.exists(), "9: the socket file is gone after stop");
    }
}

/// 8b. A socket file left by a crash (no listener) is removed and bound.
#[test]
fn stale_socket_file_is_replaced() {
    let dir = TempDir::new("stale");
    let sock = dir.0.join("stale.sock");
    drop(std::os::unix::net::UnixListener::bind(&sock).unwrap());
    assert!(sock.exists(), "a dropped std listener leaves its file");
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let server = urcan::api::server::Server::bind(&sock).expect("a stale socket is replaced");
        assert!(
            std::os::unix::net::UnixStream::connect(&sock).is_ok(),
            "the new server listens"
        );
        use std::os::unix::fs::PermissionsExt;
        assert_eq!(
            std::fs::metadata(&sock).unwrap().permissions().mode() & 0o777,
            0o600
        );
        drop(server);
    });
    assert!(!sock.exists(), "dropping the server removes the file");
}
