//! Checks dbc/urcan.dbc without cantools (so it runs on every machine `cargo test` runs on):
//! every message urcan sends exists for nodes 1-6 with the CANopen COB-ID and length, every
//! signal is little-endian (CANopen byte order) and fits inside its message. The strict
//! cantools load and physical-value decoding are in tests/python/dbc_check.py.

use std::collections::BTreeMap;

#[derive(Debug)]
struct Message {
    name: String,
    length: u32,
    /// (name, start bit, size, byte order '1' = Intel)
    signals: Vec<(String, u32, u32, char)>,
}

fn parse(text: &str) -> BTreeMap<u32, Message> {
    let mut out: BTreeMap<u32, Message> = BTreeMap::new();
    let mut current: Option<u32> = None;
    for (n, line) in text.lines().enumerate() {
        let t = line.trim();
        if let Some(rest) = t.strip_prefix("BO_ ") {
            // BO_ <id> <name>: <len> <sender>
            let mut it = rest.split_whitespace();
            let id: u32 = it.next().unwrap().parse().unwrap();
            let name = it.next().unwrap().trim_end_matches(':').to_owned();
            let length: u32 = it.next().unwrap().parse().unwrap();
            assert!(
                out.insert(
                    id,
                    Message {
                        name,
                        length,
                        signals: vec![]
                    }
                )
                .is_none(),
                "line {}: duplicate message id {id:#X}",
                n + 1
            );
            current = Some(id);
        } else if let Some(rest) = t.strip_prefix("SG_ ") {
            // SG_ <name> : <start>|<size>@<order><sign> (...)
            let id = current.unwrap_or_else(|| panic!("line {}: signal outside message", n + 1));
            let (name, spec) = rest.split_once(':').unwrap();
            let layout = spec.split_whitespace().next().unwrap();
            let (start, rest) = layout.split_once('|').unwrap();
            let (size, order) = rest.split_once('@').unwrap();
            out.get_mut(&id).unwrap().signals.push((
                name.trim().to_owned(),
                start.parse().unwrap(),
                size.parse().unwrap(),
                order.chars().next().unwrap(),
            ));
        } else if t.is_empty() {
            current = None;
        }
    }
    out
}

fn dbc() -> BTreeMap<u32, Message> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/dbc/urcan.dbc");
    parse(&std::fs::read_to_string(path).expect("dbc/urcan.dbc is readable"))
}

#[test]
fn every_node_has_every_message() {
    let db = dbc();
    let per_node = [
        ("EMCY", 0x080, 8),
        ("TPDO1", 0x180, 8),
        ("RPDO1", 0x200, 4),
        ("TPDO2", 0x280, 5),
        ("SDO_Tx", 0x580, 8),
        ("SDO_Rx", 0x600, 8),
        ("Heartbeat", 0x700, 1),
    ];
    for node in 1..=6u32 {
        for (prefix, base, len) in per_node {
            let id = base + node;
            let m = db
                .get(&id)
                .unwrap_or_else(|| panic!("no message with id {id:#X} ({prefix} node {node})"));
            assert_eq!(m.name, format!("{prefix}_J{node}"), "id {id:#X}");
            assert_eq!(m.length, len, "{} length", m.name);
        }
    }
    assert_eq!(db[&0x000].name, "NMT");
    assert_eq!(db[&0x000].length, 2);
    assert_eq!(db[&0x080].name, "SYNC");
    assert_eq!(db[&0x080].length, 0);
    assert_eq!(db.len(), 2 + 6 * per_node.len(), "no unexpected messages");
}

#[test]
fn signals_are_intel_and_fit() {
    for (id, m) in dbc() {
        for (name, start, size, order) in &m.signals {
            assert_eq!(
                *order, '1',
                "{}.{name} (id {id:#X}) must be little-endian",
                m.name
            );
            assert!(
                start + size <= m.length * 8,
                "{}.{name} (id {id:#X}) bits {start}+{size} exceed {} bytes",
                m.name,
                m.length
            );
        }
        // No two signals share a bit.
        let mut used = 0u64;
        for (name, start, size, _) in &m.signals {
            let bits = if *size == 64 {
                u64::MAX
            } else {
                ((1u64 << size) - 1) << start
            };
            assert_eq!(used & bits, 0, "{}.{name} overlaps another signal", m.name);
            used |= bits;
        }
    }
}

#[test]
fn cyclic_pdos_carry_the_expected_signals() {
    let db = dbc();
    let names = |id: u32| -> Vec<String> { db[&id].signals.iter().map(|s| s.0.clone()).collect() };
    assert_eq!(
        names(0x181),
        ["MotorPosition", "CurrentActual", "JointTorque"]
    );
    assert_eq!(names(0x201), ["Controlword", "TargetTorque"]);
    assert_eq!(
        names(0x281),
        ["Statusword", "ModesOfOperationDisplay", "ErrorCode"]
    );
    assert_eq!(names(0x701), ["NMT_State"]);
}
