//! Runs the bodies of all twelve fuzz targets over their seed corpora (fuzz/seeds/<target>/), on the stable toolchain: the seeds
//! stay valid inputs and the targets' invariants hold on them without cargo-fuzz.

mod config_loader {
    include!("../fuzz/fuzz_targets/bodies/config_loader.rs");
}
mod sdo_client {
    include!("../fuzz/fuzz_targets/bodies/sdo_client.rs");
}
mod eds_reader {
    include!("../fuzz/fuzz_targets/bodies/eds_reader.rs");
}
mod pdo_unpacker {
    include!("../fuzz/fuzz_targets/bodies/pdo_unpacker.rs");
}
mod lss_frames {
    include!("../fuzz/fuzz_targets/bodies/lss_frames.rs");
}

/// Every seed runs through the decoders, the slave and a master's fastscan (the body's
/// assertions: exact re-encoding, decodable answers, a scan that ends).
#[test]
fn lss_frames_seeds() {
    let all = seeds("lss_frames");
    for (_, data) in &all {
        lss_frames::lss_frames(data);
    }
    assert!(all.len() >= 4, "{} seeds", all.len());
}

fn seeds(target: &str) -> Vec<(String, Vec<u8>)> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/seeds")
        .join(target);
    let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| {
            let p = e.unwrap().path();
            (p.display().to_string(), std::fs::read(&p).unwrap())
        })
        .collect();
    out.sort();
    assert!(!out.is_empty(), "no seeds in {}", dir.display());
    out
}

#[test]
fn config_loader_seeds() {
    let all = seeds("config_loader");
    for (_, data) in &all {
        config_loader::config_loader(data);
    }
    // The shipped config is among them and loads.
    assert!(all.iter().any(|(n, d)| n.ends_with("ur5.toml")
        && urcan::config::Config::from_toml_str(std::str::from_utf8(d).unwrap(), "seed").is_ok()));
}

#[test]
fn sdo_client_seeds() {
    for (_, data) in seeds("sdo_client") {
        sdo_client::sdo_client(&data);
    }
}

#[test]
fn pdo_unpacker_seeds() {
    for (_, data) in seeds("pdo_unpacker") {
        pdo_unpacker::pdo_unpacker(&data);
    }
}

mod control_socket {
    include!("../fuzz/fuzz_targets/bodies/control_socket.rs");
}

#[test]
fn control_socket_seeds() {
    let all = seeds("control_socket");
    for (_, data) in &all {
        control_socket::control_socket(data);
    }
    // The valid requests among them parse.
    let ok = all
        .iter()
        .filter(|(_, d)| urcan::api::protocol::parse(std::str::from_utf8(d).unwrap()).is_ok())
        .count();
    assert!(ok >= 7, "{ok} of {} seeds parse", all.len());
}

mod frame_decoders {
    include!("../fuzz/fuzz_targets/bodies/frame_decoders.rs");
}
mod sdo_server {
    include!("../fuzz/fuzz_targets/bodies/sdo_server.rs");
}
mod candump_reader {
    include!("../fuzz/fuzz_targets/bodies/candump_reader.rs");
}
mod bus_peers {
    include!("../fuzz/fuzz_targets/bodies/bus_peers.rs");
}

#[test]
fn frame_decoders_seeds() {
    let all = seeds("frame_decoders");
    for (_, data) in &all {
        frame_decoders::frame_decoders(data);
    }
    // Every seed is a frame the describer recognises (no unknown node, nothing malformed;
    // the block segment reads as an abort, as any context-free decoder must read it),
    // except the short TPDO, which is meant to be malformed.
    let cfg = urcan::config::Config::preset("ur5").unwrap();
    for (name, data) in &all {
        let id = u16::from_le_bytes([data[0], data[1]]);
        let frame = urcan::canopen::CanFrame::new(id, &data[2..]).unwrap();
        let text = urcan::commands::decode::describe(&cfg, &frame);
        eprintln!("{name}: {text}");
        let malformed = text.contains("MALFORMED");
        assert_eq!(malformed, name.ends_with("short_tpdo1"), "{name}: {text}");
        assert!(!text.contains("unknown node"), "{name}: {text}");
    }
}

#[test]
fn sdo_server_seeds() {
    for (_, data) in seeds("sdo_server") {
        sdo_server::sdo_server(&data);
    }
}

#[test]
fn candump_reader_seeds() {
    let all = seeds("candump_reader");
    let mut frames = 0;
    for (_, data) in &all {
        candump_reader::candump_reader(data);
        frames += urcan::bus::candump::CandumpReader::new(data.as_slice())
            .filter(|l| matches!(l, Ok(l) if matches!(l.content, urcan::bus::candump::LogContent::Frame(_))))
            .count();
    }
    assert!(frames >= 8, "{frames} frames in the candump seeds");
}

#[test]
fn bus_peers_seeds() {
    use urcan::bridge::master::Phase;
    // The timelines leave a snapshot in every phase a started master can be in, so that the
    // fuzzer reaches each from its first input.
    let phases = bus_peers::snapshot_phases();
    for p in &bus_peers::PHASES[1..] {
        assert!(phases.contains(p), "no snapshot in {p:?}: {phases:?}");
    }
    // Each seed starts in the phase its name begins with (byte 0 picks by phase), and a few
    // end as the master's policy says they must, within the input's 10 ms.
    let ends: [(&str, Phase, &str); 6] = [
        ("running_quiet", Phase::Running, ""),
        ("running_emcy_overcurrent", Phase::Fault, "EMCY 0x2310"),
        ("running_bus_off", Phase::Fault, "bus-off"),
        ("running_nmt_stop_all", Phase::Fault, "TPDO1 missing"),
        (
            "running_sdo_to_drive",
            Phase::Fault,
            "node 2 left Operation enabled",
        ),
        ("fault_reset", Phase::Enabling, ""),
    ];
    let mut checked = 0;
    for (path, data) in seeds("bus_peers") {
        let run = bus_peers::bus_peers(&data);
        let name = path.rsplit('/').next().unwrap();
        eprintln!("{name}: {run:?}");
        let start = format!("{:?}", run.start_phase.unwrap()).to_lowercase();
        assert!(name.starts_with(&start), "{name} started in {start}");
        if name.starts_with("running_") {
            assert!(run.torque_commands > 0, "{name}: {run:?}");
        }
        if let Some((_, phase, fault)) = ends.iter().find(|(n, ..)| *n == name) {
            assert_eq!(run.end_phase, Some(*phase), "{name}: {run:?}");
            let text = run.fault.clone().unwrap_or_default();
            assert!(text.contains(fault), "{name}: {text}");
            checked += 1;
        }
    }
    assert_eq!(checked, ends.len());
    // Undisturbed, the running master commands all six drives every cycle: five SYNCs in 10 ms.
    let quiet = bus_peers::bus_peers(
        &std::fs::read(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("fuzz/seeds/bus_peers/running_quiet"),
        )
        .unwrap(),
    );
    assert_eq!(quiet.torque_commands, 30, "{quiet:?}");
}

#[test]
fn eds_reader_seeds() {
    let all = seeds("eds_reader");
    for (_, data) in &all {
        eds_reader::eds_reader(data);
    }
    // urcan's own drive is among them and reads.
    assert!(all.iter().any(|(n, d)| n.ends_with("drive.eds")
        && urcan::canopen::eds::parse(std::str::from_utf8(d).unwrap(), "seed").is_ok()));
}

mod ros2_cdr {
    include!("../fuzz/fuzz_targets/bodies/ros2_cdr.rs");
}

#[test]
fn ros2_cdr_seeds() {
    for (name, data) in seeds("ros2_cdr") {
        let decoded = ros2_cdr::ros2_cdr(&data);
        // Every seed but the malformed one is a message of at least one type.
        assert_eq!(
            decoded == 0,
            name.ends_with("huge_count"),
            "{name}: {decoded}"
        );
    }
}

mod mcap_reader {
    include!("../fuzz/fuzz_targets/bodies/mcap_reader.rs");
}

#[test]
fn mcap_reader_seeds() {
    let all = seeds("mcap_reader");
    for (name, data) in &all {
        let n = mcap_reader::mcap_reader(data);
        assert!(n > 0 || name.ends_with("garbage"), "{name}: no messages");
    }
}
