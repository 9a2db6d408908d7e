//! Reporting of wrench calibrations and sensitivity: text tables, the JSON lines of `calibrate --json`
//! and the predicted-vs-measured plots. Shared by `fingereye calibrate` and the demo.

use std::path::{Path, PathBuf};

use anyhow::Result;
use fingereye_sense::wrench::{
    empirical_delta_l_min, min_detectable_wrench, AnalyticSensitivity, Axis, Calibration,
    CalibrationPair, WrenchModel,
};
use nalgebra::Matrix6;
use plotters::style::{RGBColor, BLUE};
use serde::Serialize;
use sha2::{Digest, Sha256};

use crate::plot::{self, Series};

/// SHA-256 of bytes as lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Display scale and unit of wrench component `c` (mN, mN·m).
fn wrench_display(c: usize) -> (f64, &'static str) {
    if c < 3 {
        (1e3, "mN")
    } else {
        (1e3, "mN·m")
    }
}

/// The per-component table: R² and RMSE on the held-out and fitting pairs.
pub fn stats_table(cal: &Calibration) -> String {
    let mut s = format!(
        "{:<4} {:>10} {:>14} {:>10} {:>14}\n",
        "", "R² test", "RMSE test", "R² fit", "RMSE fit"
    );
    for (c, st) in cal.stats.iter().enumerate() {
        let (scale, unit) = wrench_display(c);
        s.push_str(&format!(
            "{:<4} {:>10.5} {:>9.3} {:<4} {:>10.5} {:>9.3} {:<4}\n",
            st.name,
            st.r2_test,
            st.rmse_test * scale,
            unit,
            st.r2_fit,
            st.rmse_fit * scale,
            unit
        ));
    }
    s
}

/// K as a table with its row and column names (SI).
pub fn k_table(k: &Matrix6<f64>) -> String {
    let cols = ["δx", "δy", "δz", "δθx", "δθy", "δθz"];
    let mut s = format!("{:<4}", "");
    for c in cols {
        s.push_str(&format!(" {c:>11}"));
    }
    s.push('\n');
    for (r, a) in Axis::ALL.iter().enumerate() {
        s.push_str(&format!("{:<4}", a.name()));
        for c in 0..6 {
            s.push_str(&format!(" {:>11.4e}", k[(r, c)]));
        }
        s.push('\n');
    }
    s.push_str("(rows fx..tz; N/m, N/rad, N·m/m, N·m/rad by block)\n");
    s
}

/// The JSON object of `calibrate fit --json` (SI): r2_test, rmse (held out), k, b, and the relative
/// Frobenius error of K when a ground truth was given.
#[derive(Serialize)]
pub struct FitJson {
    /// Held-out R², fx … τz.
    pub r2_test: [f64; 6],
    /// Held-out RMSE, N and N·m.
    pub rmse: [f64; 6],
    /// K, rows fx … τz.
    pub k: [[f64; 6]; 6],
    /// b, N and N·m.
    pub b: [f64; 6],
    /// ‖K̂ − K‖_F / ‖K‖_F against --truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub k_relative_error: Option<f64>,
}

impl FitJson {
    /// From a calibration, with an optional ground-truth K.
    pub fn new(cal: &Calibration, truth: Option<&Matrix6<f64>>) -> Self {
        let k = &cal.model.k;
        Self {
            r2_test: cal.r2_test(),
            rmse: cal.rmse_test(),
            k: std::array::from_fn(|r| std::array::from_fn(|c| k[(r, c)])),
            b: std::array::from_fn(|r| cal.model.b[r]),
            k_relative_error: truth.map(|t| (k - t).norm() / t.norm()),
        }
    }
}

/// Writes one predicted-vs-measured PNG per component into `dir`, named `<prefix>_<fx..tz>.png`, and
/// all six on one sheet as `<prefix>_all.png`; returns the paths (the sheet last).
pub fn write_fit_plots(
    cal: &Calibration,
    pairs: &[CalibrationPair],
    dir: &Path,
    prefix: &str,
) -> Result<Vec<PathBuf>> {
    let held: std::collections::HashSet<usize> = cal.held_out.iter().map(|h| h.index).collect();
    let mut paths = Vec::with_capacity(7);
    let mut images = Vec::with_capacity(6);
    for (c, axis) in Axis::ALL.iter().enumerate() {
        let (scale, unit) = wrench_display(c);
        let fit_points: Vec<(f64, f64)> = pairs
            .iter()
            .enumerate()
            .filter(|(i, _)| !held.contains(i))
            .map(|(_, p)| {
                let pred = cal.model.predict(&p.deformation);
                (p.wrench[c] * scale, pred[c] * scale)
            })
            .collect();
        let test_points: Vec<(f64, f64)> = cal
            .held_out
            .iter()
            .map(|h| (h.measured[c] * scale, h.predicted[c] * scale))
            .collect();
        let st = &cal.stats[c];
        let title = format!(
            "{}: held-out R² {:.4}, RMSE {:.3} {unit}",
            axis.name(),
            st.r2_test,
            st.rmse_test * scale
        );
        let img = plot::parity_plot(
            &title,
            &format!("{} ({unit})", axis.name()),
            &[
                Series {
                    label: "fitting pairs",
                    points: fit_points,
                    color: RGBColor(170, 170, 170),
                    markers: true,
                },
                Series {
                    label: "held-out pairs",
                    points: test_points,
                    color: BLUE,
                    markers: true,
                },
            ],
            (560, 520),
        )?;
        let path = dir.join(format!("{prefix}_{}.png", axis.name()));
        plot::save_png(&img, &path)?;
        paths.push(path);
        images.push(img);
    }
    let (w, h) = images[0].dimensions();
    let mut sheet = image::RgbImage::from_pixel(3 * w, 2 * h, image::Rgb([255, 255, 255]));
    for (i, img) in images.iter().enumerate() {
        let (x, y) = ((i % 3) as u32 * w, (i / 3) as u32 * h);
        image::imageops::overlay(&mut sheet, img, i64::from(x), i64::from(y));
    }
    let path = dir.join(format!("{prefix}_all.png"));
    plot::save_png(&sheet, &path)?;
    paths.push(path);
    Ok(paths)
}

/// The sensitivity figures, SI.
#[derive(Clone, Debug, PartialEq)]
pub struct SensitivityReport {
    /// The analytic ΔL_min and its inputs.
    pub analytic: AnalyticSensitivity,
    /// 3σ of static-frame ΔL (m, rad), with the number of frames it came from.
    pub empirical: Option<([f64; 6], usize)>,
    /// F_min from the analytic ΔL_min through the model (N, N·m).
    pub f_min_analytic: Option<[f64; 6]>,
    /// F_min from the empirical ΔL_min through the model (N, N·m).
    pub f_min_empirical: Option<[f64; 6]>,
}

impl SensitivityReport {
    /// Propagates the analytic and (if any) empirical resolution through `model` (if any).
    pub fn new(
        analytic: AnalyticSensitivity,
        static_samples: Option<&[[f64; 6]]>,
        model: Option<&WrenchModel>,
    ) -> Result<Self> {
        let empirical = static_samples.and_then(|s| empirical_delta_l_min(s).map(|e| (e, s.len())));
        let k = model.map(WrenchModel::stiffness_at_rest);
        let f_min_analytic = k
            .as_ref()
            .map(|k| min_detectable_wrench(k, &analytic.delta_l_min()))
            .transpose()?;
        let f_min_empirical = match (&k, &empirical) {
            (Some(k), Some((e, _))) => Some(min_detectable_wrench(k, e)?),
            _ => None,
        };
        Ok(Self {
            analytic,
            empirical,
            f_min_analytic,
            f_min_empirical,
        })
    }

    /// The side-by-side table (mm, rad, mN, mN·m).
    pub fn table(&self) -> String {
        let names = ["x", "y", "z", "θx", "θy", "θz"];
        let dl = self.analytic.delta_l_min();
        // Translations in mm, rotations in rad (as the paper states them); "—" where not computed.
        let dl_cell = |v: Option<f64>, c: usize| match v {
            Some(x) if c < 3 => format!("{:.5} mm ", x * 1e3),
            Some(x) => format!("{x:.6} rad"),
            None => "—".to_owned(),
        };
        let f_cell = |v: Option<f64>, c: usize| {
            let (scale, unit) = wrench_display(c);
            v.map_or_else(|| "—".to_owned(), |x| format!("{:.4} {unit:<4}", x * scale))
        };
        let mut s = format!(
            "{:<3} {:>16} {:>17} {:>16} {:>16}\n",
            "", "ΔL_min analytic", "ΔL_min 3σ static", "F_min analytic", "F_min empirical"
        );
        for c in 0..6 {
            s.push_str(&format!(
                "{:<3} {:>16} {:>17} {:>16} {:>16}\n",
                names[c],
                dl_cell(Some(dl[c]), c),
                dl_cell(self.empirical.map(|(e, _)| e[c]), c),
                f_cell(self.f_min_analytic.map(|f| f[c]), c),
                f_cell(self.f_min_empirical.map(|f| f[c]), c),
            ));
        }
        if let Some((_, n)) = self.empirical {
            s.push_str(&format!("(empirical: 3σ over {n} static frames)\n"));
        }
        s
    }

    /// The JSON object of `calibrate sensitivity --json`: mm, rad, N, N·m; null where not computed.
    pub fn to_json(&self) -> serde_json::Value {
        let dl_out = |v: [f64; 6]| -> [f64; 6] {
            std::array::from_fn(|c| if c < 3 { v[c] * 1e3 } else { v[c] })
        };
        serde_json::json!({
            "delta_l_min": dl_out(self.analytic.delta_l_min()),
            "delta_l_min_empirical": self.empirical.map(|(e, _)| dl_out(e)),
            "static_frames": self.empirical.map(|(_, n)| n),
            "f_min_analytic": self.f_min_analytic,
            "f_min_empirical": self.f_min_empirical,
        })
    }
}
