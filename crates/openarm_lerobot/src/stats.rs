//! Feature statistics as LeRobot writes them in `meta/stats.json` and in
//! the episodes table: per dimension min, max, mean, std (population),
//! count and the quantiles q01, q10, q50, q90, q99 (linear interpolation
//! between order statistics, numpy's default).

use serde_json::{Value, json};

/// The quantiles LeRobot keeps.
pub const QUANTILES: [(&str, f64); 5] = [
    ("q01", 0.01),
    ("q10", 0.10),
    ("q50", 0.50),
    ("q90", 0.90),
    ("q99", 0.99),
];

/// Statistics of one numeric feature.
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureStats {
    /// Per dimension.
    pub min: Vec<f64>,
    /// Per dimension.
    pub max: Vec<f64>,
    /// Per dimension.
    pub mean: Vec<f64>,
    /// Per dimension (population standard deviation).
    pub std: Vec<f64>,
    /// Rows.
    pub count: u64,
    /// (name, per dimension), in [`QUANTILES`] order.
    pub quantiles: Vec<(&'static str, Vec<f64>)>,
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    let frac = pos - lo as f64;
    sorted[lo] + (sorted[hi] - sorted[lo]) * frac
}

impl FeatureStats {
    /// Of `rows` (each of the same dimension).
    pub fn of(rows: &[Vec<f64>]) -> Self {
        let dims = rows.first().map_or(0, Vec::len);
        let n = rows.len();
        let mut columns: Vec<Vec<f64>> = (0..dims)
            .map(|d| rows.iter().map(|r| r.get(d).copied().unwrap_or(f64::NAN)).collect())
            .collect();
        let mean: Vec<f64> = columns
            .iter()
            .map(|c| c.iter().sum::<f64>() / n.max(1) as f64)
            .collect();
        let std = columns
            .iter()
            .zip(&mean)
            .map(|(c, m)| (c.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n.max(1) as f64).sqrt())
            .collect();
        for c in &mut columns {
            c.sort_by(f64::total_cmp);
        }
        Self {
            min: columns.iter().map(|c| c.first().copied().unwrap_or(f64::NAN)).collect(),
            max: columns.iter().map(|c| c.last().copied().unwrap_or(f64::NAN)).collect(),
            mean,
            std,
            count: n as u64,
            quantiles: QUANTILES
                .iter()
                .map(|&(name, q)| (name, columns.iter().map(|c| quantile(c, q)).collect()))
                .collect(),
        }
    }

    /// As `meta/stats.json` holds it.
    pub fn to_json(&self) -> Value {
        let mut map = serde_json::Map::new();
        map.insert("min".into(), json!(self.min));
        map.insert("max".into(), json!(self.max));
        map.insert("mean".into(), json!(self.mean));
        map.insert("std".into(), json!(self.std));
        map.insert("count".into(), json!([self.count]));
        for (name, values) in &self.quantiles {
            map.insert((*name).into(), json!(values));
        }
        Value::Object(map)
    }
}

/// Per-channel statistics of a camera's frames, pixels scaled to [0, 1]
/// (LeRobot's image statistics have shape (3, 1, 1)).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ImageStats {
    sum: [f64; 3],
    sum_sq: [f64; 3],
    min: [u8; 3],
    max: [u8; 3],
    pixels: u64,
    frames: u64,
}

impl ImageStats {
    /// Nothing seen yet.
    pub fn new() -> Self {
        Self {
            min: [u8::MAX; 3],
            ..Self::default()
        }
    }

    /// Add one RGB frame.
    pub fn add_rgb(&mut self, rgb: &[u8]) {
        let mut sum = [0u64; 3];
        let mut sum_sq = [0u64; 3];
        for px in rgb.chunks_exact(3) {
            for c in 0..3 {
                let v = px[c];
                sum[c] += u64::from(v);
                sum_sq[c] += u64::from(v) * u64::from(v);
                self.min[c] = self.min[c].min(v);
                self.max[c] = self.max[c].max(v);
            }
        }
        for c in 0..3 {
            self.sum[c] += sum[c] as f64;
            self.sum_sq[c] += sum_sq[c] as f64;
        }
        self.pixels += (rgb.len() / 3) as u64;
        self.frames += 1;
    }

    /// Merge another camera file's statistics.
    pub fn merge(&mut self, other: &ImageStats) {
        for c in 0..3 {
            self.sum[c] += other.sum[c];
            self.sum_sq[c] += other.sum_sq[c];
            self.min[c] = self.min[c].min(other.min[c]);
            self.max[c] = self.max[c].max(other.max[c]);
        }
        self.pixels += other.pixels;
        self.frames += other.frames;
    }

    /// Frames seen.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Per channel (min, max, mean, std), in [0, 1].
    pub fn channels(&self) -> [(f64, f64, f64, f64); 3] {
        let n = self.pixels.max(1) as f64;
        std::array::from_fn(|c| {
            let mean = self.sum[c] / n / 255.0;
            let var = (self.sum_sq[c] / n / (255.0 * 255.0) - mean * mean).max(0.0);
            (
                f64::from(self.min[c]) / 255.0,
                f64::from(self.max[c]) / 255.0,
                mean,
                var.sqrt(),
            )
        })
    }

    /// As `meta/stats.json` holds it: each statistic of shape (3, 1, 1).
    pub fn to_json(&self) -> Value {
        let ch = self.channels();
        let shaped =
            |f: fn(&(f64, f64, f64, f64)) -> f64| json!(ch.iter().map(|c| json!([[f(c)]])).collect::<Vec<_>>());
        json!({
            "min": shaped(|c| c.0),
            "max": shaped(|c| c.1),
            "mean": shaped(|c| c.2),
            "std": shaped(|c| c.3),
            "count": [self.frames],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn feature_stats_by_hand() {
        let rows = vec![vec![1.0, 10.0], vec![2.0, 20.0], vec![3.0, 30.0], vec![4.0, 40.0]];
        let s = FeatureStats::of(&rows);
        assert_eq!(s.min, vec![1.0, 10.0]);
        assert_eq!(s.max, vec![4.0, 40.0]);
        assert_eq!(s.mean, vec![2.5, 25.0]);
        // Population variance of 1..4 is 1.25.
        assert!((s.std[0] - 1.25f64.sqrt()).abs() < 1e-12);
        // q50 of 1,2,3,4 interpolates to 2.5; q10 to 1 + 0.3.
        assert_eq!(s.quantiles[2], ("q50", vec![2.5, 25.0]));
        assert!((s.quantiles[1].1[0] - 1.3).abs() < 1e-12);
        assert_eq!(s.count, 4);
    }

    #[test]
    fn image_stats_by_hand() {
        let mut s = ImageStats::new();
        // Two pixels: (0, 255, 51) and (255, 255, 153).
        s.add_rgb(&[0, 255, 51, 255, 255, 153]);
        let ch = s.channels();
        assert_eq!((ch[0].0, ch[0].1, ch[0].2), (0.0, 1.0, 0.5));
        assert!((ch[0].3 - 0.5).abs() < 1e-12);
        assert_eq!((ch[1].2, ch[1].3), (1.0, 0.0));
        assert!((ch[2].2 - 0.4).abs() < 1e-12);
        assert_eq!(s.frames(), 1);
    }
}
