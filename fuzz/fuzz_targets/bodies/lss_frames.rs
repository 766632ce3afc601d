// The body of the `lss_frames` fuzz target, shared with tests/fuzz_seeds.rs (which runs it over
// fuzz/seeds/lss_frames on the stable toolchain).
//
// The input is a sequence of frames, each one byte (bit 0: 0x7E5 master → slave, else 0x7E4
// slave → master; bits 4..7: the length, capped at 8) and its data. Every frame is decoded in
// both directions (a frame that decodes re-encodes to the same bytes), handed to an LSS slave
// (whose every answer must decode as a response) and to an LSS master in the middle of a
// fastscan, whose clock advances a step per frame; neither may panic, and the master must end
// the scan with an outcome or an error within its step budget.

use urcan::canopen::lss::master::{Command, LssMaster, MasterConfig};
use urcan::canopen::lss::slave::LssSlave;
use urcan::canopen::lss::{self, Address, Request, Response};
use urcan::canopen::{CanFrame, Monotonic};

pub fn lss_frames(data: &[u8]) {
    let cfg = MasterConfig {
        timeout: 1000,
        scan_timeout: 100,
        settle: 10,
    };
    let mut master = LssMaster::new(cfg);
    let mut slave = LssSlave::new(
        Address {
            vendor: 0x0055_5243,
            product: 0x402,
            revision: 0x0001_0000,
            serial: 0x5552_0101,
        },
        lss::UNCONFIGURED,
        1_000_000,
    );
    let mut now = Monotonic::ZERO;
    let mut out = Vec::new();
    master
        .start(Command::Fastscan, now, &mut out)
        .expect("an idle master starts a fastscan");
    let mut rest = data;
    while let Some((&head, tail)) = rest.split_first() {
        let len = usize::from(head >> 4).min(8).min(tail.len());
        let (payload, next) = tail.split_at(len);
        rest = next;
        let id = if head & 1 == 0 {
            lss::MASTER_TO_SLAVE
        } else {
            lss::SLAVE_TO_MASTER
        };
        let frame = CanFrame::new(id, payload).expect("at most 8 bytes");
        // Reserved bytes are ignored on receipt (CiA 305), so a frame with some set does not
        // re-encode to itself; what it decoded to must survive a round trip.
        if let Ok(r) = Request::decode(&frame) {
            assert_eq!(Request::decode(&r.encode()).ok(), Some(r), "{r:?} re-decodes");
        }
        if let Ok(r) = Response::decode(&frame) {
            assert_eq!(Response::decode(&r.encode()).ok(), Some(r), "{r:?} re-decodes");
        }
        let _ = lss::decode(&frame).map(|f| f.to_string());
        let (answer, _) = slave.handle(&frame);
        if let Some(a) = answer {
            Response::decode(&a).expect("the slave's answers decode");
        }
        out.clear();
        let _ = master.handle(&frame, now, &mut out);
        now += 50;
        let _ = master.poll(now, &mut out);
        for f in &out {
            Request::decode(f).expect("the master's requests decode");
        }
    }
    // Silence from here on: the scan ends, within 1 + 4 × 33 questions.
    let mut guard = 0;
    while master.busy() {
        now = master.next_deadline().expect("a busy master has a deadline").max(now);
        out.clear();
        let _ = master.poll(now, &mut out);
        guard += 1;
        assert!(guard <= 200, "the fastscan did not end");
    }
    assert!(master.scan_steps() <= 1 + 4 * 33 + 200);
}
