//! Runs the bodies of the config-loader, SDO-client, PDO-unpacker and control-socket fuzz
//! targets over their seed corpora (fuzz/seeds/<target>/), on the stable toolchain: the seeds
//! stay valid inputs and the targets' invariants hold on them without cargo-fuzz.

mod config_loader {
    include!("../fuzz/fuzz_targets/bodies/config_loader.rs");
}
mod sdo_client {
    include!("../fuzz/fuzz_targets/bodies/sdo_client.rs");
}
mod pdo_unpacker {
    include!("../fuzz/fuzz_targets/bodies/pdo_unpacker.rs");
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
