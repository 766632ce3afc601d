//! The tokio driver: one loop that runs any sans-IO [`Service`] over a [`Bus`] on a [`Clock`].
//!
//! What every long-running peer on a real bus needs, written once: the order in which things
//! are looked at (a stop, then side inputs, then frames already received, then the peer's
//! deadline — with a guard so that a flood of frames cannot starve the timer), a transmit queue
//! that is full (the frame is handed back to the peer, [`Peer::send_failed`], and the loop goes
//! on), bus conditions ([`Peer::bus_condition`]), the kernel's receive-drop counter (read every
//! second and at the end, increases reported to the peer), and the end of the run
//! ([`Peer::finished`]). What time the peer is told is the clock's business ([`Clock`]), not
//! the peer's.

use std::future::Future;
use std::time::Duration;

use tokio::time::Instant;

use super::clock::{DriverClock, Pacing, DEFAULT_STALL_LIMIT};
use super::sync_paced::SyncPacedClock;
use super::wake::Wake;
use super::Peer;
use crate::bus::{Bus, BusError, BusEvent};
use crate::canopen::{CanFrame, Micros, Monotonic};

/// Frames handled in a row while the peer's timer is due before the timer runs anyway. After
/// the process was held up (a stall of the machine) the frames that arrived in time are queued
/// in the socket: they must be seen before the timer that would call them missing, so frames
/// come first; but a bus that never goes quiet must not stop the peer's own clock.
pub const MAX_FRAMES_IN_ROW: u32 = 64;

/// How often the kernel's receive-drop counter is read.
const KERNEL_DROPS_EVERY: Duration = Duration::from_secs(1);

/// What time a driven peer is told.
#[derive(Debug)]
pub enum Clock {
    /// The wall clock, or the bus-paced virtual clock ([`DriverClock`], [`Pacing`]).
    Paced(DriverClock),
    /// The emulated drives' SYNC-paced clock (`urcan emulate --clock sync`): one SYNC period
    /// per SYNC received, the wall clock in between (for at most a period) and when SYNCs stop.
    SyncPaced {
        /// The arithmetic.
        clock: SyncPacedClock,
        /// Wall time 0.
        epoch: Instant,
    },
}

impl Clock {
    /// The wall clock, starting now at 0.
    pub fn wall() -> Self {
        Self::paced(Pacing::Wall)
    }

    /// The wall or bus-paced clock, starting now at 0 (bus pacing holds a cycle for its
    /// frames at most [`DEFAULT_STALL_LIMIT`]).
    pub fn paced(pacing: Pacing) -> Self {
        Self::Paced(DriverClock::new(pacing, DEFAULT_STALL_LIMIT))
    }

    /// The SYNC-paced clock for a SYNC period of `period` µs, starting now at 0.
    pub fn sync_paced(period: Micros) -> Self {
        Self::SyncPaced {
            clock: SyncPacedClock::new(period),
            epoch: Instant::now(),
        }
    }

    /// The wall-clock instant of time 0.
    pub fn epoch(&self) -> Instant {
        match self {
            Self::Paced(c) => c.epoch(),
            Self::SyncPaced { epoch, .. } => *epoch,
        }
    }

    /// The wall-clock or bus-paced clock, if this is one (its pacing and hold counters).
    pub fn paced_clock(&self) -> Option<&DriverClock> {
        match self {
            Self::Paced(c) => Some(c),
            Self::SyncPaced { .. } => None,
        }
    }

    fn wall_us(epoch: Instant) -> Monotonic {
        Monotonic::from_micros(epoch.elapsed().as_micros() as u64)
    }

    /// The peer's time now, for events that are not frames (a stop, a bus condition).
    pub fn now(&mut self) -> Monotonic {
        match self {
            Self::Paced(c) => c.now(),
            Self::SyncPaced { clock, epoch } => clock.now(Self::wall_us(*epoch)),
        }
    }

    /// The time to hand the peer a received frame (`sync`: it is a SYNC) or a side input with.
    fn stamp(&mut self, sync: bool, next_deadline: Option<Monotonic>) -> Monotonic {
        match self {
            Self::Paced(c) => c.stamp(next_deadline),
            Self::SyncPaced { clock, epoch } => {
                let wall = Self::wall_us(*epoch);
                if sync {
                    clock.on_sync(wall)
                } else {
                    clock.now(wall)
                }
            }
        }
    }

    /// When to wake for `deadline`, given [`Peer::awaited_by`].
    fn wake_at(&mut self, deadline: Option<Monotonic>, awaited_by: Option<Monotonic>) -> Instant {
        match self {
            Self::Paced(c) => c.wake_at(deadline, awaited_by),
            Self::SyncPaced { .. } => match deadline {
                // Nothing due: look again soon (the loop's housekeeping runs on wake-ups).
                None => Instant::now() + Duration::from_millis(50),
                Some(d) => {
                    let now = self.now();
                    Instant::now() + Duration::from_micros(d.saturating_since(now))
                }
            },
        }
    }

    /// The wake-up for `deadline` came: the time to poll the peer with.
    fn fire(&mut self, deadline: Monotonic) -> Monotonic {
        match self {
            Self::Paced(c) => c.fire(Some(deadline)),
            Self::SyncPaced { .. } => self.now(),
        }
    }
}

/// A [`Peer`] as the tokio driver runs it for a whole process: how it starts, what it does with
/// a stop and with side inputs, and what it does between events. Separate from [`Peer`] because
/// the virtual-clock driver has none of these (it is called by its caller, instant by instant)
/// and because the side input is a type of the peer's own ([`Service::Input`]).
pub trait Service: Peer {
    /// What the inbox passed to [`drive`] carries (the master's commands with their reply
    /// channels); [`std::convert::Infallible`] for a peer without one.
    type Input;
    /// The frames the peer starts with (the master's NMT reset, the drives' boot-ups).
    fn start(&mut self, now: Monotonic, out: &mut Vec<CanFrame>);
    /// The stop future completed (a signal, the caller's stop). A peer that winds down (the
    /// master stops the arm) sends its frames and finishes later; one that can end at once
    /// reports [`Peer::finished`] from now on. Called once.
    fn stop(&mut self, now: Monotonic, out: &mut Vec<CanFrame>);
    /// A side input arrived.
    fn input(&mut self, input: Self::Input, now: Monotonic, out: &mut Vec<CanFrame>) {
        let _ = (input, now, out);
    }
    /// Once per turn of the loop, before it waits: report what happened, run what is not a
    /// deadline of the peer's (the master's `--duration`, its status line).
    fn turn(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
        let _ = (now, out);
    }
    /// Everything the last event caused is on the bus (or refused): for what must follow the
    /// sending (an answer to a command, a latency measured up to the last frame sent).
    fn flushed(&mut self) {}
    /// The kernel dropped `new` more frames from this peer's receive queue, `total` since the
    /// socket was opened: the peer fell behind, and those frames are gone without a trace.
    fn kernel_drops(&mut self, bus: &str, new: u64, total: u64) {
        let _ = (bus, new, total);
    }
    /// The kernel's receive-drop counter cannot be read (reported once).
    fn kernel_drops_unreadable(&mut self, bus: &str, error: &BusError) {
        let _ = (bus, error);
    }
}

/// The link to the bus broke: the run cannot go on.
#[derive(Debug, thiserror::Error)]
pub enum DriveError {
    /// A send failed for another reason than a full transmit queue.
    #[error("sending {frame} on {bus}: {source}")]
    Send {
        /// The frame.
        frame: CanFrame,
        /// The bus's name.
        bus: String,
        /// What failed.
        source: BusError,
    },
    /// The cycle's timer failed (a timerfd that cannot be armed or read).
    #[error("the cycle timer failed: {0}")]
    Timer(std::io::Error),
    /// Receiving failed.
    #[error("bus {bus} failed: {source}")]
    Receive {
        /// The bus's name.
        bus: String,
        /// What failed.
        source: BusError,
    },
}

/// How a driven run ended.
#[derive(Debug, Clone, Default)]
pub struct Drove {
    /// The kernel's receive-drop counter at the end (`None`: the bus has none, the in-process
    /// bus, or it could not be read).
    pub kernel_drops: Option<u64>,
}

/// The kernel's receive-drop counter as last read.
#[derive(Debug, Default)]
struct KernelDrops {
    seen: u64,
    unreadable: bool,
    last: Option<u64>,
}

impl KernelDrops {
    fn read<S: Service>(&mut self, bus: &Bus, service: &mut S) {
        match bus.kernel_drops() {
            None => {}
            Some(Ok(n)) => {
                self.last = Some(n);
                if n > self.seen {
                    service.kernel_drops(&bus.name(), n - self.seen, n);
                    self.seen = n;
                }
            }
            Some(Err(e)) => {
                self.last = None;
                if !self.unreadable {
                    self.unreadable = true;
                    service.kernel_drops_unreadable(&bus.name(), &e);
                }
            }
        }
    }
}

/// Sends `frames` in order. A frame the transmit queue has no room for (after the socket's
/// send timeout) goes back to the peer ([`Peer::send_failed`]) and is skipped, never waited
/// for: a cyclic peer's cycle goes on. Any other failure (interface down, I/O error) ends the
/// run.
async fn send_all<P: Peer + ?Sized>(
    bus: &Bus,
    peer: &mut P,
    frames: &[CanFrame],
    now: Monotonic,
) -> Result<(), DriveError> {
    for f in frames {
        match bus.send(f).await {
            Ok(()) => {}
            Err(BusError::TxBufferFull { .. }) => peer.send_failed(f, now),
            Err(e) => {
                return Err(DriveError::Send {
                    frame: *f,
                    bus: bus.name(),
                    source: e,
                })
            }
        }
    }
    Ok(())
}

/// Runs `service` on `bus` and `clock` until it is [`Peer::finished`]. `stop` is awaited
/// alongside (once it completes, [`Service::stop`]); `inbox` carries side inputs until every
/// sender is gone. Deadlines are waited for on tokio's timer ([`Wake::Tokio`]).
pub async fn drive<S: Service>(
    service: &mut S,
    bus: &Bus,
    clock: &mut Clock,
    stop: impl Future<Output = ()>,
    inbox: Option<tokio::sync::mpsc::Receiver<S::Input>>,
) -> Result<Drove, DriveError> {
    drive_timed(service, bus, clock, &mut Wake::Tokio, stop, inbox).await
}

/// [`drive`], waiting for deadlines with `wake` (the cycle's µs timer on the wall clock). The
/// clock decides when to wake and what time to tell the peer; `wake` only how the wait is done,
/// so the frames and times a peer sees are the same with either, but for the wake-up's
/// lateness.
pub async fn drive_timed<S: Service>(
    service: &mut S,
    bus: &Bus,
    clock: &mut Clock,
    wake_timer: &mut Wake,
    stop: impl Future<Output = ()>,
    mut inbox: Option<tokio::sync::mpsc::Receiver<S::Input>>,
) -> Result<Drove, DriveError> {
    tokio::pin!(stop);
    let mut stopped = false;
    // The peer's frames of each event, one buffer for the whole run.
    let mut out = Vec::new();
    let mut drops = KernelDrops::default();
    let mut next_drops_read = Instant::now();
    let mut frames_in_row = 0u32;

    let now = clock.now();
    service.start(now, &mut out);
    send_all(bus, service, &out, now).await?;
    service.flushed();
    loop {
        if Instant::now() >= next_drops_read {
            drops.read(bus, service);
            next_drops_read = Instant::now() + KERNEL_DROPS_EVERY;
        }
        out.clear();
        let now = clock.now();
        service.turn(now, &mut out);
        if !out.is_empty() {
            send_all(bus, service, &out, now).await?;
            service.flushed();
        }
        if service.finished() {
            break;
        }
        let deadline = service.next_deadline();
        let timer = clock.wake_at(deadline, service.awaited_by());
        // The counter's read shares the wake-up; it is not a deadline of the peer's.
        let for_deadline = timer <= next_drops_read;
        let wake = timer.min(next_drops_read);
        if wake > Instant::now() {
            frames_in_row = 0;
        }
        tokio::select! {
            biased;
            _ = &mut stop, if !stopped => {
                stopped = true;
                let now = clock.now();
                out.clear();
                service.stop(now, &mut out);
                send_all(bus, service, &out, now).await?;
                service.flushed();
            }
            input = async { inbox.as_mut().expect("guarded").recv().await }, if inbox.is_some() => {
                match input {
                    Some(input) => {
                        let now = clock.stamp(false, service.next_deadline());
                        out.clear();
                        service.input(input, now, &mut out);
                        send_all(bus, service, &out, now).await?;
                        service.flushed();
                    }
                    // Every sender is gone: no more inputs, the run goes on.
                    None => inbox = None,
                }
            }
            ev = bus.recv(), if frames_in_row < MAX_FRAMES_IN_ROW => {
                frames_in_row += 1;
                match ev {
                    Ok(BusEvent::Frame { frame, .. }) => {
                        let sync = frame.id() == crate::canopen::cob::SYNC;
                        let now = clock.stamp(sync, service.next_deadline());
                        out.clear();
                        service.handle_into(&frame, now, &mut out);
                        send_all(bus, service, &out, now).await?;
                        out.clear();
                        service.deferred_into(&mut out);
                        send_all(bus, service, &out, now).await?;
                        service.flushed();
                    }
                    Ok(BusEvent::Error(e)) => {
                        let now = clock.now();
                        service.bus_condition(&e, now);
                    }
                    Err(e) => return Err(DriveError::Receive { bus: bus.name(), source: e }),
                }
            }
            woke = wake_timer.until(wake) => {
                woke.map_err(DriveError::Timer)?;
                frames_in_row = 0;
                if let (true, Some(d)) = (for_deadline, deadline) {
                    let fired = clock.fire(d);
                    out.clear();
                    service.poll_into(fired, &mut out);
                    send_all(bus, service, &out, fired).await?;
                    service.flushed();
                }
            }
        }
    }
    drops.read(bus, service);
    Ok(Drove {
        kernel_drops: drops.last,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::{BusErrorKind, InProcessBus, InProcessEndpoint};

    /// What the fake peer saw, in order.
    #[derive(Debug, Clone, PartialEq, Eq)]
    enum Seen {
        Frame(u16),
        Poll(Micros),
        Condition,
        Refused(u16),
        Input(u32),
        Stop,
    }

    /// A peer with a list of deadlines: at each it sends one frame (id 0x100 + its index), and
    /// it is finished after the last (or after a stop).
    struct Fake {
        deadlines: Vec<Micros>,
        next: usize,
        seen: Vec<Seen>,
        stopped: bool,
        reply_to_frames: bool,
        drops: Vec<(u64, u64)>,
    }

    impl Fake {
        fn new(deadlines: &[Micros]) -> Self {
            Self {
                deadlines: deadlines.to_vec(),
                next: 0,
                seen: Vec::new(),
                stopped: false,
                reply_to_frames: false,
                drops: Vec::new(),
            }
        }
    }

    impl Peer for Fake {
        fn handle_into(&mut self, frame: &CanFrame, _now: Monotonic, out: &mut Vec<CanFrame>) {
            self.seen.push(Seen::Frame(frame.id()));
            if self.reply_to_frames {
                out.push(CanFrame::new(frame.id() + 1, &[]).unwrap());
            }
        }
        fn poll_into(&mut self, now: Monotonic, out: &mut Vec<CanFrame>) {
            self.seen.push(Seen::Poll(now.as_micros()));
            if self
                .deadlines
                .get(self.next)
                .is_some_and(|&d| d <= now.as_micros())
            {
                out.push(CanFrame::new(0x100 + self.next as u16, &[]).unwrap());
                self.next += 1;
            }
        }
        fn next_deadline(&self) -> Option<Monotonic> {
            self.deadlines
                .get(self.next)
                .map(|&d| Monotonic::from_micros(d))
        }
        fn bus_condition(&mut self, _kind: &BusErrorKind, _now: Monotonic) {
            self.seen.push(Seen::Condition);
        }
        fn send_failed(&mut self, frame: &CanFrame, _now: Monotonic) {
            self.seen.push(Seen::Refused(frame.id()));
        }
        fn finished(&self) -> bool {
            self.stopped || self.next == self.deadlines.len()
        }
    }

    impl Service for Fake {
        type Input = u32;
        fn start(&mut self, _now: Monotonic, out: &mut Vec<CanFrame>) {
            out.push(CanFrame::new(0x700, &[0]).unwrap());
        }
        fn stop(&mut self, _now: Monotonic, _out: &mut Vec<CanFrame>) {
            self.seen.push(Seen::Stop);
            self.stopped = true;
        }
        fn input(&mut self, input: u32, _now: Monotonic, _out: &mut Vec<CanFrame>) {
            self.seen.push(Seen::Input(input));
        }
        fn kernel_drops(&mut self, _bus: &str, new: u64, total: u64) {
            self.drops.push((new, total));
        }
    }

    fn ids(probe: &InProcessEndpoint) -> Vec<u16> {
        let mut v = Vec::new();
        while let Some(ev) = probe.try_recv() {
            if let BusEvent::Frame { frame, .. } = ev {
                v.push(frame.id());
            }
        }
        v
    }

    fn polls(seen: &[Seen]) -> Vec<Micros> {
        seen.iter()
            .filter_map(|s| match s {
                Seen::Poll(t) => Some(*t),
                _ => None,
            })
            .collect()
    }

    /// Where the first poll is among what the peer saw.
    fn first_poll(seen: &[Seen]) -> usize {
        seen.iter()
            .position(|s| matches!(s, Seen::Poll(_)))
            .expect("the peer was polled")
    }

    /// Deadlines fire in order, each polled at its own time on the bus-paced clock, and the
    /// run ends when the peer is finished.
    #[tokio::test(start_paused = true)]
    async fn deadlines_fire_and_a_finished_peer_ends_the_run() {
        let bus = InProcessBus::new();
        let probe = bus.endpoint("probe");
        let end: Bus = bus.endpoint("peer").into();
        let mut peer = Fake::new(&[1000, 2500, 7000]);
        let mut clock = Clock::paced(Pacing::Bus);
        let r = drive(&mut peer, &end, &mut clock, std::future::pending(), None)
            .await
            .unwrap();
        assert_eq!(polls(&peer.seen), [1000, 2500, 7000]);
        assert_eq!(ids(&probe), [0x700, 0x100, 0x101, 0x102]);
        // The in-process bus has no kernel counter.
        assert_eq!(r.kernel_drops, None);
        assert!(peer.drops.is_empty());
    }

    /// Frames already received come before a timer that is due: queued before the run, all of
    /// them are handled before the first poll.
    #[tokio::test(start_paused = true)]
    async fn frames_come_before_a_due_timer() {
        let bus = InProcessBus::new();
        let other = bus.endpoint("other");
        let end: Bus = bus.endpoint("peer").into();
        for i in 0..10 {
            other.send(&CanFrame::new(0x200 + i, &[]).unwrap());
        }
        let mut peer = Fake::new(&[0]);
        let mut clock = Clock::wall();
        drive(&mut peer, &end, &mut clock, std::future::pending(), None)
            .await
            .unwrap();
        let first_poll = first_poll(&peer.seen);
        assert_eq!(first_poll, 10, "{:?}", peer.seen);
        assert!(peer.seen[..10].iter().all(|s| matches!(s, Seen::Frame(_))));
    }

    /// A flood of frames cannot starve a due timer: after [`MAX_FRAMES_IN_ROW`] frames the
    /// timer runs, then the frames go on.
    #[tokio::test(start_paused = true)]
    async fn a_flood_of_frames_does_not_starve_the_timer() {
        let bus = InProcessBus::new();
        let other = bus.endpoint("other");
        let end: Bus = bus.endpoint("peer").into();
        for i in 0..100 {
            other.send(&CanFrame::new(0x200 + (i % 0x100), &[]).unwrap());
        }
        let mut peer = Fake::new(&[0, 1]);
        let mut clock = Clock::paced(Pacing::Bus);
        drive(&mut peer, &end, &mut clock, std::future::pending(), None)
            .await
            .unwrap();
        let first_poll = first_poll(&peer.seen);
        assert_eq!(first_poll, MAX_FRAMES_IN_ROW as usize, "{:?}", peer.seen);
    }

    /// A frame the transmit queue refuses goes back to the peer and the run goes on; a bus
    /// condition is handed over as such.
    #[tokio::test(start_paused = true)]
    async fn refused_frames_and_bus_conditions_reach_the_peer() {
        let bus = InProcessBus::new();
        let probe = bus.endpoint("probe");
        let ep = bus.endpoint("peer");
        ep.tx_refusals()
            .store(2, std::sync::atomic::Ordering::Relaxed);
        let end: Bus = ep.into();
        bus.inject_error(BusErrorKind::BusOff);
        let mut peer = Fake::new(&[1000, 2000, 3000]);
        let mut clock = Clock::paced(Pacing::Bus);
        drive(&mut peer, &end, &mut clock, std::future::pending(), None)
            .await
            .unwrap();
        // The start frame and the first deadline's were refused; the rest went out.
        assert_eq!(
            peer.seen
                .iter()
                .filter(|s| matches!(s, Seen::Refused(_)))
                .cloned()
                .collect::<Vec<_>>(),
            [Seen::Refused(0x700), Seen::Refused(0x100)]
        );
        assert!(peer.seen.contains(&Seen::Condition), "{:?}", peer.seen);
        assert_eq!(ids(&probe), [0x101, 0x102]);
    }

    /// Side inputs are handed to the peer; the stop future ends a peer that stops at once, and
    /// a frame's replies and its deferred work are sent.
    #[tokio::test(start_paused = true)]
    async fn inputs_and_stop_reach_the_peer() {
        let bus = InProcessBus::new();
        let other = bus.endpoint("other");
        let end: Bus = bus.endpoint("peer").into();
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        let mut peer = Fake::new(&[3_600_000_000]);
        peer.reply_to_frames = true;
        let mut clock = Clock::wall();
        let stop = async {
            tx.send(7).await.unwrap();
            other.send(&CanFrame::new(0x300, &[]).unwrap());
            tokio::time::sleep(Duration::from_millis(10)).await;
        };
        drive(&mut peer, &end, &mut clock, stop, Some(rx))
            .await
            .unwrap();
        assert_eq!(
            peer.seen,
            [Seen::Input(7), Seen::Frame(0x300), Seen::Stop],
            "{:?}",
            peer.seen
        );
        assert_eq!(ids(&other), [0x700, 0x301]);
    }

    /// The SYNC-paced clock: a SYNC is stamped one period after the last, whatever the wall
    /// says, and deadlines are slept on in its time.
    #[tokio::test(start_paused = true)]
    async fn sync_paced_clock_stamps_syncs_one_period_apart() {
        let mut c = Clock::sync_paced(2000);
        tokio::time::advance(Duration::from_millis(10)).await;
        assert_eq!(c.stamp(true, None), Monotonic::from_micros(10_000));
        tokio::time::advance(Duration::from_millis(5)).await;
        assert_eq!(c.stamp(true, None), Monotonic::from_micros(12_000));
        let at = c.wake_at(Some(Monotonic::from_micros(13_000)), None);
        assert_eq!(at - Instant::now(), Duration::from_micros(1000));
        assert!(c.paced_clock().is_none());
    }
}
