//! Lock-step execution of sans-IO peers (the master, the emulated drives) on a virtual clock,
//! exchanging frames over the in-process [`SyncBus`]: as fast as the CPU allows, identical frame
//! for frame on every run, whatever the host's speed.
//!
//! Frames take no bus time here; ordering is FIFO per receiver, and everything a frame causes is
//! delivered before the clock advances. The CST timing (targets received in cycle n applied from
//! SYNC n + 1) lives in the drives, so it is the same as on a real bus.

use crate::bus::candump::format_line;
use crate::bus::sync::{SyncBus, SyncEndpoint};
use crate::canopen::{CanFrame, Monotonic};

/// The sans-IO peer this loop drives: the same trait as the tokio driver's
/// ([`crate::driver::Peer`]), implemented by the master (`bridge`) and the emulator beside
/// their own code. On the virtual clock only its first four methods matter.
pub use crate::driver::Peer;

/// How a closed loop's peers are connected and clocked: [`Lockstep`] (virtual clock, in-process
/// bus) or, on Linux, [`super::wall::WallLink`] (wall clock, one SocketCAN socket per peer).
/// `simulate` runs the same loop over either.
pub trait Link {
    /// Bus time.
    fn now(&self) -> Monotonic;
    /// Frames the peers have sent so far.
    fn frames(&self) -> u64;
    /// Sends frames from peer `i` now.
    fn inject(&mut self, i: usize, frames: &[CanFrame]) -> Result<(), String>;
    /// Delivers what is waiting, and what that causes, until nothing is.
    fn settle(&mut self, peers: &mut [&mut dyn Peer]) -> Result<(), String>;
    /// Runs to the earliest deadline (not beyond `until`), polling the peers due and
    /// delivering frames. Ok(false) once `until` is reached.
    fn step(&mut self, peers: &mut [&mut dyn Peer], until: Monotonic) -> Result<bool, String>;
    /// The candump `-L` lines of every frame sent, if recording.
    fn take_log(&mut self) -> Vec<String>;
    /// What the link is, for reports ("in-process bus, virtual clock", "vcan0, wall clock").
    fn describe(&self) -> String;
    /// Hands every frame sent from now on, with its bus time, to `tap` (a recording). A link
    /// that cannot says why.
    fn tap_frames(&mut self, tap: FrameTap) -> Result<(), String> {
        let _ = tap;
        Err(format!("{} cannot record its frames", self.describe()))
    }
}

/// Called with each frame a [`Link`] carries and its bus time, on the loop's thread: it must
/// only hand the frame on (a recorder's bounded channel).
pub type FrameTap = std::sync::Arc<dyn Fn(Monotonic, &CanFrame) + Send + Sync>;

impl Link for Lockstep {
    fn now(&self) -> Monotonic {
        self.now
    }
    fn frames(&self) -> u64 {
        self.frames
    }
    fn inject(&mut self, i: usize, frames: &[CanFrame]) -> Result<(), String> {
        Lockstep::inject(self, i, frames);
        Ok(())
    }
    fn settle(&mut self, peers: &mut [&mut dyn Peer]) -> Result<(), String> {
        Lockstep::settle(self, peers);
        Ok(())
    }
    fn step(&mut self, peers: &mut [&mut dyn Peer], until: Monotonic) -> Result<bool, String> {
        Ok(Lockstep::step(self, peers, until))
    }
    fn take_log(&mut self) -> Vec<String> {
        self.log.take().unwrap_or_default()
    }
    fn describe(&self) -> String {
        "in-process bus, lock-step virtual clock".to_string()
    }
    fn tap_frames(&mut self, tap: FrameTap) -> Result<(), String> {
        self.tap = Some(tap);
        Ok(())
    }
}

/// The virtual-clock loop over a set of peers.
pub struct Lockstep {
    bus: SyncBus,
    endpoints: Vec<SyncEndpoint>,
    now: Monotonic,
    /// candump `-L` lines of every frame, if recording.
    pub log: Option<Vec<String>>,
    frames: u64,
    /// The peers' output, reused for every call.
    out: Vec<CanFrame>,
    /// Where every frame goes besides the bus, if recording.
    tap: Option<FrameTap>,
}

/// Safety valve: a frame storm (peers answering each other forever) is a bug, not a run.
const MAX_FRAMES_PER_INSTANT: usize = 100_000;

impl Lockstep {
    /// A loop for `n` peers; peer i sends on endpoint i.
    pub fn new(n: usize, record: bool) -> Self {
        let bus = SyncBus::new();
        let endpoints = (0..n).map(|i| bus.endpoint(&format!("peer{i}"))).collect();
        Self {
            bus,
            endpoints,
            now: Monotonic::ZERO,
            log: record.then(Vec::new),
            frames: 0,
            out: Vec::new(),
            tap: None,
        }
    }

    /// Virtual time.
    pub fn now(&self) -> Monotonic {
        self.now
    }

    /// Frames carried so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Sends frames from peer `i` at the current instant.
    pub fn inject(&mut self, i: usize, frames: &[CanFrame]) {
        for f in frames {
            self.send(i, f);
        }
    }

    fn send(&mut self, i: usize, f: &CanFrame) {
        self.frames += 1;
        if let Some(log) = self.log.as_mut() {
            log.push(format_line(self.now.as_micros(), "vcan0", f));
        }
        if let Some(tap) = &self.tap {
            tap(self.now, f);
        }
        self.endpoints[i].send(f);
    }

    /// Delivers queued frames until every queue is empty.
    pub fn settle(&mut self, peers: &mut [&mut dyn Peer]) {
        let mut delivered = 0usize;
        loop {
            let mut any = false;
            for i in 0..peers.len() {
                while let Some(f) = self.endpoints[i].try_recv() {
                    any = true;
                    delivered += 1;
                    assert!(
                        delivered < MAX_FRAMES_PER_INSTANT,
                        "frame storm at t = {} us",
                        self.now
                    );
                    // On the virtual clock the deferred work is part of the same instant.
                    let mut out = std::mem::take(&mut self.out);
                    out.clear();
                    peers[i].handle_into(&f, self.now, &mut out);
                    peers[i].deferred_into(&mut out);
                    for o in &out {
                        self.send(i, o);
                    }
                    self.out = out;
                }
            }
            if !any {
                return;
            }
        }
    }

    /// Advances to the earliest deadline (not beyond `until`), polls every peer due, delivers.
    /// Returns false when `until` is reached.
    pub fn step(&mut self, peers: &mut [&mut dyn Peer], until: Monotonic) -> bool {
        let next = peers
            .iter()
            .filter_map(|p| p.next_deadline())
            .min()
            .unwrap_or(until)
            .max(self.now);
        if next > until {
            self.now = until;
            self.bus.set_time_us(until.as_micros());
            return false;
        }
        self.now = next;
        self.bus.set_time_us(next.as_micros());
        for i in 0..peers.len() {
            if peers[i].next_deadline().is_some_and(|d| d <= self.now) {
                let mut out = std::mem::take(&mut self.out);
                out.clear();
                peers[i].poll_into(self.now, &mut out);
                for o in &out {
                    self.send(i, o);
                }
                self.out = out;
            }
        }
        self.settle(peers);
        true
    }

    /// Runs until virtual time `until`, calling `each` after every instant.
    pub fn run_until(
        &mut self,
        peers: &mut [&mut dyn Peer],
        until: Monotonic,
        mut each: impl FnMut(Monotonic, &mut [&mut dyn Peer]),
    ) {
        while self.step(peers, until) {
            each(self.now, peers);
        }
    }
}
