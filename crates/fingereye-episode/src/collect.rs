//! Demonstration generation on the twin: the task's scripted expert through the episode loop with
//! every policy camera rendered (and, when asked, the sensing pipeline on the 640 × 480 tip views and
//! the tactile maps), the successful episodes recorded in episode order.

use std::collections::BTreeMap;
use std::path::Path;

use fingereye_data::Dataset;
use fingereye_sim::cameras::CameraRigConfig;
use fingereye_sim::task::episode_seed;
use fingereye_sim::{Scene, Task};

use crate::record::{Keep, RecordReport, Recorder};
use crate::runner::{run_episodes, EpisodeOutcome, RunHook, RunOptions, StageTimes};
use crate::source::ExpertSource;
use crate::twin::{TwinConfig, TwinEnv};
use crate::{EpisodeError, Result};

/// What to collect.
#[derive(Clone, Debug)]
pub struct CollectConfig {
    /// Successful episodes wanted.
    pub episodes: usize,
    /// Most episodes tried before giving up.
    pub max_tries: usize,
    /// Rollout seed (try i uses `episode_seed(seed, i)`).
    pub seed: u64,
    /// Domain randomisation (reset, lights, colours, camera noise).
    pub randomize: bool,
    /// Record the W+T tactile maps of the index and thumb.
    pub tactile: bool,
    /// Render the 640 × 480 sensing views and record the pipeline's ΔL and its validity.
    pub sensing: bool,
    /// Environments stepped together.
    pub envs: usize,
    /// The camera rig.
    pub rig: CameraRigConfig,
}

impl CollectConfig {
    /// `episodes` randomised episodes from `seed`, at most 3× as many tries, policy cameras only, one
    /// environment per core.
    pub fn new(episodes: usize, seed: u64) -> Self {
        Self {
            episodes,
            max_tries: episodes.saturating_mul(3),
            seed,
            randomize: true,
            tactile: false,
            sensing: false,
            envs: std::thread::available_parallelism().map_or(1, |n| n.get()),
            rig: CameraRigConfig::default(),
        }
    }
}

/// How a collection went.
#[derive(Clone, Debug)]
pub struct CollectReport {
    /// What was recorded.
    pub record: RecordReport,
    /// Every episode tried, in order.
    pub outcomes: Vec<EpisodeOutcome>,
    /// Control steps run (kept or not).
    pub control_steps: usize,
    /// Wall time, s.
    pub wall_s: f64,
    /// Time per stage.
    pub times: StageTimes,
}

struct Progress<'p>(&'p mut dyn FnMut(usize, usize), usize, usize);

impl RunHook for Progress<'_> {
    fn on_end(&mut self, o: &EpisodeOutcome) -> Result<()> {
        self.1 += 1;
        self.2 += usize::from(o.success);
        (self.0)(self.1, self.2);
        Ok(())
    }
}

/// Collects `cfg.episodes` successful expert episodes of `task` into a new dataset at `out`;
/// `progress(tried, succeeded)` is called after each episode.
pub fn collect(
    task: &dyn Task,
    scene: &Scene,
    cfg: &CollectConfig,
    out: &Path,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<CollectReport> {
    if cfg.episodes == 0 || cfg.max_tries < cfg.episodes {
        return Err(EpisodeError::Config(format!(
            "asked for {} episodes with at most {} tries; need 1 ≤ episodes ≤ tries",
            cfg.episodes, cfg.max_tries
        )));
    }
    let twin = TwinConfig {
        envs: cfg.envs.clamp(1, cfg.max_tries),
        randomize: cfg.randomize,
        rig: cfg.rig.clone(),
        cameras: true,
        sensing: cfg.sensing,
        tactile: cfg.tactile,
        third: false,
        batch_render: false,
        sensor: Default::default(),
    };
    let mut env = TwinEnv::new(task, scene, twin)?;
    let spec = crate::env::Env::dataset_spec(&env);
    let mut ds = Dataset::create(out, &spec)?;
    let mut attrs = BTreeMap::new();
    attrs.insert("randomized".to_owned(), serde_json::json!(cfg.randomize));
    attrs.insert("source".to_owned(), serde_json::json!("expert"));
    let mut recorder = Recorder::new(&mut ds, Keep::Successes, Some(cfg.episodes), attrs)?;
    let mut bar = Progress(progress, 0, 0);
    let seeds: Vec<u64> = (0..cfg.max_tries)
        .map(|i| episode_seed(cfg.seed, i))
        .collect();
    let mut expert = ExpertSource::new();
    let report = run_episodes(
        &mut env,
        &mut expert,
        &seeds,
        &RunOptions::default(),
        &mut [&mut recorder, &mut bar],
    )?;
    Ok(CollectReport {
        record: recorder.report().clone(),
        outcomes: report.outcomes,
        control_steps: report.control_steps,
        wall_s: report.wall_s,
        times: report.times,
    })
}
