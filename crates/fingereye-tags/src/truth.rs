//! Ground truth of a rendered frame set (`shared/data/tags/gt.json`, made outside the project) and the one
//! scorer of detections and poses against it, with the definitions of the data set's `score.py`:
//! - a *visible* tag is in the image and not occluded at all (the detection-rate denominator);
//! - a *good* detection has the tag's id and all 4 corners within 3 px of the truth, in order;
//! - a *bad* detection is anything else (unknown id, wrong id, wrong order, > 3 px off); repeated good
//!   ids are duplicates, not bad;
//! - the corner error is taken over good detections of visible tags, no bias subtracted.

use std::collections::BTreeMap;
use std::path::Path;

use std::path::PathBuf;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector2, Vector3};
use serde::Deserialize;

/// Why a ground-truth file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TruthError {
    /// Reading the file failed.
    #[error("reading ground truth {path:?}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The text is not the `gt.json` format.
    #[error("parsing ground truth{}", origin_suffix(.origin))]
    Parse {
        /// The file, when read from one.
        origin: Option<PathBuf>,
        /// The JSON parser's error (it names line and column).
        #[source]
        source: serde_json::Error,
    },
    /// A frame's per-tag lists disagree in length with the first frame's.
    #[error("ground truth frames[{index}] ({file}): corners, in_image and occluded_frac must each have {tags} entries, got {corners}, {in_image}, {occluded}")]
    Shape {
        /// The frame's index.
        index: usize,
        /// Its file.
        file: String,
        /// Tags of the first frame.
        tags: usize,
        /// Corner entries.
        corners: usize,
        /// `in_image` entries.
        in_image: usize,
        /// `occluded_frac` entries.
        occluded: usize,
    },
}

fn origin_suffix(origin: &Option<PathBuf>) -> String {
    origin
        .as_ref()
        .map_or_else(String::new, |p| format!(" {}", p.display()))
}

/// Largest corner distance of a good detection, px.
pub const MATCH_PX: f64 = 3.0;

/// `gt.json` as far as the benchmark needs it.
#[derive(Debug, Deserialize)]
struct GtDoc {
    #[serde(default)]
    plate: Option<GtPlate>,
    frames: Vec<GtFrame>,
}

#[derive(Debug, Deserialize)]
struct GtPlate {
    #[serde(default)]
    layout: Vec<GtTag>,
}

#[derive(Debug, Deserialize)]
struct GtTag {
    id: u32,
}

#[derive(Debug, Deserialize)]
struct GtFrame {
    file: String,
    #[serde(default)]
    kind: String,
    rvec: [f64; 3],
    tvec: [f64; 3],
    corners: Vec<[[f64; 2]; 4]>,
    in_image: Vec<bool>,
    occluded_frac: Vec<f64>,
}

/// The truth of one frame.
#[derive(Clone, Debug)]
pub struct FrameTruth {
    /// Image file name.
    pub file: String,
    /// Frame set ("clean", "light", "occl", "hard", "fixed", …).
    pub kind: String,
    /// The true `camera_from_plate` (metres).
    pub camera_from_plate: Isometry3<f64>,
    /// Per tag, in `ids` order: corners TL, TR, BR, BL (px, OpenCV convention).
    pub corners: Vec<[Vector2<f64>; 4]>,
    /// Per tag: fully in the image and not occluded.
    pub visible: Vec<bool>,
}

/// The truth of a frame set.
#[derive(Clone, Debug)]
pub struct GroundTruth {
    /// Tag ids, in the order of each frame's per-tag lists.
    pub ids: Vec<u32>,
    /// The frames, in file order.
    pub frames: Vec<FrameTruth>,
}

impl GroundTruth {
    /// Reads `gt.json`.
    pub fn load(path: &Path) -> Result<Self, TruthError> {
        let text = std::fs::read_to_string(path).map_err(|source| TruthError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, Some(path))
    }

    /// Parses the contents of a `gt.json`.
    pub fn from_json_str(text: &str) -> Result<Self, TruthError> {
        Self::parse(text, None)
    }

    fn parse(text: &str, origin: Option<&Path>) -> Result<Self, TruthError> {
        let doc: GtDoc = serde_json::from_str(text).map_err(|source| TruthError::Parse {
            origin: origin.map(Path::to_path_buf),
            source,
        })?;
        let n = doc.frames.first().map_or(0, |f| f.corners.len());
        let ids: Vec<u32> = match &doc.plate {
            Some(p) if p.layout.len() == n => p.layout.iter().map(|t| t.id).collect(),
            _ => (0..n as u32).collect(),
        };
        let frames = doc
            .frames
            .into_iter()
            .enumerate()
            .map(|(i, f)| {
                if f.corners.len() != n || f.in_image.len() != n || f.occluded_frac.len() != n {
                    return Err(TruthError::Shape {
                        index: i,
                        file: f.file,
                        tags: n,
                        corners: f.corners.len(),
                        in_image: f.in_image.len(),
                        occluded: f.occluded_frac.len(),
                    });
                }
                let r = Vector3::from(f.rvec);
                let t = Vector3::from(f.tvec) / 1000.0;
                Ok(FrameTruth {
                    camera_from_plate: Isometry3::from_parts(
                        Translation3::from(t),
                        UnitQuaternion::from_scaled_axis(r),
                    ),
                    corners: f
                        .corners
                        .iter()
                        .map(|c| c.map(|p| Vector2::new(p[0], p[1])))
                        .collect(),
                    visible: f
                        .in_image
                        .iter()
                        .zip(&f.occluded_frac)
                        .map(|(&inside, &occ)| inside && occ == 0.0)
                        .collect(),
                    file: f.file,
                    kind: f.kind,
                })
            })
            .collect::<Result<Vec<_>, TruthError>>()?;
        Ok(Self { ids, frames })
    }

    /// The truth of the frame with file name `file`.
    pub fn frame(&self, file: &str) -> Option<&FrameTruth> {
        self.frames.iter().find(|f| f.file == file)
    }
}

/// Accumulated detection and corner figures over a set of frames.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DetectionScore {
    /// Visible tags offered.
    pub visible: usize,
    /// Visible tags found by a good detection.
    pub found: usize,
    /// Bad detections.
    pub bad: usize,
    /// Sum of squared radial corner errors over good detections of visible tags, px².
    pub sq_err_sum: f64,
    /// Corners in `sq_err_sum`.
    pub corners: usize,
}

impl DetectionScore {
    /// Scores one frame's detections `(id, corners)` against its truth.
    pub fn add(
        &mut self,
        ids: &[u32],
        truth: &FrameTruth,
        detections: &[(u32, [Vector2<f64>; 4])],
    ) {
        let mut seen = vec![false; ids.len()];
        for (id, corners) in detections {
            let Some(k) = ids.iter().position(|i| i == id) else {
                self.bad += 1;
                continue;
            };
            let tc = &truth.corners[k];
            let good = corners
                .iter()
                .zip(tc)
                .all(|(c, t)| (c - t).norm() <= MATCH_PX && c.iter().all(|v| v.is_finite()));
            if !good {
                self.bad += 1;
                continue;
            }
            if seen[k] {
                continue; // a duplicate
            }
            seen[k] = true;
            if truth.visible[k] {
                self.found += 1;
                for (c, t) in corners.iter().zip(tc) {
                    self.sq_err_sum += (c - t).norm_squared();
                    self.corners += 1;
                }
            }
        }
        self.visible += truth.visible.iter().filter(|&&v| v).count();
    }

    /// Adds another score's counts.
    pub fn merge(&mut self, other: &Self) {
        self.visible += other.visible;
        self.found += other.found;
        self.bad += other.bad;
        self.sq_err_sum += other.sq_err_sum;
        self.corners += other.corners;
    }

    /// Share of visible tags found (NaN when none were visible).
    pub fn rate(&self) -> f64 {
        self.found as f64 / self.visible as f64
    }

    /// Radial corner RMS error, px (NaN without good detections).
    pub fn corner_rms_px(&self) -> f64 {
        (self.sq_err_sum / self.corners as f64).sqrt()
    }
}

/// Detection scores per frame kind.
#[derive(Clone, Debug, Default)]
pub struct ScoreByKind {
    /// Kind → score.
    pub kinds: BTreeMap<String, DetectionScore>,
}

impl ScoreByKind {
    /// Scores one frame into its kind's entry.
    pub fn add(
        &mut self,
        ids: &[u32],
        truth: &FrameTruth,
        detections: &[(u32, [Vector2<f64>; 4])],
    ) {
        self.kinds
            .entry(truth.kind.clone())
            .or_default()
            .add(ids, truth, detections);
    }

    /// The merged score of the given kinds (all kinds when `kinds` is empty).
    pub fn total(&self, kinds: &[&str]) -> DetectionScore {
        let mut s = DetectionScore::default();
        for (k, v) in &self.kinds {
            if kinds.is_empty() || kinds.contains(&k.as_str()) {
                s.merge(v);
            }
        }
        s
    }
}

/// Pose error against the truth: (|t − t_true| in m, angle of R_trueᵀR in rad).
pub fn pose_error(truth: &Isometry3<f64>, estimate: &Isometry3<f64>) -> (f64, f64) {
    let dt = (estimate.translation.vector - truth.translation.vector).norm();
    let dr = (truth.rotation.inverse() * estimate.rotation).angle();
    (dt, dr)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth() -> FrameTruth {
        let sq = |x: f64| {
            [
                Vector2::new(x, 0.0),
                Vector2::new(x + 10.0, 0.0),
                Vector2::new(x + 10.0, 10.0),
                Vector2::new(x, 10.0),
            ]
        };
        FrameTruth {
            file: "a.png".into(),
            kind: "clean".into(),
            camera_from_plate: Isometry3::identity(),
            corners: vec![sq(0.0), sq(100.0)],
            visible: vec![true, false],
        }
    }

    #[test]
    fn scoring_follows_score_py_definitions() {
        let t = truth();
        let off = |c: [Vector2<f64>; 4], d: f64| c.map(|p| p + Vector2::new(d, 0.0));
        let mut s = DetectionScore::default();
        s.add(
            &[0, 1],
            &t,
            &[
                (0, off(t.corners[0], 0.5)), // good, 0.5 px
                (0, off(t.corners[0], 0.5)), // duplicate
                (1, off(t.corners[1], 4.0)), // bad: > 3 px
                (7, t.corners[0]),           // bad: unknown id
                (
                    1,
                    [
                        t.corners[1][1],
                        t.corners[1][2],
                        t.corners[1][3],
                        t.corners[1][0],
                    ],
                ), // bad: order
            ],
        );
        assert_eq!((s.visible, s.found, s.bad, s.corners), (1, 1, 3, 4));
        assert!((s.corner_rms_px() - 0.5).abs() < 1e-12);
        assert!((s.rate() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn gt_json_parses_with_layout_order() {
        let text = r#"{"plate": {"layout": [{"id": 5}]}, "frames": [{"file": "a.png", "kind": "clean",
            "rvec": [0, 0, 0], "tvec": [0, 0, 10], "corners": [[[0,0],[1,0],[1,1],[0,1]]],
            "in_image": [true], "occluded_frac": [0.0]}]}"#;
        let gt = GroundTruth::from_json_str(text).expect("parses");
        assert_eq!(gt.ids, vec![5]);
        assert!((gt.frames[0].camera_from_plate.translation.vector.z - 0.01).abs() < 1e-15);
        assert!(gt.frame("a.png").is_some());
        let bad = text.replace("\"in_image\": [true]", "\"in_image\": []");
        let err = GroundTruth::from_json_str(&bad).expect_err("length mismatch");
        assert!(
            matches!(
                err,
                TruthError::Shape {
                    index: 0,
                    in_image: 0,
                    ..
                }
            ),
            "{err}"
        );
        assert!(err.to_string().contains("frames[0]"), "{err}");
        let err = GroundTruth::from_json_str("{").expect_err("not JSON");
        assert!(
            matches!(err, TruthError::Parse { origin: None, .. }),
            "{err}"
        );
    }
}
