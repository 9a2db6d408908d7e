//! Inference for control: load a checkpoint's evaluation (EMA) weights, normalise one observation, predict
//! the action chunk, de-normalise it, and execute it receding-horizon (the first T_a of every T_p).

use std::collections::{BTreeMap, VecDeque};
use std::path::Path;
use std::time::Instant;

use burn::tensor::{Device, Tensor, TensorData};
use fingereye_data::Normalizers;
use serde::Serialize;

use crate::config::PolicyConfig;
use crate::data::tokens_from_obs;
use crate::error::{PolicyError, Result};
use crate::model::{DecoderTrace, Policy};
use crate::train::load_eval_model;

/// Latency statistics of the predictions made so far (seconds).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LatencyStats {
    /// Predictions timed.
    pub count: usize,
    /// Mean.
    pub mean_s: f64,
    /// Median.
    pub median_s: f64,
    /// 90th percentile.
    pub p90_s: f64,
    /// 99th percentile.
    pub p99_s: f64,
    /// Maximum.
    pub max_s: f64,
}

impl LatencyStats {
    /// Statistics of `samples` (seconds); all zero when empty.
    pub fn of(samples: &[f64]) -> Self {
        let mut s = samples.to_vec();
        s.sort_by(f64::total_cmp);
        let q = |p: f64| {
            if s.is_empty() {
                0.0
            } else {
                s[((s.len() - 1) as f64 * p).round() as usize]
            }
        };
        Self {
            count: s.len(),
            mean_s: if s.is_empty() {
                0.0
            } else {
                s.iter().sum::<f64>() / s.len() as f64
            },
            median_s: q(0.5),
            p90_s: q(0.9),
            p99_s: q(0.99),
            max_s: s.last().copied().unwrap_or(0.0),
        }
    }
}

/// A loaded policy ready for the control loop.
pub struct PolicyRuntime {
    model: Policy,
    config: PolicyConfig,
    normalizers: Option<Normalizers>,
    device: Device,
    queue: VecDeque<Vec<f32>>,
    latencies: Vec<f64>,
}

impl PolicyRuntime {
    /// Loads a checkpoint folder (or a run folder) onto `device` (no autodiff).
    pub fn load(path: &Path, device: &Device) -> Result<Self> {
        let (model, meta) = load_eval_model(path, device)?;
        Ok(Self::new(model, meta.config, meta.normalizers, device))
    }

    /// A runtime over an in-memory model; `normalizers` None means inputs and outputs are already normalised.
    pub fn new(
        model: Policy,
        config: PolicyConfig,
        normalizers: Option<Normalizers>,
        device: &Device,
    ) -> Self {
        Self {
            model,
            config,
            normalizers,
            device: device.clone(),
            queue: VecDeque::new(),
            latencies: Vec::new(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &PolicyConfig {
        &self.config
    }

    /// Predicts the de-normalised action chunk (T_p rows of d_a) for one observation (raw values by key:
    /// `obs/<camera>/summary` and the vector keys).
    pub fn predict(&mut self, obs: &BTreeMap<String, Vec<f32>>) -> Result<Vec<Vec<f32>>> {
        let mut chunks = self.predict_batch(std::slice::from_ref(obs), None)?;
        chunks
            .pop()
            .ok_or_else(|| PolicyError::Input("no action chunk predicted".into()))
    }

    /// Predicts one de-normalised action chunk per observation in one forward pass (batch = the number of
    /// observations), recording the decoder's cross-attention in `trace` when given. Each chunk depends only
    /// on its own observation.
    pub fn predict_batch(
        &mut self,
        obs: &[BTreeMap<String, Vec<f32>>],
        trace: Option<&mut DecoderTrace>,
    ) -> Result<Vec<Vec<Vec<f32>>>> {
        let start = Instant::now();
        let b = obs.len();
        if b == 0 {
            return Ok(Vec::new());
        }
        let mut columns: Vec<Vec<f32>> = Vec::new();
        let mut widths: Vec<usize> = Vec::new();
        for (row, o) in obs.iter().enumerate() {
            let mut o = o.clone();
            if let Some(n) = &self.normalizers {
                for (k, v) in o.iter_mut() {
                    if let Some(norm) = n.get(k) {
                        norm.apply(v)?;
                    }
                }
            }
            let tokens = tokens_from_obs(&self.config, &o)?;
            if row == 0 {
                widths = tokens.iter().map(Vec::len).collect();
                columns = widths.iter().map(|&d| Vec::with_capacity(b * d)).collect();
            }
            for (j, t) in tokens.into_iter().enumerate() {
                columns[j].extend_from_slice(&t);
            }
        }
        let tokens = columns
            .into_iter()
            .zip(&widths)
            .map(|(v, &d)| Tensor::from_data(TensorData::new(v, [b, d]), &self.device))
            .collect();
        let out = self.model.forward_traced(tokens, trace)?;
        let mut flat =
            out.into_data()
                .try_to_vec::<f32>()
                .map_err(|e| PolicyError::TensorRead {
                    what: "reading the action chunk",
                    source: Box::new(e),
                })?;
        if let Some(n) = &self.normalizers {
            let a = n.get(&self.config.action_key).ok_or_else(|| {
                PolicyError::Input(format!(
                    "the checkpoint has no normaliser for the action key {:?}",
                    self.config.action_key
                ))
            })?;
            a.invert(&mut flat)?;
        }
        self.latencies.push(start.elapsed().as_secs_f64());
        let da = self.config.model.action_dim;
        let per = self.config.model.horizon * da;
        Ok(flat
            .chunks(per.max(1))
            .map(|c| c.chunks(da).map(<[f32]>::to_vec).collect())
            .collect())
    }

    /// The network (for diagnostics).
    pub fn model(&self) -> &Policy {
        &self.model
    }

    /// The action to execute now: predicts a new chunk when the queue of planned actions is empty and queues its
    /// first T_a actions (receding horizon), then pops one.
    pub fn act(&mut self, obs: &BTreeMap<String, Vec<f32>>) -> Result<Vec<f32>> {
        if self.queue.is_empty() {
            let chunk = self.predict(obs)?;
            self.queue
                .extend(chunk.into_iter().take(self.config.model.n_action_steps));
        }
        self.queue
            .pop_front()
            .ok_or_else(|| PolicyError::Input("empty action chunk".into()))
    }

    /// Forgets the planned actions (e.g. at an episode start).
    pub fn reset(&mut self) {
        self.queue.clear();
    }

    /// Latency statistics of every prediction so far.
    pub fn latency(&self) -> LatencyStats {
        LatencyStats::of(&self.latencies)
    }
}
