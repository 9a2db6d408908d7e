//! `fingereye cache`: frozen-backbone summaries of every camera's images, stored in the dataset; and
//! `fingereye bench cache`: their throughput against onnxruntime's Python package on the same model.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use fingereye_backbone::cache::{cache_summaries, CacheOptions, CacheProgress};
use fingereye_backbone::{Backbone, OnnxBackbone, RgbImage};

/// Arguments of `fingereye cache`.
#[derive(Debug, Args)]
pub struct CacheArgs {
    /// The dataset folder (zarr v3); summaries go to `data/obs/<camera>/summary`.
    #[arg(long, value_name = "DATASET")]
    pub dataset: PathBuf,
    /// The backbone: an ONNX model (with its `<stem>.toml` config beside it, if any) or a `.toml`
    /// config (default: the ImageNet EfficientNet-Lite0 in assets/backbone/).
    #[arg(long, value_name = "MODEL.onnx")]
    pub backbone: Option<PathBuf>,
    /// Images summarised and committed together (a killed run loses at most one batch of work).
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub batch: u64,
    /// Only these cameras (default: every camera with an `obs/<camera>/rgb` array).
    #[arg(long, num_args = 1..)]
    pub cameras: Vec<String>,
    /// Recompute summaries that another backbone made (otherwise that is an error).
    #[arg(long)]
    pub force: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// Arguments of `fingereye bench cache`.
#[derive(Debug, Args)]
pub struct BenchCacheArgs {
    /// Images timed per runtime.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub images: u64,
    /// The backbone (default: the ImageNet EfficientNet-Lite0 in assets/backbone/).
    #[arg(long, value_name = "MODEL.onnx")]
    pub backbone: Option<PathBuf>,
    /// Batch size for onnxruntime (ours runs one image per task on every core).
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u64).range(1..=1024))]
    pub batch: u64,
    /// Threads for both runtimes (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Python 3 interpreter for bench/backbone_ort.py (it makes its own venv with onnxruntime).
    #[arg(long, default_value = "python3")]
    pub python: String,
}

fn load_backbone(path: Option<&Path>) -> Result<OnnxBackbone> {
    match path {
        Some(p) => OnnxBackbone::open(p).with_context(|| format!("loading the backbone {}", p.display())),
        None => OnnxBackbone::default_model().context(
            "loading the default backbone (assets/backbone/efficientnet_lite0_256x192.toml of the source tree: \
             run from a checkout or set FINGEREYE_SOURCE to one)",
        ),
    }
}

fn pool(threads: Option<usize>) -> Result<rayon::ThreadPool> {
    let n = threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .context("thread pool")
}

/// Runs `fingereye cache`.
pub fn run(args: &CacheArgs) -> Result<ExitCode> {
    let ds = fingereye_data::Dataset::open(&args.dataset)
        .with_context(|| format!("opening the dataset {}", args.dataset.display()))?;
    let backbone = load_backbone(args.backbone.as_deref())?;
    let pool = pool(args.threads)?;
    outln!(
        "backbone {} (output {:?}, {}-d, sha256 {}), {} threads",
        backbone.model_path().display(),
        backbone.output_name(),
        backbone.summary_dim(),
        backbone.id(),
        pool.current_num_threads()
    );
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template(
            "{msg:<16} [{bar:32}] {pos}/{len} images ({per_sec}, eta {eta})",
        )
        .context("progress bar template")?
        .progress_chars("=> "),
    );
    let opts = CacheOptions {
        batch: args.batch as usize,
        force: args.force,
        cameras: args.cameras.clone(),
    };
    let mut on_progress = |p: &CacheProgress| {
        bar.set_length(p.all_total);
        bar.set_position(p.all_done);
        bar.set_message(p.camera.clone());
    };
    let t0 = Instant::now();
    let reports = pool.install(|| cache_summaries(&ds, &backbone, &opts, &mut on_progress));
    bar.finish_and_clear();
    let reports =
        reports.with_context(|| format!("caching summaries in {}", args.dataset.display()))?;
    let mut computed = 0;
    for r in &reports {
        computed += r.rows_computed;
        outln!(
            "data/{}: {} rows, {} computed now{}{} ({:.1} s{})",
            r.key,
            r.rows_before + r.rows_computed,
            r.rows_computed,
            if r.rows_before > 0 {
                format!(", {} were already cached", r.rows_before)
            } else {
                String::new()
            },
            if r.replaced {
                ", replaced another backbone's summaries"
            } else {
                ""
            },
            r.seconds,
            if r.rows_computed > 0 {
                format!(
                    ", {:.1} images/s",
                    r.rows_computed as f64 / r.seconds.max(1e-9)
                )
            } else {
                String::new()
            }
        );
    }
    outln!(
        "{computed} images summarised in {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}

fn test_image(width: u32, height: u32) -> Result<image::RgbImage> {
    let p = fingereye_backbone::default_config_path()
        .with_file_name("test")
        .join("chelsea_256x192.png");
    let img = image::open(&p)
        .with_context(|| format!("reading the bench image {}", p.display()))?
        .to_rgb8();
    Ok(if (img.width(), img.height()) == (width, height) {
        img
    } else {
        image::imageops::resize(&img, width, height, image::imageops::FilterType::Triangle)
    })
}

/// Runs `fingereye bench cache`.
pub fn bench(args: &BenchCacheArgs) -> Result<ExitCode> {
    let t_load = Instant::now();
    let backbone = load_backbone(args.backbone.as_deref())?;
    let load_s = t_load.elapsed().as_secs_f64();
    let pool = pool(args.threads)?;
    let threads = pool.current_num_threads();
    let cfg = backbone.config().clone();
    let img = test_image(cfg.width, cfg.height)?;
    let n = args.images as usize;
    outln!(
        "bench cache: {} ({}x{}, output {:?}, {}-d), {n} images, {threads} threads; tract load + optimise {:.2} s",
        backbone.model_path().display(),
        cfg.width,
        cfg.height,
        backbone.output_name(),
        backbone.summary_dim(),
        load_s
    );

    // 1. The backbone alone: preprocessed-size images, one per rayon task.
    let views: Vec<RgbImage<'_>> = (0..n)
        .map(|_| RgbImage::new(img.width(), img.height(), img.as_raw()))
        .collect();
    let warm = pool.install(|| backbone.summarize(&views[..threads.min(n)]))?;
    let t = Instant::now();
    let ours = pool.install(|| backbone.summarize(&views))?;
    let ours_ips = n as f64 / t.elapsed().as_secs_f64();
    debug_assert_eq!(ours.len(), n * backbone.summary_dim());
    outln!("tract (fingereye):  {ours_ips:>8.1} images/s");

    // 2. The full cache: a temporary dataset of 640x480 camera frames (zarr read, resize, write).
    let cache_ips = pool.install(|| bench_full_cache(&backbone, n))?;
    outln!("fingereye cache:    {cache_ips:>8.1} images/s (640x480 frames from a dataset: read, resize, summarise, commit)");

    // 3. onnxruntime's Python package on the same model and input.
    let input_f32 = backbone.preprocess(0, &views[0])?;
    let tmp =
        std::env::temp_dir().join(format!("fingereye-bench-cache-{}.f32", std::process::id()));
    let bytes: Vec<u8> = input_f32.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    let script = crate::source_file("bench/backbone_ort.py");
    let out = std::process::Command::new(&args.python)
        .arg(script)
        .arg(backbone.model_path())
        .arg(&tmp)
        .arg(n.to_string())
        .arg(args.batch.to_string())
        .arg(threads.to_string())
        .arg(backbone.output_name())
        .stderr(std::process::Stdio::inherit())
        .output();
    let _ = std::fs::remove_file(&tmp);
    match out {
        Ok(o) if o.status.success() => {
            let line = o
                .stdout
                .split(|b| *b == b'\n')
                .find(|l| l.starts_with(b"{"))
                .unwrap_or_default();
            let v: serde_json::Value =
                serde_json::from_slice(line).context("reading backbone_ort.py's JSON line")?;
            let ort_ips = v["images_per_s"]
                .as_f64()
                .ok_or_else(|| anyhow!("backbone_ort.py printed no images_per_s"))?;
            let ort0: Vec<f64> = v["summary0"]
                .as_array()
                .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
                .unwrap_or_default();
            let dim = backbone.summary_dim();
            let diff = if ort0.len() == dim {
                ort0.iter()
                    .zip(&warm)
                    .map(|(a, b)| (a - f64::from(*b)).abs())
                    .fold(0.0, f64::max)
            } else {
                f64::NAN
            };
            outln!(
                "onnxruntime {}:  {ort_ips:>8.1} images/s ({} intra-op threads, batch {})",
                v["onnxruntime"].as_str().unwrap_or("?"),
                v["threads"],
                v["batch"]
            );
            outln!(
                "ratio tract / onnxruntime: {:.2} (backbone alone); max |Δ| of their first output on the test image {:.2e}",
                ours_ips / ort_ips,
                diff
            );
        }
        Ok(o) => {
            let msg = String::from_utf8_lossy(&o.stderr);
            bail!(
                "bench/backbone_ort.py failed ({}): {}",
                o.status,
                msg.lines().last().unwrap_or("no message")
            );
        }
        Err(e) => bail!(
            "could not start {} for bench/backbone_ort.py: {e}",
            args.python
        ),
    }
    Ok(ExitCode::SUCCESS)
}

/// Images per second of [`cache_summaries`] over a temporary dataset of `n` 640×480 frames.
fn bench_full_cache(backbone: &OnnxBackbone, n: usize) -> Result<f64> {
    use fingereye_data::{
        ArraySpec, CameraModel, CameraRole, CameraSpec, Dataset, DatasetSpec, Frame, Values,
        FORMAT_VERSION,
    };
    let (w, h) = (640u32, 480u32);
    let frame = test_image(w, h)?;
    let dir = std::env::temp_dir().join(format!("fingereye-bench-cache-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let spec = DatasetSpec {
        format_version: FORMAT_VERSION,
        task: "bench".into(),
        robot: "none".into(),
        record_rate_hz: 10.0,
        control_rate_hz: 10.0,
        software_version: format!("fingereye {}", env!("CARGO_PKG_VERSION")),
        cameras: vec![CameraSpec {
            name: "tip".into(),
            role: CameraRole::FingertipTip,
            module: None,
            camera: CameraModel {
                width: w,
                height: h,
                fx: 190.0,
                fy: 190.0,
                cx: 319.5,
                cy: 239.5,
                distortion: [0.0; 5],
            },
        }],
        arrays: vec![ArraySpec::rgb("obs/tip/rgb", u64::from(h), u64::from(w))],
    };
    let result = (|| -> Result<f64> {
        let mut ds = Dataset::create(&dir, &spec)?;
        let mut ep = ds.begin_episode()?;
        for i in 0..n {
            ep.append(
                &Frame::new(i as i64 * 100_000_000)
                    .with("obs/tip/rgb", Values::U8(frame.as_raw().clone())),
            )?;
        }
        ep.commit()?;
        let t = Instant::now();
        cache_summaries(&ds, backbone, &CacheOptions::default(), &mut |_| {})?;
        Ok(n as f64 / t.elapsed().as_secs_f64())
    })();
    let _ = std::fs::remove_dir_all(&dir);
    result
}
