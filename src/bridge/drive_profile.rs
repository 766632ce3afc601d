//! A drive's profile for one run: the boot plan and the cyclic layout made from what the
//! controller needs and what the drive's EDS offers, decided before the bus is opened.
//!
//! Every SDO access and PDO mapping of the plan ([`super::plan::plan_steps`]) is checked
//! against the drive's objects ([`DriveObjects`], read from its EDS):
//!
//! - an object that exists and is writable is written and read back;
//! - one that is read-only or const is read at boot and compared with what urcan would write
//!   (its EDS default, where given, must already be that value, or the run is refused);
//! - one that is optional for the run and absent (the SYNC period 0x1006, the fault reactions
//!   0x6007/0x605A/0x605E/0x6085, the torque limit 0x6072, the supervision objects, urcan's
//!   loop records when the controller does not use them) is skipped with one note saying what
//!   the run's safety rests on instead;
//! - one the controller needs (0x6040/0x6041/0x6064 and the mode always, 0x6071 in CST,
//!   0x607A in CSP, a joint-torque source for `sp`/`sp-central`/`sp-drive`, 0x2010 for `sp`,
//!   0x2050 for `sp-drive`) refuses the run, naming the controller, the object, the joint and
//!   the EDS file.
//!
//! PDO mappings use only objects with PDOMapping=1, within the drive's PDO count and 8 bytes;
//! where a mapping is not writable its EDS default is used if it carries what the cycle needs.
//! The drive's units (0x608F, 0x6091, 0x6075, 0x6076) are read at boot where the EDS has
//! them and compared with the config. Vendor settings (`[drive] sdo`, `[[joints]] sdo`) are
//! written after urcan's own writes and read back.
//!
//! Pure: the EDS text comes in, a plan comes out (loading the files is [`load_objects`]).

use super::layout::{CycleLayout, ERROR_CODE, TARGET_POSITION, TORQUE_OFFSET};
use super::pdo_map::{COMPOSITE_LOOP, CSP_GAINS, TORQUE_LOOP};
use super::plan::{plan_steps, with_read_back, Check, DriveSetup, SdoStep};
use crate::canopen::cia402::objects as o402;
use crate::canopen::cia402::word::ModeOfOperation;
use crate::canopen::eds::Eds;
use crate::canopen::od::{DataType, Value};
use crate::config::drive::{JointTorqueSource, SdoValue};
use crate::config::Config;
use std::collections::BTreeMap;

/// urcan's own drive (the emulator's dictionary), built in: what a config without
/// `[drive] eds` describes.
pub const URCAN_EDS: &str = include_str!("../../config/drive.eds");
/// The name urcan's built-in EDS goes by in messages.
pub const URCAN_EDS_NAME: &str = "config/drive.eds";
/// urcan's vendor id: an EDS with this VendorNumber is urcan's drive, whose 0x2000 is its
/// joint-torque sensor (0.01 N·m).
pub const URCAN_VENDOR: u32 = super::plan::VENDOR_ID;

/// What the profile needs to know of one object entry.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectEntry {
    /// CiA 301 data type code (0x0007 = UNSIGNED32).
    pub data_type: u16,
    /// The entry can be read.
    pub readable: bool,
    /// The entry can be written.
    pub writable: bool,
    /// PDOMapping=1.
    pub mappable: bool,
    /// Its default value for this node, where the EDS gives one.
    pub default: Option<Value>,
}

/// One drive's objects as its EDS describes them, resolved for its node id.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DriveObjects {
    /// The EDS file, for messages.
    pub file: String,
    /// \[DeviceInfo\] VendorNumber.
    pub vendor: Option<u32>,
    /// \[DeviceInfo\] ProductNumber.
    pub product: Option<u32>,
    /// \[DeviceInfo\] RevisionNumber.
    pub revision: Option<u32>,
    /// NrOfRXPDO (0: not given).
    pub nr_rx_pdo: u16,
    /// NrOfTXPDO (0: not given).
    pub nr_tx_pdo: u16,
    /// Every entry by (index, sub); a VAR is sub 0.
    pub entries: BTreeMap<(u16, u8), ObjectEntry>,
    /// What the EDS reader accepted with a warning (file:line: …), said in the profile's notes.
    pub warnings: Vec<String>,
}

impl DriveObjects {
    /// The entry, if the drive has it.
    pub fn get(&self, index: u16, sub: u8) -> Option<&ObjectEntry> {
        self.entries.get(&(index, sub))
    }

    /// True when the drive has any entry of `index`.
    pub fn has_object(&self, index: u16) -> bool {
        self.entries
            .range((index, 0)..=(index, 255))
            .next()
            .is_some()
    }

    /// The bits an entry occupies in a PDO when it is mappable in that direction (`rx`: the
    /// master writes it, so it must be writable; else readable).
    fn mappable_bits(&self, index: u16, sub: u8, rx: bool) -> Option<u8> {
        let e = self.get(index, sub)?;
        let ok = e.mappable && if rx { e.writable } else { e.readable };
        let bits = DataType::from_code(e.data_type)?.bit_size()?;
        (ok && bits <= 32).then_some(bits as u8)
    }

    fn default_u32(&self, index: u16, sub: u8) -> Option<u32> {
        self.get(index, sub)?.default.as_ref().and_then(value_u32)
    }
}

fn value_u32(v: &Value) -> Option<u32> {
    let b = v.to_bytes();
    (b.len() <= 4).then(|| {
        let mut a = [0u8; 4];
        a[..b.len()].copy_from_slice(&b);
        u32::from_le_bytes(a)
    })
}

/// Why a drive cannot run the chosen controller (or its EDS cannot be used); names the EDS
/// file, the joint and node, and what is missing.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: joint {joint} (node {node}): {message}")]
pub struct ProfileError {
    /// The EDS file.
    pub file: String,
    /// Joint, 1-based.
    pub joint: usize,
    /// Node id.
    pub node: u8,
    /// What is wrong.
    pub message: String,
}

/// One drive's profile for a run.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveProfile {
    /// Joint, 0-based.
    pub joint: usize,
    /// Node id.
    pub node: u8,
    /// The EDS file it was made from.
    pub file: String,
    /// The boot plan (checks, writes, read-backs).
    pub plan: Vec<SdoStep>,
    /// The cyclic layout.
    pub layout: CycleLayout,
    /// One line per optional object the drive lacks: what the run's safety rests on instead.
    pub notes: Vec<String>,
    /// The drive's producer heartbeat time at power-on, ms (its EDS's 0x1017 DefaultValue; 0:
    /// none or not given). Until the boot plan has written 0x1017 the drive beats at this
    /// period (MAB's MD drive: 1000 ms), so the master's watchdog must allow for it then.
    pub power_on_heartbeat_ms: u16,
}

/// PDO mapping entries (index, sub, bits).
type Entries = Vec<(u16, u8, u8)>;

/// Whether an object the plan writes is needed by the run.
enum Need {
    /// The run cannot go without it.
    Required(String),
    /// Skipped when absent, with this note (what the run rests on instead).
    Optional(&'static str, &'static str),
}

/// The note for each optional object (name, what the run rests on without it).
fn optional(index: u16, sub: u8, setup: &DriveSetup) -> Option<(&'static str, &'static str)> {
    Some(match index {
        0x1006 => (
            "communication cycle period",
            "the drive is not told the SYNC period; it follows the SYNCs as they come",
        ),
        0x6007 => (
            "abort connection option",
            "a lost master heartbeat gets the drive's own default reaction; the bridge still \
             watches every drive's heartbeat",
        ),
        0x605A => (
            "quick stop option",
            "a quick stop ends as the drive's default says",
        ),
        0x605E => (
            "fault reaction option",
            "a drive fault gets the drive's default reaction",
        ),
        0x6085 => (
            "quick stop deceleration",
            "the quick stop ramps at the drive's own deceleration",
        ),
        0x6072 => ("max torque", "the torque limit is the bridge's alone"),
        0x6065 => (
            "following error window",
            "following errors are watched by the bridge alone",
        ),
        0x6066 => (
            "following error time out",
            "following errors are watched by the bridge alone",
        ),
        0x607D => (
            "software position limit",
            "the position limits are the bridge's alone",
        ),
        0x607F => (
            "max profile velocity",
            "the speed limit is the bridge's alone",
        ),
        0x6080 => ("max motor speed", "the speed limit is the bridge's alone"),
        CSP_GAINS => (
            "urcan CSP position-loop gains",
            "the drive's own position-loop gains apply (set them with [drive] sdo)",
        ),
        TORQUE_LOOP if setup.torque_loop.is_none() => (
            "urcan joint-torque loop",
            "there is no drive torque loop to switch off",
        ),
        COMPOSITE_LOOP if setup.composite.is_none() => (
            "urcan composite loop",
            "there is no drive composite loop to switch off",
        ),
        // RPDO1 switched off while CSP runs on RPDO2; the TPDO2 event timer.
        0x1400 if sub == 1 && setup.mode == ModeOfOperation::CSP => (
            "RPDO1 COB-ID",
            "RPDO1 stays as the drive has it (the bridge never sends it in CSP)",
        ),
        0x1801 if sub == 5 => (
            "TPDO2 event timer",
            "the status TPDO2 comes on change only: a lost one waits for the next change",
        ),
        0x1801 if sub == 3 => ("TPDO2 inhibit time", "the status TPDO2 has no inhibit time"),
        _ => return None,
    })
}

fn need(index: u16, sub: u8, setup: &DriveSetup) -> Need {
    if let Some((name, note)) = optional(index, sub, setup) {
        return Need::Optional(name, note);
    }
    Need::Required(match index {
        0x6060 => "modes of operation 0x6060".into(),
        0x1017 => {
            "the heartbeat producer 0x1017 (the bridge watches every drive's heartbeat)".into()
        }
        0x1016 => "the heartbeat consumer 0x1016 (a drive must notice a lost master)".into(),
        TORQUE_LOOP => "urcan's joint-torque loop 0x2010".into(),
        COMPOSITE_LOOP => "urcan's composite (eq. 17) loop 0x2050".into(),
        0x1400..=0x1BFF => format!("PDO parameter 0x{index:04X}:{sub:02X}"),
        _ => format!("0x{index:04X}:{sub:02X}"),
    })
}

/// The joint-torque source of joint `j`: the config's, else urcan's 0x2000 on urcan's own
/// drive (its EDS's VendorNumber), else none.
pub fn torque_source(cfg: &Config, objs: &DriveObjects) -> Option<(u16, u8, f64)> {
    match &cfg.drive.joint_torque {
        Some(s) => s.object(),
        None if objs.vendor == Some(URCAN_VENDOR) => JointTorqueSource::URCAN.object(),
        None => None,
    }
}

/// True for the controllers whose law uses the joint torque.
fn needs_joint_torque(setup: &DriveSetup) -> bool {
    use crate::config::control::ControllerKind as K;
    matches!(setup.kind, Some(K::Sp | K::SpCentral | K::SpDrive))
}

struct Ctx<'a> {
    objs: &'a DriveObjects,
    setup: &'a DriveSetup,
    joint: usize,
    node: u8,
}

impl Ctx<'_> {
    fn refuse(&self, message: String) -> ProfileError {
        ProfileError {
            file: self.objs.file.clone(),
            joint: self.joint + 1,
            node: self.node,
            message,
        }
    }

    fn needs(&self, what: &str) -> ProfileError {
        self.refuse(format!(
            "controller {} needs {what}; the drive's EDS does not offer it",
            self.setup.controller()
        ))
    }

    fn note(&self, text: &str) -> String {
        format!("node {} ({}): {text}", self.node, self.objs.file)
    }

    /// A mapping that is the drive's default (its mapping parameters are not writable).
    fn fixed_mapping(&self, mapping: u16) -> Option<Vec<(u16, u8, u8)>> {
        let writable = (0..=8u8).all(|s| self.objs.get(mapping, s).is_none_or(|e| e.writable))
            && self.objs.get(mapping, 0).is_some();
        if writable {
            return None;
        }
        let n = self.objs.default_u32(mapping, 0).unwrap_or(0).min(8) as u8;
        Some(
            (1..=n)
                .map(|s| {
                    let v = self.objs.default_u32(mapping, s).unwrap_or(0);
                    ((v >> 16) as u16, (v >> 8) as u8, v as u8)
                })
                .collect(),
        )
    }

    fn has_pdo(&self, comm: u16, mapping: u16, n: u16, count: u16) -> bool {
        (count == 0 || n <= count)
            && self.objs.get(comm, 1).is_some()
            && self.objs.get(mapping, 0).is_some()
    }
}

/// Picks the RPDO: CST → RPDO1 (controlword, target torque); CSP → RPDO2 where the drive has
/// it, else RPDO1 (controlword, target position, torque offset where mappable).
fn choose_rx(c: &Ctx, notes: &mut Vec<String>) -> Result<(u8, Entries), ProfileError> {
    let csp = c.setup.mode == ModeOfOperation::CSP;
    let nr = c.objs.nr_rx_pdo;
    let pdo = if csp && c.has_pdo(0x1401, 0x1601, 2, nr) {
        2
    } else if c.has_pdo(0x1400, 0x1600, 1, nr) {
        1
    } else {
        return Err(c.needs("an RPDO (0x1400/0x1600)"));
    };
    let mapping = 0x1600 + u16::from(pdo) - 1;
    let target = if csp {
        (TARGET_POSITION, "target position 0x607A (CSP)", 32)
    } else {
        (o402::TARGET_TORQUE, "target torque 0x6071 (CST)", 16)
    };
    if let Some(entries) = c.fixed_mapping(mapping) {
        // Every object of a fixed RPDO is written each cycle: only those the bridge fills.
        for &(i, s, _) in &entries {
            if ![o402::CONTROLWORD, target.0, TORQUE_OFFSET].contains(&i) {
                return Err(c.refuse(format!(
                    "RPDO{pdo}'s mapping is fixed (0x{mapping:04X} not writable) and carries \
                     0x{i:04X}:{s:02X}, which the bridge does not command"
                )));
            }
        }
        for (i, what) in [
            (o402::CONTROLWORD, "the controlword 0x6040"),
            (target.0, target.1),
        ] {
            if !entries.iter().any(|e| e.0 == i) {
                return Err(c.needs(&format!(
                    "{what} in RPDO{pdo} (its mapping 0x{mapping:04X} is fixed without it)"
                )));
            }
        }
        return Ok((pdo, entries));
    }
    let mut entries = Vec::new();
    for (i, what, bits) in [
        (o402::CONTROLWORD, "the controlword 0x6040", 16),
        (target.0, target.1, target.2),
    ] {
        match c.objs.mappable_bits(i, 0, true) {
            Some(b) if b == bits => entries.push((i, 0, b)),
            _ => return Err(c.needs(&format!("{what}, mappable into an RPDO"))),
        }
    }
    if csp {
        match c.objs.mappable_bits(TORQUE_OFFSET, 0, true) {
            Some(16) => entries.push((TORQUE_OFFSET, 0, 16)),
            _ => notes.push(c.note(
                "no mappable torque offset 0x60B2: position targets only, no gravity \
                 feed-forward reaches the drive (its position loop carries the load alone)",
            )),
        }
    }
    Ok((pdo, entries))
}

/// The measurement TPDO1: position always; current (or torque actual), the joint-torque
/// source and velocity where the drive has them and they fit in 8 bytes.
fn choose_tx(
    c: &Ctx,
    torque: Option<(u16, u8, f64)>,
    notes: &mut Vec<String>,
) -> Result<Vec<(u16, u8, u8)>, ProfileError> {
    if !c.has_pdo(0x1800, 0x1A00, 1, c.objs.nr_tx_pdo) {
        return Err(c.needs("TPDO1 (0x1800/0x1A00) for the measurements"));
    }
    if let Some(entries) = c.fixed_mapping(0x1A00) {
        if !entries
            .iter()
            .any(|e| (e.0, e.1, e.2) == (o402::POSITION_ACTUAL, 0, 32))
        {
            return Err(c.needs(
                "position actual 0x6064 in TPDO1 (its mapping 0x1A00 is fixed without it)",
            ));
        }
        return Ok(entries);
    }
    if c.objs.mappable_bits(o402::POSITION_ACTUAL, 0, false) != Some(32) {
        return Err(c.needs("position actual 0x6064, mappable into a TPDO"));
    }
    let mut bits = 32u32;
    let mut current = None;
    for i in [o402::CURRENT_ACTUAL, o402::TORQUE_ACTUAL] {
        if c.objs.mappable_bits(i, 0, false) == Some(16) {
            current = Some((i, 0u8, 16u8));
            break;
        }
    }
    // The joint torque before current: the controllers that use it cannot go without it.
    let mut joint = None;
    if let Some((i, s, _)) = torque {
        match c.objs.mappable_bits(i, s, false) {
            Some(b @ (8 | 16 | 32)) if is_signed(c.objs.get(i, s)) => {
                joint = Some((i, s, b));
                bits += u32::from(b);
            }
            _ if needs_joint_torque(c.setup) => {
                return Err(c.needs(&format!(
                    "a joint-torque source: 0x{i:04X}:{s:02X} ([drive] joint_torque) is not a \
                     mappable signed integer"
                )))
            }
            _ => notes.push(c.note(&format!(
                "no mappable joint torque 0x{i:04X}:{s:02X}: link angle = motor angle"
            ))),
        }
    } else if needs_joint_torque(c.setup) {
        return Err(c.needs("a joint-torque source ([drive] joint_torque = { index, sub, scale })"));
    } else {
        notes.push(c.note("no joint-torque sensor: link angle = motor angle"));
    }
    if current.is_some() && bits + 16 <= 64 {
        bits += 16;
    } else {
        if current.is_some() {
            notes.push(c.note("no room for current in TPDO1: motor torque is not measured"));
        } else {
            notes.push(c.note(
                "no mappable current 0x6078 or torque actual 0x6077: motor torque is not \
                 measured",
            ));
        }
        current = None;
    }
    let velocity = (c.objs.mappable_bits(o402::VELOCITY_ACTUAL, 0, false) == Some(32)
        && bits + 32 <= 64)
        .then_some((o402::VELOCITY_ACTUAL, 0u8, 32u8));
    let mut entries = vec![(o402::POSITION_ACTUAL, 0, 32)];
    entries.extend(current);
    entries.extend(joint);
    entries.extend(velocity);
    Ok(entries)
}

fn is_signed(e: Option<&ObjectEntry>) -> bool {
    e.is_some_and(|e| matches!(e.data_type, 0x0002..=0x0004))
}

/// The status TPDO2: statusword always, mode display and error code where mappable.
fn choose_status(c: &Ctx) -> Result<Vec<(u16, u8, u8)>, ProfileError> {
    if !c.has_pdo(0x1801, 0x1A01, 2, c.objs.nr_tx_pdo) {
        return Err(c.needs("TPDO2 (0x1801/0x1A01) for the statusword"));
    }
    if let Some(entries) = c.fixed_mapping(0x1A01) {
        if !entries.iter().any(|e| e.0 == o402::STATUSWORD) {
            return Err(
                c.needs("the statusword 0x6041 in TPDO2 (its mapping 0x1A01 is fixed without it)")
            );
        }
        return Ok(entries);
    }
    if c.objs.mappable_bits(o402::STATUSWORD, 0, false) != Some(16) {
        return Err(c.needs("the statusword 0x6041, mappable into a TPDO"));
    }
    let mut entries = vec![(o402::STATUSWORD, 0, 16)];
    for (i, b) in [(o402::MODES_OF_OPERATION_DISPLAY, 8), (ERROR_CODE, 16)] {
        if c.objs.mappable_bits(i, 0, false) == Some(b) {
            entries.push((i, 0, b));
        }
    }
    Ok(entries)
}

/// True for urcan's own drive (its EDS's VendorNumber and ProductNumber): the emulated drive,
/// whose units (0x6075, 0x6076) and revision are built from the same config and program, so
/// reading them proves nothing, and whose boot stays the one the recorded fuzz seeds, frame-loss
/// campaigns and wire comparisons were made on.
fn is_urcans_drive(objs: &DriveObjects) -> bool {
    objs.vendor == Some(URCAN_VENDOR) && objs.product == Some(super::plan::PRODUCT_CODE)
}

/// The 0x1018 checks of the boot plan: [`super::identity`]'s expectation for this drive (on
/// urcan's own drive the revision only where the config names one).
pub fn identity_checks(
    cfg: &Config,
    j: usize,
    objs: &DriveObjects,
) -> Vec<(u8, &'static str, u32)> {
    let revision = if is_urcans_drive(objs) {
        None
    } else {
        objs.revision
    };
    let id = super::identity::expected_from(cfg, j, objs.vendor, objs.product, revision);
    [
        (1, "vendor id", id.vendor),
        (2, "product code", id.product),
        (3, "revision number", id.revision),
        (4, "serial number", id.serial),
    ]
    .into_iter()
    .filter_map(|(s, w, v)| v.map(|v| (s, w, v)))
    .collect()
}

/// An EDS whose \[DeviceInfo\] names one identity and whose 0x1018 DefaultValue another (a
/// file exported from an editor with its placeholders left in, as real drives' EDS files are)
/// does not say which one the drive reports. The boot would check \[DeviceInfo\]'s and fail
/// on the bus at the first drive; refused here, before the bus is opened, naming both values
/// and the config key that settles it, unless the config already names that entry.
pub fn identity_consistent(cfg: &Config, objs: &DriveObjects) -> Result<(), String> {
    let d = &cfg.drive;
    for (sub, key, what, info, named) in [
        (1, "VendorNumber", "vendor_id", objs.vendor, d.vendor_id),
        (
            2,
            "ProductNumber",
            "product_code",
            objs.product,
            d.product_code,
        ),
        (3, "RevisionNumber", "revision", objs.revision, d.revision),
    ] {
        let (Some(info), None) = (info, named) else {
            continue;
        };
        if let Some(default) = objs.default_u32(0x1018, sub).filter(|d| *d != info) {
            return Err(format!(
                "the EDS contradicts itself: [DeviceInfo] {key} = 0x{info:08X}, its \
                 0x1018:{sub:02X} DefaultValue = 0x{default:08X}; which one the drive reports \
                 is unknown: name it with [drive] {what} (`urcan scan` reads it from the drive)"
            ));
        }
    }
    Ok(())
}

/// The unit checks: 0x608F (encoder increments per motor revolutions), 0x6091 (gear ratio,
/// motor per shaft revolutions), 0x6075, 0x6076 (rated current mA, torque mN·m), each where the
/// EDS has it, read at boot and compared with what the config gives.
fn unit_checks(
    cfg: &Config,
    j: usize,
    objs: &DriveObjects,
    notes: &mut Vec<String>,
    c: &Ctx,
) -> Vec<SdoStep> {
    let joint = &cfg.joints[j];
    let s = crate::units::DriveScaling::of_joint(joint);
    let mut v = Vec::new();
    let mut push = |index: u16, sub: u8, what: &'static str, expected: u32, key: &'static str| {
        if objs.get(index, sub).is_some_and(|e| e.readable) {
            v.push(SdoStep::Check {
                index,
                sub,
                what,
                check: Check::Config { expected, key },
            });
        }
    };
    push(
        0x608F,
        1,
        "encoder increments",
        joint.encoder_counts,
        "encoder_counts",
    );
    push(
        0x608F,
        2,
        "motor revolutions",
        1,
        "encoder_counts (per 1 revolution)",
    );
    push(
        0x6075,
        0,
        "motor rated current",
        s.rated_current_milliamps(),
        "rated_current (mA)",
    );
    push(
        0x6076,
        0,
        "motor rated torque",
        s.rated_torque_millinewton_metres(),
        "rated_torque (mN*m)",
    );
    // The gear ratio as motor revolutions (sub 1) over shaft revolutions (sub 2), in
    // whatever whole numbers the drive keeps it: sub 1 is read first, sub 2's check divides.
    let readable = |sub| objs.get(0x6091, sub).is_some_and(|e| e.readable);
    if readable(1) && readable(2) {
        v.push(SdoStep::Check {
            index: 0x6091,
            sub: 1,
            what: "motor revolutions",
            check: Check::Numerator,
        });
        v.push(SdoStep::Check {
            index: 0x6091,
            sub: 2,
            what: "shaft revolutions",
            check: Check::Ratio {
                expected: joint.gear_ratio,
                key: "gear_ratio (motor revolutions per shaft revolution)",
            },
        });
    } else if objs.has_object(0x6091) {
        notes.push(c.note(
            "0x6091 lacks a readable motor or shaft revolutions entry: the gear ratio is not \
             compared",
        ));
    }
    v
}

/// A vendor setting's bytes, typed by the object's DataType.
fn setting_bytes(value: &SdoValue, data_type: u16) -> Result<Vec<u8>, String> {
    let ty = DataType::from_code(data_type).ok_or_else(|| {
        format!("the EDS gives data type 0x{data_type:04X}, which urcan cannot write")
    })?;
    let int = |v: &SdoValue| match v {
        SdoValue::Integer(i) => Ok(*i),
        other => Err(format!("{other} is not an integer, the object is {ty:?}")),
    };
    let range = |i: i64, lo: i64, hi: i64| {
        if (lo..=hi).contains(&i) {
            Ok(i)
        } else {
            Err(format!("{i} is outside {ty:?} ({lo}..={hi})"))
        }
    };
    Ok(match ty {
        DataType::Boolean => vec![range(int(value)?, 0, 1)? as u8],
        DataType::Integer8 => (range(int(value)?, i8::MIN.into(), i8::MAX.into())? as i8)
            .to_le_bytes()
            .to_vec(),
        DataType::Integer16 => (range(int(value)?, i16::MIN.into(), i16::MAX.into())? as i16)
            .to_le_bytes()
            .to_vec(),
        DataType::Integer32 => (range(int(value)?, i32::MIN.into(), i32::MAX.into())? as i32)
            .to_le_bytes()
            .to_vec(),
        DataType::Integer64 => int(value)?.to_le_bytes().to_vec(),
        DataType::Unsigned8 => (range(int(value)?, 0, u8::MAX.into())? as u8)
            .to_le_bytes()
            .to_vec(),
        DataType::Unsigned16 => (range(int(value)?, 0, u16::MAX.into())? as u16)
            .to_le_bytes()
            .to_vec(),
        DataType::Unsigned32 => (range(int(value)?, 0, u32::MAX.into())? as u32)
            .to_le_bytes()
            .to_vec(),
        DataType::Unsigned64 => (range(int(value)?, 0, i64::MAX)? as u64)
            .to_le_bytes()
            .to_vec(),
        DataType::Real32 | DataType::Real64 => {
            let x = match value {
                SdoValue::Integer(i) => *i as f64,
                SdoValue::Real(x) => *x,
                other => return Err(format!("{other} is not a number, the object is {ty:?}")),
            };
            if ty == DataType::Real32 {
                (x as f32).to_le_bytes().to_vec()
            } else {
                x.to_le_bytes().to_vec()
            }
        }
        DataType::VisibleString | DataType::OctetString => match value {
            SdoValue::Text(s) => s.as_bytes().to_vec(),
            other => return Err(format!("{other} is not a string, the object is {ty:?}")),
        },
        DataType::Domain => return Err("a DOMAIN cannot be set from the config".into()),
    })
}

/// The profile of joint `j`'s drive for `setup` on the drive `objs` describes.
pub fn profile(
    cfg: &Config,
    j: usize,
    setup: &DriveSetup,
    objs: &DriveObjects,
) -> Result<DriveProfile, ProfileError> {
    let node = cfg.joints[j].node_id;
    let c = Ctx {
        objs,
        setup,
        joint: j,
        node,
    };
    let mut notes: Vec<String> = objs
        .warnings
        .iter()
        .map(|w| c.note(&format!("the EDS was read with a warning: {w}")))
        .collect();
    for (i, what) in [
        (0x1000, "the device type 0x1000"),
        (o402::MODES_OF_OPERATION, "modes of operation 0x6060"),
    ] {
        if objs.get(i, 0).is_none() {
            return Err(c.needs(what));
        }
    }
    // The mode the controller needs must be among the drive's supported modes (bit mode − 1).
    if let Some(modes) = objs.default_u32(o402::SUPPORTED_MODES, 0) {
        let bit = 1u32 << (setup.mode as u32 - 1);
        if modes & bit == 0 {
            let name = if setup.mode == ModeOfOperation::CSP {
                "CSP"
            } else {
                "CST"
            };
            return Err(c.refuse(format!(
                "controller {} needs mode {name} ({}); the drive's supported modes 0x6502 = \
                 0x{modes:08X} do not include it",
                setup.controller(),
                setup.mode
            )));
        }
    }
    let torque = torque_source(cfg, objs);
    let (rx_pdo, rx) = choose_rx(&c, &mut notes)?;
    let tx = choose_tx(&c, torque, &mut notes)?;
    let status = choose_status(&c)?;
    let layout = CycleLayout::from_entries(rx_pdo, rx, tx, status, torque)
        .ok_or_else(|| c.refuse("the chosen PDO mappings lack a mandatory object".into()))?;
    if needs_joint_torque(setup) && layout.tx.joint_torque.is_none() {
        return Err(c.needs("a joint-torque source in TPDO1"));
    }
    for (name, len) in [
        ("RPDO", layout.rx.len),
        ("TPDO1", layout.tx.len),
        ("TPDO2", layout.status.len),
    ] {
        if len > 8 {
            return Err(c.refuse(format!("its {name} mapping is {len} bytes, more than 8")));
        }
    }
    identity_consistent(cfg, objs).map_err(|m| c.refuse(m))?;
    let identity = identity_checks(cfg, j, objs);
    let wishes = plan_steps(cfg, j, setup, &layout, &identity);
    let mut steps = Vec::new();
    // Read-only objects: the final value urcan would write, compared at the end.
    let mut read_only: Vec<(u16, u8, Vec<u8>)> = Vec::new();
    let mut noted: Vec<u16> = Vec::new();
    for step in wishes {
        match step {
            SdoStep::Check { index, sub, .. } => {
                if objs.get(index, sub).is_some_and(|e| e.readable) || index == 0x1000 {
                    steps.push(step);
                } else {
                    notes.push(c.note(&format!(
                        "0x{index:04X}:{sub:02X} is not readable: its identity value is not checked"
                    )));
                }
            }
            SdoStep::Write { index, sub, data } => match objs.get(index, sub) {
                Some(e) => {
                    if let Some(n) = DataType::from_code(e.data_type).and_then(DataType::byte_size)
                    {
                        if n != data.len() {
                            return Err(c.refuse(format!(
                                "0x{index:04X}:{sub:02X} is {n} bytes in the EDS, urcan writes {}",
                                data.len()
                            )));
                        }
                    }
                    if e.writable {
                        steps.push(SdoStep::Write { index, sub, data });
                    } else {
                        match read_only.iter_mut().find(|r| (r.0, r.1) == (index, sub)) {
                            Some(r) => r.2 = data,
                            None => read_only.push((index, sub, data)),
                        }
                    }
                }
                None => match need(index, sub, setup) {
                    Need::Required(what) => return Err(c.needs(&what)),
                    Need::Optional(name, note) => {
                        if !noted.contains(&index) {
                            noted.push(index);
                            notes.push(format!(
                                "no 0x{index:04X} ({name}) on node {node} ({}): {note}",
                                objs.file
                            ));
                        }
                    }
                },
            },
            SdoStep::Verify { .. } => steps.push(step),
        }
    }
    // The units, right after the identity: a wrong scale is refused before anything is written.
    let at = steps
        .iter()
        .position(|s| !matches!(s, SdoStep::Check { .. }))
        .unwrap_or(steps.len());
    let units = if is_urcans_drive(objs) {
        Vec::new()
    } else {
        unit_checks(cfg, j, objs, &mut notes, &c)
    };
    steps.splice(at..at, units);
    steps.extend(unused_pdos_off(objs, node, &mut notes));
    // Vendor settings, after urcan's own writes.
    let settings = cfg
        .drive
        .sdo
        .iter()
        .enumerate()
        .map(|(i, s)| (format!("drive.sdo[{i}]"), s))
        .chain(
            cfg.joints[j]
                .sdo
                .iter()
                .enumerate()
                .map(|(i, s)| (format!("joints[{j}].sdo[{i}]"), s)),
        );
    for (key, s) in settings {
        let obj = format!("0x{:04X}:{:02X}", s.index, s.sub);
        let e = objs
            .get(s.index, s.sub)
            .ok_or_else(|| c.refuse(format!("{key}: the EDS has no {obj}")))?;
        if !e.writable {
            return Err(c.refuse(format!("{key}: {obj} is not writable in the EDS")));
        }
        let data = setting_bytes(&s.value, e.data_type)
            .map_err(|m| c.refuse(format!("{key}: {obj}: {m}")))?;
        steps.push(SdoStep::Write {
            index: s.index,
            sub: s.sub,
            data,
        });
    }
    let mut plan = with_read_back(steps);
    for (index, sub, data) in read_only {
        let e = objs.get(index, sub).expect("found above");
        if let Some(d) = &e.default {
            let have = d.to_bytes();
            if have != data {
                return Err(c.refuse(format!(
                    "0x{index:04X}:{sub:02X} is read-only in the EDS with {}, urcan needs {}",
                    hex(&have),
                    hex(&data)
                )));
            }
        }
        if data.len() > 4 || !e.readable {
            return Err(c.refuse(format!(
                "0x{index:04X}:{sub:02X} is read-only and cannot be compared at boot"
            )));
        }
        let mut a = [0u8; 4];
        a[..data.len()].copy_from_slice(&data);
        plan.push(SdoStep::Check {
            index,
            sub,
            what: "read-only: must hold what urcan would write",
            check: Check::Equals(u32::from_le_bytes(a)),
        });
    }
    Ok(DriveProfile {
        joint: j,
        node,
        file: objs.file.clone(),
        plan,
        layout,
        notes,
        power_on_heartbeat_ms: objs
            .default_u32(0x1017, 0)
            .map_or(0, |v| v.min(u32::from(u16::MAX)) as u16),
    })
}

/// Switches off every PDO beyond the two TPDOs and two RPDOs urcan's cycle uses that the drive
/// has valid at power-on. A third-party EDS often leaves TPDO3/4 on, synchronous or by event:
/// each would put frames on the bus that nothing reads — foreign to the master, counted as bus
/// conditions, load the budget did not plan for. A valid RPDO3/4 is worse: the drive applies
/// any frame with its COB-ID to what it maps, often the controlword and a target (MAB's MD
/// drives map them at COB-ID 0x400 and 0x500 on every node, no `$NODEID`), so a frame urcan
/// never sent could move a joint. CiA 301 switches a PDO off by bit 31 of its COB-ID (0x14xx:01,
/// 0x18xx:01); a TPDO's also gets bit 30 (no RTR), which every device accepts and one without
/// RTR requires (urcan's emulated drives abort a TPDO COB-ID without it: 0x06090030). One whose
/// COB-ID is read-only stays on, with a note saying so. urcan's own drive has its RPDO3/4 off and
/// two TPDOs, so its plan is unchanged.
fn unused_pdos_off(objs: &DriveObjects, node: u8, notes: &mut Vec<String>) -> Vec<SdoStep> {
    let mut v = Vec::new();
    for (kind, first, base, off) in [
        ("RPDO", 0x1402u16, 0x1400u16, 0x8000_0000u32),
        ("TPDO", 0x1802, 0x1800, 0xC000_0000),
    ] {
        for comm in first..=base + 0x1FF {
            let Some(e) = objs.get(comm, 1) else {
                continue;
            };
            let Some(cob) = e.default.as_ref().and_then(value_u32) else {
                continue;
            };
            if cob & 0x8000_0000 != 0 {
                continue;
            }
            let pdo = comm - base + 1;
            if e.writable {
                v.push(SdoStep::Write {
                    index: comm,
                    sub: 1,
                    data: (cob | off).to_le_bytes().to_vec(),
                });
            } else {
                let what = if kind == "RPDO" {
                    "frames with it reach what it maps"
                } else {
                    "its frames are not urcan's"
                };
                notes.push(format!(
                    "{kind}{pdo} of node {node} ({}) is valid at power-on and its COB-ID \
                     0x{comm:04X}:01 is read-only: it stays on, {what} (COB-ID 0x{:03X})",
                    objs.file,
                    cob & 0x7FF
                ));
            }
        }
    }
    v
}

fn hex(b: &[u8]) -> String {
    let mut a = [0u8; 8];
    let n = b.len().min(8);
    a[..n].copy_from_slice(&b[..n]);
    format!("0x{:0w$X}", u64::from_le_bytes(a), w = 2 * n.max(1))
}

impl DriveProfile {
    /// urcan's own drive as the emulator serves it: [`super::plan::plan`] and the fixed PDO set
    /// of [`super::pdo_map`], without consulting an EDS (what the master falls back to when a
    /// profile was refused, so that it can still be built and report the refusal).
    pub fn urcan(cfg: &Config, j: usize, setup: &DriveSetup) -> Self {
        Self {
            joint: j,
            node: cfg.joints[j].node_id,
            file: URCAN_EDS_NAME.into(),
            plan: super::plan::plan(cfg, j, setup),
            layout: CycleLayout::urcan(setup.mode == ModeOfOperation::CSP),
            notes: Vec::new(),
            power_on_heartbeat_ms: cfg.bus.drive_heartbeat_ms,
        }
    }
}

/// Every joint's profile for `setup`, from the configuration's EDS files; the first refusal.
pub fn profiles(cfg: &Config, setup: &DriveSetup) -> Result<Vec<DriveProfile>, ProfileError> {
    (0..cfg.joints.len())
        .map(|j| {
            let objs = load_objects(cfg, j)?;
            profile(cfg, j, setup, &objs)
        })
        .collect()
}

/// urcan's built-in EDS, parsed once.
pub fn urcan_eds() -> &'static Eds {
    static EDS: std::sync::OnceLock<Eds> = std::sync::OnceLock::new();
    EDS.get_or_init(|| {
        crate::canopen::eds::parse(URCAN_EDS, URCAN_EDS_NAME)
            .expect("config/drive.eds is generated by urcan and reads (tests/emulator_eds.rs)")
    })
}

/// Joint `j`'s drive's EDS: `[[joints]] eds`, else `[drive] eds`, else urcan's built-in one.
pub fn load_eds(cfg: &Config, j: usize) -> Result<std::borrow::Cow<'static, Eds>, ProfileError> {
    match cfg.joints[j].eds.as_ref().or(cfg.drive.eds.as_ref()) {
        None => Ok(std::borrow::Cow::Borrowed(urcan_eds())),
        Some(p) => crate::canopen::eds::load(p)
            .map(std::borrow::Cow::Owned)
            .map_err(|e| ProfileError {
                file: e.file.clone(),
                joint: j + 1,
                node: cfg.joints[j].node_id,
                message: format!("cannot use the EDS: {e}"),
            }),
    }
}

/// Joint `j`'s drive's objects, from its EDS ([`load_eds`]).
pub fn load_objects(cfg: &Config, j: usize) -> Result<DriveObjects, ProfileError> {
    let eds = load_eds(cfg, j)?;
    Ok(DriveObjects::from_eds(&eds, cfg.joints[j].node_id))
}

impl DriveObjects {
    /// The objects of `eds` for the drive at `node` (its `$NODEID` defaults resolved; a DCF's
    /// ParameterValue where it gives one). A default the reader cannot type (a DOMAIN, a type
    /// urcan has no value for) is left unknown.
    pub fn from_eds(eds: &Eds, node: u8) -> Self {
        let mut entries = BTreeMap::new();
        for (index, o) in &eds.objects {
            let vars = o
                .var
                .iter()
                .map(|v| (0u8, v))
                .chain(o.subs.iter().map(|(s, v)| (*s, v)));
            for (sub, v) in vars {
                let given = v.parameter_value.is_some()
                    || v.default.as_deref().is_some_and(|d| !d.trim().is_empty());
                entries.insert(
                    (*index, sub),
                    ObjectEntry {
                        data_type: v.data_type,
                        readable: v.access.readable(),
                        writable: v.access.writable(),
                        mappable: v.pdo_mapping,
                        default: given.then(|| v.configured_value(node).ok()).flatten(),
                    },
                );
            }
        }
        let d = &eds.device_info;
        Self {
            file: eds.file.clone(),
            vendor: d.vendor_number,
            product: d.product_number,
            revision: d.revision_number,
            nr_rx_pdo: d.nr_of_rx_pdo,
            nr_tx_pdo: d.nr_of_tx_pdo,
            entries,
            warnings: eds.warnings.iter().map(|w| w.to_string()).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::control::ControllerKind;

    fn e(data_type: u16, access: &str, mappable: bool, default: Option<Value>) -> ObjectEntry {
        ObjectEntry {
            data_type,
            readable: access != "wo",
            writable: matches!(access, "rw" | "wo"),
            mappable,
            default,
        }
    }

    /// A CSP-only CiA 402 drive without joint-torque sensor, torque offset, 0x6072, 0x1006,
    /// fault-reaction options but 0x605E (read-only, 2), and none of urcan's objects.
    fn csp_only() -> DriveObjects {
        let mut m = BTreeMap::new();
        let mut add = |i: u16, s: u8, x: ObjectEntry| {
            m.insert((i, s), x);
        };
        add(
            0x1000,
            0,
            e(7, "ro", false, Some(Value::Unsigned32(0x0002_0192))),
        );
        for s in 1..=4 {
            add(0x1018, s, e(7, "ro", false, None));
        }
        add(0x1016, 1, e(7, "rw", false, Some(Value::Unsigned32(0))));
        add(0x1017, 0, e(6, "rw", false, Some(Value::Unsigned16(0))));
        for n in 0..4u16 {
            for (comm, map) in [(0x1400 + n, 0x1600 + n), (0x1800 + n, 0x1A00 + n)] {
                add(comm, 1, e(7, "rw", false, None));
                add(comm, 2, e(5, "rw", false, None));
                if comm >= 0x1800 {
                    add(comm, 3, e(6, "rw", false, None));
                    add(comm, 5, e(6, "rw", false, None));
                }
                add(map, 0, e(5, "rw", false, None));
                for s in 1..=8 {
                    add(map, s, e(7, "rw", false, None));
                }
            }
        }
        add(0x6040, 0, e(6, "rw", true, None));
        add(0x6041, 0, e(6, "ro", true, None));
        add(0x6060, 0, e(2, "rw", false, None));
        add(0x6061, 0, e(2, "ro", true, None));
        add(0x6064, 0, e(4, "ro", true, None));
        add(0x606C, 0, e(4, "ro", true, None));
        add(0x6077, 0, e(3, "ro", true, None));
        add(0x607A, 0, e(4, "rw", true, None));
        add(0x605E, 0, e(3, "ro", false, Some(Value::Integer16(2))));
        add(
            0x6502,
            0,
            e(7, "ro", false, Some(Value::Unsigned32(1 << 7))),
        );
        DriveObjects {
            file: "csp-only.eds".into(),
            vendor: Some(0x0000_1234),
            product: Some(0x0000_0042),
            revision: None,
            nr_rx_pdo: 4,
            nr_tx_pdo: 4,
            entries: m,
            warnings: Vec::new(),
        }
    }

    fn setup(cfg: &Config, kind: ControllerKind) -> DriveSetup {
        use crate::bridge::master::CycleController;
        crate::bridge::motion::Motion::new(cfg, kind, crate::control::Program::Hold).setup()
    }

    #[test]
    fn pd_drive_on_a_csp_only_drive_touches_only_what_it_has() {
        let cfg = Config::preset("ur5").unwrap();
        let objs = csp_only();
        let p = profile(&cfg, 2, &setup(&cfg, ControllerKind::PdDrive), &objs).unwrap();
        // Position targets only, on RPDO2; position and torque actual measured.
        assert_eq!(p.layout.rx.pdo, 2);
        assert_eq!(p.layout.rx_entries, vec![(0x6040, 0, 16), (0x607A, 0, 32)]);
        assert_eq!(p.layout.tx_entries, vec![(0x6064, 0, 32), (0x6077, 0, 16)]);
        assert_eq!(
            p.layout.status_entries,
            vec![(0x6041, 0, 16), (0x6061, 0, 8)]
        );
        assert!(p.layout.tx.joint_torque.is_none());
        for s in &p.plan {
            let (i, sub) = s.object();
            let o = objs
                .get(i, sub)
                .unwrap_or_else(|| panic!("0x{i:04X}:{sub} not in the EDS"));
            match s {
                SdoStep::Write { .. } => assert!(o.writable, "0x{i:04X}:{sub} written"),
                _ => assert!(o.readable),
            }
        }
        // The identity is the EDS's (no revision given there, no serial configured).
        assert!(p.plan.contains(&SdoStep::Check {
            index: 0x1018,
            sub: 1,
            what: "vendor id",
            check: Check::Equals(0x1234)
        }));
        assert!(!p.plan.iter().any(|s| s.object() == (0x1018, 3)));
        // 0x605E is read-only with urcan's value: read and compared, not written.
        assert!(p.plan.contains(&SdoStep::Check {
            index: 0x605E,
            sub: 0,
            what: "read-only: must hold what urcan would write",
            check: Check::Equals(2)
        }));
        // One note per optional object missing, saying what the run rests on.
        for (i, word) in [
            (0x6072u16, "the torque limit is the bridge's alone"),
            (0x1006, "SYNC"),
            (0x6007, "heartbeat"),
            (0x605A, "quick stop"),
            (0x6085, "deceleration"),
            (0x2040, "position-loop gains"),
            (0x2010, "torque loop"),
            (0x2050, "composite"),
        ] {
            let tag = format!("0x{i:04X}");
            let n: Vec<_> = p.notes.iter().filter(|n| n.contains(&tag)).collect();
            assert_eq!(n.len(), 1, "{tag}: {:?}", p.notes);
            assert!(n[0].contains(word) && n[0].contains("node 3"), "{}", n[0]);
        }
        assert!(p
            .notes
            .iter()
            .any(|n| n.contains("0x60B2") && n.contains("no gravity")));
        assert!(p
            .notes
            .iter()
            .any(|n| n.contains("link angle = motor angle")));
    }

    #[test]
    fn a_read_only_object_with_another_value_is_refused_naming_it() {
        let cfg = Config::preset("ur5").unwrap();
        let mut objs = csp_only();
        objs.entries.get_mut(&(0x605E, 0)).unwrap().default = Some(Value::Integer16(1));
        let e = profile(&cfg, 0, &setup(&cfg, ControllerKind::PdDrive), &objs).unwrap_err();
        let t = e.to_string();
        assert!(
            t.contains("0x605E") && t.contains("read-only") && t.contains("csp-only.eds"),
            "{t}"
        );
        assert!(t.contains("joint 1 (node 1)"), "{t}");
    }

    #[test]
    fn controllers_the_drive_cannot_serve_are_refused_naming_what_is_missing() {
        let cfg = Config::preset("ur5").unwrap();
        let objs = csp_only();
        for (kind, missing) in [
            (ControllerKind::Sp, "CST"),
            (ControllerKind::Pd, "CST"),
            (ControllerKind::SpDrive, "joint-torque source"),
        ] {
            let t = profile(&cfg, 1, &setup(&cfg, kind), &objs)
                .unwrap_err()
                .to_string();
            assert!(
                t.contains(&format!("controller {}", kind.name()))
                    && t.contains(missing)
                    && t.contains("joint 2 (node 2)")
                    && t.contains("csp-only.eds"),
                "{kind}: {t}"
            );
        }
        // With CST among the modes but no target torque, `pd` names 0x6071.
        let mut cst = csp_only();
        cst.entries.get_mut(&(0x6502, 0)).unwrap().default = Some(Value::Unsigned32(0x380));
        let t = profile(&cfg, 0, &setup(&cfg, ControllerKind::Pd), &cst)
            .unwrap_err()
            .to_string();
        assert!(t.contains("0x6071") && t.contains("controller pd"), "{t}");
        // With a sensor configured but the torque loop 0x2010 absent, `sp` names 0x2010.
        cst.entries.insert((0x6071, 0), e(3, "rw", true, None));
        cst.entries.insert((0x2000, 0), e(3, "ro", true, None));
        let mut with_sensor = cfg.clone();
        with_sensor.drive.joint_torque = Some(JointTorqueSource::URCAN);
        let t = profile(&with_sensor, 0, &setup(&cfg, ControllerKind::Sp), &cst)
            .unwrap_err()
            .to_string();
        assert!(t.contains("0x2010") && t.contains("controller sp"), "{t}");
        // `pd` on it runs, and maps the configured sensor.
        let p = profile(&with_sensor, 0, &setup(&cfg, ControllerKind::Pd), &cst).unwrap();
        assert_eq!(
            p.layout.tx_entries,
            vec![(0x6064, 0, 32), (0x6077, 0, 16), (0x2000, 0, 16)]
        );
    }

    #[test]
    fn vendor_settings_are_typed_by_the_eds_and_written_after_urcans_own() {
        use crate::config::drive::SdoSetting;
        let mut cfg = Config::preset("ur5").unwrap();
        let mut objs = csp_only();
        objs.entries.insert((0x2345, 1), e(6, "rw", false, None));
        objs.entries.insert((0x2345, 2), e(8, "rw", false, None));
        cfg.drive.sdo = vec![SdoSetting {
            index: 0x2345,
            sub: 1,
            value: SdoValue::Integer(500),
        }];
        cfg.joints[0].sdo = vec![SdoSetting {
            index: 0x2345,
            sub: 2,
            value: SdoValue::Real(0.5),
        }];
        let p = profile(&cfg, 0, &setup(&cfg, ControllerKind::PdDrive), &objs).unwrap();
        let w1 = SdoStep::Write {
            index: 0x2345,
            sub: 1,
            data: 500u16.to_le_bytes().to_vec(),
        };
        let w2 = SdoStep::Write {
            index: 0x2345,
            sub: 2,
            data: 0.5f32.to_le_bytes().to_vec(),
        };
        let (i1, i2) = (
            p.plan.iter().position(|s| *s == w1).unwrap(),
            p.plan.iter().position(|s| *s == w2).unwrap(),
        );
        let last_own = p
            .plan
            .iter()
            .rposition(|s| matches!(s, SdoStep::Write { index: 0x1016, .. }))
            .unwrap();
        let first_verify = p
            .plan
            .iter()
            .position(|s| matches!(s, SdoStep::Verify { .. }))
            .unwrap();
        assert!(i2 < first_verify);
        assert!(last_own < i1 && i1 < i2);
        assert!(p.plan.contains(&SdoStep::Verify {
            index: 0x2345,
            sub: 2,
            data: 0.5f32.to_le_bytes().to_vec()
        }));
        // Out of range for the type, absent, read-only: refused naming the key.
        cfg.drive.sdo[0].value = SdoValue::Integer(70_000);
        let t = profile(&cfg, 0, &setup(&cfg, ControllerKind::PdDrive), &objs)
            .unwrap_err()
            .to_string();
        assert!(t.contains("drive.sdo[0]") && t.contains("70000"), "{t}");
        cfg.drive.sdo[0].index = 0x2346;
        let t = profile(&cfg, 0, &setup(&cfg, ControllerKind::PdDrive), &objs)
            .unwrap_err()
            .to_string();
        assert!(
            t.contains("drive.sdo[0]") && t.contains("no 0x2346:01"),
            "{t}"
        );
        cfg.drive.sdo[0].index = 0x6064;
        cfg.drive.sdo[0].sub = 0;
        let t = profile(&cfg, 0, &setup(&cfg, ControllerKind::PdDrive), &objs)
            .unwrap_err()
            .to_string();
        assert!(t.contains("not writable"), "{t}");
    }

    #[test]
    fn units_are_read_where_the_drive_has_them() {
        let cfg = Config::preset("ur5").unwrap();
        let mut objs = csp_only();
        for (i, s) in [
            (0x608F, 1),
            (0x608F, 2),
            (0x6091, 1),
            (0x6091, 2),
            (0x6075, 0),
        ] {
            objs.entries.insert((i, s), e(7, "ro", false, None));
        }
        let p = profile(&cfg, 0, &setup(&cfg, ControllerKind::PdDrive), &objs).unwrap();
        let j = &cfg.joints[0];
        let check = |index, sub| {
            p.plan.iter().find_map(|s| match s {
                SdoStep::Check {
                    index: i,
                    sub: su,
                    check: Check::Config { expected, .. },
                    ..
                } if *i == index && *su == sub => Some(*expected),
                _ => None,
            })
        };
        assert_eq!(check(0x608F, 1), Some(j.encoder_counts));
        assert_eq!(check(0x608F, 2), Some(1));
        let gear: Vec<_> = p
            .plan
            .iter()
            .filter_map(|s| match s {
                SdoStep::Check {
                    index: 0x6091,
                    sub,
                    check,
                    ..
                } => Some((*sub, *check)),
                _ => None,
            })
            .collect();
        assert_eq!(
            gear,
            vec![
                (1, Check::Numerator),
                (
                    2,
                    Check::Ratio {
                        expected: j.gear_ratio,
                        key: "gear_ratio (motor revolutions per shaft revolution)"
                    }
                )
            ]
        );
        assert_eq!(check(0x6075, 0), Some(8000));
        assert_eq!(check(0x6076, 0), None);
        // Before any write.
        let first_write = p
            .plan
            .iter()
            .position(|s| matches!(s, SdoStep::Write { .. }))
            .unwrap();
        let last_unit = p
            .plan
            .iter()
            .rposition(|s| {
                matches!(
                    s,
                    SdoStep::Check {
                        check: Check::Config { .. },
                        ..
                    }
                )
            })
            .unwrap();
        assert!(last_unit < first_write);
        let m = Check::Config {
            expected: 131072,
            key: "encoder_counts",
        }
        .check(&4096u32.to_le_bytes(), None)
        .unwrap_err();
        assert!(
            m.contains("4096") && m.contains("131072") && m.contains("encoder_counts"),
            "{m}"
        );
    }

    /// 0x6091 is compared as a quotient: any whole numbers giving the config's ratio pass,
    /// a ratio with no small whole-number form (the config's 50.123) is compared too.
    #[test]
    fn the_gear_ratio_is_compared_in_any_whole_numbers() {
        let ratio = |expected: f64, n: u32, d: u32| {
            let c = Check::Ratio {
                expected,
                key: "gear_ratio",
            };
            Check::Numerator.check(&n.to_le_bytes(), None)?;
            c.check(&d.to_le_bytes(), Some(n))
        };
        for (r, n, d) in [
            (101.0, 101, 1),
            (101.0, 202, 2),
            (101.0, 3636, 36),
            (50.5, 101, 2),
            (50.123, 50123, 1000),
            (1.0 / 3.0, 1, 3),
            (4_000_000.0, 4_000_000, 1),
        ] {
            assert_eq!(ratio(r, n, d), Ok(()), "{n}/{d} for {r}");
        }
        let m = ratio(101.0, 100, 1).unwrap_err();
        assert!(m.contains("100/1") && m.contains("101"), "{m}");
        assert!(ratio(50.123, 50, 1).is_err());
        assert!(ratio(101.0, 0, 1).is_err(), "numerator 0");
        assert!(ratio(101.0, 101, 0).is_err(), "denominator 0");
        assert!(Check::Ratio {
            expected: 101.0,
            key: "k"
        }
        .check(&1u32.to_le_bytes(), None)
        .is_err());
    }
}
