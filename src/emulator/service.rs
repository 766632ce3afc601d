//! The emulated drives on a real bus: [`serve`], the pure [`Emulator`] as a
//! [`crate::driver::Service`] of the generic tokio driver. `urcan emulate` prints what it writes;
//! `urcan demo --serve` and the tests of the bridge's tokio driver run it on the in-process bus.
//!
//! Frames from the bus go to [`Emulator::handle_into`] and the physics a SYNC owes runs once its
//! TPDOs are sent ([`Emulator::run_pending_into`]); deadlines are served by
//! [`Emulator::poll_into`]; every state change the drives log is written out. In lockstep (the
//! default) the plant advances one period per SYNC, its timers on the wall clock or (`--clock
//! sync`) on the SYNC-paced clock; with `--realtime` the plant follows the wall clock instead
//! (one [`Emulator::advance`] per millisecond). What is only true on a real machine is watched
//! and said: SYNC work longer than the period ([`RealTimeWatch`]) and frames the kernel dropped
//! from the receive queue (read by the driver).

use std::convert::Infallible;
use std::fmt::Display;
use std::future::Future;
use std::io::Write;
use std::time::{Duration, Instant};

use super::{Emulator, EmulatorOptions};
use crate::bus::{Bus, BusError, BusErrorKind};
use crate::canopen::{cob, CanFrame, Micros, Monotonic};
use crate::config::Config;
use crate::driver::{drive, Clock, DriveError, Peer, Service};

/// Why [`serve`] ended early.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The link to the bus broke.
    #[error(transparent)]
    Bus(#[from] DriveError),
    /// The log could not be written.
    #[error("writing the emulator's log: {0}")]
    Output(#[from] std::io::Error),
}

/// The period of the plant's wall-clock advance with `--realtime`, µs.
const REALTIME_TICK_US: Micros = 1000;

/// Runs the emulator on `bus` until `stop` completes, writing its log to `out` (a header line,
/// the drives' state changes, warnings, and a `stopped:` line with the figures). Returns the
/// emulator (for its stats).
pub async fn serve(
    bus: &Bus,
    cfg: &Config,
    opts: EmulatorOptions,
    out: &mut dyn Write,
    stop: impl Future<Output = ()>,
) -> Result<Emulator, ServeError> {
    serve_emulator(bus, Emulator::new(cfg, opts), out, stop).await
}

/// [`serve`] for drives built beforehand (e.g. [`Emulator::with_dictionaries`] from a device's
/// EDS); after the header line it writes the drives' notes ([`Emulator::notes`]: what they do in
/// place of objects their dictionaries lack), one `note:` line each.
pub async fn serve_emulator(
    bus: &Bus,
    emu: Emulator,
    out: &mut dyn Write,
    stop: impl Future<Output = ()>,
) -> Result<Emulator, ServeError> {
    let realtime = !emu.options().lockstep;
    let paced = emu.options().lockstep && emu.options().sync_clock;
    let period = emu.cycle_period_us();
    // `--clock sync`: the drives' timers on the plant's SYNC-paced time.
    let mut clock = if paced {
        Clock::sync_paced(period)
    } else {
        Clock::wall()
    };
    writeln!(
        out,
        "urcan emulate on {}: nodes {:?}, {} (SYNC period {} µs)",
        bus.name(),
        emu.nodes().iter().map(|n| n.id().get()).collect::<Vec<_>>(),
        if realtime { "real time" } else { "lockstep" },
        period
    )?;
    for n in emu.notes() {
        writeln!(out, "note: {n}")?;
    }
    let mut served = Served {
        emu,
        out,
        realtime,
        next_tick: Monotonic::from_micros(REALTIME_TICK_US),
        last_advance: Monotonic::ZERO,
        pace: RealTimeWatch::new(Duration::from_micros(period)),
        kernel_dropped: 0,
        sync_began: None,
        tx_lost: 0,
        last_tx_warning: None,
        stopped: false,
        failed: None,
    };
    drive(&mut served, bus, &mut clock, stop, None).await?;
    if let Some(e) = served.failed.take() {
        return Err(e.into());
    }
    let s = served.emu.stats();
    writeln!(
        served.out,
        "stopped: {} frames in, {} out, {} SYNCs, {} protocol errors, {} dropped, {} delayed, \
         {} dropped by the kernel; {}",
        s.rx,
        s.tx,
        s.syncs,
        s.protocol_errors,
        s.dropped,
        s.delayed,
        served.kernel_dropped,
        served.pace.summary()
    )?;
    Ok(served.emu)
}

/// The emulator as the tokio driver runs it; see the module docs.
struct Served<'a> {
    emu: Emulator,
    out: &'a mut dyn Write,
    /// `--realtime`: the plant follows the wall clock, advanced every [`REALTIME_TICK_US`].
    realtime: bool,
    next_tick: Monotonic,
    last_advance: Monotonic,
    pace: RealTimeWatch,
    /// The kernel's receive-drop counter as last reported.
    kernel_dropped: u64,
    /// A SYNC is being served since then (its TPDOs and its physics).
    sync_began: Option<Instant>,
    /// Frames the transmit queue refused, and when that was last said.
    tx_lost: u64,
    last_tx_warning: Option<Instant>,
    stopped: bool,
    /// The log could not be written: the run ends, and [`serve`] says why.
    failed: Option<std::io::Error>,
}

impl Served<'_> {
    fn say(&mut self, line: impl Display) {
        if self.failed.is_none() {
            if let Err(e) = writeln!(self.out, "{line}") {
                self.failed = Some(e);
            }
        }
    }
}

impl Peer for Served<'_> {
    fn handle_into(&mut self, frame: &CanFrame, now: Monotonic, out: &mut Vec<CanFrame>) {
        if frame.id() == cob::SYNC {
            self.sync_began = Some(Instant::now());
        }
        self.emu.handle_into(frame, now, out)
    }
    fn deferred_into(&mut self, out: &mut Vec<CanFrame>) {
        // A SYNC's physics, now that its TPDOs are on the bus.
        self.emu.run_pending_into(out)
    }
    fn poll_into(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        let tick = self.realtime && now >= self.next_tick;
        if tick {
            out.extend(self.emu.advance(now - self.last_advance));
            self.last_advance = now;
            // Ticks missed (the process was held up) are skipped, not caught up: the advance
            // above covered the time.
            self.next_tick =
                Monotonic::from_micros((now.as_micros() / REALTIME_TICK_US + 1) * REALTIME_TICK_US);
        }
        // Woken for the drives' own deadline (the tick's wake-up polls only when one is due).
        if !tick || self.emu.next_deadline().is_some_and(|d| d <= now) {
            self.emu.poll_into(now, out);
        }
    }
    fn next_deadline(&self) -> Option<Monotonic> {
        let own = self.emu.next_deadline();
        if self.realtime {
            Some(own.map_or(self.next_tick, |d| d.min(self.next_tick)))
        } else {
            own
        }
    }
    fn bus_condition(&mut self, kind: &BusErrorKind, _now: Monotonic) {
        self.say(format_args!("bus: {kind}"));
    }
    /// A drive's frame the transmit queue refused is lost, as on a saturated bus; the drives
    /// go on, and the loss is said (at most once a second, with the count).
    fn send_failed(&mut self, frame: &CanFrame, _now: Monotonic) {
        self.tx_lost += 1;
        if self
            .last_tx_warning
            .is_some_and(|t| t.elapsed() < Duration::from_secs(1))
        {
            return;
        }
        self.last_tx_warning = Some(Instant::now());
        let n = self.tx_lost;
        self.say(format_args!(
            "warning: the transmit queue is full: {frame} not sent ({n} frame(s) lost in all)"
        ));
    }
    fn finished(&self) -> bool {
        self.stopped || self.failed.is_some()
    }
}

impl Service for Served<'_> {
    type Input = Infallible;

    fn start(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        out.extend(self.emu.power_on(now));
        self.last_advance = now;
    }

    /// The drives have nothing to wind down: the run ends at once.
    fn stop(&mut self, _now: Monotonic, _out: &mut Vec<CanFrame>) {
        self.stopped = true;
    }

    fn turn(&mut self, _now: Monotonic, _out: &mut Vec<CanFrame>) {
        for ev in self.emu.take_events() {
            self.say(ev);
        }
        // An LSS store is the drives' non-volatile memory: it is on disk before the master
        // could power-cycle them.
        let path = self
            .emu
            .options()
            .lss
            .as_ref()
            .and_then(|o| o.state_file.clone());
        if let (Some(state), Some(path)) = (self.emu.take_stored(), path) {
            match std::fs::write(&path, state.to_text()) {
                Ok(()) => self.say(format_args!("LSS memory written to {}", path.display())),
                Err(e) => self.say(format_args!(
                    "warning: writing the LSS memory to {}: {e}; the drives will forget it",
                    path.display()
                )),
            }
        }
    }

    fn flushed(&mut self) {
        if let Some(began) = self.sync_began.take() {
            if let Some(w) = self.pace.sync(began.elapsed()) {
                self.say(w);
            }
        }
    }

    /// Without this the frames vanish, and the master sees SDO requests unanswered and SYNCs
    /// without TPDOs with no cause.
    fn kernel_drops(&mut self, bus: &str, new: u64, total: u64) {
        self.kernel_dropped = total;
        self.say(kernel_drop_warning(bus, new, total));
    }

    fn kernel_drops_unreadable(&mut self, _bus: &str, error: &BusError) {
        self.say(format_args!(
            "warning: {error}; frames the kernel drops will not be reported"
        ));
    }
}

/// The warning for `new` frames the kernel dropped from `bus`'s receive queue, `total` in all.
fn kernel_drop_warning(bus: &str, new: u64, total: u64) -> String {
    format!(
        "warning: the kernel dropped {new} frame(s) from {bus}'s receive queue ({total} in \
         all): the emulator fell behind; SDO requests and SYNCs among them went unanswered"
    )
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::{BusEvent, InProcessBus};

    #[test]
    fn kernel_drop_warning_names_the_new_and_the_total() {
        let w = kernel_drop_warning("vcan0", 7, 10);
        assert!(
            w.contains("dropped 7 frame(s) from vcan0") && w.contains("(10 in all)"),
            "{w}"
        );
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
