//! Training samples (normalised observations per token, normalised action chunk, mask), their sources and
//! batching into tensors; the conversion from the dataset crate's [`Window`]; a synthetic task for tests.

use std::collections::BTreeMap;

use burn::tensor::{Device, Tensor, TensorData};
use fingereye_data::{Dataset, Normalizers, Values, Window, WindowSampler};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::{GroupKind, PolicyConfig};
use crate::error::{PolicyError, Result};

/// One training sample, already normalised.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Per token (configuration order): its input vector.
    pub tokens: Vec<Vec<f32>>,
    /// `T_p × d_a` actions, row-major.
    pub actions: Vec<f32>,
    /// `T_p` flags: false past the episode end.
    pub mask: Vec<bool>,
}

/// Anything that yields samples by index.
pub trait SampleSource {
    /// Number of samples.
    fn len(&self) -> usize;
    /// Whether there are none.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Sample `i` (`i < len()`).
    fn sample(&self, i: usize) -> Result<Sample>;
}

impl SampleSource for Vec<Sample> {
    fn len(&self) -> usize {
        <[Sample]>::len(self)
    }
    fn sample(&self, i: usize) -> Result<Sample> {
        self.get(i)
            .cloned()
            .ok_or_else(|| PolicyError::Input(format!("sample {i} out of range")))
    }
}

/// Per-token input vectors from a window's observations (keys as [`PolicyConfig::obs_keys`]).
pub fn tokens_from_obs(
    config: &PolicyConfig,
    obs: &std::collections::BTreeMap<String, Vec<f32>>,
) -> Result<Vec<Vec<f32>>> {
    let get_key = |g: &crate::config::GroupConfig, key: &str, want: usize| -> Result<&Vec<f32>> {
        let v = obs.get(key).ok_or_else(|| {
            PolicyError::Input(format!(
                "group {:?}: observation {key:?} is missing",
                g.name
            ))
        })?;
        if v.len() != want {
            return Err(PolicyError::Input(format!(
                "group {:?}: observation {key:?} has {} values, expected {want}",
                g.name,
                v.len()
            )));
        }
        Ok(v)
    };
    let get = |g: &crate::config::GroupConfig, i: usize, want: usize| -> Result<&Vec<f32>> {
        get_key(g, &g.member_key(i).unwrap_or_default(), want)
    };
    let mut tokens = Vec::new();
    for g in &config.groups {
        match g.kind {
            GroupKind::Camera | GroupKind::Tactile => {
                for i in 0..g.members.len() {
                    tokens.push(get(g, i, config.model.summary_dim)?.clone());
                }
            }
            GroupKind::Plate => {
                for (i, m) in g.members.iter().enumerate() {
                    let delta = get(g, i, 6)?;
                    let flag = get_key(g, &fingereye_data::keys::delta_l_valid(m), 1)?[0];
                    let valid = flag > 0.5 && delta.iter().all(|v| v.is_finite());
                    let mut t = Vec::with_capacity(crate::config::PLATE_TOKEN_DIM);
                    t.extend(delta.iter().map(|&v| if valid { v } else { 0.0 }));
                    t.push(if valid { 1.0 } else { 0.0 });
                    tokens.push(t);
                }
            }
            GroupKind::Vector if g.per_member => {
                for (i, &d) in g.dims.iter().enumerate() {
                    tokens.push(get(g, i, d)?.clone());
                }
            }
            GroupKind::Vector => {
                let mut t = Vec::with_capacity(g.dims.iter().sum());
                for (i, &d) in g.dims.iter().enumerate() {
                    t.extend_from_slice(get(g, i, d)?);
                }
                tokens.push(t);
            }
        }
    }
    Ok(tokens)
}

/// A sample from a (normalised) dataset window.
pub fn sample_from_window(config: &PolicyConfig, w: &Window) -> Result<Sample> {
    let m = &config.model;
    if w.actions.len() != m.horizon * m.action_dim || w.mask.len() != m.horizon {
        return Err(PolicyError::Input(format!(
            "window (episode {}, t {}) has {} actions / {} mask flags, expected {} × {}",
            w.episode,
            w.t,
            w.actions.len(),
            w.mask.len(),
            m.horizon,
            m.action_dim
        )));
    }
    Ok(Sample {
        tokens: tokens_from_obs(config, &w.obs)?,
        actions: w.actions.clone(),
        mask: w.mask.clone(),
    })
}

/// Per-frame rows of an array the sampler does not read (derived arrays such as the summary cache's
/// `obs/<camera>/summary`, which are not in the dataset spec), read once per episode.
struct ExtraArray {
    dim: usize,
    by_episode: BTreeMap<usize, Vec<f32>>,
}

fn values_f32(v: Values) -> Vec<f32> {
    match v {
        Values::F32(x) => x,
        Values::F64(x) => x.into_iter().map(|e| e as f32).collect(),
        Values::U8(x) => x.into_iter().map(f32::from).collect(),
        Values::U16(x) => x.into_iter().map(f32::from).collect(),
        Values::I64(x) => x.into_iter().map(|e| e as f32).collect(),
    }
}

/// Samples of a dataset's episodes: the recorded arrays through fingereye-data's [`WindowSampler`], the
/// derived summary arrays read beside it; normalised with the given normalisers.
pub struct WindowSource<'a> {
    sampler: WindowSampler,
    extra: BTreeMap<String, ExtraArray>,
    normalizers: &'a Normalizers,
    config: &'a PolicyConfig,
}

impl<'a> WindowSource<'a> {
    /// Reads the windows of `episodes` of `ds` for `config` (every observation key and the action key).
    pub fn new(
        ds: &Dataset,
        episodes: &[usize],
        config: &'a PolicyConfig,
        normalizers: &'a Normalizers,
    ) -> Result<Self> {
        let recorded = ds.array_keys();
        let keys = config.obs_keys();
        let (spec_keys, extra_keys): (Vec<&str>, Vec<&str>) = keys
            .iter()
            .map(String::as_str)
            .partition(|k| recorded.contains(k));
        let sampler = WindowSampler::new(
            ds,
            episodes,
            &spec_keys,
            &config.action_key,
            config.model.horizon,
        )?;
        let ranges = ds.episodes();
        let mut extra = BTreeMap::new();
        for key in extra_keys {
            let mut by_episode = BTreeMap::new();
            let mut dim = 0;
            for &e in episodes {
                let r = ranges
                    .get(e)
                    .cloned()
                    .ok_or_else(|| PolicyError::Input(format!("no episode {e}")))?;
                let a = ds.read_array(key, r.clone())?;
                dim = a.shape.iter().skip(1).product::<u64>() as usize;
                by_episode.insert(e, values_f32(a.values));
            }
            extra.insert(key.to_string(), ExtraArray { dim, by_episode });
        }
        Ok(Self {
            sampler,
            extra,
            normalizers,
            config,
        })
    }
}

impl SampleSource for WindowSource<'_> {
    fn len(&self) -> usize {
        self.sampler.len()
    }
    fn sample(&self, i: usize) -> Result<Sample> {
        let mut w = self
            .sampler
            .get(i)
            .ok_or_else(|| PolicyError::Input(format!("window {i} out of range")))?;
        for (k, a) in &self.extra {
            let rows = a.by_episode.get(&w.episode).ok_or_else(|| {
                PolicyError::Input(format!("{k:?}: episode {} was not read", w.episode))
            })?;
            let row = rows.get(w.t * a.dim..(w.t + 1) * a.dim).ok_or_else(|| {
                PolicyError::Input(format!(
                    "{k:?} has fewer rows than episode {} has frames (resume the summary cache)",
                    w.episode
                ))
            })?;
            w.obs.insert(k.clone(), row.to_vec());
        }
        self.normalizers
            .apply_window(&mut w, &self.config.action_key)?;
        sample_from_window(self.config, &w)
    }
}

/// A batch as tensors.
#[derive(Debug, Clone)]
pub struct Batch {
    /// Per token `[B, in_dim]`.
    pub tokens: Vec<Tensor<2>>,
    /// `[B, T_p, d_a]`.
    pub actions: Tensor<3>,
    /// `[B, T_p, 1]`: 1 for in-episode steps, 0 for padding.
    pub mask: Tensor<3>,
    /// Number of in-episode action steps in the batch.
    pub valid_steps: usize,
}

/// Stacks samples into a batch on `device`.
pub fn make_batch(config: &PolicyConfig, samples: &[Sample], device: &Device) -> Result<Batch> {
    let b = samples.len();
    let first = samples
        .first()
        .ok_or_else(|| PolicyError::Input("empty batch".into()))?;
    let (t, da) = (config.model.horizon, config.model.action_dim);
    let mut tokens = Vec::with_capacity(first.tokens.len());
    for j in 0..first.tokens.len() {
        let dim = first.tokens[j].len();
        let mut v = Vec::with_capacity(b * dim);
        for s in samples {
            let x = s.tokens.get(j).filter(|x| x.len() == dim).ok_or_else(|| {
                PolicyError::Input(format!("token {j} differs in width across the batch"))
            })?;
            v.extend_from_slice(x);
        }
        tokens.push(Tensor::from_data(TensorData::new(v, [b, dim]), device));
    }
    let mut actions = Vec::with_capacity(b * t * da);
    let mut mask = Vec::with_capacity(b * t);
    for s in samples {
        if s.actions.len() != t * da || s.mask.len() != t {
            return Err(PolicyError::Input(format!(
                "sample has {} actions / {} mask flags, expected {t} × {da}",
                s.actions.len(),
                s.mask.len()
            )));
        }
        actions.extend_from_slice(&s.actions);
        mask.extend(s.mask.iter().map(|&m| if m { 1.0f32 } else { 0.0 }));
    }
    let valid_steps = mask.iter().filter(|&&m| m > 0.5).count();
    Ok(Batch {
        tokens,
        actions: Tensor::from_data(TensorData::new(actions, [b, t, da]), device),
        mask: Tensor::from_data(TensorData::new(mask, [b, t, 1]), device),
        valid_steps,
    })
}

/// A synthetic task for tests and smoke runs: the action chunk is a fixed function of **one** fingertip
/// camera's summary (`informative_token`); every other token, proprioception included, is noise.
/// Episode ends are simulated by masking the last `t` steps of some samples.
pub fn synthetic_samples(
    config: &PolicyConfig,
    informative_token: usize,
    n: usize,
    seed: u64,
) -> Vec<Sample> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // A fixed random projection, the same for every `seed` (the task, not the draw).
    let mut task = ChaCha8Rng::seed_from_u64(0xFE);
    let dims = crate::model::TokenLayout::of(config).input_dims;
    let (tp, da) = (config.model.horizon, config.model.action_dim);
    let d_in = dims.get(informative_token).copied().unwrap_or(1);
    let proj: Vec<f32> = (0..tp * da * d_in)
        .map(|_| task.random_range(-1.0f32..1.0) / (d_in as f32).sqrt())
        .collect();
    (0..n)
        .map(|_| {
            let tokens: Vec<Vec<f32>> = dims
                .iter()
                .map(|&d| (0..d).map(|_| rng.random_range(-1.0f32..1.0)).collect())
                .collect();
            let x = &tokens[informative_token.min(tokens.len() - 1)];
            let actions: Vec<f32> = (0..tp * da)
                .map(|o| {
                    let row = &proj[o * d_in..(o + 1) * d_in];
                    let s: f32 = row.iter().zip(x).map(|(a, b)| a * b).sum();
                    s.tanh() * 1.5
                })
                .collect();
            let valid = if rng.random_range(0..4) == 0 {
                rng.random_range(1..=tp)
            } else {
                tp
            };
            Sample {
                tokens,
                actions,
                mask: (0..tp).map(|k| k < valid).collect(),
            }
        })
        .collect()
}

/// The raw (not normalised) observation of frame `t` of `episode`, by key (every key of
/// [`PolicyConfig::obs_keys`]), as [`crate::runtime::PolicyRuntime::predict`] takes it.
pub fn observation_at(
    ds: &Dataset,
    config: &PolicyConfig,
    episode: usize,
    t: usize,
) -> Result<BTreeMap<String, Vec<f32>>> {
    let mut obs = BTreeMap::new();
    for key in config.obs_keys() {
        let a = ds.read_episode(&key, episode)?;
        let dim = a.shape.iter().skip(1).product::<u64>() as usize;
        let v = values_f32(a.values);
        let row = v.get(t * dim..(t + 1) * dim).ok_or_else(|| {
            PolicyError::Input(format!(
                "{key:?}: episode {episode} has no frame {t} ({} rows)",
                v.len() / dim.max(1)
            ))
        })?;
        obs.insert(key, row.to_vec());
    }
    Ok(obs)
}
