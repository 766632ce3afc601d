//! The last ten seconds of what the plots show: each joint's tracking error (reference minus
//! estimated link angle) and the measured TCP speed, on the bridge's bus time (`at_us`), so a
//! slow redraw squeezes nothing and a stalled pendant shows the gap.

use super::snapshot::Snapshot;
use std::collections::VecDeque;

/// Seconds the plots span.
pub const WINDOW_S: f64 = 10.0;

/// One sample.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sample {
    t: f64,
    err_mrad: [f64; 6],
    speed_mm_s: f64,
}

/// A sliding window of samples.
#[derive(Debug, Clone, Default)]
pub struct History {
    samples: VecDeque<Sample>,
}

impl History {
    /// Adds a snapshot (one per telemetry push; a repeated `seq` or time is skipped, a time
    /// that runs backwards means a new bridge and starts over).
    pub fn push(&mut self, s: &Snapshot) {
        let t = s.at_us as f64 / 1e6;
        if let Some(last) = self.samples.back() {
            if t == last.t {
                return;
            }
            if t < last.t {
                self.samples.clear();
            }
        }
        let mut err_mrad = [0.0; 6];
        for (e, j) in err_mrad.iter_mut().zip(&s.joints) {
            *e = (j.q_ref - j.q) * 1e3;
        }
        self.samples.push_back(Sample {
            t,
            err_mrad,
            speed_mm_s: s.motion.tcp_speed * 1e3,
        });
        while self.samples.front().is_some_and(|f| f.t < t - WINDOW_S) {
            self.samples.pop_front();
        }
    }

    /// Samples held.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// True before the first sample.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    fn latest(&self) -> f64 {
        self.samples.back().map_or(0.0, |s| s.t)
    }

    /// Joint `j`'s tracking error, mrad, against seconds before now (−10..0).
    pub fn error_points(&self, j: usize) -> Vec<(f64, f64)> {
        let now = self.latest();
        self.samples
            .iter()
            .map(|s| (s.t - now, s.err_mrad[j]))
            .collect()
    }

    /// TCP speed, mm/s, against seconds before now.
    pub fn speed_points(&self) -> Vec<(f64, f64)> {
        let now = self.latest();
        self.samples
            .iter()
            .map(|s| (s.t - now, s.speed_mm_s))
            .collect()
    }

    /// The largest |error| in the window, mrad (for a symmetric axis).
    pub fn max_error(&self) -> f64 {
        self.samples
            .iter()
            .flat_map(|s| s.err_mrad)
            .filter(|e| e.is_finite())
            .fold(0.0, |m, e| m.max(e.abs()))
    }

    /// The largest speed in the window, mm/s.
    pub fn max_speed(&self) -> f64 {
        self.samples
            .iter()
            .map(|s| s.speed_mm_s)
            .filter(|v| v.is_finite())
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pendant::snapshot::Joint;

    fn snap(at_us: u64, err: f64, speed: f64) -> Snapshot {
        Snapshot {
            at_us,
            joints: (0..6)
                .map(|j| Joint {
                    q: 1.0,
                    q_ref: 1.0 + err * (j as f64 + 1.0),
                    ..Joint::default()
                })
                .collect(),
            motion: crate::pendant::snapshot::Motion {
                tcp_speed: speed,
                ..Default::default()
            },
            ..Snapshot::default()
        }
    }

    #[test]
    fn keeps_ten_seconds_of_bus_time() {
        let mut h = History::default();
        for k in 0..=300u64 {
            h.push(&snap(k * 50_000, 1e-4, 0.01));
        }
        // 15 s pushed at 20 Hz: 10 s of it (201 samples, both ends included).
        assert_eq!(h.len(), 201);
        let p = h.error_points(2);
        assert_eq!(p.first().unwrap().0, -10.0);
        assert_eq!(p.last().unwrap().0, 0.0);
        assert!((p[0].1 - 0.3).abs() < 1e-9, "joint 3: 3e-4 rad = 0.3 mrad");
        assert!((h.max_error() - 0.6).abs() < 1e-9);
        assert!((h.max_speed() - 10.0).abs() < 1e-9);
        // The same time again is skipped; an earlier one starts over.
        h.push(&snap(300 * 50_000, 1.0, 0.0));
        assert_eq!(h.len(), 201);
        h.push(&snap(10, 0.0, 0.0));
        assert_eq!(h.len(), 1);
        assert!(!h.is_empty());
    }
}
