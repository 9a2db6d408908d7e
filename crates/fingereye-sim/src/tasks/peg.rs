//! Peg-in-hole pushing (reference §6.5 "CIH"): a Ø10 × 6 mm cylinder stands on a 3 mm plate with a
//! Ø11.2 mm hole; the thumb or index plate pushes it across the plate until it drops into the hole.
//!
//! Layout: the plate lies on the table (whose top, z = 0, is the hole's floor) and is built from
//! boxes: `hole_sides` slabs whose inner faces form a regular polygon of apothem `hole_radius` (the
//! round hole to within 0.05 mm, so the 0.6 mm clearance is kept), and four boxes around them. The
//! hand hangs above with its pads down: curled, the index plate faces −x and the thumb plate +x, so
//! the thumb pushes a cylinder that starts on the hole's −x side and the index one on its +x side.
//! The scene is compiled once, so the hole stays at `hole_xy` in the world and the wrist's reset
//! offset places the hand: y follows the drawn hole offset (minus it), but x puts the hole at a
//! fixed hand-relative x per side (`THUMB_HOLE_X`, `INDEX_HOLE_X`). Deviation from the reference:
//! with the wrist held, each plate pushes low and near-vertical over only ≈ 50 mm of x (beyond it
//! the thumb's holder meets the plate and its face tilts up, or the index runs into its DIP
//! limit), no more than the 45 mm start distance plus the cylinder radius, and the two fingers'
//! ranges do not overlap; so `hole_dx` is drawn (and recorded) but does not move the hole
//! relative to the hand, and the hole sits where each finger's face is vertical at the end.

use std::f64::consts::PI;

use nalgebra::{DMatrix, DVector, Point3, UnitQuaternion, Vector2, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::hand::HandConfig;
use crate::physics::State;
use crate::scene::{Scene, SceneConfig};
use crate::task::{hand_action, hand_targets, Actor, Episode, Evaluation, Task};
use crate::SimError;

/// The peg-in-hole pushing task.
#[derive(Clone, Debug, PartialEq)]
pub struct PegTask {
    /// Cylinder radius, m.
    pub radius: f64,
    /// Cylinder height, m.
    pub height: f64,
    /// Cylinder mass, kg.
    pub mass: f64,
    /// Coulomb friction of the cylinder against everything (the reference's static 0.3; MuJoCo has
    /// one coefficient, and the cylinder's geom priority makes it win over the plates' 1.0).
    pub friction: f64,
    /// Hole radius (apothem of the polygon that approximates it), m.
    pub hole_radius: f64,
    /// Number of boxes whose inner faces form the hole's polygon.
    pub hole_sides: usize,
    /// Thickness of the holed plate, m.
    pub plate_thickness: f64,
    /// World xy of the hole centre, m (fixed: the hand moves instead, see the module doc).
    pub hole_xy: [f64; 2],
    /// Widths of the uniform ranges of the hole centre's x and y relative to the hand, m.
    pub hole_range: [f64; 2],
    /// Range of the cylinder's start distance from the hole centre along ±x, m.
    pub start_distance: [f64; 2],
    /// Width of the uniform range of the cylinder's start y about the hole's y, m.
    pub start_y_range: f64,
    /// Wrist (palm origin) position at the reference configuration, world m (its height, 0.16 m,
    /// is the one the expert's push height is tuned for: both plates reach the plate from there).
    pub wrist_pos: [f64; 3],
    /// Success: largest xy distance of the cylinder axis from the hole centre, m.
    pub tol_xy: f64,
    /// Success: largest |z − seated z| of the cylinder centre, m.
    pub tol_z: f64,
    /// Success: largest tilt of the cylinder axis from vertical, rad.
    pub tol_tilt: f64,
    /// Control steps per episode (20 s).
    pub steps: usize,
}

impl Default for PegTask {
    fn default() -> Self {
        Self {
            radius: 0.005,
            height: 0.006,
            mass: 0.0028,
            friction: 0.3,
            hole_radius: 0.0056,
            hole_sides: 24,
            plate_thickness: 0.003,
            // Any point of the plate: the hand is placed relative to it (see the module doc); y
            // between the two plates' centres (palm y 0.008 and −0.003) at the nominal offset.
            hole_xy: [-0.03, 0.0025],
            hole_range: [0.019, 0.01],
            start_distance: [0.028, 0.045],
            start_y_range: 0.01,
            wrist_pos: [0.0, 0.0, 0.16],
            tol_xy: 0.0008,
            tol_z: 0.00029,
            tol_tilt: 5f64.to_radians(),
            steps: 200,
        }
    }
}

impl PegTask {
    /// World z of the cylinder centre when seated on the hole's floor (the table top), m.
    pub fn seated_z(&self) -> f64 {
        self.height / 2.0
    }

    /// The `<worldbody>` MJCF: the holed plate (static boxes) and the cylinder on a free joint.
    fn world_mjcf(&self) -> String {
        use std::fmt::Write as _;
        let [hx, hy] = self.hole_xy;
        let t = self.plate_thickness;
        let mut w = String::new();
        let geom = |w: &mut String, half: [f64; 3], pos: [f64; 2], yaw: f64| {
            let _ = writeln!(
                w,
                r#"<geom type="box" size="{} {} {}" pos="{} {} {}" euler="0 0 {yaw}" rgba="0.6 0.55 0.5 1" contype="1" conaffinity="3" friction="{f} 0.005 0.0001"/>"#,
                half[0],
                half[1],
                half[2],
                pos[0],
                pos[1],
                t / 2.0,
                f = self.friction
            );
        };
        // Slabs out to 30 mm from the centre, each wide enough that neighbours overlap out there;
        // their inner faces (at the apothem) bound the hole.
        let n = self.hole_sides.max(8);
        let outer = 0.03;
        let len = outer - self.hole_radius;
        let half_w = 1.1 * outer * (PI / n as f64).tan();
        for k in 0..n {
            let a = 2.0 * PI * k as f64 / n as f64;
            let rc = self.hole_radius + len / 2.0;
            geom(
                &mut w,
                [len / 2.0, half_w, t / 2.0],
                [hx + rc * a.cos(), hy + rc * a.sin()],
                a,
            );
        }
        // Four boxes around the |x|, |y| < 20 mm square (inside the slabs' reach) out to ±0.15 m.
        let (inner, far) = (0.02, 0.15);
        let mid = (inner + far) / 2.0;
        let half_band = (far - inner) / 2.0;
        for (half, pos) in [
            ([far, half_band], [0.0, mid]),
            ([far, half_band], [0.0, -mid]),
            ([half_band, inner], [mid, 0.0]),
            ([half_band, inner], [-mid, 0.0]),
        ] {
            geom(
                &mut w,
                [half[0], half[1], t / 2.0],
                [hx + pos[0], hy + pos[1]],
                0.0,
            );
        }
        // The cylinder: priority 1 so its friction and its stiffer contact (solref 5 ms: the
        // default 20 ms lets a 2.8 g body sink 0.1 mm, a third of the 0.29 mm height tolerance)
        // apply to all its contacts.
        let _ = writeln!(
            w,
            r#"<body name="peg" pos="{hx} {} {}">
<freejoint name="peg_free"/>
<geom name="peg" type="cylinder" size="{} {}" mass="{}" friction="{} 0.005 0.0001" priority="1" solref="0.005 1" contype="1" conaffinity="3" rgba="0.9 0.7 0.1 1"/>
</body>"#,
            hy + 0.06,
            t + self.height / 2.0,
            self.radius,
            self.height / 2.0,
            self.mass,
            self.friction
        );
        w
    }

    /// The cylinder's world position and the z component of its axis.
    fn peg_pose(&self, scene: &Scene, state: &State) -> Option<(Vector3<f64>, f64)> {
        let adr = scene.model.joint_qpos("peg_free").ok()?;
        let q = state.qpos().get(adr..adr + 7)?;
        // Axis z component of the body z axis for quaternion (w, x, y, z): 1 − 2(x² + y²).
        Some((
            Vector3::new(q[0], q[1], q[2]),
            1.0 - 2.0 * (q[4] * q[4] + q[5] * q[5]),
        ))
    }
}

/// Hand-relative hole x when the thumb pushes (cylinder on the −x side), m: its face is near
/// vertical at the push height for x ∈ [−0.118, −0.09], where the final push happens.
const THUMB_HOLE_X: f64 = -0.085;
/// Hand-relative hole x when the index pushes (cylinder on the +x side), m: its face is vertical
/// at the push height for x ∈ [−0.007, 0.041], the whole push.
const INDEX_HOLE_X: f64 = -0.010;

/// Distance of the cylinder's centre from the hole's within which the push slows down, m: from
/// 1.5 mm before its leading edge reaches the rim (10 + 11.2 mm of diameters, halved, plus 1.5).
/// A squat cylinder tips forward over the rim whatever the speed; pushed on at 2 mm per step while
/// it tips, it wedges diagonally in the hole (leading bottom edge on the floor, leading top edge
/// against the far rim, about 35–50° over: 7 of 64 episodes); pushed gently it slides down flat.
/// The thumb also keeps up better: at full speed it sags under the reaction until its holder
/// drags on the plate (3 of 64).
const SLOW_ZONE: f64 = 0.0121;
/// Push speed inside [`SLOW_ZONE`], m per control step (5 mm/s).
const SLOW_PUSH: f64 = 0.0005;

/// Index of the start distance in [`Episode::params`].
const P_DIST: usize = 3;

/// The two pushing fingers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Finger {
    /// Index: plate face toward −x when curled down.
    Index,
    /// Thumb: plate face toward +x when swung down.
    Thumb,
}

impl Finger {
    /// Its joints' indices in the 16-joint vector.
    fn joints(self) -> [usize; 4] {
        match self {
            Finger::Index => [0, 1, 2, 3],
            Finger::Thumb => [12, 13, 14, 15],
        }
    }
    /// Its FingerEye module's name.
    fn module(self) -> &'static str {
        match self {
            Finger::Index => "index",
            Finger::Thumb => "thumb",
        }
    }
    /// Joint ranges (rad), from the hand model.
    fn limits(self) -> [[f64; 2]; 4] {
        match self {
            Finger::Index => [
                [-1.047, 1.047],
                [-0.314, 2.23],
                [-0.506, 1.885],
                [-0.366, 2.042],
            ],
            Finger::Thumb => [[-0.349, 2.094], [-0.47, 2.443], [-1.2, 1.9], [-1.34, 1.88]],
        }
    }
    /// The direction its plate pushes in when hanging down (world x sign).
    fn sign(self) -> f64 {
        match self {
            Finger::Index => -1.0,
            Finger::Thumb => 1.0,
        }
    }
    /// Its pushing point's parking spot relative to the palm origin, m: out beyond the farthest
    /// start of the cylinder on its side and raised 10–12 mm above the push height (its plate
    /// clears the cylinder's top).
    fn park(self) -> Vector3<f64> {
        match self {
            Finger::Index => Vector3::new(0.047, 0.008, PUSH_REL_Z + 0.010),
            Finger::Thumb => Vector3::new(-0.14, -0.003, PUSH_REL_Z + 0.012),
        }
    }
    /// Levenberg–Marquardt damping of its IK, m² per rad² of step. The index is redundant at
    /// the push height (its pitch is barely weighted), and undamped steps let it hop between
    /// elbow branches and swat the cylinder; the thumb needs the freedom to reach.
    fn ik_damping(self) -> f64 {
        match self {
            Finger::Index => 1e-4,
            Finger::Thumb => 1e-6,
        }
    }
    /// Largest change of one of its joint targets per control step, rad.
    fn max_dq(self) -> f64 {
        match self {
            Finger::Index => 0.06,
            Finger::Thumb => 0.15,
        }
    }
    /// A seed configuration near its parking spot.
    fn seed(self) -> [f64; 4] {
        match self {
            Finger::Index => [0.0, 0.6, 0.6, 0.37],
            Finger::Thumb => [1.53, 0.0, -1.1, 1.4],
        }
    }
}

/// Plate-local point on the face used as the pushing point: the middle of the face's distal edge
/// (0.76 mm in from it), so a vertical plate pushes with its lowest part, m.
const PUSH_POINT: [f64; 3] = [-0.011, -0.0225, 0.0];

/// Height of the pushing point relative to the palm origin at the push height, m: with the
/// default wrist height of 0.16 m, 4.3 mm in the world, 1.3 mm above the plate (the expert's
/// reach figures and parking spots are for that wrist height).
const PUSH_REL_Z: f64 = -0.1557;

/// Collision boxes (half sizes, centre) of a finger's holder body in its frame, from the hand
/// model: they hang just behind the plate and are the first thing to hit the table.
fn holder_boxes(finger: Finger) -> &'static [([f64; 3], [f64; 3])] {
    match finger {
        Finger::Index => &[([0.007485, 0.01844, 0.015], [0.003745, -0.03542, 0.0145])],
        Finger::Thumb => &[
            ([0.01, 0.018, 0.012], [0.0, -0.0085, -0.015]),
            ([0.007485, 0.01843, 0.015], [0.000755, -0.04593, -0.0145]),
        ],
    }
}

/// World pushing point, face normal and the lowest point of the plate and holder of `finger`.
fn face(scene: &Scene, s: &State, finger: Finger) -> Option<(Vector3<f64>, Vector3<f64>, f64)> {
    let plate = scene.plate(finger.module()).ok()?;
    let t = plate.pose(s);
    let c = t * Point3::from(PUSH_POINT);
    let n = t.rotation * Vector3::new(-1.0, 0.0, 0.0);
    let mut low = f64::INFINITY;
    let mut corners = |t: &nalgebra::Isometry3<f64>, half: [f64; 3], centre: [f64; 3]| {
        for sx in [-1.0, 1.0] {
            for sy in [-1.0, 1.0] {
                for sz in [-1.0, 1.0] {
                    let p = Point3::new(
                        centre[0] + sx * half[0],
                        centre[1] + sy * half[1],
                        centre[2] + sz * half[2],
                    );
                    low = low.min((t * p).z);
                }
            }
        }
    };
    corners(&t, [0.0055, 0.020845, 0.015], [-0.0055, -0.002415, 0.0]);
    let holder = s.body_pose(
        scene
            .model
            .body(&format!("{}_holder", finger.module()))
            .ok()?,
    );
    for (half, centre) in holder_boxes(finger) {
        corners(&holder, *half, *centre);
    }
    Some((c.coords, n, low))
}

/// An IK goal for one plate, in the palm frame (palm-origin-relative world axes).
struct Goal {
    /// Pushing point, m.
    c: Vector3<f64>,
    /// Horizontal push direction (unit).
    dir: Vector2<f64>,
    /// Lowest plate corner must stay above this, m.
    floor: f64,
    /// Weight of the lateral position error (low: the wide face touches the cylinder anyway).
    w_side: f64,
}

/// Wrist offset of the scratch state: 0.25 m up, so the hand touches nothing there and
/// `forward()` has no contacts to solve.
const SCRATCH_LIFT: f64 = 0.25;

/// Damped least-squares IK of one finger on a scratch state: moves `q`'s four joints of `finger`
/// so its face normal points along the goal's direction (5° ≈ 1 mm), its pushing point is at the
/// goal along the push and in height (lateral error is cheap: the 30 mm wide face pushes a 10 mm
/// cylinder wherever it touches), the face stays near vertical and its lowest corner above the
/// floor. Returns the along-push and height error, m.
fn solve_ik(
    scene: &Scene,
    s: &mut State,
    q: &mut [f64; 16],
    finger: Finger,
    goal: &Goal,
    iters: usize,
) -> f64 {
    let lift = Vector3::new(0.0, 0.0, SCRATCH_LIFT);
    let origin = Vector3::from(scene.config.wrist_pos) + lift;
    let along = Vector3::new(goal.dir.x, goal.dir.y, 0.0);
    let side = Vector3::new(-goal.dir.y, goal.dir.x, 0.0);
    let residual = |s: &mut State, q: &[f64; 16]| -> Option<[f64; 7]> {
        scene.set_configuration(s, q, [0.0, 0.0, SCRATCH_LIFT]);
        let (pc, pn, low) = face(scene, s, finger)?;
        let e = pc - origin - goal.c;
        Some([
            e.dot(&along),
            0.3 * e.z,
            goal.w_side * e.dot(&side),
            0.012 * pn.dot(&side),
            0.002 * pn.z,
            0.012 * (pn.dot(&along) - 1.0),
            3.0 * (goal.floor - (low - origin.z)).max(0.0),
        ])
    };
    let joints = finger.joints();
    let limits = finger.limits();
    let mut err = f64::INFINITY;
    for _ in 0..iters {
        let Some(r0) = residual(s, q) else {
            return f64::INFINITY;
        };
        let r0 = DVector::from_row_slice(&r0);
        err = r0[0].hypot(r0[1] / 0.3);
        if err < 5e-5 && r0.rows(3, 4).norm() < 2e-4 {
            break;
        }
        let mut jac = DMatrix::zeros(7, 4);
        for (k, &j) in joints.iter().enumerate() {
            let mut qp = *q;
            qp[j] += 1e-5;
            let Some(rp) = residual(s, &qp) else {
                return f64::INFINITY;
            };
            jac.set_column(k, &((DVector::from_row_slice(&rp) - &r0) / 1e-5));
        }
        let jt = jac.transpose();
        let a = &jt * &jac + DMatrix::identity(4, 4) * finger.ik_damping();
        let Some(dq) = a.lu().solve(&(-(&jt * &r0))) else {
            return err;
        };
        let scale = (0.3 / dq.amax()).min(1.0);
        for (k, &j) in joints.iter().enumerate() {
            q[j] = (q[j] + dq[k] * scale).clamp(limits[k][0], limits[k][1]);
        }
    }
    err
}

/// The hand at reset: index and thumb plates parked out on their sides, raised; middle and ring
/// straight (they point along +x, 20–35 mm under the palm, far above the plate).
fn home(scene: &Scene, scratch: &mut State) -> [f64; 16] {
    let mut q = [0.0; 16];
    for f in [Finger::Index, Finger::Thumb] {
        for (k, j) in f.joints().iter().enumerate() {
            q[*j] = f.seed()[k];
        }
        let goal = Goal {
            c: f.park(),
            dir: Vector2::new(f.sign(), 0.0),
            floor: f.park().z - 0.004,
            w_side: 0.2,
        };
        solve_ik(scene, scratch, &mut q, f, &goal, 40);
    }
    q
}

impl Task for PegTask {
    fn name(&self) -> &'static str {
        "peg"
    }

    fn scene_config(&self, hand: HandConfig) -> SceneConfig {
        let mut cfg = SceneConfig::new(hand);
        cfg.wrist_pos = self.wrist_pos;
        cfg.world = self.world_mjcf();
        cfg
    }

    fn episode_steps(&self) -> usize {
        self.steps
    }

    fn action_names(&self) -> Vec<String> {
        crate::task::hand_action_names()
    }

    fn param_names(&self) -> Vec<&'static str> {
        vec![
            "hole_dx",
            "hole_dy",
            "side",
            "start_distance",
            "peg_dy",
            "peg_yaw",
        ]
    }

    fn reset(
        &self,
        scene: &Scene,
        state: &mut State,
        rng: &mut ChaCha8Rng,
        randomize: bool,
    ) -> Result<Episode, SimError> {
        let mut u = |lo: f64, hi: f64| {
            if randomize {
                rng.random_range(lo..=hi)
            } else {
                (lo + hi) / 2.0
            }
        };
        let hole_dx = u(-self.hole_range[0] / 2.0, self.hole_range[0] / 2.0);
        let hole_dy = u(-self.hole_range[1] / 2.0, self.hole_range[1] / 2.0);
        let side = if u(0.0, 1.0) < 0.5 { -1.0 } else { 1.0 };
        let dist = u(self.start_distance[0], self.start_distance[1]);
        let peg_dy = u(-self.start_y_range / 2.0, self.start_y_range / 2.0);
        let yaw = u(-PI, PI);
        // Without randomisation the side is the thumb's (−x): the midpoint draw of 0.5 maps to +1,
        // so pick it explicitly.
        let side = if randomize { side } else { -1.0 };
        state.reset();
        let mut scratch = scene.model.make_data();
        let hand = home(scene, &mut scratch);
        // The hand-relative hole x depends on which finger will push (see the module doc).
        let rel_x = if side < 0.0 {
            THUMB_HOLE_X
        } else {
            INDEX_HOLE_X
        };
        let wrist = [self.hole_xy[0] - self.wrist_pos[0] - rel_x, -hole_dy, 0.0];
        scene.set_configuration(state, &hand, wrist);
        let adr = scene.model.joint_qpos("peg_free")?;
        let quat = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
        {
            let q = state.qpos_mut();
            q[adr] = self.hole_xy[0] + side * dist;
            q[adr + 1] = self.hole_xy[1] + peg_dy;
            q[adr + 2] = self.plate_thickness + self.height / 2.0 + 1e-4;
            q[adr + 3] = quat.w;
            q[adr + 4] = quat.i;
            q[adr + 5] = quat.j;
            q[adr + 6] = quat.k;
        }
        state.qvel_mut().fill(0.0);
        state.forward();
        // 0.1 s for the cylinder to land and the servos to settle.
        state.step(50);
        Ok(Episode {
            // `reset` is not given the seed (only its generator); `run_episode` records it.
            seed: 0,
            randomized: randomize,
            params: vec![hole_dx, hole_dy, side, dist, peg_dy, yaw],
            init_hand: hand,
            init_wrist: wrist,
        })
    }

    fn apply(&self, scene: &Scene, state: &mut State, episode: &Episode, action: &[f64]) {
        let q = hand_targets(action, &episode.init_hand);
        scene.command(state, &q, episode.init_wrist);
    }

    fn evaluate(&self, scene: &Scene, state: &State, episode: &Episode) -> Evaluation {
        let Some((p, cos_tilt)) = self.peg_pose(scene, state) else {
            return Evaluation {
                success: false,
                progress: 0.0,
            };
        };
        let xy = (p.x - self.hole_xy[0]).hypot(p.y - self.hole_xy[1]);
        let dz = (p.z - self.seated_z()).abs();
        let success = xy < self.tol_xy && dz < self.tol_z && cos_tilt > self.tol_tilt.cos();
        let d0 = episode
            .params
            .get(P_DIST)
            .copied()
            .unwrap_or(self.start_distance[1])
            .max(1e-3);
        // Most of the credit for closing the distance, the rest for the reference's two shaped
        // terms (xy within 0.8 mm, z within 0.29 mm).
        let progress = 0.6 * (1.0 - xy / d0).clamp(0.0, 1.0)
            + 0.2 * (-xy / self.tol_xy).exp()
            + 0.2 * (-dz / self.tol_z).exp();
        Evaluation {
            success,
            progress: if success { 1.0 } else { progress.min(0.99) },
        }
    }

    fn expert(&self, episode: &Episode) -> Box<dyn Actor> {
        Box::new(Expert {
            task: self.clone(),
            scratch: None,
            q: episode.init_hand,
            finger: None,
            phase: Phase::Descend,
            cmd: Vector3::zeros(),
            dir: Vector2::new(1.0, 0.0),
            timer: 0,
        })
    }
}

/// What the expert is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    /// Lowering the plate to the push height behind the cylinder.
    Descend,
    /// Pushing it along the line to the hole.
    Push,
    /// Backing off and up, to let it settle.
    Withdraw,
}

/// The scripted expert: picks the finger whose plate faces the hole from the cylinder's side,
/// lowers it behind the cylinder, pushes it toward the hole at ≤ 2 mm per step and ≤ 0.5 mm per
/// step over the last 12 mm, where it tips into the hole (the thumb steers
/// its face normal along the measured cylinder → hole line; the index, whose face cannot turn,
/// slides sideways to carry the cylinder onto the line), stops the face where the seated
/// cylinder's back will be, keeps pressing a cylinder that tipped over the rim (that rights it),
/// and backs off once it is down; it starts over from the parking spot if it is not in.
struct Expert {
    task: PegTask,
    scratch: Option<State>,
    /// Joint targets (the last IK solution).
    q: [f64; 16],
    finger: Option<Finger>,
    phase: Phase,
    /// Commanded pushing point, palm frame, m.
    cmd: Vector3<f64>,
    /// Push direction.
    dir: Vector2<f64>,
    /// Control steps in the current phase.
    timer: usize,
}

/// Moves `from` toward `to` by at most `step`.
fn approach(from: Vector3<f64>, to: Vector3<f64>, step: f64) -> Vector3<f64> {
    let d = to - from;
    let n = d.norm();
    if n <= step {
        to
    } else {
        from + d * (step / n)
    }
}

impl Actor for Expert {
    fn act(&mut self, scene: &Scene, state: &State, episode: &Episode, _step: usize) -> Vec<f64> {
        let t = &self.task;
        let scratch = self.scratch.get_or_insert_with(|| scene.model.make_data());
        let Some((peg, _)) = t.peg_pose(scene, state) else {
            return hand_action(&self.q).to_vec();
        };
        // Palm-frame (palm-origin-relative) positions of the cylinder and the hole.
        let origin = Vector3::from(t.wrist_pos) + Vector3::from(episode.init_wrist);
        let peg = peg - origin;
        let hole =
            Vector3::new(t.hole_xy[0], t.hole_xy[1], 0.0) - Vector3::new(origin.x, origin.y, 0.0);
        let to_hole = Vector2::new(hole.x - peg.x, hole.y - peg.y);
        let in_hole = peg.z + origin.z < t.plate_thickness + t.height / 2.0 - 0.0015;
        let push_z = PUSH_REL_Z;
        let finger = match self.finger {
            Some(f) => f,
            None => {
                // The finger whose plate faces the hole from the cylinder's side.
                let f = if to_hole.x > 0.0 {
                    Finger::Thumb
                } else {
                    Finger::Index
                };
                self.finger = Some(f);
                self.q = episode.init_hand;
                scene.set_configuration(scratch, &self.q, [0.0, 0.0, SCRATCH_LIFT]);
                self.cmd = f.park();
                self.phase = Phase::Descend;
                self.timer = 0;
                f
            }
        };
        self.timer += 1;
        if to_hole.norm() > 0.002 {
            self.dir = match finger {
                Finger::Thumb => to_hole.normalize(),
                Finger::Index => Vector2::new(-1.0, 0.0),
            };
        }
        let back =
            |d: Vector2<f64>, off: f64| Vector3::new(peg.x - d.x * off, peg.y - d.y * off, push_z);
        let dir3 = Vector3::new(self.dir.x, self.dir.y, 0.0);
        let (target, speed) = match self.phase {
            Phase::Descend => {
                // Behind the cylinder by 4 mm of clearance, first level with the parking height.
                let goal = back(self.dir, t.radius + 0.004);
                let above = Vector3::new(goal.x, goal.y, finger.park().z);
                let over = (self.cmd.xy() - goal.xy()).norm() < 0.001;
                let target = if over { goal } else { above };
                if over && (self.cmd - goal).norm() < 1e-4 {
                    self.phase = Phase::Push;
                    self.timer = 0;
                }
                (target, 0.003)
            }
            Phase::Push => {
                // 2 mm into the cylinder (the servos' push), but never past where the face will be
                // when the cylinder is centred in the hole. Pressing a cylinder that tipped over
                // the rim is what rights it, so the push goes on (up to 6 s) until it is down in.
                let mut target = back(self.dir, t.radius - 0.002);
                if finger == Finger::Index {
                    // The index face cannot turn about the vertical, so it carries the cylinder
                    // sideways instead: pressed against the face (μ 0.3 on ~0.5 N) it sticks to it,
                    // its 8 mN of table friction being no match.
                    // Only once the face presses it, and at most 1 mm per step.
                    if self.cmd.x < peg.x + t.radius + 0.0005 {
                        target.y = self.cmd.y + (hole.y - peg.y).clamp(-0.001, 0.001);
                    } else {
                        target.y = self.cmd.y;
                    }
                }
                let stop = Vector3::new(
                    hole.x - self.dir.x * t.radius,
                    hole.y - self.dir.y * t.radius,
                    push_z,
                );
                let over = (target - stop).dot(&dir3);
                if over > 0.0 {
                    target -= dir3 * over;
                }
                if in_hole {
                    self.phase = Phase::Withdraw;
                    self.timer = 0;
                }
                // Passed the hole or stuck: start over with whichever finger faces it now.
                if (peg.xy() - hole.xy()).dot(&self.dir) > 0.004 || self.timer > 60 {
                    self.finger = None;
                }
                let speed = if (peg.xy() - hole.xy()).norm() < SLOW_ZONE {
                    SLOW_PUSH
                } else {
                    0.002
                };
                (target, speed)
            }
            Phase::Withdraw => {
                // Back off and up; if it is not down in after 1.5 s, push again from behind.
                if self.timer > 15 && !in_hole {
                    self.finger = None;
                }
                (
                    self.cmd - dir3 * 0.004 + Vector3::new(0.0, 0.0, 0.003),
                    0.003,
                )
            }
        };
        self.cmd = approach(self.cmd, target, speed);
        // A finger can only push away from its own side: keep its face on its side's half-plane.
        let dir = if finger.sign() * self.dir.x >= 0.0 {
            self.dir
        } else {
            Vector2::new(finger.sign(), 0.0)
        };
        let goal = Goal {
            c: self.cmd,
            dir,
            floor: t.plate_thickness + 0.0008 - origin.z,
            w_side: if finger == Finger::Index { 1.0 } else { 0.2 },
        };
        let before = self.q;
        solve_ik(scene, scratch, &mut self.q, finger, &goal, 8);
        // A bounded step per joint: a branch switch of the IK must not fling the finger.
        for j in finger.joints() {
            self.q[j] = self.q[j].clamp(before[j] - finger.max_dq(), before[j] + finger.max_dq());
        }

        hand_action(&self.q).to_vec()
    }
}
