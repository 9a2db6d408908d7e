//! `fingereye sense`: plate pose (and deformation against a tare) for images processed as a video.

use std::io::Write as _;
use std::path::Path;
use std::process::ExitCode;

use anyhow::{Context, Result};
use fingereye_sense::TrackMode;
use image::GrayImage;

use crate::cli::SenseArgs;
use crate::load;
use crate::report::{human_line, mode_name, ErrorLine, SenseLine, Timing};
use crate::sensing::Session;

/// Runs `fingereye sense`. Exit code 1 when some image could not be read or processed.
pub fn run(args: &SenseArgs) -> Result<ExitCode> {
    let (Some(camera), Some(layout)) = (&args.camera, &args.layout) else {
        anyhow::bail!("--camera and --layout are required (or --live --config RIG.toml)");
    };
    let camera = load::load_camera(camera)?;
    let board = load::load_board(layout)?;
    let config = load::load_sensor_config(args.config.as_deref())?;
    let mut session = Session::new(camera, &board, config)?;

    if !args.tare.is_empty() {
        session.begin_tare();
        let mut poses = Vec::with_capacity(args.tare.len());
        for path in &args.tare {
            let img = load::load_gray(path).context("tare image")?;
            let report = session
                .process(&img)
                .with_context(|| format!("tare image {}", path.display()))?;
            match (&report.pose, report.valid) {
                (Some(p), true) => poses.push(p.camera_from_plate),
                _ => {
                    tracing::warn!(file = %path.display(), "tare image has no valid pose; left out of the tare")
                }
            }
        }
        let tare = session.finish_tare(&poses, args.tare.len())?;
        if !args.json {
            outln!("tare: {} of {} images valid", tare.valid, tare.frames);
        }
    }

    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let mut failed = 0usize;
    let mut times: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    for path in &args.images {
        let file = load::basename(path);
        match process_one(&mut session, path, &file) {
            Ok((line, text, elapsed_s, mode)) => {
                times[usize::from(mode == TrackMode::Track)].push(elapsed_s);
                let s = if args.json { line.to_json() } else { text };
                writeln!(out, "{s}").context("writing to stdout")?;
            }
            Err(err) => {
                failed += 1;
                if args.json {
                    writeln!(out, "{}", ErrorLine::new(&file, &err).to_json())
                        .context("writing to stdout")?;
                } else {
                    writeln!(out, "{file}  error: {err:#}").context("writing to stdout")?;
                }
            }
        }
    }
    if !args.json {
        for (mode, t) in [TrackMode::Acquire, TrackMode::Track].iter().zip(&times) {
            let s = Timing::from_secs(t);
            writeln!(
                out,
                "timing {:<7}: {} frames, median {:.3} ms, p95 {:.3} ms, max {:.3} ms",
                mode_name(*mode),
                s.frames,
                s.median_ms,
                s.p95_ms,
                s.max_ms
            )
            .context("writing to stdout")?;
        }
        if failed > 0 {
            writeln!(out, "{failed} of {} images failed", args.images.len())
                .context("writing to stdout")?;
        }
    }
    Ok(if failed > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// Loads and processes one image: its JSON line, its text line, the processing time (s) and mode.
fn process_one(
    session: &mut Session,
    path: &Path,
    file: &str,
) -> Result<(SenseLine, String, f64, TrackMode)> {
    let img: GrayImage = load::load_gray(path)?;
    let tared = session.is_tared();
    let report = session
        .process(&img)
        .with_context(|| format!("processing {}", path.display()))?;
    Ok((
        SenseLine::new(file, report, tared),
        human_line(file, report),
        report.elapsed.as_secs_f64(),
        report.mode,
    ))
}
