//! A PDO mapping (up to 8 entries from the input) over the emulated drive's dictionary, and
//! arbitrary PDO data unpacked into it: no panic; a refused PDO leaves every mapped object as it
//! was, and a length error carries its EMCY code (0x8210 short, 0x8220 long).
#![no_main]

use libfuzzer_sys::fuzz_target;
use urcan::canopen::pdo::{MappingEntry, PdoError, PdoMapping};
use urcan::canopen::NodeId;
use urcan::config::Config;

fuzz_target!(|data: &[u8]| {
    let Some((&n, rest)) = data.split_first() else {
        return;
    };
    let n = usize::from(n % 9);
    if rest.len() < 4 * n {
        return;
    }
    let (map, pdo) = rest.split_at(4 * n);
    let pdo = &pdo[..pdo.len().min(8)];
    let entries: Vec<MappingEntry> = map
        .chunks(4)
        .map(|c| MappingEntry::from_u32(u32::from_le_bytes([c[0], c[1], c[2], c[3]])))
        .collect();
    let cfg = Config::preset("ur5").expect("preset loads");
    let mut od = urcan::emulator::objects::drive_od(
        &cfg.joints[0],
        NodeId::new(cfg.joints[0].node_id).expect("valid id"),
        &cfg.bus,
    );
    let mapping = PdoMapping::new(entries.clone());
    let before: Vec<_> = entries.iter().map(|e| od.read(e.index, e.sub)).collect();
    match mapping.unpack(&mut od, pdo) {
        Ok(()) => assert_eq!(pdo.len(), mapping.byte_len()),
        Err(e) => {
            let after: Vec<_> = entries.iter().map(|e| od.read(e.index, e.sub)).collect();
            assert_eq!(before, after, "a refused PDO changed the dictionary: {e}");
            match e {
                PdoError::TooShort { .. } => assert_eq!(e.emcy_code(), Some(0x8210)),
                PdoError::TooLong { .. } => assert_eq!(e.emcy_code(), Some(0x8220)),
                _ => assert_eq!(e.emcy_code(), None),
            }
        }
    }
});
