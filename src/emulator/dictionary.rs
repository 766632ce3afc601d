//! Where an emulated drive's object dictionary comes from, and what of the emulator's physics
//! it carries.
//!
//! urcan's own drive is [`objects::drive_od`]. The drive does not assume its objects: a
//! [`Node`](super::Node) wires the plant to the CiA 402 objects its dictionary has and to no
//! other, reads its loop parameters from urcan's manufacturer objects only where the dictionary
//! is urcan's ([`DriveDictionary::urcan_objects`]), and serves no more PDOs than the device
//! has. Whatever the emulator does instead for a missing object is said once, in
//! [`DriveDictionary::notes`], for the log.

use crate::canopen::cia402::{objects as o402, ModeOfOperation};
use crate::canopen::eds::{AccessType, Eds, EdsVar, ObjectType};
use crate::canopen::od::comm;
use crate::canopen::od::{Access, DataType, Entry, Object, ObjectDictionary, ObjectKind, Value};
use crate::canopen::pdo::{PdoDirection, PdoMapping};
use crate::canopen::NodeId;
use crate::config::{BusConfig, Joint};
use crate::emulator::{drive_loop, objects};

/// A drive's power-on dictionary and what the emulator serves of it.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveDictionary {
    /// The dictionary at power-on; its defaults are what the NMT resets restore.
    pub od: ObjectDictionary,
    /// The manufacturer area 0x2000–0x5FFF is urcan's (0x1018:1 is [`objects::VENDOR_ID`]):
    /// the joint-torque sensor 0x2000 and the loop records 0x2010, 0x2040, 0x2050 are wired to
    /// the physics. In another vendor's dictionary the same indices mean something else and are
    /// plain storage.
    pub urcan_objects: bool,
    /// Receive PDOs the device has (NrOfRXPDO): RPDO n is served for n up to this.
    pub rx_pdos: u16,
    /// Transmit PDOs the device has (NrOfTXPDO).
    pub tx_pdos: u16,
    /// What the emulator does in place of objects the dictionary lacks, one line each.
    pub notes: Vec<String>,
}

impl DriveDictionary {
    /// urcan's own drive for joint `j` at `node` ([`objects::drive_od`]): every object the
    /// physics uses, four PDOs each way, nothing to say.
    pub fn builtin(j: &Joint, node: NodeId, bus: &BusConfig) -> Self {
        Self {
            od: objects::drive_od(j, node, bus),
            urcan_objects: true,
            rx_pdos: 4,
            tx_pdos: 4,
            notes: Vec::new(),
        }
    }
}

/// Where a device's EDS has them, these entries hold the emulated joint's or bus's value at
/// power-on instead of the EDS's default: the drive is fitted to the joint it moves and the bus
/// it is on, as a commissioning tool would configure it (the values are urcan's own drive's for
/// this joint, node and bus, [`objects::drive_od`], so there is one definition). The plant
/// computes with the config's motor and encoder, so the rated current and torque (the units
/// of the ‰ objects), the torque limit, the quick-stop ramp and the encoder resolution must be
/// the joint's; the cycle period, the heartbeats and the status TPDO's inhibit time are the
/// bus's. A sub of `None` is every sub of the object.
const COMMISSIONED: [(u16, Option<u8>); 8] = [
    (0x1006, Some(0)),
    (0x1016, Some(1)),
    (0x1017, Some(0)),
    (0x1801, Some(3)),
    (o402::MAX_TORQUE, Some(0)),
    (o402::RATED_CURRENT, Some(0)),
    (o402::RATED_TORQUE, Some(0)),
    (o402::QUICK_STOP_DECELERATION, Some(0)),
];

/// urcan's manufacturer entries whose values are the joint's, where the EDS is urcan's: the
/// constants record 0x2020, the CSP gains 0x2040 and the composite loop's nominal stiffness.
const URCAN_COMMISSIONED: [(u16, Option<u8>); 4] = [
    (objects::CONSTANTS, None),
    (objects::POSITION_LOOP, Some(1)),
    (objects::POSITION_LOOP, Some(2)),
    (objects::COMPOSITE_LOOP, Some(4)),
];

/// The CiA 402 position encoder resolution 0x608F (increments per motor revolution) and gear
/// ratio 0x6091 (motor revolutions per shaft revolution), not in urcan's own dictionary: the
/// joint's encoder and gear, where the EDS has them.
const ENCODER_RESOLUTION: u16 = 0x608F;
const GEAR_RATIO: u16 = 0x6091;

/// The standard objects a node's physics and state machine read or write. Where an EDS has one,
/// its entries' data types must be those CiA 301/402 give them (urcan's drive's): a value of
/// another type would not be stored.
const WIRED: [u16; 32] = [
    0x1001,
    0x1003,
    0x1006,
    0x1016,
    0x1017,
    o402::ABORT_CONNECTION_OPTION,
    objects::ERROR_CODE,
    o402::CONTROLWORD,
    o402::STATUSWORD,
    o402::QUICK_STOP_OPTION,
    o402::FAULT_REACTION_OPTION,
    o402::MODES_OF_OPERATION,
    o402::MODES_OF_OPERATION_DISPLAY,
    o402::POSITION_ACTUAL,
    o402::VELOCITY_ACTUAL,
    o402::TARGET_TORQUE,
    o402::MAX_TORQUE,
    o402::RATED_CURRENT,
    o402::RATED_TORQUE,
    o402::TORQUE_ACTUAL,
    o402::CURRENT_ACTUAL,
    objects::TARGET_POSITION,
    o402::QUICK_STOP_DECELERATION,
    objects::TORQUE_OFFSET,
    o402::ADDITIONAL_POSITION,
    objects::TARGET_VELOCITY,
    o402::SUPPORTED_MODES,
    o402::FOLLOWING_ERROR_WINDOW,
    o402::FOLLOWING_ERROR_TIMEOUT,
    o402::SOFTWARE_POSITION_LIMIT,
    o402::MAX_PROFILE_VELOCITY,
    o402::MAX_MOTOR_SPEED,
];

/// The objects the plant's measurements and the drive's set points go through, for the note
/// that says which of them a drive has.
const PHYSICS: [(u16, &str); 8] = [
    (o402::POSITION_ACTUAL, "position actual"),
    (o402::VELOCITY_ACTUAL, "velocity actual"),
    (o402::TORQUE_ACTUAL, "torque actual"),
    (o402::CURRENT_ACTUAL, "current actual"),
    (o402::TARGET_TORQUE, "target torque"),
    (objects::TARGET_POSITION, "target position"),
    (objects::TARGET_VELOCITY, "target velocity"),
    (objects::TORQUE_OFFSET, "torque offset"),
];

fn access(a: AccessType) -> Access {
    match a {
        AccessType::Ro => Access::Ro,
        AccessType::Wo => Access::Wo,
        // rwr / rww only say which PDO direction a master would map them in.
        AccessType::Rw | AccessType::Rwr | AccessType::Rww => Access::Rw,
        AccessType::Const => Access::Const,
    }
}

fn type_name(t: DataType) -> String {
    format!("{t:?}").to_uppercase()
}

/// One entry of the EDS as the dictionary holds it: the default resolved for `node` (or the
/// commissioned value `fitted`), the limits, the access rights, PDOMapping.
fn entry(
    eds: &Eds,
    index: u16,
    sub: u8,
    v: &EdsVar,
    node: u8,
    fitted: Option<&Value>,
) -> Result<Entry, String> {
    let here = || format!("{}:{}: 0x{index:04X}:{sub} ({})", eds.file, v.line, v.name);
    let mut default = v
        .default_value(node)
        .map_err(|e| format!("{}: {e}", here()))?;
    if v.default.is_none() && index == 0x1018 {
        // No DefaultValue for the identity: the one [DeviceInfo] names.
        let d = &eds.device_info;
        let named = match sub {
            1 => d.vendor_number,
            2 => d.product_number,
            3 => d.revision_number,
            _ => None,
        };
        if let (Some(x), Value::Unsigned32(_)) = (named, &default) {
            default = Value::Unsigned32(x);
        }
    }
    let low = v
        .low_value(node)
        .map_err(|e| format!("{}: LowLimit: {e}", here()))?;
    let high = v
        .high_value(node)
        .map_err(|e| format!("{}: HighLimit: {e}", here()))?;
    for (what, l) in [("LowLimit", &low), ("HighLimit", &high)] {
        if l.as_ref()
            .is_some_and(|l| l.data_type() != default.data_type())
        {
            return Err(format!(
                "{}: {what} is not a {}",
                here(),
                type_name(default.data_type())
            ));
        }
    }
    if let Some(f) = fitted {
        if f.data_type() != default.data_type() {
            return Err(format!(
                "{}: is {}; the emulator fits it to the joint as {}",
                here(),
                type_name(default.data_type()),
                type_name(f.data_type())
            ));
        }
        default = f.clone();
    }
    if low.as_ref().is_some_and(|l| &default < l) || high.as_ref().is_some_and(|h| &default > h) {
        return Err(format!(
            "{}: {} {default:?} is outside LowLimit..HighLimit",
            here(),
            if fitted.is_some() {
                "the joint's value"
            } else {
                "DefaultValue"
            }
        ));
    }
    let e = Entry::new(v.name.clone(), access(v.access), default).limits(low, high);
    Ok(if v.pdo_mapping { e.mappable() } else { e })
}

/// The joint's encoder resolution and gear ratio as 0x608F/0x6091 hold them.
fn encoder_and_gear(j: &Joint) -> [(u16, u8, Value); 4] {
    let (num, den) = crate::units::gear_ratio_fraction(j.gear_ratio);
    [
        (ENCODER_RESOLUTION, 1, Value::Unsigned32(j.encoder_counts)),
        (ENCODER_RESOLUTION, 2, Value::Unsigned32(1)),
        (GEAR_RATIO, 1, Value::Unsigned32(num)),
        (GEAR_RATIO, 2, Value::Unsigned32(den)),
    ]
}

/// The dictionary of the drive `eds` describes, at `node`, fitted to joint `j` on `bus`
/// ([`drive_from_eds`] without the rest).
pub fn od_from_eds(
    eds: &Eds,
    node: NodeId,
    j: &Joint,
    bus: &BusConfig,
) -> Result<ObjectDictionary, String> {
    drive_from_eds(eds, node, j, bus).map(|d| d.od)
}

/// The drive `eds` describes, at `node`, moving joint `j` on `bus`: exactly the EDS's objects
/// (VAR, ARRAY, RECORD; DOMAIN and DEFTYPE objects as VARs, DEFSTRUCT as RECORDs; NULL objects
/// hold nothing and are left out, said in a note) with their data types, access rights (rwr and
/// rww are rw), PDOMapping, limits and defaults resolved for the node (`$NODEID`; where 0x1018
/// gives no default, \[DeviceInfo\]'s identity), fitted to the joint and bus where the EDS has the
/// objects in `COMMISSIONED`. Errors name file:line and the object: a default or a limit that
/// does not parse, a default outside its limits, a CiA 301/402 object the physics uses declared
/// with another data type.
pub fn drive_from_eds(
    eds: &Eds,
    node: NodeId,
    j: &Joint,
    bus: &BusConfig,
) -> Result<DriveDictionary, String> {
    let n = node.get();
    let own = objects::drive_od(j, node, bus);
    // urcan's manufacturer objects are wired only in urcan's own EDS.
    let vendor = eds
        .var(0x1018, 1)
        .filter(|v| v.default.is_some())
        .and_then(|v| v.default_value(n).ok())
        .and_then(|v| v.as_u64())
        .or(eds.device_info.vendor_number.map(u64::from));
    let urcan_objects = vendor == Some(u64::from(objects::VENDOR_ID));
    let commissioned = |index: u16, sub: u8| -> Option<Value> {
        let listed = |l: &[(u16, Option<u8>)]| {
            l.iter()
                .any(|&(i, s)| i == index && s.is_none_or(|s| s == sub))
        };
        if listed(&COMMISSIONED) || (urcan_objects && listed(&URCAN_COMMISSIONED)) {
            return own.get(index, sub).ok().cloned();
        }
        encoder_and_gear(j)
            .into_iter()
            .find(|(i, s, _)| (*i, *s) == (index, sub))
            .map(|(_, _, v)| v)
    };
    // What the reader accepted with a warning is said, not passed over.
    let mut notes: Vec<String> = eds
        .warnings
        .iter()
        .map(|w| format!("the EDS was read with a warning: {w}"))
        .collect();
    let mut od = ObjectDictionary::new();
    for (&index, o) in &eds.objects {
        let at = |line: usize| format!("{}:{line}: 0x{index:04X} ({})", eds.file, o.name);
        match o.object_type {
            ObjectType::Null => {
                notes.push(format!(
                    "0x{index:04X} ({}) is a NULL object: no value to serve",
                    o.name
                ));
            }
            ObjectType::Var | ObjectType::Domain | ObjectType::DefType => {
                let v = o
                    .var
                    .as_ref()
                    .ok_or_else(|| format!("{}: a VAR without a value", at(o.line)))?;
                let e = entry(eds, index, 0, v, n, commissioned(index, 0).as_ref())?;
                od.insert(index, Object::var(e));
            }
            ObjectType::Array | ObjectType::Record | ObjectType::DefStruct => {
                let kind = if o.object_type == ObjectType::Array {
                    ObjectKind::Array
                } else {
                    ObjectKind::Record
                };
                let mut sub0 = None;
                let mut subs = Vec::new();
                for (&s, v) in &o.subs {
                    let e = entry(eds, index, s, v, n, commissioned(index, s).as_ref())?;
                    if s == 0 {
                        sub0 = Some(e);
                    } else {
                        subs.push((s, e));
                    }
                }
                od.insert(index, Object::compound(o.name.clone(), kind, sub0, subs));
            }
        }
    }
    // The data types the physics stores with.
    let wired_types = WIRED.iter().copied().chain(
        [
            objects::JOINT_TORQUE,
            objects::TORQUE_LOOP,
            objects::CONSTANTS,
            objects::POSITION_LOOP,
            objects::COMPOSITE_LOOP,
        ]
        .into_iter()
        .filter(|_| urcan_objects),
    );
    for index in wired_types {
        let (Some(theirs), Some(ours)) = (od.object(index), own.object(index)) else {
            continue;
        };
        for s in theirs.sub_indices() {
            let (Some(a), Some(b)) = (theirs.entry(s), ours.entry(s)) else {
                continue;
            };
            if a.data_type() != b.data_type() {
                let line = eds.var(index, s).map_or(0, |v| v.line);
                return Err(format!(
                    "{}:{line}: 0x{index:04X}:{s} ({}) is {}; CiA 402 and the emulator's \
                     physics use {}",
                    eds.file,
                    a.name,
                    type_name(a.data_type()),
                    type_name(b.data_type())
                ));
            }
        }
    }
    let d = &eds.device_info;
    for (dir, base, count) in [
        (PdoDirection::Rx, 0x1400u16, d.nr_of_rx_pdo),
        (PdoDirection::Tx, 0x1800u16, d.nr_of_tx_pdo),
    ] {
        let name = if dir == PdoDirection::Rx {
            "RPDO"
        } else {
            "TPDO"
        };
        for k in 0..0x200u16 {
            let (ci, mi) = (base + k, base + 0x200 + k);
            if od.object(ci).is_none() {
                continue;
            }
            if k >= count {
                notes.push(format!(
                    "0x{ci:04X} is beyond {} {name}s ([DeviceInfo] NrOf{}PDO): plain storage, \
                     no PDO",
                    count,
                    if dir == PdoDirection::Rx { "RX" } else { "TX" }
                ));
                continue;
            }
            let valid = od
                .get_u64(ci, 1)
                .is_ok_and(|c| c & u64::from(comm::COB_ID_INVALID) == 0);
            if !valid {
                continue;
            }
            let checked = PdoMapping::from_od(&od, mi).and_then(|m| m.validate(&od, dir));
            if let Err(e) = checked {
                notes.push(format!(
                    "{name}{} is valid at power-on but its default mapping 0x{mi:04X} is not \
                     ({e}): not served until a master maps it",
                    k + 1
                ));
            }
        }
    }
    let kp = drive_loop::PositionLoopParams::default_for(j.reflected_inertia());
    if !urcan_objects {
        notes.push(format!(
            "the manufacturer objects are not urcan's (vendor {}): plain storage; no joint-torque \
             sensor, no torque loop; CSP runs the joint's default gains Kp = {:.0} N*m/rad, \
             Kd = {:.1} N*m*s/rad",
            vendor.map_or("unknown".to_string(), |v| format!("0x{v:08X}")),
            kp.kp,
            kp.kd
        ));
    } else {
        if od.object(objects::POSITION_LOOP).is_none() {
            notes.push(format!(
                "no 0x2040: CSP runs the joint's default gains Kp = {:.0} N*m/rad, \
                 Kd = {:.1} N*m*s/rad",
                kp.kp, kp.kd
            ));
        }
        if od.object(objects::JOINT_TORQUE).is_none() {
            notes.push("no 0x2000: no joint-torque sensor".to_string());
        }
    }
    let (have, lack): (Vec<_>, Vec<_>) = PHYSICS.iter().partition(|(i, _)| od.object(*i).is_some());
    if !lack.is_empty() {
        let list = |v: &[&(u16, &str)]| {
            v.iter()
                .map(|(i, n)| format!("0x{i:04X} {n}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        notes.push(format!(
            "the physics is wired to {}; the EDS has no {}",
            if have.is_empty() {
                "nothing".to_string()
            } else {
                list(&have)
            },
            list(&lack)
        ));
    }
    if od.object(o402::MAX_TORQUE).is_none() {
        notes.push(format!(
            "no 0x6072: the drive limits its torque to the joint's {} N*m",
            j.torque_limit
        ));
    }
    match od.get_u64(o402::SUPPORTED_MODES, 0) {
        Err(_) => notes.push(
            "no 0x6502: 0x6060 takes the modes the emulator runs (CSP, CSV, CST)".to_string(),
        ),
        Ok(m) => {
            let others = m as u32 & !objects::SUPPORTED_MODES;
            if others != 0 {
                let modes: Vec<String> = (1..=32i8)
                    .filter(|b| others & (1 << (b - 1)) != 0)
                    .map(|b| format!("{b} ({:?})", ModeOfOperation::from_i8(b)))
                    .collect();
                notes.push(format!(
                    "0x6502 lists mode(s) {} the emulator has no loop for: in them the motor \
                     is not powered",
                    modes.join(", ")
                ));
            }
        }
    }
    Ok(DriveDictionary {
        od,
        urcan_objects,
        rx_pdos: d.nr_of_rx_pdo,
        tx_pdos: d.nr_of_tx_pdo,
        notes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::canopen::eds::parse;
    use crate::config::Config;

    /// A small drive: a device type, a statusword and the objects in `body` (listed in
    /// [OptionalObjects] by the caller's `list`).
    fn eds(list: &str, body: &str) -> Eds {
        let text = format!(
            "[FileInfo]\nFileName=t.eds\n\n[DeviceInfo]\nVendorNumber=0x10\nNrOfRXPDO=0\n\
             NrOfTXPDO=0\n\n[MandatoryObjects]\nSupportedObjects=1\n1=0x1000\n\n\
             [1000]\nParameterName=Device type\nObjectType=0x7\nDataType=0x0007\n\
             AccessType=ro\nDefaultValue=0x00020192\n\n{list}\n{body}"
        );
        parse(&text, "t.eds").unwrap_or_else(|e| panic!("{e}"))
    }

    fn build(e: &Eds) -> Result<DriveDictionary, String> {
        let cfg = Config::preset("ur5").unwrap();
        drive_from_eds(e, NodeId::new(1).unwrap(), &cfg.joints[0], &cfg.bus)
    }

    #[test]
    fn a_wired_object_of_another_type_is_refused_naming_file_and_line() {
        let e = eds(
            "[OptionalObjects]\nSupportedObjects=1\n1=0x6064\n",
            "[6064]\nParameterName=Position actual value\nObjectType=0x7\nDataType=0x0003\n\
             AccessType=ro\nPDOMapping=1\n",
        );
        let err = build(&e).unwrap_err();
        assert!(
            err.starts_with("t.eds:24: 0x6064:0")
                && err.contains("INTEGER16")
                && err.contains("INTEGER32"),
            "{err}"
        );
    }

    #[test]
    fn a_default_outside_its_limits_is_refused() {
        let e = eds(
            "[OptionalObjects]\nSupportedObjects=1\n1=0x6065\n",
            "[6065]\nParameterName=Following error window\nObjectType=0x7\nDataType=0x0007\n\
             AccessType=rw\nLowLimit=10\nHighLimit=100\nDefaultValue=5\nPDOMapping=0\n",
        );
        let err = build(&e).unwrap_err();
        assert!(
            err.starts_with("t.eds:24: 0x6065:0") && err.contains("outside"),
            "{err}"
        );
    }

    #[test]
    fn objects_without_physics_are_storage_and_the_notes_say_what_is_missing() {
        let e = eds(
            "[OptionalObjects]\nSupportedObjects=2\n1=0x6041\n2=0x6071\n\
             [ManufacturerObjects]\nSupportedObjects=1\n1=0x2040\n",
            "[6041]\nParameterName=Statusword\nObjectType=0x7\nDataType=0x0006\nAccessType=ro\n\
             PDOMapping=1\n\n\
             [6071]\nParameterName=Target torque\nObjectType=0x7\nDataType=0x0003\nAccessType=rww\n\
             PDOMapping=1\n\n\
             [2040]\nParameterName=Vendor gain\nObjectType=0x7\nDataType=0x0006\nAccessType=rw\n\
             DefaultValue=7\nPDOMapping=0\n",
        );
        let d = build(&e).unwrap();
        assert!(!d.urcan_objects);
        // Another vendor's 0x2040 is kept as the EDS has it, a UNSIGNED16 of 7.
        assert_eq!(d.od.read(0x2040, 0), Ok(vec![7, 0]));
        assert_eq!((d.rx_pdos, d.tx_pdos), (0, 0));
        let notes = d.notes.join("\n");
        for want in [
            "not urcan's (vendor 0x00000010)",
            "default gains",
            "wired to 0x6071 target torque; the EDS has no 0x6064 position actual",
            "no 0x6072",
            "no 0x6502",
        ] {
            assert!(notes.contains(want), "{want}: {notes}");
        }
    }
}
