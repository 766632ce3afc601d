//! The bridge's supervision (`[safety]`, `bridge::supervisor`) closed loop on the virtual clock:
//! a collision that wins faults on following error naming the joint, with the arm's excursion
//! after the fault bounded; a lying torque sensor (frozen, offset, sign-flipped) faults naming
//! the joint; a link pushed past its position limit and a joint over its speed limit fault
//! naming it (commanded targets beyond the limits: `bridge::supervisor`'s unit tests and the
//! emulated drive's 0x607D clamp in tests/emulator_protocol.rs); and every shipped controller runs every case of docs/controllers.md without a fault.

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
/// left joint 4 spinning, 4.3 rad off). The wrist (node 4, a 28 N·m joint) is spun by it: its
/// filtered speed passes the limit (π + 0.2 rad/s) for 10 ms before its error passes 0.5 rad
/// for 20 ms, and the fault names node 4 while the arm is still within the following-error
/// window. The drives' quick stop (ramp monitored: a motor faster than the ramp allows is
/// braked at once) then holds the arm close to where it was when the fault was called.
#[test]
fn a_push_the_arm_cannot_hold_faults_naming_the_joint_with_a_bounded_excursion() {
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
    assert!(
        matches!(check, Check::SpeedLimit | Check::FollowingError),
        "{:?}",
        r.fault
    );
    assert_eq!(node, 4, "{:?}", r.fault);
    assert!(value.abs() > limit && for_ms >= 10, "{:?}", r.fault);
    let f = r.fault.as_deref().unwrap();
    assert!(f.starts_with("node 4: "), "{f}");
    let m = r.fault_motion.expect("the fault's motion");
    eprintln!(
        "push: {f}; fault at {:.4} s, max error before {:.4} rad, after {:.4} rad, excursion \
         after the fault {:.4} rad (joint {})",
        m.fault_at_s,
        m.max_error_before_rad,
        m.max_error_after_rad,
        m.excursion_after_rad,
        m.excursion_joint
    );
    assert!(m.max_error_before_rad < 0.5, "{m:?}");
    // Measured: 0.0395 rad (joint 4); without the drives' ramp monitoring it was 10.4 rad.
    assert!(m.excursion_after_rad < 0.1, "{m:?}");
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

fn sensor_run(kind: SensorFaultKind, at_us: u64, push: Option<Impulse>) -> SimReport {
    let mut o = SimOptions::new(ControllerKind::Sp, PathKind::Hold);
    o.duration_s = Some(3.0);
    o.plant.impulse = push;
    o.faults.sensor_fault.push(SensorFault {
        node: 2,
        at: Monotonic::from_micros(at_us),
        kind,
    });
    simulate(&ur5(), &o).unwrap()
}

/// A joint-torque sensor that lies, on the shoulder (node 2), while holding: sign-flipped,
/// offset by 40 N·m, or frozen at 1.0 s while a 40 N·m push at the flange changes the torque
/// it should read. `sp` feeds the sensor back, so the plausibility check against the motor
/// side faults naming node 2, before the arm has moved far. (A frozen sensor is wrong only by
/// how much the torque has changed since: on the shipped paths that stays under the bound.)
#[test]
fn a_lying_torque_sensor_faults_naming_its_joint() {
    let push = Impulse {
        torque_nm: [0.0, 40.0, 0.0],
        at_s: 1.0,
        duration_s: 0.3,
    };
    for (kind, at_us, push) in [
        (SensorFaultKind::Flipped, 1_200_000, None),
        (SensorFaultKind::Offset(40.0), 1_200_000, None),
        (SensorFaultKind::Frozen, 1_000_000, Some(push)),
    ] {
        let r = sensor_run(kind, at_us, push);
        let (node, check, value, limit, _) = supervision(&r);
        // A flipped sensor turns `sp`'s joint-torque loop in the drive into positive feedback:
        // the joint's torque swings past the sensor's range before the residual passes the
        // bound (measured: the sensor at its range end in 526 of the 1051 cycles after the flip,
        // the link within 0.02 mrad of its reference), and the fault says so.
        let expected: &[Check] = match kind {
            SensorFaultKind::Flipped => &[Check::TorqueSensorSaturated],
            _ => &[Check::TorqueSensor],
        };
        assert!(
            node == 2 && expected.contains(&check),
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
        assert!(m.excursion_after_rad < 0.1, "{kind}: {m:?}");
    }
}

/// A link past its position limit: the held pose sits 1 mrad inside joint 2's narrowed upper
/// limit and a 20 N·m, 0.2 s push lifts it past; the bridge faults naming node 2 (the
/// measured link angle) before the push is over.
#[test]
fn a_link_pushed_past_its_position_limit_faults_naming_the_joint() {
    let mut cfg = ur5();
    let q0 = urcan::control::trajectory::COMFORTABLE_POSE[1];
    cfg.joints[1].position_limits = [q0 - 0.5, q0 + 0.001];
    let mut o = SimOptions::new(ControllerKind::Sp, PathKind::Hold);
    let mut faults = Vec::new();
    for t in [20.0, -20.0] {
        o.plant.impulse = Some(Impulse {
            torque_nm: [0.0, t, 0.0],
            at_s: 0.3,
            duration_s: 0.2,
        });
        o.tail_s = 2.0;
        let r = simulate(&cfg, &o).unwrap();
        faults.push(r.fault_detail.clone());
        if r.fault.is_some() {
            let (node, check, value, limit, _) = supervision(&r);
            assert_eq!((node, check), (2, Check::PositionLimit), "{:?}", r.fault);
            assert!(value > limit && limit == q0 + 0.001, "{:?}", r.fault);
        }
    }
    // One of the two directions lifts the shoulder toward its upper limit.
    assert!(faults.iter().any(Option::is_some), "{faults:?}");
}

/// A joint driven over its speed limit: a 30 N·m push about z at the flange for 0.1 s spins
/// the last wrist joint (node 6) past a lowered limit (0.3 + 0.01 rad/s); the filtered speed
/// trips naming node 6.
#[test]
fn a_joint_over_its_speed_limit_faults_naming_it() {
    let mut cfg = ur5();
    cfg.joints[5].velocity_limit = 0.3;
    cfg.safety.speed_tolerance_rad_s = 0.01;
    let mut o = SimOptions::new(ControllerKind::Sp, PathKind::Hold);
    o.plant.impulse = Some(Impulse {
        torque_nm: [0.0, 0.0, 30.0],
        at_s: 0.3,
        duration_s: 0.1,
    });
    o.tail_s = 2.0;
    let r = simulate(&cfg, &o).unwrap();
    let (node, check, value, limit, for_ms) = supervision(&r);
    assert_eq!((node, check), (6, Check::SpeedLimit), "{:?}", r.fault);
    assert!(value.abs() > limit && (limit - 0.31).abs() < 1e-12 && for_ms >= 10);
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
