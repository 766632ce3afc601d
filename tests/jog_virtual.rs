//! Jogging on the virtual clock, through the same request parser as the control socket and the
//! same master, motion layer and emulator as `urcan run` (`harness::script`): what the jog
//! engine promises, measured on the *true* plant (the emulator's link angles), deterministic.

use urcan::config::Config;
use urcan::harness::script::{
    orientation_change, parse_script, run_script, ScriptOptions, ScriptReport,
};

fn run(script: &str) -> ScriptReport {
    let cfg = Config::preset("ur5").unwrap();
    let steps = parse_script(script).expect("script parses");
    let r = run_script(&cfg, &steps, &ScriptOptions::default()).expect("runs");
    assert!(r.fault.is_none(), "{:?}\n{:#?}", r.fault, r.events);
    r
}

fn snap<'a>(r: &'a ScriptReport, label: &str) -> &'a urcan::harness::script::Snapshot {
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

/// A script run from another start pose (the same arm and bridge as `run`).
fn run_from(start: urcan::model::Joints, script: &str) -> ScriptReport {
    let cfg = Config::preset("ur5").unwrap();
    let steps = parse_script(script).expect("script parses");
    let opts = ScriptOptions {
        start,
        ..ScriptOptions::default()
    };
    let r = run_script(&cfg, &steps, &opts).expect("runs");
    assert!(r.fault.is_none(), "{:?}\n{:#?}", r.fault, r.events);
    for o in &r.outcomes {
        assert!(o.ok, "{o:?}");
    }
    r
}

/// The tool-frame twist that, at `q`, turns joint `j` at `rate` alone (scaled inside the
/// request limits): held constant, it drives that joint towards its singular angle.
fn joint_twist(q: &urcan::model::Joints, j: usize, rate: f64) -> ([f64; 3], [f64; 3]) {
    let cfg = Config::preset("ur5").unwrap();
    let arm = urcan::model::Arm::from_config(&cfg);
    let jac = arm.jacobian(q);
    let r = arm.fk(q).rotation.transpose();
    let v = r * nalgebra::Vector3::new(jac[(0, j)], jac[(1, j)], jac[(2, j)]) * rate;
    let w = r * nalgebra::Vector3::new(jac[(3, j)], jac[(4, j)], jac[(5, j)]) * rate;
    let k = (0.2 / v.norm()).min(0.9 / w.norm()).min(1.0);
    ((v * k).into(), (w * k).into())
}

fn warnings(s: &urcan::harness::script::Snapshot) -> Vec<serde_json::Value> {
    s.jog
        .as_ref()
        .and_then(|j| j["warnings"].as_array().cloned())
        .unwrap_or_default()
}

fn v3(a: [f64; 3]) -> String {
    format!("[{}, {}, {}]", a[0], a[1], a[2])
}

/// Through the whole bridge (socket parser, master, motion layer, drives, elastic plant): a
/// Cartesian jog towards the wrist or elbow singularity slows, stops short of it with the
/// singularity named in the status, never spikes a joint's velocity, and jogging back out moves.
fn singularity_through_the_bridge(j: usize, q_start: f64, rate: f64, which: &str) {
    let mut q0 = urcan::control::trajectory::COMFORTABLE_POSE;
    q0[j] = q_start;
    let (lin, ang) = joint_twist(&q0, j, rate);
    let back = (lin.map(|x| -x), ang.map(|x| -x));
    let r = run_from(
        q0,
        &format!(
            r#"
{{"at": 0.1, "cmd": "jog", "linear": {}, "angular": {}, "frame": "tool", "for": 4.0}}
{{"at": 4.0, "cmd": "status", "label": "in"}}
{{"at": 4.3, "cmd": "jog", "linear": {}, "angular": {}, "frame": "tool", "for": 1.0}}
{{"at": 5.6, "cmd": "status", "label": "out"}}
"#,
            v3(lin),
            v3(ang),
            v3(back.0),
            v3(back.1)
        ),
    );
    let cfg = Config::preset("ur5").unwrap();
    let limits = urcan::config::jog::JogLimits::default();
    let (approach, stop) = match which {
        "wrist" => (limits.wrist_approach, limits.wrist_stop),
        _ => (limits.elbow_approach, limits.elbow_stop),
    };
    let inside = snap(&r, "in");
    let w = warnings(inside);
    assert!(
        w.iter()
            .any(|w| w["kind"] == "singularity_stop" && w["which"] == which),
        "no {which} stop reported while held at it: {w:?}"
    );
    // Stopped short of the singular angle: the measure (|sin q|) on the true arm is at the
    // stop threshold within what the elastic joints add, never past it towards zero.
    let m_in = inside.q_true[j].sin().abs();
    assert!(
        m_in > 0.5 * stop && m_in < stop + 0.2 * (approach - stop),
        "{which}: |sin q{}| = {m_in} (stop {stop}, approach {approach})",
        j + 1
    );
    // No joint-velocity spike: every joint within the share of its limit jogging may use
    // (the elastic arm may overshoot the commanded speed by a few per cent).
    for (k, jt) in cfg.joints.iter().enumerate() {
        let allowed = jt.velocity_limit * limits.joint_velocity_fraction;
        assert!(
            r.peak_joint_speed[k] <= 1.05 * allowed,
            "joint {} peaked at {} rad/s (allowed {allowed})",
            k + 1,
            r.peak_joint_speed[k]
        );
    }
    assert!(r.peak_tcp_speed_ref <= limits.tcp_speed + 1e-9);
    // Back out: the measure grows again.
    let m_out = snap(&r, "out").q_true[j].sin().abs();
    assert!(
        m_out > m_in + 0.5 * (approach - stop),
        "{which}: jogging back out moved |sin q| only from {m_in} to {m_out}"
    );
}

#[test]
fn jogging_into_the_wrist_singularity_through_the_bridge_stops_and_backs_out() {
    singularity_through_the_bridge(4, -0.6, 0.8, "wrist");
}

#[test]
fn jogging_into_the_elbow_singularity_through_the_bridge_stops_and_backs_out() {
    singularity_through_the_bridge(2, 0.6, -0.6, "elbow");
}

#[test]
fn a_joint_jog_into_its_limit_stops_at_the_limit_minus_the_margin() {
    let mut q0 = urcan::control::trajectory::COMFORTABLE_POSE;
    q0[5] = 5.9;
    let r = run_from(
        q0,
        r#"
{"at": 0.1, "cmd": "jog_joint", "joint": 6, "speed": 1.0, "for": 2.0}
{"at": 2.0, "cmd": "status", "label": "held"}
"#,
    );
    let cfg = Config::preset("ur5").unwrap();
    let margin = urcan::config::jog::JogLimits::default().joint_limit_margin;
    let edge = cfg.joints[5].position_limits[1] - margin;
    let s = snap(&r, "held");
    assert!(
        (s.q_true[5] - edge).abs() < 5e-3,
        "joint 6 held at {} rad, limit − margin {edge}",
        s.q_true[5]
    );
    let max_seen = r.series.iter().map(|x| x.q_ref[5]).fold(f64::MIN, f64::max);
    assert!(max_seen <= edge + 1e-9, "commanded {max_seen} past {edge}");
    let w = warnings(s);
    assert!(
        // The warning names the joint by its index 0..6.
        w.iter()
            .any(|w| w["kind"] == "joint_limit" && w["joint"] == 5),
        "{w:?}"
    );
}
