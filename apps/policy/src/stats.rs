//! Interval estimates for success rates.

use rand::{Rng, SeedableRng, rngs::SmallRng};
use serde::{Deserialize, Serialize};

/// A success rate with its Wilson score 95 % interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rate {
    /// Successes.
    pub successes: usize,
    /// Trials.
    pub trials: usize,
    /// successes / trials.
    pub rate: f64,
    /// Lower bound.
    pub low: f64,
    /// Upper bound.
    pub high: f64,
}

/// z of a two-sided 95 % interval.
const Z95: f64 = 1.959_963_984_540_054;

/// Wilson score interval (better than the normal approximation near 0
/// and 1 and for small n).
pub fn wilson(successes: usize, trials: usize) -> Rate {
    if trials == 0 {
        return Rate {
            successes,
            trials,
            rate: 0.0,
            low: 0.0,
            high: 1.0,
        };
    }
    let n = trials as f64;
    let p = successes as f64 / n;
    let z2 = Z95 * Z95;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z95 / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    Rate {
        successes,
        trials,
        rate: p,
        low: (centre - half).max(0.0),
        high: (centre + half).min(1.0),
    }
}

/// "A beats B" on paired trials (the same instances).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairedComparison {
    /// rate(A) − rate(B).
    pub difference: f64,
    /// 2.5 % bootstrap quantile of the difference.
    pub low: f64,
    /// 97.5 % bootstrap quantile.
    pub high: f64,
    /// Fraction of resamples with difference ≤ 0 (a one-sided p-value for
    /// "A is better").
    pub p_not_better: f64,
    /// Pairs.
    pub pairs: usize,
}

impl PairedComparison {
    /// How A compares with B, as a finding says it: "above" or "below"
    /// when the 95 % interval excludes zero, else "not distinguishable from".
    pub fn verdict(&self) -> &'static str {
        if self.low > 0.0 {
            "above"
        } else if self.high < 0.0 {
            "below"
        } else {
            "not distinguishable from"
        }
    }
}

/// Paired bootstrap over trial pairs `(a_i, b_i)`, seeded.
pub fn paired_bootstrap(a: &[bool], b: &[bool], resamples: usize, seed: u64) -> PairedComparison {
    let n = a.len().min(b.len());
    let d: Vec<f64> = (0..n)
        .map(|i| f64::from(u8::from(a[i])) - f64::from(u8::from(b[i])))
        .collect();
    let mean = |v: &[f64]| {
        if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let difference = mean(&d);
    if n == 0 {
        return PairedComparison {
            difference,
            low: 0.0,
            high: 0.0,
            p_not_better: 1.0,
            pairs: 0,
        };
    }
    let mut rng = SmallRng::seed_from_u64(seed);
    let mut means: Vec<f64> = (0..resamples.max(1))
        .map(|_| (0..n).map(|_| d[rng.random_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    let q = |f: f64| means[((means.len() - 1) as f64 * f).round() as usize];
    PairedComparison {
        difference,
        low: q(0.025),
        high: q(0.975),
        p_not_better: means.iter().filter(|&&m| m <= 0.0).count() as f64 / means.len() as f64,
        pairs: n,
    }
}
