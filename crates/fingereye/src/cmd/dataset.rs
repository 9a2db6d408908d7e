//! `fingereye dataset info | validate | recover`: a recorded episode dataset (read-only but for
//! `recover`).

use std::process::ExitCode;

use anyhow::{Context, Result};

use crate::cli::{DatasetPathArgs, DatasetRecoverArgs};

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

/// Runs `fingereye dataset recover`: opens the dataset for writing, which commits (or with `--discard`
/// drops) an episode left open by a recorder that died, and says what it did.
pub fn recover(args: &DatasetRecoverArgs) -> Result<ExitCode> {
    let p = &args.path;
    if !p.join("zarr.json").is_file() {
        anyhow::bail!("{} is not a dataset (no zarr.json)", p.display());
    }
    let policy = if args.discard {
        fingereye_data::OpenEpisode::Discard
    } else {
        fingereye_data::OpenEpisode::Recover
    };
    let ds = fingereye_data::Dataset::open_with(p, policy)
        .with_context(|| format!("opening the dataset {} for writing", p.display()))?;
    let r = ds.recovery();
    if r.is_clean() {
        outln!(
            "{}: nothing to recover (no episode was left open)",
            p.display()
        );
    } else {
        outln!("{}: {}", p.display(), fingereye_data::describe_recovery(r));
    }
    outln!(
        "{} episodes, {} frames committed",
        ds.num_episodes(),
        ds.num_frames()
    );
    Ok(ExitCode::SUCCESS)
}
