//! `fingereye sim collect`: demonstrations from the scripted expert on the twin, with rendered
//! cameras and the sensing pipeline in the loop, into a new episode dataset.

use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};

use crate::cli::SimCollectArgs;
use crate::collect::{collect, CollectConfig};

/// Runs `fingereye sim collect`.
pub fn run(args: &SimCollectArgs) -> Result<ExitCode> {
    let task = crate::cmd::sim::task(&args.task)?;
    let scene = fingereye_sim::build_scene(task.as_ref(), crate::cmd::sim::hand(None)?)?;
    let rig = crate::cmd::render::rig(args.cameras.as_deref())?;
    let cfg = CollectConfig {
        episodes: args.episodes as usize,
        max_tries: args.max_tries.unwrap_or(args.episodes * 3) as usize,
        seed: args.seed,
        randomize: !args.no_randomize,
        tactile: args.tactile,
    };
    outln!(
        "sim collect: task {}, {} successful episodes wanted (at most {} tries), seed {}, randomisation {}{}",
        task.name(),
        cfg.episodes,
        cfg.max_tries,
        cfg.seed,
        if cfg.randomize { "on" } else { "off" },
        if cfg.tactile { ", tactile maps" } else { "" }
    );
    let bar = ProgressBar::new(cfg.episodes as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "kept {pos}/{len} episodes {bar:40} {msg} ({elapsed}, eta {eta})",
        )
        .context("progress bar style")?,
    );
    let t = Instant::now();
    let report = collect(
        task.as_ref(),
        &scene,
        &rig,
        &cfg,
        &args.out,
        &|tried, kept| {
            bar.set_position(kept as u64);
            bar.set_message(format!("{tried} tried"));
        },
    )?;
    bar.finish_and_clear();
    let wall = t.elapsed().as_secs_f64();
    outln!(
        "kept {} of {} tried episodes ({} frames, {:.1} frames/s); {} invalid plate readings; wrote {}",
        report.kept,
        report.tried,
        report.frames,
        report.frames as f64 / wall,
        report.invalid_readings,
        args.out.display()
    );
    let ds = fingereye_data::Dataset::open_read_only(&args.out)
        .with_context(|| format!("reopening {}", args.out.display()))?;
    outln!("{}", ds.summary());
    if args.json {
        outln!(
            "{}",
            serde_json::to_string(&report).context("encoding the report")?
        );
    }
    Ok(if report.kept < cfg.episodes {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// Demo section 6: a small demonstration dataset (coin standing, expert, randomised) in the run
/// folder, validated and summarised.
pub fn demo_section(out: &std::path::Path, seed: u64) -> Result<serde_json::Value> {
    outln!("\n6. demonstrations (scripted expert on the twin, cameras rendered, sensing in the loop, recorder)");
    let task = crate::cmd::sim::task("coin")?;
    let scene = fingereye_sim::build_scene(task.as_ref(), crate::cmd::sim::hand(None)?)?;
    let rig = crate::cmd::render::rig(None)?;
    let cfg = CollectConfig {
        episodes: 2,
        max_tries: 6,
        seed,
        randomize: true,
        tactile: true,
    };
    let path = out.join("demos-coin.zarr");
    let t = Instant::now();
    let report = collect(task.as_ref(), &scene, &rig, &cfg, &path, &|_, _| {})?;
    let wall = t.elapsed().as_secs_f64();
    let validation = fingereye_data::validate(&path);
    outln!(
        "kept {} of {} tried coin episodes, {} frames in {:.1} s ({:.1} frames/s: 5 policy views, 2 sensing views, pipeline, tactile, zstd chunks); validate: {}",
        report.kept,
        report.tried,
        report.frames,
        wall,
        report.frames as f64 / wall,
        if validation.is_ok() { "ok" } else { "PROBLEMS" }
    );
    outln!("dataset: {}", path.display());
    if !validation.is_ok() || report.kept == 0 {
        anyhow::bail!("the demonstration dataset is not valid:\n{validation}");
    }
    serde_json::to_value(&report).context("encoding the report")
}
