//! Demo section 2: wrench calibration from simulated pairs, the fitted model against the ground truth,
//! and the sensitivity analysis.

use std::path::Path;
use std::time::SystemTime;

use anyhow::{bail, Context, Result};
use fingereye_sense::wrench::simulate::{self as calibsim, CalibSimConfig};
use fingereye_sense::wrench::{
    fit, write_pairs_csv, AnalyticSensitivity, FitOptions, SensitivityInputs,
};
use indicatif::{ProgressBar, ProgressStyle};

use crate::calibration::{self, FitJson, SensitivityReport};

/// Section 2: simulated calibration pairs on the built-in ground-truth stiffness, the fit, its table
/// and plots, and the analytic vs empirical minimum detectable wrench. Returns the section's summary.
pub fn section(out: &Path, seed: u64) -> Result<serde_json::Value> {
    let cfg = CalibSimConfig {
        seed,
        ..CalibSimConfig::default()
    };
    let truth = calibsim::default_truth();
    outln!("\n2. wrench calibration");
    outln!(
        "ground-truth plate stiffness: coupled 6×6 SPD, diagonal {:.0}, {:.0}, {:.0} N/m and {:.3}, {:.3}, {:.2} N·m/rad; \
         single-axis loads to ±{:.1} mm / ±{:.2} rad own-axis deflection, {} pairs per axis, \
         load-cell noise {:.1} mN / {:.3} mN·m; every frame rendered and run through the sensing pipeline",
        truth.k[(0, 0)],
        truth.k[(1, 1)],
        truth.k[(2, 2)],
        truth.k[(3, 3)],
        truth.k[(4, 4)],
        truth.k[(5, 5)],
        cfg.max_translation_m * 1e3,
        cfg.max_rotation_rad,
        cfg.pairs_per_axis,
        cfg.force_noise_n * 1e3,
        cfg.torque_noise_nm * 1e3
    );
    let bar = ProgressBar::new((6 * cfg.pairs_per_axis) as u64);
    bar.set_style(
        ProgressStyle::with_template("rendering + sensing {bar:40} {pos}/{len} frames ({eta})")
            .context("progress bar style")?,
    );
    let sim = calibsim::simulate(&truth, &cfg, |done, _| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    let pairs = sim.calibration_pairs();
    let err = sim.deformation_rms_error();
    outln!(
        "{} frames: {} pairs ({} without a valid deformation); ΔL error RMS {:.2}/{:.2}/{:.2} µm, {:.3}/{:.3}/{:.3} mrad; \
         rendering {:.0} ms/frame",
        sim.frames,
        pairs.len(),
        sim.invalid_frames,
        err[0] * 1e6,
        err[1] * 1e6,
        err[2] * 1e6,
        err[3] * 1e3,
        err[4] * 1e3,
        err[5] * 1e3,
        sim.render_ms
    );
    let mut csv = Vec::new();
    write_pairs_csv(&mut csv, &pairs).context("encoding the pairs")?;
    std::fs::write(out.join("calibration_pairs.csv"), &csv)
        .with_context(|| format!("writing {}", out.join("calibration_pairs.csv").display()))?;
    std::fs::write(out.join("calibration_truth.toml"), truth.to_toml_string()?)
        .with_context(|| format!("writing {}", out.join("calibration_truth.toml").display()))?;

    let mut cal = fit(
        &pairs,
        &FitOptions {
            seed,
            ..FitOptions::default()
        },
    )
    .context("fitting the simulated pairs")?;
    cal.model.metadata.source = Some("calibration_pairs.csv".into());
    cal.model.metadata.source_sha256 = Some(calibration::sha256_hex(&csv));
    cal.model.metadata.software = Some(format!("fingereye {}", env!("CARGO_PKG_VERSION")));
    cal.model.metadata.created_utc = Some(crate::sense_output::utc_rfc3339(SystemTime::now()));
    std::fs::write(
        out.join("calibration_wrench.toml"),
        cal.model.to_toml_string()?,
    )
    .with_context(|| format!("writing {}", out.join("calibration_wrench.toml").display()))?;
    let k_err = calibsim::relative_frobenius_error(&cal.model.k, &truth.k);
    outln!("fit F = K·ΔL + b, 80 % of each axis's pairs, scored on the held-out 20 %:");
    out!("{}", calibration::stats_table(&cal));
    outln!(
        "fitted K vs ground truth: relative Frobenius error {:.3} % (diagonal: {})",
        100.0 * k_err,
        (0..6)
            .map(|i| format!(
                "{:+.2} %",
                100.0 * (cal.model.k[(i, i)] / truth.k[(i, i)] - 1.0)
            ))
            .collect::<Vec<_>>()
            .join(", ")
    );
    calibration::write_fit_plots(&cal, &pairs, out, "calibration")?;

    let statics = calibsim::static_deformations(&cfg, 100)?;
    let sens = SensitivityReport::new(
        AnalyticSensitivity::new(SensitivityInputs::default())?,
        Some(&statics),
        Some(&cal.model),
    )?;
    outln!("minimum detectable deformation and wrench through the fitted model (analytic: the paper's d_R 0.25 px on a 37 px tag; empirical: 3σ of ΔL over 100 static frames):");
    out!("{}", sens.table());
    outln!(
        "wrote {}/{{calibration_pairs.csv, calibration_truth.toml, calibration_wrench.toml, calibration_<fx..tz>.png, calibration_all.png}}",
        out.display()
    );
    let r2 = cal.r2_test();
    if !(r2[..3].iter().all(|&r| r >= 0.999) && r2[3..].iter().all(|&r| r >= 0.99) && k_err <= 0.02)
    {
        bail!(
            "the calibration demo is outside its bounds (R² test {r2:?}, K error {:.2} %): the sensing or the fit is broken",
            100.0 * k_err
        );
    }
    Ok(serde_json::json!({
        "config": cfg,
        "frames": sim.frames,
        "pairs": pairs.len(),
        "invalid_frames": sim.invalid_frames,
        "deformation_rms_error": err,
        "fit": FitJson::new(&cal, Some(&truth.k)),
        "sensitivity": sens.to_json(),
    }))
}
