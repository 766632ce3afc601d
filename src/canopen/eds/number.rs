//! Values as CiA 306 writes them: integers in decimal, `0x` hex or leading-`0` octal, with
//! `$NODEID+…` / `…+$NODEID`; reals; strings; hex octets. Resolved into urcan's
//! [`Value`] for the entry's data type, with the type's range checked.

use crate::canopen::od::Value;

/// What a CiA 301 data type code is, as far as a value is concerned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// BOOLEAN.
    Bool,
    /// A signed integer of this many bits.
    Signed(u32),
    /// An unsigned integer of this many bits.
    Unsigned(u32),
    /// REAL32.
    Real32,
    /// REAL64.
    Real64,
    /// VISIBLE_STRING.
    Visible,
    /// OCTET_STRING.
    Octets,
    /// UNICODE_STRING.
    Unicode,
    /// DOMAIN.
    Domain,
    /// TIME_OF_DAY / TIME_DIFFERENCE (48-bit structures).
    Time,
    /// A complex or manufacturer-defined type (0x0020..): no value of its own.
    Other,
}

/// The kind and CiA 301 name of a data type code.
pub fn kind(code: u16) -> (Kind, &'static str) {
    match code {
        0x0001 => (Kind::Bool, "BOOLEAN"),
        0x0002 => (Kind::Signed(8), "INTEGER8"),
        0x0003 => (Kind::Signed(16), "INTEGER16"),
        0x0004 => (Kind::Signed(32), "INTEGER32"),
        0x0005 => (Kind::Unsigned(8), "UNSIGNED8"),
        0x0006 => (Kind::Unsigned(16), "UNSIGNED16"),
        0x0007 => (Kind::Unsigned(32), "UNSIGNED32"),
        0x0008 => (Kind::Real32, "REAL32"),
        0x0009 => (Kind::Visible, "VISIBLE_STRING"),
        0x000A => (Kind::Octets, "OCTET_STRING"),
        0x000B => (Kind::Unicode, "UNICODE_STRING"),
        0x000C => (Kind::Time, "TIME_OF_DAY"),
        0x000D => (Kind::Time, "TIME_DIFFERENCE"),
        0x000F => (Kind::Domain, "DOMAIN"),
        0x0010 => (Kind::Signed(24), "INTEGER24"),
        0x0011 => (Kind::Real64, "REAL64"),
        0x0012 => (Kind::Signed(40), "INTEGER40"),
        0x0013 => (Kind::Signed(48), "INTEGER48"),
        0x0014 => (Kind::Signed(56), "INTEGER56"),
        0x0015 => (Kind::Signed(64), "INTEGER64"),
        0x0016 => (Kind::Unsigned(24), "UNSIGNED24"),
        0x0018 => (Kind::Unsigned(40), "UNSIGNED40"),
        0x0019 => (Kind::Unsigned(48), "UNSIGNED48"),
        0x001A => (Kind::Unsigned(56), "UNSIGNED56"),
        0x001B => (Kind::Unsigned(64), "UNSIGNED64"),
        _ => (Kind::Other, "a complex or manufacturer-specific type"),
    }
}

/// An integer as CiA 306 writes it, with `$NODEID` resolved to `node_id`.
pub fn integer(text: &str, node_id: u8) -> Result<i128, String> {
    let t = text.trim();
    let lower = t.to_ascii_lowercase();
    let (offset, rest) = if let Some(r) = lower.strip_prefix("$nodeid") {
        let r = r.trim_start();
        match r.strip_prefix('+') {
            Some(r) => (i128::from(node_id), r.trim().to_string()),
            None if r.is_empty() => return Ok(i128::from(node_id)),
            None => return Err(format!("'{t}': expected $NODEID+<number>")),
        }
    } else if let Some(r) = lower.strip_suffix("$nodeid") {
        match r.trim_end().strip_suffix('+') {
            Some(r) => (i128::from(node_id), r.trim().to_string()),
            None => return Err(format!("'{t}': expected <number>+$NODEID")),
        }
    } else {
        (0, lower.clone())
    };
    let plain = |s: &str| -> Result<i128, String> {
        let (neg, digits) = match s.strip_prefix('-') {
            Some(d) => (true, d),
            None => (false, s.strip_prefix('+').unwrap_or(s)),
        };
        let (radix, d) = if let Some(h) = digits.strip_prefix("0x") {
            (16, h)
        } else if digits.len() > 1 && digits.starts_with('0') {
            (8, &digits[1..])
        } else {
            (10, digits)
        };
        if d.is_empty() || !d.chars().all(|c| c.is_digit(radix)) {
            let base = match radix {
                16 => "hex",
                8 => "octal (leading 0)",
                _ => "decimal",
            };
            return Err(format!("'{t}' is not a {base} integer"));
        }
        let v = i128::from_str_radix(d, radix).map_err(|_| format!("'{t}' is too large"))?;
        Ok(if neg { -v } else { v })
    };
    Ok(plain(&rest)? + offset)
}

/// An integer of a signed or unsigned type, range-checked. A signed type's value in plain hex
/// that fits its width unsigned is its two's complement (`0xFFFFFFFF` is -1 for INTEGER32), as
/// vendors' files and python-canopen's reader have it.
fn typed(text: &str, kind: Kind, name: &str, node_id: u8) -> Result<i128, String> {
    if kind == Kind::Bool {
        // CiA 306 writes a BOOLEAN as 0/1; editors also write `true`/`false` (in any case: the
        // meaning is not in doubt).
        match text.trim().to_ascii_lowercase().as_str() {
            "true" => return Ok(1),
            "false" => return Ok(0),
            _ => {}
        }
    }
    let v = integer(text, node_id)?;
    if let Kind::Signed(b) = kind {
        let t = text.trim().to_ascii_lowercase();
        if t.starts_with("0x") && v >= (1i128 << (b - 1)) && v < (1i128 << b) {
            return Ok(v - (1i128 << b));
        }
    }
    in_range(v, kind, name, text)
}

fn in_range(v: i128, kind: Kind, name: &str, t: &str) -> Result<i128, String> {
    let ok = match kind {
        Kind::Bool => (0..=1).contains(&v),
        Kind::Signed(b) => v >= -(1i128 << (b - 1)) && v < (1i128 << (b - 1)),
        Kind::Unsigned(b) => v >= 0 && v < (1i128 << b),
        _ => true,
    };
    if ok {
        Ok(v)
    } else {
        Err(format!("'{t}' = {v} is out of range for {name}"))
    }
}

/// Hex octets (`0A1B…`, white space allowed between bytes).
fn octets(text: &str) -> Result<Vec<u8>, String> {
    let t: String = text.chars().filter(|c| !c.is_whitespace()).collect();
    let t = t
        .strip_prefix("0x")
        .or_else(|| t.strip_prefix("0X"))
        .unwrap_or(&t);
    if t.len() % 2 != 0 || !t.chars().all(|c| c.is_ascii_hexdigit()) {
        return Err(format!(
            "'{text}' is not hex octets (two hex digits a byte)"
        ));
    }
    (0..t.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&t[i..i + 2], 16).map_err(|e| e.to_string()))
        .collect()
}

fn real(text: &str, bits32: bool) -> Result<f64, String> {
    let t = text.trim();
    let lower = t.to_ascii_lowercase();
    // A `0x` real is the IEEE 754 bit pattern, as some tools write it.
    if let Some(h) = lower.strip_prefix("0x") {
        let v =
            u64::from_str_radix(h, 16).map_err(|_| format!("'{t}' is not a hex bit pattern"))?;
        return if bits32 {
            u32::try_from(v)
                .map(|b| f64::from(f32::from_bits(b)))
                .map_err(|_| format!("'{t}' does not fit REAL32"))
        } else {
            Ok(f64::from_bits(v))
        };
    }
    t.parse::<f64>()
        .map_err(|_| format!("'{t}' is not a real number"))
}

/// Checks the syntax and range of `text` for `code` without building a value (also for the
/// 24/40/48/56-bit integers urcan has no value type for). Empty text is accepted (no value).
pub fn check(code: u16, text: &str, node_id: u8) -> Result<(), String> {
    if text.trim().is_empty() {
        return Ok(());
    }
    let (k, name) = kind(code);
    match k {
        Kind::Bool | Kind::Signed(_) | Kind::Unsigned(_) => {
            typed(text, k, name, node_id).map(|_| ())
        }
        Kind::Real32 | Kind::Real64 => real(text, k == Kind::Real32).map(|_| ()),
        Kind::Visible => visible(text).map(|_| ()),
        Kind::Octets | Kind::Domain => octets(text).map(|_| ()),
        Kind::Unicode | Kind::Time | Kind::Other => Ok(()),
    }
}

/// A VISIBLE_STRING as written. CiA 301 means ISO 646 (ASCII), but real files carry UTF-8
/// (CANopenNode's demo device has '€' in a default), which goes on the wire as its bytes.
fn visible(text: &str) -> Result<String, String> {
    Ok(text.to_string())
}

/// `text` (absent or empty: zero, or an empty string/octets) as a value of type `code`.
pub fn value(code: u16, text: Option<&str>, node_id: u8) -> Result<Value, String> {
    let t = text.unwrap_or("");
    let empty = t.trim().is_empty();
    let (k, name) = kind(code);
    let int = |t: &str| -> Result<i128, String> {
        if empty {
            Ok(0)
        } else {
            typed(t, k, name, node_id)
        }
    };
    Ok(match (k, code) {
        (Kind::Bool, _) => Value::Boolean(int(t)? != 0),
        (_, 0x0002) => Value::Integer8(int(t)? as i8),
        (_, 0x0003) => Value::Integer16(int(t)? as i16),
        (_, 0x0004) => Value::Integer32(int(t)? as i32),
        (_, 0x0015) => Value::Integer64(int(t)? as i64),
        (_, 0x0005) => Value::Unsigned8(int(t)? as u8),
        (_, 0x0006) => Value::Unsigned16(int(t)? as u16),
        (_, 0x0007) => Value::Unsigned32(int(t)? as u32),
        (_, 0x001B) => Value::Unsigned64(int(t)? as u64),
        (Kind::Real32, _) => Value::Real32(if empty { 0.0 } else { real(t, true)? as f32 }),
        (Kind::Real64, _) => Value::Real64(if empty { 0.0 } else { real(t, false)? }),
        (Kind::Visible, _) => Value::VisibleString(visible(t)?),
        (Kind::Octets, _) => Value::OctetString(octets(t)?),
        (Kind::Domain, _) => Value::Domain(octets(t)?),
        // On the wire a UNICODE_STRING is UTF-16LE code units, which an OCTET_STRING carries.
        (Kind::Unicode, _) => {
            Value::OctetString(t.encode_utf16().flat_map(|u| u.to_le_bytes()).collect())
        }
        _ => {
            return Err(format!(
                "DataType 0x{code:04X} ({name}) has no value type in urcan"
            ))
        }
    })
}

/// The text a value is written with in a DCF: unsigned integers in `0x` hex, signed ones and
/// reals in decimal, strings as they are, octets in hex.
pub fn text(v: &Value) -> String {
    match v {
        Value::Boolean(b) => u8::from(*b).to_string(),
        Value::Integer8(x) => x.to_string(),
        Value::Integer16(x) => x.to_string(),
        Value::Integer32(x) => x.to_string(),
        Value::Integer64(x) => x.to_string(),
        Value::Unsigned8(x) => format!("0x{x:02X}"),
        Value::Unsigned16(x) => format!("0x{x:04X}"),
        Value::Unsigned32(x) => format!("0x{x:08X}"),
        Value::Unsigned64(x) => format!("0x{x:016X}"),
        Value::Real32(x) => format!("{x:?}"),
        Value::Real64(x) => format!("{x:?}"),
        Value::VisibleString(s) => s.clone(),
        Value::OctetString(b) | Value::Domain(b) => b.iter().map(|x| format!("{x:02X}")).collect(),
    }
}

/// Wire bytes (little endian) of type `code` as DCF text; `None` when the length is wrong.
pub fn bytes_text(code: u16, b: &[u8]) -> Option<String> {
    let (k, _) = kind(code);
    let le = |n: usize| -> Option<u128> {
        (b.len() == n).then(|| {
            b.iter()
                .rev()
                .fold(0u128, |acc, x| (acc << 8) | u128::from(*x))
        })
    };
    Some(match k {
        Kind::Bool => (le(1)? & 1).to_string(),
        Kind::Unsigned(bits) => {
            let n = (bits / 8) as usize;
            format!("0x{:0w$X}", le(n)?, w = n * 2)
        }
        Kind::Signed(bits) => {
            let v = le((bits / 8) as usize)? as i128;
            let shift = 128 - bits;
            ((v << shift) >> shift).to_string()
        }
        Kind::Real32 => format!("{:?}", f32::from_bits(le(4)? as u32)),
        Kind::Real64 => format!("{:?}", f64::from_bits(le(8)? as u64)),
        Kind::Visible => {
            let s = std::str::from_utf8(b).ok()?;
            if !s.is_ascii() || s.chars().any(|c| c.is_control()) {
                return None;
            }
            s.to_string()
        }
        Kind::Unicode => {
            if b.len() % 2 != 0 {
                return None;
            }
            let units: Vec<u16> = b
                .chunks(2)
                .map(|c| u16::from_le_bytes([c[0], c[1]]))
                .collect();
            String::from_utf16(&units).ok()?
        }
        Kind::Octets | Kind::Domain | Kind::Time | Kind::Other => {
            b.iter().map(|x| format!("{x:02X}")).collect()
        }
    })
}
