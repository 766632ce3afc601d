//! Property tests: client and server talking to each other through an in-memory, lossy,
//! delaying "bus", and both fed garbage.

use std::collections::{BTreeMap, VecDeque};

use proptest::prelude::*;

use super::*;
use crate::canopen::{CanFrame, Micros, Monotonic};

const NODE: u8 = 7;
const OBJ: (u16, u8) = (0x2000, 1);

/// An OD of byte buffers that accepts any length (a DOMAIN object).
#[derive(Default)]
struct MemOd(BTreeMap<(u16, u8), Vec<u8>>);

impl ObjectAccess for MemOd {
    fn read(&mut self, index: u16, sub: u8) -> Result<Vec<u8>, AbortCode> {
        self.0
            .get(&(index, sub))
            .cloned()
            .ok_or(AbortCode::ObjectDoesNotExist)
    }
    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), AbortCode> {
        match self.0.get_mut(&(index, sub)) {
            Some(v) => {
                *v = data.to_vec();
                Ok(())
            }
            None => Err(AbortCode::ObjectDoesNotExist),
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum Kind {
    Upload,
    Download,
    BlockUpload,
    BlockDownload,
}

fn kind() -> impl Strategy<Value = Kind> {
    prop_oneof![
        Just(Kind::Upload),
        Just(Kind::Download),
        Just(Kind::BlockUpload),
        Just(Kind::BlockDownload)
    ]
}

/// Both ends and the wire between them. Each frame gets a delay; frames keep their order
/// (CAN is a single medium). One frame may be dropped.
struct Link {
    client: SdoClient,
    server: SdoServer,
    od: MemOd,
    now: Monotonic,
    wire: VecDeque<(Monotonic, bool, CanFrame)>,
    delays: Vec<Micros>,
    sent: usize,
    drop: Option<usize>,
    completions: Vec<Completion>,
    server_events: Vec<ServerEvent>,
}

impl Link {
    fn new(delays: Vec<Micros>, drop: Option<usize>, blksize: u8) -> Self {
        let mut od = MemOd::default();
        od.0.insert(OBJ, Vec::new());
        let server = SdoServer::with_config(
            NODE,
            ServerConfig {
                block_size: blksize,
                ..ServerConfig::default()
            },
        )
        .unwrap();
        let client = SdoClient::with_config(ClientConfig {
            block_size: blksize,
            ..ClientConfig::default()
        });
        Self {
            client,
            server,
            od,
            now: Monotonic::from_micros(0),
            wire: VecDeque::new(),
            delays,
            sent: 0,
            drop,
            completions: Vec::new(),
            server_events: Vec::new(),
        }
    }

    fn put(&mut self, to_server: bool, frames: Vec<CanFrame>) {
        for f in frames {
            let n = self.sent;
            self.sent += 1;
            if self.drop == Some(n) {
                continue;
            }
            let delay = if self.delays.is_empty() {
                100
            } else {
                self.delays[n % self.delays.len()]
            };
            let last = self.wire.back().map_or(Monotonic::ZERO, |w| w.0);
            self.wire
                .push_back(((self.now + delay).max(last), to_server, f));
        }
    }

    fn start(&mut self, kind: Kind, data: &[u8]) {
        let (i, s) = OBJ;
        let first = match kind {
            Kind::Upload | Kind::BlockUpload => {
                self.od.0.insert(OBJ, data.to_vec());
                if matches!(kind, Kind::Upload) {
                    self.client.start_upload(NODE, i, s, self.now)
                } else {
                    self.client.start_block_upload(NODE, i, s, self.now)
                }
            }
            Kind::Download => self.client.start_download(NODE, i, s, data, self.now),
            Kind::BlockDownload => self.client.start_block_download(NODE, i, s, data, self.now),
        }
        .unwrap();
        self.put(true, vec![first]);
    }

    /// Discrete-event loop: deliver frames and fire deadlines in time order until nothing is
    /// left to happen. Returns the number of events processed.
    fn run(&mut self) -> usize {
        for steps in 0..1_000_000 {
            let t_frame = self.wire.front().map(|w| w.0);
            let t_client = self.client.next_deadline();
            let t_server = self.server.next_deadline();
            let Some(t) = [t_frame, t_client, t_server].into_iter().flatten().min() else {
                return steps;
            };
            self.now = self.now.max(t);
            if t_client == Some(t) && t_frame != Some(t) {
                let step = self.client.poll(self.now);
                self.completions.extend(step.completions);
                self.put(true, step.frames);
            } else if t_server == Some(t) && t_frame != Some(t) {
                let step = self.server.poll(self.now);
                self.server_events.extend(step.events);
                self.put(false, step.frames);
            } else {
                let (_, to_server, frame) = self.wire.pop_front().unwrap();
                if to_server {
                    let step = self.server.handle(&frame, self.now, &mut self.od);
                    self.server_events.extend(step.events);
                    self.put(false, step.frames);
                } else {
                    let step = self.client.handle(&frame, self.now);
                    self.completions.extend(step.completions);
                    self.put(true, step.frames);
                }
            }
        }
        panic!("SDO exchange did not settle");
    }

    fn result_data(&self, kind: Kind) -> Vec<u8> {
        match kind {
            Kind::Upload | Kind::BlockUpload => match &self.completions[0].result {
                Ok(Outcome::Upload(d)) => d.clone(),
                other => panic!("{other:?}"),
            },
            Kind::Download | Kind::BlockDownload => {
                assert_eq!(self.completions[0].result, Ok(Outcome::Download));
                self.od.0[&OBJ].clone()
            }
        }
    }
}

proptest! {

    /// A clean link: every transfer of 0..=4096 bytes arrives intact, in all four modes,
    /// with random per-frame latency (a round trip stays below the client's 500 ms timeout).
    #[test]
    fn transfers_arrive_intact(
        data in prop::collection::vec(any::<u8>(), 0..=4096),
        kind in kind(),
        delays in prop::collection::vec(0u64..240_000, 1..8),
        blksize in 1u8..=127,
    ) {
        let mut link = Link::new(delays, None, blksize);
        link.start(kind, &data);
        link.run();
        prop_assert_eq!(link.completions.len(), 1);
        prop_assert_eq!(link.result_data(kind), data);
        prop_assert!(!link.server.is_busy());
        prop_assert!(!link.client.is_busy(NODE));
        prop_assert_eq!(link.client.counters().protocol_errors(), 0);
        prop_assert_eq!(link.server.counters().protocol_errors(), 0);
        prop_assert_eq!(link.client.counters().timeouts + link.server.counters().timeouts, 0);
    }

    /// A lossy or stalling link: a dropped frame or a latency above the timeout ends the
    /// transfer exactly once, as success with the right data (block transfer recovers lost
    /// segments) or as a timeout — never a client-side protocol error or a device abort.
    /// Afterwards both sides are idle and the next transfer works.
    #[test]
    fn loss_and_stalls_end_in_timeout_or_success(
        data in prop::collection::vec(any::<u8>(), 0..=600),
        kind in kind(),
        delays in prop::collection::vec(prop_oneof![9 => 0u64..1_000, 1 => 400_000u64..1_500_000], 1..6),
        drop in prop::option::of(0usize..200),
        blksize in 1u8..=127,
    ) {
        let mut link = Link::new(delays, drop, blksize);
        link.start(kind, &data);
        link.run();
        prop_assert_eq!(link.completions.len(), 1, "exactly one completion");
        match &link.completions[0].result {
            Ok(_) => prop_assert_eq!(link.result_data(kind), data),
            Err(SdoError::Timeout { node, index, sub }) => {
                prop_assert_eq!((*node, *index, *sub), (NODE, OBJ.0, OBJ.1));
            }
            Err(other) => prop_assert!(false, "unexpected error {}", other),
        }
        prop_assert!(!link.server.is_busy());
        prop_assert!(!link.client.is_busy(NODE));
        // The client only ever sees answers to its live transfer or stale ones it counts as
        // `unexpected`. The server may see a protocol error: a request that arrives after the
        // server's own timeout is out of context (CiA 301 cannot tell it from a new command),
        // and is answered with an abort, which the idle client then ignores.
        prop_assert_eq!(link.client.counters().protocol_errors(), 0);
        let s = link.server.counters();
        prop_assert!(s.protocol_errors() == 0 || s.timeouts > 0 || link.client.counters().timeouts > 0);

        // A fresh transfer on a clean link after the trouble.
        link.delays = vec![50];
        link.drop = None;
        link.completions.clear();
        let fresh: Vec<u8> = (0..20).collect();
        link.start(kind, &fresh);
        link.run();
        prop_assert_eq!(link.result_data(kind), fresh);
    }

    /// Decoders never panic, and whatever decodes re-encodes to something that decodes the same.
    #[test]
    fn decode_never_panics(bytes in prop::collection::vec(any::<u8>(), 0..=8)) {
        if let Ok(r) = Request::decode(&bytes) {
            prop_assert_eq!(Request::decode(&r.encode()), Ok(r));
        }
        if let Ok(r) = Response::decode(&bytes) {
            prop_assert_eq!(Response::decode(&r.encode()), Ok(r));
        }
        if let Ok(s) = BlockSegment::decode(&bytes) {
            prop_assert_eq!(BlockSegment::decode(&s.encode()), Ok(s));
        }
        if bytes.len() != 8 {
            prop_assert_eq!(Request::decode(&bytes), Err(CodecError::WrongLength(bytes.len())));
            prop_assert_eq!(Response::decode(&bytes), Err(CodecError::WrongLength(bytes.len())));
        }
    }

    /// The server survives any sequence of frames; every protocol error it reports comes with
    /// an abort frame, and every frame it sends is a well-formed 8-byte frame on 0x580 + node.
    #[test]
    fn server_survives_garbage(frames in prop::collection::vec(garbage_frame(0x600 + NODE as u16), 1..60)) {
        let mut server = SdoServer::new(NODE).unwrap();
        let mut od = MemOd::default();
        od.0.insert(OBJ, (0..40).collect());
        od.0.insert((0x1000, 0), vec![1, 2, 3, 4]);
        let mut now = Monotonic::ZERO;
        for (dt, f) in frames {
            now += dt;
            let step = server.handle(&f, now, &mut od);
            let aborts = step.frames.iter().filter(|f| f.data()[0] == 0x80).count();
            let protocol = step.events.iter().filter(|e| matches!(e, ServerEvent::Protocol { .. })).count();
            prop_assert!(aborts >= protocol, "protocol error without abort: {:?}", step);
            for out in &step.frames {
                prop_assert_eq!(out.id(), 0x580 + NODE as u16);
                prop_assert_eq!(out.len(), 8);
            }
            let step = server.poll(now);
            let only_timeouts = step.events.iter().all(|e| matches!(e, ServerEvent::Timeout { .. }));
            prop_assert!(only_timeouts, "poll reported {:?}", step.events);
        }
    }

    /// The client survives any sequence of responses; every protocol error ends the transfer
    /// with a typed error and an abort frame.
    #[test]
    fn client_survives_garbage(
        kinds in prop::collection::vec(kind(), 1..4),
        frames in prop::collection::vec(garbage_frame(0x580 + NODE as u16), 1..60),
    ) {
        let mut client = SdoClient::new();
        let mut now = Monotonic::ZERO;
        let mut kinds = kinds.into_iter().cycle();
        for (dt, f) in frames {
            now += dt;
            if !client.is_busy(NODE) {
                let data = [9u8; 11];
                let r = match kinds.next().unwrap() {
                    Kind::Upload => client.start_upload(NODE, 0x2000, 1, now),
                    Kind::Download => client.start_download(NODE, 0x2000, 1, &data, now),
                    Kind::BlockUpload => client.start_block_upload(NODE, 0x2000, 1, now),
                    Kind::BlockDownload => client.start_block_download(NODE, 0x2000, 1, &data, now),
                };
                prop_assert!(r.is_ok());
            }
            let step = client.handle(&f, now);
            for c in &step.completions {
                if let Err(SdoError::Protocol { .. }) = c.result {
                    prop_assert!(step.frames.iter().any(|f| f.data()[0] == 0x80));
                }
            }
            for out in &step.frames {
                prop_assert_eq!(out.id(), 0x600 + NODE as u16);
                prop_assert_eq!(out.len(), 8);
            }
            client.poll(now);
        }
    }
}

/// Frames that are mostly plausible SDO traffic (real command bytes, the object in use) with
/// some wrong lengths and pure noise, so that the state machines get deep, not just rejected.
fn garbage_frame(id: u16) -> impl Strategy<Value = (Micros, CanFrame)> {
    let plausible = (
        prop::sample::select(vec![
            0x00u8, 0x01, 0x0F, 0x10, 0x1B, 0x20, 0x21, 0x23, 0x2B, 0x30, 0x40, 0x41, 0x43, 0x4F,
            0x60, 0x70, 0x80, 0xA1, 0xA2, 0xA3, 0xA4, 0xC1, 0xC5, 0xC6, 0x81, 0x82, 0xE0,
        ]),
        prop::collection::vec(any::<u8>(), 7),
    )
        .prop_map(|(cmd, mut rest)| {
            if rest[0] & 1 == 0 {
                rest[0] = 0x00;
                rest[1] = 0x20;
                rest[2] = 0x01;
            }
            let mut v = vec![cmd];
            v.extend(rest);
            v
        });
    let noise = prop::collection::vec(any::<u8>(), 0..=8);
    (
        prop_oneof![9 => 0u64..10_000, 1 => 0u64..3_000_000],
        prop_oneof![4 => plausible, 1 => noise],
    )
        .prop_map(move |(dt, data)| (dt, CanFrame::new(id, &data).unwrap()))
}

#[test]
fn errors_name_node_object_and_abort_text() {
    let e = SdoError::Aborted {
        node: 3,
        index: 0x6060,
        sub: 0,
        code: AbortCode::InvalidValue,
    };
    assert_eq!(
        e.to_string(),
        "node 3: SDO access to 0x6060:00 aborted by the device: \
         0x06090030 (invalid value for parameter (download only))"
    );
}
