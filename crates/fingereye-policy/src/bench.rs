//! Timing of a training step and of batch-1 inference on random inputs of the real shapes (for
//! `fingereye bench policy`, which compares them with the PyTorch twin `bench/policy_torch.py`).

use std::time::Instant;

use burn::tensor::Device;
use serde::Serialize;

use crate::config::PolicyConfig;
use crate::data::{make_batch, synthetic_samples};
use crate::error::Result;
use crate::runtime::LatencyStats;
use crate::train::{StepTimes, Trainer};

/// Our timings.
#[derive(Debug, Clone, Serialize)]
pub struct PolicyTimings {
    /// Parameters of the model timed.
    pub params: usize,
    /// Batch of the training steps.
    pub batch: usize,
    /// Median training step (forward, masked L1, backward, AdamW, EMA), s.
    pub train_step_s: f64,
    /// Every timed training step, s.
    pub train_steps_s: Vec<f64>,
    /// Per timed step: where the time went.
    pub breakdown: Vec<StepTimes>,
    /// Batch-1 inference (forward of the evaluation weights, copy of the chunk to the host).
    pub infer: LatencyStats,
}

fn median(v: &[f64]) -> f64 {
    LatencyStats::of(v).median_s
}

/// Times `train_steps` training steps at `batch` (after one warm-up) and `infer_runs` batch-1 inferences
/// (after 5 warm-ups) of `config`'s model on `device`.
pub fn time_policy(
    config: &PolicyConfig,
    batch: usize,
    train_steps: usize,
    infer_runs: usize,
    device: &Device,
) -> Result<PolicyTimings> {
    let mut c = config.clone();
    c.train.batch_size = batch;
    let samples = synthetic_samples(&c, 0, batch, 1);
    let mut tr = Trainer::new(&c, device)?;
    let ad = device.clone().autodiff();
    let b = make_batch(&c, &samples, &ad)?;
    let mut steps = Vec::new();
    let mut breakdown = Vec::new();
    for i in 0..train_steps + 1 {
        let t0 = Instant::now();
        let (_, times) = tr.train_step_timed(&b)?;
        if i > 0 {
            steps.push(t0.elapsed().as_secs_f64());
            breakdown.push(times);
        }
    }
    let model = tr.eval_model();
    let one = make_batch(&c, &samples[..1], device)?;
    let mut lat = Vec::new();
    for i in 0..infer_runs + 5 {
        let t0 = Instant::now();
        let out = model.forward(one.tokens.clone())?;
        let _host = out.into_data();
        if i >= 5 {
            lat.push(t0.elapsed().as_secs_f64());
        }
    }
    Ok(PolicyTimings {
        params: c.param_count(),
        batch,
        train_step_s: median(&steps),
        train_steps_s: steps,
        breakdown,
        infer: LatencyStats::of(&lat),
    })
}
