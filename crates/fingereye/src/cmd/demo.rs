//! `fingereye demo`: the simulated press sequence, its table, plots and summary.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::SystemTime;

use anyhow::{bail, Context, Result};
use fingereye_sense::wrench::{
    fit, write_pairs_csv, AnalyticSensitivity, FitOptions, SensitivityInputs,
};
use indicatif::{ProgressBar, ProgressStyle};
use plotters::style::{BLUE, RED};

use crate::calibration::{self, FitJson, SensitivityReport};
use crate::cli::DemoArgs;
use crate::cmd::grasp;
use crate::demo::{self, DemoConfig, FrameResult};
use crate::plot::{self, Series};
use fingereye_sense::wrench::simulate::{self as calibsim, CalibSimConfig};

/// Runs `fingereye demo`: prints the run folder, a line per press frame and the summary, and writes
/// `detections.png`, `press_depth.png` and `summary.json` into the run folder. Fails when the
/// estimate is outside the sanity bounds.
pub fn run(args: &DemoArgs) -> Result<ExitCode> {
    let out = match &args.out {
        Some(dir) => dir.clone(),
        None => PathBuf::from("runs").join(format!(
            "demo-{}",
            crate::report::utc_stamp(SystemTime::now())
        )),
    };
    std::fs::create_dir_all(&out)
        .with_context(|| format!("creating the run folder {}", out.display()))?;
    outln!("run folder: {}", out.display());
    let cfg = DemoConfig {
        seed: args.seed,
        ..DemoConfig::default()
    };
    outln!("\n1. sensing");
    outln!(
        "simulated FingerEye plate: default 35-tag layout, 640×480 camera (fx 190 px, k1 -0.15), blur {} px, read noise {} DN; \
         tare over {} frames, then {} press frames",
        cfg.blur_px, cfg.read_noise_dn, cfg.tare_frames, cfg.press_frames
    );
    outln!(
        "{:>3}  {:>15}  {:>27}  {:>23}  {:>4}  {:<7}  {:>7}",
        "#",
        "press µm t/est",
        "shear δx,δy µm true / est",
        "tilt θx,θy mrad t / est",
        "tags",
        "mode",
        "ms"
    );
    let stdout = std::io::stdout();
    let outcome = demo::run(&cfg, |f| {
        let _ = writeln!(stdout.lock(), "{}", frame_row(f));
    })?;
    let s = &outcome.summary;
    outln!(
        "plate at {:.1} mm; tare: {} of {} frames valid; press frames valid: {} of {}",
        s.distance_mm,
        s.tare_valid,
        cfg.tare_frames,
        s.frames_valid,
        s.frames
    );
    outln!(
        "errors (median / max): press depth {:.2} / {:.2} µm, shear {:.2} / {:.2} µm, tilt {:.3} / {:.3} mrad",
        s.press_error_um.median,
        s.press_error_um.max,
        s.shear_error_um.median,
        s.shear_error_um.max,
        s.tilt_error_mrad.median,
        s.tilt_error_mrad.max
    );
    outln!(
        "time per frame (median): tracking {:.3} ms, acquisition {:.3} ms (rendering {:.1} ms, not counted)",
        s.median_track_ms, s.median_acquire_ms, s.median_render_ms
    );

    let (k, img, tags) = &outcome.picture;
    let title = format!(
        "press frame {k}: {} tags, red = top-left corner, orange = rejected",
        tags.len()
    );
    plot::save_png(
        &plot::detections_image(img, tags, &title)?,
        &out.join("detections.png"),
    )?;
    write_press_plot(&outcome.frames, &out.join("press_depth.png"))?;
    let mut json = serde_json::json!({
        "units": "summary: as named (µm, mrad, ms); frames: translation m, rotation rad (rotation vector), time ms; calibration: SI (N, N·m, m, rad) unless named",
        "summary": s,
        "frames": outcome.frames,
    });
    // Written now and again after each later section, so a failing section still leaves the earlier ones.
    write_summary(&out, &json)?;
    outln!(
        "wrote {}/{{detections.png, press_depth.png, summary.json}}",
        out.display()
    );
    demo::check_sanity(s)?;

    json["calibration"] = calibration_section(&out, args.seed)?;
    write_summary(&out, &json)?;
    json["grasp"] = grasp_section(args.seed)?;
    write_summary(&out, &json)?;
    json["twin"] = twin_section(args.seed)?;
    write_summary(&out, &json)?;
    json["cameras"] = crate::cmd::render::demo_section(&out, args.seed)?;
    write_summary(&out, &json)?;
    json["demonstrations"] = crate::cmd::collect::demo_section(&out, args.seed)?;
    write_summary(&out, &json)?;
    json["policy"] = policy_section(&out, args.seed)?;
    write_summary(&out, &json)?;
    json["rig"] = crate::cmd::hw::demo_section(&out)?;
    write_summary(&out, &json)?;
    outln!("\nwrote {}", out.join("summary.json").display());
    Ok(ExitCode::SUCCESS)
}

/// Objects of the grasp section: a firm one, the most delicate one (0.01 mm, 150 frames), the fastest.
const GRASP_OBJECTS: [&str; 3] = ["grape", "seaweed", "balloon"];

/// Section 3: the delicate-grasp controller in real time against the simulated hand, per-finger stops
/// at contact onset, then the lift. Returns the section's summary.
fn grasp_section(seed: u64) -> Result<serde_json::Value> {
    outln!("\n3. delicate grasp (simulated hand and objects, real-time 20 ms control loop)");
    outln!(
        "thumb and index close along the authors' joint-space trajectory; each stops when its own plate's press \
         depth crosses the object's onset threshold (per-finger policy), then the arm lifts 60 mm"
    );
    let presets = fingereye_sense::OnsetPresets::builtin();
    let mut runs = Vec::new();
    for name in GRASP_OBJECTS {
        let preset = presets.get(name)?;
        let run = grasp::simulate(
            preset,
            &grasp::GraspScene {
                seed,
                ..grasp::GraspScene::default()
            },
        )?;
        outln!("");
        grasp::print_run(&run)?;
        let on_time = run
            .report
            .fingers
            .iter()
            .zip(&run.crossing)
            .filter_map(|(f, c)| c.map(|c| (f.stop_frame, c)))
            .all(|(stop, c)| stop.is_some_and(|s| s.abs_diff(c) <= 1));
        if run.broken || !on_time {
            bail!(
                "grasp of {name}: a finger missed its onset by more than one frame or the object broke: the onset \
                 detector or the controller is broken"
            );
        }
        runs.push(run.to_json());
    }
    Ok(serde_json::Value::Array(runs))
}

/// Section 4: the MuJoCo digital twin: the plate springs against F/k, the delicate grasp on soft
/// and fragile objects, and an expert episode of coin standing.
fn twin_section(seed: u64) -> Result<serde_json::Value> {
    use fingereye_sense::wrench::WrenchModel;
    use fingereye_sim::{HandConfig, PlateSpring, Scene, SceneConfig};
    outln!("\n4. digital twin (MuJoCo {}: our LEAP Hand model with FingerEye plates on six virtual joints)", fingereye_sim::MUJOCO_VERSION);
    let spring = PlateSpring::from_model(&WrenchModel::reference()).map_err(anyhow::Error::msg)?;
    let scene = Scene::new(SceneConfig::new(HandConfig::new(spring.clone())))?;
    let plate = scene.plate("index")?.clone();
    let mut state = scene.model.make_data();
    scene.set_configuration(&mut state, &[0.0; 16], [0.0; 3]);
    state.step(250);
    let mut settle = Vec::new();
    for axis in 0..6 {
        let target = if axis < 3 { 0.3e-3 } else { 0.03 };
        let mut w = [0.0; 6];
        w[axis] = spring.stiffness[axis] * target;
        let rest = plate.deformation(&state).as_array();
        plate.hold_wrench(&mut state, &w, 400);
        settle.push((plate.deformation(&state).as_array()[axis] - rest[axis]) / target);
        state.step(400);
    }
    outln!(
        "index plate under a static wrench of k·(0.3 mm | 0.03 rad) per axis: settled at {} of F/k",
        settle
            .iter()
            .map(|r| format!("{:.4}", r))
            .collect::<Vec<_>>()
            .join(", ")
    );
    outln!("delicate grasp on the twin (per-finger stops at each FingerEye's onset, then a 60 mm lift):");
    let grasps =
        crate::cmd::sim::twin_grasps(&[], fingereye_control::StopPolicy::PerFinger, 0.15, seed)?;
    crate::cmd::sim::print_twin_grasps(&grasps)?;
    let coin = match fingereye_sim::tasks::by_name("coin") {
        Some(task) => {
            let scene = fingereye_sim::build_scene(task.as_ref(), HandConfig::new(spring))?;
            let mut state = scene.model.make_data();
            let r =
                fingereye_sim::run_episode(task.as_ref(), &scene, &mut state, None, seed, 0, true)?;
            outln!(
                "coin standing, expert, seed {seed}: {} after {} control steps ({:.1} s), final progress {:.2}",
                if r.success { "SUCCESS" } else { "failure" },
                r.steps,
                r.steps as f64 * fingereye_sim::task::CONTROL_DT,
                r.final_progress
            );
            serde_json::to_value(&r).context("encoding the episode")?
        }
        None => {
            outln!("coin standing: not available in this build");
            serde_json::Value::Null
        }
    };
    if settle.iter().any(|r| (r - 1.0).abs() > 0.01) || grasps.iter().any(|g| g.broken) {
        bail!(
            "the twin is outside its bounds (plate settle {settle:?} of F/k, or an object broke)"
        );
    }
    Ok(serde_json::json!({
        "plate_settle_ratio": settle,
        "grasps": grasps,
        "coin_episode": coin,
    }))
}

/// Training steps of the demo's policy (the `quick` preset's schedule over this many updates).
const POLICY_STEPS: usize = 600;

/// Timed batch-1 inferences of the demo's policy (after 5 warm-ups).
const POLICY_INFER_RUNS: usize = 50;

/// Episodes of section 7's evaluation of its policy in the twin.
const POLICY_EVAL_EPISODES: usize = 4;

/// Section 7: the FingerEye policy on section 6's demonstrations: backbone summaries of every camera
/// (EfficientNet-Lite0), the `quick` preset (GEnc+GDec) for [`POLICY_STEPS`] updates, the decoder
/// diagnostics on the validation episode, batch-1 inference through the control runtime, and the policy
/// acting in the twin through the episode loop on unseen seeds (success rate, a rollout video). Returns
/// the section's summary; fails when the training loss does not fall to half its start or a number is
/// not finite.
fn policy_section(out: &Path, seed: u64) -> Result<serde_json::Value> {
    use fingereye_backbone::cache::{cache_summaries, CacheOptions};
    use fingereye_backbone::{Backbone, OnnxBackbone};
    use fingereye_policy::burn::tensor::Device;
    use fingereye_policy::data::observation_at;
    use fingereye_policy::runtime::{LatencyStats, PolicyRuntime};

    outln!("\n7. policy (the `quick` preset of the FingerEye policy on the section-6 demonstrations, burn-flex CPU)");
    let ds_path = out.join("demos-coin.zarr");
    let backbone = OnnxBackbone::default_model().context("loading the default backbone")?;
    let t = std::time::Instant::now();
    let reports = {
        let ds = fingereye_data::Dataset::open(&ds_path)
            .with_context(|| format!("opening {}", ds_path.display()))?;
        cache_summaries(&ds, &backbone, &CacheOptions::default(), &mut |_| {})
            .with_context(|| format!("caching summaries in {}", ds_path.display()))?
    };
    let cache_s = t.elapsed().as_secs_f64();
    let images: u64 = reports.iter().map(|r| r.rows_computed).sum();
    outln!(
        "summaries: {} cameras, {images} images through {} ({}-d) in {:.1} s",
        reports.len(),
        backbone
            .model_path()
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        backbone.summary_dim(),
        cache_s
    );

    let run_dir = out.join("policy");
    let trained = crate::cmd::train::train(&fingereye_policy::run::RunSpec {
        source: Some(fingereye_policy::run::ConfigSource::Preset("quick".into())),
        steps: Some(POLICY_STEPS),
        ..fingereye_policy::run::RunSpec::new(&ds_path, &run_dir)
    })?;
    std::fs::copy(&trained.loss_png, out.join("loss.png"))
        .with_context(|| format!("copying the loss curve into {}", out.display()))?;
    let diag = crate::cmd::diagnose::diagnostics(&crate::cmd::diagnose::DiagnoseArgs {
        checkpoint: run_dir.clone(),
        dataset: ds_path.clone(),
        max_samples: 1024,
        json: false,
        device: "flex".into(),
    })?;

    let device = Device::flex();
    let mut rt = PolicyRuntime::load(&run_dir, &device)
        .with_context(|| format!("loading {} for inference", run_dir.display()))?;
    let ds = fingereye_data::Dataset::open_read_only(&ds_path)
        .with_context(|| format!("opening {}", ds_path.display()))?;
    let obs = observation_at(&ds, rt.config(), 0, 0)?;
    let mut lat = Vec::with_capacity(POLICY_INFER_RUNS);
    let mut chunk = Vec::new();
    for i in 0..POLICY_INFER_RUNS + 5 {
        let t = std::time::Instant::now();
        chunk = rt.predict(&obs)?;
        if i >= 5 {
            lat.push(t.elapsed().as_secs_f64());
        }
    }
    let lat = LatencyStats::of(&lat);
    let first_action = chunk.first().cloned().unwrap_or_default();
    outln!(
        "batch-1 inference (normalise, forward, de-normalise; T_p {} actions of {}, T_a {} executed): median {:.2} ms, p90 {:.2} ms over {} runs",
        rt.config().model.horizon,
        rt.config().model.action_dim,
        rt.config().model.n_action_steps,
        lat.median_s * 1e3,
        lat.p90_s * 1e3,
        lat.count
    );
    if let (Some(v), Some(b)) = (trained.run.final_val, trained.run.val_baseline) {
        if v >= b {
            outln!(
                "note: validation loss {v:.4} ≥ {b:.4} of predicting the mean: {} training episode(s) are memorised, not \
                 generalised from (the demo shows the pipeline; `sim collect --episodes 50` makes a dataset to learn from)",
                trained.run.train_episodes
            );
        }
    }

    // The trained policy acting in the twin: unseen seeds, every observation built as at collection.
    let task = crate::cmd::sim::task("coin")?;
    let scene = fingereye_sim::build_scene(task.as_ref(), crate::cmd::sim::hand(None)?)?;
    let video_dir = out.join("rollout");
    let eval = crate::cmd::eval::evaluate(crate::cmd::eval::EvalPlan {
        episodes: Some(POLICY_EVAL_EPISODES),
        video: Some((video_dir.clone(), 1)),
        ..crate::cmd::eval::EvalPlan::new(
            task.as_ref(),
            &scene,
            crate::cmd::eval::Actor::Checkpoint(run_dir.clone()),
            seed.wrapping_add(1),
            fingereye_episode::twin::TwinConfig::new(2),
        )
    })?;
    let es = &eval.summary;
    outln!(
        "in the twin (sim eval, {} unseen coin episodes, 2 environments): {}/{} successes ({:.0} %, 95 % CI {:.0}–{:.0} %); \
         {} control steps in {:.1} s ({:.1} steps/s), replanning {:.1} ms on average{}",
        es.episodes,
        es.successes,
        es.episodes,
        100.0 * es.success_rate,
        100.0 * es.ci95[0],
        100.0 * es.ci95[1],
        es.control_steps,
        es.wall_s,
        es.control_steps as f64 / es.wall_s.max(1e-9),
        es.mean_replan_latency_s * 1e3,
        if es.successes == 0 {
            " (two demonstrations and 600 updates are far from the paper's 50 and 500 epochs: the loop runs, the policy has not learnt the task)"
        } else {
            ""
        }
    );
    // One frame of the rollout video, halfway through, as a picture in the run folder.
    let episode_dir = video_dir.join("coin-episode000");
    let mut frames: Vec<PathBuf> = std::fs::read_dir(&episode_dir)
        .with_context(|| format!("reading {}", episode_dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    frames.sort();
    let frame = frames
        .get(frames.len() / 2)
        .context("the rollout video has no frames")?;
    std::fs::copy(frame, out.join("rollout.png"))
        .with_context(|| format!("copying {} into the run folder", frame.display()))?;
    outln!(
        "wrote {}/{{loss.png, policy/, rollout.png, rollout/}}",
        out.display()
    );

    let window = (trained.run.history.len() / 10).max(1);
    let mean = |h: &[fingereye_policy::train::LossPoint]| {
        h.iter().map(|p| f64::from(p.train)).sum::<f64>() / h.len().max(1) as f64
    };
    let start = mean(&trained.run.history[..window.min(trained.run.history.len())]);
    let end = mean(&trained.run.history[trained.run.history.len().saturating_sub(window)..]);
    let finite_diag = diag
        .group
        .as_ref()
        .map(|g| g.share.iter().all(|v| v.is_finite()))
        .into_iter()
        .chain(
            diag.flat
                .as_ref()
                .map(|f| f.mass.iter().all(|v| v.is_finite())),
        )
        .all(|ok| ok);
    let finite_chunk =
        chunk.len() == rt.config().model.horizon && chunk.iter().flatten().all(|v| v.is_finite());
    let json = serde_json::json!({
        "variant": trained.run.config.model.variant_name(),
        "params": trained.run.config.param_count(),
        "cache": { "images": images, "seconds": cache_s, "backbone_sha256": backbone.id() },
        "steps": trained.run.steps,
        "train_seconds": trained.run.train_s,
        "train_loss_start": start,
        "train_loss_end": end,
        "final_train_loss": trained.run.final_train,
        "final_val_loss": trained.run.final_val,
        "val_baseline_loss": trained.run.val_baseline,
        "diagnostics": diag,
        "inference": lat,
        "first_action_rad": first_action,
        "twin": es,
    });
    let ok = end.is_finite()
        && es.episodes == POLICY_EVAL_EPISODES
        && es.success_rate.is_finite()
        && end < 0.5 * start
        && trained.run.final_val.is_none_or(|v| v.is_finite())
        && finite_diag
        && finite_chunk;
    if !ok {
        bail!(
            "the policy demo is outside its bounds (train loss {start:.4} -> {end:.4} over the first/last tenth, \
             validation {:?}, finite diagnostics {finite_diag}, finite action chunk {finite_chunk}): training or \
             inference is broken",
            trained.run.final_val
        );
    }
    Ok(json)
}

/// Writes `summary.json` into the run folder.
fn write_summary(out: &Path, json: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(json).context("serialising the summary")?;
    std::fs::write(out.join("summary.json"), text + "\n")
        .with_context(|| format!("writing {}", out.join("summary.json").display()))
}

/// Section 2: simulated calibration pairs on the built-in ground-truth stiffness, the fit, its table
/// and plots, and the analytic vs empirical minimum detectable wrench. Returns the section's summary.
fn calibration_section(out: &Path, seed: u64) -> Result<serde_json::Value> {
    let cfg = CalibSimConfig {
        seed,
        ..CalibSimConfig::default()
    };
    let truth = calibsim::default_truth();
    outln!("\n2. wrench calibration");
    outln!(
        "ground-truth plate stiffness: coupled 6×6 SPD, diagonal {:.0}, {:.0}, {:.0} N/m and {:.3}, {:.3}, {:.2} N·m/rad; \
         single-axis loads to ±{:.1} mm / ±{:.2} rad own-axis deflection, {} pairs per axis, \
         load-cell noise {:.1} mN / {:.3} mN·m; every frame rendered and run through the sensing pipeline",
        truth.k[(0, 0)],
        truth.k[(1, 1)],
        truth.k[(2, 2)],
        truth.k[(3, 3)],
        truth.k[(4, 4)],
        truth.k[(5, 5)],
        cfg.max_translation_m * 1e3,
        cfg.max_rotation_rad,
        cfg.pairs_per_axis,
        cfg.force_noise_n * 1e3,
        cfg.torque_noise_nm * 1e3
    );
    let bar = ProgressBar::new((6 * cfg.pairs_per_axis) as u64);
    bar.set_style(
        ProgressStyle::with_template("rendering + sensing {bar:40} {pos}/{len} frames ({eta})")
            .context("progress bar style")?,
    );
    let sim = calibsim::simulate(&truth, &cfg, |done, _| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    let pairs = sim.calibration_pairs();
    let err = sim.deformation_rms_error();
    outln!(
        "{} frames: {} pairs ({} without a valid deformation); ΔL error RMS {:.2}/{:.2}/{:.2} µm, {:.3}/{:.3}/{:.3} mrad; \
         rendering {:.0} ms/frame",
        sim.frames,
        pairs.len(),
        sim.invalid_frames,
        err[0] * 1e6,
        err[1] * 1e6,
        err[2] * 1e6,
        err[3] * 1e3,
        err[4] * 1e3,
        err[5] * 1e3,
        sim.render_ms
    );
    let mut csv = Vec::new();
    write_pairs_csv(&mut csv, &pairs).context("encoding the pairs")?;
    std::fs::write(out.join("calibration_pairs.csv"), &csv)
        .with_context(|| format!("writing {}", out.join("calibration_pairs.csv").display()))?;
    std::fs::write(out.join("calibration_truth.toml"), truth.to_toml_string()?)
        .with_context(|| format!("writing {}", out.join("calibration_truth.toml").display()))?;

    let mut cal = fit(
        &pairs,
        &FitOptions {
            seed,
            ..FitOptions::default()
        },
    )
    .context("fitting the simulated pairs")?;
    cal.model.metadata.source = Some("calibration_pairs.csv".into());
    cal.model.metadata.source_sha256 = Some(calibration::sha256_hex(&csv));
    cal.model.metadata.software = Some(format!("fingereye {}", env!("CARGO_PKG_VERSION")));
    cal.model.metadata.created_utc = Some(crate::report::utc_rfc3339(SystemTime::now()));
    std::fs::write(
        out.join("calibration_wrench.toml"),
        cal.model.to_toml_string()?,
    )
    .with_context(|| format!("writing {}", out.join("calibration_wrench.toml").display()))?;
    let k_err = calibsim::relative_frobenius_error(&cal.model.k, &truth.k);
    outln!("fit F = K·ΔL + b, 80 % of each axis's pairs, scored on the held-out 20 %:");
    out!("{}", calibration::stats_table(&cal));
    outln!(
        "fitted K vs ground truth: relative Frobenius error {:.3} % (diagonal: {})",
        100.0 * k_err,
        (0..6)
            .map(|i| format!(
                "{:+.2} %",
                100.0 * (cal.model.k[(i, i)] / truth.k[(i, i)] - 1.0)
            ))
            .collect::<Vec<_>>()
            .join(", ")
    );
    calibration::write_fit_plots(&cal, &pairs, out, "calibration")?;

    let statics = calibsim::static_deformations(&cfg, 100)?;
    let sens = SensitivityReport::new(
        AnalyticSensitivity::new(SensitivityInputs::default())?,
        Some(&statics),
        Some(&cal.model),
    )?;
    outln!("minimum detectable deformation and wrench through the fitted model (analytic: the paper's d_R 0.25 px on a 37 px tag; empirical: 3σ of ΔL over 100 static frames):");
    out!("{}", sens.table());
    outln!(
        "wrote {}/{{calibration_pairs.csv, calibration_truth.toml, calibration_wrench.toml, calibration_<fx..tz>.png, calibration_all.png}}",
        out.display()
    );
    let r2 = cal.r2_test();
    if !(r2[..3].iter().all(|&r| r >= 0.999) && r2[3..].iter().all(|&r| r >= 0.99) && k_err <= 0.02)
    {
        bail!(
            "the calibration demo is outside its bounds (R² test {r2:?}, K error {:.2} %): the sensing or the fit is broken",
            100.0 * k_err
        );
    }
    Ok(serde_json::json!({
        "config": cfg,
        "frames": sim.frames,
        "pairs": pairs.len(),
        "invalid_frames": sim.invalid_frames,
        "deformation_rms_error": err,
        "fit": FitJson::new(&cal, Some(&truth.k)),
        "sensitivity": sens.to_json(),
    }))
}

/// One table row: true vs estimated press, shear and tilt, tags used/found, mode, time.
fn frame_row(f: &FrameResult) -> String {
    let t = &f.truth;
    let (pe, sx, sy, rx, ry) = match &f.estimate {
        Some(e) => (
            format!("{:7.1}", e.press_depth() * 1e6),
            format!("{:+6.1}", e.translation[0] * 1e6),
            format!("{:+6.1}", e.translation[1] * 1e6),
            format!("{:+5.2}", e.rotation[0] * 1e3),
            format!("{:+5.2}", e.rotation[1] * 1e3),
        ),
        None => (
            "    n/a".into(),
            "   n/a".into(),
            "   n/a".into(),
            "  n/a".into(),
            "  n/a".into(),
        ),
    };
    let mut row = format!(
        "{:>3}  {:6.1} {pe}  {:+6.1},{:+6.1} / {sx},{sy}  {:+5.2},{:+5.2} / {rx},{ry}  {:>2}/{:<2} {:<7}  {:7.3}",
        f.index,
        t.press_depth() * 1e6,
        t.translation[0] * 1e6,
        t.translation[1] * 1e6,
        t.rotation[0] * 1e3,
        t.rotation[1] * 1e3,
        f.tags_used,
        f.tags_found,
        f.mode,
        f.time_ms
    );
    if f.occluded {
        row.push_str("  (contact blob)");
    }
    if let Some(reason) = &f.invalid_reason {
        row.push_str(&format!("  INVALID: {reason}"));
    }
    row
}

/// The press-depth plot: true and estimated press depth (µm) over the press frame index.
fn write_press_plot(frames: &[FrameResult], path: &Path) -> Result<()> {
    let truth: Vec<(f64, f64)> = frames
        .iter()
        .map(|f| (f.index as f64, f.truth.press_depth() * 1e6))
        .collect();
    let est: Vec<(f64, f64)> = frames
        .iter()
        .map(|f| {
            (
                f.index as f64,
                f.estimate.map_or(f64::NAN, |e| e.press_depth() * 1e6),
            )
        })
        .collect();
    let img = plot::line_plot(
        "Press depth: estimated vs true",
        "press frame",
        "press depth (µm)",
        &[
            Series {
                label: "true",
                points: truth,
                color: BLUE,
                markers: false,
            },
            Series {
                label: "estimated",
                points: est,
                color: RED,
                markers: true,
            },
        ],
        (900, 560),
    )?;
    plot::save_png(&img, path)
}
