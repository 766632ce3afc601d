//! `urcan run` (the bridge on a CAN interface) and `urcan demo` (emulator + bridge in one
//! process, PD vs SP on urcan's circle and sine paths, a table, a candump log and a plot).

use super::CommandError;
use crate::bridge::budget;
use crate::bridge::master::Master;
use crate::bridge::motion::Motion;
use crate::bridge::service::{self, RunOptions, RunReport};
use crate::bus::Bus;
use crate::config::Config;
use crate::control::ControllerKind;
use crate::control::Program;
use crate::driver::clock::Pacing;
use crate::harness::sim::{build_path, simulate, PathKind, SimOptions, SimReport};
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

/// The master `urcan run` drives: `kind` running `path` (after settling 0.5 s at its start).
pub fn bridge_master(
    cfg: &Config,
    kind: ControllerKind,
    path: PathKind,
) -> Result<Master, CommandError> {
    let motion = Motion::new(cfg, kind, program(cfg, path)?);
    let master = Master::new(cfg, Box::new(motion));
    // A drive whose EDS lacks what the controller needs: refused before any bus is opened.
    match master.refusal() {
        Some(r) => Err(CommandError(r.to_string())),
        None => Ok(master),
    }
}

/// The bridge on `bus` with its control socket at `socket` (None: no socket) until a signal,
/// a `stop` request or `duration` in Running; then the arm is stopped. The socket is bound
/// before the boot (a second instance is refused at once) and removed at the end.
pub async fn serve_bridge(
    cfg: &Config,
    master: Master,
    bus: Bus,
    duration: Option<f64>,
    socket: Option<&Path>,
    status: bool,
    pacing: Pacing,
) -> Result<RunReport, CommandError> {
    serve_bridge_tapped(cfg, master, bus, duration, socket, status, pacing, None).await
}

/// How the cycle is timed (`--timer`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum CycleTimer {
    /// The cycle on a thread of its own, woken by an absolute monotonic timerfd (µs).
    #[default]
    Timerfd,
    /// The cycle on the main runtime, woken by tokio's millisecond timer wheel: how urcan timed
    /// it before the timerfd, kept to measure the difference (scripts/rt-bench.sh).
    Tokio,
}

/// The cycle's timing options of `urcan run` and `urcan demo --serve`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct CycleArgs {
    /// Real-time scheduling for the cycle thread as `[rt]` gives it (SCHED_FIFO, mlockall,
    /// a pre-faulted stack, CPU affinity): each setting applied where the system permits it,
    /// else one line saying which was refused and why.
    #[arg(long)]
    pub rt: bool,
    /// `timerfd`: the cycle on its own thread, µs timer; `tokio`: tokio's millisecond wheel on
    /// the main runtime (the former timing; with it --rt is refused). Default: `timerfd` for
    /// `urcan run`; for `urcan demo --serve` `tokio` unless --rt is given, because its
    /// emulated drives share the process: on a busy machine drives at normal priority answer
    /// a SYNC that leaves on time too late for the TPDO deadline, and the demo would fault on
    /// the machine's load, not on anything of the arm's.
    #[arg(long, value_enum)]
    pub timer: Option<CycleTimer>,
}

impl CycleArgs {
    /// These options with the timer settled: the one asked for, else `default`.
    pub fn with_default_timer(&self, default: CycleTimer) -> Self {
        Self {
            rt: self.rt,
            timer: Some(self.timer.unwrap_or(default)),
        }
    }

    /// The timer (`timerfd` where none was settled).
    fn timer(&self) -> CycleTimer {
        self.timer.unwrap_or_default()
    }

    /// The real-time settings to apply (None: none asked for, by `--rt` or `[rt] enabled`).
    fn rt(&self, cfg: &Config) -> Result<Option<crate::config::rt::RtConfig>, CommandError> {
        let wanted = self.rt || cfg.rt.enabled;
        if wanted && self.timer() == CycleTimer::Tokio {
            return Err(CommandError(
                "--rt needs the cycle thread (--timer timerfd): with --timer tokio the cycle \
                 shares the main runtime's thread"
                    .into(),
            ));
        }
        Ok(wanted.then(|| cfg.rt.clone()))
    }
}

/// [`serve_bridge`], with the frames of `tap` relayed to `subscribe_frames` clients.
#[allow(clippy::too_many_arguments)]
pub async fn serve_bridge_tapped(
    cfg: &Config,
    master: Master,
    bus: Bus,
    duration: Option<f64>,
    socket: Option<&Path>,
    status: bool,
    pacing: Pacing,
    tap: Option<crate::api::tap::FrameTap>,
) -> Result<RunReport, CommandError> {
    let cycle = CycleArgs {
        timer: Some(CycleTimer::Tokio),
        ..CycleArgs::default()
    };
    let bus = service::BusSource::Ready(bus);
    serve_bridge_with(
        cfg, master, bus, duration, socket, status, pacing, tap, &cycle, None,
    )
    .await
}

/// What `--zenoh` says in a binary built without the `zenoh` feature. The feature is off by
/// default: the `zenoh` crate and what it pulls in take longer to build than all of the rest
/// of urcan, once per profile.
pub const NO_ZENOH: &str = "--zenoh: this urcan was built without the Zenoh transport; \
     build it with `cargo build --release --features zenoh` (docs/zenoh.md)";

/// `--zenoh` and its options, shared by `urcan run` and `urcan demo --serve`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ZenohArgs {
    /// Put the bridge on Zenoh: ROS 2 topics as rmw_zenoh maps them (`/joint_states`,
    /// `/<arm>/tcp_pose`, `/diagnostics`), telemetry only unless peers authenticate
    /// (docs/zenoh.md). Peer mode, multicast scouting off unless --zenoh-config turns it on.
    #[arg(long)]
    pub zenoh: bool,
    /// Zenoh's own JSON5 configuration file (listen/connect endpoints, authentication, ACL).
    #[arg(long, requires = "zenoh")]
    pub zenoh_config: Option<std::path::PathBuf>,
    /// Listen on this endpoint (repeatable; replaces the file's), e.g. tcp/127.0.0.1:7447.
    #[arg(long, requires = "zenoh")]
    pub zenoh_listen: Vec<String>,
    /// Connect to this endpoint (repeatable; replaces the file's), e.g. a router's.
    #[arg(long, requires = "zenoh")]
    pub zenoh_connect: Vec<String>,
    /// This bridge's name on the network: the ROS 2 node and the `/<arm>/…` topics.
    #[arg(long, default_value = crate::net::options::DEFAULT_ARM, requires = "zenoh")]
    pub arm: String,
    /// ROS domain id (as ROS_DOMAIN_ID), 0..=232.
    #[arg(long, default_value_t = 0, requires = "zenoh")]
    pub ros_domain: u32,
    /// `/joint_states` and `/<arm>/tcp_pose` rate, Hz.
    #[arg(long, default_value_t = crate::net::options::DEFAULT_JOINT_STATES_HZ, requires = "zenoh")]
    pub joint_states_rate: f64,
}

impl ZenohArgs {
    /// The checked options (None without `--zenoh`); the config file is read here, so a bad
    /// one is refused before any bus opens.
    pub fn options(&self) -> Result<Option<crate::net::NetOptions>, CommandError> {
        if !self.zenoh {
            return Ok(None);
        }
        if !cfg!(feature = "zenoh") {
            return Err(CommandError(NO_ZENOH.into()));
        }
        #[cfg(feature = "zenoh")]
        let file = match &self.zenoh_config {
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .map_err(|e| CommandError(format!("--zenoh-config {}: {e}", p.display())))?;
                Some(
                    crate::net::options::parse_config(&text).map_err(|e| {
                        CommandError(format!("--zenoh-config {}: {e}", p.display()))
                    })?,
                )
            }
            None => None,
        };
        #[cfg(not(feature = "zenoh"))]
        let file = None;
        crate::net::NetOptions::new(
            &self.arm,
            self.ros_domain,
            file,
            self.zenoh_listen.clone(),
            self.zenoh_connect.clone(),
            self.joint_states_rate,
        )
        .map(Some)
        .map_err(CommandError)
    }
}

/// [`serve_bridge_tapped`] with the cycle timed as `cycle` says, on a bus opened where the
/// cycle runs ([`service::BusSource`]).
#[allow(clippy::too_many_arguments)]
pub async fn serve_bridge_with(
    cfg: &Config,
    master: Master,
    bus: service::BusSource,
    duration: Option<f64>,
    socket: Option<&Path>,
    status: bool,
    pacing: Pacing,
    tap: Option<crate::api::tap::FrameTap>,
    cycle: &CycleArgs,
    net: Option<&crate::net::NetOptions>,
) -> Result<RunReport, CommandError> {
    let rt = cycle.rt(cfg)?;
    let mut opts = RunOptions {
        duration: duration.map(Duration::from_secs_f64),
        status,
        pacing,
        ..RunOptions::default()
    };
    // Before the socket: a session that cannot open (an endpoint in use) refuses the run
    // before anything else is set up.
    #[cfg(not(feature = "zenoh"))]
    if net.is_some() {
        return Err(CommandError(NO_ZENOH.into()));
    }
    #[cfg(feature = "zenoh")]
    let network = match net {
        Some(n) => Some(start_network(n, cfg, &master).await?),
        None => None,
    };
    #[cfg(unix)]
    let server = match socket {
        Some(path) => {
            let server = crate::api::server::Server::bind(path).map_err(CommandError)?;
            tracing::info!("control socket {}", server.path().display());
            let (tx, rx) = service::inbox();
            let (events, _) = tokio::sync::broadcast::channel(1024);
            opts.inbox = Some(rx);
            opts.events = Some(events.clone());
            let csp = master.setup().mode == crate::canopen::cia402::word::ModeOfOperation::CSP;
            let bridge = crate::api::server::Bridge {
                commands: tx,
                telemetry: master.telemetry_slot(),
                events,
                arm: crate::model::Arm::from_config(cfg),
                info: crate::api::server::bridge_info(cfg, csp),
                frames: tap,
            };
            Some(tokio::spawn(server.serve(bridge)))
        }
        None => None,
    };
    #[cfg(not(unix))]
    let _ = (socket, tap);
    let r = match (cycle.timer(), bus) {
        #[cfg(target_os = "linux")]
        (CycleTimer::Timerfd, bus) => {
            service::run_on_cycle_thread(cfg, master, bus, opts, rt).await
        }
        #[cfg(not(target_os = "linux"))]
        (CycleTimer::Timerfd, _) => {
            let _ = rt;
            Err("--timer timerfd needs Linux: use --timer tokio".to_owned())
        }
        (CycleTimer::Tokio, service::BusSource::Ready(bus)) => {
            service::run(cfg, master, bus, opts).await
        }
        (CycleTimer::Tokio, service::BusSource::Open(open)) => match open() {
            Ok(bus) => service::run(cfg, master, bus, opts).await,
            Err(e) => Err(e),
        },
    }
    .map_err(CommandError);
    #[cfg(unix)]
    if let Some(s) = server {
        // Dropping the server task drops the listener, which removes the socket file.
        s.abort();
        let _ = s.await;
    }
    #[cfg(feature = "zenoh")]
    if let Some(n) = network {
        let summary = n.stop().await.map_err(CommandError)?;
        tracing::info!(
            "zenoh: {} /joint_states and {} /diagnostics samples published",
            summary.joint_states,
            summary.diagnostics
        );
    }
    r
}

/// Opens the bridge's Zenoh session and says at start what the network may do with it.
#[cfg(feature = "zenoh")]
async fn start_network(
    n: &crate::net::NetOptions,
    cfg: &Config,
    master: &Master,
) -> Result<crate::net::NetBridge, CommandError> {
    let bridge = crate::net::NetBridge::start(n.clone(), cfg, master.telemetry_slot())
        .await
        .map_err(CommandError)?;
    tracing::info!(
        "zenoh: session {} up, ROS 2 node /{} on domain {}",
        bridge.zid(),
        n.arm,
        n.domain
    );
    if !n.authenticates() {
        tracing::warn!(
            "zenoh: no authentication configured (--zenoh-config: transport.auth.usrpwd or \
             TLS client certificates): telemetry only, every command from the network is refused"
        );
    }
    Ok(bridge)
}

/// Runs the bridge on `iface` until a signal, a `stop` on the control socket (or `duration` in
/// Running), then stops the arm.
#[allow(clippy::too_many_arguments)]
pub fn run(
    cfg: &Config,
    iface: &str,
    kind: ControllerKind,
    path: PathKind,
    duration: Option<f64>,
    socket: Option<&Path>,
    pacing: Pacing,
    cycle: &CycleArgs,
    json: bool,
    record: Option<&Path>,
    net: Option<&crate::net::NetOptions>,
    out: &mut dyn Write,
) -> Result<RunReport, CommandError> {
    let cycle = &cycle.with_default_timer(CycleTimer::Timerfd);
    cycle.rt(cfg)?;
    // What can be refused without the interface is refused before it opens: the bus budget
    // and the control socket's path.
    let master = bridge_master(cfg, kind, path)?;
    if let budget::Verdict::Refuse(m) = master.budget().verdict() {
        return Err(CommandError(m));
    }
    #[cfg(unix)]
    if let Some(p) = socket {
        crate::api::server::Server::check_path(p)
            .map_err(|e| CommandError(format!("--socket {}: {e}", p.display())))?;
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let report = rt.block_on(async {
        // A full transmit queue is retried for an eighth of the cycle, then the frame is
        // given up and counted (`Master::send_failed`): the cycle never waits on it.
        let opts = crate::bus::SocketCanOptions {
            send_timeout: service::bridge_send_timeout(cfg),
            ..crate::bus::SocketCanOptions::default()
        };
        let name = iface.to_owned();
        // Opened where the cycle runs: its frames wake the cycle's own epoll.
        let open = move || {
            crate::bus::SocketCanBus::open_with(&name, &opts)
                .map(Bus::Socket)
                .map_err(|e| e.to_string())
        };
        let bus = service::BusSource::Open(Box::new(open));
        // No frame tap: on a real interface every client can read the bus itself (`urcan
        // pendant --iface`), which costs the bridge's cycle nothing. A recording reads it the
        // same way, on a socket and a thread of its own.
        let recording = match record {
            Some(p) => Some(record_socketcan(cfg, p, iface, &master)?),
            None => None,
        };
        let r = serve_bridge_with(
            cfg, master, bus, duration, socket, true, pacing, None, cycle, net,
        )
        .await;
        Ok::<_, CommandError>((r, recording.map(RecordingBus::finish).transpose()?))
    })?;
    let (report, recorded) = report;
    let report = report?;
    print_report(&report, json, out)?;
    if let Some(s) = &recorded {
        super::record::report(s, json, out)?;
    }
    if let Some(f) = &report.fault {
        return Err(CommandError(format!("stopped by a fault: {f}")));
    }
    Ok(report)
}

/// The final report of a run: JSON, or the lines a person reads.
fn print_report(report: &RunReport, json: bool, out: &mut dyn Write) -> Result<(), CommandError> {
    if json {
        writeln!(
            out,
            "{}",
            serde_json::to_string(&report).expect("serialisable")
        )?;
    } else {
        writeln!(
            out,
            "{} cycles ({} complete), {} TPDOs missing, {} late, {} frames dropped by the kernel",
            report.cycles,
            report.complete_cycles,
            report.tpdo_missing,
            report.tpdo_late,
            report
                .kernel_drops
                .map_or_else(|| "unknown".to_owned(), |n| n.to_string())
        )?;
        writeln!(out, "SYNC jitter p50 {:.0} us p99 {:.0} us; compute p50 {:.1} us p99 {:.1} us; SYNC->last RPDO p50 {:.0} us p99 {:.0} us",
            report.sync_jitter_us.p50, report.sync_jitter_us.p99, report.compute_us.p50, report.compute_us.p99,
            report.sync_to_last_rpdo_us.p50, report.sync_to_last_rpdo_us.p99)?;
        write!(out, "SYNC ")?;
        print_lateness_and_rt(report, out)?;
    }
    Ok(())
}

/// "lateness (T timer) p50 … max … us" and the real-time settings' lines, as the two reports
/// of `run` and `demo --serve` end.
fn print_lateness_and_rt(report: &RunReport, out: &mut dyn Write) -> Result<(), CommandError> {
    writeln!(
        out,
        "lateness ({} timer) p50 {:.0} us p99 {:.0} us max {:.0} us",
        report.timer,
        report.sync_lateness_us.p50,
        report.sync_lateness_us.p99,
        report.sync_lateness_us.max
    )?;
    for line in &report.rt {
        writeln!(out, "{line}")?;
    }
    Ok(())
}

/// `urcan demo --serve`: six emulated drives (plant on the wall clock) and the bridge in one
/// process on the in-process bus, with the control socket, until a signal or a `stop`. What a
/// pendant or `urcan jog` needs when no CAN interface is at hand. The socket relays the bus
/// (`subscribe_frames`); `faults` are injected into the drives (`--drive-fault`, on the
/// emulator's clock: seconds since it started).
#[allow(clippy::too_many_arguments)]
pub fn demo_serve(
    cfg: &Config,
    kind: ControllerKind,
    socket: &Path,
    duration: Option<f64>,
    faults: crate::emulator::FaultPlan,
    cycle: &CycleArgs,
    json: bool,
    record: Option<&Path>,
    net: Option<&crate::net::NetOptions>,
    out: &mut dyn Write,
) -> Result<RunReport, CommandError> {
    let default_timer = if cycle.rt || cfg.rt.enabled {
        CycleTimer::Timerfd
    } else {
        CycleTimer::Tokio
    };
    let cycle = &cycle.with_default_timer(default_timer);
    if let Some(rt) = cycle.rt(cfg)? {
        drives_realtime(&rt);
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let mut recorder = None;
    let report = rt.block_on(async {
        let bus = crate::bus::InProcessBus::with_capacity(1 << 16);
        let emu_end: Bus = bus.endpoint("emulator").into();
        let master_end: Bus = bus.endpoint("master").into();
        // A third endpoint sees every frame of both; its own bounded queue is all it can fill.
        let tap = crate::api::tap::channel();
        let fwd = tokio::spawn(crate::api::tap::forward(
            bus.endpoint("tap").into(),
            tap.clone(),
        ));
        let emu_opts = crate::emulator::EmulatorOptions {
            lockstep: false,
            solver: crate::emulator::Solver::FAST,
            start_pose: Some(crate::control::trajectory::COMFORTABLE_POSE),
            faults,
            ..crate::emulator::EmulatorOptions::default()
        };
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let mut sink = Vec::new();
        let cfg2 = cfg.clone();
        let emu = async move {
            crate::emulator::serve(&emu_end, &cfg2, emu_opts, &mut sink, async {
                let _ = stop_rx.await;
            })
            .await
        };
        let motion = Motion::new(cfg, kind, Program::Hold);
        let master = Master::new(cfg, Box::new(motion));
        if let Some(p) = record {
            // The in-process bus's times count from its creation, as the master's clock does.
            let rec = super::record::start_wall(cfg, p)?;
            master
                .telemetry_slot()
                .set_tap(rec.telemetry_tap())
                .map_err(CommandError::msg)?;
            record_tap(&tap, rec.frames())?;
            recorder = Some(rec);
        }
        let bridge = async {
            let r = serve_bridge_with(
                cfg,
                master,
                service::BusSource::Ready(master_end),
                duration,
                Some(socket),
                true,
                Pacing::Wall,
                Some(tap),
                cycle,
                net,
            )
            .await;
            let _ = stop_tx.send(());
            r
        };
        let (r, e) = tokio::join!(bridge, emu);
        fwd.abort();
        e.map_err(CommandError::msg)?;
        r
    });
    // Closed on every outcome: a stop, a fault, an error of the run.
    let recorded = recorder
        .map(|r| r.finish())
        .transpose()
        .map_err(CommandError)?;
    let report = report?;
    if json {
        print_report(&report, true, out)?;
    } else {
        write!(
            out,
            "{} cycles ({} complete), {} TPDOs missing; SYNC ",
            report.cycles, report.complete_cycles, report.tpdo_missing,
        )?;
        print_lateness_and_rt(&report, out)?;
    }
    if let Some(s) = &recorded {
        super::record::report(s, json, out)?;
    }
    Ok(report)
}

/// `demo --serve --rt`: the emulated drives (this thread's runtime) at SCHED_FIFO one below the
/// cycle's priority. They stand for hardware, which answers a SYNC whatever the machine's load:
/// at normal priority on a busy machine they would miss the TPDO deadline the real-time cycle
/// keeps, and the figures would be the emulator's, not the cycle's. Logged one line each.
#[cfg(target_os = "linux")]
fn drives_realtime(rt: &crate::config::rt::RtConfig) {
    let drives = crate::config::rt::RtConfig {
        priority: rt.priority.saturating_sub(1).max(1),
        // Memory is locked by the cycle thread (mlockall is the process's); the drives need no
        // particular CPU.
        lock_memory: false,
        cpus: Vec::new(),
        prefault_stack_kib: 0,
        ..rt.clone()
    };
    for o in crate::driver::rt::settings::apply(&drives) {
        if o.refused() {
            tracing::warn!("emulated drives: {o}");
        } else {
            tracing::info!("emulated drives: {o}");
        }
    }
}

#[cfg(not(target_os = "linux"))]
fn drives_realtime(_rt: &crate::config::rt::RtConfig) {}

/// Copies the frame tap's frames into a recording, on a thread of its own (the tap is a
/// broadcast: a recorder that falls behind loses frames, counted, and slows nobody).
fn record_tap(
    tap: &crate::api::tap::FrameTap,
    sink: crate::record::FrameSink,
) -> Result<(), CommandError> {
    use tokio::sync::broadcast::error::RecvError;
    let mut rx = tap.subscribe();
    std::thread::Builder::new()
        .name("urcan-record-tap".into())
        .spawn(move || loop {
            match rx.blocking_recv() {
                Ok(crate::api::tap::Tapped::Frame(f)) => sink.offer(f.t_us, &f.frame),
                Ok(crate::api::tap::Tapped::Lost(n)) | Err(RecvError::Lagged(n)) => sink.lost(n),
                Err(RecvError::Closed) => break,
            }
        })
        .map(|_| ())
        .map_err(|e| CommandError(format!("--record: starting the frame reader: {e}")))
}

/// A recording of `urcan run`: the recorder, and the thread that reads the interface.
struct RecordingBus {
    rec: crate::record::Recorder,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    reader: std::thread::JoinHandle<()>,
}

impl RecordingBus {
    fn finish(self) -> Result<crate::record::RecordSummary, CommandError> {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        let _ = self.reader.join();
        self.rec.finish().map_err(CommandError)
    }
}

/// Starts recording `urcan run`: the master's telemetry through its slot, and every frame on
/// `iface` from a listen-only socket of its own on its own thread (as candump would see the
/// bus: the bridge's frames and the drives'), its kernel timestamps laid on the master's clock.
fn record_socketcan(
    cfg: &Config,
    path: &Path,
    iface: &str,
    master: &Master,
) -> Result<RecordingBus, CommandError> {
    use std::sync::atomic::{AtomicBool, Ordering};
    let rec = super::record::start_wall(cfg, path)?;
    let epoch_ns = rec.epoch_ns();
    master
        .telemetry_slot()
        .set_tap(rec.telemetry_tap())
        .map_err(CommandError::msg)?;
    let sink = rec.frames();
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), String>>();
    let iface = iface.to_string();
    let stop2 = stop.clone();
    let reader = std::thread::Builder::new()
        .name("urcan-record-bus".into())
        .spawn(move || {
            let rt = match tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            {
                Ok(rt) => rt,
                Err(e) => {
                    let _ = ready_tx.send(Err(e.to_string()));
                    return;
                }
            };
            rt.block_on(async {
                let bus = match crate::bus::SocketCanBus::open(&iface) {
                    Ok(b) => b,
                    Err(e) => {
                        let _ = ready_tx.send(Err(format!("--record: opening {iface}: {e}")));
                        return;
                    }
                };
                let _ = ready_tx.send(Ok(()));
                let epoch_us = epoch_ns / 1000;
                while !stop2.load(Ordering::Relaxed) {
                    let ev =
                        tokio::time::timeout(std::time::Duration::from_millis(100), bus.recv())
                            .await;
                    match ev {
                        Ok(Ok(crate::bus::BusEvent::Frame {
                            frame,
                            timestamp_us,
                        })) => sink.offer(timestamp_us.saturating_sub(epoch_us), &frame),
                        Ok(Ok(crate::bus::BusEvent::Error(
                            crate::bus::BusErrorKind::RxOverflow { dropped },
                        ))) => sink.lost(dropped),
                        Ok(Ok(_)) | Err(_) => {}
                        Ok(Err(e)) => {
                            tracing::warn!("--record: reading {iface}: {e}");
                            break;
                        }
                    }
                }
            })
        })
        .map_err(|e| CommandError(format!("--record: starting the bus reader: {e}")))?;
    ready_rx
        .recv()
        .map_err(|_| CommandError("--record: the bus reader ended at once".into()))?
        .map_err(CommandError)?;
    Ok(RecordingBus { rec, stop, reader })
}

/// Where `urcan demo` runs the loop.
#[derive(Debug, Clone, Default)]
pub struct DemoOptions {
    /// A SocketCAN interface (e.g. vcan0): bridge and drives each on their own socket, on the
    /// wall clock. `None`: the in-process bus on the lock-step virtual clock.
    pub iface: Option<String>,
    /// The emulator's plant solver.
    pub solver: crate::emulator::Solver,
    /// With `iface`: the wall clock, or bus-paced (the frames and the figures of the
    /// in-process run, at any speed of the machine).
    pub pacing: Pacing,
    /// An MCAP recording of the four runs, one after the other on the virtual clock.
    pub record: Option<std::path::PathBuf>,
}

/// One closed-loop run on the link `opts` asks for.
fn demo_run(cfg: &Config, o: &SimOptions, opts: &DemoOptions) -> Result<SimReport, CommandError> {
    match &opts.iface {
        None => simulate(cfg, o).map_err(CommandError),
        #[cfg(target_os = "linux")]
        Some(iface) => {
            let mut link =
                crate::harness::wall::WallLink::open_paced(iface, 2, o.record_log, opts.pacing)
                    .map_err(CommandError)?;
            let r = crate::harness::sim::simulate_on(cfg, o, &mut link).map_err(CommandError)?;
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
    if let (Some(_), Some(i)) = (&opts.record, &opts.iface) {
        return Err(CommandError(format!(
            "--record with --iface {i}: the wall link does not hand its frames on; record the \
             in-process demo, or `urcan run --record` against `urcan emulate` on {i}"
        )));
    }
    let recorder = opts
        .record
        .as_deref()
        .map(|p| super::record::start_virtual(cfg, p))
        .transpose()?;
    let b = budget::compute(cfg, false);
    let on = match &opts.iface {
        None => "the in-process bus, lock-step virtual clock".to_string(),
        Some(i) => format!(
            "{i} (SocketCAN: bridge and drives on their own sockets), {}",
            match opts.pacing {
                Pacing::Wall => "wall clock",
                Pacing::Bus => "bus-paced virtual clock",
            }
        ),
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
            o.record = recorder.as_ref().map(super::record::sim_hooks);
            let mut r = demo_run(cfg, &o, opts)?;
            if let Some(rec) = &recorder {
                rec.restart();
            }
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
    if let Some(rec) = recorder {
        let s = rec.finish().map_err(CommandError)?;
        super::record::report(&s, false, out)?;
    }
    demo_jog(cfg, out_dir, opts.solver, out)?;
    Ok(reports)
}

/// The jog part of `urcan demo`: what `urcan jog` does against a running bridge, replayed on
/// the virtual clock through the control socket's parser, the same master and the emulated arm
/// (`harness::script`): 50 mm along base X, 50 mm along tool Z, 0.5 rad about tool Z, then
/// back along base X and tool Z, so the TCP ends where it started. A table of what the true TCP did, and a plot of its travel and speed.
const DEMO_JOG: &str = r#"
{"at": 0.1, "cmd": "status", "label": "start"}
{"at": 0.2, "cmd": "jog", "linear": [0.05, 0, 0], "frame": "base", "for": 1.0}
{"at": 1.8, "cmd": "status", "label": "base +X 50 mm"}
{"at": 1.9, "cmd": "jog", "linear": [0, 0, 0.05], "frame": "tool", "for": 1.0}
{"at": 3.5, "cmd": "status", "label": "tool +Z 50 mm"}
{"at": 3.6, "cmd": "jog", "angular": [0, 0, 0.5], "frame": "tool", "for": 1.0}
{"at": 5.2, "cmd": "status", "label": "tool RZ 0.5 rad"}
{"at": 5.3, "cmd": "jog", "linear": [-0.05, 0, 0], "frame": "base", "for": 1.0}
{"at": 6.9, "cmd": "status", "label": "base -X 50 mm"}
{"at": 7.0, "cmd": "jog", "linear": [0, 0, -0.05], "frame": "tool", "for": 1.0}
{"at": 8.6, "cmd": "status", "label": "tool -Z 50 mm"}
"#;

fn demo_jog(
    cfg: &Config,
    out_dir: &Path,
    solver: crate::emulator::Solver,
    out: &mut dyn Write,
) -> Result<(), CommandError> {
    use crate::harness::script::{orientation_change, parse_script, run_script, ScriptOptions};
    writeln!(out)?;
    write!(
        out,
        "jogging (sp, virtual clock, requests through the control socket's parser) ... "
    )?;
    out.flush()?;
    let steps = parse_script(DEMO_JOG).map_err(CommandError)?;
    let opts = ScriptOptions {
        solver,
        ..ScriptOptions::default()
    };
    let r = run_script(cfg, &steps, &opts).map_err(CommandError)?;
    if let Some(f) = &r.fault {
        return Err(CommandError(format!("the demo's jog: {f}")));
    }
    if let Some(o) = r.outcomes.iter().find(|o| !o.ok) {
        return Err(CommandError(format!(
            "the demo's jog: line {} ({}) refused: {}",
            o.line,
            o.cmd,
            o.error.as_deref().unwrap_or("?")
        )));
    }
    writeln!(out, "{} samples", r.series.len())?;
    writeln!(
        out,
        "| jog             | travel x, y, z (mm)    | TCP moved (mm) | rotation (mrad) |"
    )?;
    writeln!(
        out,
        "|-----------------|------------------------|----------------|-----------------|"
    )?;
    for w in r.snapshots.windows(2) {
        let (a, b) = (&w[0].tcp_true, &w[1].tcp_true);
        let d: Vec<f64> = (0..3)
            .map(|k| (b.position[k] - a.position[k]) * 1e3)
            .collect();
        let moved = d.iter().map(|x| x * x).sum::<f64>().sqrt();
        writeln!(
            out,
            "| {:<15} | {:>+6.2}, {:>+6.2}, {:>+6.2} | {:>14.2} | {:>15.2} |",
            w[1].label.as_deref().unwrap_or("?"),
            d[0],
            d[1],
            d[2],
            moved,
            orientation_change(&a.rotvec, &b.rotvec) * 1e3
        )?;
    }
    let (s, e) = (&r.start.position, &r.end.position);
    let back = ((0..3).map(|k| (e[k] - s[k]).powi(2)).sum::<f64>()).sqrt() * 1e3;
    writeln!(
        out,
        "peak TCP speed {:.1} mm/s commanded, {:.1} mm/s true (limit {:.0} mm/s); the TCP ends {:.2} mm from its start",
        r.peak_tcp_speed_ref * 1e3,
        r.peak_tcp_speed_true * 1e3,
        cfg.jog.tcp_speed * 1e3,
        back
    )?;
    let arm = crate::model::Arm::from_config(cfg);
    let plots = [out_dir.join("demo-jog.svg"), out_dir.join("demo-jog.png")];
    for p in &plots {
        crate::commands::plot::jog_plot(p, &arm, &r.series, cfg.jog.tcp_speed)
            .map_err(CommandError)?;
    }
    writeln!(
        out,
        "wrote {} and {}",
        plots[0].display(),
        plots[1].display()
    )?;
    Ok(())
}

/// The drives' profiles for controller `kind` (their boot plans and cyclic layouts from their
/// EDS files), or the refusal naming what a drive lacks — what `run`, `sim`, `busload` and
/// `tune` check before anything else.
pub fn drive_profiles(
    cfg: &Config,
    kind: ControllerKind,
) -> Result<Vec<crate::bridge::drive_profile::DriveProfile>, CommandError> {
    use crate::bridge::master::CycleController;
    let setup = Motion::new(cfg, kind, Program::Hold).setup();
    crate::bridge::drive_profile::profiles(cfg, &setup).map_err(|e| CommandError(e.to_string()))
}

/// `urcan busload`: the bus budget of the drives' layouts for controller `kind`.
pub fn busload(cfg: &Config, kind: ControllerKind) -> Result<budget::Budget, CommandError> {
    let layouts: Vec<_> = drive_profiles(cfg, kind)?
        .into_iter()
        .map(|p| p.layout)
        .collect();
    Ok(budget::compute_layouts(cfg, &layouts))
}
