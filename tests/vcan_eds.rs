//! Drives described by third-party EDS files on a real SocketCAN vcan interface:
//! `urcan emulate --eds FILE` (the six drives exactly as that EDS describes them) with
//! `urcan run --controller pd-drive` whose config's `[drive] eds` names the same file: the
//! master boots, configures, enables in CSP, runs and stops them cleanly; `sp`, which needs a
//! joint-torque sensor and urcan's torque-loop record, is refused before the bus is opened.
//!
//! `urcan scan --config` on the wire: against `urcan emulate` (urcan's six drives) every joint
//! is found with its identity; against python-canopen LocalNodes built from a third-party EDS
//! for joints 1-5 (tests/python/localnode_eds.py --serve) the identities match that EDS and
//! joint 6 is named missing.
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
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("eds")))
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

/// The 0x1018 sub-object's DefaultValue (what a drive built from the EDS reports; node 1 for
/// `$NODEID`), where the EDS gives one.
fn identity_default(e: &urcan::canopen::eds::Eds, sub: u8) -> Option<u64> {
    e.var(0x1018, sub)
        .filter(|v| v.default.is_some())
        .and_then(|v| v.default_value(1).ok())
        .and_then(|v| v.as_u64())
}

/// The `[drive]` identity keys an EDS needs whose \[DeviceInfo\] contradicts its own 0x1018
/// DefaultValue (urcan refuses it until the config names the identity): the value the
/// emulated drive reports, the DefaultValue, as a user names what `urcan scan` read.
fn identity_keys(eds: &Path) -> String {
    let e = urcan::canopen::eds::load(eds).unwrap();
    let d = &e.device_info;
    let mut keys = String::new();
    for (sub, key, named) in [
        (1, "vendor_id", d.vendor_number),
        (2, "product_code", d.product_number),
        (3, "revision", d.revision_number),
    ] {
        let default = identity_default(&e, sub);
        if let (Some(n), Some(v)) = (named, default) {
            if u64::from(n) != v {
                keys.push_str(&format!("\n{key} = {v}"));
            }
        }
    }
    keys
}

/// The vcan runs' config with every joint's drive described by `eds` (`[drive] eds`, and the
/// identity where the EDS contradicts itself).
fn config_with_eds(dir: &Path, eds: &Path) -> PathBuf {
    let p = config(dir, "");
    let text = std::fs::read_to_string(&p).unwrap();
    let line = format!("eds = {:?}{}", eds.to_str().unwrap(), identity_keys(eds));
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

#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn pd_drive_runs_the_emulated_third_party_drives() {
    for eds in third_party_drives() {
        let name = eds.file_stem().unwrap().to_string_lossy().to_string();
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

/// `urcan scan` (and `args`) on the interface; returns (exit success, stdout, stderr).
fn scan(dir: &Path, name: &str, args: &[&str]) -> (bool, String, String) {
    let ifname = vcan::iface();
    let mut a = vec!["scan", "--iface", ifname.as_str(), "--timeout-ms", "500"];
    a.extend_from_slice(args);
    let mut p = Proc::spawn(dir, name, URCAN, &a);
    let st = p.wait(Duration::from_secs(120));
    (st.success(), p.stdout(), p.stderr())
}

#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn scan_finds_the_emulated_drives_and_names_their_joints() {
    let dir = workdir("scan-emulate");
    let cfg = config(&dir, "");
    let mut emu = emulator(&dir, &cfg, &[]);
    emu.wait_for("six boot-ups", Duration::from_secs(30), |s| {
        s.contains("node   6: NMT BootUp")
    });
    let (ok, out, err) = scan(&dir, "scan", &["--config", cfg.to_str().unwrap()]);
    println!(
        "urcan scan --config against urcan emulate on {}:\n{out}",
        vcan::iface()
    );
    assert!(ok, "scan failed: {err}\n{out}");
    assert!(out.starts_with("6 of 127 node ids answered\n"), "{out}");
    for n in 1..=6 {
        let block = format!(
            "node {n} = joint {n}\n  device type  0x00020192 profile 402 CiA 402 (drive)\n  \
             vendor id    0x00555243\n  product code 0x00000402\n  revision     0x00010000\n  \
             serial       0x{n:08X}\n  name         \"urcan joint drive\"\n"
        );
        assert!(out.contains(&block), "node {n}:\n{out}");
        assert!(out.contains(&format!("joint {n} node {n}: ok\n")), "{out}");
    }
    // The JSON form says the same.
    let (ok, json, _) = scan(
        &dir,
        "scan-json",
        &["--config", cfg.to_str().unwrap(), "--json"],
    );
    assert!(ok);
    let v: serde_json::Value = serde_json::from_str(json.trim()).unwrap();
    let nodes = v["nodes"].as_array().unwrap();
    assert_eq!(nodes.len(), 6, "{v}");
    for (k, n) in nodes.iter().enumerate() {
        assert_eq!(n["node"], k + 1, "{n}");
        assert_eq!(n["vendor_id"], 0x0055_5243, "{n}");
        assert_eq!(n["serial"], k + 1, "{n}");
    }
    stop_emulator(&mut emu);
}

#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn scan_checks_localnodes_against_their_eds_and_names_the_missing_joint() {
    let eds = third_party_drives().remove(0);
    let name = eds.file_name().unwrap().to_string_lossy().to_string();
    let dir = workdir("scan-localnodes");
    let cfg = config_with_eds(&dir, &eds);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/localnode_eds.py");
    let mut nodes = Proc::spawn(
        &dir,
        "localnodes",
        "python3",
        &[
            script.to_str().unwrap(),
            "--serve",
            eds.to_str().unwrap(),
            "1,2,3,4,5",
        ],
    );
    nodes.wait_for("LocalNodes serving", Duration::from_secs(60), |s| {
        s.contains("serving LocalNode(s)")
    });
    // What a LocalNode reports is its 0x1018:01 DefaultValue, which is not always
    // [DeviceInfo]'s VendorNumber (MAB's MD drive names vendor 1 there and defaults to 0).
    let e = urcan::canopen::eds::load(&eds).unwrap();
    let vendor = identity_default(&e, 1)
        .or(e.device_info.vendor_number.map(u64::from))
        .unwrap_or(0);
    let (ok, out, err) = scan(&dir, "scan", &["--config", cfg.to_str().unwrap()]);
    println!("urcan scan --config ({name}) against five LocalNodes:\n{out}{err}");
    assert!(!ok, "joint 6 is missing, yet the scan exited 0\n{out}");
    assert!(out.starts_with("5 of 127 node ids answered\n"), "{out}");
    for n in 1..=5 {
        assert!(out.contains(&format!("node {n} = joint {n}\n")), "{out}");
        assert!(out.contains(&format!("joint {n} node {n}: ok\n")), "{out}");
    }
    assert!(
        out.contains(&format!("  vendor id    0x{vendor:08X}\n")),
        "the EDS's vendor 0x{vendor:08X}\n{out}"
    );
    assert!(out.contains("joint 6 node 6: MISSING\n"), "{out}");
    assert!(
        err.contains("the bus is not the configured arm") && err.contains("joint 6"),
        "{err}"
    );
    // Against a config expecting urcan's own drive, the same nodes are the wrong ones.
    let ours = config(&dir, "");
    let (ok, out, _) = scan(
        &dir,
        "scan-ours",
        &["--config", ours.to_str().unwrap(), "--nodes", "1-6"],
    );
    println!("the same LocalNodes against urcan's drive identity:\n{out}");
    assert!(!ok);
    assert!(out.contains("joint 1 node 1: MISMATCH"), "{out}");
    nodes.signal(libc::SIGINT);
    nodes.wait(Duration::from_secs(30));
}
