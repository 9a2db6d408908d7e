//! `fingereye demo`: every capability in order, one file per section: 1 sensing (`sensing`, over the
//! simulated press sequence of `press`), 2 `calibration`, 3 and 4 `grasp`, 5 `cameras`, 6
//! `demonstrations`, 7 `policy`, 8 `rig`. Each section prints what it shows, leaves its pictures in the run
//! folder and returns its part of `summary.json`.

mod calibration;
mod cameras;
mod demonstrations;
mod grasp;
mod policy;
pub mod press;
mod rig;
mod sensing;

use std::path::Path;
use std::process::ExitCode;

use anyhow::{Context, Result};

use crate::cli::DemoArgs;

/// Runs `fingereye demo`: prints the run folder, a line per press frame and the summary, and writes
/// `detections.png`, `press_depth.png` and `summary.json` into the run folder. Fails when the
/// estimate is outside the sanity bounds.
pub fn run(args: &DemoArgs) -> Result<ExitCode> {
    let out = crate::sense_output::run_folder(args.out.as_deref(), "demo");
    std::fs::create_dir_all(&out)
        .with_context(|| format!("creating the run folder {}", out.display()))?;
    outln!("run folder: {}", out.display());
    // Written now and again after each later section, so a failing section still leaves the earlier ones.
    let mut json = sensing::section(&out, args.seed)?;
    json["calibration"] = calibration::section(&out, args.seed)?;
    write_summary(&out, &json)?;
    json["grasp"] = grasp::section(args.seed)?;
    write_summary(&out, &json)?;
    json["twin"] = grasp::twin_section(&out, args.seed)?;
    write_summary(&out, &json)?;
    json["cameras"] = cameras::section(&out, args.seed)?;
    write_summary(&out, &json)?;
    json["demonstrations"] = demonstrations::section(&out, args.seed)?;
    write_summary(&out, &json)?;
    json["policy"] = policy::section(&out, args.seed)?;
    write_summary(&out, &json)?;
    json["rig"] = rig::section(&out)?;
    write_summary(&out, &json)?;
    json["robustness"] = crate::cmd::robustness_bench::demo_section(&out)?;
    write_summary(&out, &json)?;
    outln!("\nwrote {}", out.join("summary.json").display());
    Ok(ExitCode::SUCCESS)
}

/// Writes `summary.json` into the run folder.
fn write_summary(out: &Path, json: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(json).context("serialising the summary")?;
    std::fs::write(out.join("summary.json"), text + "\n")
        .with_context(|| format!("writing {}", out.join("summary.json").display()))
}
