//! `urcan decode`: candump output (default or `-L` format) on stdin → each frame's CANopen
//! meaning, PDOs of the default mapping in physical units of the configured drives.

use super::CommandError;
use crate::bridge::pdo_map::{Tpdo1, Tpdo2};
use crate::bus::candump::{CandumpReader, LogContent};
use crate::canopen::cia402::word::DriveState;
use crate::canopen::decode::{decode_any, Decoded};
use crate::canopen::sdo::codec::{Request, Response};
use crate::canopen::CanFrame;
use crate::config::Config;
use crate::units::DriveScaling;
use std::io::{BufRead, Write};

/// Meaning of one frame, in words.
pub fn describe(cfg: &Config, frame: &CanFrame) -> String {
    let joint = |node: u8| cfg.joints.iter().position(|j| j.node_id == node);
    match decode_any(frame) {
        Err(e) => format!("MALFORMED: {e}"),
        Ok(Decoded::Nmt(c)) => match c.target {
            Some(n) => format!("NMT {:?} -> node {}", c.kind, n.get()),
            None => format!("NMT {:?} -> all nodes", c.kind),
        },
        Ok(Decoded::Sync(s)) => match s.counter {
            Some(c) => format!("SYNC counter {c}"),
            None => "SYNC".to_string(),
        },
        Ok(Decoded::Heartbeat(h)) => format!("heartbeat node {}: {:?}", h.node.get(), h.state),
        Ok(Decoded::Emcy(n, e)) => format!(
            "EMCY node {}: 0x{:04X} {} (error register 0x{:02X})",
            n.get(),
            e.code,
            e.description(),
            e.register
        ),
        Ok(Decoded::Time(_)) => "TIME".to_string(),
        Ok(Decoded::SdoRx(n, f)) => match Request::decode(f.data()) {
            Ok(r) => format!("SDO request to node {}: {}", n.get(), sdo_request(&r)),
            Err(e) => format!("SDO request to node {}: MALFORMED ({e})", n.get()),
        },
        Ok(Decoded::SdoTx(n, f)) => match Response::decode(f.data()) {
            Ok(r) => format!("SDO response from node {}: {}", n.get(), sdo_response(&r)),
            Err(e) => format!("SDO response from node {}: MALFORMED ({e})", n.get()),
        },
        Ok(Decoded::Tpdo(1, n, f)) => match (joint(n.get()), Tpdo1::decode(n.get(), &f)) {
            (Some(j), Ok(t)) => {
                let s = DriveScaling::of_joint(&cfg.joints[j]);
                let isq = s.permille_to_current(t.current);
                format!(
                    "TPDO1 J{} (node {}): motor angle {:.6} rad (link units), isq {:.3} A (tau_m {:.4} N*m), joint torque {:.2} N*m",
                    j + 1,
                    n.get(),
                    s.counts_to_theta(t.position),
                    isq,
                    s.motor.motor_torque(isq),
                    DriveScaling::sensor_to_joint_torque(t.joint_torque)
                )
            }
            (None, _) => format!("TPDO1 from unknown node {}", n.get()),
            (_, Err(e)) => format!("MALFORMED: {e}"),
        },
        Ok(Decoded::Tpdo(2, n, f)) => match Tpdo2::decode(n.get(), &f) {
            Ok(t) => format!(
                "TPDO2 node {}: statusword 0x{:04X} ({}), mode {}, error code 0x{:04X}",
                n.get(),
                t.statusword,
                DriveState::from_statusword(t.statusword)
                    .map_or("undefined".into(), |s| format!("{s:?}")),
                t.mode,
                t.error_code
            ),
            Err(e) => format!("MALFORMED: {e}"),
        },
        Ok(Decoded::Rpdo(1, n, f)) => match joint(n.get()) {
            Some(j) if f.len() == 4 => {
                let d = f.data();
                let s = DriveScaling::of_joint(&cfg.joints[j]);
                let pm = i16::from_le_bytes([d[2], d[3]]);
                format!(
                    "RPDO1 J{} (node {}): controlword 0x{:04X}, target torque {} permille = {:.2} N*m link side",
                    j + 1,
                    n.get(),
                    u16::from_le_bytes([d[0], d[1]]),
                    pm,
                    s.permille_to_link_torque(pm)
                )
            }
            Some(_) => format!(
                "MALFORMED: RPDO1 to node {}: expected 4 data bytes, got {}",
                n.get(),
                f.len()
            ),
            None => format!("RPDO1 to unknown node {}", n.get()),
        },
        Ok(Decoded::Tpdo(k, n, f)) => format!(
            "TPDO{k} node {} (not in the default mapping): {:02X?}",
            n.get(),
            f.data()
        ),
        Ok(Decoded::Rpdo(k, n, f)) => format!(
            "RPDO{k} node {} (not in the default mapping): {:02X?}",
            n.get(),
            f.data()
        ),
        Ok(Decoded::Lss(l)) => l.to_string(),
        Ok(Decoded::Unknown(f)) => format!("not a pre-defined CANopen COB-ID: {f}"),
    }
}

fn sdo_request(r: &Request) -> String {
    match r {
        Request::InitiateUpload { mux } => format!("read {mux}"),
        Request::InitiateDownload { mux, data } => match data.expedited_bytes() {
            Some(b) => format!("write {mux} = {} ({b:02X?})", le_value(b)),
            None => format!("write {mux} (segmented, {data:?})"),
        },
        Request::Abort { mux, code } => format!("abort {mux}: {code}"),
        other => format!("{other:?}"),
    }
}

fn sdo_response(r: &Response) -> String {
    match r {
        Response::InitiateUpload { mux, data } => match data.expedited_bytes() {
            Some(b) => format!("{mux} = {} ({b:02X?})", le_value(b)),
            None => format!("{mux}: segmented upload follows ({data:?})"),
        },
        Response::InitiateDownload { mux } => format!("write {mux} accepted"),
        Response::Abort { mux, code } => format!("ABORT {mux}: {code}"),
        other => format!("{other:?}"),
    }
}

fn le_value(b: &[u8]) -> String {
    let mut v = [0u8; 8];
    v[..b.len().min(8)].copy_from_slice(&b[..b.len().min(8)]);
    let u = u64::from_le_bytes(v);
    format!("{u} (0x{u:X})")
}

/// Decodes a whole log; malformed lines are reported in place, and make the command fail at
/// the end so a script notices.
pub fn run(cfg: &Config, input: &mut dyn BufRead, out: &mut dyn Write) -> Result<(), CommandError> {
    let mut bad = 0usize;
    for item in CandumpReader::new(input) {
        match item {
            Ok(line) => {
                let ts = line.timestamp_us.map_or(String::new(), |t| {
                    format!("({}.{:06}) ", t / 1_000_000, t % 1_000_000)
                });
                match line.content {
                    LogContent::Frame(f) => {
                        let text = describe(cfg, &f);
                        if text.starts_with("MALFORMED") {
                            bad += 1;
                        }
                        writeln!(out, "{ts}{} {f}  {text}", line.interface)?;
                    }
                    LogContent::Unsupported { kind, text } => writeln!(
                        out,
                        "{ts}{} {text}  not a CANopen base frame ({kind:?})",
                        line.interface
                    )?,
                    LogContent::Error(e) => {
                        writeln!(out, "{ts}{} error frame: {e:?}", line.interface)?
                    }
                }
            }
            Err(e) => {
                bad += 1;
                writeln!(out, "unreadable line: {e}")?;
            }
        }
    }
    if bad > 0 {
        return Err(CommandError(format!("{bad} malformed line(s) or frame(s)")));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decodes_a_session() {
        let cfg = Config::preset("ur5").unwrap();
        let log = "(1.000000) vcan0 000#8200\n\
                   (1.000100) vcan0 701#00\n\
                   (1.000200) vcan0 601#4000100000000000\n\
                   (1.000300) vcan0 581#4300100092010200\n\
                   (1.000400) vcan0 080#\n\
                   (1.000500) vcan0 181#0000000000000000\n\
                   (1.000600) vcan0 201#0F00E803\n\
                   (1.000700) vcan0 081#1023000000000000\n\
                   (1.000800) vcan0 581#8040600002000106\n\
                   (1.000900) vcan0 7E5#5100000000800000\n\
                   (1.001000) vcan0 7E4#4F00000000000000\n\
                   (1.001100) vcan0 7E4#1101000000000000\n";
        let mut out = Vec::new();
        run(&cfg, &mut log.as_bytes(), &mut out).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(
            text.contains("NMT ResetCommunication -> all nodes"),
            "{text}"
        );
        assert!(text.contains("heartbeat node 1: BootUp"), "{text}");
        assert!(text.contains("read 0x1000:00"), "{text}");
        assert!(text.contains("0x1000:00 = 131474 (0x20192)"), "{text}");
        assert!(text.contains("SYNC"), "{text}");
        assert!(text.contains("TPDO1 J1"), "{text}");
        assert!(
            text.contains("target torque 1000 permille = 72.72 N*m"),
            "{text}"
        );
        assert!(text.contains("EMCY node 1: 0x2310"), "{text}");
        assert!(text.contains("ABORT 0x6040:00: 0x06010002"), "{text}");
        assert!(
            text.contains("LSS master: fastscan: reset, any non-configured slave?"),
            "{text}"
        );
        assert!(
            text.contains("LSS slave: identify slave (a slave matches)"),
            "{text}"
        );
        assert!(
            text.contains("LSS slave: configure node-ID: node-ID out of range"),
            "{text}"
        );
    }

    #[test]
    fn malformed_frames_fail_the_command() {
        let cfg = Config::preset("ur5").unwrap();
        let mut out = Vec::new();
        let e = run(
            &cfg,
            &mut "vcan0  181   [4]  01 02 03 04\nthis is not candump\n".as_bytes(),
            &mut out,
        )
        .unwrap_err();
        assert!(e.0.contains("2 malformed"), "{}", e.0);
        let text = String::from_utf8(out).unwrap();
        assert!(text.contains("expected 8 data bytes, got 4"), "{text}");
    }
}
