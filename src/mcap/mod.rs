//! MCAP (mcap.dev, format version 0), the container Foxglove and ROS 2's rosbag2 read: a
//! writer that puts messages into uncompressed chunks, each closed with its message indexes
//! so a file cut anywhere (a SIGKILL) reads up to its last whole chunk, and a summary with
//! chunk indexes and statistics when it is finished; and a reader for urcan's own tests and
//! tools that stops at a cut and says where.
//!
//! Why written here rather than with the `mcap` crate: that crate brings binrw and its proc
//! macros (and zstd/lz4 with their C builds by default); the records urcan writes are eleven
//! fixed layouts, a few hundred lines with the reader. Chunks are not compressed: a run's
//! CAN frames are ~40 bytes each and the cost that matters is the writer thread's CPU.

mod crc32;
pub mod reader;
pub mod writer;

pub use crc32::crc32;
pub use reader::{read, McapError, Recording};
pub use writer::McapWriter;

/// The 8 bytes that open and close every MCAP file.
pub const MAGIC: [u8; 8] = [0x89, b'M', b'C', b'A', b'P', b'0', b'\r', b'\n'];

/// Record opcodes: the first byte of every record, named as the MCAP specification names the
/// records.
pub mod op {
    /// Header.
    pub const HEADER: u8 = 0x01;
    /// Footer.
    pub const FOOTER: u8 = 0x02;
    /// Schema.
    pub const SCHEMA: u8 = 0x03;
    /// Channel.
    pub const CHANNEL: u8 = 0x04;
    /// Message.
    pub const MESSAGE: u8 = 0x05;
    /// Chunk.
    pub const CHUNK: u8 = 0x06;
    /// Message index.
    pub const MESSAGE_INDEX: u8 = 0x07;
    /// Chunk index.
    pub const CHUNK_INDEX: u8 = 0x08;
    /// Statistics.
    pub const STATISTICS: u8 = 0x0B;
    /// Summary offset.
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    /// Data end.
    pub const DATA_END: u8 = 0x0F;
}
