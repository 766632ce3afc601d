//! Reads an MCAP file as [`super::McapWriter`] writes it (and any uncompressed MCAP): every
//! schema, channel and message of the data section, chunks checked against their CRC. A file
//! that ends early (the writer was killed) is read up to its last whole record and reported as
//! cut, not refused: that is what a recording after a SIGKILL is.

use super::{crc32, op, MAGIC};
use std::collections::BTreeMap;
use std::fmt;

/// A schema record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Schema {
    /// Type name.
    pub name: String,
    /// `ros2msg`, `jsonschema`, …
    pub encoding: String,
    /// The definition.
    pub data: Vec<u8>,
}

/// A channel record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Channel {
    /// Its schema's id.
    pub schema: u16,
    /// Topic.
    pub topic: String,
    /// `cdr`, `json`, …
    pub encoding: String,
}

/// A message record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Message {
    /// Channel id.
    pub channel: u16,
    /// Sequence number.
    pub sequence: u32,
    /// Log time, ns.
    pub log_time: u64,
    /// Payload.
    pub data: Vec<u8>,
}

/// What a file holds.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// The header's profile.
    pub profile: String,
    /// By id.
    pub schemas: BTreeMap<u16, Schema>,
    /// By id.
    pub channels: BTreeMap<u16, Channel>,
    /// In file order.
    pub messages: Vec<Message>,
    /// Whole chunks read.
    pub chunks: usize,
    /// Why the file ended before its footer, if it did (`None`: a finished file).
    pub cut: Option<String>,
}

impl Recording {
    /// The messages on `topic`.
    pub fn on<'a>(&'a self, topic: &'a str) -> impl Iterator<Item = &'a Message> + 'a {
        self.messages.iter().filter(move |m| {
            self.channels
                .get(&m.channel)
                .is_some_and(|c| c.topic == topic)
        })
    }
}

/// Why a file is not MCAP.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct McapError {
    /// Byte offset in the file.
    pub at: u64,
    /// What was wrong.
    pub what: String,
}

impl fmt::Display for McapError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "MCAP at byte {}: {}", self.at, self.what)
    }
}

impl std::error::Error for McapError {}

/// A cursor over one record's content; running out is an error naming the record.
struct Fields<'a> {
    b: &'a [u8],
    at: u64,
    what: &'static str,
}

impl<'a> Fields<'a> {
    fn err(&self, what: String) -> McapError {
        McapError { at: self.at, what }
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], McapError> {
        if self.b.len() < n {
            return Err(self.err(format!("{} record is too short", self.what)));
        }
        let (h, t) = self.b.split_at(n);
        self.b = t;
        Ok(h)
    }
    fn u16(&mut self) -> Result<u16, McapError> {
        Ok(u16::from_le_bytes(self.take(2)?.try_into().expect("2")))
    }
    fn u32(&mut self) -> Result<u32, McapError> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().expect("4")))
    }
    fn u64(&mut self) -> Result<u64, McapError> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().expect("8")))
    }
    fn bytes(&mut self) -> Result<&'a [u8], McapError> {
        let n = self.u32()? as usize;
        self.take(n)
    }
    fn string(&mut self) -> Result<String, McapError> {
        let b = self.bytes()?;
        String::from_utf8(b.to_vec())
            .map_err(|_| self.err(format!("{} record has a non-UTF-8 string", self.what)))
    }
}

/// One record at the start of `b`: (opcode, content, total length), or None if `b` ends inside it.
fn next_record(b: &[u8]) -> Option<(u8, &[u8], usize)> {
    if b.len() < 9 {
        return None;
    }
    let len = u64::from_le_bytes(b[1..9].try_into().expect("8"));
    let end = 9u64.checked_add(len)?;
    if (b.len() as u64) < end {
        return None;
    }
    Some((b[0], &b[9..end as usize], end as usize))
}

/// Reads `file`. Errors are for what no writer produces (bad magic, a bad CRC, a message on an
/// unknown channel, compression); a file that stops early is a [`Recording`] with `cut` set.
pub fn read(file: &[u8]) -> Result<Recording, McapError> {
    if file.len() < 8 || file[..8] != MAGIC {
        return Err(McapError {
            at: 0,
            what: "no MCAP magic".into(),
        });
    }
    let mut rec = Recording::default();
    let mut pos = 8usize;
    loop {
        let Some((opcode, content, len)) = next_record(&file[pos..]) else {
            rec.cut = Some(format!(
                "the file ends at byte {} inside a record (after {} whole chunks)",
                file.len(),
                rec.chunks
            ));
            return Ok(rec);
        };
        let at = pos as u64;
        match opcode {
            op::DATA_END => {
                // The summary repeats what the data section said; the footer and the closing
                // magic are what say the file was finished.
                if file.len() < 8 || file[file.len() - 8..] != MAGIC || file.len() < pos + len + 8 {
                    rec.cut = Some("the summary or footer is cut".into());
                }
                return Ok(rec);
            }
            op::FOOTER => return Ok(rec),
            _ => record_into(&mut rec, opcode, content, at, true)?,
        }
        pos += len;
    }
}

fn record_into(
    rec: &mut Recording,
    opcode: u8,
    content: &[u8],
    at: u64,
    top: bool,
) -> Result<(), McapError> {
    let mut f = Fields {
        b: content,
        at,
        what: "a",
    };
    match opcode {
        op::HEADER => {
            f.what = "header";
            rec.profile = f.string()?;
        }
        op::SCHEMA => {
            f.what = "schema";
            let id = f.u16()?;
            let name = f.string()?;
            let encoding = f.string()?;
            let data = f.bytes()?.to_vec();
            rec.schemas.insert(
                id,
                Schema {
                    name,
                    encoding,
                    data,
                },
            );
        }
        op::CHANNEL => {
            f.what = "channel";
            let id = f.u16()?;
            let schema = f.u16()?;
            let topic = f.string()?;
            let encoding = f.string()?;
            if schema != 0 && !rec.schemas.contains_key(&schema) {
                return Err(f.err(format!("channel {topic} names unknown schema {schema}")));
            }
            rec.channels.insert(
                id,
                Channel {
                    schema,
                    topic,
                    encoding,
                },
            );
        }
        op::MESSAGE => {
            f.what = "message";
            let channel = f.u16()?;
            let sequence = f.u32()?;
            let log_time = f.u64()?;
            let _publish = f.u64()?;
            if !rec.channels.contains_key(&channel) {
                return Err(f.err(format!("message on unknown channel {channel}")));
            }
            rec.messages.push(Message {
                channel,
                sequence,
                log_time,
                data: f.b.to_vec(),
            });
        }
        op::CHUNK if top => {
            f.what = "chunk";
            let _start = f.u64()?;
            let _end = f.u64()?;
            let size = f.u64()?;
            let crc = f.u32()?;
            let compression = f.string()?;
            if !compression.is_empty() {
                return Err(f.err(format!("chunk compressed with {compression}")));
            }
            let n = f.u64()?;
            let records = f.take(usize::try_from(n).unwrap_or(usize::MAX))?;
            if records.len() as u64 != size {
                return Err(f.err("chunk's sizes disagree".into()));
            }
            if crc != 0 && crc32(records) != crc {
                return Err(f.err("chunk CRC mismatch".into()));
            }
            let mut p = 0;
            while p < records.len() {
                let (o, c, l) = next_record(&records[p..])
                    .ok_or_else(|| f.err("a record runs past its chunk".into()))?;
                record_into(rec, o, c, at, false)?;
                p += l;
            }
            rec.chunks += 1;
        }
        // Indexes, statistics, attachments, metadata: nothing a reader of messages needs.
        _ => {}
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::McapWriter;
    use super::*;

    fn sample(chunk_limit: usize) -> Vec<u8> {
        let mut w = McapWriter::new(Vec::new(), "ros2", "test", chunk_limit).unwrap();
        let s = w
            .add_schema("std_msgs/msg/String", "ros2msg", b"string data\n")
            .unwrap();
        let c = w.add_channel(s, "/chatter", "cdr").unwrap();
        for i in 0..10u32 {
            w.write_message(c, i, 1000 + i as u64, 1000 + i as u64, &[i as u8; 3])
                .unwrap();
        }
        w.finish().unwrap()
    }

    #[test]
    fn round_trip() {
        let r = read(&sample(50)).unwrap();
        assert_eq!(r.cut, None);
        assert_eq!(r.profile, "ros2");
        assert_eq!(r.messages.len(), 10);
        assert!(r.chunks >= 3, "{} chunks", r.chunks);
        assert_eq!(r.on("/chatter").nth(4).unwrap().data, vec![4; 3]);
        assert_eq!(r.schemas[&1].name, "std_msgs/msg/String");
    }

    #[test]
    fn a_cut_file_reads_to_its_last_whole_chunk() {
        let full = sample(70);
        let whole = read(&full).unwrap();
        let mut last_n = 0;
        for cut in 8..full.len() {
            let r = read(&full[..cut]).unwrap();
            // Messages come only in whole chunks, in order, and never decrease as the cut moves on.
            assert!(r.messages.len() >= last_n);
            assert_eq!(r.messages[..], whole.messages[..r.messages.len()]);
            last_n = r.messages.len();
            if cut < full.len() {
                assert!(r.cut.is_some(), "cut at {cut} not reported");
            }
        }
    }

    #[test]
    fn corruption_is_refused() {
        let mut f = sample(1 << 20);
        assert!(read(&f[1..]).is_err());
        // Flip a payload byte inside the one chunk: its CRC no longer matches.
        let i = f.windows(3).position(|w| w == [5, 5, 5]).unwrap();
        f[i] = 6;
        assert!(read(&f).unwrap_err().what.contains("CRC"));
    }
}
