//! Arbitrary text through the config loader: no panic; whatever loads is a valid configuration
//! (six joints and links, distinct node ids, a bus budget that can be computed).
#![no_main]

use libfuzzer_sys::fuzz_target;

include!("bodies/config_loader.rs");

fuzz_target!(|data: &[u8]| config_loader(data));
