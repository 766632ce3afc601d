//! Helpers for the vcan tests (tests/vcan_*.rs): the processes (`urcan emulate`, `urcan run`,
//! candump) spawned on a SocketCAN interface with their output in files and killed by a drop
//! guard, the run's configuration, its JSON report and candump logs. Included by each vcan test
//! with `#[path = "common/vcan.rs"] mod vcan;` (the other tests never compile it).
#![allow(dead_code)]

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::thread::sleep;
use std::time::{Duration, Instant};

use socketcan::{CanFrame, CanSocket, EmbeddedFrame, Socket, StandardId};

pub const URCAN: &str = env!("CARGO_BIN_EXE_urcan");

/// Whether the emulator can be expected to answer every SYNC in time, so that the real-time
/// checks apply. Measured in the qemu TCG guest of scripts/vcan-guest.sh (2 vCPUs, floating
/// point emulated in software): one 2 ms period of the emulator costs ~0.74 ms with the
/// multirate `fast` plant (`cargo bench --bench emulator` run inside the guest; 605 µs of it
/// the plant) against ~20–48 ms with the reference plant, so the guest runs the emulator with
/// `--plant fast` (see [`plant`]) and keeps real time. Override with URCAN_BRIDGE_REALTIME=0
/// on a machine too slow even for that.
pub fn realtime() -> bool {
    std::env::var("URCAN_BRIDGE_REALTIME").ok().as_deref() != Some("0")
}

pub fn in_guest() -> bool {
    std::env::var("URCAN_IN_GUEST").ok().as_deref() == Some("1")
}

/// The emulator's plant solver: `URCAN_EMULATE_PLANT`, else `fast` in the guest and
/// `reference` (what every control figure is measured with) on a host with vcan.
pub fn plant() -> String {
    std::env::var("URCAN_EMULATE_PLANT")
        .unwrap_or_else(|_| if in_guest() { "fast" } else { "reference" }.to_string())
}

/// `bus.missed_tpdo_limit` for these runs: `URCAN_BRIDGE_MISS_LIMIT`, else the shipped 3 on a
/// host and 25 (100 ms at 4 ms) in the guest. The guest's machine stalls: a 2 ms sleep loop in an idle guest
/// overshoots by up to 6 ms, and with the bridge and the emulator both busy single stalls of
/// 20–80 ms were seen (the host itself, outside the guest, overshoots by up to 3.3 ms); a
/// limit of 3 turns one such stall into a fault (measured with a Python sleep loop, 15 s, 2026-12-14).
pub fn miss_limit() -> u32 {
    std::env::var("URCAN_BRIDGE_MISS_LIMIT")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(if in_guest() { 25 } else { 3 })
}

/// The most missed cycles (cycles in which some drive's TPDO1 did not arrive in time) a run
/// of `cycles` may have: none on a host. In the guest the real-time figures are printed, not
/// asserted tightly: they measure the emulated machine. Measured there (2026-12-14, 4 ms SYNC):
/// 0.02–0.04 % of cycles on a quiet host, 4.6 % in one CI run on the same machine while its
/// host was slower (bridge compute doubled); the bound, 10 %, only catches a loop that does
/// not keep up at all.
pub fn allowed_missed_cycles(cycles: f64) -> f64 {
    if in_guest() {
        (cycles * 0.10).max(1.0)
    } else {
        0.0
    }
}

/// Checks a `urcan run --json` report's missed cycles against [`allowed_missed_cycles`].
pub fn check_missed_cycles(r: &serde_json::Value, logs: &str) {
    let cycles = num(r, &["cycles"]);
    let complete = num(r, &["complete_cycles"]);
    let missing = num(r, &["tpdo_missing"]);
    // The first cycle after NMT start may find the drives not yet operational.
    let missed = (cycles - complete - 1.0).max(0.0);
    eprintln!(
        "missed cycles: {missed} of {cycles} ({:.2} %), {missing} TPDOs missing",
        100.0 * missed / cycles.max(1.0)
    );
    assert!(
        missed <= allowed_missed_cycles(cycles),
        "{missed} missed cycles in {cycles} (allowed {}): {r}\n{logs}",
        allowed_missed_cycles(cycles)
    );
    assert!(missing <= 6.0 * (cycles - complete), "{r}");
}

pub fn skip_unless_realtime(test: &str) -> bool {
    if realtime() {
        return false;
    }
    println!("{test}: SKIPPED: URCAN_BRIDGE_REALTIME=0 (the emulator cannot keep real time here)");
    true
}

pub fn iface() -> String {
    std::env::var("URCAN_VCAN").unwrap_or_else(|_| "vcan0".to_string())
}

/// The configuration the runs start from (see the module docs).
pub fn base_config() -> PathBuf {
    std::env::var_os("URCAN_BRIDGE_CONFIG")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            let name = if in_guest() {
                "ur5-250hz.toml"
            } else {
                "ur5.toml"
            };
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("config")
                .join(name)
        })
}

/// The SYNC period of the runs, µs: the base configuration's (2000 when it sets none).
pub fn sync_us() -> u32 {
    let text = std::fs::read_to_string(base_config()).expect("base config");
    text.lines()
        .find_map(|l| {
            let (k, v) = l.split_once('=')?;
            (k.trim() == "sync_period_us").then(|| v.trim().parse().ok())?
        })
        .unwrap_or(2000)
}

/// A fresh directory under `$TMPDIR` for one test's files.
pub fn workdir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("urcan-vcan-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create work dir");
    d
}

/// The UR5 preset with `[bus]` overrides, as a config file in `dir`.
/// The base configuration with `missed_tpdo_limit` (and the lines in `bus`) added to its
/// `[bus]` table, as a config file in `dir`.
pub fn config(dir: &Path, bus: &str) -> PathBuf {
    let base = std::fs::read_to_string(base_config()).expect("base config");
    // In the guest, whole-machine stalls of 140–380 ms were measured while its host was loaded
    // (2026-12-16, load 8.6 on 2 cores): longer than the shipped 300 ms heartbeat timeout, so
    // the drives saw the master "lost" (EMCY 0x8130) on a machine that only paused. Those
    // stalls are the emulated machine's, not urcan's: the guest's runs time heartbeats out
    // after 6 periods (600 ms). On a host the shipped factor 3 stays.
    let hb = if in_guest() && !bus.contains("heartbeat_timeout_factor") {
        "heartbeat_timeout_factor = 6.0\n"
    } else {
        ""
    };
    let add = format!("missed_tpdo_limit = {}\n{hb}{bus}\n", miss_limit());
    let text = match base.find("\n[bus]\n") {
        Some(i) => {
            let at = i + "\n[bus]\n".len();
            format!("{}{add}{}", &base[..at], &base[at..])
        }
        None => format!("{base}\n[bus]\n{add}"),
    };
    let p = dir.join("bridge.toml");
    std::fs::write(&p, text).expect("write config");
    p
}

/// A spawned process whose stdout and stderr go to files; killed when dropped.
pub struct Proc {
    pub name: String,
    pub child: Child,
    pub out: PathBuf,
    pub err: PathBuf,
    pub status: Option<ExitStatus>,
}

impl Proc {
    pub fn spawn(dir: &Path, name: &str, program: &str, args: &[&str]) -> Proc {
        Self::spawn_env(dir, name, program, args, &[])
    }

    pub fn spawn_env(
        dir: &Path,
        name: &str,
        program: &str,
        args: &[&str],
        env: &[(&str, &str)],
    ) -> Proc {
        let out = dir.join(format!("{name}.out"));
        let err = dir.join(format!("{name}.err"));
        let child = Command::new(program)
            .args(args)
            .envs(env.iter().copied())
            .stdin(Stdio::null())
            .stdout(File::create(&out).expect("stdout file"))
            .stderr(File::create(&err).expect("stderr file"))
            .spawn()
            .unwrap_or_else(|e| panic!("cannot run {program}: {e}"));
        Proc {
            name: name.to_string(),
            child,
            out,
            err,
            status: None,
        }
    }

    pub fn stdout(&self) -> String {
        std::fs::read_to_string(&self.out).unwrap_or_default()
    }

    pub fn stderr(&self) -> String {
        std::fs::read_to_string(&self.err).unwrap_or_default()
    }

    /// Both outputs, for failure messages.
    pub fn logs(&self) -> String {
        format!(
            "---- {} stdout ----\n{}\n---- {} stderr ----\n{}",
            self.name,
            tail(&self.stdout(), 60),
            self.name,
            tail(&self.stderr(), 60)
        )
    }

    pub fn running(&mut self) -> bool {
        if self.status.is_some() {
            return false;
        }
        match self.child.try_wait().expect("try_wait") {
            Some(s) => {
                self.status = Some(s);
                false
            }
            None => true,
        }
    }

    pub fn signal(&self, sig: libc::c_int) {
        // SAFETY: kill(2) on our own child's pid; it has not been reaped (status is None).
        if self.status.is_none() {
            unsafe {
                libc::kill(self.child.id() as libc::pid_t, sig);
            }
        }
    }

    /// Waits for the exit; panics (after killing it) when it takes longer than `limit`.
    pub fn wait(&mut self, limit: Duration) -> ExitStatus {
        let deadline = Instant::now() + limit;
        while self.running() {
            if Instant::now() >= deadline {
                let _ = self.child.kill();
                let _ = self.child.wait();
                panic!(
                    "{} did not exit within {limit:?}\n{}",
                    self.name,
                    self.logs()
                );
            }
            sleep(Duration::from_millis(20));
        }
        self.status.expect("exited")
    }

    /// Waits until `pred` holds for the stderr or stdout text, or panics after `limit`.
    pub fn wait_for(&mut self, what: &str, limit: Duration, pred: impl Fn(&str) -> bool) {
        let deadline = Instant::now() + limit;
        loop {
            if pred(&self.stdout()) || pred(&self.stderr()) {
                return;
            }
            if !self.running() {
                panic!(
                    "{} exited ({:?}) before {what}\n{}",
                    self.name,
                    self.status,
                    self.logs()
                );
            }
            if Instant::now() >= deadline {
                panic!("{}: no {what} within {limit:?}\n{}", self.name, self.logs());
            }
            sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.running() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

pub fn tail(s: &str, n: usize) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// `urcan emulate` on the interface, started and listening.
pub fn emulator(dir: &Path, cfg: &Path, extra: &[&str]) -> Proc {
    let ifname = iface();
    let solver = plant();
    let mut args = vec![
        "emulate",
        "--iface",
        &ifname,
        "--config",
        cfg.to_str().unwrap(),
        "--plant",
        &solver,
    ];
    args.extend_from_slice(extra);
    let mut p = Proc::spawn(dir, "emulate", URCAN, &args);
    p.wait_for("start-up line", Duration::from_secs(30), |s| {
        s.contains("urcan emulate on")
    });
    p
}

/// `urcan run ... --json`.
pub fn bridge(dir: &Path, cfg: &Path, extra: &[&str]) -> Proc {
    let ifname = iface();
    let mut args = vec![
        "run",
        "--iface",
        &ifname,
        "--config",
        cfg.to_str().unwrap(),
        "--json",
    ];
    args.extend_from_slice(extra);
    Proc::spawn(dir, "run", URCAN, &args)
}

/// SIGINT stops the emulator with status 0.
pub fn stop_emulator(emu: &mut Proc) {
    emu.signal(libc::SIGINT);
    let st = emu.wait(Duration::from_secs(20));
    assert!(st.success(), "emulator exited with {st}\n{}", emu.logs());
}

/// The JSON report `urcan run --json` printed.
pub fn report(run: &Proc) -> serde_json::Value {
    let out = run.stdout();
    let line = out
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with('{'))
        .unwrap_or_else(|| panic!("no JSON report on stdout\n{}", run.logs()));
    serde_json::from_str(line).unwrap_or_else(|e| panic!("report {line:?}: {e}"))
}

pub fn num(v: &serde_json::Value, path: &[&str]) -> f64 {
    let mut x = v;
    for k in path {
        x = &x[*k];
    }
    x.as_f64()
        .unwrap_or_else(|| panic!("report has no number at {path:?}: {v}"))
}

/// candump -L on the interface into a file; returns once it demonstrably receives.
pub fn candump(dir: &Path) -> Proc {
    candump_filtered(dir, "")
}

/// [`candump`] with a candump filter list appended to the interface (`",001~7FF"` leaves out
/// id 0x001, for a flood on it).
pub fn candump_filtered(dir: &Path, filter: &str) -> Proc {
    let ifname = iface();
    let spec = format!("{ifname}{filter}");
    // At the lowest priority with a large receive buffer: in the guest the capture otherwise
    // takes the CPU the bridge and the emulator need (measured there: 20 % of cycles missed
    // with candump at normal priority, ~1 % without it) and a backlog waits in the socket.
    // `-d` makes candump report any frame the kernel still had to drop.
    let mut p = Proc::spawn(
        dir,
        "candump",
        "nice",
        &["-n", "19", "candump", "-d", "-r", "8388608", "-L", &spec],
    );
    // candump gives no sign that it listens: send a marker until it shows up in the file.
    // 0x7F1 is outside every CANopen service the bridge and the emulator use.
    let sock = CanSocket::open(&ifname).unwrap_or_else(|e| panic!("open {ifname}: {e}"));
    let marker = CanFrame::new(StandardId::new(0x7F1).unwrap(), &[0xCA, 0xFE]).unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        sock.write_frame(&marker).expect("write marker");
        sleep(Duration::from_millis(50));
        if p.stdout().contains("7F1#CAFE") {
            return p;
        }
        assert!(p.running(), "candump exited\n{}", p.logs());
        assert!(
            Instant::now() < deadline,
            "candump printed nothing within 20 s\n{}",
            p.logs()
        );
    }
}

/// One frame of a candump -L log.
#[derive(Debug, Clone, PartialEq)]
pub struct Logged {
    pub id: u16,
    pub data: Vec<u8>,
}

pub fn parse_candump(text: &str) -> Vec<Logged> {
    text.lines()
        .filter_map(|l| {
            let f = l.split_whitespace().nth(2)?;
            let (id, data) = f.split_once('#')?;
            let id = u16::from_str_radix(id, 16).ok()?;
            let data = (0..data.len() / 2)
                .map(|i| u8::from_str_radix(&data[2 * i..2 * i + 2], 16))
                .collect::<Result<Vec<u8>, _>>()
                .ok()?;
            Some(Logged { id, data })
        })
        .collect()
}

/// Reads one object with `urcan sdo`.
pub fn sdo_read(dir: &Path, node: u8, object: &str) -> Vec<u8> {
    let ifname = iface();
    let n = node.to_string();
    let mut p = Proc::spawn(
        dir,
        &format!("sdo-{node}"),
        URCAN,
        &["sdo", "--iface", &ifname, "--node", &n, object],
    );
    let st = p.wait(Duration::from_secs(30));
    assert!(st.success(), "urcan sdo failed: {st}\n{}", p.logs());
    // "node 1 0x6041:00 = hex 4002, u16 576, i16 576".
    let out = p.stdout();
    let hex = out
        .split_once("= hex ")
        .and_then(|(_, r)| r.split([',', '\n']).next())
        .unwrap_or_else(|| panic!("urcan sdo printed {out:?}"))
        .trim();
    let bytes: Vec<u8> = (0..hex.len() / 2)
        .map(|i| u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).expect("hex"))
        .collect();
    assert!(!bytes.is_empty(), "no bytes in {out:?}");
    bytes
}

/// CiA 402 "Switch on disabled": xxxx xxxx x1xx 0000.
pub fn switch_on_disabled(sw: u16) -> bool {
    sw & 0x004F == 0x0040
}

/// CiA 402 "Operation enabled": xxxx xxxx x01x 0111.
/// A drive the bridge left after a fault stop: Switch on disabled, or — once the exited
/// bridge's heartbeat has timed out at the drive (EMCY 0x8130) — Fault / Fault reaction active.
/// Never Operation enabled.
pub fn disabled_or_comm_fault(sw: u16) -> bool {
    switch_on_disabled(sw) || (sw & 0x004F == 0x0008) || (sw & 0x004F == 0x000F)
}

pub fn operation_enabled(sw: u16) -> bool {
    sw & 0x006F == 0x0027
}

/// Runs the bridge against an emulator with a fault flag; returns (bridge, emulator, report).
/// Starts `urcan emulate` (with `emu_args`) and `urcan run` (with `run_args`) and waits up to
/// `wait_s` seconds for the bridge's controller to run.
pub fn running_pair(
    dir: &Path,
    cfg: &Path,
    emu_args: &[&str],
    run_args: &[&str],
    wait_s: u64,
) -> (Proc, Proc) {
    let emu = emulator(dir, cfg, emu_args);
    let mut run = bridge(dir, cfg, run_args);
    run.wait_for("Running", Duration::from_secs(wait_s), |s| {
        s.contains("controller running")
    });
    (emu, run)
}

pub fn faulted_run(test: &str, fault: &[&str]) -> Option<(Proc, Proc, serde_json::Value, PathBuf)> {
    if skip_unless_realtime(test) {
        return None;
    }
    let dir = workdir(test);
    let cfg = config(&dir, "");
    let (mut emu, mut run) = running_pair(
        &dir,
        &cfg,
        fault,
        &["--controller", "pd", "--duration", "30"],
        30,
    );
    let st = run.wait(Duration::from_secs(60));
    let r = report(&run);
    assert!(
        !st.success(),
        "urcan run exited with {st} after a fault: {r}\n{}",
        run.logs()
    );
    assert_eq!(r["phase"], "fault", "{r}\n{}", run.logs());
    assert!(emu.running(), "the emulator died\n{}", emu.logs());
    Some((run, emu, r, dir))
}

pub fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02X}")).collect()
}
