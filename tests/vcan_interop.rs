//! Interoperability of urcan's processes with each other and with can-utils and cantools, on a
//! real SocketCAN vcan interface.
//!
//! Every test here spawns real processes: `urcan emulate` (the six drives), `urcan sdo` (an SDO
//! client), `urcan decode`, `candump -L`, `cansend`, `python3 -m cantools`. They are ignored by a
//! plain `cargo test`; scripts/vcan-tests.sh runs them one at a time (`--test-threads=1`) on the
//! interface `$URCAN_VCAN` (default vcan0), on the host if its kernel has vcan, else in the qemu
//! guest. Tests run one after another on the same bus, so each one starts (and, through a drop
//! guard, kills) its own emulator. Timeouts are generous and nothing asserts on wall-clock
//! speed: under TCG emulation a process start takes about a second.
//!
//! python-canopen's side (SDO client, CiA 402 master) is in tests/python/.
#![cfg(target_os = "linux")]

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Arc, Mutex};
use std::thread::sleep;
use std::time::{Duration, Instant};

use socketcan::{CanFrame as RawFrame, CanSocket, EmbeddedFrame, Socket, StandardId};

/// The urcan binary Cargo built alongside this test.
const URCAN: &str = env!("CARGO_BIN_EXE_urcan");
/// Upper bound for anything to happen (a process start, a boot, a transfer).
const TIMEOUT: Duration = Duration::from_secs(30);

fn iface() -> String {
    std::env::var("URCAN_VCAN").unwrap_or_else(|_| "vcan0".to_string())
}

fn socket() -> CanSocket {
    let i = iface();
    CanSocket::open(&i).unwrap_or_else(|e| panic!("cannot open {i}: {e} (scripts/vcan-up.sh)"))
}

fn send(sock: &CanSocket, id: u16, data: &[u8]) {
    let f = RawFrame::new(StandardId::new(id).expect("11-bit id"), data).expect("frame");
    sock.write_frame(&f)
        .unwrap_or_else(|e| panic!("writing {id:03X}: {e}"));
}

/// A spawned process whose stdout lines are collected by a thread; killed and reaped on drop,
/// so a failing test leaves no emulator or candump behind for the next one.
struct Spawned {
    what: String,
    child: Child,
    out: Arc<Mutex<Vec<String>>>,
    err: Arc<Mutex<String>>,
}

impl Spawned {
    fn start(program: &str, args: &[&str]) -> Self {
        let what = format!("{program} {}", args.join(" "));
        let mut child = Command::new(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot run {what}: {e}"));
        let out = Arc::new(Mutex::new(Vec::new()));
        let err = Arc::new(Mutex::new(String::new()));
        let (o, stdout) = (out.clone(), child.stdout.take().expect("piped"));
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                o.lock().unwrap().push(line);
            }
        });
        let (e, mut stderr) = (err.clone(), child.stderr.take().expect("piped"));
        std::thread::spawn(move || {
            let mut s = String::new();
            let _ = stderr.read_to_string(&mut s);
            e.lock().unwrap().push_str(&s);
        });
        Spawned {
            what,
            child,
            out,
            err,
        }
    }

    fn lines(&self) -> Vec<String> {
        self.out.lock().unwrap().clone()
    }

    /// Waits until a stdout line satisfies `pred`; returns it. Panics (with what the process
    /// said) after [`TIMEOUT`] or when the process exits first.
    fn wait_line(&mut self, what: &str, pred: impl Fn(&str) -> bool) -> String {
        let deadline = Instant::now() + TIMEOUT;
        loop {
            if let Some(l) = self.lines().into_iter().find(|l| pred(l)) {
                return l;
            }
            let exited = self.child.try_wait().expect("try_wait");
            if exited.is_some() || Instant::now() > deadline {
                sleep(Duration::from_millis(100));
                panic!(
                    "{}: no line {what} ({}); stdout:\n{}\nstderr:\n{}",
                    self.what,
                    exited.map_or("timed out".to_string(), |s| format!("exited: {s}")),
                    self.lines().join("\n"),
                    self.err.lock().unwrap()
                );
            }
            sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Spawned {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// One line of `candump -L`: `(SECONDS.MICROS) IFACE ID#DATA`.
#[derive(Debug, Clone, PartialEq)]
struct Logged {
    t: f64,
    id: u16,
    data: Vec<u8>,
    line: String,
}

fn parse_log_line(line: &str, ifname: &str) -> Logged {
    let f: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(f.len(), 3, "candump -L line {line:?}");
    let ts = f[0]
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .unwrap_or_else(|| panic!("timestamp in {line:?}"));
    let (secs, micros) = ts.split_once('.').expect("seconds.micros");
    assert_eq!(micros.len(), 6, "microseconds in {line:?}");
    assert_eq!(f[1], ifname, "interface in {line:?}");
    let (id, data) = f[2].split_once('#').unwrap_or_else(|| panic!("{line:?}"));
    assert_eq!(
        id.len(),
        3,
        "standard id printed as three hex digits in {line:?}"
    );
    assert!(data.len() % 2 == 0, "data in {line:?}");
    Logged {
        t: secs.parse::<f64>().unwrap() + micros.parse::<f64>().unwrap() * 1e-6,
        id: u16::from_str_radix(id, 16).unwrap(),
        data: (0..data.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&data[i..i + 2], 16).unwrap())
            .collect(),
        line: line.to_string(),
    }
}

/// Id of the marker frames that prove candump is listening; no CANopen service uses it.
const MARKER: u16 = 0x7F0;

/// `candump -L IFACE` (and optionally a second candump in its default format), listening
/// before this returns.
struct Capture {
    log: Spawned,
    plain: Option<Spawned>,
}

impl Capture {
    fn start(with_default_format: bool) -> Self {
        let i = iface();
        let mut c = Capture {
            log: Spawned::start("candump", &["-L", &i]),
            plain: with_default_format.then(|| Spawned::start("candump", &[&i])),
        };
        // Marker frames until both print one: then they are subscribed to the interface.
        let sock = socket();
        let deadline = Instant::now() + TIMEOUT;
        let mut n = 0u8;
        loop {
            send(&sock, MARKER, &[n]);
            n = n.wrapping_add(1);
            sleep(Duration::from_millis(50));
            let seen = |s: &Spawned, pat: &str| s.lines().iter().any(|l| l.contains(pat));
            if seen(&c.log, &format!("{MARKER:03X}#"))
                && match &c.plain {
                    Some(p) => seen(p, &format!("{MARKER:03X}   [1]")),
                    None => true,
                }
            {
                break;
            }
            if Instant::now() > deadline {
                panic!(
                    "candump printed no marker frame within {TIMEOUT:?}: {}",
                    c.log.err.lock().unwrap()
                );
            }
        }
        // Drop markers from what the tests look at.
        c.log.out.lock().unwrap().clear();
        if let Some(p) = &mut c.plain {
            p.out.lock().unwrap().clear();
        }
        c
    }

    fn frames(&self) -> Vec<Logged> {
        let i = iface();
        self.log
            .lines()
            .iter()
            .map(|l| parse_log_line(l, &i))
            .filter(|f| f.id != MARKER)
            .collect()
    }

    /// Waits until the -L capture has a frame satisfying `pred`.
    fn wait_frame(&mut self, what: &str, pred: impl Fn(&Logged) -> bool) -> Logged {
        let i = iface();
        let line = self.log.wait_line(what, |l| pred(&parse_log_line(l, &i)));
        parse_log_line(&line, &i)
    }
}

/// `urcan emulate` on the test interface, after all six drives booted.
fn emulator(capture: &mut Capture, extra: &[&str]) -> Spawned {
    let i = iface();
    let mut args = vec!["emulate", "--iface", i.as_str()];
    args.extend_from_slice(extra);
    let mut emu = Spawned::start(URCAN, &args);
    emu.wait_line("'node 6: NMT BootUp -> PreOperational'", |l| {
        l.contains("node   6: NMT BootUp -> PreOperational")
    });
    capture.wait_frame("boot-up 706#00", |f| f.id == 0x706 && f.data == [0]);
    emu
}

/// Runs a short-lived command to completion (killed after [`TIMEOUT`]), feeding it `stdin`.
fn run(program: &str, args: &[&str], stdin: &str) -> Output {
    run_for(program, args, stdin, TIMEOUT)
}

/// [`run`] with its own timeout.
fn run_for(program: &str, args: &[&str], stdin: &str, timeout: Duration) -> Output {
    let what = format!("{program} {}", args.join(" "));
    let mut child = Command::new(program)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {what}: {e}"));
    let mut input = child.stdin.take().expect("piped");
    let text = stdin.to_string();
    let feeder = std::thread::spawn(move || {
        let _ = input.write_all(text.as_bytes());
    });
    // Drain both pipes while it runs: a child blocked on a full pipe never exits.
    let drain = |p: Option<Box<dyn Read + Send>>| {
        std::thread::spawn(move || {
            let mut b = Vec::new();
            if let Some(mut p) = p {
                let _ = p.read_to_end(&mut b);
            }
            b
        })
    };
    let stdout = drain(
        child
            .stdout
            .take()
            .map(|p| Box::new(p) as Box<dyn Read + Send>),
    );
    let stderr = drain(
        child
            .stderr
            .take()
            .map(|p| Box::new(p) as Box<dyn Read + Send>),
    );
    let deadline = Instant::now() + timeout;
    let status = loop {
        if let Some(status) = child.try_wait().expect("try_wait") {
            break status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what} did not finish within {timeout:?}");
        }
        sleep(Duration::from_millis(20));
    };
    let _ = feeder.join();
    Output {
        status,
        stdout: stdout.join().expect("stdout reader"),
        stderr: stderr.join().expect("stderr reader"),
    }
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// `urcan sdo --iface IFACE --node N ARGS...`; returns stdout, panics unless it succeeded.
fn urcan_sdo(node: u8, args: &[&str]) -> String {
    let (i, n) = (iface(), node.to_string());
    let mut all = vec!["sdo", "--iface", i.as_str(), "--node", n.as_str()];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--timeout-ms", "5000"]);
    let o = run(URCAN, &all, "");
    assert!(
        o.status.success(),
        "urcan {} failed ({}): {}{}",
        all.join(" "),
        o.status,
        text(&o.stdout),
        text(&o.stderr)
    );
    text(&o.stdout)
}

fn hex(d: &[u8]) -> String {
    d.iter().map(|b| format!("{b:02X}")).collect()
}

#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn sdo_segmented_and_block_transfers_between_urcan_processes() {
    let mut cap = Capture::start(false);
    let _emu = emulator(&mut cap, &[]);

    // Segmented upload: 0x1008 is 17 bytes, too long for an expedited answer.
    let out = urcan_sdo(1, &["0x1008:00"]);
    assert!(out.contains("text \"urcan joint drive\""), "{out}");
    let frames = cap.frames();
    let sdo: Vec<&Logged> = frames
        .iter()
        .filter(|f| f.id == 0x601 || f.id == 0x581)
        .collect();
    let wire: Vec<String> = sdo
        .iter()
        .map(|f| format!("{:03X}#{}", f.id, hex(&f.data)))
        .collect();
    assert_eq!(
        wire.first().map(String::as_str),
        Some("601#4008100000000000"),
        "{wire:?}"
    );
    // Initiate response: segmented (e = 0), size indicated, 17 bytes.
    assert_eq!(
        wire.get(1).map(String::as_str),
        Some("581#4108100011000000")
    );
    // Then upload-segment requests with alternating toggle bits, and 7 + 7 + 3 bytes back.
    let requests: Vec<u8> = sdo[2..]
        .iter()
        .filter(|f| f.id == 0x601)
        .map(|f| f.data[0])
        .collect();
    assert_eq!(requests, [0x60, 0x70, 0x60], "{wire:?}");
    let mut name = Vec::new();
    for f in sdo[2..].iter().filter(|f| f.id == 0x581) {
        let unused = usize::from((f.data[0] >> 1) & 7);
        name.extend_from_slice(&f.data[1..8 - unused]);
    }
    assert_eq!(
        name, b"urcan joint drive",
        "reassembled from the wire: {wire:?}"
    );
    assert_eq!(
        sdo.last().unwrap().data[0],
        0x09,
        "last segment: toggle 0, 4 bytes unused, c = 1"
    );

    // Block upload of the same object.
    let before = cap.frames().len();
    let out = urcan_sdo(1, &["0x1008:00", "--block"]);
    assert!(out.contains("text \"urcan joint drive\""), "{out}");
    let block: Vec<Logged> = cap.frames()[before..]
        .iter()
        .filter(|f| f.id == 0x601 || f.id == 0x581)
        .cloned()
        .collect();
    let first = &block[0];
    assert_eq!(first.id, 0x601);
    assert_eq!(
        first.data[0] & 0xE3,
        0xA0,
        "block upload initiate: {}",
        first.line
    );
    assert_eq!(&first.data[1..4], [0x08, 0x10, 0x00]);
    let answer = &block[1];
    assert_eq!(answer.id, 0x581);
    assert_eq!(
        answer.data[0] & 0xE1,
        0xC0,
        "block upload initiate response (scs 6): {}",
        answer.line
    );
    assert!(
        block
            .iter()
            .any(|f| f.id == 0x581 && f.data[0] & 0xE3 == 0xC1),
        "server ends the block upload (scs 6, ss 1): {block:?}"
    );

    // Downloads: 0x6072 max torque (UNSIGNED16, writable) expedited, then by block transfer,
    // each read back (segmented download of > 4 bytes: the drive has no writable object that
    // long; see the abort below and python-canopen's forced segmented download in
    // tests/python/interop_sdo.py).
    let out = urcan_sdo(2, &["0x6072:00", "u16:1500"]);
    assert!(out.contains("written"), "{out}");
    assert!(
        cap.frames()
            .iter()
            .any(|f| f.id == 0x602 && f.data == [0x2B, 0x72, 0x60, 0x00, 0xDC, 0x05, 0, 0]),
        "expedited download on the wire"
    );
    let out = urcan_sdo(2, &["0x6072:00"]);
    assert!(out.contains("u16 1500"), "{out}");
    let out = urcan_sdo(2, &["0x6072:00", "u16:1600", "--block"]);
    assert!(out.contains("written"), "{out}");
    assert!(
        cap.frames()
            .iter()
            .any(|f| f.id == 0x602 && f.data == [0xC6, 0x72, 0x60, 0x00, 0x02, 0x00, 0x00, 0x00]),
        "block download initiate (CRC, size 2) on the wire"
    );
    let out = urcan_sdo(2, &["0x6072:00", "--block"]);
    assert!(out.contains("u16 1600"), "{out}");
    let out = urcan_sdo(2, &["0x6072:00"]);
    assert!(out.contains("u16 1600"), "{out}");

    // A segmented download (11 bytes) to the read-only device name: the server answers the
    // initiate with the abort code, and urcan sdo names it.
    let (i, all) = (iface(), cap.frames().len());
    let o = run(
        URCAN,
        &[
            "sdo",
            "--iface",
            &i,
            "--node",
            "3",
            "0x1008:00",
            "str:hello world",
        ],
        "",
    );
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(
        err.contains("0x06010002") && err.contains("0x1008:00") && err.contains("node 3"),
        "{err}"
    );
    let after = cap.frames();
    let after: Vec<&Logged> = after[all..].iter().collect();
    assert!(
        after
            .iter()
            .any(|f| f.id == 0x603 && f.data == [0x21, 0x08, 0x10, 0x00, 11, 0, 0, 0]),
        "segmented download initiate, size 11: {after:?}"
    );
    assert!(
        after
            .iter()
            .any(|f| f.id == 0x583 && f.data == [0x80, 0x08, 0x10, 0x00, 0x02, 0x00, 0x01, 0x06]),
        "abort 0x06010002: {after:?}"
    );
}

#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn candump_shows_frames_written_by_urcan() {
    let mut cap = Capture::start(false);
    let _emu = emulator(&mut cap, &[]);
    let i = iface();
    // Six boot-ups, in -L format exactly: "(1734200000.123456) vcan0 701#00".
    let frames = cap.frames();
    for n in 1..=6u16 {
        let boot = frames
            .iter()
            .find(|f| f.id == 0x700 + n)
            .unwrap_or_else(|| panic!("no frame of node {n} in {frames:?}"));
        assert_eq!(boot.data, [0], "first frame of node {n} is the boot-up");
        let want = format!(" {i} {:03X}#00", 0x700 + n);
        assert!(boot.line.ends_with(&want), "{:?}", boot.line);
    }
    // urcan sdo's request and the emulator's expedited answer, byte for byte.
    let out = urcan_sdo(3, &["0x1000:00"]);
    assert!(out.contains("0x00020192"), "{out}");
    let req = cap.wait_frame("603#...", |f| f.id == 0x603);
    assert!(
        req.line.ends_with(&format!(" {i} 603#4000100000000000")),
        "{req:?}"
    );
    let resp = cap.wait_frame("583#...", |f| f.id == 0x583);
    assert!(
        resp.line.ends_with(&format!(" {i} 583#4300100092010200")),
        "{resp:?}"
    );
    assert!(resp.t >= req.t, "response after request");
}

#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn frames_from_cansend_are_decoded_and_obeyed() {
    let i = iface();
    // cansend -> candump -L -> urcan decode.
    let mut cap = Capture::start(false);
    let o = run("cansend", &[&i, "701#05"], "");
    assert!(o.status.success(), "cansend: {}", text(&o.stderr));
    let hb = cap.wait_frame("701#05", |f| f.id == 0x701);
    assert_eq!(hb.data, [5]);
    let o = run(URCAN, &["decode"], &format!("{}\n", hb.line));
    assert!(o.status.success(), "urcan decode: {}", text(&o.stderr));
    let decoded = text(&o.stdout);
    assert!(
        decoded.contains("heartbeat node 1: Operational"),
        "{decoded}"
    );
    assert!(decoded.contains("701#05"), "the frame is echoed: {decoded}");
    drop(cap);

    // cansend -> the emulator: NMT start all nodes; the heartbeats then say Operational.
    let mut cap = Capture::start(false);
    let _emu = emulator(&mut cap, &[]);
    cap.wait_frame("pre-operational heartbeat 706#7F", |f| {
        f.id == 0x706 && f.data == [0x7F]
    });
    let o = run("cansend", &[&i, "000#0100"], "");
    assert!(o.status.success(), "cansend: {}", text(&o.stderr));
    for n in 1..=6u16 {
        cap.wait_frame(&format!("heartbeat {:03X}#05", 0x700 + n), |f| {
            f.id == 0x700 + n && f.data == [5]
        });
    }
    // The same capture through urcan decode: boot-up, pre-operational, NMT, operational.
    let log: String = cap
        .log
        .lines()
        .iter()
        .filter(|l| !l.contains(&format!("{MARKER:03X}#")))
        .map(|l| format!("{l}\n"))
        .collect();
    let o = run(URCAN, &["decode"], &log);
    assert!(o.status.success(), "urcan decode: {}", text(&o.stderr));
    let decoded = text(&o.stdout);
    for want in [
        "heartbeat node 4: BootUp",
        "heartbeat node 4: PreOperational",
        "NMT Start",
        "heartbeat node 4: Operational",
    ] {
        assert!(decoded.contains(want), "no {want:?} in:\n{decoded}");
    }
}

/// Decodes candump text with `python3 -m cantools decode --single-line dbc/urcan.dbc`; returns
/// (message name, signals text) per decoded line.
fn cantools_decode(candump_text: &str) -> Vec<(String, String)> {
    let dbc = concat!(env!("CARGO_MANIFEST_DIR"), "/dbc/urcan.dbc");
    // Python under TCG emulation decodes ~50 lines/s: a long timeout of its own.
    let o = run_for(
        "python3",
        &["-m", "cantools", "decode", "--single-line", dbc],
        candump_text,
        Duration::from_secs(300),
    );
    assert!(
        o.status.success(),
        "cantools decode failed: {}",
        text(&o.stderr)
    );
    text(&o.stdout)
        .lines()
        .filter_map(|l| {
            let (_, msg) = l.split_once(" :: ")?;
            let (name, rest) = msg.split_once('(')?;
            Some((name.to_string(), rest.trim_end_matches(')').to_string()))
        })
        .collect()
}

/// Drives the emulator like a minimal master over raw frames: NMT start, then `cycles` SYNCs,
/// each with RPDO1 (controlword, target torque 0) to every node before it, stepping the CiA 402
/// state machine Shutdown → Switch on → Enable operation. Paced like a lockstep master: the next
/// cycle starts 10 ms after the previous one or when all six TPDO1 of it arrived, whichever is
/// later (under TCG emulation one SYNC of the six-joint plant costs ~17 ms of CPU; a timer alone
/// would outrun the emulator and measure its backlog, not its protocol). A missing TPDO1 costs
/// a 2 s wait and shows in the counts. Returns the number of SYNCs sent.
fn drive_cycles(cycles: u32) -> u32 {
    let sock = socket();
    send(&sock, 0x000, &[0x01, 0x00]);
    sleep(Duration::from_millis(200));
    for k in 0..cycles {
        let cw: u16 = match k {
            0..=4 => 0x0006,
            5..=9 => 0x0007,
            _ => 0x000F,
        };
        for n in 1..=6u16 {
            let mut d = cw.to_le_bytes().to_vec();
            d.extend_from_slice(&0i16.to_le_bytes());
            send(&sock, 0x200 + n, &d);
        }
        let t0 = Instant::now();
        send(&sock, 0x080, &[]);
        let mut seen = [false; 6];
        let deadline = t0 + Duration::from_secs(2);
        while seen.iter().any(|s| !s) && Instant::now() < deadline {
            let left = deadline.saturating_duration_since(Instant::now());
            if let Ok(f) = sock.read_frame_timeout(left) {
                let id = match f.id() {
                    socketcan::Id::Standard(id) => id.as_raw(),
                    socketcan::Id::Extended(_) => continue,
                };
                if (0x181..=0x186).contains(&id) {
                    seen[usize::from(id - 0x181)] = true;
                }
            }
        }
        sleep(Duration::from_millis(10).saturating_sub(t0.elapsed()));
    }
    cycles
}

#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn cantools_decodes_a_capture_of_boot_sync_and_rpdo() {
    let mut cap = Capture::start(true);
    let _emu = emulator(&mut cap, &[]);
    let syncs = drive_cycles(30);
    cap.wait_frame("TPDO2 of node 6 in operation enabled", |f| {
        f.id == 0x286 && f.data.len() == 5 && f.data[0] & 0x6F == 0x27
    });
    sleep(Duration::from_millis(300));
    // The documented pipeline: `candump vcan0 | python3 -m cantools decode dbc/urcan.dbc`.
    let plain = cap.plain.as_ref().expect("default-format candump").lines();
    let plain: String = plain.iter().map(|l| format!("{l}\n")).collect();
    let decoded = cantools_decode(&plain);
    let mut by_name: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for (name, sig) in &decoded {
        by_name.entry(name).or_default().push(sig);
    }
    let has = |name: &str, sig: &str| {
        by_name
            .get(name)
            .is_some_and(|v| v.iter().any(|s| s.contains(sig)))
    };
    for n in 1..=6 {
        assert!(
            has(&format!("Heartbeat_J{n}"), "NMT_State: BootUp"),
            "{by_name:?}"
        );
        assert!(has(&format!("Heartbeat_J{n}"), "NMT_State: Operational"));
        for s in ["MotorPosition: ", "CurrentActual: ", "JointTorque: "] {
            assert!(
                has(&format!("TPDO1_J{n}"), s),
                "TPDO1_J{n} {s}: {by_name:?}"
            );
        }
        // The last statusword: operation enabled (mask 0x6F = 0x27), in CST, no error.
        let last = by_name[format!("TPDO2_J{n}").as_str()]
            .last()
            .copied()
            .unwrap_or("");
        let sw: u16 = last
            .strip_prefix("Statusword: ")
            .and_then(|r| r.split(',').next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("TPDO2_J{n}: {last:?}"));
        assert_eq!(sw & 0x6F, 0x27, "TPDO2_J{n}: {last:?}");
        assert!(
            last.ends_with("ModesOfOperationDisplay: CST, ErrorCode: NoError"),
            "{last:?}"
        );
        assert!(has(
            &format!("RPDO1_J{n}"),
            "Controlword: 15, TargetTorque: 0"
        ));
    }
    assert!(has("NMT", "NMT_Command: Start"), "{by_name:?}");
    assert_eq!(
        by_name.get("SYNC").map_or(0, Vec::len),
        syncs as usize,
        "every SYNC decoded"
    );
    // The -L capture decodes the same way (heartbeats keep coming, so compare what the cycles
    // produced: the set of messages, and every SYNC and TPDO1).
    let log: String = cap.log.lines().iter().map(|l| format!("{l}\n")).collect();
    let decoded_l = cantools_decode(&log);
    let names = |d: &[(String, String)]| {
        d.iter()
            .map(|(n, _)| n.clone())
            .collect::<std::collections::BTreeSet<_>>()
    };
    assert_eq!(names(&decoded_l), names(&decoded), "-L and default format");
    let cyclic = |d: &[(String, String)]| {
        d.iter()
            .filter(|(n, _)| n == "SYNC" || n.starts_with("TPDO1"))
            .count()
    };
    assert_eq!(
        cyclic(&decoded_l),
        cyclic(&decoded),
        "-L and default format"
    );
}

#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn candump_during_a_run_shows_boot_heartbeat_period_and_pdos() {
    let cfg = urcan::config::Config::preset("ur5").unwrap();
    let period_ms = f64::from(cfg.bus.drive_heartbeat_ms);
    let mut cap = Capture::start(false);
    let _emu = emulator(&mut cap, &[]);
    let syncs = drive_cycles(50);
    // A second of heartbeats after the cycles, too.
    sleep(Duration::from_millis(1000));
    let frames = cap.frames();
    let mut per_id: BTreeMap<u16, Vec<&Logged>> = BTreeMap::new();
    for f in &frames {
        per_id.entry(f.id).or_default().push(f);
    }
    let count = |id: u16| per_id.get(&id).map_or(0, Vec::len);
    assert_eq!(count(0x080), syncs as usize);
    for n in 1..=6u16 {
        let hb = &per_id[&(0x700 + n)];
        assert_eq!(hb[0].data, [0], "node {n} starts with its boot-up");
        // Producer heartbeat interval from the -L timestamps.
        let gaps: Vec<f64> = hb
            .windows(2)
            .skip(1)
            .map(|w| (w[1].t - w[0].t) * 1e3)
            .collect();
        assert!(gaps.len() >= 10, "node {n}: {} heartbeats", hb.len());
        let mean = gaps.iter().sum::<f64>() / gaps.len() as f64;
        eprintln!(
            "node {n}: {} heartbeats, mean interval {mean:.1} ms (configured {period_ms} ms)",
            hb.len()
        );
        assert!(
            (mean - period_ms).abs() < 0.25 * period_ms,
            "node {n}: mean heartbeat interval {mean:.1} ms, configured {period_ms} ms"
        );
        assert!(
            hb.iter().any(|f| f.data == [5]),
            "node {n} reports Operational"
        );
        // TPDO1 on every SYNC once operational (the first ones come before NMT start took effect
        // for nothing: SYNCs are sent only after it).
        let tpdo1 = count(0x180 + n);
        assert!(
            tpdo1 + 3 >= syncs as usize && tpdo1 <= syncs as usize,
            "node {n}: {tpdo1} TPDO1 for {syncs} SYNC"
        );
        assert!(
            count(0x280 + n) >= 3,
            "TPDO2 of node {n} on each state change"
        );
    }
    // cantools decodes the PDOs of the run.
    let log: String = cap.log.lines().iter().map(|l| format!("{l}\n")).collect();
    let decoded = cantools_decode(&log);
    for n in 1..=6 {
        let t1 = decoded
            .iter()
            .filter(|(m, _)| *m == format!("TPDO1_J{n}"))
            .count();
        assert_eq!(t1, count(0x180 + n as u16), "every TPDO1_J{n} decoded");
        assert!(decoded.iter().any(
            |(m, s)| *m == format!("TPDO2_J{n}") && s.contains("ModesOfOperationDisplay: CST")
        ));
    }
}
