//! Cost of the emulator per SYNC period (2 ms at 500 Hz, six joints), for each plant solver:
//! the plant alone (one period of RK4 sub-steps: 40 × 50 µs for the reference, 16 × 125 µs for
//! the multirate `fast` solver) and the full SYNC handling (sampling, TPDOs, RPDO latch, drive
//! ticks at 4 kHz, plant). `cargo bench --bench emulator`. Real-time factor = 2 ms / median.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use urcan::canopen::CanFrame;
use urcan::config::Config;
use urcan::emulator::plant::ArmPlant;
use urcan::emulator::{Emulator, EmulatorOptions, Solver};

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

        let mut e = Emulator::new(
            &cfg,
            EmulatorOptions {
                solver,
                ..EmulatorOptions::default()
            },
        );
        e.power_on(0);
        let mut t = 0u64;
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
        c.bench_function(&format!("emulator_full_sync_2ms_6_drives_{name}"), |b| {
            b.iter(|| {
                for n in 1..=6u16 {
                    e.handle(&fr(0x200 + n, &[15, 0, 20, 0]), t);
                }
                let mut out = e.handle(black_box(&sync), t);
                out.extend(e.run_pending());
                t += 2000;
                black_box(out)
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
