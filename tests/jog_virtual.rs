//! Jogging on the virtual clock, through the same request parser as the control socket and the
//! same master, motion layer and emulator as `urcan run` (`bridge::script`): what the jog
//! engine promises, measured on the *true* plant (the emulator's link angles), deterministic.

use urcan::bridge::script::{
    orientation_change, parse_script, run_script, ScriptOptions, ScriptReport,
};
use urcan::config::Config;

fn run(script: &str) -> ScriptReport {
    let cfg = Config::preset("ur5").unwrap();
    let steps = parse_script(script).expect("script parses");
    let r = run_script(&cfg, &steps, &ScriptOptions::default()).expect("runs");
    assert!(r.fault.is_none(), "{:?}\n{:#?}", r.fault, r.events);
    r
}

fn snap<'a>(r: &'a ScriptReport, label: &str) -> &'a urcan::bridge::script::Snapshot {
    r.snapshots
        .iter()
        .find(|s| s.label.as_deref() == Some(label))
        .unwrap_or_else(|| panic!("no snapshot {label}"))
}

fn travel(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [b[0] - a[0], b[1] - a[1], b[2] - a[2]]
}

#[test]
fn base_x_tool_z_and_tool_rotation_move_as_commanded() {
    let r = run(r#"
{"at": 0.1, "cmd": "status", "label": "s0"}
{"at": 0.2, "cmd": "jog", "linear": [0.05, 0, 0], "frame": "base", "for": 1.0}
{"at": 1.8, "cmd": "status", "label": "s1"}
{"at": 1.9, "cmd": "jog", "linear": [0, 0, 0.05], "frame": "tool", "for": 1.0}
{"at": 3.5, "cmd": "status", "label": "s2"}
{"at": 3.6, "cmd": "jog", "angular": [0, 0, 0.5], "frame": "tool", "for": 1.0}
{"at": 5.2, "cmd": "status", "label": "s3"}
"#);
    for o in &r.outcomes {
        assert!(o.ok, "{o:?}");
    }
    let (s0, s1, s2, s3) = (
        snap(&r, "s0"),
        snap(&r, "s1"),
        snap(&r, "s2"),
        snap(&r, "s3"),
    );
    // Base X: 50 mm ± 2 mm along +X, < 1 mm off axis, < 1 mrad orientation change.
    let d = travel(&s0.tcp_true.position, &s1.tcp_true.position);
    assert!((d[0] - 0.05).abs() < 2e-3, "base X travel {d:?}");
    assert!(d[1].hypot(d[2]) < 1e-3, "off-axis {d:?}");
    let rot = orientation_change(&s0.tcp_true.rotvec, &s1.tcp_true.rotvec);
    assert!(rot < 1e-3, "orientation change {rot} rad");
    // Tool Z: 50 mm along the tool's z axis as it was (the orientation did not change).
    let r1 = urcan::model::pose::rotvec_to_matrix(&nalgebra::Vector3::from(s1.tcp_true.rotvec));
    let d = nalgebra::Vector3::from(travel(&s1.tcp_true.position, &s2.tcp_true.position));
    let along = r1.column(2).dot(&d);
    assert!((along - 0.05).abs() < 2e-3, "tool Z travel {along}");
    assert!((d - r1.column(2) * along).norm() < 1e-3, "off-axis {d:?}");
    assert!(orientation_change(&s1.tcp_true.rotvec, &s2.tcp_true.rotvec) < 1e-3);
    // Rotation about tool Z: the TCP stays within 1 mm, the angle is ~0.5 rad.
    let d = travel(&s2.tcp_true.position, &s3.tcp_true.position);
    assert!(
        (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() < 1e-3,
        "TCP moved {d:?} during a pure rotation"
    );
    let a = orientation_change(&s2.tcp_true.rotvec, &s3.tcp_true.rotvec);
    assert!((a - 0.5).abs() < 0.03, "rotated {a} rad");
    // Speed limit (0.25 m/s): the commanded TCP never exceeds it; the true one (elastic joints)
    // stays within it too at these speeds.
    assert!(
        r.peak_tcp_speed_ref <= 0.25 + 1e-9,
        "{}",
        r.peak_tcp_speed_ref
    );
    assert!(r.peak_tcp_speed_true <= 0.25, "{}", r.peak_tcp_speed_true);
}

#[test]
fn ten_back_and_forth_jogs_leave_no_drift() {
    let mut s = String::from("{\"at\": 0.1, \"cmd\": \"status\", \"label\": \"start\"}\n");
    let mut t = 0.2;
    for _ in 0..10 {
        for v in [0.05, -0.05] {
            s += &format!(
                "{{\"at\": {t:.3}, \"cmd\": \"jog\", \"linear\": [{v}, 0, 0], \"for\": 1.0}}\n"
            );
            t += 1.4;
        }
    }
    s += &format!(
        "{{\"at\": {:.3}, \"cmd\": \"status\", \"label\": \"end\"}}\n",
        t + 1.0
    );
    let r = run(&s);
    assert!(r.outcomes.iter().all(|o| o.ok), "{:?}", r.outcomes);
    let (a, b) = (snap(&r, "start"), snap(&r, "end"));
    let d = travel(&a.tcp_true.position, &b.tcp_true.position);
    let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    assert!(dist < 1e-4, "drift after ten back-and-forth jogs: {d:?} m");
    let rot = orientation_change(&a.tcp_true.rotvec, &b.tcp_true.rotvec);
    assert!(rot < 1e-4, "orientation drift {rot} rad");
}

#[test]
fn a_joint_jog_leaves_the_other_joints_put() {
    let r = run(r#"
{"at": 0.1, "cmd": "status", "label": "a"}
{"at": 0.2, "cmd": "jog_joint", "joint": 1, "speed": 0.2, "for": 1.0}
{"at": 2.0, "cmd": "status", "label": "b"}
"#);
    let (a, b) = (snap(&r, "a"), snap(&r, "b"));
    assert!(
        (b.q_true[0] - a.q_true[0] - 0.2).abs() < 0.02,
        "joint 1 moved {}",
        b.q_true[0] - a.q_true[0]
    );
    for j in 1..6 {
        assert!(
            (b.q_true[j] - a.q_true[j]).abs() < 1e-4,
            "joint {} moved {} rad",
            j + 1,
            b.q_true[j] - a.q_true[j]
        );
    }
}

#[test]
fn over_limit_requests_are_refused_and_nothing_moves() {
    let r = run(r#"
{"at": 0.1, "cmd": "status", "label": "a"}
{"at": 0.2, "cmd": "jog", "linear": [10, 0, 0], "for": 1.0}
{"at": 0.3, "cmd": "jog", "angular": [0, 0, 100], "for": 1.0}
{"at": 1.5, "cmd": "status", "label": "b"}
"#);
    let refused: Vec<_> = r.outcomes.iter().filter(|o| !o.ok).collect();
    assert_eq!(refused.len(), 2, "{:?}", r.outcomes);
    let e = refused[0].error.as_deref().unwrap();
    assert!(e.contains("linear") && e.contains("0.25"), "{e}");
    let d = travel(
        &snap(&r, "a").tcp_true.position,
        &snap(&r, "b").tcp_true.position,
    );
    assert!(d.iter().all(|x| x.abs() < 1e-4), "moved {d:?}");
    assert!(r.peak_tcp_speed_ref < 1e-6);
}

#[test]
fn deadman_stops_a_jog_that_is_not_renewed() {
    // One request, never renewed: the engine decelerates after its 100 ms timeout.
    let r = run(r#"
{"at": 0.2, "cmd": "jog", "linear": [0.05, 0, 0]}
"#);
    // The commanded speed is zero within timeout + v/a (0.1 s + 0.05 s) and some cycles.
    let after: Vec<_> = r
        .series
        .iter()
        .filter(|s| s.t > 0.2 + 0.1 + 0.05 + 0.02)
        .collect();
    assert!(!after.is_empty());
    assert!(
        after.iter().all(|s| s.tcp_speed_ref < 1e-6),
        "still commanded at {:?}",
        after
            .iter()
            .find(|s| s.tcp_speed_ref >= 1e-6)
            .map(|s| (s.t, s.tcp_speed_ref))
    );
    // It did move first (the request was taken), less than the full 0.05 m/s × 0.15 s.
    let moved = travel(&r.start.position, &r.end.position)[0];
    assert!(moved > 1e-4 && moved < 0.05 * 0.15, "moved {moved} m");
}
