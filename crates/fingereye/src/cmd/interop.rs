//! `fingereye dataset export --format lerobot` and `fingereye dataset import --from reference-zarr|lerobot`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};

use fingereye_interop::lerobot::{export_lerobot, ExportOptions, VideoMode};
use fingereye_interop::lerobot_import::{import_lerobot, LeRobotImportOptions};
use fingereye_interop::reference::{import_reference_zarr, ImportOptions};

/// Export formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ExportFormat {
    /// LeRobot v3.0 (parquet + mp4 / images).
    Lerobot,
}

/// Import sources.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ImportFormat {
    /// The reference implementation's zarr v2 layout (`data/obs/rgb_images`, `meta/episode_ends`, ...).
    ReferenceZarr,
    /// A LeRobot v3.0 dataset (parquet + MP4 or image cameras); ffmpeg decodes the videos.
    Lerobot,
}

/// Arguments of `fingereye dataset export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// Output format.
    #[arg(long, value_enum, default_value = "lerobot")]
    pub format: ExportFormat,
    /// Output folder (must not exist or be empty).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Camera images as `image` features even when ffmpeg is installed.
    #[arg(long)]
    pub no_video: bool,
    /// Leave out derived arrays (cached backbone summaries).
    #[arg(long)]
    pub no_derived: bool,
    /// The ffmpeg executable for camera videos.
    #[arg(long, default_value = "ffmpeg")]
    pub ffmpeg: PathBuf,
    /// The dataset folder (zarr v3).
    #[arg(value_name = "DATASET")]
    pub dataset: PathBuf,
}

/// Arguments of `fingereye dataset import`.
#[derive(Debug, Args)]
pub struct ImportArgs {
    /// Source layout.
    #[arg(long = "from", value_enum)]
    pub from: ImportFormat,
    /// Output dataset folder (must not exist or be empty).
    #[arg(long, value_name = "DATASET")]
    pub out: PathBuf,
    /// Rate (Hz) of the synthesized timestamps (reference-zarr, which records none; LeRobot has its fps).
    #[arg(long, default_value_t = 10.0)]
    pub rate_hz: f64,
    /// Task name stored in the spec (default: `imported`; from LeRobot: its first task).
    #[arg(long)]
    pub task: Option<String>,
    /// Robot description stored in the spec (reference-zarr; LeRobot has its robot_type).
    #[arg(long, default_value = "xarm7+leap_hand")]
    pub robot: String,
    /// The ffmpeg executable that decodes LeRobot's camera videos.
    #[arg(long, default_value = "ffmpeg")]
    pub ffmpeg: PathBuf,
    /// The source: a zarr v2 group (reference-zarr) or a LeRobot dataset folder (lerobot).
    #[arg(value_name = "SRC")]
    pub src: PathBuf,
}

/// Runs `fingereye dataset export`.
pub fn export(args: &ExportArgs) -> Result<ExitCode> {
    let ds = fingereye_data::Dataset::open_read_only(&args.dataset)
        .with_context(|| format!("opening the dataset {}", args.dataset.display()))?;
    let opts = ExportOptions {
        video: if args.no_video {
            VideoMode::Images
        } else {
            VideoMode::Auto
        },
        include_derived: !args.no_derived,
        ffmpeg: args.ffmpeg.clone(),
    };
    let r = match args.format {
        ExportFormat::Lerobot => export_lerobot(&ds, &args.out, &opts)
            .with_context(|| format!("exporting to {}", args.out.display()))?,
    };
    outln!(
        "LeRobot v3.0 dataset {}: {} episodes, {} frames at {} fps, cameras {}",
        args.out.display(),
        r.episodes,
        r.frames,
        r.fps,
        r.video_codec
            .as_deref()
            .map_or("as image features".to_string(), |c| format!("as {c} MP4")),
    );
    for (name, dtype) in &r.features {
        outln!("  {name}: {dtype}");
    }
    for n in &r.notes {
        outln!("note: {n}");
    }
    Ok(ExitCode::SUCCESS)
}

/// Runs `fingereye dataset import`.
pub fn import(args: &ImportArgs) -> Result<ExitCode> {
    let r = match args.from {
        ImportFormat::ReferenceZarr => {
            let opts = ImportOptions {
                rate_hz: args.rate_hz,
                task: args.task.clone().unwrap_or_else(|| "imported".into()),
                robot: args.robot.clone(),
            };
            import_reference_zarr(&args.src, &args.out, &opts)
        }
        ImportFormat::Lerobot => {
            let opts = LeRobotImportOptions {
                ffmpeg: args.ffmpeg.clone(),
                task: args.task.clone(),
            };
            import_lerobot(&args.src, &args.out, &opts)
        }
    }
    .with_context(|| format!("importing {}", args.src.display()))?;
    outln!(
        "dataset {}: {} episodes, {} frames, cameras {:?}",
        args.out.display(),
        r.episodes,
        r.frames,
        r.cameras
    );
    for (from, to) in &r.arrays {
        outln!("  {from} -> data/{to}");
    }
    for (k, why) in &r.skipped {
        outln!("  skipped {k}: {why}");
    }
    for n in &r.notes {
        outln!("note: {n}");
    }
    Ok(ExitCode::SUCCESS)
}
