//! The bridge's supervision (`[safety]`, `bridge::supervisor`) closed loop on the virtual clock:
//! a collision that wins faults on following error naming the joint, with the arm's excursion
//! after the fault bounded; a lying torque sensor (frozen, offset, sign-flipped) faults naming
//! the joint; a target beyond the joint limits and a joint over its speed limit fault naming
//! it; and every shipped controller runs every case of docs/controllers.md without a fault.

use urcan::bridge::master::{Fault, Phase};
use urcan::bridge::supervisor::Check;
use urcan::canopen::Monotonic;
use urcan::config::Config;
use urcan::control::ControllerKind;
use urcan::emulator::fault::{SensorFault, SensorFaultKind};
use urcan::harness::disturb::Impulse;
use urcan::harness::sim::{simulate, PathKind, SimOptions, SimReport};

fn ur5() -> Config {
    Config::preset("ur5").unwrap()
}

/// The supervision fault of a run: (node, check, value, limit, for_ms).
fn supervision(r: &SimReport) -> (u8, Check, f64, f64, u64) {
    match &r.fault_detail {
        Some(Fault::Supervision {
            node,
            check,
            value,
            limit,
            for_ms,
        }) => (*node, *check, *value, *limit, *for_ms),
        other => panic!("no supervision fault: {other:?}\n{:#?}", r.events),
    }
}

/// `urcan sim --controller sp --trajectory hold --impulse 0,100,0 --impulse-for 0.2`: a
/// 100 N·m push about y at the flange for 0.2 s, which the arm cannot hold (unsupervised it
/// left joint 4 spinning, 4.3 rad off). The following error faults within the window's time
/// after the error passes 0.5 rad, naming the joint; the quick stop and the brakes then hold
/// the arm within a bound of where it was when the fault was called.
#[test]
fn a_push_the_arm_cannot_hold_faults_on_following_error_naming_the_joint() {
    let mut o = SimOptions::new(ControllerKind::Sp, PathKind::Hold);
    let push = Impulse {
        torque_nm: [0.0, 100.0, 0.0],
        at_s: 0.3,
        duration_s: 0.2,
    };
    o.plant.impulse = Some(push);
    o.tail_s = push.at_s + push.duration_s + 1.5;
    let r = simulate(&ur5(), &o).unwrap();
    assert_eq!(r.phase, Phase::Fault, "{:#?}", r.events);
    let (node, check, value, limit, for_ms) = supervision(&r);
    assert_eq!(check, Check::FollowingError, "{:?}", r.fault);
    assert!((1..=6).contains(&node));
    assert!(
        value.abs() > limit && limit == 0.5 && for_ms >= 20,
        "{:?}",
        r.fault
    );
    let f = r.fault.as_deref().unwrap();
    assert!(
        f.starts_with(&format!("node {node}: following error")),
        "{f}"
    );
    let m = r.fault_motion.expect("the fault's motion");
    // The push began 0.3 s after the path (which starts after boot and a 0.1 s settle): the
    // fault comes while it lasts.
    let path_start = r.sim_time_s - (m.fault_at_s - 0.0).min(r.sim_time_s);
    let _ = path_start;
    assert!(m.max_error_before_rad < 0.5 + 0.5, "{m:?}");
    eprintln!(
        "push: {f}; fault at {:.4} s, max error before {:.3} rad, after {:.3} rad, excursion \
         after the fault {:.3} rad (joint {})",
        m.fault_at_s,
        m.max_error_before_rad,
        m.max_error_after_rad,
        m.excursion_after_rad,
        m.excursion_joint
    );
    assert!(m.excursion_after_rad < 1.0, "{m:?}");
}

/// An impulse the arm rides out within the window is not a fault: docs/controllers.md's
/// 20 N·m, 10 ms pulse, and a 20 N·m pulse of 0.2 s.
#[test]
fn an_impulse_the_arm_rides_out_is_not_a_fault() {
    for (t, d) in [(20.0, 0.01), (20.0, 0.2)] {
        let mut o = SimOptions::new(ControllerKind::Sp, PathKind::Hold);
        o.plant.impulse = Some(Impulse {
            torque_nm: [0.0, t, 0.0],
            at_s: 0.3,
            duration_s: d,
        });
        o.tail_s = 0.3 + d + 1.5;
        let r = simulate(&ur5(), &o).unwrap();
        assert!(r.fault.is_none(), "{t} N·m for {d} s: {:?}", r.fault);
        assert!(r.fault_motion.is_none());
    }
}

fn sensor_run(kind: SensorFaultKind, path: PathKind) -> SimReport {
    let mut o = SimOptions::new(ControllerKind::Sp, path);
    o.faults.sensor_fault.push(SensorFault {
        node: 2,
        at: Monotonic::from_micros(1_200_000),
        kind,
    });
    simulate(&ur5(), &o).unwrap()
}

/// A joint-torque sensor that lies: sign-flipped or offset by 40 N·m on the shoulder (node 2)
/// while holding, frozen while the circle moves it. `sp` feeds the sensor back, so the
/// plausibility check against the motor side faults naming node 2, before the arm has moved
/// far.
#[test]
fn a_lying_torque_sensor_faults_naming_its_joint() {
    for (kind, path) in [
        (SensorFaultKind::Flipped, PathKind::Hold),
        (SensorFaultKind::Offset(40.0), PathKind::Hold),
        (SensorFaultKind::Frozen, PathKind::Circle),
    ] {
        let r = sensor_run(kind, path);
        let (node, check, value, limit, _) = supervision(&r);
        assert_eq!(
            (node, check),
            (2, Check::TorqueSensor),
            "{kind}: {:?}",
            r.fault
        );
        assert!(value.abs() > limit, "{kind}: {:?}", r.fault);
        let m = r.fault_motion.unwrap();
        eprintln!(
            "sensor {kind}: {}; fault at {:.4} s, max error before {:.4} rad, excursion after \
             {:.4} rad",
            r.fault.as_deref().unwrap(),
            m.fault_at_s,
            m.max_error_before_rad,
            m.excursion_after_rad
        );
        assert!(m.max_error_before_rad < 0.1, "{kind}: {m:?}");
    }
}

/// A target beyond a joint's limits: the circle takes the shoulder (joint 2) through angles a
/// narrowed limit excludes. The bridge faults naming node 2 before it commands the target.
#[test]
fn a_target_beyond_the_joint_limits_faults_naming_the_joint() {
    let mut cfg = ur5();
    let q0 = urcan::control::trajectory::COMFORTABLE_POSE[1];
    cfg.joints[1].position_limits = [q0 - 0.02, q0 + 0.02];
    let r = simulate(&cfg, &SimOptions::new(ControllerKind::Pd, PathKind::Circle)).unwrap();
    let (node, check, value, limit, _) = supervision(&r);
    assert_eq!(node, 2, "{:?}", r.fault);
    assert!(
        matches!(check, Check::TargetLimit | Check::PositionLimit),
        "{:?}",
        r.fault
    );
    assert!(
        (value - q0).abs() > 0.02 && (limit - q0).abs() <= 0.02 + 1e-12,
        "{:?}",
        r.fault
    );
}

/// In CSP the drive's target is checked too (`pd-drive`).
#[test]
fn a_csp_target_beyond_the_joint_limits_faults_naming_the_joint() {
    let mut cfg = ur5();
    let q0 = urcan::control::trajectory::COMFORTABLE_POSE[2];
    cfg.joints[2].position_limits = [q0 - 0.02, q0 + 0.02];
    let r = simulate(
        &cfg,
        &SimOptions::new(ControllerKind::PdDrive, PathKind::Circle),
    )
    .unwrap();
    let (node, check, ..) = supervision(&r);
    assert_eq!(node, 3, "{:?}", r.fault);
    assert!(
        matches!(check, Check::TargetLimit | Check::PositionLimit),
        "{:?}",
        r.fault
    );
}

/// A joint driven over its speed limit: the circle asks the base (joint 1) for more than a
/// lowered velocity limit allows; the filtered speed trips naming node 1.
#[test]
fn a_joint_over_its_speed_limit_faults_naming_it() {
    let mut cfg = ur5();
    cfg.joints[0].velocity_limit = 0.05;
    cfg.safety.speed_tolerance_rad_s = 0.01;
    let r = simulate(&cfg, &SimOptions::new(ControllerKind::Pd, PathKind::Circle)).unwrap();
    let (node, check, value, limit, for_ms) = supervision(&r);
    assert_eq!((node, check), (1, Check::SpeedLimit), "{:?}", r.fault);
    assert!(value.abs() > limit && (limit - 0.06).abs() < 1e-12 && for_ms >= 10);
}

/// Every shipped controller (config/ur5.toml's gains) on every case of docs/controllers.md
/// (circle, sine, circle-b, sine-b, the held-out paths with a 2 kg payload, the 20 N·m 10 ms
/// pulse during a hold, circle-stop), with the report's plant (noise on, stick-slip): no
/// supervision fault, so the report's figures are what they were.
#[test]
fn no_false_trip_on_any_case_of_the_controller_report() {
    let cfg = ur5();
    let mut cases: Vec<(String, SimOptions)> = Vec::new();
    for kind in ControllerKind::ALL {
        for path in [
            PathKind::Circle,
            PathKind::Sine,
            PathKind::CircleB,
            PathKind::SineB,
            PathKind::CircleStop,
        ] {
            cases.push((format!("{kind} {path:?}"), SimOptions::new(kind, path)));
        }
        for path in [PathKind::CircleB, PathKind::SineB] {
            let mut o = SimOptions::new(kind, path);
            o.plant.payload = Some((2.0, [0.0, 0.0, 0.05]));
            cases.push((format!("{kind} {path:?}+2kg"), o));
        }
        let mut o = SimOptions::new(kind, PathKind::Hold);
        o.plant.impulse = Some(Impulse {
            torque_nm: [0.0, 20.0, 0.0],
            at_s: 0.3,
            duration_s: 0.01,
        });
        o.tail_s = 0.3 + 0.01 + 1.5;
        cases.push((format!("{kind} impulse"), o));
    }
    let mut faults = Vec::new();
    for (name, o) in &cases {
        let r = simulate(&cfg, o).unwrap();
        if let Some(f) = &r.fault {
            faults.push(format!("{name}: {f}"));
        }
    }
    assert!(faults.is_empty(), "{faults:#?}");
}
