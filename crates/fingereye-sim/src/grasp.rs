//! The delicate-grasp controller of `fingereye-control` on the twin: the twin implements the
//! controller's `Hand`, `Arm`, `PlateStream` and `Clock` traits, with physics advancing in lockstep
//! with the controller's deadlines (sleeping until a deadline steps the physics up to it).
//!
//! The objects are soft or fragile bodies placed on the index and thumb tips' closing paths: each
//! is a sphere on a slide joint along the tip's approach direction whose spring is the object's
//! stiffness, so the contact force it takes is exactly k·compression, and a fragile one "breaks" when
//! that force passes its limit. The plate readings ([`GraspSensing`]) are either the ground-truth
//! press depth (−δz of the tag frame, as the sensor measures it) sampled at the sensor rate with
//! Gaussian noise at the sensing pipeline's measured jitter, or what the sensing pipeline reads from
//! each module's rendered 640 × 480 tip view.

use std::cell::RefCell;
use std::fmt::Write as _;
use std::rc::Rc;

use fingereye_control::{
    Arm, Clock, DelicateGrasp, DelicateGraspConfig, DeviceError, GraspReport, Hand, PlateReading,
    PlateStream, StopHold, StopPolicy,
};
use fingereye_sense::ObjectPreset;
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::cameras::{CameraRigConfig, CameraSelection, Randomization, TwinCameras};
use crate::hand::HandConfig;
use crate::physics::State;
use crate::scene::{Scene, SceneConfig};
use crate::sensing::LoopSensing;
use crate::SimError;

/// The authors' delicate-grasp start pose in LEAP motor order `leap_0` … `leap_15`, our
/// [`crate::HAND_JOINTS`] order (rad, π offset
/// removed; `research/reference-impl.md` §3 lists 0.7854 and 1.5708: π/4 and π/2 rounded).
pub const AUTHORS_INITIAL: [f64; 16] = [
    0.0,
    std::f64::consts::FRAC_PI_4,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    std::f64::consts::FRAC_PI_2,
    0.0,
    -0.7118,
    0.0,
];
/// The authors' delicate-grasp target pose in LEAP motor order (rad).
pub const AUTHORS_TARGET: [f64; 16] = [
    0.1473, 1.7641, 0.0245, -0.2531, -0.0552, 0.0706, 0.0644, 0.0199, 0.0092, 0.1227, 0.0506, 0.0,
    1.5754, 0.0107, 0.3467, -0.2792,
];

/// Sensed modules on the controller's stream: 0 = thumb, 1 = index.
const SENSED: [(&str, std::ops::Range<usize>); 2] = [("thumb", 12..16), ("index", 0..4)];

/// A soft or fragile object for the twin's delicate grasp.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SoftObject {
    /// Name; also the onset preset used (see `fingereye_sense::OnsetPresets`).
    pub preset: String,
    /// What it stands for.
    pub description: String,
    /// Radius of the contact sphere, m.
    pub radius_m: f64,
    /// Stiffness of its surface along the approach, N/m.
    pub stiffness_n_per_m: f64,
    /// Force above which it breaks (fragile objects), N.
    pub break_force_n: Option<f64>,
    /// Where along each tip's closing path its surface sits (0 = start, 1 = target).
    pub path_fraction: f64,
    /// Its mass, kg: what the grip has to carry in the lift.
    pub mass_kg: f64,
    /// The control period its close runs at, s, when not the preset's (see [`builtin_objects`]).
    pub control_period_s: Option<f64>,
}

impl SoftObject {
    /// The control period its close runs at, s: its own, else the onset preset's `preset_period_s`.
    pub fn frame_period_s(&self, preset_period_s: f64) -> f64 {
        self.control_period_s.unwrap_or(preset_period_s)
    }
}

/// The paper's nine objects, modelled: a grape (soft sphere), an eggshell (a stiff thin shell that
/// cracks), seaweed (a very soft sheet that tears, with the table's finest threshold), a chip, a
/// dessert cup, a cone, a wafer, a balloon and a 0.7 mm pencil lead. The paper gives each object's
/// threshold and frame count only; stiffness, breaking force, mass and where the object sits on the
/// fingers' path are our assumptions, stated in each description.
///
/// The three shortest closes (wafer 5 frames, balloon 3, and the pencil lead's 0.02 mm threshold
/// over 15) run at 40 ms a frame, the rate the authors' loop ran at (their config gives the wafer
/// 0.04 s; for the others each tick runs two tag detections, about 41 ms). At the nominal 20 ms the
/// tips' acceleration alone deflects the 4 g plates past those thresholds before any contact (closing
/// in air: balloon +0.10 / +0.14 mm, wafer +0.06 / +0.09 mm, pencil lead +0.021 / +0.030 mm, thumb /
/// index, at frame 2): a false onset, which a rig that truly runs these presets at 50 Hz would show
/// too (`tests/sim/grasp.rs` keeps that as a test). A 2-frame debounce does not reject it (the spike
/// spans two frames) and doubles the other objects' peak forces.
pub fn builtin_objects() -> Vec<SoftObject> {
    vec![
        SoftObject {
            preset: "grape".into(),
            description: "grape: soft sphere Ø18 mm, 400 N/m, bursts above 3 N".into(),
            radius_m: 0.009,
            stiffness_n_per_m: 400.0,
            break_force_n: Some(3.0),
            path_fraction: 0.55,
            mass_kg: 0.007,
            control_period_s: None,
        },
        SoftObject {
            preset: "eggshell".into(),
            description: "eggshell: thin shell, 4000 N/m, cracks above 1.5 N".into(),
            radius_m: 0.02,
            stiffness_n_per_m: 4000.0,
            break_force_n: Some(1.5),
            path_fraction: 0.55,
            mass_kg: 0.006,
            control_period_s: None,
        },
        SoftObject {
            preset: "seaweed".into(),
            description: "seaweed: very soft sheet (as a Ø40 mm pad), 80 N/m, tears above 0.5 N"
                .into(),
            radius_m: 0.02,
            stiffness_n_per_m: 80.0,
            break_force_n: Some(0.5),
            path_fraction: 0.5,
            // Nori is about 7.5 mg/cm²: 0.1 g for a Ø40 mm piece, 0.2 g with margin.
            mass_kg: 0.0002,
            control_period_s: None,
        },
        SoftObject {
            preset: "chip".into(),
            description: "chip: a crisp, 2500 N/m, breaks above 1.2 N".into(),
            radius_m: 0.02,
            stiffness_n_per_m: 2500.0,
            break_force_n: Some(1.2),
            path_fraction: 0.55,
            mass_kg: 0.002,
            control_period_s: None,
        },
        SoftObject {
            preset: "dessert-cup".into(),
            description: "dessert cup: thin plastic, 600 N/m, dents above 2.5 N".into(),
            radius_m: 0.025,
            stiffness_n_per_m: 600.0,
            break_force_n: Some(2.5),
            path_fraction: 0.55,
            mass_kg: 0.01,
            control_period_s: None,
        },
        SoftObject {
            preset: "cone".into(),
            description: "cone: a wafer cone, 3000 N/m, cracks above 2 N".into(),
            radius_m: 0.015,
            stiffness_n_per_m: 3000.0,
            break_force_n: Some(2.0),
            path_fraction: 0.55,
            mass_kg: 0.004,
            control_period_s: None,
        },
        SoftObject {
            preset: "wafer".into(),
            description: "wafer: a wafer biscuit, 1500 N/m, crushes above 3 N; sits late on the \
                          path (0.7: a 5-frame close moves 20 % of it a frame)"
                .into(),
            radius_m: 0.02,
            stiffness_n_per_m: 1500.0,
            break_force_n: Some(3.0),
            path_fraction: 0.7,
            mass_kg: 0.003,
            control_period_s: Some(AUTHORS_PERIOD_S),
        },
        SoftObject {
            preset: "balloon".into(),
            description:
                "balloon: a small inflated balloon Ø50 mm, 150 N/m, does not pop in a grip".into(),
            radius_m: 0.025,
            stiffness_n_per_m: 150.0,
            break_force_n: None,
            path_fraction: 0.55,
            mass_kg: 0.002,
            control_period_s: Some(AUTHORS_PERIOD_S),
        },
        SoftObject {
            preset: "pencil-lead".into(),
            description: "pencil lead: 0.7 mm HB across a 20 mm gap, 1400 N/m in bending \
                          (48EI/L³), snaps above 0.7 N"
                .into(),
            radius_m: 0.003,
            stiffness_n_per_m: 1400.0,
            break_force_n: Some(0.7),
            path_fraction: 0.55,
            mass_kg: 0.001,
            control_period_s: Some(AUTHORS_PERIOD_S),
        },
    ]
}

/// The frame period the authors' delicate-grasp loop ran at, s (see [`builtin_objects`]).
pub const AUTHORS_PERIOD_S: f64 = 0.04;

/// Wrist height of the grasp scene (the hand in free space; the objects are mounted on the world).
const WRIST: [f64; 3] = [0.0, 0.0, 0.3];
/// Sensor frame period, s (the paper's control rate; the 40 ms closes read every other frame).
const SENSOR_PERIOD_NS: u64 = 20_000_000;

/// The plate-face centre of `module` at hand configuration `q` (scratch state).
fn face_at(
    scene: &Scene,
    state: &mut State,
    module: &str,
    q: &[f64; 16],
) -> Result<Point3<f64>, SimError> {
    scene.set_configuration(state, q, [0.0; 3]);
    let pose = scene.plate(module)?.pose(state);
    Ok(pose * Point3::new(-0.011, -0.002415, 0.0))
}

/// The interpolated hand pose at fraction `s`.
fn lerp(s: f64) -> [f64; 16] {
    let (a, b) = (AUTHORS_INITIAL, AUTHORS_TARGET);
    std::array::from_fn(|i| a[i] + s * (b[i] - a[i]))
}

/// Mass of each skin pad, kg (gravity-compensated: it only sets the pad's dynamics).
const SKIN_MASS_KG: f64 = 0.005;
/// Half height of the object's foot, which rests on the support, m.
const FOOT_HALF_M: f64 = 0.002;

/// `object` as a free body resting on a support column on the table, between the sensed tips'
/// paths: one skin pad per tip, each a sphere whose surface touches its tip's closing path at
/// `path_fraction`, on a slide joint along the approach whose spring is the object's stiffness (so
/// the force it takes is exactly k·compression); the body itself rests on its foot and is carried
/// only by what the fingers' grip holds. Returns the world MJCF.
fn object_mjcf(hand: &HandConfig, object: &SoftObject) -> Result<String, SimError> {
    let mut cfg = SceneConfig::new(hand.clone());
    cfg.wrist_pos = WRIST;
    let scene = Scene::new(cfg)?;
    let mut state = scene.model.make_data();
    let mut pads = Vec::new();
    for (module, _) in SENSED {
        let f = object.path_fraction;
        let p = face_at(&scene, &mut state, module, &lerp(f))?;
        let p2 = face_at(&scene, &mut state, module, &lerp(f + 0.01))?;
        let dir = (p2 - p)
            .try_normalize(1e-12)
            .ok_or_else(|| SimError::Config {
                field: "grasp path",
                message: format!("the {module} tip does not move along the grasp trajectory"),
            })?;
        // The sphere's surface touches the path at p; its centre lies further along the approach.
        pads.push((module, p + dir * object.radius_m, dir));
    }
    let base = Point3::from((pads[0].1.coords + pads[1].1.coords) / 2.0);
    // The foot sits below both pads; the support's top is the foot's bottom.
    let lowest = pads
        .iter()
        .map(|(_, c, _)| c.z - object.radius_m)
        .fold(f64::INFINITY, f64::min);
    let foot_z = lowest - FOOT_HALF_M - 0.001 - base.z;
    let top = base.z + foot_z - FOOT_HALF_M;
    let mut out = String::new();
    let _ = writeln!(
        out,
        r#"<geom name="obj_support" type="box" size="0.006 0.006 {h}" pos="{x} {y} {h}" rgba="0.6 0.6 0.55 1" contype="4" conaffinity="4" friction="0.8 0.02 0.0001"/>
<body name="obj" pos="{x} {y} {z}">
<freejoint name="obj_free"/>
<inertial pos="0 0 0" mass="{m}" diaginertia="1e-6 1e-6 1e-6"/>
<geom name="obj_foot" type="box" size="0.005 0.005 {fh}" pos="0 0 {fz}" rgba="0.5 0.1 0.6 1" contype="4" conaffinity="4" friction="0.8 0.02 0.0001"/>"#,
        h = top / 2.0,
        x = base.x,
        y = base.y,
        z = base.z,
        m = object.mass_kg,
        fh = FOOT_HALF_M,
        fz = foot_z,
    );
    for (module, c, dir) in &pads {
        let rel = c - base;
        let _ = writeln!(
            out,
            r#"<body name="obj_{module}" pos="{} {} {}" gravcomp="1">
<joint name="obj_{module}_skin" type="slide" axis="{} {} {}" stiffness="{}" damping="{}" range="-0.05 0.05" limited="true"/>
<inertial pos="0 0 0" mass="{}" diaginertia="1e-6 1e-6 1e-6"/>
<geom name="obj_{module}_pad" type="sphere" size="{}" rgba="0.5 0.1 0.6 1" contype="1" conaffinity="2" friction="1 0.02 0.0001"/>
</body>"#,
            rel.x,
            rel.y,
            rel.z,
            dir.x,
            dir.y,
            dir.z,
            object.stiffness_n_per_m,
            // About critical for the skin pad.
            2.0 * (object.stiffness_n_per_m * SKIN_MASS_KG).sqrt(),
            SKIN_MASS_KG,
            object.radius_m
        );
    }
    out.push_str("</body>\n");
    Ok(out)
}

/// Where the twin grasp's plate readings come from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GraspSensing {
    /// The true press depth of the tag frame plus Gaussian noise of σ `noise_m` (m): fast, for
    /// sweeps and tests.
    Truth {
        /// Noise σ, m.
        noise_m: f64,
    },
    /// The sensing pipeline (detection, tracking, pooled PnP, ΔL against a tare at the start pose) on
    /// each module's rendered 640 × 480 tip view, every sensor frame: what the real sensor would
    /// report, at the cost of a render per frame.
    Rendered,
}

/// The rendered tip views and the pipeline reading them.
struct RenderedSensing {
    cameras: TwinCameras,
    sensing: LoopSensing,
    /// The first failure of a render or a read (the controller sees an invalid reading meanwhile).
    error: Option<SimError>,
}

/// The rig the controller's traits are implemented on.
struct Rig {
    scene: Scene,
    state: State,
    hand_cmd: [f64; 16],
    wrist_target: Vector3<f64>,
    wrist_velocity: Vector3<f64>,
    rng: ChaCha8Rng,
    noise_m: f64,
    frames: u64,
    readings: [Option<PlateReading>; 2],
    skin_qpos: [usize; 2],
    stiffness: f64,
    peak_force_n: [f64; 2],
    /// Each sensed finger's skin pad geom.
    pad_geom: [usize; 2],
    /// When each sensed finger's pad was first in contact during the grasp, ns.
    first_touch_ns: [Option<u64>; 2],
    /// Whether the grasp has begun (the settle before it is never a touch).
    closing: bool,
    rendered: Option<RenderedSensing>,
}

impl Rig {
    fn time_ns(&self) -> u64 {
        (self.state.time() * 1e9).round() as u64
    }

    /// One physics step, with the wrist target integrating the arm's velocity and the sensor
    /// sampling at its frame times.
    fn step(&mut self) {
        let dt = self.scene.model.timestep();
        self.wrist_target += self.wrist_velocity * dt;
        let w = self.wrist_target;
        self.scene
            .command(&mut self.state, &self.hand_cmd, [w.x, w.y, w.z]);
        self.state.step(1);
        let now = self.time_ns();
        for (i, adr) in self.skin_qpos.iter().enumerate() {
            let q = self.state.qpos()[*adr];
            self.peak_force_n[i] = self.peak_force_n[i].max(self.stiffness * q.abs());
            if self.closing
                && self.first_touch_ns[i].is_none()
                && self.state.in_contact(self.pad_geom[i])
            {
                self.first_touch_ns[i] = Some(now);
            }
        }
        // On the rounded clock the controller's deadlines use: the float time of a step landing on a
        // frame boundary can sit an ulp below it, which would repeat the previous frame.
        let frame = self.time_ns() / SENSOR_PERIOD_NS;
        if frame > self.frames || self.readings[0].is_none() {
            self.frames = frame;
            self.sense(frame);
        }
    }

    /// The readings of sensor frame `frame`.
    fn sense(&mut self, frame: u64) {
        let depths = match &mut self.rendered {
            None => SENSED.map(|(module, _)| {
                let noise: f64 = self.rng.sample(rand_distr::StandardNormal);
                self.scene
                    .plate(module)
                    .ok()
                    .map(|p| p.tag_deformation(&self.state).press_depth() + self.noise_m * noise)
            }),
            Some(r) => {
                let read = r
                    .cameras
                    .render(&self.scene, &[&self.state])
                    .and_then(|()| r.sensing.read(&r.cameras, &self.scene, &self.state, 0));
                match read {
                    Ok(plates) => SENSED.map(|(module, _)| {
                        plates
                            .iter()
                            .find(|p| p.module == module)
                            .and_then(|p| p.delta_l)
                            .map(|d| d.press_depth())
                    }),
                    Err(e) => {
                        r.error.get_or_insert(e);
                        [None, None]
                    }
                }
            }
        };
        for (reading, depth) in self.readings.iter_mut().zip(depths) {
            *reading = Some(PlateReading {
                seq: frame,
                timestamp_ns: frame * SENSOR_PERIOD_NS,
                press_depth_m: depth,
            });
        }
    }

    /// Tares the rendered pipeline on the current state (the settled start pose) and takes the first
    /// reading; nothing to do for true readings.
    fn tare(&mut self) -> Result<(), SimError> {
        let Some(r) = &mut self.rendered else {
            return Ok(());
        };
        r.cameras.render(&self.scene, &[&self.state])?;
        r.sensing.tare(&r.cameras, &self.scene, &self.state, 0)?;
        self.sense(self.frames);
        Ok(())
    }
}

/// A handle to the rig for one of the controller's traits.
#[derive(Clone)]
struct Handle(Rc<RefCell<Rig>>);

impl Hand for Handle {
    fn joint_count(&self) -> usize {
        16
    }

    fn command_positions(&mut self, positions: &[f64]) -> Result<(), DeviceError> {
        let mut r = self.0.borrow_mut();
        if positions.len() != 16 {
            return Err(DeviceError::bad_request(format!(
                "expected 16 joint targets, got {}",
                positions.len()
            )));
        }
        r.hand_cmd.copy_from_slice(positions);
        Ok(())
    }

    fn read_positions(&mut self, out: &mut [f64]) -> Result<(), DeviceError> {
        let r = self.0.borrow();
        for (o, adr) in out.iter_mut().zip(r.scene.hand_qpos) {
            *o = r.state.qpos()[adr];
        }
        Ok(())
    }
}

impl Arm for Handle {
    fn command_velocity(&mut self, velocity_mps: Vector3<f64>) -> Result<(), DeviceError> {
        self.0.borrow_mut().wrist_velocity = velocity_mps;
        Ok(())
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        self.0.borrow_mut().wrist_velocity = Vector3::zeros();
        Ok(())
    }
}

impl PlateStream for Handle {
    fn module_count(&self) -> usize {
        2
    }

    fn latest(&mut self, module: usize) -> Result<Option<PlateReading>, DeviceError> {
        Ok(self.0.borrow().readings.get(module).copied().flatten())
    }
}

impl Clock for Handle {
    fn now_ns(&self) -> u64 {
        self.0.borrow().time_ns()
    }

    fn sleep_until(&mut self, deadline_ns: u64) {
        let mut r = self.0.borrow_mut();
        while r.time_ns() < deadline_ns {
            r.step();
        }
    }
}

/// The result of one object's grasp on the twin.
#[derive(Clone, Debug, Serialize)]
pub struct TwinGrasp {
    /// The object.
    pub object: SoftObject,
    /// The controller's report.
    pub report: GraspReport,
    /// Peak contact force on the object at the thumb and index, N.
    pub peak_force_n: [f64; 2],
    /// The first closing tick whose reading can show the thumb's and the index's touch (the tick
    /// starting at or after its pad was first in contact), if it touched: an onset before it is
    /// false.
    pub touch_tick: [Option<u32>; 2],
    /// Whether the object broke (peak force above its limit).
    pub broken: bool,
    /// How far the object rose from where it rested when the grasp began, m.
    pub object_rise_m: f64,
    /// Whether the grip carried the object: it rose by at least 80 % of the hand's lift.
    pub carried: bool,
}

/// Runs the delicate grasp (per-finger stops unless `policy` says otherwise; a stopped finger
/// holds as `hold` says) on `object` with the onset `preset`, the plates read as `sensing` says,
/// seeded.
pub fn grasp_object(
    hand: &HandConfig,
    object: &SoftObject,
    preset: &ObjectPreset,
    policy: StopPolicy,
    hold: StopHold,
    sensing: GraspSensing,
    seed: u64,
) -> Result<TwinGrasp, SimError> {
    let mut cfg = SceneConfig::new(hand.clone());
    cfg.wrist_pos = WRIST;
    cfg.world = object_mjcf(hand, object)?;
    let scene = Scene::new(cfg)?;
    let skin_qpos = [
        scene.model.joint_qpos("obj_thumb_skin")?,
        scene.model.joint_qpos("obj_index_skin")?,
    ];
    let object_body = scene.model.body("obj")?;
    let pad_geom = [
        scene.model.geom("obj_thumb_pad")?,
        scene.model.geom("obj_index_pad")?,
    ];
    let mut state = scene.model.make_data();
    scene.set_configuration(&mut state, &AUTHORS_INITIAL, [0.0; 3]);
    let (noise_m, rendered) = match sensing {
        GraspSensing::Truth { noise_m } => (noise_m, None),
        GraspSensing::Rendered => {
            let select = CameraSelection {
                policy: false,
                sensing: true,
                third: false,
            };
            let cameras = TwinCameras::new(
                &scene,
                &CameraRigConfig::default(),
                select,
                1,
                Randomization::off(),
                seed,
            )?;
            let sensing = LoopSensing::new(&cameras, &fingereye_sense::SensorConfig::default())?;
            (
                0.0,
                Some(RenderedSensing {
                    cameras,
                    sensing,
                    error: None,
                }),
            )
        }
    };
    let rendered_run = rendered.is_some();
    let rig = Rc::new(RefCell::new(Rig {
        scene,
        state,
        hand_cmd: AUTHORS_INITIAL,
        wrist_target: Vector3::zeros(),
        wrist_velocity: Vector3::zeros(),
        rng: ChaCha8Rng::seed_from_u64(seed),
        noise_m,
        frames: 0,
        readings: [None, None],
        skin_qpos,
        stiffness: object.stiffness_n_per_m,
        peak_force_n: [0.0; 2],
        pad_geom,
        first_touch_ns: [None; 2],
        closing: false,
        rendered: None,
    }));
    let mut h = Handle(rig.clone());
    // Settle at the start pose (on true readings: nothing to render before the tare), then tare.
    let settle = h.now_ns() + 200_000_000;
    h.sleep_until(settle);
    if rendered_run {
        let mut r = rig.borrow_mut();
        r.rendered = rendered;
        r.tare()?;
    }
    let fingers = fingereye_control::leap_fingers();
    let mut cfg = DelicateGraspConfig::new(
        AUTHORS_INITIAL.to_vec(),
        AUTHORS_TARGET.to_vec(),
        fingers,
        policy,
        preset,
    );
    cfg.hold = hold;
    cfg.control_dt_s = object.frame_period_s(cfg.control_dt_s);
    let period_ns = cfg.control_dt_s * 1e9;
    let controller = DelicateGrasp::new(cfg).map_err(SimError::Grasp)?;
    let rested_z = rig.borrow().state.body_pose(object_body).translation.z;
    let start_ns = {
        let mut r = rig.borrow_mut();
        r.closing = true;
        r.time_ns()
    };
    let (mut hand_h, mut arm_h, mut stream_h, mut clock_h) = (h.clone(), h.clone(), h.clone(), h);
    let run = controller.run(&mut hand_h, &mut arm_h, &mut stream_h, &mut clock_h);
    // A render or read that failed is the cause of whatever the controller reported.
    if let Some(e) = rig
        .borrow_mut()
        .rendered
        .as_mut()
        .and_then(|r| r.error.take())
    {
        return Err(e);
    }
    let report = run.map_err(SimError::Grasp)?;
    let peak = rig.borrow().peak_force_n;
    // Tick k starts at k periods after the first; the first reading that can show a touch at t is
    // the one of the first tick starting at or after t.
    let touch_tick = rig
        .borrow()
        .first_touch_ns
        .map(|t| t.map(|t| ((t.saturating_sub(start_ns) as f64) / period_ns - 1e-9).ceil() as u32));
    let object_rise_m = rig.borrow().state.body_pose(object_body).translation.z - rested_z;
    let broken = object
        .break_force_n
        .is_some_and(|limit| peak.iter().any(|f| *f > limit));
    let carried = object_rise_m >= 0.8 * report.lift_distance_m;
    Ok(TwinGrasp {
        object: object.clone(),
        report,
        peak_force_n: peak,
        touch_tick,
        broken,
        object_rise_m,
        carried,
    })
}
