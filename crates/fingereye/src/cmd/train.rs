//! `fingereye train`: train the FingerEye policy on a dataset's cached summaries and vector observations,
//! resumably, with a progress bar, checkpoints and a loss-curve PNG in the run folder.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use fingereye_data::{Dataset, EpisodeSplit, Normalizers, SplitConfig};
use fingereye_policy::config::{parse_variant, PolicyConfig};
use fingereye_policy::data::{SampleSource, WindowSource};
use fingereye_policy::summary::{
    adapt_to_dataset, check_backbones, dataset_backbones, read_summary_dim,
};
use fingereye_policy::train::{zero_prediction_loss, CheckpointPlan, LossPoint, Trainer};
use fingereye_policy::{task_preset, Modality};
use indicatif::{ProgressBar, ProgressStyle};
use plotters::prelude::*;

/// Arguments of `fingereye train`.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Policy configuration TOML (groups, model, train); or use --preset.
    #[arg(long, value_name = "CONFIG.toml", conflicts_with = "preset")]
    pub config: Option<PathBuf>,
    /// A built-in configuration, `paper` or `quick`, over the dataset's own groups (FingerEye cameras, wrist
    /// cameras, the vector arrays directly below `obs/` as proprioception) and action width.
    #[arg(long, value_name = "NAME")]
    pub preset: Option<String>,
    /// The dataset (zarr v3) with the `obs/<camera>/summary` arrays (folders `data/obs/<camera>/summary`)
    /// that `fingereye cache` writes.
    #[arg(long, value_name = "DATASET")]
    pub dataset: PathBuf,
    /// Run folder: checkpoints, loss curve; an existing run resumes from its last checkpoint.
    #[arg(long, value_name = "RUN")]
    pub out: PathBuf,
    /// Override the number of training steps.
    #[arg(long, conflicts_with = "epochs")]
    pub steps: Option<usize>,
    /// Train for this many epochs (passes over the training windows) instead of a step count; the
    /// steps follow from the training split (the paper preset's default: the task's epochs).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Observation preset over the dataset (with --preset): `W` (wrist + proprioception), `W+M` (+ each
    /// module's tip camera), `W+FE` (+ tip and root cameras, the paper's default), `W+T` (+ the index and
    /// thumb tactile maps through the backbone), `W+FE+P` (W+FE + one plate-pose token per sensed module).
    #[arg(long, value_name = "PRESET")]
    pub modality: Option<String>,
    /// The task whose paper settings the preset takes (T_p/T_a, epochs, proprioception): coin, nut or peg
    /// (with --preset; default: the dataset's task when --modality is given).
    #[arg(long)]
    pub task: Option<String>,
    /// Seed of the initial weights and the batch order (the split of episodes does not depend on it).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override the fusion variant, e.g. `NoEnc+FDec` (encoders NoEnc, FEnc, GEnc; decoders FDec, GDec).
    #[arg(long, value_name = "VARIANT")]
    pub variant: Option<String>,
    /// Size matching: adjust the FFN widths so that the parameter count is within 2 % of this variant's
    /// (same groups and sizes), e.g. `GEnc+GDec`; overrides the configuration's `match_params`.
    #[arg(long, value_name = "VARIANT")]
    pub match_params: Option<String>,
    /// Print a JSON summary as the last line.
    #[arg(long)]
    pub json: bool,
    /// Compute device: `flex` (CPU, default); `wgpu`, `cuda[:N]`, `tch`, `tch-cuda[:N]` in builds with the
    /// matching `policy-*` feature.
    #[arg(long, default_value = "flex")]
    pub device: String,
}

/// The groups of a configuration and their members, for the preset's one-line summary.
fn groups_line(c: &PolicyConfig) -> String {
    c.groups
        .iter()
        .map(|g| format!("{} {:?}", g.name, g.members))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Reads the windows of `episodes` normalised by `normalizers`.
pub fn window_source<'a>(
    ds: &Dataset,
    episodes: &[usize],
    config: &'a PolicyConfig,
    normalizers: &'a Normalizers,
) -> Result<WindowSource<'a>> {
    WindowSource::new(ds, episodes, config, normalizers)
        .with_context(|| format!("reading the windows of {} episodes", episodes.len()))
}

/// Checks that every key the configuration reads is in the dataset (recorded, or derived like the summaries).
pub fn check_keys(ds: &Dataset, config: &PolicyConfig) -> Result<()> {
    let have = ds.array_keys();
    for k in config.obs_keys().iter().chain([&config.action_key]) {
        let derived = ds.path().join("data").join(k).join("zarr.json").is_file();
        if !have.contains(&k.as_str()) && !derived {
            bail!(
                "the dataset {} has no array {k:?} (recorded arrays: {:?}){}",
                ds.path().display(),
                have,
                if k.ends_with("/summary") {
                    "; run `fingereye cache` for its camera first"
                } else {
                    ""
                }
            );
        }
    }
    Ok(())
}

/// What a training run ended with.
#[derive(Debug, Clone)]
pub struct TrainOutcome {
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
    /// The loss-curve PNG.
    pub loss_png: PathBuf,
    /// Wall time of the training loop (s).
    pub train_s: f64,
    /// Episodes of the training split.
    pub train_episodes: usize,
}

/// Runs `fingereye train`.
pub fn run(args: &TrainArgs) -> Result<ExitCode> {
    let o = train(args)?;
    if args.json {
        outln!(
            "{}",
            serde_json::json!({
                "train_loss": o.final_train,
                "val_loss": o.final_val,
                "val_baseline_loss": o.val_baseline,
                "steps": o.steps,
                "params": o.config.param_count(),
                "variant": o.config.model.variant_name(),
                "run": args.out,
            })
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Trains (or resumes) as `fingereye train` does, printing its progress, and returns how it ended.
pub fn train(args: &TrainArgs) -> Result<TrainOutcome> {
    let device = fingereye_policy::device::by_name(&args.device)?;
    let resume = args.out.join("last").exists();
    let ds = Dataset::open_read_only(&args.dataset)
        .with_context(|| format!("opening {}", args.dataset.display()))?;
    let hashes_now = |c: &PolicyConfig| dataset_backbones(&ds, c);
    let (mut trainer, normalizers, backbones) = if resume {
        let (tr, meta) = Trainer::load(&args.out, &device)
            .with_context(|| format!("resuming {}", args.out.display()))?;
        let now = hashes_now(&meta.config)?;
        check_backbones(&now, &meta.backbone_sha256)?;
        let norms = meta
            .normalizers
            .clone()
            .context("the checkpoint has no normaliser statistics")?;
        if args.variant.is_some()
            || args.match_params.is_some()
            || args.steps.is_some()
            || args.epochs.is_some()
            || args.modality.is_some()
            || args.seed.is_some()
        {
            eprintln!(
                "note: --variant, --match-params, --steps, --epochs, --modality and --seed are ignored when resuming (the checkpoint's configuration holds)"
            );
        }
        eprintln!(
            "resuming {} at step {} of {}",
            args.out.display(),
            meta.step,
            meta.config.train.steps
        );
        (tr, norms, meta.backbone_sha256)
    } else {
        let mut config = match (&args.config, &args.preset) {
            (Some(p), _) => PolicyConfig::load(p)?,
            (None, Some(name)) if args.modality.is_some() || args.task.is_some() => {
                let modality: Modality = args.modality.as_deref().unwrap_or("W+FE").parse()?;
                let task = args.task.clone().unwrap_or_else(|| ds.spec().task.clone());
                let mut c = task_preset(name, &task, modality, ds.spec()).with_context(|| {
                    format!("preset {name:?}, task {task:?}, modality {modality}")
                })?;
                read_summary_dim(&mut c, &ds)?;
                eprintln!(
                    "preset {name:?}, task {task}, modality {modality} on {}: groups {}; T_p/T_a {}/{}; D = {}, d_a = {}",
                    args.dataset.display(),
                    groups_line(&c),
                    c.model.horizon,
                    c.model.n_action_steps,
                    c.model.summary_dim,
                    c.model.action_dim
                );
                c
            }
            (None, Some(name)) => {
                let mut c = PolicyConfig::preset(name)?;
                adapt_to_dataset(&mut c, &ds)?;
                eprintln!(
                    "preset {name:?} on {}: groups {}; D = {}, d_a = {}",
                    args.dataset.display(),
                    groups_line(&c),
                    c.model.summary_dim,
                    c.model.action_dim
                );
                c
            }
            (None, None) => bail!("give --config CONFIG.toml or --preset paper|quick"),
        };
        if let Some(s) = args.steps {
            config.train.steps = s;
            config.train.epochs = None;
        }
        if let Some(e) = args.epochs {
            config.train.epochs = Some(e);
        }
        if let Some(seed) = args.seed {
            config.train.seed = seed;
        }
        if let Some(v) = &args.variant {
            (config.model.encoder, config.model.decoder) = parse_variant(v)?;
        }
        if let Some(v) = &args.match_params {
            config.match_params = Some(v.clone());
        }
        config.validate()?;
        let config = match config.match_reference()? {
            None => config,
            Some(reference) => {
                let matched = config.resolve_match_params()?;
                eprintln!(
                    "size matching: {} FFN {}/{} (enc/dec) -> {} gives {} parameters; {} has {}",
                    config.model.variant_name(),
                    config.model.enc_ffn_dim,
                    config.model.dec_ffn_dim,
                    matched.model.dec_ffn_dim,
                    matched.param_count(),
                    reference.model.variant_name(),
                    reference.param_count()
                );
                matched
            }
        };
        check_keys(&ds, &config)?;
        let backbones = hashes_now(&config)?;
        let split = EpisodeSplit::of(
            &ds,
            &SplitConfig {
                val_fraction: config.train.val_fraction,
                seed: config.train.split_seed(),
            },
        )?;
        let vk = config.normalized_keys();
        let vk_refs: Vec<&str> = vk.iter().map(String::as_str).collect();
        let norms = Normalizers::fit(&ds, &split, &vk_refs, &config.action_key)
            .context("fitting the normalisers on the training episodes")?;
        let mut config = config;
        if let Some(epochs) = config.train.epochs {
            let ranges = ds.episodes();
            let windows: usize = split
                .train
                .iter()
                .filter_map(|&e| ranges.get(e))
                .map(|r| (r.end - r.start) as usize)
                .sum();
            config.train.steps = config.train.steps_for_epochs(epochs, windows);
            eprintln!(
                "{epochs} epochs over {windows} training windows at batch {}: {} steps",
                config.train.batch_size, config.train.steps
            );
        }
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("creating {}", args.out.display()))?;
        std::fs::write(args.out.join("config.toml"), config.to_toml()?)
            .with_context(|| format!("writing {}", args.out.display()))?;
        (Trainer::new(&config, &device)?, norms, backbones)
    };
    let config = trainer.config().clone();
    let split = EpisodeSplit::of(
        &ds,
        &SplitConfig {
            val_fraction: config.train.val_fraction,
            seed: config.train.split_seed(),
        },
    )?;
    let train = window_source(&ds, &split.train, &config, &normalizers)?;
    let val = if split.val.is_empty() {
        None
    } else {
        Some(window_source(&ds, &split.val, &config, &normalizers)?)
    };
    outln!(
        "{}: {} parameters; {} training windows ({} episode(s)), {} validation windows",
        config.model.variant_name(),
        config.param_count(),
        train.len(),
        split.train.len(),
        val.as_ref().map(|v| v.len()).unwrap_or(0)
    );
    let plan = CheckpointPlan {
        run_dir: args.out.clone(),
        normalizers: Some(normalizers.clone()),
        backbone_sha256: backbones,
    };
    let bar = ProgressBar::new(config.train.steps as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} steps, {elapsed} elapsed, ETA {eta} {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_position(trainer.step() as u64);
    let val_baseline = match &val {
        Some(v) => Some(zero_prediction_loss(&config, v)?),
        None => None,
    };
    let mut last_val = None;
    let t0 = std::time::Instant::now();
    trainer.run(
        &train,
        val.as_ref().map(|v| v as &dyn SampleSource),
        Some(&plan),
        &mut |p| {
            if p.val_loss.is_some() {
                last_val = p.val_loss;
            }
            bar.set_position(p.step as u64);
            bar.set_message(format!(
                "loss {:.4}{} lr {:.2e}",
                p.loss,
                last_val.map(|v| format!(" val {v:.4}")).unwrap_or_default(),
                p.lr
            ));
        },
    )?;
    bar.finish();
    let train_s = t0.elapsed().as_secs_f64();
    let history = trainer.history().to_vec();
    let png = args.out.join("loss.png");
    loss_plot(&history, val_baseline, &png)?;
    let final_train = history.last().map(|p| p.train);
    let final_val = history.iter().rev().find_map(|p| p.val);
    outln!(
        "trained {} steps in {:.1} s: train loss {}, validation loss {}{}; checkpoints in {}, loss curve {}",
        trainer.step(),
        train_s,
        final_train.map(|v| format!("{v:.4}")).unwrap_or("-".into()),
        final_val.map(|v| format!("{v:.4}")).unwrap_or("-".into()),
        val_baseline
            .map(|v| format!(" (predicting the mean: {v:.4})"))
            .unwrap_or_default(),
        args.out.join("checkpoints").display(),
        png.display()
    );
    Ok(TrainOutcome {
        config,
        steps: trainer.step(),
        final_train,
        final_val,
        val_baseline,
        history,
        loss_png: png,
        train_s,
        train_episodes: split.train.len(),
    })
}

/// The loss curve (training and validation L1, log scale; the validation loss of predicting the mean as a
/// grey line when given) as a PNG.
pub fn loss_plot(history: &[LossPoint], val_baseline: Option<f32>, path: &Path) -> Result<()> {
    crate::plot::register_font()?;
    let (w, h) = (900u32, 540u32);
    let train: Vec<(f64, f64)> = history
        .iter()
        .filter(|p| p.train > 0.0 && p.train.is_finite())
        .map(|p| (p.step as f64, p.train as f64))
        .collect();
    let val: Vec<(f64, f64)> = history
        .iter()
        .filter_map(|p| {
            p.val
                .filter(|v| *v > 0.0)
                .map(|v| (p.step as f64, v as f64))
        })
        .collect();
    let baseline = val_baseline
        .map(f64::from)
        .filter(|v| *v > 0.0 && v.is_finite());
    let base_pts: Vec<(f64, f64)> = baseline.map(|b| (0.0, b)).into_iter().collect();
    let all = train.iter().chain(&val).chain(&base_pts);
    let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
    for &(_, y) in all {
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !y0.is_finite() {
        (y0, y1) = (1e-3, 1.0);
    }
    let (y0, y1) = (y0 * 0.8, (y1 * 1.25).max(y0 * 1.01));
    let x1 = history
        .last()
        .map(|p| p.step as f64)
        .unwrap_or(1.0)
        .max(1.0);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let e = |e: &dyn std::fmt::Display| anyhow::anyhow!("drawing the loss curve: {e}");
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "policy L1 loss (normalised actions)",
                (crate::plot::FONT, 22),
            )
            .margin(14)
            .x_label_area_size(46)
            .y_label_area_size(70)
            .build_cartesian_2d(0f64..x1, (y0..y1).log_scale())
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc("step")
            .y_desc("L1")
            .label_style((crate::plot::FONT, 14))
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|y| format!("{y:.3}"))
            .draw()
            .map_err(|x| e(&x))?;
        chart
            .draw_series(LineSeries::new(train, BLUE.stroke_width(1)))
            .map_err(|x| e(&x))?
            .label("train")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
        if !val.is_empty() {
            chart
                .draw_series(LineSeries::new(val.clone(), RED.stroke_width(2)))
                .map_err(|x| e(&x))?
                .label("validation (EMA)")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
            chart
                .draw_series(
                    val.iter()
                        .map(|&(x, y)| Circle::new((x, y), 3, RED.filled())),
                )
                .map_err(|x| e(&x))?;
        }
        if let Some(b) = baseline {
            let grey = RGBColor(120, 120, 120);
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(0.0, b), (x1, b)],
                    8,
                    5,
                    grey.stroke_width(2),
                ))
                .map_err(|x| e(&x))?
                .label("validation, predicting the mean")
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], grey));
        }
        chart
            .configure_series_labels()
            .label_font((crate::plot::FONT, 15))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(&x))?;
        root.present().map_err(|x| e(&x))?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).context("building the loss-curve image")?;
    crate::plot::save_png(&img, path)
}
