//! A sequence of arbitrary frames fed to an SDO server over a small object dictionary, with
//! time advancing: no panic, and every answer is a well-formed 8-byte SDO response.
#![no_main]

use libfuzzer_sys::fuzz_target;

include!("bodies/sdo_server.rs");

fuzz_target!(|data: &[u8]| sdo_server(data));
