//! Semantic checks of a parsed [`Config`]: finiteness, physical signs, consistency.

use super::{Config, ConfigError};

/// The longest SYNC period accepted, µs.
pub const MAX_SYNC_PERIOD_US: u32 = 100_000;
/// The longest SDO or boot timeout accepted, ms.
pub const MAX_TIMEOUT_MS: u32 = 60_000;
/// The largest length (DH d, a; centres of mass; tool offset), m.
pub const MAX_LENGTH_M: f64 = 10.0;
/// The largest gravity component, m/s².
pub const MAX_GRAVITY: f64 = 100.0;
/// The largest link or payload mass, kg.
pub const MAX_MASS_KG: f64 = 1e4;
/// The largest inertia tensor element, kg·m².
pub const MAX_INERTIA: f64 = 1e4;
/// The largest joint position limit, rad (eight turns).
pub const MAX_JOINT_TRAVEL_RAD: f64 = 16.0 * std::f64::consts::PI;

struct Checker<'a> {
    origin: &'a str,
}

impl Checker<'_> {
    fn err(&self, key: &str, value: impl std::fmt::Display, reason: &str) -> ConfigError {
        ConfigError::Invalid {
            origin: self.origin.to_string(),
            key: key.to_string(),
            value: value.to_string(),
            reason: reason.to_string(),
        }
    }

    fn finite(&self, key: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.err(key, fmt_f(v), "must be a finite number"))
        }
    }

    fn positive(&self, key: &str, v: f64) -> Result<f64, ConfigError> {
        self.finite(key, v)?;
        if v > 0.0 {
            Ok(v)
        } else {
            Err(self.err(key, fmt_f(v), "must be > 0"))
        }
    }

    fn non_negative(&self, key: &str, v: f64) -> Result<f64, ConfigError> {
        self.finite(key, v)?;
        if v >= 0.0 {
            Ok(v)
        } else {
            Err(self.err(key, fmt_f(v), "must be >= 0"))
        }
    }

    /// `|v| <= max`: a finite value still far beyond any arm this models (1e300 N·m/rad is
    /// finite, and turns a simulation into NaN).
    fn at_most(&self, key: &str, v: f64, max: f64, unit: &str) -> Result<f64, ConfigError> {
        self.finite(key, v)?;
        if v.abs() <= max {
            Ok(v)
        } else {
            Err(self.err(
                key,
                fmt_f(v),
                &format!(
                    "magnitude must be <= {} {unit} (no arm this models comes near)",
                    if max >= 1e4 {
                        format!("{max:e}")
                    } else {
                        format!("{max}")
                    }
                ),
            ))
        }
    }

    fn at_most_all(&self, key: &str, vs: &[f64], max: f64, unit: &str) -> Result<(), ConfigError> {
        for (i, v) in vs.iter().enumerate() {
            self.at_most(&format!("{key}[{i}]"), *v, max, unit)?;
        }
        Ok(())
    }

    fn finite_all(&self, key: &str, vs: &[f64]) -> Result<(), ConfigError> {
        for (i, v) in vs.iter().enumerate() {
            self.finite(&format!("{key}[{i}]"), *v)?;
        }
        Ok(())
    }
}

/// Formats floats so NaN and infinities read as TOML would write them.
fn fmt_f(v: f64) -> String {
    if v.is_nan() {
        "NaN".into()
    } else {
        format!("{v:?}")
    }
}

/// Checks a parsed configuration; the first problem found is returned.
pub fn validate(cfg: &Config, origin: &str) -> Result<(), ConfigError> {
    let c = Checker { origin };
    let k = &cfg.kinematics;
    c.at_most_all("kinematics.d", &k.d, MAX_LENGTH_M, "m")?;
    c.at_most_all("kinematics.a", &k.a, MAX_LENGTH_M, "m")?;
    c.finite_all("kinematics.alpha", &k.alpha)?;
    for (i, al) in k.alpha.iter().enumerate() {
        if al.abs() > std::f64::consts::PI + 1e-12 {
            return Err(c.err(
                &format!("kinematics.alpha[{i}]"),
                fmt_f(*al),
                "must lie in [-pi, pi] rad",
            ));
        }
    }
    if let Some(t) = &k.tool {
        c.at_most_all("kinematics.tool", &t[..3], MAX_LENGTH_M, "m")?;
        for (i, r) in t[3..].iter().enumerate() {
            c.at_most(
                &format!("kinematics.tool[{}]", i + 3),
                *r,
                4.0 * std::f64::consts::PI,
                "rad",
            )?;
        }
    }
    c.at_most_all("gravity", &cfg.gravity, MAX_GRAVITY, "m/s^2")?;

    if cfg.links.len() != 6 {
        return Err(c.err(
            "links",
            cfg.links.len(),
            "exactly 6 [[links]] tables are required",
        ));
    }
    for (i, l) in cfg.links.iter().enumerate() {
        let p = format!("links[{i}]");
        c.positive(&format!("{p}.mass"), l.mass)?;
        c.at_most(&format!("{p}.mass"), l.mass, MAX_MASS_KG, "kg")?;
        c.at_most_all(&format!("{p}.com"), &l.com, MAX_LENGTH_M, "m")?;
        c.at_most_all(&format!("{p}.inertia"), &l.inertia, MAX_INERTIA, "kg*m^2")?;
        let [ixx, iyy, izz, ixy, ixz, iyz] = l.inertia;
        for (n, v) in [("Ixx", ixx), ("Iyy", iyy), ("Izz", izz)] {
            if v <= 0.0 {
                return Err(c.err(
                    &format!("{p}.inertia"),
                    format!("{:?}", l.inertia),
                    &format!("principal moment {n} must be > 0"),
                ));
            }
        }
        // A physical inertia tensor is positive definite and its diagonal satisfies the triangle
        // inequality (each moment ≤ sum of the other two).
        let m = nalgebra::Matrix3::new(ixx, ixy, ixz, ixy, iyy, iyz, ixz, iyz, izz);
        let eig = m.symmetric_eigenvalues();
        let tol = 1e-12 * (ixx + iyy + izz);
        let triangle = ixx <= iyy + izz + tol && iyy <= ixx + izz + tol && izz <= ixx + iyy + tol;
        if eig.iter().any(|e| *e <= 0.0) || !triangle {
            return Err(c.err(
                &format!("{p}.inertia"),
                format!("{:?}", l.inertia),
                "not a physical inertia tensor (must be positive definite and satisfy the triangle inequality)",
            ));
        }
    }
    c.non_negative("payload.mass", cfg.payload.mass)?;
    c.at_most("payload.mass", cfg.payload.mass, MAX_MASS_KG, "kg")?;
    c.at_most_all("payload.com", &cfg.payload.com, MAX_LENGTH_M, "m")?;

    if cfg.joints.len() != 6 {
        return Err(c.err(
            "joints",
            cfg.joints.len(),
            "exactly 6 [[joints]] tables are required",
        ));
    }
    let names = cfg.joint_names();
    if let Some(i) = (1..6).find(|&i| names[..i].contains(&names[i])) {
        return Err(c.err(
            &format!("joints[{i}].name"),
            &names[i],
            "joint name used by another joint",
        ));
    }
    let mut seen = [false; 128];
    for (i, j) in cfg.joints.iter().enumerate() {
        let p = format!("joints[{i}]");
        if !(1..=127).contains(&j.node_id) {
            return Err(c.err(
                &format!("{p}.node_id"),
                j.node_id,
                "CANopen node ids are 1..=127",
            ));
        }
        if seen[j.node_id as usize] {
            return Err(c.err(
                &format!("{p}.node_id"),
                j.node_id,
                "node id used by another joint",
            ));
        }
        seen[j.node_id as usize] = true;
        if let Some(name) = &j.name {
            // ROS 2 names: a letter, then letters, digits and underscores.
            let ok = name.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
                && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
            if !ok {
                return Err(c.err(
                    &format!("{p}.name"),
                    name,
                    "a joint name is a letter, then letters, digits or underscores",
                ));
            }
        }
        let n = c.positive(&format!("{p}.gear_ratio"), j.gear_ratio)?;
        if n < 1.0 {
            return Err(c.err(&format!("{p}.gear_ratio"), fmt_f(n), "must be >= 1"));
        }
        c.at_most(
            &format!("{p}.gear_ratio"),
            n,
            1e4,
            "motor turns per joint turn",
        )?;
        c.positive(&format!("{p}.stiffness"), j.stiffness)?;
        c.at_most(&format!("{p}.stiffness"), j.stiffness, 1e9, "N*m/rad")?;
        c.non_negative(&format!("{p}.spring_damping"), j.spring_damping)?;
        c.at_most(
            &format!("{p}.spring_damping"),
            j.spring_damping,
            1e6,
            "N*m*s/rad",
        )?;
        c.positive(&format!("{p}.rotor_inertia"), j.rotor_inertia)?;
        c.at_most(
            &format!("{p}.rotor_inertia"),
            j.rotor_inertia,
            1.0,
            "kg*m^2",
        )?;
        if j.pole_pairs == 0 {
            return Err(c.err(&format!("{p}.pole_pairs"), 0, "must be >= 1"));
        }
        let psi = c.positive(&format!("{p}.flux_linkage"), j.flux_linkage)?;
        c.at_most(&format!("{p}.flux_linkage"), psi, 10.0, "Wb")?;
        let irated = c.positive(&format!("{p}.rated_current"), j.rated_current)?;
        c.at_most(&format!("{p}.rated_current"), irated, 1e4, "A")?;
        let trated = c.positive(&format!("{p}.rated_torque"), j.rated_torque)?;
        let expect = 1.5 * j.pole_pairs as f64 * psi * irated;
        if ((trated - expect) / expect).abs() > 0.01 {
            return Err(c.err(
                &format!("{p}.rated_torque"),
                fmt_f(trated),
                &format!(
                    "inconsistent with 1.5*np*psi_f*rated_current = 1.5*{}*{}*{} = {:.6} N*m (more than 1 % apart)",
                    j.pole_pairs, psi, irated, expect
                ),
            ));
        }
        let imax = c.positive(&format!("{p}.max_current"), j.max_current)?;
        if imax < irated {
            return Err(c.err(
                &format!("{p}.max_current"),
                fmt_f(imax),
                &format!("must be >= rated_current ({irated})"),
            ));
        }
        // Current actual 0x6078 and target torque 0x6071 are INTEGER16 in per mille of rated.
        if imax > irated * 32.767 {
            return Err(c.err(
                &format!("{p}.max_current"),
                fmt_f(imax),
                &format!(
                    "more than 32.767 x rated_current ({irated}): currents and torques travel \
                     in per mille of rated as INTEGER16 (0x6078, 0x6071)"
                ),
            ));
        }
        let tl = c.positive(&format!("{p}.torque_limit"), j.torque_limit)?;
        // The joint-torque sensor 0x2000 is INTEGER16 in 0.01 N*m: a limit beyond its range
        // could never be measured, so the torque loop and the limit checks would see it clipped.
        let sensor_max = f64::from(i16::MAX) * crate::units::TORQUE_SENSOR_LSB;
        if tl > sensor_max + 1e-9 {
            return Err(c.err(
                &format!("{p}.torque_limit"),
                fmt_f(tl),
                &format!(
                    "beyond the joint-torque sensor's range (0x2000, INTEGER16 in {} N*m: at \
                     most {sensor_max:.2} N*m)",
                    crate::units::TORQUE_SENSOR_LSB
                ),
            ));
        }
        let tmax = n * 1.5 * j.pole_pairs as f64 * psi * imax;
        if tl > tmax * (1.0 + 1e-9) {
            return Err(c.err(
                &format!("{p}.torque_limit"),
                fmt_f(tl),
                &format!(
                    "exceeds what the drive can produce, gear_ratio*kt*max_current = {tmax:.3} N*m"
                ),
            ));
        }
        c.non_negative(&format!("{p}.viscous_friction"), j.viscous_friction)?;
        c.at_most(
            &format!("{p}.viscous_friction"),
            j.viscous_friction,
            1e5,
            "N*m*s/rad",
        )?;
        c.non_negative(&format!("{p}.coulomb_friction"), j.coulomb_friction)?;
        c.at_most(
            &format!("{p}.coulomb_friction"),
            j.coulomb_friction,
            tl,
            "N*m (torque_limit)",
        )?;
        if let Some(fs) = j.static_friction {
            c.non_negative(&format!("{p}.static_friction"), fs)?;
            c.at_most(
                &format!("{p}.static_friction"),
                fs,
                tl,
                "N*m (torque_limit)",
            )?;
        }
        if let Some(vs) = j.stribeck_velocity {
            c.positive(&format!("{p}.stribeck_velocity"), vs)?;
            c.at_most(&format!("{p}.stribeck_velocity"), vs, 100.0, "rad/s")?;
        }
        let [lo, hi] = j.position_limits;
        c.at_most(
            &format!("{p}.position_limits[0]"),
            lo,
            MAX_JOINT_TRAVEL_RAD,
            "rad",
        )?;
        c.at_most(
            &format!("{p}.position_limits[1]"),
            hi,
            MAX_JOINT_TRAVEL_RAD,
            "rad",
        )?;
        if lo >= hi {
            return Err(c.err(
                &format!("{p}.position_limits"),
                format!("[{lo:?}, {hi:?}]"),
                "min must be < max",
            ));
        }
        c.positive(&format!("{p}.velocity_limit"), j.velocity_limit)?;
        c.at_most(
            &format!("{p}.velocity_limit"),
            j.velocity_limit,
            100.0,
            "rad/s",
        )?;
        c.positive(&format!("{p}.acceleration_limit"), j.acceleration_limit)?;
        c.at_most(
            &format!("{p}.acceleration_limit"),
            j.acceleration_limit,
            1e4,
            "rad/s^2",
        )?;
        if j.encoder_counts < 4 {
            return Err(c.err(
                &format!("{p}.encoder_counts"),
                j.encoder_counts,
                "must be >= 4 counts per revolution",
            ));
        }
        // Position actual 0x6064 and target 0x607A are INTEGER32 motor counts: the whole
        // travel (with a turn of margin for the spring) must fit, or positions wrap.
        let travel = lo.abs().max(hi.abs()) + 2.0 * std::f64::consts::PI;
        let counts = travel * n * j.encoder_counts as f64 / (2.0 * std::f64::consts::PI);
        if counts > i32::MAX as f64 {
            return Err(c.err(
                &format!("{p}.encoder_counts"),
                j.encoder_counts,
                &format!(
                    "with gear_ratio {n} and position_limits [{lo}, {hi}] rad the motor \
                     position reaches {counts:.3e} counts, beyond the INTEGER32 of 0x6064/0x607A \
                     ({})",
                    i32::MAX
                ),
            ));
        }
    }
    let b = &cfg.bus;
    if b.bitrate == 0 || b.bitrate > 1_000_000 {
        return Err(c.err(
            "bus.bitrate",
            b.bitrate,
            "classic CAN bit rates are 1..=1000000 bit/s",
        ));
    }
    if b.sync_period_us < 100 {
        return Err(c.err("bus.sync_period_us", b.sync_period_us, "must be >= 100 us"));
    }
    if b.sync_period_us > MAX_SYNC_PERIOD_US {
        return Err(c.err(
            "bus.sync_period_us",
            b.sync_period_us,
            &format!("must be <= {MAX_SYNC_PERIOD_US} us (10 Hz, the slowest cycle the arm's control loop is meant for)"),
        ));
    }
    if b.sync_period_us % 50 != 0 {
        return Err(c.err(
            "bus.sync_period_us",
            b.sync_period_us,
            "must be a multiple of 50 us (the plant's sub-step)",
        ));
    }
    if b.drive_heartbeat_ms == 0 || b.master_heartbeat_ms == 0 {
        return Err(c.err(
            "bus.drive_heartbeat_ms/master_heartbeat_ms",
            format!("{}/{}", b.drive_heartbeat_ms, b.master_heartbeat_ms),
            "heartbeats must be enabled (> 0 ms): they are how a lost drive or master is detected",
        ));
    }
    let f = c.finite("bus.heartbeat_timeout_factor", b.heartbeat_timeout_factor)?;
    if !(1.5..=100.0).contains(&f) {
        return Err(c.err(
            "bus.heartbeat_timeout_factor",
            fmt_f(f),
            "must lie in [1.5, 100]",
        ));
    }
    if !(1..=127).contains(&b.master_node_id)
        || cfg.joints.iter().any(|j| j.node_id == b.master_node_id)
    {
        return Err(c.err(
            "bus.master_node_id",
            b.master_node_id,
            "must be 1..=127 and differ from every drive's node id",
        ));
    }
    if b.missed_tpdo_limit == 0 {
        return Err(c.err("bus.missed_tpdo_limit", 0, "must be >= 1"));
    }
    if b.sdo_timeout_ms == 0 || b.boot_timeout_ms == 0 {
        return Err(c.err(
            "bus.sdo_timeout_ms/boot_timeout_ms",
            format!("{}/{}", b.sdo_timeout_ms, b.boot_timeout_ms),
            "timeouts must be > 0",
        ));
    }
    for (key, v, lo, hi) in [
        ("bus.enable_timeout_ms", b.enable_timeout_ms, 1, 60_000),
        ("bus.stop_hold_ms", b.stop_hold_ms, 0, 10_000),
        ("bus.quick_stop_ms", b.quick_stop_ms, 0, 10_000),
        ("bus.fault_quick_stop_ms", b.fault_quick_stop_ms, 0, 10_000),
        ("bus.release_timeout_ms", b.release_timeout_ms, 1, 60_000),
        (
            "bus.tpdo2_event_timer_ms",
            u32::from(b.tpdo2_event_timer_ms),
            0,
            10_000,
        ),
    ] {
        if !(lo..=hi).contains(&v) {
            return Err(c.err(key, v, &format!("must be {lo}..={hi} ms")));
        }
    }
    for (key, v) in [
        ("bus.sdo_timeout_ms", b.sdo_timeout_ms),
        ("bus.boot_timeout_ms", b.boot_timeout_ms),
    ] {
        if v > MAX_TIMEOUT_MS {
            return Err(c.err(
                key,
                v,
                &format!("must be <= {MAX_TIMEOUT_MS} ms (a longer wait looks like a hang)"),
            ));
        }
    }
    if let Err(e) = cfg.jog.validate() {
        return Err(c.err(&format!("jog.{}", e.field), fmt_f(e.value), e.reason));
    }
    if let Err((key, value, reason)) = cfg.control.check() {
        return Err(c.err(&key, fmt_f(value), reason));
    }
    if let Err((key, value, reason)) = cfg.rt.check() {
        return Err(c.err(key, value, reason));
    }
    validate_safety(&c, cfg)?;
    validate_drive(cfg, &c)?;
    Ok(())
}

/// `[safety]`: every key in range (none can switch its check off), and the drive-side limits
/// representable in the drives' objects (0x607D in i32 motor counts).
fn validate_safety(c: &Checker, cfg: &Config) -> Result<(), ConfigError> {
    let s = &cfg.safety;
    if let Err((key, value, reason)) = s.check() {
        return Err(c.err(&format!("safety.{key}"), fmt_f(value), reason));
    }
    for (i, j) in cfg.joints.iter().enumerate() {
        let counts_per_rad = j.gear_ratio * f64::from(j.encoder_counts) / std::f64::consts::TAU;
        let reach = j.position_limits[0].abs().max(j.position_limits[1].abs())
            + s.drive_position_margin_rad;
        if reach * counts_per_rad > f64::from(i32::MAX) {
            return Err(c.err(
                &format!("joints[{i}].position_limits"),
                format!("{:?}", j.position_limits),
                "with safety.drive_position_margin_rad, beyond the drive's software position \
                 limit range (0x607D, i32 motor counts)",
            ));
        }
    }
    Ok(())
}

/// Objects urcan configures itself at boot, which a vendor setting must not change under it:
/// the PDO parameters (its cycle), the mode, the controlword, the heartbeats, the torque limit.
fn set_by_urcan(index: u16) -> bool {
    matches!(
        index,
        0x1400..=0x1BFF | 0x1005 | 0x1006 | 0x1016 | 0x1017 | 0x6040 | 0x6060 | 0x6072
    )
}

/// `[drive]` and the per-joint `eds`, `serial`, `sdo` keys.
fn validate_drive(cfg: &Config, c: &Checker) -> Result<(), ConfigError> {
    let d = &cfg.drive;
    if d.eds.as_ref().is_some_and(|p| p.as_os_str().is_empty()) {
        return Err(c.err("drive.eds", "\"\"", "must name an EDS file"));
    }
    match &d.joint_torque {
        Some(super::drive::JointTorqueSource::Named(n)) if n != "none" => {
            return Err(c.err(
                "drive.joint_torque",
                format!("{n:?}"),
                "must be \"none\" or { index = 0x…, sub = …, scale = N*m per unit }",
            ));
        }
        Some(super::drive::JointTorqueSource::Object { scale, .. })
            if !scale.is_finite() || *scale == 0.0 =>
        {
            return Err(c.err(
                "drive.joint_torque.scale",
                fmt_f(*scale),
                "must be a finite, non-zero N*m per unit",
            ));
        }
        _ => {}
    }
    let settings = d
        .sdo
        .iter()
        .enumerate()
        .map(|(i, s)| (format!("drive.sdo[{i}]"), s))
        .chain(cfg.joints.iter().enumerate().flat_map(|(j, jc)| {
            jc.sdo
                .iter()
                .enumerate()
                .map(move |(i, s)| (format!("joints[{j}].sdo[{i}]"), s))
        }));
    for (key, s) in settings {
        if s.index < 0x1000 {
            return Err(c.err(
                &format!("{key}.index"),
                format!("0x{:04X}", s.index),
                "must be an object index 0x1000..=0xFFFF",
            ));
        }
        if set_by_urcan(s.index) {
            return Err(c.err(
                &format!("{key}.index"),
                format!("0x{:04X}", s.index),
                "urcan configures this object itself at boot (PDOs, mode, heartbeats, torque limit)",
            ));
        }
        if let super::drive::SdoValue::Real(v) = s.value {
            c.finite(&format!("{key}.value"), v)?;
        }
    }
    for (j, jc) in cfg.joints.iter().enumerate() {
        if jc.eds.as_ref().is_some_and(|p| p.as_os_str().is_empty()) {
            return Err(c.err(&format!("joints[{j}].eds"), "\"\"", "must name an EDS file"));
        }
    }
    Ok(())
}
