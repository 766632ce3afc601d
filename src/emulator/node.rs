//! One emulated drive: NMT slave, heartbeat producer and consumer, SDO server, PDOs, EMCY
//! producer, the CiA 402 state machine and the drive's loops, all over one object dictionary.
//!
//! The node never touches the plant directly except in [`Node::tick`] (read sensors, set the
//! current command and the brake) and [`Node::sample`] (copy measurements into the OD for the
//! TPDOs). Everything else is frames in, frames out.

use crate::canopen::cia402::{
    objects as o402, Drive, DriveState, FaultReaction, ModeOfOperation, QuickStopOption,
};
use crate::canopen::emcy::{codes, error_register as er, Emcy};
use crate::canopen::heartbeat::{
    ConsumerEntry, HeartbeatConsumer, HeartbeatEvent, HeartbeatProducer,
};
use crate::canopen::nmt::{NmtSlave, NmtState, ResetScope, Service};
use crate::canopen::od::{comm, ObjectDictionary, Value};
use crate::canopen::pdo::{PdoDirection, PdoMapping, TpdoScheduler, Transmission};
use crate::canopen::sdo::{ObjectAccess, SdoServer, ServerEvent};
use crate::canopen::{AbortCode, CanFrame, Micros, Monotonic, NodeId};
use crate::config::{BusConfig, Joint};
use crate::emulator::dictionary::DriveDictionary;
use crate::emulator::drive_loop::{self, DriveLoop, LoopCommand, Sensors, SUPPORTED_RATES_HZ};
use crate::emulator::objects;
use crate::emulator::plant::{ArmPlant, PlantJoint};
use crate::emulator::{Event, EventKind, Measurement};

/// A received RPDO's runtime configuration.
#[derive(Debug, Clone)]
struct Rpdo {
    cob: u16,
    sync: bool,
    mapping: PdoMapping,
    /// A synchronous RPDO received since the last SYNC: payload and length (no allocation).
    pending: Option<([u8; 8], u8)>,
}

/// A TPDO's runtime configuration.
#[derive(Debug, Clone)]
struct Tpdo {
    n: u8,
    cob: u16,
    mapping: PdoMapping,
    sched: TpdoScheduler,
    /// Dictionary generation at the last change-of-state check (`None`: never checked).
    checked: Option<u64>,
}

/// The set point latched at SYNC, SI units, link side.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Setpoint {
    torque: f64,
    theta: f64,
    offset: f64,
    theta_dot: f64,
    /// CSP: the rate the position target moved at from the previous SYNC's to this one's,
    /// rad/s (0 for the first target of a run): the drive extrapolates the target with it
    /// between SYNCs and feeds it forward to its velocity term, as CSP drives interpolating
    /// their cyclic targets do.
    theta_rate: f64,
    /// Drive ticks since the set point was latched.
    ticks: u32,
}

/// The drive's supervision limits (0x6065/0x6066, 0x607D, 0x607F, 0x6080) in SI units, link
/// side, read from the dictionary at each SYNC; `None` where the object switches it off.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct DriveLimits {
    /// CSP following error window, rad, and time out, µs (0x6065 = 0xFFFFFFFF: off).
    following: Option<(f64, Micros)>,
    /// Software position limits [min, max] on the position target, rad (min ≥ max: off).
    position: Option<(f64, f64)>,
    /// The CSP target's rate, rad/s (0x607F).
    profile_speed: Option<f64>,
    /// The motor's speed, rad/s link side (0x6080).
    motor_speed: Option<f64>,
}

impl DriveLimits {
    fn from_od(od: &ObjectDictionary, sc: &crate::units::DriveScaling) -> Self {
        let u32_of = |i, s| od.get_u64(i, s).ok().map(|v| v as u32);
        let i32_of = |i, s| i64_at(od, i, s).clamp(i32::MIN as i64, i32::MAX as i64) as i32;
        let following = match u32_of(o402::FOLLOWING_ERROR_WINDOW, 0) {
            Some(w) if w != u32::MAX => Some((
                sc.counts_to_window(w),
                Micros::from(u16_at(od, o402::FOLLOWING_ERROR_TIMEOUT, 0)) * 1000,
            )),
            _ => None,
        };
        let (lo, hi) = (
            i32_of(o402::SOFTWARE_POSITION_LIMIT, 1),
            i32_of(o402::SOFTWARE_POSITION_LIMIT, 2),
        );
        let position = (lo < hi).then(|| (sc.counts_to_theta(lo), sc.counts_to_theta(hi)));
        let speed = |v: Option<u32>, f: &dyn Fn(u32) -> f64| match v {
            Some(c) if c != u32::MAX => Some(f(c)),
            _ => None,
        };
        Self {
            following,
            position,
            profile_speed: speed(u32_of(o402::MAX_PROFILE_VELOCITY, 0), &|c| {
                sc.counts_per_s_to_speed(c)
            }),
            motor_speed: speed(u32_of(o402::MAX_MOTOR_SPEED, 0), &|c| {
                sc.motor_rpm_to_speed(c)
            }),
        }
    }
}

/// Standstill threshold that ends a stop ramp, rad/s (link side).
const STANDSTILL: f64 = 0.01;
/// How far above the quick-stop ramp's speed envelope a motor may run before the drive stops
/// it at once (brake on), rad/s link side.
const RAMP_TOLERANCE: f64 = 0.5;
/// A stop ramp that has not reached standstill after this long ends anyway, µs.
const STOP_TIMEOUT: Micros = 1_000_000;

/// The OD as the SDO server sees it: checks the drive-specific rules before storing, and
/// records what was written so that the node can apply side effects afterwards.
struct Access<'a> {
    od: &'a mut ObjectDictionary,
    urcan_objects: bool,
    written: Vec<(u16, u8)>,
}

/// The modes the drive accepts in 0x6060: its 0x6502 where the dictionary has one, else the
/// cyclic modes the emulator's loops run.
fn supported_modes(od: &ObjectDictionary) -> u32 {
    od.get_u64(o402::SUPPORTED_MODES, 0)
        .map_or(objects::SUPPORTED_MODES, |v| v as u32)
}

fn check_drive_write(
    od: &ObjectDictionary,
    urcan_objects: bool,
    index: u16,
    sub: u8,
    data: &[u8],
) -> Result<(), AbortCode> {
    let u32v = || -> Option<u32> { data.try_into().ok().map(u32::from_le_bytes) };
    match (index, sub) {
        (o402::MODES_OF_OPERATION, 0) => {
            let m = ModeOfOperation::from_i8(*data.first().unwrap_or(&0) as i8);
            let ok = m
                .supported_bit()
                .is_some_and(|b| supported_modes(od) & b != 0);
            if data.len() == 1 && !ok {
                return Err(AbortCode::InvalidValue);
            }
        }
        (objects::TORQUE_LOOP, 4) if urcan_objects => {
            if let Some(v) = u32v() {
                if (1000..=20000).contains(&v) && !SUPPORTED_RATES_HZ.contains(&v) {
                    return Err(AbortCode::InvalidValue);
                }
            }
        }
        (0x1006, 0) => {
            if let Some(v) = u32v() {
                if v % 50 != 0 {
                    return Err(AbortCode::InvalidValue);
                }
            }
        }
        _ => {}
    }
    Ok(())
}

impl ObjectAccess for Access<'_> {
    fn read(&mut self, index: u16, sub: u8) -> Result<Vec<u8>, AbortCode> {
        self.od.read(index, sub)
    }

    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), AbortCode> {
        check_drive_write(self.od, self.urcan_objects, index, sub, data)?;
        self.od.write(index, sub, data)?;
        self.written.push((index, sub));
        Ok(())
    }

    fn check_write(&mut self, index: u16, sub: u8, _size: Option<u32>) -> Result<(), AbortCode> {
        let e = self.od.entry(index, sub)?;
        if !e.access.writable() {
            return Err(AbortCode::WriteOfReadOnly);
        }
        Ok(())
    }
}

/// One emulated drive.
#[derive(Debug, Clone)]
pub struct Node {
    /// Index of the joint (0..6) this drive moves.
    pub joint: usize,
    id: NodeId,
    cfg: Joint,
    bus: BusConfig,
    params: PlantJoint,
    /// The power-on dictionary and what of the physics it carries (shared: a reboot or a fork
    /// of the emulator copies only what changes).
    dict: std::sync::Arc<DriveDictionary>,
    nmt: NmtSlave,
    od: ObjectDictionary,
    drive: Drive,
    sdo: SdoServer,
    hb: HeartbeatProducer,
    hb_cons: HeartbeatConsumer,
    rpdo: Vec<Rpdo>,
    tpdo: Vec<Tpdo>,
    ctl: DriveLoop,
    setpoint: Setpoint,
    /// The CSP position target latched at the previous SYNC while following it.
    csp_prev_target: Option<f64>,
    options_pending: bool,
    stop_since: Option<Monotonic>,
    pdo_len_error: bool,
    /// Silent nodes neither send nor receive (fault injection).
    pub silent: bool,
    /// Fault injection: (TPDO number, DLC) sent instead of the mapped length.
    pub corrupt_tpdo: Option<(u8, u8)>,
    /// The supervision limits in force (from the dictionary at each SYNC).
    limits: DriveLimits,
    /// Since when the CSP following error has been beyond 0x6065.
    following_since: Option<Monotonic>,
    /// The motor's speed when the current stop ramp began, rad/s link side.
    stop_speed0: Option<f64>,
}

fn u16_at(od: &ObjectDictionary, i: u16, s: u8) -> u16 {
    od.get_u64(i, s).unwrap_or(0) as u16
}

fn i64_at(od: &ObjectDictionary, i: u16, s: u8) -> i64 {
    od.get(i, s).ok().and_then(Value::as_i64).unwrap_or(0)
}

/// An integer object's value, or `default` where the dictionary has no such object.
fn i64_or(od: &ObjectDictionary, i: u16, s: u8, default: i64) -> i64 {
    od.get(i, s).ok().and_then(Value::as_i64).unwrap_or(default)
}

fn f64_at(od: &ObjectDictionary, i: u16, s: u8) -> f64 {
    f64_or(od, i, s, 0.0)
}

/// A REAL32 object's value, or `default` where the dictionary has no such object.
fn f64_or(od: &ObjectDictionary, i: u16, s: u8, default: f64) -> f64 {
    match od.get(i, s) {
        Ok(Value::Real32(v)) => f64::from(*v),
        _ => default,
    }
}

impl Node {
    /// urcan's own drive at `id` for joint `joint` (configuration `cfg`), not yet powered.
    pub fn new(joint: usize, id: NodeId, cfg: &Joint, bus: &BusConfig) -> Self {
        let dict = DriveDictionary::builtin(cfg, id, bus);
        Self::with_dictionary(joint, id, cfg, bus, std::sync::Arc::new(dict))
    }

    /// A drive at `id` for joint `joint` over the dictionary `dict` (urcan's own, or one made
    /// from a device's EDS), not yet powered.
    pub fn with_dictionary(
        joint: usize,
        id: NodeId,
        cfg: &Joint,
        bus: &BusConfig,
        dict: std::sync::Arc<DriveDictionary>,
    ) -> Self {
        let params = PlantJoint::of_joint(cfg);
        let od = dict.od.clone();
        let drive = Self::drive_from(&od);
        let mut n = Self {
            joint,
            id,
            cfg: cfg.clone(),
            bus: bus.clone(),
            params,
            dict,
            nmt: NmtSlave::new(id),
            od,
            drive,
            sdo: SdoServer::new(id.get()).expect("NodeId is 1..=127"),
            hb: HeartbeatProducer::new(id, 0, Monotonic::ZERO),
            hb_cons: HeartbeatConsumer::new(),
            rpdo: Vec::new(),
            tpdo: Vec::new(),
            ctl: DriveLoop::new(params, 0.0),
            setpoint: Setpoint::default(),
            csp_prev_target: None,
            options_pending: false,
            stop_since: None,
            pdo_len_error: false,
            silent: false,
            corrupt_tpdo: None,
            limits: DriveLimits::default(),
            following_since: None,
            stop_speed0: None,
        };
        n.load_all(Monotonic::ZERO);
        n
    }

    fn drive_from(od: &ObjectDictionary) -> Drive {
        // A drive without the option codes reacts as urcan's drive does by default.
        let qs = i64_or(
            od,
            o402::QUICK_STOP_OPTION,
            0,
            objects::QUICK_STOP_OPTION_DEFAULT,
        ) as i16;
        let fr = i64_or(
            od,
            o402::FAULT_REACTION_OPTION,
            0,
            objects::FAULT_REACTION_DEFAULT,
        ) as i16;
        Drive::new(
            QuickStopOption::from_i16(qs).unwrap_or(QuickStopOption::ThenDisable(
                crate::canopen::cia402::StopRamp::QuickStop,
            )),
            FaultReaction::from_i16(fr)
                .unwrap_or(FaultReaction(crate::canopen::cia402::StopRamp::QuickStop)),
        )
    }

    /// Node id.
    pub fn id(&self) -> NodeId {
        self.id
    }

    /// NMT state.
    pub fn nmt_state(&self) -> NmtState {
        self.nmt.state()
    }

    /// CiA 402 state.
    pub fn drive_state(&self) -> DriveState {
        self.drive.state()
    }

    /// The object dictionary (read-only view; writes go over SDO or PDO).
    pub fn od(&self) -> &ObjectDictionary {
        &self.od
    }

    /// The dictionary the drive powers on with and what of the physics it carries.
    pub fn dictionary(&self) -> &DriveDictionary {
        &self.dict
    }

    /// The drive's loop (parameters, estimator state).
    pub fn control(&self) -> &DriveLoop {
        &self.ctl
    }

    /// The SYNC period this node's 0x1006 asks for, µs (0 = not set).
    pub fn cycle_period_us(&self) -> u32 {
        self.od.get_u64(0x1006, 0).unwrap_or(0) as u32
    }

    /// Loop tick, µs.
    pub fn tick_us(&self) -> u64 {
        1_000_000 / u64::from(self.ctl.torque.rate_hz.max(1))
    }

    fn ev(&self, now: Monotonic, kind: EventKind, events: &mut Vec<Event>) {
        events.push(Event {
            time: now,
            node: self.id.get(),
            kind,
        });
    }

    /// Re-reads every parameter from the OD (power-on, resets).
    fn load_all(&mut self, now: Monotonic) {
        self.hb.set_period(u16_at(&self.od, 0x1017, 0), now);
        self.load_consumer();
        self.load_pdos(now);
        self.load_loop_params();
        self.drive.set_mode(ModeOfOperation::from_i8(
            i64_at(&self.od, o402::MODES_OF_OPERATION, 0) as i8,
        ));
        self.refresh_status();
    }

    fn load_consumer(&mut self) {
        self.hb_cons = HeartbeatConsumer::new();
        let subs: Vec<u8> = self
            .od
            .object(0x1016)
            .map(|o| o.sub_indices().filter(|&s| s != 0).collect())
            .unwrap_or_default();
        for s in subs {
            let v = self.od.get_u64(0x1016, s).unwrap_or(0) as u32;
            if let Ok(Some(e)) = ConsumerEntry::from_u32(v) {
                self.hb_cons.add(e);
            }
        }
    }

    fn load_pdos(&mut self, now: Monotonic) {
        self.rpdo.clear();
        self.tpdo.clear();
        let count = |d| match d {
            PdoDirection::Rx => self.dict.rx_pdos,
            PdoDirection::Tx => self.dict.tx_pdos,
        };
        // PDO numbers above 255 are not served (a u8 in the PDO objects' helpers; no drive
        // urcan emulates has that many).
        let most = self.dict.rx_pdos.max(self.dict.tx_pdos).min(255) as u8;
        for n in 1..=most {
            for dir in [PdoDirection::Rx, PdoDirection::Tx] {
                if u16::from(n) > count(dir) {
                    continue;
                }
                let ci = comm::pdo_comm_index(dir, n);
                let cob = self
                    .od
                    .get_u64(ci, 1)
                    .unwrap_or(u64::from(comm::COB_ID_INVALID)) as u32;
                if cob & comm::COB_ID_INVALID != 0 {
                    continue;
                }
                // A mapping that does not validate (an EDS's default may not) is no PDO.
                let Ok(mapping) = PdoMapping::from_od(&self.od, comm::pdo_mapping_index(dir, n))
                    .and_then(|m| m.validate(&self.od, dir).map(|()| m))
                else {
                    continue;
                };
                let ttype = self.od.get_u64(ci, 2).unwrap_or(255) as u8;
                let id = (cob & 0x7FF) as u16;
                match dir {
                    PdoDirection::Rx => self.rpdo.push(Rpdo {
                        cob: id,
                        sync: ttype <= 240,
                        mapping,
                        pending: None,
                    }),
                    PdoDirection::Tx => {
                        let inhibit = u16_at(&self.od, ci, 3);
                        let timer = u16_at(&self.od, ci, 5);
                        if let Ok(sched) = TpdoScheduler::new(ttype, inhibit, timer, now) {
                            self.tpdo.push(Tpdo {
                                n,
                                cob: id,
                                mapping,
                                sched,
                                checked: None,
                            });
                        }
                    }
                }
            }
        }
    }

    /// The loops' parameters from the dictionary: urcan's records (0x2010, 0x2040, 0x2050) where
    /// the dictionary is urcan's, else the defaults of [`drive_loop`] (no torque loop, no
    /// composite loop, the joint's default CSP gains); the torque limit from 0x6072, or the
    /// joint's configured limit where the drive has no 0x6072.
    fn load_loop_params(&mut self) {
        let empty = ObjectDictionary::new();
        let od = if self.dict.urcan_objects {
            &self.od
        } else {
            &empty
        };
        let t = &mut self.ctl.torque;
        let old_rate = t.rate_hz;
        let old_source = t.tau_dot_source;
        let d = drive_loop::TorqueLoopParams::default();
        t.enabled = od.get_u64(objects::TORQUE_LOOP, 1).unwrap_or(0) != 0;
        t.k_tau = f64_or(od, objects::TORQUE_LOOP, 2, d.k_tau);
        t.d_tau = f64_or(od, objects::TORQUE_LOOP, 3, d.d_tau);
        let rate = od
            .get_u64(objects::TORQUE_LOOP, 4)
            .unwrap_or(u64::from(d.rate_hz)) as u32;
        t.rate_hz = if SUPPORTED_RATES_HZ.contains(&rate) {
            rate
        } else {
            d.rate_hz
        };
        t.filter_hz = f64_or(od, objects::TORQUE_LOOP, 5, d.filter_hz);
        // The dictionary's limits refuse a value outside 0..=3 before it gets here.
        t.tau_dot_source = od
            .get_u64(objects::TORQUE_LOOP, 6)
            .ok()
            .and_then(drive_loop::TauDotSource::from_code)
            .unwrap_or(d.tau_dot_source);
        let pl = drive_loop::PositionLoopParams::default_for(self.cfg.reflected_inertia());
        self.ctl.position = drive_loop::PositionLoopParams {
            kp: f64_or(od, objects::POSITION_LOOP, 1, pl.kp),
            kd: f64_or(od, objects::POSITION_LOOP, 2, pl.kd),
        };
        self.ctl.composite = drive_loop::CompositeLoopParams {
            enabled: od.get_u64(objects::COMPOSITE_LOOP, 1).unwrap_or(0) != 0,
            kp: f64_at(od, objects::COMPOSITE_LOOP, 2),
            kd: f64_at(od, objects::COMPOSITE_LOOP, 3),
            stiffness: f64_or(od, objects::COMPOSITE_LOOP, 4, self.cfg.stiffness),
        };
        self.ctl.torque_limit = match self.od.get_u64(o402::MAX_TORQUE, 0) {
            Ok(p) => crate::units::DriveScaling::of_joint(&self.cfg)
                .max_torque_permille_to_link(p as u16),
            Err(_) => self.cfg.torque_limit,
        };
        if old_rate != self.ctl.torque.rate_hz || old_source != self.ctl.torque.tau_dot_source {
            self.ctl.reset();
        }
    }

    /// Copies the CiA 402 state into 0x6041/0x6061/0x603F.
    fn refresh_status(&mut self) {
        let sw = self.drive.statusword();
        let _ = self.od.set(o402::STATUSWORD, 0, Value::Unsigned16(sw));
        let _ = self.od.set(
            o402::MODES_OF_OPERATION_DISPLAY,
            0,
            Value::Integer8(self.drive.mode().as_i8()),
        );
    }

    fn sends(&self, service: Service) -> bool {
        self.nmt.state().allows(service)
    }

    /// Power-on (or a reboot injected by a fault plan): everything back to its defaults,
    /// initialisation, boot-up message, self-test done.
    pub fn power_on(&mut self, now: Monotonic, out: &mut Vec<CanFrame>, events: &mut Vec<Event>) {
        let silent = self.silent;
        let corrupt = self.corrupt_tpdo;
        *self = Self::with_dictionary(
            self.joint,
            self.id,
            &self.cfg.clone(),
            &self.bus.clone(),
            self.dict.clone(),
        );
        self.silent = silent;
        self.corrupt_tpdo = corrupt;
        if let Some(f) = self.nmt.boot() {
            out.push(f);
        }
        self.load_all(now);
        self.drive.init_complete();
        self.refresh_status();
        self.ev(
            now,
            EventKind::Nmt {
                from: NmtState::BootUp,
                to: self.nmt.state(),
            },
            events,
        );
        self.ev(
            now,
            EventKind::Drive {
                from: DriveState::NotReadyToSwitchOn,
                to: self.drive.state(),
            },
            events,
        );
    }

    fn emcy(
        &mut self,
        code: u16,
        reg_bits: u8,
        out: &mut Vec<CanFrame>,
        events: &mut Vec<Event>,
        now: Monotonic,
    ) {
        let reg = u16_at(&self.od, 0x1001, 0) as u8 | er::GENERIC | reg_bits;
        let _ = self.od.set(0x1001, 0, Value::Unsigned8(reg));
        let _ = comm::push_error(&mut self.od, u32::from(code));
        if self.sends(Service::Emcy) {
            out.push(Emcy::new(code, reg).encode(self.id));
        }
        self.ev(
            now,
            EventKind::Emcy {
                code,
                register: reg,
            },
            events,
        );
    }

    /// Sends an EMCY (and records it in 0x1001/0x1003) without a fault reaction: errors the
    /// drive survives, like a SYNC of the wrong length.
    pub fn raise_emcy_only(
        &mut self,
        code: u16,
        now: Monotonic,
        out: &mut Vec<CanFrame>,
        events: &mut Vec<Event>,
    ) {
        self.emcy(code, er::COMMUNICATION, out, events, now);
    }

    fn emcy_reset(&mut self, out: &mut Vec<CanFrame>, events: &mut Vec<Event>, now: Monotonic) {
        let _ = self.od.set(0x1001, 0, Value::Unsigned8(0));
        let _ = self.od.set(objects::ERROR_CODE, 0, Value::Unsigned16(0));
        if self.sends(Service::Emcy) {
            out.push(Emcy::reset(0).encode(self.id));
        }
        self.ev(
            now,
            EventKind::Emcy {
                code: 0,
                register: 0,
            },
            events,
        );
    }

    /// Raises a drive fault with an EMCY code (over-current, sensor fault, heartbeat loss…)
    /// and starts the fault reaction.
    pub fn raise_fault(
        &mut self,
        code: u16,
        now: Monotonic,
        out: &mut Vec<CanFrame>,
        events: &mut Vec<Event>,
    ) {
        let bits = match code >> 12 {
            0x2 => er::CURRENT,
            0x3 => er::VOLTAGE,
            0x4 => er::TEMPERATURE,
            0x8 => er::COMMUNICATION,
            _ => er::MANUFACTURER,
        };
        let _ = self.od.set(objects::ERROR_CODE, 0, Value::Unsigned16(code));
        self.emcy(code, bits, out, events, now);
        let from = self.drive.state();
        self.drive.raise_fault();
        self.after_drive_change(from, now, out, events);
    }

    /// The reaction to a lost connection (the master's heartbeat), by the abort connection
    /// option code 0x6007: EMCY 0x8130 always, then 0 nothing more, 1 fault (the fault
    /// reaction of 0x605E), 2 the disable voltage command, 3 the quick stop command (the
    /// quick stop option of 0x605A).
    fn abort_connection(
        &mut self,
        now: Monotonic,
        out: &mut Vec<CanFrame>,
        events: &mut Vec<Event>,
    ) {
        let option = i64_or(
            &self.od,
            o402::ABORT_CONNECTION_OPTION,
            0,
            i64::from(objects::ABORT_CONNECTION_DEFAULT),
        );
        if option == 1 {
            return self.raise_fault(codes::HEARTBEAT, now, out, events);
        }
        self.emcy(codes::HEARTBEAT, er::COMMUNICATION, out, events, now);
        let cw = match option {
            2 => crate::canopen::cia402::controlword::CMD_DISABLE_VOLTAGE,
            3 => crate::canopen::cia402::controlword::CMD_QUICK_STOP,
            _ => return,
        };
        let from = self.drive.state();
        self.drive.on_controlword(cw);
        self.after_drive_change(from, now, out, events);
    }

    fn after_drive_change(
        &mut self,
        from: DriveState,
        now: Monotonic,
        out: &mut Vec<CanFrame>,
        events: &mut Vec<Event>,
    ) {
        let to = self.drive.state();
        if from == to {
            self.refresh_status();
            return;
        }
        if matches!(
            to,
            DriveState::QuickStopActive | DriveState::FaultReactionActive
        ) {
            // Timed by the drive loop from its next tick, on the plant's clock: `now` is the
            // frame's arrival on the process's clock, which in `urcan emulate` is the wall,
            // not the plant's SYNC-paced time.
            self.stop_since = None;
            self.stop_speed0 = None;
        }
        if to == DriveState::OperationEnabled {
            self.ctl.reset();
        }
        if from == DriveState::Fault && to == DriveState::SwitchOnDisabled {
            self.emcy_reset(out, events, now);
        }
        if to == DriveState::SwitchOnDisabled && self.options_pending {
            // Quick-stop and fault-reaction options are taken over where the machine is idle.
            self.options_pending = false;
            let mode = self.drive.mode();
            self.drive = Self::drive_from(&self.od);
            self.drive.init_complete();
            self.drive.set_mode(mode);
        }
        self.refresh_status();
        self.ev(now, EventKind::Drive { from, to }, events);
    }

    fn apply_controlword(
        &mut self,
        now: Monotonic,
        out: &mut Vec<CanFrame>,
        events: &mut Vec<Event>,
    ) {
        let cw = u16_at(&self.od, o402::CONTROLWORD, 0);
        let from = self.drive.state();
        self.drive.on_controlword(cw);
        self.after_drive_change(from, now, out, events);
    }

    /// Side effects of a write to (index, sub), from SDO or an event-driven RPDO.
    fn apply_write(
        &mut self,
        index: u16,
        sub: u8,
        now: Monotonic,
        out: &mut Vec<CanFrame>,
        events: &mut Vec<Event>,
    ) {
        match index {
            0x1016 => self.load_consumer(),
            0x1017 => self.hb.set_period(u16_at(&self.od, 0x1017, 0), now),
            0x1400..=0x1BFF => self.load_pdos(now),
            o402::CONTROLWORD => self.apply_controlword(now, out, events),
            o402::MODES_OF_OPERATION => {
                let m = ModeOfOperation::from_i8(i64_at(&self.od, index, 0) as i8);
                if m != self.drive.mode() {
                    self.drive.set_mode(m);
                    self.ctl.reset();
                    self.refresh_status();
                    self.ev(now, EventKind::Mode(m), events);
                }
            }
            o402::QUICK_STOP_OPTION | o402::FAULT_REACTION_OPTION => {
                self.options_pending = true;
                if self.drive.state() == DriveState::SwitchOnDisabled {
                    let from = self.drive.state();
                    self.after_drive_change(from, now, out, events);
                    self.options_pending = false;
                    let mode = self.drive.mode();
                    self.drive = Self::drive_from(&self.od);
                    self.drive.init_complete();
                    self.drive.set_mode(mode);
                }
            }
            objects::TORQUE_LOOP
            | objects::POSITION_LOOP
            | objects::COMPOSITE_LOOP
            | o402::MAX_TORQUE => self.load_loop_params(),
            _ => {}
        }
        let _ = sub;
    }

    fn nmt_transition(
        &mut self,
        t: crate::canopen::nmt::NmtTransition,
        now: Monotonic,
        out: &mut Vec<CanFrame>,
        events: &mut Vec<Event>,
    ) {
        match t.reset {
            Some(ResetScope::Application) => {
                self.power_on(now, out, events);
                return;
            }
            Some(ResetScope::Communication) => {
                self.od.restore_defaults(0x1000..=0x1FFF);
                self.load_all(now);
                if let Some(f) = t.boot_up {
                    out.push(f);
                }
            }
            None => {}
        }
        if t.from != t.to {
            if t.to == NmtState::Operational {
                self.load_pdos(now);
            }
            self.ev(
                now,
                EventKind::Nmt {
                    from: t.from,
                    to: t.to,
                },
                events,
            );
        }
    }

    /// Handles a received frame addressed to (or broadcast for) this node. SYNC is handled by
    /// [`Node::on_sync`].
    pub fn handle(
        &mut self,
        frame: &CanFrame,
        now: Monotonic,
        out: &mut Vec<CanFrame>,
        events: &mut Vec<Event>,
    ) -> Result<(), String> {
        let id = frame.id();
        if id == 0 {
            return match self.nmt.on_frame(frame) {
                Ok(Some(t)) => {
                    self.nmt_transition(t, now, out, events);
                    Ok(())
                }
                Ok(None) => Ok(()),
                Err(e) => Err(format!("NMT: {e}")),
            };
        }
        if (0x701..=0x77F).contains(&id) {
            return self
                .hb_cons
                .on_frame(frame, now)
                .map(|_| ())
                .map_err(|e| format!("heartbeat: {e}"));
        }
        if id == self.sdo.request_cob_id() {
            if !self.sends(Service::Sdo) {
                return Ok(());
            }
            let mut acc = Access {
                od: &mut self.od,
                urcan_objects: self.dict.urcan_objects,
                written: Vec::new(),
            };
            let step = self.sdo.handle(frame, now, &mut acc);
            let written = acc.written;
            out.extend(step.frames);
            for (i, s) in written {
                self.apply_write(i, s, now, out, events);
            }
            for e in step.events {
                if let ServerEvent::Protocol { error, .. } = e {
                    return Err(format!("SDO: {error}"));
                }
            }
            return Ok(());
        }
        if let Some(k) = self.rpdo.iter().position(|r| r.cob == id) {
            if !self.sends(Service::Pdo) {
                return Ok(());
            }
            // CiA 301: a PDO shorter than its mapping is not applied (EMCY 0x8210); a longer
            // one is applied from its first bytes, the surplus ignored (EMCY 0x8220).
            let expected = self.rpdo[k].mapping.byte_len();
            let got = frame.len();
            if got < expected {
                self.pdo_len_error = true;
                self.emcy(codes::PDO_LENGTH_ERROR, er::COMMUNICATION, out, events, now);
                return Err(format!(
                    "RPDO 0x{id:03X} has {got} bytes, its mapping needs {expected}: not applied"
                ));
            }
            let data = &frame.data()[..expected];
            let long = got > expected;
            if long {
                self.pdo_len_error = true;
                self.emcy(
                    codes::PDO_LENGTH_EXCEEDED,
                    er::COMMUNICATION,
                    out,
                    events,
                    now,
                );
            } else if std::mem::take(&mut self.pdo_len_error) {
                self.emcy_reset(out, events, now);
            }
            if self.rpdo[k].sync {
                let mut b = [0u8; 8];
                b[..data.len()].copy_from_slice(data);
                self.rpdo[k].pending = Some((b, data.len() as u8));
            } else {
                self.unpack_rpdo(k, data, now, out, events)?;
            }
            if long {
                return Err(format!(
                    "RPDO 0x{id:03X} has {got} bytes, its mapping only {expected}: the first {expected} applied"
                ));
            }
        }
        Ok(())
    }

    fn unpack_rpdo(
        &mut self,
        k: usize,
        data: &[u8],
        now: Monotonic,
        out: &mut Vec<CanFrame>,
        events: &mut Vec<Event>,
    ) -> Result<(), String> {
        // The drive's own rules apply to a PDO as to an SDO download: a mode 0x6502 does not
        // list is refused in an RPDO too, and nothing of that RPDO is applied.
        let urcan_objects = self.dict.urcan_objects;
        self.rpdo[k]
            .mapping
            .unpack_checked(&mut self.od, data, |od, index, sub, v| {
                // On the stack: the RPDO path allocates nothing (a mapped value has a
                // bit size, so it fits in 8 bytes).
                let n = v.data_type().byte_size().unwrap_or(0).min(8);
                let raw = v.to_le_u64().unwrap_or(0).to_le_bytes();
                check_drive_write(od, urcan_objects, index, sub, &raw[..n])
            })
            .map_err(|e| format!("RPDO 0x{:03X}: {e}", self.rpdo[k].cob))?;
        // The entries copied to the stack (a mapping that unpacked has at most 8): the writes'
        // side effects need the whole node, and one of them may reload the PDOs.
        let entries = self.rpdo[k].mapping.entries();
        let n = entries.len().min(8);
        let mut written = [crate::canopen::pdo::MappingEntry::new(0, 0, 0); 8];
        written[..n].copy_from_slice(&entries[..n]);
        for e in &written[..n] {
            self.apply_write(e.index, e.sub, now, out, events);
        }
        Ok(())
    }

    /// Copies the measurements into the OD (what TPDOs and SDO reads of actual values see).
    pub fn sample(&mut self, m: &Measurement, plant: &ArmPlant) {
        let s = plant.state();
        let i = self.joint;
        let scaling = crate::units::DriveScaling::of_joint(&self.cfg);
        let od = &mut self.od;
        let _ = od.set(
            o402::POSITION_ACTUAL,
            0,
            Value::Integer32(m.motor_counts as i32),
        );
        let _ = od.set(
            o402::VELOCITY_ACTUAL,
            0,
            Value::Integer32(scaling.omega_to_counts_per_s(s.thetad[i])),
        );
        let _ = od.set(
            o402::CURRENT_ACTUAL,
            0,
            Value::Integer16(scaling.current_to_permille(s.isq[i])),
        );
        let tm = self.params.motor.motor_torque(s.isq[i]);
        let _ = od.set(
            o402::TORQUE_ACTUAL,
            0,
            Value::Integer16(scaling.link_torque_to_permille(scaling.motor.link_torque(tm))),
        );
        if self.dict.urcan_objects {
            let _ = od.set(objects::JOINT_TORQUE, 0, Value::Integer16(m.torque_lsb));
        }
        let _ = od.set(
            o402::ADDITIONAL_POSITION,
            1,
            Value::Integer32(m.link_counts as i32),
        );
    }

    /// SYNC: send synchronous TPDOs (the OD was sampled by the caller), then take over the
    /// set points of synchronous RPDOs received since the last SYNC.
    pub fn on_sync(&mut self, now: Monotonic, out: &mut Vec<CanFrame>, events: &mut Vec<Event>) {
        if !self.sends(Service::Sync) {
            return;
        }
        if self.sends(Service::Pdo) {
            for k in 0..self.tpdo.len() {
                if self.tpdo[k].sched.transmission() == Transmission::Event {
                    continue;
                }
                let mut b = [0u8; 8];
                if let Ok(n) = self.tpdo[k].mapping.pack(&self.od, &mut b) {
                    if self.tpdo[k].sched.on_sync(now, &b[..n]) {
                        out.push(self.tpdo_frame(k, &b[..n]));
                    }
                }
            }
            for k in 0..self.rpdo.len() {
                if let Some((d, n)) = self.rpdo[k].pending.take() {
                    let _ = self.unpack_rpdo(k, &d[..usize::from(n)], now, out, events);
                }
            }
        }
        self.latch_setpoint();
    }

    fn tpdo_frame(&self, k: usize, data: &[u8]) -> CanFrame {
        let t = &self.tpdo[k];
        let mut d = [0xAAu8; 8];
        let mut n = data.len().min(8);
        d[..n].copy_from_slice(&data[..n]);
        if let Some((tp, len)) = self.corrupt_tpdo {
            if tp == t.n {
                n = usize::from(len.min(8));
            }
        }
        CanFrame::new_unchecked(t.cob, &d[..n])
    }

    fn latch_setpoint(&mut self) {
        // Drive units → SI in the one place the bridge uses too (src/units.rs).
        let od = &self.od;
        let sc = crate::units::DriveScaling::of_joint(&self.cfg);
        let pm = |idx| i64_at(od, idx, 0).clamp(i16::MIN as i64, i16::MAX as i64) as i16;
        let counts = |idx| i64_at(od, idx, 0).clamp(i32::MIN as i64, i32::MAX as i64) as i32;
        let theta = sc.counts_to_theta(counts(objects::TARGET_POSITION));
        let following_csp = self.drive.mode() == ModeOfOperation::CyclicSyncPosition
            && self.drive.outputs().follow_target;
        let period_s = f64::from(self.cycle_period_us()) * 1e-6;
        let theta_rate = match self.csp_prev_target {
            Some(prev) if following_csp && period_s > 0.0 => (theta - prev) / period_s,
            _ => 0.0,
        };
        self.csp_prev_target = following_csp.then_some(theta);
        self.setpoint = Setpoint {
            torque: sc.permille_to_link_torque(pm(o402::TARGET_TORQUE)),
            theta,
            offset: sc.permille_to_link_torque(pm(objects::TORQUE_OFFSET)),
            theta_dot: sc.counts_to_theta(counts(objects::TARGET_VELOCITY)),
            theta_rate,
            ticks: 0,
        };
        self.limits = DriveLimits::from_od(&self.od, &sc);
    }

    /// One drive tick at plant time `t`: brake, loop, current command.
    pub fn tick(
        &mut self,
        t: Monotonic,
        m: &Measurement,
        plant: &mut ArmPlant,
        out: &mut Vec<CanFrame>,
        events: &mut Vec<Event>,
    ) {
        let o = self.drive.outputs();
        let i = self.joint;
        if plant.brake(i) != o.brake_engaged {
            plant.set_brake(i, o.brake_engaged);
        }
        let sp = self.setpoint;
        let lim = self.limits;
        // Bit 11 (internal limit active): a target clamped to 0x607D, its rate to 0x607F, or
        // the motor's torque cut at 0x6080, this tick.
        let mut limited = false;
        let mut csp_target = None;
        let mut ramp_decel = None;
        let cmd = if !o.torque_enabled {
            LoopCommand::Off
        } else if let Some(ramp) = o.stopping {
            let decel = crate::units::DriveScaling::of_joint(&self.cfg).counts_per_s2_to_alpha(
                self.od
                    .get_u64(o402::QUICK_STOP_DECELERATION, 0)
                    .unwrap_or(0) as u32,
            );
            if ramp == crate::canopen::cia402::StopRamp::QuickStop && decel > 0.0 {
                ramp_decel = Some(decel);
                LoopCommand::Ramp { decel }
            } else {
                LoopCommand::Stop
            }
        } else if o.follow_target {
            match self.drive.mode() {
                ModeOfOperation::CyclicSyncTorque => LoopCommand::Torque(sp.torque),
                ModeOfOperation::CyclicSyncPosition => {
                    let mut rate = sp.theta_rate;
                    if let Some(max) = lim.profile_speed {
                        if rate.abs() > max {
                            rate = rate.clamp(-max, max);
                            limited = true;
                        }
                    }
                    let mut theta = sp.theta + rate * f64::from(sp.ticks) * self.ctl.tick_s();
                    if let Some((lo, hi)) = lim.position {
                        if !(lo..=hi).contains(&theta) {
                            theta = theta.clamp(lo, hi);
                            limited = true;
                        }
                    }
                    csp_target = Some(theta);
                    LoopCommand::Position {
                        theta,
                        theta_dot: rate,
                        offset: sp.offset,
                    }
                }
                ModeOfOperation::CyclicSyncVelocity => LoopCommand::Velocity {
                    theta_dot: sp.theta_dot,
                    offset: sp.offset,
                },
                _ => LoopCommand::Off,
            }
        } else {
            // Quick stop options 5..8 after the stop: hold the motor where it is.
            LoopCommand::Velocity {
                theta_dot: 0.0,
                offset: 0.0,
            }
        };
        let sensors = Sensors {
            tau: crate::units::DriveScaling::sensor_to_joint_torque(m.torque_lsb),
            theta: crate::units::DriveScaling::of_joint(&self.cfg)
                .wide_counts_to_theta(m.motor_counts),
        };
        let theta_meas = sensors.theta;
        let mut amps = self.ctl.tick(cmd, sensors);
        self.setpoint.ticks = self.setpoint.ticks.saturating_add(1);
        // 0x6080: over the max motor speed no torque in the direction of motion (a speed
        // limiter, as drives limit in the torque modes; not a fault).
        let w = plant.state().thetad[i];
        if lim.motor_speed.is_some_and(|max| w.abs() > max) && amps * w > 0.0 {
            amps = 0.0;
            limited = true;
        }
        plant.set_current_command(i, amps);
        // CSP following error (0x6065/0x6066): the target against the motor position;
        // beyond the window for the time out is a fault, EMCY 0x8611.
        let beyond = match (csp_target, lim.following) {
            (Some(target), Some((window, _))) => (target - theta_meas).abs() > window,
            _ => false,
        };
        if self.drive.flags.internal_limit != limited || self.drive.flags.following_error != beyond
        {
            self.drive.flags.internal_limit = limited;
            self.drive.flags.following_error = beyond;
            self.refresh_status();
        }
        if beyond {
            let since = *self.following_since.get_or_insert(t);
            let timeout = lim.following.map_or(0, |(_, us)| us);
            if t.saturating_since(since) >= timeout {
                self.following_since = None;
                self.raise_fault(codes::FOLLOWING_ERROR, t, out, events);
                return;
            }
        } else {
            self.following_since = None;
        }
        if o.stopping.is_some() {
            let since = *self.stop_since.get_or_insert(t);
            let speed = plant.state().thetad[i].abs();
            let v0 = *self.stop_speed0.get_or_insert(speed);
            let still = speed < STANDSTILL && t > since;
            // Ramp monitoring (IEC 61800-5-2's SS1 with a monitored ramp): a motor faster than
            // the quick-stop ramp allows — an arm pushed harder than the drive can brake — is
            // stopped at once, torque off and the brake on, instead of at the ramp's end.
            let elapsed_s = t.saturating_since(since) as f64 * 1e-6;
            let overrun =
                ramp_decel.is_some_and(|d| speed > (v0 - d * elapsed_s).max(0.0) + RAMP_TOLERANCE);
            if still || overrun || t.saturating_since(since) >= STOP_TIMEOUT {
                self.stop_speed0 = None;
                let from = self.drive.state();
                self.drive.stop_complete();
                self.stop_since = None;
                self.after_drive_change(from, t, out, events);
            }
        }
    }

    /// Timers: heartbeat production and consumption, SDO timeout, event-driven TPDOs.
    pub fn poll(&mut self, now: Monotonic, out: &mut Vec<CanFrame>, events: &mut Vec<Event>) {
        if let Some(f) = self.hb.poll(now, self.nmt.state()) {
            if self.sends(Service::ErrorControl) {
                out.push(f);
            }
        }
        for e in self.hb_cons.poll(now) {
            if let HeartbeatEvent::Timeout { node, .. } = e {
                self.ev(now, EventKind::HeartbeatLost { master: node.get() }, events);
                self.abort_connection(now, out, events);
            }
        }
        let step = self.sdo.poll(now);
        out.extend(step.frames);
        self.event_tpdos(now, out);
    }

    /// Sends event-driven TPDOs whose data changed (subject to their inhibit times).
    pub fn event_tpdos(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        if !self.sends(Service::Pdo) {
            return;
        }
        for k in 0..self.tpdo.len() {
            if self.tpdo[k].sched.transmission() != Transmission::Event {
                continue;
            }
            // Nothing to look at when no value can have changed and no timer is due.
            let gen = self.od.generation();
            let due = self.tpdo[k].sched.next_deadline().is_some_and(|d| now >= d);
            if self.tpdo[k].checked == Some(gen) && !due {
                continue;
            }
            self.tpdo[k].checked = Some(gen);
            let mut b = [0u8; 8];
            if let Ok(n) = self.tpdo[k].mapping.pack(&self.od, &mut b) {
                if self.tpdo[k].sched.poll(now, &b[..n]) {
                    out.push(self.tpdo_frame(k, &b[..n]));
                }
            }
        }
    }

    /// The earliest time this node needs [`Node::poll`]. A TPDO's event timer counts only
    /// while the node may send PDOs: in Pre-operational (or silent) [`Node::event_tpdos`] sends
    /// nothing, so a due timer would be a deadline that never passes.
    pub fn next_deadline(&self) -> Option<Monotonic> {
        let pdos = self.sends(Service::Pdo);
        [
            self.hb.next_deadline(),
            self.hb_cons.next_deadline(),
            self.sdo.next_deadline(),
        ]
        .into_iter()
        .chain(
            self.tpdo
                .iter()
                .filter(|_| pdos)
                .map(|t| t.sched.next_deadline()),
        )
        .flatten()
        .min()
    }
}
