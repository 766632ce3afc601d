//! Frame rates per COB-ID and bus load on the bus's own timestamps — so a rate is what the bus
//! carried, not how fast the pendant happened to read it — and what `urcan busload` predicts
//! for comparison.
//!
//! Load is counted exactly: each frame's bits including the stuff bits its actual content
//! needs (CRC-15 computed as the controller does), so the measured load falls inside the
//! no-stuffing .. worst-case range `urcan busload` predicts rather than being a guess within it.

use crate::canopen::{CanFrame, CobKind};
use crate::config::Config;
use std::collections::{BTreeMap, VecDeque};

/// Bits of a classic base data frame on the wire, stuff bits included: SOF, identifier, RTR,
/// IDE, r0, DLC, data and CRC are stuffed (34 + 8n bits before stuffing); CRC delimiter, ACK,
/// EOF and the 3-bit intermission follow unstuffed (13). Equals
/// [`crate::bridge::budget::frame_bits_min`] plus the stuff bits, and never exceeds
/// [`crate::bridge::budget::frame_bits_max`].
pub fn frame_bits(frame: &CanFrame) -> u32 {
    let mut bits: Vec<bool> = Vec::with_capacity(34 + 64);
    let push = |bits: &mut Vec<bool>, value: u32, n: u32| {
        for i in (0..n).rev() {
            bits.push((value >> i) & 1 == 1);
        }
    };
    bits.push(false); // SOF
    push(&mut bits, u32::from(frame.id()), 11);
    bits.extend([false, false, false]); // RTR (data frame), IDE (base), r0
    push(&mut bits, frame.len() as u32, 4);
    for &b in frame.data() {
        push(&mut bits, u32::from(b), 8);
    }
    let mut crc: u16 = 0;
    for &b in &bits {
        let next = b ^ (crc >> 14 & 1 == 1);
        crc = (crc << 1) & 0x7FFF;
        if next {
            crc ^= 0x4599;
        }
    }
    push(&mut bits, u32::from(crc), 15);
    let mut stuff = 0u32;
    let (mut last, mut run) = (bits[0], 0u32);
    for &b in &bits {
        if b == last {
            run += 1;
        } else {
            last = b;
            run = 1;
        }
        if run == 5 {
            // The stuff bit is the complement and starts a run of its own.
            stuff += 1;
            last = !b;
            run = 1;
        }
    }
    bits.len() as u32 + stuff + 13
}

/// Frames per second per COB-ID and the bus load over a sliding window of bus time.
#[derive(Debug, Clone)]
pub struct RateCounter {
    window_us: u64,
    entries: VecDeque<(u64, u16, u32)>,
    counts: BTreeMap<u16, u32>,
    bits: u64,
    first_us: Option<u64>,
    latest_us: u64,
}

impl RateCounter {
    /// A counter over the last `window_us` of bus time.
    pub fn new(window_us: u64) -> Self {
        Self {
            window_us: window_us.max(1),
            entries: VecDeque::new(),
            counts: BTreeMap::new(),
            bits: 0,
            first_us: None,
            latest_us: 0,
        }
    }

    /// Counts one frame received at `t_us`.
    pub fn push(&mut self, t_us: u64, frame: &CanFrame) {
        if self.first_us.is_some() && t_us + 1_000_000 < self.latest_us {
            // The clock went back by more than reordering explains: a new source.
            *self = Self::new(self.window_us);
        }
        self.first_us.get_or_insert(t_us);
        self.latest_us = self.latest_us.max(t_us);
        let bits = frame_bits(frame);
        self.entries.push_back((t_us, frame.id(), bits));
        *self.counts.entry(frame.id()).or_default() += 1;
        self.bits += u64::from(bits);
        while let Some(&(t, id, b)) = self.entries.front() {
            if t + self.window_us > self.latest_us {
                break;
            }
            self.entries.pop_front();
            self.bits -= u64::from(b);
            if let Some(c) = self.counts.get_mut(&id) {
                *c -= 1;
                if *c == 0 {
                    self.counts.remove(&id);
                }
            }
        }
    }

    /// Seconds of bus time the rates are over (the window, or less just after the start).
    pub fn span_s(&self) -> f64 {
        let since = self.first_us.map_or(0, |f| self.latest_us - f);
        since.min(self.window_us) as f64 * 1e-6
    }

    /// Frames per second of one COB-ID.
    pub fn rate(&self, id: u16) -> f64 {
        let s = self.span_s();
        if s <= 0.0 {
            return 0.0;
        }
        f64::from(self.counts.get(&id).copied().unwrap_or(0)) / s
    }

    /// Every COB-ID seen in the window with its rate, by identifier.
    pub fn rates(&self) -> Vec<(u16, f64)> {
        self.counts.keys().map(|&id| (id, self.rate(id))).collect()
    }

    /// Frames per second, all identifiers.
    pub fn total_rate(&self) -> f64 {
        let s = self.span_s();
        if s <= 0.0 {
            0.0
        } else {
            self.entries.len() as f64 / s
        }
    }

    /// Fraction of the bit time at `bitrate` the window's frames used.
    pub fn load(&self, bitrate: u32) -> f64 {
        let s = self.span_s();
        if s <= 0.0 || bitrate == 0 {
            0.0
        } else {
            self.bits as f64 / (f64::from(bitrate) * s)
        }
    }
}

/// What `urcan busload` counts per cycle, as rates per COB-ID (frames/s): SYNC, each drive's
/// TPDO1 and its RPDO (RPDO1 in CST, RPDO2 in CSP) once per period, and the heartbeats of
/// the drives and of the master at their periods. The cyclic part times the period is the
/// budget's `frames_per_cycle`.
pub fn predicted_rates(cfg: &Config, csp: bool) -> BTreeMap<u16, f64> {
    let b = &cfg.bus;
    let per_cycle = 1e6 / f64::from(b.sync_period_us);
    let mut m = BTreeMap::new();
    m.insert(0x080, per_cycle);
    for j in &cfg.joints {
        let n = u16::from(j.node_id);
        m.insert(0x180 + n, per_cycle);
        m.insert(if csp { 0x300 } else { 0x200 } + n, per_cycle);
        m.insert(0x700 + n, 1000.0 / f64::from(b.drive_heartbeat_ms));
    }
    m.insert(
        0x700 + u16::from(b.master_node_id),
        1000.0 / f64::from(b.master_heartbeat_ms),
    );
    m
}

/// A short name for a COB-ID: `SYNC`, `TPDO1 n3`, `HB n127`, ….
pub fn cob_label(id: u16) -> String {
    match CobKind::classify(id) {
        CobKind::Nmt => "NMT".into(),
        CobKind::Sync => "SYNC".into(),
        CobKind::Time => "TIME".into(),
        CobKind::Emcy(n) => format!("EMCY n{}", n.get()),
        CobKind::Tpdo(k, n) => format!("TPDO{k} n{}", n.get()),
        CobKind::Rpdo(k, n) => format!("RPDO{k} n{}", n.get()),
        CobKind::SdoTx(n) => format!("SDOtx n{}", n.get()),
        CobKind::SdoRx(n) => format!("SDOrx n{}", n.get()),
        CobKind::Heartbeat(n) => format!("HB n{}", n.get()),
        CobKind::Unknown => "other".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bridge::budget::{compute, frame_bits_max, frame_bits_min};
    use proptest::prelude::*;

    fn f(id: u16, data: &[u8]) -> CanFrame {
        CanFrame::new(id, data).unwrap()
    }

    #[test]
    fn exact_bits_of_known_frames() {
        // All 34 stuffed bits zero (the CRC of zeros is zero): a stuff bit after every five.
        assert_eq!(frame_bits(&f(0x000, &[])), 47 + 6);
        // SYNC: 0x080 = 000 1000 0000; with its CRC it needs at least one stuff bit.
        let sync = frame_bits(&f(0x080, &[]));
        assert!((48..=55).contains(&sync), "{sync}");
    }

    proptest! {
        /// Every frame's exact length lies in the range the bus budget uses.
        #[test]
        fn bits_within_budget_bounds(id in 0u16..=0x7FF, data in proptest::collection::vec(any::<u8>(), 0..=8)) {
            let b = frame_bits(&f(id, &data));
            prop_assert!(b >= frame_bits_min(data.len()) && b <= frame_bits_max(data.len()), "{b}");
        }
    }

    /// The default cycle fed at its exact timing: SYNC every 2 ms, six TPDO1 (8 bytes) and six
    /// RPDO1 (4 bytes) after it, heartbeats every 100 ms. The counter's rates are those
    /// `predicted_rates` derives from the same config `urcan busload` uses (within 0.5 %,
    /// far inside the 5 % the pendant promises), and the load lies in the budget's range.
    #[test]
    fn rates_match_the_busload_prediction_at_known_times() {
        let cfg = Config::preset("ur5").unwrap();
        let pred = predicted_rates(&cfg, false);
        let budget = compute(&cfg, false);
        let cyclic: f64 = pred
            .iter()
            .filter(|(id, _)| **id < 0x700)
            .map(|(_, r)| r * f64::from(cfg.bus.sync_period_us) * 1e-6)
            .sum();
        assert!((cyclic - budget.frames_per_cycle as f64).abs() < 1e-9);
        let mut rc = RateCounter::new(1_000_000);
        let period = u64::from(cfg.bus.sync_period_us);
        let mut k = 0u64;
        for cycle in 0..1500u64 {
            let t0 = 10_000_000 + cycle * period;
            rc.push(t0, &f(0x080, &[]));
            for n in 1..=6u16 {
                k = k
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let d = k.to_le_bytes();
                rc.push(t0 + 100 * u64::from(n), &f(0x180 + n, &d));
                rc.push(t0 + 800 + 50 * u64::from(n), &f(0x200 + n, &d[..4]));
            }
            if cycle % 50 == 0 {
                for n in [1u16, 2, 3, 4, 5, 6, 127] {
                    rc.push(t0 + 1500 + u64::from(n), &f(0x700 + n, &[5]));
                }
            }
        }
        for (id, want) in &pred {
            let got = rc.rate(*id);
            // 0.5 %, or one frame in the window for the slow heartbeats.
            assert!(
                (got - want).abs() <= 0.005 * want + 1.0 / rc.span_s(),
                "{} 0x{id:03X}: {got:.1}/s, predicted {want:.1}/s",
                cob_label(*id)
            );
        }
        let load = rc.load(cfg.bus.bitrate);
        assert!(
            load >= budget.load_min * 0.995 && load <= budget.load_max,
            "{load} outside {}..{}",
            budget.load_min,
            budget.load_max
        );
    }

    #[test]
    fn window_slides_and_a_new_clock_restarts() {
        let mut rc = RateCounter::new(1_000_000);
        for i in 0..2000u64 {
            rc.push(i * 1000, &f(0x080, &[]));
        }
        assert!((rc.rate(0x080) - 1000.0).abs() < 2.0, "{}", rc.rate(0x080));
        assert_eq!(rc.rates().len(), 1);
        // Nothing for 2 s, then a frame: the window holds only it.
        rc.push(4_000_000, &f(0x181, &[0; 8]));
        assert_eq!(rc.rate(0x080), 0.0);
        // A clock far behind: counting starts again.
        rc.push(5, &f(0x080, &[]));
        assert_eq!(rc.rates(), vec![(0x080, 0.0)]);
    }
}
