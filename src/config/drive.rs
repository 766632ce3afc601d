//! The `[drive]` table and the per-joint drive keys: which EDS describes each joint's drive,
//! the identity to expect where it is not the EDS's, the joint-torque source, and vendor
//! settings written at boot after urcan's own.
//!
//! Only paths and numbers live here: the EDS is read above this layer
//! (`bridge::drive_profile`), so the schema still depends on nothing else of urcan's.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `[drive]`: the drives every joint has unless its `[[joints]]` table says otherwise.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct DriveConfig {
    /// The drives' EDS file (absolute, or relative to the config file). Absent: urcan's own
    /// drive, config/drive.eds, which is built into the program (the presets use it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eds: Option<PathBuf>,
    /// Vendor id expected in 0x1018:01 instead of the EDS's VendorNumber.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vendor_id: Option<u32>,
    /// Product code expected in 0x1018:02 instead of the EDS's ProductNumber.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub product_code: Option<u32>,
    /// Revision expected in 0x1018:03 instead of the EDS's RevisionNumber.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub revision: Option<u32>,
    /// Where the joint torque (link side) comes from. Absent: urcan's sensor object 0x2000
    /// (INTEGER16, 0.01 N·m) with urcan's own drive, none with any other EDS — an object of a
    /// third-party drive is never taken for a torque sensor unless the config says so.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub joint_torque: Option<JointTorqueSource>,
    /// Vendor settings written to every drive after urcan's own writes, and read back.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub sdo: Vec<SdoSetting>,
}

impl DriveConfig {
    /// True for an absent `[drive]` table (kept out of serialised configs, which then read as
    /// before the table existed).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// The joint-torque source: `"none"` or `{ index, sub, scale }`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum JointTorqueSource {
    /// `"none"`: no joint-torque sensor (the link angle is then the motor angle).
    Named(String),
    /// A mappable object of the drive and its scale.
    Object {
        /// Object index.
        index: u16,
        /// Sub-index (0 for a VAR).
        #[serde(default)]
        sub: u8,
        /// N·m (link side) per unit of the object's value.
        scale: f64,
    },
}

impl JointTorqueSource {
    /// urcan's own drive: 0x2000, 0.01 N·m.
    pub const URCAN: JointTorqueSource = JointTorqueSource::Object {
        index: 0x2000,
        sub: 0,
        scale: 0.01,
    };

    /// The object and scale, `None` for `"none"`.
    pub fn object(&self) -> Option<(u16, u8, f64)> {
        match self {
            JointTorqueSource::Named(_) => None,
            JointTorqueSource::Object { index, sub, scale } => Some((*index, *sub, *scale)),
        }
    }
}

/// One vendor setting: written after urcan's own writes and read back. The value is typed by
/// the object's DataType in the drive's EDS (an integer, a real, or a string).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SdoSetting {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    #[serde(default)]
    pub sub: u8,
    /// The value.
    pub value: SdoValue,
}

/// A vendor setting's value as written in the config.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum SdoValue {
    /// An integer (also for BOOLEAN: 0 or 1).
    Integer(i64),
    /// A real.
    Real(f64),
    /// A string (VISIBLE_STRING).
    Text(String),
}

impl std::fmt::Display for SdoValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SdoValue::Integer(v) => write!(f, "{v}"),
            SdoValue::Real(v) => write!(f, "{v:?}"),
            SdoValue::Text(s) => write!(f, "{s:?}"),
        }
    }
}

/// A relative path made relative to `base` (the config file's directory); an absolute one
/// as it is.
pub fn resolve(path: &Path, base: &Path) -> PathBuf {
    if path.is_absolute() {
        path.to_path_buf()
    } else {
        base.join(path)
    }
}
