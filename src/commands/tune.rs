//! `urcan tune`: the gain search of `bridge::tune`, with its progress shown on stderr (a bar on
//! a terminal, periodic log lines otherwise) and its result on stdout.

use super::CommandError;
use crate::bridge::tune::{self, Candidate, TuneOptions, TuneProgress, TuneReport};
use crate::config::Config;
use crate::control::ControllerKind;
use crate::progress::{Mode, Progress};
use std::io::Write;
use std::path::Path;
use std::time::Duration;

/// What the bar and the progress lines say about the search so far.
pub fn progress_message(p: &TuneProgress<'_>) -> String {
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
        "omega {:6.2} zeta {:.2} k_tau {:.2} d_tau x{:.1}: {}",
        c.omega,
        c.zeta,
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
    let total = opts
        .budget
        .map_or(tune::grid(kind).len(), |b| b.min(tune::grid(kind).len()));
    if write.is_some() && total < tune::grid(kind).len() {
        return Err(CommandError(format!(
            "--budget {total} stops the search after {total} of {} candidates: its best is not \
             the search's, so it is not written (drop --write or --budget)",
            tune::grid(kind).len()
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
        "done: {}",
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
            "no candidate for {kind} passed the checks with the 20 % margin"
        )));
    };
    if !json {
        writeln!(
            out,
            "{kind}: best omega {:.2} rad/s, zeta {:.2}, k_tau {:.2}, d_tau x{:.1}: mean RMS {:.4e} rad{}",
            best.omega,
            best.zeta,
            best.k_tau,
            best.d_tau_factor,
            best.score,
            if r.tried.len() < r.grid_size {
                format!(" ({} of {} candidates: --budget)", r.tried.len(), r.grid_size)
            } else {
                String::new()
            }
        )?;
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
        }
        tune::write_control_table(path, &merged).map_err(CommandError)?;
        if !json {
            writeln!(out, "wrote the {kind} gains to {}", path.display())?;
        }
    }
    Ok(r)
}
