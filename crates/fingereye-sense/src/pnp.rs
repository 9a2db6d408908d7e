//! Robust pooled planar PnP: one plate pose from the corners of every visible tag.
//!
//! Pooling all corners into one least-squares pose is about 10× more precise than averaging per-tag
//! poses, and plain EPnP is unreliable on this planar target (`research/tag-anchors.md` §3). Per call:
//! 1. undistort the corners ([`CameraModel::pixel_to_normalized`]); a tag with a corner that has no
//!    undistortion (beyond the lens model's fold) or a non-finite value is unusable;
//! 2. start: the caller's `initial` pose, refined; if there is none or it does not fit (RMS above
//!    `outlier_tag_rms_px`), also a Hartley-normalised DLT homography from the plate plane to normalised
//!    image coordinates, decomposed into R, t; the lower cost wins;
//! 3. Levenberg–Marquardt on the pixel reprojection error through the full distortion model (analytic
//!    Jacobian, left-multiplied rotation-vector increment), stopping on a small step;
//! 4. the planar pose ambiguity: the pose with its tilt mirrored about the line of sight (IPPE's second
//!    solution) is refined as well unless its cost already rules it out, and the lower cost wins;
//! 5. per-tag outlier rejection on the tags' RMS residuals, re-solving from the current pose until the
//!    inlier set is stable (never below `min_tags`);
//! 6. the covariance σ²(JᵀJ)⁻¹ of the final pose.
//!
//! Once warmed up, [`PnpSolver::solve_into`] does not allocate: every per-call buffer lives in the
//! solver or in the caller's [`PoseEstimate`].

use nalgebra::{
    Cholesky, Isometry3, Matrix3, Matrix6, SMatrix, SVector, SymmetricEigen, Translation3,
    UnitQuaternion, Vector2, Vector3, Vector6,
};

use crate::camera::CameraModel;

/// A step that moves the corners by less than this (pixels, RMS, linearised) ends LM. What it leaves is
/// the next step: quadratically smaller for exact data, and smaller by the Gauss–Newton contraction rate
/// (about 1e-3 at 0.1 px noise) otherwise, so ≲ 1e-9 px, far below any corner noise.
const STEP_TOL_PX: f64 = 1e-6;
/// When LM runs out of iterations, a last step below this (pixels, RMS) still counts as converged: the
/// pose is then settled to far better than corner noise (≥ 0.05 px) even if not to round-off.
const LOOSE_STEP_TOL_PX: f64 = 1e-3;
/// Initial Marquardt damping (relative to the diagonal of JᵀJ); small because every start is near a minimum.
const LM_LAMBDA0: f64 = 1e-4;
/// Damping beyond which no step can lower the cost: the pose sits at the minimum to round-off.
const LM_LAMBDA_MAX: f64 = 1e10;
/// Outlier-rejection rounds; the inlier set is usually stable after one or two.
const MAX_REJECTION_ROUNDS: usize = 5;
/// Consistency factor of the median absolute deviation for a Gaussian.
const MAD_TO_SIGMA: f64 = 1.4826;
/// The mirrored pose is refined when its cost is below this multiple of the current fit's cost.
const MIRROR_RATIO: f64 = 100.0;
/// Per-corner noise floor (pixels) for the mirror test, so that a perfect fit does not rule the mirror out
/// on round-off alone.
const MIRROR_FLOOR_PX: f64 = 0.05;
/// Relative eigenvalue below which the object points' spread counts as lying on a line.
const COLLINEAR_REL: f64 = 1e-12;
/// Relative Cholesky pivot below which the homography's normal equations count as rank-deficient.
const HOMOGRAPHY_PIVOT_REL: f64 = 1e-9;

/// One tag's four corners: plate-frame object points (metres, z = 0 for a flat plate) and their pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TagCorrespondence {
    /// The tag's id (reported back in `used_ids` / `rejected_ids`).
    pub tag_id: u32,
    /// Corner positions in the plate frame, metres.
    pub object: [Vector3<f64>; 4],
    /// The same corners in the image, pixels (OpenCV convention).
    pub image: [Vector2<f64>; 4],
}

/// Settings of [`PnpSolver`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PnpConfig {
    /// Levenberg–Marquardt iterations per refinement (count, default 20; 3–6 are typical).
    pub max_iterations: usize,
    /// Floor of the per-tag rejection threshold: a tag whose own RMS corner residual exceeds
    /// max(this, `outlier_sigma_factor` × robust σ) is rejected (pixels, default 1.0).
    pub outlier_tag_rms_px: f64,
    /// k of the rejection threshold k × 1.4826 × median of the per-tag RMS residuals (dimensionless,
    /// default 4.0).
    pub outlier_sigma_factor: f64,
    /// Fewest tags for a pose; rejection never goes below it (count, default 2: one tag works
    /// mathematically but is about 20× worse conditioned in tilt).
    pub min_tags: usize,
}

impl Default for PnpConfig {
    fn default() -> Self {
        Self {
            max_iterations: 20,
            outlier_tag_rms_px: 1.0,
            outlier_sigma_factor: 4.0,
            min_tags: 2,
        }
    }
}

impl PnpConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), PnpError> {
        let invalid =
            |field, value: String, rule| Err(PnpError::InvalidConfig { field, value, rule });
        if self.max_iterations == 0 {
            return invalid(
                "max_iterations",
                self.max_iterations.to_string(),
                "must be ≥ 1",
            );
        }
        if !(self.outlier_tag_rms_px.is_finite() && self.outlier_tag_rms_px > 0.0) {
            return invalid(
                "outlier_tag_rms_px",
                self.outlier_tag_rms_px.to_string(),
                "must be finite and > 0 px",
            );
        }
        if !(self.outlier_sigma_factor.is_finite() && self.outlier_sigma_factor > 0.0) {
            return invalid(
                "outlier_sigma_factor",
                self.outlier_sigma_factor.to_string(),
                "must be finite and > 0",
            );
        }
        if self.min_tags == 0 {
            return invalid("min_tags", self.min_tags.to_string(), "must be ≥ 1");
        }
        Ok(())
    }
}

/// Why no pose could be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PnpError {
    /// Fewer usable tags than `min_tags` (tags with a non-finite or non-undistortable corner are unusable).
    #[error("pose needs at least {needed} usable tags but {seen} were given")]
    TooFewTags {
        /// Usable tags offered.
        seen: usize,
        /// `min_tags`.
        needed: usize,
    },
    /// The correspondences do not determine a pose.
    #[error("degenerate geometry: {reason}")]
    Degenerate {
        /// What is degenerate.
        reason: &'static str,
    },
    /// Levenberg–Marquardt ran out of iterations (or of damping) before its step became small.
    #[error("pose refinement did not converge in {iterations} iterations (last step {step_px:e} px RMS)")]
    NotConverged {
        /// Iterations spent.
        iterations: usize,
        /// RMS corner motion of the last step, pixels.
        step_px: f64,
    },
    /// An input or intermediate quantity is NaN or infinite.
    #[error("non-finite {what}")]
    NonFinite {
        /// Which quantity.
        what: &'static str,
    },
    /// A [`PnpConfig`] field is out of range.
    #[error("invalid PnP configuration: `{field}` = {value}: {rule}")]
    InvalidConfig {
        /// The offending field.
        field: &'static str,
        /// The value as given.
        value: String,
        /// What the value must satisfy.
        rule: &'static str,
    },
}

/// A plate pose with its quality figures.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseEstimate {
    /// X_cam = R·X_plate + t, metres.
    pub camera_from_plate: Isometry3<f64>,
    /// Radial RMS reprojection error over the used corners, sqrt(mean |r|²) per corner, pixels.
    pub rms_px: f64,
    /// Number of tags in the final solve.
    pub tags_used: usize,
    /// Ids of the tags in the final solve, in input order.
    pub used_ids: Vec<u32>,
    /// Ids of the offered tags left out (outliers and unusable corners), in input order.
    pub rejected_ids: Vec<u32>,
    /// Covariance of [δrotvec; δt] (left perturbation R ← exp(δθ)R, t ← t + δt; rad, m), σ²(JᵀJ)⁻¹ with
    /// σ² = SSR/(2N − 6) over the N used corners.
    pub covariance: Matrix6<f64>,
    /// Levenberg–Marquardt iterations spent in this solve, over all starts and re-solves.
    pub iterations: usize,
}

impl PoseEstimate {
    /// An empty estimate (identity pose) whose buffers [`PnpSolver::solve_into`] fills.
    pub fn empty() -> Self {
        Self {
            camera_from_plate: Isometry3::identity(),
            rms_px: f64::NAN,
            tags_used: 0,
            used_ids: Vec::new(),
            rejected_ids: Vec::new(),
            covariance: Matrix6::zeros(),
            iterations: 0,
        }
    }

    /// Per-axis 1σ of the rotation vector (rad) and translation (m) from the covariance.
    pub fn sigma(&self) -> (Vector3<f64>, Vector3<f64>) {
        let d = self.covariance.diagonal().map(f64::sqrt);
        (
            d.fixed_rows::<3>(0).into_owned(),
            d.fixed_rows::<3>(3).into_owned(),
        )
    }
}

/// One usable tag, in solver form.
#[derive(Clone, Copy, Debug)]
struct TagObs {
    /// Position in the caller's slice.
    index: usize,
    object: [Vector3<f64>; 4],
    image: [Vector2<f64>; 4],
    normalized: [Vector2<f64>; 4],
    active: bool,
    rms_px: f64,
}

#[derive(Clone, Copy, Debug)]
struct Pose {
    q: UnitQuaternion<f64>,
    t: Vector3<f64>,
}

/// A converged refinement.
#[derive(Clone, Copy, Debug)]
struct Refined {
    pose: Pose,
    /// Sum of squared residual components, px².
    ssr: f64,
    /// JᵀJ at `pose`.
    jtj: Matrix6<f64>,
    corners: usize,
    iterations: usize,
}

/// Robust pooled pose solver; keeps its scratch buffers between calls.
#[derive(Clone, Debug)]
pub struct PnpSolver {
    cfg: PnpConfig,
    obs: Vec<TagObs>,
    /// Whether `obs[..].normalized` holds the undistorted corners yet.
    normalized_ready: bool,
    scratch: Vec<f64>,
}

impl PnpSolver {
    /// A solver with a validated configuration.
    pub fn new(cfg: PnpConfig) -> Result<Self, PnpError> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            obs: Vec::new(),
            normalized_ready: false,
            scratch: Vec::new(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PnpConfig {
        &self.cfg
    }

    /// Robust pooled pose from all correspondences; `initial` (e.g. last frame's pose) skips the
    /// closed-form initialisation when its refinement already fits (RMS ≤ `outlier_tag_rms_px`),
    /// otherwise the lower-cost start wins.
    pub fn solve(
        &mut self,
        camera: &CameraModel,
        tags: &[TagCorrespondence],
        initial: Option<&Isometry3<f64>>,
    ) -> Result<PoseEstimate, PnpError> {
        let mut out = PoseEstimate::empty();
        self.solve_into(camera, tags, initial, &mut out)?;
        Ok(out)
    }

    /// [`PnpSolver::solve`] into `out`, reusing its id buffers: allocation-free once warmed up. On error
    /// `out` is unspecified.
    pub fn solve_into(
        &mut self,
        camera: &CameraModel,
        tags: &[TagCorrespondence],
        initial: Option<&Isometry3<f64>>,
        out: &mut PoseEstimate,
    ) -> Result<(), PnpError> {
        let initial = match initial {
            Some(p) if !is_finite_pose(p) => {
                return Err(PnpError::NonFinite {
                    what: "initial pose",
                })
            }
            Some(p) => Some(Pose {
                q: p.rotation,
                t: p.translation.vector,
            }),
            None => None,
        };
        self.load(camera, tags);
        let needed = self.cfg.min_tags;
        if self.obs.len() < needed {
            return Err(PnpError::TooFewTags {
                seen: self.obs.len(),
                needed,
            });
        }

        let mut iterations = 0;
        let mut best: Option<Refined> = None;
        let mut first_err = None;
        if let Some(p) = initial {
            match self.refine(camera, p) {
                Ok(r) => {
                    iterations += r.iterations;
                    best = Some(r);
                }
                Err(e) => first_err = Some(e),
            }
        }
        // A start of the caller's that already fits to within the rejection floor makes the closed form
        // redundant; the mirror check below still guards against it being on the wrong branch.
        let fits = |r: &Refined| (r.ssr / r.corners as f64).sqrt() <= self.cfg.outlier_tag_rms_px;
        if !best.as_ref().is_some_and(fits) {
            self.ensure_normalized(camera);
            match self.closed_form().and_then(|p| self.refine(camera, p)) {
                Ok(r) => {
                    iterations += r.iterations;
                    if best.as_ref().is_none_or(|b| r.ssr < b.ssr) {
                        best = Some(r);
                    }
                }
                Err(e) => {
                    if best.is_none() {
                        return Err(first_err.unwrap_or(e));
                    }
                }
            }
        }
        let mut cur = best.ok_or(PnpError::NonFinite { what: "pose" })?;
        cur = self.resolve_ambiguity(camera, cur, &mut iterations)?;

        let mut rejected_any = false;
        for _ in 0..MAX_REJECTION_ROUNDS {
            if !self.update_inliers(camera, &cur.pose)? {
                break;
            }
            rejected_any = true;
            cur = self.refine(camera, cur.pose)?;
            iterations += cur.iterations;
        }
        if rejected_any {
            cur = self.resolve_ambiguity(camera, cur, &mut iterations)?;
        }

        let dof = 2 * cur.corners;
        let sigma2 = if dof > 6 {
            cur.ssr / (dof - 6) as f64
        } else {
            f64::NAN
        };
        let inv = Cholesky::new(cur.jtj)
            .map(|c| c.inverse())
            .ok_or(PnpError::Degenerate {
                reason: "the pose is not observable from these corners (JᵀJ is singular)",
            })?;
        out.camera_from_plate = Isometry3::from_parts(Translation3::from(cur.pose.t), cur.pose.q);
        out.rms_px = (cur.ssr / cur.corners as f64).sqrt();
        out.covariance = inv * sigma2;
        out.iterations = iterations;
        out.used_ids.clear();
        out.rejected_ids.clear();
        // `obs` keeps input order, so one merge pass over the input gives both lists in input order.
        let mut next = self.obs.iter().peekable();
        for (i, tag) in tags.iter().enumerate() {
            match next.peek() {
                Some(o) if o.index == i => {
                    if o.active {
                        out.used_ids.push(tag.tag_id);
                    } else {
                        out.rejected_ids.push(tag.tag_id);
                    }
                    next.next();
                }
                _ => out.rejected_ids.push(tag.tag_id),
            }
        }
        out.tags_used = out.used_ids.len();
        Ok(())
    }

    /// Fills `obs` with the usable tags: finite corners that all undistort.
    fn load(&mut self, camera: &CameraModel, tags: &[TagCorrespondence]) {
        // Only the closed-form start needs undistorted points, and a tracked frame with a good prior
        // skips it. On a lens that never folds back every finite pixel undistorts, so the (Newton)
        // undistortion waits until the closed form asks for it; a folding lens needs it now, to drop
        // the corners on the wrong branch.
        let folds = camera.monotonic_radius().is_finite();
        let undistorter = camera.undistorter();
        self.obs.clear();
        'tags: for (index, tag) in tags.iter().enumerate() {
            let mut normalized = [Vector2::repeat(f64::NAN); 4];
            for ((xn, p), uv) in normalized.iter_mut().zip(&tag.object).zip(&tag.image) {
                if !(p.iter().all(|v| v.is_finite()) && uv.x.is_finite() && uv.y.is_finite()) {
                    continue 'tags;
                }
                if folds {
                    match undistorter.pixel_to_normalized(*uv) {
                        Some(x) => *xn = x,
                        None => continue 'tags,
                    }
                }
            }
            self.obs.push(TagObs {
                index,
                object: tag.object,
                image: tag.image,
                normalized,
                active: true,
                rms_px: 0.0,
            });
        }
        self.normalized_ready = folds;
    }

    /// Undistorts the corners [`PnpSolver::load`] left for later; a tag whose corners do not undistort
    /// is set inactive.
    fn ensure_normalized(&mut self, camera: &CameraModel) {
        if self.normalized_ready {
            return;
        }
        let undistorter = camera.undistorter();
        for o in &mut self.obs {
            for k in 0..4 {
                match undistorter.pixel_to_normalized(o.image[k]) {
                    Some(x) => o.normalized[k] = x,
                    None => o.active = false,
                }
            }
        }
        self.normalized_ready = true;
    }

    /// Corners of the active tags as (object point, undistorted normalised image point).
    fn active_corners(&self) -> impl Iterator<Item = (Vector3<f64>, Vector2<f64>)> + '_ {
        self.obs
            .iter()
            .filter(|o| o.active)
            .flat_map(|o| (0..4).map(move |k| (o.object[k], o.normalized[k])))
    }

    /// Centroid and principal axes (columns, the last one the plane normal) of the active object points.
    fn plane_frame(&self) -> Result<(Vector3<f64>, Matrix3<f64>), PnpError> {
        let n = self.active_corners().count() as f64;
        let centroid = self
            .active_corners()
            .fold(Vector3::zeros(), |a, (p, _)| a + p)
            / n;
        let scatter = self.active_corners().fold(Matrix3::zeros(), |a, (p, _)| {
            let d = p - centroid;
            a + d * d.transpose()
        });
        let eig = SymmetricEigen::new(scatter);
        let mut idx = [0usize, 1, 2];
        idx.sort_unstable_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let (l1, l2) = (eig.eigenvalues[idx[0]], eig.eigenvalues[idx[1]]);
        if !(l1 > 0.0 && l2 > COLLINEAR_REL * l1) {
            return Err(PnpError::Degenerate {
                reason: "the object points are collinear or coincident",
            });
        }
        let e1: Vector3<f64> = eig.eigenvectors.column(idx[0]).into_owned();
        let e2: Vector3<f64> = eig.eigenvectors.column(idx[1]).into_owned();
        Ok((centroid, Matrix3::from_columns(&[e1, e2, e1.cross(&e2)])))
    }

    /// Homography-based start from the active tags.
    fn closed_form(&self) -> Result<Pose, PnpError> {
        // Work in the object points' plane frame, so any planar layout (not only z = 0) gets a homography.
        let (centroid, plane) = self.plane_frame()?;
        let to_plane = |p: Vector3<f64>| {
            let d = plane.transpose() * (p - centroid);
            Vector2::new(d.x, d.y)
        };
        let n = self.active_corners().count() as f64;

        // Hartley normalisation: centred, mean distance √2, on both sides.
        let obj_mean_dist = self
            .active_corners()
            .map(|(p, _)| to_plane(p).norm())
            .sum::<f64>()
            / n;
        let img_mean = self
            .active_corners()
            .fold(Vector2::zeros(), |a, (_, x)| a + x)
            / n;
        let img_mean_dist = self
            .active_corners()
            .map(|(_, x)| (x - img_mean).norm())
            .sum::<f64>()
            / n;
        if !(obj_mean_dist > 0.0 && img_mean_dist > 0.0) {
            return Err(PnpError::Degenerate {
                reason: "the image points coincide",
            });
        }
        let so = std::f64::consts::SQRT_2 / obj_mean_dist;
        let si = std::f64::consts::SQRT_2 / img_mean_dist;

        // DLT with h33 = 1: the plane centroid maps near the normalised image centroid (the origin), so
        // h33 is far from zero and fixing it loses no solution.
        let mut ata = SMatrix::<f64, 8, 8>::zeros();
        let mut atb = SVector::<f64, 8>::zeros();
        for (p, x) in self.active_corners() {
            let a = to_plane(p) * so;
            let b = (x - img_mean) * si;
            // The two rows are [a, 1, 0, 0, 0, −b.x·a] and [0, 0, 0, a, 1, −b.y·a]; accumulate the upper
            // triangle only, exploiting their zeros.
            let rows = [
                [a.x, a.y, 1.0, -b.x * a.x, -b.x * a.y],
                [a.x, a.y, 1.0, -b.y * a.x, -b.y * a.y],
            ];
            let (idx_of, rhs) = ([[0, 1, 2, 6, 7], [3, 4, 5, 6, 7]], [b.x, b.y]);
            for (row, (idx, y)) in rows.iter().zip(idx_of.iter().zip(rhs)) {
                for p in 0..5 {
                    for q in p..5 {
                        ata[(idx[p], idx[q])] += row[p] * row[q];
                    }
                    atb[idx[p]] += row[p] * y;
                }
            }
        }
        ata.fill_lower_triangle_with_upper_triangle();
        let chol = Cholesky::new(ata).ok_or(PnpError::Degenerate {
            reason: "the homography is rank-deficient",
        })?;
        let diag = chol.l_dirty().diagonal();
        if diag.min().is_nan() || diag.min() <= HOMOGRAPHY_PIVOT_REL * diag.max() {
            return Err(PnpError::Degenerate {
                reason: "the homography is rank-deficient",
            });
        }
        let h = chol.solve(&atb);
        let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], 1.0);
        let t_img_inv = Matrix3::new(
            1.0 / si,
            0.0,
            img_mean.x,
            0.0,
            1.0 / si,
            img_mean.y,
            0.0,
            0.0,
            1.0,
        );
        let t_obj = Matrix3::new(so, 0.0, 0.0, 0.0, so, 0.0, 0.0, 0.0, 1.0);
        let hm = t_img_inv * hn * t_obj;
        if !hm.iter().all(|v| v.is_finite()) {
            return Err(PnpError::NonFinite { what: "homography" });
        }

        // H ∝ [r1 r2 t]; the sign puts the plate in front of the camera.
        let (c1, c2, c3) = (
            hm.column(0).into_owned(),
            hm.column(1).into_owned(),
            hm.column(2).into_owned(),
        );
        let mut scale = 2.0 / (c1.norm() + c2.norm());
        if c3.z < 0.0 {
            scale = -scale;
        }
        let (r1, r2, t) = (c1 * scale, c2 * scale, c3 * scale);
        let r_plane = nearest_rotation(&Matrix3::from_columns(&[r1, r2, r1.cross(&r2)])).ok_or(
            PnpError::Degenerate {
                reason: "the homography does not decompose into a rotation",
            },
        )?;
        let r = r_plane * plane.transpose();
        let rot = nalgebra::Rotation3::from_matrix_unchecked(r);
        Ok(Pose {
            q: UnitQuaternion::from_rotation_matrix(&rot),
            t: t - r * centroid,
        })
    }

    /// Tries the other solution of the planar pose ambiguity and keeps the better of the two.
    ///
    /// Mirroring the plate normal about the line of sight to the centroid leaves the image unchanged to
    /// first order, so near fronto-parallel views of a small patch have two minima of similar cost. The
    /// mirror is refined only when its cost is within `MIRROR_RATIO` of the current fit (or of a
    /// noise floor): where perspective already tells the two apart by that much, the current pose came
    /// from the homography or from a start of the caller's that fits, and the mirror is no contender.
    fn resolve_ambiguity(
        &self,
        camera: &CameraModel,
        cur: Refined,
        iterations: &mut usize,
    ) -> Result<Refined, PnpError> {
        let (centroid, plane) = self.plane_frame()?;
        let mirrored = mirror(&cur.pose, &centroid, &plane.column(2).into_owned());
        let floor = cur.corners as f64 * MIRROR_FLOOR_PX * MIRROR_FLOOR_PX;
        let contender = self
            .cost(camera, &mirrored)
            .is_some_and(|c| c < MIRROR_RATIO * cur.ssr.max(floor));
        if contender {
            if let Ok(r) = self.refine(camera, mirrored) {
                *iterations += r.iterations;
                if r.ssr < cur.ssr {
                    return Ok(r);
                }
            }
        }
        Ok(cur)
    }

    /// Normal equations JᵀJ, Jᵀr and the SSR over the active corners; `None` if a corner is behind the camera.
    fn linearize(
        &self,
        camera: &CameraModel,
        pose: &Pose,
    ) -> Option<(Matrix6<f64>, Vector6<f64>, f64, usize)> {
        let rot = pose.q.to_rotation_matrix();
        let r = rot.matrix();
        // Upper triangle of JᵀJ, row-major: the symmetric half is all the work a rank-1 update needs.
        let mut upper = [0.0_f64; 21];
        let mut jtr = [0.0_f64; 6];
        let mut ssr = 0.0;
        let mut n = 0;
        for o in self.obs.iter().filter(|o| o.active) {
            for k in 0..4 {
                let a = r * o.object[k];
                let (uv, jp) = camera.project_with_jacobian(&(a + pose.t))?;
                let res = uv - o.image[k];
                ssr += res.norm_squared();
                n += 1;
                for row in 0..2 {
                    let j = Vector3::new(jp[(row, 0)], jp[(row, 1)], jp[(row, 2)]);
                    // Left perturbation: d(exp(δθ)·a)/dδθ = −[a]×, and row·(−[a]×) = a × row.
                    let w = a.cross(&j);
                    let f = [w.x, w.y, w.z, j.x, j.y, j.z];
                    let mut idx = 0;
                    for p in 0..6 {
                        for q in p..6 {
                            upper[idx] += f[p] * f[q];
                            idx += 1;
                        }
                        jtr[p] += f[p] * res[row];
                    }
                }
            }
        }
        Some((symmetric6(&upper), Vector6::from(jtr), ssr, n))
    }

    /// SSR over the active corners; `None` if a corner is behind the camera.
    fn cost(&self, camera: &CameraModel, pose: &Pose) -> Option<f64> {
        let rot = pose.q.to_rotation_matrix();
        let mut ssr = 0.0;
        for o in self.obs.iter().filter(|o| o.active) {
            for k in 0..4 {
                let uv = camera.project(&(rot * o.object[k] + pose.t))?;
                ssr += (uv - o.image[k]).norm_squared();
            }
        }
        Some(ssr)
    }

    /// Levenberg–Marquardt from `start` over the active tags.
    fn refine(&self, camera: &CameraModel, start: Pose) -> Result<Refined, PnpError> {
        let behind = || PnpError::Degenerate {
            reason: "a corner lies behind the camera at the start pose",
        };
        let mut pose = start;
        let (mut jtj, mut jtr, mut ssr, corners) =
            self.linearize(camera, &pose).ok_or_else(behind)?;
        if !ssr.is_finite() {
            return Err(PnpError::NonFinite {
                what: "reprojection error",
            });
        }
        let mut lambda = LM_LAMBDA0;
        let mut last_step_px = f64::INFINITY;
        let step_size = |delta: &Vector6<f64>, jtj: &Matrix6<f64>| {
            (delta.dot(&(jtj * delta)) / corners as f64).sqrt()
        };
        for it in 1..=self.cfg.max_iterations {
            loop {
                if lambda > LM_LAMBDA_MAX {
                    return Err(PnpError::NotConverged {
                        iterations: it,
                        step_px: last_step_px,
                    });
                }
                let mut a = jtj;
                for i in 0..6 {
                    a[(i, i)] += lambda * jtj[(i, i)].max(f64::MIN_POSITIVE);
                }
                let Some(chol) = Cholesky::new(a) else {
                    lambda *= 10.0;
                    continue;
                };
                let delta = chol.solve(&(-jtr));
                let step_px = step_size(&delta, &jtj);
                let cand = Pose {
                    q: UnitQuaternion::from_scaled_axis(delta.fixed_rows::<3>(0).into_owned())
                        * pose.q,
                    t: pose.t + delta.fixed_rows::<3>(3),
                };
                match self.cost(camera, &cand) {
                    Some(c) if c <= ssr && step_px < STEP_TOL_PX => {
                        // Converged: JᵀJ moves by O(step) relative, far below what the covariance
                        // needs, so skip re-linearising.
                        return Ok(Refined {
                            pose: cand,
                            ssr: c,
                            jtj,
                            corners,
                            iterations: it,
                        });
                    }
                    Some(c) if c <= ssr => {
                        pose = cand;
                        last_step_px = step_px;
                        lambda = (lambda * 0.1).max(1e-12);
                        break;
                    }
                    _ => {
                        // At the minimum, round-off can keep even the tiny Gauss–Newton step from
                        // lowering the cost: that is convergence, not a reason for more damping.
                        let gn = Cholesky::new(jtj).map(|c| c.solve(&(-jtr)));
                        if gn.is_some_and(|d| step_size(&d, &jtj) < STEP_TOL_PX) {
                            return Ok(Refined {
                                pose,
                                ssr,
                                jtj,
                                corners,
                                iterations: it,
                            });
                        }
                        lambda *= 10.0;
                    }
                }
            }
            let (h, g, s, _) = self.linearize(camera, &pose).ok_or_else(behind)?;
            (jtj, jtr, ssr) = (h, g, s);
            if !ssr.is_finite() {
                return Err(PnpError::NonFinite {
                    what: "reprojection error",
                });
            }
        }
        if last_step_px < LOOSE_STEP_TOL_PX {
            Ok(Refined {
                pose,
                ssr,
                jtj,
                corners,
                iterations: self.cfg.max_iterations,
            })
        } else {
            Err(PnpError::NotConverged {
                iterations: self.cfg.max_iterations,
                step_px: last_step_px,
            })
        }
    }

    /// Recomputes every usable tag's RMS at `pose` and the inlier set; `true` if the set changed.
    fn update_inliers(&mut self, camera: &CameraModel, pose: &Pose) -> Result<bool, PnpError> {
        let rot = pose.q.to_rotation_matrix();
        self.scratch.clear();
        for o in &mut self.obs {
            let mut s = 0.0;
            for k in 0..4 {
                s += match camera.project(&(rot * o.object[k] + pose.t)) {
                    Some(uv) => (uv - o.image[k]).norm_squared(),
                    None => f64::INFINITY,
                };
            }
            o.rms_px = (s / 4.0).sqrt();
            self.scratch.push(o.rms_px);
        }
        let n = self.scratch.len();
        self.scratch.sort_unstable_by(f64::total_cmp);
        let median = if n % 2 == 1 {
            self.scratch[n / 2]
        } else {
            0.5 * (self.scratch[n / 2 - 1] + self.scratch[n / 2])
        };
        let mut threshold = self
            .cfg
            .outlier_tag_rms_px
            .max(self.cfg.outlier_sigma_factor * MAD_TO_SIGMA * median);
        let inliers = self.scratch.iter().filter(|&&r| r <= threshold).count();
        if inliers < self.cfg.min_tags {
            // Keep the best min_tags instead (ties may admit a few more).
            threshold = self.scratch[self.cfg.min_tags.min(n) - 1];
        }
        if !threshold.is_finite() {
            return Err(PnpError::NonFinite {
                what: "per-tag residual",
            });
        }
        let mut changed = false;
        for o in &mut self.obs {
            let keep = o.rms_px <= threshold;
            changed |= keep != o.active;
            o.active = keep;
        }
        Ok(changed)
    }
}

/// The symmetric 6×6 matrix whose upper triangle, row-major, is `upper`.
fn symmetric6(upper: &[f64; 21]) -> Matrix6<f64> {
    let mut m = Matrix6::zeros();
    let mut idx = 0;
    for p in 0..6 {
        for q in p..6 {
            m[(p, q)] = upper[idx];
            m[(q, p)] = upper[idx];
            idx += 1;
        }
    }
    m
}

/// Whether every component of `p` is finite.
pub(crate) fn is_finite_pose(p: &Isometry3<f64>) -> bool {
    p.translation
        .vector
        .iter()
        .chain(p.rotation.coords.iter())
        .all(|v| v.is_finite())
}

/// The planar-ambiguity twin of `pose`: the plate normal `normal` (plate frame) mirrored about the line of
/// sight to `centroid`, which stays where it is. R_b = (I − 2vvᵀ)·R·(I − 2nnᵀ), a proper rotation as the
/// product of two reflections.
fn mirror(pose: &Pose, centroid: &Vector3<f64>, normal: &Vector3<f64>) -> Pose {
    let r = pose.q.to_rotation_matrix().into_inner();
    let c_cam = r * centroid + pose.t;
    let v = c_cam.normalize();
    let rb = (Matrix3::identity() - 2.0 * v * v.transpose())
        * r
        * (Matrix3::identity() - 2.0 * normal * normal.transpose());
    let q = UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(rb));
    Pose {
        q,
        t: c_cam - rb * centroid,
    }
}

/// The rotation closest (Frobenius) to `m`, via SVD.
fn nearest_rotation(m: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let svd = m.svd(true, true);
    let (mut u, v_t) = (svd.u?, svd.v_t?);
    if (u * v_t).determinant() < 0.0 {
        u.column_mut(2).neg_mut();
    }
    let r = u * v_t;
    r.iter().all(|v| v.is_finite()).then_some(r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    const MM: f64 = 1e-3;

    fn camera() -> CameraModel {
        CameraModel::simulated_tip()
    }

    /// The shared data set's board: a 4×4 cluster at 2.4 mm pitch plus 19 tangential tags on a 9 mm ring.
    fn board() -> Vec<(u32, [Vector3<f64>; 4])> {
        let mut tags = Vec::new();
        let mut place = |id: u32, x: f64, y: f64, theta: f64| {
            let (s, c) = theta.sin_cos();
            let corners = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                .map(|(u, v)| Vector3::new(x + c * u - s * v, y + s * u + c * v, 0.0) * MM);
            tags.push((id, corners));
        };
        for j in 0..4 {
            for i in 0..4 {
                place(
                    4 * j + i,
                    -3.6 + 2.4 * f64::from(i),
                    -3.6 + 2.4 * f64::from(j),
                    0.0,
                );
            }
        }
        for k in 0..19 {
            let a = std::f64::consts::TAU * f64::from(k) / 19.0;
            place(16 + k, 9.0 * a.cos(), 9.0 * a.sin(), a);
        }
        tags
    }

    fn random_pose(rng: &mut ChaCha8Rng) -> Isometry3<f64> {
        let tilt = 6f64.to_radians();
        let rot = Vector3::new(
            rng.random_range(-tilt..tilt),
            rng.random_range(-tilt..tilt),
            rng.random_range(-10f64.to_radians()..10f64.to_radians()),
        );
        let t = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(9.5..10.5),
        ) * MM;
        Isometry3::from_parts(t.into(), UnitQuaternion::from_scaled_axis(rot))
    }

    fn observe(
        cam: &CameraModel,
        pose: &Isometry3<f64>,
        board: &[(u32, [Vector3<f64>; 4])],
        noise_px: f64,
        rng: &mut ChaCha8Rng,
    ) -> Vec<TagCorrespondence> {
        let normal = Normal::new(0.0, noise_px.max(f64::MIN_POSITIVE)).unwrap();
        board
            .iter()
            .map(|(id, object)| {
                let image = object.map(|p| {
                    let uv = cam
                        .project(&(pose * nalgebra::Point3::from(p)).coords)
                        .unwrap();
                    assert!(
                        uv.x > 0.0 && uv.x < 639.0 && uv.y > 0.0 && uv.y < 479.0,
                        "{uv:?}"
                    );
                    if noise_px > 0.0 {
                        uv + Vector2::new(normal.sample(rng), normal.sample(rng))
                    } else {
                        uv
                    }
                });
                TagCorrespondence {
                    tag_id: *id,
                    object: *object,
                    image,
                }
            })
            .collect()
    }

    /// (translation error m, rotation error vector rad: log(R_est R_trueᵀ), the left perturbation).
    fn pose_error(est: &Isometry3<f64>, truth: &Isometry3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        (
            est.translation.vector - truth.translation.vector,
            (est.rotation * truth.rotation.inverse()).scaled_axis(),
        )
    }

    #[test]
    fn noiseless_corners_give_the_exact_pose() {
        let cam = camera();
        let board = board();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut solver = PnpSolver::new(PnpConfig::default()).unwrap();
        let (mut worst_t, mut worst_r, mut worst_it) = (0.0_f64, 0.0_f64, 0);
        for _ in 0..100 {
            let truth = random_pose(&mut rng);
            let tags = observe(&cam, &truth, &board, 0.0, &mut rng);
            let est = solver.solve(&cam, &tags, None).unwrap();
            let (dt, dr) = pose_error(&est.camera_from_plate, &truth);
            worst_t = worst_t.max(dt.norm());
            worst_r = worst_r.max(dr.norm());
            worst_it = worst_it.max(est.iterations);
            assert_eq!(est.tags_used, 35);
            assert!(est.rejected_ids.is_empty());
            assert!(est.rms_px < 1e-9, "{}", est.rms_px);
        }
        assert!(
            worst_t < 1e-9 && worst_r < 1e-9,
            "worst {worst_t:e} m, {worst_r:e} rad"
        );
        assert!(worst_it <= 10, "{worst_it} iterations");
    }

    #[test]
    fn covariance_predicts_the_noise_spread() {
        let cam = camera();
        let board = board();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let truth = random_pose(&mut rng);
        let mut solver = PnpSolver::new(PnpConfig::default()).unwrap();
        let trials = 200;
        let mut errors = Vec::new();
        let mut predicted = Vector6::zeros();
        for _ in 0..trials {
            let tags = observe(&cam, &truth, &board, 0.1, &mut rng);
            let est = solver.solve(&cam, &tags, None).unwrap();
            assert_eq!(
                est.tags_used, 35,
                "a clean tag was rejected: {:?}",
                est.rejected_ids
            );
            let (dt, dr) = pose_error(&est.camera_from_plate, &truth);
            errors.push(Vector6::new(dr.x, dr.y, dr.z, dt.x, dt.y, dt.z));
            predicted += est.covariance.diagonal().map(f64::sqrt);
        }
        let predicted = predicted / f64::from(trials);
        for axis in 0..6 {
            let empirical =
                (errors.iter().map(|e| e[axis] * e[axis]).sum::<f64>() / f64::from(trials)).sqrt();
            let ratio = empirical / predicted[axis];
            assert!(
                (1.0 / 1.5..1.5).contains(&ratio),
                "axis {axis}: empirical {empirical:e} vs predicted {:e}",
                predicted[axis]
            );
            let mut abs: Vec<f64> = errors.iter().map(|e| e[axis].abs()).collect();
            abs.sort_by(f64::total_cmp);
            let median = abs[abs.len() / 2];
            assert!(
                median < 3.0 * predicted[axis] && median > predicted[axis] / 3.0,
                "axis {axis}: median {median:e}"
            );
        }
        // The research note's linearised figures (1 px: 5.9 µm in-plane, 8.1 µm in z, 1.57 mrad tilt)
        // scale to 0.1 px here.
        assert!(
            (0.3e-6..1.0e-6).contains(&predicted[3]),
            "{:e}",
            predicted[3]
        );
        assert!(
            (0.05e-3..0.3e-3).contains(&predicted[0]),
            "{:e}",
            predicted[0]
        );
    }

    #[test]
    fn displaced_tags_are_rejected() {
        let cam = camera();
        let board = board();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut solver = PnpSolver::new(PnpConfig::default()).unwrap();
        for _ in 0..20 {
            let truth = random_pose(&mut rng);
            let mut tags = observe(&cam, &truth, &board, 0.1, &mut rng);
            let mut bad: Vec<u32> = Vec::new();
            while bad.len() < 3 {
                let id = rng.random_range(0..35u32);
                if !bad.contains(&id) {
                    bad.push(id);
                }
            }
            bad.sort_unstable();
            let clean: Vec<TagCorrespondence> = tags
                .iter()
                .copied()
                .filter(|t| !bad.contains(&t.tag_id))
                .collect();
            for t in tags.iter_mut().filter(|t| bad.contains(&t.tag_id)) {
                for c in &mut t.image {
                    let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                    *c += Vector2::new(a.cos(), a.sin()) * 5.0;
                }
            }
            let est = solver.solve(&cam, &tags, None).unwrap();
            assert_eq!(est.rejected_ids, bad);
            assert_eq!(est.tags_used, 32);
            let reference = solver.solve(&cam, &clean, None).unwrap();
            let (dt, dr) = pose_error(&est.camera_from_plate, &reference.camera_from_plate);
            // Identical inlier sets: the poses agree to the LM stopping tolerance, far below the noise.
            assert!(dt.norm() < 1e-11 && dr.norm() < 1e-9, "{dt:?} {dr:?}");
            assert!((est.rms_px - reference.rms_px).abs() < 1e-9);
        }
    }

    #[test]
    fn rejection_never_goes_below_min_tags() {
        let cam = camera();
        let board: Vec<_> = board()
            .into_iter()
            .filter(|(id, _)| [5, 6, 9].contains(id))
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let truth = random_pose(&mut rng);
        let mut tags = observe(&cam, &truth, &board, 0.0, &mut rng);
        for t in &mut tags {
            for c in &mut t.image {
                *c += Vector2::new(rng.random_range(-4.0..4.0), rng.random_range(-4.0..4.0));
            }
        }
        let mut solver = PnpSolver::new(PnpConfig {
            min_tags: 2,
            ..PnpConfig::default()
        })
        .unwrap();
        let est = solver.solve(&cam, &tags, None).unwrap();
        assert!(est.tags_used >= 2, "{est:?}");
        assert_eq!(est.used_ids.len() + est.rejected_ids.len(), 3);
    }

    /// The second solution of the planar pose ambiguity (tilt mirrored about the line of sight to `centre`).
    fn mirrored(pose: &Isometry3<f64>, centre: Vector3<f64>) -> Isometry3<f64> {
        let r = pose.rotation.to_rotation_matrix().into_inner();
        let c_cam = r * centre + pose.translation.vector;
        let v = c_cam.normalize();
        let rb = (Matrix3::identity() - 2.0 * v * v.transpose())
            * r
            * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
        let q =
            UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(rb));
        Isometry3::from_parts((c_cam - rb * centre).into(), q)
    }

    #[test]
    fn near_fronto_parallel_pair_resolves_the_ambiguity() {
        let cam = camera();
        let board: Vec<_> = board()
            .into_iter()
            .filter(|(id, _)| [5, 6].contains(id))
            .collect();
        let centre = Vector3::new(0.0, -1.2, 0.0) * MM;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut solver = PnpSolver::new(PnpConfig::default()).unwrap();
        for k in 0..50 {
            let tilt = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                0.0,
            ) * 2f64.to_radians();
            let truth = Isometry3::from_parts(
                Vector3::new(
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-0.5..0.5),
                    10.0,
                )
                .scale(MM)
                .into(),
                UnitQuaternion::from_scaled_axis(tilt + Vector3::z() * 0.1),
            );
            let tags = observe(&cam, &truth, &board, 0.0, &mut rng);
            // Half the time, offer the mirrored branch as the caller's start.
            let wrong = mirrored(&truth, centre);
            let initial = (k % 2 == 1).then_some(&wrong);
            let est = solver.solve(&cam, &tags, initial).unwrap();
            let (dt, dr) = pose_error(&est.camera_from_plate, &truth);
            assert!(
                dt.norm() < 1e-9 && dr.norm() < 1e-9,
                "trial {k}: {dt:?} {dr:?}"
            );
        }
    }

    #[test]
    fn mirrored_local_minimum_is_escaped() {
        // One tag seen at 20° tilt: the mirrored pose is a genuine second minimum, one LM from it
        // alone stays in.
        let cam = camera();
        let board: Vec<_> = board().into_iter().filter(|(id, _)| *id == 5).collect();
        let centre = Vector3::new(-1.2, -1.2, 0.0) * MM;
        let mut solver = PnpSolver::new(PnpConfig {
            min_tags: 1,
            ..PnpConfig::default()
        })
        .unwrap();
        let mut trapped = 0;
        for k in 0..20 {
            let a = f64::from(k) * 0.3;
            let tilt = Vector3::new(a.cos(), a.sin(), 0.0) * 20f64.to_radians();
            let truth = Isometry3::from_parts(
                Vector3::new(0.3, -0.2, 10.0).scale(MM).into(),
                UnitQuaternion::from_scaled_axis(tilt),
            );
            let tags = observe(&cam, &truth, &board, 0.0, &mut ChaCha8Rng::seed_from_u64(0));
            let wrong = mirrored(&truth, centre);
            solver.load(&cam, &tags);
            let start = Pose {
                q: wrong.rotation,
                t: wrong.translation.vector,
            };
            if let Ok(r) = solver.refine(&cam, start) {
                let at = Isometry3::from_parts(r.pose.t.into(), r.pose.q);
                if pose_error(&at, &truth).1.norm() > 1e-3 {
                    trapped += 1;
                }
            }
            for initial in [None, Some(&wrong)] {
                let est = solver.solve(&cam, &tags, initial).unwrap();
                let (dt, dr) = pose_error(&est.camera_from_plate, &truth);
                assert!(
                    dt.norm() < 1e-9 && dr.norm() < 1e-8,
                    "trial {k}: {dt:?} {dr:?}"
                );
            }
        }
        assert!(
            trapped >= 5,
            "the test needs a real second minimum ({trapped} of 20)"
        );
    }

    #[test]
    fn board_plane_need_not_be_z_zero() {
        // The same board on a plane tilted and offset inside the plate frame.
        let cam = camera();
        let shift = Isometry3::from_parts(
            Vector3::new(0.2, -0.1, 0.5).scale(MM).into(),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.2, -0.1, 0.3)),
        );
        let board: Vec<_> = board()
            .into_iter()
            .map(|(id, c)| (id, c.map(|p| (shift * nalgebra::Point3::from(p)).coords)))
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let mut solver = PnpSolver::new(PnpConfig::default()).unwrap();
        for _ in 0..20 {
            let truth = random_pose(&mut rng) * shift.inverse();
            let tags = observe(&cam, &truth, &board, 0.0, &mut rng);
            let est = solver.solve(&cam, &tags, None).unwrap();
            let (dt, dr) = pose_error(&est.camera_from_plate, &truth);
            assert!(dt.norm() < 1e-9 && dr.norm() < 1e-9, "{dt:?} {dr:?}");
        }
    }

    #[test]
    fn too_few_tags_is_an_error() {
        let cam = camera();
        let board = board();
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let truth = random_pose(&mut rng);
        let tags = observe(&cam, &truth, &board, 0.0, &mut rng);
        let mut solver = PnpSolver::new(PnpConfig::default()).unwrap();
        assert_eq!(
            solver.solve(&cam, &tags[..1], None),
            Err(PnpError::TooFewTags { seen: 1, needed: 2 })
        );
        assert_eq!(
            solver.solve(&cam, &[], None),
            Err(PnpError::TooFewTags { seen: 0, needed: 2 })
        );
        // A tag whose pixels cannot be undistorted does not count.
        let mut broken = tags[..2].to_vec();
        broken[1].image[2] = Vector2::new(f64::NAN, 3.0);
        assert_eq!(
            solver.solve(&cam, &broken, None),
            Err(PnpError::TooFewTags { seen: 1, needed: 2 })
        );
        // One tag works mathematically when allowed.
        let mut single = PnpSolver::new(PnpConfig {
            min_tags: 1,
            ..PnpConfig::default()
        })
        .unwrap();
        let est = single.solve(&cam, &tags[5..6], None).unwrap();
        let (dt, dr) = pose_error(&est.camera_from_plate, &truth);
        assert!(dt.norm() < 1e-9 && dr.norm() < 1e-8, "{dt:?} {dr:?}");
    }

    #[test]
    fn collinear_points_are_degenerate() {
        let cam = camera();
        let mut solver = PnpSolver::new(PnpConfig {
            min_tags: 1,
            ..PnpConfig::default()
        })
        .unwrap();
        let object = [0.0, 1.0, 2.0, 3.0].map(|x| Vector3::new(x * MM, 0.0, 0.0));
        let image = [0.0, 1.0, 2.0, 3.0].map(|x| Vector2::new(300.0 + 19.0 * x, 240.0));
        let err = solver
            .solve(
                &cam,
                &[TagCorrespondence {
                    tag_id: 0,
                    object,
                    image,
                }],
                None,
            )
            .unwrap_err();
        assert!(matches!(err, PnpError::Degenerate { .. }), "{err}");
    }

    #[test]
    fn initial_pose_from_the_previous_frame_converges() {
        let cam = camera();
        let board = board();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut solver = PnpSolver::new(PnpConfig::default()).unwrap();
        let base = random_pose(&mut rng);
        let mut pose = base;
        let mut previous = solver
            .solve(&cam, &observe(&cam, &pose, &board, 0.0, &mut rng), None)
            .unwrap();
        for _ in 0..30 {
            // Presses around the rest pose: up to 0.2 mm and 20 mrad from it, so twice that between frames.
            let press = Isometry3::from_parts(
                Vector3::new(
                    rng.random_range(-0.1..0.1),
                    rng.random_range(-0.1..0.1),
                    rng.random_range(-0.2..0.0),
                )
                .scale(MM)
                .into(),
                UnitQuaternion::from_scaled_axis(Vector3::new(
                    rng.random_range(-0.02..0.02),
                    rng.random_range(-0.02..0.02),
                    0.0,
                )),
            );
            pose = base * press;
            let tags = observe(&cam, &pose, &board, 0.0, &mut rng);
            let est = solver
                .solve(&cam, &tags, Some(&previous.camera_from_plate))
                .unwrap();
            let (dt, dr) = pose_error(&est.camera_from_plate, &pose);
            assert!(dt.norm() < 1e-9 && dr.norm() < 1e-9, "{dt:?} {dr:?}");
            previous = est;
        }
        // A wildly wrong start is outvoted by the closed form.
        let far = Isometry3::from_parts(
            Vector3::new(0.0, 0.0, 0.05).into(),
            UnitQuaternion::from_scaled_axis(Vector3::x() * 0.5),
        );
        let est = solver
            .solve(
                &cam,
                &observe(&cam, &pose, &board, 0.0, &mut rng),
                Some(&far),
            )
            .unwrap();
        assert!(pose_error(&est.camera_from_plate, &pose).0.norm() < 1e-9);
        let nan = Isometry3::from_parts(
            Vector3::new(f64::NAN, 0.0, 0.0).into(),
            UnitQuaternion::identity(),
        );
        let err = solver
            .solve(
                &cam,
                &observe(&cam, &pose, &board, 0.0, &mut rng),
                Some(&nan),
            )
            .unwrap_err();
        assert_eq!(
            err,
            PnpError::NonFinite {
                what: "initial pose"
            }
        );
    }

    #[test]
    fn config_validation_and_defaults() {
        assert!(PnpSolver::new(PnpConfig::default()).is_ok());
        let err = PnpSolver::new(PnpConfig {
            min_tags: 0,
            ..PnpConfig::default()
        })
        .unwrap_err();
        assert!(err.to_string().contains("min_tags"), "{err}");
        let err = PnpConfig {
            outlier_tag_rms_px: f64::NAN,
            ..PnpConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(err.to_string().contains("outlier_tag_rms_px"), "{err}");
        let err = PnpConfig {
            outlier_sigma_factor: -1.0,
            ..PnpConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(
            err.to_string().contains("outlier_sigma_factor") && err.to_string().contains("-1"),
            "{err}"
        );
        let err = PnpConfig {
            max_iterations: 0,
            ..PnpConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(err.to_string().contains("max_iterations"), "{err}");
        let partial: PnpConfig = toml::from_str("min_tags = 3").unwrap();
        assert_eq!(
            partial,
            PnpConfig {
                min_tags: 3,
                ..PnpConfig::default()
            }
        );
        assert!(toml::from_str::<PnpConfig>("min_tag = 3").is_err());
    }

    #[test]
    fn solve_into_reuses_buffers() {
        let cam = camera();
        let board = board();
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let mut solver = PnpSolver::new(PnpConfig::default()).unwrap();
        let mut out = PoseEstimate::empty();
        let tags = observe(&cam, &random_pose(&mut rng), &board, 0.1, &mut rng);
        solver.solve_into(&cam, &tags, None, &mut out).unwrap();
        let (ptr, cap) = (out.used_ids.as_ptr(), out.used_ids.capacity());
        let first = out.clone();
        solver.solve_into(&cam, &tags, None, &mut out).unwrap();
        assert_eq!(out, first);
        assert_eq!((out.used_ids.as_ptr(), out.used_ids.capacity()), (ptr, cap));
    }

    /// Cross-check against the independent renderer's ground truth in the shared data set (skipped when
    /// the data set is not next to the workspace).
    #[test]
    fn matches_the_shared_ground_truth() {
        let path = std::path::Path::new(
            &std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR for tests"),
        )
        .join("../../../shared/data/tags/gt.json");
        let Ok(text) = std::fs::read_to_string(&path) else {
            assert!(
                std::env::var("CI").map_or(true, |v| v != "true"),
                "{} is missing and CI=true: the shared-data test must run in CI",
                path.display()
            );
            eprintln!("skipping: {} not found", path.display());
            return;
        };
        let gt: serde_json::Value = serde_json::from_str(&text).unwrap();
        let cam = camera();
        let layout = gt["plate"]["layout"].as_array().unwrap();
        let mut solver = PnpSolver::new(PnpConfig::default()).unwrap();
        let mut checked = 0;
        for frame in gt["frames"].as_array().unwrap() {
            let mut tags = Vec::new();
            for (i, tag) in layout.iter().enumerate() {
                if !frame["in_image"][i].as_bool().unwrap() {
                    continue;
                }
                let (x, y, th) = (
                    tag["cx"].as_f64().unwrap(),
                    tag["cy"].as_f64().unwrap(),
                    tag["theta"].as_f64().unwrap(),
                );
                let (s, c) = th.sin_cos();
                let object = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                    .map(|(u, v)| Vector3::new(x + c * u - s * v, y + s * u + c * v, 0.0) * MM);
                let pts = &frame["corners"][i];
                let image = [0, 1, 2, 3].map(|k| {
                    Vector2::new(pts[k][0].as_f64().unwrap(), pts[k][1].as_f64().unwrap())
                });
                tags.push(TagCorrespondence {
                    tag_id: tag["id"].as_u64().unwrap() as u32,
                    object,
                    image,
                });
            }
            let est = solver.solve(&cam, &tags, None).unwrap();
            let rv = &frame["rvec"];
            let tv = &frame["tvec"];
            let truth = Isometry3::from_parts(
                Vector3::new(
                    tv[0].as_f64().unwrap(),
                    tv[1].as_f64().unwrap(),
                    tv[2].as_f64().unwrap(),
                )
                .scale(MM)
                .into(),
                UnitQuaternion::from_scaled_axis(Vector3::new(
                    rv[0].as_f64().unwrap(),
                    rv[1].as_f64().unwrap(),
                    rv[2].as_f64().unwrap(),
                )),
            );
            let (dt, dr) = pose_error(&est.camera_from_plate, &truth);
            assert!(
                dt.norm() < 1e-8 && dr.norm() < 1e-6,
                "{}: {dt:?} {dr:?} rms {}",
                frame["file"],
                est.rms_px
            );
            assert!(est.rms_px < 1e-4, "{}", est.rms_px);
            checked += 1;
        }
        assert_eq!(checked, 50);
    }

    /// Timing of a 35-tag solve (run with `--ignored --nocapture`).
    #[test]
    #[ignore]
    fn bench_solve_35_tags() {
        let cam = camera();
        let board = board();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let truth = random_pose(&mut rng);
        let sets: Vec<_> = (0..64)
            .map(|_| observe(&cam, &truth, &board, 0.1, &mut rng))
            .collect();
        let mut solver = PnpSolver::new(PnpConfig::default()).unwrap();
        let mut out = PoseEstimate::empty();
        for (label, initial) in [("closed form", None), ("with initial", Some(truth))] {
            let n = 20_000;
            let start = std::time::Instant::now();
            for i in 0..n {
                solver
                    .solve_into(&cam, &sets[i % sets.len()], initial.as_ref(), &mut out)
                    .unwrap();
            }
            let per = start.elapsed().as_secs_f64() / n as f64;
            println!(
                "{label}: {:.1} µs per solve ({} iterations)",
                per * 1e6,
                out.iterations
            );
        }
        let start = std::time::Instant::now();
        let n = 20_000;
        let mut acc = 0.0;
        for i in 0..n {
            let t = &sets[i % sets.len()];
            let u = cam.undistorter();
            for tag in t {
                for c in tag.image {
                    acc += u.pixel_to_normalized(c).map_or(0.0, |x| x.x);
                }
            }
        }
        println!(
            "undistort 140 corners: {:.1} µs ({acc})",
            start.elapsed().as_secs_f64() / n as f64 * 1e6
        );
        solver.load(&cam, &sets[0]);
        let p = Pose {
            q: truth.rotation,
            t: truth.translation.vector,
        };
        let t0 = std::time::Instant::now();
        for _ in 0..n {
            acc += solver.linearize(&cam, &p).unwrap().2;
        }
        println!(
            "linearize: {:.2} µs",
            t0.elapsed().as_secs_f64() / n as f64 * 1e6
        );
        let t0 = std::time::Instant::now();
        for _ in 0..n {
            acc += solver.cost(&cam, &p).unwrap();
        }
        println!(
            "cost: {:.2} µs",
            t0.elapsed().as_secs_f64() / n as f64 * 1e6
        );
        let t0 = std::time::Instant::now();
        for _ in 0..n {
            acc += solver.closed_form().unwrap().t.x;
        }
        println!(
            "closed form: {:.2} µs",
            t0.elapsed().as_secs_f64() / n as f64 * 1e6
        );
        let t0 = std::time::Instant::now();
        for _ in 0..n {
            acc += solver.refine(&cam, p).unwrap().ssr;
        }
        println!(
            "refine from truth: {:.2} µs {acc}",
            t0.elapsed().as_secs_f64() / n as f64 * 1e6
        );
    }
}
