//! LSS commissioning (CiA 305) on a real SocketCAN vcan interface, every party its own process:
//! `urcan emulate --unconfigured` (six new drives, node-ID 0xFF, silent but for LSS) and
//! `urcan commission`, which finds them by fastscan, gives each the node-ID of the joint whose
//! `[[joints]] serial` it has, stores, resets and verifies; then `urcan run` (bus-paced) works
//! against them, and the emulator restarted with the same `--state` file boots configured.
//! The candump log is read as CiA 305 spells the frames (COB-IDs 0x7E5/0x7E4, eight bytes, the
//! command specifiers and their fields), with a fastscan replayed from the log alone.
//!
//! The bad cases that need separate processes on the wire, beside the in-process ones of
//! tests/lss.rs: more drives on the bus than the config has joints (a second emulator with a
//! seventh drive), two drives with one identity in two processes, and a commissioning
//! interrupted by Ctrl-C (SIGINT) after its first store and then run again.
//!
//! Timing: a fastscan step waits `URCAN_LSS_STEP_MS` (default 500 ms) before silence counts as
//! "no"; the qemu guest stalls for tens of milliseconds at times (docs/testing.md), and a late
//! answer taken for silence would be a wrong bit, so the step is generous, not fast.
//!
//! Ignored by a plain `cargo test`; scripts/vcan-tests.sh runs it (see tests/common/vcan.rs).
#![cfg(target_os = "linux")]

#[path = "common/vcan.rs"]
mod vcan;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use vcan::{bridge, candump, config, iface, parse_candump, report, workdir, Logged, Proc, URCAN};

/// The six drives' serial numbers, as the README's commissioning example has them; the config
/// names them for joints 1..=6 in this order, and fastscan finds them lowest first, so the order
/// of assignment is the config's, not the scan's.
const SERIALS: [u32; 6] = [
    0x0000_0F00,
    0x8000_0001,
    0x0000_0007,
    0x1234_5678,
    0xFFFF_FFF0,
    0x42,
];

/// urcan's drive identity (0x1018:01..=03), which every emulated drive has.
const VENDOR: u32 = 0x0055_5243;
const PRODUCT: u32 = 0x0000_0402;
const REVISION: u32 = 0x0001_0000;

fn step_ms() -> String {
    std::env::var("URCAN_LSS_STEP_MS").unwrap_or_else(|_| "500".into())
}

/// The settle time of the LSS master, ms: `URCAN_LSS_SETTLE_MS`, default 100. The drives of
/// two emulator processes answer one question tens of milliseconds apart in the guest (seen
/// there with the default 10 ms: the second process's answer to one fastscan bit was taken
/// for the next bit's, and the scan lost its slave).
fn settle_ms() -> String {
    std::env::var("URCAN_LSS_SETTLE_MS").unwrap_or_else(|_| "100".into())
}

fn serials_arg(s: &[u32]) -> String {
    s.iter()
        .map(|x| format!("0x{x:X}"))
        .collect::<Vec<_>>()
        .join(",")
}

/// The vcan runs' config with `[[joints]] serial` set for each joint (`None`: left out).
fn config_with_serials(dir: &Path, serials: &[Option<u32>]) -> PathBuf {
    let p = config(dir, "");
    let text = std::fs::read_to_string(&p).unwrap();
    let mut out = String::new();
    let mut k = 0;
    for line in text.split_inclusive('\n') {
        out.push_str(line);
        if line.trim() == "[[joints]]" {
            if let Some(Some(s)) = serials.get(k) {
                out.push_str(&format!("serial = 0x{s:08X}\n"));
            }
            k += 1;
        }
    }
    assert_eq!(k, 6, "the base config has {k} [[joints]] tables");
    std::fs::write(&p, out).unwrap();
    p
}

/// `urcan emulate --unconfigured` (and `extra`) as process `name`, started and listening.
fn unconfigured(dir: &Path, name: &str, cfg: &Path, extra: &[&str]) -> Proc {
    let ifname = iface();
    let plant = vcan::plant();
    let mut args = vec![
        "emulate",
        "--iface",
        &ifname,
        "--config",
        cfg.to_str().unwrap(),
        "--plant",
        &plant,
        "--clock",
        "sync",
        "--unconfigured",
    ];
    args.extend_from_slice(extra);
    let mut p = Proc::spawn(dir, name, URCAN, &args);
    p.wait_for("start-up line", Duration::from_secs(30), |s| {
        s.contains("urcan emulate on")
    });
    p
}

/// `urcan commission` with the test's timing (and `extra`), as process `name`.
fn commission(dir: &Path, name: &str, cfg: &Path, extra: &[&str]) -> Proc {
    let ifname = iface();
    let step = step_ms();
    let settle = settle_ms();
    let mut args = vec![
        "commission",
        "--settle-ms",
        &settle,
        "--iface",
        &ifname,
        "--config",
        cfg.to_str().unwrap(),
        "--step-timeout-ms",
        &step,
        "--lss-timeout-ms",
        "2000",
        "--sdo-timeout-ms",
        "500",
    ];
    args.extend_from_slice(extra);
    Proc::spawn(dir, name, URCAN, &args)
}

/// One row of commission's table: (serial, joint, node, status), `None` for `-`.
#[derive(Debug, Clone, PartialEq)]
struct Row {
    serial: Option<u32>,
    joint: Option<usize>,
    node: Option<u8>,
    status: String,
}

fn hex_u32(s: &str) -> Option<u32> {
    u32::from_str_radix(s.strip_prefix("0x")?, 16).ok()
}

/// The rows of the table `urcan commission` printed (identity columns checked to be urcan's
/// drive where given).
fn table_rows(table: &str) -> Vec<Row> {
    table
        .lines()
        .skip_while(|l| !l.starts_with("vendor"))
        .skip(1)
        .take_while(|l| l.starts_with("0x") || l.starts_with('-'))
        .map(|l| {
            let c: Vec<&str> = l.split_whitespace().collect();
            if c[0] != "-" {
                assert_eq!(
                    [hex_u32(c[0]), hex_u32(c[1]), hex_u32(c[2])],
                    [Some(VENDOR), Some(PRODUCT), Some(REVISION)],
                    "{l}"
                );
            }
            Row {
                serial: hex_u32(c[3]),
                joint: c[4].parse().ok(),
                node: c[5].parse().ok(),
                status: c[6..].join(" "),
            }
        })
        .collect()
}

/// The LSS frames of a candump log (0x7E5 master → slave, 0x7E4 slave → master), every one
/// checked to have the eight data bytes CiA 305 gives every LSS frame.
fn lss_frames(log: &[Logged]) -> Vec<&Logged> {
    let v: Vec<&Logged> = log
        .iter()
        .filter(|f| f.id == 0x7E5 || f.id == 0x7E4)
        .collect();
    for f in &v {
        assert_eq!(
            f.data.len(),
            8,
            "LSS frame with {} bytes: {f:?}",
            f.data.len()
        );
    }
    v
}

fn u32_at(d: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([d[i], d[i + 1], d[i + 2], d[i + 3]])
}

/// What a log's fastscans found, replayed from the master's frames and the drives' known
/// addresses as CiA 305 §8.4.2 defines the service: a request 0x51 with IDNumber (bytes 1-4),
/// BitChecked (5), LSSSub (6), LSSNext (7). BitChecked 0x80 starts a scan, which every
/// non-configured slave answers; a bit question (BitChecked 31..=0, LSSNext = LSSSub) is
/// answered by every slave still in the scan whose part LSSSub has the bits above BitChecked and
/// BitChecked itself equal to IDNumber's; the confirmation (BitChecked 0, LSSNext the next part)
/// by the slaves whose part equals IDNumber, which alone stay in the scan; confirming part 3
/// puts that one slave in configuration. Each scan must find the lowest address of the
/// non-configured slaves, so every question's IDNumber must carry that address's bits above
/// BitChecked with the bit asked about 0; and the log must hold exactly as many 0x4F answers
/// (identify slave) as the questions call for. (Which answer follows which question is not
/// checked frame by frame: on the guest's two CPUs a drive's answer can reach candump's socket
/// before the question it answers does.)
/// Returns the addresses found, in order, and the frames the master sent after each (up to the
/// next fastscan) — what it did with the slave found.
fn replay_fastscans(lss: &[&Logged], drives: &[[u32; 4]]) -> Vec<([u32; 4], Vec<Vec<u8>>)> {
    let mut found: Vec<([u32; 4], Vec<Vec<u8>>)> = Vec::new();
    let mut unconfigured: Vec<[u32; 4]> = drives.to_vec();
    let mut in_scan: Vec<[u32; 4]> = Vec::new();
    let mut target: Option<[u32; 4]> = None;
    let mut answers = 0usize;
    let mut after_found = false;
    for f in lss.iter().filter(|f| f.id == 0x7E5) {
        let d = &f.data;
        if d[0] != 0x51 {
            if after_found {
                found.last_mut().unwrap().1.push(d.clone());
            }
            continue;
        }
        after_found = false;
        let (idn, bit, sub, next) = (u32_at(d, 1), d[5], usize::from(d[6]), usize::from(d[7]));
        if bit == 0x80 {
            assert_eq!((idn, sub, next), (0, 0, 0), "fastscan reset {}", hexs(d));
            in_scan = unconfigured.clone();
            answers += in_scan.len();
            target = in_scan.iter().min().copied();
            continue;
        }
        let t = target.unwrap_or_else(|| panic!("fastscan question outside a scan: {}", hexs(d)));
        assert!(bit <= 31 && sub <= 3 && next <= 3, "{}", hexs(d));
        let mask = u32::MAX << bit;
        if next == sub {
            // A bit question: the lowest address's bits above BitChecked, the bit asked 0.
            let above = u32::MAX.checked_shl(u32::from(bit) + 1).unwrap_or(0);
            assert_eq!(
                idn & above,
                t[sub] & above,
                "question {}: not the bits of the lowest address 0x{:08X}",
                hexs(d),
                t[sub]
            );
            assert_eq!(idn >> bit & 1, 0, "{}", hexs(d));
            answers += in_scan
                .iter()
                .filter(|a| a[sub] & mask == idn & mask)
                .count();
        } else {
            assert_eq!((bit, next), (0, (sub + 1) & 3), "confirmation {}", hexs(d));
            assert_eq!(idn, t[sub], "confirmation of part {sub}: {}", hexs(d));
            in_scan.retain(|a| a[sub] == idn);
            answers += in_scan.len();
            if sub == 3 {
                assert_eq!(in_scan, vec![t], "one slave confirms the whole address");
                found.push((t, Vec::new()));
                unconfigured.retain(|a| *a != t);
                target = None;
                after_found = true;
            }
        }
    }
    let logged = lss
        .iter()
        .filter(|f| f.id == 0x7E4 && f.data == [0x4F, 0, 0, 0, 0, 0, 0, 0])
        .count();
    assert_eq!(
        logged, answers,
        "identify-slave answers on the bus against the questions' count"
    );
    found
}

fn hexs(d: &[u8]) -> String {
    d.iter().map(|b| format!("{b:02X}")).collect()
}

/// Waits until `path` holds `n` `[[drive]]` entries (the emulator writes it at every store).
fn state_entries(path: &Path) -> Vec<(u32, u8, Option<u32>)> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let v: toml::Value = toml::from_str(&text).unwrap_or_else(|e| panic!("{text}: {e}"));
    v.get("drive")
        .and_then(|d| d.as_array())
        .map(|a| {
            a.iter()
                .map(|d| {
                    (
                        d["serial"].as_integer().unwrap() as u32,
                        d["node_id"].as_integer().unwrap() as u8,
                        d.get("bit_rate").map(|b| b.as_integer().unwrap() as u32),
                    )
                })
                .collect()
        })
        .unwrap_or_default()
}

fn bitrate(cfg: &Path) -> u32 {
    let v: toml::Value = toml::from_str(&std::fs::read_to_string(cfg).unwrap()).unwrap();
    v["bus"]
        .get("bitrate")
        .and_then(|b| b.as_integer())
        .unwrap_or(1_000_000) as u32
}

#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn six_new_drives_are_commissioned_then_run_then_boot_configured() {
    let dir = workdir("lss-six");
    let cfg = config_with_serials(&dir, &SERIALS.map(Some));
    let rate = bitrate(&cfg);
    let state = dir.join("drives.toml");
    let dump = candump(&dir);
    let ser = serials_arg(&SERIALS);
    let mut emu = unconfigured(
        &dir,
        "emulate",
        &cfg,
        &["--serials", &ser, "--state", state.to_str().unwrap()],
    );
    // New drives say nothing: no boot-up, no heartbeat.
    std::thread::sleep(Duration::from_secs(1));
    let before: Vec<Logged> = parse_candump(&dump.stdout())
        .into_iter()
        .filter(|f| f.id != 0x7F1)
        .collect();
    assert!(before.is_empty(), "unconfigured drives sent {before:?}");

    let t0 = Instant::now();
    let mut c = commission(&dir, "commission", &cfg, &[]);
    let st = c.wait(Duration::from_secs(900));
    let took = t0.elapsed();
    let table = c.stdout();
    println!(
        "urcan commission on {} ({:.1} s, step timeout {} ms):\n{table}",
        iface(),
        took.as_secs_f64(),
        step_ms()
    );
    assert!(
        st.success(),
        "commission exited with {st}\n{}\n{}",
        c.logs(),
        emu.logs()
    );
    let rows = table_rows(&table);
    assert_eq!(rows.len(), 6, "{table}");
    let mut found_order = Vec::new();
    for r in &rows {
        let s = r.serial.expect("a serial");
        let j = SERIALS.iter().position(|x| *x == s).unwrap() + 1;
        assert_eq!(r.joint, Some(j), "{r:?}");
        assert_eq!(r.node, Some(j as u8), "{r:?}");
        assert_eq!(r.status, "commissioned", "{r:?}");
        found_order.push(s);
    }
    let mut sorted = found_order.clone();
    sorted.sort_unstable();
    assert_eq!(
        found_order, sorted,
        "fastscan finds the lowest address first"
    );
    assert!(
        table.contains("verified: every joint answers at its node-ID with its identity"),
        "{table}"
    );

    // The bus as CiA 305 spells it.
    let text = dump.stdout();
    let drops: Vec<&str> = text.lines().filter(|l| l.contains("DROPCOUNT")).collect();
    assert!(drops.is_empty(), "candump lost frames: {drops:?}");
    let log = parse_candump(&text);
    let lss = lss_frames(&log);
    let drives: Vec<[u32; 4]> = SERIALS
        .iter()
        .map(|s| [VENDOR, PRODUCT, REVISION, *s])
        .collect();
    let scans = replay_fastscans(&lss, &drives);
    // Six scans found a drive each; the seventh's reset found nobody.
    assert_eq!(scans.len(), 6, "{scans:?}");
    for ((addr, after), s) in scans.iter().zip(&found_order) {
        assert_eq!(*addr, [VENDOR, PRODUCT, REVISION, *s], "found 0x{s:08X}");
        let j = SERIALS.iter().position(|x| x == s).unwrap() + 1;
        let index = urcan::canopen::lss::bit_timing_index(rate).unwrap();
        // configure node-ID 0x11, configure bit timing 0x13 (table 0, index), store 0x17,
        // switch state global 0x04 to waiting: the rest of the eight bytes 0.
        let want: Vec<Vec<u8>> = vec![
            vec![0x11, j as u8, 0, 0, 0, 0, 0, 0],
            vec![0x13, 0, index, 0, 0, 0, 0, 0],
            vec![0x17, 0, 0, 0, 0, 0, 0, 0],
            vec![0x04, 0, 0, 0, 0, 0, 0, 0],
        ];
        assert_eq!(
            after,
            &want,
            "after finding 0x{s:08X}: {:?}",
            after.iter().map(|d| hexs(d)).collect::<Vec<_>>()
        );
    }
    // Each configuration request answered by its slave with error code 0.
    for (cs, name) in [
        (0x11u8, "configure node-ID"),
        (0x13, "configure bit timing"),
        (0x17, "store"),
    ] {
        let ok = lss
            .iter()
            .filter(|f| f.id == 0x7E4 && f.data == [cs, 0, 0, 0, 0, 0, 0, 0])
            .count();
        assert_eq!(ok, 6, "{name} answers");
    }
    // Every slave answer is one CiA 305 defines for a slave.
    for f in lss.iter().filter(|f| f.id == 0x7E4) {
        assert!(
            matches!(
                f.data[0],
                0x11 | 0x13 | 0x17 | 0x44 | 0x4F | 0x50 | 0x5A..=0x5E
            ),
            "slave frame {}",
            hexs(&f.data)
        );
    }
    // NMT reset communication to all (0x000: 82 00) before and after, then six boot-ups.
    let resets: Vec<usize> = log
        .iter()
        .enumerate()
        .filter(|(_, f)| f.id == 0 && f.data == [0x82, 0])
        .map(|(i, _)| i)
        .collect();
    assert_eq!(resets.len(), 2, "NMT resets {resets:?}");
    let last_lss = log.iter().rposition(|f| f.id == 0x7E5).unwrap();
    assert!(resets[0] < log.iter().position(|f| f.id == 0x7E5).unwrap());
    assert!(resets[1] > last_lss);
    for n in 1..=6u16 {
        assert!(
            log[resets[1]..]
                .iter()
                .any(|f| f.id == 0x700 + n && f.data == [0]),
            "no boot-up of node {n} after the reset"
        );
    }
    let steps = lss
        .iter()
        .filter(|f| f.id == 0x7E5 && f.data[0] == 0x51)
        .count();
    assert!(
        table.contains(&format!("fastscan: {steps} steps")),
        "{steps} fastscan frames on the bus\n{table}"
    );

    // What the drives stored.
    let mut stored = state_entries(&state);
    stored.sort_unstable();
    let mut want: Vec<(u32, u8, Option<u32>)> = SERIALS
        .iter()
        .enumerate()
        .map(|(j, s)| (*s, j as u8 + 1, Some(rate)))
        .collect();
    want.sort_unstable();
    assert_eq!(stored, want, "the state file");

    // urcan run against the commissioned drives, bus-paced.
    let mut run = bridge(
        &dir,
        &cfg,
        &[
            "--controller",
            "pd",
            "--duration",
            "2",
            "--pace",
            "bus",
            "--no-socket",
        ],
    );
    let st = run.wait(Duration::from_secs(300));
    let r = report(&run);
    let logs = format!("{}\n{}", run.logs(), emu.logs());
    assert!(st.success(), "urcan run exited with {st}: {r}\n{logs}");
    assert_eq!(r["phase"], "stopped", "{r}\n{logs}");
    assert!(r["fault"].is_null(), "{r}\n{logs}");
    for n in 1..=6 {
        assert!(
            run.stderr()
                .contains(&format!("node {n}: configured and verified")),
            "node {n}\n{logs}"
        );
    }
    vcan::stop_emulator(&mut emu);
    drop(dump);

    // Powered on again with what they stored: the drives boot at their node-IDs by themselves.
    let dump = candump(&dir);
    let mut again = unconfigured(
        &dir,
        "emulate-again",
        &cfg,
        &["--serials", &ser, "--state", state.to_str().unwrap()],
    );
    again.wait_for("six boot-ups", Duration::from_secs(30), |s| {
        s.contains("node   6: NMT BootUp")
    });
    std::thread::sleep(Duration::from_millis(500));
    let log = parse_candump(&dump.stdout());
    for n in 1..=6u16 {
        assert!(
            log.iter().any(|f| f.id == 0x700 + n && f.data == [0]),
            "node {n} did not boot from its stored node-ID"
        );
    }
    // ... and a second commissioning finds everything done, storing nothing.
    let mut c = commission(&dir, "commission-again", &cfg, &[]);
    let st = c.wait(Duration::from_secs(300));
    let table = c.stdout();
    println!("again:\n{table}");
    assert!(st.success(), "{st}\n{}", c.logs());
    let rows = table_rows(&table);
    assert_eq!(rows.len(), 6, "{table}");
    assert!(
        rows.iter().all(|r| r.status == "already commissioned"),
        "{table}"
    );
    let log = parse_candump(&dump.stdout());
    assert!(
        !log.iter().any(|f| f.id == 0x7E5 && f.data[0] == 0x17),
        "a store was sent to drives already commissioned"
    );
    vcan::stop_emulator(&mut again);
}

#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn a_seventh_drive_is_left_unassigned_and_unconfigured() {
    // A config without serials, --assign-in-order: the six lowest addresses get joints 1-6 in
    // the order found; the seventh drive (another process: another power supply) has none.
    let dir = workdir("lss-seven");
    let cfg = config_with_serials(&dir, &[None; 6]);
    let six = [0x10, 0x11, 0x12, 0x13, 0x14, 0x15];
    let extra = 0x0100_0000u32;
    let (s6, s7) = (dir.join("six.toml"), dir.join("seventh.toml"));
    let mut a = unconfigured(
        &dir,
        "emulate-six",
        &cfg,
        &[
            "--serials",
            &serials_arg(&six),
            "--state",
            s6.to_str().unwrap(),
        ],
    );
    let mut seventh_serials = six;
    seventh_serials[0] = extra;
    let mut b = unconfigured(
        &dir,
        "emulate-seventh",
        &cfg,
        &[
            "--nodes",
            "1",
            "--serials",
            &serials_arg(&seventh_serials),
            "--state",
            s7.to_str().unwrap(),
        ],
    );
    let mut c = commission(&dir, "commission", &cfg, &["--assign-in-order"]);
    let st = c.wait(Duration::from_secs(900));
    let table = c.stdout();
    println!("seven drives, six joints:\n{table}\n{}", c.stderr());
    assert!(
        !st.success(),
        "a drive was left over, yet exit 0\n{}",
        c.logs()
    );
    let rows = table_rows(&table);
    assert_eq!(rows.len(), 7, "{table}");
    for (k, r) in rows.iter().take(6).enumerate() {
        assert_eq!(
            (r.serial, r.joint, r.status.as_str()),
            (Some(six[k]), Some(k + 1), "commissioned"),
            "{table}"
        );
    }
    let last = &rows[6];
    assert_eq!(
        (last.serial, last.joint, last.node),
        (Some(extra), None, None)
    );
    assert!(last.status.contains("more drives than joints"), "{table}");
    assert!(
        c.stderr().contains("commissioning incomplete")
            && c.stderr().contains(&format!("drive serial 0x{extra:08X}")),
        "{}",
        c.logs()
    );
    assert!(table.contains("verified: every joint answers"), "{table}");
    // The seventh stored nothing and is non-configured still: a dry run finds it again, and
    // finds the six at their node-IDs.
    assert!(
        state_entries(&s7).is_empty(),
        "the seventh drive stored something"
    );
    assert_eq!(state_entries(&s6).len(), 6);
    let mut dry = commission(&dir, "dry-run", &cfg, &["--assign-in-order", "--dry-run"]);
    let st = dry.wait(Duration::from_secs(600));
    let table = dry.stdout();
    println!("dry run after it:\n{table}");
    assert!(!st.success());
    let rows = table_rows(&table);
    assert_eq!(
        rows.iter()
            .filter(|r| r.status == "already commissioned")
            .count(),
        6,
        "{table}"
    );
    assert!(
        rows.iter()
            .any(|r| r.serial == Some(extra) && r.status.contains("more drives than joints")),
        "{table}"
    );
    vcan::stop_emulator(&mut a);
    vcan::stop_emulator(&mut b);
}

#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn two_drives_with_one_identity_are_named_and_left_alone() {
    // Joint 3's serial twice on the bus, the twin in a process of its own.
    let dir = workdir("lss-twins");
    let cfg = config_with_serials(&dir, &SERIALS.map(Some));
    let (sa, sb) = (dir.join("a.toml"), dir.join("b.toml"));
    let mut a = unconfigured(
        &dir,
        "emulate-six",
        &cfg,
        &[
            "--serials",
            &serials_arg(&SERIALS),
            "--state",
            sa.to_str().unwrap(),
        ],
    );
    let mut twin = SERIALS;
    twin[0] = SERIALS[2];
    let mut b = unconfigured(
        &dir,
        "emulate-twin",
        &cfg,
        &[
            "--nodes",
            "1",
            "--serials",
            &serials_arg(&twin),
            "--state",
            sb.to_str().unwrap(),
        ],
    );
    let mut c = commission(&dir, "commission", &cfg, &[]);
    let st = c.wait(Duration::from_secs(900));
    let table = c.stdout();
    println!(
        "two drives with serial 0x{:08X}:\n{table}\n{}",
        SERIALS[2],
        c.stderr()
    );
    assert!(!st.success(), "{}", c.logs());
    assert!(table.contains("cannot be told apart"), "{table}");
    // Neither twin was given joint 3's node-ID.
    let twins_stored: Vec<_> = state_entries(&sa)
        .into_iter()
        .chain(state_entries(&sb))
        .filter(|e| e.0 == SERIALS[2])
        .collect();
    assert!(twins_stored.is_empty(), "a twin stored {twins_stored:?}");
    vcan::stop_emulator(&mut a);
    vcan::stop_emulator(&mut b);
}

#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn an_interrupted_commissioning_is_finished_by_the_next_run() {
    let dir = workdir("lss-interrupted");
    let cfg = config_with_serials(&dir, &SERIALS.map(Some));
    let state = dir.join("drives.toml");
    let dump = candump(&dir);
    let mut emu = unconfigured(
        &dir,
        "emulate",
        &cfg,
        &[
            "--serials",
            &serials_arg(&SERIALS),
            "--state",
            state.to_str().unwrap(),
        ],
    );
    let mut c = commission(&dir, "commission", &cfg, &[]);
    // Ctrl-C as soon as the first drive has confirmed its store (7E4: 17 00 ...).
    let deadline = Instant::now() + Duration::from_secs(600);
    loop {
        let stored = parse_candump(&dump.stdout())
            .iter()
            .any(|f| f.id == 0x7E4 && f.data.first() == Some(&0x17));
        if stored {
            break;
        }
        assert!(c.running(), "commission ended before a store\n{}", c.logs());
        assert!(
            Instant::now() < deadline,
            "no store within 600 s\n{}",
            c.logs()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    c.signal(libc::SIGINT);
    let st = c.wait(Duration::from_secs(60));
    let table = c.stdout();
    println!("interrupted:\n{table}\n{}", c.stderr());
    assert!(!st.success(), "an interrupted run exited 0\n{}", c.logs());
    assert!(table.contains("problem: interrupted"), "{table}");
    // The drive that confirmed its store is in the table: commissioned, or — when the signal
    // came before the master's settle time after the confirmation was over — as the drive
    // the run was configuring, which may hold its node-ID.
    let first: Vec<Row> = table_rows(&table)
        .into_iter()
        .filter(|r| {
            r.status == "commissioned"
                || r.status
                    .starts_with("FAILED: interrupted while it was being given node-ID")
        })
        .collect();
    assert!(
        !first.is_empty(),
        "the interrupted run's table does not show the drive it stored\n{table}"
    );
    let mut c = commission(&dir, "commission-again", &cfg, &[]);
    let st = c.wait(Duration::from_secs(900));
    let table = c.stdout();
    println!("run again:\n{table}");
    assert!(st.success(), "{st}\n{}\n{}", c.logs(), emu.logs());
    let again = table_rows(&table);
    assert_eq!(again.len(), 6, "{table}");
    for r in &first {
        let row = again.iter().find(|x| x.serial == r.serial).unwrap();
        assert_eq!(row.status, "already commissioned", "{table}");
    }
    assert!(table.contains("verified: every joint answers"), "{table}");
    assert_eq!(
        state_entries(&state).len(),
        6,
        "{}",
        std::fs::read_to_string(&state).unwrap()
    );
    vcan::stop_emulator(&mut emu);
}
