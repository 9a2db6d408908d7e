//! A scene: options, the table, task bodies and the hand in one MJCF document, compiled once; and
//! the FingerEye plates read from a state as ΔL in our plate frame.

use fingereye_sense::Deformation;
use nalgebra::{Isometry3, Matrix3, Matrix6, Rotation3, UnitQuaternion, Vector3};

use crate::hand::{hand_mjcf, HandConfig, HAND_JOINTS, PLATE_JOINTS};
use crate::physics::{Model, State};
use crate::SimError;

/// What goes into a scene besides the hand.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneConfig {
    /// The hand.
    pub hand: HandConfig,
    /// Wrist (palm origin) position at the reference configuration, world m.
    pub wrist_pos: [f64; 3],
    /// Physics time step, s (default: 0.002).
    pub timestep: f64,
    /// Extra `<worldbody>` MJCF (task objects).
    pub world: String,
    /// Extra `<default>` classes / `<asset>` MJCF, spliced into `<asset>`.
    pub assets: String,
    /// Extra `<contact>` MJCF (`<exclude>` pairs of task bodies).
    pub contact: String,
}

impl SceneConfig {
    /// A scene with just the hand over the table.
    pub fn new(hand: HandConfig) -> Self {
        Self {
            hand,
            wrist_pos: [0.0, 0.0, 0.15],
            timestep: 0.002,
            world: String::new(),
            assets: String::new(),
            contact: String::new(),
        }
    }

    /// The whole MJCF document.
    pub fn mjcf(&self) -> String {
        let hand = hand_mjcf(&self.hand, self.wrist_pos, self.timestep);
        format!(
            r#"<mujoco model="fingereye-twin">
<compiler angle="radian" autolimits="true"/>
<option timestep="{dt}" integrator="implicitfast" cone="elliptic" impratio="10" gravity="0 0 -9.81"/>
<size memory="20M"/>
<asset>{assets}</asset>
<worldbody>
<light pos="0 0 1" dir="0 0 -1" directional="true"/>
<geom name="table" type="box" size="0.5 0.5 0.01" pos="0 0 -0.01" rgba="0.45 0.45 0.45 1" contype="1" conaffinity="3" friction="0.8 0.02 0.0001"/>
{world}
{body}
</worldbody>
<actuator>
{act}</actuator>
<contact>
{contact}{extra_contact}</contact>
</mujoco>
"#,
            dt = self.timestep,
            assets = self.assets,
            world = self.world,
            body = hand.body,
            act = hand.actuators,
            contact = hand.contact,
            extra_contact = self.contact
        )
    }
}

/// Centre of the plate's outer contact face in the plate link frame (outward normal local −x).
pub const FACE_CENTRE: Vector3<f64> = Vector3::new(-0.011, -0.002415, 0.0);

/// Our plate frame from the plate link frame: x = local z, y = local y, z = −local x.
fn ours_from_local() -> Matrix3<f64> {
    Matrix3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0)
}

/// One FingerEye plate of a scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Plate {
    /// Module name (`index`, `thumb`, `middle`).
    pub module: String,
    plate_body: usize,
    holder_body: usize,
    /// The plate link frame in the holder frame at zero deformation.
    holder_from_rest: Isometry3<f64>,
}

impl Plate {
    /// ΔL of the plate against its rest pose on the holder, in our plate frame: the ground truth the
    /// simulated sensor is scored against.
    pub fn deformation(&self, state: &State) -> Deformation {
        let holder = state.body_pose(self.holder_body);
        let plate = state.body_pose(self.plate_body);
        let rel = (holder * self.holder_from_rest).inverse() * plate;
        let m = ours_from_local();
        let t = m * rel.translation.vector;
        // Conjugating the quaternion (not the matrix) keeps the rotation vector exact near identity,
        // where acos of a trace a hair above 3 would be NaN.
        let q_m = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
        Deformation {
            translation: t,
            rotation: (q_m * rel.rotation * q_m.inverse()).scaled_axis(),
        }
    }

    /// ΔL of the tag frame (tag 0's centre, our plate axes: what the sensing pipeline measures)
    /// against its rest pose on the holder. It differs from [`Plate::deformation`] (the link frame, at
    /// the centre of mass) by the tag's 9 mm lever arm when the plate tilts: 80 mrad of tilt moves the
    /// tag frame 0.7 mm more than the link frame.
    pub fn tag_deformation(&self, state: &State) -> Deformation {
        let tag = crate::cameras::link_from_tag();
        let rest = state.body_pose(self.holder_body) * self.holder_from_rest * tag;
        let now = state.body_pose(self.plate_body) * tag;
        Deformation::from_relative_pose(&(rest.inverse() * now))
    }

    /// Applies a wrench given in our plate frame (N, N·m) at the plate origin (its centre of mass).
    pub fn apply_wrench(&self, state: &mut State, wrench: &[f64; 6]) {
        let plate = state.body_pose(self.plate_body).rotation;
        self.apply_wrench_along(state, plate, wrench);
    }

    /// Applies a wrench given in the plate's rest frame on its holder (our axes) at the plate
    /// origin: a load that turns with the finger but not with the plate, as a calibration bench's
    /// weights and force sensor do, so the settled ΔL is exactly K⁻¹F to first order.
    pub fn apply_wrench_at_rest(&self, state: &mut State, wrench: &[f64; 6]) {
        let rest = (state.body_pose(self.holder_body) * self.holder_from_rest).rotation;
        self.apply_wrench_along(state, rest, wrench);
    }

    /// Applies `wrench`, given in our axes of the frame `world_from_local`, at the plate origin.
    fn apply_wrench_along(
        &self,
        state: &mut State,
        world_from_local: UnitQuaternion<f64>,
        wrench: &[f64; 6],
    ) {
        let world_from_ours =
            world_from_local.to_rotation_matrix().matrix() * ours_from_local().transpose();
        let f = world_from_ours * Vector3::new(wrench[0], wrench[1], wrench[2]);
        let t = world_from_ours * Vector3::new(wrench[3], wrench[4], wrench[5]);
        state.apply_wrench(self.plate_body, f, t);
    }

    /// Holds `wrench` (our plate frame) on the plate for `steps` physics steps, re-applying it each
    /// step in the plate's current frame (the plate rotates under torque), then releases it.
    pub fn hold_wrench(&self, state: &mut State, wrench: &[f64; 6], steps: usize) {
        for _ in 0..steps {
            self.apply_wrench(state, wrench);
            state.step(1);
        }
        self.apply_wrench(state, &[0.0; 6]);
    }

    /// Body id of the plate.
    pub fn plate_body(&self) -> usize {
        self.plate_body
    }

    /// Body id of the holder the plate's springs and the module's cameras are fixed to.
    pub fn holder_body(&self) -> usize {
        self.holder_body
    }

    /// The plate link frame at zero deformation, in the holder frame.
    pub fn holder_from_rest(&self) -> Isometry3<f64> {
        self.holder_from_rest
    }

    /// World pose of the plate link frame.
    pub fn pose(&self, state: &State) -> Isometry3<f64> {
        state.body_pose(self.plate_body)
    }

    /// The contact face: its centre and outward unit normal in the world.
    pub fn face(&self, state: &State) -> (nalgebra::Point3<f64>, Vector3<f64>) {
        let pose = self.pose(state);
        (
            pose * nalgebra::Point3::from(FACE_CENTRE),
            pose.rotation * Vector3::new(-1.0, 0.0, 0.0),
        )
    }
}

/// A compiled scene with the indices of the hand's actuators and plates.
pub struct Scene {
    /// The compiled model.
    pub model: Model,
    /// The plates present (index and thumb, and middle when configured).
    pub plates: Vec<Plate>,
    /// Actuator ids of wrist x, y, z.
    pub wrist_actuators: [usize; 3],
    /// Actuator ids of the 16 LEAP joints ([`HAND_JOINTS`] order).
    pub hand_actuators: [usize; 16],
    /// qpos addresses of the 16 LEAP joints.
    pub hand_qpos: [usize; 16],
    /// qpos addresses of wrist x, y, z.
    pub wrist_qpos: [usize; 3],
    /// The configuration it was built from.
    pub config: SceneConfig,
}

impl Scene {
    /// Compiles the scene.
    pub fn new(config: SceneConfig) -> Result<Self, SimError> {
        if !(config.timestep > 0.0 && config.timestep <= 0.01) {
            return Err(SimError::Config {
                field: "timestep",
                message: format!("{} s; must be in (0, 0.01]", config.timestep),
            });
        }
        let mut model = Model::from_mjcf(&config.mjcf())?;
        let springs = config.hand.plate.joint_springs(config.timestep);
        let off_diagonal = |m: &Matrix6<f64>| m - Matrix6::from_diagonal(&m.diagonal());
        let (k_coupled, c_coupled) = (off_diagonal(&springs.k), off_diagonal(&springs.c));
        let mut plates = Vec::new();
        for (module, offset) in [
            ("index", [-0.0037, -0.03543, 0.0145]),
            ("thumb", [-0.0067, -0.04593, -0.0145]),
            ("middle", [-0.0037, -0.03543, 0.0145]),
        ] {
            if module == "middle" && !config.hand.middle_module {
                continue;
            }
            if config.hand.plate.coupled {
                let joints = PLATE_JOINTS.map(|j| format!("{module}_plate_{j}"));
                model.couple_joints(joints.each_ref().map(String::as_str), k_coupled, c_coupled)?;
            }
            plates.push(Plate {
                module: module.into(),
                plate_body: model.body(&format!("{module}_plate"))?,
                holder_body: model.body(&format!("{module}_holder"))?,
                holder_from_rest: Isometry3::from_parts(
                    Vector3::from(offset).into(),
                    UnitQuaternion::identity(),
                ),
            });
        }
        let wa = ["wrist_x", "wrist_y", "wrist_z"];
        let wrist_actuators = [
            model.actuator(wa[0])?,
            model.actuator(wa[1])?,
            model.actuator(wa[2])?,
        ];
        let wrist_qpos = [
            model.joint_qpos(wa[0])?,
            model.joint_qpos(wa[1])?,
            model.joint_qpos(wa[2])?,
        ];
        let mut hand_actuators = [0; 16];
        let mut hand_qpos = [0; 16];
        for (i, j) in HAND_JOINTS.iter().enumerate() {
            hand_actuators[i] = model.actuator(j)?;
            hand_qpos[i] = model.joint_qpos(j)?;
        }
        Ok(Self {
            model,
            plates,
            wrist_actuators,
            hand_actuators,
            hand_qpos,
            wrist_qpos,
            config,
        })
    }

    /// The plate of `module`.
    pub fn plate(&self, module: &str) -> Result<&Plate, SimError> {
        self.plates
            .iter()
            .find(|p| p.module == module)
            .ok_or_else(|| SimError::Name {
                kind: "FingerEye module",
                name: module.to_owned(),
            })
    }

    /// Commands the 16 hand joints (rad) and the wrist offset from its reference position (m).
    pub fn command(&self, state: &mut State, hand: &[f64; 16], wrist_offset: [f64; 3]) {
        for (a, q) in self.hand_actuators.iter().zip(hand) {
            state.set_ctrl(*a, *q);
        }
        for (a, x) in self.wrist_actuators.iter().zip(wrist_offset) {
            state.set_ctrl(*a, x);
        }
    }

    /// Sets the hand joints and wrist directly (and their targets), at rest: for resets.
    pub fn set_configuration(&self, state: &mut State, hand: &[f64; 16], wrist_offset: [f64; 3]) {
        {
            let q = state.qpos_mut();
            for (adr, v) in self.hand_qpos.iter().zip(hand) {
                q[*adr] = *v;
            }
            for (adr, v) in self.wrist_qpos.iter().zip(wrist_offset) {
                q[*adr] = v;
            }
        }
        state.qvel_mut().fill(0.0);
        self.command(state, hand, wrist_offset);
        state.forward();
    }
}
