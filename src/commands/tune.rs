//! `urcan tune`: the gain search of `harness::tune`, with its progress shown on stderr (a bar on
//! a terminal, periodic log lines otherwise) and its result on stdout.

use super::CommandError;
use crate::config::Config;
use crate::control::ControllerKind;
use crate::harness::tune::{self, Candidate, TuneOptions, TuneProgress, TuneReport};
use crate::progress::{Mode, Progress};
use std::io::Write;
use std::path::Path;
use std::time::Duration;

/// What the bar and the progress lines say about the search so far.
pub(crate) fn progress_message(p: &TuneProgress<'_>) -> String {
    match p.best {
        Some(b) => format!(
            "best {:.3e} rad (omega {:.1}, zeta {:.2})",
            b.score, b.omega, b.zeta
        ),
        None => "no candidate passed yet".to_string(),
    }
}

fn describe(c: &Candidate) -> String {
    format!(
        "{:?} omega {:6.2} [{}] zeta {:.2} ki x{:.4} k_tau {:.3} d_tau x{:.2}: {}",
        c.stage,
        c.omega,
        c.point
            .omega
            .iter()
            .map(|w| format!("{w:.1}"))
            .collect::<Vec<_>>()
            .join(" "),
        c.zeta,
        c.point.ki_ratio,
        c.k_tau,
        c.d_tau_factor,
        c.rejected
            .clone()
            .unwrap_or_else(|| format!("{:.4e} rad", c.score))
    )
}

/// Runs the search for `kind` and reports it; with `write`, merges the winner's gains into that
/// config file's `[control]` table.
pub fn run(
    cfg: &Config,
    kind: ControllerKind,
    opts: &TuneOptions,
    write: Option<&Path>,
    json: bool,
    out: &mut dyn Write,
) -> Result<TuneReport, CommandError> {
    let total = opts.budget();
    if write.is_some() && total != tune::DEFAULT_BUDGET {
        return Err(CommandError(format!(
            "--budget {total} is not the search's budget ({}): its best is not the search's, \
             so it is not written (drop --write or --budget)",
            tune::DEFAULT_BUDGET
        )));
    }
    let mut bar = Progress::new(
        Mode::detect(),
        format!("tune {kind}"),
        total as u64,
        Duration::ZERO,
        Duration::from_secs(10),
    );
    bar.update(0, "first candidate running");
    let r = tune::tune_with(cfg, kind, opts, |p| {
        tracing::debug!("{}/{} {}", p.done, p.total, describe(p.candidate));
        bar.update(p.done as u64, progress_message(p));
    });
    bar.finish(format!(
        "done: {} evaluations, {}",
        r.evaluations,
        r.best.as_ref().map_or_else(
            || "no candidate passed".to_string(),
            |b| format!("best {:.3e} rad", b.score)
        )
    ));
    if json {
        writeln!(out, "{}", serde_json::to_string(&r).expect("serialisable"))?;
    }
    let Some(best) = &r.best else {
        return Err(CommandError(format!(
            "no candidate for {kind} passed the checks with the 20 % margin ({} evaluations)",
            r.evaluations
        )));
    };
    if !json {
        let mm = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{:.4}", x * 1e3))
                .collect::<Vec<_>>()
                .join(" / ")
        };
        writeln!(
            out,
            "{kind}: {} of {} evaluations; best omega [{}] rad/s, zeta {:.3}, ki ratio {:.4}, k_tau {:.3}, d_tau x{:.3}",
            r.evaluations,
            r.budget,
            best.point
                .omega
                .iter()
                .map(|w| format!("{w:.1}"))
                .collect::<Vec<_>>()
                .join(", "),
            best.zeta,
            best.point.ki_ratio,
            best.k_tau,
            best.d_tau_factor,
        )?;
        writeln!(
            out,
            "  training RMS (circle / sine) {} mrad; held-out RMS (circle-b / sine-b) {}",
            mm(&r.training_rms_rad),
            match &r.held_out_rms_rad {
                Some(Ok(v)) => format!("{} mrad", mm(v)),
                Some(Err(e)) => format!("failed: {e}"),
                None => "not run".into(),
            }
        )?;
        writeln!(
            out,
            "  where the optimum sits (nearest evaluated neighbours):"
        )?;
        for b in &r.bounds {
            writeln!(
                out,
                "    {:<13} {:>9.4}  searched {:.4}..{:.4}  below {}  above {}",
                b.name, b.value, b.range[0], b.range[1], b.below, b.above
            )?;
        }
        if r.evaluations < r.budget && r.tried.len() == r.evaluations {
            writeln!(out, "  (the descent converged before the budget)")?;
        }
    }
    if let (Some(path), Some(g)) = (write, &r.gains) {
        // Keep the file's other controllers' gains: start from its own [control].
        let file_cfg = Config::load(path)?;
        let mut merged = file_cfg.control.clone();
        match kind {
            ControllerKind::Pd => merged.pd = g.pd,
            ControllerKind::PdMotor => merged.pd_motor = g.pd_motor,
            ControllerKind::Sp => merged.sp = g.sp,
            ControllerKind::SpCentral => merged.sp_central = g.sp_central,
            ControllerKind::PdDrive => merged.pd_drive = g.pd_drive,
            ControllerKind::SpDrive => merged.sp_drive = g.sp_drive,
        }
        tune::write_control_table(path, &merged).map_err(CommandError)?;
        if !json {
            writeln!(out, "wrote the {kind} gains to {}", path.display())?;
        }
    }
    Ok(r)
}
