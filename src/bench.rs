//! `urcan bench`: the criterion measurements, run in-process on random inputs so that anyone can
//! check a target machine in seconds. Each figure is the median over batches of the mean time per
//! call within a batch, in nanoseconds.

use crate::config::Config;
use crate::model::{ik, Arm, Dynamics, Joints, Pose};
use rand::{Rng, SeedableRng};
use serde::Serialize;
use std::hint::black_box;
use std::time::Instant;

/// Median nanoseconds per call of each measured operation.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Closed-form IK returning all solutions, UR5.
    pub ik_all_ns: f64,
    /// Forward kinematics to the flange.
    pub fk_ns: f64,
    /// Geometric Jacobian.
    pub jacobian_ns: f64,
    /// Recursive Newton–Euler inverse dynamics.
    pub rnea_ns: f64,
    /// Mass matrix by composite rigid bodies.
    pub mass_matrix_ns: f64,
}

/// Times `f` over `batches` batches of `per_batch` calls and returns the median ns per call.
pub fn median_ns(batches: usize, per_batch: usize, mut f: impl FnMut(usize)) -> f64 {
    // Warm-up.
    for k in 0..per_batch {
        f(k);
    }
    let mut samples: Vec<f64> = (0..batches)
        .map(|b| {
            let t = Instant::now();
            for k in 0..per_batch {
                f(b * per_batch + k);
            }
            t.elapsed().as_nanos() as f64 / per_batch as f64
        })
        .collect();
    samples.sort_by(|a, b| a.total_cmp(b));
    samples[samples.len() / 2]
}

/// Runs the model benchmarks on the UR5 preset.
pub fn run_model() -> BenchReport {
    let cfg = Config::preset("ur5").expect("shipped preset loads");
    let arm = Arm::from_config(&cfg);
    let dynm = Dynamics::from_config(&cfg);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    const N: usize = 1024;
    let q: Vec<Joints> = (0..N)
        .map(|_| std::array::from_fn(|_| rng.gen_range(-3.0..3.0)))
        .collect();
    let qd: Vec<Joints> = (0..N)
        .map(|_| std::array::from_fn(|_| rng.gen_range(-2.0..2.0)))
        .collect();
    let poses: Vec<Pose> = q.iter().map(|x| arm.fk(x)).collect();
    let (b, n) = (31, 20_000);
    BenchReport {
        ik_all_ns: median_ns(b, n / 4, |k| {
            black_box(ik::solve_all(&arm, black_box(&poses[k % N]), &qd[k % N]).ok());
        }),
        fk_ns: median_ns(b, n, |k| {
            black_box(arm.fk(black_box(&q[k % N])));
        }),
        jacobian_ns: median_ns(b, n, |k| {
            black_box(arm.jacobian(black_box(&q[k % N])));
        }),
        rnea_ns: median_ns(b, n, |k| {
            black_box(dynm.rnea(black_box(&q[k % N]), &qd[k % N], &qd[(k + 7) % N]));
        }),
        mass_matrix_ns: median_ns(b, n, |k| {
            black_box(dynm.mass_matrix(black_box(&q[k % N])));
        }),
    }
}
