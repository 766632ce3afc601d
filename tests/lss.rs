//! LSS (CiA 305) on the in-process bus: urcan's LSS master and `urcan commission` against the
//! emulator's unconfigured drives (`urcan emulate --unconfigured`): six drives found by
//! fastscan and given the config's node-IDs by serial, stored, reset, found by the SDO scan and
//! kept across an emulator restart; then the bad cases — two drives with one identity, a joint
//! whose drive answers nothing, a drive refusing the bit rate, a node-ID another device has, a
//! drive no joint names, a run interrupted after a store, and a dry run that leaves no trace.

use urcan::bus::{Bus, InProcessBus};
use urcan::canopen::lss::master::{Command, MasterConfig, Outcome};
use urcan::canopen::lss::{Mode, Part, UNCONFIGURED};
use urcan::commands::commission::{self, Link, Options, Report, Status};
use urcan::commands::scan;
use urcan::config::Config;
use urcan::emulator::lss::{default_serial, LssOptions, StateFile};
use urcan::emulator::{serve_emulator, Emulator, EmulatorOptions};

/// Serial numbers of the six drives; the config names them for joints in another order than
/// a fastscan finds them (lowest first), so that assignment by serial is what is tested.
const SERIALS: [u32; 6] = [
    0x0000_0F00,
    0x8000_0001,
    0x0000_0007,
    0x1234_5678,
    0xFFFF_FFF0,
    0x42,
];

fn cfg_with_serials(serials: &[u32]) -> Config {
    let mut cfg = Config::preset("ur5").unwrap();
    for (j, s) in cfg.joints.iter_mut().zip(serials) {
        j.serial = Some(*s);
    }
    cfg
}

fn unconfigured(cfg: &Config, serials: &[u32], memory: StateFile) -> Emulator {
    Emulator::new(
        cfg,
        EmulatorOptions {
            lss: Some(LssOptions {
                serials: serials.to_vec(),
                memory,
                state_file: None,
            }),
            ..EmulatorOptions::default()
        },
    )
}

/// Quick timing for the in-process bus, where every answer is immediate.
fn fast() -> Options {
    Options {
        lss: MasterConfig {
            timeout: 200_000,
            scan_timeout: 20_000,
            settle: 2_000,
        },
        sdo_timeout_ms: 50,
        boot_wait_ms: 50,
        ..Options::default()
    }
}

/// Serves `a` (and `b`) on one in-process bus while `body` runs on a third endpoint; returns
/// the body's result and the emulators as they ended.
async fn on_bus<T>(
    a: Emulator,
    b: Option<Emulator>,
    body: impl AsyncFnOnce(&Bus) -> T,
) -> (T, Emulator, Option<Emulator>) {
    let hub = InProcessBus::new();
    let (tx, rx) = tokio::sync::watch::channel(false);
    let stopped = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
        let _ = rx.wait_for(|s| *s).await;
    };
    let bus_a: Bus = hub.endpoint("drives").into();
    let bus_b: Bus = hub.endpoint("other drives").into();
    let master: Bus = hub.endpoint("master").into();
    let (mut sa, mut sb) = (std::io::sink(), std::io::sink());
    let serve_a = serve_emulator(&bus_a, a, &mut sa, stopped(rx.clone()));
    let rx_b = rx.clone();
    let serve_b = async {
        match b {
            Some(b) => Some(
                serve_emulator(&bus_b, b, &mut sb, stopped(rx_b))
                    .await
                    .unwrap(),
            ),
            None => None,
        }
    };
    let run = async {
        let r = body(&master).await;
        tx.send(true).unwrap();
        r
    };
    let (ea, eb, r) = tokio::join!(serve_a, serve_b, run);
    (r, ea.unwrap(), eb)
}

async fn run_commission(bus: &Bus, cfg: &Config, opts: &Options) -> (Report, Result<(), String>) {
    let mut report = Report::default();
    let r = commission::commission(bus, cfg, opts, &mut report).await;
    (report, r.map_err(|e| e.0))
}

#[tokio::test]
async fn six_new_drives_are_found_assigned_by_serial_stored_reset_and_kept() {
    let cfg = cfg_with_serials(&SERIALS);
    // The drives on the joints in another order than the config names them: drive k (on
    // physical joint k) has serial SERIALS[5 - k]. Which node-ID each gets follows its serial.
    let mut wired = SERIALS;
    wired.reverse();
    let emu = unconfigured(&cfg, &wired, StateFile::default());
    assert!(
        emu.nodes().is_empty(),
        "unconfigured drives have no CANopen node"
    );
    let ((report, r, silent), emu, _) = on_bus(emu, None, async |bus: &Bus| {
        // Before commissioning nothing answers SDO.
        let silent = scan::scan(bus, &[1, 2, 3, 4, 5, 6, 127], 50).await.unwrap();
        let (report, r) = run_commission(bus, &cfg, &fast()).await;
        (report, r, silent)
    })
    .await;
    assert!(silent.is_empty(), "{silent:?}");
    r.unwrap();
    println!("{}", commission::write_table(&report));
    assert!(report.failures().is_empty(), "{:?}", report.failures());
    assert_eq!(report.verified, Some(vec![]));
    assert_eq!(report.rows.len(), 6);
    for row in &report.rows {
        assert_eq!(row.status, Status::Commissioned);
        let j = row.joint.unwrap();
        assert_eq!(row.identity.unwrap().serial, SERIALS[j - 1]);
        assert_eq!(row.node_id, Some(cfg.joints[j - 1].node_id));
    }
    // Found lowest serial first.
    let found: Vec<u32> = report
        .rows
        .iter()
        .map(|r| r.identity.unwrap().serial)
        .collect();
    let mut sorted = found.clone();
    sorted.sort_unstable();
    assert_eq!(found, sorted);
    // Six fastscans of at most 1 + 128 + 4 questions, and the final one that finds nobody.
    assert!(
        report.fastscan_steps <= 6 * 133 + 1,
        "{}",
        report.fastscan_steps
    );
    // Each drive is at the node of the joint its serial is configured for.
    for (joint, serial, active) in emu.lss_drives() {
        let j = SERIALS.iter().position(|s| *s == serial).unwrap();
        assert_eq!(serial, wired[joint]);
        assert_eq!(active, cfg.joints[j].node_id);
    }
    // Power-cycled with what they stored, they boot at those node-IDs, and a second run finds
    // everything done.
    let memory = emu.lss_memory().unwrap().clone();
    assert_eq!(memory.drives.len(), 6);
    assert!(memory
        .drives
        .iter()
        .all(|d| d.bit_rate == Some(cfg.bus.bitrate)));
    let text = memory.to_text();
    let again = unconfigured(&cfg, &wired, StateFile::parse(&text).unwrap());
    assert_eq!(again.nodes().len(), 6);
    let ((report, r), _, _) = on_bus(again, None, async |bus: &Bus| {
        run_commission(bus, &cfg, &fast()).await
    })
    .await;
    r.unwrap();
    assert!(report.failures().is_empty(), "{:?}", report.failures());
    assert!(report.rows.iter().all(|r| r.status == Status::AlreadyThere));
    assert_eq!(report.fastscan_steps, 1);
}

#[tokio::test]
async fn the_master_drives_every_service_against_an_emulated_slave() {
    let cfg = cfg_with_serials(&SERIALS);
    let emu = unconfigured(&cfg, &SERIALS, StateFile::default());
    let (r, emu, _) = on_bus(emu, None, async |bus: &Bus| {
        let mut link = Link::new(bus, fast().lss);
        let present = link.call(Command::IdentifyNonConfigured).await.unwrap();
        let joint4 = urcan::canopen::lss::Address {
            vendor: 0x0055_5243,
            product: 0x0000_0402,
            revision: 0x0001_0000,
            serial: SERIALS[3],
        };
        let remote = link
            .call(Command::IdentifyRemote {
                low: joint4,
                high: joint4,
            })
            .await
            .unwrap();
        link.call(Command::SwitchSelective(joint4)).await.unwrap();
        let serial = link
            .call(Command::InquireIdentity(Part::Serial))
            .await
            .unwrap();
        let node = link.call(Command::InquireNodeId).await.unwrap();
        link.call(Command::ConfigureNodeId(40)).await.unwrap();
        let refused = link.call(Command::ConfigureNodeId(UNCONFIGURED)).await;
        link.call(Command::ConfigureNodeId(40)).await.unwrap();
        link.call(Command::ConfigureBitRate(500_000)).await.unwrap();
        link.call(Command::Store).await.unwrap();
        link.call(Command::SwitchGlobal(Mode::Waiting))
            .await
            .unwrap();
        // Bad answers are errors naming the service.
        let none = link.call(Command::InquireNodeId).await.unwrap_err();
        (present, remote, serial, node, refused.is_ok(), none.0)
    })
    .await;
    assert_eq!(r.0, Outcome::Present(true));
    assert_eq!(r.1, Outcome::Present(true));
    assert_eq!(r.2, Outcome::Identity(SERIALS[3]));
    assert_eq!(r.3, Outcome::NodeId(UNCONFIGURED));
    assert!(
        r.4,
        "0xFF is a valid node-ID to configure (it unconfigures)"
    );
    assert!(r.5.contains("inquire node-ID: no answer"), "{}", r.5);
    let m = emu.lss_memory().unwrap();
    assert_eq!(m.drives.len(), 1);
    assert_eq!((m.drives[0].serial, m.drives[0].node_id), (SERIALS[3], 40));
    assert_eq!(m.drives[0].bit_rate, Some(500_000));
    // Stored at 500 kbit/s on a 1 Mbit/s bus: after a power cycle that drive is off the bus.
    let again = unconfigured(&cfg, &SERIALS, m.clone());
    assert!(again.nodes().is_empty());
}

#[tokio::test]
async fn bad_cases_are_reported_and_nothing_is_left_half_done() {
    // Two drives with one identity: LSS cannot tell them apart.
    let cfg = cfg_with_serials(&SERIALS);
    let mut twins = SERIALS;
    twins[1] = twins[0];
    let emu = unconfigured(&cfg, &twins, StateFile::default());
    let ((report, r), _, _) = on_bus(emu, None, async |bus: &Bus| {
        run_commission(bus, &cfg, &fast()).await
    })
    .await;
    r.unwrap();
    let f = report.failures().join("\n");
    assert!(f.contains("cannot be told apart"), "{f}");

    // Joint 6's drive answers nothing (five drives on the bus); joint 3's refuses the bit rate.
    let emu_cfg = cfg.clone();
    let mut emu = Emulator::new(
        &emu_cfg,
        EmulatorOptions {
            nodes: Some(vec![1, 2, 3, 4, 5]),
            lss: Some(LssOptions {
                serials: SERIALS.to_vec(),
                ..LssOptions::default()
            }),
            ..EmulatorOptions::default()
        },
    );
    emu.lss_restrict_bit_rates(2, &[500_000]);
    let ((report, r), emu, _) = on_bus(emu, None, async |bus: &Bus| {
        run_commission(bus, &cfg, &fast()).await
    })
    .await;
    r.unwrap();
    let table = commission::write_table(&report);
    println!("{table}");
    let row = |j: usize| report.rows.iter().find(|r| r.joint == Some(j)).unwrap();
    assert_eq!(row(6).status, Status::Missing);
    match &row(3).status {
        Status::Failed(e) => assert!(e.contains("error code 1 (bit timing not supported)"), "{e}"),
        s => panic!("joint 3: {s:?}"),
    }
    assert_eq!(row(1).status, Status::Commissioned);
    let f = report.failures().join("\n");
    assert!(f.contains("joint 3 (node 3): no answer"), "{f}");
    // The refusing drive is back to no node-ID, not parked at a pending one.
    let d3 = emu.lss_drives().into_iter().find(|d| d.0 == 2).unwrap();
    assert_eq!(d3.2, UNCONFIGURED);

    // Joint 2's node-ID is another device's (a configured drive of another serial); a drive no
    // joint names is left unassigned.
    let mut names = SERIALS;
    names[5] = 0xDEAD;
    let named = cfg_with_serials(&names);
    let taken = Emulator::new(
        &cfg,
        EmulatorOptions {
            nodes: Some(vec![2]),
            ..EmulatorOptions::default()
        },
    );
    let emu = unconfigured(&cfg, &SERIALS, StateFile::default());
    let ((report, r), _, _) = on_bus(emu, Some(taken), async |bus: &Bus| {
        run_commission(bus, &named, &fast()).await
    })
    .await;
    r.unwrap();
    println!("{}", commission::write_table(&report));
    let row = |s: u32| {
        report
            .rows
            .iter()
            .find(|r| r.identity.map(|a| a.serial) == Some(s))
            .unwrap()
    };
    assert!(
        matches!(&row(SERIALS[1]).status, Status::NodeIdTaken(w) if w.contains("serial 0x00000002")),
        "{:?}",
        row(SERIALS[1])
    );
    assert!(
        matches!(&row(SERIALS[5]).status, Status::Unassigned(w) if w.contains("no [[joints]] serial"))
    );
    assert!(report
        .rows
        .iter()
        .any(|r| r.joint == Some(6) && r.status == Status::Missing));
}

#[tokio::test]
async fn an_interrupted_run_is_finished_by_the_next_and_a_dry_run_changes_nothing() {
    let cfg = cfg_with_serials(&SERIALS);
    let emu = unconfigured(&cfg, &SERIALS, StateFile::default());
    let ((dry, interrupted, report, r), emu, _) = on_bus(emu, None, async |bus: &Bus| {
        let dry_opts = Options {
            dry_run: true,
            ..fast()
        };
        let (dry, _) = run_commission(bus, &cfg, &dry_opts).await;
        // What an interrupted run leaves: one drive found, configured and stored, never reset.
        let mut link = Link::new(bus, fast().lss);
        let Outcome::Found(Some(first)) = link.call(Command::Fastscan).await.unwrap() else {
            panic!("no drive found");
        };
        let j = SERIALS.iter().position(|s| *s == first.serial).unwrap();
        link.call(Command::ConfigureNodeId(cfg.joints[j].node_id))
            .await
            .unwrap();
        link.call(Command::ConfigureBitRate(cfg.bus.bitrate))
            .await
            .unwrap();
        link.call(Command::Store).await.unwrap();
        link.call(Command::SwitchGlobal(Mode::Waiting))
            .await
            .unwrap();
        let (report, r) = run_commission(bus, &cfg, &fast()).await;
        (dry, (j, first), report, r)
    })
    .await;
    // The dry run found all six and stored nothing (the interrupted run's fastscan still found
    // a drive, so none was left parked).
    assert_eq!(dry.rows.len(), 6);
    assert!(
        dry.rows.iter().all(|r| r.status == Status::WouldCommission),
        "{:?}",
        dry.rows
    );
    assert_eq!(dry.verified, None);
    r.unwrap();
    let (j, first) = interrupted;
    let row = report.rows.iter().find(|r| r.joint == Some(j + 1)).unwrap();
    assert_eq!(row.status, Status::AlreadyThere);
    assert_eq!(row.identity, Some(first));
    assert_eq!(
        report
            .rows
            .iter()
            .filter(|r| r.status == Status::Commissioned)
            .count(),
        5
    );
    assert_eq!(report.verified, Some(vec![]));
    assert_eq!(emu.lss_memory().unwrap().drives.len(), 6);
    let _ = default_serial(0);
}

#[tokio::test]
async fn a_new_bit_rate_is_stored_everywhere_and_taken_at_the_next_power_on() {
    // The bus runs at 500 kbit/s now; the config's rate is 1 Mbit/s. Joint 4's drive is at its
    // node-ID already (stored before, at the bus's rate).
    let new = cfg_with_serials(&SERIALS);
    let mut now = new.clone();
    now.bus.bitrate = 500_000;
    let memory = StateFile::parse(&format!(
        "[[drive]]\nserial = {}\nnode_id = {}\n",
        SERIALS[3], new.joints[3].node_id
    ))
    .unwrap();
    let emu = unconfigured(&now, &SERIALS, memory);
    assert_eq!(emu.nodes().len(), 1);
    let opts = Options {
        current_bitrate: Some(500_000),
        ..fast()
    };
    let ((report, r), emu, _) = on_bus(emu, None, async |bus: &Bus| {
        run_commission(bus, &new, &opts).await
    })
    .await;
    r.unwrap();
    let table = commission::write_table(&report);
    println!("{table}");
    assert!(report.failures().is_empty(), "{:?}", report.failures());
    // Verified at the current rate: nothing was activated (a drive switched to 1 Mbit/s would
    // have left this 500 kbit/s bus).
    assert_eq!(report.verified, Some(vec![]));
    assert_eq!(report.bit_rate_change, Some((500_000, 1_000_000)));
    assert!(
        table.contains("bit rate: the drives stored 1000 kbit/s and run at 500 kbit/s until they are powered off and on"),
        "{table}"
    );
    assert_eq!(
        report
            .rows
            .iter()
            .map(|r| &r.status)
            .filter(|s| **s == Status::AlreadyThere)
            .count(),
        1
    );
    // Every drive stored the new rate, the one already there too.
    let m = emu.lss_memory().unwrap().clone();
    assert_eq!(m.drives.len(), 6);
    assert!(
        m.drives.iter().all(|d| d.bit_rate == Some(1_000_000)),
        "{m:?}"
    );
    // Powered on at the new rate they are all there; a bus still at the old one sees none.
    assert_eq!(unconfigured(&new, &SERIALS, m.clone()).nodes().len(), 6);
    assert!(unconfigured(&now, &SERIALS, m).nodes().is_empty());

    // A rate outside CiA 305's table is refused, naming it.
    let bad = Options {
        current_bitrate: Some(100_000),
        ..fast()
    };
    let emu = unconfigured(&now, &SERIALS, StateFile::default());
    let ((_, r), _, _) = on_bus(emu, None, async |bus: &Bus| {
        run_commission(bus, &new, &bad).await
    })
    .await;
    let e = r.unwrap_err();
    assert!(e.contains("--current-bitrate 100000"), "{e}");
}
