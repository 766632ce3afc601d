//! The emulator as any drive an EDS describes (`urcan emulate --eds FILE`,
//! `emulator::dictionary::drive_from_eds`): every object of every fixture answers over SDO as
//! its EDS says (default, access rights, limits, CiA 301's abort codes), PDOs map only what the
//! EDS lets them and no more of them than it has, a CSP-only drive without a torque sensor
//! follows position targets in closed loop, and urcan's own drive read back from
//! config/drive.eds is the drive `urcan emulate` runs without it, frame for frame.

mod common;

use std::path::{Path, PathBuf};

use urcan::bridge::master::{Command, Master, Phase};
use urcan::bridge::motion::Motion;
use urcan::canopen::eds::{self, Eds};
use urcan::canopen::od::{DataType, Value};
use urcan::canopen::{CanFrame, Micros, Monotonic, NodeId};
use urcan::config::Config;
use urcan::control::{ControllerKind, Program};
use urcan::emulator::dictionary::{drive_from_eds, od_from_eds};
use urcan::emulator::objects::drive_od;
use urcan::emulator::{Emulator, EmulatorOptions};
use urcan::harness::lockstep::{Lockstep, Peer};
use urcan::harness::sim::{build_path, PathKind};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// config/drive.eds and every EDS (or DCF) file of tests/fixtures/eds/ that urcan reads (a fixture kept
/// for the reader's error messages, tests/fixtures/eds/SOURCE.md, is left out here).
fn eds_files() -> Vec<PathBuf> {
    let mut v = vec![Path::new(ROOT).join("config/drive.eds")];
    let dir = Path::new(ROOT).join("tests/fixtures/eds");
    let mut found: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.extension()
                .is_some_and(|x| x.eq_ignore_ascii_case("eds") || x.eq_ignore_ascii_case("dcf"))
        })
        .collect();
    found.sort();
    found.retain(|p| match eds::load(p) {
        Ok(_) => true,
        Err(e) => {
            println!("left out (the reader refuses it): {e}");
            false
        }
    });
    assert!(!found.is_empty(), "no EDS fixtures under {}", dir.display());
    v.extend(found);
    v
}

fn load(p: &Path) -> Eds {
    eds::load(p).unwrap_or_else(|e| panic!("{e}"))
}

/// The third-party CiA 402 drives among the fixtures: a controlword, a statusword, a position
/// actual value, a target position, and not urcan's vendor id.
fn third_party_drives() -> Vec<(PathBuf, Eds)> {
    let v: Vec<(PathBuf, Eds)> = eds_files()
        .into_iter()
        .skip(1)
        .map(|p| {
            let e = load(&p);
            (p, e)
        })
        .filter(|(_, e)| {
            [0x6040, 0x6041, 0x6064, 0x607A]
                .iter()
                .all(|&i| e.has(i, 0))
                && e.device_info.vendor_number != Some(urcan::emulator::objects::VENDOR_ID)
        })
        .collect();
    assert!(
        !v.is_empty(),
        "no third-party CiA 402 drive among the fixtures"
    );
    v
}

fn at(us: Micros) -> Monotonic {
    Monotonic::from_micros(us)
}

// --- an SDO client over the emulator's frames (expedited and segmented) ---------------------

fn request(e: &mut Emulator, node: u8, data: [u8; 8], now: Monotonic) -> [u8; 8] {
    let out = e.handle(&common::f(0x600 + u16::from(node), &data), now);
    let a = out
        .iter()
        .find(|fr| fr.id() == 0x580 + u16::from(node))
        .unwrap_or_else(|| panic!("node {node}: no SDO answer to {data:02X?}"));
    a.data().try_into().expect("8-byte SDO answer")
}

fn abort_code(a: &[u8; 8]) -> Option<u32> {
    (a[0] == 0x80).then(|| u32::from_le_bytes([a[4], a[5], a[6], a[7]]))
}

/// SDO upload (expedited or segmented): the bytes, or the abort code.
fn upload(e: &mut Emulator, node: u8, index: u16, sub: u8, now: Monotonic) -> Result<Vec<u8>, u32> {
    let i = index.to_le_bytes();
    let a = request(e, node, [0x40, i[0], i[1], sub, 0, 0, 0, 0], now);
    if let Some(c) = abort_code(&a) {
        return Err(c);
    }
    assert_eq!(a[0] & 0xE0, 0x40, "upload response {a:02X?}");
    if a[0] & 0x02 != 0 {
        let n = if a[0] & 0x01 != 0 {
            4 - usize::from((a[0] >> 2) & 3)
        } else {
            4
        };
        return Ok(a[4..4 + n].to_vec());
    }
    let mut data = Vec::new();
    let mut toggle = 0u8;
    loop {
        let s = request(e, node, [0x60 | toggle, 0, 0, 0, 0, 0, 0, 0], now);
        if let Some(c) = abort_code(&s) {
            return Err(c);
        }
        let n = 7 - usize::from((s[0] >> 1) & 7);
        data.extend_from_slice(&s[1..1 + n]);
        if s[0] & 0x01 != 0 {
            return Ok(data);
        }
        toggle ^= 0x10;
    }
}

/// Expedited SDO download of 1..=4 bytes: Ok or the abort code.
fn download(
    e: &mut Emulator,
    node: u8,
    index: u16,
    sub: u8,
    data: &[u8],
    now: Monotonic,
) -> Result<(), u32> {
    assert!((1..=4).contains(&data.len()));
    let i = index.to_le_bytes();
    let mut d = [
        0x23 | ((4 - data.len() as u8) << 2),
        i[0],
        i[1],
        sub,
        0,
        0,
        0,
        0,
    ];
    d[4..4 + data.len()].copy_from_slice(data);
    let a = request(e, node, d, now);
    match abort_code(&a) {
        Some(c) => Err(c),
        None => {
            assert_eq!(a[0], 0x60, "download response {a:02X?}");
            Ok(())
        }
    }
}

fn u32w(
    e: &mut Emulator,
    node: u8,
    index: u16,
    sub: u8,
    v: u32,
    now: Monotonic,
) -> Result<(), u32> {
    download(e, node, index, sub, &v.to_le_bytes(), now)
}

const OBJECT_DOES_NOT_EXIST: u32 = 0x0602_0000;
const SUB_DOES_NOT_EXIST: u32 = 0x0609_0011;
const READ_OF_WRITE_ONLY: u32 = 0x0601_0001;
const WRITE_OF_READ_ONLY: u32 = 0x0601_0002;
const LENGTH_TOO_HIGH: u32 = 0x0607_0012;
const LENGTH_TOO_LOW: u32 = 0x0607_0013;
const VALUE_RANGE: u32 = 0x0609_0030;
const VALUE_TOO_HIGH: u32 = 0x0609_0031;
const VALUE_TOO_LOW: u32 = 0x0609_0032;
const CANNOT_BE_MAPPED: u32 = 0x0604_0041;

/// Entries whose power-on value is the joint's or the bus's (the drive is fitted to its joint;
/// `dictionary::COMMISSIONED`): what urcan's own drive holds for this joint and bus.
fn commissioned(index: u16, sub: u8, urcan: bool) -> bool {
    (urcan && matches!((index, sub), (0x2020, _) | (0x2040, 1 | 2) | (0x2050, 4)))
        || matches!(
            (index, sub),
            (0x1006, 0)
                | (0x1016, 1)
                | (0x1017, 0)
                | (0x1801, 3)
                | (0x6072, 0)
                | (0x6075, 0)
                | (0x6076, 0)
                | (0x6085, 0)
                | (0x608F, 1 | 2)
                | (0x6091, 1 | 2)
        )
}

/// What the drive's own application writes after power-on: the statusword, the modes display.
fn application(index: u16) -> bool {
    matches!(index, 0x6041 | 0x6061)
}

/// Every (index, sub, entry) of an EDS: a VAR at sub 0, an ARRAY's or RECORD's subs.
fn entries(e: &Eds) -> Vec<(u16, u8, eds::EdsVar)> {
    let mut v = Vec::new();
    for (&i, o) in &e.objects {
        if let Some(x) = &o.var {
            v.push((i, 0, x.clone()));
        }
        for (&s, x) in &o.subs {
            v.push((i, s, x.clone()));
        }
    }
    v
}

/// Every readable object reads its default (resolved for the node), every read-only or constant
/// one refuses a write (0x06010002), every write-only one a read (0x06010001), a writable
/// fixed-size one a value of the wrong length (0x06070012/13) and one beyond its limits
/// (0x06090031/32); an index the EDS does not list is 0x06020000, a sub-index it does not list
/// 0x06090011.
#[test]
fn every_object_of_every_eds_answers_as_the_eds_says() {
    let cfg = common::ur5();
    for path in eds_files() {
        let file = load(&path);
        let mut e = Emulator::with_dictionaries(&cfg, EmulatorOptions::default(), |_, j, id| {
            drive_from_eds(&file, id, j, &cfg.bus)
        })
        .unwrap_or_else(|err| panic!("{}: {err}", path.display()));
        e.power_on(at(0));
        let node = 3u8;
        let id = NodeId::new(node).unwrap();
        let own = drive_od(&cfg.joints[2], id, &cfg.bus);
        let urcan = file.device_info.vendor_number == Some(urcan::emulator::objects::VENDOR_ID);
        let t = at(1000);
        let (mut reads, mut refusals) = (0, 0);
        for (index, sub, var) in entries(&file) {
            let what = format!("{}: 0x{index:04X}:{sub} ({})", path.display(), var.name);
            let default = var
                .default_value(node)
                .unwrap_or_else(|err| panic!("{what}: {err}"));
            let ty = default.data_type();
            if var.access.readable() {
                let got = upload(&mut e, node, index, sub, t)
                    .unwrap_or_else(|c| panic!("{what}: read aborted 0x{c:08X}"));
                if commissioned(index, sub, urcan) && own.entry(index, sub).is_ok() {
                    assert_eq!(
                        got,
                        own.read(index, sub).unwrap(),
                        "{what}: the joint's value"
                    );
                } else if index == 0x608F && (1..=2).contains(&sub) {
                    // The joint's encoder: increments per one motor revolution.
                    let want = [cfg.joints[2].encoder_counts, 1][usize::from(sub) - 1];
                    assert_eq!(got, want.to_le_bytes(), "{what}: the joint's encoder");
                } else if index == 0x6091 && sub == 1 {
                    let den = upload(&mut e, node, 0x6091, 2, t).unwrap();
                    let (num, den) = (
                        u32::from_le_bytes(got.clone().try_into().unwrap()),
                        u32::from_le_bytes(den.try_into().unwrap()),
                    );
                    let ratio = f64::from(num) / f64::from(den);
                    assert!(
                        (ratio - cfg.joints[2].gear_ratio).abs() < 1e-9,
                        "{what}: {ratio}"
                    );
                } else if index == 0x6091 && sub == 2 {
                    // Checked with sub 1.
                } else if index == 0x6041 {
                    let sw = u16::from_le_bytes([got[0], got[1]]);
                    assert_eq!(
                        sw & 0x4F,
                        0x40,
                        "{what}: Switch on disabled, got 0x{sw:04X}"
                    );
                } else if index == 0x6061 {
                    let mode = file.var(0x6060, 0).map(|m| m.default_value(node).unwrap());
                    assert_eq!(Some(got.clone()), mode.map(|m| m.to_bytes()), "{what}");
                } else if index == 0x1018 && var.default.is_none() && (1..=3).contains(&sub) {
                    // No DefaultValue: the identity of [DeviceInfo].
                    let d = &file.device_info;
                    let want = [d.vendor_number, d.product_number, d.revision_number]
                        [usize::from(sub) - 1]
                        .unwrap_or(0);
                    assert_eq!(got, want.to_le_bytes(), "{what}");
                } else if !application(index) {
                    assert_eq!(got, default.to_bytes(), "{what}: the EDS's default");
                }
                reads += 1;
            } else {
                assert_eq!(
                    upload(&mut e, node, index, sub, t),
                    Err(READ_OF_WRITE_ONLY),
                    "{what}"
                );
            }
            let Some(n) = ty.byte_size().filter(|&n| n <= 4) else {
                continue;
            };
            let bytes = default.to_bytes();
            if !var.access.writable() {
                assert_eq!(
                    download(&mut e, node, index, sub, &bytes, t),
                    Err(WRITE_OF_READ_ONLY),
                    "{what}"
                );
                refusals += 1;
                continue;
            }
            if (0x1400..=0x1BFF).contains(&index) || index == 0x6040 || index == 0x6060 {
                // PDO parameters and the drive's command objects: their rules are tested below.
                continue;
            }
            if n > 1 {
                assert_eq!(
                    download(&mut e, node, index, sub, &bytes[..n - 1], t),
                    Err(LENGTH_TOO_LOW),
                    "{what}"
                );
            }
            if n < 4 {
                let mut long = bytes.clone();
                long.push(0);
                assert_eq!(
                    download(&mut e, node, index, sub, &long, t),
                    Err(LENGTH_TOO_HIGH),
                    "{what}"
                );
            }
            if let Some(hi) = var.high_value(node).unwrap() {
                if let Some(above) = step(&hi, 1) {
                    assert_eq!(
                        download(&mut e, node, index, sub, &above.to_bytes(), t),
                        Err(VALUE_TOO_HIGH),
                        "{what}: above HighLimit"
                    );
                }
            }
            if let Some(lo) = var.low_value(node).unwrap() {
                if let Some(below) = step(&lo, -1) {
                    assert_eq!(
                        download(&mut e, node, index, sub, &below.to_bytes(), t),
                        Err(VALUE_TOO_LOW),
                        "{what}: below LowLimit"
                    );
                }
            }
        }
        // An index the EDS lacks, a sub-index an object lacks.
        let missing = (0x2000..=0x5FFFu16)
            .find(|&i| !file.objects.contains_key(&i))
            .unwrap();
        assert_eq!(
            upload(&mut e, node, missing, 0, t),
            Err(OBJECT_DOES_NOT_EXIST)
        );
        assert_eq!(
            download(&mut e, node, missing, 0, &[0], t),
            Err(OBJECT_DOES_NOT_EXIST)
        );
        assert_eq!(
            upload(&mut e, node, 0x1018, 0x7F, t),
            Err(SUB_DOES_NOT_EXIST)
        );
        assert!(
            reads > 20 && refusals > 3,
            "{}: {reads} reads, {refusals} refusals",
            path.display()
        );
        println!(
            "{}: {reads} objects read their default, {refusals} read-only ones refused a write",
            path.display()
        );
    }
}

/// `v` one step up or down in its own type, if the type has room.
fn step(v: &Value, d: i64) -> Option<Value> {
    Some(match *v {
        Value::Integer8(x) => Value::Integer8(x.checked_add(d as i8)?),
        Value::Integer16(x) => Value::Integer16(x.checked_add(d as i16)?),
        Value::Integer32(x) => Value::Integer32(x.checked_add(d as i32)?),
        Value::Unsigned8(x) => Value::Unsigned8(x.checked_add_signed(d as i8)?),
        Value::Unsigned16(x) => Value::Unsigned16(x.checked_add_signed(d as i16)?),
        Value::Unsigned32(x) => Value::Unsigned32(x.checked_add_signed(d as i32)?),
        Value::Real32(x) => Value::Real32(x + d as f32 * (1.0 + x.abs())),
        _ => return None,
    })
}

/// A PDO maps only objects with PDOMapping=1 (0x06040041 otherwise, either direction's access
/// respected), and the drive has no PDO beyond NrOfRXPDO/NrOfTXPDO.
#[test]
fn pdo_mapping_follows_the_eds() {
    let cfg = common::ur5();
    for (path, file) in third_party_drives() {
        let mut e = Emulator::with_dictionaries(&cfg, EmulatorOptions::default(), |_, j, id| {
            drive_from_eds(&file, id, j, &cfg.bus)
        })
        .unwrap();
        e.power_on(at(0));
        let node = 1u8;
        let t = at(1000);
        let what = path.display();
        // A TPDO mapping parameter of the EDS; invalidate its PDO, empty it, then map.
        let tpdo = (0..file.device_info.nr_of_tx_pdo)
            .map(|k| 0x1A00 + k)
            .find(|&i| file.has(i, 1) && file.var(i, 1).unwrap().access.writable())
            .expect("a writable TPDO mapping");
        let comm = tpdo - 0x200;
        let cob = u32::from_le_bytes(
            upload(&mut e, node, comm, 1, t)
                .unwrap()
                .try_into()
                .unwrap(),
        );
        u32w(&mut e, node, comm, 1, cob | 0xC000_0000, t).unwrap();
        download(&mut e, node, tpdo, 0, &[0], t).unwrap();
        let not_mappable = entries(&file)
            .into_iter()
            .find(|(i, _, v)| {
                !v.pdo_mapping
                    && *i >= 0x6000
                    && v.access.readable()
                    && DataType::from_code(v.data_type)
                        .and_then(DataType::bit_size)
                        .is_some()
            })
            .expect("a readable object with PDOMapping=0");
        let bits = |v: &eds::EdsVar| {
            DataType::from_code(v.data_type)
                .unwrap()
                .bit_size()
                .unwrap()
        };
        let m = |i: u16, s: u8, b: u32| (u32::from(i) << 16) | (u32::from(s) << 8) | b;
        let (ni, ns, nv) = &not_mappable;
        assert_eq!(
            u32w(&mut e, node, tpdo, 1, m(*ni, *ns, bits(nv)), t),
            Err(CANNOT_BE_MAPPED),
            "{what}: 0x{ni:04X}:{ns} has PDOMapping=0"
        );
        // The position actual value is mappable into a TPDO, not into an RPDO (read only).
        assert_eq!(
            u32w(&mut e, node, tpdo, 1, m(0x6064, 0, 32), t),
            Ok(()),
            "{what}"
        );
        assert_eq!(download(&mut e, node, tpdo, 0, &[1], t), Ok(()), "{what}");
        let rpdo = (0..file.device_info.nr_of_rx_pdo)
            .map(|k| 0x1600 + k)
            .find(|&i| file.has(i, 1) && file.var(i, 1).unwrap().access.writable())
            .expect("a writable RPDO mapping");
        let rcob = u32::from_le_bytes(
            upload(&mut e, node, rpdo - 0x200, 1, t)
                .unwrap()
                .try_into()
                .unwrap(),
        );
        u32w(&mut e, node, rpdo - 0x200, 1, rcob | 0x8000_0000, t).unwrap();
        download(&mut e, node, rpdo, 0, &[0], t).unwrap();
        assert_eq!(
            u32w(&mut e, node, rpdo, 1, m(0x6064, 0, 32), t),
            Err(CANNOT_BE_MAPPED),
            "{what}: 0x6064 is read-only"
        );
        assert_eq!(
            u32w(&mut e, node, rpdo, 1, m(0x607A, 0, 32), t),
            Ok(()),
            "{what}"
        );
        // No PDO beyond NrOfRXPDO / NrOfTXPDO: the objects do not exist.
        let d = &file.device_info;
        assert_eq!(
            upload(&mut e, node, 0x1400 + d.nr_of_rx_pdo, 1, t).err(),
            (!file.has(0x1400 + d.nr_of_rx_pdo, 1)).then_some(OBJECT_DOES_NOT_EXIST),
            "{what}"
        );
        assert_eq!(
            upload(&mut e, node, 0x1800 + d.nr_of_tx_pdo, 1, t).err(),
            (!file.has(0x1800 + d.nr_of_tx_pdo, 1)).then_some(OBJECT_DOES_NOT_EXIST),
            "{what}"
        );
    }
}

/// A drive whose EDS lists no 0x6502 CST bit refuses mode 10 (0x06090030); one with CSP takes
/// mode 8. The same holds for 0x6060 mapped into an RPDO: a mode 0x6502 does not list leaves
/// 0x6060 as it was.
#[test]
fn modes_of_operation_follow_0x6502() {
    let cfg = common::ur5();
    for (path, file) in third_party_drives() {
        let Some(modes) = file.var(0x6502, 0) else {
            continue;
        };
        let modes = modes.default_value(1).unwrap().as_u64().unwrap() as u32;
        let mut e = Emulator::with_dictionaries(&cfg, EmulatorOptions::default(), |_, j, id| {
            drive_from_eds(&file, id, j, &cfg.bus)
        })
        .unwrap();
        e.power_on(at(0));
        let t = at(1000);
        for mode in [8i8, 9, 10] {
            let want = if modes & (1 << (mode - 1)) != 0 {
                Ok(())
            } else {
                Err(VALUE_RANGE)
            };
            assert_eq!(
                download(&mut e, 1, 0x6060, 0, &[mode as u8], t),
                want,
                "{}: mode {mode}, 0x6502 = 0x{modes:X}",
                path.display()
            );
        }
        // RPDO1 carrying 0x6060 alone, asynchronous (applied on arrival), where the EDS lets
        // a master map it there.
        let mappable = file.var(0x6060, 0).is_some_and(|v| v.pdo_mapping)
            && [(0x1400, 1), (0x1400, 2), (0x1600, 0), (0x1600, 1)]
                .iter()
                .all(|&(i, s)| file.var(i, s).is_some_and(|v| v.access.writable()));
        if !mappable {
            continue;
        }
        u32w(&mut e, 1, 0x1400, 1, 0x8000_0201, t).unwrap();
        download(&mut e, 1, 0x1400, 2, &[255], t).unwrap();
        download(&mut e, 1, 0x1600, 0, &[0], t).unwrap();
        u32w(&mut e, 1, 0x1600, 1, 0x6060_0008, t).unwrap();
        download(&mut e, 1, 0x1600, 0, &[1], t).unwrap();
        u32w(&mut e, 1, 0x1400, 1, 0x201, t).unwrap();
        e.handle(&common::f(0x000, &[0x01, 1]), t);
        let mut last = upload(&mut e, 1, 0x6060, 0, t).unwrap();
        for mode in [8i8, 9, 10, 1] {
            e.handle(&common::f(0x201, &[mode as u8]), t);
            let now = upload(&mut e, 1, 0x6060, 0, t).unwrap();
            if modes & (1 << (mode - 1)) != 0 {
                assert_eq!(
                    now,
                    vec![mode as u8],
                    "{}: RPDO mode {mode}",
                    path.display()
                );
            } else {
                assert_eq!(
                    now,
                    last,
                    "{}: RPDO mode {mode} is not in 0x6502 = 0x{modes:X}",
                    path.display()
                );
            }
            last = now;
        }
    }
}

/// urcan's own drive read back from config/drive.eds is `objects::drive_od`, entry for entry,
/// for every joint of every preset (the joint's constants and the bus's timings fitted).
#[test]
fn drive_eds_is_the_emulators_own_dictionary_for_every_joint() {
    let file = load(&Path::new(ROOT).join("config/drive.eds"));
    for preset in ["ur5", "ur5-250hz", "ur10", "ur3e"] {
        let cfg = Config::preset(preset)
            .or_else(|_| Config::from_model_arg(&format!("{ROOT}/config/{preset}.toml")))
            .unwrap();
        for j in &cfg.joints {
            let id = NodeId::new(j.node_id).unwrap();
            let d = drive_from_eds(&file, id, j, &cfg.bus).unwrap();
            assert!(d.urcan_objects, "urcan's vendor id");
            assert!(
                d.notes.is_empty(),
                "{preset} node {}: {:?}",
                j.node_id,
                d.notes
            );
            let own = drive_od(j, id, &cfg.bus);
            for i in own.indices() {
                let (a, b) = (d.od.object(i), own.object(i));
                assert_eq!(a, b, "{preset} node {}: 0x{i:04X}", j.node_id);
            }
            assert!(d.od == own, "{preset} node {}", j.node_id);
            assert_eq!(
                od_from_eds(&file, id, j, &cfg.bus).unwrap(),
                own,
                "{preset} node {}",
                j.node_id
            );
        }
    }
}

// --- closed loops -------------------------------------------------------------------------------

/// Records every frame a peer sends.
struct Rec<'a, P: Peer> {
    inner: &'a mut P,
    sent: &'a std::cell::RefCell<Vec<CanFrame>>,
}

impl<P: Peer> Peer for Rec<'_, P> {
    fn handle_into(&mut self, frame: &CanFrame, now: Monotonic, out: &mut Vec<CanFrame>) {
        let from = out.len();
        self.inner.handle_into(frame, now, out);
        self.sent.borrow_mut().extend_from_slice(&out[from..]);
    }
    fn deferred_into(&mut self, out: &mut Vec<CanFrame>) {
        let from = out.len();
        self.inner.deferred_into(out);
        self.sent.borrow_mut().extend_from_slice(&out[from..]);
    }
    fn poll_into(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        let from = out.len();
        self.inner.poll_into(now, out);
        self.sent.borrow_mut().extend_from_slice(&out[from..]);
    }
    fn next_deadline(&self) -> Option<Monotonic> {
        self.inner.next_deadline()
    }
}

/// Boot, `run_us` of the circle with `kind`, a stop, on the virtual clock: every frame sent.
fn closed_loop(
    cfg: &Config,
    kind: ControllerKind,
    mut emu: Emulator,
    run_us: Micros,
) -> Vec<CanFrame> {
    let path = build_path(cfg, PathKind::Circle).unwrap();
    let motion = Motion::new(
        cfg,
        kind,
        Program::Path {
            path,
            settle_s: 0.2,
        },
    );
    let mut master = Master::new(cfg, Box::new(motion));
    master.set_unattended(true);
    let sent = std::cell::RefCell::new(Vec::new());
    let mut ls = Lockstep::new(2, false);
    sent.borrow_mut().extend(emu.power_on(at(0)));
    let start = master.start(at(0));
    sent.borrow_mut().extend_from_slice(&start);
    ls.inject(0, &start);
    let mut running_since = None;
    let mut stopped = false;
    let limit = at(30_000_000);
    while master.phase() != Phase::Stopped {
        let cycles = master.stats().cycles;
        if master.phase() == Phase::Running && running_since.is_none() {
            running_since = Some(cycles);
        }
        if let Some(s) = running_since {
            let run = run_us / u64::from(cfg.bus.sync_period_us);
            if !stopped && master.tpdos_due_by().is_none() && cycles >= s + run {
                stopped = true;
                let f = master.command(Command::Stop, ls.now()).unwrap();
                sent.borrow_mut().extend_from_slice(&f);
                ls.inject(0, &f);
            }
        }
        let mut m = Rec {
            inner: &mut master,
            sent: &sent,
        };
        let mut e = Rec {
            inner: &mut emu,
            sent: &sent,
        };
        let mut peers: [&mut dyn Peer; 2] = [&mut m, &mut e];
        assert!(ls.step(&mut peers, limit), "not stopped");
    }
    assert!(master.fault().is_none(), "{:?}", master.fault());
    assert!(running_since.is_some(), "never ran");
    sent.into_inner()
}

fn start_options(cfg: &Config) -> EmulatorOptions {
    let path = build_path(cfg, PathKind::Circle).unwrap();
    EmulatorOptions {
        start_pose: Some(path.sample(0.0).q),
        ..EmulatorOptions::default()
    }
}

/// `urcan emulate --eds config/drive.eds` is `urcan emulate`: the same master, the same frames,
/// every one of them, for a CST controller with the drives' torque loop (`sp`) on the UR5 and
/// a CSP one (`pd-drive`) on the UR10, whose joints are not the ones config/drive.eds was
/// generated for.
#[test]
fn drive_eds_runs_frame_for_frame_as_the_builtin_drive() {
    let file = load(&Path::new(ROOT).join("config/drive.eds"));
    for (preset, kind) in [
        ("ur5", ControllerKind::Sp),
        ("ur10", ControllerKind::PdDrive),
    ] {
        let cfg = Config::preset(preset).unwrap();
        let builtin = Emulator::new(&cfg, start_options(&cfg));
        let from_eds = Emulator::with_dictionaries(&cfg, start_options(&cfg), |_, j, id| {
            drive_from_eds(&file, id, j, &cfg.bus)
        })
        .unwrap();
        let a = closed_loop(&cfg, kind, builtin, 600_000);
        let b = closed_loop(&cfg, kind, from_eds, 600_000);
        let (sa, sb) = (common::split(&a), common::split(&b));
        assert_eq!(
            common::first_diff(&sa.0, &sb.0),
            None,
            "{preset}: master frames"
        );
        assert_eq!(
            common::first_diff(&sa.1, &sb.1),
            None,
            "{preset}: drive frames"
        );
        assert_eq!(a, b, "{preset}");
        let syncs = a.iter().filter(|f| f.id() == 0x080).count();
        assert!(syncs > 300, "{preset}: {syncs} SYNCs");
        println!("{preset} {kind:?}: {} frames identical", a.len());
    }
}

/// A generic CSP-only drive (no joint-torque sensor 0x2000, no torque offset 0x60B2, none of
/// urcan's loop records) emulated from its EDS: configured by SDO as a master would, enabled in
/// CSP over its own RPDO, it reports its position in its TPDO and follows a moving position
/// target with its default gains.
#[test]
fn csp_only_drive_reports_position_and_follows_targets() {
    let cfg = common::ur5();
    for (path, file) in third_party_drives() {
        if file.has(0x2000, 0) || file.has(0x60B2, 0) {
            continue;
        }
        let what = path.display().to_string();
        let start = start_options(&cfg);
        let q0 = start.start_pose.unwrap();
        let mut e = Emulator::with_dictionaries(&cfg, start, |_, j, id| {
            drive_from_eds(&file, id, j, &cfg.bus)
        })
        .unwrap();
        assert!(
            e.notes().iter().any(|n| n.contains("default gains")),
            "{what}: {:?}",
            e.notes()
        );
        let mut t = at(0);
        e.power_on(t);
        let node = 2u8; // joint 2, the shoulder: the one gravity loads most.
        let n16 = u16::from(node);
        // RPDO k: controlword + target position; TPDO k: position actual; both synchronous.
        let k = 0u16;
        let m = |i: u16, s: u8, b: u32| (u32::from(i) << 16) | (u32::from(s) << 8) | b;
        for (comm, map, cob, entries) in [
            (
                0x1400 + k,
                0x1600 + k,
                0x200 + n16,
                vec![m(0x6040, 0, 16), m(0x607A, 0, 32)],
            ),
            (0x1800 + k, 0x1A00 + k, 0x180 + n16, vec![m(0x6064, 0, 32)]),
        ] {
            let tx = comm >= 0x1800;
            let bit30 = if tx { 0x4000_0000 } else { 0 };
            u32w(
                &mut e,
                node,
                comm,
                1,
                0x8000_0000 | bit30 | u32::from(cob),
                t,
            )
            .unwrap();
            download(&mut e, node, comm, 2, &[1], t).unwrap();
            download(&mut e, node, map, 0, &[0], t).unwrap();
            for (s, v) in entries.iter().enumerate() {
                u32w(&mut e, node, map, s as u8 + 1, *v, t).unwrap();
            }
            download(&mut e, node, map, 0, &[entries.len() as u8], t).unwrap();
            u32w(&mut e, node, comm, 1, bit30 | u32::from(cob), t).unwrap();
        }
        // A following error window the EDS gives no default for reads 0 (every error a
        // following error): a master writes it (urcan's `safety.following_error_window_rad`);
        // this test switches it off (0xFFFFFFFF, CiA 402).
        if file.has(0x6065, 0) {
            u32w(&mut e, node, 0x6065, 0, u32::MAX, t).unwrap();
        }
        download(&mut e, node, 0x6060, 0, &[8], t).unwrap();
        e.handle(&common::f(0x000, &[0x01, node]), t);
        let p = e.cycle_period_us();
        let sc = urcan::units::DriveScaling::of_joint(&cfg.joints[1]);
        let mut position = None;
        let cycle = |e: &mut Emulator, t: &mut Monotonic, cw: u16, target: i32| {
            let c = cw.to_le_bytes();
            let x = target.to_le_bytes();
            e.handle(
                &common::f(0x200 + n16, &[c[0], c[1], x[0], x[1], x[2], x[3]]),
                *t,
            );
            let out = e.handle(&common::sync(), *t);
            *t += p;
            e.poll(*t);
            out.iter()
                .find(|f| f.id() == 0x180 + n16)
                .map(|f| i32::from_le_bytes(f.data()[..4].try_into().unwrap()))
        };
        let here = sc.theta_to_counts(q0[1]);
        for cw in [0x06u16, 0x07, 0x0F, 0x0F] {
            position = cycle(&mut e, &mut t, cw, here).or(position);
        }
        let sw = e.node(node).unwrap().od().get_u64(0x6041, 0).unwrap();
        assert_eq!(
            sw & 0x6F,
            0x27,
            "{what}: Operation enabled, statusword 0x{sw:04X}, error code 0x{:04X}",
            e.node(node).unwrap().od().get_u64(0x603F, 0).unwrap_or(0)
        );
        // 0.2 rad in 1 s, then 1 s of hold at the end.
        let cycles = 1_000_000 / p as i64;
        let goal = q0[1] + 0.2;
        let mut last = here;
        for c in 0..2 * cycles {
            let q = q0[1] + 0.2 * (c.min(cycles) as f64 / cycles as f64);
            last = sc.theta_to_counts(q);
            position = cycle(&mut e, &mut t, 0x0F, last).or(position);
        }
        let reported = sc.counts_to_theta(position.expect("TPDO with the position"));
        let theta = e.plant().state().theta[1];
        assert!(
            (theta - goal).abs() < 0.02,
            "{what}: motor angle {theta} rad, target {goal} rad"
        );
        assert!(
            (reported - theta).abs() < 0.01,
            "{what}: the TPDO says {reported} rad, the motor is at {theta} rad"
        );
        assert_eq!(sc.theta_to_counts(goal), last);
        println!(
            "{what}: CSP target {goal:.4} rad, motor {theta:.4} rad, reported {reported:.4} rad"
        );
    }
}

/// No more PDOs than [DeviceInfo] says: urcan's own EDS with NrOfRXPDO=1 and NrOfTXPDO=1 keeps
/// the objects of RPDO2 and TPDO2 (plain storage, said in a note), but the drive neither
/// applies an RPDO2 nor sends a TPDO2.
#[test]
fn no_more_pdos_than_nr_of_pdo() {
    let cfg = common::ur5();
    let text = std::fs::read_to_string(Path::new(ROOT).join("config/drive.eds"))
        .unwrap()
        .replace("NrOfRXPDO=4", "NrOfRXPDO=1")
        .replace("NrOfTXPDO=4", "NrOfTXPDO=1");
    let file = eds::parse(&text, "drive-1pdo.eds").unwrap_or_else(|e| panic!("{e}"));
    let mut e = Emulator::with_dictionaries(&cfg, EmulatorOptions::default(), |_, j, id| {
        drive_from_eds(&file, id, j, &cfg.bus)
    })
    .unwrap();
    let notes = e.notes();
    assert!(
        notes
            .iter()
            .any(|n| n.contains("0x1401") && n.contains("NrOfRXPDO"))
            && notes
                .iter()
                .any(|n| n.contains("0x1801") && n.contains("NrOfTXPDO")),
        "{notes:?}"
    );
    let mut t = at(0);
    e.power_on(t);
    // The objects are there (the master's plan reads them back), the PDOs are not.
    assert_eq!(
        upload(&mut e, 1, 0x1801, 1, t),
        Ok(0x4000_0281u32.to_le_bytes().to_vec())
    );
    e.handle(&common::f(0x000, &[0x01, 0x00]), t);
    let frames = common::run_syncs(&mut e, &mut t, 3);
    assert!(frames.iter().any(|f| f.id() == 0x181), "TPDO1 is served");
    assert!(
        !frames.iter().any(|f| f.id() == 0x281),
        "no TPDO2: {frames:?}"
    );
    // RPDO2 (CSP target) is not applied: 0x607A keeps its default.
    download(&mut e, 1, 0x6060, 0, &[8], t).unwrap();
    e.handle(&common::f(0x301, &[0x34, 0x12, 0, 0, 0, 0]), t);
    common::run_syncs(&mut e, &mut t, 2);
    assert_eq!(upload(&mut e, 1, 0x607A, 0, t), Ok(vec![0, 0, 0, 0]));
    // Through SDO the object takes the value, so only the PDO was missing.
    download(&mut e, 1, 0x607A, 0, &0x1234i32.to_le_bytes(), t).unwrap();
    assert_eq!(
        upload(&mut e, 1, 0x607A, 0, t),
        Ok(0x1234i32.to_le_bytes().to_vec())
    );
}
