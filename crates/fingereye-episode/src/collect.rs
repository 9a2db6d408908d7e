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
    /// Randomise the reset draw (object poses).
    pub randomize: bool,
    /// Randomise the appearance (lights, colours) and add camera noise, with `randomize`.
    pub appearance: bool,
    /// Record the W+T tactile maps of the index and thumb.
    pub tactile: bool,
    /// Render the 640 × 480 sensing views and record the pipeline's ΔL and its validity.
    pub sensing: bool,
    /// Environments stepped together.
    pub envs: usize,
    /// The camera rig.
    pub rig: CameraRigConfig,
    /// Appearance copies per kept demonstration: each is replayed this many more times from its seed
    /// (the same physics, bit for bit) under another drawn appearance and camera noise, and recorded as
    /// its own episode (the authors' demo-level augmentation). 0: none.
    pub augment: usize,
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
            appearance: true,
            tactile: false,
            sensing: false,
            envs: std::thread::available_parallelism().map_or(1, |n| n.get()),
            rig: CameraRigConfig::default(),
            augment: 0,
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
        appearance: cfg.appearance,
        appearance_variant: 0,
        rig: cfg.rig.clone(),
        cameras: true,
        sensing: cfg.sensing,
        tactile: cfg.tactile,
        third: false,
        batch_render: false,
        sensor: Default::default(),
    };
    let wall = std::time::Instant::now();
    let mut env = TwinEnv::new(task, scene, twin.clone())?;
    let spec = crate::env::Env::dataset_spec(&env);
    let mut ds = Dataset::create(out, &spec)?;
    let mut attrs = BTreeMap::new();
    attrs.insert("randomized".to_owned(), serde_json::json!(cfg.randomize));
    attrs.insert(
        "appearance_randomized".to_owned(),
        serde_json::json!(cfg.randomize && cfg.appearance),
    );
    attrs.insert("source".to_owned(), serde_json::json!("expert"));
    let mut recorder = Recorder::new(&mut ds, Keep::Successes, Some(cfg.episodes), attrs.clone())?;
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
    let mut record = recorder.report().clone();
    let mut control_steps = report.control_steps;
    let mut times = report.times;
    if cfg.augment > 0 && record.kept > 0 {
        // The kept demonstrations, replayed under other appearances: read back what was committed.
        let demos = crate::source::recorded_episodes(out)?;
        let demo_seeds: Vec<u64> = demos.iter().map(|d| d.seed).collect();
        for variant in 1..=cfg.augment as u64 {
            let mut copy = twin.clone();
            copy.appearance_variant = variant;
            let mut env = TwinEnv::new(task, scene, copy)?;
            let mut attrs = attrs.clone();
            attrs.insert("source".to_owned(), serde_json::json!("expert (replayed)"));
            attrs.insert("appearance_variant".to_owned(), serde_json::json!(variant));
            let mut recorder = Recorder::new(&mut ds, Keep::All, None, attrs)?;
            let mut replay =
                crate::source::ReplaySource::new(demos.clone(), "the kept demonstrations");
            let r = run_episodes(
                &mut env,
                &mut replay,
                &demo_seeds,
                &RunOptions::default(),
                &mut [&mut recorder],
            )?;
            if let Some(o) = r.outcomes.iter().find(|o| !o.success) {
                return Err(EpisodeError::Config(format!(
                    "the replay of demonstration seed {} under appearance {variant} did not succeed: the twin is not \
                     deterministic here",
                    o.seed
                )));
            }
            let extra = recorder.report();
            record.tried += extra.tried;
            record.kept += extra.kept;
            record.frames += extra.frames;
            record.kept_seeds.extend(&extra.kept_seeds);
            control_steps += r.control_steps;
            times.stages.extend(r.times.stages);
        }
    }
    Ok(CollectReport {
        record,
        outcomes: report.outcomes,
        control_steps,
        wall_s: wall.elapsed().as_secs_f64(),
        times,
    })
}
