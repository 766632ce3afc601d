//! One control-socket request line into the protocol parser (`api::protocol::parse`): no
//! panic, every refusal a one-line reply with a message, every accepted request finite and in
//! the protocol's ranges.
#![no_main]

use libfuzzer_sys::fuzz_target;

include!("bodies/control_socket.rs");

fuzz_target!(|data: &[u8]| control_socket(data));
