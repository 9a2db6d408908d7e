//! Feature statistics as LeRobot computes them (`lerobot.datasets.compute_stats`, 0.4): per episode,
//! then aggregated over episodes, so that `meta/stats.json` and the episodes file hold what LeRobot's own
//! writer would have put there for the same data.
//!
//! Per episode and element: min, max, mean, population std, the frame count, and the quantiles q01 … q99.
//! LeRobot estimates a quantile from a 5,000-bin histogram between the episode's min and max as the value
//! where the cumulative count reaches q·n; with the bins shrunk to nothing that is the order statistic
//! v[⌈q·n⌉ − 1], which is what is computed here (LeRobot's estimate lies within one bin of it). Over
//! episodes, min and max are the extremes, mean and variance the count-weighted parallel combination, and
//! each quantile the count-weighted mean of the episodes' quantiles (not the quantile of all frames).
//! Images are per channel over every pixel of every frame, scaled to [0, 1], counted in frames.

use std::collections::BTreeMap;

use serde_json::{json, Value};

/// The quantiles LeRobot keeps, and their names.
pub(crate) const QUANTILES: [(f64, &str); 5] = [
    (0.01, "q01"),
    (0.10, "q10"),
    (0.50, "q50"),
    (0.90, "q90"),
    (0.99, "q99"),
];

/// One feature's statistics, per element (per channel for images).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct FeatureStats {
    pub(crate) min: Vec<f64>,
    pub(crate) max: Vec<f64>,
    pub(crate) mean: Vec<f64>,
    pub(crate) std: Vec<f64>,
    /// Frames (LeRobot's `count`, one number for the whole feature).
    pub(crate) count: u64,
    /// `quantiles[k][element]` for `QUANTILES[k]`.
    pub(crate) quantiles: [Vec<f64>; 5],
    /// Whether this is an image feature (stored as `[channels, 1, 1]`).
    pub(crate) image: bool,
}

impl FeatureStats {
    /// Statistics of one episode's numeric values, `values[element][frame]`. Non-finite values are left
    /// out of an element's statistics (NaN when nothing is left).
    pub(crate) fn of_columns(values: &[Vec<f64>]) -> Self {
        let frames = values.first().map_or(0, Vec::len) as u64;
        let mut s = Self::empty(values.len(), frames, false);
        let mut sorted = Vec::new();
        for (e, col) in values.iter().enumerate() {
            sorted.clear();
            sorted.extend(col.iter().copied().filter(|x| x.is_finite()));
            sorted.sort_by(f64::total_cmp);
            let n = sorted.len();
            if n == 0 {
                s.set_nan(e);
                continue;
            }
            let mean = sorted.iter().sum::<f64>() / n as f64;
            let var = sorted.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n as f64;
            s.min[e] = sorted[0];
            s.max[e] = sorted[n - 1];
            s.mean[e] = mean;
            s.std[e] = var.sqrt();
            for (k, (p, _)) in QUANTILES.iter().enumerate() {
                s.quantiles[k][e] = sorted[order_rank(*p, n as u64) as usize];
            }
        }
        s
    }

    /// Statistics of one episode's RGB frames from per-channel histograms of their 8-bit values.
    pub(crate) fn of_histograms(hist: &[[u64; 256]; 3], frames: u64) -> Self {
        let mut s = Self::empty(3, frames, true);
        for (c, h) in hist.iter().enumerate() {
            let n: u64 = h.iter().sum();
            if n == 0 {
                s.set_nan(c);
                continue;
            }
            let first = h.iter().position(|&k| k > 0).unwrap_or(0);
            let last = h.iter().rposition(|&k| k > 0).unwrap_or(255);
            let mean = h
                .iter()
                .enumerate()
                .map(|(v, &k)| v as f64 * k as f64)
                .sum::<f64>()
                / n as f64;
            let var = h
                .iter()
                .enumerate()
                .map(|(v, &k)| (v as f64 - mean).powi(2) * k as f64)
                .sum::<f64>()
                / n as f64;
            s.min[c] = first as f64 / 255.0;
            s.max[c] = last as f64 / 255.0;
            s.mean[c] = mean / 255.0;
            s.std[c] = var.sqrt() / 255.0;
            for (k, (p, _)) in QUANTILES.iter().enumerate() {
                // The value whose cumulative count first exceeds the 0-based rank.
                let rank = order_rank(*p, n);
                let mut acc = 0;
                let value = h
                    .iter()
                    .position(|&count| {
                        acc += count;
                        acc > rank
                    })
                    .unwrap_or(255);
                s.quantiles[k][c] = value as f64 / 255.0;
            }
        }
        s
    }

    /// The statistics of several episodes together, as LeRobot's `aggregate_feature_stats` combines them.
    /// `None` for no episodes.
    pub(crate) fn aggregate(parts: &[&FeatureStats]) -> Option<Self> {
        let first = parts.first()?;
        let len = first.min.len();
        let total: u64 = parts.iter().map(|p| p.count).sum();
        let mut s = Self::empty(len, total, first.image);
        let w = |p: &FeatureStats| p.count as f64 / total.max(1) as f64;
        for e in 0..len {
            s.min[e] = parts.iter().map(|p| p.min[e]).fold(f64::INFINITY, f64::min);
            s.max[e] = parts
                .iter()
                .map(|p| p.max[e])
                .fold(f64::NEG_INFINITY, f64::max);
            let mean: f64 = parts.iter().map(|p| w(p) * p.mean[e]).sum();
            let var: f64 = parts
                .iter()
                .map(|p| w(p) * (p.std[e] * p.std[e] + (p.mean[e] - mean).powi(2)))
                .sum();
            s.mean[e] = mean;
            s.std[e] = var.sqrt();
            for k in 0..QUANTILES.len() {
                s.quantiles[k][e] = parts.iter().map(|p| w(p) * p.quantiles[k][e]).sum();
            }
        }
        Some(s)
    }

    /// The JSON object LeRobot stores: lists per statistic (`[[x]]` per channel for images) and
    /// `count` as a one-element list.
    pub(crate) fn to_json(&self) -> Value {
        let list = |v: &[f64]| -> Value {
            if self.image {
                json!(v
                    .iter()
                    .map(|x| json!([[json_f64(*x)]]))
                    .collect::<Vec<_>>())
            } else {
                json!(v.iter().map(|x| json_f64(*x)).collect::<Vec<_>>())
            }
        };
        let mut out = serde_json::Map::new();
        out.insert("min".into(), list(&self.min));
        out.insert("max".into(), list(&self.max));
        out.insert("mean".into(), list(&self.mean));
        out.insert("std".into(), list(&self.std));
        out.insert("count".into(), json!([self.count]));
        for (k, (_, name)) in QUANTILES.iter().enumerate() {
            out.insert((*name).into(), list(&self.quantiles[k]));
        }
        Value::Object(out)
    }

    /// The flat per-element values of one statistic (`count` as a one-element list), for the episodes
    /// file's `stats/<feature>/<stat>` columns.
    pub(crate) fn stat(&self, name: &str) -> Option<Vec<f64>> {
        Some(match name {
            "min" => self.min.clone(),
            "max" => self.max.clone(),
            "mean" => self.mean.clone(),
            "std" => self.std.clone(),
            "count" => vec![self.count as f64],
            q => {
                let k = QUANTILES.iter().position(|(_, n)| *n == q)?;
                self.quantiles[k].clone()
            }
        })
    }

    fn empty(len: usize, count: u64, image: bool) -> Self {
        Self {
            min: vec![0.0; len],
            max: vec![0.0; len],
            mean: vec![0.0; len],
            std: vec![0.0; len],
            count,
            quantiles: std::array::from_fn(|_| vec![0.0; len]),
            image,
        }
    }

    fn set_nan(&mut self, e: usize) {
        for v in [&mut self.min, &mut self.max, &mut self.mean, &mut self.std] {
            v[e] = f64::NAN;
        }
        for q in &mut self.quantiles {
            q[e] = f64::NAN;
        }
    }
}

/// The 0-based rank ⌈p·n⌉ − 1 (at least 0, at most n − 1) of the p-quantile of n sorted values.
fn order_rank(p: f64, n: u64) -> u64 {
    let k = (p * n as f64).ceil() as u64;
    k.clamp(1, n.max(1)) - 1
}

fn json_f64(x: f64) -> Value {
    serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number)
}

/// Every feature's statistics over all episodes, from each episode's (`None` for a feature no episode
/// has).
pub(crate) fn aggregate_all(
    per_episode: &[BTreeMap<String, FeatureStats>],
) -> BTreeMap<String, FeatureStats> {
    let mut names: Vec<&String> = per_episode.iter().flat_map(|e| e.keys()).collect();
    names.sort();
    names.dedup();
    names
        .into_iter()
        .filter_map(|name| {
            let parts: Vec<&FeatureStats> =
                per_episode.iter().filter_map(|e| e.get(name)).collect();
            FeatureStats::aggregate(&parts).map(|s| (name.clone(), s))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_order_statistics_at_ceil_q_n() {
        // 1..=10: q01 → rank ⌈0.1⌉ − 1 = 0, q10 → ⌈1.0⌉ − 1 = 0, q50 → 4, q90 → 8, q99 → 9.
        let s = FeatureStats::of_columns(&[(1..=10).map(f64::from).collect()]);
        let q: Vec<f64> = s.quantiles.iter().map(|q| q[0]).collect();
        assert_eq!(q, vec![1.0, 1.0, 5.0, 9.0, 10.0]);
        assert_eq!(
            (s.min[0], s.max[0], s.mean[0], s.count),
            (1.0, 10.0, 5.5, 10)
        );
        // Population std of 1..=10: sqrt(8.25).
        assert!((s.std[0] - 8.25f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn aggregation_is_lerobots_weighted_combination() {
        let a = FeatureStats::of_columns(&[vec![0.0, 2.0]]);
        let b = FeatureStats::of_columns(&[vec![4.0, 6.0, 8.0, 10.0]]);
        let all = FeatureStats::aggregate(&[&a, &b]).unwrap();
        let direct = FeatureStats::of_columns(&[vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]]);
        // min, max, mean and std equal those of all frames together...
        assert_eq!((all.min[0], all.max[0], all.count), (0.0, 10.0, 6));
        assert!((all.mean[0] - direct.mean[0]).abs() < 1e-12);
        assert!((all.std[0] - direct.std[0]).abs() < 1e-12);
        // ...the quantiles are the count-weighted mean of the episodes': median (2·0 + 4·6) / 6 = 4.
        assert_eq!(a.quantiles[2][0], 0.0);
        assert_eq!(b.quantiles[2][0], 6.0);
        assert!((all.quantiles[2][0] - 4.0).abs() < 1e-12);
    }

    #[test]
    fn image_histograms_scale_to_unit_range_and_count_frames() {
        let mut h = [[0u64; 256]; 3];
        // Two frames of 2 pixels: channel 0 values 0, 255, 255, 255.
        h[0][0] = 1;
        h[0][255] = 3;
        h[1][128] = 4;
        h[2][10] = 4;
        let s = FeatureStats::of_histograms(&h, 2);
        assert_eq!(s.count, 2);
        assert_eq!((s.min[0], s.max[0]), (0.0, 1.0));
        assert!((s.mean[0] - 0.75).abs() < 1e-12);
        assert_eq!(s.quantiles[0][0], 0.0); // rank 0
        assert_eq!(s.quantiles[2][0], 1.0); // rank ⌈2⌉ − 1 = 1 → 255
        assert_eq!(s.mean[1], 128.0 / 255.0);
        let j = s.to_json();
        assert_eq!(j["count"], json!([2]));
        assert_eq!(j["mean"][2], json!([[10.0 / 255.0]]));
    }

    #[test]
    fn nothing_finite_gives_nan_not_a_panic() {
        let s = FeatureStats::of_columns(&[vec![f64::NAN, f64::INFINITY]]);
        assert!(s.mean[0].is_nan() && s.quantiles[4][0].is_nan());
        assert_eq!(s.to_json()["mean"], json!([null]));
        assert!(FeatureStats::aggregate(&[]).is_none());
    }
}
