//! Physics of the emulated arm: joint modes, energy conservation, brakes and gravity, and the
//! drive's joint-torque loop against the second-order prediction from its own parameters.

mod common;

use common::*;
use urcan::canopen::Monotonic;
use urcan::emulator::plant::ArmPlant;
use urcan::emulator::EmulatorOptions;

const H: f64 = 50e-6;

fn lossless(p: &mut ArmPlant) {
    for i in 0..6 {
        let mut j = *p.joint(i);
        j.viscous = 0.0;
        j.coulomb = 0.0;
        j.static_friction = 0.0;
        j.spring_damping = 0.0;
        p.set_joint(i, j);
    }
    p.set_current_time_constant(0.0);
}

/// Angular frequency from upward zero crossings of `x` sampled every `h` (linear
/// interpolation between samples).
fn frequency(x: &[f64], h: f64) -> f64 {
    let mut crossings = Vec::new();
    for k in 1..x.len() {
        if x[k - 1] < 0.0 && x[k] >= 0.0 {
            let frac = x[k - 1] / (x[k - 1] - x[k]);
            crossings.push((k as f64 - 1.0 + frac) * h);
        }
    }
    assert!(crossings.len() >= 3, "too few oscillations");
    let periods = (crossings.len() - 1) as f64;
    std::f64::consts::TAU * periods / (crossings.last().unwrap() - crossings[0])
}

#[test]
fn clamped_link_motor_oscillates_at_sqrt_k_over_b() {
    let mut p = ArmPlant::new(&ur5());
    lossless(&mut p);
    for i in 0..6 {
        p.set_clamp(i, true);
    }
    p.set_brake(1, false);
    let mut s = *p.state();
    s.theta[1] = s.q[1] + 1e-3;
    p.set_state(s);
    let mut x = Vec::new();
    for _ in 0..10_000 {
        p.step(H);
        x.push(p.state().theta[1] - p.state().q[1]);
    }
    let j = p.joint(1);
    let expect = (j.stiffness / j.rotor_inertia).sqrt();
    let w = frequency(&x, H);
    assert!(
        (w / expect - 1.0).abs() < 0.01,
        "ω = {w}, √(K/B) = {expect}"
    );
}

#[test]
fn free_joint_pair_oscillates_at_sqrt_k_inv_b_plus_inv_m() {
    // Joint 1 turns about the vertical: gravity does not act on it, and with links 2..6
    // clamped its link inertia is M₁₁(q) and constant (M does not depend on q1).
    let mut p = ArmPlant::new(&ur5());
    lossless(&mut p);
    let q0 = [0.0, -1.0, 1.3, -0.4, 1.1, 0.0];
    p.settle_at(&q0);
    for i in 1..6 {
        p.set_clamp(i, true);
    }
    p.set_brake(0, false);
    let mut s = *p.state();
    s.theta[0] += 1e-3;
    p.set_state(s);
    let m = p.dynamics().mass_matrix(&q0)[(0, 0)];
    let mut x = Vec::new();
    for _ in 0..10_000 {
        p.step(H);
        x.push(p.joint_torque()[0]);
    }
    let j = p.joint(0);
    let expect = (j.stiffness * (1.0 / j.rotor_inertia + 1.0 / m)).sqrt();
    let w = frequency(&x, H);
    assert!(
        (w / expect - 1.0).abs() < 0.01,
        "ω = {w}, √(K(1/B + 1/M)) = {expect} (M = {m})"
    );
}

#[test]
fn energy_of_unforced_undamped_arm_is_conserved_over_10_s() {
    let mut p = ArmPlant::new(&ur5());
    lossless(&mut p);
    p.settle_at(&[0.3, -1.0, 1.2, -0.5, 0.7, 0.1]);
    for i in 0..6 {
        p.set_brake(i, false);
    }
    let mut s = *p.state();
    s.qd = [0.5, -0.3, 0.4, 1.0, -0.8, 1.5];
    s.thetad = s.qd;
    p.set_state(s);
    let e0 = p.energy();
    let mut worst: f64 = 0.0;
    let mut ke_max: f64 = 0.0;
    for k in 0..200_000 {
        p.step(H);
        if k % 100 == 0 {
            worst = worst.max((p.energy() - e0).abs());
            let st = p.state();
            ke_max = ke_max.max(p.dynamics().kinetic_energy(&st.q, &st.qd));
        }
    }
    let rel = worst / e0.abs();
    eprintln!("energy: E0 = {e0} J, worst drift {worst:e} J ({rel:e}), max KE {ke_max} J");
    assert!(rel < 1e-6, "drift {worst} J of E0 = {e0} J: {rel:e}");
    // The arm really moved: energy was exchanged between gravity and motion.
    assert!(ke_max > 1.0, "max kinetic energy {ke_max} J");
}

#[test]
fn gravity_disabled_arm_holds_on_its_brakes() {
    let mut e = booted(EmulatorOptions::default());
    let q0 = e.plant().state().q;
    let th0 = e.plant().state().theta;
    let mut t = Monotonic::ZERO;
    e.handle(&f(0x000, &[0x01, 0x00]), t);
    run_syncs(&mut e, &mut t, 500);
    let s = e.plant().state();
    for i in 0..6 {
        assert_eq!(s.theta[i], th0[i], "motor {i} moved behind its brake");
        assert!(
            (s.q[i] - q0[i]).abs() < 1e-4,
            "link {i} moved by {}",
            s.q[i] - q0[i]
        );
    }
}

#[test]
fn gravity_enabled_zero_torque_arm_falls() {
    let mut e = booted(EmulatorOptions::default());
    let mut t = Monotonic::ZERO;
    let q0 = e.plant().state().q;
    enable_all(&mut e, &mut t, 0);
    for n in e.nodes() {
        assert_eq!(
            n.drive_state(),
            urcan::canopen::cia402::DriveState::OperationEnabled
        );
    }
    run_syncs(&mut e, &mut t, 150);
    let s = e.plant().state();
    // Stretched horizontally at q = 0, the shoulder falls under gravity (UR5: −z gravity,
    // positive q2 lifts, so it falls towards negative... either way by a lot).
    assert!(
        (s.q[1] - q0[1]).abs() > 0.2,
        "shoulder moved only {}",
        s.q[1] - q0[1]
    );
}

/// Brings node 2 (joint index 1) to Operation enabled in CST with its links clamped and
/// losses off; the torque loop configured over SDO when `loop_gains` is given.
fn clamped_joint2(loop_gains: Option<(f32, f32)>) -> (urcan::emulator::Emulator, Monotonic) {
    let mut e = booted(EmulatorOptions::default());
    {
        let p = e.plant_mut();
        for i in 0..6 {
            p.set_clamp(i, true);
        }
        let mut j = *p.joint(1);
        j.viscous = 0.0;
        j.coulomb = 0.0;
        j.static_friction = 0.0;
        j.spring_damping = 0.0;
        p.set_joint(1, j);
        let mut s = *p.state();
        s.theta[1] = s.q[1];
        p.set_state(s);
    }
    let mut t = Monotonic::ZERO;
    if let Some((kt, dt)) = loop_gains {
        assert_eq!(
            sdo_write(&mut e, 2, 0x2010, 2, &kt.to_le_bytes(), t)[0],
            0x60
        );
        assert_eq!(
            sdo_write(&mut e, 2, 0x2010, 3, &dt.to_le_bytes(), t)[0],
            0x60
        );
        assert_eq!(sdo_write(&mut e, 2, 0x2010, 1, &[1], t)[0], 0x60);
    }
    enable_all(&mut e, &mut t, 0);
    (e, t)
}

#[test]
fn torque_loop_step_settles_as_its_parameters_predict() {
    let (k_tau, zeta_design) = (2.0f64, 0.6f64);
    let cfg = ur5();
    let j = &cfg.joints[1];
    let (k, b) = (j.stiffness, j.reflected_inertia());
    // Clamped link, no losses: B θ̈ = (1+Kτ)(τd − Kθ) − Dτ K θ̇.
    let wn = (k * (1.0 + k_tau) / b).sqrt();
    let d_tau = 2.0 * zeta_design * b * wn / k;
    let (mut e, mut t) = clamped_joint2(Some((k_tau as f32, d_tau as f32)));
    let zeta = d_tau * k / (2.0 * b * wn);
    let predicted = 4.0 / (zeta * wn);

    let permille: i16 = 688;
    let td = f64::from(permille) / 1000.0 * j.rated_torque * j.gear_ratio;
    let step_at = t;
    let p = e.cycle_period_us();
    let mut last_outside = 0.0;
    let mut peak: f64 = 0.0;
    for _ in 0..100 {
        let c = 0x000Fu16.to_le_bytes();
        let v = permille.to_le_bytes();
        e.handle(&f(0x202, &[c[0], c[1], v[0], v[1]]), t);
        // Sample the true joint torque at every sub-step of the period.
        e.handle(&sync(), t);
        t += p;
        let tau = e.plant().joint_torque()[1];
        peak = peak.max(tau);
        if (tau - td).abs() > 0.02 * td {
            last_outside = (t - step_at) as f64 * 1e-6;
        }
    }
    let tau = e.plant().joint_torque()[1];
    eprintln!(
        "torque loop: settled after {last_outside} s, predicted {predicted} s, peak {peak} / {td}"
    );
    assert!((tau - td).abs() < 0.01 * td, "final {tau} vs τd {td}");
    assert!(peak > td, "a ζ = {zeta} loop overshoots");
    // The drive's delays (one tick, the τ̇ filter, the current loop) cost some damping: allow
    // half as long again as the delay-free prediction, and insist it is not much faster.
    assert!(
        last_outside < 1.5 * predicted && last_outside > 0.5 * predicted,
        "settled (2 %) after {last_outside} s; 4/(ζωn) = {predicted} s (ωn = {wn}, ζ = {zeta})"
    );
}

#[test]
fn torque_loop_disabled_target_is_motor_torque() {
    let (mut e, mut t) = clamped_joint2(None);
    let j = &ur5().joints[1];
    // 1 N·m motor torque = 1/0.72 of rated = 1389 ‰.
    let permille = (1.0 / j.rated_torque * 1000.0_f64).round() as i16;
    for _ in 0..20 {
        let c = 0x000Fu16.to_le_bytes();
        let v = permille.to_le_bytes();
        e.handle(&f(0x202, &[c[0], c[1], v[0], v[1]]), t);
        run_syncs(&mut e, &mut t, 1);
    }
    let tm = e.plant().motor_torque()[1];
    let expect = f64::from(permille) / 1000.0 * j.rated_torque;
    assert!((expect - 1.0).abs() < 1e-3);
    assert!((tm - expect).abs() < 1e-6, "motor torque {tm} N·m");
}
