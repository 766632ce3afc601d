//! `urcan sim`: one closed-loop run on the virtual clock, JSON or a readable summary, optional plot.

use super::CommandError;
use crate::bridge::budget::Verdict;
use crate::bridge::sim::{simulate, SimOptions, SimReport};
use crate::config::Config;
use std::io::Write;

/// Prints a report for people.
pub fn print_report(r: &SimReport, out: &mut dyn Write) -> std::io::Result<()> {
    writeln!(out, "controller {} on the {:?} path: {} cycles, {:.2} s simulated in {:.2} s wall ({:.1}x real time)",
        r.controller, r.trajectory, r.cycles, r.sim_time_s, r.wall_time_s, r.sim_time_s / r.wall_time_s.max(1e-9))?;
    let m = &r.metrics;
    writeln!(
        out,
        "  RMS link tracking error   {:.3e} rad",
        m.rms_tracking_error_rad
    )?;
    writeln!(
        out,
        "  max link tracking error   {:.3e} rad",
        m.max_tracking_error_rad
    )?;
    writeln!(
        out,
        "  RMS Cartesian error       {:.3e} m",
        m.rms_cartesian_error_m
    )?;
    writeln!(
        out,
        "  residual error (0.5 s)    {:.3e} rad",
        m.residual_error_rad
    )?;
    writeln!(
        out,
        "  residual torque ripple    {:.3e} N*m",
        m.residual_torque_ripple_nm
    )?;
    writeln!(out, "  peak current              {:.2} A", m.peak_current_a)?;
    if let Some(f) = &r.fault {
        writeln!(out, "  FAULT: {f}")?;
    }
    for e in &r.errors {
        writeln!(out, "  error: {e}")?;
    }
    Ok(())
}

/// Opens (creates) an output file before a run, so a bad path fails at once and names itself.
fn check_writable(flag: &str, p: &std::path::Path) -> Result<(), CommandError> {
    std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .open(p)
        .map(|_| ())
        .map_err(|e| CommandError(format!("{flag} {}: {e}", p.display())))
}

/// Runs `urcan sim`.
///
/// Refuses a configuration over the bus budget as `urcan busload` and `urcan run` do (the
/// in-process bus would carry it, a real one could not), checks the output paths first, and
/// prints no metrics for a run that never reached its path.
pub fn run(
    cfg: &Config,
    opts: &SimOptions,
    json: bool,
    plot: Option<&std::path::Path>,
    log: Option<&std::path::Path>,
    out: &mut dyn Write,
) -> Result<SimReport, CommandError> {
    let csp = (opts.controller == crate::control::ControllerKind::PdDrive).then_some(6);
    match crate::bridge::budget::compute(cfg, csp).verdict() {
        Verdict::Refuse(m) => return Err(CommandError(m)),
        Verdict::Warn(m) => tracing::warn!("{m}"),
        Verdict::Ok => {}
    }
    if let Some(p) = plot {
        check_writable("--plot", p)?;
    }
    if let Some(p) = log {
        check_writable("--log", p)?;
    }
    let mut o = opts.clone();
    o.series |= plot.is_some();
    o.record_log |= log.is_some();
    let r = simulate(cfg, &o).map_err(CommandError)?;
    if json {
        writeln!(out, "{}", serde_json::to_string(&r).expect("serialisable"))?;
    } else if !r.incomplete {
        print_report(&r, out)?;
    }
    if let Some(p) = plot {
        crate::commands::plot::tracking_svg(p, &[&r])
            .map_err(|e| CommandError(format!("--plot {}: {e}", p.display())))?;
    }
    if let Some(p) = log {
        std::fs::write(p, r.log.join("\n") + "\n")
            .map_err(|e| CommandError(format!("--log {}: {e}", p.display())))?;
    }
    if r.incomplete {
        let within = match opts.duration_s {
            Some(d) => format!(
                " within --duration {d} s ({:.3} s simulated; boot, SDO configuration and enable take a few tenths of a second: omit --duration or give more)",
                r.sim_time_s
            ),
            None => String::new(),
        };
        return Err(CommandError(format!(
            "the run never reached its path{within}{}",
            r.fault
                .as_deref()
                .map_or(String::new(), |f| format!(": {f}"))
        )));
    }
    Ok(r)
}
