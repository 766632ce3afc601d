//! The robot and drive configuration (`config/*.toml`), and its validation.
//!
//! Loading is strict: unknown keys, missing keys, non-finite numbers and non-physical values are
//! errors, and every error names the key path (`joints[2].stiffness`) and the offending value, so
//! that a person editing a file by hand is told exactly what to fix.
//!
//! This module depends on nothing else of urcan's: it is the schema, and every other layer
//! reads it (docs/architecture.md, "Layers").
//!
//! - [`control`]: the `[control]` table — controller choice, every controller's gains as data.
//! - [`jog`]: the `[jog]` table — jogging limits and singularity thresholds.
//! - [`safety`]: the `[safety]` table — supervision limits (following error, speed, torque
//!   sensor, standstill) and the drives' own limits written at boot.
//! - [`drive`]: the `[drive]` table — the drives' EDS, identity, joint-torque source, vendor
//!   settings (paths only: the EDS is read by `bridge::drive_profile`).
//! - `validate`: the checks behind [`validate()`] (physical ranges, consistency between tables).
//! - `fixed`: fixed-length arrays that name a wrong length instead of truncating.

pub mod control;
pub mod drive;
pub(crate) mod fixed;
pub mod jog;
pub mod rt;
pub mod safety;
mod validate;

use serde::{Deserialize, Serialize};
use std::path::Path;

pub use validate::validate;

/// Names of the presets shipped in `config/`, embedded at build time so the binary works from any
/// directory.
pub const PRESETS: &[(&str, &str)] = &[
    ("ur3", include_str!("../../config/ur3.toml")),
    ("ur5", include_str!("../../config/ur5.toml")),
    ("ur10", include_str!("../../config/ur10.toml")),
    ("ur3e", include_str!("../../config/ur3e.toml")),
    ("ur5e", include_str!("../../config/ur5e.toml")),
    ("ur10e", include_str!("../../config/ur10e.toml")),
    ("ur16e", include_str!("../../config/ur16e.toml")),
];

/// A configuration error: which key, what value, what was expected.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// TOML syntax error, unknown key, missing key or wrong type.
    #[error("{origin}: {message}")]
    Parse {
        /// File name or preset name.
        origin: String,
        /// Parser message, including the key path.
        message: String,
    },
    /// A value that parses but makes no physical sense.
    #[error("{origin}: {key} = {value}: {reason}")]
    Invalid {
        /// File name or preset name.
        origin: String,
        /// Key path, e.g. `joints[2].stiffness`.
        key: String,
        /// The offending value as written.
        value: String,
        /// What was expected.
        reason: String,
    },
    /// `--model` named neither a preset nor an existing file.
    #[error("unknown model '{0}': no preset and no file of that name (presets: ur3, ur5, ur10, ur3e, ur5e, ur10e, ur16e; or give a path to a .toml file)")]
    UnknownModel(String),
}

/// Whole configuration file.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Human-readable robot name ("UR5").
    pub name: String,
    /// Denavit–Hartenberg geometry.
    pub kinematics: Kinematics,
    /// Rigid-body parameters of links 1..6 (in DH link frames).
    pub links: Vec<Link>,
    /// Tool payload at the flange.
    pub payload: Payload,
    /// Per-joint drive and transmission parameters, joints 1..6.
    pub joints: Vec<Joint>,
    /// Gravity vector in the base frame, m/s².
    #[serde(deserialize_with = "fixed::array")]
    pub gravity: [f64; 3],
    /// CAN bus and CANopen timing; defaults when the table is absent.
    #[serde(default)]
    pub bus: BusConfig,
    /// Controller choice, gains and estimator filters (`[control]`); defaults when absent.
    #[serde(default)]
    pub control: control::ControlConfig,
    /// Jogging limits and singularity thresholds (`[jog]`); the defaults when absent.
    #[serde(default)]
    pub jog: jog::JogLimits,
    /// Supervision limits (`[safety]`); the defaults when absent.
    #[serde(default)]
    pub safety: safety::SafetyConfig,
    /// The drives (`[drive]`): EDS, identity, joint-torque source, vendor settings; urcan's own
    /// drive when absent.
    #[serde(default, skip_serializing_if = "drive::DriveConfig::is_default")]
    pub drive: drive::DriveConfig,
    /// Real-time scheduling of the cycle (`[rt]`, applied with `urcan run --rt` or
    /// `enabled = true`); the defaults when absent.
    #[serde(default, skip_serializing_if = "rt::RtConfig::is_default")]
    pub rt: rt::RtConfig,
}

/// CAN bus and CANopen communication parameters.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct BusConfig {
    /// Bit rate, bit/s (classic CAN: ≤ 1 000 000).
    pub bitrate: u32,
    /// SYNC period, µs (0x1006). Default 2000 (500 Hz), the fastest the default PDO set fits.
    pub sync_period_us: u32,
    /// Heartbeat period each drive produces (0x1017), ms.
    pub drive_heartbeat_ms: u16,
    /// Heartbeat period the master produces, ms; drives consume it (0x1016).
    pub master_heartbeat_ms: u16,
    /// How long a drive or the master waits for a missing heartbeat, as a multiple of its period.
    pub heartbeat_timeout_factor: f64,
    /// Node id the master uses for its own heartbeat (0x700 + id).
    pub master_node_id: u8,
    /// Consecutive cycles with a missing TPDO1 from a drive before the bridge stops the arm.
    pub missed_tpdo_limit: u32,
    /// SDO request timeout, ms.
    pub sdo_timeout_ms: u32,
    /// Inhibit time of the event-driven status TPDO2, in 100 µs units (0x1801:03).
    pub tpdo2_inhibit_100us: u16,
    /// Event timer of the status TPDO2, ms (0x1801:05; 0 = only on change): the drive sends its
    /// statusword at least this often, so one lost TPDO2 cannot leave the master waiting for a
    /// state change that already happened (an enable timeout at 1 % frame loss, seen on vcan).
    pub tpdo2_event_timer_ms: u16,
    /// Time to wait for every drive's boot-up after NMT reset, ms.
    pub boot_timeout_ms: u32,
    /// Every drive must reach Operation enabled within this after NMT start, ms.
    pub enable_timeout_ms: u32,
    /// A stop (or disable) holds the reference this long before quick-stopping, ms.
    pub stop_hold_ms: u32,
    /// Quick stop lasts this long before the drives are disabled, ms.
    pub quick_stop_ms: u32,
    /// After a fault, an unattended bridge (a run with a duration, a simulation) quick-stops
    /// this long before it disables the drives and puts them pre-operational, ms.
    pub fault_quick_stop_ms: u32,
    /// A stop waits this long for the drives to confirm their heartbeat-consumer release, ms.
    pub release_timeout_ms: u32,
}

impl Default for BusConfig {
    fn default() -> Self {
        Self {
            bitrate: 1_000_000,
            sync_period_us: 2000,
            drive_heartbeat_ms: 100,
            master_heartbeat_ms: 100,
            heartbeat_timeout_factor: 3.0,
            master_node_id: 127,
            missed_tpdo_limit: 3,
            sdo_timeout_ms: 500,
            tpdo2_inhibit_100us: 10,
            tpdo2_event_timer_ms: 100,
            boot_timeout_ms: 3000,
            enable_timeout_ms: 2000,
            stop_hold_ms: 300,
            quick_stop_ms: 100,
            fault_quick_stop_ms: 300,
            release_timeout_ms: 500,
        }
    }
}

/// Standard (distal) DH parameters, as in UR's own table: frame i is attached to link i.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Kinematics {
    /// Link offsets d_i along z_{i-1}, m.
    #[serde(deserialize_with = "fixed::array")]
    pub d: [f64; 6],
    /// Link lengths a_i along x_i, m (UR uses negative a2, a3).
    #[serde(deserialize_with = "fixed::array")]
    pub a: [f64; 6],
    /// Link twists α_i about x_i, rad.
    #[serde(deserialize_with = "fixed::array")]
    pub alpha: [f64; 6],
    /// Optional tool frame relative to the flange (DH frame 6): [x, y, z, rx, ry, rz] (m, rotation
    /// vector). Absent means FK and IK refer to the flange itself.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "fixed::option_array"
    )]
    pub tool: Option<[f64; 6]>,
}

/// Rigid-body parameters of one link, expressed in its DH frame.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Link {
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass in the link's DH frame, m.
    #[serde(deserialize_with = "fixed::array")]
    pub com: [f64; 3],
    /// Inertia tensor about the centre of mass, in the link frame's axes:
    /// [Ixx, Iyy, Izz, Ixy, Ixz, Iyz], kg·m².
    #[serde(deserialize_with = "fixed::array")]
    pub inertia: [f64; 6],
}

/// Payload carried at the tool flange.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Payload {
    /// Mass, kg (0 for none).
    pub mass: f64,
    /// Centre of mass in DH frame 6 (flange), m.
    #[serde(deserialize_with = "fixed::array")]
    pub com: [f64; 3],
}

/// One joint: drive electronics, motor, harmonic drive, elasticity and limits.
///
/// Motor-side quantities (rated torque, current) are at the rotor; link-side quantities (stiffness,
/// B, friction, torque limit) are after the gear (docs/architecture.md, "Physical parameters").
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Joint {
    /// CANopen node id of this joint's drive, 1..=127.
    pub node_id: u8,
    /// Harmonic-drive ratio N (motor turns per link turn).
    pub gear_ratio: f64,
    /// Joint stiffness K, N·m/rad (link side).
    pub stiffness: f64,
    /// Spring damping, N·m·s/rad (link side).
    pub spring_damping: f64,
    /// Rotor inertia Jm, kg·m² (motor side); B = N²·Jm on the link side.
    pub rotor_inertia: f64,
    /// PMSM pole pairs np.
    pub pole_pairs: u32,
    /// Permanent-magnet flux linkage Ψf, Wb. kt = 1.5·np·Ψf (N·m per peak amp).
    pub flux_linkage: f64,
    /// Rated (continuous) q-axis current, A. CiA 402 0x6075 in mA.
    pub rated_current: f64,
    /// Rated motor torque, N·m (motor side) = kt × rated current. CiA 402 0x6076 in mN·m.
    pub rated_torque: f64,
    /// Peak q-axis current the drive allows, A.
    pub max_current: f64,
    /// Link-side torque limit, N·m (what the joint may be commanded, N × motor torque).
    pub torque_limit: f64,
    /// Viscous motor friction seen at the link, N·m·s/rad (the emulator's plant).
    pub viscous_friction: f64,
    /// Coulomb motor friction seen at the link, N·m (the emulator's plant).
    pub coulomb_friction: f64,
    /// Static (breakaway) friction seen at the link, N·m; absent: 1.3 × `coulomb_friction`
    /// (the emulator's stick-slip plant).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub static_friction: Option<f64>,
    /// Stribeck velocity, rad/s link side; absent: 0.01 (the emulator's stick-slip plant).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stribeck_velocity: Option<f64>,
    /// Link position limits [min, max], rad.
    #[serde(deserialize_with = "fixed::array")]
    pub position_limits: [f64; 2],
    /// Link velocity limit, rad/s.
    pub velocity_limit: f64,
    /// Link acceleration limit, rad/s².
    pub acceleration_limit: f64,
    /// Motor encoder resolution, counts per motor revolution.
    pub encoder_counts: u32,
    /// This joint's drive's EDS instead of `[drive] eds` (absolute, or relative to the config
    /// file).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eds: Option<std::path::PathBuf>,
    /// Serial number expected in 0x1018:04 (not checked when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub serial: Option<u32>,
    /// Vendor settings for this joint's drive, written after `[drive] sdo`, and read back.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sdo: Vec<drive::SdoSetting>,
    /// The joint's name in ROS 2 messages (`/joint_states`), default UR's
    /// (`shoulder_pan_joint` … `wrist_3_joint`, as ur_description names them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
}

/// UR's joint names, the default of `[[joints]] name`.
pub const UR_JOINT_NAMES: [&str; 6] = [
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
];

impl Config {
    /// The six joints' names: `[[joints]] name`, else UR's.
    pub fn joint_names(&self) -> [String; 6] {
        std::array::from_fn(|i| {
            self.joints
                .get(i)
                .and_then(|j| j.name.clone())
                .unwrap_or_else(|| UR_JOINT_NAMES[i].to_string())
        })
    }
}

impl Joint {
    /// Reflected rotor inertia B = N²·Jm, kg·m² (link side).
    pub fn reflected_inertia(&self) -> f64 {
        self.gear_ratio * self.gear_ratio * self.rotor_inertia
    }
}

impl Config {
    /// Parses and validates TOML text; `origin` names the source in error messages.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let de = toml::Deserializer::new(text);
        let cfg: Config = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            let msg = inner.message().trim().to_string();
            let at = inner
                .span()
                .map(|s| {
                    let (line, col) = line_column(text, s.start);
                    format!("line {line}, column {col}: ")
                })
                .unwrap_or_default();
            ConfigError::Parse {
                origin: origin.to_string(),
                message: if path.is_empty() || path == "." {
                    format!("{at}{msg}")
                } else {
                    format!("{at}at key '{path}': {msg}")
                },
            }
        })?;
        validate(&cfg, origin)?;
        Ok(cfg)
    }

    /// Loads and validates a file (at most [`MAX_CONFIG_BYTES`], UTF-8).
    ///
    /// The EDS paths it names (`[drive] eds`, `[[joints]] eds`) are made relative to the file's
    /// directory.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = read_capped(path)?;
        let mut cfg = Self::from_toml_str(&text, &path.display().to_string())?;
        let base = path.parent().unwrap_or(Path::new("."));
        if let Some(p) = &mut cfg.drive.eds {
            *p = drive::resolve(p, base);
        }
        for j in &mut cfg.joints {
            if let Some(p) = &mut j.eds {
                *p = drive::resolve(p, base);
            }
        }
        Ok(cfg)
    }

    /// A shipped preset by name (`ur5`, `UR10e`, …).
    pub fn preset(name: &str) -> Result<Self, ConfigError> {
        let lower = name.to_ascii_lowercase();
        let (_, text) = PRESETS
            .iter()
            .find(|(n, _)| *n == lower)
            .ok_or_else(|| ConfigError::UnknownModel(name.to_string()))?;
        Self::from_toml_str(text, &format!("preset {lower}"))
    }

    /// `--model` argument: a preset name, or else a path to a TOML file.
    ///
    /// An argument that is no preset and looks like a path (has a `/`, a `.` or a `.toml`
    /// suffix) is read as a file, so a missing file is reported as such; a bare word that is
    /// no preset and no file is an unknown model.
    pub fn from_model_arg(arg: &str) -> Result<Self, ConfigError> {
        let lower = arg.to_ascii_lowercase();
        if PRESETS.iter().any(|(n, _)| *n == lower) {
            return Self::preset(&lower);
        }
        let p = Path::new(arg);
        if p.exists() || arg.contains(['/', '\\', '.']) {
            Self::load(p)
        } else {
            Err(ConfigError::UnknownModel(arg.to_string()))
        }
    }
}

/// The largest config file read, bytes (the shipped ones are ~5 kB).
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// Reads a config file of at most [`MAX_CONFIG_BYTES`]; a longer file (or an endless one, such
/// as `/dev/zero`) is refused after that many bytes instead of filling the memory.
fn read_capped(path: &Path) -> Result<String, ConfigError> {
    use std::io::Read;
    let io = |source: std::io::Error| ConfigError::Io {
        path: path.display().to_string(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    if file.metadata().map_err(io)?.is_dir() {
        return Err(io(std::io::Error::other("is a directory, not a file")));
    }
    let mut bytes = Vec::new();
    file.take(MAX_CONFIG_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > MAX_CONFIG_BYTES {
        return Err(io(std::io::Error::other(format!(
            "larger than the limit of {MAX_CONFIG_BYTES} bytes for a config file"
        ))));
    }
    String::from_utf8(bytes).map_err(|e| {
        let (line, col) = line_column_bytes(e.as_bytes(), e.utf8_error().valid_up_to());
        ConfigError::Parse {
            origin: path.display().to_string(),
            message: format!("line {line}, column {col}: not valid UTF-8"),
        }
    })
}

/// 1-based line and column (in characters) of byte offset `at` in `text`.
fn line_column(text: &str, at: usize) -> (usize, usize) {
    line_column_bytes(text.as_bytes(), at)
}

fn line_column_bytes(bytes: &[u8], at: usize) -> (usize, usize) {
    let before = &bytes[..at.min(bytes.len())];
    let line_start = before
        .iter()
        .rposition(|b| *b == b'\n')
        .map_or(0, |i| i + 1);
    let line = before.iter().filter(|b| **b == b'\n').count() + 1;
    let col = String::from_utf8_lossy(&before[line_start..])
        .chars()
        .count()
        + 1;
    (line, col)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_loads() {
        for (name, _) in PRESETS {
            let c = Config::preset(name).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(c.joints.len(), 6);
            assert_eq!(c.links.len(), 6);
        }
    }

    fn ur5_text() -> &'static str {
        PRESETS.iter().find(|(n, _)| *n == "ur5").unwrap().1
    }

    #[test]
    fn unknown_key_is_named() {
        let text = ur5_text().replacen("name = ", "colour = \"red\"\nname = ", 1);
        let e = Config::from_toml_str(&text, "t").unwrap_err().to_string();
        assert!(e.contains("colour"), "{e}");
    }

    #[test]
    fn missing_key_is_named() {
        let text: String = ur5_text()
            .lines()
            .filter(|l| !l.starts_with("gravity"))
            .collect::<Vec<_>>()
            .join("\n");
        let e = Config::from_toml_str(&text, "t").unwrap_err().to_string();
        assert!(e.contains("gravity"), "{e}");
    }

    #[test]
    fn a_jog_table_sets_the_jog_limits_and_bad_values_are_named() {
        let text = format!("{}\n[jog]\ntcp_speed = 0.1\n", ur5_text());
        let c = Config::from_toml_str(&text, "t").unwrap();
        assert_eq!(c.jog.tcp_speed, 0.1);
        assert_eq!(c.jog.angular_speed, jog::JogLimits::default().angular_speed);
        let text = format!("{}\n[jog]\ntcp_speed = -1.0\n", ur5_text());
        let e = Config::from_toml_str(&text, "t").unwrap_err().to_string();
        assert!(e.contains("jog.tcp_speed") && e.contains("-1"), "{e}");
        let text = format!("{}\n[jog]\nspeed = 1.0\n", ur5_text());
        let e = Config::from_toml_str(&text, "t").unwrap_err().to_string();
        assert!(e.contains("speed"), "{e}");
    }

    #[test]
    fn negative_stiffness_is_named_with_path_and_value() {
        let text = ur5_text().replacen("stiffness = 50000.0", "stiffness = -5.0", 1);
        let e = Config::from_toml_str(&text, "t").unwrap_err().to_string();
        assert!(e.contains("joints[0].stiffness"), "{e}");
        assert!(e.contains("-5"), "{e}");
    }

    #[test]
    fn non_finite_is_rejected() {
        let text = ur5_text().replacen("stiffness = 50000.0", "stiffness = nan", 1);
        let e = Config::from_toml_str(&text, "t").unwrap_err().to_string();
        assert!(
            e.contains("joints[0].stiffness") && e.contains("NaN"),
            "{e}"
        );
        let text = ur5_text().replacen("mass = 3.7", "mass = inf", 1);
        let e = Config::from_toml_str(&text, "t").unwrap_err().to_string();
        assert!(e.contains("links[0].mass"), "{e}");
    }

    #[test]
    fn joint_names_default_to_ur_s_and_are_checked() {
        let mut c = Config::preset("ur5").unwrap();
        assert_eq!(c.joint_names()[0], "shoulder_pan_joint");
        assert_eq!(c.joint_names()[5], "wrist_3_joint");
        c.joints[2].name = Some("forearm".into());
        assert_eq!(c.joint_names()[2], "forearm");
        super::validate::validate(&c, "t").unwrap();
        c.joints[3].name = Some("forearm".into());
        let e = super::validate::validate(&c, "t").unwrap_err().to_string();
        assert!(
            e.contains("joints[3].name") && e.contains("another joint"),
            "{e}"
        );
        c.joints[3].name = Some("wrist 1".into());
        let e = super::validate::validate(&c, "t").unwrap_err().to_string();
        assert!(e.contains("joints[3].name") && e.contains("letter"), "{e}");
    }

    #[test]
    fn inconsistent_rated_torque_is_rejected() {
        let c = Config::preset("ur5").unwrap();
        let rt = c.joints[1].rated_torque;
        let text = ur5_text().replacen(
            &format!("rated_torque = {rt:?}"),
            &format!("rated_torque = {:?}", rt * 1.02),
            1,
        );
        let e = Config::from_toml_str(&text, "t").unwrap_err().to_string();
        assert!(e.contains("rated_torque") && e.contains("1.5"), "{e}");
    }

    #[test]
    fn control_table_is_optional_strict_and_validated() {
        // ur10 ships without a [control] table (ur5 carries the tuned one).
        let ur10 = PRESETS.iter().find(|(n, _)| *n == "ur10").unwrap().1;
        let c = Config::preset("ur10").unwrap();
        assert_eq!(c.control, control::ControlConfig::default());
        let text = format!("{}\n[control]\ncontroller = \"pd\"\n[control.pd]\nkp = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]\nkd = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n", ur10);
        let c = Config::from_toml_str(&text, "t").unwrap();
        assert_eq!(c.control.controller, control::ControllerKind::Pd);
        assert_eq!(c.control.pd.kp[5], 6.0);
        assert_eq!(c.control.sp, control::ControlConfig::default().sp);
        let bad = text.replace("kd = [0.0, 0.0, 0.0", "kd = [0.0, -1.0, 0.0");
        let e = Config::from_toml_str(&bad, "t").unwrap_err().to_string();
        assert!(e.contains("control.pd.kd[1]") && e.contains("-1"), "{e}");
        let bad = text.replace("controller = \"pd\"", "controller = \"pd\"\ngain = 3");
        let e = Config::from_toml_str(&bad, "t").unwrap_err().to_string();
        assert!(e.contains("gain"), "{e}");
        let bad = text.replace("controller = \"pd\"", "controller = \"pid\"");
        assert!(Config::from_toml_str(&bad, "t").is_err());
    }

    #[test]
    fn a_torque_limit_beyond_the_torque_sensor_range_is_refused_naming_the_key() {
        // 0x2000 is INTEGER16 in 0.01 N*m: 327.67 N*m is the most it can read. The ur10's
        // first joint (330 N*m class, 30 A: 409 N*m producible) as the presets once had it.
        let ur10 = PRESETS.iter().find(|(n, _)| *n == "ur10").unwrap().1;
        let bad = ur10.replacen("torque_limit = 327.0", "torque_limit = 330.0", 1);
        assert_ne!(
            bad, ur10,
            "the ur10 preset's first joint no longer has 327.0"
        );
        let e = Config::from_toml_str(&bad, "t").unwrap_err().to_string();
        assert!(
            e.contains("joints[0].torque_limit") && e.contains("330") && e.contains("327.67"),
            "{e}"
        );
        // The sensor's last value is accepted; one hundredth more is not.
        let edge = ur10.replacen("torque_limit = 327.0", "torque_limit = 327.67", 1);
        Config::from_toml_str(&edge, "t").unwrap();
        let over = ur10.replacen("torque_limit = 327.0", "torque_limit = 327.68", 1);
        let e = Config::from_toml_str(&over, "t").unwrap_err().to_string();
        assert!(e.contains("joints[0].torque_limit"), "{e}");
        // Every preset (ur10, ur10e and ur16e included) is within the range.
        for (name, _) in PRESETS {
            let c = Config::preset(name).unwrap_or_else(|e| panic!("{name}: {e}"));
            for j in &c.joints {
                assert!(j.torque_limit <= 327.67, "{name}: {}", j.torque_limit);
            }
        }
    }

    #[test]
    fn the_drive_keys_load_resolve_relative_to_the_file_and_are_validated() {
        let extra = "\n[drive]\neds = \"drives/x.eds\"\nvendor_id = 0x1234\njoint_torque = \"none\"\nsdo = [{ index = 0x2345, sub = 1, value = 500 }, { index = 0x2346, value = 0.5 }]\n";
        let text = format!("{}{extra}", ur5_text());
        let dir = std::env::temp_dir().join(format!("urcan-drive-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("robot.toml");
        std::fs::write(&file, &text).unwrap();
        let c = Config::load(&file).unwrap();
        assert_eq!(
            c.drive.eds.as_deref(),
            Some(dir.join("drives/x.eds").as_path())
        );
        assert_eq!(c.drive.vendor_id, Some(0x1234));
        assert_eq!(
            c.drive.joint_torque,
            Some(drive::JointTorqueSource::Named("none".into()))
        );
        assert_eq!(c.drive.sdo[1].sub, 0);
        assert_eq!(c.drive.sdo[1].value, drive::SdoValue::Real(0.5));
        let _ = std::fs::remove_dir_all(&dir);
        // A preset has no [drive]: urcan's own drive, and its JSON is as before.
        let p = Config::preset("ur5").unwrap();
        assert!(p.drive.is_default() && p.joints.iter().all(|j| j.eds.is_none()));
        assert!(!serde_json::to_string(&p).unwrap().contains("\"drive\":"));
        for (bad, key) in [
            ("joint_torque = \"sensor\"", "drive.joint_torque"),
            (
                "joint_torque = { index = 0x2000, scale = 0.0 }",
                "drive.joint_torque.scale",
            ),
            (
                "sdo = [{ index = 0x6060, value = 8 }]",
                "drive.sdo[0].index",
            ),
            (
                "sdo = [{ index = 0x0010, value = 8 }]",
                "drive.sdo[0].index",
            ),
            (
                "sdo = [{ index = 0x2000, value = nan }]",
                "drive.sdo[0].value",
            ),
            ("colour = 1", "colour"),
        ] {
            let t = format!("{}\n[drive]\n{bad}\n", ur5_text());
            let e = Config::from_toml_str(&t, "t").unwrap_err().to_string();
            assert!(e.contains(key), "{bad}: {e}");
        }
        let t = ur5_text().replacen(
            "node_id = 1\n",
            "node_id = 1\nserial = 77\nsdo = [{ index = 0x1017, value = 1 }]\n",
            1,
        );
        let e = Config::from_toml_str(&t, "t").unwrap_err().to_string();
        assert!(e.contains("joints[0].sdo[0].index"), "{e}");
        let t = ur5_text().replacen(
            "node_id = 1\n",
            "node_id = 1\nserial = 77\neds = \"a.eds\"\n",
            1,
        );
        let c = Config::from_toml_str(&t, "t").unwrap();
        assert_eq!(
            (c.joints[0].serial, c.joints[0].eds.is_some()),
            (Some(77), true)
        );
    }

    #[test]
    fn unknown_model_is_explained() {
        let e = Config::from_model_arg("ur7").unwrap_err().to_string();
        assert!(e.contains("ur7") && e.contains("ur5"), "{e}");
    }
    fn with_bus(line: &str) -> String {
        format!(
            "{}\n[bus]\n{line}\n",
            PRESETS.iter().find(|(n, _)| *n == "ur10").unwrap().1
        )
    }

    #[test]
    fn too_long_arrays_are_rejected_with_key_and_count() {
        let text = ur5_text().replacen("gravity = [", "gravity = [4.0, 5.0, ", 1);
        let e = Config::from_toml_str(&text, "t").unwrap_err().to_string();
        assert!(
            e.contains("gravity") && e.contains("length 5") && e.contains("exactly 3"),
            "{e}"
        );
        let text = ur5_text().replacen("d = [", "d = [0.5, ", 1);
        let e = Config::from_toml_str(&text, "t").unwrap_err().to_string();
        assert!(e.contains("kinematics.d") && e.contains("length 7"), "{e}");
        let text = ur5_text().replacen("kp = [", "kp = [1.0, ", 1);
        let e = Config::from_toml_str(&text, "t").unwrap_err().to_string();
        assert!(e.contains("kp") && e.contains("length 7"), "{e}");
    }

    #[test]
    fn syntax_errors_carry_line_and_column() {
        let text = format!("{}\n[bus]\nbitrate = = 3\n", ur5_text());
        let line = text.lines().count();
        let e = Config::from_toml_str(&text, "t").unwrap_err().to_string();
        assert!(e.contains(&format!("line {line}, column")), "{e}");
    }

    #[test]
    fn bus_timing_has_upper_bounds() {
        for (line, key) in [
            ("sync_period_us = 1000000000", "bus.sync_period_us"),
            ("sync_period_us = 4294967250", "bus.sync_period_us"),
            ("sdo_timeout_ms = 4000000000", "bus.sdo_timeout_ms"),
            ("boot_timeout_ms = 4000000000", "bus.boot_timeout_ms"),
            (
                "heartbeat_timeout_factor = 1e300",
                "bus.heartbeat_timeout_factor",
            ),
        ] {
            let e = Config::from_toml_str(&with_bus(line), "t")
                .unwrap_err()
                .to_string();
            assert!(e.contains(key) && e.contains("must"), "{line}: {e}");
        }
        assert!(Config::from_toml_str(&with_bus("sync_period_us = 100000"), "t").is_ok());
    }

    #[test]
    fn missing_file_is_no_such_file_and_big_files_are_refused() {
        let e = Config::from_model_arg("no/such/robot.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("no/such/robot.toml") && e.contains("No such file"),
            "{e}"
        );
        let dir = std::env::temp_dir().join(format!("urcan-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let big = dir.join("big.toml");
        std::fs::write(&big, vec![b'#'; MAX_CONFIG_BYTES as usize + 10]).unwrap();
        let e = Config::load(&big).unwrap_err().to_string();
        assert!(e.contains("big.toml") && e.contains("limit"), "{e}");
        let bad = dir.join("bad.toml");
        std::fs::write(&bad, b"name = \"x\"\n\xff\n").unwrap();
        let e = Config::load(&bad).unwrap_err().to_string();
        assert!(e.contains("line 2, column 1") && e.contains("UTF-8"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
