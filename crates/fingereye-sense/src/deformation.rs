//! Plate deformation ΔL against an explicit no-contact tare reference.
//!
//! ΔL is the current plate pose in the frame of the reference plate pose (`design.md`):
//! t = R_refᵀ(t − t_ref), R = R_refᵀR, reported as `[δx, δy, δz, δθx, δθy, δθz]` with the rotation as a
//! rotation vector. Plate z points away from the camera, so pressing (moving the plate toward the
//! camera) makes δz negative and the press depth −δz positive.

use nalgebra::{Isometry3, UnitQuaternion, Vector3};

use crate::pnp::is_finite_pose;
use crate::SenseError;

/// Karcher-mean iterations; the update shrinks quadratically for tare spreads of milliradians, so this
/// is only a bound against pathological input.
const KARCHER_MAX_ITER: usize = 50;
/// Stop the Karcher mean once its update is below this (radians).
const KARCHER_TOL_RAD: f64 = 1e-15;

/// ΔL: the current plate pose in the frame of the tared no-contact reference plate pose. SI.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Deformation {
    /// [δx, δy, δz] in the reference plate frame, metres.
    #[serde(serialize_with = "serialize_vector3")]
    pub translation: Vector3<f64>,
    /// [δθx, δθy, δθz], rotation vector of R_refᵀR in the reference plate frame, radians.
    #[serde(serialize_with = "serialize_vector3")]
    pub rotation: Vector3<f64>,
}

// nalgebra is built without its serde feature; a plain [x, y, z] array is also the friendlier format.
fn serialize_vector3<S: serde::Serializer>(v: &Vector3<f64>, s: S) -> Result<S::Ok, S::Error> {
    serde::Serialize::serialize(&[v.x, v.y, v.z], s)
}

impl Deformation {
    /// No deformation: the plate at its tared rest pose.
    pub fn zero() -> Self {
        Self {
            translation: Vector3::zeros(),
            rotation: Vector3::zeros(),
        }
    }

    /// The deformation whose plate pose relative to the reference is `reference_from_plate`.
    pub fn from_relative_pose(reference_from_plate: &Isometry3<f64>) -> Self {
        Self {
            translation: reference_from_plate.translation.vector,
            rotation: reference_from_plate.rotation.scaled_axis(),
        }
    }

    /// From `[δx, δy, δz, δθx, δθy, δθz]` (metres, radians), the order [`Self::as_array`] gives and
    /// datasets store.
    pub fn from_array(d: [f64; 6]) -> Self {
        Self {
            translation: Vector3::new(d[0], d[1], d[2]),
            rotation: Vector3::new(d[3], d[4], d[5]),
        }
    }

    /// Press depth, metres: −δz, positive when the plate moves toward the camera.
    pub fn press_depth(&self) -> f64 {
        -self.translation.z
    }

    /// `[δx, δy, δz, δθx, δθy, δθz]` (metres, radians).
    pub fn as_array(&self) -> [f64; 6] {
        let (t, r) = (&self.translation, &self.rotation);
        [t.x, t.y, t.z, r.x, r.y, r.z]
    }

    /// Euclidean norms of the translation (metres) and rotation-vector (radians) parts of `self − other`.
    pub fn distance(&self, other: &Self) -> (f64, f64) {
        (
            (self.translation - other.translation).norm(),
            (self.rotation - other.rotation).norm(),
        )
    }

    /// The plate pose `camera_from_plate` this deformation describes relative to `reference`.
    pub fn apply_to(&self, reference: &Isometry3<f64>) -> Isometry3<f64> {
        reference
            * Isometry3::from_parts(
                self.translation.into(),
                UnitQuaternion::from_scaled_axis(self.rotation),
            )
    }
}

/// The no-contact reference pose, the mean of N tare frames.
#[derive(Clone, Debug, PartialEq)]
pub struct TareReference {
    /// Mean `camera_from_plate` of the tare frames (X_cam = R·X_plate + t, metres).
    pub camera_from_plate: Isometry3<f64>,
    /// Number of frames averaged (non-finite poses are skipped and not counted).
    pub frames: usize,
    /// Per-axis sample standard deviation of the frames' translations in the mean plate frame, metres
    /// (zero for one frame).
    pub translation_std: Vector3<f64>,
    /// Per-axis sample standard deviation of the frames' rotation vectors relative to the mean, in the
    /// mean plate frame, radians (zero for one frame).
    pub rotation_std: Vector3<f64>,
}

impl TareReference {
    /// Averages tare poses: arithmetic mean translation, Karcher (geodesic) mean rotation. Non-finite
    /// poses are skipped; none left → [`SenseError::EmptyTare`].
    pub fn from_poses(poses: &[Isometry3<f64>]) -> Result<Self, SenseError> {
        let valid = poses.iter().filter(|p| is_finite_pose(p)).count();
        if valid == 0 {
            return Err(SenseError::EmptyTare {
                valid: 0,
                total: poses.len(),
            });
        }
        let finite = || poses.iter().filter(|p| is_finite_pose(p));
        let n = valid as f64;
        let t_mean = finite().fold(Vector3::zeros(), |acc, p| acc + p.translation.vector) / n;

        // Start from the sign-aligned quaternion average (the chordal L2 mean to first order), then walk
        // the geodesic mean's fixed point: R ← R·exp(mean log(Rᵀ R_i)).
        let q0 = finite()
            .next()
            .map_or(UnitQuaternion::identity(), |p| p.rotation);
        let sum = finite().fold(nalgebra::Quaternion::new(0.0, 0.0, 0.0, 0.0), |acc, p| {
            let q = p.rotation.into_inner();
            if q.dot(&q0.into_inner()) < 0.0 {
                acc - q
            } else {
                acc + q
            }
        });
        let mut mean = UnitQuaternion::try_new(sum, 1e-12).unwrap_or(q0);
        for _ in 0..KARCHER_MAX_ITER {
            let step = finite().fold(Vector3::zeros(), |acc, p| {
                acc + (mean.inverse() * p.rotation).scaled_axis()
            }) / n;
            mean *= UnitQuaternion::from_scaled_axis(step);
            if step.norm() < KARCHER_TOL_RAD {
                break;
            }
        }

        let (mut var_t, mut var_r) = (Vector3::zeros(), Vector3::zeros());
        for p in finite() {
            let dt = mean.inverse() * (p.translation.vector - t_mean);
            let dr = (mean.inverse() * p.rotation).scaled_axis();
            var_t += dt.component_mul(&dt);
            var_r += dr.component_mul(&dr);
        }
        let dof = if valid > 1 { n - 1.0 } else { 1.0 };
        Ok(Self {
            camera_from_plate: Isometry3::from_parts(t_mean.into(), mean),
            frames: valid,
            translation_std: (var_t / dof).map(f64::sqrt),
            rotation_std: (var_r / dof).map(f64::sqrt),
        })
    }

    /// ΔL of the plate pose `camera_from_plate` against this reference.
    pub fn deformation(&self, camera_from_plate: &Isometry3<f64>) -> Deformation {
        Deformation::from_relative_pose(&(self.camera_from_plate.inverse() * camera_from_plate))
    }
}

/// Collects the valid plate poses of consecutive frames until a tare reference can be made: the one
/// tare rule of the batch tare ([`crate::PlateSensor::tare`]), the rig's streaming tare and the twin's
/// reset tare. Invalid frames, and valid ones without a pose, do not count.
#[derive(Clone, Debug)]
pub struct TareAccumulator {
    frames: usize,
    poses: Vec<Isometry3<f64>>,
    offered: usize,
}

impl TareAccumulator {
    /// An accumulator that is ready after `frames` valid poses (at least one).
    pub fn new(frames: usize) -> Self {
        let frames = frames.max(1);
        Self {
            frames,
            poses: Vec::with_capacity(frames),
            offered: 0,
        }
    }

    /// Offers one frame's report; its pose counts when the report passed the quality gate.
    pub fn offer(&mut self, report: &crate::FrameReport) {
        self.offered += 1;
        if let (true, Some(p)) = (report.valid, &report.pose) {
            self.poses.push(p.camera_from_plate);
        }
    }

    /// Whether the poses of enough frames are in.
    pub fn is_ready(&self) -> bool {
        self.poses.len() >= self.frames
    }

    /// Valid poses collected so far.
    pub fn collected(&self) -> usize {
        self.poses.len()
    }

    /// The reference from the poses collected so far; [`SenseError::EmptyTare`] (with the number of
    /// frames offered) when none was valid.
    pub fn reference(&self) -> Result<TareReference, SenseError> {
        if self.poses.is_empty() {
            return Err(SenseError::EmptyTare {
                valid: 0,
                total: self.offered,
            });
        }
        TareReference::from_poses(&self.poses)
    }

    /// Forgets every frame offered (a re-tare starts again).
    pub fn clear(&mut self) {
        self.poses.clear();
        self.offered = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference() -> Isometry3<f64> {
        Isometry3::from_parts(
            Vector3::new(0.0004, -0.0007, 0.0102).into(),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.06, -0.09, 0.17)),
        )
    }

    #[test]
    fn known_deformation_round_trips() {
        let tare = TareReference::from_poses(&[reference()]).unwrap();
        assert_eq!(tare.frames, 1);
        for d in [
            Deformation {
                translation: Vector3::new(1e-5, -2e-5, -3e-4),
                rotation: Vector3::new(2e-3, -1e-3, 4e-4),
            },
            Deformation {
                translation: Vector3::new(-4e-4, 3e-4, 1e-4),
                rotation: Vector3::new(-0.05, 0.02, 0.3),
            },
            Deformation {
                translation: Vector3::zeros(),
                rotation: Vector3::new(1e-7, 0.0, -1e-7),
            },
        ] {
            let back = tare.deformation(&d.apply_to(&tare.camera_from_plate));
            assert!(
                (back.translation - d.translation).norm() < 1e-12,
                "{back:?} vs {d:?}"
            );
            assert!(
                (back.rotation - d.rotation).norm() < 1e-12,
                "{back:?} vs {d:?}"
            );
        }
        let zero = tare.deformation(&reference());
        assert!(zero.translation.norm() < 1e-15 && zero.rotation.norm() < 1e-15);
    }

    #[test]
    fn deformation_follows_the_design_formula() {
        let tare = TareReference::from_poses(&[reference()]).unwrap();
        let cur = Isometry3::from_parts(
            Vector3::new(0.0005, -0.0006, 0.0099).into(),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.065, -0.08, 0.16)),
        );
        let d = tare.deformation(&cur);
        let r_ref = reference().rotation.to_rotation_matrix();
        let t = r_ref.transpose() * (cur.translation.vector - reference().translation.vector);
        let r = r_ref.transpose() * cur.rotation.to_rotation_matrix();
        assert!((d.translation - t).norm() < 1e-15);
        assert!((d.rotation - r.scaled_axis()).norm() < 1e-14);
        let a = d.as_array();
        assert_eq!(
            a,
            [
                d.translation.x,
                d.translation.y,
                d.translation.z,
                d.rotation.x,
                d.rotation.y,
                d.rotation.z
            ]
        );
    }

    #[test]
    fn karcher_mean_of_symmetric_perturbations_is_the_centre() {
        let centre = reference();
        let mut poses = Vec::new();
        for (w, dt) in [
            (Vector3::new(0.01, 0.0, 0.0), Vector3::new(1e-6, 0.0, 0.0)),
            (Vector3::new(0.0, 0.02, 0.0), Vector3::new(0.0, -2e-6, 0.0)),
            (
                Vector3::new(0.003, -0.004, 0.03),
                Vector3::new(0.0, 0.0, 5e-6),
            ),
        ] {
            for sign in [1.0, -1.0] {
                let rot = centre.rotation * UnitQuaternion::from_scaled_axis(w * sign);
                poses.push(Isometry3::from_parts(
                    (centre.translation.vector + dt * sign).into(),
                    rot,
                ));
            }
        }
        let tare = TareReference::from_poses(&poses).unwrap();
        assert_eq!(tare.frames, 6);
        assert!(
            (tare.camera_from_plate.translation.vector - centre.translation.vector).norm() < 1e-15
        );
        assert!(tare.camera_from_plate.rotation.angle_to(&centre.rotation) < 1e-12);
        // Each axis sees ±w for two of the six frames (and small spill-over from the oblique pair).
        assert!(
            (tare.rotation_std.y
                - (2.0 * 0.02 * 0.02_f64 / 5.0 + 2.0 * 0.004 * 0.004 / 5.0).sqrt())
            .abs()
                < 1e-9
        );
        assert!(tare.translation_std.z > 0.0);
    }

    #[test]
    fn pressing_toward_the_camera_is_positive_depth() {
        let tare = TareReference::from_poses(&[reference()]).unwrap();
        let normal = reference().rotation * Vector3::z(); // plate z, away from the camera
        let depth = 2.5e-4;
        let pressed = Isometry3::from_parts(
            (reference().translation.vector - normal * depth).into(),
            reference().rotation,
        );
        let d = tare.deformation(&pressed);
        assert!(
            (d.press_depth() - depth).abs() < 1e-15,
            "{}",
            d.press_depth()
        );
        assert!(d.translation.xy().norm() < 1e-15);
    }

    #[test]
    fn empty_or_non_finite_tare_is_an_error() {
        assert!(matches!(
            TareReference::from_poses(&[]),
            Err(SenseError::EmptyTare { valid: 0, total: 0 })
        ));
        let mut bad = reference();
        bad.translation.vector.x = f64::NAN;
        assert!(matches!(
            TareReference::from_poses(&[bad]),
            Err(SenseError::EmptyTare { valid: 0, total: 1 })
        ));
        let tare = TareReference::from_poses(&[bad, reference()]).unwrap();
        assert_eq!(tare.frames, 1);
        assert_eq!(tare.camera_from_plate, reference());
    }

    #[test]
    fn serializes_as_plain_arrays() {
        let d = Deformation {
            translation: Vector3::new(1.0, 2.0, 3.0),
            rotation: Vector3::new(4.0, 5.0, 6.0),
        };
        assert_eq!(
            serde_json::to_string(&d).unwrap(),
            r#"{"translation":[1.0,2.0,3.0],"rotation":[4.0,5.0,6.0]}"#
        );
    }

    #[test]
    fn the_array_form_round_trips_and_press_depth_is_minus_dz() {
        let d = Deformation::from_array([1e-4, -2e-4, -3e-4, 1e-3, 2e-3, -3e-3]);
        assert_eq!(d.as_array(), [1e-4, -2e-4, -3e-4, 1e-3, 2e-3, -3e-3]);
        assert_eq!(d.press_depth(), 3e-4);
        assert_eq!(Deformation::zero().as_array(), [0.0; 6]);
        // 3-4-5 triangles in both parts.
        let e = Deformation::from_array([4e-4, 2e-4, -3e-4, 1e-3, 2e-3 + 3e-3, -3e-3 + 4e-3]);
        let (t, r) = e.distance(&d);
        assert!(
            (t - 5e-4).abs() < 1e-14 && (r - 5e-3).abs() < 1e-14,
            "{t} {r}"
        );
        // A relative pose gives its translation and rotation vector.
        let rel = Isometry3::from_parts(
            Vector3::new(1e-4, 0.0, -2e-4).into(),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.01, 0.0)),
        );
        let p = Deformation::from_relative_pose(&rel);
        assert_eq!(p.translation, Vector3::new(1e-4, 0.0, -2e-4));
        assert!((p.rotation - Vector3::new(0.0, 0.01, 0.0)).norm() < 1e-15);
    }
}
