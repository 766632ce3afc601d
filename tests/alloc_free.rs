//! Heap allocations of the emulator's steady state, counted by a global allocator of this test
//! binary: six drives in Operation enabled (CST), each cycle six RPDO1s and a SYNC through the
//! caller-owned-buffer API (`handle_into`, `run_pending_into`), after a warm-up.
//!
//! Receiving the RPDOs allocates nothing. The emulator layer's own SYNC path (frame buffers,
//! per-node scratch, fault plan, plant, drive loops, TPDO frames) allocates nothing either;
//! measured after warm-up: 30 allocations per SYNC (5 per drive), all from the shared CANopen
//! layer (src/canopen/pdo.rs, not the emulator's to change): `PdoMapping::pack` returns a Vec,
//! the TPDO scheduler keeps a copy of each sent payload (`to_vec`), `PdoMapping::unpack`
//! collects its values in a Vec, and the emulator clones an RPDO's mapping to unpack it.
//! `steady_state_allocations_are_bounded` pins that to a constant per cycle (nothing
//! accumulates); `zero_allocations_per_sync` is the goal and is ignored until those sites are
//! allocation-free.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use urcan::canopen::CanFrame;
use urcan::config::Config;
use urcan::emulator::{Emulator, EmulatorOptions};

struct Counting;

static COUNT: AtomicU64 = AtomicU64::new(0);
static ON: AtomicBool = AtomicBool::new(false);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ON.load(Ordering::Relaxed) {
            COUNT.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if ON.load(Ordering::Relaxed) {
            COUNT.fetch_add(1, Ordering::Relaxed);
        }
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
    e.power_on(0);
    let mut t = 0u64;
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
        ON.store(measure, Ordering::Relaxed);
        let c0 = COUNT.load(Ordering::Relaxed);
        for f in &rpdos {
            e.handle_into(f, t + 500, &mut out);
        }
        let c1 = COUNT.load(Ordering::Relaxed);
        e.handle_into(&sync, t, &mut out);
        e.run_pending_into(&mut out);
        let c2 = COUNT.load(Ordering::Relaxed);
        ON.store(false, Ordering::Relaxed);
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
fn steady_state_allocations_are_bounded() {
    let (s100, r100) = count(200, 100);
    let (s200, r200) = count(200, 200);
    eprintln!(
        "allocations per cycle after warm-up: SYNC {} , six RPDOs {}",
        s200 as f64 / 200.0,
        r200 as f64 / 200.0
    );
    // A constant per cycle (twice the cycles, twice the count): nothing accumulates.
    assert_eq!(2 * s100, s200);
    assert_eq!(2 * r100, r200);
    // Only the CANopen layer's sites (module docs): per drive and SYNC at most the packed
    // TPDO payloads and the scheduler's copies of them; per RPDO at most the unpack buffer.
    assert!(s200 <= 200 * 6 * 2 * 3, "{s200} allocations in 200 SYNCs");
    assert_eq!(r200, 0, "{r200} allocations for 1200 RPDOs");
}

#[test]
#[ignore = "the CANopen layer's PDO pack/unpack and TPDO scheduler still allocate (module docs)"]
fn zero_allocations_per_sync() {
    let (s, r) = count(200, 100);
    assert_eq!(
        (s, r),
        (0, 0),
        "allocations in 100 cycles: SYNC {s}, RPDOs {r}"
    );
}
