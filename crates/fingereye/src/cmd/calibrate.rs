//! `fingereye calibrate fit | simulate | sensitivity`: the wrench model's calibration and sensitivity.

use std::path::Path;
use std::process::ExitCode;
use std::time::SystemTime;

use anyhow::{bail, Context, Result};
use fingereye_sense::wrench::DEFORMATION_NAMES;
use fingereye_sense::wrench::{
    fit as fit_model, read_pairs_csv, write_pairs_csv, AnalyticSensitivity, FitOptions,
    SensitivityInputs, WrenchModel,
};
use indicatif::{ProgressBar, ProgressStyle};

use crate::calibration::{self, FitJson, SensitivityReport};
use crate::cli::{CalibrateFitArgs, CalibrateSensitivityArgs, CalibrateSimulateArgs};
use crate::input_files;
use crate::sense_output::utc_rfc3339;
use crate::sense_session::Session;
use fingereye_sense::wrench::simulate::{self as calibsim, CalibSimConfig};

/// Software name and version written into model metadata.
fn software() -> String {
    format!("fingereye {}", env!("CARGO_PKG_VERSION"))
}

/// Writes a file, creating its folder.
fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// `calibrate fit`: reads the pairs, fits, writes the model and the plots, prints the table.
pub fn fit(args: &CalibrateFitArgs) -> Result<ExitCode> {
    let bytes = std::fs::read(&args.pairs)
        .with_context(|| format!("reading the pairs {}", args.pairs.display()))?;
    let pairs = read_pairs_csv(bytes.as_slice())
        .with_context(|| format!("reading the pairs {}", args.pairs.display()))?;
    let opts = FitOptions {
        test_fraction: args.test_fraction,
        seed: args.seed,
        ridge: args.ridge,
        quadratic: args.quadratic,
        min_pairs_per_axis: args.min_pairs_per_axis,
    };
    let mut cal = fit_model(&pairs, &opts).context("fitting the wrench model")?;
    let meta = &mut cal.model.metadata;
    meta.created_utc = Some(utc_rfc3339(SystemTime::now()));
    meta.software = Some(software());
    meta.source = Some(args.pairs.display().to_string());
    meta.source_sha256 = Some(calibration::sha256_hex(&bytes));
    write_file(&args.out, cal.model.to_toml_string()?.as_bytes())?;
    let truth = args
        .truth
        .as_deref()
        .map(WrenchModel::load)
        .transpose()
        .context("reading the ground-truth model")?;

    let plot_dir = match &args.plots {
        Some(d) => d.clone(),
        None => args
            .out
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .map_or_else(|| Path::new(".").to_path_buf(), Path::to_path_buf),
    };
    std::fs::create_dir_all(&plot_dir)
        .with_context(|| format!("creating {}", plot_dir.display()))?;
    let prefix = args
        .out
        .file_stem()
        .map_or_else(|| "wrench".to_owned(), |s| s.to_string_lossy().into_owned());
    let plots = calibration::write_fit_plots(&cal, &pairs, &plot_dir, &prefix)?;

    let fs = cal.model.metadata.fit.as_ref();
    {
        outln!(
            "{} pairs: {} to fit, {} held out (seed {}, {:.0} % per axis){}",
            pairs.len(),
            fs.map_or(0, |f| f.pairs_fit),
            fs.map_or(0, |f| f.pairs_test),
            args.seed,
            args.test_fraction * 100.0,
            if args.quadratic {
                ", quadratic terms"
            } else {
                ""
            }
        );
        out!("{}", calibration::stats_table(&cal));
        outln!("K:");
        out!("{}", calibration::k_table(&cal.model.k));
        outln!(
            "b: [{}] (N, N·m)",
            cal.model
                .b
                .iter()
                .map(|v| format!("{v:.3e}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        if let Some(t) = &truth {
            outln!(
                "K vs ground truth: relative Frobenius error {:.3} %",
                100.0 * calibsim::relative_frobenius_error(&cal.model.k, &t.k)
            );
        }
        outln!("wrote {}", args.out.display());
        outln!(
            "wrote {}",
            plots
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    if args.json {
        let j = FitJson::new(&cal, truth.as_ref().map(|t| &t.k));
        outln!("{}", serde_json::to_string(&j).context("encoding JSON")?);
    }
    Ok(ExitCode::SUCCESS)
}

/// `calibrate simulate`: renders the load trial, runs the pipeline, writes the pairs.
pub fn simulate(args: &CalibrateSimulateArgs) -> Result<ExitCode> {
    let truth = match &args.truth {
        Some(p) => WrenchModel::load(p).context("reading the ground-truth model")?,
        None => calibsim::default_truth(),
    };
    let cfg = CalibSimConfig {
        pairs_per_axis: args.pairs_per_axis,
        max_translation_m: args.max_translation_mm * 1e-3,
        max_rotation_rad: args.max_rotation_rad,
        force_noise_n: args.force_noise_mn * 1e-3,
        torque_noise_nm: args.torque_noise_mnm * 1e-3,
        supersample: args.supersample,
        seed: args.seed,
        ..CalibSimConfig::default()
    };
    cfg.validate()?;
    let bar = ProgressBar::new((6 * cfg.pairs_per_axis) as u64);
    bar.set_style(
        ProgressStyle::with_template("rendering + sensing {bar:40} {pos}/{len} frames ({eta})")
            .context("progress bar style")?,
    );
    let outcome = calibsim::simulate(&truth, &cfg, |done, _| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    let pairs = outcome.calibration_pairs();
    let mut buf = Vec::new();
    write_pairs_csv(&mut buf, &pairs).context("encoding the pairs")?;
    write_file(&args.out, &buf)?;
    if let Some(p) = &args.truth_out {
        write_file(p, truth.to_toml_string()?.as_bytes())?;
    }
    let err = outcome.deformation_rms_error();
    outln!(
        "{} frames ({} per axis) at plate distance {:.1} mm: {} pairs, {} frames without a valid deformation",
        outcome.frames,
        cfg.pairs_per_axis,
        outcome.distance_m * 1e3,
        pairs.len(),
        outcome.invalid_frames
    );
    outln!(
        "ΔL estimate vs truth, RMS: {}",
        (0..6)
            .map(|c| if c < 3 {
                format!("{} {:.2} µm", DEFORMATION_NAMES[c], err[c] * 1e6)
            } else {
                format!("{} {:.3} mrad", DEFORMATION_NAMES[c], err[c] * 1e3)
            })
            .collect::<Vec<_>>()
            .join(", ")
    );
    outln!(
        "time per frame (median): rendering {:.1} ms, sensing {:.2} ms",
        outcome.render_ms,
        outcome.sense_ms
    );
    outln!("wrote {}", args.out.display());
    if let Some(p) = &args.truth_out {
        outln!("wrote {}", p.display());
    }
    if args.json {
        let j = serde_json::json!({
            "pairs": pairs.len(),
            "frames": outcome.frames,
            "invalid_frames": outcome.invalid_frames,
            "distance_mm": outcome.distance_m * 1e3,
            "deformation_rms_error": err,
            "k_true": (0..6).map(|r| (0..6).map(|c| truth.k[(r, c)]).collect::<Vec<_>>()).collect::<Vec<_>>(),
        });
        outln!("{j}");
    }
    Ok(if pairs.is_empty() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// ΔL of real static frames: the first `tare` images tare the sensor, the rest are measured.
fn real_static_deformations(args: &CalibrateSensitivityArgs) -> Result<Vec<[f64; 6]>> {
    let (Some(camera), Some(layout)) = (&args.camera, &args.layout) else {
        bail!("--images needs --camera and --layout");
    };
    if args.images.len() < args.tare + 2 {
        bail!(
            "--images has {} frames; the tare takes {} and at least 2 more are needed for a standard deviation",
            args.images.len(),
            args.tare
        );
    }
    let board = input_files::load_board(layout)?;
    let mut session = Session::new(
        input_files::load_camera(camera)?,
        &board,
        input_files::load_sensor_config(args.config.as_deref())?,
    )?;
    let tare: Vec<_> = args.images[..args.tare]
        .iter()
        .map(|p| input_files::load_gray(p))
        .collect::<Result<_>>()?;
    session.tare(&tare)?;
    let mut out = Vec::new();
    for p in &args.images[args.tare..] {
        let img = input_files::load_gray(p)?;
        let r = session
            .process(&img)
            .with_context(|| format!("sensing {}", p.display()))?;
        match r.deformation.filter(|_| r.valid) {
            Some(d) => out.push(d.as_array()),
            None => tracing::warn!(file = %p.display(), "no valid deformation; left out"),
        }
    }
    if out.len() < 2 {
        bail!("only {} static frames gave a valid deformation", out.len());
    }
    Ok(out)
}

/// `calibrate sensitivity`: analytic ΔL_min, the empirical 3σ, and F_min through a model.
pub fn sensitivity(args: &CalibrateSensitivityArgs) -> Result<ExitCode> {
    let analytic = AnalyticSensitivity::new(SensitivityInputs {
        d_r_px: args.d_r_px,
        w_tag_m: args.w_tag_mm * 1e-3,
        w_img_px: args.w_img_px,
        theta_rad: args.theta_rad,
        r_px: args.r_px,
    })?;
    let model = args
        .model
        .as_deref()
        .map(WrenchModel::load)
        .transpose()
        .context("reading the wrench model")?;
    let samples = if !args.images.is_empty() {
        Some(real_static_deformations(args)?)
    } else if args.static_frames >= 2 {
        let cfg = CalibSimConfig {
            seed: args.seed,
            ..CalibSimConfig::default()
        };
        Some(calibsim::static_deformations(&cfg, args.static_frames)?)
    } else {
        None
    };
    let report = SensitivityReport::new(analytic, samples.as_deref(), model.as_ref())?;
    let i = &analytic.inputs;
    outln!(
        "analytic: d_R {} px, w_tag {} mm at w_img {} px → Δl_min {:.4} mm; θ {:.4} rad at r {} px → Δθ_min {:.4} rad",
        i.d_r_px,
        i.w_tag_m * 1e3,
        i.w_img_px,
        analytic.translation_m * 1e3,
        i.theta_rad,
        i.r_px,
        analytic.rotation_rad
    );
    if samples.is_some() && args.images.is_empty() {
        outln!("empirical: our pipeline on rendered static frames of the simulated tip camera");
    }
    out!("{}", report.table());
    if model.is_none() {
        outln!("(no --model: F_min not computed)");
    }
    if args.json {
        outln!("{}", report.to_json());
    }
    Ok(ExitCode::SUCCESS)
}
