//! Whole-run distributions of the control loop's timing: the period from
//! one cycle's start to the next and the work each cycle took, recorded by
//! the control thread without a lock or an allocation (one relaxed atomic
//! increment per value) and read by the node's report at any time.
//!
//! Buckets: 1 µs wide up to 5 ms, 100 µs wide up to 100 ms, then one
//! overflow bucket; a percentile is the upper edge of its bucket, so it is
//! never below the true value.

use std::sync::atomic::{AtomicU64, Ordering};

const FINE_LIMIT_US: u64 = 5_000;
const COARSE_WIDTH_US: u64 = 100;
const COARSE_LIMIT_US: u64 = 100_000;
const BUCKETS: usize = (FINE_LIMIT_US + (COARSE_LIMIT_US - FINE_LIMIT_US) / COARSE_WIDTH_US + 1) as usize;

/// A histogram of microsecond durations, shared between one recording
/// thread and any number of readers.
pub struct MicrosHistogram {
    counts: Box<[AtomicU64]>,
    max_us: AtomicU64,
}

impl Default for MicrosHistogram {
    fn default() -> Self {
        Self {
            counts: (0..BUCKETS).map(|_| AtomicU64::new(0)).collect(),
            max_us: AtomicU64::new(0),
        }
    }
}

impl std::fmt::Debug for MicrosHistogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MicrosHistogram")
            .field("count", &self.count())
            .field("max_us", &self.max_us.load(Ordering::Relaxed))
            .finish()
    }
}

fn bucket(us: u64) -> usize {
    if us < FINE_LIMIT_US {
        us as usize
    } else if us < COARSE_LIMIT_US {
        (FINE_LIMIT_US + (us - FINE_LIMIT_US) / COARSE_WIDTH_US) as usize
    } else {
        BUCKETS - 1
    }
}

/// The largest value a bucket holds (the overflow bucket: `u64::MAX`).
fn upper_edge_us(b: usize) -> u64 {
    let b = b as u64;
    if b < FINE_LIMIT_US {
        b + 1
    } else if (b as usize) < BUCKETS - 1 {
        FINE_LIMIT_US + (b - FINE_LIMIT_US + 1) * COARSE_WIDTH_US
    } else {
        u64::MAX
    }
}

impl MicrosHistogram {
    /// Record one duration in microseconds (negative and NaN count as 0).
    pub fn record(&self, us: f64) {
        let us = if us.is_finite() && us > 0.0 { us as u64 } else { 0 };
        self.counts[bucket(us)].fetch_add(1, Ordering::Relaxed);
        self.max_us.fetch_max(us, Ordering::Relaxed);
    }

    /// Values recorded.
    pub fn count(&self) -> u64 {
        self.counts.iter().map(|c| c.load(Ordering::Relaxed)).sum()
    }

    /// The largest value recorded, µs (0 before any).
    pub fn max_us(&self) -> u64 {
        self.max_us.load(Ordering::Relaxed)
    }

    /// The `q`-quantile (0..=1), µs: the upper edge of the bucket that holds
    /// it, capped at the largest value recorded; `None` before any value.
    pub fn quantile_us(&self, q: f64) -> Option<u64> {
        let counts: Vec<u64> = self.counts.iter().map(|c| c.load(Ordering::Relaxed)).collect();
        let total: u64 = counts.iter().sum();
        if total == 0 {
            return None;
        }
        // The smallest value v with at least ceil(q·n) values ≤ v.
        let rank = ((q.clamp(0.0, 1.0) * total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (b, c) in counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return Some(upper_edge_us(b).min(self.max_us()));
            }
        }
        Some(self.max_us())
    }
}

/// The loop's timing over the whole run.
#[derive(Debug, Default)]
pub struct CycleTimes {
    /// From one cycle's start to the next (the nominal period when on time).
    pub period: MicrosHistogram,
    /// The work of one cycle: both half cycles on every bus.
    pub work: MicrosHistogram,
}

/// Percentiles of one distribution, for the report.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Percentiles {
    pub p50_us: u64,
    pub p99_us: u64,
    pub p999_us: u64,
    pub max_us: u64,
}

impl MicrosHistogram {
    /// p50, p99, p99.9 and the maximum; `None` before any value.
    pub fn percentiles(&self) -> Option<Percentiles> {
        Some(Percentiles {
            p50_us: self.quantile_us(0.5)?,
            p99_us: self.quantile_us(0.99)?,
            p999_us: self.quantile_us(0.999)?,
            max_us: self.max_us(),
        })
    }
}

impl std::fmt::Display for Percentiles {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "p50 {} µs, p99 {} µs, p99.9 {} µs, max {} µs",
            self.p50_us, self.p99_us, self.p999_us, self.max_us
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference: the sorted values' element at rank ceil(q·n).
    fn exact(values: &[u64], q: f64) -> u64 {
        let mut v = values.to_vec();
        v.sort_unstable();
        let rank = ((q * v.len() as f64).ceil() as usize).max(1);
        v[rank - 1]
    }

    #[test]
    fn quantiles_bound_the_exact_ones_by_a_bucket() {
        // A loop's shape: most cycles near 1 000 µs, a tail to 30 ms.
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut values = Vec::new();
        let h = MicrosHistogram::default();
        for i in 0..100_000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let v = if i % 997 == 0 {
                5_000 + state % 25_000
            } else {
                950 + state % 100
            };
            values.push(v);
            h.record(v as f64);
        }
        assert_eq!(h.count(), 100_000);
        for q in [0.5, 0.9, 0.99, 0.999, 1.0] {
            let (got, want) = (h.quantile_us(q).unwrap(), exact(&values, q));
            let width = if want < FINE_LIMIT_US { 1 } else { COARSE_WIDTH_US };
            assert!(got >= want && got <= want + width, "q {q}: {got} against {want}");
        }
        assert_eq!(h.max_us(), *values.iter().max().unwrap());
    }

    #[test]
    fn an_empty_histogram_has_no_percentiles_and_bad_values_count_as_zero() {
        let h = MicrosHistogram::default();
        assert_eq!(h.percentiles(), None);
        h.record(f64::NAN);
        h.record(-5.0);
        assert_eq!(h.quantile_us(1.0), Some(0));
        h.record(1e12);
        assert_eq!(h.count(), 3);
        assert_eq!(
            h.quantile_us(1.0),
            Some(1_000_000_000_000),
            "the overflow bucket reports the maximum"
        );
    }
}
