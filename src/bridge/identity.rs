//! The identity (0x1018) urcan expects of each joint's drive: what the boot plan checks and
//! what `urcan scan --config` compares the bus with.
//!
//! One function answers it for both, so that a scan and a boot never disagree about which
//! drive belongs on a joint. Today every joint expects urcan's emulated drive
//! ([`super::plan::VENDOR_ID`], [`super::plan::PRODUCT_CODE`]); revision and serial number are
//! not checked. The EDS argument is where a drive's own [DeviceInfo] comes in.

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
    let _ = (cfg, j, eds);
    ExpectedIdentity {
        vendor: Some(super::plan::VENDOR_ID),
        product: Some(super::plan::PRODUCT_CODE),
        revision: None,
        serial: None,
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
}
