//! Coin standing (reference §6.5 "CS"): a Ø30 × 6 mm coin lies flat on the table against a wall;
//! the hand must stand it on its rim and let go.
//!
//! Scene: the palm 10 cm above the table (pads down, wrist held), a 20 mm high wall whose face is
//! at world x = 0.11 m across the index finger's path, the coin flat with its far rim 0.2 mm off
//! the wall. Reference values kept: radius 15 mm, thickness 6 mm, density 50 (0.21 g), 200 control
//! steps, success = face normal within 10° of horizontal. Deviations, and why:
//! - Randomisation: the reference draws x from a 0.12 m range and y from a 0.03 m one. Here the
//!   0.12 m range runs along the wall (world y, ±6 cm about the index line) and the coin starts
//!   touching the wall (`gap_range` = 0, so the reference's 0.03 m range is not used): with the
//!   wrist held, the index's corner works the table only between about 7.5 and 11 cm in front of
//!   the palm at the pitch the lift needs, so a coin up to 3 cm off the wall is partly out of reach
//!   (the expert's IK lands on joint limits there; it succeeded in 25 of 64 such episodes).
//! - Released: the reference's index-holder to thumb-ring distance > 0.12 m says nothing for a hand
//!   whose thumb never comes near the coin; instead no point of the index or thumb plate or holder
//!   may be within 1 cm of the coin, and the coin must be at rest (< 2 cm/s, < 1 rad/s), so a coin
//!   that is still falling back does not count.
//! - The wall is 20 mm high (lower than the coin) because the index holder's back, 15 mm behind
//!   the pushing corner, would hit a taller one (the lift then jams at about 65°). Its friction,
//!   0.5, hardly matters: 0.1 gave the same success rate.
//! - The coin's contacts are stiffer than MuJoCo's default (`solref` 4 ms = 2 time steps, a firm
//!   `solimp`) so that a thin coin pressed on its edge does not sink into the table, and carry
//!   torsional and rolling friction (`condim` 6): without them a coin left on its rim rolls away
//!   along the table forever, like a frictionless wheel, and never comes to rest.
//!
//! Expert: the index finger's back-distal corner, 3 mm above the table, presses into the coin's
//! near rim and rises along an arc about the wall's foot; friction lifts the rim, the coin's top
//! edge slides down the wall and the coin rolls up onto its rim; the finger ends pressing it flat on
//! the wall below the wall's top edge, then rises and backs away. Joint targets come from IK on a
//! scratch state every control step; the thumb is not needed and stays out along +y.

use nalgebra::{Point3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::hand::HandConfig;
use crate::physics::State;
use crate::scene::{Scene, SceneConfig};
use crate::task::{hand_targets, Actor, Episode, Evaluation, Task};
use crate::SimError;

/// The coin-standing task.
#[derive(Clone, Debug, PartialEq)]
pub struct CoinTask {
    /// Coin radius, m (reference contact radius).
    pub radius: f64,
    /// Coin thickness, m.
    pub thickness: f64,
    /// Coin mass, kg.
    pub mass: f64,
    /// World x of the wall's face (the coin lies on its −x side), m.
    pub wall_x: f64,
    /// Nominal world y of the coin centre, m.
    pub coin_y: f64,
    /// Width of the uniform range of the coin's y (along the wall), m.
    pub y_range: f64,
    /// Width of the uniform range of the coin's gap to the wall (0: touching; the expert is built
    /// for 0), m.
    pub gap_range: f64,
    /// Wrist (palm origin) position at the reference configuration, world m.
    pub wrist_pos: [f64; 3],
    /// Control steps per episode (20 s).
    pub steps: usize,
    /// Released: every point of the index and thumb plates and holders at least this far from the
    /// coin, m.
    pub release_clearance: f64,
    /// At rest: coin speed below this, m/s (so a coin still falling over is no success).
    pub rest_speed: f64,
    /// At rest: coin angular speed below this, rad/s.
    pub rest_spin: f64,
}

impl Default for CoinTask {
    fn default() -> Self {
        Self {
            radius: 0.015,
            thickness: 0.006,
            mass: 0.000_212,
            wall_x: 0.11,
            coin_y: 0.008,
            y_range: 0.12,
            gap_range: 0.0,
            wrist_pos: [0.0, 0.0, 0.10],
            steps: 200,
            release_clearance: 0.01,
            rest_speed: 0.02,
            rest_spin: 1.0,
        }
    }
}

/// The hand's joint targets at reset: index straight above the coin, middle and ring raised (MCP at its
/// extension limit) so they stay clear of the table, thumb straight out along +y at palm height.
pub const HOME: [f64; 16] = [
    0.0, 0.0, 0.0, 0.0, 0.0, -0.3, 0.0, 0.0, 0.0, -0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
];

/// What [`CoinTask::evaluate`] looks at.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CoinCheck {
    /// World z of the coin's face normal (0: on its rim, ±1: flat).
    pub normal_z: f64,
    /// Smallest distance from the index and thumb plates and holders to the coin, m.
    pub clearance: f64,
    /// Coin speed, m/s.
    pub speed: f64,
    /// Coin angular speed, rad/s.
    pub spin: f64,
}

/// Collision boxes of the fingertip links (body, centre, half sizes in the body frame): the plates
/// and holders of the index and thumb, as `hand.rs` writes them.
const TIP_BOXES: [(&str, [f64; 3], [f64; 3]); 5] = [
    (
        "index_plate",
        [-0.0055, -0.002415, 0.0],
        [0.0055, 0.020845, 0.015],
    ),
    (
        "thumb_plate",
        [-0.0055, -0.002415, 0.0],
        [0.0055, 0.020845, 0.015],
    ),
    (
        "index_holder",
        [0.003745, -0.03542, 0.0145],
        [0.007485, 0.01844, 0.015],
    ),
    ("thumb_holder", [0.0, -0.0085, -0.015], [0.01, 0.018, 0.012]),
    (
        "thumb_holder",
        [0.000755, -0.04593, -0.0145],
        [0.007485, 0.01843, 0.015],
    ),
];

impl CoinTask {
    /// The coin's uprightness, the fingertips' clearance from it and its motion.
    pub fn check(&self, scene: &Scene, state: &State) -> Result<CoinCheck, SimError> {
        let coin = state.body_pose(scene.model.body("coin")?);
        let inv = coin.inverse();
        let mut clearance = f64::INFINITY;
        for (body, c, h) in TIP_BOXES {
            let pose = state.body_pose(scene.model.body(body)?);
            // A 7 × 7 × 7 grid over each box (faces, edges, corners, inside): within 5 mm of the
            // exact box-to-cylinder distance, well inside the 1 cm criterion.
            for i in 0..343 {
                let f = |k: usize| ((i / 7usize.pow(k as u32)) % 7) as f64 / 3.0 - 1.0;
                let local = Point3::new(c[0] + f(0) * h[0], c[1] + f(1) * h[1], c[2] + f(2) * h[2]);
                let p = inv * (pose * local);
                let radial = (p.x.hypot(p.y) - self.radius).max(0.0);
                let axial = (p.z.abs() - self.thickness / 2.0).max(0.0);
                clearance = clearance.min(radial.hypot(axial));
            }
        }
        let dof = scene.model.joint_dof("coin_free")?;
        let v = state.qvel();
        Ok(CoinCheck {
            normal_z: (coin.rotation * Vector3::z()).z,
            clearance,
            speed: Vector3::new(v[dof], v[dof + 1], v[dof + 2]).norm(),
            spin: Vector3::new(v[dof + 3], v[dof + 4], v[dof + 5]).norm(),
        })
    }
}

impl Task for CoinTask {
    fn name(&self) -> &'static str {
        "coin"
    }

    fn scene_config(&self, hand: HandConfig) -> SceneConfig {
        let mut cfg = SceneConfig::new(hand);
        cfg.wrist_pos = self.wrist_pos;
        let density = self.mass / (std::f64::consts::PI * self.radius.powi(2) * self.thickness);
        cfg.world = format!(
            r#"<body name="coin" pos="{x} {y} {z}">
<freejoint name="coin_free"/>
<geom name="coin_geom" type="cylinder" size="{r} {h}" density="{density}" rgba="1 0.82 0.05 1" contype="1" conaffinity="3" condim="6" friction="0.8 0.005 0.0001" solref="0.004 1" solimp="0.95 0.99 0.0005"/>
</body>
<geom name="wall" type="box" size="0.01 0.15 0.01" pos="{wx} 0 0.01" rgba="0.6 0.5 0.4 1" contype="1" conaffinity="3" friction="0.5 0.005 0.0001"/>"#,
            x = self.wall_x - self.radius,
            y = self.coin_y,
            z = self.thickness / 2.0,
            r = self.radius,
            h = self.thickness / 2.0,
            wx = self.wall_x + 0.01,
        );
        cfg
    }

    fn episode_steps(&self) -> usize {
        self.steps
    }

    fn action_names(&self) -> Vec<String> {
        crate::task::hand_action_names()
    }

    fn param_names(&self) -> Vec<&'static str> {
        vec!["coin_x", "coin_y"]
    }

    fn reset(
        &self,
        scene: &Scene,
        state: &mut State,
        rng: &mut ChaCha8Rng,
        randomize: bool,
    ) -> Result<Episode, SimError> {
        let adr = scene.model.joint_qpos("coin_free")?;
        state.reset();
        // The coin's near side is what the hand works on; the gap keeps its rim 0.2 mm off the wall
        // at least, so it starts free of contact.
        let (gap, y) = if randomize {
            (
                rng.random_range(0.0..1.0) * self.gap_range,
                self.coin_y + rng.random_range(-0.5..0.5) * self.y_range,
            )
        } else {
            (0.0, self.coin_y)
        };
        let x = self.wall_x - self.radius - 0.0002 - gap;
        {
            let q = state.qpos_mut();
            q[adr..adr + 7].copy_from_slice(&[x, y, self.thickness / 2.0, 1.0, 0.0, 0.0, 0.0]);
        }
        scene.set_configuration(state, &HOME, [0.0; 3]);
        state.step(50);
        Ok(Episode {
            // `reset` is not given the seed (only its generator); `run_episode` knows it.
            seed: 0,
            randomized: randomize,
            params: vec![x, y],
            init_hand: HOME,
            init_wrist: [0.0; 3],
        })
    }

    fn apply(&self, scene: &Scene, state: &mut State, episode: &Episode, action: &[f64]) {
        let q = hand_targets(action, &episode.init_hand);
        scene.command(state, &q, episode.init_wrist);
    }

    fn evaluate(&self, scene: &Scene, state: &State, _episode: &Episode) -> Evaluation {
        let Ok(check) = self.check(scene, state) else {
            return Evaluation {
                success: false,
                progress: 0.0,
            };
        };
        let upright_limit = 10f64.to_radians().sin();
        let tilt = ((1.0 - check.normal_z.abs()) / (1.0 - upright_limit)).clamp(0.0, 1.0);
        let upright = check.normal_z.abs() < upright_limit;
        let released = check.clearance >= self.release_clearance;
        let at_rest = check.speed < self.rest_speed && check.spin < self.rest_spin;
        let success = upright && released && at_rest;
        let progress = if success {
            1.0
        } else if upright {
            0.8 + 0.15 * (check.clearance / self.release_clearance).clamp(0.0, 1.0)
        } else {
            0.8 * tilt
        };
        Evaluation { success, progress }
    }

    fn expert(&self, _episode: &Episode) -> Box<dyn Actor> {
        Box::new(Expert {
            task: self.clone(),
            scratch: None,
            q: [0.0; 4],
        })
    }
}

/// The index plate's back-distal edge (plate link frame): the corner the expert pushes with.
const TIP: [f64; 3] = [0.0, -0.02326, 0.0];

/// Pitch of the index's distal axis below the horizontal (rad) and the TIP point's world position
/// for index joints `q` (leap_0 … leap_3), on a scratch state.
fn index_tip(
    scene: &Scene,
    scratch: &mut State,
    q: &[f64; 4],
) -> Result<(Point3<f64>, f64), SimError> {
    let mut full = HOME;
    full[..4].copy_from_slice(q);
    scene.set_configuration(scratch, &full, [0.0; 3]);
    let pose = scene.plate("index")?.pose(scratch);
    let p = pose * Point3::from(TIP);
    let d = pose.rotation * -Vector3::y();
    Ok((p, (-d.z).atan2(d.x.hypot(d.y))))
}

/// Levenberg–Marquardt IK: index joints that put [`TIP`] at `target` with distal pitch near
/// `pitch` (weighed as `w` metres per radian), from the guess `q`; returns the joints and the
/// residual norm.
fn index_ik(
    scene: &Scene,
    scratch: &mut State,
    target: &Point3<f64>,
    pitch: f64,
    w: f64,
    q: &[f64; 4],
) -> Result<([f64; 4], f64), SimError> {
    const LO: [f64; 4] = [-1.047, -0.314, -0.506, -0.366];
    const HI: [f64; 4] = [1.047, 2.23, 1.885, 2.042];
    let mut q = *q;
    let mut eval = |q: &[f64; 4]| -> Result<nalgebra::Vector4<f64>, SimError> {
        let (p, ph) = index_tip(scene, scratch, q)?;
        let e = p - target;
        Ok(nalgebra::Vector4::new(e.x, e.y, e.z, w * (ph - pitch)))
    };
    let mut r = eval(&q)?;
    let mut lambda = 1e-4;
    for _ in 0..30 {
        if r.norm() < 2e-5 {
            break;
        }
        let mut j = nalgebra::Matrix4::zeros();
        for k in 0..4 {
            let mut qk = q;
            qk[k] += 1e-6;
            j.set_column(k, &((eval(&qk)? - r) / 1e-6));
        }
        let jt = j.transpose();
        let h = jt * j;
        let g = jt * r;
        let mut improved = false;
        for _ in 0..6 {
            let a = h
                + nalgebra::Matrix4::from_diagonal(&(h.diagonal() * lambda))
                + nalgebra::Matrix4::identity() * 1e-9;
            let Some(inv) = a.try_inverse() else { break };
            let dq = -(inv * g);
            let mut qn = q;
            for k in 0..4 {
                qn[k] = (q[k] + dq[k].clamp(-0.5, 0.5)).clamp(LO[k], HI[k]);
            }
            let rn = eval(&qn)?;
            if rn.norm() < r.norm() {
                q = qn;
                r = rn;
                lambda = (lambda / 3.0).max(1e-7);
                improved = true;
                break;
            }
            lambda *= 5.0;
        }
        if !improved {
            break;
        }
    }
    Ok((q, r.norm()))
}

/// Where the expert puts [`TIP`] at control step `step` for a coin drawn at world `x0`, `y`: behind the coin's
/// near rim, down to 3 mm above the table, 3 mm into the rim (the finger's compliance presses it),
/// then up along an arc about the wall's foot that ends on the near face of the upright coin (so the
/// last push stops at vertical instead of levering the coin over the low wall), a pause, and back
/// up and away. Pitch target: the distal link 80° below horizontal, so the corner leads.
fn waypoint(t: &CoinTask, step: usize, x0: f64, y: f64) -> Point3<f64> {
    let near = t.wall_x - 2.0 * t.radius;
    let rim = x0 - t.radius;
    let s = step as f64;
    let lerp = |a: (f64, f64), b: (f64, f64), u: f64| {
        let u = u.clamp(0.0, 1.0);
        (a.0 + u * (b.0 - a.0), a.1 + u * (b.1 - a.1))
    };
    let start = (rim - 0.015, 0.025);
    let low = (rim - 0.006, 0.003);
    let pushed = (near + 0.003, 0.003);
    let (x, z) = if s < 8.0 {
        start
    } else if s < 16.0 {
        lerp(start, low, (s - 8.0) / 8.0)
    } else if s < 24.0 {
        lerp(low, pushed, (s - 16.0) / 8.0)
    } else if s < 64.0 {
        let th = (s - 24.0) / 40.0 * std::f64::consts::FRAC_PI_2;
        (
            t.wall_x - (2.0 * t.radius - 0.003) * th.cos() - (t.thickness + 0.001) * th.sin(),
            0.003 + (2.0 * t.radius - 0.005) * th.sin(),
        )
    } else {
        // Finish pressed flat on the wall below its top edge (a push above that edge would lever
        // the coin over it); then ease off, rise straight up (the holder's step rests on the coin's
        // top rim: backing away first would hook the coin over), and back away.
        let top = (
            t.wall_x - t.thickness - 0.001,
            0.003 + 2.0 * t.radius - 0.005,
        );
        let press = (t.wall_x - t.thickness + 0.0015, 0.016);
        let eased = (t.wall_x - t.thickness - 0.002, 0.016);
        let up = (t.wall_x - t.thickness - 0.004, 0.05);
        let away = (t.wall_x - 0.05, 0.06);
        if s < 70.0 {
            lerp(top, press, (s - 64.0) / 4.0)
        } else if s < 73.0 {
            lerp(press, eased, (s - 70.0) / 3.0)
        } else if s < 83.0 {
            lerp(eased, up, (s - 73.0) / 10.0)
        } else {
            lerp(up, away, (s - 83.0) / 10.0)
        }
    };
    Point3::new(x, y, z)
}

/// The scripted expert: the index's back-distal corner lifts the coin's near rim by friction and
/// rolls it up against the wall along [`waypoint`]'s path (open loop on the drawn coin position),
/// by IK on a scratch state each step; the thumb stays out along +y.
struct Expert {
    task: CoinTask,
    scratch: Option<State>,
    q: [f64; 4],
}

impl Actor for Expert {
    fn act(&mut self, scene: &Scene, _state: &State, episode: &Episode, step: usize) -> Vec<f64> {
        let scratch = self.scratch.get_or_insert_with(|| scene.model.make_data());
        let (x0, y) = match episode.params[..] {
            [x, y] => (x, y),
            _ => (self.task.wall_x - self.task.radius, self.task.coin_y),
        };
        let target = waypoint(&self.task, step, x0, y);
        if step == 0 {
            // Seed the IK near the wanted branch: the side joint pointing the finger at the coin
            // (+leap_0 swings the tip toward −y, about 9 cm from its axis), the finger bent down.
            let side = -((y - 0.008) / 0.09).clamp(-0.9, 0.9).asin();
            self.q = [side, 0.0, 0.9, 0.6];
        }
        if let Ok((q, _)) = index_ik(scene, scratch, &target, 80f64.to_radians(), 0.01, &self.q) {
            self.q = q;
        }
        let mut a = crate::task::hand_action(&episode.init_hand);
        a[..4].copy_from_slice(&self.q);
        a.to_vec()
    }
}
