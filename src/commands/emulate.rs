//! `urcan emulate`: the six emulated drives on a CAN bus, for any CANopen master — urcan's own
//! drive, or (`--eds FILE`) the drive an EDS describes.
//!
//! Argument parsing and checking; the drives on the bus are [`crate::emulator::serve`] (the
//! generic tokio driver, [`crate::driver`]), whose log this prints: a header line, the drives'
//! state changes, warnings, and the `stopped:` line. Ctrl-C ends it.

use std::io::Write;

use crate::commands::CommandError;
use crate::config::Config;
use crate::emulator::dictionary::drive_from_eds;
use crate::emulator::{fault, Emulator, EmulatorOptions, FaultPlan, Noise};

/// Arguments of `urcan emulate`.
#[derive(Debug, Clone, clap::Args)]
pub struct EmulateArgs {
    /// CAN interface (SocketCAN), e.g. vcan0.
    #[arg(long, default_value = "vcan0")]
    pub iface: String,
    /// Preset or config file.
    #[arg(long, visible_alias = "model", default_value = "ur5")]
    pub config: String,
    /// Node ids to emulate, comma-separated (default: every joint of the config).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, value_parser = node_arg)]
    pub nodes: Option<Vec<u8>>,
    /// Run the plant on the wall clock instead of one period per SYNC.
    #[arg(long)]
    pub realtime: bool,
    /// Real-time scheduling for the drives' loop as `[rt]` gives it (SCHED_FIFO, mlockall, a
    /// pre-faulted stack, CPU affinity): each setting applied where the system permits it, else
    /// one line saying which was refused and why.
    #[arg(long)]
    pub rt: bool,
    /// The drives' timers (heartbeats, SDO timeouts): `wall`, or `sync` — one SYNC period per
    /// SYNC, for a bus-paced master (`urcan run --pace bus`) on a machine slower than the
    /// period. Lock-step only.
    #[arg(long, default_value = "wall", value_parser = ["wall", "sync"], conflicts_with = "realtime")]
    pub clock: String,
    /// Plant integrator: `fast` (multirate, 125 µs: within 0.04 % of the reference in
    /// closed-loop RMS at ~1/15 of its cost, so that it keeps real time on a slow host or the vcan
    /// guest) or `reference` (full model every RK4 stage, 50 µs: what `urcan sim` measures with).
    #[arg(long, default_value = "fast")]
    pub plant: crate::emulator::Solver,
    /// Link encoder on every joint, counts per link revolution (0x60E4:1).
    #[arg(long, allow_hyphen_values = true)]
    pub link_encoder: Option<u32>,
    /// Seeded sensor noise: torque sensor σ in N·m.
    #[arg(long, allow_hyphen_values = true)]
    pub torque_noise: Option<f64>,
    /// Seed for noise and random fault injection.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Drop a fraction of a node's frames: NODE:FRACTION.
    #[arg(long = "drop", allow_hyphen_values = true)]
    pub drop_frames: Vec<fault::DropFrames>,
    /// Delay a fraction of a node's frames: NODE:FRACTION:MICROS.
    #[arg(long, allow_hyphen_values = true)]
    pub delay: Vec<fault::DelayFrames>,
    /// Make a node fall silent: NODE@SECONDS[..SECONDS].
    #[arg(long, allow_hyphen_values = true)]
    pub silent: Vec<fault::Silence>,
    /// Reboot a node (boot-up mid-run): NODE@SECONDS.
    #[arg(long, allow_hyphen_values = true)]
    pub reboot: Vec<fault::AtTime>,
    /// Raise a drive fault: `NODE@SECONDS[:CODE]` (default 0x2310 over-current; 0x73xx sensor).
    #[arg(long, allow_hyphen_values = true)]
    pub drive_fault: Vec<fault::DriveFault>,
    /// Send a TPDO with a wrong length: NODE:TPDO:LEN@SECONDS.
    #[arg(long, allow_hyphen_values = true)]
    pub corrupt_pdo: Vec<fault::CorruptPdo>,
    /// Make a joint-torque sensor lie from a time on: NODE@SECONDS:KIND, KIND `frozen`,
    /// `flipped`, `offset=NM` or `noisy=NM` (standard deviation).
    #[arg(long, allow_hyphen_values = true)]
    pub sensor_fault: Vec<fault::SensorFault>,
    /// Push one joint's link with an external torque for a while (a collision):
    /// NODE@SECONDS..SECONDS:NM.
    #[arg(long, allow_hyphen_values = true)]
    pub push: Vec<fault::Push>,
    /// Where the arm is at power-on (rad, six comma-separated angles), at rest; `home` is
    /// [0, −1.9, 1.9, −1.57, −1.57, 0], clear of every singularity; `zero` stretches the arm
    /// out horizontally.
    #[arg(long, default_value = "home", value_parser = start_pose, allow_hyphen_values = true)]
    pub pose: [f64; 6],
    /// Write the drive's EDS (generated from its object dictionary) to this file and exit.
    #[arg(long, conflicts_with = "eds")]
    pub write_eds: Option<std::path::PathBuf>,
    /// Emulate the drive this EDS (CiA 306) describes: exactly its objects, data types, access
    /// rights, defaults and limits, the arm's physics on the CiA 402 objects it has. Default:
    /// urcan's own drive (config/drive.eds is its EDS).
    #[arg(long)]
    pub eds: Option<std::path::PathBuf>,
    /// Drives out of the box: node-ID 0xFF, silent but for LSS (CiA 305) until a master gives
    /// them a node-ID (`urcan commission`).
    #[arg(long, conflicts_with = "eds")]
    pub unconfigured: bool,
    /// With --unconfigured: each joint's drive serial number (0x1018:04), comma-separated.
    #[arg(long, value_delimiter = ',', value_parser = serial_arg, requires = "unconfigured")]
    pub serials: Option<Vec<u32>>,
    /// With --unconfigured: the drives' non-volatile LSS memory, read at start, written at
    /// every store.
    #[arg(long, requires = "unconfigured")]
    pub state: Option<std::path::PathBuf>,
    /// Build the drives (the config, the arguments, the EDS), print what they lack (the `note:`
    /// lines) and exit without opening the bus.
    #[arg(long = "check")]
    pub check_only: bool,
}

/// `home`, `zero` or six comma-separated angles.
fn start_pose(s: &str) -> Result<[f64; 6], String> {
    match s {
        "home" => Ok(crate::control::trajectory::COMFORTABLE_POSE),
        "zero" => Ok([0.0; 6]),
        _ => {
            let v: Vec<f64> = s
                .split(',')
                .map(|x| x.trim().parse::<f64>().map_err(|e| format!("'{x}': {e}")))
                .collect::<Result<_, _>>()?;
            if v.iter().any(|x| !x.is_finite()) {
                return Err(format!("{s}: angles must be finite"));
            }
            v.try_into().map_err(|v: Vec<f64>| {
                format!(
                    "expected home, zero or 6 comma-separated angles, got {} numbers",
                    v.len()
                )
            })
        }
    }
}

/// A serial number, decimal or 0x-hex (`--serials`).
fn serial_arg(s: &str) -> Result<u32, String> {
    let t = s.trim();
    match t.strip_prefix("0x") {
        Some(h) => u32::from_str_radix(h, 16),
        None => t.parse::<u32>(),
    }
    .map_err(|e| format!("'{s}': {e} (expected a 32-bit serial number)"))
}

/// A node id 1..=127 (`--nodes`).
fn node_arg(s: &str) -> Result<u8, String> {
    match s.trim().parse::<i64>() {
        Ok(n) if (1..=127).contains(&n) => Ok(n as u8),
        Ok(n) => Err(format!("{n}: CANopen node ids are 1..=127")),
        Err(e) => Err(format!("'{s}': {e} (expected a node id 1..=127)")),
    }
}

impl EmulateArgs {
    /// Checks the arguments against the config before anything is opened: every node named in
    /// `--nodes` and in a fault flag must be an emulated joint, a silence must end after it
    /// starts, noise and encoder resolution must make sense.
    pub fn check(&self, cfg: &Config) -> Result<(), CommandError> {
        let joints: Vec<u8> = cfg.joints.iter().map(|j| j.node_id).collect();
        if let Some(ns) = &self.nodes {
            for n in ns {
                if !joints.contains(n) {
                    return Err(CommandError::msg(format!(
                        "--nodes: node {n} is not a joint of {} (node ids {joints:?})",
                        cfg.name
                    )));
                }
            }
        }
        if let Some(s) = self.serials.as_ref().filter(|s| s.len() != joints.len()) {
            return Err(CommandError::msg(format!(
                "--serials: {} serial numbers for the {} joints of {}",
                s.len(),
                joints.len(),
                cfg.name
            )));
        }
        let emulated = self.nodes.clone().unwrap_or_else(|| joints.clone());
        let f = &self.options().faults;
        let named = f
            .drop
            .iter()
            .map(|x| ("--drop", x.node))
            .chain(f.delay.iter().map(|x| ("--delay", x.node)))
            .chain(f.silent.iter().map(|x| ("--silent", x.node)))
            .chain(f.reboot.iter().map(|x| ("--reboot", x.node)))
            .chain(f.drive_fault.iter().map(|x| ("--drive-fault", x.node)))
            .chain(f.corrupt_pdo.iter().map(|x| ("--corrupt-pdo", x.node)))
            .chain(f.sensor_fault.iter().map(|x| ("--sensor-fault", x.node)))
            .chain(f.push.iter().map(|x| ("--push", x.node)));
        for (flag, n) in named {
            if !emulated.contains(&n) {
                return Err(CommandError::msg(format!(
                    "{flag}: node {n} is not emulated (emulated nodes {emulated:?})"
                )));
            }
        }
        for s in &f.silent {
            if let Some(u) = s.until {
                if u <= s.at {
                    return Err(CommandError::msg(format!(
                        "--silent {}@{}..{}: the end must be after the start",
                        s.node,
                        s.at.as_secs_f64(),
                        u.as_secs_f64()
                    )));
                }
            }
        }
        if let Some(t) = self.torque_noise {
            if !(t.is_finite() && (0.0..=1000.0).contains(&t)) {
                return Err(CommandError::msg(format!(
                    "--torque-noise {t}: must be a finite sigma in 0..=1000 N*m"
                )));
            }
        }
        if let Some(c) = self.link_encoder {
            if c < 4 {
                return Err(CommandError::msg(format!(
                    "--link-encoder {c}: must be >= 4 counts per revolution"
                )));
            }
        }
        for (i, (q, j)) in self.pose.iter().zip(&cfg.joints).enumerate() {
            let [lo, hi] = j.position_limits;
            if !(lo..=hi).contains(q) {
                return Err(CommandError::msg(format!(
                    "--pose: q[{i}] = {} rad is outside joint {}'s limits [{lo}, {hi}] rad \
                     (joints[{i}].position_limits of {})",
                    crate::commands::kinematics::num(*q),
                    i + 1,
                    cfg.name
                )));
            }
        }
        Ok(())
    }

    /// The emulator options these arguments ask for.
    pub fn options(&self) -> EmulatorOptions {
        EmulatorOptions {
            nodes: self.nodes.clone(),
            lockstep: !self.realtime,
            sync_clock: self.clock == "sync",
            link_encoder_counts: self.link_encoder,
            noise: self.torque_noise.map(|s| Noise {
                seed: self.seed,
                torque_std: s,
                encoder_std: 0.0,
            }),
            faults: FaultPlan {
                seed: self.seed,
                drop: self.drop_frames.clone(),
                delay: self.delay.clone(),
                silent: self.silent.clone(),
                reboot: self.reboot.clone(),
                drive_fault: self.drive_fault.clone(),
                corrupt_pdo: self.corrupt_pdo.clone(),
                sensor_fault: self.sensor_fault.clone(),
                push: self.push.clone(),
            },
            solver: self.plant,
            start_pose: Some(self.pose),
            lss: self.unconfigured.then(|| crate::emulator::lss::LssOptions {
                serials: self.serials.clone().unwrap_or_default(),
                memory: Default::default(),
                state_file: self.state.clone(),
            }),
        }
    }
}

/// `urcan emulate`: loads the config, then writes the EDS or serves on the interface.
pub fn main(args: &EmulateArgs, out: &mut dyn Write) -> Result<(), CommandError> {
    let cfg = Config::from_model_arg(&args.config)?;
    if let Some(p) = &args.write_eds {
        std::fs::write(p, crate::emulator::eds::drive_eds(&cfg))
            .map_err(|e| CommandError::msg(format!("writing {}: {e}", p.display())))?;
        writeln!(out, "wrote {}", p.display())?;
        return Ok(());
    }
    args.check(&cfg)?;
    let mut opts = args.options();
    if let (Some(o), Some(p)) = (opts.lss.as_mut(), &args.state) {
        if p.exists() {
            let text = std::fs::read_to_string(p)
                .map_err(|e| CommandError::msg(format!("--state {}: {e}", p.display())))?;
            o.memory = crate::emulator::lss::StateFile::parse(&text)
                .map_err(|e| CommandError::msg(format!("--state {}: {e}", p.display())))?;
        }
    }
    let emu = match &args.eds {
        None => Emulator::new(&cfg, opts),
        Some(p) => {
            let eds = crate::canopen::eds::load(p).map_err(|e| CommandError::msg(e.to_string()))?;
            Emulator::with_dictionaries(&cfg, args.options(), |_, j, id| {
                drive_from_eds(&eds, id, j, &cfg.bus)
            })
            .map_err(|e| CommandError::msg(format!("--eds {}: {e}", p.display())))?
        }
    };
    if args.check_only {
        for n in emu.notes() {
            writeln!(out, "note: {n}")?;
        }
        writeln!(
            out,
            "urcan emulate --check: nodes {:?} from {}: ok",
            emu.nodes().iter().map(|n| n.id().get()).collect::<Vec<_>>(),
            args.eds
                .as_ref()
                .map_or("urcan's own dictionary".to_string(), |p| p
                    .display()
                    .to_string())
        )?;
        return Ok(());
    }
    if args.rt || cfg.rt.enabled {
        apply_rt(&cfg.rt, out)?;
    }
    run(&args.iface, emu, out)
}

/// `--rt`: the settings applied to this thread (the one the drives' loop runs on), one line
/// each on `out`.
#[cfg(target_os = "linux")]
fn apply_rt(rt: &crate::config::rt::RtConfig, out: &mut dyn Write) -> Result<(), CommandError> {
    for o in crate::driver::rt::settings::apply(rt) {
        writeln!(out, "{o}")?;
    }
    Ok(())
}

/// `--rt` needs Linux's scheduler interfaces.
#[cfg(not(target_os = "linux"))]
fn apply_rt(_rt: &crate::config::rt::RtConfig, _out: &mut dyn Write) -> Result<(), CommandError> {
    Err(CommandError::msg("--rt: real-time settings need Linux"))
}

/// `urcan emulate --iface IFACE`: opens SocketCAN and serves `emu` until Ctrl-C.
#[cfg(target_os = "linux")]
pub fn run(iface: &str, emu: Emulator, out: &mut dyn Write) -> Result<(), CommandError> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| CommandError::msg(format!("tokio runtime: {e}")))?;
    rt.block_on(async {
        let bus = crate::bus::Bus::socketcan(iface).map_err(CommandError::msg)?;
        let stop = async {
            let _ = tokio::signal::ctrl_c().await;
        };
        crate::emulator::serve_emulator(&bus, emu, out, stop)
            .await
            .map(|_| ())
            .map_err(CommandError::msg)
    })
}

/// `urcan emulate` needs SocketCAN, which exists only on Linux.
#[cfg(not(target_os = "linux"))]
pub fn run(iface: &str, _emu: Emulator, _out: &mut dyn Write) -> Result<(), CommandError> {
    Err(CommandError::msg(format!(
        "cannot open {iface}: SocketCAN is Linux-only"
    )))
}
