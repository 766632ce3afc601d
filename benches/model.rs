//! Criterion benchmarks of the robot math on random UR5 inputs: all-solution IK, FK, Jacobian,
//! RNEA, the mass matrix, and one cycle of the jog engine. `cargo bench --bench model`.

use criterion::{black_box, criterion_group, criterion_main, BatchSize, Criterion};
use rand::{Rng, SeedableRng};
use urcan::config::Config;
use urcan::model::{ik, Arm, Dynamics, Joints, Pose};

fn inputs(n: usize) -> Vec<(Joints, Joints, Joints)> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    (0..n)
        .map(|_| {
            (
                std::array::from_fn(|_| rng.gen_range(-3.0..3.0)),
                std::array::from_fn(|_| rng.gen_range(-2.0..2.0)),
                std::array::from_fn(|_| rng.gen_range(-5.0..5.0)),
            )
        })
        .collect()
}

fn model(c: &mut Criterion) {
    let cfg = Config::preset("ur5").unwrap();
    let arm = Arm::from_config(&cfg);
    let dynm = Dynamics::from_config(&cfg);
    let xs = inputs(1024);
    let poses: Vec<Pose> = xs.iter().map(|x| arm.fk(&x.0)).collect();
    let mut i = 0usize;
    let mut next = || {
        i = (i + 1) & 1023;
        i
    };
    c.bench_function("ik_all", |b| {
        b.iter(|| {
            let k = next();
            black_box(ik::solve_all(&arm, black_box(&poses[k]), &xs[k].1).ok())
        })
    });
    c.bench_function("fk", |b| {
        b.iter(|| black_box(arm.fk(black_box(&xs[next()].0))))
    });
    c.bench_function("jacobian", |b| {
        b.iter(|| black_box(arm.jacobian(black_box(&xs[next()].0))))
    });
    c.bench_function("rnea", |b| {
        b.iter(|| {
            let x = &xs[next()];
            black_box(dynm.rnea(black_box(&x.0), &x.1, &x.2))
        })
    });
    c.bench_function("mass_matrix", |b| {
        b.iter(|| black_box(dynm.mass_matrix(black_box(&xs[next()].0))))
    });
}

/// One `ReferenceSource::next` of a jog cruising on a Cartesian twist: each iteration starts from
/// the same cruising state (cloned outside the timing), so no limit is ever reached.
fn jog(c: &mut Criterion) {
    use urcan::control::{JointMeasurements, JointParams, Reference, ReferenceSource};
    let cfg = Config::preset("ur5").unwrap();
    let params = JointParams::from_config(&cfg);
    let (template, t) = urcan::bench::cruising_jog();
    let last = Reference::hold(template.commanded_joints());
    let meas = JointMeasurements::at_rest(&last.q, &[0.0; 6], &params);
    c.bench_function("jog_step", |b| {
        b.iter_batched_ref(
            || template.clone(),
            |e| black_box(e.next(t, 0.002, &last, black_box(&meas))),
            BatchSize::SmallInput,
        )
    });
}

criterion_group!(benches, model, jog);
criterion_main!(benches);
