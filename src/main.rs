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
        #[arg(long, allow_negative_numbers = true)]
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
    /// Emulator and bridge in one process: the paper's paths with PD and SP control (not built yet).
    Demo,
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
        Command::Ik { model, pose, seed, stdin, json } => {
            let cfg = Config::from_model_arg(&model)?;
            if stdin {
                let input = std::io::stdin();
                commands::kinematics::ik_stream(&cfg, &seed, &mut input.lock(), &mut out)
            } else {
                let p: [f64; 6] = pose.try_into().expect("clap enforces six values");
                commands::kinematics::ik_one(&cfg, &p, &seed, json, &mut out)
            }
        }
        Command::Dyn { model, q, qd, qdd, payload, json } => {
            let cfg = Config::from_model_arg(&model)?;
            commands::kinematics::dynamics(&cfg, &q, &qd, &qdd, payload, json, &mut out)
        }
        Command::Bench { json } => {
            let r = urcan::bench::run_model();
            if json {
                writeln!(out, "{}", serde_json::to_string(&r).expect("serialisable"))?;
            } else {
                writeln!(out, "median ns per call (UR5, random inputs):")?;
                let v = serde_json::to_value(&r).expect("serialisable");
                for (k, x) in v.as_object().expect("struct") {
                    writeln!(out, "  {k:<16} {:>10.1}", x.as_f64().unwrap_or(f64::NAN))?;
                }
            }
            Ok(())
        }
        Command::Demo => Err(CommandError::msg(
            "urcan demo is not built yet: it will run the emulator and the bridge in one process on the \
             in-process bus, track the paper's circle and sine paths with PD and with SP control, and \
             print their tracking errors. Available now: fk, ik, dyn, bench.",
        )),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "urcan: {e}");
            ExitCode::FAILURE
        }
    }
}
