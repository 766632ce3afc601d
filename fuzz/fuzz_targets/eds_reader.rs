//! Arbitrary bytes through the EDS/DCF reader: no panic; an error names the file and a line
//! of the input; whatever reads writes back to a text that reads as the same EDS.
#![no_main]

use libfuzzer_sys::fuzz_target;

include!("bodies/eds_reader.rs");

fuzz_target!(|data: &[u8]| eds_reader(data));
