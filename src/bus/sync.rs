//! The clock-free, runtime-free core of the in-process bus.
//!
//! A lockstep simulation runs the bridge and the emulator on a virtual clock: it must exchange
//! frames without tokio, without threads and without wall time, and get the same order every
//! run. [`SyncBus`] is that exchange. [`InProcessBus`](super::InProcessBus) is the same hub with
//! a tokio clock and wakers on top, so both have one set of semantics:
//!
//! - every frame sent by one endpoint is queued, in send order, at every *other* endpoint
//!   (and at the sender too if it enabled own-frame loopback), subject to that endpoint's
//!   acceptance filters;
//! - endpoints are served in creation order, so delivery is deterministic;
//! - a dropped endpoint leaves the bus: nothing more is queued for it;
//! - each receive queue is bounded (default [`DEFAULT_QUEUE_CAPACITY`]): a frame that finds it
//!   full is lost and counted, and the loss is reported as
//!   [`BusErrorKind::RxOverflow`] the next time that endpoint reads errors — the same thing a
//!   real socket buffer does, but never silent.

use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};

use super::event::BusErrorKind;
use super::filter::{accepts, IdFilter};
use crate::canopen::CanFrame;

/// Default receive-queue capacity per endpoint, in frames: about 4 s of the default cyclic
/// traffic at 500 Hz, so only a reader that has stopped loses frames.
pub const DEFAULT_QUEUE_CAPACITY: usize = 1 << 16;

type Waker = Arc<dyn Fn() + Send + Sync>;

struct Slot {
    name: String,
    frames: VecDeque<(CanFrame, u64)>,
    errors: VecDeque<BusErrorKind>,
    dropped: u64,
    recv_own: bool,
    filters: Vec<IdFilter>,
    waker: Option<Waker>,
}

struct HubInner {
    slots: BTreeMap<u64, Slot>,
    next_id: u64,
    capacity: usize,
    now_us: u64,
}

/// The shared state of one bus. Lock poisoning is ignored: the state is a set of queues that
/// stays consistent even if a holder panicked, and a bus must not take the process down.
pub(crate) struct Hub {
    inner: Mutex<HubInner>,
}

impl Hub {
    pub(crate) fn new(capacity: usize) -> Arc<Self> {
        Arc::new(Self {
            inner: Mutex::new(HubInner {
                slots: BTreeMap::new(),
                next_id: 0,
                capacity: capacity.max(1),
                now_us: 0,
            }),
        })
    }

    fn lock(&self) -> MutexGuard<'_, HubInner> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub(crate) fn attach(&self, name: &str, waker: Option<Waker>) -> u64 {
        let mut g = self.lock();
        let id = g.next_id;
        g.next_id += 1;
        g.slots.insert(
            id,
            Slot {
                name: name.to_owned(),
                frames: VecDeque::new(),
                errors: VecDeque::new(),
                dropped: 0,
                recv_own: false,
                filters: vec![IdFilter::ACCEPT_ALL],
                waker,
            },
        );
        id
    }

    pub(crate) fn detach(&self, id: u64) {
        self.lock().slots.remove(&id);
    }

    /// Queues `frame` at every endpoint that should see it; `timestamp_us` of `None` means
    /// "the hub's virtual clock".
    pub(crate) fn send(&self, from: u64, frame: &CanFrame, timestamp_us: Option<u64>) {
        let mut wake = Vec::new();
        {
            let mut g = self.lock();
            let ts = timestamp_us.unwrap_or(g.now_us);
            let cap = g.capacity;
            for (&id, slot) in g.slots.iter_mut() {
                if id == from && !slot.recv_own {
                    continue;
                }
                if !accepts(&slot.filters, frame.id()) {
                    continue;
                }
                if slot.frames.len() >= cap {
                    slot.dropped += 1;
                } else {
                    slot.frames.push_back((*frame, ts));
                }
                if let Some(w) = &slot.waker {
                    wake.push(w.clone());
                }
            }
        }
        for w in wake {
            w();
        }
    }

    pub(crate) fn inject_error(&self, kind: &BusErrorKind) {
        let mut wake = Vec::new();
        {
            let mut g = self.lock();
            for slot in g.slots.values_mut() {
                slot.errors.push_back(kind.clone());
                if let Some(w) = &slot.waker {
                    wake.push(w.clone());
                }
            }
        }
        for w in wake {
            w();
        }
    }

    pub(crate) fn try_recv(&self, id: u64) -> Option<(CanFrame, u64)> {
        self.lock().slots.get_mut(&id)?.frames.pop_front()
    }

    /// Next pending error for endpoint `id`, a pending overflow report first.
    pub(crate) fn try_recv_error(&self, id: u64) -> Option<BusErrorKind> {
        let mut g = self.lock();
        let slot = g.slots.get_mut(&id)?;
        if slot.dropped > 0 {
            let dropped = std::mem::take(&mut slot.dropped);
            return Some(BusErrorKind::RxOverflow { dropped });
        }
        slot.errors.pop_front()
    }

    pub(crate) fn pending(&self, id: u64) -> usize {
        self.lock().slots.get(&id).map_or(0, |s| {
            s.frames.len() + s.errors.len() + usize::from(s.dropped > 0)
        })
    }

    pub(crate) fn set_recv_own(&self, id: u64, on: bool) {
        if let Some(s) = self.lock().slots.get_mut(&id) {
            s.recv_own = on;
        }
    }

    pub(crate) fn set_filters(&self, id: u64, filters: &[IdFilter]) {
        if let Some(s) = self.lock().slots.get_mut(&id) {
            s.filters = filters.to_vec();
        }
    }

    pub(crate) fn names(&self) -> Vec<String> {
        self.lock().slots.values().map(|s| s.name.clone()).collect()
    }

    pub(crate) fn name(&self, id: u64) -> String {
        self.lock()
            .slots
            .get(&id)
            .map(|s| s.name.clone())
            .unwrap_or_default()
    }

    pub(crate) fn set_now_us(&self, t: u64) {
        self.lock().now_us = t;
    }

    pub(crate) fn now_us(&self) -> u64 {
        self.lock().now_us
    }
}

/// A clock-free in-process CAN bus for lockstep simulation (see the module docs for the
/// delivery rules). Cloning gives another handle to the same bus.
#[derive(Clone)]
pub struct SyncBus {
    hub: Arc<Hub>,
}

impl Default for SyncBus {
    fn default() -> Self {
        Self::new()
    }
}

impl std::fmt::Debug for SyncBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SyncBus")
            .field("endpoints", &self.hub.names())
            .finish()
    }
}

impl SyncBus {
    /// A bus with no endpoints, the virtual clock at 0 and the default queue capacity.
    pub fn new() -> Self {
        Self::with_capacity(DEFAULT_QUEUE_CAPACITY)
    }

    /// A bus whose endpoints each queue at most `capacity` frames (at least 1).
    pub fn with_capacity(capacity: usize) -> Self {
        Self {
            hub: Hub::new(capacity),
        }
    }

    /// Attaches a new endpoint; `name` is for diagnostics only.
    pub fn endpoint(&self, name: &str) -> SyncEndpoint {
        let id = self.hub.attach(name, None);
        SyncEndpoint {
            hub: self.hub.clone(),
            id,
        }
    }

    /// Sets the virtual clock that stamps frames sent from now on (µs). The simulation owns
    /// time; the bus only records it.
    pub fn set_time_us(&self, t: u64) {
        self.hub.set_now_us(t);
    }

    /// The virtual clock.
    pub fn time_us(&self) -> u64 {
        self.hub.now_us()
    }

    /// Delivers a bus condition (e.g. [`BusErrorKind::BusOff`]) to every endpoint, to test
    /// how the layers above react to it.
    pub fn inject_error(&self, kind: BusErrorKind) {
        self.hub.inject_error(&kind);
    }

    /// Names of the attached endpoints, in delivery order.
    pub fn endpoint_names(&self) -> Vec<String> {
        self.hub.names()
    }
}

/// One node's connection to a [`SyncBus`]. Dropping it detaches it from the bus.
pub struct SyncEndpoint {
    hub: Arc<Hub>,
    id: u64,
}

impl std::fmt::Debug for SyncEndpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SyncEndpoint")
            .field("name", &self.hub.name(self.id))
            .finish()
    }
}

impl SyncEndpoint {
    /// Puts `frame` on the bus, stamped with the bus's virtual clock. Never blocks.
    pub fn send(&self, frame: &CanFrame) {
        self.hub.send(self.id, frame, None);
    }

    /// The next received frame, if any.
    pub fn try_recv(&self) -> Option<CanFrame> {
        self.hub.try_recv(self.id).map(|(f, _)| f)
    }

    /// The next received frame with its virtual-clock timestamp (µs).
    pub fn try_recv_stamped(&self) -> Option<(CanFrame, u64)> {
        self.hub.try_recv(self.id)
    }

    /// The next pending bus condition: a receive-queue overflow report, or an injected error.
    /// Kept apart from frames so the lockstep loop reads frames without matching on events.
    pub fn try_recv_error(&self) -> Option<BusErrorKind> {
        self.hub.try_recv_error(self.id)
    }

    /// Frames and errors waiting to be read.
    pub fn pending(&self) -> usize {
        self.hub.pending(self.id)
    }

    /// Enables or disables receiving this endpoint's own frames (off by default, as on
    /// SocketCAN).
    pub fn set_recv_own(&self, on: bool) {
        self.hub.set_recv_own(self.id, on);
    }

    /// Replaces this endpoint's acceptance filters (see [`IdFilter`]).
    pub fn set_filters(&self, filters: &[IdFilter]) {
        self.hub.set_filters(self.id, filters);
    }

    /// The name given at creation.
    pub fn name(&self) -> String {
        self.hub.name(self.id)
    }
}

impl Drop for SyncEndpoint {
    fn drop(&mut self) {
        self.hub.detach(self.id);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(id: u16, d: &[u8]) -> CanFrame {
        CanFrame::new(id, d).unwrap()
    }

    #[test]
    fn fan_out_fifo_and_no_echo_by_default() {
        let bus = SyncBus::new();
        let a = bus.endpoint("a");
        let b = bus.endpoint("b");
        let c = bus.endpoint("c");
        for i in 0..10u8 {
            a.send(&f(0x100 + u16::from(i), &[i]));
        }
        for ep in [&b, &c] {
            let got: Vec<_> = std::iter::from_fn(|| ep.try_recv()).collect();
            assert_eq!(got.len(), 10);
            for (i, fr) in got.iter().enumerate() {
                assert_eq!(fr.data(), &[i as u8]);
            }
        }
        assert_eq!(a.try_recv(), None);
    }

    #[test]
    fn own_loopback_is_in_order_with_others() {
        let bus = SyncBus::new();
        let a = bus.endpoint("a");
        let b = bus.endpoint("b");
        a.set_recv_own(true);
        a.send(&f(1, &[]));
        b.send(&f(2, &[]));
        a.send(&f(3, &[]));
        let got: Vec<_> = std::iter::from_fn(|| a.try_recv().map(|x| x.id())).collect();
        assert_eq!(got, vec![1, 2, 3]);
        a.set_recv_own(false);
        a.send(&f(4, &[]));
        assert_eq!(a.try_recv(), None);
    }

    #[test]
    fn virtual_clock_stamps_frames() {
        let bus = SyncBus::new();
        let a = bus.endpoint("a");
        let b = bus.endpoint("b");
        bus.set_time_us(2000);
        a.send(&f(0x80, &[]));
        bus.set_time_us(4000);
        a.send(&f(0x80, &[]));
        assert_eq!(b.try_recv_stamped().unwrap().1, 2000);
        assert_eq!(b.try_recv_stamped().unwrap().1, 4000);
        assert_eq!(bus.time_us(), 4000);
    }

    #[test]
    fn dropped_endpoint_leaves_the_bus() {
        let bus = SyncBus::new();
        let a = bus.endpoint("a");
        let b = bus.endpoint("b");
        assert_eq!(bus.endpoint_names(), vec!["a", "b"]);
        drop(b);
        assert_eq!(bus.endpoint_names(), vec!["a"]);
        a.send(&f(1, &[])); // nobody listening: fine, like an empty vcan
        let c = bus.endpoint("c");
        assert_eq!(c.try_recv(), None, "a late joiner sees no history");
    }

    #[test]
    fn filters_apply_per_endpoint() {
        let bus = SyncBus::new();
        let a = bus.endpoint("a");
        let b = bus.endpoint("b");
        b.set_filters(&[IdFilter::new(0x180, 0x780)]);
        a.send(&f(0x181, &[]));
        a.send(&f(0x201, &[]));
        assert_eq!(b.try_recv().unwrap().id(), 0x181);
        assert_eq!(b.try_recv(), None);
        b.set_filters(&[]);
        a.send(&f(0x181, &[]));
        assert_eq!(b.try_recv(), None);
    }

    #[test]
    fn overflow_is_counted_and_reported_once() {
        let bus = SyncBus::with_capacity(2);
        let a = bus.endpoint("a");
        let b = bus.endpoint("b");
        for i in 0..5 {
            a.send(&f(i, &[]));
        }
        assert_eq!(b.pending(), 3);
        assert_eq!(
            b.try_recv_error(),
            Some(BusErrorKind::RxOverflow { dropped: 3 })
        );
        assert_eq!(b.try_recv_error(), None);
        assert_eq!(b.try_recv().unwrap().id(), 0);
        assert_eq!(b.try_recv().unwrap().id(), 1);
        assert_eq!(b.try_recv(), None);
    }

    #[test]
    fn injected_errors_reach_everyone() {
        let bus = SyncBus::new();
        let a = bus.endpoint("a");
        let b = bus.endpoint("b");
        bus.inject_error(BusErrorKind::BusOff);
        assert_eq!(a.try_recv_error(), Some(BusErrorKind::BusOff));
        assert_eq!(b.try_recv_error(), Some(BusErrorKind::BusOff));
        assert_eq!(b.name(), "b");
    }

    #[test]
    fn is_send_and_sync_for_threads() {
        fn check<T: Send + Sync>() {}
        check::<SyncBus>();
        check::<SyncEndpoint>();
    }
}
