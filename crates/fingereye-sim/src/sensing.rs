//! The sensing pipeline in the loop: each module's 640 × 480 tip render goes through detection,
//! tracking, pooled PnP and deformation against a tare taken at reset, so simulated plate readings are
//! what the real sensor would report. The ground truth is kept beside each reading.

use fingereye_sense::{Deformation, PlateSensor, SensorConfig, TareAccumulator};
use fingereye_tags::{BoardLayout, TagFamily};
use image::{GrayImage, RgbImage};
use nalgebra::Isometry3;
use serde::Serialize;

use crate::cameras::{CameraKind, TwinCameras};
use crate::physics::State;
use crate::scene::Scene;
use crate::SimError;

/// What the sensing pipeline read from one module's rendered tip view in one step (beside the twin's true
/// ΔL); the control loops' per-frame reading is `fingereye_control::PlateReading`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SensedPlate {
    /// Module name.
    pub module: String,
    /// Whether the pipeline's pose passed its quality gate.
    pub valid: bool,
    /// Why not, when not.
    pub invalid_reason: Option<String>,
    /// Estimated ΔL against the tare, when valid (serialised as `[δx, δy, δz, δθx, δθy, δθz]`, m, rad).
    #[serde(serialize_with = "serialize_delta_l_opt")]
    pub delta_l: Option<Deformation>,
    /// True ΔL of the tag frame against its tared pose (serialised as an array like `delta_l`).
    #[serde(serialize_with = "serialize_delta_l")]
    pub delta_l_true: Deformation,
    /// Estimated camera_from_plate translation (m) and rotation vector (rad), when valid.
    pub pose: Option<[f64; 6]>,
    /// True camera_from_plate translation and rotation vector.
    pub pose_true: [f64; 6],
    /// Tags used by the pose.
    pub tags_used: usize,
}

// The JSON form of ΔL here is the flat array datasets store.
fn serialize_delta_l<S: serde::Serializer>(d: &Deformation, s: S) -> Result<S::Ok, S::Error> {
    Serialize::serialize(&d.as_array(), s)
}

fn serialize_delta_l_opt<S: serde::Serializer>(
    d: &Option<Deformation>,
    s: S,
) -> Result<S::Ok, S::Error> {
    Serialize::serialize(&d.map(|d| d.as_array()), s)
}

/// Euclidean norms of the translation (m) and rotation-vector (rad) parts of `a − b`.
fn norms(a: &[f64; 6], b: &[f64; 6]) -> (f64, f64) {
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    (
        (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt(),
        (d[3] * d[3] + d[4] * d[4] + d[5] * d[5]).sqrt(),
    )
}

impl SensedPlate {
    /// Pose error against the truth: (translation m, rotation rad), when the reading is valid.
    pub fn pose_error(&self) -> Option<(f64, f64)> {
        self.pose.map(|p| norms(&p, &self.pose_true))
    }

    /// ΔL error against the truth: (translation m, rotation rad), when the reading is valid.
    pub fn delta_l_error(&self) -> Option<(f64, f64)> {
        self.delta_l.map(|d| d.distance(&self.delta_l_true))
    }
}

struct ModuleSensor {
    module: String,
    plate: usize,
    slot: usize,
    sensor: PlateSensor,
    true_ref: Option<Isometry3<f64>>,
}

/// The pipeline of every module with a sensing camera, for one environment.
pub struct LoopSensing {
    modules: Vec<ModuleSensor>,
    rgb: RgbImage,
    gray: GrayImage,
}

fn pose6(p: &Isometry3<f64>) -> [f64; 6] {
    let t = p.translation.vector;
    let r = p.rotation.scaled_axis();
    [t.x, t.y, t.z, r.x, r.y, r.z]
}

impl LoopSensing {
    /// A pipeline per sensing camera of `cameras` (default detector, tracker and PnP settings).
    pub fn new(cameras: &TwinCameras, config: &SensorConfig) -> Result<Self, SimError> {
        let layout = BoardLayout::fingereye_default();
        let family = TagFamily::tag25h9();
        let mut modules = Vec::new();
        for (slot, s) in cameras.slots().iter().enumerate() {
            if s.kind != CameraKind::TipSensing {
                continue;
            }
            let module = s.module.clone().unwrap_or_default();
            let plate = cameras.plate_of(slot).ok_or_else(|| SimError::Config {
                field: "cameras",
                message: format!("sensing camera {} has no plate", s.name),
            })?;
            let sensor = PlateSensor::new(
                s.lens.clone(),
                layout.clone(),
                family.clone(),
                config.clone(),
            )?;
            modules.push(ModuleSensor {
                module,
                plate,
                slot,
                sensor,
                true_ref: None,
            });
        }
        if modules.is_empty() {
            return Err(SimError::Config {
                field: "cameras",
                message: "no sensing cameras selected (CameraSelection::sensing)".into(),
            });
        }
        Ok(Self {
            modules,
            rgb: RgbImage::new(1, 1),
            gray: GrayImage::new(1, 1),
        })
    }

    /// Tares every module on the last render of environment `env` (call after rendering the reset
    /// state): the pipeline's pose becomes the reference, and so does the true pose.
    pub fn tare(
        &mut self,
        cameras: &TwinCameras,
        scene: &Scene,
        state: &State,
        env: usize,
    ) -> Result<(), SimError> {
        for m in &mut self.modules {
            m.sensor.reset_tracking();
            cameras.image_into(env, m.slot, &mut self.rgb)?;
            fingereye_sense::rgb_to_gray_into(&self.rgb, &mut self.gray);
            let mut tare = TareAccumulator::new(1);
            let rep = m.sensor.process(&self.gray)?;
            tare.offer(rep);
            if !tare.is_ready() {
                return Err(SimError::Config {
                    field: "tare",
                    message: format!(
                        "module {}: no valid plate pose at reset ({:?})",
                        m.module, rep.invalid_reason
                    ),
                });
            }
            let reference = tare.reference()?;
            m.sensor.set_reference(reference);
            m.true_ref = Some(true_camera_from_plate(
                cameras, scene, state, m.slot, m.plate,
            ));
        }
        Ok(())
    }

    /// Reads every module from the last render of environment `env`.
    pub fn read(
        &mut self,
        cameras: &TwinCameras,
        scene: &Scene,
        state: &State,
        env: usize,
    ) -> Result<Vec<SensedPlate>, SimError> {
        let mut out = Vec::with_capacity(self.modules.len());
        for m in &mut self.modules {
            cameras.image_into(env, m.slot, &mut self.rgb)?;
            fingereye_sense::rgb_to_gray_into(&self.rgb, &mut self.gray);
            let truth = true_camera_from_plate(cameras, scene, state, m.slot, m.plate);
            let reference = m.true_ref.unwrap_or(truth);
            let rep = m.sensor.process(&self.gray)?;
            let delta_true = Deformation::from_relative_pose(&(reference.inverse() * truth));
            let pose = rep.pose.as_ref().map(|p| pose6(&p.camera_from_plate));
            let delta_l = rep.deformation.filter(|_| rep.valid);
            out.push(SensedPlate {
                module: m.module.clone(),
                valid: rep.valid,
                invalid_reason: rep.invalid_reason.as_ref().map(|r| format!("{r:?}")),
                delta_l,
                delta_l_true: delta_true,
                pose: pose.filter(|_| rep.valid),
                pose_true: pose6(&truth),
                tags_used: rep.pose.as_ref().map_or(0, |p| p.tags_used),
            });
        }
        Ok(out)
    }
}

/// The true pose of plate `plate`'s tag frame in slot `slot`'s camera frame.
pub fn true_camera_from_plate(
    cameras: &TwinCameras,
    scene: &Scene,
    state: &State,
    slot: usize,
    plate: usize,
) -> Isometry3<f64> {
    cameras.camera_pose(scene, state, slot).inverse() * TwinCameras::tag_pose(scene, state, plate)
}
