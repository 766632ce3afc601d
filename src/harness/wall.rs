//! The closed loop on a real SocketCAN interface and the wall clock: each peer (the master, the
//! emulated drives) gets its own socket on the interface, so every frame crosses the kernel
//! exactly as between two processes, and `candump` on the interface sees all of it. Used by
//! `urcan demo --iface vcan0`; the loop itself is `sim::simulate_on`, the same code the virtual
//! clock runs.
//!
//! One peer at a time runs (a single thread): a frame is handed to the peer whose socket
//! received it, a deadline polls the peers that are due, and each peer's replies are written
//! before its deferred work (the emulator's physics) runs, as `urcan emulate` does.
//!
//! Two pacings ([`Pacing`]): on the wall clock the peers' time is real time, and a machine too
//! slow for the period loses cycles. Bus-paced, their time is virtual and advances to the next
//! deadline only once every frame sent has been received by the other peer's socket (each
//! socket counts what it received), and no faster than the wall clock: the frames are exactly
//! those of the in-process virtual clock ([`super::lockstep::Lockstep`]), at any speed.

use std::time::Duration;

use tokio::runtime::Runtime;
use tokio::time::Instant;

use super::lockstep::{Link, Peer};
use crate::bus::candump::format_line;
use crate::bus::{BusEvent, SocketCanBus};
use crate::canopen::{CanFrame, Monotonic};
use crate::driver::clock::Pacing;

/// Two peers on one SocketCAN interface, on the wall clock.
pub struct WallLink {
    rt: Runtime,
    iface: String,
    buses: Vec<SocketCanBus>,
    epoch: Instant,
    frames: u64,
    log: Option<Vec<String>>,
    /// Bus errors and foreign frames seen, for the report.
    notes: Vec<String>,
    pacing: Pacing,
    /// Bus pacing: the peers' time, and the wall instant it was anchored at.
    virt: Monotonic,
    anchor: (Instant, Monotonic),
    /// Frames each peer's socket sent and received.
    sent: Vec<u64>,
    received: Vec<u64>,
    /// The peers' output, reused for every call.
    out: Vec<CanFrame>,
}

/// Bus pacing: how long frames sent may take to reach the other socket before the link says
/// they were lost (vcan delivers in microseconds; a stalled machine in milliseconds).
const DELIVERY_LIMIT: Duration = Duration::from_secs(5);

impl WallLink {
    /// Opens one socket per peer on `iface` (two peers). `record` keeps a candump `-L` log of
    /// every frame the peers send.
    pub fn open(iface: &str, peers: usize, record: bool) -> Result<Self, String> {
        Self::open_paced(iface, peers, record, Pacing::Wall)
    }

    /// [`WallLink::open`] with a pacing.
    pub fn open_paced(
        iface: &str,
        peers: usize,
        record: bool,
        pacing: Pacing,
    ) -> Result<Self, String> {
        assert_eq!(peers, 2, "the wall-clock link joins two peers");
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| format!("tokio runtime: {e}"))?;
        let buses = rt.block_on(async {
            (0..peers)
                .map(|_| SocketCanBus::open(iface).map_err(|e| e.to_string()))
                .collect::<Result<Vec<_>, _>>()
        })?;
        Ok(Self {
            rt,
            iface: iface.to_string(),
            buses,
            epoch: Instant::now(),
            frames: 0,
            log: record.then(Vec::new),
            notes: Vec::new(),
            pacing,
            virt: Monotonic::ZERO,
            anchor: (Instant::now(), Monotonic::ZERO),
            sent: vec![0; peers],
            received: vec![0; peers],
            out: Vec::new(),
        })
    }

    /// Bus pacing: whether every frame a peer sent has reached every other peer's socket.
    fn delivered(&self) -> bool {
        let total: u64 = self.sent.iter().sum();
        (0..self.sent.len()).all(|i| self.received[i] >= total - self.sent[i])
    }

    /// Bus pacing: delivers until every frame sent has been received and handled.
    fn settle_counted(&mut self, peers: &mut [&mut dyn Peer]) -> Result<(), String> {
        let limit = Instant::now() + DELIVERY_LIMIT;
        while !self.delivered() {
            let until = self.micros(limit);
            match self.wait(until)? {
                Some((i, ev)) => self.handle_event(peers, i, ev)?,
                None => {
                    return Err(format!(
                        "{}: frames lost: the sockets sent {:?} and received {:?} after {:?}",
                        self.iface, self.sent, self.received, DELIVERY_LIMIT
                    ))
                }
            }
        }
        Ok(())
    }

    /// Bus pacing: one step of the virtual clock, paced by the wall.
    fn step_paced(
        &mut self,
        peers: &mut [&mut dyn Peer],
        until: Monotonic,
    ) -> Result<bool, String> {
        self.settle_counted(peers)?;
        let next = peers
            .iter()
            .filter_map(|p| p.next_deadline())
            .min()
            .unwrap_or(until)
            .max(self.virt);
        if next > until {
            self.virt = until;
            return Ok(false);
        }
        let (wall, at) = self.anchor;
        let due = wall + Duration::from_micros(next - at);
        self.rt
            .block_on(async { tokio::time::sleep_until(due).await });
        self.virt = next;
        for i in 0..peers.len() {
            if peers[i].next_deadline().is_some_and(|d| d <= next) {
                self.poll_peer(peers, i, next)?;
            }
        }
        self.settle_counted(peers)?;
        Ok(true)
    }

    /// What the link saw that was not a frame of the two peers (bus errors).
    pub fn notes(&self) -> &[String] {
        &self.notes
    }

    /// The link's time at wall instant `t`.
    fn micros(&self, t: Instant) -> Monotonic {
        Monotonic::from_micros(t.duration_since(self.epoch).as_micros() as u64)
    }

    fn send(&mut self, i: usize, frames: &[CanFrame]) -> Result<(), String> {
        for f in frames {
            self.rt
                .block_on(self.buses[i].send(f))
                .map_err(|e| format!("sending {f} on {}: {e}", self.iface))?;
            self.frames += 1;
            self.sent[i] += 1;
            let now = Link::now(self);
            if let Some(log) = self.log.as_mut() {
                log.push(format_line(now.as_micros(), &self.iface, f));
            }
        }
        Ok(())
    }

    /// Hands a received frame to peer `i`, writes its replies, then runs its deferred work.
    fn deliver(
        &mut self,
        peers: &mut [&mut dyn Peer],
        i: usize,
        frame: &CanFrame,
    ) -> Result<(), String> {
        let now = Link::now(self);
        let mut out = std::mem::take(&mut self.out);
        out.clear();
        peers[i].handle_into(frame, now, &mut out);
        let sent = self.send(i, &out);
        if sent.is_ok() {
            out.clear();
            peers[i].deferred_into(&mut out);
        }
        let sent = sent.and_then(|()| self.send(i, &out));
        self.out = out;
        sent
    }

    /// Polls peer `i` at `now` and writes what it sends.
    fn poll_peer(
        &mut self,
        peers: &mut [&mut dyn Peer],
        i: usize,
        now: Monotonic,
    ) -> Result<(), String> {
        let mut out = std::mem::take(&mut self.out);
        out.clear();
        peers[i].poll_into(now, &mut out);
        let sent = self.send(i, &out);
        self.out = out;
        sent
    }

    /// Waits up to `until` (bus µs) for an event on either socket.
    fn wait(&mut self, until: Monotonic) -> Result<Option<(usize, BusEvent)>, String> {
        let deadline = self.epoch + Duration::from_micros(until.as_micros());
        let (a, b) = (&self.buses[0], &self.buses[1]);
        self.rt.block_on(async {
            tokio::select! {
                biased;
                ev = a.recv() => ev.map(|e| Some((0, e))).map_err(|e| e.to_string()),
                ev = b.recv() => ev.map(|e| Some((1, e))).map_err(|e| e.to_string()),
                _ = tokio::time::sleep_until(deadline) => Ok(None),
            }
        })
    }

    fn handle_event(
        &mut self,
        peers: &mut [&mut dyn Peer],
        i: usize,
        ev: BusEvent,
    ) -> Result<(), String> {
        match ev {
            BusEvent::Frame { frame, .. } => {
                self.received[i] += 1;
                self.deliver(peers, i, &frame)
            }
            BusEvent::Error(kind) => {
                if i == 0 {
                    self.notes.push(format!("{}: {kind}", self.iface));
                }
                Ok(())
            }
        }
    }
}

impl Link for WallLink {
    fn now(&self) -> Monotonic {
        match self.pacing {
            Pacing::Wall => self.micros(Instant::now()),
            Pacing::Bus => self.virt,
        }
    }

    fn frames(&self) -> u64 {
        self.frames
    }

    fn inject(&mut self, i: usize, frames: &[CanFrame]) -> Result<(), String> {
        self.send(i, frames)
    }

    fn settle(&mut self, peers: &mut [&mut dyn Peer]) -> Result<(), String> {
        if self.pacing == Pacing::Bus {
            return self.settle_counted(peers);
        }
        // Whatever is already queued at the sockets; a frame in flight arrives within
        // microseconds on vcan, so a zero wait would race it: allow 200 µs of quiet.
        loop {
            let until = Link::now(self) + 200;
            match self.wait(until)? {
                Some((i, ev)) => self.handle_event(peers, i, ev)?,
                None => return Ok(()),
            }
        }
    }

    fn step(&mut self, peers: &mut [&mut dyn Peer], until: Monotonic) -> Result<bool, String> {
        if self.pacing == Pacing::Bus {
            return self.step_paced(peers, until);
        }
        let now = Link::now(self);
        if now >= until {
            return Ok(false);
        }
        let next = peers
            .iter()
            .filter_map(|p| p.next_deadline())
            .min()
            .unwrap_or(until)
            .clamp(now, until);
        if let Some((i, ev)) = self.wait(next)? {
            self.handle_event(peers, i, ev)?;
            return Ok(true);
        }
        let now = Link::now(self);
        for i in 0..peers.len() {
            if peers[i].next_deadline().is_some_and(|d| d <= now) {
                self.poll_peer(peers, i, now)?;
            }
        }
        Ok(now < until)
    }

    fn take_log(&mut self) -> Vec<String> {
        self.log.take().unwrap_or_default()
    }

    fn describe(&self) -> String {
        match self.pacing {
            Pacing::Wall => format!("{} (SocketCAN), wall clock", self.iface),
            Pacing::Bus => format!("{} (SocketCAN), bus-paced virtual clock", self.iface),
        }
    }
}
