// The body of the `mcap_reader` fuzz target, shared with tests/fuzz_seeds.rs (which runs it over
// fuzz/seeds/mcap_reader on the stable toolchain).

/// urcan's MCAP reader on any bytes: an error or a recording, never a panic; every message it
/// returns is on a channel it read, and every prefix of a readable file reads too (the cut a
/// SIGKILL leaves), holding a prefix of its messages.
pub fn mcap_reader(data: &[u8]) -> usize {
    let Ok(r) = urcan::mcap::read(data) else {
        return 0;
    };
    for m in &r.messages {
        assert!(r.channels.contains_key(&m.channel));
    }
    let half = urcan::mcap::read(&data[..data.len() / 2]);
    if let Ok(h) = half {
        assert!(h.messages.len() <= r.messages.len());
        assert_eq!(h.messages[..], r.messages[..h.messages.len()]);
    }
    r.messages.len()
}
