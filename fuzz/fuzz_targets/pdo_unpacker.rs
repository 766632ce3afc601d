//! A PDO mapping (up to 8 entries from the input) over the emulated drive's dictionary, and
//! arbitrary PDO data unpacked into it: no panic; a refused PDO leaves every mapped object as it
//! was, and a length error carries its EMCY code (0x8210 short, 0x8220 long).
#![no_main]

use libfuzzer_sys::fuzz_target;

include!("bodies/pdo_unpacker.rs");

fuzz_target!(|data: &[u8]| pdo_unpacker(data));
