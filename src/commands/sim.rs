//! `urcan sim`: one closed-loop run on the virtual clock, JSON or a readable summary, optional plot.

use super::CommandError;
use crate::config::Config;
use crate::harness::lockstep::Lockstep;
use crate::harness::sim::{simulate_on_with, SimOptions, SimReport};
use crate::progress::{Mode, Progress, Unit};
use std::io::Write;
use std::time::Duration;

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
    if let Some(m) = &r.fault_motion {
        writeln!(
            out,
            "  fault at {:.4} s: max error before {:.4} rad; after it {:.4} rad from the \
             reference, the arm moved at most {:.4} rad (joint {})",
            m.fault_at_s,
            m.max_error_before_rad,
            m.max_error_after_rad,
            m.excursion_after_rad,
            m.excursion_joint
        )?;
    }
    for e in &r.errors {
        writeln!(out, "  error: {e}")?;
    }
    Ok(())
}

/// One run on the virtual clock with its progress on stderr. Most runs take a second or two and
/// show nothing; a long one (`--duration 300`) gets a bar after 2 s, or a log line every 10 s
/// when stderr is not a terminal.
pub(crate) fn simulate_with_progress(
    cfg: &Config,
    o: &SimOptions,
) -> Result<SimReport, CommandError> {
    let label = format!(
        "sim {} {}",
        o.controller.name(),
        format!("{:?}", o.path).to_lowercase()
    );
    let mut bar = Progress::new(
        Mode::detect(),
        label,
        0,
        Duration::from_secs(2),
        Duration::from_secs(10),
    )
    .in_unit(Unit::SimMillis);
    let mut ls = Lockstep::new(2, o.record_log);
    let r = simulate_on_with(cfg, o, &mut ls, &mut |p| {
        bar.set_total((p.total_s.max(0.0) * 1e3) as u64);
        bar.update((p.done_s.max(0.0) * 1e3) as u64, "");
    })
    .map_err(CommandError)?;
    bar.finish("done");
    Ok(r)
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
/// prints no metrics for a run that never reached its path. `record`: an MCAP recording of
/// the run (on the virtual clock: its times start at 0).
#[allow(clippy::too_many_arguments)]
pub fn run(
    cfg: &Config,
    opts: &SimOptions,
    json: bool,
    plot: Option<&std::path::Path>,
    log: Option<&std::path::Path>,
    record: Option<&std::path::Path>,
    out: &mut dyn Write,
) -> Result<SimReport, CommandError> {
    // The bus budget is checked by the simulation itself, as `urcan run` checks it.
    if let Some(p) = plot {
        check_writable("--plot", p)?;
    }
    if let Some(p) = log {
        check_writable("--log", p)?;
    }
    let mut o = opts.clone();
    o.series |= plot.is_some();
    o.record_log |= log.is_some();
    let rec = record
        .map(|p| super::record::start_virtual(cfg, p))
        .transpose()?;
    o.record = rec.as_ref().map(super::record::sim_hooks);
    let r = simulate_with_progress(cfg, &o);
    // The recording is closed whatever the run's outcome (a fault included).
    let recorded = rec.map(|r| r.finish()).transpose().map_err(CommandError)?;
    let r = r?;
    if !r.incomplete {
        // (A run that never reached its path has no figures; it is reported below.)
        check_finite(&r)?;
    }
    let never_reached = r.incomplete.then(|| {
        let within = match opts.duration_s {
            Some(d) => format!(
                " within --duration {d} s ({:.3} s simulated; boot, SDO configuration and enable take a few tenths of a second: omit --duration or give more)",
                r.sim_time_s
            ),
            None => String::new(),
        };
        format!(
            "the run never reached its path{within}{}",
            r.fault
                .as_deref()
                .map_or(String::new(), |f| format!(": {f}"))
        )
    });
    if json {
        let v = json_report(&r, never_reached.as_deref());
        writeln!(out, "{v}")?;
    } else if !r.incomplete {
        print_report(&r, out)?;
    }
    if let Some(s) = &recorded {
        super::record::report(s, json, out)?;
    }
    if let Some(p) = plot {
        crate::commands::plot::tracking_plot(p, &[&r])
            .map_err(|e| CommandError(format!("--plot {}: {e}", p.display())))?;
    }
    if let Some(p) = log {
        std::fs::write(p, r.log.join("\n") + "\n")
            .map_err(|e| CommandError(format!("--log {}: {e}", p.display())))?;
    }
    if let Some(why) = never_reached {
        return Err(CommandError(why));
    }
    Ok(r)
}

/// The figures of a run's report: measured only once the path began.
const FIGURES: [&str; 7] = [
    "rms_tracking_error_rad",
    "max_tracking_error_rad",
    "rms_cartesian_error_m",
    "residual_error_rad",
    "residual_torque_ripple_nm",
    "peak_current_a",
    "rms_per_joint_rad",
];

/// `urcan sim --json`: the report with a `status` first: `complete`, `fault` (the path ran, then
/// a fault stopped it: the figures cover the run up to the stop, `fault` says why) or
/// `incomplete` (the path never began: no figures at all, `reason` says why, and the command
/// fails). Never a figure of `null` or of zeros standing for "not measured".
fn json_report(r: &SimReport, never_reached: Option<&str>) -> String {
    #[derive(serde::Serialize)]
    struct Report<'a> {
        status: &'static str,
        #[serde(skip_serializing_if = "Option::is_none")]
        reason: Option<&'a str>,
        #[serde(flatten)]
        report: &'a SimReport,
    }
    let status = match (never_reached, &r.fault) {
        (Some(_), _) => "incomplete",
        (None, Some(_)) => "fault",
        (None, None) => "complete",
    };
    let out = Report {
        status,
        reason: never_reached,
        report: r,
    };
    if never_reached.is_none() {
        return serde_json::to_string(&out).expect("serialisable");
    }
    // Not measured: the figures are left out, not given as null or zero.
    let mut v = serde_json::to_value(&out).expect("serialisable");
    if let Some(o) = v.as_object_mut() {
        for k in FIGURES {
            o.remove(k);
        }
    }
    v.to_string()
}

/// A run whose figures are not finite diverged (a plant or disturbance beyond what the
/// integrator can follow): an error naming the figure, never a table or JSON of NaNs.
fn check_finite(r: &SimReport) -> Result<(), CommandError> {
    let m = &r.metrics;
    for (name, v) in [
        ("RMS link tracking error", m.rms_tracking_error_rad),
        ("max link tracking error", m.max_tracking_error_rad),
        ("RMS Cartesian error", m.rms_cartesian_error_m),
        ("residual error", m.residual_error_rad),
        ("residual torque ripple", m.residual_torque_ripple_nm),
        ("peak current", m.peak_current_a),
    ] {
        if !v.is_finite() {
            return Err(CommandError(format!(
                "the simulation diverged: its {name} is {v} after {:.3} s simulated (the plant \
                 or the disturbance is beyond what the integrator can follow)",
                r.sim_time_s
            )));
        }
    }
    Ok(())
}

/// `urcan sim --script FILE`: replays timed control-socket requests on the virtual clock.
pub fn script(
    cfg: &Config,
    controller: crate::control::ControllerKind,
    solver: crate::emulator::Solver,
    path: &std::path::Path,
    json: bool,
    out: &mut dyn Write,
) -> Result<(), CommandError> {
    use crate::harness::script::{orientation_change, parse_script, run_script, ScriptOptions};
    let text = std::fs::read_to_string(path)
        .map_err(|e| CommandError(format!("reading script {}: {e}", path.display())))?;
    let steps =
        parse_script(&text).map_err(|e| CommandError(format!("{}: {e}", path.display())))?;
    let opts = ScriptOptions {
        controller,
        solver,
        ..ScriptOptions::default()
    };
    let r = run_script(cfg, &steps, &opts).map_err(CommandError)?;
    if json {
        writeln!(out, "{}", serde_json::to_string(&r).expect("serialisable"))?;
    } else {
        for o in &r.outcomes {
            match &o.error {
                None => writeln!(out, "{:>8.3} s  line {:>3}  {:<12} ok", o.t, o.line, o.cmd)?,
                Some(e) => writeln!(
                    out,
                    "{:>8.3} s  line {:>3}  {:<12} REFUSED: {e}",
                    o.t, o.line, o.cmd
                )?,
            }
        }
        for s in &r.snapshots {
            let p = s.tcp_true.position;
            writeln!(
                out,
                "{:>8.3} s  {:<16} true TCP [{:.2}, {:.2}, {:.2}] mm",
                s.t,
                s.label.as_deref().unwrap_or("status"),
                p[0] * 1e3,
                p[1] * 1e3,
                p[2] * 1e3
            )?;
        }
        let d: Vec<f64> = (0..3)
            .map(|i| (r.end.position[i] - r.start.position[i]) * 1e3)
            .collect();
        writeln!(
            out,
            "start to end: [{:.3}, {:.3}, {:.3}] mm, orientation {:.4} mrad; peak TCP speed {:.4} m/s true, {:.4} m/s commanded",
            d[0],
            d[1],
            d[2],
            orientation_change(&r.start.rotvec, &r.end.rotvec) * 1e3,
            r.peak_tcp_speed_true,
            r.peak_tcp_speed_ref
        )?;
    }
    if let Some(f) = &r.fault {
        return Err(CommandError(format!("the run faulted: {f}")));
    }
    Ok(())
}

/// The emulated plant's settings on the command line (`sim`, `tune`): what the controller is
/// not told about (`harness::disturb`).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct PlantArgs {
    /// Sensor noise of the emulated drives: on (datasheet-like levels, the default) or off
    /// (quantisation only, for a clean comparison).
    #[arg(long, default_value = "on", value_parser = ["on", "off"])]
    pub noise: String,
    /// Friction of the emulated motors: stick-slip (Stribeck with a stick phase, the default)
    /// or smooth (a tanh-smoothed Coulomb model, a damper near standstill).
    #[arg(long, value_enum, default_value = "stick-slip")]
    pub friction: crate::emulator::plant::FrictionModel,
    /// A payload at the flange the controller does not know, kg (centre of mass 5 cm out
    /// along the flange's z axis).
    #[arg(long, allow_hyphen_values = true)]
    pub payload: Option<f64>,
    /// A torque pulse at the flange, "TX,TY,TZ" in N·m about the base axes (`sim` only).
    #[arg(long, allow_hyphen_values = true)]
    pub impulse: Option<String>,
    /// When the pulse starts, s after the path started.
    #[arg(long, default_value_t = 0.3, allow_hyphen_values = true)]
    pub impulse_at: f64,
    /// How long the pulse lasts, s (whole bus cycles).
    #[arg(long, default_value_t = 0.01, allow_hyphen_values = true)]
    pub impulse_for: f64,
}

/// The largest flange torque `--impulse` takes, N·m per axis.
pub const MAX_IMPULSE_NM: f64 = 1000.0;
/// The latest start of the pulse, s after the path started.
pub const MAX_IMPULSE_AT_S: f64 = 600.0;
/// The longest pulse, s.
pub const MAX_IMPULSE_FOR_S: f64 = 10.0;

impl PlantArgs {
    /// The settings these arguments describe.
    pub fn settings(&self) -> Result<crate::harness::disturb::PlantSettings, CommandError> {
        let mut s = crate::harness::disturb::PlantSettings {
            friction: self.friction,
            ..Default::default()
        };
        if self.noise == "off" {
            s.noise = None;
        }
        if let Some(m) = self.payload {
            if !(m.is_finite() && (0.0..=100.0).contains(&m)) {
                return Err(CommandError(format!(
                    "--payload {}: a mass in kg, 0 to 100",
                    crate::commands::kinematics::num(m)
                )));
            }
            s.payload = Some((m, [0.0, 0.0, 0.05]));
        }
        if let Some(t) = &self.impulse {
            let v: Vec<f64> = t
                .split(',')
                .map(|x| x.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|e| CommandError(format!("--impulse {t:?}: {e}")))?;
            let ok = v.len() == 3 && v.iter().all(|x| x.is_finite());
            if !ok {
                return Err(CommandError(format!(
                    "--impulse {t:?}: three finite torques TX,TY,TZ (N*m)"
                )));
            }
            if let Some(x) = v.iter().find(|x| x.abs() > MAX_IMPULSE_NM) {
                return Err(CommandError(format!(
                    "--impulse {t:?}: {} N*m is beyond {MAX_IMPULSE_NM} N*m, more than any \
                     joint of these arms can hold",
                    crate::commands::kinematics::num(*x)
                )));
            }
            if !(self.impulse_at.is_finite() && (0.0..=MAX_IMPULSE_AT_S).contains(&self.impulse_at))
            {
                return Err(CommandError(format!(
                    "--impulse-at {}: seconds after the path started, 0 to {MAX_IMPULSE_AT_S}",
                    crate::commands::kinematics::num(self.impulse_at)
                )));
            }
            if !(self.impulse_for.is_finite()
                && self.impulse_for > 0.0
                && self.impulse_for <= MAX_IMPULSE_FOR_S)
            {
                return Err(CommandError(format!(
                    "--impulse-for {}: a duration in (0, {MAX_IMPULSE_FOR_S}] s",
                    crate::commands::kinematics::num(self.impulse_for)
                )));
            }
            s.impulse = Some(crate::harness::disturb::Impulse {
                torque_nm: [v[0], v[1], v[2]],
                at_s: self.impulse_at,
                duration_s: self.impulse_for,
            });
        }
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ControllerKind;
    use crate::emulator::fault::DriveFault;
    use crate::harness::sim::PathKind;

    fn json_of(o: &SimOptions) -> (Result<SimReport, CommandError>, serde_json::Value) {
        let cfg = Config::preset("ur5").unwrap();
        let mut out = Vec::new();
        let r = run(&cfg, o, true, None, None, None, &mut out);
        let text = String::from_utf8(out).unwrap();
        let v = serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{e}: {text}"));
        (r, v)
    }

    fn figures_are_numbers(v: &serde_json::Value) {
        for k in FIGURES {
            match &v[k] {
                serde_json::Value::Array(a) => assert!(a.iter().all(|x| x.is_f64()), "{k}: {v}"),
                x => assert!(x.is_f64(), "{k}: {x}"),
            }
        }
    }

    #[test]
    fn a_run_that_never_reached_its_path_says_so_and_prints_no_figures() {
        let mut o = SimOptions::new(ControllerKind::Pd, PathKind::Hold);
        o.duration_s = Some(0.1);
        o.solver = "fast".parse().unwrap();
        let (r, v) = json_of(&o);
        let e = r.unwrap_err().to_string();
        assert!(e.contains("never reached its path"), "{e}");
        assert_eq!(v["status"], "incomplete", "{v}");
        assert!(
            v["reason"].as_str().unwrap().contains("--duration 0.1"),
            "{v}"
        );
        for k in FIGURES {
            assert!(
                v.get(k).is_none(),
                "{k} printed for a run with no figures: {v}"
            );
        }
        assert!(!v.to_string().contains("NaN"));
    }

    #[test]
    fn a_complete_and_a_faulted_run_carry_their_status_and_numbers() {
        let mut o = SimOptions::new(ControllerKind::Pd, PathKind::Hold);
        o.duration_s = Some(1.5);
        o.solver = "fast".parse().unwrap();
        let (r, v) = json_of(&o);
        r.unwrap();
        assert_eq!(v["status"], "complete", "{v}");
        assert!(v.get("reason").is_none());
        figures_are_numbers(&v);
        // A drive fault after the path began: the figures up to the stop, and why it stopped.
        o.faults.drive_fault.push(DriveFault {
            node: 2,
            at: crate::canopen::Monotonic::from_micros(1_000_000),
            code: 0x7310,
        });
        let (r, v) = json_of(&o);
        r.unwrap();
        assert_eq!(v["status"], "fault", "{v}");
        assert!(
            v["fault"].as_str().unwrap().contains("node 2: EMCY 0x7310"),
            "{v}"
        );
        figures_are_numbers(&v);
    }
}
