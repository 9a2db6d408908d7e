//! Timing of a training step and of batch-1 inference on random inputs of the real shapes (for
//! `fingereye bench policy`, which compares them with the PyTorch twin `bench/policy_torch.py`).

use std::time::Instant;

use burn::tensor::Device;
use serde::Serialize;

use crate::config::PolicyConfig;
use crate::data::{make_batch, synthetic_samples};
use crate::error::Result;
use crate::runtime::LatencyStats;
use crate::train::{masked_l1, scalar, StepTimes, Trainer};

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

/// The matrix-multiply kernels burn-flex's gemm runs on this machine in this build: `avx512f` (the
/// `avx512` feature, on by default, on a CPU that has it), `fma` (AVX2 + FMA), or `portable`.
pub fn matmul_kernels() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if cfg!(feature = "avx512") && std::arch::is_x86_feature_detected!("avx512f") {
            return "avx512f";
        }
        if std::arch::is_x86_feature_detected!("fma") {
            return "fma";
        }
    }
    "portable"
}

/// A model with a fixed training batch and a fixed batch-1 input, timed one training step or one
/// inference at a time, so that another runtime's steps can be interleaved with ours.
pub struct PolicyBench {
    trainer: Trainer,
    train_batch: crate::data::Batch,
    eval_model: Option<crate::model::Policy>,
    one: crate::data::Batch,
}

impl PolicyBench {
    /// `config`'s model on `device` with random inputs of the real shapes, a training batch of `batch`.
    pub fn new(config: &PolicyConfig, batch: usize, device: &Device) -> Result<Self> {
        let mut c = config.clone();
        c.train.batch_size = batch;
        let samples = synthetic_samples(&c, 0, batch, 1);
        let trainer = Trainer::new(&c, device)?;
        let train_batch = make_batch(&c, &samples, &device.clone().autodiff())?;
        let one = make_batch(&c, &samples[..1], device)?;
        Ok(Self {
            trainer,
            train_batch,
            eval_model: None,
            one,
        })
    }

    /// One training step (forward, masked L1, backward, AdamW, EMA): its wall time (s) and phases.
    pub fn train_step(&mut self) -> Result<(f64, StepTimes)> {
        let t0 = Instant::now();
        let (_, times) = self.trainer.train_step_timed(&self.train_batch)?;
        Ok((t0.elapsed().as_secs_f64(), times))
    }

    /// One batch-1 inference of the evaluation weights (taken at the first call), the chunk copied to the
    /// host: its wall time (s).
    pub fn infer(&mut self) -> Result<f64> {
        let model = self
            .eval_model
            .get_or_insert_with(|| self.trainer.eval_model());
        let t0 = Instant::now();
        let out = model.forward(self.one.tokens.clone())?;
        let _host = out.into_data();
        Ok(t0.elapsed().as_secs_f64())
    }
}

/// Where the time of a training step and of a batch-1 inference goes, per phase (medians over the timed
/// repetitions, s). Each phase ends by reading its output back to the host, so that its work is done when its
/// timer stops whatever the backend's scheduling; that read costs a little time of its own.
#[derive(Debug, Clone, Serialize)]
pub struct PhaseProfile {
    /// Batch of the training steps.
    pub batch: usize,
    /// Training forward: tokenizer MLPs and camera embeddings.
    pub train_tokenize_s: f64,
    /// Training forward: encoder(s).
    pub train_encode_s: f64,
    /// Training forward: decoder layers and final LayerNorm.
    pub train_decode_s: f64,
    /// Training forward: action head and masked L1.
    pub train_head_loss_s: f64,
    /// Backward (gradients of every parameter).
    pub train_backward_s: f64,
    /// AdamW update (from the trainer's own step).
    pub train_optimizer_s: f64,
    /// EMA update (from the trainer's own step).
    pub train_ema_s: f64,
    /// Batch-1 inference: tokenizers.
    pub infer_tokenize_s: f64,
    /// Batch-1 inference: encoder(s).
    pub infer_encode_s: f64,
    /// Batch-1 inference: decoder.
    pub infer_decode_s: f64,
    /// Batch-1 inference: action head and the copy to the host.
    pub infer_head_s: f64,
}

impl PhaseProfile {
    /// The profile as a table (ms and share of the total per part).
    pub fn table(&self) -> String {
        let train = [
            ("tokenizers", self.train_tokenize_s),
            ("encoder", self.train_encode_s),
            ("decoder", self.train_decode_s),
            ("head + L1", self.train_head_loss_s),
            ("backward", self.train_backward_s),
            ("AdamW", self.train_optimizer_s),
            ("EMA", self.train_ema_s),
        ];
        let infer = [
            ("tokenizers", self.infer_tokenize_s),
            ("encoder", self.infer_encode_s),
            ("decoder", self.infer_decode_s),
            ("head + copy", self.infer_head_s),
        ];
        let mut out = String::new();
        for (title, rows) in [
            (format!("training step, batch {}", self.batch), &train[..]),
            ("batch-1 inference".to_string(), &infer[..]),
        ] {
            let total: f64 = rows.iter().map(|r| r.1).sum();
            out.push_str(&format!("{title}: {:.2} ms in all\n", total * 1e3));
            for (name, t) in rows {
                out.push_str(&format!(
                    "  {name:<12} {:>10.2} ms {:>6.1} %\n",
                    t * 1e3,
                    100.0 * t / total.max(f64::MIN_POSITIVE)
                ));
            }
        }
        out
    }
}

/// Profiles `config`'s model per phase: `steps` training steps at `batch` and `infer_runs` batch-1
/// inferences (after one warm-up of each), on random inputs of the real shapes.
pub fn profile_phases(
    config: &PolicyConfig,
    batch: usize,
    steps: usize,
    infer_runs: usize,
    device: &Device,
) -> Result<PhaseProfile> {
    fn sync<const D: usize>(t: &burn::tensor::Tensor<D>) {
        let _ = t.clone().into_data();
    }
    let mut c = config.clone();
    c.train.batch_size = batch;
    let samples = synthetic_samples(&c, 0, batch, 1);
    let ad = device.clone().autodiff();
    let b = make_batch(&c, &samples, &ad)?;
    let mut tr = Trainer::new(&c, device)?;
    let model = tr.model().clone();
    let mut ph: [Vec<f64>; 7] = Default::default();
    for i in 0..steps + 1 {
        let t0 = Instant::now();
        let u = model.tokenize(b.tokens.clone());
        sync(&u);
        let t1 = Instant::now();
        let z = model.encode(u);
        sync(&z);
        let t2 = Instant::now();
        let h = model.decode(z, None);
        sync(&h);
        let t3 = Instant::now();
        let loss = masked_l1(model.head(h), &b);
        let _ = scalar(&loss)?;
        let t4 = Instant::now();
        let grads = loss.backward();
        let _ = burn::optim::GradientsParams::from_grads(grads, &model);
        let t5 = Instant::now();
        let (_, st) = tr.train_step_timed(&b)?;
        if i > 0 {
            for (k, v) in [
                (t1 - t0).as_secs_f64(),
                (t2 - t1).as_secs_f64(),
                (t3 - t2).as_secs_f64(),
                (t4 - t3).as_secs_f64(),
                (t5 - t4).as_secs_f64(),
                st.optimizer_s,
                st.ema_s,
            ]
            .into_iter()
            .enumerate()
            {
                ph[k].push(v);
            }
        }
    }
    let eval = tr.eval_model();
    let one = make_batch(&c, &samples[..1], device)?;
    let mut inf: [Vec<f64>; 4] = Default::default();
    for i in 0..infer_runs + 1 {
        let t0 = Instant::now();
        let u = eval.tokenize(one.tokens.clone());
        sync(&u);
        let t1 = Instant::now();
        let z = eval.encode(u);
        sync(&z);
        let t2 = Instant::now();
        let h = eval.decode(z, None);
        sync(&h);
        let t3 = Instant::now();
        let _host = eval.head(h).into_data();
        let t4 = Instant::now();
        if i > 0 {
            for (k, v) in [t1 - t0, t2 - t1, t3 - t2, t4 - t3].into_iter().enumerate() {
                inf[k].push(v.as_secs_f64());
            }
        }
    }
    Ok(PhaseProfile {
        batch,
        train_tokenize_s: median(&ph[0]),
        train_encode_s: median(&ph[1]),
        train_decode_s: median(&ph[2]),
        train_head_loss_s: median(&ph[3]),
        train_backward_s: median(&ph[4]),
        train_optimizer_s: median(&ph[5]),
        train_ema_s: median(&ph[6]),
        infer_tokenize_s: median(&inf[0]),
        infer_encode_s: median(&inf[1]),
        infer_decode_s: median(&inf[2]),
        infer_head_s: median(&inf[3]),
    })
}
