//! The joint-torque loop of one drive alone, on a bench: `urcan torque-loop`.
//!
//! The full simulation cannot say what limits Kτ: the slow loop, the link, friction and the
//! other joints are all in it, and the drive's tick, its τ̇ filter and its computation delay
//! are fixed. Here one joint's motor turns against its spring with the link held (q = 0, the
//! fast mode of the singular-perturbation split, ω_τ = √(K(1+Kτ)/B)), closed by the drive's
//! own [`DriveLoop`] in CST with its torque loop on, and every factor of that loop can be
//! changed alone: the loop rate, the τ̇ filter (or none), the computation delay (0, half a
//! tick, one tick: the loop runs without its own delay and the bench applies each current
//! command `delay_ticks` ticks after the sample it came from), the τ̇ source (0x2010:6), the
//! sensors (ideal, or the shipped noise before quantisation). The plant part is physical and
//! stays: B·θ̈ = τm − τ − c·θ̇, τ = K·θ + D·θ̇ (the spring's damping), and the current loop's
//! first-order lag ([`CURRENT_LOOP_TIME_CONSTANT`]) with the peak-current clamp, integrated at
//! 1/40 of a tick (the current lag exactly, the rest semi-implicit Euler).
//!
//! With [`Link::Composite`] the link is free instead (its inertia M_jj at the tuner's start
//! pose) and the drive runs all of eq. 17 in CSP, the `sp-drive` loop, with given slow gains.
//!
//! A run is a step from rest — 10 N·m of τd (link held) or 1 mrad of link target
//! (composite) — 0.4 s long. It is **stable** when the error (τ − τd, or q − q_t) decays: its
//! RMS over the last 0.1 s is below half its RMS over 0.1–0.2 s or below a floor (1 % of the
//! step with ideal sensors, 10 % with noise: what a stable loop leaves), and no torque or
//! current command is clamped in the second half. [`stable_range`] finds the largest Kτ up to
//! which every Kτ is stable — a coarse scan ×1.5 from 0.05, then a bisection in log Kτ to
//! 0.2 %, so the figure does not depend on the scan's step — with Dτ by the tuner's rule
//! (Dτ = f·2·0.7·ω_τ·B/K at a fixed factor f) or with Dτ searched (the smallest f of
//! 0.02·1.4^i, i = 0..19, stable at that Kτ). The bench is one joint: the arm's coupling,
//! gravity and friction other than viscous are not in it.

use crate::config::Config;
use crate::emulator::drive_loop::{DriveLoop, LoopCommand, Sensors, TauDotSource};
use crate::emulator::plant::{PlantJoint, CURRENT_LOOP_TIME_CONSTANT};
use crate::units::{self, DriveScaling};
use rand::{Rng, SeedableRng};
use std::collections::VecDeque;

/// One bench setting of the torque loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigOptions {
    /// Joint index 0..6.
    pub joint: usize,
    /// Loop rate, Hz.
    pub rate_hz: u32,
    /// τ̇ filter cutoff, Hz (infinite: none); the observer's bandwidth with an observer.
    pub filter_hz: f64,
    /// Ticks from the sample to the current command reaching the current loop (0..=1).
    pub delay_ticks: f64,
    /// The shipped sensor noise (0.05 N·m, 0.5 counts) before quantisation.
    pub noise: bool,
    /// τ̇ source (0x2010:6).
    pub source: TauDotSource,
    /// The current loop's time constant, s (the plant's: [`CURRENT_LOOP_TIME_CONSTANT`]).
    pub current_lag_s: f64,
    /// What is on the other side of the spring.
    pub link: Link,
}

/// The link side of the bench.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Link {
    /// Held (q = 0): the torque loop alone, a step of τd (CST).
    Held,
    /// Free, of inertia `inertia` (kg·m²), and the drive runs all of eq. 17 (`sp-drive`, CSP)
    /// with these slow gains on its link-angle estimate: a step of the link target.
    Composite {
        /// M_jj at the tuner's start pose, kg·m².
        inertia: f64,
        /// Slow Kp, N·m/rad.
        kp: f64,
        /// Slow Kd, N·m·s/rad.
        kd: f64,
    },
}

impl RigOptions {
    /// The shipped drive: 4 kHz, 500 Hz filter, one tick of delay, ideal sensors.
    pub fn shipped(joint: usize) -> Self {
        Self {
            joint,
            rate_hz: 4000,
            filter_hz: 500.0,
            delay_ticks: 1.0,
            noise: false,
            source: TauDotSource::FilteredDifference,
            current_lag_s: CURRENT_LOOP_TIME_CONSTANT,
            link: Link::Held,
        }
    }

    /// The shipped drive running the shipped `sp-drive` slow loop of `cfg` on a free link.
    pub fn shipped_composite(cfg: &Config, joint: usize) -> Self {
        let (m, _) = crate::harness::tune::start_inertias(cfg);
        let g = &cfg.control.sp_drive;
        Self {
            link: Link::Composite {
                inertia: m[joint],
                kp: g.kp[joint],
                kd: g.kd[joint],
            },
            ..Self::shipped(joint)
        }
    }
}

/// Substeps of the plant per tick (even: half a tick falls on a substep).
const SUBSTEPS: usize = 40;
/// Length of a run, s.
const RUN_S: f64 = 0.4;
/// The τd step (link held), N·m.
const STEP_NM: f64 = 10.0;
/// The link-target step (composite), rad.
const STEP_RAD: f64 = 1e-3;

/// Outcome of one run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigRun {
    /// RMS of τ − τd over 0.1–0.2 s, N·m.
    pub mid_rms: f64,
    /// RMS of τ − τd over the last 0.1 s, N·m.
    pub late_rms: f64,
    /// Ticks with the current command clamped in the second half.
    pub clamped_late: usize,
    /// The criterion of the module docs.
    pub stable: bool,
}

/// ω_τ² = K(1+Kτ)/B and the rule's Dτ = f·2·0.7·ω_τ·B/K.
pub fn d_tau_rule(cfg: &Config, joint: usize, k_tau: f64, factor: f64) -> f64 {
    let j = &cfg.joints[joint];
    let (k, b) = (j.stiffness, j.reflected_inertia());
    let wt = (k * (1.0 + k_tau) / b).sqrt();
    factor * 2.0 * 0.7 * wt * b / k
}

/// The Dτ factor of the shipped `sp-drive` gains on `joint` (what the tuner chose).
pub fn shipped_factor(cfg: &Config, joint: usize) -> f64 {
    let g = &cfg.control.sp_drive;
    g.d_tau[joint] / d_tau_rule(cfg, joint, g.k_tau[joint], 1.0)
}

/// One run of the bench at Kτ, Dτ. A delay of one tick is the drive's own (so that the
/// observer's model of what was applied when holds); a shorter one is the bench's.
pub fn run(cfg: &Config, o: &RigOptions, k_tau: f64, d_tau: f64) -> RigRun {
    run_inner(cfg, o, k_tau, d_tau, o.delay_ticks >= 1.0)
}

fn run_inner(cfg: &Config, o: &RigOptions, k_tau: f64, d_tau: f64, builtin: bool) -> RigRun {
    let jc = &cfg.joints[o.joint];
    let pj = PlantJoint::of_joint(jc);
    let scaling = DriveScaling::of_joint(jc);
    let mut lp = DriveLoop::new(pj, jc.torque_limit);
    lp.torque.enabled = true;
    lp.torque.k_tau = k_tau;
    lp.torque.d_tau = d_tau;
    lp.torque.rate_hz = o.rate_hz;
    lp.torque.filter_hz = o.filter_hz;
    lp.torque.tau_dot_source = o.source;
    lp.computation_delay = builtin;
    let ts = lp.tick_s();
    let h = ts / SUBSTEPS as f64;
    let delay_sub = if builtin {
        0
    } else {
        (o.delay_ticks.clamp(0.0, 1.0) * SUBSTEPS as f64).round() as usize
    };
    let (b, k, ds, cv) = (
        pj.rotor_inertia,
        pj.stiffness,
        pj.spring_damping,
        pj.viscous,
    );
    let imax = pj.max_current;
    let decay = if o.current_lag_s > 0.0 {
        (-h / o.current_lag_s).exp()
    } else {
        0.0
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x7a75);
    let mut gauss = move || {
        let u1: f64 = rng.gen_range(f64::EPSILON..1.0);
        let u2: f64 = rng.gen();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    };
    let (mut th, mut thd, mut isq, mut icmd) = (0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64);
    let (mut q, mut qd) = (0.0_f64, 0.0_f64);
    let (cmd, step) = match o.link {
        Link::Held => (LoopCommand::Torque(STEP_NM), STEP_NM),
        Link::Composite { kp, kd, .. } => {
            lp.composite.enabled = true;
            lp.composite.kp = kp;
            lp.composite.kd = kd;
            (
                LoopCommand::Position {
                    theta: STEP_RAD,
                    theta_dot: 0.0,
                    offset: 0.0,
                },
                STEP_RAD,
            )
        }
    };
    let link_inertia = match o.link {
        Link::Held => None,
        Link::Composite { inertia, .. } => Some(inertia),
    };
    // Commands waiting for their substep: (substep index, amps).
    let mut pending: VecDeque<(usize, f64)> = VecDeque::new();
    let ticks = (RUN_S / ts).round() as usize;
    let (mut mid, mut nmid, mut late, mut nlate, mut clamped_late) = (0.0, 0, 0.0, 0, 0);
    for tick in 0..ticks {
        let tau = k * (th - q) + ds * (thd - qd);
        let t = tick as f64 * ts;
        let e = match o.link {
            Link::Held => tau - STEP_NM,
            Link::Composite { .. } => q - STEP_RAD,
        };
        if (0.1..0.2).contains(&t) {
            mid += e * e;
            nmid += 1;
        } else if t >= RUN_S - 0.1 {
            late += e * e;
            nlate += 1;
        }
        let (tn, en) = if o.noise {
            (0.05 * gauss(), 0.5 * gauss())
        } else {
            (0.0, 0.0)
        };
        let sensors = Sensors {
            tau: DriveScaling::sensor_to_joint_torque(DriveScaling::joint_torque_to_sensor(
                tau + tn,
            )),
            theta: scaling.wide_counts_to_theta(units::encoder_sample(
                scaling.theta_to_counts_exact(th) + en,
            )),
        };
        let amps = lp.tick(cmd, sensors);
        if t >= RUN_S / 2.0 && (lp.last_torque().abs() >= jc.torque_limit || amps.abs() >= imax) {
            clamped_late += 1;
        }
        pending.push_back((tick * SUBSTEPS + delay_sub, amps));
        for sub in 0..SUBSTEPS {
            let n = tick * SUBSTEPS + sub;
            while pending.front().is_some_and(|&(at, _)| at <= n) {
                icmd = pending.pop_front().map_or(icmd, |(_, a)| a);
            }
            isq = icmd + (isq - icmd) * decay;
            let tau_s = k * (th - q) + ds * (thd - qd);
            let acc = (pj.motor.link_torque_from_current(isq) - tau_s - cv * thd) / b;
            thd += h * acc;
            th += h * thd;
            if let Some(m) = link_inertia {
                qd += h * tau_s / m;
                q += h * qd;
            }
        }
    }
    let rms = |s: f64, n: usize| (s / n.max(1) as f64).sqrt();
    let (mid_rms, late_rms) = (rms(mid, nmid), rms(late, nlate));
    let floor = step * if o.noise { 0.1 } else { 0.01 };
    let stable =
        late_rms.is_finite() && clamped_late == 0 && (late_rms < 0.5 * mid_rms || late_rms < floor);
    RigRun {
        mid_rms,
        late_rms,
        clamped_late,
        stable,
    }
}

/// How Dτ is chosen at each Kτ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DTau {
    /// The tuner's rule at this factor.
    Rule(f64),
    /// Any factor of the search grid.
    Searched,
}

/// Factors tried by [`DTau::Searched`].
pub fn searched_factors() -> impl Iterator<Item = f64> {
    (0..20).map(|i| 0.02 * 1.4_f64.powi(i))
}

/// Stable at Kτ? With the factor that made it so.
pub fn stable_at(cfg: &Config, o: &RigOptions, k_tau: f64, d: DTau) -> Option<f64> {
    let ok = |f: f64| run(cfg, o, k_tau, d_tau_rule(cfg, o.joint, k_tau, f)).stable;
    match d {
        DTau::Rule(f) => ok(f).then_some(f),
        DTau::Searched => searched_factors().find(|&f| ok(f)),
    }
}

/// The stable range's upper end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    /// Largest Kτ found stable with every Kτ of the scan below it stable (`None`: not even
    /// the first, 0.05).
    pub k_tau_max: Option<f64>,
    /// The first Kτ found unstable above it (`None`: stable up to the scan's end, 200).
    pub k_tau_unstable: Option<f64>,
    /// The Dτ factor that was stable at `k_tau_max`.
    pub factor: Option<f64>,
}

/// The largest stable Kτ by the module docs' scan and bisection.
pub fn stable_range(cfg: &Config, o: &RigOptions, d: DTau) -> Range {
    let mut lo: Option<(f64, f64)> = None;
    let mut hi = None;
    let mut kt = 0.05;
    while kt <= 200.0 {
        match stable_at(cfg, o, kt, d) {
            Some(f) => lo = Some((kt, f)),
            None => {
                hi = Some(kt);
                break;
            }
        }
        kt *= 1.5;
    }
    if let (Some((mut l, mut f)), Some(mut u)) = (lo, hi) {
        while u / l > 1.002 {
            let m = (l * u).sqrt();
            match stable_at(cfg, o, m, d) {
                Some(fm) => {
                    l = m;
                    f = fm;
                }
                None => u = m,
            }
        }
        lo = Some((l, f));
        hi = Some(u);
    }
    Range {
        k_tau_max: lo.map(|x| x.0),
        k_tau_unstable: hi,
        factor: lo.map(|x| x.1),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> Config {
        Config::preset("ur5").unwrap()
    }

    #[test]
    fn the_bench_delay_of_one_tick_is_the_drives_own() {
        // The drive's built-in tick of delay and the bench's external one are the same loop.
        let c = cfg();
        let o = RigOptions::shipped(0);
        for noise in [false, true] {
            let o = RigOptions { noise, ..o };
            let ext = run_inner(&c, &o, 1.0, 0.004, false);
            let own = run_inner(&c, &o, 1.0, 0.004, true);
            assert_eq!(ext, own);
        }
        // Half a tick is another loop.
        let half = run_inner(
            &c,
            &RigOptions {
                delay_ticks: 0.5,
                ..o
            },
            1.0,
            0.004,
            false,
        );
        assert_ne!(half, run_inner(&c, &o, 1.0, 0.004, true));
    }

    #[test]
    fn low_gain_is_stable_and_a_huge_one_is_not() {
        let c = cfg();
        let o = RigOptions::shipped(0);
        let f = 0.5;
        assert!(run(&c, &o, 0.2, d_tau_rule(&c, 0, 0.2, f)).stable);
        assert!(!run(&c, &o, 150.0, d_tau_rule(&c, 0, 150.0, f)).stable);
    }

    #[test]
    fn less_delay_does_not_shrink_the_range() {
        let c = cfg();
        let o = RigOptions::shipped(0);
        let mut o0 = o;
        o0.delay_ticks = 0.0;
        let d = DTau::Rule(0.5);
        let (a, b) = (stable_range(&c, &o, d), stable_range(&c, &o0, d));
        assert!(
            b.k_tau_max.unwrap_or(0.0) >= a.k_tau_max.unwrap_or(0.0),
            "{a:?} {b:?}"
        );
    }

    #[test]
    fn predicting_over_the_delay_widens_the_range_most() {
        // The bench's finding behind 0x2010:6 = 2: closing on the observer's τ, τ̇ predicted to
        // the tick the command acts at removes most of what the computation delay costs.
        let c = cfg();
        let o = RigOptions::shipped(0);
        let d = DTau::Rule(0.5);
        let kmax = |o: &RigOptions| stable_range(&c, o, d).k_tau_max.unwrap_or(0.0);
        let shipped = kmax(&o);
        let predicted = kmax(&RigOptions {
            source: TauDotSource::ObserverPredicted,
            ..o
        });
        let no_filter = kmax(&RigOptions {
            filter_hz: f64::INFINITY,
            ..o
        });
        assert!(shipped > 3.0, "{shipped}");
        assert!(predicted > 2.0 * shipped, "{shipped} {predicted}");
        assert!(predicted > no_filter, "{no_filter} {predicted}");
    }
}
