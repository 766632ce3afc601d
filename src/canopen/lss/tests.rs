use super::master::{Command, LssError, LssMaster, MasterConfig, Outcome};
use super::slave::{Effect, LssSlave, Stored};
use super::*;
use crate::canopen::{CanFrame, Monotonic};
use proptest::prelude::*;

fn bytes(f: &CanFrame) -> (u16, Vec<u8>) {
    (f.id(), f.data().to_vec())
}

/// Every master request against the byte layout of CiA 305 (command specifier, parameters
/// little-endian, reserved bytes 0, always eight bytes on 0x7E5).
#[test]
fn requests_are_byte_exact() {
    let cases: Vec<(Request, [u8; 8])> = vec![
        (
            Request::SwitchGlobal(Mode::Waiting),
            [0x04, 0, 0, 0, 0, 0, 0, 0],
        ),
        (
            Request::SwitchGlobal(Mode::Configuration),
            [0x04, 1, 0, 0, 0, 0, 0, 0],
        ),
        (
            Request::SwitchSelective(Part::Vendor, 0x0055_5243),
            [0x40, 0x43, 0x52, 0x55, 0x00, 0, 0, 0],
        ),
        (
            Request::SwitchSelective(Part::Serial, 0x1234_5678),
            [0x43, 0x78, 0x56, 0x34, 0x12, 0, 0, 0],
        ),
        (Request::ConfigureNodeId(5), [0x11, 5, 0, 0, 0, 0, 0, 0]),
        (
            Request::ConfigureBitTiming { table: 0, index: 2 },
            [0x13, 0, 2, 0, 0, 0, 0, 0],
        ),
        (
            Request::ActivateBitTiming { delay_ms: 0x0102 },
            [0x15, 0x02, 0x01, 0, 0, 0, 0, 0],
        ),
        (Request::Store, [0x17, 0, 0, 0, 0, 0, 0, 0]),
        (
            Request::InquireIdentity(Part::Vendor),
            [0x5A, 0, 0, 0, 0, 0, 0, 0],
        ),
        (
            Request::InquireIdentity(Part::Serial),
            [0x5D, 0, 0, 0, 0, 0, 0, 0],
        ),
        (Request::InquireNodeId, [0x5E, 0, 0, 0, 0, 0, 0, 0]),
        (
            Request::IdentifyRemote(RemoteField::Vendor, 1),
            [0x46, 1, 0, 0, 0, 0, 0, 0],
        ),
        (
            Request::IdentifyRemote(RemoteField::SerialHigh, 0xFFFF_FFFF),
            [0x4B, 0xFF, 0xFF, 0xFF, 0xFF, 0, 0, 0],
        ),
        (Request::IdentifyNonConfigured, [0x4C, 0, 0, 0, 0, 0, 0, 0]),
        (
            Request::Fastscan {
                id: 0,
                bit_checked: 0x80,
                sub: 0,
                next: 0,
            },
            [0x51, 0, 0, 0, 0, 0x80, 0, 0],
        ),
        (
            Request::Fastscan {
                id: 0xA000_0001,
                bit_checked: 31,
                sub: 3,
                next: 0,
            },
            [0x51, 0x01, 0x00, 0x00, 0xA0, 31, 3, 0],
        ),
    ];
    for (r, want) in cases {
        let f = r.encode();
        assert_eq!(bytes(&f), (0x7E5, want.to_vec()), "{r:?}");
        assert_eq!(Request::decode(&f), Ok(r));
    }
}

#[test]
fn responses_are_byte_exact() {
    let cases: Vec<(Response, [u8; 8])> = vec![
        (Response::SwitchSelective, [0x44, 0, 0, 0, 0, 0, 0, 0]),
        (
            Response::ConfigureNodeId(ErrorCode::OK),
            [0x11, 0, 0, 0, 0, 0, 0, 0],
        ),
        (
            Response::ConfigureNodeId(ErrorCode::code(1)),
            [0x11, 1, 0, 0, 0, 0, 0, 0],
        ),
        (
            Response::ConfigureBitTiming(ErrorCode {
                code: 0xFF,
                specific: 7,
            }),
            [0x13, 0xFF, 7, 0, 0, 0, 0, 0],
        ),
        (
            Response::Store(ErrorCode::code(2)),
            [0x17, 2, 0, 0, 0, 0, 0, 0],
        ),
        (
            Response::Identity(Part::Product, 0x0102_0304),
            [0x5B, 4, 3, 2, 1, 0, 0, 0],
        ),
        (Response::NodeId(0xFF), [0x5E, 0xFF, 0, 0, 0, 0, 0, 0]),
        (Response::IdentifySlave, [0x4F, 0, 0, 0, 0, 0, 0, 0]),
        (
            Response::IdentifyNonConfiguredSlave,
            [0x50, 0, 0, 0, 0, 0, 0, 0],
        ),
    ];
    for (r, want) in cases {
        let f = r.encode();
        assert_eq!(bytes(&f), (0x7E4, want.to_vec()), "{r:?}");
        assert_eq!(Response::decode(&f), Ok(r));
    }
}

#[test]
fn malformed_frames_are_named() {
    let f = CanFrame::new(0x7E5, &[0x04, 0]).unwrap();
    assert_eq!(Request::decode(&f), Err(LssFrameError::WrongLength(2)));
    let f = CanFrame::new(0x7E5, &[0x04, 2, 0, 0, 0, 0, 0, 0]).unwrap();
    assert_eq!(Request::decode(&f), Err(LssFrameError::BadMode(2)));
    let f = CanFrame::new(0x7E5, &[0x51, 0, 0, 0, 0, 32, 0, 0]).unwrap();
    assert!(matches!(
        Request::decode(&f),
        Err(LssFrameError::BadFastscan {
            bit_checked: 32,
            ..
        })
    ));
    let f = CanFrame::new(0x7E4, &[0x99, 0, 0, 0, 0, 0, 0, 0]).unwrap();
    assert_eq!(
        Response::decode(&f),
        Err(LssFrameError::UnknownCommand(0x99))
    );
    assert!(decode(&f).unwrap_err().to_string().contains("0x99"));
    let f = CanFrame::new(0x7E5, &[0x11, 3, 0, 0, 0, 0, 0, 0]).unwrap();
    assert_eq!(
        decode(&f).unwrap().to_string(),
        "LSS master: configure node-ID 3"
    );
}

#[test]
fn bit_timing_table_is_cia_305s() {
    assert_eq!(bit_timing_index(1_000_000), Some(0));
    assert_eq!(bit_timing_index(500_000), Some(2));
    assert_eq!(bit_timing_index(125_000), Some(4));
    assert_eq!(bit_timing_index(50_000), Some(6));
    assert_eq!(bit_timing_index(10_000), Some(8));
    assert_eq!(bit_timing_index(100_000), None);
    assert_eq!(bit_rate_of_index(5), None);
    assert_eq!(bit_rate_of_index(9), None);
    assert_eq!(bit_rate_of_index(200), None);
}

proptest! {
    #[test]
    fn any_eight_bytes_decode_or_are_refused_and_round_trip(d in proptest::array::uniform8(any::<u8>()), up in any::<bool>()) {
        let id = if up { SLAVE_TO_MASTER } else { MASTER_TO_SLAVE };
        let f = CanFrame::new(id, &d).unwrap();
        match decode(&f) {
            Ok(LssFrame::Request(r)) => prop_assert_eq!(Request::decode(&r.encode()), Ok(r)),
            Ok(LssFrame::Response(r)) => prop_assert_eq!(Response::decode(&r.encode()), Ok(r)),
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }
}

/// A master and slaves on an ideal bus: every master frame reaches every slave at once, every
/// answer reaches the master 100 µs later.
struct Bus {
    master: LssMaster,
    slaves: Vec<LssSlave>,
    now: Monotonic,
    effects: Vec<(usize, Effect)>,
}

impl Bus {
    fn new(addresses: &[Address]) -> Self {
        Self {
            master: LssMaster::new(MasterConfig::default()),
            slaves: addresses
                .iter()
                .map(|a| LssSlave::new(*a, UNCONFIGURED, 1_000_000))
                .collect(),
            now: Monotonic::ZERO,
            effects: Vec::new(),
        }
    }

    fn run(&mut self, c: Command) -> Result<Outcome, LssError> {
        let mut out = Vec::new();
        if let Some(o) = self.master.start(c, self.now, &mut out)? {
            self.deliver(&out);
            return Ok(o);
        }
        loop {
            let answers = self.deliver(&std::mem::take(&mut out));
            self.now += 100;
            for a in answers {
                if let Some(r) = self.master.handle(&a, self.now, &mut out) {
                    self.deliver(&out);
                    return r;
                }
            }
            if out.is_empty() {
                self.now = self.master.next_deadline().unwrap().max(self.now);
                if let Some(r) = self.master.poll(self.now, &mut out) {
                    self.deliver(&out);
                    return r;
                }
            }
        }
    }

    fn deliver(&mut self, frames: &[CanFrame]) -> Vec<CanFrame> {
        let mut answers = Vec::new();
        for f in frames {
            for (k, s) in self.slaves.iter_mut().enumerate() {
                let (a, e) = s.handle(f);
                answers.extend(a);
                if let Some(e) = e {
                    self.effects.push((k, e));
                }
            }
        }
        answers
    }
}

fn addr(serial: u32) -> Address {
    Address {
        vendor: 0x0055_5243,
        product: 0x0001_0402,
        revision: 0x0001_0000,
        serial,
    }
}

#[test]
fn fastscan_finds_every_slave_lowest_first_within_133_steps() {
    let serials = [0x5F3A_0002, 17, 0x8000_0000, 0xFFFF_FFFF, 3, 0x0102_0304];
    let mut bus = Bus::new(&serials.map(addr));
    let mut found = Vec::new();
    for node in 1..=6u8 {
        let Outcome::Found(Some(a)) = bus.run(Command::Fastscan).unwrap() else {
            panic!("fastscan found nothing for node {node}");
        };
        assert!(bus.master.scan_steps() <= 1 + 128 + 4);
        assert_eq!(bus.run(Command::ConfigureNodeId(node)), Ok(Outcome::Done));
        assert_eq!(
            bus.run(Command::InquireIdentity(Part::Serial)),
            Ok(Outcome::Identity(a.serial))
        );
        assert_eq!(bus.run(Command::InquireNodeId), Ok(Outcome::NodeId(0xFF)));
        bus.run(Command::SwitchGlobal(Mode::Waiting)).unwrap();
        found.push(a.serial);
    }
    let mut sorted = serials.to_vec();
    sorted.sort_unstable();
    assert_eq!(found, sorted);
    assert_eq!(bus.run(Command::Fastscan), Ok(Outcome::Found(None)));
    assert_eq!(bus.master.scan_steps(), 1);
    assert_eq!(
        bus.run(Command::IdentifyNonConfigured),
        Ok(Outcome::Present(false))
    );
    for s in &mut bus.slaves {
        s.reset_communication();
    }
    let ids: Vec<u8> = bus.slaves.iter().map(LssSlave::active_node_id).collect();
    // Node k went to the k-th lowest serial.
    for (s, id) in bus.slaves.iter().zip(ids) {
        let rank = sorted
            .iter()
            .position(|x| *x == s.address().serial)
            .unwrap();
        assert_eq!(usize::from(id), rank + 1);
    }
}

#[test]
fn selective_switch_configure_store_and_activate() {
    let mut bus = Bus::new(&[addr(1), addr(2)]);
    assert_eq!(
        bus.run(Command::SwitchSelective(addr(2))),
        Ok(Outcome::Done)
    );
    assert_eq!(bus.slaves[0].mode(), Mode::Waiting);
    assert_eq!(bus.slaves[1].mode(), Mode::Configuration);
    bus.run(Command::ConfigureNodeId(9)).unwrap();
    bus.run(Command::ConfigureBitRate(500_000)).unwrap();
    bus.run(Command::Store).unwrap();
    assert_eq!(
        bus.effects,
        vec![(
            1,
            Effect::Stored(Stored {
                node_id: 9,
                bit_rate: Some(500_000)
            })
        )]
    );
    bus.run(Command::ActivateBitTiming { delay_ms: 10 })
        .unwrap();
    assert_eq!(bus.slaves[1].bit_rate(), 500_000);
    assert_eq!(bus.slaves[0].bit_rate(), 1_000_000);
    // Unknown address: a timeout naming the service.
    let e = bus.run(Command::SwitchSelective(addr(3))).unwrap_err();
    assert!(
        e.to_string().contains("switch state selective: no answer"),
        "{e}"
    );
    // identify remote slave by range.
    let present = |bus: &mut Bus, lo: u32, hi: u32| {
        bus.run(Command::IdentifyRemote {
            low: addr(lo),
            high: addr(hi),
        })
    };
    assert_eq!(present(&mut bus, 2, 5), Ok(Outcome::Present(true)));
    assert_eq!(present(&mut bus, 3, 5), Ok(Outcome::Present(false)));
}

#[test]
fn refusals_carry_cia_305_error_codes() {
    let mut bus = Bus::new(&[addr(1)]);
    bus.slaves[0] = LssSlave::new(addr(1), UNCONFIGURED, 1_000_000)
        .with_bit_rates(&[1_000_000])
        .without_store();
    bus.run(Command::SwitchGlobal(Mode::Configuration)).unwrap();
    let e = bus.run(Command::ConfigureBitRate(250_000)).unwrap_err();
    assert_eq!(
        e.to_string(),
        "LSS configure bit timing refused: error code 1 (bit timing not supported)"
    );
    let e = bus.run(Command::Store).unwrap_err();
    assert!(
        e.to_string()
            .contains("error code 1 (storing the configuration is not supported)"),
        "{e}"
    );
    // The master refuses what it cannot send, before anything goes on the bus.
    assert_eq!(
        bus.master
            .start(Command::ConfigureNodeId(0), bus.now, &mut Vec::new()),
        Err(LssError::InvalidNodeId(0))
    );
    assert_eq!(
        bus.master
            .start(Command::ConfigureBitRate(100_000), bus.now, &mut Vec::new()),
        Err(LssError::UnsupportedBitRate(100_000))
    );
    // A slave refusing a node-ID out of range (as a raw request).
    let (a, _) = bus.slaves[0].handle(&Request::ConfigureNodeId(200).encode());
    assert_eq!(
        Response::decode(&a.unwrap()),
        Ok(Response::ConfigureNodeId(ErrorCode::code(1)))
    );
    assert_eq!(
        error_meaning(
            Service::ConfigureNodeId,
            ErrorCode {
                code: 0xFF,
                specific: 0x42
            }
        ),
        "implementation-specific error, specific code 0x42"
    );
}

#[test]
fn two_devices_with_one_address_are_reported() {
    let mut bus = Bus::new(&[addr(7), addr(7)]);
    let e = bus.run(Command::Fastscan).unwrap_err();
    assert!(
        matches!(e, LssError::SeveralAnswered { count: 2, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("cannot be told apart"), "{e}");
    let e = bus.run(Command::ConfigureNodeId(1)).unwrap_err();
    assert!(
        matches!(e, LssError::SeveralAnswered { count: 2, .. }),
        "{e}"
    );
}

#[test]
fn silence_is_a_named_timeout_and_a_lost_slave_ends_the_scan() {
    let mut bus = Bus::new(&[]);
    let e = bus.run(Command::InquireNodeId).unwrap_err();
    assert_eq!(
        e.to_string(),
        "LSS inquire node-ID: no answer within 1000 ms: no slave is in configuration (or it is not on the bus)"
    );
    // A slave that answers the reset and then leaves the bus.
    let mut m = LssMaster::default();
    let mut out = Vec::new();
    let t0 = Monotonic::ZERO;
    assert_eq!(m.start(Command::Fastscan, t0, &mut out), Ok(None));
    assert!(m.busy());
    assert!(matches!(
        m.start(Command::Store, t0, &mut out),
        Err(LssError::Busy { .. })
    ));
    let mut now = t0 + 10;
    assert_eq!(
        m.handle(&Response::IdentifySlave.encode(), now, &mut out),
        None
    );
    let mut result = None;
    while result.is_none() {
        now = m.next_deadline().unwrap();
        result = m.poll(now, &mut out);
    }
    assert_eq!(
        result,
        Some(Err(LssError::FastscanLost {
            part: Part::Vendor,
            value: 0xFFFF_FFFF
        }))
    );
    // 1 reset + 32 bits + 1 confirmation.
    assert_eq!(m.scan_steps(), 34);
    // An answer nobody waits for is counted, not taken for the next service's.
    m.handle(&Response::Store(ErrorCode::OK).encode(), now, &mut out);
    assert_eq!(m.stray(), 1);
}
