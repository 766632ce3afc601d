//! `urcan emulate`: the six emulated drives on a CAN bus, for any CANopen master.
//!
//! The thin async shell around the pure [`Emulator`]: frames from the bus go to
//! [`Emulator::handle`], its deadlines are slept on and served by [`Emulator::poll`], every
//! frame it returns is sent, and every state change it logs is printed. In lockstep (the
//! default) the plant advances one period per SYNC; with `--realtime` it follows the wall clock
//! instead (one [`Emulator::advance`] per millisecond). Ctrl-C (or the `stop` future) ends it.

use std::future::Future;
use std::io::Write;
use std::time::{Duration, Instant};

use crate::bus::{Bus, BusEvent};
use crate::commands::CommandError;
use crate::config::Config;
use crate::driver::sync_paced::SyncPacedClock;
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
    /// The drives' timers (heartbeats, SDO timeouts): `wall`, or `sync` — one SYNC period per
    /// SYNC, for a bus-paced master (`urcan run --pace bus`) on a machine slower than the
    /// period. Lock-step only.
    #[arg(long, default_value = "wall", value_parser = ["wall", "sync"], conflicts_with = "realtime")]
    pub clock: String,
    /// Plant integrator: `fast` (multirate, 125 µs: within 0.04 % of the reference in closed-
    /// loop RMS at ~1/15 of its cost, so that it keeps real time on a slow host or the vcan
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
    /// Raise a drive fault: NODE@SECONDS[:CODE] (default 0x2310 over-current; 0x73xx sensor).
    #[arg(long, allow_hyphen_values = true)]
    pub drive_fault: Vec<fault::DriveFault>,
    /// Send a TPDO with a wrong length: NODE:TPDO:LEN@SECONDS.
    #[arg(long, allow_hyphen_values = true)]
    pub corrupt_pdo: Vec<fault::CorruptPdo>,
    /// Where the arm is at power-on (rad, six comma-separated angles), at rest; `home` is
    /// [0, −1.9, 1.9, −1.57, −1.57, 0], clear of every singularity; `zero` stretches the arm
    /// out horizontally.
    #[arg(long, default_value = "home", value_parser = start_pose, allow_hyphen_values = true)]
    pub pose: [f64; 6],
    /// Write the drive's EDS (generated from its object dictionary) to this file and exit.
    #[arg(long)]
    pub write_eds: Option<std::path::PathBuf>,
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
            .chain(f.corrupt_pdo.iter().map(|x| ("--corrupt-pdo", x.node)));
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
                        s.at as f64 * 1e-6,
                        u as f64 * 1e-6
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
            },
            solver: self.plant,
            start_pose: Some(self.pose),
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
    run(&args.iface, &cfg, args.options(), out)
}

/// Runs the emulator on `bus` until `stop` completes. Returns the emulator (for its stats).
pub async fn serve(
    bus: &Bus,
    cfg: &Config,
    opts: EmulatorOptions,
    out: &mut dyn Write,
    stop: impl Future<Output = ()>,
) -> Result<Emulator, CommandError> {
    let realtime = !opts.lockstep;
    let paced = opts.lockstep && opts.sync_clock;
    let mut emu = Emulator::new(cfg, opts);
    let start = Instant::now();
    let wall = || start.elapsed().as_micros() as u64;
    // `--clock sync`: the drives' timers on the plant's SYNC-paced time (emulator/clock.rs).
    let mut clock = SyncPacedClock::new(emu.cycle_period_us());
    let mut now = move |sync: bool| match (paced, sync) {
        (false, _) => wall(),
        (true, true) => clock.on_sync(wall()),
        (true, false) => clock.now(wall()),
    };
    let send = |frames: Vec<crate::canopen::CanFrame>| async move {
        for f in frames {
            bus.send(&f)
                .await
                .map_err(|e| CommandError::msg(format!("sending {f}: {e}")))?;
        }
        Ok::<(), CommandError>(())
    };
    writeln!(
        out,
        "urcan emulate on {}: nodes {:?}, {} (SYNC period {} µs)",
        bus.name(),
        emu.nodes().iter().map(|n| n.id().get()).collect::<Vec<_>>(),
        if realtime { "real time" } else { "lockstep" },
        emu.cycle_period_us()
    )?;
    let mut pace = RealTimeWatch::new(Duration::from_micros(emu.cycle_period_us()));
    send(emu.power_on(now(false))).await?;
    tokio::pin!(stop);
    let mut last_advance = wall();
    let mut tick = tokio::time::interval(Duration::from_millis(1));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut drops = KernelDrops::default();
    let mut drop_check = tokio::time::interval(KernelDrops::EVERY);
    drop_check.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        for ev in emu.take_events() {
            writeln!(out, "{ev}")?;
        }
        let deadline = emu.next_deadline();
        let sleep_for = deadline
            .map(|d| Duration::from_micros(d.saturating_sub(now(false))))
            .unwrap_or(Duration::from_secs(3600));
        tokio::select! {
            _ = &mut stop => break,
            ev = bus.recv() => {
                match ev.map_err(|e| CommandError::msg(format!("receiving on {}: {e}", bus.name())))? {
                    BusEvent::Frame { frame, .. } => {
                        let sync = frame.id() == 0x080;
                        let began = Instant::now();
                        let t = now(sync);
                        let frames = emu.handle(&frame, t);
                        send(frames).await?;
                        // A SYNC's physics, now that its TPDOs are on the bus.
                        let frames = emu.run_pending();
                        send(frames).await?;
                        if sync {
                            if let Some(w) = pace.sync(began.elapsed()) {
                                writeln!(out, "{w}")?;
                            }
                        }
                    }
                    BusEvent::Error(kind) => writeln!(out, "bus: {kind}")?,
                }
            }
            _ = tokio::time::sleep(sleep_for) => {
                let frames = emu.poll(now(false));
                send(frames).await?;
            }
            _ = drop_check.tick() => {
                if let Some(w) = drops.check(bus) {
                    writeln!(out, "{w}")?;
                }
            }
            _ = tick.tick(), if realtime => {
                let t = wall();
                let frames = emu.advance(t - last_advance);
                last_advance = t;
                send(frames).await?;
            }
        }
    }
    if let Some(w) = drops.check(bus) {
        writeln!(out, "{w}")?;
    }
    let s = emu.stats();
    writeln!(
        out,
        "stopped: {} frames in, {} out, {} SYNCs, {} protocol errors, {} dropped, {} delayed, \
         {}; {}",
        s.rx,
        s.tx,
        s.syncs,
        s.protocol_errors,
        s.dropped,
        s.delayed,
        drops.summary(),
        pace.summary()
    )?;
    Ok(emu)
}

/// Frames the kernel dropped from the emulator's socket because its receive queue was full
/// (the socket's overflow counter, [`Bus::kernel_drops`]): without this they vanish, and the
/// master sees SDO requests unanswered and SYNCs without TPDOs with no cause. Read once every
/// [`KernelDrops::EVERY`] and at the end; each increase is reported with the total.
#[derive(Debug, Default)]
struct KernelDrops {
    /// The counter at the last report.
    seen: u64,
    /// The counter could not be read (reported once).
    unreadable: bool,
}

impl KernelDrops {
    const EVERY: Duration = Duration::from_secs(1);

    fn check(&mut self, bus: &Bus) -> Option<String> {
        match bus.kernel_drops()? {
            Ok(n) => self.increase(n, &bus.name()),
            Err(e) if !self.unreadable => {
                self.unreadable = true;
                Some(format!(
                    "warning: {e}; frames the kernel drops will not be reported"
                ))
            }
            Err(_) => None,
        }
    }

    /// The pure part of [`KernelDrops::check`]: a report when the counter went up.
    fn increase(&mut self, now: u64, name: &str) -> Option<String> {
        if now <= self.seen {
            return None;
        }
        let new = now - self.seen;
        self.seen = now;
        Some(format!(
            "warning: the kernel dropped {new} frame(s) from {name}'s receive queue ({now} in \
             all): the emulator fell behind; SDO requests and SYNCs among them went unanswered"
        ))
    }

    fn summary(&self) -> String {
        format!("{} dropped by the kernel", self.seen)
    }
}

/// Whether the drives keep real time: each SYNC's work (its TPDOs and the plant's period) must
/// take less than the period, or SYNCs queue up in the socket and the master sees the drives
/// late. Says so, with the figures, at most once every [`RealTimeWatch::EVERY`].
#[derive(Debug)]
struct RealTimeWatch {
    period: Duration,
    syncs: u64,
    over: u64,
    total: Duration,
    worst: Duration,
    last_warning: Option<Instant>,
    over_since_warning: u64,
}

impl RealTimeWatch {
    const EVERY: Duration = Duration::from_secs(5);

    fn new(period: Duration) -> Self {
        Self {
            period,
            syncs: 0,
            over: 0,
            total: Duration::ZERO,
            worst: Duration::ZERO,
            last_warning: None,
            over_since_warning: 0,
        }
    }

    /// One SYNC's work took `spent`; a warning when the drives are falling behind.
    fn sync(&mut self, spent: Duration) -> Option<String> {
        self.syncs += 1;
        self.total += spent;
        self.worst = self.worst.max(spent);
        if spent <= self.period {
            return None;
        }
        self.over += 1;
        self.over_since_warning += 1;
        if self.last_warning.is_some_and(|t| t.elapsed() < Self::EVERY) {
            return None;
        }
        self.last_warning = Some(Instant::now());
        let n = std::mem::take(&mut self.over_since_warning);
        Some(format!(
            "warning: behind real time: a SYNC's work took {:.2} ms of a {:.2} ms period              ({n} SYNC(s) over the period since the last warning, {:.1} % of all); the master              will see the drives late (try --plant fast, a longer SYNC period, or a bus-paced              master with --clock sync)",
            spent.as_secs_f64() * 1e3,
            self.period.as_secs_f64() * 1e3,
            100.0 * self.over as f64 / self.syncs as f64
        ))
    }

    fn summary(&self) -> String {
        if self.syncs == 0 {
            return "no SYNC".to_string();
        }
        format!(
            "SYNC work mean {:.0} us, worst {:.0} us of a {:.0} us period ({} over it)",
            self.total.as_secs_f64() * 1e6 / self.syncs as f64,
            self.worst.as_secs_f64() * 1e6,
            self.period.as_secs_f64() * 1e6,
            self.over
        )
    }
}

/// `urcan emulate --iface IFACE`: opens SocketCAN and serves until Ctrl-C.
#[cfg(target_os = "linux")]
pub fn run(
    iface: &str,
    cfg: &Config,
    opts: EmulatorOptions,
    out: &mut dyn Write,
) -> Result<(), CommandError> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| CommandError::msg(format!("tokio runtime: {e}")))?;
    rt.block_on(async {
        let bus = Bus::socketcan(iface).map_err(CommandError::msg)?;
        let stop = async {
            let _ = tokio::signal::ctrl_c().await;
        };
        serve(&bus, cfg, opts, out, stop).await.map(|_| ())
    })
}

/// `urcan emulate` needs SocketCAN, which exists only on Linux.
#[cfg(not(target_os = "linux"))]
pub fn run(
    iface: &str,
    _cfg: &Config,
    _opts: EmulatorOptions,
    _out: &mut dyn Write,
) -> Result<(), CommandError> {
    Err(CommandError::msg(format!(
        "cannot open {iface}: SocketCAN is Linux-only"
    )))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::InProcessBus;
    use crate::canopen::CanFrame;

    #[test]
    fn kernel_drops_are_reported_once_per_increase_with_the_total() {
        let mut d = KernelDrops::default();
        assert_eq!(d.increase(0, "vcan0"), None);
        let w = d.increase(3, "vcan0").expect("a report");
        assert!(
            w.contains("dropped 3 frame(s) from vcan0") && w.contains("(3 in all)"),
            "{w}"
        );
        assert_eq!(d.increase(3, "vcan0"), None);
        let w = d.increase(10, "vcan0").expect("a report");
        assert!(
            w.contains("dropped 7 frame(s)") && w.contains("(10 in all)"),
            "{w}"
        );
        assert_eq!(d.summary(), "10 dropped by the kernel");
    }

    #[test]
    fn real_time_watch_warns_with_figures_and_not_too_often() {
        let mut w = RealTimeWatch::new(Duration::from_millis(2));
        assert_eq!(w.sync(Duration::from_micros(800)), None);
        let first = w.sync(Duration::from_micros(3100)).expect("a warning");
        assert!(first.contains("3.10 ms of a 2.00 ms period"), "{first}");
        assert!(first.contains("50.0 % of all"), "{first}");
        // Within the next 5 s: counted, not repeated.
        assert_eq!(w.sync(Duration::from_micros(2500)), None);
        assert!(w.summary().contains("worst 3100 us") && w.summary().contains("(2 over it)"));
    }

    #[tokio::test]
    async fn serves_boot_and_sdo_over_the_in_process_bus() {
        let bus = InProcessBus::new();
        let emu_end: Bus = bus.endpoint("emulator").into();
        let master = bus.endpoint("master");
        let cfg = Config::preset("ur5").unwrap();
        let mut log = Vec::new();
        let stop = async {
            // Six boot-ups, then read 0x1000 of node 2 over SDO.
            let mut boots = 0;
            while boots < 6 {
                if let BusEvent::Frame { frame, .. } = master.recv().await {
                    if frame.data() == [0] && frame.id() > 0x700 {
                        boots += 1;
                    }
                }
            }
            master.send(&CanFrame::new(0x602, &[0x40, 0x00, 0x10, 0, 0, 0, 0, 0]).unwrap());
            loop {
                if let BusEvent::Frame { frame, .. } = master.recv().await {
                    if frame.id() == 0x582 {
                        assert_eq!(
                            frame.data(),
                            [0x43, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00]
                        );
                        break;
                    }
                }
            }
        };
        let emu = tokio::time::timeout(
            Duration::from_secs(10),
            serve(&emu_end, &cfg, EmulatorOptions::default(), &mut log, stop),
        )
        .await
        .expect("finished")
        .unwrap();
        let text = String::from_utf8(log).unwrap();
        assert!(
            text.contains("node   2: NMT BootUp -> PreOperational"),
            "{text}"
        );
        assert!(emu.stats().rx >= 1);
    }
}
