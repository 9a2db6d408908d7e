//! Command-line arguments: one [`Command`] per subcommand, each with its own argument struct.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

/// FingerEye: vision-tactile fingertip sensing (plate pose, deformation and wrench from the tag array),
/// the digital twin, demonstrations, policies and the real rig.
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
    /// Wrench model: fit it to wrench–deformation pairs, simulate pairs, or analyse its sensitivity.
    Calibrate(CalibrateArgs),
    /// The digital twin: run experts, collect demonstrations, evaluate trained policies, render cameras.
    Sim(SimArgs),
    /// Episode datasets: summarise, validate, export (LeRobot v3) or import (reference zarr).
    Dataset(DatasetArgs),
    /// Frozen-backbone summaries of every camera's images, stored in the dataset (resumable).
    Cache(crate::cmd::cache::CacheArgs),
    /// Delicate grasp: close until each FingerEye detects contact onset, then lift (simulated hand, or a
    /// rig with --config).
    Grasp(crate::cmd::grasp::GraspArgs),
    /// Every capability on the built-in simulated default, one numbered section each (sensing, wrench
    /// calibration, delicate grasp, twin, cameras, demonstrations, policy, rig on fakes); pictures go to
    /// the run folder it prints first.
    Demo(DemoArgs),
    /// Train the FingerEye policy on a dataset's cached summaries (resumable; checkpoints, loss curve).
    Train(crate::cmd::train::TrainArgs),
    /// Decoder attention diagnostics of a trained policy on a dataset.
    Diagnose(crate::cmd::diagnose::DiagnoseArgs),
    /// Record teleoperated episodes on a rig (or its fakes) at 10 Hz into a dataset.
    Record(crate::cmd::hw::RecordArgs),
    /// Run a trained policy on a rig (or its fakes) with the receding horizon.
    Deploy(crate::cmd::hw::DeployArgs),
    /// Leader–follower teleoperation over the authors' ZeroMQ protocol.
    Teleop(crate::cmd::hw::TeleopArgs),
    /// The paper's simulation matrix from one spec: plan, run (locally, on Slurm, on Kubernetes), status,
    /// report.
    Experiment(crate::cmd::experiment::ExperimentArgs),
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
    /// A keyline-marker plate layout (the TacThru-style baseline of `bench robustness`) instead of a
    /// tag layout: `--default` prints the built-in 42-marker plate, `--check` reads a marker file.
    #[arg(long)]
    pub markers: bool,
}

/// Arguments of `fingereye sense`.
#[derive(Debug, Args)]
pub struct SenseArgs {
    /// Live: run the sensing service on the rig's FingerEye cameras (`--config RIG.toml`) and print a
    /// status line per module.
    #[arg(long)]
    pub live: bool,
    /// With `--live`: stop after this many seconds.
    #[arg(long, requires = "live")]
    pub seconds: Option<f64>,
    /// With `--live`: stream images, corners, plate pose, ΔL and wrench to rerun: `viewer` (a running
    /// `rerun` viewer) or a `.rrd` file path. Needs a build with `--features viz`.
    #[arg(long, requires = "live", value_name = "viewer|FILE.rrd")]
    pub viz: Option<String>,
    /// Camera model TOML (width, height, fx, fy, cx, cy, distortion = [k1, k2, p1, p2, k3]). Default:
    /// the authors' index tip-eye calibration (640 × 480), scaled to the first image's size.
    #[arg(long, value_name = "CAMERA.toml")]
    pub camera: Option<PathBuf>,
    /// Board layout TOML (family, tag_size_mm, `[[tags]]` id, x_mm, y_mm, theta_rad). Default: the
    /// built-in 35-tag FingerEye layout (`fingereye layout --default`).
    #[arg(long, value_name = "LAYOUT.toml")]
    pub layout: Option<PathBuf>,
    /// Sensor configuration TOML (detector, tracker, pnp, quality); defaults when absent. With
    /// `--live`: the rig configuration (RIG.toml).
    #[arg(long, value_name = "SENSOR.toml")]
    pub config: Option<PathBuf>,
    /// No-contact images to average into the tare reference; then deformation is reported.
    #[arg(long, value_name = "IMAGE", num_args = 1..)]
    pub tare: Vec<PathBuf>,
    /// Print one JSON object per image per line instead of text.
    #[arg(long)]
    pub json: bool,
    /// Images, processed in the order given as frames of one video.
    #[arg(value_name = "IMAGE", required_unless_present = "live")]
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
    /// Twin control steps per second per core for each task, against MuJoCo's Python bindings.
    Sim(BenchSimArgs),
    /// Policy train step (batch 256, paper size) and batch-1 inference, against the PyTorch twin.
    Policy(crate::cmd::policy_bench::BenchPolicyArgs),
    /// Simulated camera rendering: five-view sets per second, by environments per submit.
    Render(BenchRenderArgs),
    /// Backbone summary throughput (images/s), against onnxruntime's Python package on the same model.
    Cache(crate::cmd::cache::BenchCacheArgs),
    /// Live sensing service latency per module frame (median, p99) with fake modules at 25 fps.
    SenseLive(crate::cmd::hw::BenchSenseLiveArgs),
    /// Collection and evaluation control steps/s per task and environment count, with and without the
    /// sensing views, with the share of each stage.
    Rollout(crate::cmd::rollout_bench::BenchRolloutArgs),
    /// Our pooled PnP against per-tag PnP averaged, on rendered sequences with known ΔL under speed,
    /// illumination, occlusion, background, blur and noise: loss, ΔL error and jitter per strength.
    Robustness(crate::cmd::robustness_bench::BenchRobustnessArgs),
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
    /// Run folder for the PNGs and summary.json (default: `runs/demo-<YYYYmmdd-HHMMSS>`).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Seed of the rendering noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Arguments of `fingereye calibrate`.
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// What to do.
    #[command(subcommand)]
    pub action: CalibrateAction,
}

/// The `calibrate` subcommands.
#[derive(Debug, Subcommand)]
pub enum CalibrateAction {
    /// Fit F = K·ΔL + b to single-axis loading pairs (per axis 80 % fit / 20 % held out).
    Fit(CalibrateFitArgs),
    /// Make pairs without a load cell: render the plate at the deformation each load causes on a
    /// ground-truth stiffness and run the real sensing pipeline on the frames.
    Simulate(CalibrateSimulateArgs),
    /// Minimum detectable deformation (analytic and from static frames) and, with a model, wrench.
    Sensitivity(CalibrateSensitivityArgs),
}

/// Arguments of `fingereye calibrate fit`.
#[derive(Debug, Args)]
pub struct CalibrateFitArgs {
    /// Pairs CSV: axis,dx_mm,dy_mm,dz_mm,rx_rad,ry_rad,rz_rad,fx_n,fy_n,fz_n,tx_nm,ty_nm,tz_nm.
    #[arg(long, value_name = "PAIRS.csv")]
    pub pairs: PathBuf,
    /// Where to write the model TOML.
    #[arg(long, value_name = "WRENCH.toml")]
    pub out: PathBuf,
    /// Folder for the predicted-vs-measured PNGs (default: the folder of --out).
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
    /// Fraction of each axis's pairs held out for testing.
    #[arg(long, default_value_t = 0.2)]
    pub test_fraction: f64,
    /// Seed of the fit/test split.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Ridge penalty on standardised features (0: ordinary least squares).
    #[arg(long, default_value_t = 0.0)]
    pub ridge: f64,
    /// Also fit quadratic terms ΔL_i·ΔL_j (single-axis data usually needs --ridge with it).
    #[arg(long)]
    pub quadratic: bool,
    /// Fewest pairs per loading axis.
    #[arg(long, default_value_t = 10)]
    pub min_pairs_per_axis: usize,
    /// A ground-truth model to compare the fitted K with (e.g. from `calibrate simulate --truth-out`).
    #[arg(long, value_name = "TRUE.toml")]
    pub truth: Option<PathBuf>,
    /// Print one JSON object as the last line: r2_test, rmse, k, b (SI).
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `fingereye calibrate simulate`.
#[derive(Debug, Args)]
pub struct CalibrateSimulateArgs {
    /// Where to write the pairs CSV.
    #[arg(long, value_name = "PAIRS.csv")]
    pub out: PathBuf,
    /// Ground-truth wrench model (its K must be symmetric positive definite; default: built-in).
    #[arg(long, value_name = "TRUE.toml")]
    pub truth: Option<PathBuf>,
    /// Also write the ground-truth model used, for `calibrate fit --truth`.
    #[arg(long, value_name = "TRUE.toml")]
    pub truth_out: Option<PathBuf>,
    /// Pairs per loading axis.
    #[arg(long, default_value_t = 200)]
    pub pairs_per_axis: usize,
    /// Own-axis peak deflection of the force trials, mm.
    #[arg(long, default_value_t = 0.5)]
    pub max_translation_mm: f64,
    /// Own-axis peak rotation of the torque trials, rad.
    #[arg(long, default_value_t = 0.05)]
    pub max_rotation_rad: f64,
    /// Load-cell noise on forces, mN (1σ).
    #[arg(long, default_value_t = 2.0)]
    pub force_noise_mn: f64,
    /// Load-cell noise on torques, mN·m (1σ).
    #[arg(long, default_value_t = 0.002)]
    pub torque_noise_mnm: f64,
    /// Renderer area samples per pixel side.
    #[arg(long, default_value_t = 2)]
    pub supersample: u32,
    /// Seed of the load and image noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print one JSON object as the last line.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `fingereye calibrate sensitivity`.
#[derive(Debug, Args)]
pub struct CalibrateSensitivityArgs {
    /// Wrench model to propagate the deformation resolution through (else only ΔL_min is given).
    #[arg(long, value_name = "WRENCH.toml")]
    pub model: Option<PathBuf>,
    /// Sub-pixel corner accuracy d_R, px.
    #[arg(long, default_value_t = 0.25)]
    pub d_r_px: f64,
    /// Physical tag width w_tag, mm.
    #[arg(long, default_value_t = 2.0)]
    pub w_tag_mm: f64,
    /// Observed tag width w_img, px.
    #[arg(long, default_value_t = 37.0)]
    pub w_img_px: f64,
    /// Reference rotation θ, rad (default: π/12).
    #[arg(long, default_value_t = std::f64::consts::PI / 12.0)]
    pub theta_rad: f64,
    /// Chord radius r (half the tag image width), px.
    #[arg(long, default_value_t = 18.5)]
    pub r_px: f64,
    /// Static frames rendered for the empirical figure when no --images are given (0: skip it).
    #[arg(long, default_value_t = 100)]
    pub static_frames: usize,
    /// Real static (no-contact) frames for the empirical figure: the first --tare of them are the
    /// tare, the rest are measured. Needs --camera and --layout.
    #[arg(long, value_name = "IMAGE", num_args = 1..)]
    pub images: Vec<PathBuf>,
    /// Tare frames at the start of --images.
    #[arg(long, default_value_t = 10)]
    pub tare: usize,
    /// Camera model TOML of --images.
    #[arg(long, value_name = "CAMERA.toml", requires = "images")]
    pub camera: Option<PathBuf>,
    /// Board layout TOML of --images.
    #[arg(long, value_name = "LAYOUT.toml", requires = "images")]
    pub layout: Option<PathBuf>,
    /// Sensor configuration TOML for --images.
    #[arg(long, value_name = "SENSOR.toml", requires = "images")]
    pub config: Option<PathBuf>,
    /// Seed of the rendered static frames.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print one JSON object as the last line: delta_l_min, f_min_analytic, f_min_empirical
    /// (mm, rad, N, N·m).
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `fingereye sim`.
#[derive(Debug, Args)]
pub struct SimArgs {
    /// What to do.
    #[command(subcommand)]
    pub action: SimAction,
}

/// The `sim` subcommands.
#[derive(Debug, Subcommand)]
pub enum SimAction {
    /// Run episodes of a task with a policy, in parallel; print the success rate with its 95 % CI.
    Run(SimRunArgs),
    /// The delicate-grasp controller on the twin against soft and fragile objects.
    Grasp(SimGraspArgs),
    /// Render one step's camera views (FingerEye tip/root, wrist, third-person), tactile maps and the
    /// sensing pipeline's readings of the rendered tip images.
    Render(SimRenderArgs),
    /// Demonstrations: run the scripted expert with every policy camera rendered (and, with --sensing,
    /// the sensing pipeline in the loop), keep the successful episodes in a new dataset.
    Collect(SimCollectArgs),
    /// A trained checkpoint (or the expert, or a recorded dataset's actions) acting in the twin:
    /// success rate with its 95 % interval, one JSON line per episode, videos, rollout attention.
    Eval(crate::cmd::eval::SimEvalArgs),
}

/// Arguments of `fingereye sim collect`.
#[derive(Debug, Args)]
pub struct SimCollectArgs {
    /// Task: coin, nut or peg.
    #[arg(long)]
    pub task: String,
    /// Successful episodes to keep.
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub episodes: u64,
    /// Most episodes to try (default: 3 × episodes).
    #[arg(long)]
    pub max_tries: Option<u64>,
    /// Rollout seed (try i is seeded from it and i).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Turn domain randomisation off (it is on by default for data generation).
    #[arg(long)]
    pub no_randomize: bool,
    /// Keep the randomised reset but draw no appearance (nominal lights and colours, no camera noise).
    #[arg(long)]
    pub no_appearance: bool,
    /// Also record the W+T tactile maps (index and thumb, 64 × 96).
    #[arg(long)]
    pub tactile: bool,
    /// Also render each module's 640 × 480 tip view, run the sensing pipeline on it and record the
    /// sensed ΔL with its validity (`obs/<module>/delta_l`, `delta_l_valid`); the twin's true ΔL is
    /// recorded either way. Slower: only for policies that read the plate pose.
    #[arg(long)]
    pub sensing: bool,
    /// Appearance copies per kept demonstration: each is replayed from its seed (the same physics, bit
    /// for bit) under this many other drawn appearances and camera noise, each copy its own episode
    /// (the authors' demo-level augmentation; attribute `appearance_variant`).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=64))]
    pub augment: u64,
    /// Environments stepped together (default: one per core); the dataset does not depend on it.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub envs: Option<u64>,
    /// Camera rig TOML (default: the built-in rig).
    #[arg(long, value_name = "CAMERAS.toml")]
    pub cameras: Option<PathBuf>,
    /// The new dataset's folder (must not exist).
    #[arg(long)]
    pub out: PathBuf,
    /// Print one JSON object as the last line.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `fingereye sim render`.
#[derive(Debug, Args)]
pub struct SimRenderArgs {
    /// Task: coin, nut or peg.
    #[arg(long, default_value = "coin")]
    pub task: String,
    /// Episode seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Control steps of the expert to run before rendering (0: the reset state).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=10_000))]
    pub step: u64,
    /// Domain randomisation (reset, lights, colours, camera noise) on.
    #[arg(long)]
    pub randomize: bool,
    /// Camera rig TOML (default: the built-in rig, `crates/fingereye-sim/presets/cameras.toml`).
    #[arg(long, value_name = "CAMERAS.toml")]
    pub cameras: Option<PathBuf>,
    /// Folder for the PNGs.
    #[arg(long)]
    pub out: PathBuf,
    /// Print one JSON object as the last line (files, readings, tactile maxima).
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `fingereye bench render`.
#[derive(Debug, Args)]
pub struct BenchRenderArgs {
    /// Environments per submit to measure.
    #[arg(long, num_args = 1.., default_values_t = [1usize, 2, 4, 8])]
    pub envs: Vec<usize>,
    /// Timed frames per setting.
    #[arg(long, default_value_t = 40, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub frames: u32,
    /// Python interpreter with MuJoCo's bindings, for the anchor (`scripts/setup.sh --python`).
    #[arg(long, default_value = "python3")]
    pub python: String,
    /// Print one JSON object as the last line.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `fingereye sim run`.
#[derive(Debug, Args)]
pub struct SimRunArgs {
    /// Task: coin, nut or peg.
    #[arg(long)]
    pub task: String,
    /// Policy: `expert` (the task's scripted expert).
    #[arg(long, default_value = "expert")]
    pub policy: String,
    /// Episodes.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub episodes: u64,
    /// Seed of the rollout (episode i is seeded from it and i).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Turn the reset randomisation off.
    #[arg(long)]
    pub no_randomize: bool,
    /// Wrench model whose stiffness the plates get (default: the built-in reference plate).
    #[arg(long, value_name = "WRENCH.toml")]
    pub plate: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Per-episode results as JSON Lines (default: `runs/sim-<task>-<seed>.jsonl`).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Print one JSON object as the last line: task, episodes, successes, success_rate, ci95.
    #[arg(long)]
    pub json: bool,
    /// Also record the first `--video-episodes` episodes as tiled videos of every camera (PNG
    /// sequences; MP4 too when ffmpeg is installed) in this folder.
    #[arg(long, value_name = "DIR")]
    pub video: Option<PathBuf>,
    /// Episodes to record with `--video`.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub video_episodes: u64,
}

/// Arguments of `fingereye bench sim`.
#[derive(Debug, Args)]
pub struct BenchSimArgs {
    /// Control steps timed per task.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub steps: u64,
    /// Python interpreter with the `mujoco` package of the pinned release (`scripts/setup.sh --python`).
    #[arg(long, default_value = "python3")]
    pub python: String,
}

/// Arguments of `fingereye sim grasp`.
#[derive(Debug, Args)]
pub struct SimGraspArgs {
    /// Objects (default: all nine built-in: grape, eggshell, seaweed, chip, dessert-cup, cone,
    /// wafer, balloon, pencil-lead).
    #[arg(long, num_args = 1..)]
    pub objects: Vec<String>,
    /// Read the plates with the sensing pipeline on each module's rendered 640 × 480 tip view
    /// (about 0.1 s a frame on a CPU) instead of the true press depth plus noise.
    #[arg(long)]
    pub rendered: bool,
    /// When fingers stop.
    #[arg(long, value_enum, default_value = "per-finger")]
    pub policy: crate::cmd::grasp::PolicyArg,
    /// σ of the press-depth noise, µm (default: the sensing pipeline's measured jitter; not with
    /// `--rendered`).
    #[arg(long, default_value_t = 0.15)]
    pub noise_um: f64,
    /// Seed of the noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write the paper's Fig. 4 for these grasps: each object's press depth against the frame, with
    /// its threshold and the stops (PNG).
    #[arg(long, value_name = "FILE.png")]
    pub plot: Option<std::path::PathBuf>,
    /// Print one JSON object as the last line.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `fingereye dataset`.
#[derive(Debug, Args)]
pub struct DatasetArgs {
    /// What to do.
    #[command(subcommand)]
    pub action: DatasetAction,
}

/// The `dataset` subcommands.
#[derive(Debug, Subcommand)]
pub enum DatasetAction {
    /// Spec, cameras, arrays and episodes (with late and dropped frame counts); changes nothing on disk.
    Info(DatasetPathArgs),
    /// Check every array, chunk, episode end and timestamp; exit code 1 when a problem is found.
    Validate(DatasetPathArgs),
    /// Export to another format (LeRobot v3.0).
    Export(crate::cmd::interop::ExportArgs),
    /// Import another layout (LeRobot v3.0, the reference implementation's zarr) into a new dataset.
    Import(crate::cmd::interop::ImportArgs),
    /// Settle an episode left open by a recorder that died: commit its logged frames as an episode
    /// marked `ended_by: "recovered"` (or drop them with --discard).
    Recover(DatasetRecoverArgs),
}

/// Arguments of `fingereye dataset recover`.
#[derive(Debug, Args)]
pub struct DatasetRecoverArgs {
    /// The dataset folder (zarr v3).
    #[arg(value_name = "DATASET")]
    pub path: PathBuf,
    /// Drop the open episode's frames instead of committing them.
    #[arg(long)]
    pub discard: bool,
}

/// A dataset path.
#[derive(Debug, Args)]
pub struct DatasetPathArgs {
    /// The dataset folder (zarr v3).
    #[arg(value_name = "DATASET")]
    pub path: PathBuf,
}
