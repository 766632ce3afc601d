//! `urcan scan` on the in-process bus: urcan's emulated drives and one drive built from a
//! third-party EDS answer, a configured joint is missing, a node no joint is at is unexpected,
//! and the identities are checked against what each joint expects (its EDS where the config
//! names one). The binary refuses a bad `--nodes` before touching any bus.

use std::path::Path;

use urcan::bus::{Bus, InProcessBus};
use urcan::canopen::eds;
use urcan::commands::scan::{self, check, expected_identities, parse_nodes};
use urcan::config::Config;
use urcan::emulator::dictionary::drive_from_eds;
use urcan::emulator::{serve_emulator, Emulator, EmulatorOptions};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");
const FIXTURE: &str = "tests/fixtures/eds/ros2_canopen_cia402_slave.eds";

/// urcan's drives for joints 1-5 of ur5 (joint 6 left off), and a drive that is the ros2_canopen
/// EDS at node 42, scanned over 1-127 with the ur5 config; also the same bus checked against a
/// config saying that joint 1 is the ros2_canopen drive.
#[tokio::test]
async fn scan_finds_the_drives_a_missing_joint_and_an_unexpected_node() {
    let cfg = Config::preset("ur5").unwrap();
    let hub = InProcessBus::new();
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let stopped = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
        let _ = rx.wait_for(|s| *s).await;
    };

    let ours: Vec<u8> = cfg.joints[..5].iter().map(|j| j.node_id).collect();
    let emu = Emulator::new(
        &cfg,
        EmulatorOptions {
            nodes: Some(ours.clone()),
            ..EmulatorOptions::default()
        },
    );
    let bus_a: Bus = hub.endpoint("urcan drives").into();
    let mut sink_a = std::io::sink();
    let a = serve_emulator(&bus_a, emu, &mut sink_a, stopped(stop_rx.clone()));

    let fixture = eds::load(&Path::new(ROOT).join(FIXTURE)).unwrap();
    let mut other = cfg.clone();
    other.joints[0].node_id = 42;
    let emu = Emulator::with_dictionaries(
        &other,
        EmulatorOptions {
            nodes: Some(vec![42]),
            ..EmulatorOptions::default()
        },
        |_, j, id| drive_from_eds(&fixture, id, j, &other.bus),
    )
    .unwrap();
    let bus_b: Bus = hub.endpoint("ros2_canopen drive").into();
    let mut sink_b = std::io::sink();
    let b = serve_emulator(&bus_b, emu, &mut sink_b, stopped(stop_rx.clone()));

    let master: Bus = hub.endpoint("scan").into();
    let body = async {
        let nodes = parse_nodes("1-127").unwrap();
        let found = scan::scan(&master, &nodes, 100).await.unwrap();

        let mut expect_nodes = ours.clone();
        expect_nodes.push(42);
        assert_eq!(
            found.iter().map(|f| f.node).collect::<Vec<_>>(),
            expect_nodes
        );
        for f in &found {
            assert_eq!(f.profile(), Some(402), "node {}: {f:?}", f.node);
        }
        let urcan = &found[0];
        assert_eq!(urcan.identity_values()[0], Some(0x0055_5243));
        assert_eq!(urcan.identity_values()[1], Some(0x0000_0402));
        let ros2 = found.last().unwrap();
        assert_eq!(ros2.identity_values()[0], fixture.device_info.vendor_number);
        // Every 0x1008 either reads or is reported as refused; none is a transport failure.
        for f in &found {
            if let Err(e) = &f.name {
                assert!(e.starts_with("not readable: "), "node {}: {e}", f.node);
            }
        }

        // The ur5 config: joint 6 missing, node 42 unexpected, joints 1-5 are urcan's drives.
        let c = check(&cfg, &expected_identities(&cfg).unwrap(), &found);
        assert_eq!(c.unexpected, vec![42]);
        assert!(!c.joints[5].found);
        assert!(c.joints[..5]
            .iter()
            .all(|j| j.found && j.mismatches.is_empty()));
        let p = c.problems();
        assert_eq!(p.len(), 1, "{p:?}");
        let table = scan::write_table(nodes.len(), &found, Some(&c));
        println!("{table}");
        assert!(table.starts_with("6 of 127 node ids answered"), "{table}");
        assert!(table.contains("joint 6 node 6: MISSING"), "{table}");

        // A config whose joint 1 is the ros2_canopen drive: joint 1 (node 1, urcan's drive) has
        // another vendor than the EDS's, and says so.
        let mut named = cfg.clone();
        named.joints[0].eds = Some(Path::new(ROOT).join(FIXTURE));
        let c = check(&named, &expected_identities(&named).unwrap(), &found);
        assert!(
            c.joints[0].mismatches[0].starts_with(&format!(
                "vendor id (0x1018:01): expected 0x{:08X}, found 0x00555243",
                fixture.device_info.vendor_number.unwrap()
            )),
            "{:?}",
            c.joints[0]
        );

        // The command as a whole: the table is printed, then the mismatch fails it.
        let mut out = Vec::new();
        let r = scan::run(&master, &[1, 2, 42], 100, Some(&named), true, &mut out).await;
        let json: serde_json::Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(json["nodes"].as_array().unwrap().len(), 3);
        assert_eq!(json["check"]["unexpected"][0], 42);
        let e = r.unwrap_err().0;
        assert!(e.contains("joint 1 (node 1): vendor id"), "{e}");
        assert!(e.contains("joint 6 (node 6): no answer"), "{e}");
        // Without a config the scan succeeds whatever it finds.
        let mut out = Vec::new();
        scan::run(&master, &[1, 7], 100, None, false, &mut out)
            .await
            .unwrap();
        assert!(String::from_utf8(out)
            .unwrap()
            .starts_with("1 of 2 node ids answered"));

        stop_tx.send(true).unwrap();
    };
    let (a, b, ()) = tokio::join!(a, b, body);
    a.unwrap();
    b.unwrap();
}

#[test]
fn the_binary_refuses_a_bad_node_list() {
    for (arg, says) in [
        ("0", "1..=127"),
        ("1-200", "node 200"),
        ("6-1", "backwards"),
        ("x", "'x'"),
        ("1,,2", "empty entry"),
    ] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_urcan"))
            .args(["scan", "--iface", "nosuchcan0", "--nodes", arg])
            .output()
            .unwrap();
        assert!(!out.status.success(), "--nodes {arg} was accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(says), "--nodes {arg}: {err}");
        assert!(err.contains("--nodes"), "--nodes {arg}: {err}");
    }
}
