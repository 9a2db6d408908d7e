//! `fingereye sense`: plate pose (and deformation against a tare) for images processed as a video.

use std::io::Write as _;
use std::path::Path;
use std::process::ExitCode;

use anyhow::{Context, Result};
use fingereye_sense::TrackMode;
use image::GrayImage;

use crate::cli::SenseArgs;
use crate::input_files;
use crate::sense_output::{human_line, mode_name, ErrorLine, SenseLine, Timing};
use crate::sense_session::Session;

/// Runs `fingereye sense`. Exit code 1 when some image could not be read or processed.
pub fn run(args: &SenseArgs) -> Result<ExitCode> {
    let camera = match &args.camera {
        Some(path) => input_files::load_camera(path)?,
        None => default_camera(args)?,
    };
    let board = match &args.layout {
        Some(path) => input_files::load_board(path)?,
        None => {
            eprintln!(
                "note: no --layout: the built-in FingerEye layout (fingereye layout --default)"
            );
            crate::input_files::Board::fingereye_default()?
        }
    };
    let config = input_files::load_sensor_config(args.config.as_deref())?;
    let mut session = Session::new(camera, &board, config)?;

    if !args.tare.is_empty() {
        session.begin_tare();
        let mut poses = Vec::with_capacity(args.tare.len());
        for path in &args.tare {
            let img = input_files::load_gray(path).context("tare image")?;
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
        let file = input_files::basename(path);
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
/// The camera to assume without `--camera`: the authors' index tip eye at the first image's size.
fn default_camera(args: &SenseArgs) -> Result<fingereye_sense::CameraModel> {
    let first = args
        .tare
        .first()
        .or(args.images.first())
        .context("no image given")?;
    let (width, height) = image::image_dimensions(first)
        .with_context(|| format!("reading the size of {}", first.display()))?;
    let (camera, calibrated) = fingereye_interop::reference::reference_tip_eye(width, height);
    if calibrated {
        eprintln!(
            "note: no --camera: the authors' index tip-eye calibration, scaled to {width}×{height}"
        );
    } else {
        eprintln!(
            "note: no --camera: {width}×{height} is not the tip eye's 4:3, so a nominal 120° pinhole without distortion; pass --camera for your module's calibration"
        );
    }
    camera.validate()?;
    Ok(camera)
}

fn process_one(
    session: &mut Session,
    path: &Path,
    file: &str,
) -> Result<(SenseLine, String, f64, TrackMode)> {
    let img: GrayImage = input_files::load_gray(path)?;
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
