//! SDO server: the drive side of the channel, serving requests on 0x600 + node and answering
//! on 0x580 + node.
//!
//! The server owns only transfer state; the object dictionary is reached through
//! [`ObjectAccess`], passed in per call, so one OD can be shared with PDO and CiA 402 code
//! without the server holding a borrow of it.
//!
//! Behaviour choices (CiA 301 where it speaks, python-canopen/CANopenNode practice where not):
//! - Expedited for 1..=4 bytes, segmented otherwise (zero bytes cannot be expedited).
//! - A segmented download is written to the OD only when complete: a half-written object is
//!   worse than an unchanged one.
//! - A new initiate while a transfer runs drops the old transfer without an abort frame and
//!   serves the new request. The SDO channel has one client; if it starts over it has given
//!   up on the old transfer, and an abort sent now would arrive just before the answer to the
//!   new request and be taken as its refusal.
//! - Every protocol error produces an abort frame *and* a [`ServerEvent::Protocol`], and is
//!   counted. Nothing is dropped silently, not even frames with the wrong DLC.
//! - An abort received from the client is never answered.

use super::codec::{
    crc16, crc16_update, is_abort, BlockSegment, InitiateData, Mux, Request, Response, SegmentData,
    MAX_BLOCK_SIZE, REQUEST_COB_BASE, RESPONSE_COB_BASE,
};
use super::{valid_node, AbortCode, ProtocolError, SdoCounters, SdoError};
use crate::canopen::{CanFrame, Micros, Monotonic};

/// The server's window onto the object dictionary. Data is little-endian, exactly as on the
/// wire; the OD decides which lengths it accepts (and aborts with 0x0607_001x otherwise).
pub trait ObjectAccess {
    /// Reads an object. `Err` is sent to the client as an abort.
    fn read(&mut self, index: u16, sub: u8) -> Result<Vec<u8>, AbortCode>;

    /// Writes an object. `Err` is sent to the client as an abort.
    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), AbortCode>;

    /// Called when a segmented or block download is initiated, before any data arrives, so
    /// that a missing or read-only object is refused at once instead of after the whole
    /// transfer. `size` is the indicated size, if any. The default accepts everything and
    /// leaves all checks to [`ObjectAccess::write`].
    fn check_write(&mut self, index: u16, sub: u8, size: Option<u32>) -> Result<(), AbortCode> {
        let _ = (index, sub, size);
        Ok(())
    }
}

/// Tunables of an [`SdoServer`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServerConfig {
    /// Time without the next frame of a running transfer after which the server aborts with
    /// 0x0504_0000 and resets. Default 1 s.
    pub timeout: Micros,
    /// Largest download the server buffers (abort 0x0504_0005 above it). Default 64 KiB:
    /// more than any object of a drive, small enough that a broken client cannot eat memory.
    pub max_download: usize,
    /// Serve block transfers. When false, block requests are answered with abort
    /// 0x0504_0001 (never ignored). Default true.
    pub block_transfer: bool,
    /// Block size the server asks for in block downloads, 1..=127. Default 127.
    pub block_size: u8,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            timeout: 1_000_000,
            max_download: 64 * 1024,
            block_transfer: true,
            block_size: MAX_BLOCK_SIZE,
        }
    }
}

/// What the server did, for the caller to log or count.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ServerEvent {
    /// A download completed and was written to the OD.
    Downloaded {
        /// Object written.
        mux: Mux,
        /// Bytes written.
        len: usize,
    },
    /// An upload completed (its last frame was returned for sending).
    Uploaded {
        /// Object read.
        mux: Mux,
        /// Bytes read.
        len: usize,
    },
    /// The OD (or the server's configuration) refused the request; an abort was sent.
    Refused {
        /// Object addressed.
        mux: Mux,
        /// Code sent.
        code: AbortCode,
    },
    /// The client aborted (a running transfer, if any, was dropped).
    ClientAborted {
        /// Object named by the client (python-canopen sends 0x0000:00).
        mux: Mux,
        /// Client's reason.
        code: AbortCode,
    },
    /// The client went quiet mid-transfer; abort 0x0504_0000 was sent.
    Timeout {
        /// Object of the dropped transfer.
        mux: Mux,
    },
    /// The client started a new transfer while one was running; the old one was dropped.
    Superseded {
        /// Object of the dropped transfer.
        mux: Mux,
    },
    /// The client broke the protocol; an abort with `error.abort_code()` was sent.
    Protocol {
        /// Object of the transfer concerned (the last one, if idle).
        mux: Mux,
        /// What was wrong.
        error: ProtocolError,
    },
}

/// Output of one server call.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ServerStep {
    /// Frames to send, in order.
    pub frames: Vec<CanFrame>,
    /// What happened.
    pub events: Vec<ServerEvent>,
    /// When to call [`SdoServer::poll`] next (`None`: idle, no deadline).
    pub deadline: Option<Monotonic>,
}

#[derive(Debug, Clone)]
enum State {
    Idle,
    /// Segmented download in progress.
    Download {
        mux: Mux,
        size: Option<u32>,
        buf: Vec<u8>,
        toggle: bool,
    },
    /// Segmented upload in progress.
    Upload {
        mux: Mux,
        data: Vec<u8>,
        pos: usize,
        toggle: bool,
    },
    /// Block download: receiving sub-blocks.
    BlockDownload {
        mux: Mux,
        crc: bool,
        size: Option<u32>,
        buf: Vec<u8>,
        /// Next in-order sequence number expected.
        next_seq: u8,
        blksize: u8,
        /// Last segment received and acknowledged; waiting for the end frame.
        finished: bool,
    },
    /// Block upload: initiate answered, waiting for the client's start command.
    BlockUploadInit {
        mux: Mux,
        crc: bool,
        data: Vec<u8>,
        blksize: u8,
    },
    /// Block upload: a sub-block was sent starting at byte `start`, `sent` segments.
    BlockUpload {
        mux: Mux,
        crc: bool,
        data: Vec<u8>,
        start: usize,
        sent: u8,
    },
    /// Block upload: end frame sent, waiting for the client's end response.
    BlockUploadEnd {
        mux: Mux,
        len: usize,
    },
}

impl State {
    fn mux(&self) -> Option<Mux> {
        match self {
            State::Idle => None,
            State::Download { mux, .. }
            | State::Upload { mux, .. }
            | State::BlockDownload { mux, .. }
            | State::BlockUploadInit { mux, .. }
            | State::BlockUpload { mux, .. }
            | State::BlockUploadEnd { mux, .. } => Some(*mux),
        }
    }
}

/// Number of 7-byte block segments needed for `len` bytes (at least one, even for no data).
fn block_segments(len: usize) -> usize {
    len.div_ceil(7).max(1)
}

/// An SDO server for one node id.
#[derive(Debug, Clone)]
pub struct SdoServer {
    node: u8,
    config: ServerConfig,
    state: State,
    deadline: Option<Monotonic>,
    last_mux: Mux,
    counters: SdoCounters,
}

impl SdoServer {
    /// A server for `node` (1..=127) with default configuration.
    pub fn new(node: u8) -> Result<Self, SdoError> {
        Self::with_config(node, ServerConfig::default())
    }

    /// A server for `node` (1..=127) with the given configuration.
    pub fn with_config(node: u8, mut config: ServerConfig) -> Result<Self, SdoError> {
        if !valid_node(node) {
            return Err(SdoError::InvalidNode(node));
        }
        config.block_size = config.block_size.clamp(1, MAX_BLOCK_SIZE);
        Ok(Self {
            node,
            config,
            state: State::Idle,
            deadline: None,
            last_mux: Mux::default(),
            counters: SdoCounters::default(),
        })
    }

    /// The node id served.
    pub fn node(&self) -> u8 {
        self.node
    }

    /// COB-ID the server listens on (0x600 + node).
    pub fn request_cob_id(&self) -> u16 {
        REQUEST_COB_BASE + u16::from(self.node)
    }

    /// COB-ID the server answers on (0x580 + node).
    pub fn response_cob_id(&self) -> u16 {
        RESPONSE_COB_BASE + u16::from(self.node)
    }

    /// True while a segmented or block transfer is in progress.
    pub fn is_busy(&self) -> bool {
        !matches!(self.state, State::Idle)
    }

    /// When [`SdoServer::poll`] must be called next, if a transfer runs.
    pub fn next_deadline(&self) -> Option<Monotonic> {
        self.deadline
    }

    /// What happened so far.
    pub fn counters(&self) -> &SdoCounters {
        &self.counters
    }

    /// Checks the transfer timeout. Call at (or after) [`SdoServer::next_deadline`].
    pub fn poll(&mut self, now: Monotonic) -> ServerStep {
        let mut out = ServerStep::default();
        self.expire(now, &mut out);
        out.deadline = self.deadline;
        out
    }

    /// Handles one received frame. Frames not addressed to this server (other COB-IDs) are
    /// ignored and produce an empty step.
    pub fn handle(
        &mut self,
        frame: &CanFrame,
        now: Monotonic,
        od: &mut dyn ObjectAccess,
    ) -> ServerStep {
        let mut out = ServerStep::default();
        if frame.id() != self.request_cob_id() {
            out.deadline = self.deadline;
            return out;
        }
        // A frame arriving after the deadline belongs to a transfer that has already timed out.
        self.expire(now, &mut out);
        self.dispatch(frame.data(), od, &mut out);
        self.deadline = self
            .is_busy()
            .then(|| now.saturating_add(self.config.timeout));
        out.deadline = self.deadline;
        out
    }

    fn expire(&mut self, now: Monotonic, out: &mut ServerStep) {
        if let (Some(deadline), Some(mux)) = (self.deadline, self.state.mux()) {
            if now >= deadline {
                self.counters.timeouts += 1;
                self.send_abort(mux, AbortCode::Timeout, out);
                out.events.push(ServerEvent::Timeout { mux });
                self.reset();
            }
        }
        if !self.is_busy() {
            self.deadline = None;
        }
    }

    fn reset(&mut self) {
        self.state = State::Idle;
        self.deadline = None;
    }

    fn send(&mut self, response: Response, out: &mut ServerStep) {
        out.frames.push(response.to_frame(self.node));
    }

    fn send_abort(&mut self, mux: Mux, code: AbortCode, out: &mut ServerStep) {
        self.counters.aborts_sent += 1;
        self.send(Response::Abort { mux, code }, out);
    }

    /// Aborts the current transfer (if any) because the client broke the protocol.
    fn protocol_error(&mut self, error: ProtocolError, out: &mut ServerStep) {
        let mux = self.state.mux().unwrap_or(self.last_mux);
        self.counters.record(&error);
        self.send_abort(mux, error.abort_code(), out);
        out.events.push(ServerEvent::Protocol { mux, error });
        self.reset();
    }

    fn refuse(&mut self, mux: Mux, code: AbortCode, out: &mut ServerStep) {
        self.send_abort(mux, code, out);
        out.events.push(ServerEvent::Refused { mux, code });
        self.reset();
    }

    fn dispatch(&mut self, data: &[u8], od: &mut dyn ObjectAccess, out: &mut ServerStep) {
        // In a block download's data phase, frames are segments (no command specifier).
        if matches!(
            self.state,
            State::BlockDownload {
                finished: false,
                ..
            }
        ) && !is_abort(data)
        {
            match BlockSegment::decode(data) {
                Ok(seg) => self.block_download_segment(seg, out),
                Err(e) => self.protocol_error(e.into(), out),
            }
            return;
        }
        let request = match Request::decode(data) {
            Ok(r) => r,
            Err(e) => return self.protocol_error(e.into(), out),
        };
        let command = data[0];
        match request {
            Request::Abort { mux, code } => {
                self.counters.aborts_received += 1;
                out.events.push(ServerEvent::ClientAborted { mux, code });
                self.reset();
            }
            Request::InitiateDownload { mux, data } => {
                self.supersede(out);
                self.initiate_download(mux, data, od, out);
            }
            Request::InitiateUpload { mux } => {
                self.supersede(out);
                self.initiate_upload(mux, od, out);
            }
            Request::BlockDownloadInitiate { mux, crc, size } => {
                self.supersede(out);
                self.initiate_block_download(mux, crc, size, od, out);
            }
            Request::BlockUploadInitiate {
                mux,
                crc,
                blksize,
                pst,
            } => {
                self.supersede(out);
                self.initiate_block_upload(mux, crc, blksize, pst, od, out);
            }
            Request::DownloadSegment { toggle, last, data } => match self.state {
                State::Download { .. } => self.download_segment(toggle, last, data, od, out),
                _ => self.unexpected(
                    command,
                    "a download segment only during a segmented download",
                    out,
                ),
            },
            Request::UploadSegment { toggle } => match self.state {
                State::Upload { .. } => self.upload_segment(toggle, out),
                _ => self.unexpected(
                    command,
                    "an upload segment request only during a segmented upload",
                    out,
                ),
            },
            Request::BlockDownloadEnd { unused, crc } => match self.state {
                State::BlockDownload { finished: true, .. } => {
                    self.block_download_end(unused, crc, od, out)
                }
                _ => self.unexpected(
                    command,
                    "end of block download only after the last segment",
                    out,
                ),
            },
            Request::BlockUploadStart => match self.state {
                State::BlockUploadInit { .. } => self.block_upload_start(out),
                _ => self.unexpected(
                    command,
                    "start of block upload only after its initiate",
                    out,
                ),
            },
            Request::BlockUploadAck { ackseq, blksize } => match self.state {
                State::BlockUpload { .. } => self.block_upload_ack(ackseq, blksize, out),
                _ => self.unexpected(
                    command,
                    "a block upload ack only during a block upload",
                    out,
                ),
            },
            Request::BlockUploadEnd => match self.state {
                State::BlockUploadEnd { mux, len } => {
                    self.counters.completed += 1;
                    out.events.push(ServerEvent::Uploaded { mux, len });
                    self.reset();
                }
                _ => self.unexpected(
                    command,
                    "end of block upload only after the server's end",
                    out,
                ),
            },
        }
    }

    fn unexpected(&mut self, command: u8, expected: &'static str, out: &mut ServerStep) {
        self.protocol_error(ProtocolError::Unexpected { command, expected }, out);
    }

    fn supersede(&mut self, out: &mut ServerStep) {
        if let Some(mux) = self.state.mux() {
            self.counters.superseded += 1;
            out.events.push(ServerEvent::Superseded { mux });
            self.reset();
        }
    }

    fn check_size(&self, size: Option<u32>) -> Result<(), ProtocolError> {
        match size {
            Some(size) if size as u64 > self.config.max_download as u64 => {
                Err(ProtocolError::TooLarge {
                    size: size.into(),
                    limit: self.config.max_download,
                })
            }
            _ => Ok(()),
        }
    }

    fn initiate_download(
        &mut self,
        mux: Mux,
        data: InitiateData,
        od: &mut dyn ObjectAccess,
        out: &mut ServerStep,
    ) {
        self.last_mux = mux;
        if let Some(bytes) = data.expedited_bytes() {
            let len = bytes.len();
            match od.write(mux.index, mux.sub, bytes) {
                Ok(()) => {
                    self.counters.completed += 1;
                    self.send(Response::InitiateDownload { mux }, out);
                    out.events.push(ServerEvent::Downloaded { mux, len });
                }
                Err(code) => self.refuse(mux, code, out),
            }
            return;
        }
        let InitiateData::Segmented { size } = data else {
            unreachable!("non-expedited initiate data is segmented")
        };
        if let Err(e) = self.check_size(size) {
            self.state = State::Download {
                mux,
                size,
                buf: Vec::new(),
                toggle: false,
            };
            return self.protocol_error(e, out);
        }
        if let Err(code) = od.check_write(mux.index, mux.sub, size) {
            return self.refuse(mux, code, out);
        }
        let capacity = size.map_or(0, |s| s as usize);
        self.state = State::Download {
            mux,
            size,
            buf: Vec::with_capacity(capacity),
            toggle: false,
        };
        self.send(Response::InitiateDownload { mux }, out);
    }

    fn download_segment(
        &mut self,
        toggle: bool,
        last: bool,
        data: SegmentData,
        od: &mut dyn ObjectAccess,
        out: &mut ServerStep,
    ) {
        let max = self.config.max_download;
        let State::Download {
            mux,
            size,
            buf,
            toggle: expected,
        } = &mut self.state
        else {
            return;
        };
        let (mux, size) = (*mux, *size);
        if toggle != *expected {
            let expected = u8::from(*expected);
            return self.protocol_error(ProtocolError::Toggle { expected }, out);
        }
        buf.extend_from_slice(data.as_slice());
        let received = buf.len();
        if received > max {
            let error = ProtocolError::TooLarge {
                size: received as u64,
                limit: max,
            };
            return self.protocol_error(error, out);
        }
        if let Some(indicated) = size {
            if received > indicated as usize || (last && received != indicated as usize) {
                let error = ProtocolError::SizeMismatch {
                    indicated,
                    received,
                };
                return self.protocol_error(error, out);
            }
        }
        *expected = !*expected;
        if !last {
            return self.send(Response::DownloadSegment { toggle }, out);
        }
        let buf = std::mem::take(buf);
        match od.write(mux.index, mux.sub, &buf) {
            Ok(()) => {
                self.counters.completed += 1;
                self.send(Response::DownloadSegment { toggle }, out);
                out.events.push(ServerEvent::Downloaded {
                    mux,
                    len: buf.len(),
                });
                self.reset();
            }
            Err(code) => self.refuse(mux, code, out),
        }
    }

    fn initiate_upload(&mut self, mux: Mux, od: &mut dyn ObjectAccess, out: &mut ServerStep) {
        self.last_mux = mux;
        let data = match od.read(mux.index, mux.sub) {
            Ok(d) => d,
            Err(code) => return self.refuse(mux, code, out),
        };
        self.start_upload(mux, data, out);
    }

    /// Answers an upload initiate with `data`: expedited if it fits, segmented otherwise.
    fn start_upload(&mut self, mux: Mux, data: Vec<u8>, out: &mut ServerStep) {
        if let Some(inline) = InitiateData::expedited(&data) {
            self.counters.completed += 1;
            self.send(Response::InitiateUpload { mux, data: inline }, out);
            out.events.push(ServerEvent::Uploaded {
                mux,
                len: data.len(),
            });
            return;
        }
        let Ok(size) = u32::try_from(data.len()) else {
            return self.refuse(mux, AbortCode::LengthTooHigh, out);
        };
        self.send(
            Response::InitiateUpload {
                mux,
                data: InitiateData::Segmented { size: Some(size) },
            },
            out,
        );
        self.state = State::Upload {
            mux,
            data,
            pos: 0,
            toggle: false,
        };
    }

    fn upload_segment(&mut self, toggle: bool, out: &mut ServerStep) {
        let State::Upload {
            mux,
            data,
            pos,
            toggle: expected,
        } = &mut self.state
        else {
            return;
        };
        if toggle != *expected {
            let expected = u8::from(*expected);
            return self.protocol_error(ProtocolError::Toggle { expected }, out);
        }
        let end = (*pos + 7).min(data.len());
        let chunk = SegmentData::new(&data[*pos..end]).unwrap_or_default();
        let last = end == data.len();
        *pos = end;
        *expected = !*expected;
        let (mux, len) = (*mux, data.len());
        self.send(
            Response::UploadSegment {
                toggle,
                last,
                data: chunk,
            },
            out,
        );
        if last {
            self.counters.completed += 1;
            out.events.push(ServerEvent::Uploaded { mux, len });
            self.reset();
        }
    }

    fn initiate_block_download(
        &mut self,
        mux: Mux,
        crc: bool,
        size: Option<u32>,
        od: &mut dyn ObjectAccess,
        out: &mut ServerStep,
    ) {
        self.last_mux = mux;
        if !self.config.block_transfer {
            return self.refuse(mux, AbortCode::InvalidCommandSpecifier, out);
        }
        if let Err(e) = self.check_size(size) {
            self.counters.record(&e);
            self.send_abort(mux, e.abort_code(), out);
            out.events.push(ServerEvent::Protocol { mux, error: e });
            return;
        }
        if let Err(code) = od.check_write(mux.index, mux.sub, size) {
            return self.refuse(mux, code, out);
        }
        let blksize = self.config.block_size;
        // The server always computes CRCs; it is used when the client can too.
        self.state = State::BlockDownload {
            mux,
            crc,
            size,
            buf: Vec::new(),
            next_seq: 1,
            blksize,
            finished: false,
        };
        self.send(
            Response::BlockDownloadInitiate {
                mux,
                crc: true,
                blksize,
            },
            out,
        );
    }

    fn block_download_segment(&mut self, seg: BlockSegment, out: &mut ServerStep) {
        let max = self.config.max_download;
        let State::BlockDownload {
            buf,
            next_seq,
            blksize,
            finished,
            ..
        } = &mut self.state
        else {
            return;
        };
        if seg.seqno > *blksize {
            let error = ProtocolError::Sequence {
                expected: *next_seq,
                got: seg.seqno,
            };
            return self.protocol_error(error, out);
        }
        let in_order = seg.seqno == *next_seq;
        if in_order {
            buf.extend_from_slice(&seg.data);
            *next_seq += 1;
            if buf.len() > max + 7 {
                let error = ProtocolError::TooLarge {
                    size: buf.len() as u64,
                    limit: max,
                };
                return self.protocol_error(error, out);
            }
        }
        // CiA 301: after a lost segment, the server ignores the rest of the sub-block and
        // acknowledges the last in-order one when the sub-block ends; the client resends from
        // there.
        if seg.seqno == *blksize || (seg.last && in_order) {
            let ackseq = *next_seq - 1;
            *finished = seg.last && in_order;
            *next_seq = 1;
            let blksize = *blksize;
            self.send(Response::BlockDownloadAck { ackseq, blksize }, out);
        } else if seg.last {
            // The final segment out of order: ask for a resend from the last good one.
            let ackseq = *next_seq - 1;
            *next_seq = 1;
            let blksize = *blksize;
            self.send(Response::BlockDownloadAck { ackseq, blksize }, out);
        }
    }

    fn block_download_end(
        &mut self,
        unused: u8,
        crc: u16,
        od: &mut dyn ObjectAccess,
        out: &mut ServerStep,
    ) {
        let State::BlockDownload {
            mux,
            crc: use_crc,
            size,
            buf,
            ..
        } = &mut self.state
        else {
            return;
        };
        let (mux, use_crc, size) = (*mux, *use_crc, *size);
        let mut data = std::mem::take(buf);
        let keep = data.len().saturating_sub(usize::from(unused));
        data.truncate(keep);
        if let Some(indicated) = size {
            if data.len() != indicated as usize {
                let error = ProtocolError::SizeMismatch {
                    indicated,
                    received: data.len(),
                };
                return self.protocol_error(error, out);
            }
        }
        if data.len() > self.config.max_download {
            let error = ProtocolError::TooLarge {
                size: data.len() as u64,
                limit: self.config.max_download,
            };
            return self.protocol_error(error, out);
        }
        if use_crc {
            let computed = crc16(&data);
            if computed != crc {
                let error = ProtocolError::Crc {
                    received: crc,
                    computed,
                };
                return self.protocol_error(error, out);
            }
        }
        match od.write(mux.index, mux.sub, &data) {
            Ok(()) => {
                self.counters.completed += 1;
                self.send(Response::BlockDownloadEnd, out);
                out.events.push(ServerEvent::Downloaded {
                    mux,
                    len: data.len(),
                });
                self.reset();
            }
            Err(code) => self.refuse(mux, code, out),
        }
    }

    fn initiate_block_upload(
        &mut self,
        mux: Mux,
        crc: bool,
        blksize: u8,
        pst: u8,
        od: &mut dyn ObjectAccess,
        out: &mut ServerStep,
    ) {
        self.last_mux = mux;
        if !self.config.block_transfer {
            return self.refuse(mux, AbortCode::InvalidCommandSpecifier, out);
        }
        let data = match od.read(mux.index, mux.sub) {
            Ok(d) => d,
            Err(code) => return self.refuse(mux, code, out),
        };
        // Protocol switch threshold: small data goes faster as a normal upload.
        if pst != 0 && data.len() <= usize::from(pst) {
            return self.start_upload(mux, data, out);
        }
        let Ok(size) = u32::try_from(data.len()) else {
            return self.refuse(mux, AbortCode::LengthTooHigh, out);
        };
        self.send(
            Response::BlockUploadInitiate {
                mux,
                crc: true,
                size: Some(size),
            },
            out,
        );
        self.state = State::BlockUploadInit {
            mux,
            crc,
            data,
            blksize,
        };
    }

    fn block_upload_start(&mut self, out: &mut ServerStep) {
        let State::BlockUploadInit {
            mux,
            crc,
            data,
            blksize,
        } = std::mem::replace(&mut self.state, State::Idle)
        else {
            return;
        };
        self.send_sub_block(mux, crc, data, 0, blksize, out);
    }

    fn send_sub_block(
        &mut self,
        mux: Mux,
        crc: bool,
        data: Vec<u8>,
        start: usize,
        blksize: u8,
        out: &mut ServerStep,
    ) {
        let total = block_segments(data.len());
        let first = start / 7;
        let count = (total - first).min(usize::from(blksize));
        for i in 0..count {
            let seg_index = first + i;
            let lo = (seg_index * 7).min(data.len());
            let hi = (lo + 7).min(data.len());
            let mut chunk = [0u8; 7];
            chunk[..hi - lo].copy_from_slice(&data[lo..hi]);
            let seg = BlockSegment {
                seqno: (i + 1) as u8,
                last: seg_index + 1 == total,
                data: chunk,
            };
            out.frames.push(CanFrame::new_unchecked(
                self.response_cob_id(),
                &seg.encode(),
            ));
        }
        self.state = State::BlockUpload {
            mux,
            crc,
            data,
            start,
            sent: count as u8,
        };
    }

    fn block_upload_ack(&mut self, ackseq: u8, blksize: u8, out: &mut ServerStep) {
        let State::BlockUpload {
            mux,
            crc,
            data,
            start,
            sent,
        } = std::mem::replace(&mut self.state, State::Idle)
        else {
            return;
        };
        if ackseq > sent {
            self.state = State::BlockUpload {
                mux,
                crc,
                data,
                start,
                sent,
            };
            let error = ProtocolError::Sequence {
                expected: sent,
                got: ackseq,
            };
            return self.protocol_error(error, out);
        }
        let acked = start + usize::from(ackseq) * 7;
        let total = block_segments(data.len());
        if acked / 7 >= total {
            let unused = (total * 7 - data.len()) as u8;
            let crc_value = if crc { crc16_update(0, &data) } else { 0 };
            self.send(
                Response::BlockUploadEnd {
                    unused,
                    crc: crc_value,
                },
                out,
            );
            self.state = State::BlockUploadEnd {
                mux,
                len: data.len(),
            };
        } else {
            self.send_sub_block(mux, crc, data, acked, blksize, out);
        }
    }
}

#[cfg(test)]
mod tests {
    //! Frames are written by hand from CiA 301, not produced by the codec under test.
    use super::*;
    use std::collections::BTreeMap;

    /// A tiny OD: 0x1000:00 u32 device type, 0x1008:00 device name (read-only), 0x6040:00
    /// u16 controlword, 0x2000:01 domain (any length).
    pub(crate) struct TestOd(pub BTreeMap<(u16, u8), Vec<u8>>);

    impl TestOd {
        pub(crate) fn new() -> Self {
            let mut m = BTreeMap::new();
            m.insert((0x1000, 0), 0x0002_0192u32.to_le_bytes().to_vec());
            m.insert((0x1008, 0), b"urcan emulated drive".to_vec());
            m.insert((0x6040, 0), vec![0, 0]);
            m.insert((0x2000, 1), vec![]);
            Self(m)
        }
    }

    impl ObjectAccess for TestOd {
        fn read(&mut self, index: u16, sub: u8) -> Result<Vec<u8>, AbortCode> {
            self.0
                .get(&(index, sub))
                .cloned()
                .ok_or(AbortCode::ObjectDoesNotExist)
        }
        fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), AbortCode> {
            match (index, sub) {
                (0x1000, 0) | (0x1008, 0) => Err(AbortCode::WriteOfReadOnly),
                (0x6040, 0) if data.len() != 2 => Err(AbortCode::LengthMismatch),
                k if self.0.contains_key(&k) => {
                    self.0.insert(k, data.to_vec());
                    Ok(())
                }
                _ => Err(AbortCode::ObjectDoesNotExist),
            }
        }
        fn check_write(&mut self, index: u16, sub: u8, _: Option<u32>) -> Result<(), AbortCode> {
            match (index, sub) {
                (0x1000, 0) | (0x1008, 0) => Err(AbortCode::WriteOfReadOnly),
                k if self.0.contains_key(&k) => Ok(()),
                _ => Err(AbortCode::ObjectDoesNotExist),
            }
        }
    }

    fn frame(s: &str) -> CanFrame {
        let (id, data) = s.split_once('#').unwrap();
        let data: Vec<u8> = (0..data.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&data[i..i + 2], 16).unwrap())
            .collect();
        CanFrame::new(u16::from_str_radix(id, 16).unwrap(), &data).unwrap()
    }

    fn frames(step: &ServerStep) -> Vec<String> {
        step.frames.iter().map(|f| f.to_string()).collect()
    }

    /// An instant `us` µs after time 0.
    fn at(us: u64) -> Monotonic {
        Monotonic::from_micros(us)
    }

    fn server() -> (SdoServer, TestOd) {
        (SdoServer::new(5).unwrap(), TestOd::new())
    }

    #[test]
    fn expedited_upload_device_type() {
        let (mut s, mut od) = server();
        let step = s.handle(&frame("605#4000100000000000"), at(0), &mut od);
        assert_eq!(frames(&step), ["585#4300100092010200"]);
        assert_eq!(
            step.events,
            [ServerEvent::Uploaded {
                mux: Mux::new(0x1000, 0),
                len: 4
            }]
        );
        assert_eq!(step.deadline, None);
    }

    #[test]
    fn expedited_download_controlword() {
        let (mut s, mut od) = server();
        let step = s.handle(&frame("605#2B4060000F000000"), at(0), &mut od);
        assert_eq!(frames(&step), ["585#6040600000000000"]);
        assert_eq!(od.0[&(0x6040, 0)], vec![0x0F, 0x00]);
    }

    #[test]
    fn od_refusals_become_aborts() {
        let (mut s, mut od) = server();
        // Missing object 0x6071:00.
        let step = s.handle(&frame("605#4071600000000000"), at(0), &mut od);
        assert_eq!(frames(&step), ["585#8071600000000206"]);
        // Wrong length to 0x6040 (4 bytes): 0x06070010.
        let step = s.handle(&frame("605#234060000F000000"), at(0), &mut od);
        assert_eq!(frames(&step), ["585#8040600010000706"]);
        // Segmented download to a read-only object is refused at initiate: 0x06010002.
        let step = s.handle(&frame("605#2108100014000000"), at(0), &mut od);
        assert_eq!(frames(&step), ["585#8008100002000106"]);
        assert!(!s.is_busy());
    }

    #[test]
    fn segmented_upload_device_name() {
        let (mut s, mut od) = server();
        let step = s.handle(&frame("605#4008100000000000"), at(0), &mut od);
        assert_eq!(frames(&step), ["585#4108100014000000"]);
        assert_eq!(step.deadline, Some(at(1_000_000)));
        // "urcan e" / "mulated" / " drive" — t alternates, last has n = 1, c = 1.
        let step = s.handle(&frame("605#6000000000000000"), at(10), &mut od);
        assert_eq!(frames(&step), ["585#00757263616E2065"]);
        let step = s.handle(&frame("605#7000000000000000"), at(20), &mut od);
        assert_eq!(frames(&step), ["585#106D756C61746564"]);
        let step = s.handle(&frame("605#6000000000000000"), at(30), &mut od);
        assert_eq!(frames(&step), ["585#0320647269766500"]);
        assert_eq!(
            step.events,
            [ServerEvent::Uploaded {
                mux: Mux::new(0x1008, 0),
                len: 20
            }]
        );
        assert!(!s.is_busy());
    }

    #[test]
    fn segmented_download_written_once_complete() {
        let (mut s, mut od) = server();
        // 9 bytes to 0x2000:01: initiate 0x21 size 9.
        let step = s.handle(&frame("605#2100200109000000"), at(0), &mut od);
        assert_eq!(frames(&step), ["585#6000200100000000"]);
        let step = s.handle(&frame("605#0001020304050607"), at(1), &mut od);
        assert_eq!(frames(&step), ["585#2000000000000000"]);
        assert_eq!(
            od.0[&(0x2000, 1)],
            Vec::<u8>::new(),
            "not written before completion"
        );
        // t = 1, 2 bytes (n = 5), c = 1: 0x1B.
        let step = s.handle(&frame("605#1B08090000000000"), at(2), &mut od);
        assert_eq!(frames(&step), ["585#3000000000000000"]);
        assert_eq!(od.0[&(0x2000, 1)], (1..=9).collect::<Vec<u8>>());
    }

    #[test]
    fn python_canopen_unsized_download_with_empty_last_segment() {
        let (mut s, mut od) = server();
        // python-canopen without size: 0x20, then full segments, closed by 0x0F|t (no data).
        s.handle(&frame("605#2000200100000000"), at(0), &mut od);
        s.handle(&frame("605#0001020304050607"), at(1), &mut od);
        let step = s.handle(&frame("605#1F00000000000000"), at(2), &mut od);
        assert_eq!(frames(&step), ["585#3000000000000000"]);
        assert_eq!(od.0[&(0x2000, 1)], (1..=7).collect::<Vec<u8>>());
    }

    #[test]
    fn toggle_error_aborts() {
        let (mut s, mut od) = server();
        s.handle(&frame("605#4008100000000000"), at(0), &mut od);
        let step = s.handle(&frame("605#7000000000000000"), at(1), &mut od);
        assert_eq!(frames(&step), ["585#8008100000000305"]);
        assert!(matches!(
            step.events[..],
            [ServerEvent::Protocol {
                error: ProtocolError::Toggle { expected: 0 },
                ..
            }]
        ));
        assert_eq!(s.counters().toggle_errors, 1);
        assert!(!s.is_busy());
    }

    #[test]
    fn unknown_and_unexpected_commands_abort() {
        let (mut s, mut od) = server();
        // ccs = 7 is reserved.
        let step = s.handle(&frame("605#E000100000000000"), at(0), &mut od);
        assert_eq!(frames(&step), ["585#8000000001000405"]);
        // Upload segment while idle.
        let step = s.handle(&frame("605#6000000000000000"), at(0), &mut od);
        assert_eq!(frames(&step), ["585#8000000001000405"]);
        assert_eq!(s.counters().invalid_command, 2);
    }

    #[test]
    fn wrong_dlc_is_not_silent() {
        let (mut s, mut od) = server();
        let step = s.handle(&frame("605#40001000"), at(0), &mut od);
        assert_eq!(frames(&step), ["585#8000000001000405"]);
        assert_eq!(s.counters().wrong_length, 1);
        // Other COB-IDs are not ours: ignored.
        let step = s.handle(&frame("606#4000100000000000"), at(0), &mut od);
        assert!(step.frames.is_empty() && step.events.is_empty());
    }

    #[test]
    fn block_transfer_disabled_answers_with_abort() {
        let mut s = SdoServer::with_config(
            5,
            ServerConfig {
                block_transfer: false,
                ..ServerConfig::default()
            },
        )
        .unwrap();
        let mut od = TestOd::new();
        let step = s.handle(&frame("605#A40810007F000000"), at(0), &mut od);
        assert_eq!(frames(&step), ["585#8008100001000405"]);
        let step = s.handle(&frame("605#C600200109000000"), at(0), &mut od);
        assert_eq!(frames(&step), ["585#8000200101000405"]);
    }

    #[test]
    fn timeout_aborts_and_resets() {
        let (mut s, mut od) = server();
        s.handle(&frame("605#2100200109000000"), at(0), &mut od);
        assert!(s.poll(at(999_999)).frames.is_empty());
        let step = s.poll(at(1_000_000));
        assert_eq!(frames(&step), ["585#8000200100000405"]);
        assert_eq!(
            step.events,
            [ServerEvent::Timeout {
                mux: Mux::new(0x2000, 1)
            }]
        );
        assert!(!s.is_busy());
        assert_eq!(s.next_deadline(), None);
    }

    #[test]
    fn new_initiate_supersedes_running_transfer() {
        let (mut s, mut od) = server();
        s.handle(&frame("605#2100200109000000"), at(0), &mut od);
        s.handle(&frame("605#0001020304050607"), at(1), &mut od);
        let step = s.handle(&frame("605#4000100000000000"), at(2), &mut od);
        assert_eq!(frames(&step), ["585#4300100092010200"]);
        assert_eq!(
            step.events[0],
            ServerEvent::Superseded {
                mux: Mux::new(0x2000, 1)
            }
        );
        assert_eq!(
            od.0[&(0x2000, 1)],
            Vec::<u8>::new(),
            "partial download discarded"
        );
    }

    #[test]
    fn client_abort_is_not_answered() {
        let (mut s, mut od) = server();
        s.handle(&frame("605#4008100000000000"), at(0), &mut od);
        let step = s.handle(&frame("605#8000000000000405"), at(1), &mut od);
        assert!(step.frames.is_empty());
        assert!(!s.is_busy());
        assert_eq!(s.counters().aborts_received, 1);
    }

    #[test]
    fn size_mismatch_on_download() {
        let (mut s, mut od) = server();
        // Announces 9, sends 7 and claims last.
        s.handle(&frame("605#2100200109000000"), at(0), &mut od);
        let step = s.handle(&frame("605#0101020304050607"), at(1), &mut od);
        assert_eq!(frames(&step), ["585#8000200110000706"]);
        assert_eq!(s.counters().size_errors, 1);
    }

    #[test]
    fn block_download_by_hand() {
        let (mut s, mut od) = server();
        // 9 bytes, CRC, size: C6 / response A4 blksize 7F.
        let step = s.handle(&frame("605#C600200109000000"), at(0), &mut od);
        assert_eq!(frames(&step), ["585#A40020017F000000"]);
        assert!(s
            .handle(&frame("605#0101020304050607"), at(1), &mut od)
            .frames
            .is_empty());
        // Last segment seqno 2: 0x82; ack A2 ackseq 2 blksize 7F.
        let step = s.handle(&frame("605#8208090000000000"), at(2), &mut od);
        assert_eq!(frames(&step), ["585#A2027F0000000000"]);
        // End: n = 5 → 0xC1 | 5<<2 = 0xD5, CRC of 01..09.
        let crc = crc16(&[1, 2, 3, 4, 5, 6, 7, 8, 9]).to_le_bytes();
        let end = format!("605#D5{:02X}{:02X}0000000000", crc[0], crc[1]);
        let step = s.handle(&frame(&end), at(3), &mut od);
        assert_eq!(frames(&step), ["585#A100000000000000"]);
        assert_eq!(od.0[&(0x2000, 1)], (1..=9).collect::<Vec<u8>>());
    }

    #[test]
    fn block_download_bad_crc() {
        let (mut s, mut od) = server();
        s.handle(&frame("605#C600200109000000"), at(0), &mut od);
        s.handle(&frame("605#0101020304050607"), at(1), &mut od);
        s.handle(&frame("605#8208090000000000"), at(2), &mut od);
        let step = s.handle(&frame("605#D500000000000000"), at(3), &mut od);
        assert_eq!(frames(&step), ["585#8000200104000405"]);
        assert_eq!(s.counters().block_errors, 1);
    }

    #[test]
    fn block_upload_by_hand() {
        let (mut s, mut od) = server();
        // Initiate: A4 blksize 7F pst 0 → C6 size 20.
        let step = s.handle(&frame("605#A40810007F000000"), at(0), &mut od);
        assert_eq!(frames(&step), ["585#C608100014000000"]);
        let step = s.handle(&frame("605#A300000000000000"), at(1), &mut od);
        assert_eq!(
            frames(&step),
            [
                "585#01757263616E2065",
                "585#026D756C61746564",
                "585#8320647269766500"
            ]
        );
        let step = s.handle(&frame("605#A2037F0000000000"), at(2), &mut od);
        let crc = crc16(b"urcan emulated drive").to_le_bytes();
        // End: n = 1 → 0xC1 | 1<<2 = 0xC5.
        assert_eq!(
            frames(&step),
            [format!("585#C5{:02X}{:02X}0000000000", crc[0], crc[1])]
        );
        let step = s.handle(&frame("605#A100000000000000"), at(3), &mut od);
        assert!(step.frames.is_empty());
        assert_eq!(
            step.events,
            [ServerEvent::Uploaded {
                mux: Mux::new(0x1008, 0),
                len: 20
            }]
        );
    }

    #[test]
    fn python_canopen_transcripts() {
        // Request frames recorded from python-canopen 2.4.1's SdoClient talking to this server.
        let (mut s, mut od) = server();
        // download(0x2000, 1, b"") → segmented, size 0, one empty last segment.
        assert_eq!(
            frames(&s.handle(&frame("605#2100200100000000"), at(0), &mut od)),
            ["585#6000200100000000"]
        );
        assert_eq!(
            frames(&s.handle(&frame("605#0F00000000000000"), at(1), &mut od)),
            ["585#2000000000000000"]
        );
        // open(0x1008, 0, "rb", block_transfer=True): CRC requested, blksize 127, pst 0.
        let step = s.handle(&frame("605#A40810007F000000"), at(2), &mut od);
        assert_eq!(frames(&step), ["585#C608100014000000"]);
        assert_eq!(
            s.handle(&frame("605#A300000000000000"), at(3), &mut od)
                .frames
                .len(),
            3
        );
        let step = s.handle(&frame("605#A2037F0000000000"), at(4), &mut od);
        assert_eq!(step.frames[0].data()[0], 0xC5);
        let step = s.handle(&frame("605#A100000000000000"), at(5), &mut od);
        assert!(step.frames.is_empty());
        assert_eq!(s.counters().protocol_errors(), 0);
        assert_eq!(s.counters().completed, 2);
    }

    #[test]
    fn block_upload_pst_switches_to_normal_upload() {
        let (mut s, mut od) = server();
        // pst = 4 and the object is 4 bytes: expedited answer.
        let step = s.handle(&frame("605#A40010007F040000"), at(0), &mut od);
        assert_eq!(frames(&step), ["585#4300100092010200"]);
    }
}
