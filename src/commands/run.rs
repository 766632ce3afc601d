//! `urcan run` (the bridge on a CAN interface) and `urcan demo` (emulator + bridge in one
//! process, PD vs SP on the paper's paths, a table, a candump log and a plot).

use super::CommandError;
use crate::bridge::budget;
use crate::bridge::master::Master;
use crate::bridge::motion::{Motion, Program};
use crate::bridge::service::{self, RunOptions, RunReport};
use crate::bridge::sim::{build_path, simulate, PathKind, SimOptions, SimReport};
use crate::bus::Bus;
use crate::config::Config;
use crate::control::ControllerKind;
use std::io::Write;
use std::path::Path;
use std::time::Duration;

fn program(cfg: &Config, path: PathKind) -> Result<Program, CommandError> {
    Ok(match path {
        PathKind::Hold => Program::Hold,
        p => Program::Path {
            path: build_path(cfg, p).map_err(CommandError)?,
            settle_s: 0.5,
        },
    })
}

/// Runs the bridge on `iface` until a signal (or `duration` in Running), then stops the arm.
pub fn run(
    cfg: &Config,
    iface: &str,
    kind: ControllerKind,
    path: PathKind,
    duration: Option<f64>,
    json: bool,
    out: &mut dyn Write,
) -> Result<RunReport, CommandError> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let report = rt.block_on(async {
        let bus = Bus::socketcan(iface).map_err(CommandError::msg)?;
        let (motion, _probe) = Motion::new(cfg, kind, program(cfg, path)?);
        let master = Master::new(cfg, Box::new(motion));
        service::run(
            cfg,
            master,
            bus,
            RunOptions {
                duration: duration.map(Duration::from_secs_f64),
                status: true,
            },
        )
        .await
        .map_err(CommandError)
    })?;
    if json {
        writeln!(
            out,
            "{}",
            serde_json::to_string(&report).expect("serialisable")
        )?;
    } else {
        writeln!(
            out,
            "{} cycles ({} complete), {} TPDOs missing, {} late",
            report.cycles, report.complete_cycles, report.tpdo_missing, report.tpdo_late
        )?;
        writeln!(out, "SYNC jitter p50 {:.0} us p99 {:.0} us; compute p50 {:.1} us p99 {:.1} us; SYNC->last RPDO p50 {:.0} us p99 {:.0} us",
            report.sync_jitter_us.p50, report.sync_jitter_us.p99, report.compute_us.p50, report.compute_us.p99,
            report.sync_to_last_rpdo_us.p50, report.sync_to_last_rpdo_us.p99)?;
    }
    if let Some(f) = &report.fault {
        return Err(CommandError(format!("stopped by a fault: {f}")));
    }
    Ok(report)
}

/// Where `urcan demo` runs the loop.
#[derive(Debug, Clone, Default)]
pub struct DemoOptions {
    /// A SocketCAN interface (e.g. vcan0): bridge and drives each on their own socket, on the
    /// wall clock. `None`: the in-process bus on the lock-step virtual clock.
    pub iface: Option<String>,
    /// The emulator's plant solver.
    pub solver: crate::emulator::Solver,
}

/// One closed-loop run on the link `opts` asks for.
fn demo_run(cfg: &Config, o: &SimOptions, opts: &DemoOptions) -> Result<SimReport, CommandError> {
    match &opts.iface {
        None => simulate(cfg, o).map_err(CommandError),
        #[cfg(target_os = "linux")]
        Some(iface) => {
            let mut link = crate::bridge::wall::WallLink::open(iface, 2, o.record_log)
                .map_err(CommandError)?;
            let r = crate::bridge::sim::simulate_on(cfg, o, &mut link).map_err(CommandError)?;
            for n in link.notes() {
                tracing::warn!("{n}");
            }
            Ok(r)
        }
        #[cfg(not(target_os = "linux"))]
        Some(iface) => Err(CommandError(format!(
            "--iface {iface}: SocketCAN needs Linux; run the demo without --iface"
        ))),
    }
}

/// `urcan demo`: both paths, `pd` then `sp`, on the in-process bus (virtual clock) or on a
/// SocketCAN interface (wall clock).
pub fn demo(
    cfg: &Config,
    out_dir: &Path,
    opts: &DemoOptions,
    out: &mut dyn Write,
) -> Result<Vec<SimReport>, CommandError> {
    std::fs::create_dir_all(out_dir)
        .map_err(|e| CommandError(format!("creating {}: {e}", out_dir.display())))?;
    let b = budget::compute(cfg, None);
    let on = match &opts.iface {
        None => "the in-process bus, lock-step virtual clock".to_string(),
        Some(i) => format!("{i} (SocketCAN: bridge and drives on their own sockets), wall clock"),
    };
    writeln!(
        out,
        "urcan demo: {} with six emulated CiA 402 drives on {on}",
        cfg.name
    )?;
    writeln!(
        out,
        "bus: {} frames per {} us cycle, {:.0}-{:.0} % of {} bit/s (worst case incl. heartbeats)",
        b.frames_per_cycle,
        b.period_us,
        b.load_min * 100.0,
        b.load_max * 100.0,
        b.bitrate
    )?;
    let mut reports = Vec::new();
    let mut log = Vec::new();
    for path in [PathKind::Circle, PathKind::Sine] {
        for kind in [ControllerKind::Pd, ControllerKind::Sp] {
            write!(
                out,
                "  {:<3} on the {:<6} ... ",
                kind.name(),
                format!("{path:?}").to_lowercase()
            )?;
            out.flush()?;
            let mut o = SimOptions::new(kind, path);
            o.series = true;
            o.record_log = true;
            o.solver = opts.solver;
            let mut r = demo_run(cfg, &o, opts)?;
            writeln!(
                out,
                "{} cycles, {:.2} s of bus time in {:.2} s, {} TPDOs missing",
                r.cycles, r.sim_time_s, r.wall_time_s, r.tpdo_missing
            )?;
            if let Some(f) = &r.fault {
                return Err(CommandError(format!(
                    "{} on the {path:?}: {f}",
                    kind.name()
                )));
            }
            log.push(format!("# {} on the {path:?} path", kind.name()));
            log.append(&mut r.log);
            reports.push(r);
        }
    }
    writeln!(out)?;
    writeln!(out, "| path   | controller | RMS error (rad) | max error (rad) | residual (rad) | ripple (N*m) | peak current (A) | cycle wall (us) |")?;
    writeln!(out, "|--------|------------|-----------------|-----------------|----------------|--------------|------------------|-----------------|")?;
    for r in &reports {
        let m = &r.metrics;
        writeln!(out, "| {:<6} | {:<10} | {:>15.3e} | {:>15.3e} | {:>14.3e} | {:>12.3e} | {:>16.2} | {:>15.1} |",
            format!("{:?}", r.trajectory).to_lowercase(), r.controller, m.rms_tracking_error_rad, m.max_tracking_error_rad,
            m.residual_error_rad, m.residual_torque_ripple_nm, m.peak_current_a, r.cycle_wall_us)?;
    }
    for pair in reports.chunks(2) {
        let (pd, sp) = (&pair[0].metrics, &pair[1].metrics);
        writeln!(
            out,
            "{:?}: sp/pd RMS ratio {:.2}, residual ratio {:.2} (the paper reports about 2/3)",
            pair[0].trajectory,
            sp.rms_tracking_error_rad / pd.rms_tracking_error_rad,
            sp.residual_error_rad / pd.residual_error_rad
        )?;
    }
    let log_path = out_dir.join("demo.log");
    // candump -L lines; the comment lines separate runs (candump/canplayer skip nothing, so they
    // go in a separate index file instead).
    let frames: Vec<&String> = log.iter().filter(|l| !l.starts_with('#')).collect();
    std::fs::write(
        &log_path,
        frames
            .iter()
            .map(|s| s.as_str())
            .collect::<Vec<_>>()
            .join("\n")
            + "\n",
    )
    .map_err(|e| CommandError(format!("writing {}: {e}", log_path.display())))?;
    let refs: Vec<&SimReport> = reports.iter().collect();
    let plots = [out_dir.join("demo.svg"), out_dir.join("demo.png")];
    for p in &plots {
        crate::commands::plot::tracking_plot(p, &refs).map_err(CommandError)?;
    }
    writeln!(
        out,
        "wrote {} ({} frames, candump -L format), {} and {}",
        log_path.display(),
        frames.len(),
        plots[0].display(),
        plots[1].display()
    )?;
    Ok(reports)
}
