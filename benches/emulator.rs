//! Cost of the emulator per SYNC period (2 ms at 500 Hz, six joints), for each plant solver:
//! the plant alone (one period of RK4 sub-steps: 40 × 50 µs for the reference, 16 × 125 µs for
//! the multirate `fast` solver) and the full SYNC handling (sampling, TPDOs, RPDO latch, drive
//! ticks at 4 kHz, plant). `cargo bench --bench emulator`. Real-time factor = 2 ms / median.
//!
//! On Linux each plant figure is also measured in the thread's CPU time (`…_cpu`,
//! `CLOCK_THREAD_CPUTIME_ID`): on a machine shared with other work the wall-clock median counts
//! the time the bench waits for a core; the CPU time does not (cache and core sharing still
//! show in it). Both are reported; the goal (≤ 100 µs per SYNC) is about the wall clock on a
//! machine with a core to spare.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use urcan::canopen::CanFrame;
use urcan::canopen::Monotonic;
use urcan::config::Config;
use urcan::emulator::plant::ArmPlant;
use urcan::emulator::{Emulator, EmulatorOptions, Solver};

/// This thread's CPU time.
#[cfg(target_os = "linux")]
fn thread_cpu() -> std::time::Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid clock id and a pointer to a timespec we own.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID)");
    std::time::Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

fn bench(c: &mut Criterion) {
    let cfg = Config::preset("ur5").unwrap();
    for (name, solver) in [("reference", Solver::Reference), ("fast", Solver::FAST)] {
        let mut plant = ArmPlant::new(&cfg);
        plant.set_solver(solver);
        plant.settle_at(&[0.3, -1.0, 1.2, -0.5, 0.7, 0.1]);
        for i in 0..6 {
            plant.set_brake(i, false);
        }
        let h = solver.substep_us();
        c.bench_function(&format!("plant_sync_period_2ms_6_joints_{name}"), |b| {
            b.iter(|| {
                for _ in 0..2000 / h {
                    plant.step(black_box(h as f64 * 1e-6));
                }
            })
        });

        #[cfg(target_os = "linux")]
        c.bench_function(&format!("plant_sync_period_2ms_6_joints_{name}_cpu"), |b| {
            b.iter_custom(|iters| {
                let t0 = thread_cpu();
                for _ in 0..iters {
                    for _ in 0..2000 / h {
                        plant.step(black_box(h as f64 * 1e-6));
                    }
                }
                thread_cpu() - t0
            })
        });

        let mut e = Emulator::new(
            &cfg,
            EmulatorOptions {
                solver,
                ..EmulatorOptions::default()
            },
        );
        e.power_on(Monotonic::from_micros(0));
        let mut t = Monotonic::ZERO;
        let fr = |id: u16, d: &[u8]| CanFrame::new(id, d).unwrap();
        e.handle(&fr(0, &[1, 0]), t);
        for cw in [6u8, 7, 15] {
            for n in 1..=6u16 {
                e.handle(&fr(0x200 + n, &[cw, 0, 0, 0]), t);
            }
            e.handle(&fr(0x80, &[]), t);
            t += 2000;
        }
        let sync = fr(0x80, &[]);
        let rpdos: Vec<CanFrame> = (1..=6u16).map(|n| fr(0x200 + n, &[15, 0, 20, 0])).collect();
        // One cycle through the caller-owned-buffer API (allocation-free: tests/alloc_free.rs).
        let mut out = Vec::with_capacity(64);
        let cycle = |e: &mut Emulator, t: &mut Monotonic, out: &mut Vec<CanFrame>| {
            out.clear();
            for f in &rpdos {
                e.handle_into(f, *t, out);
            }
            e.handle_into(black_box(&sync), *t, out);
            e.run_pending_into(out);
            *t += 2000;
            black_box(out.len())
        };
        c.bench_function(&format!("emulator_full_sync_2ms_6_drives_{name}"), |b| {
            b.iter(|| cycle(&mut e, &mut t, &mut out))
        });
        #[cfg(target_os = "linux")]
        c.bench_function(
            &format!("emulator_full_sync_2ms_6_drives_{name}_cpu"),
            |b| {
                b.iter_custom(|iters| {
                    let t0 = thread_cpu();
                    for _ in 0..iters {
                        cycle(&mut e, &mut t, &mut out);
                    }
                    thread_cpu() - t0
                })
            },
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
