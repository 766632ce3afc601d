//! Arbitrary frames at arbitrary times on a bus where the bridge's master drives the emulated
//! drives, as any third device could send them: no panic, whatever arrives, and no torque the
//! master commands exceeds a drive's limit (see bodies/bus_peers.rs).
#![no_main]

use libfuzzer_sys::fuzz_target;

include!("bodies/bus_peers.rs");

fuzz_target!(|data: &[u8]| {
    bus_peers(data);
});
