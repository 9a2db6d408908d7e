//! A training run as `fingereye train`, the demo and the experiment jobs start it: the configuration from
//! a file or a preset over the dataset, the command's overrides, size matching, the normalisers fitted on
//! the training episodes, the run folder, and resumption from the run's last checkpoint.
//!
//! [`prepare`] does everything up to the first update and says what it decided in [`PreparedRun::notes`];
//! [`PreparedRun::train`] runs the updates and reports each one. Printing, progress bars and plots are the
//! caller's.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use fingereye_data::{Dataset, EpisodeSplit, Normalizers, SplitConfig};

use crate::config::{parse_variant, PolicyConfig};
use crate::data::{SampleSource, WindowSource};
use crate::device;
use crate::summary::{adapt_to_dataset, check_backbones, dataset_backbones, read_summary_dim};
use crate::train::{zero_prediction_loss, CheckpointPlan, LossPoint, Progress, Trainer};
use crate::{task_preset, Modality, PolicyError, Result};

/// Where a new run's configuration comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum ConfigSource {
    /// A policy configuration TOML file.
    File(PathBuf),
    /// A built-in configuration (`paper` or `quick`) over the dataset's own groups and action width; with
    /// [`RunSpec::modality`] or [`RunSpec::task`], the paper's task settings and that observation preset.
    Preset(String),
}

/// What to train: the dataset, the run folder, the configuration and the overrides of `fingereye train`.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSpec {
    /// The dataset with its cached summaries.
    pub dataset: PathBuf,
    /// The run folder (an existing run resumes from its last checkpoint).
    pub out: PathBuf,
    /// Where a new run's configuration comes from (ignored when resuming).
    pub source: Option<ConfigSource>,
    /// The observation preset of a preset run, e.g. `W+FE` (the default when a task is given).
    pub modality: Option<String>,
    /// The task whose paper settings a preset run takes (default: the dataset's task when a modality is
    /// given).
    pub task: Option<String>,
    /// Updates to run (instead of the configuration's).
    pub steps: Option<usize>,
    /// Passes over the training windows (instead of a step count).
    pub epochs: Option<usize>,
    /// Seed of the initial weights and the batch order.
    pub seed: Option<u64>,
    /// Fusion variant, e.g. `NoEnc+FDec`.
    pub variant: Option<String>,
    /// Size matching against this variant's parameter count.
    pub match_params: Option<String>,
    /// Compute device name (`flex`, `wgpu`, `cuda[:N]`, ...).
    pub device: String,
}

impl RunSpec {
    /// A run of `dataset` into `out` on the CPU with nothing overridden.
    pub fn new(dataset: impl Into<PathBuf>, out: impl Into<PathBuf>) -> Self {
        Self {
            dataset: dataset.into(),
            out: out.into(),
            source: None,
            modality: None,
            task: None,
            steps: None,
            epochs: None,
            seed: None,
            variant: None,
            match_params: None,
            device: "flex".into(),
        }
    }

    fn overrides_given(&self) -> bool {
        self.variant.is_some()
            || self.match_params.is_some()
            || self.steps.is_some()
            || self.epochs.is_some()
            || self.seed.is_some()
            || self.modality.is_some()
    }
}

/// A run ready for its first (or next) update.
pub struct PreparedRun {
    trainer: Trainer,
    normalizers: Normalizers,
    backbones: BTreeMap<String, String>,
    element_names: BTreeMap<String, Vec<String>>,
    dataset: Dataset,
    out: PathBuf,
    resumed_at: Option<usize>,
    notes: Vec<String>,
}

/// What a training run ended with.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// The configuration trained (size-matched when asked).
    pub config: PolicyConfig,
    /// Updates done.
    pub steps: usize,
    /// Training loss of the last update.
    pub final_train: Option<f32>,
    /// The last validation loss (EMA weights), when a validation split exists.
    pub final_val: Option<f32>,
    /// The validation loss of predicting the training mean (zero in normalised units), for scale.
    pub val_baseline: Option<f32>,
    /// Every update's training loss (and validation losses where computed).
    pub history: Vec<LossPoint>,
    /// Wall time of the training loop (s).
    pub train_s: f64,
    /// Episodes of the training split.
    pub train_episodes: usize,
}

/// What [`PreparedRun::train`] reports.
#[derive(Debug)]
pub enum RunEvent<'a> {
    /// The windows are read; the updates start.
    Started {
        /// The configuration being trained.
        config: &'a PolicyConfig,
        /// Training windows.
        train_windows: usize,
        /// Episodes of the training split.
        train_episodes: usize,
        /// Validation windows (0 without a validation split).
        val_windows: usize,
        /// The update the run starts from (0 for a new run).
        from_step: usize,
    },
    /// One update done.
    Step(&'a Progress),
}

/// Adds what was being done to an error.
fn context(what: impl Into<String>) -> impl FnOnce(PolicyError) -> PolicyError {
    let what = what.into();
    move |source| PolicyError::Context {
        what,
        source: Box::new(source),
    }
}

/// The groups of a configuration and their members, for a one-line summary.
fn groups_line(c: &PolicyConfig) -> String {
    c.groups
        .iter()
        .map(|g| format!("{} {:?}", g.name, g.members))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Checks that every key the configuration reads is in the dataset (recorded, or derived like the summaries).
pub fn check_keys(ds: &Dataset, config: &PolicyConfig) -> Result<()> {
    let have = ds.array_keys();
    for k in config.obs_keys().iter().chain([&config.action_key]) {
        let derived = ds.path().join("data").join(k).join("zarr.json").is_file();
        if !have.contains(&k.as_str()) && !derived {
            return Err(PolicyError::Input(format!(
                "the dataset {} has no array {k:?} (recorded arrays: {:?}){}",
                ds.path().display(),
                have,
                if k.ends_with("/summary") {
                    "; run `fingereye cache` for its camera first"
                } else {
                    ""
                }
            )));
        }
    }
    Ok(())
}

/// Reads the windows of `episodes` normalised by `normalizers`.
pub fn window_source<'a>(
    ds: &Dataset,
    episodes: &[usize],
    config: &'a PolicyConfig,
    normalizers: &'a Normalizers,
) -> Result<WindowSource<'a>> {
    WindowSource::new(ds, episodes, config, normalizers).map_err(context(format!(
        "reading the windows of {} episodes",
        episodes.len()
    )))
}

/// The configuration of a new run: from its source, with the overrides applied, validated and size-matched.
fn new_config(spec: &RunSpec, ds: &Dataset, notes: &mut Vec<String>) -> Result<PolicyConfig> {
    let mut config = match &spec.source {
        Some(ConfigSource::File(p)) => PolicyConfig::load(p)?,
        Some(ConfigSource::Preset(name)) if spec.modality.is_some() || spec.task.is_some() => {
            let modality: Modality = spec.modality.as_deref().unwrap_or("W+FE").parse()?;
            let task = spec.task.clone().unwrap_or_else(|| ds.spec().task.clone());
            let mut c = task_preset(name, &task, modality, ds.spec()).map_err(context(format!(
                "preset {name:?}, task {task:?}, modality {modality}"
            )))?;
            read_summary_dim(&mut c, ds)?;
            notes.push(format!(
                "preset {name:?}, task {task}, modality {modality} on {}: groups {}; T_p/T_a {}/{}; D = {}, d_a = {}",
                spec.dataset.display(),
                groups_line(&c),
                c.model.horizon,
                c.model.n_action_steps,
                c.model.summary_dim,
                c.model.action_dim
            ));
            c
        }
        Some(ConfigSource::Preset(name)) => {
            let mut c = PolicyConfig::preset(name)?;
            adapt_to_dataset(&mut c, ds)?;
            notes.push(format!(
                "preset {name:?} on {}: groups {}; D = {}, d_a = {}",
                spec.dataset.display(),
                groups_line(&c),
                c.model.summary_dim,
                c.model.action_dim
            ));
            c
        }
        None => {
            return Err(PolicyError::Config(
                "give --config CONFIG.toml or --preset paper|quick".into(),
            ))
        }
    };
    if let Some(s) = spec.steps {
        config.train.steps = s;
        config.train.epochs = None;
    }
    if let Some(e) = spec.epochs {
        config.train.epochs = Some(e);
    }
    if let Some(seed) = spec.seed {
        config.train.seed = seed;
    }
    if let Some(v) = &spec.variant {
        (config.model.encoder, config.model.decoder) = parse_variant(v)?;
    }
    if let Some(v) = &spec.match_params {
        config.match_params = Some(v.clone());
    }
    config.validate()?;
    Ok(match config.match_reference()? {
        None => config,
        Some(reference) => {
            let matched = config.resolve_match_params()?;
            notes.push(format!(
                "size matching: {} FFN {}/{} (enc/dec) -> {} gives {} parameters; {} has {}",
                config.model.variant_name(),
                config.model.enc_ffn_dim,
                config.model.dec_ffn_dim,
                matched.model.dec_ffn_dim,
                matched.param_count(),
                reference.model.variant_name(),
                reference.param_count()
            ));
            matched
        }
    })
}

/// The episode split of a configuration (its validation fraction and split seed).
fn split_of(ds: &Dataset, config: &PolicyConfig) -> Result<EpisodeSplit> {
    Ok(EpisodeSplit::of(
        ds,
        &SplitConfig {
            val_fraction: config.train.val_fraction,
            seed: config.train.split_seed(),
        },
    )?)
}

/// The element names the dataset's spec gives the policy's vector inputs and its action (arrays
/// without names, such as camera summaries, are left out).
fn element_names(ds: &Dataset, config: &PolicyConfig) -> BTreeMap<String, Vec<String>> {
    let wanted: Vec<String> = config
        .obs_keys()
        .into_iter()
        .chain([config.action_key.clone()])
        .collect();
    ds.spec()
        .arrays
        .iter()
        .filter(|a| !a.names.is_empty() && wanted.contains(&a.key))
        .map(|a| (a.key.clone(), a.names.clone()))
        .collect()
}

/// Opens the dataset and the run folder, and builds (or resumes) the trainer.
pub fn prepare(spec: &RunSpec) -> Result<PreparedRun> {
    let device = device::by_name(&spec.device)?;
    let ds = Dataset::open_read_only(&spec.dataset)
        .map_err(|e| context(format!("opening {}", spec.dataset.display()))(e.into()))?;
    let mut notes = Vec::new();
    if spec.out.join("last").exists() {
        let (trainer, meta) = Trainer::load(&spec.out, &device)
            .map_err(context(format!("resuming {}", spec.out.display())))?;
        check_backbones(
            &dataset_backbones(&ds, &meta.config)?,
            &meta.backbone_sha256,
        )?;
        let normalizers = meta
            .normalizers
            .clone()
            .ok_or_else(|| PolicyError::Checkpoint {
                path: spec.out.clone(),
                message: "the checkpoint has no normaliser statistics".into(),
            })?;
        if spec.overrides_given() {
            notes.push(
                "note: --variant, --match-params, --steps, --epochs, --modality and --seed are ignored when resuming (the checkpoint's configuration holds)".into(),
            );
        }
        notes.push(format!(
            "resuming {} at step {} of {}",
            spec.out.display(),
            meta.step,
            meta.config.train.steps
        ));
        return Ok(PreparedRun {
            trainer,
            normalizers,
            backbones: meta.backbone_sha256,
            element_names: meta.element_names,
            dataset: ds,
            out: spec.out.clone(),
            resumed_at: Some(meta.step),
            notes,
        });
    }
    let mut config = new_config(spec, &ds, &mut notes)?;
    check_keys(&ds, &config)?;
    let backbones = dataset_backbones(&ds, &config)?;
    let split = split_of(&ds, &config)?;
    let vk = config.normalized_keys();
    let vk_refs: Vec<&str> = vk.iter().map(String::as_str).collect();
    let normalizers = Normalizers::fit(&ds, &split, &vk_refs, &config.action_key)
        .map_err(|e| context("fitting the normalisers on the training episodes")(e.into()))?;
    if let Some(epochs) = config.train.epochs {
        let ranges = ds.episodes();
        let windows: usize = split
            .train
            .iter()
            .filter_map(|&e| ranges.get(e))
            .map(|r| (r.end - r.start) as usize)
            .sum();
        config.train.steps = config.train.steps_for_epochs(epochs, windows);
        notes.push(format!(
            "{epochs} epochs over {windows} training windows at batch {}: {} steps",
            config.train.batch_size, config.train.steps
        ));
    }
    let io = |source| PolicyError::Io {
        path: spec.out.clone(),
        source,
    };
    std::fs::create_dir_all(&spec.out).map_err(io)?;
    std::fs::write(spec.out.join("config.toml"), config.to_toml()?).map_err(io)?;
    let element_names = element_names(&ds, &config);
    Ok(PreparedRun {
        trainer: Trainer::new(&config, &device)?,
        normalizers,
        backbones,
        element_names,
        dataset: ds,
        out: spec.out.clone(),
        resumed_at: None,
        notes,
    })
}

impl PreparedRun {
    /// What preparing decided (the preset and its groups, size matching, epochs as steps, resumption), one
    /// line each, for the caller to show.
    pub fn notes(&self) -> &[String] {
        &self.notes
    }

    /// The configuration that will be trained.
    pub fn config(&self) -> &PolicyConfig {
        self.trainer.config()
    }

    /// The update a resumed run continues from (`None` for a new run).
    pub fn resumed_at(&self) -> Option<usize> {
        self.resumed_at
    }

    /// The run folder.
    pub fn out(&self) -> &Path {
        &self.out
    }

    /// Runs the remaining updates, checkpointing into the run folder, and reports each one.
    pub fn train(mut self, report: &mut dyn FnMut(RunEvent<'_>)) -> Result<RunOutcome> {
        let config = self.trainer.config().clone();
        let split = split_of(&self.dataset, &config)?;
        let train = window_source(&self.dataset, &split.train, &config, &self.normalizers)?;
        let val = if split.val.is_empty() {
            None
        } else {
            Some(window_source(
                &self.dataset,
                &split.val,
                &config,
                &self.normalizers,
            )?)
        };
        report(RunEvent::Started {
            config: &config,
            train_windows: train.len(),
            train_episodes: split.train.len(),
            val_windows: val.as_ref().map_or(0, |v| v.len()),
            from_step: self.trainer.step(),
        });
        let plan = CheckpointPlan {
            run_dir: self.out.clone(),
            normalizers: Some(self.normalizers.clone()),
            backbone_sha256: std::mem::take(&mut self.backbones),
            element_names: std::mem::take(&mut self.element_names),
        };
        let val_baseline = match &val {
            Some(v) => Some(zero_prediction_loss(&config, v)?),
            None => None,
        };
        let t0 = std::time::Instant::now();
        self.trainer.run(
            &train,
            val.as_ref().map(|v| v as &dyn SampleSource),
            Some(&plan),
            &mut |p| report(RunEvent::Step(p)),
        )?;
        let train_s = t0.elapsed().as_secs_f64();
        let history = self.trainer.history().to_vec();
        Ok(RunOutcome {
            config,
            steps: self.trainer.step(),
            final_train: history.last().map(|p| p.train),
            final_val: history.iter().rev().find_map(|p| p.val),
            val_baseline,
            history,
            train_s,
            train_episodes: split.train.len(),
        })
    }
}
