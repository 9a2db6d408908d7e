//! The pose estimate the paper argues against, behind one per-frame interface with our pipeline
//! ([`PlateEstimator`]), so a bench can run them side by side on the same frames.
//!
//! [`AveragedTagPoses`] solves each tag's pose from its own four corners and averages the tag poses
//! (the alternative the appendix's deformation estimator rejects as less stable than one pooled
//! multi-tag PnP). It uses our detector and tracker unchanged, so the two differ only in how the
//! corners become a plate pose.

use std::collections::HashMap;

use image::GrayImage;
use nalgebra::{Isometry3, Vector3};

use crate::camera::CameraModel;
use crate::deformation::{Deformation, TareReference};
use crate::error::SenseError;
use crate::pipeline::{PlateSensor, SensorConfig, TagReport};
use crate::pnp::{PnpConfig, PnpSolver, PoseEstimate, TagCorrespondence};
use fingereye_tags::{BoardLayout, TagFamily};

/// A plate pose estimator seen frame by frame: tare on no-contact frames, then ΔL per frame.
pub trait PlateEstimator {
    /// Short name for tables and plots.
    fn name(&self) -> &'static str;

    /// Tares over no-contact frames: the reference every later ΔL is measured against.
    fn tare(&mut self, images: &[GrayImage]) -> Result<(), SenseError>;

    /// ΔL of one frame against the tare; `None` when this frame gives no valid estimate.
    fn measure(&mut self, image: &GrayImage) -> Result<Option<Deformation>, SenseError>;
}

impl PlateEstimator for PlateSensor {
    fn name(&self) -> &'static str {
        "pooled PnP (ours)"
    }

    fn tare(&mut self, images: &[GrayImage]) -> Result<(), SenseError> {
        PlateSensor::tare(self, images).map(|_| ())
    }

    fn measure(&mut self, image: &GrayImage) -> Result<Option<Deformation>, SenseError> {
        let report = self.process(image)?;
        Ok(if report.valid {
            report.deformation
        } else {
            None
        })
    }
}

/// Per-tag PnP with the tag poses averaged (mean translation, geodesic mean rotation).
pub struct AveragedTagPoses {
    sensor: PlateSensor,
    solver: PnpSolver,
    min_tags: usize,
    reference: Option<TareReference>,
    /// Each tag's last pose: its own start for the next frame (a lone tag's pose has a mirror
    /// ambiguity that the previous frame resolves).
    last: HashMap<u32, Isometry3<f64>>,
    tags: Vec<TagReport>,
    correspondence: [TagCorrespondence; 1],
    estimate: PoseEstimate,
    poses: Vec<Isometry3<f64>>,
}

impl AveragedTagPoses {
    /// The baseline on the same inputs as [`PlateSensor::new`]; a frame needs `cfg.pnp.min_tags`
    /// tag poses to give a plate pose.
    pub fn new(
        camera: CameraModel,
        layout: BoardLayout,
        family: TagFamily,
        cfg: SensorConfig,
    ) -> Result<Self, SenseError> {
        let min_tags = cfg.pnp.min_tags;
        let solver = PnpSolver::new(PnpConfig {
            min_tags: 1,
            ..cfg.pnp.clone()
        })?;
        Ok(Self {
            sensor: PlateSensor::new(camera, layout, family, cfg)?,
            solver,
            min_tags,
            reference: None,
            last: HashMap::with_capacity(64),
            correspondence: [TagCorrespondence {
                tag_id: 0,
                object: [Vector3::zeros(); 4],
                image: [nalgebra::Vector2::zeros(); 4],
            }],
            tags: Vec::with_capacity(64),
            estimate: PoseEstimate::empty(),
            poses: Vec::with_capacity(64),
        })
    }

    /// The averaged plate pose of one frame (`camera_from_plate`), `None` with fewer than
    /// `min_tags` tag poses.
    pub fn pose(&mut self, image: &GrayImage) -> Result<Option<Isometry3<f64>>, SenseError> {
        let report = self.sensor.process(image)?;
        self.tags.clear();
        self.tags.extend_from_slice(&report.tags);
        let layout = self.sensor.layout();
        self.poses.clear();
        for tag in &self.tags {
            let Some(placement) = layout.tag(tag.id) else {
                continue;
            };
            self.correspondence[0] = TagCorrespondence {
                tag_id: tag.id,
                object: layout
                    .corners(placement)
                    .map(|p| Vector3::new(p.x, p.y, 0.0)),
                image: tag.corners,
            };
            let camera = self.sensor.camera();
            let start = self.last.get(&tag.id);
            if self
                .solver
                .solve_into(camera, &self.correspondence, start, &mut self.estimate)
                .is_ok()
            {
                self.last.insert(tag.id, self.estimate.camera_from_plate);
                self.poses.push(self.estimate.camera_from_plate);
            } else {
                self.last.remove(&tag.id);
            }
        }
        if self.poses.len() < self.min_tags {
            return Ok(None);
        }
        Ok(Some(
            TareReference::from_poses(&self.poses)?.camera_from_plate,
        ))
    }
}

impl PlateEstimator for AveragedTagPoses {
    fn name(&self) -> &'static str {
        "per-tag PnP, averaged"
    }

    fn tare(&mut self, images: &[GrayImage]) -> Result<(), SenseError> {
        self.sensor.reset_tracking();
        self.last.clear();
        let mut poses = Vec::with_capacity(images.len());
        for image in images {
            if let Some(p) = self.pose(image)? {
                poses.push(p);
            }
        }
        self.reference = Some(tare_reference(&poses, images.len())?);
        self.sensor.reset_tracking();
        self.last.clear();
        Ok(())
    }

    fn measure(&mut self, image: &GrayImage) -> Result<Option<Deformation>, SenseError> {
        let pose = self.pose(image)?;
        Ok(deformation_of(pose, self.reference.as_ref()))
    }
}

/// The tare of a baseline: the mean of the poses it found in `frames` tare frames (an empty tare
/// counts every frame offered, not only those with a pose).
pub(crate) fn tare_reference(
    poses: &[Isometry3<f64>],
    frames: usize,
) -> Result<TareReference, SenseError> {
    TareReference::from_poses(poses).map_err(|e| match e {
        SenseError::EmptyTare { valid, .. } => SenseError::EmptyTare {
            valid,
            total: frames,
        },
        other => other,
    })
}

/// ΔL of a baseline's pose against its tare, when it has both.
pub(crate) fn deformation_of(
    pose: Option<Isometry3<f64>>,
    reference: Option<&TareReference>,
) -> Option<Deformation> {
    Some(reference?.deformation(&pose?))
}
