//! The candump reader must never panic, and every frame it accepts must survive a round trip
//! through the `-L` writer.
#![no_main]

use libfuzzer_sys::fuzz_target;

include!("bodies/candump_reader.rs");

fuzz_target!(|data: &[u8]| candump_reader(data));
