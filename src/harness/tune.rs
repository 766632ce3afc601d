//! `urcan tune`: one documented gain search, the same for every controller.
//!
//! ## Parametrisation
//! Each controller's outer loop is parametrised per joint by a bandwidth ω_j and one damping
//! ratio ζ on the inertia the loop sees at the start pose: kp_j = I_j·ω_j², kd_j = 2ζ·I_j·ω_j
//! with I_j = M_jj(q0) + B_j (rigid link plus reflected rotor), and I_j = M_jj + B_j/(1+Kτ) for
//! the torque-feedback controllers (torque feedback divides the rotor inertia the slow model
//! sees by 1 + Kτ). Those also have Kτ and a factor on Dτ: Dτ = f·2·0.7·ωτ·B/K with
//! ωτ² = K(1+Kτ)/B, the value that damps the fast (torque) mode with the link held to ζτ = 0.7.
//! Every controller also has integral action, ki_j = r·kp_j·ω_j (the same rule for all; the
//! search can take r down to 1e-4, i.e. off). The search works on the logarithms of these 8
//! (PD types) or 10 (torque feedback) numbers.
//!
//! ## Checks (the same for every controller)
//! Every evaluation runs the closed-loop simulation (the real master and emulated drives over
//! the in-process bus) on each training path ([`TRAINING`]). A candidate is rejected when a
//! run faults, diverges (max error > 0.5 rad or non-finite), clamps a torque in more than 1 %
//! of the time — in the bridge (cycles with a joint at its torque limit) or in a drive (drive
//! ticks, summed over the six drives, in which a drive's own loop was clamped to the torque
//! limit or its current to the peak current: `sp`'s torque loop, `pd-drive`'s position loop) —
//! or leaves a residual error > 10 mrad or a torque ripple > 5 N·m in the 0.5 s after the stop.
//! The score is the mean RMS link tracking error over the training paths. A candidate counts
//! only if it also passes with every loop's bandwidth raised 20 % (the margin run, an
//! evaluation of its own, made only for a candidate that would be the new best).
//!
//! ## Search (the same budget for every controller: [`DEFAULT_BUDGET`] evaluations)
//! 1. A coarse grid, all joints at one ω: ω ∈ 10·1.7^i (i = 0..7, 10–410 rad/s) ×
//!    ζ ∈ {0.2, 0.45}, the integral ratio at 0.1, Kτ and the Dτ factor at their start values
//!    (16 points). If none passes, the grid is run again with those three ÷ 4 (up to three
//!    times: a torque loop over the bus can chatter on the noisy τ̇ at any bandwidth).
//! 2. Coordinate descent in log-gain space from the grid's best: each coordinate in turn is
//!    moved by its step in its last good direction, then the other; a move is kept when it
//!    lowers the score by more than 0.2 % and passes the margin, and then repeated with the
//!    step grown ×1.5 until it stops paying (a line search); two failed directions halve the
//!    step. Sweeps repeat until every step is below 2 % or the budget is spent. No grid bounds: a coordinate can go as
//!    far as its moves keep passing (hard limits, named if reached: ω 1–3000 rad/s,
//!    ζ 0.02–3, integral ratio 1e-4–2, Kτ 0.001–100, Dτ factor 0.01–10).
//! 3. The bracket: `3 × dims` evaluations are kept back so that every coordinate of the
//!    winner has an evaluated neighbour on both sides (×/÷ 1.1 if the descent left none within
//!    ×1.3). While more than `2 × dims` remain, a better neighbour (with its margin run)
//!    becomes the winner and is bracketed in turn; the final bracket only scores (no margin
//!    run, the winner stays), and a neighbour better there is reported as such: the descent
//!    had not converged along that coordinate within the budget.
//!    What that neighbour is — a worse score (the optimum is interior) or a rejection (the
//!    physical limit that stops it: saturation, margin, ripple) — is reported per coordinate.
//!
//! The winner is then run on the held-out paths ([`HELD_OUT`]: another radius, plane, speed),
//! which the search never saw; those are the figures to compare controllers by.

use super::sim::{build_path, simulate, PathKind, SimOptions, SimReport};
use crate::config::Config;
use crate::control::{ControlConfig, ControllerKind, PdGains, SpGains};
use crate::model::Dynamics;
use serde::Serialize;
use std::collections::HashMap;

/// The paths the search scores on.
pub const TRAINING: [PathKind; 2] = [PathKind::Circle, PathKind::Sine];
/// The paths the winner is reported on (never seen by the search).
pub const HELD_OUT: [PathKind; 2] = [PathKind::CircleB, PathKind::SineB];
/// Evaluations per search (one evaluation: one gain set on every training path).
pub const DEFAULT_BUDGET: usize = 150;
/// Bandwidth factor of the margin run.
pub const MARGIN: f64 = 1.2;
/// A move is kept when it lowers the score by more than this fraction.
const MIN_GAIN: f64 = 2e-3;

/// One point of the search (the numbers the gains are made from).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Point {
    /// Per-joint bandwidth, rad/s.
    pub omega: [f64; 6],
    /// Damping ratio.
    pub zeta: f64,
    /// Integral action: ki_j = ratio·kp_j·ω_j (an integral time of 1/(ratio·ω_j)).
    pub ki_ratio: f64,
    /// Torque feedback gain (0 when not applicable).
    pub k_tau: f64,
    /// Dτ as a fraction of the fast-mode damping value (0 when not applicable).
    pub d_tau_factor: f64,
}

/// Which stage of the search an evaluation belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// The coarse grid.
    Grid,
    /// Coordinate descent.
    Descent,
    /// The winner's neighbours.
    Bracket,
    /// The +20 % bandwidth run of a would-be best.
    Margin,
}

/// Outcome of one evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct Candidate {
    /// Geometric mean of the per-joint bandwidths, rad/s.
    pub omega: f64,
    /// Damping ratio.
    pub zeta: f64,
    /// Torque feedback gain (0 when not applicable).
    pub k_tau: f64,
    /// Dτ factor (0 when not applicable).
    pub d_tau_factor: f64,
    /// The full point.
    pub point: Point,
    /// The stage of the search that proposed this point.
    pub stage: Stage,
    /// Mean RMS tracking error over the training paths, rad (∞ if rejected).
    pub score: f64,
    /// Why it was rejected, if it was.
    pub rejected: Option<String>,
}

/// Where the winner sits along one coordinate.
#[derive(Debug, Clone, Serialize)]
pub struct Bound {
    /// Coordinate (`omega1` … `omega6`, `zeta`, `ki_ratio`, `k_tau`, `d_tau_factor`).
    pub name: String,
    /// The winner's value.
    pub value: f64,
    /// Lowest and highest value evaluated along this coordinate (any point).
    pub range: [f64; 2],
    /// The nearest evaluated neighbour below, differing in this coordinate only: its value
    /// and what it was ("worse 4.1e-4 rad" or the rejection), or "not evaluated".
    pub below: String,
    /// The same above.
    pub above: String,
    /// True when a neighbour on either side was rejected (a limit, named in below/above)
    /// rather than scoring worse.
    pub limited: bool,
}

/// What the search found.
#[derive(Debug, Clone, Serialize)]
pub struct TuneReport {
    /// Controller tuned.
    pub controller: String,
    /// Evaluation budget.
    pub budget: usize,
    /// Evaluations used (closed-loop runs / training paths; cached repeats are free).
    pub evaluations: usize,
    /// Best candidate (with margin).
    pub best: Option<Candidate>,
    /// Per coordinate, where the winner sits.
    pub bounds: Vec<Bound>,
    /// Winner's RMS per training path, rad.
    pub training_rms_rad: Vec<f64>,
    /// Winner's RMS per held-out path, rad (or why it failed there).
    pub held_out_rms_rad: Option<Result<Vec<f64>, String>>,
    /// Every evaluation.
    pub tried: Vec<Candidate>,
    /// Gains of the best candidate.
    #[serde(skip)]
    pub gains: Option<ControlConfig>,
}

/// True for the controllers with a torque-feedback loop (Kτ, Dτ searched).
pub fn has_torque_feedback(kind: ControllerKind) -> bool {
    matches!(
        kind,
        ControllerKind::Sp | ControllerKind::SpCentral | ControllerKind::SpDrive
    )
}

/// Number of search coordinates.
pub fn dims(kind: ControllerKind) -> usize {
    if has_torque_feedback(kind) {
        10
    } else {
        8
    }
}

const NAMES: [&str; 10] = [
    "omega1",
    "omega2",
    "omega3",
    "omega4",
    "omega5",
    "omega6",
    "zeta",
    "ki_ratio",
    "k_tau",
    "d_tau_factor",
];
/// Hard limits per coordinate (not the search's bounds: a safety net, named when reached).
const LIMITS: [[f64; 2]; 10] = [
    [1.0, 3000.0],
    [1.0, 3000.0],
    [1.0, 3000.0],
    [1.0, 3000.0],
    [1.0, 3000.0],
    [1.0, 3000.0],
    [0.02, 3.0],
    [1e-4, 2.0],
    [1e-3, 100.0],
    [0.01, 10.0],
];

/// Start value of the integral ratio (integral time 1/(0.1·ω)).
const KI_START: f64 = 0.1;

/// Start values of Kτ and the Dτ factor.
fn torque_start(kind: ControllerKind) -> (f64, f64) {
    match kind {
        ControllerKind::SpCentral => (0.1, 0.3),
        k if has_torque_feedback(k) => (1.0, 0.5),
        _ => (0.0, 0.0),
    }
}

impl Point {
    fn to_x(self, kind: ControllerKind) -> Vec<f64> {
        let mut x: Vec<f64> = self.omega.iter().map(|w| w.ln()).collect();
        x.push(self.zeta.ln());
        x.push(self.ki_ratio.ln());
        if has_torque_feedback(kind) {
            x.push(self.k_tau.ln());
            x.push(self.d_tau_factor.ln());
        }
        x
    }

    fn from_x(x: &[f64]) -> Self {
        Self {
            omega: std::array::from_fn(|j| x[j].exp()),
            zeta: x[6].exp(),
            ki_ratio: x[7].exp(),
            k_tau: x.get(8).map_or(0.0, |v| v.exp()),
            d_tau_factor: x.get(9).map_or(0.0, |v| v.exp()),
        }
    }

    /// Geometric mean of the bandwidths.
    pub fn mean_omega(&self) -> f64 {
        (self.omega.iter().map(|w| w.ln()).sum::<f64>() / 6.0).exp()
    }
}

/// The link inertias M_jj at the start of the first training path and the reflected rotor
/// inertias B_j: what the search's parametrisation scales the gains by.
pub fn start_inertias(cfg: &Config) -> ([f64; 6], [f64; 6]) {
    let q0 = build_path(cfg, TRAINING[0])
        .map(|p| p.sample(0.0).q)
        .unwrap_or(crate::control::trajectory::COMFORTABLE_POSE);
    let m = Dynamics::from_config(cfg).mass_matrix(&q0);
    (
        std::array::from_fn(|j| m[(j, j)]),
        std::array::from_fn(|j| cfg.joints[j].reflected_inertia()),
    )
}

/// The gains of one point, written into a copy of `base`.
pub fn candidate_gains(
    cfg: &Config,
    base: &ControlConfig,
    kind: ControllerKind,
    p: &Point,
) -> ControlConfig {
    let (m, b) = start_inertias(cfg);
    let mut g = base.clone();
    let pd = |scale_b: f64| PdGains {
        kp: std::array::from_fn(|j| (m[j] + b[j] * scale_b) * p.omega[j] * p.omega[j]),
        kd: std::array::from_fn(|j| 2.0 * p.zeta * (m[j] + b[j] * scale_b) * p.omega[j]),
        ki: std::array::from_fn(|j| {
            p.ki_ratio * (m[j] + b[j] * scale_b) * p.omega[j] * p.omega[j] * p.omega[j]
        }),
    };
    let sp = |kt: f64, scale_b: f64| {
        let pp = pd(scale_b);
        SpGains {
            kp: pp.kp,
            kd: pp.kd,
            ki: pp.ki,
            k_tau: [kt; 6],
            d_tau: std::array::from_fn(|j| {
                let k = cfg.joints[j].stiffness;
                let wt = (k * (1.0 + kt) / b[j]).sqrt();
                p.d_tau_factor * 2.0 * 0.7 * wt * b[j] / k
            }),
            feed_forward: false,
        }
    };
    let s = 1.0 / (1.0 + p.k_tau);
    match kind {
        ControllerKind::Pd => g.pd = pd(1.0),
        ControllerKind::PdMotor => g.pd_motor = pd(1.0),
        ControllerKind::PdDrive => g.pd_drive = pd(1.0),
        ControllerKind::Sp => g.sp = sp(p.k_tau, s),
        ControllerKind::SpCentral => g.sp_central = sp(p.k_tau, s),
        ControllerKind::SpDrive => g.sp_drive = sp(p.k_tau, s),
    }
    g
}

/// The checks of the module docs on one run; Ok(RMS) or the rejection.
pub fn check(r: &SimReport) -> Result<f64, String> {
    let m = &r.metrics;
    if let Some(f) = &r.fault {
        return Err(format!("fault: {f}"));
    }
    if r.incomplete {
        return Err("never reached the path".into());
    }
    if !(m.max_tracking_error_rad.is_finite() && m.max_tracking_error_rad < 0.5) {
        return Err(format!(
            "diverged: max error {:.3e} rad",
            m.max_tracking_error_rad
        ));
    }
    if r.saturated_cycles as f64 > 0.01 * r.cycles as f64 {
        return Err(format!(
            "bridge torque saturated in {} of {} cycles",
            r.saturated_cycles, r.cycles
        ));
    }
    if r.drive_saturated_ticks as f64 > 0.01 * r.drive_ticks as f64 {
        return Err(format!(
            "drive torque saturated in {} of {} ticks",
            r.drive_saturated_ticks, r.drive_ticks
        ));
    }
    if m.residual_error_rad.is_nan() || m.residual_error_rad >= 1e-2 {
        return Err(format!("residual error {:.3e} rad", m.residual_error_rad));
    }
    if m.residual_torque_ripple_nm.is_nan() || m.residual_torque_ripple_nm >= 5.0 {
        return Err(format!(
            "residual ripple {:.3e} N*m",
            m.residual_torque_ripple_nm
        ));
    }
    Ok(m.rms_tracking_error_rad)
}

/// Limits and settings of one search.
#[derive(Debug, Clone, Default)]
pub struct TuneOptions {
    /// Evaluation budget (`None`: [`DEFAULT_BUDGET`]).
    pub budget: Option<usize>,
    /// Options every run starts from (noise, payload…); controller, path and gains are set per
    /// run. `None`: [`SimOptions::new`]'s defaults.
    pub sim: Option<SimOptions>,
}

impl TuneOptions {
    /// The budget in use.
    pub fn budget(&self) -> usize {
        self.budget.unwrap_or(DEFAULT_BUDGET)
    }

    fn sim_options(&self, kind: ControllerKind, path: PathKind) -> SimOptions {
        let mut o = self
            .sim
            .clone()
            .unwrap_or_else(|| SimOptions::new(kind, path));
        o.controller = kind;
        o.path = path;
        // Candidates are judged by the tuner's own bounds (divergence, saturation, residual),
        // not by the supervision: the search, its gains and their figures are what they were
        // before the supervisor existed (a trip is logged, not acted on).
        o.observe_supervision = true;
        o
    }
}

/// Runs `paths` with `gains`; Ok(RMS per path) or the first rejection.
pub fn evaluate_on(
    cfg: &Config,
    kind: ControllerKind,
    gains: &ControlConfig,
    paths: &[PathKind],
    opts: &TuneOptions,
) -> Result<Vec<f64>, String> {
    let mut out = Vec::new();
    for &path in paths {
        let mut o = opts.sim_options(kind, path);
        o.gains = Some(gains.clone());
        let r = simulate(cfg, &o)?;
        out.push(check(&r).map_err(|e| format!("{path:?}: {e}"))?);
    }
    Ok(out)
}

/// Runs the training paths with `gains`; Ok(mean RMS) or the first rejection.
pub fn evaluate(cfg: &Config, kind: ControllerKind, gains: &ControlConfig) -> Result<f64, String> {
    evaluate_on(cfg, kind, gains, &TRAINING, &TuneOptions::default())
        .map(|v| v.iter().sum::<f64>() / v.len() as f64)
}

/// How far the search is, reported after every evaluation.
#[derive(Debug, Clone, Copy)]
pub struct TuneProgress<'a> {
    /// Evaluations finished, this one included.
    pub done: usize,
    /// The budget.
    pub total: usize,
    /// The evaluation just finished.
    pub candidate: &'a Candidate,
    /// The best candidate so far that passed with the margin.
    pub best: Option<&'a Candidate>,
}

/// The grid of the module docs, in search order (low ω first): points.
pub fn grid(kind: ControllerKind) -> Vec<Point> {
    let (kt, df) = torque_start(kind);
    let mut v = Vec::new();
    for zeta in [0.2, 0.45] {
        for i in 0..8 {
            let w = 10.0 * 1.7f64.powi(i);
            v.push(Point {
                omega: [w; 6],
                zeta,
                ki_ratio: KI_START,
                k_tau: kt,
                d_tau_factor: df,
            });
        }
    }
    v
}

#[derive(Debug, Clone)]
enum Verdict {
    Best(f64),
    Worse(f64),
    Rejected(String),
    /// Scored better than the winner in the final bracket, where no margin run is made.
    Unconfirmed(f64),
}

enum Probe {
    Better,
    NotBetter,
    Budget,
}

struct Search<'a, F: FnMut(&TuneProgress<'_>)> {
    cfg: &'a Config,
    kind: ControllerKind,
    opts: &'a TuneOptions,
    budget: usize,
    cache: HashMap<Vec<i64>, Verdict>,
    tried: Vec<Candidate>,
    best: Option<(Vec<f64>, Candidate, ControlConfig)>,
    progress: F,
}

fn key(x: &[f64]) -> Vec<i64> {
    x.iter().map(|v| (v * 1e4).round() as i64).collect()
}

impl<F: FnMut(&TuneProgress<'_>)> Search<'_, F> {
    fn run(&mut self, g: &ControlConfig, p: Point, stage: Stage) -> (Result<f64, String>, usize) {
        let r = evaluate_on(self.cfg, self.kind, g, &TRAINING, self.opts)
            .map(|v| v.iter().sum::<f64>() / v.len() as f64);
        let c = Candidate {
            omega: p.mean_omega(),
            zeta: p.zeta,
            k_tau: p.k_tau,
            d_tau_factor: p.d_tau_factor,
            point: p,
            stage,
            score: *r.as_ref().unwrap_or(&f64::INFINITY),
            rejected: r.as_ref().err().cloned(),
        };
        self.tried.push(c);
        let i = self.tried.len() - 1;
        (self.progress)(&TuneProgress {
            done: self.tried.len(),
            total: self.budget,
            candidate: &self.tried[i],
            best: self.best.as_ref().map(|b| &b.1),
        });
        (r, i)
    }

    fn best_score(&self) -> f64 {
        self.best.as_ref().map_or(f64::INFINITY, |b| b.1.score)
    }

    fn probe(&mut self, x: &[f64], stage: Stage) -> Probe {
        let k = key(x);
        if let Some(v) = self.cache.get(&k) {
            return match v {
                Verdict::Best(s) if *s < self.best_score() * (1.0 - MIN_GAIN) => Probe::Better,
                _ => Probe::NotBetter,
            };
        }
        if self.tried.len() >= self.budget {
            return Probe::Budget;
        }
        let p = Point::from_x(x);
        let g = candidate_gains(self.cfg, &self.cfg.control, self.kind, &p);
        let (r, i) = self.run(&g, p, stage);
        let verdict = match r {
            Err(e) => Verdict::Rejected(e),
            Ok(s) if s < self.best_score() * (1.0 - MIN_GAIN) => {
                if self.tried.len() >= self.budget {
                    self.tried[i].rejected = Some("budget spent before its margin run".into());
                    return Probe::Budget;
                }
                let (m, _) = self.run(&g.bandwidth_scaled(MARGIN), p, Stage::Margin);
                match m {
                    Ok(_) => {
                        self.best = Some((x.to_vec(), self.tried[i].clone(), g));
                        Verdict::Best(s)
                    }
                    Err(e) => {
                        self.tried[i].score = f64::INFINITY;
                        let why = format!("no 20 % margin: {e}");
                        self.tried[i].rejected = Some(why.clone());
                        Verdict::Rejected(why)
                    }
                }
            }
            Ok(s) => Verdict::Worse(s),
        };
        let better = matches!(verdict, Verdict::Best(_));
        self.cache.insert(k, verdict);
        if better {
            Probe::Better
        } else {
            Probe::NotBetter
        }
    }
}

impl<F: FnMut(&TuneProgress<'_>)> Search<'_, F> {
    /// The final bracket's probe: one evaluation, no margin run, the winner never moves.
    fn probe_score_only(&mut self, x: &[f64]) {
        let k = key(x);
        if self.cache.contains_key(&k) || self.tried.len() >= self.budget {
            return;
        }
        let p = Point::from_x(x);
        let g = candidate_gains(self.cfg, &self.cfg.control, self.kind, &p);
        let (r, _) = self.run(&g, p, Stage::Bracket);
        let v = match r {
            Err(e) => Verdict::Rejected(e),
            Ok(s) if s < self.best_score() * (1.0 - MIN_GAIN) => Verdict::Unconfirmed(s),
            Ok(s) => Verdict::Worse(s),
        };
        self.cache.insert(k, v);
    }
}

fn clamp_x(x: &mut [f64]) {
    for (i, v) in x.iter_mut().enumerate() {
        *v = v.clamp(LIMITS[i][0].ln(), LIMITS[i][1].ln());
    }
}

/// The search of the module docs. `progress` is called after each evaluation; the search
/// itself prints nothing (the command decides how to show it).
pub fn tune(
    cfg: &Config,
    kind: ControllerKind,
    progress: impl FnMut(&TuneProgress<'_>),
) -> TuneReport {
    tune_with(cfg, kind, &TuneOptions::default(), progress)
}

/// [`tune`] with options.
pub fn tune_with(
    cfg: &Config,
    kind: ControllerKind,
    opts: &TuneOptions,
    progress: impl FnMut(&TuneProgress<'_>),
) -> TuneReport {
    let n = dims(kind);
    let budget = opts.budget();
    let mut s = Search {
        cfg,
        kind,
        opts,
        budget,
        cache: HashMap::new(),
        tried: Vec::new(),
        best: None,
        progress,
    };
    // 1. Grid; if no point passes, again with the extra loops' start values ÷ 4 (at most
    // three times).
    let mut out_of_budget = false;
    'grids: for round in 0..4 {
        let shrink = 0.25f64.powi(round);
        for mut p in grid(kind) {
            p.ki_ratio *= shrink;
            p.k_tau *= shrink;
            p.d_tau_factor *= shrink;
            if let Probe::Budget = s.probe(&p.to_x(kind), Stage::Grid) {
                out_of_budget = true;
                break 'grids;
            }
        }
        if s.best.is_some() {
            break;
        }
    }
    // 2. Coordinate descent, keeping 2n evaluations for the bracket.
    let reserve = 3 * n;
    let min_step = 1.02f64.ln();
    let mut step: Vec<f64> = (0..n)
        .map(|i| match i {
            0..=5 => 1.3f64.ln(),
            6 => 1.5f64.ln(),
            7 => 3.0f64.ln(),
            8 => 2.0f64.ln(),
            _ => 1.7f64.ln(),
        })
        .collect();
    let mut dir = vec![1.0; n];
    'descent: while !out_of_budget && s.best.is_some() {
        let mut active = false;
        for i in 0..n {
            if step[i] < min_step {
                continue;
            }
            active = true;
            if s.tried.len() + reserve >= budget {
                break 'descent;
            }
            // Line search along coordinate i: keep going while it pays, growing the step.
            let mut moved = false;
            for d in [dir[i], -dir[i]] {
                loop {
                    if s.tried.len() + reserve >= budget {
                        break 'descent;
                    }
                    let x0 = s.best.as_ref().expect("checked").0.clone();
                    let mut x = x0.clone();
                    x[i] += d * step[i];
                    clamp_x(&mut x);
                    if key(&x) == key(&x0) {
                        break;
                    }
                    match s.probe(&x, Stage::Descent) {
                        Probe::Better => {
                            dir[i] = d;
                            step[i] = (step[i] * 1.5).min(1.0);
                            moved = true;
                        }
                        Probe::Budget => break 'descent,
                        Probe::NotBetter => break,
                    }
                }
                if moved {
                    break;
                }
            }
            if !moved {
                step[i] *= 0.5;
            }
        }
        if !active {
            break;
        }
    }
    // 3. Bracket: every coordinate of the winner gets a neighbour on both sides, and the
    // report says what each is.
    let mut bounds = Vec::new();
    if s.best.is_some() {
        // While more than the final bracket's 2n evaluations remain, a better neighbour becomes
        // the winner and is bracketed in turn; the final bracket never moves it.
        loop {
            let x0 = s.best.as_ref().expect("some").0.clone();
            let mut moved = false;
            let missing: Vec<(usize, f64)> = (0..n)
                .flat_map(|i| [(i, -1.0), (i, 1.0)])
                .filter(|&(i, d)| neighbour(&s, &x0, i, d, 1.3f64.ln()).is_none())
                .collect();
            let final_pass = budget.saturating_sub(s.tried.len()) <= 2 * n;
            for (i, d) in missing {
                let mut x = x0.clone();
                x[i] += d * 1.1f64.ln();
                clamp_x(&mut x);
                if key(&x) == key(&x0) {
                    continue;
                }
                if final_pass {
                    s.probe_score_only(&x);
                } else if let Probe::Better = s.probe(&x, Stage::Bracket) {
                    moved = true;
                    break;
                }
            }
            if !moved || s.tried.len() >= budget {
                break;
            }
        }
        let x0 = s.best.as_ref().expect("some").0.clone();
        for i in 0..n {
            let side = |d: f64| -> (String, bool) {
                let at_limit = if d < 0.0 {
                    x0[i] <= LIMITS[i][0].ln() + 1e-9
                } else {
                    x0[i] >= LIMITS[i][1].ln() - 1e-9
                };
                if at_limit {
                    return (format!("at the hard limit {:.4}", x0[i].exp()), true);
                }
                match neighbour(&s, &x0, i, d, f64::INFINITY) {
                    None => ("not evaluated".into(), false),
                    Some((v, Verdict::Rejected(e))) => (format!("{v:.4}: rejected: {e}"), true),
                    Some((v, Verdict::Worse(sc) | Verdict::Best(sc))) => {
                        (format!("{v:.4}: worse, {sc:.4e} rad"), false)
                    }
                    Some((v, Verdict::Unconfirmed(sc))) => (
                        format!(
                            "{v:.4}: better, {sc:.4e} rad, margin not run (the budget's \
                             final bracket): the descent had not converged here"
                        ),
                        false,
                    ),
                }
            };
            let (below, lb) = side(-1.0);
            let (above, la) = side(1.0);
            let along: Vec<f64> = s
                .tried
                .iter()
                .map(|c| c.point.to_x(kind)[i].exp())
                .collect();
            bounds.push(Bound {
                name: NAMES[i].to_string(),
                value: x0[i].exp(),
                range: [
                    along.iter().copied().fold(f64::INFINITY, f64::min),
                    along.iter().copied().fold(0.0, f64::max),
                ],
                below,
                above,
                limited: lb || la,
            });
        }
    }
    let evaluations = s.tried.len();
    let best = s.best.take();
    let (training, held_out) = match &best {
        Some((_, _, g)) => (
            evaluate_on(cfg, kind, g, &TRAINING, opts).unwrap_or_default(),
            Some(evaluate_on(cfg, kind, g, &HELD_OUT, opts)),
        ),
        None => (Vec::new(), None),
    };
    TuneReport {
        controller: kind.name().to_string(),
        budget,
        evaluations,
        best: best.as_ref().map(|b| b.1.clone()),
        bounds,
        training_rms_rad: training,
        held_out_rms_rad: held_out,
        tried: s.tried,
        gains: best.map(|b| b.2),
    }
}

/// The nearest evaluated point from `x0` along coordinate `i` in direction `d` (the others
/// equal), within `within` in log units: its value and verdict.
fn neighbour<F: FnMut(&TuneProgress<'_>)>(
    s: &Search<'_, F>,
    x0: &[f64],
    i: usize,
    d: f64,
    within: f64,
) -> Option<(f64, Verdict)> {
    let k0 = key(x0);
    let mut best: Option<(i64, Verdict)> = None;
    for (k, v) in &s.cache {
        if k.len() != k0.len() || (0..k.len()).any(|j| j != i && k[j] != k0[j]) {
            continue;
        }
        let delta = (k[i] - k0[i]) as f64 * d;
        if delta <= 0.0 || delta * 1e-4 > within + 1e-9 {
            continue;
        }
        if best
            .as_ref()
            .is_none_or(|b| (b.0 - k0[i]).abs() > (k[i] - k0[i]).abs())
        {
            best = Some((k[i], v.clone()));
        }
    }
    best.map(|(k, v)| ((k as f64 * 1e-4).exp(), v))
}

/// Writes `gains` as the `[control]` table of a config file, replacing any existing one and
/// keeping everything else (comments included).
pub fn write_control_table(path: &std::path::Path, gains: &ControlConfig) -> Result<(), String> {
    let text =
        std::fs::read_to_string(path).map_err(|e| format!("reading {}: {e}", path.display()))?;
    let mut kept = Vec::new();
    let mut in_control = false;
    for line in text.lines() {
        let t = line.trim_start();
        if t.starts_with('[') {
            let name = t.trim_start_matches('[').trim_start_matches('[');
            in_control = name.starts_with("control]") || name.starts_with("control.");
        }
        if !in_control {
            kept.push(line);
        }
    }
    while kept
        .last()
        .is_some_and(|l| l.trim().is_empty() || l.starts_with("# Controller gains"))
    {
        kept.pop();
    }
    #[derive(Serialize)]
    struct Wrap<'a> {
        control: &'a ControlConfig,
    }
    let table = toml::to_string(&Wrap { control: gains }).map_err(|e| e.to_string())?;
    let out = format!(
        "{}\n\n# Controller gains: found by `urcan tune --controller NAME --write FILE` (see src/harness/tune.rs).\n{table}",
        kept.join("\n")
    );
    // Refuse to write something the loader would reject.
    Config::from_toml_str(&out, &path.display().to_string()).map_err(|e| e.to_string())?;
    std::fs::write(path, out).map_err(|e| format!("writing {}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_is_the_same_size_for_every_controller() {
        for k in ControllerKind::ALL {
            let g = grid(k);
            assert_eq!(g.len(), 16, "{k:?}");
            assert!((g[0].omega[0] - 10.0).abs() < 1e-9);
            assert!((g[7].omega[0] - 410.34).abs() < 0.01);
        }
    }

    #[test]
    fn points_round_trip_through_log_coordinates() {
        for k in ControllerKind::ALL {
            let p = Point {
                omega: [10.0, 20.0, 30.0, 40.0, 50.0, 60.0],
                zeta: 0.3,
                ki_ratio: 0.05,
                k_tau: if has_torque_feedback(k) { 2.0 } else { 0.0 },
                d_tau_factor: if has_torque_feedback(k) { 0.4 } else { 0.0 },
            };
            let x = p.to_x(k);
            assert_eq!(x.len(), dims(k));
            let q = Point::from_x(&x);
            for j in 0..6 {
                assert!((q.omega[j] - p.omega[j]).abs() < 1e-9);
            }
            assert!((q.k_tau - p.k_tau).abs() < 1e-9 && (q.zeta - p.zeta).abs() < 1e-12);
        }
    }
}
