//! `urcan sdo`: read or write one object of a node over SDO, on a CAN interface. A small tool
//! for people (like `cansend`, but speaking the protocol) and the second process of the
//! cross-process SDO tests.

use super::CommandError;
use crate::bus::{Bus, BusEvent};
use crate::canopen::sdo::client::{ClientConfig, Outcome, SdoClient};
use crate::canopen::{CanFrame, Micros, Monotonic};
use std::time::{Duration, Instant};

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
pub async fn transfer(
    bus: &Bus,
    node: u8,
    index: u16,
    sub: u8,
    write: Option<Vec<u8>>,
    block: bool,
    timeout_ms: u32,
) -> Result<Vec<u8>, CommandError> {
    let epoch = Instant::now();
    let now = || Monotonic::from_micros(epoch.elapsed().as_micros() as u64);
    let mut client = SdoClient::with_config(ClientConfig {
        timeout: timeout_ms as Micros * 1000,
        ..ClientConfig::default()
    });
    let first: CanFrame = match (&write, block) {
        (Some(d), false) => client.start_download(node, index, sub, d, now()),
        (Some(d), true) => client.start_block_download(node, index, sub, d, now()),
        (None, false) => client.start_upload(node, index, sub, now()),
        (None, true) => client.start_block_upload(node, index, sub, now()),
    }
    .map_err(CommandError::msg)?;
    bus.send(&first).await.map_err(CommandError::msg)?;
    loop {
        let deadline = client.next_deadline().unwrap_or(now() + 1_000_000);
        let wait = Duration::from_micros(deadline.saturating_since(now()));
        let step = match tokio::time::timeout(wait, bus.recv()).await {
            Ok(Ok(BusEvent::Frame { frame, .. })) => client.handle(&frame, now()),
            Ok(Ok(BusEvent::Error(e))) => {
                tracing::warn!("bus error: {e}");
                continue;
            }
            Ok(Err(e)) => return Err(CommandError::msg(e)),
            Err(_) => client.poll(now()),
        };
        for f in &step.frames {
            bus.send(f).await.map_err(CommandError::msg)?;
        }
        if let Some(c) = step.completions.into_iter().next() {
            return match c.result {
                Ok(Outcome::Upload(d)) => Ok(d),
                Ok(Outcome::Download) => Ok(Vec::new()),
                Err(e) => Err(CommandError::msg(e)),
            };
        }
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
