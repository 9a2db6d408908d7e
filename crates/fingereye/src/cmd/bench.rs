//! `fingereye bench sense`: timing, detection and corner accuracy of our modes against libapriltag.

use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};

use crate::bench::{self, BenchInput, OurMode};
use crate::cli::BenchSenseArgs;

/// Runs `fingereye bench sense`.
pub fn run(args: &BenchSenseArgs) -> Result<ExitCode> {
    let dir = match (&args.data, bench::default_data_dir()) {
        (Some(d), _) => d.clone(),
        (None, Some(d)) => d,
        (None, None) => bail!("no data folder: ../shared/data/tags does not exist here; pass --data DIR (PNG frames, camera.toml, layout.toml, gt.json)"),
    };
    let input = BenchInput::load(&dir)?;
    let n = input.frames.len() as u64;
    let method_count: u64 = if crate::anchor::AVAILABLE { 4 } else { 2 };
    outln!(
        "bench sense: {} frames of {} ({}×{}), {} repeats per frame, single thread",
        n,
        dir.display(),
        input.camera.width,
        input.camera.height,
        args.repeats
    );
    let bar = ProgressBar::new(n * method_count * u64::from(args.repeats));
    bar.set_style(
        ProgressStyle::with_template("{msg:<20} [{bar:32}] {pos}/{len} runs ({elapsed})")
            .context("progress bar template")?
            .progress_chars("=> "),
    );
    let mut methods = vec![
        bench::ours(&input, OurMode::Acquire)?,
        bench::ours(&input, OurMode::Track)?,
    ];
    let anchor_note = anchors(&input, &mut methods)?;
    let mut tick = |name: &str| {
        bar.set_message(name.to_owned());
        bar.inc(1);
    };
    let results = bench::measure(&input, methods, args.repeats, &mut tick)?;
    bar.finish_and_clear();

    let reference = match results.iter().find(|r| r.name == "libapriltag dec 2") {
        Some(r) => r.clone(),
        None => results[0].clone(),
    };
    outln!("{anchor_note}");
    outln!(
        "speed-ups (× wall, × CPU) are the medians over frames of {} time / method time on the same frame; det = detection rate of fully visible tags \
         (all frames / hard frames), bad = detections off by > 3 px or with a wrong id; rms = radial corner error \
         (px) over good detections, clean+light / hard, no bias removed; pose = median error vs truth",
        reference.name
    );
    out!("{}", bench::table(&results, &reference));
    for r in &results {
        if r.frames_in_mode != r.frames {
            outln!(
                "note: {}: {} of {} frames left the intended mode in some run",
                r.name,
                r.frames - r.frames_in_mode,
                r.frames
            );
        }
    }
    if crate::cputime::thread_cpu_ns().is_none() {
        outln!("note: thread CPU time is not available on this system; only wall time is shown");
    }
    Ok(ExitCode::SUCCESS)
}

/// Adds the libapriltag anchors when built; returns the line saying what the ratios are against.
#[cfg(feature = "apriltag")]
fn anchors<'a>(input: &'a BenchInput, methods: &mut Vec<bench::Method<'a>>) -> Result<String> {
    for dec in [2.0f32, 1.0] {
        methods.push(bench::apriltag(input, dec)?);
    }
    Ok("anchor: libapriltag (tag25h9, nthreads 1, detection only) at decimate 2 and 1; ratios against dec 2".to_owned())
}

/// Without the `apriltag` feature there is no anchor; ratios are against our acquisition mode.
#[cfg(not(feature = "apriltag"))]
fn anchors(_: &BenchInput, _: &mut Vec<bench::Method<'_>>) -> Result<String> {
    Ok("anchor: NOT BUILT (rebuild with `--features apriltag`, needs libapriltag-dev); ratios below are against our \
        acquisition mode instead"
        .to_owned())
}
