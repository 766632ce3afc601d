//! The closed loop with the shipped config (gains from `urcan tune`): the composite
//! singular-perturbation controller `sp` tracks both of the paper's paths better than both PD
//! baselines, and leaves less residual error after the stop. Every run is the real master and
//! the emulated drives exchanging frames over the in-process bus on the virtual clock.

use urcan::bridge::sim::{simulate, PathKind, SimOptions, SimReport};
use urcan::config::Config;
use urcan::control::ControllerKind;

fn run(kind: ControllerKind, path: PathKind) -> SimReport {
    let cfg = Config::preset("ur5").unwrap();
    let r = simulate(&cfg, &SimOptions::new(kind, path)).unwrap();
    assert!(
        r.fault.is_none(),
        "{} on {path:?}: {:?}",
        kind.name(),
        r.fault
    );
    assert!(
        !r.incomplete,
        "{} on {path:?} never reached the path",
        kind.name()
    );
    assert_eq!(r.tpdo_missing, 0);
    r
}

#[test]
fn sp_beats_both_pd_baselines_on_circle_and_sine() {
    for path in [PathKind::Circle, PathKind::Sine] {
        let sp = run(ControllerKind::Sp, path).metrics;
        for base in [ControllerKind::Pd, ControllerKind::PdMotor] {
            let b = run(base, path).metrics;
            eprintln!(
                "{path:?}: sp/{} RMS {:.3e}/{:.3e} = {:.2}, residual {:.3e}/{:.3e} = {:.2}",
                base.name(),
                sp.rms_tracking_error_rad,
                b.rms_tracking_error_rad,
                sp.rms_tracking_error_rad / b.rms_tracking_error_rad,
                sp.residual_error_rad,
                b.residual_error_rad,
                sp.residual_error_rad / b.residual_error_rad
            );
            assert!(
                sp.rms_tracking_error_rad < b.rms_tracking_error_rad,
                "{path:?}: sp {sp:?} vs {} {b:?}",
                base.name()
            );
            assert!(
                sp.residual_error_rad < b.residual_error_rad,
                "{path:?}: sp {sp:?} vs {} {b:?}",
                base.name()
            );
        }
    }
}

#[test]
fn runs_are_reproducible_frame_for_frame() {
    let cfg = Config::preset("ur5").unwrap();
    let mut o = SimOptions::new(ControllerKind::Sp, PathKind::Sine);
    o.record_log = true;
    o.duration_s = Some(1.0);
    let a = simulate(&cfg, &o).unwrap();
    let b = simulate(&cfg, &o).unwrap();
    assert!(a.log.len() > 1000);
    assert_eq!(a.log, b.log);
}

#[test]
fn every_controller_runs_the_circle_without_fault() {
    for kind in [ControllerKind::SpCentral, ControllerKind::PdDrive] {
        let r = run(kind, PathKind::Circle);
        assert!(
            r.metrics.max_tracking_error_rad < 0.05,
            "{}: {:?}",
            kind.name(),
            r.metrics
        );
    }
}

/// The multirate plant the guest's emulator runs (`--plant fast`) gives the closed loop the
/// reference plant gives, to within 2 % on the figures the comparison rests on. Measured:
/// RMS within 0.1 %, residual within 3 % of a 10–40 µrad figure, on pd and sp, circle and sine.
#[test]
fn fast_plant_gives_the_reference_closed_loop() {
    let cfg = Config::preset("ur5").unwrap();
    for kind in [ControllerKind::Pd, ControllerKind::Sp] {
        for path in [PathKind::Circle, PathKind::Sine] {
            let reference = simulate(&cfg, &SimOptions::new(kind, path))
                .unwrap()
                .metrics;
            let mut o = SimOptions::new(kind, path);
            o.solver = urcan::emulator::Solver::FAST;
            let fast = simulate(&cfg, &o).unwrap().metrics;
            let rel = |a: f64, b: f64| (a - b).abs() / b;
            let d = rel(
                fast.rms_tracking_error_rad,
                reference.rms_tracking_error_rad,
            );
            eprintln!(
                "{} {path:?}: RMS fast/reference {:.4e}/{:.4e} ({:.2} %), residual {:.3e}/{:.3e}",
                kind.name(),
                fast.rms_tracking_error_rad,
                reference.rms_tracking_error_rad,
                100.0 * d,
                fast.residual_error_rad,
                reference.residual_error_rad,
            );
            assert!(
                d < 0.02,
                "{} {path:?}: RMS differs by {:.1} %",
                kind.name(),
                100.0 * d
            );
            // The residual is tens of µrad: 10 % or 5 µrad, whichever is larger.
            let dr = (fast.residual_error_rad - reference.residual_error_rad).abs();
            assert!(
                dr < (0.1 * reference.residual_error_rad).max(5e-6),
                "{} {path:?}: residual {:.3e} vs {:.3e}",
                kind.name(),
                fast.residual_error_rad,
                reference.residual_error_rad
            );
        }
    }
}

/// The README's headline figures (shipped config/ur5.toml, reference plant, `urcan sim
/// --controller C --trajectory P --json`), guarded with a stated tolerance so that a regression
/// in any controller fails CI, not only a reversal of `sp` against `pd`: every RMS and residual
/// within 20 % of its README value, and `sp` ≤ 0.5 × the best bus-rate PD on both paths.
#[test]
fn headline_figures_hold_within_twenty_percent() {
    // (controller, path, RMS mrad, residual mrad) as the README's results table states them.
    let table = [
        (ControllerKind::Pd, PathKind::Circle, 0.730, 0.0431),
        (ControllerKind::Pd, PathKind::Sine, 0.637, 0.0512),
        (ControllerKind::PdMotor, PathKind::Circle, 0.723, 0.0486),
        (ControllerKind::PdMotor, PathKind::Sine, 0.635, 0.0578),
        (ControllerKind::Sp, PathKind::Circle, 0.322, 0.0123),
        (ControllerKind::Sp, PathKind::Sine, 0.285, 0.0105),
        (ControllerKind::SpCentral, PathKind::Circle, 0.357, 0.0089),
        (ControllerKind::SpCentral, PathKind::Sine, 0.316, 0.0099),
        (ControllerKind::PdDrive, PathKind::Circle, 0.053, 0.0004),
        (ControllerKind::PdDrive, PathKind::Sine, 0.043, 0.0004),
    ];
    let mut got = Vec::new();
    for (kind, path, rms, residual) in table {
        let m = run(kind, path).metrics;
        let (r, e) = (m.rms_tracking_error_rad * 1e3, m.residual_error_rad * 1e3);
        eprintln!(
            "{} {path:?}: RMS {r:.4} (README {rms}), residual {e:.5} (README {residual}) mrad",
            kind.name()
        );
        assert!(
            (r / rms - 1.0).abs() <= 0.2,
            "{} {path:?}: RMS {r} mrad, README {rms}",
            kind.name()
        );
        // The pd-drive residual (0.4 µrad) sits at the encoder's resolution: 20 % of it or 0.2 µrad.
        assert!(
            (e - residual).abs() <= (0.2 * residual).max(2e-4),
            "{} {path:?}: residual {e} mrad, README {residual}",
            kind.name()
        );
        got.push((kind, path, r));
    }
    for path in [PathKind::Circle, PathKind::Sine] {
        let of = |k: ControllerKind| got.iter().find(|g| g.0 == k && g.1 == path).unwrap().2;
        let best_pd = of(ControllerKind::Pd).min(of(ControllerKind::PdMotor));
        let ratio = of(ControllerKind::Sp) / best_pd;
        assert!(
            ratio <= 0.5,
            "{path:?}: sp / best PD = {ratio:.3}, README 0.45"
        );
    }
}
