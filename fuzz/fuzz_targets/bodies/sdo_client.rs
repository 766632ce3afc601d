// The body of the `sdo_client` fuzz target, shared with tests/fuzz_seeds.rs (which runs it
// over fuzz/seeds/sdo_client on the stable toolchain).

use urcan::canopen::sdo::{ClientStep, SdoClient};
use urcan::canopen::CanFrame;
use urcan::canopen::Monotonic;

fn check(step: &ClientStep, completions: &mut usize) {
    for f in &step.frames {
        assert_eq!(f.id(), 0x605);
        assert_eq!(f.len(), 8);
    }
    *completions += step.completions.len();
}

pub fn sdo_client(data: &[u8]) {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let mut client = SdoClient::new();
    let payload: Vec<u8> = (0..=(mode >> 2) % 48).collect();
    let first = match mode % 4 {
        0 => client.start_upload(5, 0x2000, 1, Monotonic::from_micros(0)),
        1 => client.start_download(5, 0x2000, 1, &payload, Monotonic::from_micros(0)),
        2 => client.start_block_upload(5, 0x2000, 1, Monotonic::from_micros(0)),
        _ => client.start_block_download(5, 0x2000, 1, &payload, Monotonic::from_micros(0)),
    };
    let Ok(first) = first else {
        return;
    };
    assert_eq!(first.id(), 0x605);
    let mut now = Monotonic::ZERO;
    let mut completions = 0usize;
    for chunk in rest.chunks(9) {
        let (dt, p) = chunk.split_first().expect("chunks are non-empty");
        // The low bit of dt picks another node's response id, which must be ignored.
        now += u64::from(*dt >> 1) * 5_000;
        let step = client.poll(now);
        check(&step, &mut completions);
        let id = if dt & 1 == 1 { 0x586 } else { 0x585 };
        let frame = CanFrame::new(id, p).expect("at most 8 bytes");
        let before = completions;
        let step = client.handle(&frame, now);
        check(&step, &mut completions);
        if id == 0x586 {
            assert!(step.frames.is_empty() && completions == before);
        }
    }
    assert!(
        completions <= 1,
        "{completions} completions of one transfer"
    );
    if completions == 1 {
        assert!(!client.is_busy(5));
    }
}
