//! Every context-free decoder of bus bytes: the classifier, NMT/SYNC/EMCY/heartbeat, SDO
//! request/response/block segment, the default TPDOs and the human-readable describer. None may
//! panic; an SDO frame that decodes must re-encode to the same 8 bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;

include!("bodies/frame_decoders.rs");

fuzz_target!(|data: &[u8]| frame_decoders(data));
