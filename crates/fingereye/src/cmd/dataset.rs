//! `fingereye dataset info | validate`: a recorded episode dataset, read-only.

use std::process::ExitCode;

use anyhow::{Context, Result};

use crate::cli::DatasetPathArgs;

/// Runs `fingereye dataset info`: the dataset's summary (it is opened read-only, so nothing on disk
/// changes, not even after a crash).
pub fn info(args: &DatasetPathArgs) -> Result<ExitCode> {
    let ds = fingereye_data::Dataset::open_read_only(&args.path)
        .with_context(|| format!("opening the dataset {}", args.path.display()))?;
    out!("{}", ds.summary());
    Ok(ExitCode::SUCCESS)
}

/// Runs `fingereye dataset validate`: every problem found, named; exit code 1 when there is one.
pub fn validate(args: &DatasetPathArgs) -> Result<ExitCode> {
    // A path that cannot be a dataset is a usage error (exit 2), not a dataset with problems (exit 1).
    let p = &args.path;
    if !p.exists() {
        anyhow::bail!("{}: no such dataset (the path does not exist)", p.display());
    }
    if !p.is_dir() {
        anyhow::bail!("{} is a file, not a dataset folder", p.display());
    }
    if !p.join("zarr.json").is_file() {
        anyhow::bail!("{} is not a dataset: it has no zarr.json", p.display());
    }
    let report = fingereye_data::validate(&args.path);
    out!("{report}");
    Ok(if report.is_ok() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
