//! candump log files: a writer for the `-L` format and a reader for what candump prints.
//!
//! candump (can-utils) is how people record and inspect a bus, and canplayer replays its `-L`
//! logs, so urcan writes exactly that format:
//!
//! ```text
//! (1734200000.123456) vcan0 181#0011223344556677
//! ```
//!
//! and reads both that and candump's default, human-oriented format, with or without `-t`
//! timestamps (and tolerates `-x` direction columns and `-a` ASCII columns):
//!
//! ```text
//!   vcan0  181   [8]  00 11 22 33 44 55 66 77
//! (1734200000.123456)  vcan0  181   [8]  00 11 22 33 44 55 66 77
//! ```
//!
//! Lines with frames the CANopen core cannot represent (extended ids, remote frames, CAN FD
//! `##`) are a distinct [`LogContent::Unsupported`] record, logged error frames are decoded to
//! [`LogContent::Error`], and every malformed line is a [`CandumpError`] naming the line number
//! and what was wrong. Blank lines and lines starting with `#` (comments in hand-written logs)
//! are skipped. The reader never panics on any input (there is a fuzz target for that).

use std::fmt::{self, Write as _};
use std::io::{self, BufRead, Read, Write};

use super::event::{decode_error_frame, err_class, BusErrorKind, UnsupportedKind};
use crate::canopen::CanFrame;

/// Longest interface name Linux allows (`IFNAMSIZ - 1`).
const MAX_IFNAME: usize = 15;
/// Extended-frame id mask (`CAN_EFF_MASK`).
const EFF_MASK: u32 = 0x1FFF_FFFF;

/// One line of a candump log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogLine {
    /// Timestamp in µs (absolute for `-L`/`-t a`, relative for `-t d`/`-t z`); `None` when
    /// the line had none (candump's default format without `-t`).
    pub timestamp_us: Option<u64>,
    /// Interface name as logged, e.g. `vcan0`.
    pub interface: String,
    /// What the line carried.
    pub content: LogContent,
}

/// What a log line carried.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LogContent {
    /// A classic base frame: the only kind urcan's core uses.
    Frame(CanFrame),
    /// A valid frame of a kind the core cannot represent.
    Unsupported {
        /// Which kind.
        kind: UnsupportedKind,
        /// The frame as logged (compact notation, e.g. `12345678#AA`, `123#R`, `123##1AABB`).
        text: String,
    },
    /// A logged SocketCAN error frame, decoded.
    Error(Vec<BusErrorKind>),
}

/// The longest log line read, bytes: a CAN FD frame with 64 data bytes and every candump
/// field is under 300; anything longer is not a candump line and is skipped without being
/// held in memory (a stream with no newline, `urcan decode < /dev/zero`, never fills it).
pub const MAX_LINE_BYTES: usize = 4096;

/// The offending text in an error message: at most 40 characters, then how much more there was.
fn short(text: &str) -> String {
    const KEEP: usize = 40;
    match text.char_indices().nth(KEEP) {
        None => text.to_string(),
        Some((i, _)) => format!("{}… ({} bytes in all)", &text[..i], text.len()),
    }
}

/// What was wrong with a log line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum LineError {
    /// The `(seconds.micros)` field is malformed.
    #[error("bad timestamp '{}': {why}", short(.text))]
    BadTimestamp {
        /// The offending text.
        text: String,
        /// What is wrong with it.
        why: &'static str,
    },
    /// Nothing after the timestamp.
    #[error("missing interface name")]
    MissingInterface,
    /// The interface name is not one Linux would allow.
    #[error("bad interface name '{}': {why}", short(.text))]
    BadInterface {
        /// The offending text.
        text: String,
        /// What is wrong with it.
        why: &'static str,
    },
    /// No frame after the interface name.
    #[error("missing frame after the interface name")]
    MissingFrame,
    /// The CAN identifier is malformed.
    #[error("bad CAN identifier '{}': {why}", short(.text))]
    BadId {
        /// The offending text.
        text: String,
        /// What is wrong with it.
        why: &'static str,
    },
    /// The data bytes are malformed.
    #[error("bad data '{}': {why}", short(.text))]
    BadData {
        /// The offending text.
        text: String,
        /// What is wrong with it.
        why: &'static str,
    },
    /// The `[n]` length field is malformed.
    #[error("bad length field '{}': {why}", short(.text))]
    BadLength {
        /// The offending text.
        text: String,
        /// What is wrong with it.
        why: &'static str,
    },
    /// The `[n]` length disagrees with the number of data bytes.
    #[error("length field says {declared} bytes but {found} data bytes follow")]
    LengthMismatch {
        /// From the `[n]` field.
        declared: usize,
        /// Counted.
        found: usize,
    },
    /// Text after the frame that no candump option produces.
    #[error("unexpected text after the frame: '{}'", short(.0))]
    Trailing(String),
    /// The line is not UTF-8.
    #[error("line is not valid UTF-8")]
    NotUtf8,
    /// The line is longer than any candump line ([`MAX_LINE_BYTES`]); it is skipped unread.
    #[error("line longer than {MAX_LINE_BYTES} bytes (candump writes under 300): skipped")]
    TooLong,
    /// Reading failed.
    #[error("read error: {0}")]
    Io(String),
}

/// A malformed line, with its 1-based line number.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("candump log line {line}: {kind}")]
pub struct CandumpError {
    /// 1-based line number.
    pub line: usize,
    /// What was wrong.
    pub kind: LineError,
}

/// Formats one frame as a `candump -L` line, without the newline.
pub fn format_line(timestamp_us: u64, interface: &str, frame: &CanFrame) -> String {
    format!(
        "({:010}.{:06}) {interface} {frame}",
        timestamp_us / 1_000_000,
        timestamp_us % 1_000_000
    )
}

/// Compact candump notation of a raw frame: `123#AA`, `12345678#AA`, or FD `123##1AA`.
pub(crate) fn raw_text(id: u32, extended: bool, fd_flags: Option<u8>, data: &[u8]) -> String {
    let mut s = if extended {
        format!("{:08X}", id & EFF_MASK)
    } else {
        format!("{:03X}", id & 0x7FF)
    };
    match fd_flags {
        Some(fl) => {
            let _ = write!(s, "##{:X}", fl & 0xF);
        }
        None => s.push('#'),
    }
    for b in data {
        let _ = write!(s, "{b:02X}");
    }
    s
}

/// Writes `candump -L` lines; readable back by [`CandumpReader`], `canplayer` and cantools.
#[derive(Debug)]
pub struct CandumpWriter<W: Write> {
    out: W,
}

impl<W: Write> CandumpWriter<W> {
    /// Wraps a writer (wrap files in a `BufWriter`).
    pub fn new(out: W) -> Self {
        Self { out }
    }

    /// Writes one line.
    pub fn write_frame(
        &mut self,
        timestamp_us: u64,
        interface: &str,
        frame: &CanFrame,
    ) -> io::Result<()> {
        writeln!(self.out, "{}", format_line(timestamp_us, interface, frame))
    }

    /// Flushes the underlying writer.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// Returns the underlying writer.
    pub fn into_inner(self) -> W {
        self.out
    }
}

/// Reads a candump log line by line; an iterator of parsed lines or errors. Reading goes on
/// after a malformed line, so a caller can report every bad line of a file at once.
#[derive(Debug)]
pub struct CandumpReader<R: BufRead> {
    input: R,
    line_no: usize,
    buf: Vec<u8>,
    done: bool,
}

impl<R: BufRead> CandumpReader<R> {
    /// Wraps a buffered reader.
    pub fn new(input: R) -> Self {
        Self {
            input,
            line_no: 0,
            buf: Vec::new(),
            done: false,
        }
    }
}

impl<R: BufRead> Iterator for CandumpReader<R> {
    type Item = Result<LogLine, CandumpError>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.done {
            self.buf.clear();
            self.line_no += 1;
            let line = self.line_no;
            let limit = (MAX_LINE_BYTES + 1) as u64;
            match (&mut self.input)
                .take(limit)
                .read_until(b'\n', &mut self.buf)
            {
                Ok(0) => {
                    self.done = true;
                    return None;
                }
                Ok(_) if self.buf.len() > MAX_LINE_BYTES && self.buf.last() != Some(&b'\n') => {
                    // Skip the rest of the line without keeping it.
                    if let Err(e) = skip_line(&mut self.input) {
                        self.done = true;
                        return Some(Err(CandumpError {
                            line,
                            kind: LineError::Io(e.to_string()),
                        }));
                    }
                    return Some(Err(CandumpError {
                        line,
                        kind: LineError::TooLong,
                    }));
                }
                Ok(_) => {}
                Err(e) => {
                    self.done = true;
                    return Some(Err(CandumpError {
                        line,
                        kind: LineError::Io(e.to_string()),
                    }));
                }
            }
            let Ok(text) = std::str::from_utf8(&self.buf) else {
                return Some(Err(CandumpError {
                    line,
                    kind: LineError::NotUtf8,
                }));
            };
            match parse_line(text, line) {
                Ok(Some(l)) => return Some(Ok(l)),
                Ok(None) => continue,
                Err(e) => return Some(Err(e)),
            }
        }
        None
    }
}

/// Consumes input up to and including the next newline (or to the end), keeping nothing.
fn skip_line<R: BufRead>(input: &mut R) -> std::io::Result<()> {
    loop {
        let (done, used) = {
            let buf = match input.fill_buf() {
                Ok(b) => b,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            };
            if buf.is_empty() {
                return Ok(());
            }
            match buf.iter().position(|&b| b == b'\n') {
                Some(i) => (true, i + 1),
                None => (false, buf.len()),
            }
        };
        input.consume(used);
        if done {
            return Ok(());
        }
    }
}

/// Parses a whole log held in memory; stops at the first malformed line.
pub fn parse_str(text: &str) -> Result<Vec<LogLine>, CandumpError> {
    CandumpReader::new(text.as_bytes()).collect()
}

/// Parses one line (1-based `line_no` for the error). `Ok(None)` for blank and comment lines.
pub fn parse_line(line: &str, line_no: usize) -> Result<Option<LogLine>, CandumpError> {
    parse_line_inner(line).map_err(|kind| CandumpError {
        line: line_no,
        kind,
    })
}

fn parse_line_inner(line: &str) -> Result<Option<LogLine>, LineError> {
    let trimmed = line.trim();
    if trimmed.is_empty() || trimmed.starts_with('#') {
        return Ok(None);
    }
    let mut tokens = trimmed.split_whitespace().peekable();
    let mut timestamp_us = None;
    if let Some(first) = tokens.peek() {
        if first.starts_with('(') {
            timestamp_us = Some(parse_timestamp(first)?);
            tokens.next();
        }
    }
    let interface = tokens.next().ok_or(LineError::MissingInterface)?;
    check_interface(interface)?;
    let rest: Vec<&str> = tokens.collect();
    let content = match rest.as_slice() {
        [] => return Err(LineError::MissingFrame),
        [compact, more @ ..] if compact.contains('#') => {
            // `candump -L -x` appends the direction, R (received) or T (transmitted).
            match more {
                [] | ["R"] | ["T"] => {}
                _ => return Err(LineError::Trailing(more.join(" "))),
            }
            parse_compact(compact)?
        }
        long => parse_long(long)?,
    };
    Ok(Some(LogLine {
        timestamp_us,
        interface: interface.to_owned(),
        content,
    }))
}

fn parse_timestamp(tok: &str) -> Result<u64, LineError> {
    let bad = |why| LineError::BadTimestamp {
        text: tok.to_owned(),
        why,
    };
    let inner = tok
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .ok_or_else(|| {
            bad("expected '(seconds.microseconds)' with no spaces (date format -t A is not supported)")
        })?;
    let (sec, frac) = inner
        .split_once('.')
        .ok_or_else(|| bad("expected a '.' between seconds and microseconds"))?;
    if sec.is_empty() || !sec.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad("seconds must be decimal digits"));
    }
    if frac.is_empty() || frac.len() > 9 || !frac.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad("fraction must be 1 to 9 decimal digits"));
    }
    let secs: u64 = sec.parse().map_err(|_| bad("seconds out of range"))?;
    // Scale the fraction to exactly 6 digits (truncating sub-microsecond digits).
    let mut micros: u64 = 0;
    for i in 0..6 {
        let d = frac.as_bytes().get(i).map_or(0, |b| u64::from(b - b'0'));
        micros = micros * 10 + d;
    }
    secs.checked_mul(1_000_000)
        .and_then(|s| s.checked_add(micros))
        .ok_or_else(|| bad("seconds out of range"))
}

fn check_interface(name: &str) -> Result<(), LineError> {
    let bad = |why| LineError::BadInterface {
        text: name.to_owned(),
        why,
    };
    if name.contains('#') {
        return Err(bad("looks like a frame: the interface name is missing"));
    }
    if name.starts_with('(') {
        return Err(bad("looks like a second timestamp"));
    }
    if name.len() > MAX_IFNAME {
        return Err(bad("longer than 15 bytes"));
    }
    if name.contains('/') {
        return Err(bad("contains '/'"));
    }
    Ok(())
}

fn hex_val(b: u8) -> Option<u8> {
    (b as char).to_digit(16).map(|d| d as u8)
}

/// Parses an identifier of 3 (standard) or 8 (extended / error frame) hex digits.
/// Returns (id word, extended, error frame).
fn parse_id(text: &str) -> Result<(u32, bool, bool), LineError> {
    let bad = |why| LineError::BadId {
        text: text.to_owned(),
        why,
    };
    if text.is_empty() {
        return Err(bad("empty"));
    }
    if !text.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(bad("not hexadecimal"));
    }
    let v = u32::from_str_radix(text, 16).map_err(|_| bad("not hexadecimal"))?;
    match text.len() {
        3 if v <= 0x7FF => Ok((v, false, false)),
        3 => Err(bad("standard identifier above 0x7FF")),
        8 if v & err_class::CAN_ERR_FLAG != 0 && v <= 0x3FFF_FFFF => Ok((v, false, true)),
        8 if v <= EFF_MASK => Ok((v, true, false)),
        8 => Err(bad(
            "above 0x1FFFFFFF (extended) or 0x3FFFFFFF (error frame)",
        )),
        _ => Err(bad(
            "must be 3 hex digits (standard) or 8 (extended or error frame)",
        )),
    }
}

/// Parses hex byte pairs, optionally separated by '.', at most `max` bytes.
fn parse_hex_bytes(text: &str, max: usize) -> Result<Vec<u8>, LineError> {
    let bad = |why| LineError::BadData {
        text: text.to_owned(),
        why,
    };
    let mut out = Vec::new();
    let bytes = text.as_bytes();
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'.' {
            i += 1;
            continue;
        }
        let hi = hex_val(bytes[i]).ok_or_else(|| bad("not hexadecimal"))?;
        let lo = match bytes.get(i + 1) {
            None | Some(b'.') => return Err(bad("odd number of hex digits")),
            Some(&b) => hex_val(b).ok_or_else(|| bad("not hexadecimal"))?,
        };
        if out.len() == max {
            return Err(bad(if max == 8 {
                "more than 8 bytes in a classic CAN frame"
            } else {
                "more than 64 bytes in a CAN FD frame"
            }));
        }
        out.push(hi << 4 | lo);
        i += 2;
    }
    Ok(out)
}

fn parse_compact(tok: &str) -> Result<LogContent, LineError> {
    // `tok` contains '#'.
    let (id_text, rest) = tok.split_once('#').unwrap_or((tok, ""));
    let (id, extended, error) = parse_id(id_text)?;
    if let Some(fd) = rest.strip_prefix('#') {
        // CAN FD: one hex flags digit, then up to 64 data bytes.
        let mut chars = fd.bytes();
        match chars.next().and_then(hex_val) {
            Some(_) => {}
            None => {
                return Err(LineError::BadData {
                    text: rest.to_owned(),
                    why: "CAN FD frame needs a hex flags digit after '##'",
                })
            }
        }
        let data = parse_hex_bytes(&fd[1..], 64)?;
        if !matches!(data.len(), 0..=8 | 12 | 16 | 20 | 24 | 32 | 48 | 64) {
            return Err(LineError::BadData {
                text: rest.to_owned(),
                why: "CAN FD length must be 0-8, 12, 16, 20, 24, 32, 48 or 64 bytes",
            });
        }
        if error {
            return Err(LineError::BadId {
                text: id_text.to_owned(),
                why: "error flag set on a CAN FD frame",
            });
        }
        return Ok(LogContent::Unsupported {
            kind: UnsupportedKind::Fd,
            text: tok.to_owned(),
        });
    }
    if let Some(r) = rest.strip_prefix(['R', 'r']) {
        let ok = match r.as_bytes() {
            [] => true,
            [d] => hex_val(*d).is_some(),
            _ => false,
        };
        if !ok {
            return Err(LineError::BadData {
                text: rest.to_owned(),
                why: "remote frame takes at most one hex length digit after 'R'",
            });
        }
        if error {
            return Err(LineError::BadId {
                text: id_text.to_owned(),
                why: "error flag set on a remote frame",
            });
        }
        return Ok(LogContent::Unsupported {
            kind: UnsupportedKind::Remote,
            text: tok.to_owned(),
        });
    }
    // Classic data, optionally with a raw DLC 9..F after '_' (8 data bytes only).
    let (data_text, raw_dlc) = match rest.split_once('_') {
        Some((d, dlc)) => (d, Some(dlc)),
        None => (rest, None),
    };
    let data = parse_hex_bytes(data_text, 8)?;
    if let Some(dlc) = raw_dlc {
        let valid = dlc.len() == 1 && hex_val(dlc.as_bytes()[0]).is_some_and(|v| v > 8);
        if !valid || data.len() != 8 {
            return Err(LineError::BadData {
                text: rest.to_owned(),
                why: "'_' must be followed by one raw DLC digit 9-F, after exactly 8 bytes",
            });
        }
    }
    if error {
        return Ok(LogContent::Error(decode_error_frame(id, &data)));
    }
    if extended {
        return Ok(LogContent::Unsupported {
            kind: UnsupportedKind::Extended,
            text: tok.to_owned(),
        });
    }
    // id <= 0x7FF and data.len() <= 8 were checked above.
    CanFrame::new(id as u16, &data)
        .map(LogContent::Frame)
        .map_err(|e| LineError::BadData {
            text: e.to_string(),
            why: "not a valid frame",
        })
}

/// candump's default format after the interface: `[TX|RX f f] ID [n] bytes… [ascii|ERRORFRAME…]`.
fn parse_long(tokens: &[&str]) -> Result<LogContent, LineError> {
    let mut t = tokens;
    // `-x` adds a direction and two flag columns.
    if matches!(t.first(), Some(&"TX") | Some(&"RX")) {
        if t.len() < 3 {
            return Err(LineError::MissingFrame);
        }
        t = &t[3..];
    }
    let (id_text, t) = t.split_first().ok_or(LineError::MissingFrame)?;
    let (id, extended, error) = parse_id(id_text)?;
    let (len_text, t) = t.split_first().ok_or(LineError::BadLength {
        text: String::new(),
        why: "missing '[n]' after the identifier",
    })?;
    let inner = len_text
        .strip_prefix('[')
        .and_then(|s| s.strip_suffix(']'))
        .ok_or_else(|| LineError::BadLength {
            text: (*len_text).to_owned(),
            why: "expected '[n]'",
        })?;
    if inner.is_empty() || inner.len() > 2 || !inner.bytes().all(|b| b.is_ascii_digit()) {
        return Err(LineError::BadLength {
            text: (*len_text).to_owned(),
            why: "length must be 1 or 2 decimal digits",
        });
    }
    let declared: usize = inner.parse().unwrap_or(usize::MAX);
    // candump prints FD lengths with two digits ("[08]", "[64]"), classic with one.
    let fd = inner.len() == 2;
    let max = if fd { 64 } else { 8 };
    if declared > max {
        return Err(LineError::BadLength {
            text: (*len_text).to_owned(),
            why: if fd {
                "CAN FD length above 64"
            } else {
                "classic length above 8"
            },
        });
    }
    if t.first() == Some(&"remote") {
        if t.get(1) != Some(&"request") || t.len() > 2 {
            return Err(LineError::Trailing(t.join(" ")));
        }
        let id_s = if extended {
            format!("{id:08X}")
        } else {
            format!("{id:03X}")
        };
        return Ok(LogContent::Unsupported {
            kind: UnsupportedKind::Remote,
            text: format!("{id_s}#R{declared}"),
        });
    }
    let mut data = Vec::with_capacity(declared);
    let mut rest = t;
    while let Some((tok, more)) = rest.split_first() {
        if data.len() == declared {
            break;
        }
        let b = tok.as_bytes();
        match (
            b.len(),
            b.first().copied().and_then(hex_val),
            b.get(1).copied().and_then(hex_val),
        ) {
            (2, Some(hi), Some(lo)) => data.push(hi << 4 | lo),
            _ => {
                if tok.starts_with('\'') || *tok == "ERRORFRAME" {
                    break;
                }
                return Err(LineError::BadData {
                    text: (*tok).to_owned(),
                    why: "expected a two-digit hex byte",
                });
            }
        }
        rest = more;
    }
    if data.len() != declared {
        return Err(LineError::LengthMismatch {
            declared,
            found: data.len(),
        });
    }
    if let Some(extra) = rest.first() {
        // `-a` appends the bytes as ASCII in quotes; error frames carry "ERRORFRAME" and,
        // with -e, a description.
        let allowed = extra.starts_with('\'') || (error && *extra == "ERRORFRAME");
        if !allowed {
            return Err(LineError::Trailing(rest.join(" ")));
        }
    }
    if error {
        if fd {
            return Err(LineError::BadId {
                text: (*id_text).to_owned(),
                why: "error flag set on a CAN FD frame",
            });
        }
        return Ok(LogContent::Error(decode_error_frame(id, &data)));
    }
    if fd {
        return Ok(LogContent::Unsupported {
            kind: UnsupportedKind::Fd,
            text: raw_text(id, extended, Some(0), &data),
        });
    }
    if extended {
        return Ok(LogContent::Unsupported {
            kind: UnsupportedKind::Extended,
            text: raw_text(id, true, None, &data),
        });
    }
    CanFrame::new(id as u16, &data)
        .map(LogContent::Frame)
        .map_err(|e| LineError::BadData {
            text: e.to_string(),
            why: "not a valid frame",
        })
}

impl fmt::Display for LogLine {
    /// Formats as a `-L` line when it is a frame with a timestamp; otherwise a close
    /// description (for messages).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(ts) = self.timestamp_us {
            write!(f, "({:010}.{:06}) ", ts / 1_000_000, ts % 1_000_000)?;
        }
        write!(f, "{} ", self.interface)?;
        match &self.content {
            LogContent::Frame(fr) => write!(f, "{fr}"),
            LogContent::Unsupported { text, .. } => f.write_str(text),
            LogContent::Error(kinds) => {
                let parts: Vec<String> = kinds.iter().map(|k| k.to_string()).collect();
                write!(f, "error frame: {}", parts.join("; "))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fr(id: u16, d: &[u8]) -> CanFrame {
        CanFrame::new(id, d).unwrap()
    }

    fn one(line: &str) -> LogLine {
        parse_line(line, 1).unwrap().unwrap()
    }

    fn err(line: &str) -> LineError {
        let e = parse_line(line, 7).unwrap_err();
        assert_eq!(e.line, 7);
        assert!(e.to_string().starts_with("candump log line 7: "), "{e}");
        e.kind
    }

    #[test]
    fn writes_candump_l() {
        let f = fr(0x181, &[0, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77]);
        assert_eq!(
            format_line(1_734_200_000_123_456, "vcan0", &f),
            "(1734200000.123456) vcan0 181#0011223344556677"
        );
        assert_eq!(
            format_line(5, "can1", &fr(0x80, &[])),
            "(0000000000.000005) can1 080#"
        );
        let mut w = CandumpWriter::new(Vec::new());
        w.write_frame(1_000_000, "vcan0", &fr(0x701, &[5])).unwrap();
        w.flush().unwrap();
        assert_eq!(
            String::from_utf8(w.into_inner()).unwrap(),
            "(0000000001.000000) vcan0 701#05\n"
        );
    }

    #[test]
    fn reads_all_three_formats() {
        let want = LogLine {
            timestamp_us: Some(1_734_200_000_123_456),
            interface: "vcan0".into(),
            content: LogContent::Frame(fr(0x181, &[0, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77])),
        };
        assert_eq!(one("(1734200000.123456) vcan0 181#0011223344556677"), want);
        assert_eq!(
            one("(1734200000.123456)  vcan0  181   [8]  00 11 22 33 44 55 66 77"),
            want
        );
        let no_ts = one("  vcan0  181   [8]  00 11 22 33 44 55 66 77");
        assert_eq!(no_ts.timestamp_us, None);
        assert_eq!(no_ts.content, want.content);
        assert_eq!(
            one("  vcan0  080   [0]").content,
            LogContent::Frame(fr(0x80, &[]))
        );
        assert_eq!(one("(1.5) vcan0 080#").timestamp_us, Some(1_500_000));
        assert_eq!(
            one("(0.123456789) x 080#").timestamp_us,
            Some(123_456),
            "sub-µs digits truncated"
        );
    }

    #[test]
    fn tolerates_candump_options() {
        // -x direction columns, -a ascii column, '.' separators, CRLF.
        assert_eq!(
            one(" (1.000000)  vcan0  TX - -  181   [2]  41 42   'AB'").content,
            LogContent::Frame(fr(0x181, b"AB"))
        );
        assert_eq!(
            one("(1.000000) vcan0 181#41.42 T\r\n").content,
            LogContent::Frame(fr(0x181, b"AB"))
        );
        assert_eq!(
            one("(1.000000) vcan0 181#0102030405060708_C").content,
            LogContent::Frame(fr(0x181, &[1, 2, 3, 4, 5, 6, 7, 8]))
        );
        assert_eq!(
            one("  vcan0  181   [2]  41 20   'A '").content,
            LogContent::Frame(fr(0x181, b"A ")),
            "quoted ascii may contain spaces"
        );
    }

    #[test]
    fn unsupported_frames_are_a_distinct_variant() {
        let cases = [
            (
                "(1.0) vcan0 12345678#AABB",
                UnsupportedKind::Extended,
                "12345678#AABB",
            ),
            ("(1.0) vcan0 701#R", UnsupportedKind::Remote, "701#R"),
            ("(1.0) vcan0 701#R1", UnsupportedKind::Remote, "701#R1"),
            ("(1.0) vcan0 123##1AABB", UnsupportedKind::Fd, "123##1AABB"),
            (
                "  vcan0  12345678   [1]  AA",
                UnsupportedKind::Extended,
                "12345678#AA",
            ),
            (
                "  vcan0  701   [1]  remote request",
                UnsupportedKind::Remote,
                "701#R1",
            ),
            (
                "  vcan0  123  [12]  00 01 02 03 04 05 06 07 08 09 0A 0B",
                UnsupportedKind::Fd,
                "123##0000102030405060708090A0B",
            ),
        ];
        for (line, kind, text) in cases {
            assert_eq!(
                one(line).content,
                LogContent::Unsupported {
                    kind,
                    text: text.into()
                },
                "{line}"
            );
        }
    }

    #[test]
    fn error_frames_are_decoded() {
        let l = one("(1.0) vcan0 20000040#0000000000000000");
        assert_eq!(l.content, LogContent::Error(vec![BusErrorKind::BusOff]));
        let l = one("  vcan0  20000004   [8]  00 20 00 00 00 00 00 00   ERRORFRAME");
        assert_eq!(
            l.content,
            LogContent::Error(vec![BusErrorKind::Controller(
                crate::bus::ControllerStatus(0x20)
            )])
        );
        assert!(l.to_string().contains("TX error passive"));
    }

    #[test]
    fn every_malformed_case_is_a_typed_error() {
        use LineError as E;
        type Check = fn(&LineError) -> bool;
        let cases: &[(&str, Check)] = &[
            ("(1734200000.123456 vcan0 181#00", |e| {
                matches!(e, E::BadTimestamp { .. })
            }),
            ("(2024-12-14 10:00:00.1) vcan0 181#00", |e| {
                matches!(e, E::BadTimestamp { .. })
            }),
            ("(17342x.1) vcan0 181#00", |e| {
                matches!(e, E::BadTimestamp { .. })
            }),
            ("(1734200000) vcan0 181#00", |e| {
                matches!(e, E::BadTimestamp { .. })
            }),
            ("(1.) vcan0 181#00", |e| matches!(e, E::BadTimestamp { .. })),
            ("(1.1234567890) vcan0 181#00", |e| {
                matches!(e, E::BadTimestamp { .. })
            }),
            ("(99999999999999999999.0) vcan0 181#00", |e| {
                matches!(e, E::BadTimestamp { .. })
            }),
            ("(1.0)", |e| matches!(e, E::MissingInterface)),
            ("(1.0) 181#00", |e| matches!(e, E::BadInterface { .. })),
            ("(1.0) (2.0) vcan0 181#00", |e| {
                matches!(e, E::BadInterface { .. })
            }),
            ("(1.0) averyveryverylongname 181#00", |e| {
                matches!(e, E::BadInterface { .. })
            }),
            ("(1.0) vcan0", |e| matches!(e, E::MissingFrame)),
            ("(1.0) vcan0 18#00", |e| matches!(e, E::BadId { .. })),
            ("(1.0) vcan0 1810#00", |e| matches!(e, E::BadId { .. })),
            ("(1.0) vcan0 G81#00", |e| matches!(e, E::BadId { .. })),
            ("(1.0) vcan0 800#00", |e| matches!(e, E::BadId { .. })),
            ("(1.0) vcan0 #00", |e| matches!(e, E::BadId { .. })),
            ("(1.0) vcan0 C0000000#00", |e| matches!(e, E::BadId { .. })),
            ("(1.0) vcan0 181#0", |e| matches!(e, E::BadData { .. })),
            ("(1.0) vcan0 181#0G", |e| matches!(e, E::BadData { .. })),
            ("(1.0) vcan0 181#0.0", |e| matches!(e, E::BadData { .. })),
            ("(1.0) vcan0 181#001122334455667788", |e| {
                matches!(e, E::BadData { .. })
            }),
            ("(1.0) vcan0 181#00_9", |e| matches!(e, E::BadData { .. })),
            ("(1.0) vcan0 181#0011223344556677_8", |e| {
                matches!(e, E::BadData { .. })
            }),
            ("(1.0) vcan0 181#R12", |e| matches!(e, E::BadData { .. })),
            ("(1.0) vcan0 181##", |e| matches!(e, E::BadData { .. })),
            ("(1.0) vcan0 181##1001122334455667788", |e| {
                matches!(e, E::BadData { .. })
            }),
            ("(1.0) vcan0 20000000##1", |e| matches!(e, E::BadId { .. })),
            ("(1.0) vcan0 20000000#R", |e| matches!(e, E::BadId { .. })),
            ("(1.0) vcan0 181#00 extra", |e| matches!(e, E::Trailing(_))),
            ("(1.0) vcan0 181#00 R T", |e| matches!(e, E::Trailing(_))),
            ("  vcan0  181", |e| matches!(e, E::BadLength { .. })),
            ("  vcan0  181  8  00", |e| matches!(e, E::BadLength { .. })),
            ("  vcan0  181  [9]", |e| matches!(e, E::BadLength { .. })),
            ("  vcan0  181  [65]", |e| matches!(e, E::BadLength { .. })),
            ("  vcan0  181  [x]", |e| matches!(e, E::BadLength { .. })),
            ("  vcan0  181  []", |e| matches!(e, E::BadLength { .. })),
            ("  vcan0  181  [2]  00", |e| {
                matches!(
                    e,
                    E::LengthMismatch {
                        declared: 2,
                        found: 1
                    }
                )
            }),
            ("  vcan0  181  [1]  00 11", |e| matches!(e, E::Trailing(_))),
            ("  vcan0  181  [1]  0", |e| matches!(e, E::BadData { .. })),
            ("  vcan0  181  [1]  remote", |e| matches!(e, E::Trailing(_))),
            ("  vcan0  181  [1]  00 ERRORFRAME", |e| {
                matches!(e, E::Trailing(_))
            }),
            ("  vcan0  TX -", |e| matches!(e, E::MissingFrame)),
            ("  vcan0  TX - -", |e| matches!(e, E::MissingFrame)),
            ("  vcan0  20000004  [08]  00 00 00 00 00 00 00 00", |e| {
                matches!(e, E::BadId { .. })
            }),
        ];
        for (line, check) in cases {
            let e = err(line);
            assert!(check(&e), "{line:?} gave {e:?}");
            assert!(!e.to_string().is_empty());
        }
    }

    #[test]
    fn reader_numbers_lines_and_skips_blank_and_comments() {
        let log = "# recorded by hand\n\n(1.0) vcan0 080#\nnot a line\n(2.0) vcan0 701#05\n";
        let items: Vec<_> = CandumpReader::new(log.as_bytes()).collect();
        assert_eq!(items.len(), 3);
        assert_eq!(items[0].as_ref().unwrap().timestamp_us, Some(1_000_000));
        let e = items[1].as_ref().unwrap_err();
        assert_eq!(e.line, 4);
        assert!(matches!(e.kind, LineError::BadId { .. }), "{e}");
        assert_eq!(
            items[2].as_ref().unwrap().content,
            LogContent::Frame(fr(0x701, &[5]))
        );
        assert_eq!(parse_str(log).unwrap_err().line, 4);
    }

    #[test]
    fn reader_reports_non_utf8_and_io_errors() {
        let items: Vec<_> = CandumpReader::new(&b"(1.0) vcan0 080#\n\xFF\xFE\n"[..]).collect();
        assert_eq!(
            items[1],
            Err(CandumpError {
                line: 2,
                kind: LineError::NotUtf8
            })
        );

        struct Broken;
        impl io::Read for Broken {
            fn read(&mut self, _: &mut [u8]) -> io::Result<usize> {
                Err(io::Error::other("disk on fire"))
            }
        }
        let items: Vec<_> = CandumpReader::new(io::BufReader::new(Broken)).collect();
        assert_eq!(items.len(), 1);
        assert!(
            matches!(&items[0], Err(CandumpError { line: 1, kind: LineError::Io(m) }) if m.contains("disk on fire"))
        );
    }

    #[test]
    fn overlong_lines_are_skipped_unread_and_errors_quote_briefly() {
        let mut input = vec![b'x'; 3 * MAX_LINE_BYTES];
        input.extend_from_slice(b"\n(1.0) vcan0 080#\n");
        input.extend(std::iter::repeat_n(0u8, 10 * MAX_LINE_BYTES));
        let items: Vec<_> = CandumpReader::new(&input[..]).collect();
        assert_eq!(items.len(), 3, "{items:?}");
        assert_eq!(
            items[0],
            Err(CandumpError {
                line: 1,
                kind: LineError::TooLong
            })
        );
        assert!(items[1].is_ok(), "{:?}", items[1]);
        assert!(matches!(
            &items[2],
            Err(CandumpError {
                line: 3,
                kind: LineError::TooLong
            })
        ));
        // A long bad field is quoted in 40 characters.
        let long = format!("(1.0) {} 080#", "i".repeat(500));
        let e = parse_str(&long).unwrap_err().to_string();
        assert!(e.len() < 200 && e.contains("(500 bytes in all)"), "{e}");
    }

    #[test]
    fn writer_reader_round_trip() {
        let frames = [
            fr(0x000, &[1, 0]),
            fr(0x080, &[]),
            fr(0x181, &[0xFF; 8]),
            fr(0x7FF, &[0xAB]),
        ];
        let mut w = CandumpWriter::new(Vec::new());
        for (i, f) in frames.iter().enumerate() {
            w.write_frame(1_734_200_000_000_000 + i as u64 * 2000, "vcan0", f)
                .unwrap();
        }
        let text = String::from_utf8(w.into_inner()).unwrap();
        let back = parse_str(&text).unwrap();
        for (i, (l, f)) in back.iter().zip(&frames).enumerate() {
            assert_eq!(l.content, LogContent::Frame(*f));
            assert_eq!(
                l.timestamp_us,
                Some(1_734_200_000_000_000 + i as u64 * 2000)
            );
            assert_eq!(l.to_string(), text.lines().nth(i).unwrap());
        }
    }

    #[test]
    fn raw_text_matches_candump() {
        assert_eq!(raw_text(0x123, false, None, &[0xAA]), "123#AA");
        assert_eq!(raw_text(0x1234_5678, true, None, &[]), "12345678#");
        assert_eq!(raw_text(0x123, false, Some(1), &[0xAA]), "123##1AA");
    }
}
