//! Encoding and decoding of every SDO frame of CiA 301 (expedited, segmented, block).
//!
//! SDO frames are always eight bytes: byte 0 is the command specifier, bytes 1..4 the
//! multiplexer (index little-endian, sub-index) in initiate/abort frames, the rest data.
//! The direction matters: the same command-specifier value means different things from
//! client and from server, so there is one type per direction ([`Request`] client → server
//! on 0x600 + node, [`Response`] server → client on 0x580 + node).
//!
//! Block-transfer sub-block segments carry no command specifier at all (byte 0 is
//! `c | seqno`), so they cannot be told apart from other frames without knowing the
//! transfer state; they have their own type, [`BlockSegment`], and the state machines choose
//! which decoder to call.
//!
//! Decoders never panic on any input; reserved bits are ignored on receive (as CiA 301
//! and python-canopen do — python-canopen itself sets bit 4 when it expedites zero bytes) and
//! always sent as zero.

use std::fmt;

use super::abort::AbortCode;
use crate::canopen::CanFrame;

/// Every SDO frame has exactly this many data bytes.
pub const SDO_FRAME_LEN: usize = 8;
/// COB-ID base of client → server frames (server receives on 0x600 + node).
pub const REQUEST_COB_BASE: u16 = 0x600;
/// COB-ID base of server → client frames (server answers on 0x580 + node).
pub const RESPONSE_COB_BASE: u16 = 0x580;
/// Largest block size (segments per sub-block) CiA 301 allows.
pub const MAX_BLOCK_SIZE: u8 = 127;

/// Object-dictionary address of a transfer: 16-bit index and 8-bit sub-index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct Mux {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
}

impl Mux {
    /// Builds a multiplexer.
    pub const fn new(index: u16, sub: u8) -> Self {
        Self { index, sub }
    }

    fn read(b: &[u8; 8]) -> Self {
        Self {
            index: u16::from_le_bytes([b[1], b[2]]),
            sub: b[3],
        }
    }

    fn write(self, b: &mut [u8; 8]) {
        b[1..3].copy_from_slice(&self.index.to_le_bytes());
        b[3] = self.sub;
    }
}

/// `0x6040:00`: the form people and EDS files use.
impl fmt::Display for Mux {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "0x{:04X}:{:02X}", self.index, self.sub)
    }
}

/// Why eight bytes are not a valid SDO frame, independent of any transfer state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CodecError {
    /// CiA 301 SDO frames always carry eight data bytes.
    #[error("SDO frame has {0} data bytes, expected 8")]
    WrongLength(usize),
    /// The command specifier (or block sub-command) is reserved or undefined.
    #[error("unknown or reserved SDO command specifier in byte 0x{0:02X}")]
    UnknownCommand(u8),
    /// A block size outside 1..=127.
    #[error("invalid SDO block size {0} (must be 1..=127)")]
    InvalidBlockSize(u8),
    /// A sequence number outside its range (0 for a segment, > 127 for an ack).
    #[error("invalid SDO block sequence number {0}")]
    InvalidSequence(u8),
}

impl CodecError {
    /// The abort code CiA 301 prescribes for this error.
    pub fn abort_code(self) -> AbortCode {
        match self {
            CodecError::WrongLength(_) | CodecError::UnknownCommand(_) => {
                AbortCode::InvalidCommandSpecifier
            }
            CodecError::InvalidBlockSize(_) => AbortCode::InvalidBlockSize,
            CodecError::InvalidSequence(_) => AbortCode::InvalidSequenceNumber,
        }
    }
}

fn as_array(data: &[u8]) -> Result<&[u8; 8], CodecError> {
    data.try_into()
        .map_err(|_| CodecError::WrongLength(data.len()))
}

/// 0..=7 data bytes of one segment (the `n` field says how many of the seven are unused).
#[derive(Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct SegmentData {
    buf: [u8; 7],
    len: u8,
}

impl SegmentData {
    /// Takes up to seven bytes; `None` if `data` is longer.
    pub fn new(data: &[u8]) -> Option<Self> {
        if data.len() > 7 {
            return None;
        }
        let mut buf = [0; 7];
        buf[..data.len()].copy_from_slice(data);
        Some(Self {
            buf,
            len: data.len() as u8,
        })
    }

    /// The data bytes.
    pub fn as_slice(&self) -> &[u8] {
        &self.buf[..self.len as usize]
    }

    /// Number of data bytes, 0..=7.
    pub fn len(&self) -> usize {
        self.len as usize
    }

    /// True for a segment that carries no data (allowed: python-canopen closes an
    /// unsized download with an empty last segment).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl fmt::Debug for SegmentData {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "SegmentData({:02X?})", self.as_slice())
    }
}

/// What an initiate-download request or initiate-upload response carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum InitiateData {
    /// e = 1, s = 1: `len` (1..=4) bytes inline; `n = 4 - len` bytes unused.
    Expedited {
        /// Data, zero-padded.
        data: [u8; 4],
        /// Valid bytes, 1..=4 (values outside are clamped when encoding).
        len: u8,
    },
    /// e = 1, s = 0: four bytes inline, size "unspecified" (the receiver takes all four).
    ExpeditedUnsized([u8; 4]),
    /// e = 0: segments follow; `size` present when s = 1 (bytes 4..8, little-endian).
    Segmented {
        /// Total number of bytes, if indicated.
        size: Option<u32>,
    },
}

impl InitiateData {
    /// Expedited form of 1..=4 bytes; `None` otherwise (zero bytes cannot be expedited:
    /// the 2-bit `n` field only encodes 1..=4 bytes).
    pub fn expedited(bytes: &[u8]) -> Option<Self> {
        if bytes.is_empty() || bytes.len() > 4 {
            return None;
        }
        let mut data = [0; 4];
        data[..bytes.len()].copy_from_slice(bytes);
        Some(InitiateData::Expedited {
            data,
            len: bytes.len() as u8,
        })
    }

    /// The inline bytes of an expedited transfer; `None` for segmented.
    pub fn expedited_bytes(&self) -> Option<&[u8]> {
        match self {
            InitiateData::Expedited { data, len } => Some(&data[..(*len).clamp(1, 4) as usize]),
            InitiateData::ExpeditedUnsized(data) => Some(&data[..]),
            InitiateData::Segmented { .. } => None,
        }
    }

    /// Writes bits e, s, n into `cmd` and the data/size into bytes 4..8.
    fn write(&self, b: &mut [u8; 8]) {
        match *self {
            InitiateData::Expedited { data, len } => {
                let len = len.clamp(1, 4);
                b[0] |= ((4 - len) << 2) | 0b11;
                b[4..8].copy_from_slice(&data);
                // Never leak bytes beyond `len` onto the wire.
                b[4 + len as usize..8].fill(0);
            }
            InitiateData::ExpeditedUnsized(data) => {
                b[0] |= 0b10;
                b[4..8].copy_from_slice(&data);
            }
            InitiateData::Segmented { size: Some(size) } => {
                b[0] |= 0b01;
                b[4..8].copy_from_slice(&size.to_le_bytes());
            }
            InitiateData::Segmented { size: None } => {}
        }
    }

    fn read(b: &[u8; 8]) -> Self {
        let e = b[0] & 0b10 != 0;
        let s = b[0] & 0b01 != 0;
        let payload = [b[4], b[5], b[6], b[7]];
        match (e, s) {
            (true, true) => {
                let len = 4 - ((b[0] >> 2) & 0b11);
                // The n unused bytes are padding: drop whatever the sender left there.
                let mut data = [0; 4];
                data[..len as usize].copy_from_slice(&payload[..len as usize]);
                InitiateData::Expedited { data, len }
            }
            (true, false) => InitiateData::ExpeditedUnsized(payload),
            (false, true) => InitiateData::Segmented {
                size: Some(u32::from_le_bytes(payload)),
            },
            (false, false) => InitiateData::Segmented { size: None },
        }
    }
}

fn write_segment(b: &mut [u8; 8], toggle: bool, last: bool, data: &SegmentData) {
    b[0] |= (u8::from(toggle) << 4) | (((7 - data.len) & 7) << 1) | u8::from(last);
    b[1..1 + data.len()].copy_from_slice(data.as_slice());
}

fn read_segment(b: &[u8; 8]) -> (bool, bool, SegmentData) {
    let toggle = b[0] & 0x10 != 0;
    let unused = ((b[0] >> 1) & 7) as usize;
    let last = b[0] & 1 != 0;
    let data = SegmentData::new(&b[1..8 - unused]).unwrap_or_default();
    (toggle, last, data)
}

fn read_u32(b: &[u8; 8]) -> u32 {
    u32::from_le_bytes([b[4], b[5], b[6], b[7]])
}

fn check_blksize(blksize: u8) -> Result<u8, CodecError> {
    if (1..=MAX_BLOCK_SIZE).contains(&blksize) {
        Ok(blksize)
    } else {
        Err(CodecError::InvalidBlockSize(blksize))
    }
}

fn check_ackseq(ackseq: u8) -> Result<u8, CodecError> {
    if ackseq <= MAX_BLOCK_SIZE {
        Ok(ackseq)
    } else {
        Err(CodecError::InvalidSequence(ackseq))
    }
}

/// A client → server SDO frame (received by the server on 0x600 + node).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Request {
    /// ccs = 1: initiate download (write), expedited or segmented.
    InitiateDownload {
        /// Object written.
        mux: Mux,
        /// Inline data or announced size.
        data: InitiateData,
    },
    /// ccs = 0: one download segment.
    DownloadSegment {
        /// Toggle bit t; the first segment has t = 0.
        toggle: bool,
        /// c: no more segments follow.
        last: bool,
        /// 0..=7 data bytes.
        data: SegmentData,
    },
    /// ccs = 2: initiate upload (read).
    InitiateUpload {
        /// Object read.
        mux: Mux,
    },
    /// ccs = 3: request the next upload segment.
    UploadSegment {
        /// Toggle bit t; the first request has t = 0.
        toggle: bool,
    },
    /// ccs = 4: abort transfer (client side).
    Abort {
        /// Object of the aborted transfer (python-canopen sends 0x0000:00 here).
        mux: Mux,
        /// Reason.
        code: AbortCode,
    },
    /// ccs = 6, cs = 0: initiate block download.
    BlockDownloadInitiate {
        /// Object written.
        mux: Mux,
        /// cc: client can compute CRC.
        crc: bool,
        /// s: total size, if indicated.
        size: Option<u32>,
    },
    /// ccs = 6, cs = 1: end block download.
    BlockDownloadEnd {
        /// n: bytes of the last segment that carry no data, 0..=7.
        unused: u8,
        /// CRC-16 of the whole data (0 if CRC not negotiated).
        crc: u16,
    },
    /// ccs = 5, cs = 0: initiate block upload.
    BlockUploadInitiate {
        /// Object read.
        mux: Mux,
        /// cc: client can check CRC.
        crc: bool,
        /// Segments per sub-block the client accepts, 1..=127.
        blksize: u8,
        /// Protocol switch threshold: if non-zero and the data is no larger, the server may
        /// answer with a normal (expedited/segmented) upload instead.
        pst: u8,
    },
    /// ccs = 5, cs = 3: start the block upload (after the initiate response).
    BlockUploadStart,
    /// ccs = 5, cs = 2: acknowledge a sub-block of a block upload.
    BlockUploadAck {
        /// Last sequence number received in order, 0..=127.
        ackseq: u8,
        /// Block size for the next sub-block, 1..=127.
        blksize: u8,
    },
    /// ccs = 5, cs = 1: client's answer to the server's end of block upload.
    BlockUploadEnd,
}

impl Request {
    /// Eight wire bytes (reserved bits and bytes zero).
    pub fn encode(&self) -> [u8; 8] {
        let mut b = [0u8; 8];
        match *self {
            Request::InitiateDownload { mux, data } => {
                b[0] = 1 << 5;
                mux.write(&mut b);
                data.write(&mut b);
            }
            Request::DownloadSegment { toggle, last, data } => {
                write_segment(&mut b, toggle, last, &data);
            }
            Request::InitiateUpload { mux } => {
                b[0] = 2 << 5;
                mux.write(&mut b);
            }
            Request::UploadSegment { toggle } => b[0] = (3 << 5) | (u8::from(toggle) << 4),
            Request::Abort { mux, code } => {
                b[0] = 4 << 5;
                mux.write(&mut b);
                b[4..8].copy_from_slice(&code.as_u32().to_le_bytes());
            }
            Request::BlockDownloadInitiate { mux, crc, size } => {
                b[0] = (6 << 5) | (u8::from(crc) << 2);
                mux.write(&mut b);
                if let Some(size) = size {
                    b[0] |= 0b10;
                    b[4..8].copy_from_slice(&size.to_le_bytes());
                }
            }
            Request::BlockDownloadEnd { unused, crc } => {
                b[0] = (6 << 5) | ((unused & 7) << 2) | 1;
                b[1..3].copy_from_slice(&crc.to_le_bytes());
            }
            Request::BlockUploadInitiate {
                mux,
                crc,
                blksize,
                pst,
            } => {
                b[0] = (5 << 5) | (u8::from(crc) << 2);
                mux.write(&mut b);
                b[4] = blksize;
                b[5] = pst;
            }
            Request::BlockUploadStart => b[0] = (5 << 5) | 3,
            Request::BlockUploadAck { ackseq, blksize } => {
                b[0] = (5 << 5) | 2;
                b[1] = ackseq;
                b[2] = blksize;
            }
            Request::BlockUploadEnd => b[0] = (5 << 5) | 1,
        }
        b
    }

    /// Decodes a client → server frame. Never panics.
    pub fn decode(data: &[u8]) -> Result<Self, CodecError> {
        let b = as_array(data)?;
        let mux = Mux::read(b);
        Ok(match b[0] >> 5 {
            0 => {
                let (toggle, last, data) = read_segment(b);
                Request::DownloadSegment { toggle, last, data }
            }
            1 => Request::InitiateDownload {
                mux,
                data: InitiateData::read(b),
            },
            2 => Request::InitiateUpload { mux },
            3 => Request::UploadSegment {
                toggle: b[0] & 0x10 != 0,
            },
            4 => Request::Abort {
                mux,
                code: AbortCode::from_u32(read_u32(b)),
            },
            5 => match b[0] & 0b11 {
                0 => Request::BlockUploadInitiate {
                    mux,
                    crc: b[0] & 0b100 != 0,
                    blksize: check_blksize(b[4])?,
                    pst: b[5],
                },
                1 => Request::BlockUploadEnd,
                2 => Request::BlockUploadAck {
                    ackseq: check_ackseq(b[1])?,
                    blksize: check_blksize(b[2])?,
                },
                _ => Request::BlockUploadStart,
            },
            6 => match b[0] & 1 {
                0 => Request::BlockDownloadInitiate {
                    mux,
                    crc: b[0] & 0b100 != 0,
                    size: (b[0] & 0b10 != 0).then(|| read_u32(b)),
                },
                _ => Request::BlockDownloadEnd {
                    unused: (b[0] >> 2) & 7,
                    crc: u16::from_le_bytes([b[1], b[2]]),
                },
            },
            _ => return Err(CodecError::UnknownCommand(b[0])),
        })
    }

    /// The frame to send to server `node` (COB-ID 0x600 + node).
    pub fn to_frame(&self, node: u8) -> CanFrame {
        CanFrame::new_unchecked(REQUEST_COB_BASE + u16::from(node & 0x7F), &self.encode())
    }
}

/// A server → client SDO frame (sent by the server on 0x580 + node).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Response {
    /// scs = 2: initiate upload response, expedited data or announced size.
    InitiateUpload {
        /// Object read.
        mux: Mux,
        /// Inline data or announced size.
        data: InitiateData,
    },
    /// scs = 0: one upload segment.
    UploadSegment {
        /// Toggle bit, equal to the request's.
        toggle: bool,
        /// c: no more segments follow.
        last: bool,
        /// 0..=7 data bytes.
        data: SegmentData,
    },
    /// scs = 3: initiate download response (the write was accepted / may proceed).
    InitiateDownload {
        /// Object written.
        mux: Mux,
    },
    /// scs = 1: download segment response.
    DownloadSegment {
        /// Toggle bit, equal to the segment's.
        toggle: bool,
    },
    /// scs = 4: abort transfer (server side): the device's answer.
    Abort {
        /// Object of the aborted transfer.
        mux: Mux,
        /// Reason.
        code: AbortCode,
    },
    /// scs = 5, ss = 0: initiate block download response.
    BlockDownloadInitiate {
        /// Object written.
        mux: Mux,
        /// sc: server checks CRC.
        crc: bool,
        /// Segments per sub-block the server accepts, 1..=127.
        blksize: u8,
    },
    /// scs = 5, ss = 2: acknowledge a sub-block of a block download.
    BlockDownloadAck {
        /// Last sequence number received in order, 0..=127.
        ackseq: u8,
        /// Block size for the next sub-block, 1..=127.
        blksize: u8,
    },
    /// scs = 5, ss = 1: end block download response (data stored).
    BlockDownloadEnd,
    /// scs = 6, ss = 0: initiate block upload response.
    BlockUploadInitiate {
        /// Object read.
        mux: Mux,
        /// sc: server sends a CRC.
        crc: bool,
        /// s: total size, if indicated.
        size: Option<u32>,
    },
    /// scs = 6, ss = 1: end block upload.
    BlockUploadEnd {
        /// n: bytes of the last segment that carry no data, 0..=7.
        unused: u8,
        /// CRC-16 of the whole data (0 if CRC not negotiated).
        crc: u16,
    },
}

impl Response {
    /// Eight wire bytes (reserved bits and bytes zero).
    pub fn encode(&self) -> [u8; 8] {
        let mut b = [0u8; 8];
        match *self {
            Response::InitiateUpload { mux, data } => {
                b[0] = 2 << 5;
                mux.write(&mut b);
                data.write(&mut b);
            }
            Response::UploadSegment { toggle, last, data } => {
                write_segment(&mut b, toggle, last, &data);
            }
            Response::InitiateDownload { mux } => {
                b[0] = 3 << 5;
                mux.write(&mut b);
            }
            Response::DownloadSegment { toggle } => b[0] = (1 << 5) | (u8::from(toggle) << 4),
            Response::Abort { mux, code } => {
                b[0] = 4 << 5;
                mux.write(&mut b);
                b[4..8].copy_from_slice(&code.as_u32().to_le_bytes());
            }
            Response::BlockDownloadInitiate { mux, crc, blksize } => {
                b[0] = (5 << 5) | (u8::from(crc) << 2);
                mux.write(&mut b);
                b[4] = blksize;
            }
            Response::BlockDownloadAck { ackseq, blksize } => {
                b[0] = (5 << 5) | 2;
                b[1] = ackseq;
                b[2] = blksize;
            }
            Response::BlockDownloadEnd => b[0] = (5 << 5) | 1,
            Response::BlockUploadInitiate { mux, crc, size } => {
                b[0] = (6 << 5) | (u8::from(crc) << 2);
                mux.write(&mut b);
                if let Some(size) = size {
                    b[0] |= 0b10;
                    b[4..8].copy_from_slice(&size.to_le_bytes());
                }
            }
            Response::BlockUploadEnd { unused, crc } => {
                b[0] = (6 << 5) | ((unused & 7) << 2) | 1;
                b[1..3].copy_from_slice(&crc.to_le_bytes());
            }
        }
        b
    }

    /// Decodes a server → client frame. Never panics.
    pub fn decode(data: &[u8]) -> Result<Self, CodecError> {
        let b = as_array(data)?;
        let mux = Mux::read(b);
        Ok(match b[0] >> 5 {
            0 => {
                let (toggle, last, data) = read_segment(b);
                Response::UploadSegment { toggle, last, data }
            }
            1 => Response::DownloadSegment {
                toggle: b[0] & 0x10 != 0,
            },
            2 => Response::InitiateUpload {
                mux,
                data: InitiateData::read(b),
            },
            3 => Response::InitiateDownload { mux },
            4 => Response::Abort {
                mux,
                code: AbortCode::from_u32(read_u32(b)),
            },
            5 => match b[0] & 0b11 {
                0 => Response::BlockDownloadInitiate {
                    mux,
                    crc: b[0] & 0b100 != 0,
                    blksize: check_blksize(b[4])?,
                },
                1 => Response::BlockDownloadEnd,
                2 => Response::BlockDownloadAck {
                    ackseq: check_ackseq(b[1])?,
                    blksize: check_blksize(b[2])?,
                },
                _ => return Err(CodecError::UnknownCommand(b[0])),
            },
            6 => match b[0] & 1 {
                0 => Response::BlockUploadInitiate {
                    mux,
                    crc: b[0] & 0b100 != 0,
                    size: (b[0] & 0b10 != 0).then(|| read_u32(b)),
                },
                _ => Response::BlockUploadEnd {
                    unused: (b[0] >> 2) & 7,
                    crc: u16::from_le_bytes([b[1], b[2]]),
                },
            },
            _ => return Err(CodecError::UnknownCommand(b[0])),
        })
    }

    /// The frame server `node` sends (COB-ID 0x580 + node).
    pub fn to_frame(&self, node: u8) -> CanFrame {
        CanFrame::new_unchecked(RESPONSE_COB_BASE + u16::from(node & 0x7F), &self.encode())
    }
}

/// One segment of a block-transfer sub-block: `c | seqno` then seven data bytes.
///
/// The unused-byte count of the last segment travels in the *end* frame, not here, so a
/// segment always carries seven bytes on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct BlockSegment {
    /// Sequence number within the sub-block, 1..=127.
    pub seqno: u8,
    /// c: this is the last segment of the whole transfer.
    pub last: bool,
    /// Seven data bytes (the last segment's tail is padding).
    pub data: [u8; 7],
}

impl BlockSegment {
    /// Eight wire bytes.
    pub fn encode(&self) -> [u8; 8] {
        let mut b = [0u8; 8];
        b[0] = (u8::from(self.last) << 7) | (self.seqno & 0x7F);
        b[1..8].copy_from_slice(&self.data);
        b
    }

    /// Decodes a sub-block segment. A byte 0 of exactly 0x80 is an abort frame, not a
    /// segment (seqno 0 is never valid): callers check [`is_abort`] first.
    pub fn decode(data: &[u8]) -> Result<Self, CodecError> {
        let b = as_array(data)?;
        let seqno = b[0] & 0x7F;
        if seqno == 0 {
            return Err(CodecError::InvalidSequence(0));
        }
        let mut d = [0; 7];
        d.copy_from_slice(&b[1..8]);
        Ok(Self {
            seqno,
            last: b[0] & 0x80 != 0,
            data: d,
        })
    }
}

/// True if `data` is an eight-byte abort frame (either direction: the abort command
/// specifier is 4 for both). Used where segments and aborts share the channel.
pub fn is_abort(data: &[u8]) -> bool {
    data.len() == SDO_FRAME_LEN && data[0] >> 5 == 4 && data[0] & 0x1F == 0
}

/// CRC-16-CCITT as CiA 301 specifies for block transfer: polynomial x¹⁶+x¹²+x⁵+1
/// (0x1021), initial value 0, no reflection, no final XOR (a.k.a. CRC-16/XMODEM).
/// Incremental: feed `crc16_update(previous, chunk)`, starting from 0.
pub fn crc16_update(mut crc: u16, data: &[u8]) -> u16 {
    for &byte in data {
        crc ^= u16::from(byte) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// CRC-16-CCITT of a whole buffer (see [`crc16_update`]).
pub fn crc16(data: &[u8]) -> u16 {
    crc16_update(0, data)
}

#[cfg(test)]
mod tests {
    //! Expected bytes below are written by hand from CiA 301's frame layouts, not produced by
    //! the encoder under test.
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    #[test]
    fn expedited_upload_request_1000_node5() {
        let req = Request::InitiateUpload {
            mux: Mux::new(0x1000, 0),
        };
        assert_eq!(req.to_frame(5).to_string(), "605#4000100000000000");
        assert_eq!(Request::decode(&hex("4000100000000000")), Ok(req));
    }

    #[test]
    fn expedited_upload_response_four_bytes() {
        // 0x43 = scs 2 (010), n = 0, e = 1, s = 1; device type 0x00020192 little-endian.
        let bytes = hex("4300100092010200");
        let resp = Response::decode(&bytes).unwrap();
        let Response::InitiateUpload { mux, data } = resp else {
            panic!("{resp:?}")
        };
        assert_eq!(mux, Mux::new(0x1000, 0));
        assert_eq!(data.expedited_bytes(), Some(&[0x92, 0x01, 0x02, 0x00][..]));
        assert_eq!(resp.to_frame(5).to_string(), "585#4300100092010200");
    }

    #[test]
    fn expedited_download_u16_controlword() {
        // 0x2B = ccs 1 (001), n = 2 (bits 3..2 = 10), e = 1, s = 1.
        let req = Request::InitiateDownload {
            mux: Mux::new(0x6040, 0),
            data: InitiateData::expedited(&[0x0F, 0x00]).unwrap(),
        };
        assert_eq!(req.to_frame(5).to_string(), "605#2B4060000F000000");
        assert_eq!(Request::decode(&hex("2B4060000F000000")), Ok(req));
        let resp = Response::InitiateDownload {
            mux: Mux::new(0x6040, 0),
        };
        assert_eq!(resp.to_frame(5).to_string(), "585#6040600000000000");
        assert_eq!(Response::decode(&hex("6040600000000000")), Ok(resp));
    }

    #[test]
    fn expedited_sizes_one_and_three_bytes() {
        // 1 byte: n = 3 → 0x2F; 3 bytes: n = 1 → 0x27; 4 bytes: n = 0 → 0x23.
        let one = Request::InitiateDownload {
            mux: Mux::new(0x6060, 0),
            data: InitiateData::expedited(&[10]).unwrap(),
        };
        assert_eq!(one.encode().to_vec(), hex("2F6060000A000000"));
        let three = Request::InitiateDownload {
            mux: Mux::new(0x2001, 2),
            data: InitiateData::expedited(&[1, 2, 3]).unwrap(),
        };
        assert_eq!(three.encode().to_vec(), hex("2701200201020300"));
        let Request::InitiateDownload { data, .. } =
            Request::decode(&hex("2360600001020304")).unwrap()
        else {
            panic!()
        };
        assert_eq!(data.expedited_bytes(), Some(&[1, 2, 3, 4][..]));
    }

    #[test]
    fn segmented_upload_initiate_response_with_size() {
        // 0x41 = scs 2, e = 0, s = 1; size 20 = 0x14 LE in bytes 4..8.
        // 0x1008:00 (device name, VISIBLE_STRING) is a realistic segmented object; a 20-byte
        // upload of 0x1018 has the same layout: 41 18 10 00 14 00 00 00.
        let resp = Response::InitiateUpload {
            mux: Mux::new(0x1008, 0),
            data: InitiateData::Segmented { size: Some(20) },
        };
        assert_eq!(resp.to_frame(5).to_string(), "585#4108100014000000");
        let resp18 = Response::InitiateUpload {
            mux: Mux::new(0x1018, 0),
            data: InitiateData::Segmented { size: Some(20) },
        };
        assert_eq!(resp18.to_frame(5).to_string(), "585#4118100014000000");
        assert_eq!(Response::decode(&hex("4118100014000000")), Ok(resp18));
        // Without size indication: 0x40.
        assert_eq!(
            Response::decode(&hex("4018100000000000")),
            Ok(Response::InitiateUpload {
                mux: Mux::new(0x1018, 0),
                data: InitiateData::Segmented { size: None }
            })
        );
    }

    #[test]
    fn segments_both_directions() {
        // Upload segment request t=0: 0x60; t=1: 0x70.
        assert_eq!(
            Request::UploadSegment { toggle: false }.encode().to_vec(),
            hex("6000000000000000")
        );
        assert_eq!(
            Request::UploadSegment { toggle: true }.encode().to_vec(),
            hex("7000000000000000")
        );
        // Upload segment response, t=1, 6 bytes (n=1), last: 0x10 | 0x02 | 0x01 = 0x13.
        let seg = Response::UploadSegment {
            toggle: true,
            last: true,
            data: SegmentData::new(b"abcdef").unwrap(),
        };
        assert_eq!(seg.encode().to_vec(), hex("1361626364656600"));
        assert_eq!(Response::decode(&hex("1361626364656600")), Ok(seg));
        // Full 7-byte middle segment, t=0: 0x00.
        assert_eq!(
            Response::decode(&hex("0001020304050607")),
            Ok(Response::UploadSegment {
                toggle: false,
                last: false,
                data: SegmentData::new(&[1, 2, 3, 4, 5, 6, 7]).unwrap()
            })
        );
        // Download segment t=1, 2 bytes (n=5), last: 0x10 | 0x0A | 0x01 = 0x1B.
        let dseg = Request::DownloadSegment {
            toggle: true,
            last: true,
            data: SegmentData::new(&[0xAA, 0xBB]).unwrap(),
        };
        assert_eq!(dseg.encode().to_vec(), hex("1BAABB0000000000"));
        // Empty last segment (python-canopen's close of an unsized download): 0x0F.
        assert_eq!(
            Request::decode(&hex("0F00000000000000")),
            Ok(Request::DownloadSegment {
                toggle: false,
                last: true,
                data: SegmentData::default()
            })
        );
        // Download segment responses: 0x20 / 0x30.
        assert_eq!(
            Response::DownloadSegment { toggle: false }
                .encode()
                .to_vec(),
            hex("2000000000000000")
        );
        assert_eq!(
            Response::decode(&hex("3000000000000000")),
            Ok(Response::DownloadSegment { toggle: true })
        );
        // Segmented download initiate with size 300 = 0x012C: 0x21.
        assert_eq!(
            Request::InitiateDownload {
                mux: Mux::new(0x2100, 1),
                data: InitiateData::Segmented { size: Some(300) }
            }
            .encode()
            .to_vec(),
            hex("210021012C010000")
        );
    }

    #[test]
    fn abort_frames() {
        // 0x80, index LE, sub, code LE: object 0x6071:00 does not exist.
        let resp = Response::Abort {
            mux: Mux::new(0x6071, 0),
            code: AbortCode::ObjectDoesNotExist,
        };
        assert_eq!(resp.to_frame(5).to_string(), "585#8071600000000206");
        assert_eq!(Response::decode(&hex("8071600000000206")), Ok(resp));
        // Client abort as python-canopen sends it (mux zero), timeout 0x05040000.
        assert_eq!(
            Request::decode(&hex("8000000000000405")),
            Ok(Request::Abort {
                mux: Mux::new(0, 0),
                code: AbortCode::Timeout
            })
        );
        assert!(is_abort(&hex("8000000000000405")));
        assert!(!is_abort(&hex("8100000000000405")));
    }

    #[test]
    fn block_frames() {
        // Block download initiate, CRC + size 1000 (0x3E8): 0xC0 | 0x04 | 0x02 = 0xC6.
        let init = Request::BlockDownloadInitiate {
            mux: Mux::new(0x1F50, 1),
            crc: true,
            size: Some(1000),
        };
        assert_eq!(init.encode().to_vec(), hex("C6501F01E8030000"));
        assert_eq!(Request::decode(&hex("C6501F01E8030000")), Ok(init));
        // Response: 0xA0 | sc 0x04 = 0xA4, blksize 127 = 0x7F.
        let resp = Response::BlockDownloadInitiate {
            mux: Mux::new(0x1F50, 1),
            crc: true,
            blksize: 127,
        };
        assert_eq!(resp.encode().to_vec(), hex("A4501F017F000000"));
        assert_eq!(Response::decode(&hex("A4501F017F000000")), Ok(resp));
        // Segment seqno 3, not last: 0x03; last segment seqno 5: 0x85.
        let seg = BlockSegment::decode(&hex("8511223344556677")).unwrap();
        assert_eq!((seg.seqno, seg.last), (5, true));
        assert_eq!(seg.encode().to_vec(), hex("8511223344556677"));
        assert_eq!(
            BlockSegment::decode(&hex("0011223344556677")),
            Err(CodecError::InvalidSequence(0))
        );
        // Block ack ackseq 127, blksize 64: A2 7F 40.
        assert_eq!(
            Response::decode(&hex("A27F400000000000")),
            Ok(Response::BlockDownloadAck {
                ackseq: 127,
                blksize: 64
            })
        );
        // End block download n=4, crc 0x31C3 LE: 0xC1 | 4<<2 = 0xD1.
        assert_eq!(
            Request::decode(&hex("D1C3310000000000")),
            Ok(Request::BlockDownloadEnd {
                unused: 4,
                crc: 0x31C3
            })
        );
        assert_eq!(
            Response::decode(&hex("A100000000000000")),
            Ok(Response::BlockDownloadEnd)
        );
        // Block upload initiate request: 0xA0 | cc = 0xA4, blksize 127, pst 0.
        assert_eq!(
            Request::decode(&hex("A40810007F000000")),
            Ok(Request::BlockUploadInitiate {
                mux: Mux::new(0x1008, 0),
                crc: true,
                blksize: 127,
                pst: 0
            })
        );
        assert_eq!(
            Request::decode(&hex("A300000000000000")),
            Ok(Request::BlockUploadStart)
        );
        assert_eq!(
            Request::decode(&hex("A105000000000000")),
            Ok(Request::BlockUploadEnd)
        );
        // Block upload initiate response with CRC and size 20: 0xC0|0x04|0x02 = 0xC6.
        assert_eq!(
            Response::decode(&hex("C608100014000000")),
            Ok(Response::BlockUploadInitiate {
                mux: Mux::new(0x1008, 0),
                crc: true,
                size: Some(20)
            })
        );
        // End block upload n=1 crc 0xBEEF: 0xC1 | 1<<2 = 0xC5.
        assert_eq!(
            Response::decode(&hex("C5EFBE0000000000")),
            Ok(Response::BlockUploadEnd {
                unused: 1,
                crc: 0xBEEF
            })
        );
        // Invalid block size 0 and 128.
        assert_eq!(
            Request::decode(&hex("A408100000000000")),
            Err(CodecError::InvalidBlockSize(0))
        );
        assert_eq!(
            Response::decode(&hex("A408100080000000")),
            Err(CodecError::InvalidBlockSize(128))
        );
    }

    #[test]
    fn malformed() {
        assert_eq!(
            Request::decode(&hex("40001000")),
            Err(CodecError::WrongLength(4))
        );
        assert_eq!(Response::decode(&[]), Err(CodecError::WrongLength(0)));
        assert_eq!(
            Request::decode(&hex("E000000000000000")),
            Err(CodecError::UnknownCommand(0xE0))
        );
        assert_eq!(
            Response::decode(&hex("FF00000000000000")),
            Err(CodecError::UnknownCommand(0xFF))
        );
        // scs 5 with ss 3 is undefined.
        assert_eq!(
            Response::decode(&hex("A300000000000000")),
            Err(CodecError::UnknownCommand(0xA3))
        );
        assert_eq!(
            CodecError::WrongLength(3).abort_code(),
            AbortCode::InvalidCommandSpecifier
        );
    }

    #[test]
    fn crc16_ccitt_check_value() {
        // The catalogued check value of CRC-16/XMODEM for "123456789".
        assert_eq!(crc16(b"123456789"), 0x31C3);
        assert_eq!(crc16(b""), 0);
        assert_eq!(crc16_update(crc16(b"1234"), b"56789"), 0x31C3);
    }

    #[test]
    fn crc16_matches_python_canopen() {
        // End frames recorded from python-canopen 2.4.1 (binascii.crc_hqx) in block transfers
        // with urcan: block download of (i*13)&0xFF, 2000 bytes, ended with 605#C978B1…;
        // block upload of (i*7)&0xFF, 1000 bytes, whose CRC 0x5362 python accepted.
        let down: Vec<u8> = (0..2000u32).map(|i| (i * 13) as u8).collect();
        assert_eq!(
            Request::decode(&hex("C978B10000000000")),
            Ok(Request::BlockDownloadEnd {
                unused: 2,
                crc: 0xB178
            })
        );
        assert_eq!(crc16(&down), 0xB178);
        let up: Vec<u8> = (0..1000u32).map(|i| (i * 7) as u8).collect();
        assert_eq!(crc16(&up), 0x5362);
    }

    #[test]
    fn mux_display() {
        assert_eq!(Mux::new(0x6040, 0).to_string(), "0x6040:00");
        assert_eq!(Mux::new(0x1A00, 0x1F).to_string(), "0x1A00:1F");
    }
}
