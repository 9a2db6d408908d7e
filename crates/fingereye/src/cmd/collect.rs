//! `fingereye sim collect`: demonstrations from the scripted expert through the episode loop, with
//! every policy camera rendered (and optionally the sensing pipeline and tactile maps), into a new
//! episode dataset.

use std::process::ExitCode;

use anyhow::{Context, Result};
use fingereye_episode::collect::{collect, CollectConfig, CollectReport};
use indicatif::{ProgressBar, ProgressStyle};

use crate::cli::SimCollectArgs;

/// Runs `fingereye sim collect`.
pub fn run(args: &SimCollectArgs) -> Result<ExitCode> {
    let task = crate::cmd::sim::task(&args.task)?;
    let scene = fingereye_sim::build_scene(task.as_ref(), crate::cmd::sim::hand(None)?)?;
    let mut cfg = CollectConfig::new(args.episodes as usize, args.seed);
    cfg.max_tries = args.max_tries.unwrap_or(args.episodes * 3) as usize;
    cfg.randomize = !args.no_randomize;
    cfg.appearance = !args.no_appearance;
    cfg.augment = args.augment as usize;
    cfg.tactile = args.tactile;
    cfg.sensing = args.sensing;
    if let Some(e) = args.envs {
        cfg.envs = e as usize;
    }
    cfg.rig = crate::cmd::render::rig(args.cameras.as_deref())?;
    outln!(
        "sim collect: task {}, {} successful episodes wanted (at most {} tries), seed {}, randomisation {}, {} environment(s){}{}",
        task.name(),
        cfg.episodes,
        cfg.max_tries,
        cfg.seed,
        match (cfg.randomize, cfg.appearance) {
            (false, _) => "off",
            (true, false) => "of the reset only",
            (true, true) => "on",
        },
        cfg.envs,
        if cfg.sensing { ", sensing pipeline" } else { "" },
        if cfg.tactile { ", tactile maps" } else { "" }
    );
    let bar = ProgressBar::new(cfg.episodes as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "succeeded {pos}/{len} episodes {bar:40} {msg} ({elapsed}, eta {eta})",
        )
        .context("progress bar style")?,
    );
    let report = collect(task.as_ref(), &scene, &cfg, &args.out, &mut |tried, ok| {
        bar.set_position(ok as u64);
        bar.set_message(format!("{tried} tried"));
    })
    .with_context(|| format!("collecting into {}", args.out.display()))?;
    bar.finish_and_clear();
    print_report(&report, &args.out)?;
    let ds = fingereye_data::Dataset::open_read_only(&args.out)
        .with_context(|| format!("reopening {}", args.out.display()))?;
    outln!("{}", ds.summary());
    if args.json {
        outln!("{}", report_json(&report));
    }
    Ok(if report.record.kept < cfg.episodes {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// Prints what a collection kept and how fast it ran.
fn print_report(r: &CollectReport, out: &std::path::Path) -> Result<()> {
    outln!(
        "kept {} of {} episodes run ({} frames); {} control steps in {:.1} s ({:.1} control steps/s); {} invalid plate readings; wrote {}",
        r.record.kept,
        r.record.tried,
        r.record.frames,
        r.control_steps,
        r.wall_s,
        r.control_steps as f64 / r.wall_s.max(1e-9),
        r.record.invalid_readings,
        out.display()
    );
    Ok(())
}

/// The collection's counts and speed as the JSON that `--json` prints and the demo's report holds.
pub(crate) fn report_json(report: &CollectReport) -> serde_json::Value {
    serde_json::json!({
        "tried": report.record.tried,
        "kept": report.record.kept,
        "frames": report.record.frames,
        "invalid_readings": report.record.invalid_readings,
        "kept_seeds": report.record.kept_seeds,
        "control_steps": report.control_steps,
        "wall_s": report.wall_s,
        "control_steps_per_s": report.control_steps as f64 / report.wall_s.max(1e-9),
    })
}
