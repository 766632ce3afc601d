//! FK∘IK over 100 000 seeded random configurations of every preset: every returned solution
//! reproduces the pose to 1e-9 m / 1e-9 rad, and the generating configuration is among them
//! (modulo 2π) whenever it is not singular.

use rand::{Rng, SeedableRng};
use std::f64::consts::{PI, TAU};
use urcan::config::{Config, PRESETS};
use urcan::model::ik::{self, classify};
use urcan::model::Arm;

const SAMPLES: usize = 100_000;

fn same_mod_2pi(a: &[f64; 6], b: &[f64; 6], tol: f64) -> bool {
    a.iter().zip(b).all(|(x, y)| {
        let d = (x - y).rem_euclid(TAU);
        d.min(TAU - d) < tol
    })
}

#[test]
fn fk_ik_round_trip_every_preset() {
    for (name, _) in PRESETS {
        let arm = Arm::from_config(&Config::preset(name).unwrap());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x5eed ^ name.len() as u64);
        let (mut nonsingular, mut found, mut worst_p, mut worst_o) =
            (0usize, 0usize, 0.0f64, 0.0f64);
        for _ in 0..SAMPLES {
            let q: [f64; 6] = std::array::from_fn(|_| rng.gen_range(-PI..PI));
            let seed: [f64; 6] = std::array::from_fn(|_| rng.gen_range(-PI..PI));
            let pose = arm.fk(&q);
            let sols = ik::solve_all(&arm, &pose, &seed)
                .unwrap_or_else(|e| panic!("{name}: q = {q:?}: {e}"));
            for s in sols.as_slice() {
                let (pe, oe) = arm.fk(&s.q).error_to(&pose);
                worst_p = worst_p.max(pe);
                worst_o = worst_o.max(oe);
                assert!(
                    pe < 1e-9 && oe < 1e-9,
                    "{name}: q = {q:?} solution {:?}: {pe:e} m {oe:e} rad",
                    s.q
                );
                assert_eq!(
                    classify(&arm, &s.q),
                    (s.shoulder, s.elbow, s.wrist),
                    "{name}: labels of {:?}",
                    s.q
                );
                for (i, v) in s.q.iter().enumerate() {
                    let d = (v - seed[i]).abs();
                    assert!(
                        d <= PI + 1e-9 || v.abs() > TAU - PI,
                        "{name}: joint {i} not nearest the seed"
                    );
                }
            }
            // Sorted by distance to the seed.
            let d: Vec<f64> = sols
                .as_slice()
                .iter()
                .map(|s| s.q.iter().zip(&seed).map(|(a, b)| (a - b).powi(2)).sum())
                .collect();
            assert!(d.windows(2).all(|w| w[0] <= w[1]));
            // Non-singular: wrist, elbow and shoulder away from their singular sets.
            let s5 = q[4].sin().abs();
            let s3 = q[2].sin().abs();
            let f = arm.frames(&q);
            let p5 = f[5].translation;
            let shoulder_margin = (p5.x * p5.x + p5.y * p5.y).sqrt() - arm.d[3].abs();
            if s5 > 1e-3 && s3 > 1e-3 && shoulder_margin > 1e-3 {
                nonsingular += 1;
                if sols.as_slice().iter().any(|s| same_mod_2pi(&s.q, &q, 1e-7)) {
                    found += 1;
                } else {
                    panic!(
                        "{name}: generating q = {q:?} not among {:?}",
                        sols.as_slice()
                    );
                }
            }
        }
        assert_eq!(found, nonsingular);
        assert!(
            nonsingular > SAMPLES * 9 / 10,
            "{name}: only {nonsingular} non-singular samples"
        );
        eprintln!("{name}: {nonsingular}/{SAMPLES} non-singular, all found; worst {worst_p:.2e} m {worst_o:.2e} rad");
    }
}

#[test]
fn singular_poses_on_purpose() {
    let arm = Arm::from_config(&Config::preset("ur5").unwrap());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for _ in 0..2000 {
        let mut q: [f64; 6] = std::array::from_fn(|_| rng.gen_range(-PI..PI));
        // Wrist singular: q5 ∈ {0, π}; elbow singular: q3 ∈ {0, π}.
        q[4] = if rng.gen_bool(0.5) { 0.0 } else { PI };
        if rng.gen_bool(0.5) {
            q[2] = 0.0;
        }
        let pose = arm.fk(&q);
        let sols = ik::solve_all(&arm, &pose, &q).unwrap();
        assert!(sols.wrist_singular);
        for s in sols.as_slice() {
            let (pe, oe) = arm.fk(&s.q).error_to(&pose);
            assert!(pe < 1e-7 && oe < 1e-9, "{q:?}: {pe:e} {oe:e}");
        }
        // Seeded with the generating configuration, the nearest solution is it.
        assert!(
            same_mod_2pi(&sols.best().q, &q, 1e-6),
            "{q:?} vs {:?}",
            sols.best().q
        );
    }
}

#[test]
fn unreachable_poses_on_purpose() {
    let arm = Arm::from_config(&Config::preset("ur10").unwrap());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    for _ in 0..1000 {
        let dir: [f64; 3] = std::array::from_fn(|_| rng.gen_range(-1.0..1.0));
        let n = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2])
            .sqrt()
            .max(1e-3);
        let r = rng.gen_range(1.6..5.0);
        let pose = urcan::model::Pose::from_position_rotvec(
            [dir[0] / n * r, dir[1] / n * r, dir[2] / n * r],
            std::array::from_fn(|_| rng.gen_range(-1.0..1.0)),
        );
        let e = ik::solve_all(&arm, &pose, &[0.0; 6]).unwrap_err();
        assert!(e.to_string().contains("reach"), "{e}");
    }
}
