//! A fixed-size histogram of times in µs, for the figures a run measures on every cycle (period
//! jitter, compute time, SYNC-to-RPDO latency).
//!
//! Why not keep the samples: a bridge is a service that runs for days. Kept samples cost 8 bytes
//! per figure per cycle — a 30-minute soak at 250 Hz grew the bridge's RSS by 6 MB that way, and
//! sorting a copy for the once-a-second status line made each second costlier than the one
//! before; at 1 kHz a day would be 2 GB. The histogram is 9 KiB whatever the run's length, and
//! recording is a few integer operations.
//!
//! Buckets are log-linear (as in HdrHistogram): 1 µs wide below 64 µs, then each power of two
//! [2^m, 2^(m+1)) is split into 32 buckets of width 2^(m-5), up to 2^40 µs (12.7 days). A
//! percentile is the midpoint of its bucket: exact below 64 µs, within 1/64 (1.6 %) of the sample
//! above. The maximum and the count are exact.

/// Values below this are their own bucket (1 µs resolution).
const LINEAR: u64 = 64;
/// Sub-buckets per power of two above [`LINEAR`].
const SUB: u64 = 32;
/// log2 of [`LINEAR`].
const LINEAR_BITS: u32 = 6;
/// Largest power of two covered: values from 2^MAX_BITS on share the last bucket.
const MAX_BITS: u32 = 40;
/// Number of buckets.
const BUCKETS: usize = (LINEAR + SUB * (MAX_BITS - LINEAR_BITS) as u64) as usize;

/// The histogram; see the module docs.
#[derive(Clone)]
pub struct Histogram {
    counts: Box<[u64; BUCKETS]>,
    count: u64,
    max: f64,
}

impl std::fmt::Debug for Histogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Histogram")
            .field("count", &self.count)
            .field("max", &self.max)
            .finish_non_exhaustive()
    }
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

/// The bucket of a whole number of µs.
fn bucket_of(v: u64) -> usize {
    if v < LINEAR {
        return v as usize;
    }
    let m = 63 - v.leading_zeros(); // 2^m <= v < 2^(m+1), m >= LINEAR_BITS
    if m >= MAX_BITS {
        return BUCKETS - 1;
    }
    let width_bits = m - 5; // bucket width 2^(m-5): SUB buckets per power of two
    let sub = (v >> width_bits) - SUB; // 0..SUB
    (LINEAR + u64::from(m - LINEAR_BITS) * SUB + sub) as usize
}

/// The range `[lo, hi)` of values in bucket `b`.
fn bucket_range(b: usize) -> (u64, u64) {
    let b = b as u64;
    if b < LINEAR {
        return (b, b + 1);
    }
    let m = (b - LINEAR) / SUB + u64::from(LINEAR_BITS);
    let sub = (b - LINEAR) % SUB;
    let width = 1u64 << (m - 5);
    let lo = (SUB + sub) * width;
    (lo, lo + width)
}

impl Histogram {
    /// An empty histogram.
    pub fn new() -> Self {
        Self {
            counts: Box::new([0; BUCKETS]),
            count: 0,
            max: 0.0,
        }
    }

    /// Records one value in µs. Negative values count as 0; a value that is not finite counts
    /// in the last bucket and as the maximum, so that it shows rather than vanishes.
    pub fn record(&mut self, us: f64) {
        let v = if us.is_nan() {
            f64::INFINITY
        } else {
            us.max(0.0)
        };
        // `as` saturates: +inf and huge values land in the last bucket.
        self.counts[bucket_of(v.round() as u64)] += 1;
        self.count += 1;
        self.max = self.max.max(v);
    }

    /// How many values were recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The largest value recorded (0 when empty).
    pub fn max(&self) -> f64 {
        self.max
    }

    /// The `q`-quantile (0 ≤ q ≤ 1) of the values, by the nearest rank `round((n - 1) q)` as
    /// for sorted samples; 0 when empty. Never above [`Histogram::max`].
    pub fn quantile(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((self.count - 1) as f64 * q.clamp(0.0, 1.0)).round() as u64;
        let mut seen = 0;
        for (b, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen > rank {
                let (lo, hi) = bucket_range(b);
                let mid = if hi - lo == 1 {
                    lo as f64
                } else {
                    (lo + hi) as f64 / 2.0
                };
                return mid.min(self.max);
            }
        }
        self.max
    }

    /// Forgets every value (a new window).
    pub fn clear(&mut self) {
        self.counts.fill(0);
        self.count = 0;
        self.max = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn buckets_tile_the_range_without_gaps() {
        let mut next = 0;
        for b in 0..BUCKETS - 1 {
            let (lo, hi) = bucket_range(b);
            assert_eq!(lo, next, "bucket {b}");
            assert!(hi > lo);
            assert_eq!(bucket_of(lo), b);
            assert_eq!(bucket_of(hi - 1), b);
            next = hi;
        }
        assert_eq!(bucket_range(BUCKETS - 1).0, next);
        assert_eq!(bucket_of(u64::MAX), BUCKETS - 1);
    }

    #[test]
    fn small_values_are_exact() {
        let mut h = Histogram::new();
        for v in [3.0, 1.0, 2.0, 5.0, 4.0] {
            h.record(v);
        }
        assert_eq!(h.count(), 5);
        assert_eq!(h.quantile(0.5), 3.0);
        assert_eq!(h.quantile(0.0), 1.0);
        assert_eq!(h.quantile(1.0), 5.0);
        assert_eq!(h.max(), 5.0);
    }

    #[test]
    fn empty_negative_and_not_finite() {
        let mut h = Histogram::new();
        assert_eq!((h.count(), h.quantile(0.99), h.max()), (0, 0.0, 0.0));
        h.record(-5.0);
        assert_eq!((h.quantile(0.5), h.max()), (0.0, 0.0));
        h.record(f64::NAN);
        assert_eq!(h.max(), f64::INFINITY);
        assert!(h.quantile(1.0) > 1e12);
        h.clear();
        assert_eq!(h.count(), 0);
    }

    proptest! {
        /// Every quantile is within 1/64 of the exact nearest-rank quantile of the samples,
        /// and never above the maximum, which is exact.
        #[test]
        fn quantiles_match_sorted_samples(
            mut xs in proptest::collection::vec(0.0f64..5e6, 1..400),
            q in 0.0f64..=1.0,
        ) {
            let mut h = Histogram::new();
            for &x in &xs {
                h.record(x);
            }
            xs.sort_by(|a, b| a.total_cmp(b));
            let exact = xs[((xs.len() - 1) as f64 * q).round() as usize];
            let got = h.quantile(q);
            prop_assert!((got - exact).abs() <= exact.round() / 64.0 + 0.5,
                "q {q}: {got} vs {exact}");
            prop_assert!(got <= h.max());
            prop_assert_eq!(h.max(), xs[xs.len() - 1]);
        }
    }
}
