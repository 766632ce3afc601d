//! Drives described by third-party EDS files on a real SocketCAN vcan interface:
//! `urcan emulate --eds FILE` (the six drives exactly as that EDS describes them) with
//! `urcan run --controller pd-drive` whose config's `[drive] eds` names the same file: the
//! master boots, configures, enables in CSP, runs and stops them cleanly; `sp`, which needs a
//! joint-torque sensor and urcan's torque-loop record, is refused before the bus is opened.
//!
//! Ignored by a plain `cargo test`; scripts/vcan-tests.sh runs it (see tests/common/vcan.rs).
#![cfg(target_os = "linux")]

#[path = "common/vcan.rs"]
mod vcan;

use std::path::{Path, PathBuf};
use std::time::Duration;

use vcan::{bridge, config, emulator, report, stop_emulator, workdir, Proc, URCAN};

/// The third-party CiA 402 drive descriptions among the fixtures (controlword, statusword,
/// position actual value, target position; not urcan's vendor id).
fn third_party_drives() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/eds");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.extension()
                .is_some_and(|x| x.eq_ignore_ascii_case("eds") || x.eq_ignore_ascii_case("dcf"))
        })
        .filter(|p| {
            // A fixture kept for the reader's error messages is not a drive to run.
            let Ok(e) = urcan::canopen::eds::load(p) else {
                return false;
            };
            [0x6040, 0x6041, 0x6064, 0x607A]
                .iter()
                .all(|&i| e.has(i, 0))
                && e.device_info.vendor_number != Some(urcan::emulator::objects::VENDOR_ID)
        })
        .collect();
    v.sort();
    assert!(
        !v.is_empty(),
        "no third-party CiA 402 drive under {}",
        dir.display()
    );
    v
}

/// The vcan runs' config with every joint's drive described by `eds` (`[drive] eds`).
fn config_with_eds(dir: &Path, eds: &Path) -> PathBuf {
    let p = config(dir, "");
    let text = std::fs::read_to_string(&p).unwrap();
    let line = format!("eds = {:?}", eds.to_str().unwrap());
    let text = match text.find("\n[drive]\n") {
        Some(i) => {
            let at = i + "\n[drive]\n".len();
            // A preset's own `eds = …` line in [drive], if any, is replaced.
            let rest: String = text[at..]
                .lines()
                .take_while(|l| !l.starts_with('['))
                .filter(|l| l.split('=').next().map(str::trim) != Some("eds"))
                .map(|l| format!("{l}\n"))
                .collect();
            let tail_at = at + text[at..].find("\n[").map_or(text.len() - at, |k| k + 1);
            format!("{}{line}\n{rest}{}", &text[..at], &text[tail_at..])
        }
        None => format!("{text}\n[drive]\n{line}\n"),
    };
    std::fs::write(&p, text).unwrap();
    p
}

/// The drive's 0x6502 default lists CSP (bit 7), or it has no 0x6502 (then urcan does not
/// refuse on modes): the drives `pd-drive` can run. The others are refused at load
/// (tests/drive_profile.rs, and `sp` here).
fn does_csp(eds: &Path) -> bool {
    let e = urcan::canopen::eds::load(eds).unwrap();
    match e.var(0x6502, 0).and_then(|v| v.default_value(1).ok()) {
        Some(v) => v.as_u64().is_some_and(|m| m & (1 << 7) != 0),
        None => true,
    }
}

#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn pd_drive_runs_the_emulated_third_party_drives() {
    for eds in third_party_drives() {
        let name = eds.file_stem().unwrap().to_string_lossy().to_string();
        if !does_csp(&eds) {
            println!("{name}: no CSP in its 0x6502, not run (refused at load)");
            continue;
        }
        let dir = workdir(&format!("eds-{name}"));
        let cfg = config_with_eds(&dir, &eds);
        let mut emu = emulator(
            &dir,
            &cfg,
            &["--eds", eds.to_str().unwrap(), "--clock", "sync"],
        );
        // The emulator says what it runs in place of what the EDS lacks.
        emu.wait_for("notes", Duration::from_secs(30), |s| {
            s.contains("note: node 1:") && s.contains("default gains")
        });
        let mut run = bridge(
            &dir,
            &cfg,
            &[
                "--controller",
                "pd-drive",
                "--duration",
                "5",
                "--pace",
                "bus",
                "--no-socket",
            ],
        );
        let st = run.wait(Duration::from_secs(300));
        let r = report(&run);
        let logs = format!("{}\n{}", run.logs(), emu.logs());
        assert!(
            st.success(),
            "{name}: urcan run exited with {st}: {r}\n{logs}"
        );
        assert_eq!(r["phase"], "stopped", "{name}: {r}\n{logs}");
        assert!(r["fault"].is_null(), "{name}: {r}\n{logs}");
        let err = run.stderr();
        for n in 1..=6 {
            assert!(
                err.contains(&format!("node {n}: configured and verified")),
                "{name}: node {n}\n{logs}"
            );
        }
        assert!(err.contains("controller running"), "{name}\n{logs}");
        assert!(
            !emu.stdout().contains("protocol error"),
            "{name}: the emulated drives saw protocol errors\n{logs}"
        );
        stop_emulator(&mut emu);
        println!("{name}: pd-drive ran against urcan emulate --eds: {r}");
    }
}

/// `sp` needs a joint-torque sensor and urcan's torque-loop record 0x2010: a run against these
/// drives is refused at load, naming the controller and the file, and nothing is sent.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn sp_is_refused_against_the_third_party_drives() {
    for eds in third_party_drives() {
        let name = eds.file_name().unwrap().to_string_lossy().to_string();
        let dir = workdir(&format!("eds-sp-{name}"));
        let cfg = config_with_eds(&dir, &eds);
        let dump = vcan::candump(&dir);
        let mut run = Proc::spawn(
            &dir,
            "run-sp",
            URCAN,
            &[
                "run",
                "--iface",
                &vcan::iface(),
                "--config",
                cfg.to_str().unwrap(),
                "--controller",
                "sp",
                "--duration",
                "1",
                "--no-socket",
            ],
        );
        let st = run.wait(Duration::from_secs(60));
        let err = run.stderr();
        assert!(!st.success(), "{name}: sp was not refused\n{}", run.logs());
        assert!(
            err.contains("sp") && err.contains(&name),
            "{name}: the refusal names neither the controller nor the file\n{}",
            run.logs()
        );
        std::thread::sleep(Duration::from_millis(300));
        let frames: Vec<_> = vcan::parse_candump(&dump.stdout())
            .into_iter()
            .filter(|f| f.id != 0x7F1)
            .collect();
        assert!(frames.is_empty(), "{name}: refused, yet sent {frames:?}");
        println!("{name}: sp refused: {}", err.lines().last().unwrap_or(""));
    }
}

/// `urcan scan` over node ids 1-127 against `urcan emulate --eds FILE` for every third-party
/// drive (and urcan's own drive): the six emulated nodes answer with that EDS's device type
/// and identity, the config's joints are all found and match, nothing else answers. candump
/// sees the scan as CiA 301 frames: one expedited upload request of 0x1000 to every node id,
/// answered by nodes 1-6 only, and no NMT, SYNC or SDO download from the scanner.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn scan_finds_the_emulated_drives_of_each_eds() {
    let own = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/drive.eds");
    for eds in std::iter::once(own).chain(third_party_drives()) {
        let name = eds.file_name().unwrap().to_string_lossy().to_string();
        let dir = workdir(&format!("scan-{name}"));
        let cfg = config_with_eds(&dir, &eds);
        let file = urcan::canopen::eds::load(&eds).unwrap();
        let mut emu = emulator(&dir, &cfg, &["--eds", eds.to_str().unwrap()]);
        let dump = vcan::candump(&dir);
        let mut scan = Proc::spawn(
            &dir,
            "scan",
            URCAN,
            &[
                "scan",
                "--iface",
                &vcan::iface(),
                "--config",
                cfg.to_str().unwrap(),
                "--json",
            ],
        );
        let st = scan.wait(Duration::from_secs(120));
        std::thread::sleep(Duration::from_millis(300));
        stop_emulator(&mut emu);
        let logs = format!("{}\n{}", scan.logs(), emu.logs());
        assert!(st.success(), "{name}: urcan scan exited with {st}\n{logs}");
        let out = scan.stdout();
        let line = out
            .lines()
            .find(|l| l.starts_with('{'))
            .unwrap_or_else(|| panic!("{name}: no JSON\n{logs}"));
        let j: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(j["scanned"], 127, "{name}: {j}");
        let nodes = j["nodes"].as_array().unwrap();
        let ids: Vec<u64> = nodes.iter().map(|n| n["node"].as_u64().unwrap()).collect();
        assert_eq!(ids, vec![1, 2, 3, 4, 5, 6], "{name}: {j}");
        for n in nodes {
            let id = n["node"].as_u64().unwrap() as u8;
            let want = |i: u16, s: u8| {
                file.var(i, s)
                    .and_then(|v| v.default_value(id).ok())
                    .and_then(|v| v.as_u64())
            };
            assert_eq!(
                n["device_type"].as_u64(),
                Some(want(0x1000, 0).unwrap_or(0)),
                "{name}: node {id}: {n}"
            );
            if let Some(v) = want(0x1018, 1) {
                assert_eq!(n["vendor_id"].as_u64(), Some(v), "{name}: node {id}: {n}");
            }
        }
        let check = &j["check"];
        assert_eq!(check["unexpected"], serde_json::json!([]), "{name}: {j}");
        for jc in check["joints"].as_array().unwrap() {
            assert_eq!(jc["found"], true, "{name}: {jc}");
            assert_eq!(jc["mismatches"], serde_json::json!([]), "{name}: {jc}");
        }
        // The bus as candump saw it.
        let frames: Vec<_> = vcan::parse_candump(&dump.stdout())
            .into_iter()
            .filter(|f| f.id != 0x7F1)
            .collect();
        let asked: std::collections::BTreeSet<u16> = frames
            .iter()
            .filter(|f| (0x601..=0x67F).contains(&f.id) && f.data[..4] == [0x40, 0x00, 0x10, 0x00])
            .map(|f| f.id - 0x600)
            .collect();
        assert_eq!(
            asked,
            (1..=127).collect(),
            "{name}: 0x1000 asked of every node id"
        );
        let answered: std::collections::BTreeSet<u16> = frames
            .iter()
            .filter(|f| (0x581..=0x5FF).contains(&f.id))
            .map(|f| f.id - 0x580)
            .collect();
        assert_eq!(answered, (1..=6).collect(), "{name}: SDO answers");
        for f in &frames {
            let from_scanner = (0x601..=0x67F).contains(&f.id) || f.id == 0x000 || f.id == 0x080;
            if from_scanner && (0x601..=0x67F).contains(&f.id) {
                assert!(
                    f.data[0] & 0xE0 == 0x40 || f.data[0] & 0xE0 == 0x60 || f.data[0] == 0x80,
                    "{name}: the scanner sent {f:?}, not an upload"
                );
            } else {
                assert!(!from_scanner, "{name}: the scanner sent {f:?}");
            }
        }
        println!(
            "{name}: urcan scan found nodes {ids:?}; candump: {} requests for 0x1000, answers from {answered:?}",
            asked.len()
        );
    }
}
