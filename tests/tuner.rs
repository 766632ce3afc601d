//! The gain search of `urcan tune` (src/harness/tune.rs) is not an artefact of its grid and
//! counts saturation wherever a torque is clamped.

use urcan::config::Config;
use urcan::control::ControllerKind;
use urcan::emulator::plant::FrictionModel;
use urcan::harness::disturb::PlantSettings;
use urcan::harness::sim::{simulate, PathKind, SimOptions};
use urcan::harness::tune::{self, candidate_gains, Point, TuneOptions};

/// A uniform-bandwidth point.
fn uniform(omega: f64, zeta: f64) -> Point {
    Point {
        omega: [omega; 6],
        zeta,
        ki_ratio: 1e-4,
        k_tau: 0.0,
        d_tau_factor: 0.0,
    }
}

/// The drives' own clamps are seen: `pd-drive` at ω = 384 rad/s (ζ = 0.15) sits on the torque
/// limit inside the drives while the bridge, which only clamps the offset it sends, reports no
/// saturation (it used to pass the 1 % rule). The tuner's check rejects it.
#[test]
fn saturation_inside_the_drives_is_counted_and_rejected() {
    let cfg = Config::preset("ur5").unwrap();
    let g = candidate_gains(
        &cfg,
        &cfg.control,
        ControllerKind::PdDrive,
        &uniform(384.0, 0.15),
    );
    let mut o = SimOptions::new(ControllerKind::PdDrive, PathKind::Circle);
    o.gains = Some(g);
    let r = simulate(&cfg, &o).unwrap();
    eprintln!(
        "bridge saturated {} of {} cycles, drives {} of {} ticks",
        r.saturated_cycles, r.cycles, r.drive_saturated_ticks, r.drive_ticks
    );
    assert!(r.drive_ticks > 0);
    assert!(
        r.drive_saturated_ticks as f64 > 0.01 * r.drive_ticks as f64,
        "{} of {}",
        r.drive_saturated_ticks,
        r.drive_ticks
    );
    let why = tune::check(&r).unwrap_err();
    assert!(why.contains("drive torque saturated"), "{why}");
}

/// On the plant an exhaustive fine grid of `pd` gains was once measured on (smooth friction,
/// ideal sensors), the search finds `pd` at least as good as that grid's best, 0.466 / 0.397 mrad
/// on circle / sine — with a budget of 40 evaluations, under a third of the shipped one.
#[test]
fn tuner_finds_pd_at_least_as_good_as_the_fine_grid() {
    let cfg = Config::preset("ur5").unwrap();
    let mut sim = SimOptions::new(ControllerKind::Pd, PathKind::Circle);
    sim.plant = PlantSettings {
        friction: FrictionModel::Smooth,
        ..PlantSettings::default()
    }
    .without_noise();
    let opts = TuneOptions {
        budget: Some(40),
        sim: Some(sim),
    };
    let r = tune::tune_with(&cfg, ControllerKind::Pd, &opts, |_| {});
    assert!(r.evaluations <= 40);
    let t = &r.training_rms_rad;
    eprintln!(
        "pd: {} evaluations, training {:?} mrad, held-out {:?}",
        r.evaluations,
        t.iter().map(|x| x * 1e3).collect::<Vec<_>>(),
        r.held_out_rms_rad
    );
    assert_eq!(t.len(), 2);
    assert!(t[0] <= 0.466e-3 && t[1] <= 0.397e-3, "{t:?}");
    // It reports where the optimum sits along every coordinate.
    assert_eq!(r.bounds.len(), tune::dims(ControllerKind::Pd));
    assert!(matches!(r.held_out_rms_rad, Some(Ok(_))));
}
