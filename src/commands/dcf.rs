//! `urcan dcf`: each drive's DCF as urcan configures it — the drive's EDS with a
//! ParameterValue for the final value of every object the boot plan writes (the
//! `SdoStep::Write`s of the drive's profiled plan, [`crate::bridge::drive_profile`]) and \[DeviceComissioning\] NodeID and
//! Baudrate. What a configuration tool (or python-canopen, or a person) can read to see exactly
//! what a drive will hold after urcan's boot.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::CommandError;
use crate::bridge::drive_profile;
use crate::bridge::master::CycleController;
use crate::bridge::motion::Motion;
use crate::bridge::plan::{DriveSetup, SdoStep};
use crate::canopen::eds::{self, Eds};
use crate::config::Config;
use crate::control::{ControllerKind, Program};

/// The drive setup `kind` needs (what `urcan run --controller` boots the drives with).
pub fn setup_for(cfg: &Config, kind: ControllerKind) -> DriveSetup {
    Motion::new(cfg, kind, Program::Hold).setup()
}

/// The DCF of joint `j` (0-based) of `cfg` set up for `setup`, from the drive's `eds`: the
/// writes of the boot plan urcan runs on that drive ([`drive_profile::profile`]: optional
/// objects the drive lacks are not written, read-only ones only compared), each object's final
/// value as its ParameterValue. A drive that cannot run the controller is refused as `urcan
/// run` refuses it, naming the object, the joint and the EDS file; a write to an object the
/// EDS lacks or keeps read-only cannot be in a profiled plan, and is refused here too should
/// one ever be.
pub fn dcf_text(
    cfg: &Config,
    j: usize,
    setup: &DriveSetup,
    eds: &Eds,
) -> Result<String, CommandError> {
    let joint = &cfg.joints[j];
    let objs = drive_profile::DriveObjects::from_eds(eds, joint.node_id);
    let profile =
        drive_profile::profile(cfg, j, setup, &objs).map_err(|e| CommandError(e.to_string()))?;
    let mut writes = Vec::new();
    for step in profile.plan {
        if let SdoStep::Write { index, sub, data } = step {
            let Some(v) = eds.var(index, sub) else {
                return Err(CommandError(format!(
                    "joint {} (node {}): urcan writes 0x{index:04X}:{sub:02X}, which {} does not have",
                    j + 1,
                    joint.node_id,
                    eds.file
                )));
            };
            if !v.access.writable() {
                return Err(CommandError(format!(
                    "joint {} (node {}): urcan writes 0x{index:04X}:{sub:02X} ({}), which is {} in {}",
                    j + 1,
                    joint.node_id,
                    v.name,
                    v.access.as_str(),
                    eds.file
                )));
            }
            writes.push((index, sub, data));
        }
    }
    Ok(eds::write_dcf(
        eds,
        joint.node_id,
        cfg.bus.bitrate / 1000,
        &writes,
    ))
}

/// The file name of joint `j`'s DCF.
pub fn file_name(cfg: &Config, j: usize) -> String {
    format!("joint{}_node{}.dcf", j + 1, cfg.joints[j].node_id)
}

/// `urcan dcf`: the DCF of every joint (or of the joint on `node`) from each drive's EDS
/// (`[[joints]] eds`, else `[drive] eds`, else urcan's own: [`drive_profile::load_eds`]),
/// written into `out_dir` (one file per drive, the paths printed) or, without it, printed.
pub fn run(
    cfg: &Config,
    kind: ControllerKind,
    node: Option<u8>,
    out_dir: Option<&Path>,
    out: &mut dyn Write,
) -> Result<Vec<PathBuf>, CommandError> {
    let joints: Vec<usize> = (0..cfg.joints.len())
        .filter(|j| node.is_none_or(|n| cfg.joints[*j].node_id == n))
        .collect();
    if joints.is_empty() {
        return Err(CommandError(format!(
            "no joint of {} is node {}",
            cfg.name,
            node.unwrap_or(0)
        )));
    }
    let setup = setup_for(cfg, kind);
    let mut written = Vec::new();
    if let Some(d) = out_dir {
        std::fs::create_dir_all(d).map_err(|e| CommandError(format!("{}: {e}", d.display())))?;
    }
    for j in joints {
        let eds = drive_profile::load_eds(cfg, j).map_err(|e| CommandError(e.to_string()))?;
        for w in &eds.warnings {
            eprintln!("warning: {w}");
        }
        let text = dcf_text(cfg, j, &setup, &eds)?;
        match out_dir {
            Some(d) => {
                let p = d.join(file_name(cfg, j));
                std::fs::write(&p, &text)
                    .map_err(|e| CommandError(format!("{}: {e}", p.display())))?;
                writeln!(out, "{}", p.display())?;
                written.push(p);
            }
            None => {
                writeln!(
                    out,
                    "; {}: joint {}, node {}, controller {}",
                    file_name(cfg, j),
                    j + 1,
                    cfg.joints[j].node_id,
                    kind.name()
                )?;
                write!(out, "{text}")?;
            }
        }
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bridge::plan::plan;

    fn drive_eds() -> Eds {
        drive_profile::urcan_eds().clone()
    }

    /// Every write of the plan is in the DCF as the final value, for a CST and a CSP setup.
    #[test]
    fn the_dcf_holds_the_final_value_of_every_write() {
        let cfg = Config::preset("ur5").unwrap();
        let e = drive_eds();
        for kind in [ControllerKind::Sp, ControllerKind::PdDrive] {
            let setup = setup_for(&cfg, kind);
            for j in [0, 5] {
                let text = dcf_text(&cfg, j, &setup, &e).unwrap();
                let d = eds::parse(&text, "x.dcf").unwrap();
                let c = d.commissioning.as_ref().unwrap();
                assert_eq!(c.node_id, Some(cfg.joints[j].node_id));
                assert_eq!(c.baudrate, Some(cfg.bus.bitrate / 1000));
                let mut last = std::collections::BTreeMap::new();
                for s in plan(&cfg, j, &setup) {
                    if let SdoStep::Write { index, sub, data } = s {
                        last.insert((index, sub), data);
                    }
                }
                assert!(last.len() > 20, "{kind:?}: {} writes", last.len());
                let node = cfg.joints[j].node_id;
                for ((i, s), data) in &last {
                    let v = d.var(*i, *s).unwrap();
                    let got = v.configured_value(node).unwrap().to_bytes();
                    assert_eq!(&got, data, "0x{i:04X}:{s:02X} {kind:?} joint {j}");
                }
                let n = d
                    .objects
                    .values()
                    .flat_map(|o| o.var.iter().chain(o.subs.values()))
                    .filter(|v| v.parameter_value.is_some())
                    .count();
                assert_eq!(n, last.len(), "only written objects get a ParameterValue");
            }
        }
    }

    #[test]
    fn an_object_the_controller_needs_and_the_eds_lacks_is_refused() {
        let cfg = Config::preset("ur5").unwrap();
        let setup = setup_for(&cfg, ControllerKind::Sp);
        let mut e = drive_eds();
        e.objects.remove(&0x6060);
        let err = dcf_text(&cfg, 0, &setup, &e).unwrap_err().to_string();
        assert!(err.contains("0x6060") && err.contains("joint 1"), "{err}");
        // `sp` needs the drive's torque loop.
        let mut e = drive_eds();
        e.objects.remove(&0x2010);
        let err = dcf_text(&cfg, 0, &setup, &e).unwrap_err().to_string();
        assert!(err.contains("2010") && err.contains("joint 1"), "{err}");
        // A read-only object holding what urcan would write is compared at boot, not written:
        // the DCF has no ParameterValue for it.
        let mut e = drive_eds();
        let v = e.objects.get_mut(&0x605E).unwrap().var.as_mut().unwrap();
        v.access = eds::AccessType::Ro;
        v.default = Some("2".into());
        let text = dcf_text(&cfg, 0, &setup, &e).unwrap();
        let d = eds::parse(&text, "x.dcf").unwrap();
        assert_eq!(d.var(0x605E, 0).unwrap().parameter_value, None);
    }
}
