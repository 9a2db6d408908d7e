//! Nut picking (PN, reference-impl.md §6.5): pinch an M36 nut scaled to Ø15.24 mm × 5.8 mm
//! between the index and thumb FingerEye plates and lift it 20 mm.
//!
//! Our twin, against the reference:
//! - The nut is a hexagonal ring of six boxes (across corners 15.24 mm, across flats 13.20 mm, hole
//!   across flats 8.64 mm = 36 mm × 0.24, height 5.8 mm), 10 g. Its local frame has a corner on +x,
//!   so the reference's fixed 30° yaw puts two flats facing ±x, the pinch direction.
//! - Friction: MuJoCo 1.5 on the nut (contacts take the larger geom friction, so 1.5 against the
//!   plates) with the scene's elliptic cones and impratio 10, and a stiffer contact solref. The
//!   reference's PhysX 10/10 is no meaningful MuJoCo coefficient; at 1.5 the expert's ≈ 0.3 N
//!   squeeze per plate holds the 10 g nut with an 8× friction margin.
//! - The nut sits on a small square post (9 × 9 mm, top 35 mm above the table): our plates are
//!   41.7 mm long and reach about 21 mm past their face centre, so a nut lying on the table could
//!   only be touched by the plate edges. The post is narrower than the nut's flats (2.1 mm clearance
//!   per side) and wider than its hole; it moves with the nut's drawn position on two damped slides
//!   (held 0.5 mm above the table so it never touches it). Heights are measured from the post top.
//! - Action, 11-D: [wrist offset target xyz (m, world, from [`crate::SceneConfig::wrist_pos`]),
//!   8 absolute hand-joint targets (rad, [`crate::task::hand_targets`] order)]. The reference feeds its
//!   xyz to damped-least-squares IK on the xArm; our wrist is three position-controlled slides, so our
//!   "IK" is the identity: the xyz goes straight to the slide servos.
//! - Reset: nut x, y uniform over 0.08 × 0.08 m (the reference's range sizes, centred at the world
//!   origin under our hand), yaw 30°; wrist offset x, y uniform within ±40 mm of the nut box centre
//!   and z over a 17 mm range like the reference's U(0.025, 0.042) m, here measured as the height of
//!   the pinch point above the nut's centre and shifted up to U(0.030, 0.047) m so that the open
//!   plates (reaching 21 mm below their centres) start clear of the nut top. The hand starts in the
//!   open pinch pose (index and thumb plates facing each other 35 mm apart along world x).
//! - Success (latched): nut top ≥ 20 mm above the post top AND grasped: the nut centre projects at
//!   5–95 % along the segment between the index and thumb plate-face centres, lies within r + 4 mm
//!   of that line (r = 7.62 mm, in 3-D rather than the reference's xy), and both face centres are
//!   above post top + h/2 + 1 mm.

use nalgebra::{DMatrix, DVector, Isometry3, Point3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::hand::HandConfig;
use crate::physics::State;
use crate::scene::{Scene, SceneConfig};
use crate::task::{hand_targets, Actor, Episode, Evaluation, Task};
use crate::{SimError, HAND_JOINTS};

/// The plate's outer contact-face centre in the plate link frame, m.
const FACE: [f64; 3] = [-0.011, -0.002415, 0.0];

/// The pinch point (midway between the two plate faces) in the palm frame, m: a point both the
/// index and the thumb reach with their faces vertical and opposed along palm x (found by least
/// squares over the pinch point and the 8 joints, see [`pinch_pose`]); 14 cm below the palm, so the
/// palm and the resting middle and ring fingers stay far above the post.
const PINCH_PALM: [f64; 3] = [-0.042, 0.037, -0.14];

/// A pinch pose near [`PINCH_PALM`] at a 20 mm width: the least-squares start.
const PINCH_GUESS: [f64; 8] = [-0.333, 1.612, 0.157, -0.191, 1.259, 0.0, 0.277, -0.277];

/// The 8 action joints as [`HAND_JOINTS`] indices (index leap_0 … leap_3, thumb leap_12 …
/// leap_15), with their ranges, rad.
const ACTION_JOINTS: [(usize, [f64; 2]); 8] = [
    (0, [-1.047, 1.047]),
    (1, [-0.314, 2.23]),
    (2, [-0.506, 1.885]),
    (3, [-0.366, 2.042]),
    (12, [-0.349, 2.094]),
    (13, [-0.47, 2.443]),
    (14, [-1.2, 1.9]),
    (15, [-1.34, 1.88]),
];

/// Contact solref of the nut (time constant 4 ms = 2 time steps, critically damped): with MuJoCo's
/// default 20 ms the squeezed nut's flats sink about 0.4 mm past the plate faces, as much as the
/// plates' own 0.4 mm press that the sensor reads; 4 ms halves that overlap.
const NUT_SOLREF: &str = "0.004 1";

/// Physics steps the scene settles for at reset (0.1 s at 2 ms).
const SETTLE_STEPS: usize = 50;

/// The nut-picking task; every length in m, angles in rad.
#[derive(Clone, Debug, PartialEq)]
pub struct NutTask {
    /// Nut diameter across corners (M36 × 0.24).
    pub across_corners: f64,
    /// Hole diameter across flats (36 mm × 0.24).
    pub hole_across_flats: f64,
    /// Nut height (the reference's z scale 0.20).
    pub height: f64,
    /// Nut mass, kg.
    pub mass: f64,
    /// Nut sliding friction coefficient (MuJoCo, elliptic cones).
    pub friction: f64,
    /// Height of the post top above the table.
    pub support_top: f64,
    /// Half side of the square post.
    pub support_half: f64,
    /// Full widths (x, y) of the uniform nut position box, centred at the world origin.
    pub nut_range: [f64; 2],
    /// The nut's fixed yaw.
    pub nut_yaw: f64,
    /// Half range of the initial wrist x, y offset around the nut box centre.
    pub wrist_xy_half_range: f64,
    /// Range of the initial pinch-point height above the nut centre.
    pub wrist_z_range: [f64; 2],
    /// Plate separation of the open (reset) pinch pose.
    pub open_width: f64,
    /// Nut-top lift above the post top needed for success.
    pub lift_height: f64,
    /// Allowed distance of the nut centre from the plate line beyond the nut radius.
    pub line_margin: f64,
    /// Control steps per episode (30 s at 10 Hz).
    pub steps: usize,
}

impl Default for NutTask {
    fn default() -> Self {
        Self {
            across_corners: 0.01524,
            hole_across_flats: 0.00864,
            height: 0.0058,
            mass: 0.010,
            friction: 1.5,
            support_top: 0.035,
            support_half: 0.0045,
            nut_range: [0.08, 0.08],
            nut_yaw: 30f64.to_radians(),
            wrist_xy_half_range: 0.04,
            wrist_z_range: [0.030, 0.047],
            open_width: 0.035,
            lift_height: 0.020,
            line_margin: 0.004,
            steps: 300,
        }
    }
}

/// Face centre and outward normal of a plate in `frame`.
fn face_in(frame: &Isometry3<f64>, plate: &Isometry3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let rel = frame.inverse() * plate;
    (
        (rel * Point3::from(FACE)).coords,
        rel.rotation * Vector3::new(-1.0, 0.0, 0.0),
    )
}

/// World centres of the index and thumb plate faces.
pub fn face_centres(scene: &Scene, state: &State) -> Result<[Vector3<f64>; 2], SimError> {
    let id = Isometry3::identity();
    Ok([
        face_in(&id, &scene.plate("index")?.pose(state)).0,
        face_in(&id, &scene.plate("thumb")?.pose(state)).0,
    ])
}

/// A least-squares residual of the parameters.
type Residual<'a> = dyn FnMut(&[f64]) -> Result<Vec<f64>, SimError> + 'a;

/// Damped least squares on `x` (kept inside `range`) against `residual`, finite-difference
/// Jacobian; returns the final residual norm.
fn least_squares(
    x: &mut [f64],
    range: &[[f64; 2]],
    iters: usize,
    residual: &mut Residual<'_>,
) -> Result<f64, SimError> {
    let n = x.len();
    let mut r = DVector::from_vec(residual(x)?);
    let mut lambda = 1e-3;
    for _ in 0..iters {
        let mut jac = DMatrix::zeros(r.len(), n);
        for k in 0..n {
            let mut xp = x.to_vec();
            xp[k] += 1e-6;
            jac.set_column(k, &((DVector::from_vec(residual(&xp)?) - &r) / 1e-6));
        }
        let (jtj, g) = (jac.transpose() * &jac, jac.transpose() * &r);
        let mut improved = false;
        for _ in 0..8 {
            let Some(step) = (&jtj + DMatrix::identity(n, n) * lambda).lu().solve(&(-&g)) else {
                break;
            };
            let xn: Vec<f64> = (0..n)
                .map(|k| (x[k] + step[k]).clamp(range[k][0], range[k][1]))
                .collect();
            let rn = DVector::from_vec(residual(&xn)?);
            if rn.norm_squared() < r.norm_squared() {
                x.copy_from_slice(&xn);
                r = rn;
                lambda = (lambda * 0.3).max(1e-9);
                improved = true;
                break;
            }
            lambda *= 10.0;
        }
        if !improved || r.norm() < 1e-7 {
            break;
        }
    }
    Ok(r.norm())
}

/// Index and thumb joint targets (action order) that best put the two plate faces `width` apart
/// along palm x, centred on `PINCH_PALM`, faces vertical and opposed (index on +x facing −x):
/// damped least squares from `guess` on a scratch state. Eight joints cannot meet both faces'
/// positions and normals exactly, so the fit is within about 1 mm and 3°.
pub fn pinch_pose(scene: &Scene, width: f64, guess: &[f64; 8]) -> Result<[f64; 8], SimError> {
    let mut scratch = scene.model.make_data();
    let palm_id = scene.model.body("palm")?;
    let (index, thumb) = (scene.plate("index")?.clone(), scene.plate("thumb")?.clone());
    let m = Vector3::from(PINCH_PALM);
    let ex = Vector3::x();
    let range: Vec<[f64; 2]> = ACTION_JOINTS.iter().map(|j| j.1).collect();
    let mut x = guess.to_vec();
    least_squares(&mut x, &range, 100, &mut |v: &[f64]| {
        {
            let q = scratch.qpos_mut();
            for ((j, _), a) in ACTION_JOINTS.iter().zip(v) {
                q[scene.hand_qpos[*j]] = *a;
            }
        }
        scratch.forward();
        let palm = scratch.body_pose(palm_id);
        let (ci, ni) = face_in(&palm, &index.pose(&scratch));
        let (ct, nt) = face_in(&palm, &thumb.pose(&scratch));
        // Normals weighted so that 1 rad of tilt costs like 20 mm of position.
        let mut r = Vec::with_capacity(12);
        r.extend((ci - (m + ex * width / 2.0)).iter());
        r.extend((ni + ex).iter().map(|e| e * 0.02));
        r.extend((ct - (m - ex * width / 2.0)).iter());
        r.extend((nt - ex).iter().map(|e| e * 0.02));
        Ok(r)
    })?;
    Ok(std::array::from_fn(|k| x[k]))
}

impl NutTask {
    /// Nut centre height above the table when resting on the post.
    pub fn rest_z(&self) -> f64 {
        self.support_top + self.height / 2.0
    }

    /// Nut radius (half the across-corners diameter).
    pub fn radius(&self) -> f64 {
        self.across_corners / 2.0
    }

    /// The nut's MJCF: six wall boxes around its centre, flats' normals at 30° + k·60° (local).
    fn nut_mjcf(&self) -> String {
        let outer = self.radius() * 30f64.to_radians().cos();
        let inner = self.hole_across_flats / 2.0;
        let half_len = outer * 30f64.to_radians().tan();
        let mut geoms = String::new();
        for k in 0..6 {
            let a = (30.0 + 60.0 * k as f64).to_radians();
            let rc = (outer + inner) / 2.0;
            geoms += &format!(
                r#"<geom type="box" size="{} {} {}" pos="{} {} 0" euler="0 0 {a}" mass="{}" friction="{} 0.005 0.0001" solref="{NUT_SOLREF}" contype="1" conaffinity="3" rgba="0.75 0.7 0.3 1"/>
"#,
                (outer - inner) / 2.0,
                half_len,
                self.height / 2.0,
                rc * a.cos(),
                rc * a.sin(),
                self.mass / 6.0,
                self.friction
            );
        }
        format!(
            r#"<body name="nut" pos="0 0 {}"><freejoint name="nut_free"/>
{geoms}</body>"#,
            self.rest_z()
        )
    }

    /// Sets the nut's free joint (centre `pos`, yaw `yaw`) at rest; call [`State::forward`] after.
    pub fn set_nut(
        &self,
        scene: &Scene,
        state: &mut State,
        pos: [f64; 3],
        yaw: f64,
    ) -> Result<(), SimError> {
        let adr = scene.model.joint_qpos("nut_free")?;
        let dof = scene.model.joint_dof("nut_free")?;
        let q = state.qpos_mut();
        q[adr..adr + 3].copy_from_slice(&pos);
        q[adr + 3..adr + 7].copy_from_slice(&[(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()]);
        state.qvel_mut()[dof..dof + 6].fill(0.0);
        Ok(())
    }

    /// World pose of the nut.
    pub fn nut_pose(&self, scene: &Scene, state: &State) -> Result<Isometry3<f64>, SimError> {
        Ok(state.body_pose(scene.model.body("nut")?))
    }

    /// The success test and progress, or an error for a scene without the nut.
    fn try_evaluate(&self, scene: &Scene, state: &State) -> Result<Evaluation, SimError> {
        let c = self.nut_pose(scene, state)?.translation.vector;
        let [fi, ft] = face_centres(scene, state)?;
        let lifted = c.z + self.height / 2.0 - self.support_top >= self.lift_height;
        let axis = fi - ft;
        let s = (c - ft).dot(&axis) / axis.norm_squared().max(1e-12);
        let off_line = (c - (ft + axis * s)).norm();
        let tips_up = fi.z.min(ft.z) > self.support_top + self.height / 2.0 + 0.001;
        let grasped =
            (0.05..=0.95).contains(&s) && off_line <= self.radius() + self.line_margin && tips_up;
        let success = lifted && grasped;
        let approach = (-(c - (fi + ft) / 2.0).norm() / 0.02).exp();
        let lift = ((c.z - self.rest_z()) / (self.lift_height - self.height)).clamp(0.0, 1.0);
        let progress = if success {
            1.0
        } else {
            0.3 * approach + 0.2 * f64::from(u8::from(grasped)) + 0.49 * lift
        };
        Ok(Evaluation { success, progress })
    }
}

impl Task for NutTask {
    fn name(&self) -> &'static str {
        "nut"
    }

    fn scene_config(&self, hand: HandConfig) -> SceneConfig {
        let mut cfg = SceneConfig::new(hand);
        // At wrist offset 0 the pinch point is at the nut box centre, at the resting nut's centre.
        cfg.wrist_pos = [
            -PINCH_PALM[0],
            -PINCH_PALM[1],
            self.rest_z() - PINCH_PALM[2],
        ];
        let gap = 0.0005;
        let half_h = (self.support_top - gap) / 2.0;
        // Heavily damped slides: the post is placed at reset and then barely yields to the plates.
        cfg.world = format!(
            r#"<body name="nut_support" pos="0 0 0">
<joint name="nut_support_x" type="slide" axis="1 0 0" damping="2000" armature="10"/>
<joint name="nut_support_y" type="slide" axis="0 1 0" damping="2000" armature="10"/>
<geom type="box" size="{h} {h} {half_h}" pos="0 0 {}" mass="0.2" friction="1 0.005 0.0001" contype="1" conaffinity="3" rgba="0.3 0.3 0.6 1"/>
</body>
{}"#,
            gap + half_h,
            self.nut_mjcf(),
            h = self.support_half,
        );
        cfg
    }

    fn episode_steps(&self) -> usize {
        self.steps
    }

    fn action_names(&self) -> Vec<String> {
        let mut names: Vec<String> = ["wrist_x", "wrist_y", "wrist_z"].map(String::from).to_vec();
        names.extend(
            ACTION_JOINTS
                .iter()
                .map(|(j, _)| HAND_JOINTS[*j].to_owned()),
        );
        names
    }

    fn param_names(&self) -> Vec<&'static str> {
        vec!["nut_x", "nut_y", "nut_yaw"]
    }

    fn reset(
        &self,
        scene: &Scene,
        state: &mut State,
        rng: &mut ChaCha8Rng,
        randomize: bool,
    ) -> Result<Episode, SimError> {
        let (nut, wrist) = if randomize {
            let (hx, hy) = (self.nut_range[0] / 2.0, self.nut_range[1] / 2.0);
            let w = self.wrist_xy_half_range;
            let nut = [rng.random_range(-hx..=hx), rng.random_range(-hy..=hy)];
            let wrist = [
                rng.random_range(-w..=w),
                rng.random_range(-w..=w),
                rng.random_range(self.wrist_z_range[0]..=self.wrist_z_range[1]),
            ];
            (nut, wrist)
        } else {
            (
                [0.0, 0.0],
                [
                    0.0,
                    0.0,
                    (self.wrist_z_range[0] + self.wrist_z_range[1]) / 2.0,
                ],
            )
        };
        let open = pinch_pose(scene, self.open_width, &PINCH_GUESS)?;
        let init_hand = hand_targets(&open, &[0.0; 16]);
        state.reset();
        {
            let q = state.qpos_mut();
            q[scene.model.joint_qpos("nut_support_x")?] = nut[0];
            q[scene.model.joint_qpos("nut_support_y")?] = nut[1];
        }
        self.set_nut(scene, state, [nut[0], nut[1], self.rest_z()], self.nut_yaw)?;
        scene.set_configuration(state, &init_hand, wrist);
        state.step(SETTLE_STEPS);
        Ok(Episode {
            // `reset` is not given the seed (only its generator); `run_episode` knows it.
            seed: 0,
            randomized: randomize,
            params: vec![nut[0], nut[1], self.nut_yaw],
            init_hand,
            init_wrist: wrist,
        })
    }

    fn apply(&self, scene: &Scene, state: &mut State, episode: &Episode, action: &[f64]) {
        // A short or non-finite action is ignored: the previous targets are held.
        if action.len() < 11 || action.iter().any(|a| !a.is_finite()) {
            return;
        }
        let hand = hand_targets(&action[3..11], &episode.init_hand);
        scene.command(state, &hand, [action[0], action[1], action[2]]);
    }

    fn evaluate(&self, scene: &Scene, state: &State, _episode: &Episode) -> Evaluation {
        self.try_evaluate(scene, state).unwrap_or(Evaluation {
            success: false,
            progress: 0.0,
        })
    }

    fn expert(&self, episode: &Episode) -> Box<dyn Actor> {
        Box::new(NutExpert {
            task: self.clone(),
            wrist0: episode.init_wrist,
            poses: Vec::new(),
            target: None,
        })
    }
}

/// Widths of the expert's closing sequence, m: from open through first contact (13.2 mm flats) to an
/// 8 mm target, 2.6 mm per side past the flats, so the servos keep pressing: each plate settles
/// about 0.4 mm in (≈ 0.3 N at the reference 740 N/m), inside its ±1 mm travel, which a squeeze
/// target past the faces meeting would saturate.
const CLOSE_WIDTHS: [f64; 5] = [0.035, 0.025, 0.018, 0.013, 0.008];

/// Control-step schedule of the expert: over the nut, down, close, hold, lift.
const T_OVER: usize = 10;
const T_DOWN: usize = 20;
const T_CLOSE: usize = 24;
const T_CLOSED: usize = 39;
const T_LIFT: usize = 44;
const T_UP: usize = 64;

/// The scripted pinch-and-lift expert (privileged nut pose).
struct NutExpert {
    task: NutTask,
    wrist0: [f64; 3],
    /// Pinch poses at [`CLOSE_WIDTHS`], solved at the first step.
    poses: Vec<[f64; 8]>,
    /// Pinch-point target (wrist offset xy at the nut), fixed once the hand is over the nut.
    target: Option<[f64; 2]>,
}

/// Linear ramp from 0 at `t0` to 1 at `t1`.
fn ramp(t: usize, t0: usize, t1: usize) -> f64 {
    ((t as f64 - t0 as f64) / (t1 - t0) as f64).clamp(0.0, 1.0)
}

impl NutExpert {
    /// The hand pose at closing fraction `s` ∈ [0, 1] along [`CLOSE_WIDTHS`].
    fn hand(&self, s: f64) -> [f64; 8] {
        let n = self.poses.len();
        if n == 0 {
            return [0.0; 8];
        }
        let f = s * (n - 1) as f64;
        let k = (f.floor() as usize).min(n.saturating_sub(2));
        let u = (f - k as f64).clamp(0.0, 1.0);
        let (a, b) = (self.poses[k], self.poses[(k + 1).min(n - 1)]);
        std::array::from_fn(|i| a[i] + (b[i] - a[i]) * u)
    }
}

impl Actor for NutExpert {
    fn act(&mut self, scene: &Scene, state: &State, _episode: &Episode, step: usize) -> Vec<f64> {
        if self.poses.is_empty() {
            let mut guess = PINCH_GUESS;
            for w in CLOSE_WIDTHS {
                if let Ok(p) = pinch_pose(scene, w, &guess) {
                    guess = p;
                }
                self.poses.push(guess);
            }
        }
        // Track the nut until the hand is over it, then hold that xy (the plates then push it).
        let nut = self
            .task
            .nut_pose(scene, state)
            .map(|p| p.translation.vector)
            .unwrap_or_default();
        if step <= T_OVER || self.target.is_none() {
            self.target = Some([nut.x, nut.y]);
        }
        // At wrist offset 0 the pinch point is at the world origin's xy, so the offset is the nut xy.
        let [tx, ty] = self.target.unwrap_or([nut.x, nut.y]);
        let over = ramp(step, 0, T_OVER);
        let down = ramp(step, T_OVER, T_DOWN);
        let up = ramp(step, T_LIFT, T_UP);
        let x = self.wrist0[0] + (tx - self.wrist0[0]) * over;
        let y = self.wrist0[1] + (ty - self.wrist0[1]) * over;
        let z = self.wrist0[2] * (1.0 - down) + 0.04 * up;
        let hand = self.hand(ramp(step, T_CLOSE, T_CLOSED));
        let mut a = vec![x, y, z];
        a.extend(hand);
        a
    }
}
