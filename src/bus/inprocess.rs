//! The in-process bus: the [`SyncBus`](super::SyncBus) hub with a tokio clock and async receive.
//!
//! It exists so the bridge and the emulator can run in one process, in tests and demos, with
//! exactly the delivery rules of the lockstep core (see [`super::sync`]) and the receive
//! semantics of a SocketCAN socket (no own frames unless asked for, filters, events for
//! conditions).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use tokio::sync::Notify;
use tokio::time::Instant;

use super::event::{BusErrorKind, BusEvent};
use super::filter::IdFilter;
use super::sync::{Hub, DEFAULT_QUEUE_CAPACITY};
use crate::canopen::CanFrame;

/// An in-process CAN bus with tokio-clock timestamps. Cloning gives another handle to the
/// same bus.
#[derive(Clone)]
pub struct InProcessBus {
    hub: Arc<Hub>,
    epoch: Instant,
}

impl std::fmt::Debug for InProcessBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InProcessBus")
            .field("endpoints", &self.hub.names())
            .finish()
    }
}

impl Default for InProcessBus {
    fn default() -> Self {
        Self::new()
    }
}

impl InProcessBus {
    /// A new bus; timestamps are µs of `tokio::time::Instant` since this call, so tests with
    /// paused time (`#[tokio::test(start_paused = true)]`) get exact, reproducible stamps.
    ///
    /// Needs no runtime to be created, but `tokio::time::Instant::now` under a paused clock
    /// must be called inside the runtime; create the bus there in such tests.
    pub fn new() -> Self {
        Self::with_capacity(DEFAULT_QUEUE_CAPACITY)
    }

    /// A bus whose endpoints each queue at most `capacity` frames.
    pub fn with_capacity(capacity: usize) -> Self {
        Self {
            hub: Hub::new(capacity),
            epoch: Instant::now(),
        }
    }

    /// Attaches a new endpoint; `name` is for diagnostics only.
    pub fn endpoint(&self, name: &str) -> InProcessEndpoint {
        let notify = Arc::new(Notify::new());
        let n2 = notify.clone();
        let id = self
            .hub
            .attach(name, Some(Arc::new(move || n2.notify_one())));
        InProcessEndpoint {
            hub: self.hub.clone(),
            id,
            notify,
            epoch: self.epoch,
            refusals: Arc::new(AtomicU64::new(0)),
        }
    }

    /// Delivers a bus condition to every endpoint (to test reactions to bus-off and the like).
    pub fn inject_error(&self, kind: BusErrorKind) {
        self.hub.inject_error(&kind);
    }

    /// Names of the attached endpoints, in delivery order.
    pub fn endpoint_names(&self) -> Vec<String> {
        self.hub.names()
    }
}

/// One node's async connection to an [`InProcessBus`]. Dropping it detaches it.
///
/// `send` and `recv` take `&self`, so one endpoint can be shared (e.g. in an `Arc`) between a
/// sending and a receiving task, as a socket can.
pub struct InProcessEndpoint {
    hub: Arc<Hub>,
    id: u64,
    notify: Arc<Notify>,
    epoch: Instant,
    /// Sends still to refuse as a full transmit queue would ([`Self::tx_refusals`]).
    refusals: Arc<AtomicU64>,
}

impl std::fmt::Debug for InProcessEndpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InProcessEndpoint")
            .field("name", &self.hub.name(self.id))
            .finish()
    }
}

impl InProcessEndpoint {
    fn now_us(&self) -> u64 {
        u64::try_from(self.epoch.elapsed().as_micros()).unwrap_or(u64::MAX)
    }

    /// Puts `frame` on the bus. Never blocks: an in-process bus has no transmit buffer to
    /// fill (a slow reader loses frames at its own receive queue, and is told so).
    pub fn send(&self, frame: &CanFrame) {
        self.hub.send(self.id, frame, Some(self.now_us()));
    }

    /// Sends `frame` through [`super::Bus::send`]: as [`Self::send`], unless sends are being
    /// refused ([`Self::tx_refusals`]), when it fails as a full SocketCAN transmit queue does.
    pub fn try_send(&self, frame: &CanFrame) -> Result<(), super::BusError> {
        let refused = self
            .refusals
            .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |n| n.checked_sub(1))
            .is_ok();
        if refused {
            return Err(super::BusError::TxBufferFull {
                iface: self.name(),
                frame: *frame,
                waited: std::time::Duration::ZERO,
            });
        }
        self.send(frame);
        Ok(())
    }

    /// A handle to the number of sends (through [`super::Bus::send`]) this endpoint refuses
    /// as if its transmit queue were full, for tests of what a sender does then: store n, and
    /// the next n sends fail with [`super::BusError::TxBufferFull`] and put nothing on the bus.
    pub fn tx_refusals(&self) -> Arc<AtomicU64> {
        self.refusals.clone()
    }

    /// The next event without waiting. Pending conditions (overflow, injected errors) come
    /// before queued frames: they describe the bus now.
    pub fn try_recv(&self) -> Option<BusEvent> {
        if let Some(kind) = self.hub.try_recv_error(self.id) {
            return Some(BusEvent::Error(kind));
        }
        self.hub
            .try_recv(self.id)
            .map(|(frame, timestamp_us)| BusEvent::Frame {
                frame,
                timestamp_us,
            })
    }

    /// Waits for the next event. Cancel-safe: dropping the future loses nothing.
    pub async fn recv(&self) -> BusEvent {
        loop {
            if let Some(ev) = self.try_recv() {
                return ev;
            }
            // `notify_one` leaves a permit when nobody waits, so a frame sent between the
            // check above and this await still wakes us.
            self.notify.notified().await;
        }
    }

    /// Enables or disables receiving this endpoint's own frames (off by default).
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

impl Drop for InProcessEndpoint {
    fn drop(&mut self) {
        self.hub.detach(self.id);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn f(id: u16, d: &[u8]) -> CanFrame {
        CanFrame::new(id, d).unwrap()
    }

    fn frame_of(ev: BusEvent) -> (CanFrame, u64) {
        match ev {
            BusEvent::Frame {
                frame,
                timestamp_us,
            } => (frame, timestamp_us),
            other => panic!("expected a frame, got {other:?}"),
        }
    }

    #[tokio::test]
    async fn fifo_fan_out_to_all_others() {
        let bus = InProcessBus::new();
        let a = bus.endpoint("a");
        let b = bus.endpoint("b");
        let c = bus.endpoint("c");
        for i in 0..100u16 {
            a.send(&f(i, &i.to_le_bytes()));
        }
        for ep in [&b, &c] {
            for i in 0..100u16 {
                assert_eq!(frame_of(ep.recv().await).0.id(), i);
            }
            assert!(ep.try_recv().is_none());
        }
        assert!(a.try_recv().is_none(), "no own frames by default");
    }

    #[tokio::test]
    async fn own_loopback_on_off() {
        let bus = InProcessBus::new();
        let a = bus.endpoint("a");
        let _b = bus.endpoint("b");
        a.set_recv_own(true);
        a.send(&f(7, &[1]));
        assert_eq!(frame_of(a.recv().await).0, f(7, &[1]));
        a.set_recv_own(false);
        a.send(&f(8, &[]));
        assert!(a.try_recv().is_none());
    }

    #[tokio::test(start_paused = true)]
    async fn timestamps_follow_the_tokio_clock() {
        let bus = InProcessBus::new();
        let a = bus.endpoint("a");
        let b = bus.endpoint("b");
        tokio::time::sleep(Duration::from_millis(2)).await;
        a.send(&f(0x80, &[]));
        tokio::time::sleep(Duration::from_millis(2)).await;
        a.send(&f(0x80, &[]));
        let t1 = frame_of(b.recv().await).1;
        let t2 = frame_of(b.recv().await).1;
        assert_eq!((t1, t2), (2000, 4000));
    }

    #[tokio::test]
    async fn recv_wakes_on_send_from_another_task() {
        let bus = InProcessBus::new();
        let a = bus.endpoint("a");
        let b = Arc::new(bus.endpoint("b"));
        let b2 = b.clone();
        let task = tokio::spawn(async move { frame_of(b2.recv().await).0 });
        tokio::task::yield_now().await;
        a.send(&f(0x123, &[9]));
        let got = tokio::time::timeout(Duration::from_secs(5), task)
            .await
            .expect("receiver woke")
            .unwrap();
        assert_eq!(got, f(0x123, &[9]));
    }

    #[tokio::test]
    async fn dropped_endpoint_is_detached() {
        let bus = InProcessBus::new();
        let a = bus.endpoint("a");
        let b = bus.endpoint("b");
        drop(b);
        assert_eq!(bus.endpoint_names(), vec!["a"]);
        a.send(&f(1, &[]));
        let c = bus.endpoint("c");
        a.send(&f(2, &[]));
        assert_eq!(frame_of(c.recv().await).0.id(), 2);
    }

    #[tokio::test]
    async fn conditions_are_events() {
        let bus = InProcessBus::with_capacity(1);
        let a = bus.endpoint("a");
        let b = bus.endpoint("b");
        a.send(&f(1, &[]));
        a.send(&f(2, &[]));
        bus.inject_error(BusErrorKind::BusOff);
        assert_eq!(
            b.recv().await,
            BusEvent::Error(BusErrorKind::RxOverflow { dropped: 1 })
        );
        assert_eq!(b.recv().await, BusEvent::Error(BusErrorKind::BusOff));
        assert_eq!(frame_of(b.recv().await).0.id(), 1);
        assert_eq!(a.recv().await, BusEvent::Error(BusErrorKind::BusOff));
    }

    #[tokio::test]
    async fn filters() {
        let bus = InProcessBus::new();
        let a = bus.endpoint("a");
        let b = bus.endpoint("b");
        b.set_filters(&[IdFilter::exact(0x701)]);
        a.send(&f(0x702, &[5]));
        a.send(&f(0x701, &[5]));
        assert_eq!(frame_of(b.recv().await).0.id(), 0x701);
        assert!(b.try_recv().is_none());
        assert_eq!(b.name(), "b");
    }
}
