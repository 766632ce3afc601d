//! Heap allocations of the steady state, counted by a global allocator of this test binary,
//! after a warm-up, through the caller-owned-buffer APIs (`handle_into`, `poll_into`,
//! `run_pending_into`).
//!
//! - The emulator: six drives in Operation enabled (CST), each cycle six RPDO1s and a SYNC
//!   (sampling, TPDO packing and scheduling, RPDO unpacking, drive loops, the period's
//!   physics): zero allocations per cycle.
//! - The master, for every controller: the closed loop with the emulator on a virtual clock,
//!   the circle path playing; only the master's calls are counted (SYNC out, six TPDO1 in:
//!   codec, estimator, reference, controller, RPDOs, telemetry published to its slot): zero
//!   allocations per cycle. The same with the jog engine as the reference (the jog commands
//!   that renew the deadman are not counted: they are requests, not the cycle).
//!
//! Counts are exact and deterministic (virtual clock, no threads allocate while counting): no
//! timing is asserted.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::hint::black_box;
use std::sync::atomic::{AtomicU64, Ordering};
use urcan::canopen::Monotonic;

use urcan::bridge::master::{Command, Master, Phase};
use urcan::bridge::motion::Motion;
use urcan::canopen::CanFrame;
use urcan::config::Config;
use urcan::control::jog::{JogFrame, JogInput};
use urcan::control::{ControllerKind, MotionCommand, Program};
use urcan::emulator::{Emulator, EmulatorOptions};
use urcan::harness::sim::{build_path, PathKind};

struct Counting;

static COUNT: AtomicU64 = AtomicU64::new(0);

thread_local! {
    /// Counting is on for this thread only: the tests run in parallel threads of one binary.
    /// (A const-initialised `Cell` needs no allocation to reach.)
    static ON: Cell<bool> = const { Cell::new(false) };
}

fn counting(on: bool) {
    ON.with(|c| c.set(on));
}

fn count_this(on: bool) {
    if on {
        COUNT.fetch_add(1, Ordering::Relaxed);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count_this(ON.with(Cell::get));
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count_this(ON.with(Cell::get));
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn fr(id: u16, d: &[u8]) -> CanFrame {
    CanFrame::new(id, d).unwrap()
}

/// Six drives enabled in CST, then `warm` cycles; returns the allocations counted over the
/// next `n` cycles, split into (SYNC handling incl. the period's physics, RPDO reception).
fn count(warm: usize, n: usize) -> (u64, u64) {
    let cfg = Config::preset("ur5").unwrap();
    let mut e = Emulator::new(&cfg, EmulatorOptions::default());
    e.power_on(Monotonic::from_micros(0));
    let mut t = Monotonic::ZERO;
    e.handle(&fr(0, &[1, 0]), t);
    for cw in [6u8, 7, 15] {
        for node in 1..=6u16 {
            e.handle(&fr(0x200 + node, &[cw, 0, 0, 0]), t);
        }
        e.handle(&fr(0x80, &[]), t);
        t += 2000;
    }
    let sync = fr(0x80, &[]);
    let rpdos: Vec<CanFrame> = (1..=6u16)
        .map(|node| fr(0x200 + node, &[15, 0, 20, 0]))
        .collect();
    let mut out = Vec::with_capacity(64);
    let (mut at_sync, mut at_rpdo) = (0, 0);
    for k in 0..warm + n {
        let measure = k >= warm;
        out.clear();
        counting(measure);
        let c0 = COUNT.load(Ordering::Relaxed);
        for f in &rpdos {
            e.handle_into(f, t + 500, &mut out);
        }
        let c1 = COUNT.load(Ordering::Relaxed);
        e.handle_into(&sync, t, &mut out);
        e.run_pending_into(&mut out);
        let c2 = COUNT.load(Ordering::Relaxed);
        counting(false);
        if measure {
            at_rpdo += c1 - c0;
            at_sync += c2 - c1;
        }
        t += 2000;
    }
    assert!(
        out.iter()
            .filter(|f| (0x181..=0x1FF).contains(&f.id()))
            .count()
            >= 6,
        "the drives must answer every SYNC with their TPDO1s: {out:?}"
    );
    (at_sync, at_rpdo)
}

#[test]
fn the_allocator_counts_this_thread() {
    counting(true);
    let c0 = COUNT.load(Ordering::Relaxed);
    let v: Vec<u8> = Vec::with_capacity(black_box(16));
    let c1 = COUNT.load(Ordering::Relaxed);
    counting(false);
    drop(black_box(v));
    assert!(c1 > c0, "an allocation while counting was not counted");
}

#[test]
fn zero_allocations_per_sync() {
    let (s, r) = count(200, 100);
    assert_eq!(
        (s, r),
        (0, 0),
        "allocations in 100 cycles: SYNC {s}, RPDOs {r}"
    );
}

/// The master and the emulated drives on a virtual clock, wired by hand (no bus in between,
/// so nothing but the two peers runs), the master's calls counted.
struct Loop {
    master: Master,
    emu: Emulator,
    now: Monotonic,
    to_emu: Vec<CanFrame>,
    to_master: Vec<CanFrame>,
    next: Vec<CanFrame>,
    /// Allocations counted in the master's calls while `counting`.
    counted: u64,
    counting: bool,
}

impl Loop {
    fn new(cfg: &Config, kind: ControllerKind) -> Self {
        let path = build_path(cfg, PathKind::Circle).unwrap();
        let start = path.sample(0.0).q;
        let motion = Motion::new(
            cfg,
            kind,
            Program::Path {
                path,
                settle_s: 0.1,
            },
        );
        let master = Master::new(cfg, Box::new(motion));
        let emu = Emulator::new(
            cfg,
            EmulatorOptions {
                start_pose: Some(start),
                ..EmulatorOptions::default()
            },
        );
        let mut l = Self {
            master,
            emu,
            now: Monotonic::from_micros(0),
            to_emu: Vec::new(),
            to_master: Vec::new(),
            next: Vec::new(),
            counted: 0,
            counting: false,
        };
        // The drives power on before the master is on the bus; its NMT reset reboots them.
        l.emu.power_on(Monotonic::from_micros(0));
        l.to_emu = l.master.start(Monotonic::from_micros(0));
        l.settle();
        l
    }

    /// Runs `f` on the master, counting its allocations if `counting`.
    fn on_master<R>(&mut self, f: impl FnOnce(&mut Master, &mut Vec<CanFrame>) -> R) -> R {
        let mut out = std::mem::take(&mut self.to_emu);
        counting(self.counting);
        let c0 = COUNT.load(Ordering::Relaxed);
        let r = f(&mut self.master, &mut out);
        self.counted += COUNT.load(Ordering::Relaxed) - c0;
        counting(false);
        self.to_emu = out;
        r
    }

    /// Delivers frames both ways until neither peer has anything to say.
    fn settle(&mut self) {
        let now = self.now;
        while !self.to_emu.is_empty() || !self.to_master.is_empty() {
            let mut next = std::mem::take(&mut self.next);
            next.clear();
            for f in &self.to_emu {
                self.emu.handle_into(f, now, &mut next);
                self.emu.run_pending_into(&mut next);
            }
            self.to_emu.clear();
            let incoming = std::mem::replace(&mut self.to_master, next);
            for f in &incoming {
                self.on_master(|m, out| m.handle_into(f, now, out));
            }
            self.next = incoming;
        }
    }

    /// To the next deadline of either peer: polls the peers due, delivers.
    fn step(&mut self) {
        let next = [self.master.next_deadline(), self.emu.next_deadline()]
            .into_iter()
            .flatten()
            .min()
            .expect("a running loop has deadlines")
            .max(self.now);
        self.now = next;
        if self.master.next_deadline().is_some_and(|d| d <= next) {
            self.on_master(|m, out| m.poll_into(next, out));
        }
        if self.emu.next_deadline().is_some_and(|d| d <= next) {
            let mut out = std::mem::take(&mut self.to_master);
            self.emu.poll_into(next, &mut out);
            self.to_master = out;
        }
        self.settle();
    }

    /// Runs until `cycles` more SYNCs have been sent and their cycle computed.
    fn cycles(&mut self, cycles: u64) {
        let end = self.master.stats().cycles + cycles;
        while self.master.stats().cycles < end || self.master.tpdos_due_by().is_some() {
            self.step();
        }
    }

    fn run_until_running(&mut self) {
        while self.master.phase() != Phase::Running {
            assert!(
                self.now < Monotonic::from_micros(10_000_000),
                "not running: {:?}",
                self.master.fault()
            );
            self.step();
        }
    }
}

fn jog() -> Command {
    Command::Motion(MotionCommand::Jog(JogInput::Twist {
        linear: [0.0, 0.02, -0.01],
        angular: [0.0, 0.0, 0.05],
        frame: JogFrame::Base,
    }))
}

/// Allocations of the master per cycle for `kind`: (path, jog) over `n` cycles each after a
/// warm-up of `warm` cycles.
fn master_allocations(kind: ControllerKind, warm: u64, n: u64) -> (u64, u64) {
    let cfg = Config::preset("ur5").unwrap();
    let mut l = Loop::new(&cfg, kind);
    l.run_until_running();
    l.cycles(warm);
    l.counting = true;
    l.cycles(n);
    l.counting = false;
    let path = l.counted;
    let st = l.master.telemetry().motion.clone();
    assert_eq!(
        st.source, "path",
        "{kind:?}: the path plays while counting: {st:?}"
    );
    assert!(
        l.master.fault().is_none(),
        "{kind:?}: {:?}",
        l.master.fault()
    );
    let cycles = l.master.stats().complete_cycles;
    assert!(cycles >= warm + n, "{kind:?}: {cycles} complete cycles");

    // The jog engine as the reference, started from rest (a hold first): commands renew the
    // deadman every 50 cycles (not counted: a request is not the cycle); the warm-up lets
    // every warning it raises appear once.
    let now = l.now;
    let hold = Command::Motion(MotionCommand::Program(Program::Hold));
    l.on_master(|m, out| out.extend(m.command(hold, now).expect("hold accepted")));
    l.cycles(100);
    let jog_cycles = |l: &mut Loop, k: u64, count: bool| {
        for _ in 0..k / 50 {
            let now = l.now;
            l.on_master(|m, out| out.extend(m.command(jog(), now).expect("jog accepted")));
            l.settle();
            l.counting = count;
            l.cycles(50);
            l.counting = false;
        }
    };
    jog_cycles(&mut l, warm, false);
    l.counted = 0;
    jog_cycles(&mut l, n, true);
    let jog = l.counted;
    let st = &l.master.telemetry().motion;
    assert_eq!(st.source, "jog", "{kind:?}: jogging while counting: {st:?}");
    assert!(st.busy && st.jog.is_some(), "{kind:?}: {st:?}");
    assert!(
        l.master.fault().is_none(),
        "{kind:?}: {:?}",
        l.master.fault()
    );
    (path, jog)
}

#[test]
fn master_cycle_allocates_nothing_for_every_controller() {
    let mut counts = Vec::new();
    for kind in ControllerKind::ALL {
        let (path, jog) = master_allocations(kind, 200, 300);
        eprintln!(
            "{}: allocations per cycle after warm-up: path {}, jog {}",
            kind.name(),
            path as f64 / 300.0,
            jog as f64 / 300.0
        );
        counts.push((kind.name(), path, jog));
    }
    assert!(
        counts.iter().all(|&(_, p, j)| p == 0 && j == 0),
        "allocations in 300 cycles (controller, path, jog): {counts:?}"
    );
}
