//! The experiment spec (TOML): tasks, observation presets and policy interfaces, training and
//! evaluation seeds, and the scale (demonstrations, training length, rollouts), validated on load.

use std::collections::BTreeMap;
use std::path::Path;

use fingereye_policy::config::parse_variant;
use fingereye_policy::{task_settings, Modality};
use serde::{Deserialize, Serialize};

use crate::error::{ExperimentError, Result};

/// A whole experiment matrix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Spec {
    /// Short name (used in job and Slurm names).
    pub name: String,
    /// What the spec is for, and what it reduces against the paper.
    #[serde(default)]
    pub description: String,
    /// Tasks (`coin`, `nut`, `peg`).
    pub tasks: Vec<String>,
    /// Observation presets trained with `default_interface` (Tables 1 and 2, and W+FE+P).
    pub modalities: Vec<String>,
    /// Policy interfaces trained on W+FE (Table 3; Table A reads the flat decoders among them).
    #[serde(default)]
    pub interfaces: Vec<String>,
    /// The interface of the modality rows (the paper: `GEnc+GDec`).
    #[serde(default = "default_interface")]
    pub default_interface: String,
    /// Training seeds (weights and batch order; never the data).
    pub train_seeds: Vec<u64>,
    /// Evaluation seeds (episode i of seed s starts from a reset drawn from s and i).
    pub eval_seeds: Vec<u64>,
    /// Demonstration collection.
    #[serde(default)]
    pub collect: CollectSpec,
    /// Training.
    #[serde(default)]
    pub train: TrainSpec,
    /// Evaluation.
    #[serde(default)]
    pub eval: EvalSpec,
}

fn default_interface() -> String {
    "GEnc+GDec".into()
}

/// How the demonstrations of each task are collected (`fingereye sim collect`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollectSpec {
    /// Demonstrations per task (absent tasks: the paper's count, 50 / 50 / 200).
    #[serde(default)]
    pub demos: BTreeMap<String, usize>,
    /// Rollout seed of the collection.
    #[serde(default)]
    pub seed: u64,
    /// Randomise lights, colours and camera noise as well as the reset.
    #[serde(default = "yes")]
    pub appearance: bool,
    /// Appearance copies per demonstration (`sim collect --augment`).
    #[serde(default)]
    pub augment: usize,
    /// Environments stepped together.
    #[serde(default = "two")]
    pub envs: usize,
}

impl Default for CollectSpec {
    fn default() -> Self {
        Self {
            demos: BTreeMap::new(),
            seed: 0,
            appearance: true,
            augment: 0,
            envs: 2,
        }
    }
}

/// How each cell is trained (`fingereye train`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainSpec {
    /// Policy preset: `paper` (4+4 layers, d 512, batch 256) or `quick` (small, for CPUs).
    #[serde(default = "paper")]
    pub preset: String,
    /// Optimiser steps per run; when absent, `epochs` (when absent too: the paper's epochs per task).
    #[serde(default)]
    pub steps: Option<usize>,
    /// Epochs per run (ignored when `steps` is set).
    #[serde(default)]
    pub epochs: Option<usize>,
    /// Size-match every interface to this one's parameter count (the paper size-matches all variants).
    #[serde(default = "default_interface_opt")]
    pub match_params: Option<String>,
    /// Policy compute device (`flex`: CPU; `cuda`, `wgpu` in builds with those features).
    #[serde(default = "flex")]
    pub device: String,
}

fn default_interface_opt() -> Option<String> {
    Some(default_interface())
}

impl Default for TrainSpec {
    fn default() -> Self {
        Self {
            preset: paper(),
            steps: None,
            epochs: None,
            match_params: default_interface_opt(),
            device: flex(),
        }
    }
}

/// How each trained policy is evaluated (`fingereye sim eval`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalSpec {
    /// Rollouts per evaluation seed (the paper: 64).
    #[serde(default = "sixty_four")]
    pub episodes: usize,
    /// Environments stepped together.
    #[serde(default = "two")]
    pub envs: usize,
    /// Record the decoder attention of the flat-decoder cells on their rollouts (Table A).
    #[serde(default = "yes")]
    pub attention: bool,
}

impl Default for EvalSpec {
    fn default() -> Self {
        Self {
            episodes: 64,
            envs: 2,
            attention: true,
        }
    }
}

fn yes() -> bool {
    true
}
fn two() -> usize {
    2
}
fn sixty_four() -> usize {
    64
}
fn paper() -> String {
    "paper".into()
}
fn flex() -> String {
    "flex".into()
}

/// One trained configuration of a task: an observation preset with a policy interface.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Cell {
    /// Observation preset.
    pub modality: Modality,
    /// Interface name as the paper writes it (e.g. `GEnc+GDec`), canonical.
    pub interface: Interface,
}

/// A policy interface (encoder + decoder), by its canonical paper name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Interface(
    pub fingereye_policy::EncoderKind,
    pub fingereye_policy::DecoderKind,
);

impl Interface {
    /// Parses `NoEnc+FDec` etc.
    pub fn parse(name: &str) -> Result<Self> {
        let (e, d) = parse_variant(name).map_err(|source| ExperimentError::SpecField {
            field: "interfaces",
            source,
        })?;
        Ok(Self(e, d))
    }

    /// The paper's name, e.g. `GEnc+GDec`.
    pub fn name(self) -> String {
        let e = match self.0 {
            fingereye_policy::EncoderKind::NoEnc => "NoEnc",
            fingereye_policy::EncoderKind::FlatEnc => "FEnc",
            fingereye_policy::EncoderKind::GroupEnc => "GEnc",
        };
        let d = match self.1 {
            fingereye_policy::DecoderKind::FlatDec => "FDec",
            fingereye_policy::DecoderKind::GroupDec => "GDec",
        };
        format!("{e}+{d}")
    }

    /// Whether the decoder is flat (Table A's rows).
    pub fn flat_decoder(self) -> bool {
        self.1 == fingereye_policy::DecoderKind::FlatDec
    }
}

impl Cell {
    /// A file-name-safe name, e.g. `w-fe_genc-gdec`.
    pub fn slug(&self) -> String {
        format!(
            "{}_{}",
            self.modality.slug(),
            self.interface.name().to_ascii_lowercase().replace('+', "-")
        )
    }
}

impl Spec {
    /// Parses and validates a spec.
    pub fn from_toml(text: &str) -> Result<Self> {
        let s: Spec = toml::from_str(text).map_err(|e| ExperimentError::Toml {
            what: "experiment spec".into(),
            source: e,
        })?;
        s.validate()?;
        Ok(s)
    }

    /// Reads and validates a spec file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| ExperimentError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text).map_err(|e| ExperimentError::InFile {
            path: path.to_path_buf(),
            source: Box::new(e),
        })
    }

    /// The spec as TOML.
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string_pretty(self).map_err(ExperimentError::TomlWrite)
    }

    /// Checks every field, naming the offending one.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(ExperimentError::Spec(m));
        if self.name.is_empty()
            || !self
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return bad(format!(
                "name {:?}: use letters, digits, '-' and '_' only (it names jobs and files)",
                self.name
            ));
        }
        if self.tasks.is_empty() {
            return bad("tasks is empty".into());
        }
        for t in &self.tasks {
            task_settings(t).map_err(|source| ExperimentError::SpecField {
                field: "tasks",
                source,
            })?;
        }
        if self.modalities.is_empty() && self.interfaces.is_empty() {
            return bad("no cells: give modalities or interfaces".into());
        }
        for m in &self.modalities {
            m.parse::<Modality>()
                .map_err(|source| ExperimentError::SpecField {
                    field: "modalities",
                    source,
                })?;
        }
        for i in self.interfaces.iter().chain([&self.default_interface]) {
            Interface::parse(i)?;
        }
        if let Some(m) = &self.train.match_params {
            Interface::parse(m)?;
        }
        for (name, v) in [
            ("train_seeds", &self.train_seeds),
            ("eval_seeds", &self.eval_seeds),
        ] {
            if v.is_empty() {
                return bad(format!("{name} is empty"));
            }
            let mut seen = std::collections::BTreeSet::new();
            if let Some(d) = v.iter().find(|s| !seen.insert(**s)) {
                return bad(format!("{name}: seed {d} appears twice"));
            }
        }
        for (task, &n) in &self.collect.demos {
            if !self.tasks.contains(task) {
                return bad(format!(
                    "collect.demos names {task:?}, which is not in tasks"
                ));
            }
            if n == 0 {
                return bad(format!("collect.demos.{task} must be at least 1"));
            }
        }
        if self.collect.envs == 0 || self.eval.envs == 0 {
            return bad("collect.envs and eval.envs must be at least 1".into());
        }
        if self.eval.episodes == 0 {
            return bad("eval.episodes must be at least 1".into());
        }
        if !matches!(self.train.preset.as_str(), "paper" | "quick") {
            return bad(format!(
                "train.preset {:?}: expected \"paper\" or \"quick\"",
                self.train.preset
            ));
        }
        if self.train.steps == Some(0) || self.train.epochs == Some(0) {
            return bad("train.steps and train.epochs must be at least 1".into());
        }
        Ok(())
    }

    /// The cells of every task: each modality with the default interface, then each interface with
    /// W+FE, without repeats, in that order.
    pub fn cells(&self) -> Result<Vec<Cell>> {
        let default = Interface::parse(&self.default_interface)?;
        let mut out: Vec<Cell> = Vec::new();
        for m in &self.modalities {
            let c = Cell {
                modality: m.parse()?,
                interface: default,
            };
            if !out.contains(&c) {
                out.push(c);
            }
        }
        for i in &self.interfaces {
            let c = Cell {
                modality: Modality::WFE,
                interface: Interface::parse(i)?,
            };
            if !out.contains(&c) {
                out.push(c);
            }
        }
        Ok(out)
    }

    /// Demonstrations of `task`: the spec's, or the paper's.
    pub fn demos(&self, task: &str) -> Result<usize> {
        match self.collect.demos.get(task) {
            Some(&n) => Ok(n),
            None => Ok(task_settings(task)?.demos),
        }
    }

    /// Whether any cell reads the sensed plate pose (the collection then runs the sensing pipeline).
    pub fn needs_sensing(&self) -> Result<bool> {
        Ok(self.cells()?.iter().any(|c| c.modality.needs_sensing()))
    }

    /// Whether any cell reads the W+T tactile maps (the collection then records them).
    pub fn needs_tactile(&self) -> Result<bool> {
        Ok(self.cells()?.iter().any(|c| c.modality.needs_tactile()))
    }
}
