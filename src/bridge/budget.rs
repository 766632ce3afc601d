//! The bus budget: how much of the CAN bit time one control cycle needs.
//!
//! A classic base frame with n data bytes is 47 + 8n bits before stuffing; bit stuffing inserts
//! at most one bit per four after the first, over the 34 + 8n bits it applies to, so the worst
//! case is 47 + 8n + ⌊(34 + 8n − 1)/4⌋ (135 bits for n = 8). One cycle of the default PDO set is
//! SYNC + one RPDO and one TPDO1 per drive; event-driven TPDO2 and heartbeats are small and rare
//! but are counted as an allowance so that the check is honest.

use super::layout::CycleLayout;
use crate::config::Config;
use serde::Serialize;

/// Bits of a classic base frame with `n` data bytes, without stuffing.
pub fn frame_bits_min(n: usize) -> u32 {
    47 + 8 * n as u32
}

/// Bits of a classic base frame with `n` data bytes, worst-case stuffing.
pub fn frame_bits_max(n: usize) -> u32 {
    let n = n as u32;
    47 + 8 * n + (34 + 8 * n - 1) / 4
}

/// The budget of one configuration.
#[derive(Debug, Clone, Serialize)]
pub struct Budget {
    /// Frames per SYNC cycle (cyclic traffic only).
    pub frames_per_cycle: usize,
    /// Bits per cycle without stuffing.
    pub bits_min: u32,
    /// Bits per cycle with worst-case stuffing.
    pub bits_max: u32,
    /// Average bits per cycle of heartbeats (drives + master) and of the drives' status TPDO2
    /// repeated by its event timer (`bus.tpdo2_event_timer_ms`), worst-case stuffing.
    pub heartbeat_bits_per_cycle: f64,
    /// Bit rate, bit/s.
    pub bitrate: u32,
    /// SYNC period, µs.
    pub period_us: u32,
    /// Load without stuffing, fraction of the bit time.
    pub load_min: f64,
    /// Load with worst-case stuffing plus heartbeats.
    pub load_max: f64,
}

/// Verdict on a budget.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Under 70 %.
    Ok,
    /// 70–100 % worst case: works, with little room for retransmissions and events.
    Warn(String),
    /// Over 100 % worst case: the cycle cannot fit.
    Refuse(String),
}

/// Cyclic frames of the default set: SYNC (0 bytes), one RPDO and TPDO1 (8 bytes) per drive.
/// The RPDO is RPDO1 (4 bytes: controlword, target torque) in CST, RPDO2 (8 bytes: controlword,
/// target position, torque offset) in CSP (`csp`).
pub fn compute(cfg: &Config, csp: bool) -> Budget {
    let layouts = vec![CycleLayout::urcan(csp); cfg.joints.len()];
    compute_layouts(cfg, &layouts)
}

/// Cyclic frames of the drives' own layouts (their profiles'): SYNC, and per drive its RPDO
/// and measurement TPDO1 of the lengths their mappings give; the status TPDO2's length in the
/// event-timer allowance.
pub fn compute_layouts(cfg: &Config, layouts: &[CycleLayout]) -> Budget {
    let n = layouts.len();
    let mut sizes = vec![0usize];
    for l in layouts {
        sizes.push(usize::from(l.rx.len));
        sizes.push(usize::from(l.tx.len));
    }
    let bits_min: u32 = sizes.iter().map(|&s| frame_bits_min(s)).sum();
    let bits_max: u32 = sizes.iter().map(|&s| frame_bits_max(s)).sum();
    let b = &cfg.bus;
    let period_s = b.sync_period_us as f64 * 1e-6;
    let mut hb = frame_bits_max(1) as f64
        * (n as f64 * period_s / (b.drive_heartbeat_ms as f64 * 1e-3)
            + period_s / (b.master_heartbeat_ms as f64 * 1e-3));
    if b.tpdo2_event_timer_ms > 0 {
        // TPDO2: statusword, mode display, error code (5 bytes in the default set).
        for l in layouts {
            hb += frame_bits_max(usize::from(l.status.len)) as f64 * period_s
                / (f64::from(b.tpdo2_event_timer_ms) * 1e-3);
        }
    }
    let capacity = b.bitrate as f64 * period_s;
    Budget {
        frames_per_cycle: sizes.len(),
        bits_min,
        bits_max,
        heartbeat_bits_per_cycle: hb,
        bitrate: b.bitrate,
        period_us: b.sync_period_us,
        load_min: bits_min as f64 / capacity,
        load_max: (bits_max as f64 + hb) / capacity,
    }
}

impl Budget {
    /// Refuse over 100 % worst case, warn over 70 %.
    pub fn verdict(&self) -> Verdict {
        let msg = format!(
            "{} frames, {}..{} bits per {} us cycle at {} bit/s: {:.0}..{:.0} % of the bus",
            self.frames_per_cycle,
            self.bits_min,
            self.bits_max,
            self.period_us,
            self.bitrate,
            self.load_min * 100.0,
            self.load_max * 100.0
        );
        if self.load_max > 1.0 {
            Verdict::Refuse(format!(
                "{msg}: over 100 % worst case, the cycle cannot fit; lengthen bus.sync_period_us"
            ))
        } else if self.load_max > 0.7 {
            Verdict::Warn(format!(
                "{msg}: over 70 % worst case, little room for events and retransmissions"
            ))
        } else {
            Verdict::Ok
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_sizes_match_design() {
        assert_eq!(frame_bits_min(8), 111);
        assert_eq!(frame_bits_max(8), 135);
        assert_eq!(frame_bits_min(0), 47);
        assert_eq!(frame_bits_max(0), 55);
    }

    #[test]
    fn default_set_at_1ms_is_refused_and_2ms_fits() {
        // docs/architecture.md, "Bus budget": 13 frames ≈ 1187–1435 bits; 1 ms is 119–144 %,
        // 2 ms is 59–72 %.
        let mut cfg = Config::preset("ur5").unwrap();
        let b = compute(&cfg, false);
        assert_eq!(b.frames_per_cycle, 13);
        assert_eq!(b.bits_min, 47 + 6 * (79 + 111));
        assert_eq!(b.bits_min, 1187);
        assert_eq!(b.bits_max, 55 + 6 * (frame_bits_max(4) + 135));
        assert!((b.load_min - 0.5935).abs() < 1e-3);
        assert!(matches!(b.verdict(), Verdict::Warn(_)), "{:?}", b.verdict());
        cfg.bus.sync_period_us = 1000;
        let b = compute(&cfg, false);
        assert!(matches!(b.verdict(), Verdict::Refuse(_)));
        cfg.bus.sync_period_us = 4000;
        assert_eq!(compute(&cfg, false).verdict(), Verdict::Ok);
    }

    /// A CSP drive with a 6-byte RPDO (no torque offset) and a 6-byte TPDO1 costs what its
    /// frames cost, not the default set's.
    #[test]
    fn the_budget_follows_the_layouts() {
        let cfg = Config::preset("ur5").unwrap();
        let small = CycleLayout::from_entries(
            1,
            vec![(0x6040, 0, 16), (0x607A, 0, 32)],
            vec![(0x6064, 0, 32), (0x6077, 0, 16)],
            vec![(0x6041, 0, 16)],
            None,
        )
        .unwrap();
        let b = compute_layouts(&cfg, &vec![small; 6]);
        assert_eq!(b.frames_per_cycle, 13);
        assert_eq!(b.bits_min, 47 + 6 * 2 * frame_bits_min(6));
        let d = compute(&cfg, true);
        assert!(b.bits_max < d.bits_max && b.heartbeat_bits_per_cycle < d.heartbeat_bits_per_cycle);
    }
}
