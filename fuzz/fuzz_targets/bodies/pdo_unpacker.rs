// The body of the `pdo_unpacker` fuzz target, shared with tests/fuzz_seeds.rs (which runs it
// over fuzz/seeds/pdo_unpacker on the stable toolchain).

use urcan::canopen::pdo::{MappingEntry, PdoError, PdoMapping};
use urcan::canopen::NodeId;
use urcan::config::Config;

pub fn pdo_unpacker(data: &[u8]) {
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
    // The dictionary is built once per process (parsing the preset per input held the target
    // at 750 inputs/s) and cloned for each input, so no input sees another's writes.
    static OD: std::sync::OnceLock<urcan::canopen::od::ObjectDictionary> =
        std::sync::OnceLock::new();
    let mut od = OD
        .get_or_init(|| {
            let cfg = Config::preset("ur5").expect("preset loads");
            urcan::emulator::objects::drive_od(
                &cfg.joints[0],
                NodeId::new(cfg.joints[0].node_id).expect("valid id"),
                &cfg.bus,
            )
        })
        .clone();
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
}
