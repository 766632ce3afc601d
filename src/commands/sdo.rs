//! `urcan sdo`: read or write one object of a node over SDO, on a CAN interface. A small tool
//! for people (like `cansend`, but speaking the protocol) and the second process of the
//! cross-process SDO tests.

use super::CommandError;
use crate::bus::{Bus, BusErrorKind};
use crate::canopen::sdo::client::{ClientConfig, ClientStep, Outcome, SdoClient};
use crate::canopen::{CanFrame, Micros, Monotonic};
use crate::driver::{drive, Clock, Peer, Service};

/// `IIII:SS` or `0xIIII:SS` (hex) → (index, sub).
pub fn parse_mux(s: &str) -> Result<(u16, u8), CommandError> {
    let (i, sub) = s.split_once(':').unwrap_or((s, "0"));
    let i = u16::from_str_radix(i.trim_start_matches("0x"), 16).map_err(|e| {
        CommandError(format!(
            "object index '{i}': {e} (expected hex, e.g. 0x1018)"
        ))
    })?;
    let sub = u8::from_str_radix(sub.trim_start_matches("0x"), 16)
        .map_err(|e| CommandError(format!("sub-index '{sub}': {e} (expected hex, e.g. 01)")))?;
    Ok((i, sub))
}

/// A value to write: `u8:5`, `i16:-3`, `u32:0x1234`, `f32:1.5`, `str:text`, `hex:0A0B0C`.
pub fn parse_value(s: &str) -> Result<Vec<u8>, CommandError> {
    let (ty, v) = s.split_once(':').ok_or_else(|| {
        CommandError(format!(
            "value '{s}': expected TYPE:VALUE, e.g. u16:15, f32:0.5, str:abc, hex:0102"
        ))
    })?;
    let int = |v: &str| -> Result<i128, CommandError> {
        let r = if let Some(h) = v.strip_prefix("0x") {
            i128::from_str_radix(h, 16)
        } else {
            v.parse::<i128>()
        };
        r.map_err(|e| CommandError(format!("value '{v}': {e}")))
    };
    let fit = |x: i128, lo: i128, hi: i128| -> Result<i128, CommandError> {
        if (lo..=hi).contains(&x) {
            Ok(x)
        } else {
            Err(CommandError(format!(
                "value {x} does not fit {ty} ({lo}..={hi})"
            )))
        }
    };
    Ok(match ty {
        "u8" => vec![fit(int(v)?, 0, 255)? as u8],
        "i8" => vec![fit(int(v)?, -128, 127)? as i8 as u8],
        "u16" => (fit(int(v)?, 0, 65535)? as u16).to_le_bytes().to_vec(),
        "i16" => (fit(int(v)?, -32768, 32767)? as i16).to_le_bytes().to_vec(),
        "u32" => (fit(int(v)?, 0, u32::MAX as i128)? as u32)
            .to_le_bytes()
            .to_vec(),
        "i32" => (fit(int(v)?, i32::MIN as i128, i32::MAX as i128)? as i32)
            .to_le_bytes()
            .to_vec(),
        "f32" => v
            .parse::<f32>()
            .map_err(|e| CommandError(format!("value '{v}': {e}")))?
            .to_le_bytes()
            .to_vec(),
        "str" => v.as_bytes().to_vec(),
        "hex" => (0..v.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(v.get(i..i + 2).unwrap_or("?"), 16))
            .collect::<Result<_, _>>()
            .map_err(|e| CommandError(format!("hex value '{v}': {e}")))?,
        other => {
            return Err(CommandError(format!(
                "unknown type '{other}': use u8 i8 u16 i16 u32 i32 f32 str hex"
            )))
        }
    })
}

/// Runs one transfer against `node` on `bus`; returns the uploaded bytes (empty for a write).
/// The client runs on the generic tokio driver ([`crate::driver::drive`], wall clock) until
/// the transfer completes, is aborted or times out (the client's own timeout).
pub async fn transfer(
    bus: &Bus,
    node: u8,
    index: u16,
    sub: u8,
    write: Option<Vec<u8>>,
    block: bool,
    timeout_ms: u32,
) -> Result<Vec<u8>, CommandError> {
    let mut t = Transfer {
        client: SdoClient::with_config(ClientConfig {
            timeout: timeout_ms as Micros * 1000,
            ..ClientConfig::default()
        }),
        request: Some(Request {
            node,
            index,
            sub,
            write,
            block,
        }),
        result: None,
    };
    let mut clock = Clock::wall();
    drive(&mut t, bus, &mut clock, std::future::pending(), None)
        .await
        .map_err(CommandError::msg)?;
    t.result
        .unwrap_or_else(|| Err(CommandError::msg("the transfer ended without a result")))
}

/// One SDO transfer as a peer of the tokio driver: the sans-IO client, the request it starts
/// with, and its outcome, which ends the run.
struct Transfer {
    client: SdoClient,
    /// What to transfer; taken by `start`.
    request: Option<Request>,
    result: Option<Result<Vec<u8>, CommandError>>,
}

/// The transfer `urcan sdo` was asked for.
struct Request {
    node: u8,
    index: u16,
    sub: u8,
    /// The data of a write; `None` reads.
    write: Option<Vec<u8>>,
    /// Block transfer instead of expedited/segmented.
    block: bool,
}

impl Transfer {
    fn step(&mut self, step: ClientStep, out: &mut Vec<CanFrame>) {
        out.extend(step.frames);
        if let Some(c) = step.completions.into_iter().next() {
            self.result = Some(match c.result {
                Ok(Outcome::Upload(d)) => Ok(d),
                Ok(Outcome::Download) => Ok(Vec::new()),
                Err(e) => Err(CommandError::msg(e)),
            });
        }
    }
}

impl Peer for Transfer {
    fn handle_into(&mut self, frame: &CanFrame, now: Monotonic, out: &mut Vec<CanFrame>) {
        let step = self.client.handle(frame, now);
        self.step(step, out);
    }
    fn poll_into(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        let step = self.client.poll(now);
        self.step(step, out);
    }
    fn next_deadline(&self) -> Option<Monotonic> {
        self.client.next_deadline()
    }
    fn bus_condition(&mut self, kind: &BusErrorKind, _now: Monotonic) {
        tracing::warn!("bus error: {kind}");
    }
    /// A request that could not be sent will not be answered: the transfer has failed.
    fn send_failed(&mut self, frame: &CanFrame, _now: Monotonic) {
        self.result.get_or_insert_with(|| {
            Err(CommandError(format!(
                "sending {frame} failed: the transmit queue stayed full (bus saturated, or no \
                 other node acknowledging)"
            )))
        });
    }
    fn finished(&self) -> bool {
        self.result.is_some()
    }
}

impl Service for Transfer {
    type Input = std::convert::Infallible;

    fn start(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        let Some(Request {
            node,
            index,
            sub,
            write,
            block,
        }) = self.request.take()
        else {
            return;
        };
        let first = match (&write, block) {
            (Some(d), false) => self.client.start_download(node, index, sub, d, now),
            (Some(d), true) => self.client.start_block_download(node, index, sub, d, now),
            (None, false) => self.client.start_upload(node, index, sub, now),
            (None, true) => self.client.start_block_upload(node, index, sub, now),
        };
        match first {
            Ok(f) => out.push(f),
            Err(e) => self.result = Some(Err(CommandError::msg(e))),
        }
    }

    /// `urcan sdo` has no stop of its own (the transfer times out); Ctrl-C ends the process.
    fn stop(&mut self, _now: Monotonic, _out: &mut Vec<CanFrame>) {
        self.result
            .get_or_insert_with(|| Err(CommandError::msg("stopped")));
    }
}

/// Formats uploaded bytes for people: hex, and as integers/text where the length suggests it.
pub fn format_bytes(d: &[u8]) -> String {
    let hex: String = d.iter().map(|b| format!("{b:02X}")).collect();
    let mut s = format!("hex {hex}");
    match d.len() {
        1 => s += &format!(", u8 {}, i8 {}", d[0], d[0] as i8),
        2 => {
            s += &format!(
                ", u16 {}, i16 {}",
                u16::from_le_bytes([d[0], d[1]]),
                i16::from_le_bytes([d[0], d[1]])
            )
        }
        4 => {
            let b = [d[0], d[1], d[2], d[3]];
            s += &format!(
                ", u32 {} (0x{:08X}), i32 {}, f32 {}",
                u32::from_le_bytes(b),
                u32::from_le_bytes(b),
                i32::from_le_bytes(b),
                f32::from_le_bytes(b)
            );
        }
        _ => {}
    }
    if d.len() > 1 && d.iter().all(|b| b.is_ascii_graphic() || *b == b' ') {
        s += &format!(", text \"{}\"", String::from_utf8_lossy(d));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_mux_and_values() {
        assert_eq!(parse_mux("0x1018:01").unwrap(), (0x1018, 1));
        assert_eq!(parse_mux("6040").unwrap(), (0x6040, 0));
        assert!(parse_mux("zz:1").unwrap_err().0.contains("zz"));
        assert_eq!(parse_value("u16:15").unwrap(), vec![15, 0]);
        assert_eq!(parse_value("i16:-2").unwrap(), vec![0xFE, 0xFF]);
        assert_eq!(
            parse_value("u32:0x80000181").unwrap(),
            vec![0x81, 0x01, 0x00, 0x80]
        );
        assert_eq!(parse_value("hex:0A0b").unwrap(), vec![10, 11]);
        assert!(parse_value("u8:300")
            .unwrap_err()
            .0
            .contains("does not fit"));
        assert!(parse_value("q:1").unwrap_err().0.contains("unknown type"));
        assert!(format_bytes(b"urcan joint").contains("text \"urcan joint\""));
    }
}
