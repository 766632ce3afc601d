//! `urcan torque-loop`: the stable Kτ range of one drive's joint-torque loop on the bench of
//! [`crate::harness::torque_rig`], as each factor of the loop changes alone, with ideal
//! sensors and with the shipped noise. Prints the Markdown table of docs/controllers.md.

use super::CommandError;
use crate::config::Config;
use crate::emulator::drive_loop::TauDotSource;
use crate::harness::torque_rig::{self, DTau, Link, Range, RigOptions};
use std::io::Write;

/// The rows: a label and the bench setting (one factor changed from the shipped drive).
fn rows(s: RigOptions) -> Vec<(&'static str, RigOptions)> {
    let obs = |source| RigOptions { source, ..s };
    vec![
        ("shipped: 4 kHz, 1 tick, τ̇ filter 500 Hz", s),
        (
            "delay ½ tick",
            RigOptions {
                delay_ticks: 0.5,
                ..s
            },
        ),
        (
            "delay 0",
            RigOptions {
                delay_ticks: 0.0,
                ..s
            },
        ),
        (
            "τ̇ filter 2000 Hz",
            RigOptions {
                filter_hz: 2000.0,
                ..s
            },
        ),
        (
            "τ̇ filter none",
            RigOptions {
                filter_hz: f64::INFINITY,
                ..s
            },
        ),
        ("loop 8 kHz", RigOptions { rate_hz: 8000, ..s }),
        (
            "loop 16 kHz",
            RigOptions {
                rate_hz: 16000,
                ..s
            },
        ),
        (
            "loop 20 kHz",
            RigOptions {
                rate_hz: 20000,
                ..s
            },
        ),
        (
            "(not physical) current lag 0",
            RigOptions {
                current_lag_s: 0.0,
                ..s
            },
        ),
        ("τ̇ observer (0x2010:6 = 1)", obs(TauDotSource::Observer)),
        (
            "τ̇ observer + one-tick prediction (0x2010:6 = 2)",
            obs(TauDotSource::ObserverPredicted),
        ),
        (
            "τ̇ motor side K·θ̇ (0x2010:6 = 3)",
            obs(TauDotSource::MotorSide),
        ),
    ]
}

fn cell(r: &Range, searched: bool) -> String {
    let v = match (r.k_tau_max, r.k_tau_unstable) {
        (None, _) => "< 0.05".to_string(),
        (Some(k), Some(_)) => format!("{k:.3}"),
        (Some(k), None) => format!("≥ {k:.0}"),
    };
    match (searched, r.factor) {
        (true, Some(f)) => format!("{v} (f = {f:.2})"),
        _ => v,
    }
}

/// Runs every row and prints the table.
pub fn run(cfg: &Config, joint: usize, out: &mut dyn Write) -> Result<(), CommandError> {
    if joint >= 6 {
        return Err(CommandError(format!(
            "--joint {}: joints are 1..=6",
            joint + 1
        )));
    }
    let f = torque_rig::shipped_factor(cfg, joint);
    if !(f.is_finite() && f > 0.0) {
        return Err(CommandError(format!(
            "[control.sp_drive] d_tau of joint {}: no Dτ factor to start from ({f})",
            joint + 1
        )));
    }
    let j = &cfg.joints[joint];
    writeln!(
        out,
        "Joint {}: K = {:.3e} N·m/rad, B = {:.3} kg·m², Dτ rule factor f = {f:.3} (the shipped \
         `sp-drive` gains). Largest stable Kτ:\n",
        joint + 1,
        j.stiffness,
        j.reflected_inertia()
    )?;
    for base in [
        RigOptions::shipped(joint),
        RigOptions::shipped_composite(cfg, joint),
    ] {
        match base.link {
            Link::Held => writeln!(out, "Link held, τd step (the torque loop alone):\n")?,
            Link::Composite { inertia, kp, kd } => writeln!(
                out,
                "\nLink free (M = {inertia:.3} kg·m²), the drive running eq. 17 with the shipped \
                 `sp-drive` slow gains kp = {kp:.0} N·m/rad, kd = {kd:.1} N·m·s/rad, link-target step:\n"
            )?,
        }
        table(cfg, base, f, out)?;
    }
    Ok(())
}

fn table(cfg: &Config, base: RigOptions, f: f64, out: &mut dyn Write) -> Result<(), CommandError> {
    writeln!(
        out,
        "| loop | ideal sensors, Dτ rule | ideal sensors, Dτ searched | noise, Dτ rule | noise, Dτ searched |"
    )?;
    writeln!(out, "|---|---|---|---|---|")?;
    for (label, o) in rows(base) {
        let mut cells = Vec::new();
        for noise in [false, true] {
            let o = RigOptions { noise, ..o };
            cells.push(cell(
                &torque_rig::stable_range(cfg, &o, DTau::Rule(f)),
                false,
            ));
            cells.push(cell(
                &torque_rig::stable_range(cfg, &o, DTau::Searched),
                true,
            ));
        }
        writeln!(out, "| {label} | {} |", cells.join(" | "))?;
        out.flush()?;
    }
    Ok(())
}
