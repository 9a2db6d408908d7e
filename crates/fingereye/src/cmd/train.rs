//! `fingereye train`: train the FingerEye policy on a dataset's cached summaries and vector observations,
//! resumably, with a progress bar, checkpoints and a loss-curve PNG in the run folder.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use std::io::Write;

use anyhow::{Context, Result};
use fingereye_policy::run::{ConfigSource, RunEvent, RunOutcome, RunSpec};
use fingereye_policy::train::LossPoint;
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

pub use fingereye_policy::run::{check_keys, window_source};

impl TrainArgs {
    /// The run these arguments ask for.
    pub fn spec(&self) -> RunSpec {
        RunSpec {
            dataset: self.dataset.clone(),
            out: self.out.clone(),
            source: match (&self.config, &self.preset) {
                (Some(p), _) => Some(ConfigSource::File(p.clone())),
                (None, Some(name)) => Some(ConfigSource::Preset(name.clone())),
                (None, None) => None,
            },
            modality: self.modality.clone(),
            task: self.task.clone(),
            steps: self.steps,
            epochs: self.epochs,
            seed: self.seed,
            variant: self.variant.clone(),
            match_params: self.match_params.clone(),
            device: self.device.clone(),
        }
    }
}

/// What a training run ended with.
#[derive(Debug, Clone)]
pub struct TrainOutcome {
    /// The run as the policy library reports it.
    pub run: RunOutcome,
    /// The loss-curve PNG.
    pub loss_png: PathBuf,
}

/// Runs `fingereye train`.
pub fn run(args: &TrainArgs) -> Result<ExitCode> {
    let o = train(&args.spec())?;
    if args.json {
        outln!(
            "{}",
            serde_json::json!({
                "train_loss": o.run.final_train,
                "val_loss": o.run.final_val,
                "val_baseline_loss": o.run.val_baseline,
                "steps": o.run.steps,
                "params": o.run.config.param_count(),
                "variant": o.run.config.model.variant_name(),
                "run": args.out,
            })
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Trains (or resumes) as `fingereye train` does, printing its progress, and returns how it ended.
pub fn train(spec: &RunSpec) -> Result<TrainOutcome> {
    let prepared = fingereye_policy::run::prepare(spec)?;
    for note in prepared.notes() {
        eprintln!("{note}");
    }
    let bar = ProgressBar::new(prepared.config().train.steps as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} steps, {elapsed} elapsed, ETA {eta} {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut last_val = None;
    // stdout closed mid-run (`| head`) must not panic inside the report; it ends the command afterwards.
    let mut stdout_error = None;
    let o = prepared.train(&mut |event| match event {
        RunEvent::Started {
            config,
            train_windows,
            train_episodes,
            val_windows,
            from_step,
        } => {
            let line = writeln!(
                std::io::stdout(),
                "{}: {} parameters; {} training windows ({} episode(s)), {} validation windows",
                config.model.variant_name(),
                config.param_count(),
                train_windows,
                train_episodes,
                val_windows
            );
            stdout_error = line.err();
            bar.set_position(from_step as u64);
        }
        RunEvent::Step(p) => {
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
        }
    })?;
    bar.finish();
    if let Some(e) = stdout_error {
        return Err(e).context("writing to stdout");
    }
    let png = spec.out.join("loss.png");
    loss_plot(&o.history, o.val_baseline, &png)?;
    outln!(
        "trained {} steps in {:.1} s: train loss {}, validation loss {}{}; checkpoints in {}, loss curve {}",
        o.steps,
        o.train_s,
        o.final_train.map(|v| format!("{v:.4}")).unwrap_or("-".into()),
        o.final_val.map(|v| format!("{v:.4}")).unwrap_or("-".into()),
        o.val_baseline
            .map(|v| format!(" (predicting the mean: {v:.4})"))
            .unwrap_or_default(),
        spec.out.join("checkpoints").display(),
        png.display()
    );
    Ok(TrainOutcome {
        run: o,
        loss_png: png,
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
