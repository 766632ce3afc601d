//! OMG CDR as ROS 2 puts it on the wire (XCDR1, little-endian, "plain CDR"): a 4-byte
//! encapsulation header `00 01 00 00` (CDR_LE, no options), then every primitive aligned to its
//! own size (at most 8) counted from the end of that header; strings as a `u32` length that
//! includes the terminating NUL, the bytes and the NUL; sequences as a `u32` element count and
//! the elements; fixed arrays as their elements only.
//!
//! Why written here rather than taken from a crate: the messages urcan speaks are a handful of
//! fixed structs, the whole codec is the two types below, and the decoder is fed bytes from the
//! network, so every length it reads is checked against what is left before anything is
//! allocated (a 4-byte count cannot make it reserve gigabytes).

use std::fmt;

/// The encapsulation header of little-endian plain CDR (RTPS `CDR_LE`, options 0).
pub const ENCAPSULATION_CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Why a payload did not decode; `at` is the byte offset in the whole payload (header included).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CdrError {
    /// Offset of the offending byte in the payload.
    pub at: usize,
    /// The field being read when it went wrong ("JointJog.joint_names\[2\]").
    pub field: String,
    /// What was wrong.
    pub kind: CdrErrorKind,
}

/// The ways a payload can be malformed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CdrErrorKind {
    /// Shorter than the 4-byte encapsulation header.
    NoHeader,
    /// An encapsulation other than CDR_LE (big-endian, XCDR2, parameter lists).
    Encapsulation([u8; 2]),
    /// The payload ends inside a value that needs `need` more bytes.
    Truncated {
        /// Bytes the value still needed.
        need: usize,
    },
    /// A string's length is 0 (it must count its NUL) or its last byte is not NUL.
    StringNotTerminated,
    /// A string's bytes are not UTF-8.
    StringNotUtf8,
    /// A sequence count larger than the bytes left could hold.
    SequenceTooLong {
        /// Elements announced.
        count: u32,
        /// Bytes left in the payload.
        left: usize,
    },
    /// A boolean byte other than 0 or 1.
    Bool(u8),
    /// Bytes left after the message beyond alignment padding (fewer than 4, all zero).
    TrailingBytes(usize),
}

impl fmt::Display for CdrError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "CDR {} at byte {}: ", self.field, self.at)?;
        match &self.kind {
            CdrErrorKind::NoHeader => write!(f, "no 4-byte encapsulation header"),
            CdrErrorKind::Encapsulation(e) => write!(
                f,
                "encapsulation {:02x} {:02x} is not little-endian plain CDR (00 01)",
                e[0], e[1]
            ),
            CdrErrorKind::Truncated { need } => write!(f, "payload ends, {need} more bytes needed"),
            CdrErrorKind::StringNotTerminated => write!(f, "string is not NUL-terminated"),
            CdrErrorKind::StringNotUtf8 => write!(f, "string is not UTF-8"),
            CdrErrorKind::SequenceTooLong { count, left } => {
                write!(f, "sequence of {count} elements in {left} bytes left")
            }
            CdrErrorKind::Bool(b) => write!(f, "boolean byte {b:#04x} is neither 0 nor 1"),
            CdrErrorKind::TrailingBytes(n) => write!(f, "{n} bytes after the message"),
        }
    }
}

impl std::error::Error for CdrError {}

/// Serialises into a payload that starts with the encapsulation header.
#[derive(Debug, Clone)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// An empty message: the header only.
    pub fn new() -> Self {
        Self {
            buf: ENCAPSULATION_CDR_LE.to_vec(),
        }
    }

    /// The payload, header included.
    pub fn into_bytes(self) -> Vec<u8> {
        self.buf
    }

    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - ENCAPSULATION_CDR_LE.len();
        let pad = (n - pos % n) % n;
        self.buf.extend(std::iter::repeat_n(0u8, pad));
    }

    /// `uint8`, `byte`, `char`.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    /// `bool`.
    pub fn bool(&mut self, v: bool) {
        self.buf.push(v as u8);
    }

    /// `int32`.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// `uint32` (and every sequence's count, every string's length).
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// `float64`.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// `string`: length with the NUL, bytes, NUL.
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// A sequence's element count.
    pub fn count(&mut self, n: usize) {
        self.u32(n as u32);
    }

    /// `float64[]`.
    pub fn f64_seq(&mut self, v: &[f64]) {
        self.count(v.len());
        for x in v {
            self.f64(*x);
        }
    }

    /// `string[]`.
    pub fn string_seq(&mut self, v: &[String]) {
        self.count(v.len());
        for s in v {
            self.string(s);
        }
    }
}

/// Reads a payload written as [`CdrWriter`] writes it, every length checked.
#[derive(Debug)]
pub struct CdrReader<'a> {
    buf: &'a [u8],
    pos: usize,
    /// The message type, for errors.
    ty: &'static str,
}

impl<'a> CdrReader<'a> {
    /// Checks the encapsulation header of `buf`, a message of type `ty` ("TwistStamped").
    pub fn new(buf: &'a [u8], ty: &'static str) -> Result<Self, CdrError> {
        let err = |kind| CdrError {
            at: 0,
            field: ty.to_string(),
            kind,
        };
        if buf.len() < 4 {
            return Err(err(CdrErrorKind::NoHeader));
        }
        // The options (bytes 2 and 3) may carry the padding count at the end; any is accepted.
        if buf[0..2] != ENCAPSULATION_CDR_LE[0..2] {
            return Err(err(CdrErrorKind::Encapsulation([buf[0], buf[1]])));
        }
        Ok(Self { buf, pos: 4, ty })
    }

    fn err(&self, field: &str, kind: CdrErrorKind) -> CdrError {
        CdrError {
            at: self.pos,
            field: format!("{}.{field}", self.ty),
            kind,
        }
    }

    fn left(&self) -> usize {
        self.buf.len() - self.pos
    }

    fn align(&mut self, n: usize, field: &str) -> Result<(), CdrError> {
        let pad = (n - (self.pos - 4) % n) % n;
        if self.left() < pad {
            return Err(self.err(field, CdrErrorKind::Truncated { need: pad }));
        }
        self.pos += pad;
        Ok(())
    }

    fn take(&mut self, n: usize, field: &str) -> Result<&'a [u8], CdrError> {
        if self.left() < n {
            return Err(self.err(
                field,
                CdrErrorKind::Truncated {
                    need: n - self.left(),
                },
            ));
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    /// `uint8`.
    pub fn u8(&mut self, field: &str) -> Result<u8, CdrError> {
        Ok(self.take(1, field)?[0])
    }

    /// `bool`: 0 or 1, anything else refused.
    pub fn bool(&mut self, field: &str) -> Result<bool, CdrError> {
        match self.u8(field)? {
            0 => Ok(false),
            1 => Ok(true),
            b => {
                self.pos -= 1;
                Err(self.err(field, CdrErrorKind::Bool(b)))
            }
        }
    }

    /// `int32`.
    pub fn i32(&mut self, field: &str) -> Result<i32, CdrError> {
        self.align(4, field)?;
        let b = self.take(4, field)?;
        Ok(i32::from_le_bytes(b.try_into().expect("4 bytes")))
    }

    /// `uint32`.
    pub fn u32(&mut self, field: &str) -> Result<u32, CdrError> {
        self.align(4, field)?;
        let b = self.take(4, field)?;
        Ok(u32::from_le_bytes(b.try_into().expect("4 bytes")))
    }

    /// `float64`.
    pub fn f64(&mut self, field: &str) -> Result<f64, CdrError> {
        self.align(8, field)?;
        let b = self.take(8, field)?;
        Ok(f64::from_le_bytes(b.try_into().expect("8 bytes")))
    }

    /// `string`: UTF-8, NUL-terminated.
    pub fn string(&mut self, field: &str) -> Result<String, CdrError> {
        let n = self.u32(field)? as usize;
        let start = self.pos;
        let b = self.take(n, field)?;
        match b.split_last() {
            Some((0, text)) => std::str::from_utf8(text).map(str::to_owned).map_err(|_| {
                self.pos = start;
                self.err(field, CdrErrorKind::StringNotUtf8)
            }),
            _ => {
                self.pos = start;
                Err(self.err(field, CdrErrorKind::StringNotTerminated))
            }
        }
    }

    /// A sequence's count, refused where the bytes left cannot hold `count` elements of at least
    /// `min_size` bytes each.
    pub fn count(&mut self, field: &str, min_size: usize) -> Result<usize, CdrError> {
        let count = self.u32(field)?;
        let left = self.left();
        if (count as usize).saturating_mul(min_size) > left {
            self.pos -= 4;
            return Err(self.err(field, CdrErrorKind::SequenceTooLong { count, left }));
        }
        Ok(count as usize)
    }

    /// `float64[]`.
    pub fn f64_seq(&mut self, field: &str) -> Result<Vec<f64>, CdrError> {
        let n = self.count(field, 8)?;
        (0..n).map(|_| self.f64(field)).collect()
    }

    /// `string[]` (each element takes at least its 4-byte length and a NUL).
    pub fn string_seq(&mut self, field: &str) -> Result<Vec<String>, CdrError> {
        let n = self.count(field, 5)?;
        let mut v = Vec::with_capacity(n);
        for i in 0..n {
            v.push(self.string(&format!("{field}[{i}]"))?);
        }
        Ok(v)
    }

    /// The end of the message: at most 3 zero bytes of padding may follow.
    pub fn finish(self) -> Result<(), CdrError> {
        let rest = &self.buf[self.pos..];
        if rest.len() < 4 && rest.iter().all(|b| *b == 0) {
            Ok(())
        } else {
            Err(self.err("end", CdrErrorKind::TrailingBytes(rest.len())))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_counts_from_after_the_header() {
        let mut w = CdrWriter::new();
        w.u8(7);
        w.f64(1.0);
        w.string("ab");
        let b = w.into_bytes();
        // header, u8, 7 bytes pad to offset 8, f64, then u32 len 3 at offset 16, "ab\0".
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        assert_eq!(b[4], 7);
        assert_eq!(&b[5..12], &[0; 7]);
        assert_eq!(&b[12..20], &1.0f64.to_le_bytes());
        assert_eq!(&b[20..24], &3u32.to_le_bytes());
        assert_eq!(&b[24..], b"ab\0");
        let mut r = CdrReader::new(&b, "T").unwrap();
        assert_eq!(r.u8("a").unwrap(), 7);
        assert_eq!(r.f64("b").unwrap(), 1.0);
        assert_eq!(r.string("c").unwrap(), "ab");
        r.finish().unwrap();
    }

    #[test]
    fn malformed_payloads_name_what_is_wrong() {
        assert_eq!(
            CdrReader::new(&[0, 1], "T").unwrap_err().kind,
            CdrErrorKind::NoHeader
        );
        assert_eq!(
            CdrReader::new(&[0, 0, 0, 0], "T").unwrap_err().kind,
            CdrErrorKind::Encapsulation([0, 0])
        );
        // A string length of 0 cannot hold its NUL.
        let mut r = CdrReader::new(&[0, 1, 0, 0, 0, 0, 0, 0], "T").unwrap();
        let e = r.string("frame_id").unwrap_err();
        assert_eq!(e.kind, CdrErrorKind::StringNotTerminated);
        assert!(e.to_string().contains("T.frame_id"), "{e}");
        // A count of 2^32-1 doubles in 4 bytes is refused before anything is allocated.
        let mut r = CdrReader::new(&[0, 1, 0, 0, 255, 255, 255, 255, 0, 0, 0, 0], "T").unwrap();
        assert!(matches!(
            r.f64_seq("v").unwrap_err().kind,
            CdrErrorKind::SequenceTooLong {
                count: u32::MAX,
                left: 4
            }
        ));
        let mut r = CdrReader::new(&[0, 1, 0, 0, 2], "T").unwrap();
        assert_eq!(r.bool("b").unwrap_err().kind, CdrErrorKind::Bool(2));
        let r = CdrReader::new(&[0, 1, 0, 0, 0, 0, 0, 0, 1], "T").unwrap();
        assert_eq!(r.finish().unwrap_err().kind, CdrErrorKind::TrailingBytes(5));
        let mut r = CdrReader::new(&[0, 1, 0, 0, 1, 0], "T").unwrap();
        assert_eq!(
            r.u32("n").unwrap_err().kind,
            CdrErrorKind::Truncated { need: 2 }
        );
    }
}
