//! The bridge's per-cycle cost: one `sp` controller step for six joints, and the master's whole
//! cycle (SYNC out, decode six TPDO1, estimator, controller, encode six RPDO1).
//! `cargo bench --bench bridge`. Goal: cycle compute ≤ 20 µs.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use urcan::bench::CycleRig;
use urcan::config::Config;
use urcan::control::{Controller, ControllerKind, JointMeasurements, JointParams, Reference};
use urcan::model::Dynamics;

fn bench(c: &mut Criterion) {
    let cfg = Config::preset("ur5").unwrap();
    let params = JointParams::from_config(&cfg);
    let q = urcan::control::trajectory::COMFORTABLE_POSE;
    let g = Dynamics::from_config(&cfg).gravity_torque(&q);
    let m = JointMeasurements::at_rest(&q, &g, &params);
    let r = Reference::hold(q);
    for kind in [
        ControllerKind::Pd,
        ControllerKind::Sp,
        ControllerKind::SpCentral,
        ControllerKind::PdDrive,
        ControllerKind::SpDrive,
    ] {
        let mut ctl = Controller::new(kind, &cfg.control, &params, Dynamics::from_config(&cfg));
        c.bench_function(&format!("controller_step_{}", kind.name()), |b| {
            b.iter(|| black_box(ctl.step(black_box(&m), &r, 0.002)))
        });
    }
    let mut rig = CycleRig::new(ControllerKind::Sp);
    c.bench_function("master_cycle_sp_6_drives", |b| {
        b.iter(|| black_box(rig.cycle()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
