//! LSS (CiA 305): the frame decoders of both directions, the slave's handling of any frame and
//! the master's fastscan fed any answers. None may panic; decoded frames re-encode exactly.
#![no_main]

use libfuzzer_sys::fuzz_target;

include!("bodies/lss_frames.rs");

fuzz_target!(|data: &[u8]| lss_frames(data));
