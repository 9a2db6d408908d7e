//! `fingereye demo`: the simulated press sequence, its table, plots and summary.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result};
use plotters::style::{BLUE, RED};

use crate::cli::DemoArgs;
use crate::demo::{self, DemoConfig, FrameResult};
use crate::plot::{self, Series};

/// Runs `fingereye demo`: prints the run folder, a line per press frame and the summary, and writes
/// `detections.png`, `press_depth.png` and `summary.json` into the run folder. Fails when the
/// estimate is outside the sanity bounds.
pub fn run(args: &DemoArgs) -> Result<ExitCode> {
    let out = match &args.out {
        Some(dir) => dir.clone(),
        None => PathBuf::from("runs").join(format!("demo-{}", utc_stamp(SystemTime::now()))),
    };
    std::fs::create_dir_all(&out)
        .with_context(|| format!("creating the run folder {}", out.display()))?;
    outln!("run folder: {}", out.display());
    let cfg = DemoConfig {
        seed: args.seed,
        ..DemoConfig::default()
    };
    outln!("\n1. sensing");
    outln!(
        "simulated FingerEye plate: default 35-tag layout, 640×480 camera (fx 190 px, k1 -0.15), blur {} px, read noise {} DN; \
         tare over {} frames, then {} press frames",
        cfg.blur_px, cfg.read_noise_dn, cfg.tare_frames, cfg.press_frames
    );
    outln!(
        "{:>3}  {:>15}  {:>27}  {:>23}  {:>4}  {:<7}  {:>7}",
        "#",
        "press µm t/est",
        "shear δx,δy µm true / est",
        "tilt θx,θy mrad t / est",
        "tags",
        "mode",
        "ms"
    );
    let stdout = std::io::stdout();
    let outcome = demo::run(&cfg, |f| {
        let _ = writeln!(stdout.lock(), "{}", frame_row(f));
    })?;
    let s = &outcome.summary;
    outln!(
        "plate at {:.1} mm; tare: {} of {} frames valid; press frames valid: {} of {}",
        s.distance_mm,
        s.tare_valid,
        cfg.tare_frames,
        s.frames_valid,
        s.frames
    );
    outln!(
        "errors (median / max): press depth {:.2} / {:.2} µm, shear {:.2} / {:.2} µm, tilt {:.3} / {:.3} mrad",
        s.press_error_um.median,
        s.press_error_um.max,
        s.shear_error_um.median,
        s.shear_error_um.max,
        s.tilt_error_mrad.median,
        s.tilt_error_mrad.max
    );
    outln!(
        "time per frame (median): tracking {:.3} ms, acquisition {:.3} ms (rendering {:.1} ms, not counted)",
        s.median_track_ms, s.median_acquire_ms, s.median_render_ms
    );

    let (k, img, tags) = &outcome.picture;
    let title = format!(
        "press frame {k}: {} tags, red = top-left corner, orange = rejected",
        tags.len()
    );
    plot::save_png(
        &plot::detections_image(img, tags, &title)?,
        &out.join("detections.png"),
    )?;
    write_press_plot(&outcome.frames, &out.join("press_depth.png"))?;
    let json = serde_json::json!({
        "units": "summary: as named (µm, mrad, ms); frames: translation m, rotation rad (rotation vector), time ms",
        "summary": s,
        "frames": outcome.frames,
    });
    let text = serde_json::to_string_pretty(&json).context("serialising the summary")?;
    std::fs::write(out.join("summary.json"), text + "\n")
        .with_context(|| format!("writing {}", out.join("summary.json").display()))?;
    outln!(
        "wrote {}/{{detections.png, press_depth.png, summary.json}}",
        out.display()
    );
    demo::check_sanity(s)?;
    Ok(ExitCode::SUCCESS)
}

/// One table row: true vs estimated press, shear and tilt, tags used/found, mode, time.
fn frame_row(f: &FrameResult) -> String {
    let t = &f.truth;
    let (pe, sx, sy, rx, ry) = match &f.estimate {
        Some(e) => (
            format!("{:7.1}", e.press_depth() * 1e6),
            format!("{:+6.1}", e.translation[0] * 1e6),
            format!("{:+6.1}", e.translation[1] * 1e6),
            format!("{:+5.2}", e.rotation[0] * 1e3),
            format!("{:+5.2}", e.rotation[1] * 1e3),
        ),
        None => (
            "    n/a".into(),
            "   n/a".into(),
            "   n/a".into(),
            "  n/a".into(),
            "  n/a".into(),
        ),
    };
    let mut row = format!(
        "{:>3}  {:6.1} {pe}  {:+6.1},{:+6.1} / {sx},{sy}  {:+5.2},{:+5.2} / {rx},{ry}  {:>2}/{:<2} {:<7}  {:7.3}",
        f.index,
        t.press_depth() * 1e6,
        t.translation[0] * 1e6,
        t.translation[1] * 1e6,
        t.rotation[0] * 1e3,
        t.rotation[1] * 1e3,
        f.tags_used,
        f.tags_found,
        f.mode,
        f.time_ms
    );
    if f.occluded {
        row.push_str("  (contact blob)");
    }
    if let Some(reason) = &f.invalid_reason {
        row.push_str(&format!("  INVALID: {reason}"));
    }
    row
}

/// The press-depth plot: true and estimated press depth (µm) over the press frame index.
fn write_press_plot(frames: &[FrameResult], path: &Path) -> Result<()> {
    let truth: Vec<(f64, f64)> = frames
        .iter()
        .map(|f| (f.index as f64, f.truth.press_depth() * 1e6))
        .collect();
    let est: Vec<(f64, f64)> = frames
        .iter()
        .map(|f| {
            (
                f.index as f64,
                f.estimate.map_or(f64::NAN, |e| e.press_depth() * 1e6),
            )
        })
        .collect();
    let img = plot::line_plot(
        "Press depth: estimated vs true",
        "press frame",
        "press depth (µm)",
        &[
            Series {
                label: "true",
                points: truth,
                color: BLUE,
                markers: false,
            },
            Series {
                label: "estimated",
                points: est,
                color: RED,
                markers: true,
            },
        ],
        (900, 560),
    )?;
    plot::save_png(&img, path)
}

/// `YYYYmmdd-HHMMSS` of a time, in UTC.
pub fn utc_stamp(t: SystemTime) -> String {
    let secs = t.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (Howard Hinnant's days_from_civil, inverted).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn utc_stamps_of_known_instants() {
        assert_eq!(utc_stamp(UNIX_EPOCH), "19700101-000000");
        // 2024-02-29 12:34:56 UTC
        assert_eq!(
            utc_stamp(UNIX_EPOCH + Duration::from_secs(1_709_210_096)),
            "20240229-123456"
        );
    }
}
