//! The as-fast-as-possible runner: episodes from a list of seeds through a batch of environments,
//! each environment taking the next seed when its episode ends; results in episode order.
//!
//! Every step: the source says what each environment's observation must hold (plus what the hooks
//! ask for: recording, video), the environments build their observations together (one render
//! submit for all of them), the source chooses every action in one call (one backbone batch, one
//! policy batch), the hooks see each (observation, action), the actions are applied and the physics
//! advances. An episode ends at the first control step that passes the task's test (success is
//! latched there) or at the step limit.

use std::time::Instant;

use serde::Serialize;

use crate::env::Env;
use crate::observation::Needs;
use crate::source::{ActionSource, EpisodeStart};
use crate::Result;

/// How one episode went.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeOutcome {
    /// Index in the run.
    pub index: usize,
    /// Seed.
    pub seed: u64,
    /// Whether the task's test passed at some control step.
    pub success: bool,
    /// The control step (0-based) after whose action the test first passed.
    pub success_step: Option<usize>,
    /// Control steps run.
    pub steps: usize,
    /// Progress after the last step.
    pub final_progress: f64,
    /// Largest progress reached.
    pub max_progress: f64,
    /// Action chunks predicted (replanning steps); 0 for sources that do not plan.
    pub replans: usize,
    /// Mean latency of a replanning step (observation to chunk), s.
    pub mean_replan_latency_s: f64,
    /// The episode's drawn parameters (the twin's reset draw).
    pub params: Vec<f64>,
}

/// Something that watches a run: a recorder, a video writer, a progress bar.
pub trait RunHook {
    /// What episode `index`'s observations must hold besides what the source needs.
    fn needs(&self, _index: usize) -> Needs {
        Needs::NONE
    }

    /// Whether to start episode `index` (a collector stops once it has kept enough).
    fn want(&mut self, _index: usize) -> bool {
        true
    }

    /// Episode `index` has acted with `action` (as sent) on environment `env`'s current observation.
    fn on_step(
        &mut self,
        _index: usize,
        _envs: &dyn Env,
        _env: usize,
        _action: &[f32],
    ) -> Result<()> {
        Ok(())
    }

    /// Episode `outcome.index` has ended (in completion order, not index order).
    fn on_end(&mut self, _outcome: &EpisodeOutcome) -> Result<()> {
        Ok(())
    }

    /// The run is over.
    fn finish(&mut self) -> Result<()> {
        Ok(())
    }

    /// Time this hook spent, s, under a stage name.
    fn stage_time(&self) -> Option<(&'static str, f64)> {
        None
    }
}

/// Run settings.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Control steps after which an episode ends (default: the environment's limit).
    pub max_steps: Option<usize>,
}

/// Wall time of each stage of a run, s.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StageTimes {
    /// (stage, seconds) from the environment, the source, the hooks and the runner.
    pub stages: Vec<(String, f64)>,
}

impl StageTimes {
    /// Seconds of `stage` (0 when absent).
    pub fn get(&self, stage: &str) -> f64 {
        self.stages
            .iter()
            .filter(|(s, _)| s == stage)
            .map(|(_, t)| t)
            .sum()
    }
}

/// What a run did.
#[derive(Clone, Debug, Serialize)]
pub struct RunReport {
    /// Every episode started, in index order.
    pub outcomes: Vec<EpisodeOutcome>,
    /// Control steps run over all episodes.
    pub control_steps: usize,
    /// Wall time, s.
    pub wall_s: f64,
    /// Time per stage.
    pub times: StageTimes,
}

impl RunReport {
    /// Episodes that succeeded.
    pub fn successes(&self) -> usize {
        self.outcomes.iter().filter(|o| o.success).count()
    }

    /// Control steps per second of wall time.
    pub fn steps_per_s(&self) -> f64 {
        self.control_steps as f64 / self.wall_s.max(f64::MIN_POSITIVE)
    }
}

struct Running {
    index: usize,
    seed: u64,
    success_step: Option<usize>,
    max_progress: f64,
    last_progress: f64,
    steps: usize,
}

/// Runs one episode per seed of `seeds` (episode `i` from `seeds[i]`) through `envs` with `source`,
/// as far as the hooks want them.
pub fn run_episodes(
    envs: &mut dyn Env,
    source: &mut dyn ActionSource,
    seeds: &[u64],
    options: &RunOptions,
    hooks: &mut [&mut dyn RunHook],
) -> Result<RunReport> {
    let wall = Instant::now();
    let n = envs.num_envs();
    let max_steps = options.max_steps.unwrap_or_else(|| envs.episode_steps());
    let mut running: Vec<Option<Running>> = (0..n).map(|_| None).collect();
    let mut outcomes: Vec<EpisodeOutcome> = Vec::new();
    let mut next = 0usize;
    let mut needs = vec![Needs::NONE; n];
    let mut ids: Vec<usize> = Vec::with_capacity(n);
    let mut actions: Vec<Vec<f32>> = vec![Vec::new(); n];
    let mut active = vec![false; n];
    let (mut act_s, mut observe_s, mut apply_s, mut control_steps) = (0.0, 0.0, 0.0, 0usize);

    let start = |env: usize,
                 envs: &mut dyn Env,
                 source: &mut dyn ActionSource,
                 hooks: &mut [&mut dyn RunHook],
                 next: &mut usize|
     -> Result<Option<Running>> {
        if *next >= seeds.len() || !hooks.iter_mut().all(|h| h.want(*next)) {
            return Ok(None);
        }
        let index = *next;
        *next += 1;
        let seed = seeds[index];
        envs.reset(env, seed)?;
        source.begin(envs, env, EpisodeStart { index, seed })?;
        Ok(Some(Running {
            index,
            seed,
            success_step: None,
            max_progress: 0.0,
            last_progress: 0.0,
            steps: 0,
        }))
    };
    for (env, slot) in running.iter_mut().enumerate() {
        *slot = start(env, envs, source, hooks, &mut next)?;
    }
    while running.iter().any(Option::is_some) {
        ids.clear();
        for (i, r) in running.iter().enumerate() {
            active[i] = r.is_some();
            needs[i] = match r {
                Some(r) => hooks
                    .iter()
                    .fold(source.needs(i), |n, h| n.union(h.needs(r.index))),
                None => Needs::NONE,
            };
            if r.is_some() {
                ids.push(i);
            }
        }
        let t = Instant::now();
        envs.observe(&needs)?;
        observe_s += t.elapsed().as_secs_f64();
        let t = Instant::now();
        source.act(envs, &ids, &mut actions[..ids.len()])?;
        act_s += t.elapsed().as_secs_f64();
        let t = Instant::now();
        for (k, &i) in ids.iter().enumerate() {
            envs.apply(i, &actions[k])?;
            if let Some(r) = &running[i] {
                for h in hooks.iter_mut() {
                    h.on_step(r.index, envs, i, envs.applied_action(i))?;
                }
            }
        }
        apply_s += t.elapsed().as_secs_f64();
        envs.advance(&active)?;
        for &i in &ids {
            let Some(r) = running[i].as_mut() else {
                continue;
            };
            r.steps += 1;
            control_steps += 1;
            if let Some(e) = envs.verdict(i) {
                r.max_progress = r.max_progress.max(e.progress);
                r.last_progress = e.progress;
                if e.success && r.success_step.is_none() {
                    r.success_step = Some(r.steps - 1);
                }
            }
            if r.success_step.is_some() || r.steps >= max_steps {
                let stats = source.take_replan_stats(i);
                let params = envs
                    .privileged(i)
                    .map(|p| p.episode.params.clone())
                    .unwrap_or_default();
                let o = EpisodeOutcome {
                    index: r.index,
                    seed: r.seed,
                    success: r.success_step.is_some(),
                    success_step: r.success_step,
                    steps: r.steps,
                    final_progress: r.last_progress,
                    max_progress: r.max_progress,
                    replans: stats.replans,
                    mean_replan_latency_s: stats.mean_latency_s(),
                    params,
                };
                for h in hooks.iter_mut() {
                    h.on_end(&o)?;
                }
                outcomes.push(o);
                running[i] = start(i, envs, source, hooks, &mut next)?;
            }
        }
    }
    for h in hooks.iter_mut() {
        h.finish()?;
    }
    outcomes.sort_by_key(|o| o.index);
    let mut stages: Vec<(String, f64)> = Vec::new();
    for (s, t) in envs.stage_times() {
        stages.push((s.to_owned(), t));
    }
    for (s, t) in source.stage_times() {
        stages.push((s.to_owned(), t));
    }
    for h in hooks.iter() {
        if let Some((s, t)) = h.stage_time() {
            stages.push((s.to_owned(), t));
        }
    }
    stages.push(("observe (all)".into(), observe_s));
    stages.push(("act (all)".into(), act_s));
    stages.push(("hooks + apply".into(), apply_s));
    Ok(RunReport {
        outcomes,
        control_steps,
        wall_s: wall.elapsed().as_secs_f64(),
        times: StageTimes { stages },
    })
}
