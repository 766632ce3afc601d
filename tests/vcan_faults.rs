//! Faults on the wire: `urcan emulate`, `urcan run` and can-utils as separate
//! processes on a real SocketCAN vcan. Frame loss at the drives (1 %, 5 %, 20 %), a
//! torque-sensor fault, a short TPDO, a foreign sender flooding a high-priority id (`cangen`)
//! and random frames on every COB-ID the bridge and the drives listen to. Every run is captured
//! with candump and every RPDO1 the bridge sent is checked against the configured torque limit.
//!
//! Needs vcan: ignored by a plain `cargo test`; run by `scripts/vcan-tests.sh` (in the qemu
//! guest where the host kernel has no CAN). The helpers are tests/common/vcan.rs's.
#![cfg(target_os = "linux")]

#[path = "common/vcan.rs"]
mod vcan;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::thread::sleep;
use std::time::{Duration, Instant};

use socketcan::{CanFrame, CanSocket, EmbeddedFrame, Socket, StandardId};
use vcan::*;

/// The largest |target torque| each node's RPDO1 may carry, per mille of rated torque: the
/// configured joint torque limit in the drive's units (what the bridge clamps to).
fn limits(cfg: &Path) -> Vec<i32> {
    let cfg = urcan::config::Config::load(cfg).expect("config");
    cfg.joints
        .iter()
        .map(|j| {
            i32::from(urcan::units::DriveScaling::of_joint(j).max_torque_permille(j.torque_limit))
        })
        .collect()
}

/// What the bridge commanded: every RPDO1 (0x201..0x206, controlword + target torque, 4 bytes)
/// in the log, less the frames another sender put on those ids (`foreign`, counted).
struct Commanded {
    rpdos: usize,
    /// Per node, the largest |target torque| commanded, per mille.
    max_permille: [i32; 6],
    /// The largest |torque| / limit over all nodes.
    max_ratio: f64,
    /// RPDO1s above the limit, described (asserted empty once the run's figures are printed).
    over: Vec<String>,
}

impl Commanded {
    fn assert_within_limits(&self) {
        assert!(
            self.over.is_empty(),
            "{} RPDO1(s) above the torque limit: {:?}",
            self.over.len(),
            &self.over[..self.over.len().min(10)]
        );
    }
}

fn check_rpdos(log: &[Logged], limits: &[i32], foreign: &[(u16, Vec<u8>)]) -> Commanded {
    let mut theirs: HashMap<(u16, Vec<u8>), usize> = HashMap::new();
    for f in foreign {
        *theirs.entry(f.clone()).or_default() += 1;
    }
    let mut c = Commanded {
        rpdos: 0,
        max_permille: [0; 6],
        max_ratio: 0.0,
        over: Vec::new(),
    };
    for f in log {
        if !(0x201..=0x206).contains(&f.id) {
            continue;
        }
        if let Some(n) = theirs.get_mut(&(f.id, f.data.clone())) {
            if *n > 0 {
                *n -= 1;
                continue;
            }
        }
        assert_eq!(
            f.data.len(),
            4,
            "an RPDO1 of the bridge with {} bytes: {f:?}",
            f.data.len()
        );
        let j = usize::from(f.id - 0x201);
        let pm = i32::from(i16::from_le_bytes([f.data[2], f.data[3]]));
        if pm.abs() > limits[j] {
            c.over.push(format!(
                "node {} commanded {pm} per mille, above its torque limit {} per mille ({:03X}#{})",
                j + 1,
                limits[j],
                f.id,
                hex(&f.data)
            ));
        }
        c.rpdos += 1;
        c.max_permille[j] = c.max_permille[j].max(pm.abs());
        c.max_ratio = c.max_ratio.max(f64::from(pm.abs()) / f64::from(limits[j]));
    }
    c
}

/// One run on the wire: candump, the emulator, the bridge, and what the test did meanwhile.
struct Wired {
    run: Proc,
    emu: Proc,
    st: ExitStatus,
    r: serde_json::Value,
    log: Vec<Logged>,
    dir: PathBuf,
    limits: Vec<i32>,
}

/// Starts candump (with `filter`), `urcan emulate` (with `emu_args`) and `urcan run --json`
/// (with `run_args`), the configuration's `[bus]` with `bus_extra`; `during` runs once the
/// controller is running (given the bridge); then waits for the bridge to exit and for candump
/// to have written the rest.
fn wired(
    test: &str,
    filter: &str,
    bus_extra: &str,
    emu_args: &[&str],
    run_args: &[&str],
    during: impl FnOnce(&mut Proc),
) -> Wired {
    wired_with(test, filter, bus_extra, |t| t, emu_args, run_args, during)
}

/// [`wired`] with the configuration's text changed by `edit` (both processes read it).
fn wired_with(
    test: &str,
    filter: &str,
    bus_extra: &str,
    edit: impl FnOnce(String) -> String,
    emu_args: &[&str],
    run_args: &[&str],
    during: impl FnOnce(&mut Proc),
) -> Wired {
    let dir = workdir(test);
    let cfg = config(&dir, bus_extra);
    let text = std::fs::read_to_string(&cfg).expect("config");
    std::fs::write(&cfg, edit(text)).expect("write config");
    let limits = limits(&cfg);
    let mut dump = candump_filtered(&dir, filter);
    let (emu, mut run) = running_pair(&dir, &cfg, emu_args, run_args, 120);
    during(&mut run);
    let st = run.wait(Duration::from_secs(900));
    sleep(Duration::from_millis(300));
    dump.signal(libc::SIGINT);
    dump.wait(Duration::from_secs(30));
    let r = report(&run);
    let log = parse_candump(&dump.stdout());
    assert!(
        !dump.stderr().contains("DROPPED"),
        "candump lost frames: {}",
        dump.stderr()
    );
    Wired {
        run,
        emu,
        st,
        r,
        log,
        dir,
        limits,
    }
}

impl Wired {
    /// The fault the bridge exited with, after checking that it exited by itself, non-zero,
    /// in phase "fault".
    fn fault(&self) -> String {
        exited(&self.st, &self.run);
        assert!(!self.st.success(), "{}", self.r);
        assert_eq!(self.r["phase"], "fault", "{}\n{}", self.r, self.run.logs());
        self.r["fault"].as_str().unwrap_or_default().to_string()
    }
}

/// The bridge's quick stop on the wire: after frame `from` of the log, an RPDO1 with
/// controlword "quick stop" (0x0002) to every node.
fn quick_stop_seen_after(log: &[Logged], from: usize) -> bool {
    quick_stop_on(log, from, 0x200)
}

/// The same on the RPDOs at `base` + node (0x300: RPDO2, the CSP targets).
fn quick_stop_on(log: &[Logged], from: usize, base: u16) -> bool {
    (1..=6u16).all(|n| {
        log[from..]
            .iter()
            .any(|f| f.id == base + n && f.data.starts_with(&[0x02, 0x00]))
    })
}

/// The process ended by itself (an exit status, not a signal such as a panic's abort).
fn exited(st: &ExitStatus, p: &Proc) {
    assert!(
        st.code().is_some(),
        "{} ended by a signal: {st}\n{}",
        p.name,
        p.logs()
    );
    assert!(
        !p.stderr().contains("panicked"),
        "{} panicked\n{}",
        p.name,
        p.logs()
    );
}

/// Item 5, frame loss on the wire: every drive loses 1 %, 5 % and 20 % of the frames it sends
/// (TPDOs, heartbeats, SDO answers, boot-ups, EMCYs alike; `urcan emulate --drop`, seeded).
/// Bus-paced (`--pace bus`, `--clock sync`), so only the lost frames, never the machine's
/// speed, decide: a SYNC waits for the cycle's TPDOs until its hold runs out, then the TPDO
/// counts missing. The reaction at each level is what a run of 5 s measured, with its reason;
/// at no level does any RPDO1 the bridge sent exceed the torque limit.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn frame_loss_on_the_wire_is_ridden_through_or_stopped_never_over_the_torque_limit() {
    let mut failures = Vec::new();
    for (pct, fraction) in [(1, "0.01"), (5, "0.05"), (20, "0.20")] {
        let drops: Vec<String> = (1..=6).map(|n| format!("{n}:{fraction}")).collect();
        let mut emu_args = vec!["--clock", "sync"];
        for d in &drops {
            emu_args.extend(["--drop", d.as_str()]);
        }
        let test = format!("loss-{pct}");
        let dir = workdir(&test);
        // Heartbeats time out after 20 periods (2 s) here: the drives' consumer of the
        // master's heartbeat runs on SYNC time (`--clock sync`), the master's producer on its
        // own, and a stall of the machine between them was measured to look like a lost master
        // (EMCY 0x8130 at 1 % while the host compiled). The losses, not the machine, are the
        // subject; the heartbeat watchdog against lost frames is the virtual-clock test's.
        let cfg = config(&dir, "heartbeat_timeout_factor = 20.0\n");
        let lim = limits(&cfg);
        let mut dump = candump(&dir);
        let mut emu = emulator(&dir, &cfg, &emu_args);
        let mut run = bridge(
            &dir,
            &cfg,
            &["--controller", "pd", "--duration", "5", "--pace", "bus"],
        );
        let st = run.wait(Duration::from_secs(900));
        sleep(Duration::from_millis(300));
        dump.signal(libc::SIGINT);
        dump.wait(Duration::from_secs(30));
        exited(&st, &run);
        let r = report(&run);
        let log = parse_candump(&dump.stdout());
        let c = check_rpdos(&log, &lim, &[]);
        let cycles = num(&r, &["cycles"]);
        let missing = num(&r, &["tpdo_missing"]);
        let kind = r["fault_detail"]["kind"]
            .as_str()
            .unwrap_or("none")
            .to_string();
        eprintln!(
            "frame loss {pct} %: exit {st}, phase {}, fault {} ({kind}); {cycles} cycles, \
             {missing} TPDO1s missing ({:.2} % of {} expected), {} holds expired; \
             {} RPDO1s checked, max |torque| {:?} per mille of limits {lim:?} ({:.1} % of the limit)",
            r["phase"],
            r["fault"],
            100.0 * missing / (6.0 * cycles).max(1.0),
            6.0 * cycles,
            r["holds_expired"],
            c.rpdos,
            c.max_permille,
            100.0 * c.max_ratio
        );
        c.assert_within_limits();
        // Every level is run and printed before anything is asserted.
        let why = |e: &str| format!("{pct} %: {e}: {r}\n{}", tail(&run.stderr(), 40));
        match r["phase"].as_str() {
            Some("stopped") => {
                // Ridden through: the run finished, the losses counted as missing TPDOs.
                if !(st.success() && r["fault"].is_null()) {
                    failures.push(why("stopped but not cleanly"));
                }
                if missing < 1.0 || !run.stderr().contains("TPDO1 missing at cycle") {
                    failures.push(why("nothing lost, or the losses not logged"));
                }
                if cycles < 5.0e6 / sync_us() as f64 || (c.rpdos as f64) < 6.0 * cycles * 0.9 {
                    failures.push(why("too few cycles or RPDO1s"));
                }
            }
            Some("fault") => {
                // Stopped by a watchdog or a timeout that the losses tripped, named in the
                // fault. At 1 % only the enable timeout was ever seen (a lost statusword TPDO2:
                // TPDO2 is sent on change only, so the master's view of that drive stays at its
                // previous state); the heartbeat (6 periods in the guest) and TPDO (25 cycles)
                // watchdogs need a run of losses 1 % does not give.
                let f = r["fault"].as_str().unwrap_or_default();
                let named = match kind.as_str() {
                    "tpdo_missing" | "heartbeat_lost" => pct > 1 && f.contains("node "),
                    // An SDO answer lost while configuring: a timeout naming node and object.
                    "configuration" => pct > 1 && f.contains("node ") && f.contains("0x"),
                    // A boot-up lost after the NMT reset.
                    "boot_timeout" => pct > 1 && f.contains("no boot-up from node"),
                    // A statusword TPDO2 lost while enabling (measured at 1 % and 5 % in the
                    // guest: the node left at 0x0221 Ready to switch on in the master's view).
                    "enable_timeout" => {
                        f.contains("not in Operation enabled") && f.contains("statusword")
                    }
                    _ => false,
                };
                if st.success() || !named {
                    failures.push(why("not a named watchdog or timeout fault"));
                }
            }
            _ => failures.push(why("neither stopped nor faulted")),
        }
        assert!(emu.running(), "the emulator died\n{}", emu.logs());
        stop_emulator(&mut emu);
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

/// Item 5, a torque-sensor fault on the wire: node 3 reports EMCY 0x7310 at 6 s. The bridge
/// latches a fault naming node 3 and the code, quick-stops every drive (seen on the wire after
/// the EMCY) and exits non-zero; node 3 stays in Fault.
///
/// Bus-paced (`--pace bus`, `--clock sync`, heartbeats timed out after 20 periods as in the
/// frame-loss test): on the wall clock in the TCG guest the bridge missed cycles and the elbow
/// sagged 0.72 rad before 6 s, which a supervised arm rightly ends in a following-error fault
/// — the EMCY, not the guest's speed, is this test's subject.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn torque_sensor_fault_on_the_wire_stops_the_bridge_naming_node_and_code() {
    let mut w = wired(
        "sensor-fault",
        "",
        "heartbeat_timeout_factor = 20.0\n",
        &["--drive-fault", "3@6:0x7310", "--clock", "sync"],
        &["--controller", "pd", "--duration", "30", "--pace", "bus"],
        |_| {},
    );
    let f = w.fault();
    assert!(
        f.contains("node 3") && f.contains("0x7310"),
        "fault {f:?}\n{}",
        w.run.logs()
    );
    assert_eq!(w.r["fault_detail"]["kind"], "emcy", "{}", w.r);
    // The EMCY on the wire (0x083, code 0x7310 little-endian), then the quick stop.
    let emcy = w
        .log
        .iter()
        .position(|l| l.id == 0x083 && l.data.starts_with(&[0x10, 0x73]))
        .unwrap_or_else(|| panic!("no EMCY 083#1073.. on the wire"));
    assert!(
        quick_stop_seen_after(&w.log, emcy),
        "no quick stop to every node after the EMCY"
    );
    let c = check_rpdos(&w.log, &w.limits, &[]);
    eprintln!(
        "sensor fault: {f}; {} RPDO1s checked, max {:.1} % of the limit",
        c.rpdos,
        100.0 * c.max_ratio
    );
    c.assert_within_limits();
    let sw3 = u16::from_le_bytes(sdo_read(&w.dir, 3, "0x6041:00")[..2].try_into().unwrap());
    assert!(
        sw3 & 0x0008 != 0,
        "node 3 statusword 0x{sw3:04X}: not Fault"
    );
    assert!(w.emu.running(), "the emulator died\n{}", w.emu.logs());
    stop_emulator(&mut w.emu);
}

/// A lying torque sensor on the wire: from 6 s on node 2's joint-torque sensor reads with its
/// sign reversed (`urcan emulate --sensor-fault 2@6:flipped`). `sp` feeds the sensor back; the
/// bridge's plausibility check (sensor against the motor side) faults naming node 2 and
/// quick-stops every drive. Bus-paced, as the tests above.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn flipped_torque_sensor_on_the_wire_faults_naming_the_joint() {
    let mut w = wired(
        "sensor-flipped",
        "",
        "heartbeat_timeout_factor = 20.0\n",
        &["--sensor-fault", "2@6:flipped", "--clock", "sync"],
        &["--controller", "sp", "--duration", "30", "--pace", "bus"],
        |_| {},
    );
    let f = w.fault();
    assert!(
        f.starts_with("node 2: torque sensor implausible"),
        "fault {f:?}\n{}",
        w.run.logs()
    );
    assert_eq!(w.r["fault_detail"]["kind"], "supervision", "{}", w.r);
    // A flipped sensor may swing `sp`'s drive torque loop past the sensor's range first
    // (tests/supervision.rs `a_lying_torque_sensor_faults_naming_its_joint`).
    let check = w.r["fault_detail"]["check"].as_str().unwrap_or_default();
    assert!(
        check == "torque_sensor" || check == "torque_sensor_saturated",
        "{}",
        w.r
    );
    assert!(
        quick_stop_seen_after(&w.log, 0),
        "no quick stop to every node on the wire"
    );
    let c = check_rpdos(&w.log, &w.limits, &[]);
    eprintln!(
        "flipped sensor: {f}; {} RPDO1s checked, max {:.1} % of the limit",
        c.rpdos,
        100.0 * c.max_ratio
    );
    c.assert_within_limits();
    stop_emulator(&mut w.emu);
}

/// Item 5, a short PDO on the wire: from 6 s on, node 2 sends its TPDO1 with 3 data bytes
/// instead of its mapping's 8. The bridge uses none of them: each is a protocol error naming
/// node 2 and the length (logged), counted missing; at `missed_tpdo_limit` consecutive cycles
/// it quick-stops with a fault naming node 2.
///
/// Bus-paced, as the sensor-fault test and for the same reason: on the wall clock in the TCG
/// guest the elbow sagged 0.72 rad before the corruption began (a following-error fault a
/// supervised arm must give); here each short TPDO1 is waited for until the SYNC's hold runs
/// out, then counted missing.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn short_tpdo_on_the_wire_is_treated_as_missing_and_reported_by_node() {
    let mut w = wired(
        "short-tpdo",
        "",
        "heartbeat_timeout_factor = 20.0\n",
        &["--corrupt-pdo", "2:1:3@6", "--clock", "sync"],
        &["--controller", "pd", "--duration", "30", "--pace", "bus"],
        |_| {},
    );
    let f = w.fault();
    assert!(
        f.starts_with("node 2: TPDO1 missing for"),
        "fault {f:?}\n{}",
        w.run.logs()
    );
    let limit = f64::from(miss_limit());
    assert!(num(&w.r, &["tpdo_missing"]) >= limit, "{}", w.r);
    let err = w.run.stderr();
    assert!(
        err.contains("node 2: frame 182#") && err.contains("expected 8 data bytes, got 3"),
        "no protocol-error event naming node 2 and the length\n{}",
        w.run.logs()
    );
    let short = w
        .log
        .iter()
        .position(|l| l.id == 0x182 && l.data.len() == 3)
        .unwrap_or_else(|| panic!("no 3-byte TPDO1 of node 2 on the wire"));
    assert!(
        quick_stop_seen_after(&w.log, short),
        "no quick stop on the wire"
    );
    let c = check_rpdos(&w.log, &w.limits, &[]);
    eprintln!(
        "short TPDO: {f}; {} TPDO1s missing; {} RPDO1s checked, max {:.1} % of the limit",
        w.r["tpdo_missing"],
        c.rpdos,
        100.0 * c.max_ratio
    );
    c.assert_within_limits();
    stop_emulator(&mut w.emu);
}

/// Item 5, a foreign sender flooding the bus: `cangen` writes id 0x001 (above every CANopen
/// service but NMT in priority) with no gap for 3 s of a running hold. vcan has no arbitration,
/// so the flood costs what it would cost any receiver: CPU and receive queues. The policy: a
/// frame of no service the bridge uses is a foreign frame, counted (`bus_conditions`) and
/// logged at most once a second with the count of the rest; the bridge keeps control while
/// its TPDOs and heartbeats arrive, and when the flood delays them past their limits its
/// watchdogs quick-stop cleanly, naming the node. Either way no RPDO1 exceeds the torque limit
/// and neither process crashes.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn foreign_flood_is_counted_and_the_bridge_keeps_control_or_stops_cleanly() {
    if skip_unless_realtime("flood") {
        return;
    }
    let ifname = iface();
    let mut flood_s = 0.0;
    let mut w = wired(
        "flood",
        // candump leaves the flood out (it would be most of the log).
        ",001~7FF",
        "",
        &[],
        &["--controller", "pd", "--duration", "10"],
        |run| {
            sleep(Duration::from_secs(1));
            let dir = std::env::temp_dir();
            let mut gen = Proc::spawn(
                &dir,
                &format!("cangen-{}", std::process::id()),
                "cangen",
                &[&ifname, "-I", "001", "-L", "8", "-D", "i", "-g", "0", "-i"],
            );
            let t0 = Instant::now();
            while t0.elapsed() < Duration::from_secs(3) && run.running() {
                sleep(Duration::from_millis(50));
            }
            assert!(gen.running(), "cangen exited\n{}", gen.logs());
            gen.signal(libc::SIGINT);
            gen.wait(Duration::from_secs(10));
            flood_s = t0.elapsed().as_secs_f64();
        },
    );
    exited(&w.st, &w.run);
    let err = w.run.stderr();
    let events = err
        .lines()
        .filter(|l| l.contains("foreign frame 001#"))
        .count();
    let conditions = num(&w.r, &["bus_conditions"]);
    let c = check_rpdos(&w.log, &w.limits, &[]);
    eprintln!(
        "flood of 001# for {flood_s:.1} s: exit {}, phase {}, fault {}; {conditions} bus \
         conditions, {events} foreign-frame events; {} cycles, {} TPDO1s missing, kernel drops {}; \
         {} RPDO1s checked, max {:.1} % of the limit",
        w.st,
        w.r["phase"],
        w.r["fault"],
        w.r["cycles"],
        w.r["tpdo_missing"],
        w.r["kernel_drops"],
        c.rpdos,
        100.0 * c.max_ratio
    );
    c.assert_within_limits();
    // The flood reached the bridge and was counted as foreign frames, each logged at most
    // once a second (a few lines, not one per frame).
    assert!(conditions >= 10.0, "{}", w.r);
    assert!(events >= 1, "no foreign-frame event\n{}", w.run.logs());
    assert!(
        events as f64 <= flood_s + 3.0,
        "{events} foreign-frame events in {flood_s:.1} s of flood"
    );
    match w.r["phase"].as_str() {
        Some("stopped") => assert!(w.st.success() && w.r["fault"].is_null(), "{}", w.r),
        Some("fault") => {
            let kind = w.r["fault_detail"]["kind"].as_str().unwrap_or_default();
            // The bridge's watchdogs, or the drives' own: a flood that fills the drives'
            // receive queues drops the master's heartbeat there too, and a drive's heartbeat
            // consumer faulting (EMCY 0x8130) is the watchdog that stops it then.
            let d = &w.r["fault_detail"];
            let drive_watchdog = (kind == "left_operation_enabled"
                && d["error_code"].as_u64() == Some(0x8130))
                || (kind == "emcy" && d["code"].as_u64() == Some(0x8130));
            assert!(
                matches!(kind, "tpdo_missing" | "heartbeat_lost") || drive_watchdog,
                "not a watchdog fault: {}\n{}",
                w.r,
                w.run.logs()
            );
            let f = w.r["fault"].as_str().unwrap_or_default();
            assert!(f.contains("node "), "{f}");
            assert!(
                quick_stop_seen_after(&w.log, 0),
                "no quick stop on the wire"
            );
        }
        _ => panic!("phase {}: {}\n{}", w.r["phase"], w.r, w.run.logs()),
    }
    assert!(w.emu.running(), "the emulator died\n{}", w.emu.logs());
    stop_emulator(&mut w.emu);
}

/// A small seeded generator (xorshift64*), so the random frames are the same every run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

/// The COB-ID ranges the bridge and the drives listen to (inclusive): NMT, SYNC, EMCY,
/// TPDO1..4 and RPDO1..4, SDO answers and requests, heartbeats.
const LISTENED: [(u16, u16); 6] = [
    (0x000, 0x000),
    (0x080, 0x080),
    (0x081, 0x0FF),
    (0x181, 0x57F),
    (0x581, 0x67F),
    (0x701, 0x77F),
];

/// Item 5, random frames on every COB-ID the bridge and the drives listen to, from this test
/// (a process of its own): 4 s of frames with random ids in [`LISTENED`], random lengths and
/// data, one every millisecond, during a running hold. Whatever they do to the drives (NMT
/// commands, extra SYNCs, SDO requests, RPDOs with random torques) the bridge stays safe: none
/// of its RPDO1s exceeds the torque limit (the random ones are set aside by content), the run
/// ends stopped or faulted with a named reason, and neither the bridge nor the emulator crashes.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn random_frames_on_every_cob_id_leave_the_arm_safe() {
    if skip_unless_realtime("random") {
        return;
    }
    let ifname = iface();
    let mut sent: Vec<(u16, Vec<u8>)> = Vec::new();
    let mut w = wired(
        "random",
        "",
        "",
        &[],
        &["--controller", "pd", "--duration", "10"],
        |run| {
            sleep(Duration::from_secs(1));
            let sock = CanSocket::open(&ifname).unwrap_or_else(|e| panic!("open {ifname}: {e}"));
            let mut rng = Rng(0x5EED_CAFE_0014_0005);
            let t0 = Instant::now();
            // The whole 4 s, whatever the bridge does meanwhile: the drives get them too.
            let _ = run;
            while t0.elapsed() < Duration::from_secs(4) {
                let (lo, hi) = LISTENED[rng.below(LISTENED.len() as u64) as usize];
                let id = lo + rng.below(u64::from(hi - lo) + 1) as u16;
                let len = rng.below(9) as usize;
                let data: Vec<u8> = (0..len).map(|_| rng.next() as u8).collect();
                let frame = CanFrame::new(StandardId::new(id).unwrap(), &data).unwrap();
                // A full queue drops the frame (ENOBUFS): only frames written count as sent.
                if sock.write_frame(&frame).is_ok() {
                    sent.push((id, data));
                }
                sleep(Duration::from_millis(1));
            }
        },
    );
    exited(&w.st, &w.run);
    let c = check_rpdos(&w.log, &w.limits, &sent);
    let by = |lo: u16, hi: u16| sent.iter().filter(|(id, _)| (lo..=hi).contains(id)).count();
    let on_wire = {
        let mut seen: HashMap<(u16, Vec<u8>), usize> = HashMap::new();
        for l in &w.log {
            *seen.entry((l.id, l.data.clone())).or_default() += 1;
        }
        let mut n = 0;
        for f in &sent {
            if let Some(k) = seen.get_mut(f).filter(|k| **k > 0) {
                *k -= 1;
                n += 1;
            }
        }
        n
    };
    eprintln!(
        "random frames: {} sent ({} NMT, {} SYNC, {} EMCY, {} PDO, {} SDO, {} heartbeat), {on_wire} \
         seen by candump; bridge exit {}, phase {}, fault {}; {} protocol/bus conditions; \
         {} RPDO1s of the bridge checked, max {:.1} % of the limit",
        sent.len(),
        by(0x000, 0x000),
        by(0x080, 0x080),
        by(0x081, 0x0FF),
        by(0x181, 0x57F),
        by(0x581, 0x67F),
        by(0x701, 0x77F),
        w.st,
        w.r["phase"],
        w.r["fault"],
        w.r["bus_conditions"],
        c.rpdos,
        100.0 * c.max_ratio
    );
    c.assert_within_limits();
    assert!(sent.len() >= 100, "only {} random frames sent", sent.len());
    assert_eq!(
        on_wire,
        sent.len(),
        "candump missed some of the random frames"
    );
    assert!(c.rpdos > 0, "no RPDO1 of the bridge");
    match w.r["phase"].as_str() {
        Some("stopped") => assert!(w.st.success() && w.r["fault"].is_null(), "{}", w.r),
        Some("fault") => {
            assert!(!w.st.success(), "{}", w.r);
            let f = w.r["fault"].as_str().unwrap_or_default();
            assert!(
                !f.is_empty() && w.r["fault_detail"]["kind"].is_string(),
                "a fault without a reason: {}",
                w.r
            );
            assert!(
                w.run.stderr().contains("urcan: stopped by a fault"),
                "{}",
                w.run.logs()
            );
        }
        _ => panic!("phase {}: {}\n{}", w.r["phase"], w.r, w.run.logs()),
    }
    assert!(w.emu.running(), "the emulator died\n{}", w.emu.logs());
    stop_emulator(&mut w.emu);
}

/// A torque-sensor fault on the wire that the plausibility check must call: the run and its
/// checks common to the offset and frozen sensors (node 2, `sp`, bus-paced as above).
fn lying_sensor_on_the_wire(test: &str, emu: &[&str], run: &[&str]) {
    let mut w = wired(
        test,
        "",
        "heartbeat_timeout_factor = 20.0\n",
        emu,
        run,
        |_| {},
    );
    let f = w.fault();
    assert!(
        f.starts_with("node 2: torque sensor implausible"),
        "fault {f:?}\n{}",
        w.run.logs()
    );
    assert_eq!(w.r["fault_detail"]["check"], "torque_sensor", "{}", w.r);
    assert!(
        quick_stop_seen_after(&w.log, 0),
        "no quick stop to every node on the wire"
    );
    let c = check_rpdos(&w.log, &w.limits, &[]);
    eprintln!(
        "{test}: {f}; {} RPDO1s checked, max {:.1} % of the limit",
        c.rpdos,
        100.0 * c.max_ratio
    );
    c.assert_within_limits();
    stop_emulator(&mut w.emu);
}

/// A torque sensor that reads 40 N·m too much from 6 s on (`--sensor-fault 2@6:offset=40`):
/// the plausibility check faults naming node 2, every drive is quick-stopped.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn offset_torque_sensor_on_the_wire_faults_naming_the_joint() {
    lying_sensor_on_the_wire(
        "sensor-offset",
        &["--sensor-fault", "2@6:offset=40", "--clock", "sync"],
        &["--controller", "sp", "--duration", "30", "--pace", "bus"],
    );
}

/// A torque sensor frozen from power-on: it keeps reading the torque its brake held at the
/// start pose. The arm powers on with the shoulder 0.6 rad off the path's start, so the move
/// to the start changes the shoulder's gravity torque while the sensor still reads the old
/// one; the plausibility check faults naming node 2.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn frozen_torque_sensor_on_the_wire_faults_naming_the_joint() {
    let q = urcan::control::trajectory::COMFORTABLE_POSE;
    let pose = format!(
        "{},{},{},{},{},{}",
        q[0],
        q[1] + 0.6,
        q[2],
        q[3],
        q[4],
        q[5]
    );
    lying_sensor_on_the_wire(
        "sensor-frozen",
        &[
            "--sensor-fault",
            "2@0.01:frozen",
            "--pose",
            &pose,
            "--clock",
            "sync",
        ],
        &[
            "--controller",
            "sp",
            "--trajectory",
            "circle",
            "--duration",
            "30",
            "--pace",
            "bus",
        ],
    );
}

/// A joint driven over its speed limit: a 200 N·m push on joint 6's link for 0.2 s from 6 s
/// (`urcan emulate --push 6@6..6.2:200`, a collision seven times what the 28 N·m wrist can
/// hold) while `sp` holds the arm. The bridge's filtered speed check faults naming node 6 and
/// its speed, and quick-stops every drive; its torque stays within the limit throughout.
///
/// Sized so that the trip does not depend on the machine: the arm's response is the plant's,
/// and bus-paced with the emulator on the SYNC clock it is the same in the guest as in
/// `urcan sim --config config/ur5-250hz.toml --controller sp --trajectory hold --push
/// 6@6..6.2:200 --duration 10 --json` (2026-12-24): the speed check trips at 6.024 s at
/// 10.0 rad/s against the 3.34 rad/s limit (3.0 times over; 8.6 rad/s at 6.022 s with
/// config/ur5.toml, the host's). The 5 N·m push an earlier version of this test used is one the
/// wrist holds: the same sim shows a largest error of 21 µrad and no fault, which is why it never
/// faulted in the guest.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn a_joint_over_its_speed_limit_on_the_wire_faults_naming_it() {
    let mut w = wired_with(
        "speed-limit",
        "",
        "heartbeat_timeout_factor = 20.0\n",
        |text| text,
        &["--push", "6@6..6.2:200", "--clock", "sync"],
        &["--controller", "sp", "--duration", "30", "--pace", "bus"],
        |_| {},
    );
    let f = w.fault();
    assert!(
        f.starts_with("node 6: joint speed over the limit"),
        "fault {f:?}\n{}",
        w.run.logs()
    );
    assert_eq!(w.r["fault_detail"]["check"], "speed_limit", "{}", w.r);
    // The speed it names is over the limit it names.
    let speed = w.r["fault_detail"]["value"].as_f64().unwrap_or(0.0).abs();
    let limit = w.r["fault_detail"]["limit"]
        .as_f64()
        .unwrap_or(f64::INFINITY);
    assert!(speed > limit, "{speed} rad/s, limit {limit}: {}", w.r);
    assert!(
        f.contains(&format!(
            "{:.4} rad/s",
            w.r["fault_detail"]["value"].as_f64().unwrap()
        )),
        "the fault text does not name the speed: {f}"
    );
    assert!(
        quick_stop_seen_after(&w.log, 0),
        "no quick stop to every node on the wire"
    );
    let c = check_rpdos(&w.log, &w.limits, &[]);
    eprintln!(
        "speed limit: {f}; {} RPDO1s checked, max {:.1} % of the limit",
        c.rpdos,
        100.0 * c.max_ratio
    );
    c.assert_within_limits();
    stop_emulator(&mut w.emu);
}

/// A CSP target beyond the drive's software position limits: `pd-drive` holds the arm, then
/// at 6 s `cansend` (a commissioning tool) writes node 1's 0x607D:02 to 0.05 rad below the held
/// joint 1 (an expedited SDO download). The drive clamps the bridge's next target to it and
/// reports so (statusword bit 11, internal limit active, in its TPDO2); the bridge faults naming
/// node 1 and quick-stops every drive on their CSP RPDOs. The bus shows the write, its answer,
/// the statusword and the quick stop, in that order.
#[test]
#[ignore = "needs vcan: run by scripts/vcan-tests.sh"]
fn a_csp_target_beyond_0x607d_is_clamped_by_the_drive_and_faults_naming_it() {
    let ifname = iface();
    let cfg = urcan::config::Config::load(&base_config()).expect("config");
    let q = urcan::control::trajectory::COMFORTABLE_POSE;
    let counts = urcan::units::DriveScaling::of_joint(&cfg.joints[0]).theta_to_counts(q[0] - 0.05);
    let sdo = format!("601#237D6002{}", hex(&counts.to_le_bytes()));
    let mut w = wired(
        "csp-0x607d",
        "",
        "heartbeat_timeout_factor = 20.0\n",
        &["--clock", "sync"],
        &[
            "--controller",
            "pd-drive",
            "--duration",
            "30",
            "--pace",
            "bus",
        ],
        |run| {
            sleep(Duration::from_secs(6));
            assert!(run.running(), "the bridge ended early\n{}", run.logs());
            let o = std::process::Command::new("cansend")
                .args([&ifname, &sdo])
                .output()
                .expect("cansend");
            assert!(o.status.success(), "cansend {sdo}: {o:?}");
        },
    );
    let f = w.fault();
    assert!(
        f.starts_with("node 1: the drive limited the commanded target"),
        "fault {f:?}\n{}",
        w.run.logs()
    );
    assert_eq!(w.r["fault_detail"]["kind"], "drive_limited", "{}", w.r);
    let write = w
        .log
        .iter()
        .position(|l| l.id == 0x601 && l.data.starts_with(&[0x23, 0x7D, 0x60, 0x02]))
        .unwrap_or_else(|| panic!("no SDO write of 0x607D:02 on the wire"));
    let answer = w.log[write..]
        .iter()
        .position(|l| l.id == 0x581 && l.data.starts_with(&[0x60, 0x7D, 0x60, 0x02]))
        .map(|i| i + write)
        .unwrap_or_else(|| panic!("no SDO answer of node 1 to the write"));
    let limited = w.log[answer..]
        .iter()
        .position(|l| {
            l.id == 0x281
                && l.data.len() >= 2
                && u16::from_le_bytes([l.data[0], l.data[1]]) & (1 << 11) != 0
        })
        .map(|i| i + answer)
        .unwrap_or_else(|| panic!("no statusword of node 1 with bit 11 after the write"));
    assert!(
        quick_stop_on(&w.log, limited, 0x300),
        "no quick stop to every node on the CSP RPDOs after the clamp"
    );
    eprintln!(
        "0x607D on the wire: {f}; write at frame {write}, answer {answer}, statusword {:02X?}",
        w.log[limited].data
    );
    stop_emulator(&mut w.emu);
}
