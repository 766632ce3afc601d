//! The EDS reader on urcan's own drive, CANopenNode's example device and third-party drives
//! (tests/fixtures/eds; sources and licences in SOURCE.md there), and on broken files: every
//! error names file:line.

use std::path::{Path, PathBuf};
use urcan::canopen::eds::{self, AccessType, ObjectType, Value};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/eds")
        .join(name)
}

fn u32v(e: &eds::Eds, i: u16, s: u8, node: u8) -> Value {
    e.var(i, s)
        .unwrap_or_else(|| panic!("0x{i:04X}:{s} missing"))
        .default_value(node)
        .unwrap()
}

#[test]
fn urcans_drive_reads_in_full() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/drive.eds");
    let e = eds::load(&p).unwrap();
    assert!(e.warnings.is_empty(), "{:?}", e.warnings);
    assert_eq!(e.device_info.vendor_number, Some(0x0055_5243));
    assert_eq!(e.device_info.product_number, Some(0x0000_0402));
    assert_eq!(e.device_info.order_code.as_deref(), Some("URCAN-JD-402"));
    assert_eq!(
        (e.device_info.nr_of_rx_pdo, e.device_info.nr_of_tx_pdo),
        (4, 4)
    );
    assert_eq!(e.device_info.granularity, 8);
    assert_eq!(
        e.mandatory.len() + e.optional.len() + e.manufacturer.len(),
        e.objects.len()
    );
    assert_eq!(u32v(&e, 0x1018, 1, 3), Value::Unsigned32(0x0055_5243));
    assert_eq!(u32v(&e, 0x1400, 1, 3), Value::Unsigned32(0x203));
    assert_eq!(e.object(0x2010).unwrap().object_type, ObjectType::Record);
    assert!(e.var(0x6071, 0).unwrap().pdo_mapping);
    assert_eq!(
        e.var(0x1008, 0).unwrap().default_value(1).unwrap(),
        Value::VisibleString("urcan joint drive".into())
    );
}

/// ros2_canopen's CiA 402 test drive: generic, CSP without CST, no manufacturer objects, no
/// [FileInfo] at all.
#[test]
fn ros2_canopen_cia402_drive_reads_in_full() {
    let e = eds::load(&fixture("ros2_canopen_cia402_slave.eds")).unwrap();
    assert_eq!(e.device_info.vendor_name.as_deref(), Some("ROS-Industrial"));
    assert_eq!(e.device_info.vendor_number, Some(0x555));
    assert_eq!(
        e.device_info.baud_rates,
        vec![20, 50, 125, 250, 500, 800, 1000]
    );
    assert!(e.file_info.pairs.is_empty());
    assert!(e.manufacturer.is_empty());
    assert_eq!(e.objects.len(), 70);
    assert_eq!(u32v(&e, 0x1018, 1, 2), Value::Unsigned32(0x555));
    assert_eq!(u32v(&e, 0x1018, 2, 2), Value::Unsigned32(0x1));
    // 0x6502 = 0xA5: PP, PV, HM, CSP — no CST (bit 9).
    assert_eq!(u32v(&e, 0x6502, 0, 2), Value::Unsigned32(0xA5));
    assert_eq!(u32v(&e, 0x607D, 1, 2), Value::Integer32(i32::MIN));
    assert_eq!(u32v(&e, 0x1400, 1, 2), Value::Unsigned32(0x4000_0202));
    assert_eq!(u32v(&e, 0x60C2, 2, 2), Value::Integer8(-2));
    assert_eq!(e.var(0x607A, 0).unwrap().access, AccessType::Rww);
    assert!(e.var(0x607A, 0).unwrap().pdo_mapping);
    assert!(!e.has(0x6071, 0), "no target torque on a CSP-only drive");
    assert!(!e.has(0x2000, 0));
    let name = e.var(0x1008, 0).unwrap();
    assert_eq!((name.data_type, name.access), (0x0009, AccessType::Const));
    assert_eq!(
        name.default_value(2).unwrap(),
        Value::VisibleString(String::new())
    );
    assert_eq!(e.var(0x1010, 1).unwrap().obj_flags, 1);
    assert_eq!(
        e.var(0x1023, 1).unwrap().default_value(2).unwrap(),
        Value::OctetString(vec![])
    );
}

/// MAB Robotics' MD servo drive, as their `candletool` ships its EDS: a real drive's file
/// with an editor's habits — `FileVersion=1.0` (CiA 306: an Unsigned8; read with a warning),
/// BOOLEAN defaults written `false`, PDO COB-IDs without `$NODEID`, 0x6060 `rwr`, and a
/// [DeviceInfo] identity (1, 1) its own 0x1018 defaults (0, 0) contradict (the drive profile
/// refuses that until the config names the identity: tests/drive_profile.rs).
#[test]
fn mab_md_drive_reads_in_full() {
    let e = eds::load(&fixture("mab_md_v1.0.0.eds")).unwrap();
    assert_eq!(e.warnings.len(), 1, "{:?}", e.warnings);
    assert!(e.warnings[0]
        .to_string()
        .contains(":3: [FileInfo] FileVersion=1.0"));
    assert_eq!(e.device_info.vendor_name.as_deref(), Some("MAB ROBOTICS"));
    assert_eq!(
        (
            e.device_info.vendor_number,
            e.device_info.product_number,
            e.device_info.revision_number
        ),
        (Some(1), Some(1), Some(0))
    );
    assert_eq!(u32v(&e, 0x1018, 1, 4), Value::Unsigned32(0));
    assert!(e.device_info.lss_supported);
    assert_eq!(
        (e.device_info.nr_of_rx_pdo, e.device_info.nr_of_tx_pdo),
        (4, 4)
    );
    assert_eq!(
        (e.mandatory.len(), e.optional.len(), e.manufacturer.len()),
        (3, 61, 15)
    );
    assert_eq!(e.objects.len(), 79);
    // 0x287: PP, VL, PV, CSP, CST — yet no target torque 0x6071.
    assert_eq!(u32v(&e, 0x6502, 0, 4), Value::Unsigned32(0x287));
    assert!(!e.has(0x6071, 0));
    let mode = e.var(0x6060, 0).unwrap();
    assert_eq!((mode.data_type, mode.access), (0x0002, AccessType::Rwr));
    assert!(mode.pdo_mapping && mode.access.writable());
    assert_eq!(u32v(&e, 0x1402, 1, 4), Value::Unsigned32(0x400));
    assert_eq!(u32v(&e, 0x1602, 1, 4), Value::Unsigned32(0x6040_0010));
    assert_eq!(u32v(&e, 0x1A03, 2, 4), Value::Unsigned32(0x6077_0010));
    assert_eq!(u32v(&e, 0x607D, 1, 4), Value::Integer32(i32::MIN));
    assert_eq!(u32v(&e, 0x2000, 0xD, 4), Value::Boolean(false));
    assert_eq!(e.dummy_usage.get(&2), Some(&true));
}

/// SCHUNK's DCF of the Pilz PRBT's joint modules, a real drive's file with a real maker's
/// slips: no VendorNumber or ProductNumber, two records with fewer sub-index sections than
/// their SubNumber (read with a warning each, at the object's line; [2060] has no sub 0), a
/// record section carrying DataType and AccessType, and manufacturer objects 0x20A0 and
/// 0x2060 listed among the optional ones. Its ParameterValues are what ros_canopen configured.
#[test]
fn schunk_prbt_dcf_reads_in_full_with_its_warnings() {
    let e = eds::load(&fixture("pilz_prbt_0_1.dcf")).unwrap();
    assert_eq!(
        e.device_info.vendor_name.as_deref(),
        Some("Pilz GmbH & Co. KG")
    );
    assert_eq!(e.device_info.vendor_number, None);
    assert_eq!(e.device_info.product_number, None);
    assert_eq!(
        (e.device_info.nr_of_rx_pdo, e.device_info.nr_of_tx_pdo),
        (2, 4)
    );
    assert!(e.device_info.lss_supported);
    assert_eq!(e.objects.len(), 94);
    // 0x6502 = 0x43: profile position, velocity mode, interpolated position.
    assert_eq!(u32v(&e, 0x6502, 0, 3), Value::Unsigned32(0x43));
    let cob = e.var(0x1400, 1).unwrap();
    assert_eq!(cob.default_value(3).unwrap(), Value::Unsigned32(0x203));
    assert_eq!(cob.configured_value(3).unwrap(), Value::Unsigned32(0x203));
    // The DCF's RPDO1 mapping: controlword, 0x6042, 0x60C1:01 (interpolation data).
    assert_eq!(
        e.var(0x1600, 2).unwrap().configured_value(3).unwrap(),
        Value::Unsigned32(0x6042_0010)
    );
    assert_eq!(
        e.var(0x6060, 0).unwrap().configured_value(3).unwrap(),
        Value::Integer8(7)
    );
    // Not urcan's 0x2010 record: a REAL32 VAR of the vendor's.
    assert_eq!(e.object(0x2010).unwrap().object_type, ObjectType::Var);
    let mut w: Vec<(usize, &str)> = e
        .warnings
        .iter()
        .map(|w| (w.line, w.message.as_str()))
        .collect();
    w.sort();
    assert_eq!(w.len(), 2, "{w:#?}");
    assert!(
        w[0].1
            .contains("[20A0] SubNumber=8 but 1 sub-index section(s)"),
        "{w:?}"
    );
    assert!(
        w[1].1.contains("[2060] SubNumber=4 but 3") && w[1].1.contains("sub 0"),
        "{w:?}"
    );
    assert_eq!((w[0].0, w[1].0), (2006, 2020));
}

#[test]
fn canopennode_example_reads_in_full() {
    let e = eds::load(&fixture("canopennode_DS301_profile.eds")).unwrap();
    assert_eq!(e.device_info.product_name.as_deref(), Some("New Product"));
    assert_eq!(e.device_info.vendor_number, None, "VendorNumber= is empty");
    assert!(e.device_info.lss_supported);
    assert_eq!(e.dummy_usage.get(&0x0002), Some(&true));
    assert_eq!(e.dummy_usage.get(&0x0001), Some(&false));
    assert_eq!(e.objects.len(), 33);
    assert_eq!(u32v(&e, 0x1014, 0, 9), Value::Unsigned32(0x89));
    assert_eq!(e.file_info.get("filename"), Some("DS301_profile.eds"));
    assert!(e.other_sections.iter().any(|s| s.name == "Comments"));
}

#[test]
fn canopen_demo_device_reads_strings_octets_and_domain() {
    let e = eds::load(&fixture("canopendemo_demoDevice.eds")).unwrap();
    assert_eq!(e.device_info.product_name.as_deref(), Some("Demo device"));
    assert_eq!(e.device_info.product_number, Some(1));
    assert_eq!(u32v(&e, 0x2121, 1, 1), Value::VisibleString("str".into()));
    let long = u32v(&e, 0x2121, 2, 1);
    assert!(matches!(&long, Value::VisibleString(s) if s.contains('€') && s.contains('\t')));
    assert_eq!(
        u32v(&e, 0x2121, 3, 1),
        Value::OctetString(vec![0xC8, 0x3D, 0xBB])
    );
    let d = e.var(0x2122, 0).unwrap();
    assert_eq!(d.data_type, 0x000F);
    assert_eq!(d.default_value(1).unwrap(), Value::Domain(vec![]));
    assert_eq!(e.object(0x2120).unwrap().sub_number, Some(7));
}

/// Every fixture and urcan's drive survive write → parse unchanged (but for lines).
#[test]
fn every_file_round_trips_through_the_writer() {
    let strip = |mut e: eds::Eds| {
        e.warnings.clear();
        e.other_sections.iter_mut().for_each(|s| {
            s.line = 0;
            s.pairs.iter_mut().for_each(|p| p.line = 0);
        });
        for o in e.objects.values_mut() {
            // The writer's SubNumber counts the sections it writes: a file read with a
            // SubNumber warning comes out consistent (checked below).
            o.sub_number = o.sub_number.map(|_| o.subs.len() as u8);
            o.line = 0;
            o.var.iter_mut().for_each(|v| v.line = 0);
            o.subs.values_mut().for_each(|v| v.line = 0);
        }
        e
    };
    for p in [
        Path::new(env!("CARGO_MANIFEST_DIR")).join("config/drive.eds"),
        fixture("ros2_canopen_cia402_slave.eds"),
        fixture("canopennode_DS301_profile.eds"),
        fixture("canopendemo_demoDevice.eds"),
        fixture("pilz_prbt_0_1.dcf"),
        fixture("mab_md_v1.0.0.eds"),
    ] {
        let e = eds::load(&p).unwrap();
        let text = eds::write(&e);
        let again = eds::parse(&text, &e.file).unwrap_or_else(|x| panic!("{x}\n{text}"));
        assert!(
            again
                .warnings
                .iter()
                .all(|w| !w.message.contains("SubNumber")),
            "{}: {:?}",
            p.display(),
            again.warnings
        );
        assert_eq!(strip(again), strip(e), "{}", p.display());
    }
}

/// python-canopen's example drive is a real file with real mistakes: its [OptionalObjects]
/// lists 0x6505, which has no section.
#[test]
fn a_published_file_with_a_listed_but_missing_object_is_refused_at_its_line() {
    let e = eds::load(&fixture("python_canopen_e35.eds")).unwrap_err();
    assert!(e.file.ends_with("python_canopen_e35.eds"));
    assert_eq!(e.line, 6775, "{e}");
    assert!(e.message.contains("0x6505"), "{e}");
}

fn drive_text() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("config/drive.eds")).unwrap()
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines().position(|l| l == needle).expect(needle) + 1
}

#[test]
fn bad_files_name_file_and_line() {
    let good = drive_text();
    // A missing section.
    let no_dev = good.replace("[DeviceInfo]", "[DeviceInfoX]");
    let e = eds::parse(&no_dev, "d.eds").unwrap_err();
    assert!(e.message.contains("[DeviceInfo]"), "{e}");
    assert_eq!(e.file, "d.eds");
    // An object section whose list entry is gone.
    let unlisted = good.replace("3=0x1018\n", "");
    let e = eds::parse(&unlisted, "d.eds").unwrap_err();
    assert!(e.to_string().starts_with("d.eds:"), "{e}");
    // A bad number, at the line of its key.
    let bad = good.replacen("DefaultValue=0x00020192", "DefaultValue=0x0002019G", 1);
    let e = eds::parse(&bad, "d.eds").unwrap_err();
    assert_eq!(e.line, line_of(&bad, "DefaultValue=0x0002019G"), "{e}");
    let bad = good.replacen("DefaultValue=0x00020192", "DefaultValue=0x100000000", 1);
    let e = eds::parse(&bad, "d.eds").unwrap_err();
    assert!(e.message.contains("out of range for UNSIGNED32"), "{e}");
    // A sub-index beyond SubNumber.
    let beyond = good.replacen(
        "[1018sub4]",
        "[1018sub5]\nParameterName=x\nObjectType=0x7\nDataType=0x0007\nAccessType=ro\nPDOMapping=0\n\n[1018sub4]",
        1,
    );
    let e = eds::parse(&beyond, "d.eds").unwrap_err();
    assert!(e.message.contains("beyond SubNumber"), "{e}");
    assert_eq!(e.line, line_of(&beyond, "[1018sub5]"), "{e}");
    // A duplicate section.
    let dup = format!("{good}\n[1000]\nParameterName=again\n");
    let e = eds::parse(&dup, "d.eds").unwrap_err();
    assert!(e.message.contains("duplicate section [1000]"), "{e}");
    assert_eq!(e.line, dup.lines().count() - 1);
    // A bad AccessType, case-insensitively good ones.
    let bad = good.replacen("AccessType=const", "AccessType=CONST", 1);
    assert!(eds::parse(&bad, "d.eds").is_ok());
    let bad = good.replacen("AccessType=const", "AccessType=rx", 1);
    let e = eds::parse(&bad, "d.eds").unwrap_err();
    assert_eq!(e.line, line_of(&bad, "AccessType=rx"), "{e}");
}

#[test]
fn huge_and_binary_files_are_refused() {
    let dir = std::env::temp_dir().join(format!("urcan-eds-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let big = dir.join("big.eds");
    let mut text = drive_text();
    while text.len() < 10 * 1024 * 1024 {
        text.push_str("; padding padding padding padding padding padding padding padding\n");
    }
    std::fs::write(&big, &text).unwrap();
    let e = eds::load(&big).unwrap_err();
    assert!(e.message.contains("larger than 4 MiB"), "{e}");
    assert!(e.line > 1000, "{e}");
    let bin = dir.join("bin.eds");
    let mut bytes = drive_text().into_bytes();
    bytes.splice(200..200, [0u8, 0xFF, 0xFE, 0x00, 0x13]);
    std::fs::write(&bin, &bytes).unwrap();
    let e = eds::load(&bin).unwrap_err();
    assert!(e.message.contains("not UTF-8"), "{e}");
    let line = bytes[..200].iter().filter(|b| **b == b'\n').count() + 1;
    assert_eq!(e.line, line);
    let nul = "[FileInfo]\nFileName=x\0y\n";
    let e = eds::parse(nul, "n.eds").unwrap_err();
    assert_eq!((e.line, e.message.contains("binary")), (2, true), "{e}");
    let e = eds::load(&dir.join("absent.eds")).unwrap_err();
    assert_eq!(e.line, 0);
    std::fs::remove_dir_all(&dir).ok();
}
