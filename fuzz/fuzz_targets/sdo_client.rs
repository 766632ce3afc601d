//! An SDO client running one transfer (expedited/segmented or block, upload or download, chosen
//! by the first byte) against arbitrary server frames with time advancing: no panic, every frame
//! it sends is an 8-byte request to the server, and the transfer ends at most once.
#![no_main]

use libfuzzer_sys::fuzz_target;

include!("bodies/sdo_client.rs");

fuzz_target!(|data: &[u8]| sdo_client(data));
