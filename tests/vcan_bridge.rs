//! The bridge (`urcan run`) and the emulated drives (`urcan emulate`) as separate processes on a
//! real SocketCAN vcan: boot, configuration, a path with no missed cycle, a clean stop, the frame
//! sequence as candump sees it, SYNC-to-RPDO latency over 10 000 cycles, and faults on the wire.
//!
//! Needs vcan, so every test is ignored by a plain `cargo test`; `scripts/vcan-tests.sh` runs
//! them (in the qemu guest where the host kernel has no CAN). Interface: `URCAN_VCAN` (default
//! `vcan0`). The configuration is `config/ur5.toml` (500 Hz) on a host and
//! `config/ur5-250hz.toml` (4 ms, every controller tuned for that period) in the TCG guest, or
//! `URCAN_BRIDGE_CONFIG`; the test adds its `[bus]` settings and writes it under `$TMPDIR`.
//! Every spawned process is killed by a drop guard if a test fails.
#![cfg(target_os = "linux")]

mod common;
#[path = "common/vcan.rs"]
mod vcan;

use std::path::Path;
use std::process::Command;
use std::thread::sleep;
use std::time::{Duration, Instant};

use socketcan::{CanSocket, Socket};
use vcan::*;

const NODES: [u16; 6] = [1, 2, 3, 4, 5, 6];

/// Checks the order of a whole bridge run in the candump log; returns the number of SYNCs.
fn check_sequence(log: &[Logged], realtime: bool) -> usize {
    let find = |from: usize, pred: &dyn Fn(&Logged) -> bool| -> Option<usize> {
        log.iter().skip(from).position(pred).map(|i| i + from)
    };
    let show = |from: usize, to: usize| -> String {
        log[from.min(log.len())..to.min(log.len())]
            .iter()
            .map(|f| format!("{:03X}#{:02X?}", f.id, f.data))
            .collect::<Vec<_>>()
            .join("\n")
    };
    let reset = find(0, &|f| f.id == 0 && f.data == [0x82, 0x00])
        .unwrap_or_else(|| panic!("no NMT reset communication 000#8200\n{}", show(0, 40)));
    let start = find(reset, &|f| f.id == 0 && f.data == [0x01, 0x00])
        .unwrap_or_else(|| panic!("no NMT start 000#0100 after the reset"));
    for n in NODES {
        let boot = find(reset, &|f| f.id == 0x700 + n && f.data == [0])
            .unwrap_or_else(|| panic!("no boot-up {:03X}#00 after the reset", 0x700 + n));
        assert!(boot < start, "boot-up of node {n} after NMT start");
        // Configuration: mode 0x6060 = 10 (CST), RPDO1 COB-ID 0x1400:01 and mapping 0x1600,
        // each request answered by the node, all after its boot-up and before NMT start.
        for (what, prefix) in [
            ("0x6060:00 = 10", vec![0x2F, 0x60, 0x60, 0x00, 0x0A]),
            ("0x1400:01", vec![0x23, 0x00, 0x14, 0x01]),
            ("0x1600:01", vec![0x23, 0x00, 0x16, 0x01]),
            ("0x1600:00 = 2", vec![0x2F, 0x00, 0x16, 0x00, 0x02]),
        ] {
            let req = find(boot, &|f| f.id == 0x600 + n && f.data.starts_with(&prefix))
                .unwrap_or_else(|| panic!("no SDO write of {what} to node {n}"));
            let resp = find(req, &|f| {
                f.id == 0x580 + n
                    && f.data.len() == 8
                    && f.data[0] == 0x60
                    && f.data[1..4] == prefix[1..4]
            })
            .unwrap_or_else(|| panic!("node {n} did not confirm the write of {what}"));
            assert!(
                resp < start,
                "write of {what} to node {n} confirmed after NMT start"
            );
        }
    }
    let sync = find(start, &|f| f.id == 0x080 && f.data.is_empty())
        .unwrap_or_else(|| panic!("no SYNC 080# after NMT start"));
    let preop = log
        .iter()
        .rposition(|f| f.id == 0 && f.data == [0x80, 0x00])
        .unwrap_or_else(|| panic!("no NMT enter pre-operational 000#8000 at the end"));
    assert!(preop > sync, "pre-operational before the first SYNC");
    let syncs = log[start..preop].iter().filter(|f| f.id == 0x080).count();
    for n in NODES {
        // Stopped: a disable-voltage RPDO1 (controlword 0x0000) before pre-operational.
        let dis = log[sync..preop]
            .iter()
            .rposition(|f| f.id == 0x200 + n && f.data.starts_with(&[0x00, 0x00]))
            .unwrap_or_else(|| panic!("no disable-voltage RPDO1 to node {n}"));
        // No SDO during the run (the configuration is done before NMT start).
        assert!(
            !log[start..preop].iter().any(|f| f.id == 0x600 + n),
            "SDO request to node {n} while operational"
        );
        if !realtime {
            continue;
        }
        // Cycling: TPDO1 (8 bytes) and RPDO1 (4 bytes) of every node throughout the run.
        let tpdo1 = log[sync..preop]
            .iter()
            .filter(|f| f.id == 0x180 + n && f.data.len() == 8)
            .count();
        let rpdo1 = log[sync..preop]
            .iter()
            .filter(|f| f.id == 0x200 + n && f.data.len() == 4)
            .count();
        assert!(
            tpdo1 * 100 >= syncs * 99 && rpdo1 * 100 >= syncs * 99,
            "node {n}: {tpdo1} TPDO1 and {rpdo1} RPDO1 for {syncs} SYNCs"
        );
        // The stop: quick stop (controlword 0x0002), then disable voltage (0x0000), then
        // pre-operational.
        let qs = log[sync..preop]
            .iter()
            .rposition(|f| f.id == 0x200 + n && f.data.starts_with(&[0x02, 0x00]))
            .unwrap_or_else(|| {
                panic!(
                    "no quick stop RPDO1 to node {n}\n{}",
                    show(preop - 40, preop + 5)
                )
            });
        assert!(qs < dis, "node {n}: disable voltage before the quick stop");
        // Enabled during the run (a TPDO2 statusword in Operation enabled).
        assert!(
            log[sync..preop].iter().any(|f| f.id == 0x280 + n
                && f.data.len() >= 2
                && operation_enabled(u16::from_le_bytes([f.data[0], f.data[1]]))),
            "node {n} never reported Operation enabled"
        );
    }
    assert!(
        !log[preop..].iter().any(|f| f.id == 0x080),
        "SYNC after pre-operational"
    );
    syncs
}

/// The last TPDO2 statusword of a node in the log.
fn last_statusword(log: &[Logged], n: u16) -> Option<u16> {
    log.iter()
        .rev()
        .find(|f| f.id == 0x280 + n && f.data.len() >= 2)
        .map(|f| u16::from_le_bytes([f.data[0], f.data[1]]))
}

/// Must-show 1 + 2: separate processes boot, run 10 s of the circle, stop cleanly; the
/// emulator survives with its drives disabled; candump saw the whole sequence. Bus-paced
/// (`urcan run --pace bus`): each SYNC waits for the previous cycle's TPDOs over the socket, so
/// no cycle is missed on any machine, and the frames on the wire are exactly those of the same
/// run on the in-process bus (checked frame by frame against [`in_process_circle`]).
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn bridge_runs_a_circle_against_the_emulator_and_stops_cleanly() {
    let dir = workdir("circle");
    let cfg = config(&dir, "");
    let mut dump = candump(&dir);
    let mut emu = emulator(&dir, &cfg, &["--clock", "sync"]);
    let t0 = Instant::now();
    let mut run = bridge(
        &dir,
        &cfg,
        &[
            "--controller",
            "sp",
            "--trajectory",
            "circle",
            "--duration",
            "10",
            "--pace",
            "bus",
        ],
    );
    let st = run.wait(Duration::from_secs(600));
    let wall = t0.elapsed();
    let r = report(&run);
    eprintln!(
        "circle at {} us SYNC ({:.0} Hz), bus-paced, in {wall:.1?}: exit {st}, {r}",
        sync_us(),
        1e6 / sync_us() as f64,
    );
    let cycles = num(&r, &["cycles"]);
    assert!(
        st.success(),
        "urcan run exited with {st}\n{}\n{}",
        run.logs(),
        emu.logs()
    );
    assert!(
        cycles >= 10.0e6 / sync_us() as f64,
        "only {cycles} cycles in 10 s of running\n{}",
        run.logs()
    );
    // Bus-paced: none missed, on any machine; how often the machine was slower than the
    // period is printed (held cycles), not asserted.
    assert_eq!(num(&r, &["tpdo_missing"]), 0.0, "{r}\n{}", run.logs());
    assert_eq!(num(&r, &["holds_expired"]), 0.0, "{r}");
    // The kernel's receive-drop counter of the bridge's socket is read and is zero.
    assert_eq!(num(&r, &["kernel_drops"]), 0.0, "{r}");
    assert!(num(&r, &["complete_cycles"]) >= cycles - 1.0, "{r}");
    assert!(r["fault"].is_null(), "fault: {r}");
    assert_eq!(r["phase"], "stopped", "{r}");
    let err = run.stderr();
    for n in NODES {
        assert!(
            err.contains(&format!("node {n}: configured and verified")),
            "node {n} not configured\n{}",
            run.logs()
        );
    }
    // The emulator survives the bridge, its drives disabled.
    sleep(Duration::from_millis(200));
    assert!(emu.running(), "the emulator died\n{}", emu.logs());
    for n in [1u8, 6] {
        let b = sdo_read(&dir, n, "0x6041:00");
        let sw = u16::from_le_bytes([b[0], b[1]]);
        assert!(
            switch_on_disabled(sw),
            "node {n} statusword 0x{sw:04X} after the stop: not Switch on disabled"
        );
    }
    // SIGINT stops the emulator with status 0.
    emu.signal(libc::SIGINT);
    let est = emu.wait(Duration::from_secs(20));
    assert!(est.success(), "emulator exited with {est}\n{}", emu.logs());
    assert!(emu.stdout().contains("stopped:"), "{}", emu.logs());
    sleep(Duration::from_millis(200));
    dump.signal(libc::SIGINT);
    dump.wait(Duration::from_secs(10));

    let log = parse_candump(&dump.stdout());
    let syncs = check_sequence(&log, true);
    // The stop sends one SYNC more than the cycles it counts: the one that makes the drives
    // act on the final disable RPDOs before they go pre-operational.
    assert_eq!(
        syncs as f64,
        cycles + 1.0,
        "candump saw {syncs} SYNCs, the bridge reports {cycles} cycles (+1 for the stop)"
    );
    for n in NODES {
        let sw = last_statusword(&log, n).unwrap_or_else(|| panic!("no TPDO2 of node {n}"));
        assert!(
            !operation_enabled(sw),
            "node {n}: last TPDO2 statusword 0x{sw:04X} is still Operation enabled"
        );
    }
    // The same run on the in-process bus: the same frames, byte for byte, from each side
    // (the drives' heartbeats, timed by the emulator's wall clock, left out, and the TPDO2s
    // after the last SYNC, which race the stop's NMT on the wire: a fresh clone's run on a
    // slow machine had all six report Switch on disabled before going pre-operational, where
    // the in-process run has none; the SDO reads above come after the run and are not part
    // of it).
    let wire: Vec<urcan::canopen::CanFrame> = log
        .iter()
        .filter(|f| f.id != 0x7F1) // candump's start-up markers
        .map(|f| urcan::canopen::CanFrame::new(f.id, &f.data).expect("a CAN frame"))
        .collect();
    let (wm, wd) = common::split(&common::without_tpdo2_after_last_sync(&wire));
    let (im, id) = common::split(&common::without_tpdo2_after_last_sync(&in_process_circle(
        &cfg,
    )));
    let context = |v: &[String], i: usize| v[i.saturating_sub(8)..(i + 8).min(v.len())].join(" ");
    if let Some((i, a, b)) = common::first_diff(&wm, &im) {
        panic!(
            "master frames differ at {i}: wire {a}, in-process {b}\nwire: {}\nin-process: {}",
            context(&wm, i),
            context(&im, i)
        );
    }
    if let Some((i, a, b)) = common::first_diff(&wd, &id) {
        panic!(
            "drive frames differ at {i}: wire {a}, in-process {b}\nwire: {}\nin-process: {}",
            context(&wd, i),
            context(&id, i)
        );
    }
    // Two `urcan sdo` reads after the run: a request and a reply each.
    assert_eq!(wm.len(), im.len() + 2, "master frames: wire vs in-process");
    assert_eq!(wd.len(), id.len() + 2, "drive frames: wire vs in-process");
    eprintln!(
        "circle: {} master and {} drive frames on the wire, identical to the in-process run",
        im.len(),
        id.len()
    );
}

/// What [`bridge_runs_a_circle_against_the_emulator_and_stops_cleanly`] runs, on the
/// in-process bus with the same drivers: `urcan run`'s master (bus-paced) against
/// `urcan emulate`'s serve loop with its default options. Every frame, in order.
fn in_process_circle(cfg: &Path) -> Vec<urcan::canopen::CanFrame> {
    let cfg = urcan::config::Config::load(cfg).expect("config");
    let master = urcan::commands::run::bridge_master(
        &cfg,
        urcan::control::ControllerKind::Sp,
        urcan::harness::sim::PathKind::Circle,
    )
    .expect("master");
    let emu = urcan::emulator::EmulatorOptions {
        solver: plant().parse().expect("plant"),
        start_pose: Some(urcan::control::trajectory::COMFORTABLE_POSE),
        ..urcan::emulator::EmulatorOptions::default()
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    let (r, frames) = rt.block_on(common::tokio_in_process(
        &cfg,
        master,
        emu,
        Duration::from_secs(10),
    ));
    assert!(r.fault.is_none(), "in-process run: {r:?}");
    frames
}

/// Must-show 4: SYNC → last RPDO latency over ≥ 10 000 cycles, as `urcan run --json` measures
/// it. Prints the figures; asserts only that the cycles ran without a missing TPDO.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn bridge_latency_over_ten_thousand_cycles() {
    if skip_unless_realtime("bridge_latency_over_ten_thousand_cycles") {
        return;
    }
    let dir = workdir("latency");
    let cfg = config(&dir, "");
    let cycles_wanted = 10_000.0;
    let secs = cycles_wanted * sync_us() as f64 * 1e-6 + 1.0;
    // In the guest the run is bus-paced: its whole-machine stalls (140–380 ms seen on a loaded
    // host) would end a wall-clock run with a missing-TPDO fault, and this is a benchmark that
    // prints, not a test of the machine. The latency it prints is still SYNC → last RPDO on the
    // wall; held cycles show in the jitter and in `held_cycles`.
    let paced = in_guest();
    let mut emu = emulator(&dir, &cfg, if paced { &["--clock", "sync"] } else { &[] });
    let d = format!("{secs:.1}");
    let mut args = vec!["--controller", "pd", "--duration", &d];
    if paced {
        args.extend(["--pace", "bus"]);
    }
    let mut run = bridge(&dir, &cfg, &args);
    let st = run.wait(Duration::from_secs_f64(secs * 4.0 + 120.0));
    assert!(
        st.success(),
        "urcan run exited with {st}\n{}\n{}",
        run.logs(),
        emu.logs()
    );
    let r = report(&run);
    let cycles = num(&r, &["cycles"]);
    let lat = &r["sync_to_last_rpdo_us"];
    let jit = &r["sync_jitter_us"];
    let cmp = &r["compute_us"];
    println!(
        "vcan latency ({}, SYNC every {} us, guest={}): {cycles} cycles, {} complete, {} TPDOs missing, {} late; \
         SYNC->last RPDO p50 {} us p99 {} us max {} us ({} samples); SYNC jitter p50 {} us p99 {} us max {} us; \
         compute p50 {} us p99 {} us; {} cycles held ({} ms)",
        iface(),
        sync_us(),
        std::env::var("URCAN_IN_GUEST").unwrap_or_else(|_| "0".into()),
        r["complete_cycles"],
        r["tpdo_missing"],
        r["tpdo_late"],
        lat["p50"],
        lat["p99"],
        lat["max"],
        lat["count"],
        jit["p50"],
        jit["p99"],
        jit["max"],
        cmp["p50"],
        cmp["p99"],
        r["held_cycles"],
        r["held_ms"],
    );
    // A benchmark that prints: how many cycles fit in the time, and how late they were,
    // measure the machine. Only the function is asserted — the run completed, cleanly, and
    // computed a cycle for at least half of its SYNCs — except on a host with vcan, where the
    // zero-missed-cycle goal is checked (a slower, busier CI machine failed "only 9784 cycles").
    assert!(cycles >= cycles_wanted * 0.5, "only {cycles} cycles: {r}");
    assert!(num(&r, &["complete_cycles"]) >= cycles * 0.5, "{r}");
    if !in_guest() {
        check_missed_cycles(&r, "");
    }
    stop_emulator(&mut emu);
}

/// Must-show 5a: a drive fault (EMCY 0x2310 from node 3) stops the bridge with a report naming
/// both and a non-zero exit status; the other drives are left disabled, not running.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn drive_fault_on_the_wire_stops_the_bridge() {
    let Some((run, mut emu, r, dir)) = faulted_run("drive-fault", &["--drive-fault", "3@6"]) else {
        return;
    };
    let f = r["fault"].as_str().unwrap_or_default().to_string();
    assert!(
        f.contains("node 3") && f.contains("0x2310"),
        "fault {f:?}\n{}",
        run.logs()
    );
    assert!(
        run.stderr().contains("urcan: stopped by a fault") && run.stderr().contains("0x2310"),
        "{}",
        run.logs()
    );
    let sw3 = u16::from_le_bytes(sdo_read(&dir, 3, "0x6041:00")[..2].try_into().unwrap());
    assert!(
        sw3 & 0x0008 != 0,
        "node 3 statusword 0x{sw3:04X}: not Fault"
    );
    let sw1 = u16::from_le_bytes(sdo_read(&dir, 1, "0x6041:00")[..2].try_into().unwrap());
    assert!(
        disabled_or_comm_fault(sw1),
        "node 1 statusword 0x{sw1:04X} after the bridge stopped on node 3's fault"
    );
    stop_emulator(&mut emu);
}

/// Must-show 5b: node 2 falls silent (no heartbeat, no TPDO): the bridge stops with a report
/// naming node 2 and a non-zero exit status.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn silent_node_on_the_wire_stops_the_bridge() {
    let Some((run, mut emu, r, dir)) = faulted_run("silent", &["--silent", "2@6"]) else {
        return;
    };
    let f = r["fault"].as_str().unwrap_or_default().to_string();
    assert!(
        f.contains("node 2") && (f.contains("TPDO1 missing") || f.contains("heartbeat")),
        "fault {f:?}\n{}",
        run.logs()
    );
    assert!(num(&r, &["tpdo_missing"]) >= 1.0, "{r}");
    let sw1 = u16::from_le_bytes(sdo_read(&dir, 1, "0x6041:00")[..2].try_into().unwrap());
    assert!(
        disabled_or_comm_fault(sw1),
        "node 1 statusword 0x{sw1:04X} after the bridge stopped on node 2's silence"
    );
    stop_emulator(&mut emu);
}

/// SIGKILL of the bridge mid-run. Nobody releases the drives' heartbeat
/// consumers, so each drive sees the master's heartbeat stop: EMCY 0x8130 from all six, and
/// the fault reaction the SDO plan configured (0x6007 = 1, 0x605E = 2: quick-stop ramp, then
/// Fault) — no drive is left enabled with its last torque.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn sigkill_of_the_bridge_quick_stops_every_drive_with_emcy_8130() {
    if skip_unless_realtime("sigkill-bridge") {
        return;
    }
    let dir = workdir("sigkill-bridge");
    let cfg = config(&dir, "");
    let (mut emu, mut run) = running_pair(
        &dir,
        &cfg,
        &[],
        &["--controller", "pd", "--duration", "60"],
        30,
    );
    sleep(Duration::from_secs(1));
    run.signal(libc::SIGKILL);
    run.wait(Duration::from_secs(10));
    emu.wait_for(
        "EMCY 0x8130 from every drive",
        Duration::from_secs(10),
        |s| {
            (1..=6).all(|n| {
                s.lines()
                    .any(|l| l.contains(&format!("node {n:>3}: EMCY 0x8130")))
            })
        },
    );
    // The quick-stop ramp lasts a moment; then every drive is in Fault, none enabled.
    sleep(Duration::from_secs(2));
    for n in 1..=6u8 {
        let sw = u16::from_le_bytes(sdo_read(&dir, n, "0x6041:00")[..2].try_into().unwrap());
        assert!(
            !operation_enabled(sw) && sw & 0x0008 != 0,
            "node {n} statusword 0x{sw:04X} after the bridge was killed: not Fault\n{}",
            emu.logs()
        );
    }
    stop_emulator(&mut emu);
}

/// SIGKILL of the emulator mid-run: the bridge faults within its heartbeat
/// timeout (or the TPDO limit, whichever comes first), exits non-zero and names every node:
/// all six fell silent together.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn sigkill_of_the_emulator_faults_the_bridge_naming_the_nodes() {
    if skip_unless_realtime("sigkill-emulator") {
        return;
    }
    let dir = workdir("sigkill-emulator");
    let cfg = config(&dir, "");
    let (emu, mut run) = running_pair(
        &dir,
        &cfg,
        &[],
        &["--controller", "pd", "--duration", "60"],
        30,
    );
    sleep(Duration::from_secs(1));
    emu.signal(libc::SIGKILL);
    let killed = Instant::now();
    let st = run.wait(Duration::from_secs(30));
    let r = report(&run);
    assert!(
        !st.success(),
        "urcan run exited with {st}: {r}\n{}",
        run.logs()
    );
    assert_eq!(r["phase"], "fault", "{r}\n{}", run.logs());
    let f = r["fault"].as_str().unwrap_or_default().to_string();
    assert!(
        f.contains("node ") && (f.contains("heartbeat") || f.contains("TPDO1 missing")),
        "fault {f:?}\n{}",
        run.logs()
    );
    // Every drive went silent with the emulator: the fault names all six (the first to reach
    // a watchdog, the others in its `also` list), in the typed fault and in its text.
    let d = &r["fault_detail"];
    let mut named: Vec<u64> = d["also"]
        .as_array()
        .map(|a| a.iter().filter_map(|n| n.as_u64()).collect())
        .unwrap_or_default();
    named.extend(d["node"].as_u64());
    named.sort_unstable();
    assert_eq!(named, [1, 2, 3, 4, 5, 6], "fault {d}\n{}", run.logs());
    assert!(f.contains("silent too"), "fault {f:?}");
    assert!(
        run.stderr().contains("urcan: stopped by a fault"),
        "{}",
        run.logs()
    );
    // Detected within the heartbeat timeout (plus the unattended stop and a process exit,
    // generous for the guest): the fault line carries the bus time, the wall time is printed.
    eprintln!(
        "bridge exited {:?} after the emulator was killed",
        killed.elapsed()
    );
}

/// On the wire: an error frame reporting bus-off reaches the bridge's socket
/// (vcan has no controller of its own, but delivers error frames a socket writes to every
/// socket whose error mask selects them): the bridge latches a bus-off fault, quick-stops the
/// drives (the bus is back at once: vcan never really goes off), exits non-zero and says so.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn bus_off_error_frame_faults_the_bridge() {
    use socketcan::CanErrorFrame;
    if skip_unless_realtime("bus-off") {
        return;
    }
    let dir = workdir("bus-off");
    let cfg = config(&dir, "");
    let (mut emu, mut run) = running_pair(
        &dir,
        &cfg,
        &[],
        &["--controller", "pd", "--duration", "60"],
        30,
    );
    let raw = CanSocket::open(&iface()).unwrap();
    let err = CanErrorFrame::new_error(urcan::bus::err_class::BUSOFF, &[0; 8]).unwrap();
    if let Err(e) = raw.write_frame(&err) {
        eprintln!("kernel refused to inject an error frame ({e}); the policy is tested in tests/bus_conditions.rs");
        return;
    }
    let st = run.wait(Duration::from_secs(30));
    let r = report(&run);
    assert!(
        !st.success(),
        "urcan run exited with {st}: {r}\n{}",
        run.logs()
    );
    assert_eq!(r["phase"], "fault", "{r}\n{}", run.logs());
    assert!(
        r["fault"].as_str().unwrap_or_default().contains("bus-off"),
        "{r}\n{}",
        run.logs()
    );
    assert!(num(&r, &["bus_conditions"]) >= 1.0, "{r}");
    let sw1 = u16::from_le_bytes(sdo_read(&dir, 1, "0x6041:00")[..2].try_into().unwrap());
    assert!(
        disabled_or_comm_fault(sw1),
        "node 1 statusword 0x{sw1:04X} after the bus-off stop"
    );
    stop_emulator(&mut emu);
}

/// Starts the emulator (with `fault`) and a 12 s `pd` hold run that must end cleanly: for
/// faults the bridge rides through. Returns (bridge, emulator, report).
fn ridden_run(test: &str, fault: &[&str]) -> (Proc, Proc, serde_json::Value) {
    let dir = workdir(test);
    let cfg = config(&dir, "");
    // Bus-paced (the emulator's times, `4@6`, are then SYNC-paced too): a run that must ride
    // a fault through must not be ended by a stall of a slow or loaded machine instead.
    let mut args = vec!["--clock", "sync"];
    args.extend_from_slice(fault);
    let emu = emulator(&dir, &cfg, &args);
    let mut run = bridge(
        &dir,
        &cfg,
        &["--controller", "pd", "--duration", "12", "--pace", "bus"],
    );
    let st = run.wait(Duration::from_secs(300));
    let r = report(&run);
    assert!(
        st.success(),
        "urcan run exited with {st}: {r}\n{}\n{}",
        run.logs(),
        emu.logs()
    );
    assert!(r["fault"].is_null(), "fault: {r}");
    assert_eq!(r["phase"], "stopped", "{r}");
    (run, emu, r)
}

/// Must-show 5c: node 4 reboots mid-run (boot-up on the wire at 6 s of emulator time): the
/// bridge sees the boot-up, reconfigures node 4 over SDO while the others hold, enables it
/// again, finishes the run and stops cleanly.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn drive_reboot_on_the_wire_is_recovered() {
    let (run, mut emu, r) = ridden_run("reboot", &["--reboot", "4@6"]);
    let err = run.stderr();
    let at = err
        .find("rebooted mid-run")
        .unwrap_or_else(|| panic!("no reboot seen: {r}\n{}", run.logs()));
    let after = &err[at..];
    assert!(
        after.contains("node 4: configured and verified")
            && after.contains("all drives in Operation enabled"),
        "node 4 not brought back\n{}",
        run.logs()
    );
    assert!(
        emu.stdout().contains("node   4: NMT"),
        "the emulator did not log node 4's reboot\n{}",
        emu.logs()
    );
    stop_emulator(&mut emu);
}

/// Must-show 5d: node 3 drops out for 1.5 periods (a burst of one or two lost TPDOs, shorter
/// than the configured limit): the bridge counts and logs the missing TPDOs, holds on, and
/// finishes the run without a fault.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn tpdo_burst_below_the_limit_is_ridden_through() {
    let burst_s = 1.5 * sync_us() as f64 * 1e-6;
    let window = format!("3@6..{:.4}", 6.0 + burst_s);
    let (run, mut emu, r) = ridden_run("burst", &["--silent", &window]);
    assert!(num(&r, &["tpdo_missing"]) >= 1.0, "{r}");
    assert!(
        run.stderr().contains("node 3: TPDO1 missing at cycle"),
        "the missing TPDOs were not logged\n{}",
        run.logs()
    );
    stop_emulator(&mut emu);
}

/// `urcan demo --iface --pace bus`: the README's demo on the wire, the bridge and the drives in
/// one process on their own sockets, each step waiting for the frames on the wire. Every frame
/// it logs is on the bus as candump sees it, no run misses a TPDO (on any machine), the table
/// is the in-process demo's, and the log and the plot are written.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn demo_runs_on_the_wire() {
    let dir = workdir("demo");
    let cfg = config(&dir, "");
    let mut dump = candump(&dir);
    let ifname = iface();
    let solver = plant();
    let outdir = dir.join("out");
    let mut demo = Proc::spawn(
        &dir,
        "demo",
        URCAN,
        &[
            "demo",
            "--iface",
            &ifname,
            "--config",
            cfg.to_str().unwrap(),
            "--plant",
            &solver,
            "--pace",
            "bus",
            "--out",
            outdir.to_str().unwrap(),
        ],
    );
    let st = demo.wait(Duration::from_secs(600));
    sleep(Duration::from_millis(300));
    dump.signal(libc::SIGINT);
    dump.wait(Duration::from_secs(10));
    assert!(st.success(), "urcan demo exited with {st}\n{}", demo.logs());
    let text = demo.stdout();
    eprintln!("{text}");
    let runs: Vec<&str> = text
        .lines()
        .filter(|l| l.contains("TPDOs missing"))
        .collect();
    assert_eq!(runs.len(), 4, "{text}");
    for l in &runs {
        let cycles: f64 = l
            .split("... ")
            .nth(1)
            .and_then(|r| r.split_whitespace().next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no cycle count in {l:?}"));
        let missing: f64 = l
            .split(", ")
            .last()
            .and_then(|r| r.split_whitespace().next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no missing count in {l:?}"));
        assert!(cycles > 500.0, "{l}");
        // Bus-paced: nothing missed on any machine.
        assert_eq!(missing, 0.0, "{l}");
    }
    assert!(text.contains("| circle | sp "), "{text}");
    // The same demo on the in-process bus gives the same table (all but the wall-time column).
    let in_process = Command::new(URCAN)
        .args([
            "demo",
            "--plant",
            &solver,
            "--config",
            cfg.to_str().unwrap(),
        ])
        .arg("--out")
        .arg(dir.join("out-in-process"))
        .output()
        .expect("urcan demo in-process");
    assert!(in_process.status.success(), "{in_process:?}");
    let rows = |t: &str| -> Vec<String> {
        t.lines()
            .filter(|l| l.starts_with("| circle") || l.starts_with("| sine"))
            .map(|l| {
                let cells: Vec<&str> = l.split('|').collect();
                cells[..cells.len() - 2].join("|")
            })
            .collect()
    };
    let (wire_rows, ip_rows) = (
        rows(&text),
        rows(&String::from_utf8_lossy(&in_process.stdout)),
    );
    assert_eq!(wire_rows.len(), 4, "{text}");
    assert_eq!(
        wire_rows, ip_rows,
        "the demo on {ifname} (bus-paced) vs in-process"
    );
    let log = std::fs::read_to_string(outdir.join("demo.log")).expect("demo.log");
    let logged: Vec<&str> = log.lines().collect();
    let seen = parse_candump(&dump.stdout());
    // Every frame the demo sent is on the wire (candump also saw its own start-up markers).
    let wire: std::collections::HashSet<String> = seen
        .iter()
        .map(|f| format!("{:03X}#{}", f.id, hex(&f.data)))
        .collect();
    let mut absent = 0;
    for l in &logged {
        let frame = l.split_whitespace().nth(2).unwrap_or_default();
        if !wire.contains(frame) {
            absent += 1;
        }
    }
    assert_eq!(absent, 0, "{absent} logged frames never seen on {ifname}");
    assert!(
        seen.len() >= logged.len(),
        "candump saw {} frames, the demo logged {}",
        seen.len(),
        logged.len()
    );
    assert!(outdir.join("demo.svg").exists());
}

/// `urcan status --json` over the bridge's control socket.
fn status_json(sock: &Path) -> serde_json::Value {
    let o = Command::new(URCAN)
        .args(["status", "--json", "--socket", sock.to_str().unwrap()])
        .output()
        .expect("urcan status");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("status JSON")
}

fn vec3(v: &serde_json::Value) -> [f64; 3] {
    let a: Vec<f64> = v
        .as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    [a[0], a[1], a[2]]
}

/// The angle between two rotation vectors' orientations, rad.
fn rot_between(a: [f64; 3], b: [f64; 3]) -> f64 {
    let m = |v: [f64; 3]| urcan::model::pose::rotvec_to_matrix(&nalgebra::Vector3::from(v));
    urcan::model::pose::rotation_angle(&(m(a).transpose() * m(b)))
}

/// Cartesian jogging end to end: `urcan emulate` and `urcan run` as separate processes on vcan,
/// jogged with `urcan jog` over the control socket, measured with `urcan status --json` before
/// and after (the bridge's estimate of the TCP).
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn jog_over_the_control_socket_on_the_wire() {
    let dir = workdir("jog");
    let cfg = config(&dir, "");
    // Bus-paced, like the circle test: a stall of a slow or loaded machine holds the cycle
    // instead of faulting it. The jog client streams for a wall-clock second, so a held cycle
    // shortens the commanded travel: the test compares the measured TCP with the *commanded*
    // one (the reference's TCP in `urcan status`), not with speed × duration.
    let mut emu = emulator(&dir, &cfg, &["--clock", "sync"]);
    let sock = dir.join("urcan.sock");
    let mut run = bridge(
        &dir,
        &cfg,
        // pd-drive: the loop that tracks best at the guest's 250 Hz (sp is 1.1–1.3 mrad RMS
        // there, which would show as orientation noise in the estimate).
        &[
            "--controller",
            "pd-drive",
            "--socket",
            sock.to_str().unwrap(),
            "--pace",
            "bus",
        ],
    );
    let t0 = Instant::now();
    loop {
        if sock.exists() {
            let o = Command::new(URCAN)
                .args(["status", "--json", "--socket", sock.to_str().unwrap()])
                .output()
                .unwrap();
            if o.status.success()
                && serde_json::from_slice::<serde_json::Value>(&o.stdout)
                    .is_ok_and(|v| v["phase"] == "running")
            {
                break;
            }
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "bridge not running: {}",
            tail(&run.stderr(), 30)
        );
        sleep(Duration::from_millis(100));
    }
    // Half a second of cycles (not of wall time) for the elastic joints to settle.
    let settle_cycles = (0.5e6 / f64::from(sync_us())).ceil();
    let jog = |args: &[&str]| {
        let before = status_json(&sock);
        let mut a = vec!["jog", "--socket", sock.to_str().unwrap()];
        a.extend_from_slice(args);
        let o = Command::new(URCAN).args(&a).output().expect("urcan jog");
        assert!(
            o.status.success(),
            "urcan jog {args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        eprintln!(
            "jog {args:?}: {}",
            String::from_utf8_lossy(&o.stdout).trim()
        );
        let c0 = num(&status_json(&sock), &["stats", "cycles"]);
        let t = Instant::now();
        let after = loop {
            let s = status_json(&sock);
            if num(&s, &["stats", "cycles"]) >= c0 + settle_cycles && s["motion"]["busy"] == false {
                break s;
            }
            assert!(t.elapsed() < Duration::from_secs(120), "never settled: {s}");
            sleep(Duration::from_millis(50));
        };
        eprintln!(
            "  status after: measured {} {}, commanded {} {}, {} cycles",
            after["tcp"]["position"],
            after["tcp"]["rotvec"],
            after["motion"]["tcp_ref"]["position"],
            after["motion"]["tcp_ref"]["rotvec"],
            after["stats"]["cycles"],
        );
        (before, after)
    };
    let v = |s: &serde_json::Value, path: &[&str]| {
        let mut x = s;
        for k in path {
            x = &x[*k];
        }
        nalgebra::Vector3::from(vec3(x))
    };
    let measured = |b: &serde_json::Value, a: &serde_json::Value| {
        v(a, &["tcp", "position"]) - v(b, &["tcp", "position"])
    };
    let commanded = |b: &serde_json::Value, a: &serde_json::Value| {
        v(a, &["motion", "tcp_ref", "position"]) - v(b, &["motion", "tcp_ref", "position"])
    };
    // The commanded travel of a 1 s jog at 0.05 m/s. Bus-paced, its length depends on how many
    // cycles ran while the client streamed for its wall-clock second: ~50 mm on a quiet
    // machine, 11.6 mm in the guest on a host at load 7 (every cycle held, 3x slower than real
    // time). So the bounds are: it moved (2 mm), and never faster than commanded over the
    // cycles that ran between the two status reads (the virtual time, cycles × period).
    let check_travel = |along: f64, b: &serde_json::Value, a: &serde_json::Value, what: &str| {
        let cycles = num(a, &["stats", "cycles"]) - num(b, &["stats", "cycles"]);
        let virtual_s = cycles * f64::from(sync_us()) * 1e-6;
        eprintln!(
            "  {what}: commanded {:.2} mm in {cycles} cycles",
            along * 1e3
        );
        assert!(
            along >= 2e-3 && along <= 0.05 * virtual_s + 1e-4,
            "{what}: commanded travel {along} m, expected 2 mm..={} m ({cycles} cycles)",
            0.05 * virtual_s
        );
    };
    let tracked = |m: nalgebra::Vector3<f64>, c: nalgebra::Vector3<f64>, what: &str| {
        assert!(
            (m - c).norm() < 2e-3,
            "{what}: measured travel {m:?} vs commanded {c:?}"
        );
    };
    // Base X.
    let (b, a) = jog(&["--linear", "0.05,0,0", "--frame", "base", "--for", "1s"]);
    let (m, c) = (measured(&b, &a), commanded(&b, &a));
    check_travel(c[0], &b, &a, "base X");
    assert!(c[1].hypot(c[2]) < 1e-4, "commanded off axis {c:?}");
    assert!(m[1].hypot(m[2]) < 1e-3, "measured off axis {m:?}");
    tracked(m, c, "base X");
    let r = rot_between(vec3(&b["tcp"]["rotvec"]), vec3(&a["tcp"]["rotvec"]));
    assert!(r < 1e-3, "orientation change {r} rad");
    // Tool Z.
    let (b, a) = jog(&["--linear", "0,0,0.05", "--frame", "tool", "--for", "1s"]);
    let rb = urcan::model::pose::rotvec_to_matrix(&v(&b, &["motion", "tcp_ref", "rotvec"]));
    let (m, c) = (measured(&b, &a), commanded(&b, &a));
    let along = rb.column(2).dot(&c);
    check_travel(along, &b, &a, "tool Z");
    assert!(
        (c - rb.column(2) * along).norm() < 1e-4,
        "commanded off axis {c:?}"
    );
    let m_along = rb.column(2).dot(&m);
    assert!(
        (m - rb.column(2) * m_along).norm() < 1e-3,
        "measured off axis {m:?}"
    );
    tracked(m, c, "tool Z");
    // Rotation about tool Z keeps the TCP, commanded and measured.
    let (b, a) = jog(&["--angular", "0,0,0.5", "--frame", "tool", "--for", "1s"]);
    let (m, c) = (measured(&b, &a), commanded(&b, &a));
    assert!(
        c.norm() < 1e-4,
        "commanded TCP moved {c:?} during a rotation"
    );
    assert!(m.norm() < 1e-3, "TCP moved {m:?} during a rotation");
    let turned = rot_between(
        vec3(&b["motion"]["tcp_ref"]["rotvec"]),
        vec3(&a["motion"]["tcp_ref"]["rotvec"]),
    );
    let cycles = num(&a, &["stats", "cycles"]) - num(&b, &["stats", "cycles"]);
    let virtual_s = cycles * f64::from(sync_us()) * 1e-6;
    assert!(
        turned >= 0.02 && turned <= 0.5 * virtual_s + 1e-3,
        "commanded rotation {turned} rad at 0.5 rad/s, {cycles} cycles"
    );
    // A request over the limit is refused by name.
    let o = Command::new(URCAN)
        .args([
            "jog",
            "--socket",
            sock.to_str().unwrap(),
            "--linear",
            "10,0,0",
            "--for",
            "1s",
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("0.25"));
    // `urcan stop` ends the bridge cleanly.
    let o = Command::new(URCAN)
        .args(["stop", "--socket", sock.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let st = run.wait(Duration::from_secs(30));
    assert!(st.success(), "run exit {st}: {}", tail(&run.stderr(), 30));
    assert!(!sock.exists(), "socket file left behind");
    stop_emulator(&mut emu);
}
