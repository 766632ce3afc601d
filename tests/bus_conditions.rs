//! The master's policy for conditions the bus reports, on the virtual
//! clock against the emulated drives: bus-off is a fault whose quick stop reaches the drives
//! once the bus returns (and the drives, cut off from the master, fault on its heartbeat:
//! EMCY 0x8130); warnings and overflows are events and counters, rate-limited; a full
//! transmit queue is counted. The decoding of the kernel's CAN_ERR_* frames into these kinds
//! is unit-tested in `bus::event` (vcan cannot produce real error frames).

use std::cell::Cell;
use urcan::bridge::master::{BusCondition, EventKind, Fault, Master, Phase};
use urcan::bridge::motion::Motion;
use urcan::bus::{BusErrorKind, ControllerStatus};
use urcan::canopen::Monotonic;
use urcan::canopen::{CanFrame, Micros};
use urcan::config::Config;
use urcan::control::trajectory::COMFORTABLE_POSE;
use urcan::control::{ControllerKind, Program};
use urcan::emulator::{Emulator, EmulatorOptions};
use urcan::harness::lockstep::{Lockstep, Peer};

/// The emulated drives behind a switch: while `off`, nothing passes in either direction (a
/// master whose controller is bus-off).
struct Cut<'a> {
    emu: Emulator,
    off: &'a Cell<bool>,
    /// Frames the drives sent while the bus was off (they never reached the master).
    sent_while_off: Vec<CanFrame>,
}

impl Cut<'_> {
    /// While cut off, what was appended to `out` since `from` is kept aside instead of sent.
    fn gate(&mut self, out: &mut Vec<CanFrame>, from: usize) {
        if self.off.get() {
            self.sent_while_off.extend(out.drain(from..));
        }
    }
}

impl Peer for Cut<'_> {
    fn handle_into(&mut self, frame: &CanFrame, now: Monotonic, out: &mut Vec<CanFrame>) {
        if self.off.get() {
            return;
        }
        self.emu.handle_into(frame, now, out)
    }
    fn deferred_into(&mut self, out: &mut Vec<CanFrame>) {
        let from = out.len();
        self.emu.run_pending_into(out);
        self.gate(out, from)
    }
    fn poll_into(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        let from = out.len();
        self.emu.poll_into(now, out);
        self.gate(out, from)
    }
    fn next_deadline(&self) -> Option<Monotonic> {
        self.emu.next_deadline()
    }
}

fn cfg() -> Config {
    Config::preset("ur5").unwrap()
}

fn master(cfg: &Config) -> Master {
    let mut m = Master::new(
        cfg,
        Box::new(Motion::new(cfg, ControllerKind::Pd, Program::Hold)),
    );
    m.set_unattended(true);
    m
}

fn drives<'a>(cfg: &Config, off: &'a Cell<bool>) -> Cut<'a> {
    Cut {
        emu: Emulator::new(
            cfg,
            EmulatorOptions {
                start_pose: Some(COMFORTABLE_POSE),
                ..EmulatorOptions::default()
            },
        ),
        off,
        sent_while_off: Vec::new(),
    }
}

/// Steps the loop until `done` or `until` µs of bus time.
fn step_until(
    ls: &mut Lockstep,
    m: &mut Master,
    d: &mut Cut<'_>,
    until: Monotonic,
    mut done: impl FnMut(&Master) -> bool,
) {
    while !done(m) && ls.now() < until {
        let mut peers: [&mut dyn Peer; 2] = [&mut *m, &mut *d];
        if !ls.step(&mut peers, until) {
            break;
        }
    }
}

fn boot(ls: &mut Lockstep, m: &mut Master, d: &mut Cut<'_>) {
    let f = d.emu.power_on(Monotonic::from_micros(0));
    ls.inject(1, &f);
    let f = m.start(Monotonic::from_micros(1000));
    ls.inject(0, &f);
    step_until(ls, m, d, Monotonic::from_micros(10_000_000), |m| {
        m.phase() == Phase::Running
    });
    assert_eq!(m.phase(), Phase::Running, "{:?}", m.fault());
}

#[test]
fn bus_off_faults_and_the_quick_stop_waits_for_the_bus_to_return() {
    let cfg = cfg();
    let off = Cell::new(false);
    let mut m = master(&cfg);
    let mut d = drives(&cfg, &off);
    let mut ls = Lockstep::new(2, false);
    boot(&mut ls, &mut m, &mut d);
    // A second of running: the drives' consumers of the master's heartbeat are armed (a
    // consumer starts with the first heartbeat it receives).
    let t = ls.now();
    step_until(&mut ls, &mut m, &mut d, t + 1_000_000, |_| false);
    assert_eq!(m.phase(), Phase::Running, "{:?}", m.fault());
    m.drain_events();

    // The controller goes bus-off: the fault is latched at once.
    let t_off = ls.now();
    off.set(true);
    m.bus_condition(&BusErrorKind::BusOff, t_off);
    assert_eq!(m.fault(), Some(&Fault::BusOff));
    assert!(m.is_bus_off());
    assert_eq!(m.stats().bus_off, 1);

    // One second without a bus: far longer than fault_quick_stop_ms, but an unattended
    // master does not finish a stop the drives cannot have seen.
    step_until(&mut ls, &mut m, &mut d, t_off + 1_000_000, |_| false);
    assert_eq!(m.phase(), Phase::Fault);
    // Meanwhile the drives lost the master's heartbeat: EMCY 0x8130 from every one.
    for node in 1..=6u16 {
        assert!(
            d.sent_while_off
                .iter()
                .any(|f| f.id() == 0x80 + node && f.data()[..2] == [0x30, 0x81]),
            "EMCY 0x8130 from node {node}"
        );
    }

    // The bus returns: the fault's quick stop reaches the drives, then the unattended stop.
    let t_on = ls.now();
    off.set(false);
    m.bus_condition(&BusErrorKind::Restarted, t_on);
    assert!(!m.is_bus_off());
    let quick_stop_us = Micros::from(cfg.bus.fault_quick_stop_ms) * 1000;
    step_until(&mut ls, &mut m, &mut d, t_on + quick_stop_us / 2, |_| false);
    assert_eq!(
        m.phase(),
        Phase::Fault,
        "stop finished before the quick-stop time"
    );
    step_until(&mut ls, &mut m, &mut d, t_on + 5_000_000, |m| {
        m.phase() == Phase::Stopped
    });
    assert_eq!(m.phase(), Phase::Stopped);
    assert_eq!(m.fault(), Some(&Fault::BusOff), "the fault is kept");
    let ev = m.drain_events();
    assert!(
        ev.iter().any(|e| matches!(
            e.kind,
            EventKind::Bus {
                condition: BusCondition::Restarted,
                ..
            }
        )),
        "{ev:#?}"
    );
}

#[test]
fn warnings_and_overflows_are_counted_events_at_most_one_per_second() {
    let cfg = cfg();
    let off = Cell::new(false);
    let mut m = master(&cfg);
    let mut d = drives(&cfg, &off);
    let mut ls = Lockstep::new(2, false);
    boot(&mut ls, &mut m, &mut d);
    m.drain_events();
    let t = ls.now();
    let warning = BusErrorKind::Controller(ControllerStatus(ControllerStatus::TX_WARNING));
    for i in 0..10 {
        m.bus_condition(&warning, t + i * 1000);
    }
    m.bus_condition(&BusErrorKind::RxOverflow { dropped: 7 }, t);
    m.bus_condition(&BusErrorKind::NoAck, t);
    m.bus_condition(&BusErrorKind::LostArbitration { bit: Some(3) }, t);
    // A second later the warning is reported again, with the nine not reported in between.
    m.bus_condition(&warning, t + 1_000_000);
    let st = m.stats().clone();
    assert_eq!(st.bus_conditions, 14);
    assert_eq!(st.rx_lost, 7);
    assert_eq!(st.bus_off, 0);
    let bus: Vec<(BusCondition, u64)> = m
        .drain_events()
        .into_iter()
        .filter_map(|e| match e.kind {
            EventKind::Bus {
                condition, repeats, ..
            } => Some((condition, repeats)),
            _ => None,
        })
        .collect();
    assert_eq!(
        bus,
        vec![
            (BusCondition::ErrorWarning, 0),
            (BusCondition::RxOverflow, 0),
            (BusCondition::NoAck, 0),
            (BusCondition::LostArbitration, 0),
            (BusCondition::ErrorWarning, 9),
        ]
    );
    // None of them stops the arm.
    assert!(m.fault().is_none());
    step_until(&mut ls, &mut m, &mut d, t + 1_200_000, |_| false);
    assert_eq!(m.phase(), Phase::Running, "{:?}", m.fault());
}

/// A flood of frames of no service the master uses (id 0x001, as `cangen -I 001` sends them in
/// the vcan test): each one a foreign frame, counted; the event at most once a second with the
/// count of the rest, never one per frame; the arm keeps running.
#[test]
fn a_foreign_flood_is_counted_and_logged_at_most_once_a_second() {
    let cfg = cfg();
    let off = Cell::new(false);
    let mut m = master(&cfg);
    let mut d = drives(&cfg, &off);
    let mut ls = Lockstep::new(2, false);
    boot(&mut ls, &mut m, &mut d);
    assert_eq!(m.phase(), Phase::Running);
    m.drain_events();
    let t = ls.now();
    let before = m.stats().bus_conditions;
    let mut out = Vec::new();
    // 3000 frames over 1.5 s.
    for i in 0..3000u64 {
        let f = CanFrame::new(0x001, &i.to_le_bytes()).unwrap();
        m.handle_into(&f, t + i * 500, &mut out);
    }
    assert!(
        out.is_empty(),
        "the master answered a foreign frame: {out:?}"
    );
    assert_eq!(m.stats().bus_conditions - before, 3000);
    let foreign: Vec<(u64, String)> = m
        .drain_events()
        .into_iter()
        .filter_map(|e| match &e.kind {
            EventKind::Bus {
                condition: BusCondition::ForeignFrame,
                repeats,
                ..
            } => Some((*repeats, e.to_string())),
            _ => None,
        })
        .collect();
    assert_eq!(foreign.len(), 2, "{foreign:#?}");
    assert_eq!(foreign[0].0, 0);
    assert_eq!(foreign[1].0, 1999, "{foreign:#?}");
    assert!(
        foreign[0].1.contains("foreign frame 001#"),
        "{}",
        foreign[0].1
    );
    assert!(m.fault().is_none());
    assert_eq!(m.phase(), Phase::Running);
}

#[test]
fn a_frame_the_transmit_queue_refused_is_counted_and_reported() {
    let cfg = cfg();
    let mut m = master(&cfg);
    let sync = CanFrame::new(0x080, &[]).unwrap();
    m.send_failed(&sync, Monotonic::from_micros(10));
    m.send_failed(&sync, Monotonic::from_micros(20));
    assert_eq!(m.stats().tx_dropped, 2);
    let ev = m.drain_events();
    let shown: Vec<String> = ev.iter().map(|e| e.to_string()).collect();
    assert_eq!(
        shown,
        vec!["bus: transmit queue full: 080# not sent"],
        "{ev:#?}"
    );
    assert!(ev[0].is_error());
}

#[test]
fn every_kernel_error_class_maps_to_a_condition() {
    use urcan::bus::{decode_error_frame, err_class};
    // One kernel error frame (`linux/can/error.h`) of each everyday kind: the controller's error
    // levels, bus-off and its restart, both overflows, lost arbitration and a missing ACK.
    let cases: [(u32, [u8; 8], &[BusCondition]); 8] = [
        (
            err_class::CRTL,
            [0, ControllerStatus::RX_WARNING, 0, 0, 0, 0, 0, 0],
            &[BusCondition::ErrorWarning],
        ),
        (
            err_class::CRTL,
            [0, ControllerStatus::TX_PASSIVE, 0, 0, 0, 0, 0, 0],
            &[BusCondition::ErrorPassive],
        ),
        (err_class::BUSOFF, [0; 8], &[BusCondition::BusOff]),
        (err_class::RESTARTED, [0; 8], &[BusCondition::Restarted]),
        (
            err_class::CRTL,
            [0, ControllerStatus::RX_OVERFLOW, 0, 0, 0, 0, 0, 0],
            &[BusCondition::RxOverflow],
        ),
        (
            err_class::CRTL,
            [0, ControllerStatus::TX_OVERFLOW, 0, 0, 0, 0, 0, 0],
            &[BusCondition::TxOverflow],
        ),
        (
            err_class::LOSTARB,
            [5, 0, 0, 0, 0, 0, 0, 0],
            &[BusCondition::LostArbitration],
        ),
        (err_class::ACK, [0; 8], &[BusCondition::NoAck]),
    ];
    for (class, data, want) in cases {
        let kinds = decode_error_frame(err_class::CAN_ERR_FLAG | class, &data);
        let got: Vec<BusCondition> = kinds.iter().flat_map(BusCondition::of).collect();
        assert_eq!(got, want, "class 0x{class:X} {data:?} -> {kinds:?}");
    }
}
