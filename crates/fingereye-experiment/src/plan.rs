//! The job plan of a spec: collect per task, cache per task, train per cell and training seed, evaluate
//! per trained run and evaluation seed; each job is a `fingereye` command line run in the experiment
//! folder, with the jobs it waits for, the partial outputs it must clean before it starts and the renames
//! that publish its outputs when it succeeds.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{io, ExperimentError, Result};
use crate::spec::{Cell, Spec};

/// The four stages, in dependency order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// `sim collect`: one dataset per task.
    Collect,
    /// `cache`: the backbone summaries of each dataset.
    Cache,
    /// `train`: one run per task, cell and training seed.
    Train,
    /// `sim eval`: one evaluation per run and evaluation seed.
    Eval,
}

impl Stage {
    /// Every stage, in order.
    pub const ALL: [Stage; 4] = [Stage::Collect, Stage::Cache, Stage::Train, Stage::Eval];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Collect => "collect",
            Stage::Cache => "cache",
            Stage::Train => "train",
            Stage::Eval => "eval",
        }
    }

    /// Parses a stage name.
    pub fn parse(s: &str) -> Result<Self> {
        Stage::ALL
            .into_iter()
            .find(|st| st.name() == s)
            .ok_or_else(|| {
                ExperimentError::Spec(format!(
                    "unknown stage {s:?} (expected collect, cache, train or eval)"
                ))
            })
    }
}

/// A rename from a partial output to its published path (relative to the experiment folder).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Publish {
    /// Where the command writes.
    pub partial: String,
    /// Where the result lives once the job succeeded.
    pub published: String,
}

/// One job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Job {
    /// Index in the plan (jobs of one stage are contiguous, stages in order).
    pub id: usize,
    /// Its stage.
    pub stage: Stage,
    /// Unique name, e.g. `train/coin/w-fe_genc-gdec/s42`.
    pub name: String,
    /// Task.
    pub task: String,
    /// Observation preset and interface (train and eval jobs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modality: Option<String>,
    /// Interface name (train and eval jobs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interface: Option<String>,
    /// Training seed (train and eval jobs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_seed: Option<u64>,
    /// Evaluation seed (eval jobs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_seed: Option<u64>,
    /// Jobs that must be done first.
    pub deps: Vec<usize>,
    /// `fingereye` arguments (without the program name), paths relative to the experiment folder.
    pub argv: Vec<String>,
    /// Folders the command writes into (created before it starts).
    pub dirs: Vec<String>,
    /// Partial outputs removed before the command starts (left by a killed run), then published in order.
    pub publish: Vec<Publish>,
}

/// A spec expanded into jobs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// The spec.
    pub spec: Spec,
    /// Every job, stage after stage.
    pub jobs: Vec<Job>,
}

/// File name of the plan inside an experiment folder.
pub const PLAN_FILE: &str = "plan.json";
/// File name of the spec copy inside an experiment folder.
pub const SPEC_FILE: &str = "spec.toml";

/// The dataset of a task, relative to the experiment folder.
pub fn dataset_path(task: &str) -> String {
    format!("data/{task}.zarr")
}

/// The training run folder of a cell and seed.
pub fn run_path(task: &str, cell: &Cell, seed: u64) -> String {
    format!("runs/{task}/{}/s{seed}", cell.slug())
}

/// The evaluation summary of a run and evaluation seed (its presence, with the done mark, means done).
pub fn eval_summary_path(task: &str, cell: &Cell, seed: u64, eval_seed: u64) -> String {
    format!("evals/{task}/{}/s{seed}/e{eval_seed}.json", cell.slug())
}

fn parent(p: &str) -> String {
    Path::new(p)
        .parent()
        .map(|d| d.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| (*s).to_string()).collect()
}

impl Plan {
    /// Expands `spec` into its jobs.
    pub fn new(spec: &Spec) -> Result<Self> {
        spec.validate()?;
        let cells = spec.cells()?;
        let mut jobs: Vec<Job> = Vec::new();
        let push = |jobs: &mut Vec<Job>, mut j: Job| -> usize {
            j.id = jobs.len();
            jobs.push(j);
            jobs.len() - 1
        };
        let blank = |stage: Stage, name: String, task: &str| Job {
            id: 0,
            stage,
            name,
            task: task.to_string(),
            modality: None,
            interface: None,
            train_seed: None,
            eval_seed: None,
            deps: Vec::new(),
            argv: Vec::new(),
            dirs: Vec::new(),
            publish: Vec::new(),
        };
        let (sensing, tactile) = (spec.needs_sensing()?, spec.needs_tactile()?);
        let mut collect_ids = Vec::new();
        for task in &spec.tasks {
            let data = dataset_path(task);
            let partial = format!("{data}.partial");
            let mut argv = strings(&["sim", "collect", "--task", task]);
            argv.extend(strings(&[
                "--episodes",
                &spec.demos(task)?.to_string(),
                "--seed",
                &spec.collect.seed.to_string(),
                "--envs",
                &spec.collect.envs.to_string(),
            ]));
            if !spec.collect.appearance {
                argv.push("--no-appearance".into());
            }
            if spec.collect.augment > 0 {
                argv.extend(strings(&["--augment", &spec.collect.augment.to_string()]));
            }
            if tactile {
                argv.push("--tactile".into());
            }
            if sensing {
                argv.push("--sensing".into());
            }
            argv.extend(strings(&["--out", &partial]));
            let mut j = blank(Stage::Collect, format!("collect/{task}"), task);
            j.argv = argv;
            j.dirs = vec![parent(&data)];
            j.publish = vec![Publish {
                partial,
                published: data,
            }];
            collect_ids.push(push(&mut jobs, j));
        }
        let mut cache_ids = Vec::new();
        for (k, task) in spec.tasks.iter().enumerate() {
            let mut j = blank(Stage::Cache, format!("cache/{task}"), task);
            j.deps = vec![collect_ids[k]];
            j.argv = strings(&["cache", "--dataset", &dataset_path(task)]);
            cache_ids.push(push(&mut jobs, j));
        }
        let mut train_ids = Vec::new();
        for (k, task) in spec.tasks.iter().enumerate() {
            for cell in &cells {
                for &seed in &spec.train_seeds {
                    let run = run_path(task, cell, seed);
                    let mut argv = strings(&[
                        "train",
                        "--preset",
                        &spec.train.preset,
                        "--task",
                        task,
                        "--modality",
                        cell.modality.name(),
                        "--variant",
                        &cell.interface.name(),
                        "--seed",
                        &seed.to_string(),
                        "--dataset",
                        &dataset_path(task),
                        "--out",
                        &run,
                        "--device",
                        &spec.train.device,
                    ]);
                    if let Some(m) = &spec.train.match_params {
                        if *m != cell.interface.name() {
                            argv.extend(strings(&["--match-params", m]));
                        }
                    }
                    match (spec.train.steps, spec.train.epochs) {
                        (Some(s), _) => argv.extend(strings(&["--steps", &s.to_string()])),
                        (None, Some(e)) => argv.extend(strings(&["--epochs", &e.to_string()])),
                        (None, None) => {}
                    }
                    let mut j = blank(
                        Stage::Train,
                        format!("train/{task}/{}/s{seed}", cell.slug()),
                        task,
                    );
                    j.modality = Some(cell.modality.name().into());
                    j.interface = Some(cell.interface.name());
                    j.train_seed = Some(seed);
                    j.deps = vec![cache_ids[k]];
                    j.argv = argv;
                    j.dirs = vec![parent(&run)];
                    train_ids.push((push(&mut jobs, j), task.clone(), *cell, seed));
                }
            }
        }
        for (train_id, task, cell, seed) in &train_ids {
            for &e in &spec.eval_seeds {
                let summary = eval_summary_path(task, cell, *seed, e);
                let results = summary.replace(".json", ".jsonl");
                let mut argv = strings(&[
                    "sim",
                    "eval",
                    "--checkpoint",
                    &run_path(task, cell, *seed),
                    "--task",
                    task,
                    "--episodes",
                    &spec.eval.episodes.to_string(),
                    "--seed",
                    &e.to_string(),
                    "--envs",
                    &spec.eval.envs.to_string(),
                    "--device",
                    &spec.train.device,
                    "--out",
                    &format!("{results}.partial"),
                    "--summary",
                    &format!("{summary}.partial"),
                ]);
                if !spec.collect.appearance {
                    argv.push("--no-appearance".into());
                }
                if spec.eval.attention && cell.interface.flat_decoder() {
                    argv.push("--attention".into());
                }
                let mut j = blank(
                    Stage::Eval,
                    format!("eval/{task}/{}/s{seed}/e{e}", cell.slug()),
                    task,
                );
                j.modality = Some(cell.modality.name().into());
                j.interface = Some(cell.interface.name());
                j.train_seed = Some(*seed);
                j.eval_seed = Some(e);
                j.deps = vec![*train_id];
                j.argv = argv;
                j.dirs = vec![parent(&summary)];
                // The per-episode lines first: the summary's presence means the whole job is there.
                j.publish = vec![
                    Publish {
                        partial: format!("{results}.partial"),
                        published: results,
                    },
                    Publish {
                        partial: format!("{summary}.partial"),
                        published: summary,
                    },
                ];
                push(&mut jobs, j);
            }
        }
        Ok(Self {
            spec: spec.clone(),
            jobs,
        })
    }

    /// The jobs of `stage` (a contiguous range of ids).
    pub fn stage_jobs(&self, stage: Stage) -> &[Job] {
        let start = self.jobs.iter().position(|j| j.stage == stage);
        match start {
            None => &[],
            Some(s) => {
                let n = self.jobs[s..]
                    .iter()
                    .take_while(|j| j.stage == stage)
                    .count();
                &self.jobs[s..s + n]
            }
        }
    }

    /// The order in which a local run tries jobs: later stages first, so that every finished run is
    /// evaluated before the next one trains and a report made part-way has whole cells; within a stage,
    /// the modality rows (the default interface: Table 1) before the interface-only cells (Table 2),
    /// then the plan order.
    pub fn local_order(&self) -> Vec<usize> {
        let mut ids: Vec<usize> = (0..self.jobs.len()).collect();
        ids.sort_by_key(|&id| {
            let job = &self.jobs[id];
            let interface_only = job
                .interface
                .as_deref()
                .is_some_and(|i| i != self.spec.default_interface);
            (std::cmp::Reverse(job.stage), interface_only, id)
        });
        ids
    }

    /// The job with global index `id`, or an error naming the valid range.
    pub fn job(&self, id: usize) -> Result<&Job> {
        self.jobs.get(id).ok_or_else(|| {
            ExperimentError::Spec(format!(
                "no job {id}: the plan has jobs 0 to {}",
                self.jobs.len().saturating_sub(1)
            ))
        })
    }

    /// Writes the plan and a copy of its spec into `exp` (created if needed). An existing folder must hold
    /// the same plan: a different spec in the same folder would mix results.
    pub fn write(&self, exp: &Path) -> Result<()> {
        std::fs::create_dir_all(exp).map_err(io(exp))?;
        let path = exp.join(PLAN_FILE);
        if path.exists() {
            let old = Plan::load(exp)?;
            if old != *self {
                return Err(ExperimentError::Folder(format!(
                    "{} already holds a different plan (spec {:?}); plan into a new folder",
                    exp.display(),
                    old.spec.name
                )));
            }
            return Ok(());
        }
        let json = serde_json::to_string_pretty(self).map_err(|source| ExperimentError::Json {
            path: path.clone(),
            source,
        })?;
        crate::store::write_atomic(&exp.join(SPEC_FILE), self.spec.to_toml()?.as_bytes())?;
        crate::store::write_atomic(&path, json.as_bytes())
    }

    /// Reads the plan of an experiment folder.
    pub fn load(exp: &Path) -> Result<Self> {
        let path = exp.join(PLAN_FILE);
        let text = std::fs::read_to_string(&path).map_err(|source| {
            if source.kind() == std::io::ErrorKind::NotFound {
                ExperimentError::Folder(format!(
                    "{} is not an experiment folder (no {PLAN_FILE}; run `fingereye experiment plan` first)",
                    exp.display()
                ))
            } else {
                ExperimentError::Io {
                    path: path.clone(),
                    source,
                }
            }
        })?;
        serde_json::from_str(&text).map_err(|source| ExperimentError::Json { path, source })
    }
}
