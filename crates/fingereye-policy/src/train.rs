//! Training: masked L1 loss on normalised action chunks, AdamW (PyTorch's formula), linear warm-up + cosine
//! learning rate, EMA of the weights, a deterministic batch order (a function of the seed and the step, so
//! a resumed run sees the same batches), and resumable checkpoints.
//!
//! Checkpoint folder layout (`<run>/checkpoints/step_<N>/`, and `<run>/last` naming the newest):
//! `model.safetensors` (training weights), `ema.safetensors` (EMA weights, what evaluation uses),
//! `adam.safetensors` (AdamW moments), `meta.json` (step, configuration, normalisers, backbone hashes, loss
//! history) and `config.toml`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::{Device, Tensor};
use fingereye_data::Normalizers;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{PolicyConfig, TrainConfig};
use crate::data::{make_batch, Batch, SampleSource};
use crate::error::{PolicyError, Result};
use crate::model::Policy;

/// Masked L1 loss: mean of |pred − target| over the in-episode action steps and the action components.
/// Padding steps (mask 0) contribute nothing, whatever their targets.
pub fn masked_l1(pred: Tensor<3>, batch: &Batch) -> Tensor<1> {
    let da = pred.dims()[2];
    let denom = (batch.valid_steps.max(1) * da) as f64;
    ((pred - batch.actions.clone()).abs() * batch.mask.clone())
        .sum()
        .div_scalar(denom)
}

/// Learning rate at update `step` (0-based): linear warm-up to `lr` over `warmup_steps` updates
/// (`lr·(step+1)/warmup`), then a half cosine to 0 at `total_steps`.
pub fn learning_rate(t: &TrainConfig, step: usize) -> f64 {
    if step < t.warmup_steps {
        return t.lr * (step + 1) as f64 / t.warmup_steps as f64;
    }
    let span = t.steps.saturating_sub(t.warmup_steps).max(1) as f64;
    let progress = ((step - t.warmup_steps) as f64 / span).min(1.0);
    t.lr * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos())
}

/// EMA decay applied at update `step` (0-based): 1 − (1+step)^−power, capped (0 at the first update, so the
/// EMA starts at the trained weights).
pub fn ema_decay(t: &TrainConfig, step: usize) -> f64 {
    (1.0 - (1.0 + step as f64).powf(-t.ema_power)).clamp(0.0, t.ema_max_decay)
}

/// Sample indices of the batch of update `step`: epochs are seeded permutations (`seed`, epoch), the last
/// incomplete batch of an epoch is dropped (a dataset smaller than a batch gives one batch of all of it).
pub fn batch_indices(seed: u64, step: usize, n: usize, batch_size: usize) -> Vec<usize> {
    let b = batch_size.min(n).max(1);
    let per_epoch = (n / b).max(1);
    let epoch = (step / per_epoch) as u64;
    let mut order: Vec<usize> = (0..n).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ epoch.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    order.shuffle(&mut rng);
    let k = step % per_epoch;
    order[k * b..(k + 1) * b].to_vec()
}

/// Collects every float parameter, flattened, in visit order.
struct Collect {
    out: Vec<Tensor<1>>,
}

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        // Off autodiff before the reshape: a reshape of a tracked weight is recorded in its graph, and
        // those records were never swept (a step's time grew linearly with the step count).
        let t = param.val().inner();
        let n = t.shape().num_elements();
        self.out.push(t.reshape([n]));
    }
}

/// Flattened parameters of `m` (inner, non-autodiff tensors).
fn collect_params(m: &Policy) -> Vec<Tensor<1>> {
    let mut c = Collect { out: Vec::new() };
    m.visit(&mut c);
    c.out
}

/// AdamW moments: a module so that they save and load through safetensors like the weights.
#[derive(Module, Debug)]
pub struct AdamState {
    m: Vec<Param<Tensor<1>>>,
    v: Vec<Param<Tensor<1>>>,
}

impl AdamState {
    fn zeros_like(params: &[Tensor<1>]) -> Self {
        let z = |t: &Tensor<1>| Param::from_tensor(t.zeros_like());
        Self {
            m: params.iter().map(z).collect(),
            v: params.iter().map(z).collect(),
        }
    }
}

/// The AdamW update of every parameter of the (autodiff) model, PyTorch's formula:
/// p ← p·(1 − lr·wd); m ← β1·m + (1−β1)·g; v ← β2·v + (1−β2)·g²;
/// p ← p − (lr / (1−β1^t))·m / (√v / √(1−β2^t) + ε).
struct AdamStep<'a> {
    grads: &'a mut GradientsParams,
    m: Vec<Tensor<1>>,
    v: Vec<Tensor<1>>,
    index: usize,
    lr: f64,
    t: &'a TrainConfig,
    time: i32,
}

impl ModuleMapper for AdamStep<'_> {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let i = self.index;
        self.index += 1;
        let (id, tensor, mapper) = param.consume();
        let Some(grad) = self.grads.remove::<D>(id) else {
            return Param::from_mapped_value(id, tensor, mapper);
        };
        let shape = tensor.shape();
        let n = shape.num_elements();
        let g = grad.reshape([n]);
        let (b1, b2) = (self.t.beta1, self.t.beta2);
        let m = self.m[i].clone().mul_scalar(b1) + g.clone().mul_scalar(1.0 - b1);
        let v = self.v[i].clone().mul_scalar(b2) + g.square().mul_scalar(1.0 - b2);
        let bc1 = 1.0 - b1.powi(self.time);
        let bc2 = 1.0 - b2.powi(self.time);
        let denom = v
            .clone()
            .sqrt()
            .div_scalar(bc2.sqrt())
            .add_scalar(self.t.eps);
        let p = tensor.inner().reshape([n]);
        let p = if self.t.weight_decay > 0.0 {
            p.mul_scalar(1.0 - self.lr * self.t.weight_decay)
        } else {
            p
        };
        let p = p - (m.clone() / denom).mul_scalar(self.lr / bc1);
        self.m[i] = m;
        self.v[i] = v;
        let p = Tensor::from_inner(p.reshape(shape)).require_grad();
        Param::from_mapped_value(id, p, mapper)
    }
}

/// Moves the EMA towards the weights: e ← e + (1 − decay)·(p − e), over the parameters in visit order.
struct EmaStep {
    params: Vec<Tensor<1>>,
    index: usize,
    decay: f64,
}

impl ModuleMapper for EmaStep {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let i = self.index;
        self.index += 1;
        let (id, e, mapper) = param.consume();
        // Plain tensors on both sides, so that no update is recorded in an autodiff graph.
        let e = e.inner();
        let shape = e.shape();
        let Some(p) = self.params.get(i).cloned().map(Tensor::inner) else {
            return Param::from_mapped_value(id, e, mapper);
        };
        let e = if self.decay == 0.0 {
            p.reshape(shape)
        } else {
            let p = p.reshape(shape);
            e.clone() + (p - e).mul_scalar(1.0 - self.decay)
        };
        Param::from_mapped_value(id, e, mapper)
    }
}

/// One point of the loss history.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LossPoint {
    /// Updates done.
    pub step: usize,
    /// Training loss of that update.
    pub train: f32,
    /// Validation loss (EMA weights), when computed at this step.
    pub val: Option<f32>,
}

/// Where one training step's time went (s). The backend runs eagerly on the CPU, so each phase's work is
/// done when its timer stops (the forward's ends with reading the loss back).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StepTimes {
    /// Forward and loss.
    pub forward_s: f64,
    /// Backward (and collecting the gradients).
    pub backward_s: f64,
    /// AdamW update.
    pub optimizer_s: f64,
    /// EMA update.
    pub ema_s: f64,
}

/// Everything a checkpoint stores besides tensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// Updates done.
    pub step: usize,
    /// The configuration.
    pub config: PolicyConfig,
    /// Normaliser statistics of the training split (None for in-memory data already normalised).
    pub normalizers: Option<Normalizers>,
    /// sha256 of the backbone that made the summaries, per camera summary key.
    pub backbone_sha256: BTreeMap<String, String>,
    /// Element names of each vector the policy reads and of the action (joint names, axes), from
    /// the training dataset's spec: an environment that orders or names them otherwise is refused
    /// instead of fed its joints in the wrong places. Empty in checkpoints written before it existed.
    #[serde(default)]
    pub element_names: BTreeMap<String, Vec<String>>,
    /// Loss history.
    pub history: Vec<LossPoint>,
    /// Parameter count.
    pub num_params: usize,
}

/// Reports from [`Trainer::run`].
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Updates done.
    pub step: usize,
    /// Total updates of the run.
    pub total: usize,
    /// Training loss of the last update.
    pub loss: f32,
    /// Learning rate of the last update.
    pub lr: f64,
    /// Validation loss, when just computed.
    pub val_loss: Option<f32>,
    /// Whether a checkpoint was just written.
    pub checkpointed: bool,
}

/// Where [`Trainer::run`] writes checkpoints.
#[derive(Debug, Clone)]
pub struct CheckpointPlan {
    /// The run folder (checkpoints go to `<run>/checkpoints/step_<N>`).
    pub run_dir: PathBuf,
    /// Normalisers to store.
    pub normalizers: Option<Normalizers>,
    /// Backbone hashes to store.
    pub backbone_sha256: BTreeMap<String, String>,
    /// Element names of the vectors and the action to store.
    pub element_names: BTreeMap<String, Vec<String>>,
}

/// The training state: weights (autodiff), EMA weights, AdamW moments, the step and the loss history.
pub struct Trainer {
    config: PolicyConfig,
    device: Device,
    model: Policy,
    ema: Option<Policy>,
    adam: Option<AdamState>,
    step: usize,
    history: Vec<LossPoint>,
}

impl Trainer {
    /// A fresh run: weights from `config.train.seed` on `device` (gradients are enabled on it).
    pub fn new(config: &PolicyConfig, device: &Device) -> Result<Self> {
        let device = device.clone().autodiff();
        let model = Policy::new(config, config.train.seed, &device)?;
        let ema = config.train.ema.then(|| model.valid());
        Ok(Self {
            config: config.clone(),
            device,
            model,
            ema,
            adam: None,
            step: 0,
            history: Vec::new(),
        })
    }

    /// Updates done.
    pub fn step(&self) -> usize {
        self.step
    }

    /// The configuration.
    pub fn config(&self) -> &PolicyConfig {
        &self.config
    }

    /// The loss history.
    pub fn history(&self) -> &[LossPoint] {
        &self.history
    }

    /// The training weights (autodiff).
    pub fn model(&self) -> &Policy {
        &self.model
    }

    /// The weights evaluation uses: the EMA when enabled, else the training weights (no autodiff).
    pub fn eval_model(&self) -> Policy {
        match &self.ema {
            Some(e) => e.clone(),
            None => self.model.valid(),
        }
    }

    /// One update on `batch` (made on this trainer's device); returns the loss before the update.
    pub fn train_step(&mut self, batch: &Batch) -> Result<f32> {
        self.train_step_timed(batch).map(|(loss, _)| loss)
    }

    /// [`Trainer::train_step`], also returning where the time went.
    pub fn train_step_timed(&mut self, batch: &Batch) -> Result<(f32, StepTimes)> {
        let t0 = std::time::Instant::now();
        let pred = self.model.forward(batch.tokens.clone())?;
        let loss = masked_l1(pred, batch);
        let loss_value = scalar(&loss)?;
        let t1 = std::time::Instant::now();
        let grads = loss.backward();
        let mut grads = GradientsParams::from_grads(grads, &self.model);
        let t2 = std::time::Instant::now();
        let lr = learning_rate(&self.config.train, self.step);
        let (m, v) = match self.adam.take() {
            Some(s) => (
                s.m.into_iter().map(|p| p.val()).collect(),
                s.v.into_iter().map(|p| p.val()).collect(),
            ),
            None => {
                let z = AdamState::zeros_like(&collect_params(&self.model));
                (
                    z.m.into_iter().map(|p| p.val()).collect(),
                    z.v.into_iter().map(|p| p.val()).collect(),
                )
            }
        };
        let mut mapper = AdamStep {
            grads: &mut grads,
            m,
            v,
            index: 0,
            lr,
            t: &self.config.train,
            time: (self.step + 1).min(i32::MAX as usize) as i32,
        };
        let model = self.model.clone().map(&mut mapper);
        let AdamStep { m, v, .. } = mapper;
        self.adam = Some(AdamState {
            m: m.into_iter().map(Param::from_tensor).collect(),
            v: v.into_iter().map(Param::from_tensor).collect(),
        });
        self.model = model;
        let t3 = std::time::Instant::now();
        if let Some(ema) = self.ema.take() {
            let mut e = EmaStep {
                params: collect_params(&self.model),
                index: 0,
                decay: ema_decay(&self.config.train, self.step),
            };
            self.ema = Some(ema.map(&mut e));
        }
        self.step += 1;
        let t4 = std::time::Instant::now();
        let times = StepTimes {
            forward_s: (t1 - t0).as_secs_f64(),
            backward_s: (t2 - t1).as_secs_f64(),
            optimizer_s: (t3 - t2).as_secs_f64(),
            ema_s: (t4 - t3).as_secs_f64(),
        };
        Ok((loss_value, times))
    }

    /// Validation loss of the evaluation weights over all of `val` (batches of `train.batch_size`).
    pub fn validation_loss(&self, val: &dyn SampleSource) -> Result<f32> {
        evaluate_loss(
            &self.eval_model(),
            &self.config,
            val,
            &self.device.clone().without_autodiff(),
        )
    }

    /// Trains until `train.steps` updates, reporting each update, evaluating every `eval_every` updates and
    /// at the end (when `val` is given), checkpointing every `checkpoint_every` updates and at the end.
    pub fn run(
        &mut self,
        train: &dyn SampleSource,
        val: Option<&dyn SampleSource>,
        plan: Option<&CheckpointPlan>,
        report: &mut dyn FnMut(&Progress),
    ) -> Result<()> {
        self.run_until(self.config.train.steps, train, val, plan, report)
    }

    /// [`Trainer::run`], stopping after update `stop` (≤ `train.steps`); the schedule still spans
    /// `train.steps`, so a run stopped here and resumed is the same as one that never stopped.
    pub fn run_until(
        &mut self,
        stop: usize,
        train: &dyn SampleSource,
        val: Option<&dyn SampleSource>,
        plan: Option<&CheckpointPlan>,
        report: &mut dyn FnMut(&Progress),
    ) -> Result<()> {
        if train.is_empty() {
            return Err(PolicyError::Input("no training samples".into()));
        }
        let t = self.config.train.clone();
        let stop = stop.min(t.steps);
        while self.step < stop {
            let idx = batch_indices(t.seed, self.step, train.len(), t.batch_size);
            let samples = idx
                .iter()
                .map(|&i| train.sample(i))
                .collect::<Result<Vec<_>>>()?;
            let batch = make_batch(&self.config, &samples, &self.device)?;
            let lr = learning_rate(&t, self.step);
            let loss = self.train_step(&batch)?;
            let done = self.step;
            let last = done == t.steps;
            let val_loss = match val {
                Some(v) if !v.is_empty() && (done.is_multiple_of(t.eval_every) || last) => {
                    Some(self.validation_loss(v)?)
                }
                _ => None,
            };
            self.history.push(LossPoint {
                step: done,
                train: loss,
                val: val_loss,
            });
            let mut checkpointed = false;
            if let Some(p) = plan {
                if done.is_multiple_of(t.checkpoint_every) || last || done == stop {
                    self.save_checkpoint(p)?;
                    checkpointed = true;
                }
            }
            report(&Progress {
                step: done,
                total: t.steps,
                loss,
                lr,
                val_loss,
                checkpointed,
            });
        }
        Ok(())
    }

    /// Writes `<run>/checkpoints/step_<N>/` and points `<run>/last` at it; returns the folder.
    pub fn save_checkpoint(&self, plan: &CheckpointPlan) -> Result<PathBuf> {
        let dir = plan
            .run_dir
            .join("checkpoints")
            .join(format!("step_{:08}", self.step));
        let meta = CheckpointMeta {
            step: self.step,
            config: self.config.clone(),
            normalizers: plan.normalizers.clone(),
            backbone_sha256: plan.backbone_sha256.clone(),
            element_names: plan.element_names.clone(),
            history: self.history.clone(),
            num_params: self.model.num_params(),
        };
        self.save_to(&dir, &meta)?;
        let last = plan.run_dir.join("last");
        write_file(&last, format!("{}\n", dir.display()).as_bytes())?;
        Ok(dir)
    }

    /// Writes the checkpoint files into `dir` (written to `dir.tmp` first, then renamed).
    pub fn save_to(&self, dir: &Path, meta: &CheckpointMeta) -> Result<()> {
        let tmp = dir.with_extension("tmp");
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| PolicyError::Io { path, source }
        };
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
        }
        std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
        save_module(&self.model.valid(), &tmp.join("model.safetensors"))?;
        if let Some(e) = &self.ema {
            save_module(e, &tmp.join("ema.safetensors"))?;
        }
        if let Some(a) = &self.adam {
            save_module(a, &tmp.join("adam.safetensors"))?;
        }
        let json =
            serde_json::to_vec_pretty(meta).map_err(|source| PolicyError::CheckpointMeta {
                path: tmp.join("meta.json"),
                source,
            })?;
        write_file(&tmp.join("meta.json"), &json)?;
        write_file(&tmp.join("config.toml"), self.config.to_toml()?.as_bytes())?;
        if dir.exists() {
            std::fs::remove_dir_all(dir).map_err(io(dir))?;
        }
        std::fs::rename(&tmp, dir).map_err(io(dir))?;
        Ok(())
    }

    /// Resumes from a checkpoint folder (or a run folder, whose `last` names one) on `device`.
    pub fn load(path: &Path, device: &Device) -> Result<(Self, CheckpointMeta)> {
        let dir = resolve_checkpoint(path)?;
        let meta = read_meta(&dir)?;
        let device = device.clone().autodiff();
        let mut model = Policy::new(&meta.config, meta.config.train.seed, &device)?;
        load_module(&mut model, &dir.join("model.safetensors"))?;
        let model = model.train();
        let ema = if meta.config.train.ema {
            let mut e = model.valid();
            load_module(&mut e, &dir.join("ema.safetensors"))?;
            Some(e)
        } else {
            None
        };
        let adam_path = dir.join("adam.safetensors");
        let adam = if adam_path.exists() {
            let mut a = AdamState::zeros_like(&collect_params(&model));
            load_module(&mut a, &adam_path)?;
            Some(a)
        } else {
            None
        };
        Ok((
            Self {
                config: meta.config.clone(),
                device,
                model,
                ema,
                adam,
                step: meta.step,
                history: meta.history.clone(),
            },
            meta,
        ))
    }
}

/// The checkpoint folder a path names: itself when it holds `meta.json`, else the one `<path>/last` names.
pub fn resolve_checkpoint(path: &Path) -> Result<PathBuf> {
    if path.join("meta.json").exists() {
        return Ok(path.to_path_buf());
    }
    let last = path.join("last");
    let text = std::fs::read_to_string(&last).map_err(|_| PolicyError::Checkpoint {
        path: path.to_path_buf(),
        message: "neither a checkpoint folder (no meta.json) nor a run folder (no `last` file)"
            .into(),
    })?;
    let dir = PathBuf::from(text.trim());
    if !dir.join("meta.json").exists() {
        return Err(PolicyError::Checkpoint {
            path: dir,
            message: "named by `last` but has no meta.json".into(),
        });
    }
    Ok(dir)
}

/// Reads a checkpoint's `meta.json`.
pub fn read_meta(dir: &Path) -> Result<CheckpointMeta> {
    let p = dir.join("meta.json");
    let bytes = std::fs::read(&p).map_err(|source| PolicyError::Io {
        path: p.clone(),
        source,
    })?;
    serde_json::from_slice(&bytes).map_err(|source| PolicyError::CheckpointMeta { path: p, source })
}

/// Loads the evaluation weights (EMA when the run had it) of a checkpoint, without autodiff.
pub fn load_eval_model(path: &Path, device: &Device) -> Result<(Policy, CheckpointMeta)> {
    let dir = resolve_checkpoint(path)?;
    let meta = read_meta(&dir)?;
    let mut model = Policy::new(&meta.config, meta.config.train.seed, device)?;
    let ema = dir.join("ema.safetensors");
    let file = if ema.exists() {
        ema
    } else {
        dir.join("model.safetensors")
    };
    load_module(&mut model, &file)?;
    Ok((model, meta))
}

/// Masked L1 of `model` over all of `data`.
pub fn evaluate_loss(
    model: &Policy,
    config: &PolicyConfig,
    data: &dyn SampleSource,
    device: &Device,
) -> Result<f32> {
    let bs = config.train.batch_size.max(1);
    let (mut sum, mut count) = (0.0f64, 0usize);
    let mut start = 0;
    while start < data.len() {
        let end = (start + bs).min(data.len());
        let samples = (start..end)
            .map(|i| data.sample(i))
            .collect::<Result<Vec<_>>>()?;
        let batch = make_batch(config, &samples, device)?;
        let pred = model.forward(batch.tokens.clone())?;
        let w = (batch.valid_steps * config.model.action_dim) as f64;
        sum += scalar(&masked_l1(pred, &batch))? as f64 * w;
        count += batch.valid_steps * config.model.action_dim;
        start = end;
    }
    Ok((sum / count.max(1) as f64) as f32)
}

/// The single value of a 1-element tensor.
pub fn scalar(t: &Tensor<1>) -> Result<f32> {
    t.to_data()
        .try_to_vec::<f32>()
        .ok()
        .and_then(|v| v.first().copied())
        .ok_or_else(|| PolicyError::Input("expected a scalar tensor".into()))
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).map_err(|source| PolicyError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Saves a module's tensors as safetensors.
pub fn save_module<M: Module>(m: &M, path: &Path) -> Result<()> {
    let mut store = SafetensorsStore::from_file(path);
    m.save_into(&mut store)
        .map_err(|e| PolicyError::Checkpoint {
            path: path.to_path_buf(),
            message: format!("saving: {e}"),
        })
}

/// Loads a module's tensors from safetensors; every tensor must be present with its shape.
pub fn load_module<M: Module>(m: &mut M, path: &Path) -> Result<()> {
    let mut store = SafetensorsStore::from_file(path);
    let r = m
        .load_from(&mut store)
        .map_err(|e| PolicyError::Checkpoint {
            path: path.to_path_buf(),
            message: format!("loading: {e}"),
        })?;
    if !r.missing.is_empty() || !r.errors.is_empty() {
        return Err(PolicyError::Checkpoint {
            path: path.to_path_buf(),
            message: format!(
                "{} tensors missing ({:?}...), {} errors ({:?}...)",
                r.missing.len(),
                r.missing.iter().take(3).collect::<Vec<_>>(),
                r.errors.len(),
                r.errors.iter().take(3).collect::<Vec<_>>()
            ),
        });
    }
    Ok(())
}

/// The masked L1 of predicting zero for every normalised action (for z-scored actions: the training split's
/// mean), over the in-episode steps of `data`: the loss a policy that ignores its observations reaches.
pub fn zero_prediction_loss(config: &PolicyConfig, data: &dyn SampleSource) -> Result<f32> {
    let da = config.model.action_dim;
    let (mut sum, mut count) = (0.0f64, 0usize);
    for i in 0..data.len() {
        let s = data.sample(i)?;
        for (row, &valid) in s.actions.chunks(da).zip(&s.mask) {
            if valid {
                sum += row.iter().map(|a| f64::from(a.abs())).sum::<f64>();
                count += da;
            }
        }
    }
    Ok((sum / count.max(1) as f64) as f32)
}
