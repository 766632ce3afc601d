//! The bridge against injected faults, closed loop on the virtual clock: heartbeat loss, a
//! dropped TPDO burst (short: ridden out and counted; long: stop), a drive fault EMCY, and a
//! drive rebooting mid-run (brought back while the others hold). Every run ends as `urcan run`
//! with a duration does: a stop to Stopped, or the unattended stop after a fault.

use urcan::bridge::master::Phase;
use urcan::canopen::Monotonic;
use urcan::config::Config;
use urcan::control::ControllerKind;
use urcan::emulator::fault::{AtTime, CorruptPdo, DriveFault, Silence};
use urcan::harness::sim::{simulate, PathKind, SimOptions, SimReport};

const T_FAULT: Monotonic = Monotonic::from_micros(1_000_000);

fn run(cfg: &Config, f: impl FnOnce(&mut SimOptions)) -> SimReport {
    let mut o = SimOptions::new(ControllerKind::Pd, PathKind::Hold);
    o.duration_s = Some(2.5);
    f(&mut o);
    simulate(cfg, &o).expect("simulation runs")
}

fn ur5() -> Config {
    Config::preset("ur5").unwrap()
}

#[test]
fn healthy_run_has_no_fault() {
    let r = run(&ur5(), |_| {});
    assert_eq!(r.phase, Phase::Stopped, "{:#?}", r.events);
    assert!(r.fault.is_none());
    assert_eq!(r.tpdo_missing, 0);
    assert!(r.metrics.max_tracking_error_rad < 1e-3, "{:?}", r.metrics);
}

#[test]
fn heartbeat_loss_stops_the_arm_and_names_the_node() {
    let mut cfg = ur5();
    // Let the heartbeat watchdog, not the TPDO watchdog, see the silence first.
    cfg.bus.missed_tpdo_limit = 10_000;
    let r = run(&cfg, |o| {
        o.faults.silent.push(Silence {
            node: 3,
            at: T_FAULT,
            until: None,
        })
    });
    assert_eq!(r.phase, Phase::Fault);
    let f = r.fault.unwrap();
    assert!(f.contains("heartbeat of node 3 lost"), "{f}");
    assert!(
        r.events
            .iter()
            .any(|e| e.contains("quick stop of all drives")),
        "{:#?}",
        r.events
    );
}

/// Every node falls silent at once (an emulator killed, a cable pulled): the TPDO watchdog
/// reaches its limit for all six in the same cycle, and the fault names all six, not only the
/// first.
#[test]
fn every_node_silent_at_once_is_named_in_the_fault() {
    use urcan::bridge::master::Fault;
    let r = run(&ur5(), |o| {
        for node in 1..=6 {
            o.faults.silent.push(Silence {
                node,
                at: T_FAULT,
                until: None,
            });
        }
    });
    assert_eq!(r.phase, Phase::Fault);
    let f = r.fault.clone().unwrap();
    assert!(
        f.contains("node 1: TPDO1 missing for 3 consecutive cycles")
            && f.contains("node(s) 2, 3, 4, 5, 6 silent too"),
        "{f}"
    );
    match &r.fault_detail {
        Some(Fault::TpdoMissing { node: 1, also, .. }) => assert_eq!(also, &[2, 3, 4, 5, 6]),
        other => panic!("{other:?}"),
    }
}

/// Heartbeats lost one after the other: the first latches the fault; the others that time out
/// within the heartbeat timeout of it (300 ms) are added to it and logged; a node that stays
/// alive, or falls silent only later, is not named.
#[test]
fn heartbeats_lost_within_the_timeout_are_collected_in_the_fault() {
    use urcan::bridge::master::Fault;
    let mut cfg = ur5();
    cfg.bus.missed_tpdo_limit = 10_000;
    let r = run(&cfg, |o| {
        for (node, at) in [(2, T_FAULT), (4, T_FAULT + 50_000), (6, T_FAULT + 120_000)] {
            o.faults.silent.push(Silence {
                node,
                at,
                until: None,
            });
        }
        // Silent 700 ms after the others: its heartbeat times out well after the window.
        o.faults.silent.push(Silence {
            node: 5,
            at: T_FAULT + 700_000,
            until: None,
        });
    });
    assert_eq!(r.phase, Phase::Fault);
    let f = r.fault.clone().unwrap();
    assert!(
        f.contains("heartbeat of node 2 lost") && f.contains("node(s) 4, 6 silent too"),
        "{f}\n{:#?}",
        r.events
    );
    match &r.fault_detail {
        Some(Fault::HeartbeatLost { node: 2, also, .. }) => assert_eq!(also, &[4, 6]),
        other => panic!("{other:?}"),
    }
    for n in [4, 6] {
        assert!(
            r.events
                .iter()
                .any(|e| e.contains(&format!("node {n}")) && e.contains("silent too")),
            "node {n}: {:#?}",
            r.events
        );
    }
}

#[test]
fn short_tpdo_burst_is_ridden_out_and_counted() {
    let r = run(&ur5(), |o| {
        o.faults.silent.push(Silence {
            node: 2,
            at: T_FAULT,
            until: Some(T_FAULT + 4_000),
        })
    });
    assert_eq!(r.phase, Phase::Stopped, "{:?} {:#?}", r.fault, r.events);
    assert!(
        r.tpdo_missing >= 1 && r.tpdo_missing < 3,
        "missing {}",
        r.tpdo_missing
    );
}

#[test]
fn long_tpdo_burst_stops_the_arm() {
    let r = run(&ur5(), |o| {
        o.faults.silent.push(Silence {
            node: 2,
            at: T_FAULT,
            until: Some(T_FAULT + 40_000),
        })
    });
    assert_eq!(r.phase, Phase::Fault);
    let f = r.fault.unwrap();
    assert!(
        f.contains("node 2: TPDO1 missing for 3 consecutive cycles"),
        "{f}"
    );
}

#[test]
fn drive_fault_emcy_stops_the_arm() {
    let r = run(&ur5(), |o| {
        o.faults.drive_fault.push(DriveFault {
            node: 4,
            at: T_FAULT,
            code: 0x2310,
        })
    });
    assert_eq!(r.phase, Phase::Fault);
    let f = r.fault.unwrap();
    assert!(f.contains("node 4") && f.contains("0x2310"), "{f}");
}

#[test]
fn rebooted_drive_is_brought_back_while_the_others_hold() {
    let r = run(&ur5(), |o| {
        o.duration_s = Some(3.0);
        o.faults.reboot.push(AtTime {
            node: 5,
            at: T_FAULT,
        });
    });
    assert!(r.fault.is_none(), "{:?} {:#?}", r.fault, r.events);
    assert_eq!(r.phase, Phase::Stopped, "{:#?}", r.events);
    let i = r
        .events
        .iter()
        .position(|e| e.contains("rebooted mid-run"))
        .expect("reboot seen");
    assert!(
        r.events[i..]
            .iter()
            .any(|e| e.contains("node 5: configured and verified")),
        "{:#?}",
        r.events
    );
    assert!(
        r.events[i..]
            .iter()
            .any(|e| e.contains("all drives in Operation enabled")),
        "{:#?}",
        r.events
    );
    // The others held: the arm stayed put.
    assert!(r.metrics.max_tracking_error_rad < 0.02, "{:?}", r.metrics);
}

/// CiA 301 PDO length rule at the master: a TPDO1 shorter than its mapping is not used. The
/// cycle counts it missing (the last data is held), the event names the node and the length,
/// and `missed_tpdo_limit` of them in a row is a fault naming the node.
#[test]
fn short_tpdo_is_treated_as_missing_and_reported_by_node() {
    let r = run(&ur5(), |o| {
        o.faults.corrupt_pdo.push(CorruptPdo {
            node: 3,
            tpdo: 1,
            len: 7,
            at: T_FAULT,
        })
    });
    assert_eq!(r.phase, Phase::Fault, "{:#?}", r.events);
    let f = r.fault.unwrap();
    assert!(
        f.contains("node 3: TPDO1 missing for 3 consecutive cycles"),
        "{f}"
    );
    assert!(r.tpdo_missing >= 3, "missing {}", r.tpdo_missing);
    let short: Vec<&String> = r
        .events
        .iter()
        .filter(|e| e.contains("node 3: frame 183#") && e.contains("expected 8 data bytes, got 7"))
        .collect();
    assert!(!short.is_empty(), "{:#?}", r.events);
    assert!(
        r.events
            .iter()
            .any(|e| e.contains("node 3: TPDO1 missing at cycle")),
        "{:#?}",
        r.events
    );
    // Only node 3's data was short: until the fault nobody else was counted missing.
    let fault = r
        .events
        .iter()
        .position(|e| e.contains("FAULT"))
        .expect("fault event");
    assert!(
        !r.events[..fault]
            .iter()
            .any(|e| e.contains("TPDO1 missing") && !e.contains("node 3:")),
        "{:#?}",
        r.events
    );
}

/// The frame-loss campaign on the virtual clock (on the wire it is not yet
/// a test): every drive loses 1 %, 5 % or 20 % of the frames it sends, from power-on (seeded).
/// 1 % is ridden through with TPDOs counted missing; at 5 % and 20 % the run may stop, but only
/// by a watchdog (TPDO1 missing, heartbeat lost, an SDO of the boot unanswered after its
/// retries) — and no RPDO1 ever commands more than the joint's torque limit. (Measured: at 5 %
/// and 20 % the boot already stops on a lost drive heartbeat: the consumer's 300 ms is three
/// 100 ms periods, and two heartbeats lost in a row can reach it.)
#[test]
fn frame_loss_is_ridden_through_or_stopped_and_never_over_the_torque_limit() {
    use urcan::bridge::master::{ConfigFailure, Fault, SdoFailureKind};
    use urcan::bus::candump::{parse_str, LogContent};
    use urcan::emulator::fault::DropFrames;
    use urcan::units::DriveScaling;
    let cfg = ur5();
    let limits: Vec<i32> = cfg
        .joints
        .iter()
        .map(|j| i32::from(DriveScaling::of_joint(j).max_torque_permille(j.torque_limit)))
        .collect();
    for fraction in [0.01, 0.05, 0.20] {
        let r = run(&cfg, |o| {
            o.record_log = true;
            // Long enough for a configuration slowed by lost SDO answers (each costs a 500 ms
            // timeout and a retry) to finish and the hold to run.
            o.duration_s = Some(6.0);
            for node in 1..=6 {
                o.faults.drop.push(DropFrames { node, fraction });
            }
        });
        match &r.fault_detail {
            None => {
                assert_eq!(r.phase, Phase::Stopped, "{fraction}: {:#?}", r.events);
                assert!(
                    r.tpdo_missing > 0,
                    "{fraction}: nothing was lost: {} cycles, {:#?}",
                    r.cycles,
                    r.events
                );
            }
            Some(f) => {
                assert!(
                    fraction > 0.01,
                    "1 % frame loss faulted: {f:?}\n{:#?}",
                    r.events
                );
                let watchdog = matches!(
                    f,
                    Fault::TpdoMissing { .. }
                        | Fault::HeartbeatLost { .. }
                        | Fault::Configuration {
                            failure: ConfigFailure::Sdo { .. },
                            ..
                        }
                );
                if let Fault::Configuration {
                    failure: ConfigFailure::Sdo { failure },
                    ..
                } = f
                {
                    assert_eq!(failure.kind, SdoFailureKind::Timeout, "{fraction}: {f:?}");
                }
                assert!(watchdog, "{fraction}: {f:?}");
            }
        }
        let log = parse_str(&r.log.join("\n")).expect("the run's own log parses");
        let mut rpdos = 0;
        for l in &log {
            let LogContent::Frame(f) = &l.content else {
                continue;
            };
            if (0x201..=0x206).contains(&f.id()) && f.len() == 4 {
                rpdos += 1;
                let j = usize::from(f.id() - 0x201);
                let pm = i32::from(i16::from_le_bytes([f.data()[2], f.data()[3]]));
                assert!(
                    pm.abs() <= limits[j],
                    "{fraction}: node {} commanded {pm} permille, limit {}",
                    j + 1,
                    limits[j]
                );
            }
        }
        if fraction == 0.01 {
            assert!(rpdos > 1000, "only {rpdos} RPDO1s");
        }
        eprintln!(
            "frame loss {:.0} %: {} TPDOs missing, {rpdos} RPDO1s checked, fault {:?}",
            fraction * 100.0,
            r.tpdo_missing,
            r.fault
        );
    }
}
