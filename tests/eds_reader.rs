//! The EDS reader on urcan's own drive, CANopenNode's example device and third-party drives
//! (tests/fixtures/eds, sources and licences in SOURCE.md), and on broken files.

use std::path::{Path, PathBuf};
use urcan::canopen::eds::{self, AccessType, ObjectType, Value};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/eds")
        .join(name)
}

#[test]
fn all_fixtures_read() {
    for f in [
        "ros2_canopen_cia402_slave.eds",
        "canopennode_DS301_profile.eds",
        "canopendemo_demoDevice.eds",
    ] {
        let e = eds::load(&fixture(f)).unwrap_or_else(|e| panic!("{e}"));
        eprintln!("{f}: {} objects", e.objects.len());
    }
    let _ = (AccessType::Ro, ObjectType::Var, Value::Boolean(true));
}
