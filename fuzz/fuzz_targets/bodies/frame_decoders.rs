// The body of the `frame_decoders` fuzz target, shared with tests/fuzz_seeds.rs (which runs it over
// fuzz/seeds/frame_decoders on the stable toolchain).

use urcan::bridge::pdo_map::{Tpdo1, Tpdo2};
use urcan::canopen::decode::decode_any;
use urcan::canopen::sdo::codec::{BlockSegment, Request, Response};
use urcan::canopen::CanFrame;

pub fn frame_decoders(data: &[u8]) {
    if data.len() < 2 {
        return;
    }
    let id = u16::from_le_bytes([data[0], data[1]]) & 0x7FF;
    let payload = &data[2..data.len().min(10)];
    let Ok(frame) = CanFrame::new(id, payload) else {
        return;
    };
    let _ = decode_any(&frame);
    if let Ok(r) = Request::decode(payload) {
        let _ = r.encode();
    }
    if let Ok(r) = Response::decode(payload) {
        let _ = r.encode();
    }
    let _ = BlockSegment::decode(payload);
    let node = (id & 0x7F) as u8;
    let _ = Tpdo1::decode(node, &frame);
    let _ = Tpdo2::decode(node, &frame);
    thread_local! {
        static CFG: urcan::config::Config = urcan::config::Config::preset("ur5").unwrap();
    }
    CFG.with(|c| {
        let _ = urcan::commands::decode::describe(c, &frame);
    });
}
