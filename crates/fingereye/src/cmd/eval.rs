//! `fingereye sim eval`: a trained checkpoint (or the expert, or a recorded dataset's actions)
//! acting in the twin through the episode loop: success rate with its 95 % interval, one JSON line per
//! episode, optional rollout videos and decoder attention on the rollouts.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use fingereye_data::keys::Key;
use fingereye_episode::checkpoint::CheckpointSource;
use fingereye_episode::record::{Keep, Recorder};
use fingereye_episode::runner::{run_episodes, EpisodeOutcome, RunHook, RunOptions, RunReport};
use fingereye_episode::source::{
    recorded_action_names, recorded_episodes, ActionSource, ExpertSource, ReplaySource,
};
use fingereye_episode::twin::{TwinConfig, TwinEnv};
use fingereye_episode::{Env, Needs};
use fingereye_sim::task::{episode_seed, CONTROL_DT};
use fingereye_sim::{wilson_ci95, Scene, Task};
use image::RgbImage;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use crate::cmd::render::{contact_sheet, Tile};

/// Arguments of `fingereye sim eval`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("actor").required(true).args(["checkpoint", "policy", "replay"])))]
pub struct SimEvalArgs {
    /// A training run folder (its last checkpoint) or one checkpoint folder.
    #[arg(long, value_name = "RUN")]
    pub checkpoint: Option<PathBuf>,
    /// `expert`: the task's scripted expert (privileged state, no cameras).
    #[arg(long, value_name = "NAME")]
    pub policy: Option<String>,
    /// Replay a recorded twin dataset's actions from its episodes' own seeds.
    #[arg(long, value_name = "DATASET")]
    pub replay: Option<PathBuf>,
    /// Task: coin, nut or peg.
    #[arg(long)]
    pub task: String,
    /// Episodes (with --replay: at most the dataset's episodes; default all of them).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub episodes: Option<u64>,
    /// Evaluation seed (episode i is seeded from it and i).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Environments stepped together (one render submit, one backbone batch, one policy batch); the
    /// results do not depend on it.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub envs: u64,
    /// Worker threads (default: all cores); the results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Write the first --video-episodes episodes as tiled videos of every camera (PNG sequences; MP4
    /// too when ffmpeg is installed) in this folder.
    #[arg(long, value_name = "DIR")]
    pub video: Option<PathBuf>,
    /// Episodes to record with --video.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub video_episodes: u64,
    /// Run the policy on all replanning environments in one batch (faster with many environments, but
    /// batched rows differ from single ones in the last bits, so an episode's result then depends on
    /// which others replan beside it; by default each observation runs alone and results depend on the
    /// seed only).
    #[arg(long)]
    pub batch_policy: bool,
    /// Actions executed per predicted chunk before replanning (default: the checkpoint's T_a).
    #[arg(long, value_name = "T_A")]
    pub action_steps: Option<usize>,
    /// Render every environment in one shared atlas and one submit (on a GPU, fewer submits) instead of
    /// one renderer per environment; the rasteriser then gives a view slightly different pixels in each
    /// slot, so results depend on the slot an episode ran in.
    #[arg(long)]
    pub batch_render: bool,
    /// Record the flat decoder's group attention mass and win rate (or the group decoder's update
    /// shares) at every replanning step, into the summary.
    #[arg(long)]
    pub attention: bool,
    /// Per-episode results as JSON Lines (default: `runs/eval-<task>-<seed>.jsonl`).
    #[arg(long, value_name = "FILE.jsonl")]
    pub out: Option<PathBuf>,
    /// Also write the summary (success rate, interval, attention, timing) as one JSON file.
    #[arg(long, value_name = "FILE.json")]
    pub summary: Option<PathBuf>,
    /// Also record every step of every episode into this new dataset.
    #[arg(long, value_name = "DATASET")]
    pub record: Option<PathBuf>,
    /// Backbone for the checkpoint's camera summaries (default: the built-in EfficientNet-Lite0); its
    /// sha256 must be the checkpoint's.
    #[arg(long, value_name = "MODEL.onnx")]
    pub backbone: Option<PathBuf>,
    /// Policy compute device (`flex`: CPU).
    #[arg(long, default_value = "flex")]
    pub device: String,
    /// Turn domain randomisation off (it is on by default, as at collection).
    #[arg(long)]
    pub no_randomize: bool,
    /// Keep the randomised reset but draw no appearance (nominal lights and colours, no camera
    /// noise), as `sim collect --no-appearance` does.
    #[arg(long)]
    pub no_appearance: bool,
    /// Render the 640 × 480 sensing views and run the pipeline every step even when the actor does
    /// not read ΔL (it is on by itself for checkpoints that read it).
    #[arg(long)]
    pub sensing: bool,
    /// Camera rig TOML (default: the built-in rig).
    #[arg(long, value_name = "CAMERAS.toml")]
    pub cameras: Option<PathBuf>,
    /// Wrench model whose stiffness the plates get (default: the built-in reference plate).
    #[arg(long, value_name = "WRENCH.toml")]
    pub plate: Option<PathBuf>,
    /// Print the summary JSON object as the last line.
    #[arg(long)]
    pub json: bool,
}

/// The summary of an evaluation (the last line with `--json`).
#[derive(Debug, Clone, Serialize)]
pub struct EvalSummary {
    /// Task.
    pub task: String,
    /// Episodes run.
    pub episodes: usize,
    /// Successful episodes.
    pub successes: usize,
    /// successes / episodes.
    pub success_rate: f64,
    /// Wilson 95 % interval of the success rate.
    pub ci95: [f64; 2],
    /// The checkpoint, `expert`, or `replay:<dataset>`.
    pub checkpoint: String,
    /// Evaluation seed.
    pub seed: u64,
    /// Control steps run.
    pub control_steps: usize,
    /// Wall time, s.
    pub wall_s: f64,
    /// Environments stepped together.
    pub envs: usize,
    /// Mean replanning latency (backbone + policy), s; 0 for actors that do not plan.
    pub mean_replan_latency_s: f64,
    /// Decoder attention on the rollouts' replanning steps (`--attention`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub attention: Option<fingereye_policy::diagnostics::AttentionDiagnostics>,
}

/// Writes the tiled camera views of the first episodes, one PNG per control step.
pub struct VideoWriter {
    dir: PathBuf,
    episodes: usize,
    task: String,
    files: Vec<PathBuf>,
    last: BTreeMap<usize, (usize, RgbImage)>,
}

impl VideoWriter {
    /// Videos of episodes `0..episodes` into `dir`.
    pub fn new(dir: &Path, episodes: usize, task: &str) -> Self {
        Self {
            dir: dir.to_path_buf(),
            episodes,
            task: task.to_owned(),
            files: Vec::new(),
            last: BTreeMap::new(),
        }
    }

    /// The PNG folders (and MP4s) written.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    fn episode_dir(&self, index: usize) -> PathBuf {
        self.dir.join(format!("{}-episode{index:03}", self.task))
    }

    fn sheet(
        &self,
        envs: &dyn Env,
        env: usize,
        footer: &str,
        border: Option<[u8; 3]>,
    ) -> Result<RgbImage> {
        let obs = envs.observation(env);
        let tactile: Vec<RgbImage> = obs
            .tactile
            .iter()
            .map(|t| {
                crate::cmd::render::tactile_image(&fingereye_sim::tactile::TactileMap {
                    module: t.module.clone(),
                    cells: t.cells.clone(),
                })
            })
            .collect();
        let mut tiles: Vec<Tile<'_>> = obs
            .cameras
            .iter()
            .filter(|c| c.fresh)
            .map(|c| Tile {
                label: c.name.clone(),
                image: &c.image,
            })
            .collect();
        for (t, img) in obs.tactile.iter().zip(&tactile) {
            tiles.push(Tile {
                label: format!("{} tactile", t.module),
                image: img,
            });
        }
        contact_sheet(&tiles, 4, 256, footer, border)
    }
}

impl RunHook for VideoWriter {
    fn needs(&self, index: usize) -> Needs {
        if index < self.episodes {
            Needs {
                cameras: true,
                sensing: false,
                tactile: true,
                third: true,
            }
        } else {
            Needs::NONE
        }
    }

    fn on_step(
        &mut self,
        index: usize,
        envs: &dyn Env,
        env: usize,
        _action: &[f32],
    ) -> fingereye_episode::Result<()> {
        if index >= self.episodes {
            return Ok(());
        }
        let step = envs.observation(env).step;
        let progress = envs.verdict(env).map_or(0.0, |e| e.progress);
        let footer = format!(
            "{} episode {index}  t = {:.1} s  progress {progress:.2}",
            self.task,
            step as f64 * CONTROL_DT
        );
        let sheet = self.sheet(envs, env, &footer, None).map_err(|e| {
            fingereye_episode::EpisodeError::Observer {
                what: "drawing a frame sheet",
                source: e.into(),
            }
        })?;
        let dir = self.episode_dir(index);
        let write = || -> Result<()> {
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
            let p = dir.join(format!("frame{step:04}.png"));
            sheet
                .save(&p)
                .with_context(|| format!("writing {}", p.display()))?;
            Ok(())
        };
        write().map_err(|e| fingereye_episode::EpisodeError::Observer {
            what: "writing a frame sheet",
            source: e.into(),
        })?;
        self.last.insert(index, (step, sheet));
        Ok(())
    }

    fn on_end(&mut self, o: &EpisodeOutcome) -> fingereye_episode::Result<()> {
        if o.index >= self.episodes {
            return Ok(());
        }
        let dir = self.episode_dir(o.index);
        let verdict = match o.success_step {
            Some(s) => format!("SUCCESS at step {s}"),
            None => format!("no success in {} steps", o.steps),
        };
        let mut finish = || -> Result<Vec<PathBuf>> {
            let mut files = vec![dir.clone()];
            // The verdict as the last frame: the final sheet with a green (success) or red border.
            if let Some((step, sheet)) = self.last.remove(&o.index) {
                let mut framed = sheet;
                let color = if o.success {
                    [40, 200, 80]
                } else {
                    [220, 60, 60]
                };
                let (w, h) = framed.dimensions();
                for (x, y, p) in framed.enumerate_pixels_mut() {
                    if x < 4 || y < 4 || x + 4 >= w || y + 4 >= h {
                        *p = image::Rgb(color);
                    }
                }
                let p = dir.join(format!("frame{:04}.png", step + 1));
                framed
                    .save(&p)
                    .with_context(|| format!("writing {}", p.display()))?;
            }
            std::fs::write(dir.join("verdict.txt"), format!("{verdict}\n"))
                .with_context(|| format!("writing {}", dir.display()))?;
            if crate::cmd::render::which("ffmpeg") {
                let mp4 = dir.with_extension("mp4");
                let status = std::process::Command::new("ffmpeg")
                    .args(["-y", "-loglevel", "error", "-framerate", "10", "-i"])
                    .arg(dir.join("frame%04d.png"))
                    .args([
                        "-vf",
                        "pad=ceil(iw/2)*2:ceil(ih/2)*2",
                        "-pix_fmt",
                        "yuv420p",
                    ])
                    .arg(&mp4)
                    .status()
                    .context("running ffmpeg")?;
                if status.success() {
                    files.push(mp4);
                } else {
                    tracing::warn!(
                        "ffmpeg failed ({status}); the PNG sequence in {} stays",
                        dir.display()
                    );
                }
            }
            Ok(files)
        };
        let files = finish().map_err(|e| fingereye_episode::EpisodeError::Observer {
            what: "finishing the episode pictures",
            source: e.into(),
        })?;
        self.files.extend(files);
        Ok(())
    }
}

/// A progress bar over a run's episodes.
struct Bar(ProgressBar, usize);

impl RunHook for Bar {
    fn on_end(&mut self, o: &EpisodeOutcome) -> fingereye_episode::Result<()> {
        self.1 += usize::from(o.success);
        self.0.inc(1);
        self.0.set_message(format!("{} successes", self.1));
        Ok(())
    }
}

/// What acts in an evaluation.
pub enum Actor {
    /// The task's scripted expert.
    Expert,
    /// A checkpoint folder.
    Checkpoint(PathBuf),
    /// A recorded dataset's actions.
    Replay(PathBuf),
}

/// The actor, typed (the checkpoint's attention is read back after the run).
enum Source {
    Expert(ExpertSource),
    Replay(ReplaySource),
    Checkpoint(Box<CheckpointSource>),
}

impl Source {
    fn as_dyn(&mut self) -> &mut dyn ActionSource {
        match self {
            Source::Expert(s) => s,
            Source::Replay(s) => s,
            Source::Checkpoint(s) => s.as_mut(),
        }
    }
}

/// Everything an evaluation run takes (the CLI's arguments, resolved).
pub struct EvalPlan<'a> {
    /// The task.
    pub task: &'a dyn Task,
    /// Its scene.
    pub scene: &'a Scene,
    /// What acts.
    pub actor: Actor,
    /// Episodes (replay: capped at the recording's).
    pub episodes: Option<usize>,
    /// Evaluation seed.
    pub seed: u64,
    /// The twin.
    pub twin: TwinConfig,
    /// Videos of the first episodes.
    pub video: Option<(PathBuf, usize)>,
    /// Decoder attention on the rollouts.
    pub attention: bool,
    /// One policy batch over the replanning environments.
    pub batch_policy: bool,
    /// Actions executed per chunk, when not the checkpoint's T_a.
    pub action_steps: Option<usize>,
    /// Record every step into this new dataset.
    pub record: Option<PathBuf>,
    /// The checkpoint's backbone.
    pub backbone: Option<PathBuf>,
    /// Policy device.
    pub device: String,
    /// Show a progress bar.
    pub progress: bool,
}

impl<'a> EvalPlan<'a> {
    /// A plan with every option at its command-line default: all of the actor's episodes or the
    /// task's default count, no video, attention, recording or progress bar, the checkpoint's T_a, the
    /// built-in backbone on the CPU.
    pub fn new(
        task: &'a dyn Task,
        scene: &'a Scene,
        actor: Actor,
        seed: u64,
        twin: TwinConfig,
    ) -> Self {
        Self {
            task,
            scene,
            actor,
            episodes: None,
            seed,
            twin,
            video: None,
            attention: false,
            batch_policy: false,
            action_steps: None,
            record: None,
            backbone: None,
            device: "flex".into(),
            progress: false,
        }
    }
}

/// How an evaluation went.
pub struct EvalResult {
    /// The run.
    pub report: RunReport,
    /// The summary.
    pub summary: EvalSummary,
    /// Video files.
    pub videos: Vec<PathBuf>,
}

/// Runs an evaluation.
pub fn evaluate(plan: EvalPlan<'_>) -> Result<EvalResult> {
    let mut twin = plan.twin;
    let (mut source, seeds, label): (Source, Vec<u64>, String) = match &plan.actor {
        Actor::Expert => {
            let n = plan.episodes.unwrap_or(64);
            (
                Source::Expert(ExpertSource::new()),
                (0..n).map(|i| episode_seed(plan.seed, i)).collect(),
                "expert".into(),
            )
        }
        Actor::Replay(path) => {
            let episodes = recorded_episodes(path)
                .with_context(|| format!("reading the episodes of {}", path.display()))?;
            let names = recorded_action_names(path)
                .with_context(|| format!("reading the action names of {}", path.display()))?;
            let n = plan.episodes.unwrap_or(episodes.len()).min(episodes.len());
            let seeds = episodes.iter().take(n).map(|e| e.seed).collect();
            (
                Source::Replay(
                    ReplaySource::new(episodes, path.display().to_string())
                        .with_action_names(names),
                ),
                seeds,
                format!("replay:{}", path.display()),
            )
        }
        Actor::Checkpoint(path) => {
            let device = fingereye_policy::device::by_name(&plan.device)?;
            let mut src = CheckpointSource::load(path, plan.backbone.as_deref(), &device)
                .with_context(|| format!("loading the checkpoint {}", path.display()))?;
            let keys = src.config().obs_keys();
            twin.sensing |= keys.iter().any(|k| {
                matches!(
                    Key::parse(k),
                    Some(Key::DeltaL(_) | Key::DeltaLValid(_) | Key::Wrench(_))
                )
            });
            twin.tactile |= keys
                .iter()
                .any(|k| matches!(Key::parse(k), Some(Key::TactileSummary(_))));
            if plan.attention {
                src.record_attention();
            }
            src.set_batch_policy(plan.batch_policy);
            if let Some(n) = plan.action_steps {
                src.set_action_steps(n)?;
            }
            let n = plan.episodes.unwrap_or(64);
            (
                Source::Checkpoint(Box::new(src)),
                (0..n).map(|i| episode_seed(plan.seed, i)).collect(),
                path.display().to_string(),
            )
        }
    };
    if plan.action_steps.is_some() && !matches!(plan.actor, Actor::Checkpoint(_)) {
        bail!("--action-steps needs --checkpoint (only a policy predicts chunks)");
    }
    if plan.attention && !matches!(plan.actor, Actor::Checkpoint(_)) {
        bail!("--attention needs --checkpoint (only a trained policy has a decoder)");
    }
    twin.third |= plan.video.is_some();
    twin.tactile |= plan.video.is_some();
    let mut env = TwinEnv::new(plan.task, plan.scene, twin.clone())?;
    let mut dataset = match &plan.record {
        Some(p) => Some(
            fingereye_data::Dataset::create(p, &env.dataset_spec())
                .with_context(|| format!("creating {}", p.display()))?,
        ),
        None => None,
    };
    let mut recorder = match dataset.as_mut() {
        Some(ds) => {
            let mut attrs = BTreeMap::new();
            attrs.insert("randomized".to_owned(), serde_json::json!(twin.randomize));
            attrs.insert(
                "appearance_randomized".to_owned(),
                serde_json::json!(twin.randomize && twin.appearance),
            );
            attrs.insert("source".to_owned(), serde_json::json!(label.clone()));
            Some(Recorder::new(ds, Keep::All, None, attrs)?)
        }
        None => None,
    };
    let mut video = plan
        .video
        .as_ref()
        .map(|(dir, k)| VideoWriter::new(dir, *k, plan.task.name()));
    let bar = if plan.progress {
        let b = ProgressBar::new(seeds.len() as u64);
        b.set_style(
            ProgressStyle::with_template(
                "episodes {bar:40} {pos}/{len} {msg} ({elapsed}, eta {eta})",
            )
            .context("progress bar style")?,
        );
        b
    } else {
        ProgressBar::hidden()
    };
    let mut bar = Bar(bar, 0);
    let mut hooks: Vec<&mut dyn RunHook> = vec![&mut bar];
    if let Some(r) = recorder.as_mut() {
        hooks.push(r);
    }
    if let Some(v) = video.as_mut() {
        hooks.push(v);
    }
    let report = run_episodes(
        &mut env,
        source.as_dyn(),
        &seeds,
        &RunOptions::default(),
        &mut hooks,
    )?;
    drop(hooks);
    bar.0.finish_and_clear();
    let attention = match &source {
        Source::Checkpoint(c) => c.attention(),
        _ => None,
    };
    let n = report.outcomes.len();
    let successes = report.successes();
    let (lo, hi) = wilson_ci95(successes, n);
    let replans: usize = report.outcomes.iter().map(|o| o.replans).sum();
    let latency: f64 = report
        .outcomes
        .iter()
        .map(|o| o.mean_replan_latency_s * o.replans as f64)
        .sum();
    let summary = EvalSummary {
        task: plan.task.name().to_owned(),
        episodes: n,
        successes,
        success_rate: successes as f64 / n.max(1) as f64,
        ci95: [lo, hi],
        checkpoint: label,
        seed: plan.seed,
        control_steps: report.control_steps,
        wall_s: report.wall_s,
        envs: twin.envs,
        mean_replan_latency_s: if replans > 0 {
            latency / replans as f64
        } else {
            0.0
        },
        attention,
    };
    Ok(EvalResult {
        report,
        summary,
        videos: video.map(|v| v.files().to_vec()).unwrap_or_default(),
    })
}

/// Runs `fingereye sim eval`.
pub fn run(args: &SimEvalArgs) -> Result<ExitCode> {
    let task = crate::cmd::sim::task(&args.task)?;
    let scene =
        fingereye_sim::build_scene(task.as_ref(), crate::cmd::sim::hand(args.plate.as_deref())?)?;
    let actor = match (&args.checkpoint, &args.policy, &args.replay) {
        (Some(c), _, _) => Actor::Checkpoint(c.clone()),
        (_, Some(p), _) if p == "expert" => Actor::Expert,
        (_, Some(p), _) => bail!(
            "unknown policy {p:?}: `expert` is the only built-in one (or give --checkpoint RUN)"
        ),
        (_, _, Some(d)) => Actor::Replay(d.clone()),
        _ => bail!("give --checkpoint RUN, --policy expert or --replay DATASET"),
    };
    let mut twin = TwinConfig::new(args.envs as usize);
    twin.randomize = !args.no_randomize;
    twin.appearance = !args.no_appearance;
    twin.rig = crate::cmd::render::rig(args.cameras.as_deref())?;
    twin.cameras =
        matches!(actor, Actor::Checkpoint(_)) || args.video.is_some() || args.record.is_some();
    twin.sensing = args.sensing;
    twin.batch_render = args.batch_render;
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("starting the worker threads")?;
    let label = match &actor {
        Actor::Expert => "expert".to_owned(),
        Actor::Checkpoint(p) => format!("checkpoint {}", p.display()),
        Actor::Replay(p) => format!("replay of {}", p.display()),
    };
    outln!(
        "sim eval: task {}, {label}, seed {}, {} environment(s), {threads} thread(s), randomisation {}",
        task.name(),
        args.seed,
        args.envs,
        match (twin.randomize, twin.appearance) {
            (false, _) => "off",
            (true, false) => "of the reset only",
            (true, true) => "on",
        }
    );
    let plan = EvalPlan {
        task: task.as_ref(),
        scene: &scene,
        actor,
        episodes: args.episodes.map(|e| e as usize),
        seed: args.seed,
        twin,
        video: args
            .video
            .as_ref()
            .map(|d| (d.clone(), args.video_episodes as usize)),
        attention: args.attention,
        batch_policy: args.batch_policy,
        action_steps: args.action_steps,
        record: args.record.clone(),
        backbone: args.backbone.clone(),
        device: args.device.clone(),
        progress: true,
    };
    let result = pool.install(|| evaluate(plan))?;
    let s = &result.summary;
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!("eval-{}-{}.jsonl", task.name(), args.seed))
    });
    write_jsonl(&out, &result.report.outcomes)?;
    outln!(
        "{}: {}/{} successes, success rate {:.3} (95 % CI {:.3}–{:.3}, Wilson); {} control steps in {:.1} s ({:.1} control steps/s){}",
        s.task,
        s.successes,
        s.episodes,
        s.success_rate,
        s.ci95[0],
        s.ci95[1],
        s.control_steps,
        s.wall_s,
        result.report.steps_per_s(),
        if s.mean_replan_latency_s > 0.0 {
            format!("; replanning {:.1} ms on average", s.mean_replan_latency_s * 1e3)
        } else {
            String::new()
        }
    );
    if let Some(a) = &s.attention {
        out!(
            "decoder attention on the rollouts' replanning steps:\n{}",
            a.table()
        );
    }
    for f in &result.videos {
        outln!("video: {}", f.display());
    }
    if let Some(r) = &args.record {
        outln!("recorded every step into {}", r.display());
    }
    outln!("wrote {}", out.display());
    if let Some(path) = &args.summary {
        let json = serde_json::to_string_pretty(s).context("encoding the summary")?;
        std::fs::write(path, json).with_context(|| format!("writing {}", path.display()))?;
        outln!("wrote {}", path.display());
    }
    if args.json {
        outln!(
            "{}",
            serde_json::to_string(s).context("encoding the summary")?
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// One JSON line per episode.
pub fn write_jsonl(path: &Path, outcomes: &[EpisodeOutcome]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut file = std::io::BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?,
    );
    for o in outcomes {
        writeln!(
            file,
            "{}",
            serde_json::to_string(o).context("encoding a result")?
        )
        .with_context(|| format!("writing {}", path.display()))?;
    }
    file.flush()
        .with_context(|| format!("writing {}", path.display()))
}
