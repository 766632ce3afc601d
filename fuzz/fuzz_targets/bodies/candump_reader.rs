// The body of the `candump_reader` fuzz target, shared with tests/fuzz_seeds.rs (which runs it over
// fuzz/seeds/candump_reader on the stable toolchain).

use urcan::bus::candump::{format_line, parse_line, CandumpReader, LogContent};

pub fn candump_reader(data: &[u8]) {
    for item in CandumpReader::new(data) {
        let Ok(line) = item else { continue };
        if let LogContent::Frame(frame) = line.content {
            let ts = line.timestamp_us.unwrap_or(0);
            let text = format_line(ts, &line.interface, &frame);
            let back = parse_line(&text, 1)
                .expect("writer output must parse")
                .expect("writer output is not blank");
            assert_eq!(back.content, LogContent::Frame(frame), "{text}");
            assert_eq!(back.timestamp_us, Some(ts), "{text}");
            assert_eq!(back.interface, line.interface, "{text}");
        }
    }
}
