//! The MCAP writer: schemas and channels in the data section as they are added (so a cut file
//! still knows them), messages in chunks closed at a size or by [`McapWriter::flush_chunk`],
//! and on [`McapWriter::finish`] the data end, a summary (schemas, channels, statistics, chunk
//! indexes), its offsets and the footer.

use super::{crc32, op, MAGIC};
use std::collections::BTreeMap;
use std::io::{self, Write};

/// Record field encoders (all little-endian; strings and byte arrays with a u32 length).
fn put_str(b: &mut Vec<u8>, s: &str) {
    b.extend_from_slice(&(s.len() as u32).to_le_bytes());
    b.extend_from_slice(s.as_bytes());
}

fn record(opcode: u8, content: &[u8]) -> Vec<u8> {
    let mut r = Vec::with_capacity(9 + content.len());
    r.push(opcode);
    r.extend_from_slice(&(content.len() as u64).to_le_bytes());
    r.extend_from_slice(content);
    r
}

#[derive(Debug, Clone)]
struct ChunkIndex {
    start_time: u64,
    end_time: u64,
    offset: u64,
    length: u64,
    message_index_offsets: Vec<(u16, u64)>,
    message_index_length: u64,
    size: u64,
}

/// Writes one MCAP file into `W`.
#[derive(Debug)]
pub struct McapWriter<W: Write> {
    out: W,
    pos: u64,
    schemas: Vec<Vec<u8>>,
    channels: Vec<Vec<u8>>,
    chunk: Vec<u8>,
    chunk_times: Option<(u64, u64)>,
    chunk_index: BTreeMap<u16, Vec<(u64, u64)>>,
    chunk_limit: usize,
    chunks: Vec<ChunkIndex>,
    message_count: u64,
    times: Option<(u64, u64)>,
    per_channel: BTreeMap<u16, u64>,
}

impl<W: Write> McapWriter<W> {
    /// Starts a file: magic and header (`profile`, e.g. `ros2`; `library`, who wrote it).
    /// A chunk is closed once it holds `chunk_limit` bytes.
    pub fn new(out: W, profile: &str, library: &str, chunk_limit: usize) -> io::Result<Self> {
        let mut w = Self {
            out,
            pos: 0,
            schemas: Vec::new(),
            channels: Vec::new(),
            chunk: Vec::new(),
            chunk_times: None,
            chunk_index: BTreeMap::new(),
            chunk_limit,
            chunks: Vec::new(),
            message_count: 0,
            times: None,
            per_channel: BTreeMap::new(),
        };
        w.emit(&MAGIC)?;
        let mut h = Vec::new();
        put_str(&mut h, profile);
        put_str(&mut h, library);
        w.emit(&record(op::HEADER, &h))?;
        Ok(w)
    }

    fn emit(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.out.write_all(bytes)?;
        self.pos += bytes.len() as u64;
        Ok(())
    }

    /// Adds a schema (`encoding` e.g. `ros2msg`); returns its id (1, 2, …).
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> io::Result<u16> {
        let id = self.schemas.len() as u16 + 1;
        let mut c = Vec::new();
        c.extend_from_slice(&id.to_le_bytes());
        put_str(&mut c, name);
        put_str(&mut c, encoding);
        c.extend_from_slice(&(data.len() as u32).to_le_bytes());
        c.extend_from_slice(data);
        let r = record(op::SCHEMA, &c);
        self.emit(&r)?;
        self.schemas.push(r);
        Ok(id)
    }

    /// Adds a channel on `topic` with `schema` (an id from [`Self::add_schema`]) and
    /// `encoding` (e.g. `cdr`); returns its id (0, 1, …).
    pub fn add_channel(&mut self, schema: u16, topic: &str, encoding: &str) -> io::Result<u16> {
        let id = self.channels.len() as u16;
        let mut c = Vec::new();
        c.extend_from_slice(&id.to_le_bytes());
        c.extend_from_slice(&schema.to_le_bytes());
        put_str(&mut c, topic);
        put_str(&mut c, encoding);
        c.extend_from_slice(&0u32.to_le_bytes()); // no metadata
        let r = record(op::CHANNEL, &c);
        self.emit(&r)?;
        self.channels.push(r);
        Ok(id)
    }

    /// Appends a message (times in ns) to the open chunk, closing it when it is full.
    pub fn write_message(
        &mut self,
        channel: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> io::Result<()> {
        assert!(
            (channel as usize) < self.channels.len(),
            "channel {channel} was not added"
        );
        let offset = self.chunk.len() as u64;
        self.chunk.push(op::MESSAGE);
        self.chunk
            .extend_from_slice(&(22 + data.len() as u64).to_le_bytes());
        self.chunk.extend_from_slice(&channel.to_le_bytes());
        self.chunk.extend_from_slice(&sequence.to_le_bytes());
        self.chunk.extend_from_slice(&log_time.to_le_bytes());
        self.chunk.extend_from_slice(&publish_time.to_le_bytes());
        self.chunk.extend_from_slice(data);
        self.chunk_index
            .entry(channel)
            .or_default()
            .push((log_time, offset));
        let widen = |t: Option<(u64, u64)>| {
            Some(t.map_or((log_time, log_time), |(a, b)| {
                (a.min(log_time), b.max(log_time))
            }))
        };
        self.chunk_times = widen(self.chunk_times);
        self.times = widen(self.times);
        self.message_count += 1;
        *self.per_channel.entry(channel).or_default() += 1;
        if self.chunk.len() >= self.chunk_limit {
            self.flush_chunk()?;
        }
        Ok(())
    }

    /// Closes the open chunk (if it holds anything): the chunk record, its message indexes,
    /// and a flush of `W`, so what is written so far reads whole if the process dies now.
    pub fn flush_chunk(&mut self) -> io::Result<()> {
        let Some((start, end)) = self.chunk_times.take() else {
            return self.out.flush();
        };
        let records = std::mem::take(&mut self.chunk);
        let mut c = Vec::with_capacity(records.len() + 40);
        c.extend_from_slice(&start.to_le_bytes());
        c.extend_from_slice(&end.to_le_bytes());
        c.extend_from_slice(&(records.len() as u64).to_le_bytes());
        c.extend_from_slice(&crc32(&records).to_le_bytes());
        put_str(&mut c, ""); // no compression
        c.extend_from_slice(&(records.len() as u64).to_le_bytes());
        c.extend_from_slice(&records);
        let offset = self.pos;
        let r = record(op::CHUNK, &c);
        self.emit(&r)?;
        let length = r.len() as u64;
        let mut offsets = Vec::new();
        let index_start = self.pos;
        for (channel, entries) in std::mem::take(&mut self.chunk_index) {
            let mut m = Vec::with_capacity(6 + 16 * entries.len());
            m.extend_from_slice(&channel.to_le_bytes());
            m.extend_from_slice(&((16 * entries.len()) as u32).to_le_bytes());
            for (t, o) in entries {
                m.extend_from_slice(&t.to_le_bytes());
                m.extend_from_slice(&o.to_le_bytes());
            }
            offsets.push((channel, self.pos));
            self.emit(&record(op::MESSAGE_INDEX, &m))?;
        }
        self.chunks.push(ChunkIndex {
            start_time: start,
            end_time: end,
            offset,
            length,
            message_index_offsets: offsets,
            message_index_length: self.pos - index_start,
            size: records.len() as u64,
        });
        self.out.flush()
    }

    /// Bytes in the open chunk.
    pub fn pending(&self) -> usize {
        self.chunk.len()
    }

    /// Ends the file: the last chunk, data end, summary, summary offsets, footer, magic.
    pub fn finish(mut self) -> io::Result<W> {
        self.flush_chunk()?;
        self.emit(&record(op::DATA_END, &0u32.to_le_bytes()))?;
        let summary_start = self.pos;
        let mut groups: Vec<(u8, u64, u64)> = Vec::new();
        let mut group = |w: &mut Self, opcode: u8, recs: Vec<Vec<u8>>| -> io::Result<()> {
            if recs.is_empty() {
                return Ok(());
            }
            let start = w.pos;
            for r in recs {
                w.emit(&r)?;
            }
            groups.push((opcode, start, w.pos - start));
            Ok(())
        };
        let schemas = self.schemas.clone();
        group(&mut self, op::SCHEMA, schemas)?;
        let channels = self.channels.clone();
        group(&mut self, op::CHANNEL, channels)?;
        let (start, end) = self.times.unwrap_or((0, 0));
        let mut s = Vec::new();
        s.extend_from_slice(&self.message_count.to_le_bytes());
        s.extend_from_slice(&(self.schemas.len() as u16).to_le_bytes());
        s.extend_from_slice(&(self.channels.len() as u32).to_le_bytes());
        s.extend_from_slice(&0u32.to_le_bytes()); // attachments
        s.extend_from_slice(&0u32.to_le_bytes()); // metadata
        s.extend_from_slice(&(self.chunks.len() as u32).to_le_bytes());
        s.extend_from_slice(&start.to_le_bytes());
        s.extend_from_slice(&end.to_le_bytes());
        s.extend_from_slice(&((self.per_channel.len() * 10) as u32).to_le_bytes());
        for (ch, n) in &self.per_channel {
            s.extend_from_slice(&ch.to_le_bytes());
            s.extend_from_slice(&n.to_le_bytes());
        }
        group(&mut self, op::STATISTICS, vec![record(op::STATISTICS, &s)])?;
        let chunk_recs = self
            .chunks
            .iter()
            .map(|ci| {
                let mut c = Vec::new();
                c.extend_from_slice(&ci.start_time.to_le_bytes());
                c.extend_from_slice(&ci.end_time.to_le_bytes());
                c.extend_from_slice(&ci.offset.to_le_bytes());
                c.extend_from_slice(&ci.length.to_le_bytes());
                c.extend_from_slice(&((ci.message_index_offsets.len() * 10) as u32).to_le_bytes());
                for (ch, o) in &ci.message_index_offsets {
                    c.extend_from_slice(&ch.to_le_bytes());
                    c.extend_from_slice(&o.to_le_bytes());
                }
                c.extend_from_slice(&ci.message_index_length.to_le_bytes());
                put_str(&mut c, "");
                c.extend_from_slice(&ci.size.to_le_bytes()); // compressed = uncompressed
                c.extend_from_slice(&ci.size.to_le_bytes());
                record(op::CHUNK_INDEX, &c)
            })
            .collect();
        group(&mut self, op::CHUNK_INDEX, chunk_recs)?;
        let offsets_start = self.pos;
        for (opcode, start, len) in groups {
            let mut c = vec![opcode];
            c.extend_from_slice(&start.to_le_bytes());
            c.extend_from_slice(&len.to_le_bytes());
            self.emit(&record(op::SUMMARY_OFFSET, &c))?;
        }
        let mut f = Vec::new();
        f.extend_from_slice(&summary_start.to_le_bytes());
        f.extend_from_slice(&offsets_start.to_le_bytes());
        f.extend_from_slice(&0u32.to_le_bytes()); // summary CRC not computed
        self.emit(&record(op::FOOTER, &f))?;
        self.emit(&MAGIC)?;
        self.out.flush()?;
        Ok(self.out)
    }
}
