//! The master's failure paths at boot and at the stop, against the emulated drives on the
//! virtual clock with a man in the middle that drops or answers chosen frames: an SDO write
//! aborted during the configuration, an SDO that is never answered (retried, then a clear
//! failure), a node that never boots, a drive that never reaches Operation enabled, and a
//! heartbeat-consumer release that times out. Typed faults and events only, no log text.

use urcan::bridge::master::boot::SDO_RETRIES;
use urcan::bridge::master::{
    Command, ConfigFailure, Event, EventKind, Fault, Master, Phase, SdoFailure, SdoFailureKind,
};
use urcan::bridge::motion::Motion;
use urcan::canopen::Monotonic;
use urcan::canopen::{CanFrame, CobKind};
use urcan::config::Config;
use urcan::control::trajectory::COMFORTABLE_POSE;
use urcan::control::{ControllerKind, Program};
use urcan::emulator::{Emulator, EmulatorOptions};
use urcan::harness::lockstep::{Lockstep, Peer};

/// What the man in the middle does with a frame on its way to the drives.
enum Verdict {
    Pass,
    Drop,
    /// Answer in the drive's place instead.
    Answer(Vec<CanFrame>),
}

/// The emulated drives behind a filter of the frames they receive.
struct Filtered<F: FnMut(&CanFrame) -> Verdict> {
    emu: Emulator,
    filter: F,
    dropped: usize,
    /// Frames the drives send that are lost on their way to the master (true = lost).
    lost: Option<LossFilter>,
}

/// Picks the drives' frames that are lost on their way to the master.
type LossFilter = Box<dyn FnMut(&CanFrame) -> bool>;

impl<F: FnMut(&CanFrame) -> Verdict> Filtered<F> {
    /// Removes the frames `lost` picks from those appended to `out` since `from`.
    fn lose(&mut self, out: &mut Vec<CanFrame>, from: usize) {
        if let Some(lost) = self.lost.as_mut() {
            let mut i = from;
            while i < out.len() {
                if lost(&out[i]) {
                    out.remove(i);
                } else {
                    i += 1;
                }
            }
        }
    }
}

impl<F: FnMut(&CanFrame) -> Verdict> Peer for Filtered<F> {
    fn handle_into(&mut self, frame: &CanFrame, now: Monotonic, out: &mut Vec<CanFrame>) {
        match (self.filter)(frame) {
            Verdict::Pass => {
                let from = out.len();
                self.emu.handle_into(frame, now, out);
                self.lose(out, from);
            }
            Verdict::Drop => self.dropped += 1,
            Verdict::Answer(f) => out.extend(f),
        }
    }
    fn deferred_into(&mut self, out: &mut Vec<CanFrame>) {
        let from = out.len();
        self.emu.run_pending_into(out);
        self.lose(out, from);
    }
    fn poll_into(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        let from = out.len();
        self.emu.poll_into(now, out);
        self.lose(out, from);
    }
    fn next_deadline(&self) -> Option<Monotonic> {
        self.emu.next_deadline()
    }
}

fn cfg() -> Config {
    Config::preset("ur5").unwrap()
}

fn emulator(cfg: &Config, nodes: Option<Vec<u8>>) -> Emulator {
    Emulator::new(
        cfg,
        EmulatorOptions {
            nodes,
            start_pose: Some(COMFORTABLE_POSE),
            ..EmulatorOptions::default()
        },
    )
}

fn master(cfg: &Config) -> Master {
    Master::new(
        cfg,
        Box::new(Motion::new(cfg, ControllerKind::Pd, Program::Hold)),
    )
}

/// Boots `master` against `drives` and runs until `done` holds or `limit_us` of bus time has
/// passed; returns every event the master logged.
fn run<F: FnMut(&CanFrame) -> Verdict>(
    master: &mut Master,
    drives: &mut Filtered<F>,
    limit_us: Monotonic,
    mut done: impl FnMut(&Master) -> bool,
) -> Vec<Event> {
    let mut ls = Lockstep::new(2, false);
    let boot = drives.emu.power_on(Monotonic::from_micros(0));
    ls.inject(1, &boot);
    let start = master.start(Monotonic::from_micros(1000));
    ls.inject(0, &start);
    let mut events = Vec::new();
    loop {
        events.extend(master.drain_events());
        if done(master) || ls.now() >= limit_us {
            return events;
        }
        let mut peers: [&mut dyn Peer; 2] = [&mut *master, &mut *drives];
        if !ls.step(&mut peers, limit_us) {
            events.extend(master.drain_events());
            return events;
        }
    }
}

fn faulted(m: &Master) -> bool {
    m.fault().is_some()
}

/// An SDO request from the master (`0x600 + node`) for `index:sub`, with its command byte.
fn sdo_request(f: &CanFrame, node: u8, index: u16, sub: u8) -> Option<u8> {
    let d = f.data();
    (f.id() == 0x600 + u16::from(node)
        && d.len() == 8
        && u16::from_le_bytes([d[1], d[2]]) == index
        && d[3] == sub)
        .then_some(d[0])
}

#[test]
fn an_sdo_write_aborted_during_configuration_names_node_object_and_abort() {
    let cfg = cfg();
    let mut m = master(&cfg);
    // Node 3 refuses the write of its producer heartbeat time (0x1017:00) with
    // 0x06010002, "attempt to write a read only object".
    let mut drives = Filtered {
        emu: emulator(&cfg, None),
        filter: |f: &CanFrame| match sdo_request(f, 3, 0x1017, 0) {
            Some(cs) if cs & 0xE0 == 0x20 => Verdict::Answer(vec![CanFrame::new(
                0x583,
                &[0x80, 0x17, 0x10, 0x00, 0x02, 0x00, 0x01, 0x06],
            )
            .unwrap()]),
            _ => Verdict::Pass,
        },
        dropped: 0,
        lost: None,
    };
    let events = run(
        &mut m,
        &mut drives,
        Monotonic::from_micros(5_000_000),
        faulted,
    );
    match m.fault() {
        Some(Fault::Configuration {
            node: 3,
            failure:
                ConfigFailure::Sdo {
                    failure:
                        SdoFailure {
                            node: 3,
                            index: 0x1017,
                            sub: 0,
                            kind: SdoFailureKind::Aborted { code, text },
                        },
                },
        }) => {
            assert_eq!(*code, 0x0601_0002);
            assert!(!text.is_empty());
            let shown = m.fault().unwrap().to_string();
            assert!(
                shown.contains("0x1017") && shown.contains("06010002")
                    || shown.contains("0x06010002"),
                "{shown}"
            );
        }
        other => panic!("expected a configuration failure of node 3 at 0x1017:00, got {other:?}"),
    }
    // A refusal is final: never retried.
    let retried: Vec<String> = events
        .iter()
        .filter(|e| matches!(e.kind, EventKind::SdoRetry { .. }))
        .map(|e| e.to_string())
        .collect();
    assert!(retried.is_empty(), "retried: {retried:?}");
    assert_ne!(m.phase(), Phase::Running);
}

#[test]
fn an_sdo_never_answered_is_retried_then_fails_with_a_timeout() {
    let cfg = cfg();
    let mut m = master(&cfg);
    // Node 2 never answers an SDO request for 0x1000:00 (its first check).
    let requests = std::cell::Cell::new(0u32);
    let mut drives = Filtered {
        emu: emulator(&cfg, None),
        filter: |f: &CanFrame| match sdo_request(f, 2, 0x1000, 0) {
            Some(cs) => {
                if cs == 0x40 {
                    requests.set(requests.get() + 1);
                }
                Verdict::Drop
            }
            None => Verdict::Pass,
        },
        dropped: 0,
        lost: None,
    };
    let events = run(
        &mut m,
        &mut drives,
        Monotonic::from_micros(10_000_000),
        faulted,
    );
    let retries: Vec<u32> = events
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::SdoRetry { attempt, of, .. } if e.node == Some(2) => {
                assert_eq!(*of, SDO_RETRIES);
                Some(*attempt)
            }
            _ => None,
        })
        .collect();
    assert_eq!(retries, (1..=SDO_RETRIES).collect::<Vec<_>>());
    // The first attempt, its retries — and one more before them: the drives boot twice (at
    // power-on and after the master's NMT reset), and the plan restarts on the second boot-up.
    assert_eq!(requests.get(), 1 + 1 + SDO_RETRIES, "upload requests sent");
    match m.fault() {
        Some(Fault::Configuration {
            node: 2,
            failure:
                ConfigFailure::Sdo {
                    failure:
                        SdoFailure {
                            index: 0x1000,
                            sub: 0,
                            kind: SdoFailureKind::Timeout,
                            ..
                        },
                },
        }) => {}
        other => panic!("expected an SDO timeout of node 2 at 0x1000:00, got {other:?}"),
    }
}

#[test]
fn a_node_that_never_boots_is_named_in_the_boot_timeout() {
    let cfg = cfg();
    let mut m = master(&cfg);
    let mut drives = Filtered {
        emu: emulator(&cfg, Some(vec![1, 2, 3, 4, 6])),
        filter: |_: &CanFrame| Verdict::Pass,
        dropped: 0,
        lost: None,
    };
    let limit = Monotonic::from_micros((u64::from(cfg.bus.boot_timeout_ms) + 2000) * 1000);
    run(&mut m, &mut drives, limit, faulted);
    match m.fault() {
        Some(Fault::BootTimeout {
            missing,
            timeout_ms,
        }) => {
            assert_eq!(missing, &vec![5]);
            assert_eq!(*timeout_ms, cfg.bus.boot_timeout_ms);
        }
        other => panic!("expected a boot timeout naming node 5, got {other:?}"),
    }
}

#[test]
fn a_drive_that_never_reaches_operation_enabled_is_named_with_its_statusword() {
    let cfg = cfg();
    let mut m = master(&cfg);
    // Node 4 never gets a controlword: the cyclic RPDOs to it are lost.
    let mut drives = Filtered {
        emu: emulator(&cfg, None),
        filter: |f: &CanFrame| match CobKind::classify(f.id()) {
            CobKind::Rpdo(_, n) if n.get() == 4 => Verdict::Drop,
            _ => Verdict::Pass,
        },
        dropped: 0,
        lost: None,
    };
    let limit = Monotonic::ZERO + m.options().enable_timeout_us + 10_000_000;
    run(&mut m, &mut drives, limit, faulted);
    match m.fault() {
        Some(Fault::EnableTimeout { nodes, .. }) => {
            assert_eq!(nodes.len(), 1, "{nodes:?}");
            let (node, sw) = nodes[0];
            assert_eq!(node, 4);
            // It reported, and it is not Operation enabled.
            let sw = sw.expect("node 4 reported a statusword");
            assert_ne!(sw & 0x6F, 0x27, "0x{sw:04X}");
        }
        other => panic!("expected an enable timeout naming node 4, got {other:?}"),
    }
    assert!(drives.dropped > 0);
}

#[test]
fn a_release_that_times_out_is_reported_and_the_stop_completes() {
    let cfg = cfg();
    let mut m = master(&cfg);
    let stopping = std::cell::Cell::new(false);
    // Once the stop begins, node 6 answers no SDO: its heartbeat-consumer release (0x1016)
    // never completes.
    let mut drives = Filtered {
        emu: emulator(&cfg, None),
        filter: |f: &CanFrame| {
            if stopping.get() && f.id() == 0x606 {
                Verdict::Drop
            } else {
                Verdict::Pass
            }
        },
        dropped: 0,
        lost: None,
    };
    let mut ls = Lockstep::new(2, false);
    let boot = drives.emu.power_on(Monotonic::from_micros(0));
    ls.inject(1, &boot);
    let start = m.start(Monotonic::from_micros(1000));
    ls.inject(0, &start);
    let mut events = Vec::new();
    let step = |m: &mut Master, drives: &mut Filtered<_>, ls: &mut Lockstep, until| {
        let mut peers: [&mut dyn Peer; 2] = [m, drives];
        while ls.step(&mut peers, until) {}
    };
    let mut t = Monotonic::ZERO;
    while m.phase() != Phase::Running {
        t += 100_000;
        assert!(
            t < Monotonic::from_micros(10_000_000),
            "never running: {:?}",
            m.fault()
        );
        step(&mut m, &mut drives, &mut ls, t);
    }
    events.extend(m.drain_events());
    stopping.set(true);
    let f = m.command(Command::Stop, ls.now()).unwrap();
    ls.inject(0, &f);
    let end = ls.now() + 10_000_000;
    while m.phase() != Phase::Stopped && ls.now() < end {
        let until = ls.now() + 100_000;
        step(&mut m, &mut drives, &mut ls, until);
    }
    events.extend(m.drain_events());
    assert_eq!(m.phase(), Phase::Stopped, "{:?}", m.fault());
    assert!(m.fault().is_none(), "{:?}", m.fault());
    let timed_out: Vec<&Vec<u8>> = events
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::ReleaseTimeout { nodes } => Some(nodes),
            _ => None,
        })
        .collect();
    assert_eq!(timed_out, vec![&vec![6u8]], "release timeout events");
    assert!(
        drives.dropped > 0,
        "the release request to node 6 was never sent"
    );
}

/// A drive's statusword TPDO2 is sent on change, so the one that says "Operation enabled" can be
/// the last for a long time. When it is lost (1 % frame loss on vcan did it), the event timer
/// (0x1801:05, `bus.tpdo2_event_timer_ms`, written by the boot plan) sends it again and the
/// master reaches Running; without the timer the same loss ends in an enable timeout naming
/// the node.
#[test]
fn a_lost_operation_enabled_statusword_is_repaired_by_the_tpdo2_event_timer() {
    let outcome = |event_timer_ms: u16| {
        let mut cfg = cfg();
        cfg.bus.tpdo2_event_timer_ms = event_timer_ms;
        let mut m = master(&cfg);
        let lost = std::rc::Rc::new(std::cell::Cell::new(0u32));
        let counter = lost.clone();
        let mut drives = Filtered {
            emu: emulator(&cfg, None),
            filter: |_: &CanFrame| Verdict::Pass,
            dropped: 0,
            // Node 5's first TPDO2 reporting Operation enabled never arrives.
            lost: Some(Box::new(move |f: &CanFrame| {
                let d = f.data();
                let oe = f.id() == 0x285
                    && d.len() >= 2
                    && u16::from_le_bytes([d[0], d[1]]) & 0x6F == 0x27;
                if oe && counter.get() == 0 {
                    counter.set(1);
                    return true;
                }
                false
            })),
        };
        let limit = Monotonic::ZERO + m.options().enable_timeout_us + 3_000_000;
        run(&mut m, &mut drives, limit, |m| {
            faulted(m) || m.phase() == Phase::Running
        });
        assert_eq!(lost.get(), 1, "the statusword was never dropped");
        (m.phase(), m.fault().cloned())
    };
    let (phase, fault) = outcome(100);
    assert_eq!(phase, Phase::Running, "with the event timer: {fault:?}");
    match outcome(0).1 {
        Some(Fault::EnableTimeout { nodes, .. }) => {
            assert_eq!(nodes.iter().map(|n| n.0).collect::<Vec<_>>(), [5]);
        }
        other => {
            panic!("without the event timer: expected an enable timeout of node 5, got {other:?}")
        }
    }
}
