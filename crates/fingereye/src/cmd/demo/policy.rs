//! Demo section 7: a quick policy trained on the section-6 demonstrations, its attention diagnostics,
//! and its rollouts in the twin.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

/// Section 7: the FingerEye policy on section 6's demonstrations: backbone summaries of every camera
/// (EfficientNet-Lite0), the `quick` preset (GEnc+GDec) for [`POLICY_STEPS`] updates, the decoder
/// diagnostics on the validation episode, batch-1 inference through the control runtime, and the policy
/// acting in the twin through the episode loop on unseen seeds (success rate, a rollout video). Returns
/// the section's summary; fails when the training loss does not fall to half its start or a number is
/// not finite.
pub fn section(out: &Path, seed: u64) -> Result<serde_json::Value> {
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

/// Training steps of the demo's policy (the `quick` preset's schedule over this many updates).
const POLICY_STEPS: usize = 600;

/// Timed batch-1 inferences of the demo's policy (after 5 warm-ups).
const POLICY_INFER_RUNS: usize = 50;

/// Episodes of section 7's evaluation of its policy in the twin.
const POLICY_EVAL_EPISODES: usize = 4;
