//! `fingereye diagnose`: the decoder attention diagnostics of a trained policy on a dataset (the paper's
//! Table A for flat decoders; per-group residual-update norms for group decoders).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use fingereye_data::{Dataset, EpisodeSplit, SplitConfig};
use fingereye_policy::data::SampleSource;
use fingereye_policy::diagnostics::{diagnose, AttentionDiagnostics};
use fingereye_policy::summary::{check_backbones, dataset_backbones};
use fingereye_policy::train::load_eval_model;

use super::train::{check_keys, window_source};

/// Arguments of `fingereye diagnose`.
#[derive(Debug, clap::Args)]
pub struct DiagnoseArgs {
    /// A run folder (its last checkpoint) or a checkpoint folder.
    #[arg(long, value_name = "RUN")]
    pub checkpoint: PathBuf,
    /// The dataset to run the policy on (its validation split when it has one, else every episode).
    #[arg(long, value_name = "DATASET")]
    pub dataset: PathBuf,
    /// At most this many observations.
    #[arg(long, default_value_t = 1024)]
    pub max_samples: usize,
    /// Print the table as JSON (the last line).
    #[arg(long)]
    pub json: bool,
    /// Compute device: `flex` (CPU, default); `wgpu`, `cuda[:N]`, `tch`, `tch-cuda[:N]` in builds with the
    /// matching `policy-*` feature.
    #[arg(long, default_value = "flex")]
    pub device: String,
}

/// Runs `fingereye diagnose`.
pub fn run(args: &DiagnoseArgs) -> Result<ExitCode> {
    let d = diagnostics(args)?;
    if args.json {
        outln!("{}", serde_json::to_string(&d)?);
    }
    Ok(ExitCode::SUCCESS)
}

/// Computes and prints the diagnostics table as `fingereye diagnose` does, and returns it.
pub fn diagnostics(args: &DiagnoseArgs) -> Result<AttentionDiagnostics> {
    let device = fingereye_policy::device::by_name(&args.device)?;
    let (model, meta) = load_eval_model(&args.checkpoint, &device)
        .with_context(|| format!("loading {}", args.checkpoint.display()))?;
    let ds = Dataset::open_read_only(&args.dataset)
        .with_context(|| format!("opening {}", args.dataset.display()))?;
    let config = meta.config.clone();
    check_keys(&ds, &config)?;
    check_backbones(&dataset_backbones(&ds, &config)?, &meta.backbone_sha256)?;
    let normalizers = meta
        .normalizers
        .clone()
        .context("the checkpoint has no normaliser statistics")?;
    let split = EpisodeSplit::of(
        &ds,
        &SplitConfig {
            val_fraction: config.train.val_fraction,
            seed: config.train.split_seed(),
        },
    )?;
    let episodes = if split.val.is_empty() {
        (0..ds.num_episodes()).collect()
    } else {
        split.val.clone()
    };
    let source = window_source(&ds, &episodes, &config, &normalizers)?;
    outln!(
        "{}: {} parameters, checkpoint at step {}; {} windows of {} episode(s)",
        config.model.variant_name(),
        config.param_count(),
        meta.step,
        source.len(),
        episodes.len()
    );
    let d = diagnose(&model, &config, &source, args.max_samples, &device)?;
    out!("{}", d.table());
    if let Some(w) = d.proprio_win_rate {
        outln!("proprio win rate: {:.1} %", 100.0 * w);
    }
    Ok(d)
}
