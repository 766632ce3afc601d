//! Smoke tests on a real SocketCAN vcan interface: the `socketcan` crate and can-utils see each
//! other's frames. They need vcan, so they are ignored by a plain `cargo test`;
//! `scripts/vcan-tests.sh` runs them (on the host where its kernel has vcan, else in the qemu
//! guest). The interface comes from `URCAN_VCAN` (default `vcan0`), the second one from
//! `URCAN_VCAN2` (default `vcan1`).
#![cfg(target_os = "linux")]

use std::io::Read;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::thread::sleep;
use std::time::{Duration, Instant};

use socketcan::{CanFrame, CanSocket, EmbeddedFrame, Id, Socket, StandardId};

/// Generous: under TCG emulation a dynamically linked tool can take a second to start.
const TIMEOUT: Duration = Duration::from_secs(20);

fn iface() -> String {
    std::env::var("URCAN_VCAN").unwrap_or_else(|_| "vcan0".to_string())
}

fn iface2() -> String {
    std::env::var("URCAN_VCAN2").unwrap_or_else(|_| "vcan1".to_string())
}

fn open(ifname: &str) -> CanSocket {
    CanSocket::open(ifname).unwrap_or_else(|e| {
        panic!("cannot open CAN interface {ifname}: {e} (is it up? scripts/vcan-up.sh)")
    })
}

fn spawn(program: &str, args: &[&str]) -> Child {
    Command::new(program)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| {
            panic!("cannot run {program} (can-utils; scripts/deps.sh installs it): {e}")
        })
}

/// Waits for `child` until `deadline`; kills it and panics if it is still running then.
fn wait_until(child: &mut Child, what: &str, deadline: Instant) -> ExitStatus {
    loop {
        if let Some(status) = child.try_wait().expect("try_wait") {
            return status;
        }
        if Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what} did not finish within {TIMEOUT:?}");
        }
        sleep(Duration::from_millis(20));
    }
}

fn read_all(pipe: Option<impl Read>) -> String {
    let mut s = String::new();
    if let Some(mut p) = pipe {
        p.read_to_string(&mut s).expect("read child output");
    }
    s
}

fn std_id(frame: &CanFrame) -> Option<u16> {
    match frame.id() {
        Id::Standard(id) => Some(id.as_raw()),
        Id::Extended(_) => None,
    }
}

/// Reads frames until one has `id` and `data`, skipping others; panics at the deadline.
fn expect_frame(sock: &CanSocket, id: u16, data: &[u8], deadline: Instant) {
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            panic!("no frame {id:03X}#{data:02X?} received within {TIMEOUT:?}");
        }
        match sock.read_frame_timeout(left) {
            Ok(f) if std_id(&f) == Some(id) && f.data() == data => return,
            Ok(_) => continue,
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => continue,
            Err(e) => panic!("read_frame: {e}"),
        }
    }
}

#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn candump_prints_a_frame_written_with_socketcan() {
    let ifname = iface();
    let sock = open(&ifname);
    let data = [0x01, 0x23, 0x45, 0x67, 0x89, 0xAB, 0xCD, 0xEF];
    let frame = CanFrame::new(StandardId::new(0x5A5).unwrap(), &data).unwrap();

    let mut candump = spawn("candump", &["-L", "-n", "1", &ifname]);
    // candump gives no sign that it is listening: send every 50 ms until it has taken one frame
    // (-n 1) and exited. Every frame sent is the same, so whichever it caught must match.
    let deadline = Instant::now() + TIMEOUT;
    let status = loop {
        sock.write_frame(&frame).expect("write_frame");
        if let Some(status) = candump.try_wait().expect("try_wait") {
            break status;
        }
        if Instant::now() >= deadline {
            let _ = candump.kill();
            let _ = candump.wait();
            panic!("candump -L -n 1 {ifname} printed no frame within {TIMEOUT:?}");
        }
        sleep(Duration::from_millis(50));
    };
    let out = read_all(candump.stdout.take());
    let err = read_all(candump.stderr.take());
    assert!(status.success(), "candump failed ({status}): {err}");

    // -L: "(1702581234.123456) vcan0 5A5#0123456789ABCDEF"
    let line = out.trim();
    let fields: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(fields.len(), 3, "unexpected candump -L line: {line:?}");
    let ts = fields[0];
    assert!(
        ts.starts_with('(') && ts.ends_with(')'),
        "timestamp field {ts:?} in {line:?}"
    );
    let (secs, micros) = ts[1..ts.len() - 1]
        .split_once('.')
        .unwrap_or_else(|| panic!("timestamp {ts:?} has no fraction"));
    assert!(
        !secs.is_empty() && secs.bytes().all(|b| b.is_ascii_digit()),
        "seconds in {ts:?}"
    );
    assert!(
        micros.len() == 6 && micros.bytes().all(|b| b.is_ascii_digit()),
        "microseconds in {ts:?}"
    );
    assert_eq!(fields[1], ifname, "interface in {line:?}");
    assert_eq!(fields[2], "5A5#0123456789ABCDEF", "frame in {line:?}");
}

#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn socketcan_receives_a_frame_sent_by_cansend() {
    let ifname = iface();
    // Bound before cansend starts, so the frame cannot be missed.
    let sock = open(&ifname);
    let deadline = Instant::now() + TIMEOUT;

    let mut cansend = spawn("cansend", &[&ifname, "123#DEADBEEF"]);
    let status = wait_until(&mut cansend, "cansend", deadline);
    let err = read_all(cansend.stderr.take());
    assert!(status.success(), "cansend failed ({status}): {err}");

    expect_frame(&sock, 0x123, &[0xDE, 0xAD, 0xBE, 0xEF], deadline);
}

#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn two_vcan_interfaces_are_separate_buses() {
    let (a, b) = (iface(), iface2());
    let tx = open(&a);
    let rx_same = open(&a);
    let rx_other = open(&b);
    let frame = CanFrame::new(StandardId::new(0x321).unwrap(), &[0x42]).unwrap();
    tx.write_frame(&frame).expect("write_frame");

    expect_frame(&rx_same, 0x321, &[0x42], Instant::now() + TIMEOUT);
    match rx_other.read_frame_timeout(Duration::from_millis(300)) {
        Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
        Ok(f) => panic!("{b} received {f:?}, sent on {a}"),
        Err(e) => panic!("read_frame on {b}: {e}"),
    }
}
