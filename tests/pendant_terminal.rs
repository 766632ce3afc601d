//! `urcan pendant` in a real terminal: the binary runs in a tmux pane (keys in with
//! `send-keys`, the screen out with `capture-pane`) against a running `urcan demo --serve`.
//! tmux does not report key releases, so this is the 150 ms jog-window mode.
//!
//! Every wait polls for a condition with a generous timeout: these tests assert what the
//! pendant and the arm do, not how fast this machine is. Travel bounds come from the jog
//! speed, the window, the deadman and the deceleration, with slack for a loaded host.
#![cfg(unix)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};
use urcan::api::client::Client;

const BIN: &str = env!("CARGO_BIN_EXE_urcan");
const LONG: Duration = Duration::from_secs(90);
/// The pendant's default jog speed: 10 % of the 0.25 m/s TCP limit, mm/s.
const JOG_MM_S: f64 = 25.0;

/// One pendant test at a time: each runs a plant in real time, and two at once on a small
/// machine would measure the machine.
static SERIAL: Mutex<()> = Mutex::new(());

/// A unique directory under the temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> Self {
        let t = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos();
        let p =
            std::env::temp_dir().join(format!("urcan-pendant-{tag}-{}-{t}", std::process::id()));
        std::fs::create_dir_all(&p).unwrap();
        Self(p)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `urcan demo --serve` on a socket of its own; stopped with SIGTERM (a clean stop) on drop.
struct Demo {
    child: Child,
    socket: PathBuf,
    _dir: TempDir,
}

impl Demo {
    fn start(tag: &str, extra: &[&str]) -> Self {
        let dir = TempDir::new(tag);
        let socket = dir.0.join("urcan.sock");
        let log = std::fs::File::create(dir.0.join("demo.log")).unwrap();
        let child = Command::new(BIN)
            .args(["demo", "--serve", "--socket"])
            .arg(&socket)
            .args(extra)
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .expect("urcan demo --serve");
        let d = Self {
            child,
            socket,
            _dir: dir,
        };
        let t0 = Instant::now();
        while d.client().status().is_err() {
            assert!(t0.elapsed() < LONG, "no telemetry from the demo");
            std::thread::sleep(Duration::from_millis(50));
        }
        d
    }

    fn client(&self) -> Client {
        let t0 = Instant::now();
        loop {
            match Client::connect(&self.socket) {
                Ok(c) => return c,
                Err(e) => assert!(t0.elapsed() < LONG, "no bridge: {e}"),
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn status(&self) -> serde_json::Value {
        self.client().status().expect("status")
    }

    fn wait_phase(&self, phase: &str) {
        let t0 = Instant::now();
        loop {
            if let Ok(s) = self.client().status() {
                if s["phase"] == phase {
                    return;
                }
            }
            assert!(t0.elapsed() < LONG, "phase {phase} not reached");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Waits until the motion layer is at rest (not busy, TCP under 1 mm/s); its TCP, mm.
    fn rest(&self, what: &str) -> [f64; 3] {
        let t0 = Instant::now();
        loop {
            let s = self.status();
            let speed = s["motion"]["tcp_speed"].as_f64().unwrap();
            if s["motion"]["busy"] == false && speed < 1e-3 {
                return tcp_of(&s);
            }
            assert!(t0.elapsed() < LONG, "{what}: not at rest: {s}");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn terminate(&mut self) {
        // SAFETY: kill(2) on our own child's pid.
        #[allow(unsafe_code)]
        unsafe {
            libc::kill(self.child.id() as i32, libc::SIGTERM);
        }
    }
}

impl Drop for Demo {
    fn drop(&mut self) {
        self.terminate();
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(20) {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn tcp_of(s: &serde_json::Value) -> [f64; 3] {
    let p = s["tcp"]["position"].as_array().unwrap();
    [0, 1, 2].map(|i| p[i].as_f64().unwrap() * 1e3)
}

/// A tmux server of our own with one session running the pendant.
struct Tmux {
    name: String,
}

impl Tmux {
    fn start(tag: &str, w: u16, h: u16, socket: &Path) -> Self {
        let t = Self {
            name: format!("urcan-pendant-{tag}-{}", std::process::id()),
        };
        let cmd = format!(
            "{BIN} pendant --socket '{}'; echo PENDANT-EXIT=$?; sleep 600",
            socket.display()
        );
        t.run(&[
            "new-session",
            "-d",
            "-s",
            "p",
            "-x",
            &w.to_string(),
            "-y",
            &h.to_string(),
            &cmd,
        ]);
        t
    }

    /// The pendant as the pane's own process (no shell around it): closing the pane hangs up
    /// its terminal.
    fn start_bare(tag: &str, socket: &Path) -> Self {
        let t = Self {
            name: format!("urcan-pendant-{tag}-{}", std::process::id()),
        };
        let cmd = format!("{BIN} pendant --socket '{}'", socket.display());
        t.run(&[
            "new-session",
            "-d",
            "-s",
            "p",
            "-x",
            "100",
            "-y",
            "30",
            &cmd,
        ]);
        t
    }

    /// The pid of the pane's process.
    fn pane_pid(&self) -> u32 {
        let out = self.run(&["display-message", "-p", "-t", "p", "#{pane_pid}"]);
        out.trim()
            .parse()
            .unwrap_or_else(|_| panic!("pane pid: {out}"))
    }

    /// Runs the pendant again in the same pane (the first one has exited), with `extra`
    /// arguments.
    fn restart(&self, socket: &Path, extra: &str) {
        let cmd = format!(
            "{BIN} pendant --socket '{}' {extra}; echo PENDANT-EXIT=$?; sleep 600",
            socket.display()
        );
        self.run(&["respawn-pane", "-k", "-t", "p", &cmd]);
    }

    fn run(&self, args: &[&str]) -> String {
        let out = Command::new("tmux")
            .args(["-u", "-f", "/dev/null", "-L", &self.name])
            .args(args)
            .output()
            .expect("tmux (scripts/deps.sh installs it)");
        assert!(
            out.status.success(),
            "tmux {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    fn keys(&self, keys: &[&str]) {
        let mut a = vec!["send-keys", "-t", "p"];
        a.extend_from_slice(keys);
        self.run(&a);
    }

    fn screen(&self) -> Vec<String> {
        self.run(&["capture-pane", "-p", "-N", "-t", "p"])
            .lines()
            .map(str::to_string)
            .collect()
    }

    fn resize(&self, w: u16, h: u16) {
        self.run(&[
            "resize-window",
            "-t",
            "p",
            "-x",
            &w.to_string(),
            "-y",
            &h.to_string(),
        ]);
    }

    /// Polls the screen until `ok` holds.
    fn wait(&self, what: &str, ok: impl Fn(&[String]) -> bool) -> Vec<String> {
        let t0 = Instant::now();
        loop {
            let s = self.screen();
            if ok(&s) {
                return s;
            }
            assert!(t0.elapsed() < LONG, "{what}: screen was\n{}", s.join("\n"));
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn wait_text(&self, what: &str, needles: &[&str]) -> Vec<String> {
        self.wait(what, |s| {
            let t = s.join("\n");
            needles.iter().all(|n| t.contains(n))
        })
    }

    /// Holds a key the way auto-repeat does: a press every 40 ms for `d`.
    fn hold(&self, key: &str, d: Duration) {
        let t0 = Instant::now();
        while t0.elapsed() < d {
            self.keys(&[key]);
            std::thread::sleep(Duration::from_millis(40));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = Command::new("tmux")
            .args(["-L", &self.name, "kill-server"])
            .output();
    }
}

/// The TCP position the pendant shows (`TCP mm  x … y … z …`), mm.
fn screen_tcp(s: &[String]) -> Option<[f64; 3]> {
    let line = s.iter().find(|l| l.contains("TCP mm"))?;
    let t: Vec<&str> = line.split_whitespace().collect();
    let after = |k: &str| -> Option<f64> {
        let i = t.iter().position(|x| *x == k)?;
        t.get(i + 1)?.parse().ok()
    };
    Some([after("x")?, after("y")?, after("z")?])
}

/// The TCP speed the pendant shows, mm/s.
fn screen_speed(s: &[String]) -> Option<f64> {
    let line = s.iter().find(|l| l.contains("TCP mm"))?;
    let t: Vec<&str> = line.split_whitespace().collect();
    let i = t.iter().position(|x| *x == "speed")?;
    t.get(i + 1)?.parse().ok()
}

/// Rate the bus view shows for a COB-ID, frames/s.
fn screen_rate(s: &[String], id: u16) -> Option<f64> {
    let key = format!("{id:03X} ");
    for l in s {
        let mut rest = l.as_str();
        while let Some(i) = rest.find(&key) {
            let cell = &rest[i..];
            if let Some(j) = cell.find("/s") {
                let num = cell[..j].split_whitespace().last()?;
                if let Ok(v) = num.parse() {
                    return Some(v);
                }
            }
            rest = &rest[i + key.len()..];
        }
    }
    None
}

/// A screen with its numbers, bar positions and plot points taken out: what must be the same
/// whenever the same layout is drawn.
fn skeleton(s: &[String]) -> Vec<String> {
    s.iter()
        .map(|l| {
            let mut out = String::new();
            let mut in_num = false;
            for c in l.chars() {
                let c = match c {
                    '●' => '─',
                    '█' => '·',
                    c if ('\u{2800}'..='\u{28FF}').contains(&c) => ' ',
                    c => c,
                };
                let numeric = c.is_ascii_digit() || c == '.' || c == '-' && !in_num;
                if numeric {
                    if !in_num {
                        out.push('#');
                    }
                    in_num = true;
                } else {
                    in_num = false;
                    out.push(c);
                }
            }
            out.split_whitespace().collect::<Vec<_>>().join(" ")
        })
        .collect()
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn pendant_jogs_stops_resizes_and_quits() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let demo = Demo::start("jog", &[]);
    demo.wait_phase("running");
    let start = demo.rest("start");
    let tmux = Tmux::start("jog", 100, 30, &demo.socket);
    let s = tmux.wait_text(
        "the pendant is up",
        &["phase RUNNING", "TCP mm", "disarmed"],
    );
    let shown = screen_tcp(&s).expect("TCP on screen");
    assert!(
        dist(shown, start) < 1.0,
        "the pendant shows the bridge's TCP: {shown:?} vs {start:?}"
    );

    // It never moves by itself, and a jog key without `e` does nothing but say why.
    std::thread::sleep(Duration::from_millis(1500));
    tmux.hold("Right", Duration::from_millis(500));
    tmux.wait_text("jog refused while disarmed", &["press e first"]);
    let still = demo.rest("disarmed");
    assert!(
        dist(still, start) < 0.5,
        "moved while disarmed: {start:?} -> {still:?}"
    );
    assert_eq!(demo.status()["motion"]["source"], "hold");

    // Step 1, then step 2: +X for 1.5 s.
    tmux.keys(&["e"]);
    tmux.wait_text("armed", &["ENABLED"]);
    let t0 = Instant::now();
    let mut during = Vec::new();
    while t0.elapsed() < Duration::from_millis(1500) {
        tmux.keys(&["Right"]);
        std::thread::sleep(Duration::from_millis(40));
        if during.is_empty() && t0.elapsed() > Duration::from_millis(900) {
            during = tmux.screen();
        }
    }
    let released = tcp_of(&demo.status());
    let rest = demo.rest("after +X");
    let d = [0, 1, 2].map(|i| rest[i] - start[i]);
    println!(
        "+X jog 1.5 s: travel [{:.2}, {:.2}, {:.2}] mm; after the last key {:.2} mm",
        d[0],
        d[1],
        d[2],
        rest[0] - released[0]
    );
    assert!(
        during.join("\n").contains("JOG +X"),
        "{}",
        during.join("\n")
    );
    let v = screen_speed(&during).unwrap_or(0.0);
    assert!(v > 5.0, "the pendant shows the TCP moving: {v} mm/s");
    assert!(d[0] > 15.0, "+X moved along +X: {d:?}");
    assert!(
        d[1].abs() < 2.0 && d[2].abs() < 2.0,
        "and only along X: {d:?}"
    );
    // Window + deadman + slack for a loaded host, plus the deceleration (v²/2a ≈ 0.3 mm).
    let bound = JOG_MM_S * (0.150 + 0.100 + 0.250) + 0.5;
    assert!(
        rest[0] - released[0] < bound,
        "stopped within the window: {:.2} mm > {bound}",
        rest[0] - released[0]
    );
    // The screen follows the telemetry.
    let s = tmux.wait("screen at rest", |s| {
        screen_tcp(s).is_some_and(|p| dist(p, rest) < 0.5) && !s[0].contains("JOG")
    });
    let shown = screen_tcp(&s).unwrap();
    assert!(
        shown[0] - start[0] > 15.0,
        "the screen moved along +X too: {shown:?}"
    );

    // Stop: +Y held, space mid-hold, the key still held: the arm stops and stays stopped.
    let y0 = rest[1];
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(800) {
        tmux.keys(&["Up"]);
        std::thread::sleep(Duration::from_millis(40));
    }
    tmux.keys(&["Space"]);
    let at_stop = tcp_of(&demo.status());
    tmux.hold("Up", Duration::from_millis(800));
    let stopped = demo.rest("after stop");
    tmux.wait_text("stop says so", &["STOP", "disarmed"]);
    tmux.hold("Up", Duration::from_millis(800));
    let later = demo.rest("still stopped");
    println!(
        "+Y then stop: {:.2} mm before the stop, {:.2} mm after it",
        at_stop[1] - y0,
        stopped[1] - at_stop[1]
    );
    assert!(stopped[1] - y0 > 5.0, "+Y moved: {:.2} mm", stopped[1] - y0);
    assert!(
        stopped[1] - at_stop[1] < JOG_MM_S * 0.35 + 0.5,
        "stopped at the stop key"
    );
    assert!(
        dist(later, stopped) < 0.5,
        "a held key after stop moves nothing"
    );

    // Resizing: 80×24, 200×60, back to 80×24: no panic, each layout in place, the same
    // layout both times at 80×24.
    let small = |tag: &str| {
        tmux.resize(80, 24);
        tmux.wait(tag, |s| {
            s.len() == 24
                && s[0].contains("urcan pendant")
                && s[2].starts_with('┌')
                && s[21].starts_with('└')
                && s[23].starts_with("␣ STOP")
        })
    };
    let a = small("80x24");
    for (i, l) in a.iter().enumerate() {
        assert!(l.chars().count() <= 80, "row {i} wider than 80: {l}");
    }
    for j in 1..=6 {
        let row = &a[3 + j];
        assert!(
            row.starts_with(&format!("│J{j} ")) && row.ends_with('│'),
            "joint {j}: {row}"
        );
    }
    tmux.resize(200, 60);
    let b = tmux.wait("200x60", |s| {
        s.len() == 60
            && s[1].starts_with("┌ Arm")
            && s[23].starts_with("┌ Bus")
            && s[57].starts_with('└')
    });
    assert!(b[1].contains("┌ Plots"), "{}", b[1]);
    assert!(b.iter().all(|l| l.chars().count() <= 200));
    assert!(
        b[59].starts_with("␣ STOP") && b[59].contains("q quit"),
        "{}",
        b[59]
    );
    let c = small("80x24 again");
    // Numbers move and events come; the layout up to the fault line does not.
    assert_eq!(
        skeleton(&a[..18]),
        skeleton(&c[..18]),
        "\n{}\n---\n{}",
        a.join("\n"),
        c.join("\n")
    );

    // The bus view's rates: what the bridge's own cycle count says the bus carried (5 %) and
    // what `urcan busload` predicts (generous: on a loaded machine the wall-clock demo skips
    // SYNCs it is a period late for — down to 452/s against 500 here — while a unit or factor
    // error in the counter would be far off).
    let out = Command::new(BIN)
        .args(["busload", "--json"])
        .output()
        .unwrap();
    let budget: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let predicted = 1e6 / budget["period_us"].as_f64().unwrap();
    tmux.resize(200, 60);
    let mut last;
    let t0 = Instant::now();
    let ok = loop {
        let s0 = demo.status();
        std::thread::sleep(Duration::from_millis(1100));
        let screen = tmux.screen();
        let s1 = demo.status();
        let actual = (s1["stats"]["cycles"].as_f64().unwrap()
            - s0["stats"]["cycles"].as_f64().unwrap())
            / ((s1["at_us"].as_f64().unwrap() - s0["at_us"].as_f64().unwrap()) * 1e-6);
        let mut rates = vec![(0x080u16, screen_rate(&screen, 0x080))];
        for n in 1..=6u16 {
            rates.push((0x180 + n, screen_rate(&screen, 0x180 + n)));
            rates.push((0x200 + n, screen_rate(&screen, 0x200 + n)));
        }
        last = format!("bridge {actual:.1}/s, busload {predicted:.1}/s, pendant {rates:03X?}");
        let good = rates.iter().all(|(_, r)| {
            r.is_some_and(|r| {
                (r - actual).abs() <= 0.05 * actual && (r - predicted).abs() <= 0.25 * predicted
            })
        });
        if good || t0.elapsed() > LONG {
            break good;
        }
    };
    println!("bus rates: {last}");
    assert!(ok, "bus rates off: {last}");

    // q quits and gives the terminal back.
    tmux.keys(&["q"]);
    let s = tmux.wait_text("quit", &["PENDANT-EXIT=0"]);
    // The terminal is given back: out of the alternate screen, cursor shown. Asked of tmux
    // itself: what the main screen shows afterwards depends on tmux (after a resize in the
    // alternate screen its saved main grid may carry rows of the last frame).
    let flags = tmux.run(&[
        "display-message",
        "-p",
        "-t",
        "p",
        "#{alternate_on} #{cursor_flag}",
    ]);
    assert_eq!(
        flags.trim(),
        "0 1",
        "alternate screen / cursor after quitting:\n{}",
        s.join("\n")
    );
}

#[test]
fn pendant_shows_a_drive_fault_resets_it_and_quits_on_socket_loss() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let mut demo = Demo::start("fault", &["--drive-fault", "4@8:0x2310"]);
    let tmux = Tmux::start("fault", 100, 30, &demo.socket);
    // The fault's text, the message, and the faulted drive's CiA 402 state in its row.
    tmux.wait("the fault", |s| {
        let t = s.join("\n");
        ["phase FAULT", "FAULT: node 4", "0x2310", "r to reset"]
            .iter()
            .all(|n| t.contains(n))
            && s.iter()
                .any(|l| l.starts_with("│J4") && l.contains("FAULT"))
    });
    // Enabling is refused while faulted; r resets.
    tmux.keys(&["e"]);
    tmux.wait_text("enable refused", &["reset the fault first"]);
    tmux.keys(&["r"]);
    tmux.wait_text("reset", &["phase RUNNING", "fault none"]);
    demo.wait_phase("running");
    // Ctrl-C quits cleanly.
    tmux.keys(&["C-c"]);
    tmux.wait_text("Ctrl-C", &["PENDANT-EXIT=0"]);
    // A terminal that goes away (window closed, tmux killed) ends the pendant too: nothing
    // left spinning on a dead tty.
    {
        let bare = Tmux::start_bare("hangup", &demo.socket);
        bare.wait_text("bare pendant", &["phase RUNNING"]);
        let pid = bare.pane_pid();
        drop(bare);
        let alive = || {
            std::fs::read_to_string(format!("/proc/{pid}/stat"))
                .ok()
                .and_then(|s| {
                    s.rsplit(')')
                        .next()
                        .map(|r| r.trim_start().starts_with('Z'))
                })
                .is_some_and(|zombie| !zombie)
        };
        let t0 = Instant::now();
        while alive() {
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "pendant {pid} outlived its terminal"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    // Losing the bridge: the pendant says so (the deadman) and quits with the terminal back.
    // --iface on an interface that cannot be opened: the arm works, the bus view says why.
    tmux.restart(&demo.socket, "--iface urcan-no-such-can");
    tmux.wait_text("iface pendant", &["phase RUNNING"]);
    tmux.keys(&["Tab", "Tab"]);
    tmux.wait_text(
        "iface error",
        &[
            "no frames:",
            "cannot open CAN interface 'urcan-no-such-can'",
        ],
    );
    tmux.keys(&["q"]);
    tmux.wait_text("iface pendant quit", &["PENDANT-EXIT=0"]);
    tmux.restart(&demo.socket, "");
    tmux.wait_text("second pendant", &["phase RUNNING"]);
    demo.terminate();
    let s = tmux.wait_text("socket lost", &["PENDANT-EXIT=1"]);
    let text = s.join("");
    assert!(
        text.contains("lost") && text.contains("DEADMAN"),
        "{}",
        s.join("\n")
    );
    assert!(
        !text.contains("urcan pendant  phase"),
        "the alternate screen is gone"
    );
}

/// No bridge: a plain error before the terminal is touched (no tty needed).
#[test]
fn pendant_without_a_bridge_says_so() {
    let dir = TempDir::new("none");
    let out = Command::new(BIN)
        .args(["pendant", "--socket"])
        .arg(dir.0.join("nobody.sock"))
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no urcan bridge at") && err.contains("nobody.sock"),
        "{err}"
    );
    assert!(out.stdout.is_empty(), "nothing drawn");
}
