//! `urcan dcf`: the DCFs it writes load in python-canopen with urcan's values and node id, and
//! eds-utils' `eds-validate` finds nothing wrong in them but the one thing it does not know.
//!
//! CiA 306 gives a DCF's object sections the entries ParameterValue (the value configured),
//! Denotation, UploadFile and DownloadFile on top of an EDS's; ParameterValue is what makes a
//! DCF a DCF. eds-utils 0.3.1 reads a DCF's [DeviceComissioning] and Denotation but has no
//! ParameterValue in its list of known entries (`VARIABLE_ENTRIES` in its read_eds.py; nor
//! ObjFlags, an EDS entry of CiA 306), so it calls every one "Unknown entry" and exits 1 —
//! on a DCF from a drive maker's tool (SCHUNK's, tests/fixtures/eds/pilz_prbt_0_1.dcf) as on
//! urcan's. The tool is wrong there, not the files; the test holds it to everything else.

use std::path::{Path, PathBuf};
use urcan::bridge::plan::{plan, SdoStep};
use urcan::commands::dcf;
use urcan::config::Config;
use urcan::control::ControllerKind;

/// The project's Python venv (scripts/deps.sh creates it; `URCAN_VENV` moves it).
fn venv() -> PathBuf {
    std::env::var_os("URCAN_VENV").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join(".cache/venv"),
        PathBuf::from,
    )
}

/// The six DCFs for `kind` in a directory of their own (`tag`: one per test, as tests run in
/// parallel).
fn write_dcfs(kind: ControllerKind, tag: &str) -> (PathBuf, Vec<PathBuf>) {
    let cfg = Config::preset("ur5").unwrap();
    let dir = std::env::temp_dir().join(format!(
        "urcan-dcf-{}-{tag}-{}",
        std::process::id(),
        kind.name()
    ));
    let mut out = Vec::new();
    let files = dcf::run(&cfg, kind, None, Some(&dir), &mut out).unwrap();
    assert_eq!(files.len(), 6);
    assert_eq!(String::from_utf8(out).unwrap().lines().count(), 6);
    (dir, files)
}

#[test]
fn python_canopen_loads_every_dcf_with_urcans_values() {
    let py = venv().join("bin/python");
    assert!(
        py.exists(),
        "{} not found: run scripts/deps.sh or set URCAN_VENV",
        py.display()
    );
    let cfg = Config::preset("ur5").unwrap();
    for kind in [ControllerKind::Sp, ControllerKind::PdDrive] {
        let (dir, files) = write_dcfs(kind, "py");
        let setup = dcf::setup_for(&cfg, kind);
        for (j, f) in files.iter().enumerate() {
            // Without a node id python-canopen takes [DeviceComissioning] NodeID.
            let script = r#"
import sys, json, canopen
od = canopen.objectdictionary.import_od(sys.argv[1])
out = {"node": od.node_id, "bitrate": od.bitrate, "values": []}
for obj in od.values():
    subs = [obj] if isinstance(obj, canopen.objectdictionary.ODVariable) else list(obj.values())
    for v in subs:
        if v.value is not None and v.value != v.default:
            out["values"].append([v.index, v.subindex, v.encode_raw(v.value).hex()])
print(json.dumps(out))
"#;
            let o = std::process::Command::new(&py)
                .args(["-c", script, f.to_str().unwrap()])
                .output()
                .unwrap();
            assert!(
                o.status.success(),
                "{}: {}",
                f.display(),
                String::from_utf8_lossy(&o.stderr)
            );
            let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
            let node = cfg.joints[j].node_id;
            assert_eq!(v["node"].as_u64(), Some(u64::from(node)));
            assert_eq!(v["bitrate"].as_u64(), Some(u64::from(cfg.bus.bitrate)));
            // Every value python-canopen holds apart from the default is urcan's final write.
            let mut last = std::collections::BTreeMap::new();
            for s in plan(&cfg, j, &setup) {
                if let SdoStep::Write { index, sub, data } = s {
                    last.insert((index, sub), data);
                }
            }
            let vals = v["values"].as_array().unwrap();
            assert!(!vals.is_empty());
            for r in vals {
                let key = (r[0].as_u64().unwrap() as u16, r[1].as_u64().unwrap() as u8);
                let hex: String = last
                    .get(&key)
                    .unwrap_or_else(|| panic!("{key:x?} has a value urcan does not write"))
                    .iter()
                    .map(|b| format!("{b:02x}"))
                    .collect();
                assert_eq!(
                    r[2].as_str(),
                    Some(hex.as_str()),
                    "{key:x?} in {}",
                    f.display()
                );
            }
        }
        let _ = std::fs::remove_dir_all(dir);
    }
}

#[test]
fn eds_validate_finds_nothing_but_the_parameter_values_it_does_not_know() {
    let exe = venv().join("bin/eds-validate");
    assert!(
        exe.exists(),
        "{} not found: run scripts/deps.sh or set URCAN_VENV",
        exe.display()
    );
    let (dir, files) = write_dcfs(ControllerKind::Sp, "validate");
    for f in &files {
        let o = std::process::Command::new(&exe).arg(f).output().unwrap();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        let other: Vec<&str> = text
            .lines()
            .filter(|l| !l.trim().is_empty() && !l.contains("Unknown entry \"ParameterValue\""))
            .collect();
        assert!(other.is_empty(), "{}: {other:#?}", f.display());
        let n = text
            .lines()
            .filter(|l| l.contains("ParameterValue"))
            .count();
        let in_file = std::fs::read_to_string(f)
            .unwrap()
            .matches("\nParameterValue=")
            .count();
        assert_eq!(n, in_file, "each of its complaints is one ParameterValue");
    }
    let _ = std::fs::remove_dir_all(dir);
    // The same complaint, one per ParameterValue, on a DCF urcan did not write.
    let prbt = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/eds/pilz_prbt_0_1.dcf");
    let o = std::process::Command::new(&exe)
        .arg(&prbt)
        .output()
        .unwrap();
    assert!(!o.status.success(), "eds-validate accepted ParameterValue");
    let text = String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr);
    let complaints = text
        .lines()
        .filter(|l| l.contains("Unknown entry \"ParameterValue\""))
        .count();
    let in_file = std::fs::read_to_string(&prbt)
        .unwrap()
        .matches("\nParameterValue=")
        .count();
    assert!(in_file > 0);
    assert_eq!(complaints, in_file, "{text}");
}

/// The binary: one drive's DCF printed reads as a DCF for that node; a node the config does
/// not have is an error naming it.
#[test]
fn urcan_dcf_prints_one_drive_and_refuses_an_unknown_node() {
    let bin = env!("CARGO_BIN_EXE_urcan");
    let o = std::process::Command::new(bin)
        .args(["dcf", "--node", "2", "--controller", "pd-drive"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(text.starts_with("; joint2_node2.dcf: joint 2, node 2, controller pd-drive\n"));
    let d = urcan::canopen::eds::parse(&text, "stdout").unwrap();
    assert_eq!(d.commissioning.as_ref().and_then(|c| c.node_id), Some(2));
    // pd-drive is CSP (8): 0x6060 is configured so.
    let mode = d.var(0x6060, 0).unwrap().configured_value(2).unwrap();
    assert_eq!(mode, urcan::canopen::od::Value::Integer8(8));
    let o = std::process::Command::new(bin)
        .args(["dcf", "--node", "9"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no joint of UR5 is node 9"), "{err}");
}
