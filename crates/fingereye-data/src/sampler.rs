//! Training data access: train/validation split by episode, normalisers fitted on the training split
//! (stored with the dataset, serialisable into checkpoints), and a sampler of
//! (observation at t, action chunk t..t+T_p−1) windows padded past the episode end by repeating the last
//! action, with a mask.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::dataset::{DataError, Dataset, Result};
use crate::store::write_atomic;
use crate::values::Values;

/// Where [`Normalizers::save_to_dataset`] stores the normalisers, relative to the dataset root.
pub const NORMALIZERS_FILE: &str = "meta/fingereye/normalizers.json";
/// Smallest standard deviation a z-score normaliser divides by.
pub const MIN_STD: f64 = 1e-6;

/// How to split episodes into training and validation sets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SplitConfig {
    /// Fraction of episodes held out for validation, in [0, 1): 0 trains on every episode; above 0, at
    /// least one is held out when there are ≥ 2 episodes.
    pub val_fraction: f64,
    /// Seed of the shuffle that picks the validation episodes.
    pub seed: u64,
}

impl Default for SplitConfig {
    fn default() -> Self {
        Self {
            val_fraction: 0.1,
            seed: 0,
        }
    }
}

/// Episode indices of the training and validation sets (disjoint, each sorted ascending).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EpisodeSplit {
    /// Training episodes.
    pub train: Vec<usize>,
    /// Validation episodes.
    pub val: Vec<usize>,
}

/// SplitMix64 step: a small, fixed, platform-independent generator (the split must never change).
fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl SplitConfig {
    /// Splits episodes `0..num_episodes` by a seeded shuffle (one episode: it trains, no validation).
    pub fn split(&self, num_episodes: usize) -> Result<EpisodeSplit> {
        if num_episodes == 0 {
            return Err(DataError::Sampling(
                "cannot split a dataset with no episodes".into(),
            ));
        }
        if !(self.val_fraction >= 0.0 && self.val_fraction < 1.0) {
            return Err(DataError::Sampling(format!(
                "val_fraction {} is not in [0, 1)",
                self.val_fraction
            )));
        }
        let mut order: Vec<usize> = (0..num_episodes).collect();
        let mut state = self.seed;
        for i in (1..order.len()).rev() {
            let j = (splitmix64(&mut state) % (i as u64 + 1)) as usize;
            order.swap(i, j);
        }
        let n_val = if num_episodes < 2 || self.val_fraction == 0.0 {
            0
        } else {
            ((self.val_fraction * num_episodes as f64).round() as usize).clamp(1, num_episodes - 1)
        };
        let mut val = order[..n_val].to_vec();
        let mut train = order[n_val..].to_vec();
        val.sort_unstable();
        train.sort_unstable();
        Ok(EpisodeSplit { train, val })
    }
}

impl EpisodeSplit {
    /// Splits the committed episodes of `ds` with `config`.
    pub fn of(ds: &Dataset, config: &SplitConfig) -> Result<Self> {
        config.split(ds.num_episodes())
    }
}

/// Per-component normalisation of one array; components repeat every `dim()` elements.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Normalizer {
    /// Min–max to [−1, 1]; a constant component (max == min) maps to 0.
    MinMax {
        /// Per-component minimum.
        min: Vec<f64>,
        /// Per-component maximum.
        max: Vec<f64>,
    },
    /// Z-score `(x − mean) / std`, std floored at [`MIN_STD`].
    ZScore {
        /// Per-component mean.
        mean: Vec<f64>,
        /// Per-component standard deviation (population).
        std: Vec<f64>,
    },
}

impl Normalizer {
    /// Number of components.
    pub fn dim(&self) -> usize {
        match self {
            Normalizer::MinMax { min, .. } => min.len(),
            Normalizer::ZScore { mean, .. } => mean.len(),
        }
    }

    fn check(&self, len: usize) -> Result<()> {
        let d = self.dim();
        let ok = match self {
            Normalizer::MinMax { min, max } => min.len() == max.len(),
            Normalizer::ZScore { mean, std } => mean.len() == std.len(),
        };
        if !ok || d == 0 || !len.is_multiple_of(d) {
            return Err(DataError::Sampling(format!(
                "normaliser of {d} components cannot apply to {len} elements"
            )));
        }
        Ok(())
    }

    /// Normalises `x` in place (one or more rows of `dim()` components).
    pub fn apply(&self, x: &mut [f32]) -> Result<()> {
        self.check(x.len())?;
        let d = self.dim();
        for (i, v) in x.iter_mut().enumerate() {
            let k = i % d;
            let y = match self {
                Normalizer::MinMax { min, max } => {
                    let range = max[k] - min[k];
                    if range > 0.0 {
                        2.0 * (*v as f64 - min[k]) / range - 1.0
                    } else {
                        0.0
                    }
                }
                Normalizer::ZScore { mean, std } => (*v as f64 - mean[k]) / std[k].max(MIN_STD),
            };
            *v = y as f32;
        }
        Ok(())
    }

    /// Undoes [`Normalizer::apply`] in place (a constant min–max component comes back as its value).
    pub fn invert(&self, x: &mut [f32]) -> Result<()> {
        self.check(x.len())?;
        let d = self.dim();
        for (i, v) in x.iter_mut().enumerate() {
            let k = i % d;
            let y = match self {
                Normalizer::MinMax { min, max } => {
                    let range = max[k] - min[k];
                    if range > 0.0 {
                        (*v as f64 + 1.0) / 2.0 * range + min[k]
                    } else {
                        min[k]
                    }
                }
                Normalizer::ZScore { mean, std } => *v as f64 * std[k].max(MIN_STD) + mean[k],
            };
            *v = y as f32;
        }
        Ok(())
    }

    /// Min–max statistics of `rows` (non-finite values ignored; a component with none gets 0..0).
    pub fn fit_min_max(rows: &[f64], dim: usize) -> Result<Self> {
        check_rows(rows.len(), dim)?;
        let mut min = vec![f64::INFINITY; dim];
        let mut max = vec![f64::NEG_INFINITY; dim];
        for (i, &v) in rows.iter().enumerate() {
            if v.is_finite() {
                let k = i % dim;
                min[k] = min[k].min(v);
                max[k] = max[k].max(v);
            }
        }
        for k in 0..dim {
            if min[k] > max[k] {
                min[k] = 0.0;
                max[k] = 0.0;
            }
        }
        Ok(Normalizer::MinMax { min, max })
    }

    /// Z-score statistics of `rows` (non-finite values ignored; a component with none gets mean 0, std 1).
    pub fn fit_z_score(rows: &[f64], dim: usize) -> Result<Self> {
        check_rows(rows.len(), dim)?;
        let mut n = vec![0u64; dim];
        let mut sum = vec![0.0f64; dim];
        for (i, &v) in rows.iter().enumerate() {
            if v.is_finite() {
                n[i % dim] += 1;
                sum[i % dim] += v;
            }
        }
        let mean: Vec<f64> = (0..dim)
            .map(|k| if n[k] > 0 { sum[k] / n[k] as f64 } else { 0.0 })
            .collect();
        let mut ss = vec![0.0f64; dim];
        for (i, &v) in rows.iter().enumerate() {
            if v.is_finite() {
                let k = i % dim;
                ss[k] += (v - mean[k]) * (v - mean[k]);
            }
        }
        let std = (0..dim)
            .map(|k| {
                if n[k] > 0 {
                    (ss[k] / n[k] as f64).sqrt().max(MIN_STD)
                } else {
                    1.0
                }
            })
            .collect();
        Ok(Normalizer::ZScore { mean, std })
    }
}

fn check_rows(len: usize, dim: usize) -> Result<()> {
    if dim == 0 || !len.is_multiple_of(dim) {
        return Err(DataError::Sampling(format!(
            "{len} elements are not rows of {dim} components"
        )));
    }
    Ok(())
}

/// Every element of `v` as f64.
fn to_f64(v: &Values) -> Vec<f64> {
    match v {
        Values::U8(x) => x.iter().map(|&e| e as f64).collect(),
        Values::U16(x) => x.iter().map(|&e| e as f64).collect(),
        Values::I64(x) => x.iter().map(|&e| e as f64).collect(),
        Values::F32(x) => x.iter().map(|&e| e as f64).collect(),
        Values::F64(x) => x.clone(),
    }
}

/// Elements `range` of `v` as f32 (integers by value, f64 rounded).
fn slice_f32(v: &Values, range: std::ops::Range<usize>) -> Vec<f32> {
    match v {
        Values::U8(x) => x[range].iter().map(|&e| e as f32).collect(),
        Values::U16(x) => x[range].iter().map(|&e| e as f32).collect(),
        Values::I64(x) => x[range].iter().map(|&e| e as f32).collect(),
        Values::F32(x) => x[range].to_vec(),
        Values::F64(x) => x[range].iter().map(|&e| e as f32).collect(),
    }
}

/// Elements per frame of array `key` of `ds`.
fn frame_len(ds: &Dataset, key: &str) -> Result<usize> {
    ds.spec()
        .arrays
        .iter()
        .find(|a| a.key == key)
        .map(|a| a.frame_len() as usize)
        .ok_or_else(|| DataError::NoSuchArray(key.into()))
}

/// Normalisers by array key, fitted on the training episodes only.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalizers {
    /// Normaliser of each array key.
    pub by_key: BTreeMap<String, Normalizer>,
    /// Episodes the statistics were computed from (the training split).
    pub fitted_on_episodes: Vec<usize>,
}

impl Normalizers {
    /// Fits min–max for `proprio_keys` and z-score for `action_key` over `split.train` only.
    pub fn fit(
        ds: &Dataset,
        split: &EpisodeSplit,
        proprio_keys: &[&str],
        action_key: &str,
    ) -> Result<Self> {
        if split.train.is_empty() {
            return Err(DataError::Sampling(
                "no training episodes to fit normalisers on".into(),
            ));
        }
        let rows = |key: &str| -> Result<(Vec<f64>, usize)> {
            let dim = frame_len(ds, key)?;
            let mut all = Vec::new();
            for &e in &split.train {
                all.extend(to_f64(&ds.read_episode(key, e)?.values));
            }
            Ok((all, dim))
        };
        let mut by_key = BTreeMap::new();
        for &key in proprio_keys {
            let (r, dim) = rows(key)?;
            by_key.insert(key.to_string(), Normalizer::fit_min_max(&r, dim)?);
        }
        let (r, dim) = rows(action_key)?;
        by_key.insert(action_key.to_string(), Normalizer::fit_z_score(&r, dim)?);
        Ok(Self {
            by_key,
            fitted_on_episodes: split.train.clone(),
        })
    }

    /// The normaliser of `key`, if any.
    pub fn get(&self, key: &str) -> Option<&Normalizer> {
        self.by_key.get(key)
    }

    /// Normalises, in place, every observation of `w` that has a normaliser and its action chunk.
    pub fn apply_window(&self, w: &mut Window, action_key: &str) -> Result<()> {
        for (k, v) in w.obs.iter_mut() {
            if let Some(n) = self.by_key.get(k) {
                n.apply(v)?;
            }
        }
        let n = self
            .by_key
            .get(action_key)
            .ok_or_else(|| DataError::Sampling(format!("no normaliser for {action_key:?}")))?;
        n.apply(&mut w.actions)
    }

    /// Default location in dataset `ds`: `<dataset>/meta/fingereye/normalizers.json` (or where an older
    /// dataset keeps it, `meta/fingereye/normalizers.json`, until its first writable open moves it).
    pub fn default_path(ds: &Dataset) -> PathBuf {
        crate::dataset::bookkeeping(ds.path(), NORMALIZERS_FILE)
    }

    /// Writes pretty JSON to `path` atomically (temp + fsync + rename).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let io = |source| DataError::Io {
            path: path.to_path_buf(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let bytes = serde_json::to_vec_pretty(self)
            .map_err(crate::dataset::jsonerr("serialising the normalisers"))?;
        write_atomic(path, &bytes).map_err(io)
    }

    /// Reads normalisers written by [`Normalizers::save`].
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| DataError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        serde_json::from_slice(&bytes)
            .map_err(|e| DataError::Corrupt(format!("{}: {e}", path.display())))
    }

    /// Saves to [`Normalizers::default_path`] of `ds`.
    pub fn save_to_dataset(&self, ds: &Dataset) -> Result<()> {
        self.save(Self::default_path(ds))
    }

    /// Loads from [`Normalizers::default_path`] of `ds`.
    pub fn load_from_dataset(ds: &Dataset) -> Result<Self> {
        Self::load(Self::default_path(ds))
    }
}

/// One training sample: observations at frame `t` and the action chunk `t..t+T_p`.
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    /// Committed episode index.
    pub episode: usize,
    /// Frame within the episode.
    pub t: usize,
    /// Observation of frame `t` by key, as f32.
    pub obs: BTreeMap<String, Vec<f32>>,
    /// `T_p × d_a` actions, row-major; rows past the episode end repeat its last action.
    pub actions: Vec<f32>,
    /// `T_p` flags: false where the action row is padding.
    pub mask: Vec<bool>,
}

/// One episode's arrays held in memory.
#[derive(Debug)]
struct EpisodeData {
    episode: usize,
    len: usize,
    obs: BTreeMap<String, (usize, Values)>,
    actions: Values,
}

/// Every (episode, t) start of the chosen episodes, with their data read once into memory.
#[derive(Debug)]
pub struct WindowSampler {
    data: Vec<EpisodeData>,
    starts: Vec<(usize, usize)>,
    horizon: usize,
    action_dim: usize,
}

impl WindowSampler {
    /// Reads `obs_keys` and `action_key` of `episodes` and indexes one window per frame, horizon `T_p`.
    pub fn new(
        ds: &Dataset,
        episodes: &[usize],
        obs_keys: &[&str],
        action_key: &str,
        horizon: usize,
    ) -> Result<Self> {
        if horizon == 0 {
            return Err(DataError::Sampling(
                "action horizon must be at least 1".into(),
            ));
        }
        let action_dim = frame_len(ds, action_key)?;
        if action_dim == 0 {
            return Err(DataError::Sampling(format!(
                "action {action_key:?} has no elements"
            )));
        }
        let mut obs_dims = Vec::with_capacity(obs_keys.len());
        for &k in obs_keys {
            obs_dims.push(frame_len(ds, k)?);
        }
        let mut data = Vec::with_capacity(episodes.len());
        let mut starts = Vec::new();
        for &e in episodes {
            let actions = ds.read_episode(action_key, e)?;
            let len = actions.shape.first().copied().unwrap_or(0) as usize;
            let mut obs = BTreeMap::new();
            for (&k, &d) in obs_keys.iter().zip(&obs_dims) {
                obs.insert(k.to_string(), (d, ds.read_episode(k, e)?.values));
            }
            starts.extend((0..len).map(|t| (data.len(), t)));
            data.push(EpisodeData {
                episode: e,
                len,
                obs,
                actions: actions.values,
            });
        }
        Ok(Self {
            data,
            starts,
            horizon,
            action_dim,
        })
    }

    /// Number of windows (total frames of the chosen episodes).
    pub fn len(&self) -> usize {
        self.starts.len()
    }

    /// Whether there are no windows.
    pub fn is_empty(&self) -> bool {
        self.starts.is_empty()
    }

    /// Action horizon `T_p`.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Elements per action `d_a`.
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// Window `i` (episodes in the given order, frames ascending), or None past the end.
    pub fn get(&self, i: usize) -> Option<Window> {
        let &(slot, t) = self.starts.get(i)?;
        let ep = self.data.get(slot)?;
        let obs = ep
            .obs
            .iter()
            .map(|(k, (d, v))| (k.clone(), slice_f32(v, t * d..(t + 1) * d)))
            .collect();
        let da = self.action_dim;
        let mut actions = Vec::with_capacity(self.horizon * da);
        let mut mask = Vec::with_capacity(self.horizon);
        for s in t..t + self.horizon {
            let real = s < ep.len;
            let f = if real { s } else { ep.len - 1 };
            actions.extend(slice_f32(&ep.actions, f * da..(f + 1) * da));
            mask.push(real);
        }
        Some(Window {
            episode: ep.episode,
            t,
            obs,
            actions,
            mask,
        })
    }
}
