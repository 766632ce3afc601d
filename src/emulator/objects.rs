//! The emulated drive's object dictionary: communication area with the default (valid) PDO
//! set (docs/architecture.md, "CANopen map"), the CiA 402 objects, and the manufacturer objects
//! 0x2000–0x2050.
//!
//! `config/drive.eds` is generated from [`drive_od`] (see [`super::eds`]), so the dictionary a
//! master loads from the EDS and the one the emulator serves cannot drift apart.

use crate::canopen::cia402::objects as o402;
use crate::canopen::od::comm::{self, COB_ID_BIT30, COB_ID_INVALID};
use crate::canopen::od::{Access, Entry, Identity, Object, ObjectDictionary, ObjectKind, Value};
use crate::canopen::pdo::{MappingEntry, PdoDirection};
use crate::canopen::{cob, NodeId};
use crate::config::{BusConfig, Joint};
use crate::emulator::drive_loop::PositionLoopParams;
use crate::units::DriveScaling;

/// 0x1000: CiA 402, servo drive.
pub const DEVICE_TYPE: u32 = 0x0002_0192;
/// 0x1018:1 vendor id ("URC").
pub const VENDOR_ID: u32 = 0x0055_5243;
/// 0x1018:2 product code.
pub const PRODUCT_CODE: u32 = 0x0000_0402;
/// 0x1018:3 revision.
pub const REVISION: u32 = 0x0001_0000;
/// 0x1008.
pub const DEVICE_NAME: &str = "urcan joint drive";
/// 0x6007 default: 1, fault signal. A lost master heartbeat raises EMCY 0x8130 and the fault
/// reaction of 0x605E, whose default (2) is the quick-stop ramp; the drive then waits in Fault
/// for a fault reset.
pub const ABORT_CONNECTION_DEFAULT: i16 = 1;
/// 0x605A default: 2, quick-stop ramp, then Switch on disabled.
pub const QUICK_STOP_OPTION_DEFAULT: i64 = 2;
/// 0x605E default: 2, quick-stop ramp.
pub const FAULT_REACTION_DEFAULT: i64 = 2;
/// 0x6085 default, link side: the quick-stop ramp brings 3 rad/s to rest in 60 ms.
pub const QUICK_STOP_DECEL_RAD_S2: f64 = 50.0;

/// 0x2000 joint-torque sensor, INTEGER16 in 0.01 N·m (link side).
pub const JOINT_TORQUE: u16 = 0x2000;
/// 0x2010 joint-torque loop record.
pub const TORQUE_LOOP: u16 = 0x2010;
/// 0x2020 motor and joint constants record.
pub const CONSTANTS: u16 = 0x2020;
/// 0x2040 CSP position loop record.
pub const POSITION_LOOP: u16 = 0x2040;
/// 0x2050 composite (eq. 17) loop record: in CSP with sub 1 = 1 the drive runs all of eq. 17
/// (`sp-drive`), its slow part with these gains and its fast part with Kτ, Dτ of 0x2010.
pub const COMPOSITE_LOOP: u16 = 0x2050;
/// Error code (CiA 402).
pub const ERROR_CODE: u16 = 0x603F;
/// Target position (CSP), INTEGER32 motor counts.
pub const TARGET_POSITION: u16 = 0x607A;
/// Torque offset (CSP/CSV), INTEGER16 ‰ of rated torque.
pub const TORQUE_OFFSET: u16 = 0x60B2;
/// Target velocity (CSV), INTEGER32 motor counts/s.
pub const TARGET_VELOCITY: u16 = 0x60FF;

/// Resolution of the joint-torque sensor, N·m per LSB of 0x2000 (the one value is in
/// `units.rs`).
pub const TORQUE_SENSOR_RESOLUTION: f64 = crate::units::TORQUE_SENSOR_LSB;

/// Supported modes (0x6502): CSP bit 7, CSV bit 8, CST bit 9.
pub const SUPPORTED_MODES: u32 = (1 << 7) | (1 << 8) | (1 << 9);

/// Default 0x6072 (‰ of rated motor torque): the config's link torque limit, rounded down by
/// the same rule the master uses when it writes it (`units.rs`), so that the drive never
/// allows more than the configured limit.
pub fn default_max_torque_permille(j: &Joint) -> u16 {
    DriveScaling::of_joint(j).max_torque_permille(j.torque_limit)
}

fn var(name: &'static str, access: Access, v: Value) -> Object {
    Object::var(Entry::new(name, access, v))
}

fn mvar(name: &'static str, access: Access, v: Value) -> Object {
    Object::var(Entry::new(name, access, v).mappable())
}

/// The default PDO set: (direction, number, transmission type, inhibit (100 µs), mapping).
pub fn default_pdos(bus: &BusConfig) -> Vec<(PdoDirection, u8, u8, u16, Vec<MappingEntry>)> {
    let e = MappingEntry::new;
    vec![
        (
            PdoDirection::Rx,
            1,
            1,
            0,
            vec![e(o402::CONTROLWORD, 0, 16), e(o402::TARGET_TORQUE, 0, 16)],
        ),
        (
            PdoDirection::Rx,
            2,
            1,
            0,
            vec![e(TARGET_POSITION, 0, 32), e(TORQUE_OFFSET, 0, 16)],
        ),
        (
            PdoDirection::Tx,
            1,
            1,
            0,
            vec![
                e(o402::POSITION_ACTUAL, 0, 32),
                e(o402::CURRENT_ACTUAL, 0, 16),
                e(JOINT_TORQUE, 0, 16),
            ],
        ),
        (
            PdoDirection::Tx,
            2,
            255,
            bus.tpdo2_inhibit_100us,
            vec![
                e(o402::STATUSWORD, 0, 16),
                e(o402::MODES_OF_OPERATION_DISPLAY, 0, 8),
                e(ERROR_CODE, 0, 16),
            ],
        ),
    ]
}

fn pdo_comm_object(
    dir: PdoDirection,
    n: u8,
    node: NodeId,
    valid: bool,
    ttype: u8,
    inhibit: u16,
) -> Object {
    let (id, extra, name) = match dir {
        PdoDirection::Rx => (
            cob::rpdo_id(n, node).unwrap_or(0),
            0,
            "RPDO communication parameter",
        ),
        PdoDirection::Tx => (
            cob::tpdo_id(n, node).unwrap_or(0),
            COB_ID_BIT30,
            "TPDO communication parameter",
        ),
    };
    let invalid = if valid { 0 } else { COB_ID_INVALID };
    let u8e = |n: &'static str, v| Entry::new(n, Access::Rw, Value::Unsigned8(v));
    let u16e = |n: &'static str, v| Entry::new(n, Access::Rw, Value::Unsigned16(v));
    let mut subs = vec![
        (
            1,
            Entry::new(
                "COB-ID",
                Access::Rw,
                Value::Unsigned32(invalid | extra | u32::from(id)),
            ),
        ),
        (2, u8e("Transmission type", ttype)),
    ];
    if dir == PdoDirection::Tx {
        subs.push((3, u16e("Inhibit time", inhibit)));
    }
    subs.push((5, u16e("Event timer", 0)));
    Object::compound(name, ObjectKind::Record, None, subs)
}

fn pdo_mapping_object(dir: PdoDirection, entries: &[MappingEntry]) -> Object {
    let name = match dir {
        PdoDirection::Rx => "RPDO mapping parameter",
        PdoDirection::Tx => "TPDO mapping parameter",
    };
    Object::compound(
        name,
        ObjectKind::Record,
        Some(
            Entry::new(
                "Number of mapped objects",
                Access::Rw,
                Value::Unsigned8(entries.len() as u8),
            )
            .limits(None, Some(Value::Unsigned8(8))),
        ),
        (1..=8u8).map(|i| {
            let v = entries.get(usize::from(i) - 1).map_or(0, |e| e.to_u32());
            (
                i,
                Entry::new("Mapped object", Access::Rw, Value::Unsigned32(v)),
            )
        }),
    )
}

/// The full dictionary of the drive at `node` for joint `j`.
pub fn drive_od(j: &Joint, node: NodeId, bus: &BusConfig) -> ObjectDictionary {
    let mut od = ObjectDictionary::new();
    comm::install_communication_objects(
        &mut od,
        node,
        DEVICE_TYPE,
        DEVICE_NAME,
        Identity {
            vendor_id: VENDOR_ID,
            product_code: PRODUCT_CODE,
            revision: REVISION,
            serial: u32::from(node.get()),
        },
        1,
    );
    od.insert(0x1006, comm::communication_cycle_period(bus.sync_period_us));
    od.insert(0x1017, comm::producer_heartbeat(bus.drive_heartbeat_ms));
    let consumer_ms = (f64::from(bus.master_heartbeat_ms) * bus.heartbeat_timeout_factor)
        .round()
        .clamp(0.0, f64::from(u16::MAX)) as u32;
    let consumer = if bus.master_heartbeat_ms == 0 {
        0
    } else {
        (u32::from(bus.master_node_id) << 16) | consumer_ms
    };
    od.insert(0x1016, comm::consumer_heartbeat(&[consumer]));
    // The default PDO set is valid from power-on, so `cansend` alone can drive the arm.
    for (dir, n, ttype, inhibit, map) in default_pdos(bus) {
        od.insert(
            comm::pdo_comm_index(dir, n),
            pdo_comm_object(dir, n, node, true, ttype, inhibit),
        );
        od.insert(
            comm::pdo_mapping_index(dir, n),
            pdo_mapping_object(dir, &map),
        );
    }

    // Manufacturer objects.
    od.insert(
        JOINT_TORQUE,
        mvar("Joint torque sensor", Access::Ro, Value::Integer16(0)),
    );
    let r32 = |name: &'static str, access: Access, v: f64| {
        Entry::new(name, access, Value::Real32(v as f32))
    };
    let nonneg = Some(Value::Real32(0.0));
    od.insert(
        TORQUE_LOOP,
        Object::compound(
            "Joint torque loop",
            ObjectKind::Record,
            None,
            [
                (
                    1,
                    Entry::new("Enable", Access::Rw, Value::Unsigned8(0))
                        .limits(None, Some(Value::Unsigned8(1))),
                ),
                (
                    2,
                    r32("K tau", Access::Rw, 0.0).limits(nonneg.clone(), None),
                ),
                (
                    3,
                    r32("D tau", Access::Rw, 0.0).limits(nonneg.clone(), None),
                ),
                (
                    4,
                    Entry::new("Loop rate", Access::Rw, Value::Unsigned32(4000)).limits(
                        Some(Value::Unsigned32(1000)),
                        Some(Value::Unsigned32(20000)),
                    ),
                ),
                (
                    5,
                    r32("Torque derivative filter cutoff", Access::Rw, 500.0)
                        .limits(Some(Value::Real32(1.0)), None),
                ),
                (
                    6,
                    // drive_loop::TauDotSource: 0 filtered difference, 1 observer, 2 observer
                    // with one-tick prediction, 3 motor side.
                    Entry::new("Torque derivative source", Access::Rw, Value::Unsigned8(0))
                        .limits(None, Some(Value::Unsigned8(3))),
                ),
            ],
        ),
    );
    od.insert(
        CONSTANTS,
        Object::compound(
            "Motor and joint constants",
            ObjectKind::Record,
            None,
            [
                (
                    1,
                    Entry::new(
                        "Pole pairs",
                        Access::Ro,
                        Value::Unsigned8(j.pole_pairs.min(255) as u8),
                    ),
                ),
                (2, r32("Flux linkage", Access::Ro, j.flux_linkage)),
                (3, r32("Gear ratio", Access::Ro, j.gear_ratio)),
                (4, r32("Stiffness", Access::Ro, j.stiffness)),
                (
                    5,
                    Entry::new(
                        "Encoder counts per revolution",
                        Access::Ro,
                        Value::Unsigned32(j.encoder_counts),
                    ),
                ),
                (
                    6,
                    r32(
                        "Torque sensor resolution",
                        Access::Ro,
                        TORQUE_SENSOR_RESOLUTION,
                    ),
                ),
            ],
        ),
    );
    let pl = PositionLoopParams::default_for(j.reflected_inertia());
    od.insert(
        POSITION_LOOP,
        Object::compound(
            "CSP position loop",
            ObjectKind::Record,
            None,
            [
                (1, r32("Kp", Access::Rw, pl.kp).limits(nonneg.clone(), None)),
                (2, r32("Kd", Access::Rw, pl.kd).limits(nonneg.clone(), None)),
            ],
        ),
    );
    od.insert(
        COMPOSITE_LOOP,
        Object::compound(
            "Composite eq17 loop",
            ObjectKind::Record,
            None,
            [
                (
                    1,
                    Entry::new("Enable", Access::Rw, Value::Unsigned8(0))
                        .limits(None, Some(Value::Unsigned8(1))),
                ),
                (
                    2,
                    r32("Kp link", Access::Rw, 0.0).limits(nonneg.clone(), None),
                ),
                (
                    3,
                    r32("Kd link", Access::Rw, 0.0).limits(nonneg.clone(), None),
                ),
                (
                    4,
                    r32("Nominal stiffness", Access::Rw, j.stiffness).limits(nonneg, None),
                ),
            ],
        ),
    );

    // CiA 402.
    od.insert(
        ERROR_CODE,
        mvar("Error code", Access::Ro, Value::Unsigned16(0)),
    );
    od.insert(
        o402::CONTROLWORD,
        mvar("Controlword", Access::Rw, Value::Unsigned16(0)),
    );
    od.insert(
        o402::STATUSWORD,
        mvar("Statusword", Access::Ro, Value::Unsigned16(0)),
    );
    od.insert(
        o402::ABORT_CONNECTION_OPTION,
        Object::var(
            Entry::new(
                "Abort connection option code",
                Access::Rw,
                Value::Integer16(ABORT_CONNECTION_DEFAULT),
            )
            .limits(Some(Value::Integer16(0)), Some(Value::Integer16(3))),
        ),
    );
    od.insert(
        o402::QUICK_STOP_DECELERATION,
        Object::var(Entry::new(
            "Quick stop deceleration",
            Access::Rw,
            Value::Unsigned32(
                crate::units::DriveScaling::of_joint(j)
                    .alpha_to_counts_per_s2(QUICK_STOP_DECEL_RAD_S2),
            ),
        )),
    );
    od.insert(
        o402::QUICK_STOP_OPTION,
        Object::var(
            Entry::new(
                "Quick stop option code",
                Access::Rw,
                Value::Integer16(QUICK_STOP_OPTION_DEFAULT as i16),
            )
            .limits(Some(Value::Integer16(0)), Some(Value::Integer16(8))),
        ),
    );
    od.insert(
        o402::FAULT_REACTION_OPTION,
        Object::var(
            Entry::new(
                "Fault reaction option code",
                Access::Rw,
                Value::Integer16(FAULT_REACTION_DEFAULT as i16),
            )
            .limits(Some(Value::Integer16(0)), Some(Value::Integer16(4))),
        ),
    );
    od.insert(
        o402::MODES_OF_OPERATION,
        mvar("Modes of operation", Access::Rw, Value::Integer8(10)),
    );
    od.insert(
        o402::MODES_OF_OPERATION_DISPLAY,
        mvar(
            "Modes of operation display",
            Access::Ro,
            Value::Integer8(10),
        ),
    );
    od.insert(
        o402::POSITION_ACTUAL,
        mvar("Position actual value", Access::Ro, Value::Integer32(0)),
    );
    od.insert(
        o402::VELOCITY_ACTUAL,
        mvar("Velocity actual value", Access::Ro, Value::Integer32(0)),
    );
    od.insert(
        o402::TARGET_TORQUE,
        mvar("Target torque", Access::Rw, Value::Integer16(0)),
    );
    od.insert(
        o402::MAX_TORQUE,
        mvar(
            "Max torque",
            Access::Rw,
            Value::Unsigned16(default_max_torque_permille(j)),
        ),
    );
    od.insert(
        o402::RATED_CURRENT,
        var(
            "Motor rated current",
            Access::Ro,
            Value::Unsigned32(DriveScaling::of_joint(j).rated_current_milliamps()),
        ),
    );
    od.insert(
        o402::RATED_TORQUE,
        var(
            "Motor rated torque",
            Access::Ro,
            Value::Unsigned32(DriveScaling::of_joint(j).rated_torque_millinewton_metres()),
        ),
    );
    od.insert(
        o402::TORQUE_ACTUAL,
        mvar("Torque actual value", Access::Ro, Value::Integer16(0)),
    );
    od.insert(
        o402::CURRENT_ACTUAL,
        mvar("Current actual value", Access::Ro, Value::Integer16(0)),
    );
    od.insert(
        TARGET_POSITION,
        mvar("Target position", Access::Rw, Value::Integer32(0)),
    );
    od.insert(
        TORQUE_OFFSET,
        mvar("Torque offset", Access::Rw, Value::Integer16(0)),
    );
    od.insert(
        o402::ADDITIONAL_POSITION,
        Object::compound(
            "Additional position actual value",
            ObjectKind::Array,
            None,
            [(
                1,
                Entry::new("Link encoder position", Access::Ro, Value::Integer32(0)).mappable(),
            )],
        ),
    );
    od.insert(
        TARGET_VELOCITY,
        mvar("Target velocity", Access::Rw, Value::Integer32(0)),
    );
    od.insert(
        o402::SUPPORTED_MODES,
        var(
            "Supported drive modes",
            Access::Ro,
            Value::Unsigned32(SUPPORTED_MODES),
        ),
    );
    // Supervision limits (`crate::emulator::node` honours them). The defaults switch each off
    // until the master writes its limits (CiA 402: 0x6065 = 0xFFFFFFFF disables the
    // following-error check; 0x607D min = max = 0 disables the software limits; 0x607F/0x6080
    // at their maximum).
    od.insert(
        o402::FOLLOWING_ERROR_WINDOW,
        var(
            "Following error window",
            Access::Rw,
            Value::Unsigned32(u32::MAX),
        ),
    );
    od.insert(
        o402::FOLLOWING_ERROR_TIMEOUT,
        var("Following error time out", Access::Rw, Value::Unsigned16(0)),
    );
    od.insert(
        o402::SOFTWARE_POSITION_LIMIT,
        Object::compound(
            "Software position limit",
            ObjectKind::Array,
            None,
            [
                (
                    1,
                    Entry::new("Min position limit", Access::Rw, Value::Integer32(0)),
                ),
                (
                    2,
                    Entry::new("Max position limit", Access::Rw, Value::Integer32(0)),
                ),
            ],
        ),
    );
    od.insert(
        o402::MAX_PROFILE_VELOCITY,
        var(
            "Max profile velocity",
            Access::Rw,
            Value::Unsigned32(u32::MAX),
        ),
    );
    od.insert(
        o402::MAX_MOTOR_SPEED,
        var("Max motor speed", Access::Rw, Value::Unsigned32(u32::MAX)),
    );
    od
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::canopen::pdo::PdoMapping;
    use crate::config::Config;

    fn od() -> ObjectDictionary {
        let cfg = Config::preset("ur5").unwrap();
        drive_od(&cfg.joints[0], NodeId::new(3).unwrap(), &cfg.bus)
    }

    #[test]
    fn default_pdos_are_valid_and_sized() {
        let od = od();
        assert_eq!(od.read(0x1400, 1), Ok(vec![0x03, 0x02, 0, 0]));
        assert_eq!(od.read(0x1800, 1), Ok(vec![0x83, 0x01, 0, 0x40]));
        assert_eq!(od.read(0x1801, 1), Ok(vec![0x83, 0x02, 0, 0x40]));
        assert_eq!(od.read(0x1801, 2), Ok(vec![255]));
        assert_eq!(od.read(0x1802, 1), Ok(vec![0x83, 0x03, 0, 0xC0]));
        for (idx, dir, len) in [
            (0x1600, PdoDirection::Rx, 4),
            (0x1601, PdoDirection::Rx, 6),
            (0x1A00, PdoDirection::Tx, 8),
            (0x1A01, PdoDirection::Tx, 5),
        ] {
            let m = PdoMapping::from_od(&od, idx).unwrap();
            m.validate(&od, dir).unwrap();
            assert_eq!(m.byte_len(), len, "0x{idx:04X}");
        }
    }

    #[test]
    fn identity_and_402_constants() {
        let od = od();
        assert_eq!(od.read(0x1000, 0), Ok(vec![0x92, 0x01, 0x02, 0x00]));
        assert_eq!(od.read(0x1018, 1), Ok(vec![0x43, 0x52, 0x55, 0x00]));
        assert_eq!(od.read(0x1018, 4), Ok(vec![3, 0, 0, 0]));
        assert_eq!(od.read(0x6502, 0), Ok(vec![0x80, 0x03, 0, 0]));
        // 8 A = 8000 mA, 0.72 N·m = 720 mN·m; 150 N·m / (101 · 0.72) = 2062.7 ‰, rounded down
        // (units.rs) so that the drive never allows more than the configured limit.
        assert_eq!(od.read(0x6075, 0), Ok(8000u32.to_le_bytes().to_vec()));
        assert_eq!(od.read(0x6076, 0), Ok(720u32.to_le_bytes().to_vec()));
        assert_eq!(od.read(0x6072, 0), Ok(2062u16.to_le_bytes().to_vec()));
        assert_eq!(
            od.read(0x1016, 1),
            Ok(0x007F_012Cu32.to_le_bytes().to_vec())
        );
        assert_eq!(od.read(0x2010, 4), Ok(4000u32.to_le_bytes().to_vec()));
        assert_eq!(od.read(0x2020, 0), Ok(vec![6]));
    }
}
