//! The master on a real clock and a [`Bus`] (`urcan run`, `urcan demo --serve`): the pure
//! [`Master`] as a [`crate::driver::Service`] of the generic tokio driver, plus signals, the
//! command inbox and the once-a-second status line. All protocol decisions stay in the pure
//! core and the loop is the driver's; this file adds what only a process on a real clock has,
//! and measures what only a real clock can (period jitter, compute time, SYNC-to-RPDO latency).

use super::budget::Verdict;
use super::histogram::Histogram;
use super::master::{Command, Event, Fault, Master, Phase, Refusal};
use crate::bus::Bus;
use crate::canopen::{CanFrame, CobKind, Micros, Monotonic};
use crate::config::Config;
use crate::driver::clock::Pacing;
use crate::driver::{drive_timed, Clock, Wake};
use serde::Serialize;
use std::time::{Duration, Instant};

/// Percentiles of a sample set, µs.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Percentiles {
    /// Samples.
    pub count: usize,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Maximum.
    pub max: f64,
}

impl Percentiles {
    /// From a histogram (percentiles within 1.6 %, the count and maximum exact; see
    /// [`Histogram`]).
    pub fn of(h: &Histogram) -> Self {
        Self {
            count: h.count() as usize,
            p50: h.quantile(0.5),
            p99: h.quantile(0.99),
            max: h.max(),
        }
    }
}

/// What a run measured.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RunReport {
    /// SYNC cycles.
    pub cycles: u64,
    /// Cycles with every TPDO present.
    pub complete_cycles: u64,
    /// Missing TPDOs.
    pub tpdo_missing: u64,
    /// Late TPDOs.
    pub tpdo_late: u64,
    /// Period jitter: each SYNC-to-SYNC interval minus the period, µs (absolute).
    pub sync_jitter_us: Percentiles,
    /// How late each SYNC left against its ideal grid, µs, as cyclictest measures wake-up
    /// latency ([`super::lateness`]).
    pub sync_lateness_us: Percentiles,
    /// How the cycle waited for its deadlines: `tokio` (the timer wheel) or `timerfd`.
    pub timer: &'static str,
    /// The real-time settings asked for, one line each: applied, or refused and why.
    pub rt: Vec<String>,
    /// Time inside the master for the frame that completed a cycle (decode 6 TPDOs → 6 RPDOs), µs.
    pub compute_us: Percentiles,
    /// SYNC sent → last RPDO of that cycle sent, µs.
    pub sync_to_last_rpdo_us: Percentiles,
    /// Final phase.
    pub phase: Option<Phase>,
    /// Latched fault, if any.
    pub fault: Option<String>,
    /// The same fault, typed.
    pub fault_detail: Option<Fault>,
    /// The driver's pacing.
    pub pacing: Pacing,
    /// Bus pacing: cycles whose clock was held for late TPDOs (the machine was slower than
    /// the period), the wall time held in all, and holds that ran out (counted missing).
    pub held_cycles: u64,
    /// Wall time held, ms.
    pub held_ms: f64,
    /// Holds that ran out.
    pub holds_expired: u64,
    /// Frames the kernel dropped from the bridge's socket because its receive queue was full
    /// (SocketCAN only; `None` on the in-process bus, which drops nothing). Not zero means the
    /// bridge fell behind the bus: those frames are among the missing TPDOs.
    pub kernel_drops: Option<u64>,
    /// Conditions the bus reported (error frames, overflows, foreign frames).
    pub bus_conditions: u64,
    /// Frames not sent because the transmit queue was full (counted, never waited for).
    pub tx_dropped: u64,
}

/// A command for the running master and where its answer goes.
#[derive(Debug)]
pub struct Request {
    /// What the master is asked to do.
    pub command: Command,
    /// Accepted, or why not.
    pub reply: tokio::sync::oneshot::Sender<Result<(), Refusal>>,
}

/// Where a [`Request`]'s answer goes.
type Reply = tokio::sync::oneshot::Sender<Result<(), Refusal>>;

/// The sending side of a running master's inbox (cheap to clone, `Send`).
pub type CommandSender = tokio::sync::mpsc::Sender<Request>;

/// How [`run`] runs the master beyond what the configuration says: when it stops, where its
/// commands come from and its events and log lines go, how the cycle is timed.
#[derive(Debug, Default)]
pub struct RunOptions {
    /// Stop by itself after this long in Running (None: until a signal or a `Stop`).
    pub duration: Option<Duration>,
    /// Print the status line every second.
    pub status: bool,
    /// Commands from elsewhere (the control socket).
    pub inbox: Option<tokio::sync::mpsc::Receiver<Request>>,
    /// Every event the master reports is also sent here (a reader that lags loses the
    /// oldest; the cycle never waits).
    pub events: Option<tokio::sync::broadcast::Sender<Event>>,
    /// Wall clock (an arm) or bus-paced (tests between processes, slow machines).
    pub pacing: Pacing,
    /// The events and status lines go here instead of to `tracing` on the cycle's thread.
    pub log: Option<tokio::sync::mpsc::Sender<LogLine>>,
    /// Wait for deadlines on the µs timerfd instead of tokio's millisecond wheel (feature
    /// `rt`, Linux; real time only, so never with tokio's clock paused).
    pub timerfd: bool,
}

/// How severe a [`LogLine`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Normal operation.
    Info,
    /// Something to look at.
    Warn,
    /// A fault.
    Error,
}

/// A line the cycle reports (events, the status line), for a logger elsewhere.
pub type LogLine = (Level, String);

/// Where the cycle's log lines go: to `tracing` on the cycle's own thread, or through a
/// bounded channel to a logger on another runtime ([`run_on_cycle_thread`]), so that a slow
/// stderr (a pipe nobody drains) never blocks the cycle. Lines the channel has no room for
/// are counted and the count is logged with the next line that fits: never lost unsaid.
#[derive(Debug, Default)]
struct Log {
    tx: Option<tokio::sync::mpsc::Sender<LogLine>>,
    dropped: u64,
}

impl Log {
    fn emit(&mut self, level: Level, line: String) {
        let Some(tx) = &self.tx else {
            return log_line(level, &line);
        };
        if self.dropped > 0 {
            let note = format!(
                "{} log lines dropped (the logger fell behind)",
                self.dropped
            );
            if tx.try_send((Level::Warn, note)).is_ok() {
                self.dropped = 0;
            }
        }
        if tx.try_send((level, line)).is_err() {
            self.dropped += 1;
        }
    }
}

/// Logs one line with `tracing`.
pub fn log_line(level: Level, line: &str) {
    match level {
        Level::Info => tracing::info!("{line}"),
        Level::Warn => tracing::warn!("{line}"),
        Level::Error => tracing::error!("{line}"),
    }
}

/// A channel for [`RunOptions::inbox`] and its sender.
pub fn inbox() -> (CommandSender, tokio::sync::mpsc::Receiver<Request>) {
    tokio::sync::mpsc::channel(64)
}

/// How long the bridge's SocketCAN socket retries a full transmit queue before it gives a
/// frame up (counted, [`Master::send_failed`]): an eighth of the cycle, so a full queue never
/// holds up the cycle it is in.
pub fn bridge_send_timeout(cfg: &Config) -> Duration {
    Duration::from_micros(u64::from(cfg.bus.sync_period_us) / 8)
}

/// The master as the tokio driver runs it for `urcan run`: the pure [`Master`] plus what only a
/// process on a real clock has — the stop of a `--duration`, the events sent to subscribers,
/// the status line, and the wall-clock figures of [`RunReport`].
struct MasterService {
    master: Master,
    opts: RunOptions,
    /// Wall time 0 (the driver clock's epoch): the figures describe the machine, whatever the
    /// pacing.
    epoch: tokio::time::Instant,
    period: f64,
    /// The run's figures, in fixed memory (a service runs for days).
    jitter: Histogram,
    compute: Histogram,
    latency: Histogram,
    /// Period jitter since the last status line.
    jitter_window: Histogram,
    /// SYNC lateness since the last status line (the run's is the master's).
    lateness_window: Histogram,
    last_sync_at: Micros,
    sync_count: u64,
    running_since: Option<u64>,
    stop_requested: bool,
    saw_fault: bool,
    last_status: Instant,
    last_cycles: u64,
    /// A TPDO1 completed a cycle: its RPDOs' latency is measured once they are sent.
    completed_cycle: bool,
    /// The answer to a command, given once its frames are on the bus.
    reply: Option<(Reply, Result<(), Refusal>)>,
    log: Log,
}

impl MasterService {
    fn wall_us(&self) -> Micros {
        self.epoch.elapsed().as_micros() as Micros
    }

    fn report_events(&mut self) {
        for e in self.master.drain_events() {
            let level = if e.is_error() {
                Level::Error
            } else {
                Level::Info
            };
            self.log.emit(level, e.to_string());
            if let Some(tx) = &self.opts.events {
                let _ = tx.send(e);
            }
        }
    }

    fn status_line(&mut self) {
        let st = self.master.stats();
        let rate = (st.cycles - self.last_cycles) as f64 / self.last_status.elapsed().as_secs_f64();
        let p = Percentiles::of(&self.jitter_window);
        self.jitter_window.clear();
        let late = Percentiles::of(&self.lateness_window);
        self.lateness_window.clear();
        let words: Vec<String> = self
            .master
            .statuswords()
            .iter()
            .map(|s| s.map_or("----".into(), |w| format!("{w:04X}")))
            .collect();
        let line = format!(
            "{:?}: {:.0} cycles/s, jitter (last second) p50 {:.0} us p99 {:.0} us, SYNC late p99 {:.0} us max {:.0} us, missing {} late {}, statuswords [{}], bus load {:.0} % worst case",
            self.master.phase(), rate, p.p50, p.p99, late.p99, late.max, st.tpdo_missing, st.tpdo_late, words.join(" "),
            self.master.budget().load_max * 100.0
        );
        self.log.emit(Level::Info, line);
        self.last_cycles = st.cycles;
        self.last_status = Instant::now();
    }
}

impl crate::driver::Peer for MasterService {
    fn handle_into(&mut self, frame: &CanFrame, now: Monotonic, out: &mut Vec<CanFrame>) {
        let t = Instant::now();
        let from = out.len();
        self.master.handle_into(frame, now, out);
        let spent = t.elapsed().as_secs_f64() * 1e6;
        let rpdos = out[from..]
            .iter()
            .any(|f| matches!(CobKind::classify(f.id()), CobKind::Rpdo(..)));
        if rpdos && matches!(CobKind::classify(frame.id()), CobKind::Tpdo(1, _)) {
            self.compute.record(spent);
            self.completed_cycle = true;
        }
    }
    fn poll_into(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        let from = out.len();
        self.master.poll_into(now, out);
        if out[from..]
            .iter()
            .any(|f| f.id() == crate::canopen::cob::SYNC)
        {
            let now = self.wall_us();
            // Period jitter: how far each SYNC-to-SYNC interval is from the period.
            if self.sync_count > 0 {
                let j = ((now - self.last_sync_at) as f64 - self.period).abs();
                self.jitter.record(j);
                self.jitter_window.record(j);
            }
            self.sync_count += 1;
            self.last_sync_at = now;
            self.lateness_window
                .record(self.master.stats().sync_lateness.last_us as f64);
        }
    }
    fn next_deadline(&self) -> Option<Monotonic> {
        self.master.next_deadline()
    }
    fn bus_condition(&mut self, kind: &crate::bus::BusErrorKind, now: Monotonic) {
        self.master.bus_condition(kind, now)
    }
    fn send_failed(&mut self, frame: &CanFrame, now: Monotonic) {
        self.master.send_failed(frame, now)
    }
    fn finished(&self) -> bool {
        self.master.phase() == Phase::Stopped
    }
    fn awaited_by(&self) -> Option<Monotonic> {
        self.master.tpdos_due_by()
    }
}

impl crate::driver::Service for MasterService {
    type Input = Request;

    fn start(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        out.extend(self.master.start(now));
    }

    /// A signal: the arm is stopped (unless a stop is already under way), and the run ends
    /// when the master is Stopped.
    fn stop(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        if !self.stop_requested {
            self.stop_requested = true;
            out.extend(self.master.command(Command::Stop, now).unwrap_or_default());
        }
    }

    fn input(&mut self, input: Request, now: Monotonic, out: &mut Vec<CanFrame>) {
        let Request { command, reply } = input;
        if matches!(command, Command::Stop) {
            self.stop_requested = true;
        }
        let r = match self.master.command(command, now) {
            Ok(f) => {
                out.extend(f);
                Ok(())
            }
            Err(e) => Err(e),
        };
        self.reply = Some((reply, r));
    }

    fn turn(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        self.report_events();
        let phase = self.master.phase();
        self.saw_fault |= self.master.fault().is_some();
        if phase == Phase::Stopped {
            return;
        }
        if phase == Phase::Running && self.running_since.is_none() {
            self.running_since = Some(self.master.stats().cycles);
        }
        if let (Some(d), Some(s)) = (self.opts.duration, self.running_since) {
            // The duration is counted in SYNC cycles, and the stop waits for the current
            // cycle's TPDOs (at most 3/4 of a period): it comes between the same two cycles on
            // every clock, as on the virtual one.
            let cycles = (d.as_micros() as u64).div_ceil(self.period as u64);
            if !self.stop_requested
                && self.master.tpdos_due_by().is_none()
                && self.master.stats().cycles >= s + cycles
            {
                self.stop_requested = true;
                out.extend(self.master.command(Command::Stop, now).unwrap_or_default());
            }
        }
        if self.opts.status && self.last_status.elapsed() >= Duration::from_secs(1) {
            self.status_line();
        }
    }

    fn flushed(&mut self) {
        if std::mem::take(&mut self.completed_cycle) {
            self.latency
                .record((self.wall_us() - self.last_sync_at) as f64);
        }
        if let Some((tx, r)) = self.reply.take() {
            let _ = tx.send(r);
        }
    }

    fn kernel_drops(&mut self, bus: &str, new: u64, total: u64) {
        self.log.emit(
            Level::Warn,
            format!(
                "the kernel dropped {new} frames from the bridge's receive queue on {bus} \
                 ({total} in all): it fell behind"
            ),
        );
    }

    fn kernel_drops_unreadable(&mut self, _bus: &str, error: &crate::bus::BusError) {
        self.log.emit(
            Level::Warn,
            format!("cannot read the kernel's receive-drop counter: {error}"),
        );
    }
}

/// Stops on Ctrl-C or SIGTERM, saying which.
async fn signals() -> Result<impl std::future::Future<Output = ()>, String> {
    #[cfg(unix)]
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .map_err(|e| e.to_string())?;
    Ok(async move {
        #[cfg(unix)]
        let term = sigterm.recv();
        #[cfg(not(unix))]
        let term = std::future::pending::<Option<()>>();
        tokio::select! {
            _ = tokio::signal::ctrl_c() => tracing::info!("interrupt: stopping the arm"),
            _ = term => tracing::info!("SIGTERM: stopping the arm"),
        }
    })
}

/// Runs the master on a bus until stopped (signal, duration) or faulted, then stops the drives.
/// Refuses a configuration over the bus budget. The loop is the generic tokio driver
/// ([`crate::driver::drive`]) on the wall or bus-paced clock of `opts.pacing`.
pub async fn run(
    cfg: &Config,
    mut master: Master,
    bus: Bus,
    mut opts: RunOptions,
) -> Result<RunReport, String> {
    if let Some(r) = master.refusal() {
        return Err(r.to_string());
    }
    match master.budget().verdict() {
        Verdict::Refuse(m) => return Err(m),
        Verdict::Warn(m) => tracing::warn!("{m}"),
        Verdict::Ok => {}
    }
    if opts.duration.is_some() {
        // Nobody watches a run with a duration: a fault is stopped by the master itself.
        master.set_unattended(true);
    }
    let stop = signals().await?;
    let mut wake = timer(opts.timerfd).map_err(|e| format!("the cycle's timerfd: {e}"))?;
    let mut clock = Clock::paced(opts.pacing);
    let inbox = opts.inbox.take();
    let log = Log {
        tx: opts.log.take(),
        dropped: 0,
    };
    let mut service = MasterService {
        master,
        opts,
        epoch: clock.epoch(),
        period: cfg.bus.sync_period_us as f64,
        jitter: Histogram::new(),
        compute: Histogram::new(),
        jitter_window: Histogram::new(),
        lateness_window: Histogram::new(),
        latency: Histogram::new(),
        last_sync_at: 0,
        sync_count: 0,
        running_since: None,
        stop_requested: false,
        saw_fault: false,
        last_status: Instant::now(),
        last_cycles: 0,
        completed_cycle: false,
        reply: None,
        log,
    };
    let drove = drive_timed(&mut service, &bus, &mut clock, &mut wake, stop, inbox)
        .await
        .map_err(|e| e.to_string())?;
    let s = &mut service;
    let master = &s.master;
    let st = master.stats().clone();
    // A fault stopped by an unattended run is still the outcome to report.
    let phase = if s.saw_fault || master.fault().is_some() {
        Phase::Fault
    } else {
        master.phase()
    };
    let c = clock
        .paced_clock()
        .expect("the master runs on a paced clock");
    Ok(RunReport {
        cycles: st.cycles,
        complete_cycles: st.complete_cycles,
        tpdo_missing: st.tpdo_missing,
        tpdo_late: st.tpdo_late,
        sync_jitter_us: Percentiles::of(&s.jitter),
        sync_lateness_us: Percentiles::of(master.sync_lateness()),
        timer: wake.name(),
        rt: Vec::new(),
        compute_us: Percentiles::of(&s.compute),
        sync_to_last_rpdo_us: Percentiles::of(&s.latency),
        phase: Some(phase),
        fault: master.fault().map(|f| f.to_string()),
        fault_detail: master.fault().cloned(),
        pacing: c.pacing(),
        held_cycles: c.holds,
        held_ms: c.held_total.as_secs_f64() * 1e3,
        holds_expired: c.expired,
        kernel_drops: drove.kernel_drops,
        bus_conditions: st.bus_conditions,
        tx_dropped: st.tx_dropped,
    })
}

/// The cycle's way of waiting: the timerfd if asked for (and built in), else tokio's wheel.
fn timer(timerfd: bool) -> std::io::Result<Wake> {
    #[cfg(all(target_os = "linux", feature = "rt"))]
    if timerfd {
        return Wake::monotonic();
    }
    #[cfg(not(all(target_os = "linux", feature = "rt")))]
    if timerfd {
        return Err(std::io::Error::new(
            std::io::ErrorKind::Unsupported,
            "needs Linux and urcan's `rt` feature",
        ));
    }
    Ok(Wake::Tokio)
}

/// How [`run_on_cycle_thread`] gets its bus: one ready to move (the in-process bus), or one to
/// open on the cycle thread (a SocketCAN socket registers with the reactor of the runtime it is
/// opened in, and the cycle's frames must wake the cycle's epoll, not the caller's).
pub enum BusSource {
    /// Moved to the cycle thread as it is.
    Ready(Bus),
    /// Opened on the cycle thread.
    Open(Box<dyn FnOnce() -> Result<Bus, String> + Send>),
}

/// [`run`] on a thread of its own (`driver::rt::thread`), waiting for its deadlines on the µs
/// timerfd, with `rt`'s real-time settings applied to that thread (None: none asked for). The
/// caller's runtime keeps what is not the cycle (the control socket, subscribers); the settings'
/// outcomes are logged one line each and kept in [`RunReport::rt`].
#[cfg(all(target_os = "linux", feature = "rt"))]
pub async fn run_on_cycle_thread(
    cfg: &Config,
    master: Master,
    bus: BusSource,
    mut opts: RunOptions,
    rt: Option<crate::config::rt::RtConfig>,
) -> Result<RunReport, String> {
    use crate::driver::rt::{settings, thread};
    opts.timerfd = true;
    // The cycle's lines are logged here, on the caller's runtime.
    let (tx, mut rx) = tokio::sync::mpsc::channel::<LogLine>(256);
    opts.log = Some(tx);
    let logger = tokio::spawn(async move {
        while let Some((level, line)) = rx.recv().await {
            log_line(level, &line);
        }
    });
    let cfg = cfg.clone();
    let rx = thread::spawn_cycle("urcan-cycle", rt, move |outcomes| async move {
        settings::report(&outcomes);
        let bus = match bus {
            BusSource::Ready(b) => b,
            BusSource::Open(open) => open()?,
        };
        let mut r = run(&cfg, master, bus, opts).await?;
        r.rt = outcomes.iter().map(ToString::to_string).collect();
        Ok::<_, String>(r)
    })?;
    let r = thread::join(rx).await;
    // Every sender is gone with the cycle: the logger ends once it has written the rest.
    let _ = logger.await;
    r?
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bridge::motion::Motion;
    use crate::bus::{BusEvent, InProcessBus};
    use crate::control::ControllerKind;
    use crate::control::Program;
    use crate::emulator::fault::DriveFault;
    use crate::emulator::{EmulatorOptions, FaultPlan};

    /// The bridge (`pd`, hold, `duration`) against `urcan emulate`'s serve loop with `opts`, on
    /// an in-process bus; `probe` sees every frame. Returns the run's report and the emulator.
    async fn bridge_against_emulator(
        cfg: &Config,
        bus: &InProcessBus,
        opts: EmulatorOptions,
        duration: Duration,
    ) -> (RunReport, crate::emulator::Emulator) {
        let emu_end: Bus = bus.endpoint("emulator").into();
        let master_end: Bus = bus.endpoint("master").into();
        let motion = Motion::new(cfg, ControllerKind::Pd, Program::Hold);
        let master = Master::new(cfg, Box::new(motion));
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let mut sink = Vec::new();
        let emu = crate::emulator::serve(&emu_end, cfg, opts, &mut sink, async {
            let _ = stop_rx.await;
        });
        let bridge = async {
            let r = run(
                cfg,
                master,
                master_end,
                RunOptions {
                    duration: Some(duration),
                    ..RunOptions::default()
                },
            )
            .await;
            let _ = stop_tx.send(());
            r
        };
        let (r, e) =
            tokio::time::timeout(Duration::from_secs(30), async { tokio::join!(bridge, emu) })
                .await
                .expect("finished");
        (r.expect("run"), e.expect("emulator"))
    }

    /// An unattended run (with a duration) that faults must still stop the arm: quick stop to
    /// every drive, then disable and NMT pre-operational, and report the fault. It used to
    /// return at once, leaving the healthy drives enabled with their last torque.
    /// The master on the cycle thread (timerfd), the drives on this test's runtime: the run
    /// ends by its duration, and every SYNC sent was measured against its grid. Whether the
    /// machine kept the period is not asserted.
    #[cfg(all(target_os = "linux", feature = "rt"))]
    #[tokio::test(flavor = "current_thread")]
    async fn the_master_runs_on_the_cycle_thread() {
        let cfg = Config::preset("ur5").unwrap();
        let bus = InProcessBus::with_capacity(1 << 20);
        let emu_end: Bus = bus.endpoint("emulator").into();
        let master_end: Bus = bus.endpoint("master").into();
        let motion = Motion::new(&cfg, ControllerKind::Pd, Program::Hold);
        let master = Master::new(&cfg, Box::new(motion));
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let mut sink = Vec::new();
        let emu = crate::emulator::serve(
            &emu_end,
            &cfg,
            EmulatorOptions::default(),
            &mut sink,
            async {
                let _ = stop_rx.await;
            },
        );
        let bridge = async {
            let opts = RunOptions {
                duration: Some(Duration::from_millis(300)),
                ..RunOptions::default()
            };
            let r =
                run_on_cycle_thread(&cfg, master, BusSource::Ready(master_end), opts, None).await;
            let _ = stop_tx.send(());
            r
        };
        let (r, e) =
            tokio::time::timeout(Duration::from_secs(60), async { tokio::join!(bridge, emu) })
                .await
                .expect("finished");
        e.expect("emulator");
        let r = r.expect("run");
        assert_eq!(r.timer, "timerfd");
        assert!(r.rt.is_empty(), "no settings asked for: {:?}", r.rt);
        assert!(r.cycles > 0, "{r:?}");
        // Every SYNC's lateness is counted: one per cycle, and the stop's last SYNC when it
        // went out before the run ended.
        let n = r.sync_lateness_us.count as u64;
        assert!(
            n == r.cycles || n == r.cycles + 1,
            "{n} SYNCs for {} cycles",
            r.cycles
        );
        let j = r.sync_jitter_us.count as u64;
        assert!(
            j + 1 == n || j + 1 == r.cycles,
            "{j} jitter samples for {n} SYNCs"
        );
    }

    #[tokio::test(flavor = "current_thread")]
    async fn unattended_fault_quick_stops_disables_and_reports() {
        let cfg = Config::preset("ur5").unwrap();
        let bus = InProcessBus::with_capacity(1 << 20);
        let probe = bus.endpoint("probe");
        let opts = EmulatorOptions {
            faults: FaultPlan {
                drive_fault: vec![DriveFault {
                    node: 3,
                    at: Monotonic::from_micros(1_500_000),
                    code: 0x2310,
                }],
                ..FaultPlan::default()
            },
            ..EmulatorOptions::default()
        };
        let (r, _) = bridge_against_emulator(&cfg, &bus, opts, Duration::from_secs(20)).await;
        assert_eq!(r.phase, Some(Phase::Fault), "{r:?}");
        let f = r.fault.unwrap_or_default();
        assert!(f.contains("node 3") && f.contains("0x2310"), "{f}");
        let mut frames = Vec::new();
        while let Some(ev) = probe.try_recv() {
            if let BusEvent::Frame { frame, .. } = ev {
                frames.push(frame);
            }
        }
        let emcy = frames
            .iter()
            .position(|f| f.id() == 0x083 && f.data()[..2] == [0x10, 0x23])
            .expect("EMCY 0x2310 from node 3");
        let after = &frames[emcy..];
        let quick = after
            .iter()
            .position(|f| f.id() == 0x201 && f.data()[..2] == [0x02, 0x00])
            .expect("quick stop to node 1 after the fault");
        let preop = after
            .iter()
            .position(|f| f.id() == 0 && f.data() == [0x80, 0x00])
            .expect("NMT pre-operational after the fault");
        assert!(quick < preop);
        assert!(
            after[quick..preop]
                .iter()
                .any(|f| f.id() == 0x201 && f.data()[..2] == [0x00, 0x00]),
            "disable voltage to node 1 before pre-operational"
        );
    }

    /// Waits until the probe sees node 1 told to run (controlword 0x000F: the bridge is in
    /// Running), then returns the frames it saw.
    async fn until_running(probe: &crate::bus::InProcessEndpoint) -> Vec<CanFrame> {
        let mut seen = Vec::new();
        loop {
            if let BusEvent::Frame { frame, .. } = probe.recv().await {
                seen.push(frame);
                if frame.id() == 0x201 && frame.data()[..2] == [0x0F, 0x00] {
                    return seen;
                }
            }
        }
    }

    /// Bus-off of the master's controller (`CAN_ERR_BUSOFF`): a typed fault, quick stop of
    /// every drive, and the unattended stop completes (disable, pre-operational).
    #[tokio::test(flavor = "current_thread")]
    async fn bus_off_faults_and_quick_stops_the_drives() {
        let cfg = Config::preset("ur5").unwrap();
        let bus = InProcessBus::with_capacity(1 << 20);
        let probe = bus.endpoint("probe");
        let b2 = bus.clone();
        let injector = tokio::spawn(async move {
            let mut seen = until_running(&probe).await;
            b2.inject_error(crate::bus::BusErrorKind::BusOff);
            // Then everything until pre-operational.
            loop {
                if let BusEvent::Frame { frame, .. } = probe.recv().await {
                    seen.push(frame);
                    if frame.id() == 0 && frame.data() == [0x80, 0x00] {
                        return seen;
                    }
                }
            }
        });
        let (r, _) = bridge_against_emulator(
            &cfg,
            &bus,
            EmulatorOptions::default(),
            Duration::from_secs(20),
        )
        .await;
        assert_eq!(r.phase, Some(Phase::Fault), "{r:?}");
        assert_eq!(r.fault_detail, Some(Fault::BusOff), "{r:?}");
        assert!(
            r.fault.as_deref().unwrap_or("").contains("bus-off"),
            "{r:?}"
        );
        assert!(r.bus_conditions >= 1, "{r:?}");
        let frames = tokio::time::timeout(Duration::from_secs(5), injector)
            .await
            .expect("pre-operational seen")
            .expect("probe");
        let running = frames
            .iter()
            .position(|f| f.id() == 0x201 && f.data()[..2] == [0x0F, 0x00])
            .expect("running");
        for node in 1..=6u16 {
            assert!(
                frames[running..]
                    .iter()
                    .any(|f| f.id() == 0x200 + node && f.data()[..2] == [0x02, 0x00]),
                "quick stop to node {node} after the bus-off"
            );
        }
    }

    /// A full transmit queue loses the frames it refuses (counted), never blocks or ends the
    /// run: five refused sends in Running are ridden through and the run stops cleanly.
    #[tokio::test(flavor = "current_thread")]
    async fn full_transmit_queue_is_counted_and_ridden_through() {
        let cfg = stall_tolerant_ur5();
        let bus = InProcessBus::with_capacity(1 << 20);
        let probe = bus.endpoint("probe");
        let emu_end: Bus = bus.endpoint("emulator").into();
        let master_ep = bus.endpoint("master");
        let refusals = master_ep.tx_refusals();
        let master_end: Bus = master_ep.into();
        let injector = tokio::spawn(async move {
            until_running(&probe).await;
            refusals.store(5, std::sync::atomic::Ordering::Relaxed);
        });
        let motion = Motion::new(&cfg, ControllerKind::Pd, Program::Hold);
        let master = Master::new(&cfg, Box::new(motion));
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let mut sink = Vec::new();
        let emu = crate::emulator::serve(
            &emu_end,
            &cfg,
            EmulatorOptions::default(),
            &mut sink,
            async {
                let _ = stop_rx.await;
            },
        );
        let bridge = async {
            let r = run(
                &cfg,
                master,
                master_end,
                RunOptions {
                    duration: Some(Duration::from_secs(2)),
                    ..RunOptions::default()
                },
            )
            .await;
            let _ = stop_tx.send(());
            r
        };
        let (r, e) =
            tokio::time::timeout(Duration::from_secs(30), async { tokio::join!(bridge, emu) })
                .await
                .expect("finished");
        e.expect("emulator");
        let r = r.expect("a full queue does not end the run");
        injector.await.expect("injected");
        assert_eq!(r.tx_dropped, 5, "{r:?}");
        assert!(r.fault.is_none(), "{r:?}");
        assert_eq!(r.phase, Some(Phase::Stopped), "{r:?}");
    }

    /// `urcan emulate --realtime`: the plant follows the wall clock (1 ms ticks) instead of
    /// stepping one period per SYNC. The bridge boots it, holds the pose for 2 s on the
    /// in-process bus and stops cleanly, every drive answering every SYNC.
    #[tokio::test(flavor = "current_thread")]
    async fn realtime_emulator_closes_the_loop_with_the_bridge() {
        let cfg = stall_tolerant_ur5();
        let bus = InProcessBus::with_capacity(1 << 20);
        let opts = EmulatorOptions {
            lockstep: false,
            solver: crate::emulator::Solver::FAST,
            ..EmulatorOptions::default()
        };
        let (r, emu) = bridge_against_emulator(&cfg, &bus, opts, Duration::from_secs(2)).await;
        assert_eq!(r.phase, Some(Phase::Stopped), "{r:?}");
        assert!(r.fault.is_none(), "{r:?}");
        // Function, not speed: the drives answered and the plant ran on the wall clock. How
        // many of the 1000 cycles of 2 s were complete, and how far the plant got, measure the
        // machine (a loaded CI host stalls for hundreds of ms); they are printed.
        let plant_s = emu.plant_time_us() as f64 * 1e-6;
        eprintln!(
            "realtime emulator: {} cycles, {} complete, plant advanced {plant_s:.3} s",
            r.cycles, r.complete_cycles
        );
        assert!(r.complete_cycles >= 1, "drives did not answer: {r:?}");
        assert!(plant_s > 0.0, "the plant never advanced");
    }

    /// The UR5 preset for these wall-clock tests: they run beside the rest of `cargo test` on
    /// machines that stall (386 ms measured at load 8.4, enough for a drive to call the master's
    /// heartbeat lost and fault with EMCY 0x8130). What they test is the driver's function, so
    /// heartbeats time out after 20 periods and TPDO1 may be missing for 1000 cycles.
    fn stall_tolerant_ur5() -> Config {
        let mut cfg = Config::preset("ur5").unwrap();
        cfg.bus.heartbeat_timeout_factor = 20.0;
        cfg.bus.missed_tpdo_limit = 1000;
        cfg
    }
}
