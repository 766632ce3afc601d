//! What the bridge writes to each drive at boot, in the order CiA 301 requires, and what it reads
//! back to verify.
//!
//! PDO reconfiguration follows CiA 301 §7.5.2.35/36: invalidate the PDO (COB-ID bit 31), set the
//! mapping count to 0, write the entries, write the count (which validates the mapping), set the
//! transmission type, validate the PDO. Drives that enforce the order (ours does, real ones do)
//! abort any other sequence.

use super::layout::CycleLayout;
use super::pdo_map::{COMPOSITE_LOOP, CSP_GAINS, TORQUE_LOOP};
use crate::canopen::cia402::word::ModeOfOperation;
use crate::config::control::{ControllerKind, TauDotSource};
use crate::config::Config;
use crate::units::DriveScaling;

/// CiA 402 device profile number in the low 16 bits of 0x1000.
pub const PROFILE_402: u32 = 0x0192;
/// Identity the emulated drives report (0x1018:01/02), and what the bridge expects by default.
pub const VENDOR_ID: u32 = 0x0055_5243;
/// Product code of the emulated drive.
pub const PRODUCT_CODE: u32 = 0x0000_0402;

/// 0x6007 abort connection option code written at boot: 1, fault signal.
pub const ABORT_CONNECTION_FAULT: i16 = 1;
/// 0x605A quick stop option code written at boot: 2, quick-stop ramp then Switch on disabled.
pub const QUICK_STOP_RAMP_THEN_DISABLE: i16 = 2;
/// 0x605E fault reaction option code written at boot: 2, quick-stop ramp.
pub const FAULT_REACTION_QUICK_STOP_RAMP: i16 = 2;
/// 0x6085 quick-stop deceleration written at boot, link side, rad/s² (converted to motor
/// counts/s² per joint).
pub const QUICK_STOP_DECEL_RAD_S2: f64 = 50.0;

/// What the selected controller needs from the drives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveSetup {
    /// Mode of operation (CST = 10 or CSP = 8).
    pub mode: i8,
    /// Joint-torque loop in the drive: (Kτ, Dτ in s) per joint, or off.
    pub torque_loop: Option<[(f64, f64); 6]>,
    /// Drive loop rate, Hz.
    pub loop_rate_hz: u32,
    /// The torque loop's τ̇ source (0x2010:6) and its filter cutoff or observer bandwidth,
    /// Hz (0x2010:5), written with the loop.
    pub tau_dot: (TauDotSource, f64),
    /// CSP position-loop gains (Kp, Kd) per joint.
    pub csp_gains: Option<[(f64, f64); 6]>,
    /// Composite (eq. 17) loop in the drive, CSP (`sp-drive`): (Kp, Kd on the link angle,
    /// nominal K) per joint, written to 0x2050 (Kτ, Dτ go to 0x2010 via `torque_loop`).
    pub composite: Option<[(f64, f64, f64); 6]>,
    /// The controller this setup is for (named in refusals), `None` for a setup made by hand.
    pub kind: Option<ControllerKind>,
}

impl DriveSetup {
    /// Plain CST without the drive's torque loop.
    pub fn cst() -> Self {
        Self {
            mode: ModeOfOperation::CST,
            torque_loop: None,
            loop_rate_hz: 4000,
            tau_dot: (TauDotSource::FilteredDifference, 500.0),
            csp_gains: None,
            composite: None,
            kind: None,
        }
    }

    /// The controller's name for messages.
    pub fn controller(&self) -> &'static str {
        self.kind.map_or("the drive setup", ControllerKind::name)
    }
}

/// One SDO step of a drive's boot.
#[derive(Debug, Clone, PartialEq)]
pub enum SdoStep {
    /// Read and check a value.
    Check {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// What is checked, for messages.
        what: &'static str,
        /// The check.
        check: Check,
    },
    /// Write a value.
    Write {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// Little-endian bytes.
        data: Vec<u8>,
    },
    /// Read back and compare with what was written.
    Verify {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// Expected bytes.
        data: Vec<u8>,
    },
}

impl SdoStep {
    /// The object (index, sub-index) the step reads or writes.
    pub fn object(&self) -> (u16, u8) {
        match self {
            SdoStep::Check { index, sub, .. }
            | SdoStep::Write { index, sub, .. }
            | SdoStep::Verify { index, sub, .. } => (*index, *sub),
        }
    }
}

/// A check on an uploaded value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Check {
    /// 0x1000: a CiA 402 device (low 16 bits = 0x0192).
    Profile402,
    /// The value (as u32 LE) equals this.
    Equals(u32),
    /// A unit of the drive (0x608F, 0x6091, 0x6075, 0x6076) equals what the config's `key`
    /// gives; a mismatch names both values.
    Config {
        /// The value the config gives.
        expected: u32,
        /// The config key it comes from (`encoder_counts`, `gear_ratio`, …).
        key: &'static str,
    },
    /// A ratio's numerator (0x6091:01 motor revolutions): any value but 0, which the next
    /// step, [`Check::Ratio`], divides by its own.
    Numerator,
    /// A ratio's denominator (0x6091:02 shaft revolutions): the value the step before read
    /// (its numerator) over this one equals `expected` within a relative 1e-9. The drive may
    /// give the ratio in any whole numbers (101/1, 202/2, 3636/36), so the quotient is
    /// compared, not the two numbers.
    Ratio {
        /// The ratio the config gives.
        expected: f64,
        /// The config key it comes from.
        key: &'static str,
    },
}

impl Check {
    /// Checks uploaded bytes; `previous` is the value the node's step before uploaded (for
    /// [`Check::Ratio`]); `Err` says what was found.
    pub fn check(&self, data: &[u8], previous: Option<u32>) -> Result<(), String> {
        let mut b = [0u8; 4];
        let n = data.len().min(4);
        b[..n].copy_from_slice(&data[..n]);
        let v = u32::from_le_bytes(b);
        match self {
            Check::Profile402 if v & 0xFFFF == PROFILE_402 => Ok(()),
            Check::Profile402 => Err(format!(
                "device type 0x{v:08X} is not a CiA 402 drive (low 16 bits must be 0x0192)"
            )),
            Check::Equals(e) if v == *e => Ok(()),
            Check::Equals(e) => Err(format!("expected 0x{e:08X}, found 0x{v:08X}")),
            Check::Config { expected, .. } if v == *expected => Ok(()),
            Check::Config { expected, key } => Err(format!(
                "the drive has {v}, the config's {key} gives {expected}: a configuration fault \
                 (fix the config or the drive)"
            )),
            Check::Numerator if v != 0 => Ok(()),
            Check::Numerator => Err("the drive has 0, which no ratio has as numerator".into()),
            Check::Ratio { expected, key } => match previous {
                Some(n) if v != 0 && n != 0 => {
                    let r = f64::from(n) / f64::from(v);
                    if ((r - expected) / expected).abs() <= 1e-9 {
                        Ok(())
                    } else {
                        Err(format!(
                            "the drive has {n}/{v} = {r}, the config's {key} gives {expected}: \
                             a configuration fault (fix the config or the drive)"
                        ))
                    }
                }
                Some(n) => Err(format!("the drive has {n}/{v}, which is no ratio")),
                None => Err("no numerator was read before the denominator".into()),
            },
        }
    }
}

fn w(index: u16, sub: u8, data: &[u8]) -> SdoStep {
    SdoStep::Write {
        index,
        sub,
        data: data.to_vec(),
    }
}

fn map_entry((index, sub, bits): (u16, u8, u8)) -> [u8; 4] {
    (((index as u32) << 16) | ((sub as u32) << 8) | bits as u32).to_le_bytes()
}

/// Writes that configure one PDO: invalidate, remap, type, (inhibit), (event timer), validate.
fn pdo_steps(
    comm: u16,
    mapping: u16,
    cob: u32,
    entries: &[(u16, u8, u8)],
    ttype: u8,
    inhibit: Option<u16>,
    event_timer_ms: Option<u16>,
) -> Vec<SdoStep> {
    let mut v = vec![
        w(comm, 1, &(cob | 0x8000_0000).to_le_bytes()),
        w(mapping, 0, &[0]),
    ];
    for (i, e) in entries.iter().enumerate() {
        v.push(w(mapping, i as u8 + 1, &map_entry(*e)));
    }
    v.push(w(mapping, 0, &[entries.len() as u8]));
    v.push(w(comm, 2, &[ttype]));
    if let Some(t) = inhibit {
        v.push(w(comm, 3, &t.to_le_bytes()));
    }
    if let Some(t) = event_timer_ms {
        v.push(w(comm, 5, &t.to_le_bytes()));
    }
    v.push(w(comm, 1, &cob.to_le_bytes()));
    v
}

/// The boot plan of joint `j` (0-based) on urcan's own drive: checks, writes in CiA 301 order,
/// then read-back of the final value of every object written. A drive described by another
/// EDS gets [`plan_steps`] checked against it ([`super::drive_profile`]).
pub fn plan(cfg: &Config, j: usize, setup: &DriveSetup) -> Vec<SdoStep> {
    let identity = [
        (1, "vendor id", VENDOR_ID),
        (2, "product code", PRODUCT_CODE),
    ];
    let layout = CycleLayout::urcan(setup.mode == ModeOfOperation::CSP);
    with_read_back(plan_steps(cfg, j, setup, &layout, &identity))
}

/// Appends the read-back of the final value of every object `steps` write.
pub fn with_read_back(mut v: Vec<SdoStep>) -> Vec<SdoStep> {
    let mut finals: Vec<(u16, u8, Vec<u8>)> = Vec::new();
    for s in &v {
        if let SdoStep::Write { index, sub, data } = s {
            match finals.iter_mut().find(|(i, s2, _)| i == index && s2 == sub) {
                Some(f) => f.2 = data.clone(),
                None => finals.push((*index, *sub, data.clone())),
            }
        }
    }
    v.extend(
        finals
            .into_iter()
            .map(|(index, sub, data)| SdoStep::Verify { index, sub, data }),
    );
    v
}

/// Everything urcan would check and write on joint `j`'s drive for `setup` with the cyclic
/// `layout`, before any read-back: the device type, the `identity` checks (0x1018 sub, what,
/// value), the mode, the PDOs, heartbeats, limits, fault reactions and the drive loops.
pub fn plan_steps(
    cfg: &Config,
    j: usize,
    setup: &DriveSetup,
    layout: &CycleLayout,
    identity: &[(u8, &'static str, u32)],
) -> Vec<SdoStep> {
    let joint = &cfg.joints[j];
    let n = joint.node_id as u32;
    let b = &cfg.bus;
    let mut v = vec![SdoStep::Check {
        index: 0x1000,
        sub: 0,
        what: "device type",
        check: Check::Profile402,
    }];
    for &(sub, what, value) in identity {
        v.push(SdoStep::Check {
            index: 0x1018,
            sub,
            what,
            check: Check::Equals(value),
        });
    }
    v.push(w(0x6060, 0, &[setup.mode as u8]));
    if layout.rx.pdo == 2 {
        // One RPDO per drive: controlword and targets together in RPDO2; RPDO1 off.
        v.push(w(0x1400, 1, &(0x8000_0200 + n).to_le_bytes()));
        v.extend(pdo_steps(
            0x1401,
            0x1601,
            0x300 + n,
            &layout.rx_entries,
            1,
            None,
            None,
        ));
    } else {
        v.extend(pdo_steps(
            0x1400,
            0x1600,
            0x200 + n,
            &layout.rx_entries,
            1,
            None,
            None,
        ));
    }
    // TPDOs: bit 30 (no RTR) set.
    v.extend(pdo_steps(
        0x1800,
        0x1A00,
        0x4000_0180 + n,
        &layout.tx_entries,
        1,
        None,
        None,
    ));
    v.extend(pdo_steps(
        0x1801,
        0x1A01,
        0x4000_0280 + n,
        &layout.status_entries,
        255,
        Some(b.tpdo2_inhibit_100us),
        // Statusword at least every event-timer period (0 = on change only): a lost TPDO2
        // is repaired by the next one, not by an enable timeout.
        Some(b.tpdo2_event_timer_ms),
    ));
    v.push(w(0x1017, 0, &b.drive_heartbeat_ms.to_le_bytes()));
    let consumer_ms = (b.master_heartbeat_ms as f64 * b.heartbeat_timeout_factor)
        .round()
        .min(65535.0) as u32;
    v.push(w(
        0x1016,
        1,
        &(((b.master_node_id as u32) << 16) | consumer_ms).to_le_bytes(),
    ));
    let scaling = DriveScaling::of_joint(joint);
    v.push(w(
        0x6072,
        0,
        &scaling
            .max_torque_permille(joint.torque_limit)
            .to_le_bytes(),
    ));
    v.push(w(0x1006, 0, &b.sync_period_us.to_le_bytes()));
    // Fault reactions (CiA 402): a lost master heartbeat is a fault (0x6007 = 1), whose
    // reaction (0x605E) and a quick stop (0x605A, then Switch on disabled) both use the
    // quick-stop ramp, 0x6085.
    v.push(w(0x6007, 0, &ABORT_CONNECTION_FAULT.to_le_bytes()));
    v.push(w(0x605A, 0, &QUICK_STOP_RAMP_THEN_DISABLE.to_le_bytes()));
    v.push(w(0x605E, 0, &FAULT_REACTION_QUICK_STOP_RAMP.to_le_bytes()));
    v.push(w(
        0x6085,
        0,
        &scaling
            .alpha_to_counts_per_s2(QUICK_STOP_DECEL_RAD_S2)
            .to_le_bytes(),
    ));
    match setup.torque_loop {
        Some(g) => {
            let (kt, dt) = g[j];
            v.push(w(TORQUE_LOOP, 2, &(kt as f32).to_le_bytes()));
            v.push(w(TORQUE_LOOP, 3, &(dt as f32).to_le_bytes()));
            v.push(w(TORQUE_LOOP, 4, &setup.loop_rate_hz.to_le_bytes()));
            let (source, hz) = setup.tau_dot;
            v.push(w(TORQUE_LOOP, 5, &(hz as f32).to_le_bytes()));
            v.push(w(TORQUE_LOOP, 6, &[source.code()]));
            v.push(w(TORQUE_LOOP, 1, &[1]));
        }
        None => {
            v.push(w(TORQUE_LOOP, 1, &[0]));
            // Another tick than the drive's default is the tick of its other loops (CSP).
            if setup.loop_rate_hz != DriveSetup::cst().loop_rate_hz {
                v.push(w(TORQUE_LOOP, 4, &setup.loop_rate_hz.to_le_bytes()));
            }
        }
    }
    if let Some(g) = setup.csp_gains {
        let (kp, kd) = g[j];
        v.push(w(CSP_GAINS, 1, &(kp as f32).to_le_bytes()));
        v.push(w(CSP_GAINS, 2, &(kd as f32).to_le_bytes()));
    }
    match setup.composite {
        Some(g) => {
            let (kp, kd, k) = g[j];
            v.push(w(COMPOSITE_LOOP, 2, &(kp as f32).to_le_bytes()));
            v.push(w(COMPOSITE_LOOP, 3, &(kd as f32).to_le_bytes()));
            v.push(w(COMPOSITE_LOOP, 4, &(k as f32).to_le_bytes()));
            v.push(w(COMPOSITE_LOOP, 1, &[1]));
        }
        None => v.push(w(COMPOSITE_LOOP, 1, &[0])),
    }
    v.extend(super::plan_safety::safety_steps(cfg, j, setup));
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup_of(cfg: &Config, kind: ControllerKind) -> DriveSetup {
        use crate::bridge::master::CycleController;
        crate::bridge::motion::Motion::new(cfg, kind, crate::control::Program::Hold).setup()
    }

    #[test]
    fn plan_follows_cia301_order_and_verifies_everything() {
        let cfg = Config::preset("ur5").unwrap();
        let p = plan(&cfg, 2, &DriveSetup::cst());
        let writes: Vec<(u16, u8, Vec<u8>)> = p
            .iter()
            .filter_map(|s| match s {
                SdoStep::Write { index, sub, data } => Some((*index, *sub, data.clone())),
                _ => None,
            })
            .collect();
        // RPDO1 of node 3: invalidate 0x80000203, count 0, entries, count 2, type 1, validate.
        let r: Vec<_> = writes
            .iter()
            .filter(|w| w.0 == 0x1400 || w.0 == 0x1600)
            .collect();
        assert_eq!(r[0], &(0x1400, 1, vec![0x03, 0x02, 0x00, 0x80]));
        assert_eq!(r[1], &(0x1600, 0, vec![0]));
        assert_eq!(r[2], &(0x1600, 1, vec![0x10, 0x00, 0x40, 0x60]));
        assert_eq!(r[3], &(0x1600, 2, vec![0x10, 0x00, 0x71, 0x60]));
        assert_eq!(r[4], &(0x1600, 0, vec![2]));
        assert_eq!(r[5], &(0x1400, 2, vec![1]));
        assert_eq!(r[6], &(0x1400, 1, vec![0x03, 0x02, 0x00, 0x00]));
        // Mode CST.
        assert!(writes.contains(&(0x6060, 0, vec![10])));
        // Heartbeat consumer: master 127, 3 × 100 ms.
        assert!(writes.contains(&(0x1016, 1, (((127u32) << 16) | 300).to_le_bytes().to_vec())));
        // Fault reactions: 0x6007 fault signal, 0x605A/0x605E quick-stop ramp, 0x6085 set.
        assert!(writes.contains(&(0x6007, 0, vec![1, 0])));
        assert!(writes.contains(&(0x605A, 0, vec![2, 0])));
        assert!(writes.contains(&(0x605E, 0, vec![2, 0])));
        let j = &cfg.joints[2];
        let decel = DriveScaling::of_joint(j).alpha_to_counts_per_s2(QUICK_STOP_DECEL_RAD_S2);
        assert!(decel > 0);
        assert!(writes.contains(&(0x6085, 0, decel.to_le_bytes().to_vec())));
        for (i, s) in [(0x6007u16, 0u8), (0x605A, 0), (0x605E, 0), (0x6085, 0)] {
            assert!(
                p.iter().any(|st| matches!(st, SdoStep::Verify { index, sub, .. } if *index == i && *sub == s)),
                "0x{i:04X} is not read back"
            );
        }
        // Every written object is verified with its final value.
        let verifies = p
            .iter()
            .filter(|s| matches!(s, SdoStep::Verify { .. }))
            .count();
        let mut distinct: Vec<(u16, u8)> = writes.iter().map(|w| (w.0, w.1)).collect();
        distinct.sort();
        distinct.dedup();
        assert_eq!(verifies, distinct.len());
        assert!(p.contains(&SdoStep::Verify {
            index: 0x1600,
            sub: 0,
            data: vec![2]
        }));
    }

    #[test]
    fn sp_drive_writes_and_reads_back_the_composite_loop() {
        let cfg = Config::preset("ur5").unwrap();
        let mut setup = DriveSetup::cst();
        setup.mode = ModeOfOperation::CSP;
        setup.torque_loop = Some([(2.0, 0.004); 6]);
        setup.composite = Some([(5000.0, 40.0, 5e4); 6]);
        let p = plan(&cfg, 1, &setup);
        let f = |x: f64| (x as f32).to_le_bytes().to_vec();
        for (sub, data) in [(1u8, vec![1u8]), (2, f(5000.0)), (3, f(40.0)), (4, f(5e4))] {
            let w = SdoStep::Write {
                index: COMPOSITE_LOOP,
                sub,
                data: data.clone(),
            };
            let v = SdoStep::Verify {
                index: COMPOSITE_LOOP,
                sub,
                data,
            };
            let (iw, iv) = (
                p.iter().position(|s| *s == w).expect("written"),
                p.iter().position(|s| *s == v).expect("read back"),
            );
            assert!(iw < iv);
        }
        // Kτ, Dτ of the fast part go to the torque loop, as for `sp`.
        assert!(p.contains(&SdoStep::Verify {
            index: TORQUE_LOOP,
            sub: 2,
            data: f(2.0)
        }));
        // Without it the loop is switched off explicitly (a drive keeps its last setting).
        assert!(plan(&cfg, 1, &DriveSetup::cst()).contains(&SdoStep::Write {
            index: COMPOSITE_LOOP,
            sub: 1,
            data: vec![0]
        }));
    }

    #[test]
    fn the_torque_loop_options_are_written_and_read_back() {
        // Rate, τ̇ estimate and its bandwidth travel with the loop (0x2010:4–6), from the
        // config's [control.torque_loop] through the controller's drive setup.
        let mut cfg = Config::preset("ur5").unwrap();
        cfg.control.torque_loop = crate::config::control::TorqueLoopOptions {
            rate_hz: 10000,
            tau_dot: TauDotSource::ObserverPredicted,
            tau_dot_hz: 800.0,
        };
        let setup = setup_of(&cfg, ControllerKind::SpDrive);
        assert_eq!(setup.loop_rate_hz, 10000);
        let p = plan(&cfg, 0, &setup);
        for (sub, data) in [
            (4u8, 10000u32.to_le_bytes().to_vec()),
            (5, 800.0f32.to_le_bytes().to_vec()),
            (6, vec![2u8]),
        ] {
            let w = SdoStep::Write {
                index: TORQUE_LOOP,
                sub,
                data: data.clone(),
            };
            let v = SdoStep::Verify {
                index: TORQUE_LOOP,
                sub,
                data,
            };
            let iw = p.iter().position(|s| *s == w).expect("written");
            let iv = p.iter().position(|s| *s == v).expect("read back");
            assert!(iw < iv);
        }
        // pd-drive has no torque loop: it is switched off, and only the rate (its CSP loop's
        // tick) is written besides.
        let pd = plan(&cfg, 0, &setup_of(&cfg, ControllerKind::PdDrive));
        let subs: Vec<u8> = pd
            .iter()
            .filter_map(|s| match s {
                SdoStep::Write {
                    index: TORQUE_LOOP,
                    sub,
                    ..
                } => Some(*sub),
                _ => None,
            })
            .collect();
        assert_eq!(subs, vec![1, 4]);
        cfg.control.torque_loop.rate_hz = 4000;
        let pd = plan(&cfg, 0, &setup_of(&cfg, ControllerKind::PdDrive));
        assert!(!pd
            .iter()
            .any(|s| matches!(s, SdoStep::Write { index: TORQUE_LOOP, sub, .. } if *sub != 1)));
    }

    #[test]
    fn checks_explain_mismatch() {
        assert!(Check::Profile402
            .check(&0x0002_0192u32.to_le_bytes(), None)
            .is_ok());
        let e = Check::Profile402
            .check(&0x0000_0191u32.to_le_bytes(), None)
            .unwrap_err();
        assert!(e.contains("0x00000191") && e.contains("402"));
        assert!(Check::Equals(5)
            .check(&[6, 0, 0, 0], None)
            .unwrap_err()
            .contains("expected 0x00000005"));
    }
}
