//! `fingereye cache`: frozen-backbone summaries of every camera's images, stored in the dataset; and
//! `fingereye bench cache`: their throughput through tract and through ONNX Runtime (ours), against
//! onnxruntime's Python package on the same model, in interleaved rounds.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use fingereye_backbone::cache::{cache_summaries, CacheOptions, CacheProgress};
use fingereye_backbone::{Backbone, BackboneConfig, OnnxBackbone, RgbImage, Runtime};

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
    /// The engine that runs the backbone, overriding its config's `runtime` (the summaries are the same
    /// to 1e-4 and keyed by the model file either way).
    #[arg(long, value_enum)]
    pub runtime: Option<RuntimeArg>,
}

/// `--runtime`: the ONNX engine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RuntimeArg {
    /// ONNX Runtime when its library is found, else tract.
    Auto,
    /// tract (pure Rust).
    Tract,
    /// ONNX Runtime (third_party/onnxruntime from scripts/setup.sh, or $ORT_DYLIB_PATH).
    Onnxruntime,
}

impl From<RuntimeArg> for Runtime {
    fn from(r: RuntimeArg) -> Self {
        match r {
            RuntimeArg::Auto => Runtime::Auto,
            RuntimeArg::Tract => Runtime::Tract,
            RuntimeArg::Onnxruntime => Runtime::Onnxruntime,
        }
    }
}

/// Arguments of `fingereye bench cache`.
#[derive(Debug, Args)]
pub struct BenchCacheArgs {
    /// Images timed per runtime in each round.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub images: u64,
    /// Rounds; each times every runtime once, one after the other, and the speed ratios are medians of
    /// the rounds' paired ratios (so a slow phase of the machine falls on all of them).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub rounds: u64,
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

/// The backbone's config: the given model or config file, or the default model's.
fn backbone_config(path: Option<&Path>) -> Result<BackboneConfig> {
    match path {
        Some(p) => BackboneConfig::for_model(p)
            .with_context(|| format!("reading the backbone config for {}", p.display())),
        None => BackboneConfig::default_model().context(
            "reading the default backbone (assets/backbone/efficientnet_lite0_256x192.toml of the source tree: \
             run from a checkout or set FINGEREYE_SOURCE to one)",
        ),
    }
}

/// The backbone of `config`, through `runtime` when given (else the config's own).
fn load_backbone(mut config: BackboneConfig, runtime: Option<Runtime>) -> Result<OnnxBackbone> {
    if let Some(r) = runtime {
        config.runtime = r;
    }
    let (model, runtime) = (config.model.clone(), config.runtime);
    OnnxBackbone::load(config)
        .with_context(|| format!("loading the backbone {} ({runtime:?})", model.display()))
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
    let backbone = load_backbone(
        backbone_config(args.backbone.as_deref())?,
        args.runtime.map(Runtime::from),
    )?;
    let pool = pool(args.threads)?;
    outln!(
        "backbone {} through {:?} (output {:?}, {}-d, sha256 {}), {} threads",
        backbone.model_path().display(),
        backbone.runtime(),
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
    let config = backbone_config(args.backbone.as_deref())?;
    let load = |runtime| -> Result<(OnnxBackbone, f64)> {
        let t = Instant::now();
        let b = load_backbone(config.clone(), Some(runtime))?;
        Ok((b, t.elapsed().as_secs_f64()))
    };
    let (tract, tract_load_s) = load(Runtime::Tract)?;
    let (ort, ort_load_s) = load(Runtime::Onnxruntime)?;
    let pool = pool(args.threads)?;
    let threads = pool.current_num_threads();
    let img = test_image(config.width, config.height)?;
    let n = args.images as usize;
    outln!(
        "bench cache: {} ({}x{}, output {:?}, {}-d), {n} images x {} rounds, {threads} threads; \
         load + prepare: tract {tract_load_s:.2} s, onnxruntime {ort_load_s:.2} s ({})",
        config.model.display(),
        config.width,
        config.height,
        tract.output_name(),
        tract.summary_dim(),
        args.rounds,
        fingereye_backbone::onnxruntime::library_path().display()
    );

    // 1. The backbone alone, on preprocessed-size images, one per rayon task; each round times tract,
    // ours through ONNX Runtime and onnxruntime's Python package one after the other.
    let views: Vec<RgbImage<'_>> = (0..n)
        .map(|_| RgbImage::new(img.width(), img.height(), img.as_raw()))
        .collect();
    let warm_tract = pool.install(|| tract.summarize(&views[..threads.min(n)]))?;
    let warm_ort = pool.install(|| ort.summarize(&views[..threads.min(n)]))?;
    let input_f32 = tract.preprocess(0, &views[0])?;
    let anchor = PythonAnchor::new(args, threads, &config, tract.output_name(), &input_f32)?;
    let (mut t_tract, mut t_ort, mut t_python) = (Vec::new(), Vec::new(), Vec::new());
    let mut python = None;
    for round in 1..=args.rounds {
        let time = |b: &OnnxBackbone| -> Result<f64> {
            let t = Instant::now();
            let out = pool.install(|| b.summarize(&views))?;
            debug_assert_eq!(out.len(), n * b.summary_dim());
            Ok(t.elapsed().as_secs_f64() / n as f64)
        };
        t_tract.push(time(&tract)?);
        t_ort.push(time(&ort)?);
        let run = anchor.run(n)?;
        t_python.push(1.0 / run.images_per_s);
        outln!(
            "round {round}: tract {:>7.1} images/s, onnxruntime (fingereye) {:>7.1}, onnxruntime {} (Python) {:>7.1}",
            1.0 / t_tract[t_tract.len() - 1],
            1.0 / t_ort[t_ort.len() - 1],
            run.version,
            run.images_per_s
        );
        python = Some(run);
    }
    let python = python.ok_or_else(|| anyhow!("no round ran"))?;
    let ratio = |ours: &[f64]| crate::bench::paired_speedup(&t_python, ours).unwrap_or(f64::NAN);
    outln!(
        "speed vs onnxruntime-Python ({} intra-op threads, batch {}), median of paired round ratios: \
         onnxruntime (fingereye) {:.2}x, tract {:.2}x",
        python.threads,
        python.batch,
        ratio(&t_ort),
        ratio(&t_tract)
    );
    // The warm-up outputs hold at least one image; the anchor printed its first image's.
    let dim = tract.summary_dim();
    let worst = |ours: &[f32]| -> f64 {
        if python.summary0.len() != dim || ours.len() < dim {
            return f64::NAN;
        }
        python
            .summary0
            .iter()
            .zip(&ours[..dim])
            .map(|(a, b)| (a - f64::from(*b)).abs())
            .fold(0.0, f64::max)
    };
    outln!(
        "max |Δ| of the first output against onnxruntime-Python's on the test image: onnxruntime (fingereye) {:.2e}, tract {:.2e}",
        worst(&warm_ort),
        worst(&warm_tract)
    );

    // 2. The full cache: a temporary dataset of 640x480 camera frames (zarr read, resize, write).
    for (name, b) in [("tract", &tract), ("onnxruntime", &ort)] {
        let cache_ips = pool.install(|| bench_full_cache(b, n))?;
        outln!(
            "fingereye cache --runtime {name}: {cache_ips:>7.1} images/s (640x480 frames from a dataset: read, resize, summarise, commit)"
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `bench/backbone_ort.py`: the same model on the same preprocessed input through onnxruntime's Python
/// package, one process per round.
struct PythonAnchor<'a> {
    args: &'a BenchCacheArgs,
    threads: usize,
    model: PathBuf,
    output: String,
    input: ScratchFile,
}

/// One run of the Python anchor.
struct PythonRun {
    version: String,
    images_per_s: f64,
    threads: u64,
    batch: u64,
    summary0: Vec<f64>,
}

/// A scratch file, removed when dropped (on every exit path of the bench).
struct ScratchFile(PathBuf);

impl Drop for ScratchFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

impl<'a> PythonAnchor<'a> {
    fn new(
        args: &'a BenchCacheArgs,
        threads: usize,
        config: &BackboneConfig,
        output: &str,
        input: &[f32],
    ) -> Result<Self> {
        let path =
            std::env::temp_dir().join(format!("fingereye-bench-cache-{}.f32", std::process::id()));
        let bytes: Vec<u8> = input.iter().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(&path, bytes).with_context(|| format!("writing {}", path.display()))?;
        Ok(Self {
            args,
            threads,
            model: config.model.clone(),
            output: output.to_string(),
            input: ScratchFile(path),
        })
    }

    fn run(&self, images: usize) -> Result<PythonRun> {
        let out = std::process::Command::new(&self.args.python)
            .arg(crate::source_file("bench/backbone_ort.py"))
            .arg(&self.model)
            .arg(&self.input.0)
            .arg(images.to_string())
            .arg(self.args.batch.to_string())
            .arg(self.threads.to_string())
            .arg(&self.output)
            .stderr(std::process::Stdio::inherit())
            .output()
            .with_context(|| {
                format!(
                    "could not start {} for bench/backbone_ort.py",
                    self.args.python
                )
            })?;
        if !out.status.success() {
            let msg = String::from_utf8_lossy(&out.stderr);
            bail!(
                "bench/backbone_ort.py failed ({}): {}",
                out.status,
                msg.lines().last().unwrap_or("no message")
            );
        }
        let line = out
            .stdout
            .split(|b| *b == b'\n')
            .find(|l| l.starts_with(b"{"))
            .unwrap_or_default();
        let v: serde_json::Value =
            serde_json::from_slice(line).context("reading backbone_ort.py's JSON line")?;
        Ok(PythonRun {
            version: v["onnxruntime"].as_str().unwrap_or("?").to_string(),
            images_per_s: v["images_per_s"]
                .as_f64()
                .ok_or_else(|| anyhow!("backbone_ort.py printed no images_per_s"))?,
            threads: v["threads"].as_u64().unwrap_or(0),
            batch: v["batch"].as_u64().unwrap_or(0),
            summary0: v["summary0"]
                .as_array()
                .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
                .unwrap_or_default(),
        })
    }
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
