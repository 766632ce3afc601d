//! Property: any list of frames written in `candump -L` format reads back identically.

use proptest::prelude::*;
use urcan::bus::candump::{parse_str, CandumpWriter, LogContent};
use urcan::canopen::CanFrame;

fn arb_frame() -> impl Strategy<Value = CanFrame> {
    (0u16..=0x7FF, proptest::collection::vec(any::<u8>(), 0..=8))
        .prop_map(|(id, data)| CanFrame::new(id, &data).unwrap())
}

fn arb_iface() -> impl Strategy<Value = String> {
    "[a-z][a-z0-9_.-]{0,14}"
}

proptest! {
    #[test]
    fn candump_l_round_trips(
        records in proptest::collection::vec(
            (0u64..=99_999_999_999_999_999, arb_iface(), arb_frame()), 0..50)
    ) {
        let mut w = CandumpWriter::new(Vec::new());
        for (ts, iface, f) in &records {
            w.write_frame(*ts, iface, f).unwrap();
        }
        let text = String::from_utf8(w.into_inner()).unwrap();
        let back = parse_str(&text).unwrap();
        prop_assert_eq!(back.len(), records.len());
        for (line, (ts, iface, f)) in back.iter().zip(&records) {
            prop_assert_eq!(line.timestamp_us, Some(*ts));
            prop_assert_eq!(&line.interface, iface);
            prop_assert_eq!(&line.content, &LogContent::Frame(*f));
        }
    }

    /// The reader never panics, whatever the line.
    #[test]
    fn reader_never_panics(line in "\\PC{0,80}") {
        let _ = urcan::bus::candump::parse_line(&line, 1);
    }
}
