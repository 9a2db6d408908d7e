//! A trained checkpoint as an action source: at every replanning step the frozen backbone summarises
//! the policy's cameras (one batch over every environment that replans), the vector observations are
//! read by the keys the checkpoint was trained on, the policy predicts one action chunk per
//! environment (one observation at a time unless [`CheckpointSource::set_batch_policy`], so that an
//! episode's result depends on its seed alone) and its first T_a actions are executed before the next
//! replanning step (receding horizon). The backbone must be the one whose summaries the checkpoint was trained on
//! (sha256 checked).

use std::collections::{BTreeMap, VecDeque};
use std::path::Path;
use std::time::Instant;

use fingereye_backbone::{file_sha256, Backbone, OnnxBackbone, RgbImage as BackboneImage};
use fingereye_data::keys::Key;
use fingereye_policy::burn::tensor::Device;
use fingereye_policy::diagnostics::{AttentionAccumulator, AttentionDiagnostics};
use fingereye_policy::model::DecoderTrace;
use fingereye_policy::runtime::PolicyRuntime;
use fingereye_policy::train::load_eval_model;
use fingereye_policy::PolicyConfig;

use crate::env::Env;
use crate::observation::Needs;
use crate::source::{ActionSource, EpisodeStart, ReplanStats};
use crate::{EpisodeError, Result};

/// One observation key the checkpoint reads, and where it comes from.
#[derive(Clone, Debug)]
enum Input {
    /// A camera's backbone summary.
    Summary { key: String, camera: String },
    /// A module's W+T tactile map through the backbone, drawn as the summary cache draws it.
    Tactile { key: String, module: String },
    /// A vector observation (proprioception, ΔL, …).
    Vector { key: String, parsed: Key },
}

/// A checkpoint in the loop.
pub struct CheckpointSource {
    runtime: PolicyRuntime,
    backbone: Box<dyn Backbone>,
    inputs: Vec<Input>,
    uses_sensing: bool,
    uses_tactile: bool,
    queues: Vec<VecDeque<Vec<f32>>>,
    stats: Vec<ReplanStats>,
    attention: Option<AttentionAccumulator>,
    batch_policy: bool,
    action_steps: Option<usize>,
    label: String,
    backbone_s: f64,
    policy_s: f64,
    /// Reused per call: the environments that replan, their observation maps.
    replan: Vec<usize>,
    maps: Vec<BTreeMap<String, Vec<f32>>>,
    /// Reused per call: the tactile maps of the replanning environments as backbone images.
    tactile_pixels: Vec<Vec<u8>>,
    /// Element names of the vectors and the action in the training data (empty: unknown).
    element_names: BTreeMap<String, Vec<String>>,
    /// Whether the environment has been checked against `element_names`.
    names_checked: bool,
}

impl CheckpointSource {
    /// Loads the evaluation weights of `checkpoint` (a run folder or one checkpoint) onto `device`,
    /// with `backbone` (the default EfficientNet-Lite0 when `None`); refuses a backbone whose sha256
    /// differs from the one the checkpoint's summaries were made with.
    pub fn load(checkpoint: &Path, backbone: Option<&Path>, device: &Device) -> Result<Self> {
        let (model, meta) = load_eval_model(checkpoint, device)?;
        let backbone = match backbone {
            Some(p) => OnnxBackbone::open(p)?,
            None => OnnxBackbone::default_model()?,
        };
        let sha = file_sha256(backbone.model_path())?;
        for (key, want) in &meta.backbone_sha256 {
            if *want != sha {
                return Err(EpisodeError::BackboneMismatch {
                    key: key.clone(),
                    checkpoint: want.clone(),
                    backbone: sha.clone(),
                    path: backbone.model_path().display().to_string(),
                });
            }
        }
        let element_names = meta.element_names;
        let runtime = PolicyRuntime::new(model, meta.config, meta.normalizers, device);
        Ok(Self::new(
            runtime,
            Box::new(backbone),
            checkpoint.display().to_string(),
        )?
        .with_element_names(element_names))
    }

    /// Checks the environment against these element names of the vectors and the action (the
    /// training dataset's, from the checkpoint) before its first episode.
    pub fn with_element_names(mut self, names: BTreeMap<String, Vec<String>>) -> Self {
        self.element_names = names;
        self.names_checked = false;
        self
    }

    /// Refuses an environment whose layout names an array's elements otherwise than the training
    /// data did (arrays the environment lacks are the observation checks' business).
    fn check_element_names(&self, envs: &dyn Env) -> Result<()> {
        let spec = envs.dataset_spec();
        for (key, trained) in &self.element_names {
            if let Some(array) = spec.arrays.iter().find(|a| &a.key == key) {
                if !array.names.is_empty() && array.names != *trained {
                    return Err(EpisodeError::ElementNames {
                        source_name: format!("checkpoint {} (its training data)", self.label),
                        key: key.clone(),
                        expected: trained.clone(),
                        env: array.names.clone(),
                    });
                }
            }
        }
        Ok(())
    }

    /// A source over an in-memory runtime and backbone (already checked against each other).
    pub fn new(runtime: PolicyRuntime, backbone: Box<dyn Backbone>, label: String) -> Result<Self> {
        let config = runtime.config().clone();
        let mut inputs = Vec::new();
        let mut uses_sensing = false;
        let mut uses_tactile = false;
        for key in config.obs_keys() {
            match Key::parse(&key) {
                Some(Key::Summary(camera)) => inputs.push(Input::Summary { key, camera }),
                Some(Key::TactileSummary(module)) => {
                    uses_tactile = true;
                    inputs.push(Input::Tactile { key, module });
                }
                Some(parsed) => {
                    uses_sensing |= matches!(
                        parsed,
                        Key::DeltaL(_) | Key::DeltaLValid(_) | Key::Wrench(_)
                    );
                    inputs.push(Input::Vector { key, parsed });
                }
                None => {
                    return Err(EpisodeError::MissingObservation {
                        source_name: format!("checkpoint {label}"),
                        key,
                        hint: " (not a key of the dataset vocabulary)".into(),
                    })
                }
            }
        }
        Ok(Self {
            runtime,
            backbone,
            inputs,
            uses_sensing,
            uses_tactile,
            queues: Vec::new(),
            stats: Vec::new(),
            attention: None,
            batch_policy: false,
            action_steps: None,
            label,
            backbone_s: 0.0,
            policy_s: 0.0,
            replan: Vec::new(),
            maps: Vec::new(),
            tactile_pixels: Vec::new(),
            element_names: BTreeMap::new(),
            names_checked: true,
        })
    }

    /// The checkpoint's configuration.
    pub fn config(&self) -> &PolicyConfig {
        self.runtime.config()
    }

    /// Runs the policy on every replanning environment's observation in one batch (faster with many
    /// environments) instead of one observation at a time. A matrix product's rows come out a few ulp
    /// apart with the batch size (measured: up to 4e-7 on the normalised actions), which the contact
    /// dynamics amplify, so with batching an episode's outcome depends on which other episodes replan at
    /// the same step; one at a time (the default), it depends on its seed alone.
    pub fn set_batch_policy(&mut self, on: bool) {
        self.batch_policy = on;
    }

    /// Executes `n` actions of every chunk before replanning (1 ≤ n ≤ T_p) instead of the checkpoint's
    /// T_a: the receding horizon is an inference-time choice.
    pub fn set_action_steps(&mut self, n: usize) -> Result<()> {
        let tp = self.runtime.config().model.horizon;
        if n == 0 || n > tp {
            return Err(EpisodeError::Config(format!(
                "{n} executed actions per chunk: the checkpoint predicts {tp}, so 1 to {tp}"
            )));
        }
        self.action_steps = Some(n);
        Ok(())
    }

    /// Actions executed per chunk.
    pub fn action_steps(&self) -> usize {
        self.action_steps
            .unwrap_or(self.runtime.config().model.n_action_steps)
    }

    /// Records the decoder's cross-attention at every replanning step from now on.
    pub fn record_attention(&mut self) {
        self.attention = Some(AttentionAccumulator::new(
            self.runtime.model(),
            self.runtime.config(),
        ));
    }

    /// The attention statistics over the replanning steps so far (when recorded).
    pub fn attention(&self) -> Option<AttentionDiagnostics> {
        self.attention.as_ref().map(AttentionAccumulator::finish)
    }

    /// Latency statistics of every prediction so far.
    pub fn policy_latency(&self) -> fingereye_policy::runtime::LatencyStats {
        self.runtime.latency()
    }

    /// The raw (not normalised) observation the policy would be given for environment `env`'s current
    /// observation, by key, exactly as a replanning step builds it: what training reads from a dataset
    /// and its summary cache (`fingereye_policy::data::observation_at`), for parity checks.
    pub fn observation_map(
        &mut self,
        envs: &dyn Env,
        env: usize,
    ) -> Result<BTreeMap<String, Vec<f32>>> {
        self.replan.clear();
        self.replan.push(env);
        self.build_maps(envs)?;
        Ok(self.maps[0].clone())
    }

    fn ensure(&mut self, env: usize) {
        if self.queues.len() <= env {
            self.queues.resize_with(env + 1, VecDeque::new);
            self.stats.resize(env + 1, ReplanStats::default());
        }
    }

    /// Builds the observation maps of the environments in `self.replan` (one backbone batch).
    fn build_maps(&mut self, envs: &dyn Env) -> Result<()> {
        let t = Instant::now();
        let n = self.replan.len();
        // The tactile maps first, drawn into buffers that outlive the batch below.
        let mut k = 0;
        for &i in &self.replan {
            let obs = envs.observation(i);
            for input in &self.inputs {
                if let Input::Tactile { key, module } = input {
                    let t = obs
                        .tactile
                        .iter()
                        .find(|t| &t.module == module)
                        .ok_or_else(|| EpisodeError::MissingObservation {
                            source_name: format!("checkpoint {}", self.label),
                            key: key.clone(),
                            hint: format!(" (no tactile map of {module:?})"),
                        })?;
                    if self.tactile_pixels.len() <= k {
                        self.tactile_pixels.push(Vec::new());
                    }
                    fingereye_backbone::tactile::tactile_rgb(&t.cells, &mut self.tactile_pixels[k]);
                    k += 1;
                }
            }
        }
        // Every camera image and tactile map of every replanning environment, one backbone batch.
        let mut images: Vec<BackboneImage<'_>> = Vec::new();
        let mut k = 0;
        for &i in &self.replan {
            let obs = envs.observation(i);
            for input in &self.inputs {
                if let Input::Tactile { module, .. } = input {
                    let t = obs.tactile.iter().find(|t| &t.module == module);
                    let (w, h) = t.map(|t| (t.cols as u32, t.rows as u32)).unwrap_or((0, 0));
                    images.push(BackboneImage::new(w, h, &self.tactile_pixels[k]));
                    k += 1;
                }
                if let Input::Summary { camera, key } = input {
                    let c = obs
                        .camera(camera)
                        .ok_or_else(|| EpisodeError::MissingObservation {
                            source_name: format!("checkpoint {}", self.label),
                            key: key.clone(),
                            hint: format!(" (no camera {camera:?})"),
                        })?;
                    images.push(BackboneImage::new(
                        c.image.width(),
                        c.image.height(),
                        c.image.as_raw(),
                    ));
                }
            }
        }
        let summaries = if images.is_empty() {
            Vec::new()
        } else {
            self.backbone.summarize(&images)?
        };
        drop(images);
        let backbone_s = t.elapsed().as_secs_f64();
        self.backbone_s += backbone_s;
        let d = self.backbone.summary_dim();
        self.maps.resize_with(n, BTreeMap::new);
        let mut next_image = 0;
        for (k, &i) in self.replan.iter().enumerate() {
            let obs = envs.observation(i);
            let map = &mut self.maps[k];
            for input in &self.inputs {
                match input {
                    Input::Summary { key, .. } | Input::Tactile { key, .. } => {
                        let v = map.entry(key.clone()).or_default();
                        v.clear();
                        v.extend_from_slice(&summaries[next_image * d..(next_image + 1) * d]);
                        next_image += 1;
                    }
                    Input::Vector { key, parsed } => {
                        let v = map.entry(key.clone()).or_default();
                        if !obs.vector_into(parsed, v) {
                            return Err(EpisodeError::MissingObservation {
                                source_name: format!("checkpoint {}", self.label),
                                key: key.clone(),
                                hint: String::new(),
                            });
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// Predicts chunks for the environments in `self.replan` and queues their first T_a actions.
    fn replan(&mut self, envs: &dyn Env) -> Result<()> {
        let t = Instant::now();
        let n = self.replan.len();
        self.build_maps(envs)?;
        let tp = Instant::now();
        let batch = if self.batch_policy { n.max(1) } else { 1 };
        let mut chunks = Vec::with_capacity(n);
        for start in (0..n).step_by(batch) {
            let range = start..(start + batch).min(n);
            let mut trace = self.attention.as_ref().map(|_| DecoderTrace::default());
            let len = range.len();
            chunks.extend(
                self.runtime
                    .predict_batch(&self.maps[range], trace.as_mut())?,
            );
            if let (Some(acc), Some(tr)) = (self.attention.as_mut(), trace) {
                acc.add(tr, len)?;
            }
        }
        let policy_s = tp.elapsed().as_secs_f64();
        self.policy_s += policy_s;
        let ta = self.action_steps();
        let latency = t.elapsed().as_secs_f64();
        for (k, chunk) in chunks.into_iter().enumerate() {
            let i = self.replan[k];
            self.queues[i].extend(chunk.into_iter().take(ta));
            self.stats[i].replans += 1;
            self.stats[i].latency_s += latency;
        }
        Ok(())
    }
}

impl ActionSource for CheckpointSource {
    fn name(&self) -> String {
        format!(
            "checkpoint {} ({})",
            self.label,
            self.runtime.config().model.variant_name()
        )
    }

    fn begin(&mut self, envs: &dyn Env, env: usize, _start: EpisodeStart) -> Result<()> {
        if !self.names_checked {
            self.check_element_names(envs)?;
            self.names_checked = true;
        }
        self.ensure(env);
        self.queues[env].clear();
        self.stats[env] = ReplanStats::default();
        Ok(())
    }

    fn needs(&self, env: usize) -> Needs {
        let replanning = self.queues.get(env).is_none_or(VecDeque::is_empty);
        Needs {
            cameras: replanning,
            // The tracker sees every frame, as the sensing service does on a rig.
            sensing: self.uses_sensing,
            tactile: replanning && self.uses_tactile,
            third: false,
        }
    }

    fn act(&mut self, envs: &dyn Env, ids: &[usize], actions: &mut [Vec<f32>]) -> Result<()> {
        self.replan.clear();
        for &i in ids {
            self.ensure(i);
            if self.queues[i].is_empty() {
                self.replan.push(i);
            }
        }
        if !self.replan.is_empty() {
            self.replan(envs)?;
        }
        for (&i, out) in ids.iter().zip(actions.iter_mut()) {
            let a = self.queues[i].pop_front().ok_or_else(|| {
                EpisodeError::Config("the policy predicted an empty action chunk".into())
            })?;
            out.clear();
            out.extend_from_slice(&a);
        }
        Ok(())
    }

    fn take_replan_stats(&mut self, env: usize) -> ReplanStats {
        self.ensure(env);
        std::mem::take(&mut self.stats[env])
    }

    fn stage_times(&self) -> Vec<(&'static str, f64)> {
        vec![("backbone", self.backbone_s), ("policy", self.policy_s)]
    }
}
