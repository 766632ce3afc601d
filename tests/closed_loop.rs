//! The closed loop with the shipped config (gains from `urcan tune`, config/ur5.toml) on the
//! default plant of `urcan sim` (stick-slip friction, sensor noise on): every figure the
//! docs/control.md's results table quotes, each within a stated tolerance, so that a regression in any
//! controller fails CI. Every run is the real master and the emulated drives exchanging frames
//! over the in-process bus on the virtual clock.
//!
//! The figures come from `scripts/controller-report.sh` (`urcan sim --controller C
//! --trajectory P --json`, and `--trajectory hold --impulse 0,20,0` for the pulse); when the
//! plant, a controller or the shipped gains change, re-run it and update docs/control.md, the README and these
//! tables together.

use urcan::config::Config;
use urcan::control::ControllerKind;
use urcan::harness::disturb::{Impulse, PlantSettings};
use urcan::harness::sim::{simulate, PathKind, SimOptions, SimReport};

fn run_opts(o: &SimOptions) -> SimReport {
    let cfg = Config::preset("ur5").unwrap();
    let r = simulate(&cfg, o).unwrap();
    let (kind, path) = (o.controller, o.path);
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

fn run(kind: ControllerKind, path: PathKind) -> SimReport {
    run_opts(&SimOptions::new(kind, path))
}

/// Every controller, training paths (circle, sine) and held-out paths (circle-b, sine-b): RMS
/// within 15 % of the README's figure, the residual error after the stop within 25 % or
/// 1 µrad (stiction leaves a residual that depends on where each joint stuck).
#[test]
fn headline_figures_hold_within_fifteen_percent() {
    // (controller, path, RMS mrad, residual mrad) as docs/controllers.md and the README state them.
    let table = [
        (ControllerKind::Pd, PathKind::Circle, 0.0513, 0.0186),
        (ControllerKind::Pd, PathKind::Sine, 0.0385, 0.0220),
        (ControllerKind::Pd, PathKind::CircleB, 0.1510, 0.2058),
        (ControllerKind::Pd, PathKind::SineB, 0.0456, 0.0260),
        (ControllerKind::PdMotor, PathKind::Circle, 0.1237, 0.1609),
        (ControllerKind::PdMotor, PathKind::Sine, 0.0917, 0.1764),
        (ControllerKind::PdMotor, PathKind::CircleB, 0.1210, 0.1533),
        (ControllerKind::PdMotor, PathKind::SineB, 0.1243, 0.1868),
        (ControllerKind::Sp, PathKind::Circle, 0.0235, 0.0089),
        (ControllerKind::Sp, PathKind::Sine, 0.0174, 0.0094),
        (ControllerKind::Sp, PathKind::CircleB, 0.0210, 0.0082),
        (ControllerKind::Sp, PathKind::SineB, 0.0198, 0.0108),
        (ControllerKind::SpCentral, PathKind::Circle, 0.0551, 0.0197),
        (ControllerKind::SpCentral, PathKind::Sine, 0.0415, 0.0222),
        (ControllerKind::SpCentral, PathKind::CircleB, 0.0482, 0.0262),
        (ControllerKind::SpCentral, PathKind::SineB, 0.0426, 0.0131),
        (ControllerKind::PdDrive, PathKind::Circle, 0.0124, 0.0004),
        (ControllerKind::PdDrive, PathKind::Sine, 0.0072, 0.0005),
        (ControllerKind::PdDrive, PathKind::CircleB, 0.0186, 0.0004),
        (ControllerKind::PdDrive, PathKind::SineB, 0.0070, 0.0004),
        (ControllerKind::SpDrive, PathKind::Circle, 0.0217, 0.0059),
        (ControllerKind::SpDrive, PathKind::Sine, 0.0135, 0.0063),
        (ControllerKind::SpDrive, PathKind::CircleB, 0.0192, 0.0044),
        (ControllerKind::SpDrive, PathKind::SineB, 0.0125, 0.0044),
    ];
    let mut failures = Vec::new();
    for (kind, path, rms, residual) in table {
        let m = run(kind, path).metrics;
        let (r, e) = (m.rms_tracking_error_rad * 1e3, m.residual_error_rad * 1e3);
        eprintln!(
            "{} {path:?}: RMS {r:.4} (README {rms}), residual {e:.5} (README {residual}) mrad",
            kind.name()
        );
        if (r / rms - 1.0).abs() > 0.15 {
            failures.push(format!(
                "{} {path:?}: RMS {r:.4} mrad, README {rms}",
                kind.name()
            ));
        }
        if (e - residual).abs() > (0.25 * residual).max(1e-3) {
            failures.push(format!(
                "{} {path:?}: residual {e:.5} mrad, README {residual}",
                kind.name()
            ));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

/// A 20 N·m, 10 ms torque pulse about the base y axis at the flange during a hold: the peak
/// joint deviation within 15 % and the settling time to 0.1 mrad within 25 % or 20 ms of the
/// README's figures (None: still outside the band at the end of the window, as stated).
#[test]
fn impulse_figures_hold() {
    let table: [(ControllerKind, f64, Option<f64>); 6] = [
        (ControllerKind::Pd, 4.384, Some(0.220)),
        (ControllerKind::PdMotor, 7.463, None),
        (ControllerKind::Sp, 6.003, Some(0.150)),
        (ControllerKind::SpCentral, 4.343, Some(0.270)),
        (ControllerKind::PdDrive, 2.046, Some(0.994)),
        (ControllerKind::SpDrive, 2.999, Some(0.112)),
    ];
    let mut failures = Vec::new();
    for (kind, peak, settle) in table {
        let mut o = SimOptions::new(kind, PathKind::Hold);
        o.plant = PlantSettings {
            impulse: Some(Impulse {
                torque_nm: [0.0, 20.0, 0.0],
                at_s: 0.3,
                duration_s: 0.01,
            }),
            ..PlantSettings::default()
        };
        o.tail_s = 0.3 + 0.01 + 1.5;
        let r = run_opts(&o).impulse.expect("impulse report");
        let p = r.peak_deviation_rad * 1e3;
        eprintln!(
            "{}: peak {p:.3} mrad (README {peak}), settling {:?} s (README {settle:?})",
            kind.name(),
            r.settling_time_s
        );
        if (p / peak - 1.0).abs() > 0.15 {
            failures.push(format!("{}: peak {p:.3} mrad, README {peak}", kind.name()));
        }
        match (r.settling_time_s, settle) {
            (Some(a), Some(b)) if (a - b).abs() <= (0.25 * b).max(0.02) => {}
            (None, None) => {}
            (a, b) => failures.push(format!("{}: settling {a:?} s, README {b:?}", kind.name())),
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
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

/// The multirate plant the guest's emulator runs (`--plant fast`) gives the closed loop the
/// reference plant gives, to within 2 % on the RMS the comparison rests on (ideal sensors,
/// both plants with stick-slip friction). The residual after the stop depends on where each
/// joint sticks: within 50 % or 5 µrad.
#[test]
fn fast_plant_gives_the_reference_closed_loop() {
    let cfg = Config::preset("ur5").unwrap();
    for kind in [ControllerKind::Pd, ControllerKind::Sp] {
        for path in [PathKind::Circle, PathKind::Sine] {
            let mut o = SimOptions::new(kind, path);
            o.plant = PlantSettings::default().without_noise();
            let reference = simulate(&cfg, &o).unwrap().metrics;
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
            let dr = (fast.residual_error_rad - reference.residual_error_rad).abs();
            assert!(
                dr < (0.5 * reference.residual_error_rad).max(5e-6),
                "{} {path:?}: residual {:.3e} vs {:.3e}",
                kind.name(),
                fast.residual_error_rad,
                reference.residual_error_rad
            );
        }
    }
}
