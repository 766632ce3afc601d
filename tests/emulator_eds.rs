//! config/drive.eds is the emulator's object dictionary: generated from it, committed, and
//! loadable by python-canopen with the same entries.
//!
//! Regenerate with `URCAN_WRITE_EDS=1 cargo test --test emulator_eds`.

use std::path::Path;
use urcan::canopen::NodeId;
use urcan::config::Config;
use urcan::emulator::eds::{compare, drive_eds};
use urcan::emulator::objects::drive_od;

fn path() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config/drive.eds")
}

#[test]
fn committed_eds_is_the_generated_one() {
    let cfg = Config::preset("ur5").unwrap();
    let text = drive_eds(&cfg);
    if std::env::var_os("URCAN_WRITE_EDS").is_some() {
        std::fs::write(path(), &text).unwrap();
    }
    let committed = std::fs::read_to_string(path()).unwrap_or_default();
    assert!(
        committed == text,
        "config/drive.eds differs from the emulator's OD: run URCAN_WRITE_EDS=1 cargo test --test emulator_eds"
    );
    for n in [1u8, 4, 6] {
        let od = drive_od(&cfg.joints[0], NodeId::new(n).unwrap(), &cfg.bus);
        let d = compare(&committed, &od, n).unwrap();
        assert!(d.is_empty(), "node {n}: {d:#?}");
    }
}

/// python-canopen's own EDS reader gets the same entries and defaults (skipped when
/// python3 with canopen is not installed).
#[test]
fn python_canopen_reads_the_same_dictionary() {
    let script = r#"
import sys, json, canopen
od = canopen.objectdictionary.import_od(sys.argv[1], 4)
out = []
for obj in od.values():
    subs = [obj] if isinstance(obj, canopen.objectdictionary.ODVariable) else list(obj.values())
    for v in subs:
        d = v.default
        if isinstance(d, float):
            d = repr(d)
        out.append([v.index, v.subindex, v.data_type, v.access_type, d, bool(v.pdo_mappable)])
print(json.dumps(out))
"#;
    let Ok(o) = std::process::Command::new("python3")
        .args(["-c", script, path().to_str().unwrap()])
        .output()
    else {
        eprintln!("python3 not found: skipped");
        return;
    };
    if !o.status.success() {
        let err = String::from_utf8_lossy(&o.stderr);
        if err.contains("No module named 'canopen'") {
            eprintln!("python-canopen not installed: skipped");
            return;
        }
        panic!("python-canopen failed: {err}");
    }
    let rows: Vec<serde_json::Value> = serde_json::from_slice(&o.stdout).unwrap();
    let cfg = Config::preset("ur5").unwrap();
    let od = drive_od(&cfg.joints[0], NodeId::new(4).unwrap(), &cfg.bus);
    let mut n = 0;
    for r in &rows {
        let idx = r[0].as_u64().unwrap() as u16;
        let sub = r[1].as_u64().unwrap() as u8;
        let e = od
            .entry(idx, sub)
            .unwrap_or_else(|_| panic!("0x{idx:04X}:{sub} not in the OD"));
        assert_eq!(
            r[2].as_u64().unwrap() as u16,
            e.data_type().code(),
            "0x{idx:04X}:{sub} type"
        );
        assert_eq!(
            r[5].as_bool().unwrap(),
            e.pdo_mappable,
            "0x{idx:04X}:{sub} mapping"
        );
        let want = match e.default.clone() {
            urcan::canopen::od::Value::Real32(x) => serde_json::json!(format!("{}", x as f64)),
            urcan::canopen::od::Value::VisibleString(s) => serde_json::json!(s),
            v => serde_json::json!(v.as_i64().unwrap()),
        };
        let got = match &r[4] {
            serde_json::Value::String(s)
                if s.parse::<f64>().is_ok()
                    && want.is_string()
                    && want.as_str().unwrap().parse::<f64>().is_ok() =>
            {
                let (a, b): (f64, f64) =
                    (s.parse().unwrap(), want.as_str().unwrap().parse().unwrap());
                assert!(
                    (a - b).abs() <= 1e-6 * b.abs().max(1.0),
                    "0x{idx:04X}:{sub} {a} vs {b}"
                );
                n += 1;
                continue;
            }
            v => v.clone(),
        };
        assert_eq!(got, want, "0x{idx:04X}:{sub} default");
        n += 1;
    }
    let total: usize = od
        .indices()
        .map(|i| od.object(i).unwrap().sub_indices().count())
        .sum();
    assert_eq!(
        n, total,
        "python-canopen saw {n} entries, the OD has {total}"
    );
}

/// The project's Python venv (scripts/deps.sh creates it; `URCAN_VENV` moves it, as in
/// scripts/lib.sh).
fn venv() -> std::path::PathBuf {
    std::env::var_os("URCAN_VENV").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join(".cache/venv"),
        std::path::PathBuf::from,
    )
}

/// A third-party EDS checker accepts the committed file: `eds-validate` of eds-utils (pinned in
/// scripts/python-requirements.txt) exits 0 and prints no error. It checks the [FileInfo] and
/// [DeviceInfo] keys CiA 306 asks for, every object's entries, the object lists against the
/// objects, and PDO mappings against the mapped objects' sizes. Needs no CAN interface; fails,
/// saying how to install it, when the venv is missing.
#[test]
fn eds_utils_validator_accepts_the_committed_eds() {
    let exe = venv().join("bin/eds-validate");
    assert!(
        exe.exists(),
        "{} not found: run scripts/deps.sh (it installs eds-utils from \
         scripts/python-requirements.txt into the venv), or set URCAN_VENV to a venv that has it",
        exe.display()
    );
    let o = std::process::Command::new(&exe)
        .arg(path())
        .output()
        .unwrap_or_else(|e| panic!("running {}: {e}", exe.display()));
    let stderr = String::from_utf8_lossy(&o.stderr);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && stderr.trim().is_empty(),
        "eds-validate rejects config/drive.eds ({}):\n{stderr}{stdout}",
        o.status
    );
}

/// The validator is a real check: the same file without a key it requires, or with a
/// comment-only block (which its parser cannot read), fails it. Guards against a validator that
/// accepts anything (or an install that runs something else under its name).
#[test]
fn eds_utils_validator_rejects_a_broken_eds() {
    let exe = venv().join("bin/eds-validate");
    assert!(
        exe.exists(),
        "{} not found: run scripts/deps.sh",
        exe.display()
    );
    let good = std::fs::read_to_string(path()).unwrap();
    let dir = std::env::temp_dir().join(format!("urcan-eds-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (what, bad) in [
        ("no OrderCode", good.replace("OrderCode=URCAN-JD-402\n", "")),
        (
            "a comment-only block",
            good.replacen("\n[FileInfo]", "\n\n[FileInfo]", 1),
        ),
    ] {
        assert_ne!(bad, good, "{what}: the edit did not apply");
        let f = dir.join("drive.eds");
        std::fs::write(&f, bad).unwrap();
        let o = std::process::Command::new(&exe).arg(&f).output().unwrap();
        assert!(
            !o.status.success(),
            "eds-validate accepted an EDS with {what}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
