//! Demo section 6: scripted demonstrations collected in the twin into a dataset.

use anyhow::Result;
use fingereye_episode::collect::{collect, CollectConfig};

use crate::cmd::collect::report_json;

/// Demo section 6: a small demonstration dataset (coin standing, expert, randomised, the sensing
/// pipeline and tactile maps in the loop) in the run folder, validated and summarised.
pub fn section(out: &std::path::Path, seed: u64) -> Result<serde_json::Value> {
    outln!("\n6. demonstrations (scripted expert on the twin through the episode loop: cameras rendered, sensing in the loop, recorder)");
    let task = crate::cmd::sim::task("coin")?;
    let scene = fingereye_sim::build_scene(task.as_ref(), crate::cmd::sim::hand(None)?)?;
    let mut cfg = CollectConfig::new(2, seed);
    cfg.max_tries = 6;
    cfg.tactile = true;
    cfg.sensing = true;
    let path = out.join("demos-coin.zarr");
    let report = collect(task.as_ref(), &scene, &cfg, &path, &mut |_, _| {})?;
    let validation = fingereye_data::validate(&path);
    outln!(
        "kept {} of {} tried coin episodes, {} frames; {} control steps in {:.1} s ({:.1} control steps/s with 5 policy views, 2 sensing views and the pipeline, tactile maps, zstd chunks; {} environments); validate: {}",
        report.record.kept,
        report.record.tried,
        report.record.frames,
        report.control_steps,
        report.wall_s,
        report.control_steps as f64 / report.wall_s.max(1e-9),
        cfg.envs,
        if validation.is_ok() { "ok" } else { "PROBLEMS" }
    );
    outln!("dataset: {}", path.display());
    if !validation.is_ok() || report.record.kept == 0 {
        anyhow::bail!("the demonstration dataset is not valid:\n{validation}");
    }
    Ok(report_json(&report))
}
