//! `fingereye bench rollout`: control steps per second of collection (the expert with every policy
//! camera rendered and recorded) and of evaluation (a policy of the quick preset's size replanning
//! every T_a steps from backbone summaries), for each task and number of environments, with and
//! without the 640 × 480 sensing views and the pipeline; the share of each stage; and the twin's raw
//! physics rate on the same scene in the same run as the anchor.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use fingereye_backbone::{Backbone, OnnxBackbone};
use fingereye_episode::checkpoint::CheckpointSource;
use fingereye_episode::collect::{collect, CollectConfig};
use fingereye_episode::runner::{run_episodes, RunOptions, StageTimes};
use fingereye_episode::twin::{TwinConfig, TwinEnv};
use fingereye_episode::Env;
use fingereye_policy::config::{GroupConfig, GroupKind};
use fingereye_policy::runtime::PolicyRuntime;
use fingereye_policy::{Policy, PolicyConfig};
use fingereye_sim::task::{episode_seed, substeps};
use fingereye_sim::{build_scene, Scene, Task};
use serde::Serialize;

/// Arguments of `fingereye bench rollout`.
#[derive(Debug, clap::Args)]
pub struct BenchRolloutArgs {
    /// Environments stepped together, each setting.
    #[arg(long, num_args = 1.., default_values_t = [1usize, 2, 4])]
    pub envs: Vec<usize>,
    /// Tasks.
    #[arg(long, num_args = 1.., default_values_t = ["coin".to_string(), "nut".to_string(), "peg".to_string()])]
    pub tasks: Vec<String>,
    /// Episodes per setting (default: as many as environments, at least 2).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Control steps per evaluation episode (the untrained policy never succeeds, so episodes run to
    /// this limit).
    #[arg(long, default_value_t = 64)]
    pub eval_steps: usize,
    /// Leave out the settings with the sensing views (they are slow).
    #[arg(long)]
    pub no_sensing: bool,
    /// Print one JSON object as the last line.
    #[arg(long)]
    pub json: bool,
}

/// One measured setting.
#[derive(Debug, Clone, Serialize)]
pub struct RolloutRow {
    /// Task.
    pub task: String,
    /// `collect` or `eval`.
    pub mode: String,
    /// Sensing views and pipeline on.
    pub sensing: bool,
    /// Environments stepped together.
    pub envs: usize,
    /// Control steps measured.
    pub control_steps: usize,
    /// Wall time, s.
    pub wall_s: f64,
    /// Control steps per second.
    pub steps_per_s: f64,
    /// Our rate over the raw physics rate of the same scene on one core (the anchor).
    pub vs_physics: f64,
    /// Share of the wall time per stage.
    pub shares: Vec<(String, f64)>,
}

/// The raw physics rate: control steps per second of the task's scene with the hand held, one core.
fn physics_rate(scene: &Scene) -> f64 {
    let n_sub = substeps(scene);
    let mut state = scene.model.make_data();
    state.step(n_sub);
    let steps = 200;
    let t = Instant::now();
    state.step(steps * n_sub);
    steps as f64 / t.elapsed().as_secs_f64()
}

/// A policy of the quick preset's size over the twin's cameras and proprioception (and each module's
/// ΔL when `sensing`), with seeded untrained weights: replanning costs what a trained one's does.
fn untrained_policy(env: &TwinEnv<'_>, sensing: bool) -> Result<PolicyConfig> {
    let spec = env.dataset_spec();
    let mut config = PolicyConfig::quick();
    config.groups = fingereye_policy::summary::dataset_groups(&spec);
    if sensing {
        let members: Vec<String> = spec
            .arrays
            .iter()
            .filter(|a| a.key.ends_with("/delta_l"))
            .map(|a| a.key.clone())
            .collect();
        config.groups.push(GroupConfig {
            name: "plate".into(),
            kind: GroupKind::Vector,
            dims: vec![6; members.len()],
            members,
            per_member: false,
        });
    }
    config.model.action_dim = env.action_names().len();
    config.validate()?;
    Ok(config)
}

fn shares(times: &StageTimes, wall: f64) -> Vec<(String, f64)> {
    times
        .stages
        .iter()
        .filter(|(s, _)| !s.ends_with("(all)") && s != "hooks + apply")
        .map(|(s, t)| (s.clone(), t / wall.max(1e-9)))
        .collect()
}

fn measure_eval(
    task: &dyn Task,
    scene: &Scene,
    envs: usize,
    sensing: bool,
    episodes: usize,
    steps: usize,
    backbone: &OnnxBackbone,
) -> Result<(usize, f64, StageTimes)> {
    let mut twin = TwinConfig::new(envs);
    twin.sensing = sensing;
    let mut env = TwinEnv::new(task, scene, twin)?;
    let config = untrained_policy(&env, sensing)?;
    let device = fingereye_policy::burn::tensor::Device::flex();
    let model = Policy::new(&config, config.train.seed, &device)?;
    let runtime = PolicyRuntime::new(model, config, None, &device);
    let mut source = CheckpointSource::new(
        runtime,
        Box::new(backbone.clone()),
        "untrained quick-size policy".into(),
    )?;
    let seeds: Vec<u64> = (0..episodes).map(|i| episode_seed(7, i)).collect();
    let r = run_episodes(
        &mut env,
        &mut source,
        &seeds,
        &RunOptions {
            max_steps: Some(steps),
        },
        &mut [],
    )?;
    Ok((r.control_steps, r.wall_s, r.times))
}

/// Runs `fingereye bench rollout`.
pub fn run(args: &BenchRolloutArgs) -> Result<ExitCode> {
    let backbone = OnnxBackbone::default_model().context("loading the default backbone")?;
    let threads = rayon::current_num_threads();
    outln!(
        "bench rollout: control steps/s of collection (expert, every policy camera rendered and recorded) and \
         evaluation (an untrained quick-size policy replanning every T_a from {}-d {} summaries), {threads} \
         thread(s); anchor: the twin's raw physics on one core (hand held), same scene, same run",
        backbone.summary_dim(),
        backbone
            .model_path()
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    );
    let tmp = std::env::temp_dir().join(format!("fingereye-bench-rollout-{}", std::process::id()));
    let mut rows = Vec::new();
    outln!(
        "{:<5} {:<8} {:>8} {:>5} {:>7} {:>9} {:>10} {:>9}  stage shares of the wall time",
        "task",
        "mode",
        "sensing",
        "envs",
        "steps",
        "wall s",
        "steps/s",
        "× physics"
    );
    for name in &args.tasks {
        let task = crate::cmd::sim::task(name)?;
        let scene = build_scene(task.as_ref(), crate::cmd::sim::hand(None)?)?;
        let physics = physics_rate(&scene);
        let sensing_modes: &[bool] = if args.no_sensing {
            &[false]
        } else {
            &[false, true]
        };
        for &sensing in sensing_modes {
            for &envs in &args.envs {
                let episodes = args.episodes.unwrap_or(envs.max(2));
                // Collection: the expert's successful episodes into a scratch dataset.
                let mut cfg = CollectConfig::new(episodes, 3);
                cfg.envs = envs;
                cfg.sensing = sensing;
                let out: PathBuf = tmp.join(format!("{name}-{envs}-{sensing}.zarr"));
                let c = collect(task.as_ref(), &scene, &cfg, &out, &mut |_, _| {})?;
                let _ = std::fs::remove_dir_all(&out);
                rows.push(RolloutRow {
                    task: name.clone(),
                    mode: "collect".into(),
                    sensing,
                    envs,
                    control_steps: c.control_steps,
                    wall_s: c.wall_s,
                    steps_per_s: c.control_steps as f64 / c.wall_s,
                    vs_physics: c.control_steps as f64 / c.wall_s / physics,
                    shares: shares(&c.times, c.wall_s),
                });
                print_row(rows.last())?;
                let (steps, wall, times) = measure_eval(
                    task.as_ref(),
                    &scene,
                    envs,
                    sensing,
                    episodes,
                    args.eval_steps,
                    &backbone,
                )?;
                rows.push(RolloutRow {
                    task: name.clone(),
                    mode: "eval".into(),
                    sensing,
                    envs,
                    control_steps: steps,
                    wall_s: wall,
                    steps_per_s: steps as f64 / wall,
                    vs_physics: steps as f64 / wall / physics,
                    shares: shares(&times, wall),
                });
                print_row(rows.last())?;
            }
        }
        outln!("{name:<5} raw physics (anchor): {physics:.1} control steps/s on one core");
    }
    let _ = std::fs::remove_dir_all(&tmp);
    if args.json {
        outln!(
            "{}",
            serde_json::to_string(&serde_json::json!({ "rows": rows, "threads": threads }))?
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn print_row(r: Option<&RolloutRow>) -> Result<()> {
    let Some(r) = r else { return Ok(()) };
    let shares: Vec<String> = r
        .shares
        .iter()
        .filter(|(_, s)| *s >= 0.005)
        .map(|(n, s)| format!("{n} {:.0} %", s * 100.0))
        .collect();
    outln!(
        "{:<5} {:<8} {:>8} {:>5} {:>7} {:>9.1} {:>10.1} {:>9.2}  {}",
        r.task,
        r.mode,
        if r.sensing { "on" } else { "off" },
        r.envs,
        r.control_steps,
        r.wall_s,
        r.steps_per_s,
        r.vs_physics,
        shares.join(", ")
    );
    Ok(())
}
