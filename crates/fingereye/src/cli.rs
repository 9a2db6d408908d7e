//! Command-line arguments: one [`Command`] per subcommand, each with its own argument struct.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

/// FingerEye: plate pose and deformation from a fingertip camera's tag array.
#[derive(Debug, Parser)]
#[command(name = "fingereye", version)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Write the built-in board layout, or check a layout file.
    Layout(LayoutArgs),
    /// Estimate plate pose (and deformation against a tare) from images, processed as a video.
    Sense(SenseArgs),
    /// Run a benchmark.
    Bench(BenchArgs),
    /// Simulate a pressed plate, run the pipeline on it and report true vs estimated deformation.
    Demo(DemoArgs),
}

/// Arguments of `fingereye layout`.
#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("action").required(true).args(["default", "check"])))]
pub struct LayoutArgs {
    /// Print the built-in FingerEye layout (35 × tag25h9) as layout TOML.
    #[arg(long)]
    pub default: bool,
    /// Check a layout TOML file and print a one-line summary.
    #[arg(long, value_name = "FILE")]
    pub check: Option<PathBuf>,
}

/// Arguments of `fingereye sense`.
#[derive(Debug, Args)]
pub struct SenseArgs {
    /// Camera model TOML (width, height, fx, fy, cx, cy, distortion = [k1, k2, p1, p2, k3]).
    #[arg(long, value_name = "CAMERA.toml")]
    pub camera: PathBuf,
    /// Board layout TOML (family, tag_size_mm, [[tags]] id, x_mm, y_mm, theta_rad).
    #[arg(long, value_name = "LAYOUT.toml")]
    pub layout: PathBuf,
    /// Sensor configuration TOML (detector, tracker, pnp, quality); defaults when absent.
    #[arg(long, value_name = "SENSOR.toml")]
    pub config: Option<PathBuf>,
    /// No-contact images to average into the tare reference; then deformation is reported.
    #[arg(long, value_name = "IMAGE", num_args = 1..)]
    pub tare: Vec<PathBuf>,
    /// Print one JSON object per image per line instead of text.
    #[arg(long)]
    pub json: bool,
    /// Images, processed in the order given as frames of one video.
    #[arg(value_name = "IMAGE", required = true)]
    pub images: Vec<PathBuf>,
}

/// Arguments of `fingereye bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Which benchmark.
    #[command(subcommand)]
    pub target: BenchTarget,
}

/// The benchmarks.
#[derive(Debug, Subcommand)]
pub enum BenchTarget {
    /// Tag detection and plate pose on a frame set with ground truth, against libapriltag.
    Sense(BenchSenseArgs),
}

/// Arguments of `fingereye bench sense`.
#[derive(Debug, Args)]
pub struct BenchSenseArgs {
    /// Folder with the PNG frames, camera.toml, layout.toml and gt.json
    /// (default: ../shared/data/tags when it exists).
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// Timed repeats per frame and method; each frame's time is their median.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub repeats: u32,
}

/// Arguments of `fingereye demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Run folder for the PNGs and summary.json (default: runs/demo-<YYYYmmdd-HHMMSS>).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Seed of the rendering noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}
