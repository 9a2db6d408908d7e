//! What `fingereye sense` prints (one JSON object per image per line with `--json`, or one human-readable
//! line per image), the timing summary, and the median, quantile and UTC-stamp helpers the reports share.
//!
//! JSON line format (one line per image; see the README):
//! ```json
//! {"file": "f000_clean.png", "tags": [{"id": 3, "corners": [[u,v],[u,v],[u,v],[u,v]], "used": true}],
//!  "pose": {"rvec": [0,0,0], "tvec_mm": [0,0,19.0]}, "reproj_rms_px": 0.2, "tags_used": 33,
//!  "valid": true, "time_us": 420, "deformation": {"t_mm": [0,0,0], "rot_rad": [0,0,0]},
//!  "mode": "track", "invalid_reason": null}
//! ```
//! `pose` is `camera_from_plate` (X_cam = R(rvec)·X_plate + tvec, mm); corners are in the tag's local
//! order TL, TR, BR, BL and the OpenCV pixel convention. `deformation` appears only when a tare was
//! given (null on invalid frames). A file that could not be read or processed gives
//! `{"file": ..., "error": "...", "valid": false}`.

use std::fmt::Write as _;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use fingereye_sense::{Deformation, FrameReport, TrackMode};
use nalgebra::Isometry3;
use serde::Serialize;

/// One tag of a [`SenseLine`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TagJson {
    /// Tag id.
    pub id: u32,
    /// Corners, pixels (OpenCV convention), tag-local order TL, TR, BR, BL.
    pub corners: [[f64; 2]; 4],
    /// Whether the pooled pose kept this tag.
    pub used: bool,
}

/// The plate pose of a [`SenseLine`]: X_cam = R(rvec)·X_plate + tvec.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PoseJson {
    /// Rotation vector of `camera_from_plate` (axis × angle, rad).
    pub rvec: [f64; 3],
    /// Translation of `camera_from_plate`, mm.
    pub tvec_mm: [f64; 3],
}

impl PoseJson {
    /// The JSON form of a pose in metres.
    pub fn from_isometry(camera_from_plate: &Isometry3<f64>) -> Self {
        let r = camera_from_plate.rotation.scaled_axis();
        let t = camera_from_plate.translation.vector * 1000.0;
        Self {
            rvec: [r.x, r.y, r.z],
            tvec_mm: [t.x, t.y, t.z],
        }
    }
}

/// The deformation ΔL of a [`SenseLine`], in the tared reference plate frame.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DeformationJson {
    /// Translation [δx, δy, δz], mm (press depth = −δz).
    pub t_mm: [f64; 3],
    /// Rotation vector [δθx, δθy, δθz], rad.
    pub rot_rad: [f64; 3],
}

impl From<&Deformation> for DeformationJson {
    fn from(d: &Deformation) -> Self {
        let t = d.translation * 1000.0;
        let r = d.rotation;
        Self {
            t_mm: [t.x, t.y, t.z],
            rot_rad: [r.x, r.y, r.z],
        }
    }
}

/// One image's line of `fingereye sense --json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SenseLine {
    /// The image's file name (basename).
    pub file: String,
    /// Tags found, with corners.
    pub tags: Vec<TagJson>,
    /// Pooled plate pose; null when none could be computed.
    pub pose: Option<PoseJson>,
    /// RMS reprojection error of the used corners, px; null without a pose.
    pub reproj_rms_px: Option<f64>,
    /// Tags used by the pose.
    pub tags_used: usize,
    /// 1σ of the pose from its covariance (translation µm, rotation mrad); null without a pose.
    pub pose_sigma: Option<PoseSigmaJson>,
    /// Whether the pose passed the quality gate.
    pub valid: bool,
    /// Processing time of the frame (not counting image decoding), µs.
    pub time_us: u64,
    /// ΔL against the tare; the key is absent when no tare was given, null on an invalid frame.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub deformation: Option<Option<DeformationJson>>,
    /// "acquire" (full-frame detection) or "track" (from the previous pose).
    pub mode: &'static str,
    /// Why the frame is invalid; null when valid.
    pub invalid_reason: Option<String>,
}

/// 1σ uncertainty of a pose from its covariance σ²(JᵀJ)⁻¹.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PoseSigmaJson {
    /// Translation σ per axis, µm.
    pub t_um: [f64; 3],
    /// Rotation σ per axis (rotation-vector perturbation), mrad.
    pub r_mrad: [f64; 3],
}

/// The line for an image that could not be read or processed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ErrorLine {
    /// The image's file name (basename).
    pub file: String,
    /// What went wrong.
    pub error: String,
    /// Always false.
    pub valid: bool,
}

/// The JSON name of a tracking mode.
pub fn mode_name(mode: TrackMode) -> &'static str {
    match mode {
        TrackMode::Acquire => "acquire",
        TrackMode::Track => "track",
    }
}

impl SenseLine {
    /// Builds the line of one processed frame; `tared` says whether the deformation key is written.
    pub fn new(file: &str, report: &FrameReport, tared: bool) -> Self {
        Self {
            file: file.to_owned(),
            tags: report
                .tags
                .iter()
                .map(|t| TagJson {
                    id: t.id,
                    corners: t.corners.map(|c| [c.x, c.y]),
                    used: t.used,
                })
                .collect(),
            pose: report
                .pose
                .as_ref()
                .map(|p| PoseJson::from_isometry(&p.camera_from_plate)),
            reproj_rms_px: report.pose.as_ref().map(|p| p.rms_px),
            tags_used: report.pose.as_ref().map_or(0, |p| p.tags_used),
            pose_sigma: report.pose.as_ref().map(|p| {
                let (r, t) = p.sigma();
                PoseSigmaJson {
                    t_um: [t.x * 1e6, t.y * 1e6, t.z * 1e6],
                    r_mrad: [r.x * 1e3, r.y * 1e3, r.z * 1e3],
                }
            }),
            valid: report.valid,
            time_us: duration_us(report.elapsed),
            deformation: tared.then(|| report.deformation.as_ref().map(DeformationJson::from)),
            mode: mode_name(report.mode),
            invalid_reason: report.invalid_reason.as_ref().map(|r| r.to_string()),
        }
    }

    /// The compact one-line JSON text.
    pub fn to_json(&self) -> String {
        // Serialising these plain structs cannot fail (no maps with non-string keys).
        serde_json::to_string(self).unwrap_or_else(|e| {
            format!(
                "{{\"file\":{:?},\"error\":{:?},\"valid\":false}}",
                self.file,
                e.to_string()
            )
        })
    }
}

impl ErrorLine {
    /// The line for `file` with the error chain of `err`.
    pub fn new(file: &str, err: &anyhow::Error) -> Self {
        Self {
            file: file.to_owned(),
            error: format!("{err:#}"),
            valid: false,
        }
    }

    /// The compact one-line JSON text.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self)
            .unwrap_or_else(|_| format!("{{\"file\":{:?},\"valid\":false}}", self.file))
    }
}

/// A duration in whole microseconds (saturating).
pub fn duration_us(d: Duration) -> u64 {
    u64::try_from(d.as_micros()).unwrap_or(u64::MAX)
}

/// The human-readable line of one processed frame: file, mode, tags found/used, RMS, pose in mm and
/// mrad, press depth in µm when tared, time.
pub fn human_line(file: &str, report: &FrameReport) -> String {
    let mut s = String::new();
    let used = report.pose.as_ref().map_or(0, |p| p.tags_used);
    let _ = write!(
        s,
        "{file}  {:<7}  tags {:>2}/{:<2}",
        mode_name(report.mode),
        report.tags.len(),
        used
    );
    match &report.pose {
        Some(p) => {
            let t = p.camera_from_plate.translation.vector * 1000.0;
            let r = p.camera_from_plate.rotation.scaled_axis() * 1000.0;
            let _ = write!(
                s,
                "  rms {:.3} px  t [{:+.4}, {:+.4}, {:+.4}] mm  r [{:+.2}, {:+.2}, {:+.2}] mrad",
                p.rms_px, t.x, t.y, t.z, r.x, r.y, r.z
            );
        }
        None => s.push_str("  no pose"),
    }
    if let Some(d) = &report.deformation {
        let _ = write!(s, "  press {:+.1} µm", d.press_depth() * 1e6);
    }
    if !report.valid {
        match &report.invalid_reason {
            Some(reason) => {
                let _ = write!(s, "  INVALID ({reason})");
            }
            None => s.push_str("  INVALID"),
        }
    }
    let _ = write!(s, "  {:.3} ms", report.elapsed.as_secs_f64() * 1e3);
    s
}

/// Median, 95th percentile and max of a set of durations, for the per-mode timing summary.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Timing {
    /// How many frames.
    pub frames: usize,
    /// Median, ms.
    pub median_ms: f64,
    /// 95th percentile (nearest rank), ms.
    pub p95_ms: f64,
    /// Worst, ms.
    pub max_ms: f64,
}

impl Timing {
    /// The summary of `times`, seconds; all zero when empty.
    pub fn from_secs(times: &[f64]) -> Self {
        let mut v: Vec<f64> = times.iter().copied().filter(|t| t.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        Self {
            frames: v.len(),
            median_ms: quantile(&v, 0.5) * 1e3,
            p95_ms: quantile(&v, 0.95) * 1e3,
            max_ms: v.last().copied().unwrap_or(0.0) * 1e3,
        }
    }
}

/// Quantile `q` of sorted values (nearest rank with rounding; the median of an even count is the mean
/// of the middle two); 0 when empty.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    match sorted.len() {
        0 => 0.0,
        n if (q - 0.5).abs() < 1e-12 && n % 2 == 0 => 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]),
        n => sorted[((n - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize],
    }
}

/// Median of unsorted values; 0 when empty.
pub fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    quantile(&v, 0.5)
}

/// Civil UTC date and time of an instant: (year, month, day, hour, minute, second).
fn utc_civil(t: SystemTime) -> (i64, i64, i64, u64, u64, u64) {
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
    (y, m, d, rem / 3600, rem % 3600 / 60, rem % 60)
}

/// `YYYYmmdd-HHMMSS` of a time, in UTC (run folder names).
pub fn utc_stamp(t: SystemTime) -> String {
    let (y, m, d, hh, mm, ss) = utc_civil(t);
    format!("{y:04}{m:02}{d:02}-{hh:02}{mm:02}{ss:02}")
}

/// The run folder a command writes to when not told: `runs/<prefix>-<YYYYmmdd-HHMMSS>` (UTC, now),
/// or `chosen` when given.
pub fn run_folder(chosen: Option<&std::path::Path>, prefix: &str) -> std::path::PathBuf {
    match chosen {
        Some(dir) => dir.to_path_buf(),
        None => std::path::PathBuf::from("runs")
            .join(format!("{prefix}-{}", utc_stamp(SystemTime::now()))),
    }
}

/// RFC 3339 `YYYY-mm-ddTHH:MM:SSZ` of a time (file metadata).
pub fn utc_rfc3339(t: SystemTime) -> String {
    let (y, m, d, hh, mm, ss) = utc_civil(t);
    format!("{y:04}-{m:02}-{d:02}T{hh:02}:{mm:02}:{ss:02}Z")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_stamps_of_known_instants() {
        assert_eq!(utc_stamp(UNIX_EPOCH), "19700101-000000");
        // 2024-02-29 12:34:56 UTC
        let t = UNIX_EPOCH + Duration::from_secs(1_709_210_096);
        assert_eq!(utc_stamp(t), "20240229-123456");
        assert_eq!(utc_rfc3339(t), "2024-02-29T12:34:56Z");
    }

    #[test]
    fn quantiles_of_known_sets() {
        assert_eq!(quantile(&[], 0.5), 0.0);
        assert_eq!(quantile(&[1.0, 2.0, 3.0], 0.5), 2.0);
        assert_eq!(quantile(&[1.0, 2.0, 3.0, 4.0], 0.5), 2.5);
        assert_eq!(quantile(&[1.0, 2.0, 3.0, 4.0], 1.0), 4.0);
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        let t = Timing::from_secs(&[0.001, 0.003, 0.002]);
        assert_eq!(t.frames, 3);
        assert!((t.median_ms - 2.0).abs() < 1e-12);
        assert!((t.max_ms - 3.0).abs() < 1e-12);
    }

    #[test]
    fn error_line_is_one_json_object() {
        let err = anyhow::anyhow!("no such file").context("opening x.png");
        let line = ErrorLine::new("x.png", &err).to_json();
        let v: serde_json::Value = serde_json::from_str(&line).expect("valid JSON");
        assert_eq!(v["file"], "x.png");
        assert_eq!(v["valid"], false);
        assert_eq!(v["error"], "opening x.png: no such file");
    }
}
