//! The bus view's frame log: the frames seen (relayed by the bridge or read from the
//! interface), filtered by node and kind, paused, with rates and load counted alongside
//! ([`super::rates`]) — counting goes on while the log is paused.

use super::rates::RateCounter;
use crate::api::tap::TappedFrame;
use crate::canopen::{CanFrame, CobKind};
use std::collections::VecDeque;

/// Which kinds of frame the log shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KindFilter {
    /// Everything.
    All,
    /// SYNC only.
    Sync,
    /// Transmit PDOs (drive → master).
    Tpdo,
    /// Receive PDOs (master → drive).
    Rpdo,
    /// SDO requests and responses.
    Sdo,
    /// Emergencies.
    Emcy,
    /// NMT commands.
    Nmt,
    /// Heartbeats and boot-ups.
    Heartbeat,
}

impl KindFilter {
    /// The next one in the cycle the filter key steps through.
    pub fn next(self) -> Self {
        use KindFilter::*;
        match self {
            All => Sync,
            Sync => Tpdo,
            Tpdo => Rpdo,
            Rpdo => Sdo,
            Sdo => Emcy,
            Emcy => Nmt,
            Nmt => Heartbeat,
            Heartbeat => All,
        }
    }

    /// For the view.
    pub fn label(self) -> &'static str {
        use KindFilter::*;
        match self {
            All => "all",
            Sync => "SYNC",
            Tpdo => "TPDO",
            Rpdo => "RPDO",
            Sdo => "SDO",
            Emcy => "EMCY",
            Nmt => "NMT",
            Heartbeat => "heartbeat",
        }
    }

    fn matches(self, k: CobKind) -> bool {
        use KindFilter::*;
        match self {
            All => true,
            Sync => k == CobKind::Sync,
            Tpdo => matches!(k, CobKind::Tpdo(..)),
            Rpdo => matches!(k, CobKind::Rpdo(..)),
            Sdo => matches!(k, CobKind::SdoTx(_) | CobKind::SdoRx(_)),
            Emcy => matches!(k, CobKind::Emcy(_)),
            Nmt => k == CobKind::Nmt,
            Heartbeat => matches!(k, CobKind::Heartbeat(_)),
        }
    }

    /// Kinds rare enough to be kept in the longer ring of [`BusMonitor`].
    fn rare(self) -> bool {
        matches!(self, KindFilter::Sdo | KindFilter::Emcy | KindFilter::Nmt)
    }
}

/// True for frames that are not part of the cyclic traffic (they would scroll out of the
/// main ring in a fraction of a second).
fn is_rare(k: CobKind) -> bool {
    !matches!(
        k,
        CobKind::Sync | CobKind::Tpdo(..) | CobKind::Rpdo(..) | CobKind::Heartbeat(_)
    )
}

/// The node a frame concerns: its COB-ID's node, or for an NMT command its target (0: all).
fn node_of(f: &CanFrame) -> Option<u8> {
    match CobKind::classify(f.id()) {
        CobKind::Emcy(n)
        | CobKind::Tpdo(_, n)
        | CobKind::Rpdo(_, n)
        | CobKind::SdoTx(n)
        | CobKind::SdoRx(n)
        | CobKind::Heartbeat(n) => Some(n.get()),
        CobKind::Nmt if f.len() == 2 => Some(f.data()[1]),
        _ => None,
    }
}

/// Frames kept for the log: ~2.5 s of the default cycle, and the rare kinds much longer.
const LOG_CAPACITY: usize = 16 * 1024;
const RARE_CAPACITY: usize = 1024;

/// The bus view's state.
#[derive(Debug, Clone)]
pub struct BusMonitor {
    /// Rates and load (they go on while the log is paused).
    pub rates: RateCounter,
    log: VecDeque<TappedFrame>,
    rare: VecDeque<TappedFrame>,
    /// The log is frozen (frames are still counted).
    pub paused: bool,
    /// Show only this node (None: all).
    pub node: Option<u8>,
    nodes: Vec<u8>,
    /// Show only this kind.
    pub kind: KindFilter,
    /// Frames lost on the way (relay lag, full queues), so far.
    pub lost: u64,
    /// Frames seen, so far.
    pub total: u64,
    /// Frames that arrived while paused.
    pub while_paused: u64,
    first_us: Option<u64>,
}

impl BusMonitor {
    /// A monitor whose node filter steps through `nodes` (drives, then the master).
    pub fn new(nodes: Vec<u8>) -> Self {
        Self {
            rates: RateCounter::new(1_000_000),
            log: VecDeque::with_capacity(LOG_CAPACITY),
            rare: VecDeque::with_capacity(RARE_CAPACITY),
            paused: false,
            node: None,
            nodes,
            kind: KindFilter::All,
            lost: 0,
            total: 0,
            while_paused: 0,
            first_us: None,
        }
    }

    /// Takes a batch of frames and the count lost before them.
    pub fn push(&mut self, frames: &[TappedFrame], lost: u64) {
        self.lost += lost;
        for f in frames {
            self.total += 1;
            self.first_us.get_or_insert(f.t_us);
            self.rates.push(f.t_us, &f.frame);
            if self.paused {
                self.while_paused += 1;
                continue;
            }
            let (ring, cap) = if is_rare(CobKind::classify(f.frame.id())) {
                (&mut self.rare, RARE_CAPACITY)
            } else {
                (&mut self.log, LOG_CAPACITY)
            };
            if ring.len() == cap {
                ring.pop_front();
            }
            ring.push_back(*f);
        }
    }

    /// Pause or resume the log.
    pub fn toggle_pause(&mut self) {
        self.paused = !self.paused;
        self.while_paused = 0;
    }

    /// Next node filter: all, each drive, the master, all.
    pub fn next_node(&mut self) {
        self.node = match self.node {
            None => self.nodes.first().copied(),
            Some(n) => self
                .nodes
                .iter()
                .position(|&x| x == n)
                .and_then(|i| self.nodes.get(i + 1).copied()),
        };
    }

    /// Next kind filter.
    pub fn next_kind(&mut self) {
        self.kind = self.kind.next();
    }

    /// Seconds since the first frame seen, for the log's time column.
    pub fn rel_s(&self, t_us: u64) -> f64 {
        t_us.saturating_sub(self.first_us.unwrap_or(t_us)) as f64 * 1e-6
    }

    /// The newest `n` frames that pass the filters, oldest first.
    pub fn visible(&self, n: usize) -> Vec<TappedFrame> {
        let matches = |f: &&TappedFrame| {
            self.kind.matches(CobKind::classify(f.frame.id()))
                && self
                    .node
                    .is_none_or(|want| node_of(&f.frame).is_some_and(|x| x == want || x == 0))
        };
        let mut out: Vec<TappedFrame> = if self.kind.rare() {
            self.rare
                .iter()
                .rev()
                .filter(matches)
                .take(n)
                .copied()
                .collect()
        } else if self.kind == KindFilter::All {
            // Both rings, merged newest first by timestamp.
            let (mut a, mut b) = (
                self.log.iter().rev().peekable(),
                self.rare.iter().rev().peekable(),
            );
            let mut v = Vec::with_capacity(n);
            while v.len() < n {
                let next = match (a.peek(), b.peek()) {
                    (Some(x), Some(y)) if y.t_us > x.t_us => b.next(),
                    (Some(_), _) => a.next(),
                    (None, Some(_)) => b.next(),
                    (None, None) => break,
                };
                if let Some(f) = next.filter(|f| matches(f)) {
                    v.push(*f);
                }
            }
            v
        } else {
            self.log
                .iter()
                .rev()
                .filter(matches)
                .take(n)
                .copied()
                .collect()
        };
        out.reverse();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(id: u16, data: &[u8]) -> CanFrame {
        CanFrame::new(id, data).unwrap()
    }

    #[test]
    fn filters_pause_and_rings() {
        let mut m = BusMonitor::new(vec![1, 2, 127]);
        let tf = |t: u64, id: u16, d: &[u8]| TappedFrame {
            t_us: t,
            frame: f(id, d),
        };
        let mut batch = vec![
            tf(0, 0x000, &[0x81, 0]),
            tf(1, 0x602, &[0x40, 0, 0x10, 0, 0, 0, 0, 0]),
        ];
        for i in 0..20_000u64 {
            batch.push(tf(10 + i, if i % 2 == 0 { 0x080 } else { 0x181 }, &[]));
        }
        batch.push(tf(30_000, 0x082, &[0x10, 0x23, 0x03, 0, 0, 0, 0, 0]));
        m.push(&batch, 4);
        assert_eq!((m.total, m.lost), (20_003, 4));
        // The NMT and the SDO scrolled out of the main ring but stay in the rare one.
        m.kind = KindFilter::Sdo;
        assert_eq!(m.visible(10).len(), 1);
        m.kind = KindFilter::Nmt;
        assert_eq!(m.visible(10)[0].frame.id(), 0x000);
        m.kind = KindFilter::All;
        let all = m.visible(5);
        assert_eq!(all.len(), 5);
        assert_eq!(all[4].frame.id(), 0x082, "newest last");
        assert!(all.windows(2).all(|w| w[0].t_us <= w[1].t_us));
        // Node 2: its EMCY and its SDO request; the NMT to all nodes; not SYNC or node 1.
        m.next_node();
        m.next_node();
        assert_eq!(m.node, Some(2));
        let ids: Vec<u16> = m.visible(10).iter().map(|f| f.frame.id()).collect();
        assert_eq!(ids, vec![0x000, 0x602, 0x082]);
        m.next_node();
        m.next_node();
        assert_eq!(m.node, None);
        // Paused: counted, not logged.
        m.toggle_pause();
        m.push(&[tf(40_000, 0x083, &[0x10, 0x23, 0x03, 0, 0, 0, 0, 0])], 0);
        assert_eq!(m.visible(1)[0].frame.id(), 0x082);
        assert_eq!((m.total, m.while_paused), (20_004, 1));
        m.toggle_pause();
        assert_eq!(m.kind.next().next(), KindFilter::Tpdo);
    }
}
