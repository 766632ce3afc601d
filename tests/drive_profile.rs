//! Drive profiles from EDS files: urcan's own drive gets today's plan and PDO set; a generic
//! CSP-only drive without joint-torque sensor or torque offset runs `pd-drive` on position
//! targets only and refuses the controllers it cannot serve, before any bus is opened.

use std::path::PathBuf;
use urcan::bridge::drive_profile::{self, profile, DriveObjects, URCAN_EDS};
use urcan::bridge::layout::CycleLayout;
use urcan::bridge::master::CycleController;
use urcan::bridge::motion::Motion;
use urcan::bridge::plan::{plan, Check, DriveSetup, SdoStep};
use urcan::canopen::cia402::word::ModeOfOperation;
use urcan::config::Config;
use urcan::control::{ControllerKind, Program};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn setup(cfg: &Config, kind: ControllerKind) -> DriveSetup {
    Motion::new(cfg, kind, Program::Hold).setup()
}

fn with_eds(path: PathBuf) -> Config {
    let mut cfg = Config::preset("ur5").unwrap();
    cfg.drive.eds = Some(path);
    cfg
}

/// Every step of a drive's plan is an object its EDS has, written only where writable and read
/// only where readable, and every object its PDO layout maps is mappable there.
fn assert_plan_fits(p: &drive_profile::DriveProfile, eds: &urcan::canopen::eds::Eds) {
    for step in &p.plan {
        let (i, sub) = step.object();
        let v = eds
            .var(i, sub)
            .unwrap_or_else(|| panic!("0x{i:04X}:{sub} is not in the EDS"));
        match step {
            SdoStep::Write { .. } => assert!(v.access.writable(), "0x{i:04X}:{sub} written"),
            _ => assert!(v.access.readable(), "0x{i:04X}:{sub} read"),
        }
    }
    let l = &p.layout;
    for (i, sub, _) in l
        .rx_entries
        .iter()
        .chain(&l.tx_entries)
        .chain(&l.status_entries)
    {
        assert!(eds.var(*i, *sub).unwrap().pdo_mapping, "0x{i:04X} mapped");
    }
}

#[test]
fn urcans_own_drive_gets_todays_plan_and_pdo_set() {
    let cfg = Config::preset("ur5").unwrap();
    for kind in ControllerKind::ALL {
        let s = setup(&cfg, kind);
        let ps = drive_profile::profiles(&cfg, &s).unwrap();
        for (j, p) in ps.iter().enumerate() {
            assert_eq!(p.file, "config/drive.eds");
            assert_eq!(
                p.layout,
                CycleLayout::urcan(s.mode == ModeOfOperation::CSP),
                "{kind} joint {j}"
            );
            // Byte for byte today's boot: urcan's drive's units and revision are built from
            // the same config, so they are not read (the unit checks are for other drives).
            assert_eq!(p.plan, plan(&cfg, j, &s), "{kind} joint {j}");
            assert!(p.notes.is_empty(), "{kind}: {:?}", p.notes);
        }
    }
}

#[test]
fn the_built_in_eds_is_config_drive_eds() {
    let file = std::fs::read_to_string(fixture("../../config/drive.eds")).unwrap();
    assert_eq!(file, URCAN_EDS);
}

#[test]
fn pd_drive_on_a_csp_only_drive_touches_only_writable_and_mappable_objects() {
    let path = fixture("csp-only-drive.eds");
    let cfg = with_eds(path.clone());
    let eds = urcan::canopen::eds::load(&path).unwrap();
    let s = setup(&cfg, ControllerKind::PdDrive);
    let ps = drive_profile::profiles(&cfg, &s).unwrap();
    for p in &ps {
        assert_plan_fits(p, &eds);
        // Position targets only; no joint torque: link angle = motor angle.
        assert!(p.layout.rx.target_position.is_some() && p.layout.rx.torque_offset.is_none());
        assert!(p.layout.tx.joint_torque.is_none());
        assert!(p
            .notes
            .iter()
            .any(|n| n.contains("0x6072") && n.contains("the torque limit is the bridge's alone")));
        // The identity is the EDS's.
        assert!(p.plan.contains(&SdoStep::Check {
            index: 0x1018,
            sub: 1,
            what: "vendor id",
            check: Check::Equals(0x1234),
        }));
    }
    // The budget follows: 6-byte RPDO2s and TPDO1s (position, torque actual).
    let layouts: Vec<_> = ps.into_iter().map(|p| p.layout).collect();
    let b = urcan::bridge::budget::compute_layouts(&cfg, &layouts);
    let ours = urcan::bridge::budget::compute(&cfg, true);
    assert!(b.bits_max < ours.bits_max);
}

#[test]
fn sp_and_the_cst_controllers_are_refused_at_load_naming_what_is_missing() {
    let cfg = with_eds(fixture("csp-only-drive.eds"));
    for kind in [
        ControllerKind::Sp,
        ControllerKind::SpCentral,
        ControllerKind::Pd,
        ControllerKind::PdMotor,
        ControllerKind::SpDrive,
    ] {
        let e = drive_profile::profiles(&cfg, &setup(&cfg, kind))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("controller {}", kind.name()))
                && e.contains("csp-only-drive.eds")
                && e.contains("joint 1 (node 1)"),
            "{kind}: {e}"
        );
        let what = if kind.is_position_mode() {
            "joint-torque source"
        } else {
            "mode CST"
        };
        assert!(e.contains(what), "{kind}: {e}");
    }
    // The commands refuse the same way, before any interface is opened.
    let e = urcan::commands::run::busload(&cfg, ControllerKind::Sp)
        .unwrap_err()
        .to_string();
    assert!(e.contains("controller sp"), "{e}");
    let e = urcan::commands::run::bridge_master(
        &cfg,
        ControllerKind::Sp,
        urcan::harness::sim::PathKind::Hold,
    )
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("controller sp"), "{e}");
    let o = urcan::harness::sim::SimOptions::new(
        ControllerKind::Sp,
        urcan::harness::sim::PathKind::Hold,
    );
    let e = urcan::harness::sim::simulate(&cfg, &o).err().unwrap();
    assert!(e.contains("controller sp"), "{e}");
}

fn csp_only_with(from: &str, to: &str) -> DriveObjects {
    let text = std::fs::read_to_string(fixture("csp-only-drive.eds")).unwrap();
    assert!(text.contains(from), "{from}");
    let changed = text.replacen(from, to, 1);
    let eds = urcan::canopen::eds::parse(&changed, "changed.eds").unwrap();
    DriveObjects::from_eds(&eds, 1)
}

#[test]
fn a_read_only_object_with_urcans_value_is_read_and_compared_another_value_is_refused() {
    let cfg = Config::preset("ur5").unwrap();
    let s = setup(&cfg, ControllerKind::PdDrive);
    let section = "[605E]\nParameterName=Fault reaction option code\nObjectType=0x7\nDataType=0x0003\nAccessType=ro\nDefaultValue=2";
    let same = csp_only_with(section, section);
    let p = profile(&cfg, 0, &s, &same).unwrap();
    assert!(p.plan.contains(&SdoStep::Check {
        index: 0x605E,
        sub: 0,
        what: "read-only: must hold what urcan would write",
        check: Check::Equals(2),
    }));
    assert!(!p
        .plan
        .iter()
        .any(|st| matches!(st, SdoStep::Write { index: 0x605E, .. })));
    let other = csp_only_with(
        section,
        &section.replace("DefaultValue=2", "DefaultValue=1"),
    );
    let e = profile(&cfg, 0, &s, &other).unwrap_err().to_string();
    assert!(
        e.contains("0x605E:00 is read-only") && e.contains("changed.eds"),
        "{e}"
    );
}

#[test]
fn third_party_cia402_eds_files_make_a_pd_drive_profile_or_say_why_not() {
    for name in [
        "eds/ros2_canopen_cia402_slave.eds",
        "eds/python_canopen_e35.eds",
        "eds/canopennode_DS301_profile.eds",
        "eds/canopendemo_demoDevice.eds",
        "eds/pilz_prbt_0_1.dcf",
        "eds/mab_md_v1.0.0.eds",
    ] {
        let cfg = with_eds(fixture(name));
        let s = setup(&cfg, ControllerKind::PdDrive);
        match drive_profile::profiles(&cfg, &s) {
            Ok(ps) => {
                for p in &ps {
                    assert!(p.layout.rx.csp());
                    eprintln!(
                        "{name}: {:?} / {:?}",
                        p.layout.rx_entries, p.layout.tx_entries
                    );
                }
                for n in &ps[0].notes {
                    eprintln!("  {n}");
                }
            }
            Err(e) => {
                let t = e.to_string();
                eprintln!("{name}: {t}");
                assert!(t.contains(name.rsplit('/').next().unwrap()), "{t}");
                assert!(t.contains("joint 1 (node 1)"), "{t}");
            }
        }
        let e = drive_profile::profiles(&cfg, &setup(&cfg, ControllerKind::Sp))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("controller sp") || e.contains("cannot use"),
            "{name}: {e}"
        );
    }
}

/// A real drive that does neither cyclic mode (the PRBT's SCHUNK modules: 0x6502 = 0x43,
/// profile position, velocity and interpolated position) is refused by every controller
/// before the bus is opened, naming the mode, 0x6502's value, the joint and the file — the
/// right answer, since urcan commands CSP or CST only. Its 0x2010 and 0x2050 are the vendor's
/// objects, not urcan's loop records, and are never taken for them.
#[test]
fn a_drive_without_the_cyclic_modes_is_refused_naming_0x6502() {
    let cfg = with_eds(fixture("eds/pilz_prbt_0_1.dcf"));
    for kind in ControllerKind::ALL {
        let s = setup(&cfg, kind);
        let e = drive_profile::profiles(&cfg, &s).unwrap_err().to_string();
        let mode = if s.mode == ModeOfOperation::CSP {
            "CSP"
        } else {
            "CST"
        };
        for part in [
            &format!("controller {kind}"),
            &format!("needs mode {mode}"),
            "0x6502 = 0x00000043",
            "joint 1 (node 1)",
            "pilz_prbt_0_1.dcf",
        ] {
            assert!(e.contains(part), "{kind}: {part:?} not in {e}");
        }
    }
}

/// The master on a layout other than urcan's own: `pd-drive` with the profile of a drive that
/// lacks the torque offset 0x60B2, the joint-torque sensor 0x2000, current 0x6078 and the
/// max torque 0x6072 (urcan's drive with those objects taken out of its description). Urcan's
/// emulator maps what the master writes, so the loop closes on 6-byte RPDO2s (controlword,
/// target position) and 6-byte TPDO1s (position, torque actual): the boot never touches the
/// missing objects, the link angle is the motor angle, and a joint move arrives.
#[test]
fn pd_drive_closes_the_loop_on_position_targets_only() {
    use urcan::bridge::master::{Command, Master, MasterOptions, Phase};
    use urcan::canopen::Monotonic;
    use urcan::control::trajectory::{MoveTiming, COMFORTABLE_POSE};
    use urcan::control::MotionCommand;
    use urcan::emulator::{Emulator, EmulatorOptions};
    use urcan::harness::lockstep::{Lockstep, Peer};

    let cfg = Config::preset("ur5").unwrap();
    let motion = Motion::new(&cfg, ControllerKind::PdDrive, Program::Hold);
    let s = motion.setup();
    let profiles: Vec<_> = (0..6)
        .map(|j| {
            let mut objs = drive_profile::load_objects(&cfg, j).unwrap();
            for i in [0x60B2u16, 0x2000, 0x6078, 0x6072] {
                objs.entries.retain(|(idx, _), _| *idx != i);
            }
            profile(&cfg, j, &s, &objs).unwrap()
        })
        .collect();
    for p in &profiles {
        assert_eq!(p.layout.rx_entries, vec![(0x6040, 0, 16), (0x607A, 0, 32)]);
        assert_eq!(p.layout.tx_entries, vec![(0x6064, 0, 32), (0x6077, 0, 16)]);
        for i in [0x60B2u16, 0x2000, 0x6078, 0x6072] {
            assert!(!p.plan.iter().any(|st| st.object().0 == i), "0x{i:04X}");
        }
    }
    let mut master = Master::with_profiles(
        &cfg,
        Box::new(motion),
        MasterOptions::from_config(&cfg),
        profiles,
    );
    let mut emu = Emulator::new(
        &cfg,
        EmulatorOptions {
            start_pose: Some(COMFORTABLE_POSE),
            ..EmulatorOptions::default()
        },
    );
    let mut ls = Lockstep::new(2, true);
    let b = emu.power_on(Monotonic::from_micros(0));
    ls.inject(1, &b);
    let st = master.start(Monotonic::from_micros(1000));
    ls.inject(0, &st);
    let run = |ls: &mut Lockstep, master: &mut Master, emu: &mut Emulator, until: Monotonic| {
        let mut peers: [&mut dyn Peer; 2] = [master, emu];
        while ls.step(&mut peers, until) {}
    };
    let limit = Monotonic::from_micros(10_000_000);
    while master.phase() != Phase::Running {
        let t = ls.now() + 2000;
        assert!(
            t < limit,
            "phase {:?}, fault {:?}",
            master.phase(),
            master.fault()
        );
        run(&mut ls, &mut master, &mut emu, t);
    }
    let events = master.drain_events();
    let notes: Vec<String> = events
        .iter()
        .filter(|e| matches!(e.kind, urcan::bridge::master::EventKind::DriveNote { .. }))
        .map(|e| e.kind.to_string())
        .collect();
    assert!(
        notes.iter().any(|n| n.contains("0x6072")),
        "one note per missing optional object: {notes:?}"
    );
    let m = *master.measured();
    assert!(m.torque_sensor.iter().all(|s| !s) && m.tau == [0.0; 6]);
    let q0 = master.telemetry().motion.reference.q;
    let mut target = q0;
    target[1] += 0.1;
    let now = ls.now();
    let f = master
        .command(
            Command::Motion(MotionCommand::Program(Program::MoveJoints {
                target,
                timing: MoveTiming::Duration(1.0),
            })),
            now,
        )
        .unwrap();
    ls.inject(0, &f);
    let end = ls.now() + 2_500_000;
    run(&mut ls, &mut master, &mut emu, end);
    assert_eq!(master.phase(), Phase::Running, "{:?}", master.fault());
    let tel = master.telemetry();
    // Link angle = motor angle (no sensor), and the joint is where it was sent.
    for j in 0..6 {
        assert_eq!(tel.joints[j].q, tel.joints[j].theta, "joint {j}");
    }
    assert!(
        (tel.joints[1].theta - target[1]).abs() < 5e-3,
        "joint 2 at {} rad, sent to {}",
        tel.joints[1].theta,
        target[1]
    );
    // On the bus: 6-byte RPDO2s and TPDO1s only, no RPDO1.
    let log = ls.log.as_ref().unwrap();
    let frame = |l: &String| l.rsplit(' ').next().unwrap().to_string();
    let (mut rpdo2, mut tpdo1) = (0, 0);
    for f in log.iter().map(frame) {
        let (id, data) = f.split_once('#').unwrap();
        let id = u16::from_str_radix(id, 16).unwrap();
        match id {
            0x301..=0x306 => {
                assert_eq!(data.len(), 12, "{f}");
                rpdo2 += 1;
            }
            0x181..=0x186 => {
                assert_eq!(data.len(), 12, "{f}");
                tpdo1 += 1;
            }
            0x201..=0x206 => panic!("RPDO1 sent in CSP: {f}"),
            _ => {}
        }
    }
    assert!(
        rpdo2 > 6 * 500 && tpdo1 > 6 * 500,
        "{rpdo2} RPDO2, {tpdo1} TPDO1"
    );
}

/// A drive whose EDS leaves PDOs beyond the cycle's two TPDOs and two RPDOs valid at power-on
/// gets each switched off by bit 31 of its COB-ID: ros2_canopen's CiA 402 slave (RPDO3, TPDO3,
/// TPDO4), so that no frame urcan does not read is on the bus, and MAB's MD drive (RPDO3 and
/// RPDO4 map the controlword and a target at COB-IDs 0x400 and 0x500 on every node, TPDO3/4
/// send by event at 0x380 and 0x480), so that no frame urcan did not send reaches a drive's
/// controlword. urcan's own drive has no such PDO (its plan is today's, above).
#[test]
fn pdos_the_cycle_does_not_use_are_switched_off() {
    for (name, identity) in [
        ("eds/ros2_canopen_cia402_slave.eds", None),
        ("eds/mab_md_v1.0.0.eds", Some((0, 0))),
    ] {
        let mut cfg = with_eds(fixture(name));
        if let Some((vendor, product)) = identity {
            cfg.drive.vendor_id = Some(vendor);
            cfg.drive.product_code = Some(product);
        }
        let s = setup(&cfg, ControllerKind::PdDrive);
        let ps = drive_profile::profiles(&cfg, &s).unwrap();
        let eds = urcan::canopen::eds::load(&fixture(name)).unwrap();
        for p in &ps {
            let mut off = [0, 0];
            // Bit 31 switches a PDO off; a TPDO's also gets bit 30 (no RTR).
            for (k, range, bits) in [
                (0, 0x1402u16..=0x15FF, 0x8000_0000u32),
                (1, 0x1802u16..=0x19FF, 0xC000_0000),
            ] {
                for comm in range {
                    let Some(v) = eds.var(comm, 1) else { continue };
                    let Ok(urcan::canopen::od::Value::Unsigned32(cob)) = v.default_value(p.node)
                    else {
                        continue;
                    };
                    let written = p.plan.iter().find_map(|st| match st {
                        SdoStep::Write {
                            index,
                            sub: 1,
                            data,
                        } if *index == comm => Some(data.clone()),
                        _ => None,
                    });
                    if cob & 0x8000_0000 == 0 {
                        assert_eq!(
                            written,
                            Some((cob | bits).to_le_bytes().to_vec()),
                            "{name} node {}: 0x{comm:04X}:01 (default 0x{cob:08X}) is not \
                             switched off",
                            p.node
                        );
                        off[k] += 1;
                    } else {
                        assert_eq!(written, None, "{name}: 0x{comm:04X}:01 is off already");
                    }
                }
            }
            assert!(
                off[0] > 0 && off[1] > 0,
                "{name}: the fixture has default-valid RPDOs and TPDOs beyond the second: {off:?}"
            );
        }
    }
}

fn mab_md(vendor: Option<u32>, product: Option<u32>) -> Config {
    let mut cfg = with_eds(fixture("eds/mab_md_v1.0.0.eds"));
    cfg.drive.vendor_id = vendor;
    cfg.drive.product_code = product;
    cfg
}

/// MAB Robotics' MD drive (tests/fixtures/eds/mab_md_v1.0.0.eds), a real servo drive's EDS:
/// - its [DeviceInfo] (VendorNumber 1, ProductNumber 1) contradicts its own 0x1018:01/02
///   DefaultValue (0, 0): every controller is refused at load, naming both values and the
///   config key that settles it, until the config names the identity;
/// - then `pd-drive` runs on position targets only: RPDO2 (controlword, target position),
///   TPDO1 (position, torque actual 0x6077), no joint torque, no torque offset (no 0x60B2);
///   every write is to a writable object, every mapped object mappable; its PDO COB-IDs, which
///   carry no `$NODEID` in the file, are the node's;
/// - the CST controllers are refused although 0x6502 (0x287) lists CST: the EDS has no
///   target torque 0x6071; `sp-drive` is refused for want of a joint-torque source.
#[test]
fn mabs_md_drive_runs_pd_drive_once_its_identity_is_named_and_refuses_the_rest() {
    let cfg = mab_md(None, None);
    let e = drive_profile::profiles(&cfg, &setup(&cfg, ControllerKind::PdDrive))
        .unwrap_err()
        .to_string();
    for part in [
        "mab_md_v1.0.0.eds",
        "joint 1 (node 1)",
        "the EDS contradicts itself",
        "VendorNumber = 0x00000001",
        "0x1018:01 DefaultValue = 0x00000000",
        "[drive] vendor_id",
    ] {
        assert!(e.contains(part), "{part:?} not in {e}");
    }
    // A controller the drive cannot serve at all is refused for that first.
    for kind in ControllerKind::ALL {
        let e = drive_profile::profiles(&cfg, &setup(&cfg, kind))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("contradicts") || e.contains(&format!("controller {kind}")),
            "{kind}: {e}"
        );
    }
    let e = drive_profile::profiles(
        &mab_md(Some(0), None),
        &setup(&cfg, ControllerKind::PdDrive),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("ProductNumber = 0x00000001") && e.contains("[drive] product_code"),
        "{e}"
    );

    let cfg = mab_md(Some(0), Some(0));
    let eds = urcan::canopen::eds::load(&fixture("eds/mab_md_v1.0.0.eds")).unwrap();
    let s = setup(&cfg, ControllerKind::PdDrive);
    let ps = drive_profile::profiles(&cfg, &s).unwrap();
    for p in &ps {
        assert_plan_fits(p, &eds);
        let l = &p.layout;
        assert_eq!(l.rx_entries, vec![(0x6040, 0, 16), (0x607A, 0, 32)]);
        assert_eq!(l.tx_entries, vec![(0x6064, 0, 32), (0x6077, 0, 16)]);
        assert!(l.rx.torque_offset.is_none() && l.tx.joint_torque.is_none());
        // The node's own COB-IDs, where the file has none: RPDO2 0x300 + node, TPDO1/2.
        let n = u32::from(p.node);
        for (index, cob) in [
            (0x1401, 0x300 + n),
            (0x1800, 0x180 + n),
            (0x1801, 0x280 + n),
        ] {
            let written = p.plan.iter().find_map(|st| match st {
                SdoStep::Write {
                    index: i,
                    sub: 1,
                    data,
                } if *i == index => Some(u32::from_le_bytes(data[..4].try_into().unwrap())),
                _ => None,
            });
            assert_eq!(
                written.map(|c| c & 0x7FF),
                Some(cob),
                "node {}: 0x{index:04X}:01",
                p.node
            );
        }
        // The identity checked is the one the config names.
        assert!(p.plan.contains(&SdoStep::Check {
            index: 0x1018,
            sub: 1,
            what: "vendor id",
            check: Check::Equals(0),
        }));
    }
    for kind in [
        ControllerKind::Sp,
        ControllerKind::SpCentral,
        ControllerKind::Pd,
        ControllerKind::PdMotor,
    ] {
        let e = drive_profile::profiles(&cfg, &setup(&cfg, kind))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("controller {kind} needs target torque 0x6071")),
            "{kind}: {e}"
        );
    }
    let e = drive_profile::profiles(&cfg, &setup(&cfg, ControllerKind::SpDrive))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("controller sp-drive needs a joint-torque source"),
        "{e}"
    );
}
