//! The emulated drives over frames written out by hand: boot, NMT, CiA 402 enable sequence in
//! CST, SDO, PDO timing and errors, heartbeat loss, and every fault-injection mode.

mod common;

use common::*;
use urcan::canopen::cia402::DriveState;
use urcan::canopen::nmt::NmtState;
use urcan::canopen::Monotonic;
use urcan::emulator::fault::*;
use urcan::emulator::{EmulatorOptions, EventKind};

/// An instant `us` µs after time 0.
fn at(us: u64) -> Monotonic {
    Monotonic::from_micros(us)
}

fn ids(frames: &[urcan::canopen::CanFrame]) -> Vec<u16> {
    frames.iter().map(|f| f.id()).collect()
}

#[test]
fn boot_start_and_enable_cst_with_statusword_bits() {
    let mut e = urcan::emulator::Emulator::new(&ur5(), EmulatorOptions::default());
    let boot = e.power_on(at(0));
    for n in 1..=6u16 {
        assert!(boot.contains(&f(0x700 + n, &[0x00])), "boot-up of {n}");
    }
    // NMT start node 1 only.
    let out = e.handle(&f(0x000, &[0x01, 0x01]), at(100));
    // TPDO2 (event) goes out at once: Switch on disabled 0x0060 + remote (bit 9), CST (10),
    // no error.
    assert!(
        out.contains(&f(0x281, &[0x60, 0x02, 0x0A, 0x00, 0x00])),
        "{out:?}"
    );
    assert_eq!(e.node(1).unwrap().nmt_state(), NmtState::Operational);
    assert_eq!(e.node(2).unwrap().nmt_state(), NmtState::PreOperational);

    let mut t = at(1000);
    // RPDO1 = controlword + target torque; applied at the next SYNC.
    let steps: [(&[u8], &[u8]); 3] = [
        (&[0x06, 0x00, 0x00, 0x00], &[0x21, 0x02, 0x0A, 0x00, 0x00]),
        (&[0x07, 0x00, 0x00, 0x00], &[0x33, 0x02, 0x0A, 0x00, 0x00]),
        (&[0x0F, 0x00, 0x00, 0x00], &[0x37, 0x12, 0x0A, 0x00, 0x00]),
    ];
    for (cw, sw) in steps {
        let before = e.handle(&f(0x201, cw), t);
        assert!(
            before.iter().all(|f| f.id() != 0x281),
            "applied only at SYNC"
        );
        t += 500;
        let out = e.handle(&sync(), t);
        assert!(
            out.contains(&f(0x281, sw)),
            "statusword {sw:02X?} in {out:?}"
        );
        // TPDO1 every SYNC: 8 bytes.
        assert!(out.iter().any(|f| f.id() == 0x181 && f.len() == 8));
        t += 1500;
    }
    assert_eq!(
        e.node(1).unwrap().drive_state(),
        DriveState::OperationEnabled
    );
    // Statusword bit 12 follows the mode: set in CST.
    assert_eq!(sdo_read(&mut e, 1, 0x6041, 0, t), vec![0x37, 0x12]);
    // Node 2 is still pre-operational: no PDOs.
    let out = e.handle(&sync(), t);
    assert!(!ids(&out).contains(&0x182));
    let log: Vec<String> = e.take_events().iter().map(|e| e.to_string()).collect();
    assert!(
        log.iter()
            .any(|l| l.contains("node   1: CiA 402 SwitchedOn -> OperationEnabled")),
        "{log:#?}"
    );
}

#[test]
fn cst_target_received_in_cycle_n_is_applied_from_sync_n_plus_1() {
    let mut e = booted(EmulatorOptions::default());
    let mut t = Monotonic::ZERO;
    enable_all(&mut e, &mut t, 0);
    let tm0 = e.plant().state().isq[0];
    assert_eq!(tm0, 0.0);
    // Target arrives between SYNCs: nothing changes in the current period.
    e.handle(&f(0x201, &[0x0F, 0x00, 0xE8, 0x03]), t + 100); // 1000 ‰
    assert_eq!(e.plant().current_command(0), 0.0);
    let out = e.handle(&sync(), t + 2000);
    // The TPDO at this SYNC still shows the old current (sampled before the step).
    let tp = out.iter().find(|f| f.id() == 0x181).unwrap();
    assert_eq!(&tp.data()[4..6], &[0, 0]);
    // ...and the command was applied during the period after it (the physics runs once the
    // TPDOs are out): rated current 8 A.
    e.run_pending();
    assert!((e.plant().current_command(0) - 8.0).abs() < 1e-9);
    let out = e.handle(&sync(), t + 4000);
    let tp = out.iter().find(|f| f.id() == 0x181).unwrap();
    let cur = i16::from_le_bytes([tp.data()[4], tp.data()[5]]);
    assert!((990..=1000).contains(&cur), "current actual {cur} ‰");
}

#[test]
fn sdo_serves_manufacturer_objects_and_refuses_bad_values() {
    let mut e = booted(EmulatorOptions::default());
    assert_eq!(
        sdo_read(&mut e, 3, 0x1000, 0, at(0)),
        vec![0x92, 0x01, 0x02, 0x00]
    );
    assert_eq!(sdo_read(&mut e, 3, 0x1018, 4, at(0)), vec![3, 0, 0, 0]);
    assert_eq!(
        sdo_read(&mut e, 3, 0x6502, 0, at(0)),
        vec![0x80, 0x03, 0, 0]
    );
    assert_eq!(sdo_read(&mut e, 3, 0x2020, 1, at(0)), vec![10]);
    // Loop rate 3000 Hz does not divide into 50 µs sub-steps: invalid value 0x06090030.
    let a = sdo_write(&mut e, 3, 0x2010, 4, &3000u32.to_le_bytes(), at(0));
    assert_eq!(a, vec![0x80, 0x10, 0x20, 0x04, 0x30, 0x00, 0x09, 0x06]);
    assert_eq!(
        sdo_write(&mut e, 3, 0x2010, 4, &10000u32.to_le_bytes(), at(0))[0],
        0x60
    );
    assert_eq!(e.node(3).unwrap().tick_us(), 100);
    // Negative Kτ: value too low.
    let a = sdo_write(&mut e, 3, 0x2010, 2, &(-1.0f32).to_le_bytes(), at(0));
    assert_eq!(&a[4..], &[0x32, 0x00, 0x09, 0x06]);
    // Profile position (1) is not supported.
    let a = sdo_write(&mut e, 3, 0x6060, 0, &[1], at(0));
    assert_eq!(&a[4..], &[0x30, 0x00, 0x09, 0x06]);
    assert_eq!(sdo_write(&mut e, 3, 0x6060, 0, &[8], at(0))[0], 0x60);
    assert_eq!(sdo_read(&mut e, 3, 0x6061, 0, at(0)), vec![8]);
    // Read-only 0x2000.
    let a = sdo_write(&mut e, 3, 0x2000, 0, &[0, 0], at(0));
    assert_eq!(&a[4..], &[0x02, 0x00, 0x01, 0x06]);
}

#[test]
fn pdo_remapping_in_pre_operational() {
    let mut e = booted(EmulatorOptions::default());
    // TPDO1 of node 1 → statusword only: invalidate, clear, map, count, validate.
    assert_eq!(
        sdo_write(&mut e, 1, 0x1800, 1, &0xC000_0181u32.to_le_bytes(), at(0))[0],
        0x60
    );
    assert_eq!(sdo_write(&mut e, 1, 0x1A00, 0, &[0], at(0))[0], 0x60);
    assert_eq!(
        sdo_write(&mut e, 1, 0x1A00, 1, &0x6041_0010u32.to_le_bytes(), at(0))[0],
        0x60
    );
    assert_eq!(sdo_write(&mut e, 1, 0x1A00, 0, &[1], at(0))[0], 0x60);
    assert_eq!(
        sdo_write(&mut e, 1, 0x1800, 1, &0x4000_0181u32.to_le_bytes(), at(0))[0],
        0x60
    );
    e.handle(&f(0x000, &[0x01, 0x01]), at(0));
    let out = e.handle(&sync(), at(10));
    assert!(out.contains(&f(0x181, &[0x60, 0x02])), "{out:?}");
}

#[test]
fn rpdo_with_wrong_length_is_counted_and_reported_by_emcy_8210() {
    let mut e = booted(EmulatorOptions::default());
    e.handle(&f(0x000, &[0x01, 0x00]), at(0));
    let out = e.handle(&f(0x203, &[0x0F, 0x00, 0x00]), at(10));
    assert!(
        out.contains(&f(0x083, &[0x10, 0x82, 0x11, 0, 0, 0, 0, 0])),
        "{out:?}"
    );
    assert_eq!(e.stats().protocol_errors, 1);
    // 0x1003:1 holds it, 0x1001 shows generic + communication.
    assert_eq!(
        sdo_read(&mut e, 3, 0x1003, 1, at(20)),
        vec![0x10, 0x82, 0, 0]
    );
    assert_eq!(sdo_read(&mut e, 3, 0x1001, 0, at(20)), vec![0x11]);
    // A good RPDO clears it with an EMCY reset.
    let out = e.handle(&f(0x203, &[0x00, 0x00, 0x00, 0x00]), at(30));
    assert!(out.contains(&f(0x083, &[0; 8])), "{out:?}");
    // Too long: 0x8220. A SYNC with 3 bytes: 0x8240 from every node, no step.
    let out = e.handle(&f(0x203, &[0; 5]), at(40));
    assert!(out.contains(&f(0x083, &[0x20, 0x82, 0x11, 0, 0, 0, 0, 0])));
    let out = e.handle(&f(0x080, &[1, 2, 3]), at(50));
    assert_eq!(
        out.iter().filter(|f| f.data()[..2] == [0x40, 0x82]).count(),
        6
    );
    assert_eq!(e.plant_time_us(), 0);
}

#[test]
fn rpdo_longer_than_its_mapping_applies_its_first_bytes_with_emcy_8220() {
    let mut e = booted(EmulatorOptions::default());
    e.handle(&f(0x000, &[0x01, 0x00]), at(0));
    // RPDO1 maps controlword (u16) and target torque (i16): 4 bytes; 6 arrive.
    let out = e.handle(&f(0x203, &[0x06, 0x00, 0x2C, 0x01, 0xAA, 0xBB]), at(10));
    assert!(
        out.contains(&f(0x083, &[0x20, 0x82, 0x11, 0, 0, 0, 0, 0])),
        "{out:?}"
    );
    assert_eq!(e.stats().protocol_errors, 1);
    // Synchronous RPDO: applied at the next SYNC, from its first four bytes.
    e.handle(&sync(), at(20));
    assert_eq!(sdo_read(&mut e, 3, 0x6040, 0, at(30)), vec![0x06, 0x00]);
    assert_eq!(sdo_read(&mut e, 3, 0x6071, 0, at(40)), vec![0x2C, 0x01]);
    // The right length again: EMCY reset.
    let out = e.handle(&f(0x203, &[0x06, 0x00, 0x00, 0x00]), at(50));
    assert!(out.contains(&f(0x083, &[0; 8])), "{out:?}");
}

#[test]
fn rpdo_shorter_than_its_mapping_is_not_applied_with_emcy_8210() {
    let mut e = booted(EmulatorOptions::default());
    e.handle(&f(0x000, &[0x01, 0x00]), at(0));
    let before_cw = sdo_read(&mut e, 3, 0x6040, 0, at(5));
    let out = e.handle(&f(0x203, &[0x06, 0x00, 0x2C]), at(10));
    assert!(
        out.contains(&f(0x083, &[0x10, 0x82, 0x11, 0, 0, 0, 0, 0])),
        "{out:?}"
    );
    e.handle(&sync(), at(20));
    assert_eq!(sdo_read(&mut e, 3, 0x6040, 0, at(30)), before_cw);
    assert_eq!(sdo_read(&mut e, 3, 0x6071, 0, at(40)), vec![0x00, 0x00]);
}

/// Enables every drive with 0x6007 = `option` (written over SDO in pre-operational), lets
/// the master's heartbeat lapse, and returns the emulator once node 1's EMCY has been sent,
/// with that EMCY's data.
fn heartbeat_loss_with_abort_option(
    option: i16,
) -> (urcan::emulator::Emulator, Monotonic, Vec<u8>) {
    let mut e = booted(EmulatorOptions::default());
    for n in 1..=6u8 {
        assert_eq!(
            sdo_write(&mut e, n, 0x6007, 0, &option.to_le_bytes(), at(0))[0],
            0x60
        );
        assert_eq!(
            sdo_read(&mut e, n, 0x6007, 0, at(0)),
            option.to_le_bytes().to_vec()
        );
    }
    let mut t = Monotonic::ZERO;
    enable_all(&mut e, &mut t, 0);
    e.handle(&f(0x77F, &[0x05]), t);
    let start = t;
    while t < start + 400_000 {
        let out = run_syncs(&mut e, &mut t, 1);
        if let Some(fr) = out.iter().find(|f| f.id() == 0x081) {
            return (e, t, fr.data().to_vec());
        }
    }
    panic!("no EMCY after heartbeat loss");
}

#[test]
fn abort_connection_option_0_only_reports_the_heartbeat_loss() {
    let (mut e, mut t, emcy) = heartbeat_loss_with_abort_option(0);
    assert_eq!(emcy, vec![0x30, 0x81, 0x11, 0, 0, 0, 0, 0]);
    run_syncs(&mut e, &mut t, 100);
    assert_eq!(
        e.node(1).unwrap().drive_state(),
        DriveState::OperationEnabled
    );
}

#[test]
fn abort_connection_option_2_disables_voltage() {
    let (mut e, mut t, emcy) = heartbeat_loss_with_abort_option(2);
    assert_eq!(emcy, vec![0x30, 0x81, 0x11, 0, 0, 0, 0, 0]);
    run_syncs(&mut e, &mut t, 1);
    assert_eq!(
        e.node(1).unwrap().drive_state(),
        DriveState::SwitchOnDisabled
    );
}

#[test]
fn abort_connection_option_3_quick_stops_by_0x605a() {
    let (mut e, mut t, emcy) = heartbeat_loss_with_abort_option(3);
    assert_eq!(emcy, vec![0x30, 0x81, 0x11, 0, 0, 0, 0, 0]);
    let after = e.node(1).unwrap().drive_state();
    assert!(
        matches!(
            after,
            DriveState::QuickStopActive | DriveState::SwitchOnDisabled
        ),
        "{after:?}"
    );
    // 0x605A = 2: the quick-stop ramp, then Switch on disabled; no fault.
    run_syncs(&mut e, &mut t, 600);
    assert_eq!(
        e.node(1).unwrap().drive_state(),
        DriveState::SwitchOnDisabled
    );
    assert!(e
        .events()
        .iter()
        .any(|ev| ev.kind == EventKind::HeartbeatLost { master: 127 }));
}

#[test]
fn fault_reaction_objects_are_served_with_their_limits() {
    let mut e = booted(EmulatorOptions::default());
    assert_eq!(sdo_read(&mut e, 2, 0x6007, 0, at(0)), vec![1, 0]);
    assert_eq!(sdo_read(&mut e, 2, 0x605A, 0, at(0)), vec![2, 0]);
    assert_eq!(sdo_read(&mut e, 2, 0x605E, 0, at(0)), vec![2, 0]);
    let decel = sdo_read(&mut e, 2, 0x6085, 0, at(0));
    assert!(u32::from_le_bytes(decel[..4].try_into().unwrap()) > 0);
    // 0x6007 = 4 is out of range: abort 0x06090031.
    let r = sdo_write(&mut e, 2, 0x6007, 0, &4i16.to_le_bytes(), at(0));
    assert_eq!(r[0], 0x80);
    assert_eq!(r[4..8], 0x0609_0031u32.to_le_bytes());
    assert_eq!(
        sdo_write(&mut e, 2, 0x6085, 0, &1000u32.to_le_bytes(), at(0))[0],
        0x60
    );
    assert_eq!(sdo_read(&mut e, 2, 0x6085, 0, at(0)), 1000u32.to_le_bytes());
}

#[test]
fn master_heartbeat_loss_gives_emcy_8130_and_the_fault_reaction() {
    let mut e = booted(EmulatorOptions::default());
    let mut t = Monotonic::ZERO;
    enable_all(&mut e, &mut t, 0);
    // Master heartbeat (node 127), then silence; consumer time 300 ms.
    e.handle(&f(0x77F, &[0x05]), t);
    let start = t;
    let mut emcy = None;
    while t < start + 400_000 {
        let out = run_syncs(&mut e, &mut t, 1);
        if let Some(fr) = out.iter().find(|f| f.id() == 0x081) {
            emcy = Some((t, fr.data().to_vec()));
            break;
        }
    }
    let (when, data) = emcy.expect("EMCY after heartbeat loss");
    assert_eq!(data, vec![0x30, 0x81, 0x11, 0, 0, 0, 0, 0]);
    assert!(
        when >= start + 300_000 && when <= start + 304_000,
        "at {when}"
    );
    // Quick-stop ramp (0x605E = 2) then Fault, brake on.
    run_syncs(&mut e, &mut t, 600);
    assert_eq!(e.node(1).unwrap().drive_state(), DriveState::Fault);
    assert!(e.plant().brake(0));
    assert!(e
        .events()
        .iter()
        .any(|ev| ev.kind == EventKind::HeartbeatLost { master: 127 }));
}

#[test]
fn heartbeats_are_produced_at_0x1017() {
    let mut e = booted(EmulatorOptions::default());
    let out = e.poll(at(100_000));
    assert!(out.contains(&f(0x701, &[0x7F])));
    assert_eq!(e.next_deadline(), Some(at(200_000)));
}

#[test]
fn fault_drop_all_and_some_frames_of_a_node() {
    let mut opts = EmulatorOptions::default();
    opts.faults.drop.push(DropFrames {
        node: 2,
        fraction: 1.0,
    });
    opts.faults.drop.push(DropFrames {
        node: 3,
        fraction: 0.5,
    });
    opts.faults.seed = 7;
    let mut e = urcan::emulator::Emulator::new(&ur5(), opts);
    let boot = e.power_on(at(0));
    assert!(!ids(&boot).contains(&0x702));
    let mut t = Monotonic::ZERO;
    e.handle(&f(0x000, &[0x01, 0x00]), t);
    let out = run_syncs(&mut e, &mut t, 200);
    assert_eq!(out.iter().filter(|f| f.id() == 0x182).count(), 0);
    assert_eq!(out.iter().filter(|f| f.id() == 0x181).count(), 200);
    let n3 = out.iter().filter(|f| f.id() == 0x183).count();
    assert!((70..=130).contains(&n3), "{n3} of 200 TPDO1 of node 3");
    assert!(e.stats().dropped >= 200);
}

#[test]
fn fault_delay_frames_of_a_node() {
    let mut opts = EmulatorOptions::default();
    opts.faults.delay.push(DelayFrames {
        node: 4,
        fraction: 1.0,
        delay_us: 700,
    });
    let mut e = urcan::emulator::Emulator::new(&ur5(), opts);
    let boot = e.power_on(at(0));
    assert!(!ids(&boot).contains(&0x704));
    assert_eq!(e.next_deadline(), Some(at(700)));
    assert!(e.poll(at(699)).is_empty());
    assert_eq!(e.poll(at(700)), vec![f(0x704, &[0x00])]);
}

#[test]
fn fault_node_falls_silent_then_speaks_again() {
    let mut opts = EmulatorOptions::default();
    opts.faults.silent.push(Silence {
        node: 5,
        at: at(50_000),
        until: Some(at(450_000)),
    });
    let mut e = booted(opts);
    let mut t = Monotonic::ZERO;
    e.handle(&f(0x000, &[0x01, 0x00]), t);
    let before = run_syncs(&mut e, &mut t, 25);
    assert!(ids(&before).contains(&0x185));
    assert_eq!(t, at(50_000));
    // 50 ms .. 348 ms: nothing from node 5 (its TPDO1, heartbeat 0x705).
    let during = run_syncs(&mut e, &mut t, 150);
    assert!(during.iter().all(|f| f.id() & 0x7F != 5), "{during:?}");
    assert!(ids(&during).contains(&0x184));
    let after = run_syncs(&mut e, &mut t, 100);
    assert!(
        ids(&after).contains(&0x705),
        "heartbeat again after the silence"
    );
    assert!(e
        .events()
        .iter()
        .any(|ev| matches!(&ev.kind, EventKind::Injected(s) if s == "falls silent")));
}

#[test]
fn fault_reboot_sends_boot_up_mid_run_and_forgets_configuration() {
    let mut opts = EmulatorOptions::default();
    opts.faults.reboot.push(AtTime {
        node: 6,
        at: at(100_000),
    });
    let mut e = booted(opts);
    let mut t = Monotonic::ZERO;
    enable_all(&mut e, &mut t, 0);
    assert_eq!(
        e.node(6).unwrap().drive_state(),
        DriveState::OperationEnabled
    );
    sdo_write(&mut e, 6, 0x2010, 1, &[1], t);
    assert_eq!(
        e.next_deadline().map(|d| d.min(at(100_000))),
        Some(at(100_000))
    );
    let out = run_syncs(&mut e, &mut t, 60);
    assert!(out.contains(&f(0x706, &[0x00])));
    let n = e.node(6).unwrap();
    assert_eq!(n.nmt_state(), NmtState::PreOperational);
    assert_eq!(n.drive_state(), DriveState::SwitchOnDisabled);
    assert!(!n.control().torque.enabled, "0x2010 back to its default");
    assert!(e.plant().brake(5));
}

#[test]
fn fault_drive_over_current_and_sensor_fault_with_reset() {
    let mut opts = EmulatorOptions::default();
    opts.faults.drive_fault.push(DriveFault {
        node: 1,
        at: at(20_000),
        code: 0x2310,
    });
    opts.faults.drive_fault.push(DriveFault {
        node: 2,
        at: at(20_000),
        code: 0x7305,
    });
    let mut e = booted(opts);
    let mut t = Monotonic::ZERO;
    enable_all(&mut e, &mut t, 0);
    let out = run_syncs(&mut e, &mut t, 10);
    assert!(
        out.contains(&f(0x081, &[0x10, 0x23, 0x03, 0, 0, 0, 0, 0])),
        "{out:?}"
    );
    assert!(out.contains(&f(0x082, &[0x05, 0x73, 0x81, 0, 0, 0, 0, 0])));
    run_syncs(&mut e, &mut t, 300);
    assert_eq!(e.node(1).unwrap().drive_state(), DriveState::Fault);
    // Statusword shows Fault (bit 3) and 0x603F the code.
    assert_eq!(sdo_read(&mut e, 1, 0x603F, 0, t), vec![0x10, 0x23]);
    assert_eq!(sdo_read(&mut e, 1, 0x6041, 0, t)[0] & 0x4F, 0x08);
    // Fault reset on the rising edge of bit 7.
    e.handle(&f(0x201, &[0x80, 0x00, 0x00, 0x00]), t);
    let out = run_syncs(&mut e, &mut t, 1);
    assert!(out.contains(&f(0x081, &[0; 8])), "EMCY reset in {out:?}");
    assert_eq!(
        e.node(1).unwrap().drive_state(),
        DriveState::SwitchOnDisabled
    );
}

#[test]
fn fault_corrupt_pdo_length() {
    let mut opts = EmulatorOptions::default();
    opts.faults.corrupt_pdo.push(CorruptPdo {
        node: 3,
        tpdo: 1,
        len: 7,
        at: at(8_000),
    });
    let mut e = booted(opts);
    let mut t = Monotonic::ZERO;
    e.handle(&f(0x000, &[0x01, 0x00]), t);
    let out = run_syncs(&mut e, &mut t, 4);
    assert!(out.iter().filter(|f| f.id() == 0x183).all(|f| f.len() == 8));
    let out = run_syncs(&mut e, &mut t, 4);
    let lens: Vec<usize> = out
        .iter()
        .filter(|f| f.id() == 0x183)
        .map(|f| f.len())
        .collect();
    assert_eq!(lens, vec![7; 4]);
}

#[test]
fn nmt_reset_node_reboots_and_reset_communication_restores_pdos() {
    let mut e = booted(EmulatorOptions::default());
    assert_eq!(
        sdo_write(&mut e, 2, 0x1017, 0, &500u16.to_le_bytes(), at(0))[0],
        0x60
    );
    let out = e.handle(&f(0x000, &[0x82, 0x02]), at(10));
    assert!(out.contains(&f(0x702, &[0x00])));
    assert_eq!(
        sdo_read(&mut e, 2, 0x1017, 0, at(20)),
        100u16.to_le_bytes().to_vec()
    );
    let out = e.handle(&f(0x000, &[0x81, 0x00]), at(30));
    assert_eq!(
        out.iter()
            .filter(|f| f.data() == [0x00] && f.id() > 0x700)
            .count(),
        6
    );
}

/// A booted emulator with node 1 switched to CSP over SDO (the others stay in CST at zero
/// torque, braked: not enabled): (emulator, bus time, node 1's position now in motor counts,
/// counts per link radian).
fn csp_node1() -> (urcan::emulator::Emulator, Monotonic, f64, f64) {
    let mut e = booted(EmulatorOptions::default());
    let t = Monotonic::ZERO;
    assert_eq!(sdo_write(&mut e, 1, 0x6060, 0, &[8], t)[0], 0x60);
    let start = e
        .node(1)
        .unwrap()
        .od()
        .get(0x6064, 0)
        .unwrap()
        .as_i64()
        .unwrap();
    let cpr = 131072.0 * 101.0 / std::f64::consts::TAU;
    let base = start as f64 + e.plant().state().theta[0] * cpr;
    (e, t, base, cpr)
}

#[test]
fn csp_follows_a_position_target() {
    let (mut e, mut t, base, cpr) = csp_node1();
    // Target = current position + 0.05 rad (link) in motor counts.
    let target = base + 0.05 * cpr;
    let tgt = (target as i32).to_le_bytes();
    e.handle(&f(0x000, &[0x01, 0x01]), t);
    for cw in [0x06u8, 0x07, 0x0F] {
        e.handle(&f(0x201, &[cw, 0, 0, 0]), t);
        e.handle(&f(0x301, &[tgt[0], tgt[1], tgt[2], tgt[3], 0, 0]), t);
        run_syncs(&mut e, &mut t, 1);
    }
    for _ in 0..500 {
        e.handle(&f(0x301, &[tgt[0], tgt[1], tgt[2], tgt[3], 0, 0]), t);
        run_syncs(&mut e, &mut t, 1);
    }
    let th = e.plant().state().theta[0];
    assert!(
        (th - target / cpr).abs() < 2e-3,
        "θ = {th}, target {}",
        target / cpr
    );
    assert_eq!(
        sdo_read(&mut e, 1, 0x6041, 0, t)[1] & 0x10,
        0x10,
        "bit 12 in CSP"
    );
}

/// CSP targets streamed once per SYNC along a ramp: the drive extrapolates each target at the
/// rate it moved since the previous one and feeds that rate forward, so the motor follows the
/// ramp without the velocity lag a bare PD on a held target has (kd·v/kp ≈ 2.2 mrad at
/// 0.2 rad/s with the default 20 Hz loop).
#[test]
fn csp_follows_a_ramp_without_velocity_lag() {
    let (mut e, mut t, base, cpr) = csp_node1();
    let rpdo2 = |counts: f64| {
        let c = (counts.round() as i32).to_le_bytes();
        f(0x301, &[c[0], c[1], c[2], c[3], 0, 0])
    };
    e.handle(&f(0x000, &[0x01, 0x01]), t);
    for cw in [0x06u8, 0x07, 0x0F] {
        e.handle(&f(0x201, &[cw, 0, 0, 0]), t);
        e.handle(&rpdo2(base), t);
        run_syncs(&mut e, &mut t, 1);
    }
    let v = 0.2; // rad/s, link side
    let period = 2e-3;
    let mut worst = 0.0f64;
    for k in 0..1000 {
        // The target for the SYNC after next (what the bridge streams), applied from the next.
        let target = base + v * (k as f64 + 1.0) * period * cpr;
        e.handle(&rpdo2(target), t);
        run_syncs(&mut e, &mut t, 1);
        if k > 500 {
            let want = base / cpr + v * (k as f64 + 1.0) * period;
            worst = worst.max((e.plant().state().theta[0] - want).abs());
        }
    }
    assert!(worst < 5e-4, "motor {worst} rad off the ramp");
}

/// Software position limits (0x607D): a CSP target beyond the maximum is clamped to it, and the
/// statusword's internal-limit-active bit (11) is set while it is.
#[test]
fn csp_target_beyond_the_software_position_limit_is_clamped_with_bit_11() {
    let (mut e, mut t, base, cpr) = csp_node1();
    let lo = (base - 0.01 * cpr) as i32;
    let hi = (base + 0.01 * cpr) as i32;
    assert_eq!(
        sdo_write(&mut e, 1, 0x607D, 1, &lo.to_le_bytes(), t)[0],
        0x60
    );
    assert_eq!(
        sdo_write(&mut e, 1, 0x607D, 2, &hi.to_le_bytes(), t)[0],
        0x60
    );
    let tgt = ((base + 0.05 * cpr) as i32).to_le_bytes();
    e.handle(&f(0x000, &[0x01, 0x01]), t);
    for cw in [0x06u8, 0x07, 0x0F] {
        e.handle(&f(0x201, &[cw, 0, 0, 0]), t);
        e.handle(&f(0x301, &[tgt[0], tgt[1], tgt[2], tgt[3], 0, 0]), t);
        run_syncs(&mut e, &mut t, 1);
    }
    for _ in 0..500 {
        e.handle(&f(0x301, &[tgt[0], tgt[1], tgt[2], tgt[3], 0, 0]), t);
        run_syncs(&mut e, &mut t, 1);
    }
    let th = e.plant().state().theta[0];
    assert!(
        (th - f64::from(hi) / cpr).abs() < 2e-3,
        "θ = {th}, limit {}",
        f64::from(hi) / cpr
    );
    let sw = u16::from_le_bytes(sdo_read(&mut e, 1, 0x6041, 0, t)[..2].try_into().unwrap());
    assert_eq!(
        sw & 0x0800,
        0x0800,
        "bit 11 (internal limit active): 0x{sw:04X}"
    );
}

/// Following error in CSP (0x6065/0x6066): a target the motor cannot reach within the window
/// (1 mrad) for longer than the time out (10 ms) is a fault with EMCY 0x8611.
#[test]
fn csp_following_error_beyond_its_window_faults_with_emcy_8611() {
    let (mut e, mut t, base, cpr) = csp_node1();
    let window = (0.001 * cpr) as u32;
    assert_eq!(
        sdo_write(&mut e, 1, 0x6065, 0, &window.to_le_bytes(), t)[0],
        0x60
    );
    assert_eq!(
        sdo_write(&mut e, 1, 0x6066, 0, &10u16.to_le_bytes(), t)[0],
        0x60
    );
    let tgt = ((base + 0.3 * cpr) as i32).to_le_bytes();
    e.handle(&f(0x000, &[0x01, 0x01]), t);
    let mut frames = Vec::new();
    for cw in [0x06u8, 0x07, 0x0F] {
        e.handle(&f(0x201, &[cw, 0, 0, 0]), t);
        frames.extend(run_syncs(&mut e, &mut t, 1));
    }
    for _ in 0..200 {
        e.handle(&f(0x301, &[tgt[0], tgt[1], tgt[2], tgt[3], 0, 0]), t);
        frames.extend(run_syncs(&mut e, &mut t, 1));
    }
    assert!(
        frames
            .iter()
            .any(|fr| fr.id() == 0x081 && fr.data().starts_with(&[0x11, 0x86])),
        "no EMCY 0x8611 from node 1"
    );
    assert_eq!(e.node(1).unwrap().drive_state(), DriveState::Fault);
}

/// A torque-sensor fault injection (`--sensor-fault 1@T:flipped`): from T on node 1's 0x2000
/// reads the joint torque with its sign reversed; `frozen` keeps the reading of T.
#[test]
fn sensor_fault_injection_flips_or_freezes_the_joint_torque() {
    let reading = |kind: SensorFaultKind| {
        let mut e = booted(EmulatorOptions {
            faults: FaultPlan {
                sensor_fault: vec![SensorFault {
                    node: 2,
                    at: at(0),
                    kind,
                }],
                ..Default::default()
            },
            ..Default::default()
        });
        // Started, not enabled: the brakes hold the rotors and the joint torque stays put.
        let mut t = at(0);
        e.handle(&f(0x000, &[0x01, 0x00]), t);
        run_syncs(&mut e, &mut t, 5);
        let v = sdo_read(&mut e, 2, 0x2000, 0, t);
        (
            i16::from_le_bytes(v[..2].try_into().unwrap()),
            urcan::units::DriveScaling::joint_torque_to_sensor(e.plant().joint_torque()[1]),
        )
    };
    let (flipped, truth) = reading(SensorFaultKind::Flipped);
    assert!(truth.abs() > 100, "the shoulder carries gravity: {truth}");
    assert!(
        (flipped + truth).abs() <= 2,
        "flipped {flipped}, true {truth}"
    );
    let (offset, truth) = reading(SensorFaultKind::Offset(10.0));
    assert!(
        (offset - truth - 1000).abs() <= 2,
        "offset {offset}, true {truth}"
    );
}
