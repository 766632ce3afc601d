//! SDO client: the master side. One transfer at a time per server node, any number of nodes
//! in parallel (the bus has one SDO channel per node, so parallelism across nodes is free and
//! within a node impossible).
//!
//! Every transfer ends in exactly one [`Completion`], whether by success, a device's abort,
//! a protocol error or a timeout; a transfer never just disappears.
//!
//! Behaviour:
//! - Downloads of 1..=4 bytes are expedited, others segmented (with size indicated);
//!   [`SdoClient::start_block_download`] / [`SdoClient::start_block_upload`] use block transfer.
//! - Upload responses are accepted expedited (with or without size), segmented (with or
//!   without size) and, for block uploads, as a protocol switch to a normal upload.
//! - A protocol error makes the client send an abort with the CiA 301 code, so the server
//!   drops the transfer too. A timeout sends abort 0x0504_0000 (as python-canopen does).
//! - Responses for a node with no running transfer (late answers after a timeout) are
//!   counted in [`SdoCounters::unexpected`] and otherwise ignored: the transfer they belonged
//!   to has already completed with an error, and answering them would only add noise.

use std::collections::BTreeMap;

use super::codec::{
    crc16, is_abort, BlockSegment, InitiateData, Mux, Request, Response, SegmentData,
    MAX_BLOCK_SIZE, RESPONSE_COB_BASE,
};
use super::{valid_node, AbortCode, ProtocolError, SdoCounters, SdoError};
use crate::canopen::{CanFrame, Micros, Monotonic};

/// Tunables of an [`SdoClient`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClientConfig {
    /// Time to wait for each response. Default 500 ms: above python-canopen's 0.3 s, below
    /// the server's 1 s, so a slow server is not aborted by the client first. Long enough
    /// for an EEPROM store on a drive.
    pub timeout: Micros,
    /// Largest upload accepted (abort 0x0504_0005 above it). Default 1 MiB.
    pub max_upload: usize,
    /// Block size the client asks for in block uploads, 1..=127. Default 127.
    pub block_size: u8,
}

impl Default for ClientConfig {
    fn default() -> Self {
        Self {
            timeout: 500_000,
            max_upload: 1 << 20,
            block_size: MAX_BLOCK_SIZE,
        }
    }
}

/// Successful result of a transfer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// Upload done: the object's bytes (little-endian as on the wire).
    Upload(Vec<u8>),
    /// Download done: the server confirmed the write.
    Download,
}

/// The end of one transfer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Completion {
    /// Server node id.
    pub node: u8,
    /// Object transferred.
    pub mux: Mux,
    /// The bytes read or the confirmed write, or why the transfer failed.
    pub result: Result<Outcome, SdoError>,
    /// The transfer was a download (a write).
    pub download: bool,
}

impl Completion {
    /// A write that failed other than by the device's refusal (a timeout, a broken exchange):
    /// the server may have applied it. Such a write must not be repeated blindly; read the
    /// object back, or repeat it only where writing it twice is known to be harmless.
    pub fn write_in_doubt(&self) -> bool {
        self.download && matches!(&self.result, Err(e) if !e.is_device_answer())
    }
}

/// Output of one client call.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ClientStep {
    /// Frames to send, in order.
    pub frames: Vec<CanFrame>,
    /// Transfers that ended.
    pub completions: Vec<Completion>,
    /// When to call [`SdoClient::poll`] next (`None`: nothing running).
    pub deadline: Option<Monotonic>,
}

#[derive(Debug, Clone)]
enum Phase {
    UploadInit,
    Upload {
        buf: Vec<u8>,
        size: Option<u32>,
        /// Toggle of the outstanding segment request.
        toggle: bool,
    },
    DownloadInit {
        data: Vec<u8>,
    },
    /// Segment `[pos - sent_len, pos)` with `toggle` is outstanding.
    Download {
        data: Vec<u8>,
        pos: usize,
        toggle: bool,
        last: bool,
    },
    BlockUploadInit,
    BlockUpload {
        buf: Vec<u8>,
        size: Option<u32>,
        crc: bool,
        next_seq: u8,
        /// Last segment received; waiting for the end frame.
        finished: bool,
    },
    BlockDownloadInit {
        data: Vec<u8>,
    },
    /// A sub-block starting at byte `start` with `sent` segments is outstanding.
    BlockDownload {
        data: Vec<u8>,
        crc: bool,
        start: usize,
        sent: u8,
    },
    BlockDownloadEnd,
}

impl Phase {
    fn is_download(&self) -> bool {
        matches!(
            self,
            Phase::DownloadInit { .. }
                | Phase::Download { .. }
                | Phase::BlockDownloadInit { .. }
                | Phase::BlockDownload { .. }
                | Phase::BlockDownloadEnd
        )
    }
}

#[derive(Debug, Clone)]
struct Transfer {
    mux: Mux,
    deadline: Monotonic,
    phase: Phase,
}

/// Result of processing one response inside a transfer.
enum Next {
    /// Keep going (frames already queued).
    Continue,
    Done(Outcome),
    Fail(SdoError),
}

/// An SDO client for any number of server nodes.
#[derive(Debug, Clone, Default)]
pub struct SdoClient {
    config: ClientConfig,
    transfers: BTreeMap<u8, Transfer>,
    counters: SdoCounters,
}

fn block_segments(len: usize) -> usize {
    len.div_ceil(7).max(1)
}

impl SdoClient {
    /// A client with default configuration.
    pub fn new() -> Self {
        Self::default()
    }

    /// A client with the given configuration.
    pub fn with_config(mut config: ClientConfig) -> Self {
        config.block_size = config.block_size.clamp(1, MAX_BLOCK_SIZE);
        Self {
            config,
            ..Self::default()
        }
    }

    /// True while a transfer to `node` runs.
    pub fn is_busy(&self, node: u8) -> bool {
        self.transfers.contains_key(&node)
    }

    /// Earliest deadline of all running transfers.
    pub fn next_deadline(&self) -> Option<Monotonic> {
        self.transfers.values().map(|t| t.deadline).min()
    }

    /// What happened so far.
    pub fn counters(&self) -> &SdoCounters {
        &self.counters
    }

    fn begin(&mut self, node: u8, mux: Mux, now: Monotonic, phase: Phase) -> Result<(), SdoError> {
        if !valid_node(node) {
            return Err(SdoError::InvalidNode(node));
        }
        if let Some(t) = self.transfers.get(&node) {
            return Err(SdoError::Busy {
                node,
                index: t.mux.index,
                sub: t.mux.sub,
            });
        }
        let deadline = now.saturating_add(self.config.timeout);
        self.transfers.insert(
            node,
            Transfer {
                mux,
                deadline,
                phase,
            },
        );
        Ok(())
    }

    /// Starts reading `index:sub` from `node`; returns the frame to send.
    pub fn start_upload(
        &mut self,
        node: u8,
        index: u16,
        sub: u8,
        now: Monotonic,
    ) -> Result<CanFrame, SdoError> {
        let mux = Mux::new(index, sub);
        self.begin(node, mux, now, Phase::UploadInit)?;
        Ok(Request::InitiateUpload { mux }.to_frame(node))
    }

    /// Starts writing `data` to `index:sub` of `node`: expedited for 1..=4 bytes, segmented
    /// otherwise. Returns the frame to send.
    pub fn start_download(
        &mut self,
        node: u8,
        index: u16,
        sub: u8,
        data: &[u8],
        now: Monotonic,
    ) -> Result<CanFrame, SdoError> {
        let mux = Mux::new(index, sub);
        let initiate = match InitiateData::expedited(data) {
            Some(inline) => inline,
            None => InitiateData::Segmented {
                size: Some(Self::size32(node, mux, data.len())?),
            },
        };
        let phase = Phase::DownloadInit {
            data: data.to_vec(),
        };
        self.begin(node, mux, now, phase)?;
        Ok(Request::InitiateDownload {
            mux,
            data: initiate,
        }
        .to_frame(node))
    }

    /// Starts a block upload (CRC requested, no protocol switch threshold).
    pub fn start_block_upload(
        &mut self,
        node: u8,
        index: u16,
        sub: u8,
        now: Monotonic,
    ) -> Result<CanFrame, SdoError> {
        let mux = Mux::new(index, sub);
        self.begin(node, mux, now, Phase::BlockUploadInit)?;
        Ok(Request::BlockUploadInitiate {
            mux,
            crc: true,
            blksize: self.config.block_size,
            pst: 0,
        }
        .to_frame(node))
    }

    /// Starts a block download of `data` (CRC offered, size indicated).
    pub fn start_block_download(
        &mut self,
        node: u8,
        index: u16,
        sub: u8,
        data: &[u8],
        now: Monotonic,
    ) -> Result<CanFrame, SdoError> {
        let mux = Mux::new(index, sub);
        let size = Self::size32(node, mux, data.len())?;
        let phase = Phase::BlockDownloadInit {
            data: data.to_vec(),
        };
        self.begin(node, mux, now, phase)?;
        Ok(Request::BlockDownloadInitiate {
            mux,
            crc: true,
            size: Some(size),
        }
        .to_frame(node))
    }

    fn size32(node: u8, mux: Mux, len: usize) -> Result<u32, SdoError> {
        u32::try_from(len).map_err(|_| SdoError::DataTooLong {
            node,
            index: mux.index,
            sub: mux.sub,
            len,
        })
    }

    /// Abandons the transfer to `node` (if any), returning the abort frame to send. No
    /// completion is produced: the caller made the decision and already knows; the abort
    /// frame tells the server to drop its side.
    pub fn cancel(&mut self, node: u8, code: AbortCode) -> Option<CanFrame> {
        let t = self.transfers.remove(&node)?;
        self.counters.aborts_sent += 1;
        Some(Request::Abort { mux: t.mux, code }.to_frame(node))
    }

    /// Ends transfers whose deadline has passed: each yields [`SdoError::Timeout`] and an
    /// abort 0x0504_0000 to its server.
    pub fn poll(&mut self, now: Monotonic) -> ClientStep {
        let mut out = ClientStep::default();
        let expired: Vec<u8> = self
            .transfers
            .iter()
            .filter(|(_, t)| now >= t.deadline)
            .map(|(&n, _)| n)
            .collect();
        for node in expired {
            self.time_out(node, &mut out);
        }
        out.deadline = self.next_deadline();
        out
    }

    fn time_out(&mut self, node: u8, out: &mut ClientStep) {
        if let Some(t) = self.transfers.remove(&node) {
            self.counters.timeouts += 1;
            self.counters.aborts_sent += 1;
            out.frames.push(
                Request::Abort {
                    mux: t.mux,
                    code: AbortCode::Timeout,
                }
                .to_frame(node),
            );
            out.completions.push(Completion {
                node,
                mux: t.mux,
                result: Err(SdoError::Timeout {
                    node,
                    index: t.mux.index,
                    sub: t.mux.sub,
                }),
                download: t.phase.is_download(),
            });
        }
    }

    /// Handles one received frame. Frames that are not SDO responses (COB-ID outside
    /// 0x581..=0x5FF) are ignored.
    pub fn handle(&mut self, frame: &CanFrame, now: Monotonic) -> ClientStep {
        let mut out = ClientStep::default();
        let id = frame.id();
        if !(RESPONSE_COB_BASE + 1..=RESPONSE_COB_BASE + 127).contains(&id) {
            out.deadline = self.next_deadline();
            return out;
        }
        let node = (id - RESPONSE_COB_BASE) as u8;
        if self.transfers.get(&node).is_some_and(|t| now >= t.deadline) {
            self.time_out(node, &mut out);
        }
        let Some(mut t) = self.transfers.remove(&node) else {
            self.counters.unexpected += 1;
            out.deadline = self.next_deadline();
            return out;
        };
        let mux = t.mux;
        let download = t.phase.is_download();
        let next = self.step(node, &mut t, frame.data(), &mut out.frames);
        match next {
            Next::Continue => {
                t.deadline = now.saturating_add(self.config.timeout);
                self.transfers.insert(node, t);
            }
            Next::Done(outcome) => {
                self.counters.completed += 1;
                out.completions.push(Completion {
                    node,
                    mux,
                    result: Ok(outcome),
                    download,
                });
            }
            Next::Fail(error) => out.completions.push(Completion {
                node,
                mux,
                result: Err(error),
                download,
            }),
        }
        out.deadline = self.next_deadline();
        out
    }

    /// Records a protocol error, queues the abort frame and builds the error.
    fn protocol(
        &mut self,
        node: u8,
        mux: Mux,
        error: ProtocolError,
        frames: &mut Vec<CanFrame>,
    ) -> Next {
        self.counters.record(&error);
        self.counters.aborts_sent += 1;
        frames.push(
            Request::Abort {
                mux,
                code: error.abort_code(),
            }
            .to_frame(node),
        );
        Next::Fail(SdoError::Protocol {
            node,
            index: mux.index,
            sub: mux.sub,
            error,
        })
    }

    fn step(
        &mut self,
        node: u8,
        t: &mut Transfer,
        data: &[u8],
        frames: &mut Vec<CanFrame>,
    ) -> Next {
        let mux = t.mux;
        // Block data phase: frames are segments, except an abort.
        if matches!(
            t.phase,
            Phase::BlockUpload {
                finished: false,
                ..
            }
        ) && !is_abort(data)
        {
            return match BlockSegment::decode(data) {
                Ok(seg) => self.block_upload_segment(node, t, seg, frames),
                Err(e) => self.protocol(node, mux, e.into(), frames),
            };
        }
        let response = match Response::decode(data) {
            Ok(r) => r,
            Err(e) => return self.protocol(node, mux, e.into(), frames),
        };
        if let Response::Abort { code, .. } = response {
            // Accepted whatever mux it names: on a 1:1 channel it can only be for us.
            self.counters.aborts_received += 1;
            return Next::Fail(SdoError::Aborted {
                node,
                index: mux.index,
                sub: mux.sub,
                code,
            });
        }
        let command = data[0];
        let phase = std::mem::replace(&mut t.phase, Phase::BlockDownloadEnd);
        match (phase, response) {
            (Phase::UploadInit, Response::InitiateUpload { mux: got, data })
            | (Phase::BlockUploadInit, Response::InitiateUpload { mux: got, data }) => {
                if got != mux {
                    return self.wrong_mux(node, mux, got, frames);
                }
                self.upload_initiated(node, t, data, frames)
            }
            (
                Phase::Upload { buf, size, toggle },
                Response::UploadSegment {
                    toggle: got,
                    last,
                    data,
                },
            ) => {
                if got != toggle {
                    let error = ProtocolError::Toggle {
                        expected: u8::from(toggle),
                    };
                    return self.protocol(node, mux, error, frames);
                }
                self.upload_segment(node, t, buf, size, toggle, last, data, frames)
            }
            (Phase::DownloadInit { data }, Response::InitiateDownload { mux: got }) => {
                if got != mux {
                    return self.wrong_mux(node, mux, got, frames);
                }
                if data.len() <= 4 && !data.is_empty() {
                    return Next::Done(Outcome::Download);
                }
                self.send_download_segment(node, t, data, 0, false, frames)
            }
            (
                Phase::Download {
                    data,
                    pos,
                    toggle,
                    last,
                },
                Response::DownloadSegment { toggle: got },
            ) => {
                if got != toggle {
                    let error = ProtocolError::Toggle {
                        expected: u8::from(toggle),
                    };
                    return self.protocol(node, mux, error, frames);
                }
                if last {
                    return Next::Done(Outcome::Download);
                }
                self.send_download_segment(node, t, data, pos, !toggle, frames)
            }
            (
                Phase::BlockUploadInit,
                Response::BlockUploadInitiate {
                    mux: got,
                    crc,
                    size,
                },
            ) => {
                if got != mux {
                    return self.wrong_mux(node, mux, got, frames);
                }
                if let Some(e) = self.check_upload_size(size.map_or(0, u64::from)) {
                    return self.protocol(node, mux, e, frames);
                }
                t.phase = Phase::BlockUpload {
                    buf: Vec::with_capacity(size.unwrap_or(0) as usize),
                    size,
                    crc,
                    next_seq: 1,
                    finished: false,
                };
                frames.push(Request::BlockUploadStart.to_frame(node));
                Next::Continue
            }
            (
                Phase::BlockUpload {
                    buf,
                    size,
                    crc,
                    finished: true,
                    ..
                },
                Response::BlockUploadEnd {
                    unused,
                    crc: received,
                },
            ) => {
                let mut buf = buf;
                buf.truncate(buf.len().saturating_sub(usize::from(unused)));
                if let Some(indicated) = size {
                    if buf.len() != indicated as usize {
                        let error = ProtocolError::SizeMismatch {
                            indicated,
                            received: buf.len(),
                        };
                        return self.protocol(node, mux, error, frames);
                    }
                }
                if crc {
                    let computed = crc16(&buf);
                    if computed != received {
                        let error = ProtocolError::Crc { received, computed };
                        return self.protocol(node, mux, error, frames);
                    }
                }
                frames.push(Request::BlockUploadEnd.to_frame(node));
                Next::Done(Outcome::Upload(buf))
            }
            (
                Phase::BlockDownloadInit { data },
                Response::BlockDownloadInitiate {
                    mux: got,
                    crc,
                    blksize,
                },
            ) => {
                if got != mux {
                    return self.wrong_mux(node, mux, got, frames);
                }
                self.send_sub_block(node, t, data, crc, 0, blksize, frames);
                Next::Continue
            }
            (
                Phase::BlockDownload {
                    data,
                    crc,
                    start,
                    sent,
                },
                Response::BlockDownloadAck { ackseq, blksize },
            ) => {
                if ackseq > sent {
                    let error = ProtocolError::Sequence {
                        expected: sent,
                        got: ackseq,
                    };
                    return self.protocol(node, mux, error, frames);
                }
                let acked = start + usize::from(ackseq) * 7;
                let total = block_segments(data.len());
                if acked / 7 >= total {
                    let unused = (total * 7 - data.len()) as u8;
                    let crc = if crc { crc16(&data) } else { 0 };
                    frames.push(Request::BlockDownloadEnd { unused, crc }.to_frame(node));
                    t.phase = Phase::BlockDownloadEnd;
                } else {
                    self.send_sub_block(node, t, data, crc, acked, blksize, frames);
                }
                Next::Continue
            }
            (Phase::BlockDownloadEnd, Response::BlockDownloadEnd) => Next::Done(Outcome::Download),
            (phase, _) => {
                let expected = match phase {
                    Phase::UploadInit => "an initiate upload response",
                    Phase::Upload { .. } => "an upload segment",
                    Phase::DownloadInit { .. } => "an initiate download response",
                    Phase::Download { .. } => "a download segment response",
                    Phase::BlockUploadInit => "an initiate block upload response",
                    Phase::BlockUpload { .. } => "an end of block upload",
                    Phase::BlockDownloadInit { .. } => "an initiate block download response",
                    Phase::BlockDownload { .. } => "a block download ack",
                    Phase::BlockDownloadEnd => "an end of block download response",
                };
                let error = ProtocolError::Unexpected { command, expected };
                self.protocol(node, mux, error, frames)
            }
        }
    }

    fn wrong_mux(&mut self, node: u8, expected: Mux, got: Mux, frames: &mut Vec<CanFrame>) -> Next {
        self.protocol(
            node,
            expected,
            ProtocolError::WrongMux { expected, got },
            frames,
        )
    }

    fn check_upload_size(&self, size: u64) -> Option<ProtocolError> {
        (size > self.config.max_upload as u64).then_some(ProtocolError::TooLarge {
            size,
            limit: self.config.max_upload,
        })
    }

    fn upload_initiated(
        &mut self,
        node: u8,
        t: &mut Transfer,
        data: InitiateData,
        frames: &mut Vec<CanFrame>,
    ) -> Next {
        if let Some(bytes) = data.expedited_bytes() {
            return Next::Done(Outcome::Upload(bytes.to_vec()));
        }
        let InitiateData::Segmented { size } = data else {
            unreachable!("non-expedited initiate data is segmented")
        };
        if let Some(e) = self.check_upload_size(size.map_or(0, u64::from)) {
            return self.protocol(node, t.mux, e, frames);
        }
        t.phase = Phase::Upload {
            buf: Vec::with_capacity(size.unwrap_or(0) as usize),
            size,
            toggle: false,
        };
        frames.push(Request::UploadSegment { toggle: false }.to_frame(node));
        Next::Continue
    }

    #[allow(clippy::too_many_arguments)]
    fn upload_segment(
        &mut self,
        node: u8,
        t: &mut Transfer,
        mut buf: Vec<u8>,
        size: Option<u32>,
        toggle: bool,
        last: bool,
        data: SegmentData,
        frames: &mut Vec<CanFrame>,
    ) -> Next {
        buf.extend_from_slice(data.as_slice());
        if let Some(e) = self.check_upload_size(buf.len() as u64) {
            return self.protocol(node, t.mux, e, frames);
        }
        if let Some(indicated) = size {
            if buf.len() > indicated as usize || (last && buf.len() != indicated as usize) {
                let error = ProtocolError::SizeMismatch {
                    indicated,
                    received: buf.len(),
                };
                return self.protocol(node, t.mux, error, frames);
            }
        }
        if last {
            return Next::Done(Outcome::Upload(buf));
        }
        t.phase = Phase::Upload {
            buf,
            size,
            toggle: !toggle,
        };
        frames.push(Request::UploadSegment { toggle: !toggle }.to_frame(node));
        Next::Continue
    }

    fn send_download_segment(
        &mut self,
        node: u8,
        t: &mut Transfer,
        data: Vec<u8>,
        pos: usize,
        toggle: bool,
        frames: &mut Vec<CanFrame>,
    ) -> Next {
        let end = (pos + 7).min(data.len());
        let last = end == data.len();
        let chunk = SegmentData::new(&data[pos..end]).unwrap_or_default();
        frames.push(
            Request::DownloadSegment {
                toggle,
                last,
                data: chunk,
            }
            .to_frame(node),
        );
        t.phase = Phase::Download {
            data,
            pos: end,
            toggle,
            last,
        };
        Next::Continue
    }

    #[allow(clippy::too_many_arguments)]
    fn send_sub_block(
        &mut self,
        node: u8,
        t: &mut Transfer,
        data: Vec<u8>,
        crc: bool,
        start: usize,
        blksize: u8,
        frames: &mut Vec<CanFrame>,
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
            frames.push(CanFrame::new_unchecked(
                super::codec::REQUEST_COB_BASE + u16::from(node),
                &seg.encode(),
            ));
        }
        t.phase = Phase::BlockDownload {
            data,
            crc,
            start,
            sent: count as u8,
        };
    }

    fn block_upload_segment(
        &mut self,
        node: u8,
        t: &mut Transfer,
        seg: BlockSegment,
        frames: &mut Vec<CanFrame>,
    ) -> Next {
        let blksize = self.config.block_size;
        let max = self.config.max_upload;
        let mux = t.mux;
        let Phase::BlockUpload {
            buf,
            next_seq,
            finished,
            ..
        } = &mut t.phase
        else {
            return Next::Continue;
        };
        if seg.seqno > blksize {
            let error = ProtocolError::Sequence {
                expected: *next_seq,
                got: seg.seqno,
            };
            return self.protocol(node, mux, error, frames);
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
                return self.protocol(node, mux, error, frames);
            }
        }
        // Same recovery rule as the server's block download: ack the last in-order segment
        // when the sub-block (or the transfer) ends; the server resends the rest.
        if seg.seqno == blksize || seg.last {
            let ackseq = *next_seq - 1;
            *finished = seg.last && in_order;
            *next_seq = 1;
            frames.push(Request::BlockUploadAck { ackseq, blksize }.to_frame(node));
        }
        Next::Continue
    }
}

#[cfg(test)]
mod tests {
    //! Frames are written by hand from CiA 301, not produced by the codec under test.
    use super::*;

    /// An instant `us` µs after time 0.
    fn at(us: u64) -> Monotonic {
        Monotonic::from_micros(us)
    }

    fn frame(s: &str) -> CanFrame {
        let (id, data) = s.split_once('#').unwrap();
        let data: Vec<u8> = (0..data.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&data[i..i + 2], 16).unwrap())
            .collect();
        CanFrame::new(u16::from_str_radix(id, 16).unwrap(), &data).unwrap()
    }

    fn strs(frames: &[CanFrame]) -> Vec<String> {
        frames.iter().map(|f| f.to_string()).collect()
    }

    #[test]
    fn expedited_upload() {
        let mut c = SdoClient::new();
        let f = c.start_upload(5, 0x1000, 0, at(0)).unwrap();
        assert_eq!(f.to_string(), "605#4000100000000000");
        let step = c.handle(&frame("585#4300100092010200"), at(100));
        assert!(step.frames.is_empty());
        assert_eq!(
            step.completions,
            [Completion {
                node: 5,
                mux: Mux::new(0x1000, 0),
                result: Ok(Outcome::Upload(vec![0x92, 0x01, 0x02, 0x00])),
                download: false,
            }]
        );
        assert!(!c.is_busy(5));
    }

    #[test]
    fn expedited_upload_without_size_takes_four_bytes() {
        let mut c = SdoClient::new();
        c.start_upload(5, 0x6041, 0, at(0)).unwrap();
        let step = c.handle(&frame("585#4241600037020000"), at(1));
        assert_eq!(
            step.completions[0].result,
            Ok(Outcome::Upload(vec![0x37, 0x02, 0, 0]))
        );
    }

    #[test]
    fn expedited_download() {
        let mut c = SdoClient::new();
        let f = c
            .start_download(5, 0x6040, 0, &[0x0F, 0x00], at(0))
            .unwrap();
        assert_eq!(f.to_string(), "605#2B4060000F000000");
        let step = c.handle(&frame("585#6040600000000000"), at(1));
        assert_eq!(step.completions[0].result, Ok(Outcome::Download));
    }

    #[test]
    fn segmented_upload_without_size() {
        let mut c = SdoClient::new();
        c.start_upload(5, 0x1008, 0, at(0)).unwrap();
        let step = c.handle(&frame("585#4008100000000000"), at(1));
        assert_eq!(strs(&step.frames), ["605#6000000000000000"]);
        let step = c.handle(&frame("585#00757263616E2065"), at(2));
        assert_eq!(strs(&step.frames), ["605#7000000000000000"]);
        // t = 1, 1 byte (n = 6 → 0x0C), c = 1: 0x1D.
        let step = c.handle(&frame("585#1D6D000000000000"), at(3));
        assert!(step.frames.is_empty());
        assert_eq!(
            step.completions[0].result,
            Ok(Outcome::Upload(b"urcan em".to_vec()))
        );
    }

    #[test]
    fn segmented_download() {
        let mut c = SdoClient::new();
        let f = c
            .start_download(5, 0x2000, 1, &[1, 2, 3, 4, 5, 6, 7, 8, 9], at(0))
            .unwrap();
        assert_eq!(f.to_string(), "605#2100200109000000");
        let step = c.handle(&frame("585#6000200100000000"), at(1));
        assert_eq!(strs(&step.frames), ["605#0001020304050607"]);
        let step = c.handle(&frame("585#2000000000000000"), at(2));
        assert_eq!(strs(&step.frames), ["605#1B08090000000000"]);
        let step = c.handle(&frame("585#3000000000000000"), at(3));
        assert_eq!(step.completions[0].result, Ok(Outcome::Download));
    }

    #[test]
    fn empty_download_is_segmented_with_empty_last_segment() {
        let mut c = SdoClient::new();
        let f = c.start_download(5, 0x2000, 1, &[], at(0)).unwrap();
        assert_eq!(f.to_string(), "605#2100200100000000");
        let step = c.handle(&frame("585#6000200100000000"), at(1));
        assert_eq!(strs(&step.frames), ["605#0F00000000000000"]);
    }

    #[test]
    fn abort_from_device_is_a_device_answer() {
        let mut c = SdoClient::new();
        c.start_upload(5, 0x6071, 0, at(0)).unwrap();
        let step = c.handle(&frame("585#8071600000000206"), at(1));
        assert!(step.frames.is_empty(), "never answer an abort");
        let err = step.completions[0].result.clone().unwrap_err();
        assert!(err.is_device_answer());
        assert_eq!(
            err.to_string(),
            "node 5: SDO access to 0x6071:00 aborted by the device: \
             0x06020000 (object does not exist in the object dictionary)"
        );
    }

    #[test]
    fn wrong_mux_in_response() {
        let mut c = SdoClient::new();
        c.start_upload(5, 0x1000, 0, at(0)).unwrap();
        let step = c.handle(&frame("585#4318100001000000"), at(1));
        assert_eq!(strs(&step.frames), ["605#8000100000000008"]);
        let err = step.completions[0].result.clone().unwrap_err();
        assert_eq!(
            err.to_string(),
            "node 5: SDO protocol error on 0x1000:00: response is for 0x1018:00, request was for 0x1000:00"
        );
        assert_eq!(c.counters().wrong_mux, 1);
    }

    #[test]
    fn toggle_error_in_upload_segment() {
        let mut c = SdoClient::new();
        c.start_upload(5, 0x1008, 0, at(0)).unwrap();
        c.handle(&frame("585#4108100014000000"), at(1));
        // First segment must have t = 0; server sends t = 1.
        let step = c.handle(&frame("585#10757263616E2065"), at(2));
        assert_eq!(strs(&step.frames), ["605#8008100000000305"]);
        assert!(matches!(
            step.completions[0].result,
            Err(SdoError::Protocol {
                error: ProtocolError::Toggle { expected: 0 },
                ..
            })
        ));
    }

    #[test]
    fn malformed_responses() {
        let mut c = SdoClient::new();
        c.start_upload(5, 0x1000, 0, at(0)).unwrap();
        let step = c.handle(&frame("585#430010"), at(1));
        assert_eq!(strs(&step.frames), ["605#8000100001000405"]);
        assert_eq!(c.counters().wrong_length, 1);
        c.start_upload(5, 0x1000, 0, at(2)).unwrap();
        let step = c.handle(&frame("585#E300100000000000"), at(3));
        assert_eq!(strs(&step.frames), ["605#8000100001000405"]);
        // A download response to an upload request.
        c.start_upload(5, 0x1000, 0, at(4)).unwrap();
        let step = c.handle(&frame("585#6000100000000000"), at(5));
        assert_eq!(strs(&step.frames), ["605#8000100001000405"]);
        assert_eq!(c.counters().invalid_command, 2);
        // Late response: counted, not answered.
        let step = c.handle(&frame("585#4300100092010200"), at(6));
        assert!(step.frames.is_empty() && step.completions.is_empty());
        assert_eq!(c.counters().unexpected, 1);
    }

    #[test]
    fn timeout_is_not_an_abort() {
        let mut c = SdoClient::new();
        c.start_upload(5, 0x1000, 0, at(0)).unwrap();
        assert_eq!(c.next_deadline(), Some(at(500_000)));
        assert!(c.poll(at(499_999)).completions.is_empty());
        let step = c.poll(at(500_000));
        assert_eq!(strs(&step.frames), ["605#8000100000000405"]);
        let err = step.completions[0].result.clone().unwrap_err();
        assert_eq!(
            err,
            SdoError::Timeout {
                node: 5,
                index: 0x1000,
                sub: 0
            }
        );
        assert!(!err.is_device_answer());
        assert_eq!(
            err.to_string(),
            "node 5: no SDO response for 0x1000:00 within the timeout"
        );
    }

    #[test]
    fn one_transfer_per_node_many_nodes() {
        let mut c = SdoClient::new();
        c.start_upload(1, 0x1000, 0, at(0)).unwrap();
        c.start_upload(2, 0x1000, 0, at(0)).unwrap();
        assert_eq!(
            c.start_upload(1, 0x6041, 0, at(0)),
            Err(SdoError::Busy {
                node: 1,
                index: 0x1000,
                sub: 0
            })
        );
        assert_eq!(
            c.start_upload(0, 0x1000, 0, at(0)),
            Err(SdoError::InvalidNode(0))
        );
        assert_eq!(
            c.start_upload(128, 0x1000, 0, at(0)),
            Err(SdoError::InvalidNode(128))
        );
        let step = c.handle(&frame("582#4300100092010200"), at(1));
        assert_eq!(step.completions[0].node, 2);
        assert!(c.is_busy(1) && !c.is_busy(2));
    }

    #[test]
    fn size_mismatch_on_upload() {
        let mut c = SdoClient::new();
        c.start_upload(5, 0x1008, 0, at(0)).unwrap();
        c.handle(&frame("585#4108100014000000"), at(1));
        // Claims last after 7 of 20 bytes.
        let step = c.handle(&frame("585#01757263616E2065"), at(2));
        assert_eq!(strs(&step.frames), ["605#8008100010000706"]);
    }
}
