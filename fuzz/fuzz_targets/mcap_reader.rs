//! urcan's MCAP reader (what reads a recording back): no panic on any bytes, and a cut file
//! reads as a prefix of the whole one.
#![no_main]

use libfuzzer_sys::fuzz_target;

include!("bodies/mcap_reader.rs");

fuzz_target!(|data: &[u8]| {
    mcap_reader(data);
});
