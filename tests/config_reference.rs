//! docs/configuration.md is the reference of every configuration key: this test fails when a key
//! of the configuration types has no row there, or a row names a key that does not exist.
//!
//! The keys come from the types themselves: a configuration with every optional key set is
//! serialised, and every leaf's dotted path (`joints[].sdo[].value`) must be a row's first
//! cell. The optional keys are set through exhaustive destructuring (no `..`), so a field added
//! to any configuration struct does not compile here until it is given a value — and then it
//! needs its row.

use std::collections::BTreeSet;
use std::path::PathBuf;

use urcan::config::control::{
    ControlConfig, EstimatorConfig, PdGains, SpGains, TauDotSource, TorqueLoopOptions,
};
use urcan::config::drive::{DriveConfig, JointTorqueSource, SdoSetting, SdoValue};
use urcan::config::jog::JogLimits;
use urcan::config::rt::RtConfig;
use urcan::config::safety::SafetyConfig;
use urcan::config::{BusConfig, Config, Joint, Kinematics, Link, Payload};

const PAGE: &str = include_str!("../docs/configuration.md");

/// The shipped UR5 with every optional key given a value.
fn every_key_set() -> Config {
    let mut cfg = Config::preset("ur5").expect("the ur5 preset loads");
    let Config {
        name: _,
        kinematics,
        links,
        payload,
        joints,
        gravity: _,
        bus,
        control,
        jog,
        safety,
        drive,
        rt,
    } = &mut cfg;
    let Kinematics {
        d: _,
        a: _,
        alpha: _,
        tool,
    } = kinematics;
    *tool = Some([0.0, 0.0, 0.1, 0.0, 0.0, 0.0]);
    for Link {
        mass: _,
        com: _,
        inertia: _,
    } in links.iter()
    {}
    let Payload { mass: _, com: _ } = payload;
    for Joint {
        node_id,
        gear_ratio: _,
        stiffness: _,
        spring_damping: _,
        rotor_inertia: _,
        pole_pairs: _,
        flux_linkage: _,
        rated_current: _,
        rated_torque: _,
        max_current: _,
        torque_limit: _,
        viscous_friction: _,
        coulomb_friction: _,
        static_friction,
        stribeck_velocity,
        position_limits: _,
        velocity_limit: _,
        acceleration_limit: _,
        encoder_counts: _,
        eds,
        serial,
        sdo,
        name,
    } in joints.iter_mut()
    {
        *static_friction = Some(1.3);
        *stribeck_velocity = Some(0.01);
        *eds = Some(PathBuf::from("drive.eds"));
        *serial = Some(1);
        *sdo = vec![setting()];
        *name = Some(format!("joint_{}", *node_id));
    }
    let BusConfig {
        bitrate: _,
        sync_period_us: _,
        drive_heartbeat_ms: _,
        master_heartbeat_ms: _,
        heartbeat_timeout_factor: _,
        master_node_id: _,
        missed_tpdo_limit: _,
        sdo_timeout_ms: _,
        tpdo2_inhibit_100us: _,
        tpdo2_event_timer_ms: _,
        boot_timeout_ms: _,
        enable_timeout_ms: _,
        stop_hold_ms: _,
        quick_stop_ms: _,
        fault_quick_stop_ms: _,
        release_timeout_ms: _,
    } = bus;
    let ControlConfig {
        controller: _,
        bumpless_time_constant_s: _,
        estimator,
        pd,
        pd_motor,
        sp,
        sp_central,
        pd_drive,
        sp_drive,
        friction_feed_forward: _,
        integral_limit_fraction: _,
        feed_forward: _,
        torque_loop,
    } = control;
    let TorqueLoopOptions {
        rate_hz,
        tau_dot,
        tau_dot_hz: _,
    } = torque_loop;
    *rate_hz = 8000;
    *tau_dot = TauDotSource::Observer;
    let EstimatorConfig {
        velocity_cutoff_hz: _,
        torque_rate_cutoff_hz: _,
    } = estimator;
    for PdGains {
        kp: _,
        kd: _,
        ki: _,
    } in [pd, pd_motor, pd_drive]
    {}
    for SpGains {
        kp: _,
        kd: _,
        k_tau: _,
        d_tau: _,
        ki: _,
        feed_forward: _,
    } in [sp, sp_central, sp_drive]
    {}
    let JogLimits {
        tcp_speed: _,
        angular_speed: _,
        linear_acceleration: _,
        angular_acceleration: _,
        joint_velocity_fraction: _,
        joint_acceleration_fraction: _,
        input_timeout: _,
        joint_limit_margin: _,
        workspace,
        lag_bound: _,
        wrist_approach: _,
        wrist_stop: _,
        elbow_approach: _,
        elbow_stop: _,
        shoulder_approach: _,
        shoulder_stop: _,
        condition_approach: _,
        condition_stop: _,
    } = jog;
    *workspace = Some([[-1.0, 1.0], [-1.0, 1.0], [0.0, 1.0]]);
    let SafetyConfig {
        following_error_window_rad: _,
        following_error_time_ms: _,
        drive_position_margin_rad: _,
        speed_tolerance_rad_s: _,
        speed_filter_hz: _,
        speed_time_ms: _,
        torque_sensor_bound_fraction: _,
        torque_sensor_time_ms: _,
        torque_sensor_observer_hz: _,
        standstill_window_rad: _,
        standstill_time_ms: _,
        stop_torque_limit_fraction: _,
    } = safety;
    let RtConfig {
        enabled,
        priority: _,
        lock_memory: _,
        prefault_stack_kib: _,
        cpus,
    } = rt;
    *enabled = true;
    *cpus = vec![1];
    *drive = DriveConfig {
        eds: Some(PathBuf::from("drive.eds")),
        vendor_id: Some(1),
        product_code: Some(2),
        revision: Some(3),
        joint_torque: Some(JointTorqueSource::Object {
            index: 0x2000,
            sub: 0,
            scale: 0.01,
        }),
        sdo: vec![setting()],
    };
    cfg
}

fn setting() -> SdoSetting {
    let SdoSetting {
        index: _,
        sub: _,
        value: _,
    } = SdoSetting {
        index: 0x2100,
        sub: 1,
        value: SdoValue::Integer(1),
    };
    SdoSetting {
        index: 0x2100,
        sub: 1,
        value: SdoValue::Integer(1),
    }
}

/// Every leaf's dotted path, arrays of tables as `name[]`.
fn leaf_paths(prefix: &str, value: &toml::Value, out: &mut BTreeSet<String>) {
    match value {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let path = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                leaf_paths(&path, v, out);
            }
        }
        toml::Value::Array(a) if a.first().is_some_and(toml::Value::is_table) => {
            for v in a {
                leaf_paths(&format!("{prefix}[]"), v, out);
            }
        }
        _ => {
            out.insert(prefix.to_string());
        }
    }
}

/// The first cell of every table row of the page that is a key in backquotes.
fn documented_keys() -> BTreeSet<String> {
    PAGE.lines()
        .filter_map(|l| l.strip_prefix("| `"))
        .filter_map(|l| l.split_once('`'))
        .map(|(key, _)| key.to_string())
        .collect()
}

fn type_keys() -> BTreeSet<String> {
    let cfg = every_key_set();
    let value = toml::Value::try_from(&cfg).expect("the configuration serialises");
    let mut keys = BTreeSet::new();
    leaf_paths("", &value, &mut keys);
    keys
}

#[test]
fn every_configuration_key_has_a_row() {
    let documented = documented_keys();
    let missing: Vec<_> = type_keys()
        .into_iter()
        .filter(|k| !documented.contains(k))
        .collect();
    assert!(
        missing.is_empty(),
        "keys of the configuration types without a row in docs/configuration.md: {missing:?}"
    );
}

#[test]
fn every_row_names_a_key_that_exists() {
    let keys = type_keys();
    // A table-valued key (`drive.joint_torque` is "none" or a table) is a row of its own.
    let parents: BTreeSet<String> = keys
        .iter()
        .flat_map(|k| {
            let mut p = Vec::new();
            let mut rest = k.as_str();
            while let Some((head, _)) = rest.rsplit_once('.') {
                p.push(head.to_string());
                rest = head;
            }
            p
        })
        .collect();
    let unknown: Vec<_> = documented_keys()
        .into_iter()
        .filter(|k| !keys.contains(k) && !parents.contains(k))
        .collect();
    assert!(
        unknown.is_empty(),
        "rows of docs/configuration.md that name no configuration key: {unknown:?}"
    );
}

#[test]
fn the_configuration_with_every_key_set_is_valid() {
    // The page's claim that these keys exist is only as good as a file using them: the
    // configuration this test documents must itself pass validation.
    let cfg = every_key_set();
    let text = toml::to_string(&cfg).expect("serialises");
    Config::from_toml_str(&text, "every key").expect("valid");
}
