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
