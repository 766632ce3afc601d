//! The `urcan` command line: parses arguments with clap, then calls one library function per
//! subcommand (see `urcan::commands`).

use clap::{Parser, Subcommand};
use std::io::Write;
use std::process::ExitCode;
use urcan::commands::{self, CommandError};
use urcan::config::Config;

#[derive(Parser)]
#[command(
    name = "urcan",
    version,
    about = "CANopen master and drive emulator for a six-joint elastic-joint arm (UR geometry)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Six comma-separated numbers (`--q=-0.1,0.2,...`).
fn six(s: &str) -> Result<[f64; 6], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>().map_err(|e| format!("'{x}': {e}")))
        .collect::<Result<_, _>>()?;
    v.try_into()
        .map_err(|v: Vec<f64>| format!("expected 6 comma-separated numbers, got {}", v.len()))
}

/// A controller name (`--controller`).
fn controller(s: &str) -> Result<urcan::control::ControllerKind, String> {
    urcan::control::ControllerKind::from_name(s).ok_or_else(|| {
        format!("unknown controller '{s}': expected pd, pd-motor, sp, sp-central or pd-drive")
    })
}

/// A positive, finite number of seconds, at most `max` (`--duration`).
fn seconds_up_to(s: &str, max: f64, what: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(d) if d.is_finite() && d > 0.0 && d <= max => Ok(d),
        Ok(d) if d.is_finite() && d > max => Err(format!(
            "{s}: at most {max} s ({what}); a longer run would not end in any useful time"
        )),
        Ok(_) => Err(format!("{s}: must be a positive, finite number of seconds")),
        Err(e) => Err(format!("'{s}': {e}")),
    }
}

/// `urcan sim --duration`: simulated seconds, at most an hour.
fn sim_seconds(s: &str) -> Result<f64, String> {
    seconds_up_to(s, 3600.0, "one hour of simulated time")
}

/// `urcan run --duration`: wall-clock seconds, at most 31 days.
fn run_seconds(s: &str) -> Result<f64, String> {
    seconds_up_to(s, 31.0 * 86400.0, "31 days")
}

/// A CANopen node id 1..=127 (`--node`).
fn node_id(s: &str) -> Result<u8, String> {
    match s.trim().parse::<i64>() {
        Ok(n) if (1..=127).contains(&n) => Ok(n as u8),
        Ok(n) => Err(format!("{n}: CANopen node ids are 1..=127")),
        Err(e) => Err(format!("'{s}': {e} (expected a node id 1..=127)")),
    }
}

/// A positive SDO timeout, at most one minute (`--timeout-ms`).
fn timeout_ms(s: &str) -> Result<u32, String> {
    match s.trim().parse::<i64>() {
        Ok(n) if (1..=60_000).contains(&n) => Ok(n as u32),
        Ok(n) => Err(format!("{n}: the timeout must be 1..=60000 ms")),
        Err(e) => Err(format!("'{s}': {e} (expected milliseconds 1..=60000)")),
    }
}

#[derive(Subcommand)]
enum Command {
    /// Forward kinematics: pose of the tool flange for six joint angles (rad).
    Fk {
        /// Preset (ur3, ur5, ur10, ur3e, ur5e, ur10e, ur16e) or path to a config file.
        #[arg(long, visible_alias = "config", default_value = "ur5")]
        model: String,
        /// Joint angles q1..q6 in rad.
        #[arg(
            num_args = 6,
            required = true,
            allow_negative_numbers = true,
            value_name = "Q"
        )]
        q: Vec<f64>,
        /// Print JSON: {"position":[..],"rotvec":[..],"matrix":[[..]]}.
        #[arg(long)]
        json: bool,
    },
    /// Inverse kinematics: every joint solution for a tool pose (m, rotation vector in rad).
    Ik {
        /// Preset or path to a config file.
        #[arg(long, visible_alias = "config", default_value = "ur5")]
        model: String,
        /// X Y Z RX RY RZ (omit with --stdin).
        #[arg(
            num_args = 6,
            allow_negative_numbers = true,
            value_name = "POSE",
            required_unless_present = "stdin",
            conflicts_with = "stdin"
        )]
        pose: Vec<f64>,
        /// Seed configuration, six comma-separated angles in rad; solutions are sorted by
        /// distance to it and each angle is taken nearest it modulo 2π.
        #[arg(long, value_parser = six, allow_hyphen_values = true, default_value = "0,0,0,0,0,0")]
        seed: [f64; 6],
        /// Read one JSON pose per line on stdin (the `fk --json` shape or {"position","rotvec"}),
        /// print one JSON line per input.
        #[arg(long)]
        stdin: bool,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Inverse dynamics τ = M(q)q̈ + C(q,q̇)q̇ + g(q), the gravity vector and the mass matrix.
    Dyn {
        /// Preset or path to a config file.
        #[arg(long, visible_alias = "config", default_value = "ur5")]
        model: String,
        /// Joint angles, six comma-separated values in rad.
        #[arg(long, value_parser = six, allow_hyphen_values = true)]
        q: [f64; 6],
        /// Joint velocities, rad/s.
        #[arg(long, value_parser = six, allow_hyphen_values = true, default_value = "0,0,0,0,0,0")]
        qd: [f64; 6],
        /// Joint accelerations, rad/s².
        #[arg(long, value_parser = six, allow_hyphen_values = true, default_value = "0,0,0,0,0,0")]
        qdd: [f64; 6],
        /// Payload mass at the flange, kg (centre of mass from the config's [payload]).
        #[arg(long, allow_hyphen_values = true)]
        payload: Option<f64>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Time the robot math in-process (median ns per call).
    Bench {
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Decode candump output (default or -L format) from stdin into CANopen meaning.
    Decode {
        /// Preset or config file whose drives the PDOs are scaled for.
        #[arg(long, visible_alias = "model", default_value = "ur5")]
        config: String,
    },
    /// Frames and worst-case bits per cycle, and the bus load at the configured bit rate.
    Busload {
        /// Preset or config file.
        #[arg(long, visible_alias = "model", default_value = "ur5")]
        config: String,
        /// Include the CSP RPDO2 (controller pd-drive).
        #[arg(long)]
        csp: bool,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Six emulated CiA 402 drives over one arm model on a CAN interface (Ctrl-C stops).
    Emulate(commands::emulate::EmulateArgs),
    /// Read or write one object of a node over SDO on a CAN interface.
    Sdo {
        /// CAN interface (e.g. vcan0).
        #[arg(long)]
        iface: String,
        /// Node id of the server, 1..=127.
        #[arg(long, value_parser = node_id, allow_hyphen_values = true)]
        node: u8,
        /// Object as hex INDEX:SUB, e.g. 0x1018:01.
        object: String,
        /// Value to write as TYPE:VALUE (u8 i8 u16 i16 u32 i32 f32 str hex); omit to read.
        #[arg(allow_hyphen_values = true)]
        value: Option<String>,
        /// Use SDO block transfer.
        #[arg(long)]
        block: bool,
        /// Timeout per response, ms.
        #[arg(long, default_value_t = 1000, value_parser = timeout_ms, allow_hyphen_values = true)]
        timeout_ms: u32,
    },
    /// The closed loop (bridge + emulated drives over the in-process bus) on a virtual clock.
    Sim {
        /// Preset or config file.
        #[arg(long, visible_alias = "model", default_value = "ur5")]
        config: String,
        /// pd, pd-motor, sp, sp-central or pd-drive.
        #[arg(long, default_value = "sp", value_parser = controller)]
        controller: urcan::control::ControllerKind,
        /// Path to track.
        #[arg(long, value_enum, default_value = "circle")]
        trajectory: urcan::bridge::sim::PathKind,
        /// Total simulated time, s, at most 3600 (default: boot + path + 0.5 s residual window).
        #[arg(long, value_parser = sim_seconds, allow_hyphen_values = true)]
        duration: Option<f64>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
        /// Write an SVG plot of reference vs actual and the tracking error.
        #[arg(long)]
        plot: Option<std::path::PathBuf>,
        /// Write every frame as a candump -L log.
        #[arg(long)]
        log: Option<std::path::PathBuf>,
        /// The emulator's plant integrator: reference (what every figure is measured with) or
        /// fast (multirate; `urcan emulate --plant fast`).
        #[arg(long, default_value = "reference")]
        plant: urcan::emulator::Solver,
    },
    /// Search a controller's gains on the simulated plant (one procedure for all, 20 % margin).
    Tune {
        /// Preset or config file.
        #[arg(long, visible_alias = "model", default_value = "ur5")]
        config: String,
        /// pd, pd-motor, sp, sp-central or pd-drive.
        #[arg(long, value_parser = controller)]
        controller: urcan::control::ControllerKind,
        /// Write the best gains into this config file's [control] table.
        #[arg(long)]
        write: Option<std::path::PathBuf>,
        /// Print JSON (every candidate).
        #[arg(long)]
        json: bool,
    },
    /// The bridge: boot, configure and drive the arm on a CAN interface until Ctrl-C/SIGTERM.
    Run {
        /// CAN interface (e.g. vcan0).
        #[arg(long)]
        iface: String,
        /// Preset or config file.
        #[arg(long, visible_alias = "model", default_value = "ur5")]
        config: String,
        /// pd, pd-motor, sp, sp-central or pd-drive.
        #[arg(long, default_value = "sp", value_parser = controller)]
        controller: urcan::control::ControllerKind,
        /// What to do once enabled: hold the pose, or move to a path's start and run it.
        #[arg(long, value_enum, default_value = "hold")]
        trajectory: urcan::bridge::sim::PathKind,
        /// Stop by itself after this many seconds of running (at most 31 days).
        #[arg(long, value_parser = run_seconds, allow_hyphen_values = true)]
        duration: Option<f64>,
        /// Print the final report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Emulator and bridge in one process: the paper's circle and sine with PD and SP control.
    Demo {
        /// Preset or config file.
        #[arg(long, visible_alias = "model", default_value = "ur5")]
        config: String,
        /// Where to write demo.log (candump -L) and demo.svg.
        #[arg(long, default_value = "out")]
        out: std::path::PathBuf,
        /// Run on this SocketCAN interface (e.g. vcan0) on the wall clock, the bridge and the
        /// drives each on their own socket (watch it with `candump -L vcan0`); default: the
        /// in-process bus on the virtual clock.
        #[arg(long)]
        iface: Option<String>,
        /// The emulator's plant solver: reference or fast (for slow hosts, such as the guest).
        #[arg(long, default_value = "reference")]
        plant: urcan::emulator::Solver,
    },
}

fn run(cli: Cli) -> Result<(), CommandError> {
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    match cli.command {
        Command::Fk { model, q, json } => {
            let cfg = Config::from_model_arg(&model)?;
            let q: [f64; 6] = q.try_into().expect("clap enforces six values");
            commands::kinematics::fk(&cfg, &q, json, &mut out)
        }
        Command::Ik {
            model,
            pose,
            seed,
            stdin,
            json,
        } => {
            let cfg = Config::from_model_arg(&model)?;
            if stdin {
                let input = std::io::stdin();
                commands::kinematics::ik_stream(&cfg, &seed, &mut input.lock(), &mut out)
            } else {
                let p: [f64; 6] = pose.try_into().expect("clap enforces six values");
                commands::kinematics::ik_one(&cfg, &p, &seed, json, &mut out)
            }
        }
        Command::Dyn {
            model,
            q,
            qd,
            qdd,
            payload,
            json,
        } => {
            let cfg = Config::from_model_arg(&model)?;
            commands::kinematics::dynamics(&cfg, &q, &qd, &qdd, payload, json, &mut out)
        }
        Command::Bench { json } => {
            let r = urcan::bench::run_model();
            let c = urcan::bench::run_cycle();
            let mut v = serde_json::to_value(&r).expect("serialisable");
            if let (Some(o), serde_json::Value::Object(c)) = (
                v.as_object_mut(),
                serde_json::to_value(&c).expect("serialisable"),
            ) {
                o.extend(c);
            }
            if json {
                writeln!(out, "{v}")?;
            } else {
                writeln!(out, "median ns per call (UR5, random inputs):")?;
                for (k, x) in v.as_object().expect("struct") {
                    writeln!(out, "  {k:<22} {:>10.1}", x.as_f64().unwrap_or(f64::NAN))?;
                }
            }
            Ok(())
        }
        Command::Decode { config } => {
            let cfg = Config::from_model_arg(&config)?;
            let input = std::io::stdin();
            commands::decode::run(&cfg, &mut input.lock(), &mut out)
        }
        Command::Busload { config, csp, json } => {
            let cfg = Config::from_model_arg(&config)?;
            let b = urcan::bridge::budget::compute(&cfg, csp.then_some(6));
            if json {
                writeln!(out, "{}", serde_json::to_string(&b).expect("serialisable"))?;
            } else {
                writeln!(
                    out,
                    "{} at {} bit/s, SYNC every {} us",
                    cfg.name, b.bitrate, b.period_us
                )?;
                writeln!(out, "  frames per cycle:      {}", b.frames_per_cycle)?;
                writeln!(
                    out,
                    "  bits per cycle:        {} (no stuffing) .. {} (worst-case stuffing)",
                    b.bits_min, b.bits_max
                )?;
                writeln!(
                    out,
                    "  heartbeats (avg):      {:.1} bits per cycle",
                    b.heartbeat_bits_per_cycle
                )?;
                writeln!(
                    out,
                    "  load:                  {:.1} % .. {:.1} %",
                    b.load_min * 100.0,
                    b.load_max * 100.0
                )?;
            }
            match b.verdict() {
                urcan::bridge::budget::Verdict::Ok => Ok(()),
                urcan::bridge::budget::Verdict::Warn(m) => {
                    writeln!(std::io::stderr(), "warning: {m}")?;
                    Ok(())
                }
                urcan::bridge::budget::Verdict::Refuse(m) => Err(CommandError(m)),
            }
        }
        Command::Emulate(args) => commands::emulate::main(&args, &mut out),
        Command::Sdo {
            iface,
            node,
            object,
            value,
            block,
            timeout_ms,
        } => {
            let (index, sub) = commands::sdo::parse_mux(&object)?;
            let data = value
                .as_deref()
                .map(commands::sdo::parse_value)
                .transpose()?;
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()?;
            rt.block_on(async {
                let bus = urcan::bus::Bus::socketcan(&iface).map_err(CommandError::msg)?;
                let writing = data.is_some();
                let got = commands::sdo::transfer(&bus, node, index, sub, data, block, timeout_ms)
                    .await?;
                if writing {
                    writeln!(out, "node {node} 0x{index:04X}:{sub:02X} written")?;
                } else {
                    writeln!(
                        out,
                        "node {node} 0x{index:04X}:{sub:02X} = {}",
                        commands::sdo::format_bytes(&got)
                    )?;
                }
                Ok(())
            })
        }
        Command::Sim {
            config,
            controller,
            trajectory,
            duration,
            json,
            plot,
            log,
            plant,
        } => {
            let cfg = Config::from_model_arg(&config)?;
            let kind = controller;
            let mut o = urcan::bridge::sim::SimOptions::new(kind, trajectory);
            o.duration_s = duration;
            o.solver = plant;
            commands::sim::run(&cfg, &o, json, plot.as_deref(), log.as_deref(), &mut out)
                .map(|_| ())
        }
        Command::Tune {
            config,
            controller,
            write,
            json,
        } => {
            let cfg = Config::from_model_arg(&config)?;
            let kind = controller;
            // The file the gains go into must load before the (long) search, not after it.
            let file_cfg = write.as_deref().map(Config::load).transpose()?;
            let r = urcan::bridge::tune::tune(&cfg, kind, |c| {
                tracing::info!(
                    "omega {:6.2} zeta {:.2} k_tau {:.2} d_tau x{:.1}: {}",
                    c.omega,
                    c.zeta,
                    c.k_tau,
                    c.d_tau_factor,
                    c.rejected
                        .clone()
                        .unwrap_or_else(|| format!("{:.4e} rad", c.score))
                )
            });
            if json {
                writeln!(out, "{}", serde_json::to_string(&r).expect("serialisable"))?;
            }
            let Some(best) = &r.best else {
                return Err(CommandError(format!(
                    "no candidate for {controller} passed the checks with the 20 % margin"
                )));
            };
            writeln!(out, "{controller}: best omega {:.2} rad/s, zeta {:.2}, k_tau {:.2}, d_tau x{:.1}: mean RMS {:.4e} rad", best.omega, best.zeta, best.k_tau, best.d_tau_factor, best.score)?;
            if let (Some(path), Some(g), Some(file_cfg)) = (write, &r.gains, file_cfg) {
                // Keep the file's other controllers' gains: start from its own [control].
                let mut merged = file_cfg.control.clone();
                match kind {
                    urcan::control::ControllerKind::Pd => merged.pd = g.pd,
                    urcan::control::ControllerKind::PdMotor => merged.pd_motor = g.pd_motor,
                    urcan::control::ControllerKind::Sp => merged.sp = g.sp,
                    urcan::control::ControllerKind::SpCentral => merged.sp_central = g.sp_central,
                    urcan::control::ControllerKind::PdDrive => merged.pd_drive = g.pd_drive,
                }
                urcan::bridge::tune::write_control_table(&path, &merged).map_err(CommandError)?;
                writeln!(out, "wrote the {controller} gains to {}", path.display())?;
            }
            Ok(())
        }
        Command::Run {
            iface,
            config,
            controller,
            trajectory,
            duration,
            json,
        } => {
            let cfg = Config::from_model_arg(&config)?;
            let kind = controller;
            commands::run::run(&cfg, &iface, kind, trajectory, duration, json, &mut out).map(|_| ())
        }
        Command::Demo {
            config,
            out: dir,
            iface,
            plant,
        } => {
            let cfg = Config::from_model_arg(&config)?;
            let opts = commands::run::DemoOptions {
                iface,
                solver: plant,
            };
            commands::run::demo(&cfg, &dir, &opts, &mut out).map(|_| ())
        }
    }
}

/// Rewrites negative numbers that clap would take for flags (`-inf`, `-.5`, `-5.`, `-1E3`) into
/// the plain digit form it recognises as a value (`-1e999` for an infinity, which parses back to
/// one): `urcan fk 0 -inf 0 0 0 0` is then refused as a non-finite angle, not as an unknown
/// flag `-i`. Flags never parse as numbers, so none is touched.
fn plain_negative_numbers(
    args: impl Iterator<Item = std::ffi::OsString>,
) -> Vec<std::ffi::OsString> {
    args.map(|a| {
        let Some(s) = a.to_str() else { return a };
        if !s.starts_with('-') || s.starts_with("--") {
            return a;
        }
        match s.parse::<f64>() {
            Ok(v) if v.is_infinite() => "-1e999".into(),
            Ok(v) if v.is_finite() => format!("{v}").into(),
            _ => a,
        }
    })
    .collect()
}

fn main() -> ExitCode {
    let cli = Cli::parse_from(plain_negative_numbers(std::env::args_os()));
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("URCAN_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "urcan: {e}");
            ExitCode::FAILURE
        }
    }
}
