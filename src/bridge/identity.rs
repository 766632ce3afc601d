//! The identity (0x1018) urcan expects of each joint's drive: what the boot plan checks and
//! what `urcan scan --config` compares the bus with.
//!
//! One function answers it for both, so that a scan and a boot never disagree about which
//! drive belongs on a joint: the config's `[drive] vendor_id`/`product_code`/`revision` where
//! it names them, else the drive's EDS \[DeviceInfo\] (VendorNumber, ProductNumber, and
//! RevisionNumber where the EDS gives one), and the joint's `serial` where configured. Without
//! an EDS the drive is urcan's own ([`super::plan::VENDOR_ID`], [`super::plan::PRODUCT_CODE`]).

use crate::canopen::eds::Eds;
use crate::config::Config;

/// The 0x1018 sub-entries a drive must report; `None` is not checked.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ExpectedIdentity {
    /// 0x1018:01 vendor id.
    pub vendor: Option<u32>,
    /// 0x1018:02 product code.
    pub product: Option<u32>,
    /// 0x1018:03 revision number.
    pub revision: Option<u32>,
    /// 0x1018:04 serial number.
    pub serial: Option<u32>,
}

impl ExpectedIdentity {
    /// The (what, sub-index, expected, found) of every checked entry `found` does not match;
    /// `found` holds 0x1018:01..=04 as read (`None`: not read).
    pub fn mismatches(&self, found: [Option<u32>; 4]) -> Vec<(&'static str, u8, u32, Option<u32>)> {
        let want = [
            ("vendor id", self.vendor),
            ("product code", self.product),
            ("revision number", self.revision),
            ("serial number", self.serial),
        ];
        want.iter()
            .zip(found)
            .enumerate()
            .filter_map(|(k, ((what, w), f))| match w {
                Some(w) if f != Some(*w) => Some((*what, k as u8 + 1, *w, f)),
                _ => None,
            })
            .collect()
    }
}

/// What joint `j` (0-based) of `cfg` expects its drive to report, given that drive's EDS.
pub fn expected_identity(cfg: &Config, j: usize, eds: Option<&Eds>) -> ExpectedIdentity {
    match eds {
        Some(e) => {
            let d = &e.device_info;
            expected_from(cfg, j, d.vendor_number, d.product_number, d.revision_number)
        }
        None => expected_from(
            cfg,
            j,
            Some(super::plan::VENDOR_ID),
            Some(super::plan::PRODUCT_CODE),
            None,
        ),
    }
}

/// [`expected_identity`] from the EDS's \[DeviceInfo\] numbers (the boot plan's form).
pub fn expected_from(
    cfg: &Config,
    j: usize,
    vendor: Option<u32>,
    product: Option<u32>,
    revision: Option<u32>,
) -> ExpectedIdentity {
    let d = &cfg.drive;
    ExpectedIdentity {
        vendor: d.vendor_id.or(vendor),
        product: d.product_code.or(product),
        revision: d.revision.or(revision),
        serial: cfg.joints[j].serial,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_joint_expects_urcans_drive_and_mismatches_are_named() {
        let cfg = Config::preset("ur5").unwrap();
        for j in 0..6 {
            let id = expected_identity(&cfg, j, None);
            assert_eq!(id.vendor, Some(0x0055_5243));
            assert_eq!(id.product, Some(0x0000_0402));
            assert!(id
                .mismatches([Some(0x0055_5243), Some(0x402), Some(7), None])
                .is_empty());
        }
        let id = expected_identity(&cfg, 0, None);
        let m = id.mismatches([Some(0x555), Some(0x402), None, None]);
        assert_eq!(m, vec![("vendor id", 1, 0x0055_5243, Some(0x555))]);
        assert_eq!(id.mismatches([None, None, None, None]).len(), 2);
    }

    #[test]
    fn the_eds_gives_the_identity_unless_the_config_names_it() {
        let text = crate::bridge::drive_profile::URCAN_EDS;
        let eds = crate::canopen::eds::parse(text, "drive.eds").unwrap();
        let mut cfg = Config::preset("ur5").unwrap();
        let id = expected_identity(&cfg, 1, Some(&eds));
        assert_eq!(
            (id.vendor, id.product, id.revision, id.serial),
            (Some(0x0055_5243), Some(0x402), Some(0x0001_0000), None)
        );
        cfg.drive.vendor_id = Some(7);
        cfg.drive.revision = Some(9);
        cfg.joints[1].serial = Some(42);
        let id = expected_identity(&cfg, 1, Some(&eds));
        assert_eq!(
            (id.vendor, id.product, id.revision, id.serial),
            (Some(7), Some(0x402), Some(9), Some(42))
        );
        assert_eq!(expected_identity(&cfg, 0, Some(&eds)).serial, None);
    }
}
