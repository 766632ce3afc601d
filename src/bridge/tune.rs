//! `urcan tune`: one documented gain search, the same for every controller.
//!
//! ## Procedure
//! 1. Each controller's outer loop is parametrised by a bandwidth ω and a damping ratio ζ on the
//!    inertia the loop sees at the start pose: kp_j = I_j·ω², kd_j = 2ζ·I_j·ω with
//!    I_j = M_jj(q0) + B_j (rigid link plus reflected rotor), and for `sp` I_j = M_jj + B_j/(1+Kτ)
//!    (torque feedback divides the rotor inertia the slow model sees by 1 + Kτ).
//! 2. Controllers with torque feedback also search Kτ and Dτ, the latter as a fraction
//!    {0.3, 1} of the value that damps the fast (torque) mode with the link held to
//!    ζτ = 0.7: ωτ² = K(1+Kτ)/B, Dτ = 2·0.7·ωτ·B/K (over the bus, with a period of delay and a
//!    filtered τ̇, the full value can destabilise; inside the drive it rarely does).
//! 3. Every candidate runs the closed-loop simulation (the real master and emulated drives over
//!    the in-process bus) on the circle and on the sine. A candidate is rejected when a run
//!    faults, diverges (max error > 0.5 rad or non-finite), saturates a joint's torque in more
//!    than 1 % of the cycles (a limit cycle), or leaves a residual error > 10 mrad or a torque
//!    ripple > 5 N·m in the 0.5 s after the stop.
//! 4. The score is the mean RMS link tracking error of the two paths. A candidate is kept only if
//!    it also passes step 3 with every loop's bandwidth raised 20 % (the stability margin).
//! 5. The grid: ω from 10 to 226 rad/s in 10 geometric steps of √2, ζ ∈ {0.15, 0.3, 0.5}
//!    (link-side velocity is a differenced, delayed signal, so the useful damping is low),
//!    Kτ ∈ {1, 4} (`sp`, in the drive) or {0.05, 0.25} (`sp-central`, over the bus). Same grid,
//!    same checks, for all; 30 candidates per PD-type controller, 120 per torque-feedback one.
//!    (The grid stopped at 80 rad/s until 2026-12-14, where `sp` and `pd-drive` both won: an
//!    optimum on the edge of a search is not an optimum.)

use super::sim::{build_path, simulate, PathKind, SimOptions, SimReport};
use crate::config::Config;
use crate::control::{ControlConfig, ControllerKind, PdGains, SpGains};
use crate::model::Dynamics;
use serde::Serialize;

/// Outcome of one candidate.
#[derive(Debug, Clone, Serialize)]
pub struct Candidate {
    /// Bandwidth, rad/s.
    pub omega: f64,
    /// Damping ratio.
    pub zeta: f64,
    /// Torque feedback gain (0 when not applicable).
    pub k_tau: f64,
    /// Dτ as a fraction of the fast-mode damping value (0 when not applicable).
    pub d_tau_factor: f64,
    /// Mean RMS tracking error over both paths, rad (∞ if rejected).
    pub score: f64,
    /// Why it was rejected, if it was.
    pub rejected: Option<String>,
}

/// What the search found.
#[derive(Debug, Clone, Serialize)]
pub struct TuneReport {
    /// Controller tuned.
    pub controller: String,
    /// Best candidate (with margin).
    pub best: Option<Candidate>,
    /// Candidates in the full grid (`tried` has fewer when a budget stopped the search).
    pub grid_size: usize,
    /// Every candidate tried.
    pub tried: Vec<Candidate>,
    /// Gains of the best candidate.
    #[serde(skip)]
    pub gains: Option<ControlConfig>,
}

fn inertias(cfg: &Config) -> ([f64; 6], [f64; 6]) {
    let q0 = build_path(cfg, PathKind::Circle)
        .map(|p| p.sample(0.0).q)
        .unwrap_or(crate::control::trajectory::COMFORTABLE_POSE);
    let m = Dynamics::from_config(cfg).mass_matrix(&q0);
    (
        std::array::from_fn(|j| m[(j, j)]),
        std::array::from_fn(|j| cfg.joints[j].reflected_inertia()),
    )
}

/// The gains of one grid point, written into a copy of `base`.
pub fn candidate_gains(
    cfg: &Config,
    base: &ControlConfig,
    kind: ControllerKind,
    omega: f64,
    zeta: f64,
    k_tau: f64,
    d_tau_factor: f64,
) -> ControlConfig {
    let (m, b) = inertias(cfg);
    let mut g = base.clone();
    let pd = |scale_b: f64| PdGains {
        kp: std::array::from_fn(|j| (m[j] + b[j] * scale_b) * omega * omega),
        kd: std::array::from_fn(|j| 2.0 * zeta * (m[j] + b[j] * scale_b) * omega),
    };
    let sp = |kt: f64, scale_b: f64| {
        let p = pd(scale_b);
        SpGains {
            kp: p.kp,
            kd: p.kd,
            k_tau: [kt; 6],
            d_tau: std::array::from_fn(|j| {
                let k = cfg.joints[j].stiffness;
                let wt = (k * (1.0 + kt) / b[j]).sqrt();
                d_tau_factor * 2.0 * 0.7 * wt * b[j] / k
            }),
            feed_forward: false,
        }
    };
    match kind {
        ControllerKind::Pd => g.pd = pd(1.0),
        ControllerKind::PdMotor => g.pd_motor = pd(1.0),
        ControllerKind::PdDrive => g.pd_drive = pd(1.0),
        ControllerKind::Sp => g.sp = sp(k_tau, 1.0 / (1.0 + k_tau)),
        ControllerKind::SpCentral => g.sp_central = sp(k_tau, 1.0 / (1.0 + k_tau)),
    }
    g
}

fn check(r: &SimReport) -> Result<f64, String> {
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
            "torque saturated in {} of {} cycles",
            r.saturated_cycles, r.cycles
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

/// Runs both paths with `gains`; Ok(mean RMS) or the first rejection.
pub fn evaluate(cfg: &Config, kind: ControllerKind, gains: &ControlConfig) -> Result<f64, String> {
    let mut sum = 0.0;
    for path in [PathKind::Circle, PathKind::Sine] {
        let mut o = SimOptions::new(kind, path);
        o.gains = Some(gains.clone());
        let r = simulate(cfg, &o)?;
        sum += check(&r).map_err(|e| format!("{path:?}: {e}"))?;
    }
    Ok(sum / 2.0)
}

/// How far the search is, reported after every candidate.
#[derive(Debug, Clone, Copy)]
pub struct TuneProgress<'a> {
    /// Candidates finished, this one included.
    pub done: usize,
    /// Candidates the search will try in all (the grid, or the budget if smaller).
    pub total: usize,
    /// The candidate just finished.
    pub candidate: &'a Candidate,
    /// The best candidate so far that passed with the margin.
    pub best: Option<&'a Candidate>,
}

/// Limits of one search.
#[derive(Debug, Clone, Copy, Default)]
pub struct TuneOptions {
    /// Stop after this many candidates (the grid's first ones, in its order: low ω first).
    /// For a quick look at a controller; the best of a partial search is not the search's.
    pub budget: Option<usize>,
}

/// The grid of the module docs, in search order: (Kτ, Dτ factor, ζ, ω).
pub fn grid(kind: ControllerKind) -> Vec<(f64, f64, f64, f64)> {
    let omegas: Vec<f64> = (0..10)
        .map(|i| 10.0 * (8.0f64).powf(i as f64 / 6.0))
        .collect();
    let zetas = [0.15, 0.3, 0.5];
    let (ktaus, dfs): (Vec<f64>, Vec<f64>) = match kind {
        ControllerKind::Sp => (vec![1.0, 4.0], vec![0.3, 1.0]),
        ControllerKind::SpCentral => (vec![0.05, 0.25], vec![0.3, 1.0]),
        _ => (vec![0.0], vec![0.0]),
    };
    ktaus
        .iter()
        .flat_map(|&kt| dfs.iter().map(move |&df| (kt, df)))
        .flat_map(|(kt, df)| zetas.iter().map(move |&z| (kt, df, z)))
        .flat_map(|(kt, df, z)| omegas.iter().map(move |&w| (kt, df, z, w)))
        .collect()
}

/// The search of the module docs. `progress` is called after each candidate; the search itself
/// prints nothing (the command decides how to show it).
pub fn tune(
    cfg: &Config,
    kind: ControllerKind,
    progress: impl FnMut(&TuneProgress<'_>),
) -> TuneReport {
    tune_with(cfg, kind, &TuneOptions::default(), progress)
}

/// [`tune`] with limits.
pub fn tune_with(
    cfg: &Config,
    kind: ControllerKind,
    opts: &TuneOptions,
    mut progress: impl FnMut(&TuneProgress<'_>),
) -> TuneReport {
    let mut grid = grid(kind);
    let grid_size = grid.len();
    if let Some(b) = opts.budget {
        grid.truncate(b);
    }
    let total = grid.len();
    let mut tried = Vec::new();
    let mut best: Option<(Candidate, ControlConfig)> = None;
    for (kt, df, z, w) in grid {
        let g = candidate_gains(cfg, &cfg.control, kind, w, z, kt, df);
        let mut c = Candidate {
            omega: w,
            zeta: z,
            k_tau: kt,
            d_tau_factor: df,
            score: f64::INFINITY,
            rejected: None,
        };
        match evaluate(cfg, kind, &g) {
            Ok(s) => {
                if best.as_ref().is_none_or(|(b, _)| s < b.score) {
                    match evaluate(cfg, kind, &g.bandwidth_scaled(1.2)) {
                        Ok(_) => {
                            c.score = s;
                            best = Some((c.clone(), g));
                        }
                        Err(e) => c.rejected = Some(format!("no 20 % margin: {e}")),
                    }
                } else {
                    c.score = s;
                }
            }
            Err(e) => c.rejected = Some(e),
        }
        tried.push(c);
        progress(&TuneProgress {
            done: tried.len(),
            total,
            candidate: tried.last().expect("just pushed"),
            best: best.as_ref().map(|b| &b.0),
        });
    }
    TuneReport {
        controller: kind.name().to_string(),
        best: best.as_ref().map(|b| b.0.clone()),
        gains: best.map(|b| b.1),
        grid_size,
        tried,
    }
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
        "{}\n\n# Controller gains: found by `urcan tune --controller NAME --write FILE` (see src/bridge/tune.rs).\n{table}",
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
    fn grid_sizes_match_the_module_docs() {
        for k in [
            ControllerKind::Pd,
            ControllerKind::PdMotor,
            ControllerKind::PdDrive,
        ] {
            assert_eq!(grid(k).len(), 30, "{k:?}");
        }
        for k in [ControllerKind::Sp, ControllerKind::SpCentral] {
            assert_eq!(grid(k).len(), 120, "{k:?}");
        }
        let g = grid(ControllerKind::Pd);
        assert!((g[0].3 - 10.0).abs() < 1e-9 && (g[9].3 - 226.27).abs() < 0.01);
    }
}
