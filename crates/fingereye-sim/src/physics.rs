//! The physics engine behind a small interface: one MuJoCo model (shared, read-only) and one data
//! per environment. Everything MuJoCo-specific stays in this file.

use std::sync::Arc;

use mujoco_rs::prelude::{MjData, MjModel, MjtObjBase};
use nalgebra::{Isometry3, Matrix6, Quaternion, Translation3, UnitQuaternion, Vector3, Vector6};

use crate::SimError;

/// The MuJoCo release `mujoco-rs` is pinned to (and `scripts/setup.sh` installs).
pub const MUJOCO_VERSION: &str = "3.17.0";

/// Checks that the loaded libmujoco is the pinned release (a mismatched ABI would corrupt memory).
pub fn check_library() -> Result<(), SimError> {
    let found = mujoco_rs::mujoco_version();
    if found == MUJOCO_VERSION {
        Ok(())
    } else {
        Err(SimError::Library {
            found: found.to_owned(),
            expected: MUJOCO_VERSION,
        })
    }
}

/// A compiled model, shared by every environment built from it.
#[derive(Clone)]
pub struct Model {
    inner: Arc<MjModel>,
    couplings: Arc<Vec<Coupling>>,
}

/// Stiffness and damping between six one-dof joints that MJCF joint springs (one joint each)
/// cannot express: applied as the generalised force −(K·q + C·q̇) before every step.
#[derive(Clone, Debug)]
struct Coupling {
    qpos: [usize; 6],
    dofs: [usize; 6],
    k: Matrix6<f64>,
    c: Matrix6<f64>,
}

impl Model {
    /// Compiles an MJCF document.
    pub fn from_mjcf(xml: &str) -> Result<Self, SimError> {
        check_library()?;
        let inner = MjModel::from_xml_string(xml).map_err(SimError::Model)?;
        Ok(Self {
            inner: Arc::new(inner),
            couplings: Arc::new(Vec::new()),
        })
    }

    /// Couples six one-dof joints by `k` and `c` (their joint coordinates; the terms their own MJCF
    /// springs do not already hold), from now on in every state made from this model.
    pub(crate) fn couple_joints(
        &mut self,
        joints: [&str; 6],
        k: Matrix6<f64>,
        c: Matrix6<f64>,
    ) -> Result<(), SimError> {
        let mut qpos = [0; 6];
        let mut dofs = [0; 6];
        for (i, name) in joints.iter().enumerate() {
            qpos[i] = self.joint_qpos(name)?;
            dofs[i] = self.joint_dof(name)?;
        }
        Arc::make_mut(&mut self.couplings).push(Coupling { qpos, dofs, k, c });
        Ok(())
    }

    /// Physics time step, s.
    pub fn timestep(&self) -> f64 {
        self.inner.ffi().opt.timestep
    }

    fn id(&self, kind: MjtObjBase, what: &'static str, name: &str) -> Result<usize, SimError> {
        self.inner
            .name_to_id(kind, name)
            .ok_or_else(|| SimError::Name {
                kind: what,
                name: name.to_owned(),
            })
    }

    /// Id of a body.
    pub fn body(&self, name: &str) -> Result<usize, SimError> {
        self.id(MjtObjBase::mjOBJ_BODY, "body", name)
    }

    /// Id of a geom.
    pub fn geom(&self, name: &str) -> Result<usize, SimError> {
        self.id(MjtObjBase::mjOBJ_GEOM, "geom", name)
    }

    /// Id of an actuator.
    pub fn actuator(&self, name: &str) -> Result<usize, SimError> {
        self.id(MjtObjBase::mjOBJ_ACTUATOR, "actuator", name)
    }

    /// Address of a 1-DoF joint's position in qpos.
    pub fn joint_qpos(&self, name: &str) -> Result<usize, SimError> {
        let id = self.id(MjtObjBase::mjOBJ_JOINT, "joint", name)?;
        Ok(self.inner.jnt_qposadr()[id] as usize)
    }

    /// Address of a 1-DoF joint's velocity in qvel.
    pub fn joint_dof(&self, name: &str) -> Result<usize, SimError> {
        let id = self.id(MjtObjBase::mjOBJ_JOINT, "joint", name)?;
        Ok(self.inner.jnt_dofadr()[id] as usize)
    }

    /// Number of position coordinates.
    pub fn nq(&self) -> usize {
        self.inner.ffi().nq as usize
    }

    /// Every geom's static description (for rendering and tactile maps), in geom id order.
    pub fn geoms(&self) -> Vec<GeomInfo> {
        let m = &*self.inner;
        let n = m.ffi().ngeom as usize;
        let (types, sizes, rgba, bodies, data) = (
            m.geom_type(),
            m.geom_size(),
            m.geom_rgba(),
            m.geom_bodyid(),
            m.geom_dataid(),
        );
        let (contype, conaff) = (m.geom_contype(), m.geom_conaffinity());
        (0..n)
            .map(|i| {
                let kind = match types[i] as i32 {
                    0 => GeomKind::Plane,
                    2 => GeomKind::Sphere,
                    3 => GeomKind::Capsule,
                    4 => GeomKind::Ellipsoid,
                    5 => GeomKind::Cylinder,
                    6 => GeomKind::Box,
                    7 => GeomKind::Mesh,
                    _ => GeomKind::Other,
                };
                let mesh = (kind == GeomKind::Mesh && data[i] >= 0).then(|| {
                    let id = data[i] as usize;
                    let (va, vn) = (m.mesh_vertadr()[id] as usize, m.mesh_vertnum()[id] as usize);
                    let (fa, fnum) = (m.mesh_faceadr()[id] as usize, m.mesh_facenum()[id] as usize);
                    let verts = m.mesh_vert()[va..va + vn].to_vec();
                    let faces = m.mesh_face()[fa..fa + fnum]
                        .iter()
                        .map(|f| f.map(|k| k.max(0) as u32))
                        .collect();
                    (verts, faces)
                });
                GeomInfo {
                    id: i,
                    name: m
                        .id_to_name(MjtObjBase::mjOBJ_GEOM, i)
                        .unwrap_or("")
                        .to_owned(),
                    kind,
                    size: sizes[i],
                    rgba: rgba[i],
                    body: bodies[i].max(0) as usize,
                    body_name: m
                        .id_to_name(MjtObjBase::mjOBJ_BODY, bodies[i].max(0) as usize)
                        .unwrap_or("")
                        .to_owned(),
                    root_body: m.body_rootid()[bodies[i].max(0) as usize].max(0) as usize,
                    collides: contype[i] != 0 || conaff[i] != 0,
                    mesh,
                }
            })
            .collect()
    }

    /// A fresh state of this model, at its reference configuration.
    pub fn make_data(&self) -> State {
        let mut data = MjData::new(self.inner.clone());
        data.forward();
        State {
            data,
            couplings: self.couplings.clone(),
        }
    }
}

/// The simulated state of one environment.
pub struct State {
    data: MjData<Arc<MjModel>>,
    couplings: Arc<Vec<Coupling>>,
}

impl State {
    /// Advances `n` physics steps.
    pub fn step(&mut self, n: usize) {
        for _ in 0..n {
            self.apply_couplings();
            self.data.step();
        }
    }

    /// Writes each coupling's force for the current positions and velocities into
    /// `qfrc_applied` (its joints' entries are the coupling's alone).
    fn apply_couplings(&mut self) {
        for coupling in self.couplings.iter() {
            let q = Vector6::from_fn(|i, _| self.data.qpos()[coupling.qpos[i]]);
            let v = Vector6::from_fn(|i, _| self.data.qvel()[coupling.dofs[i]]);
            let force = -(coupling.k * q + coupling.c * v);
            let applied = self.data.qfrc_applied_mut();
            for (dof, f) in coupling.dofs.iter().zip(force.iter()) {
                applied[*dof] = *f;
            }
        }
    }

    /// Recomputes derived quantities (poses, contacts) after qpos was set.
    pub fn forward(&mut self) {
        self.data.forward();
    }

    /// Back to the model's reference configuration, time 0.
    pub fn reset(&mut self) {
        self.data.reset();
        self.data.forward();
    }

    /// Simulation time, s.
    pub fn time(&self) -> f64 {
        self.data.ffi().time
    }

    /// Generalised positions.
    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    /// Generalised positions, to set a configuration (call [`State::forward`] after).
    pub fn qpos_mut(&mut self) -> &mut [f64] {
        self.data.qpos_mut()
    }

    /// Generalised velocities.
    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }

    /// Generalised velocities, to set or zero them.
    pub fn qvel_mut(&mut self) -> &mut [f64] {
        self.data.qvel_mut()
    }

    /// Sets actuator `id`'s control (position target for position actuators).
    pub fn set_ctrl(&mut self, id: usize, value: f64) {
        if let Some(c) = self.data.ctrl_mut().get_mut(id) {
            *c = value;
        }
    }

    /// Actuator `id`'s current control.
    pub fn ctrl(&self, id: usize) -> f64 {
        self.data.ctrl().get(id).copied().unwrap_or(f64::NAN)
    }

    /// Pose of body `id` in the world (`world_from_body`).
    pub fn body_pose(&self, id: usize) -> Isometry3<f64> {
        let p = self.data.xpos()[id];
        let q = self.data.xquat()[id];
        Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::new_normalize(Quaternion::new(q[0], q[1], q[2], q[3])),
        )
    }

    /// Applies a world-frame force (N) and torque (N·m) at body `id`'s centre of mass until changed.
    pub fn apply_wrench(&mut self, id: usize, force: Vector3<f64>, torque: Vector3<f64>) {
        if let Some(w) = self.data.xfrc_applied_mut().get_mut(id) {
            *w = [force.x, force.y, force.z, torque.x, torque.y, torque.z];
        }
    }

    /// Pose of geom `id` in the world (`world_from_geom`).
    pub fn geom_pose(&self, id: usize) -> Isometry3<f64> {
        let p = self.data.geom_xpos()[id];
        let r = self.data.geom_xmat()[id];
        let m = nalgebra::Matrix3::new(r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]);
        Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(m)),
        )
    }

    /// Number of active contacts.
    pub fn contacts(&self) -> usize {
        self.data.ffi().ncon as usize
    }

    /// Whether geom `id` is in any active contact.
    pub fn in_contact(&self, id: usize) -> bool {
        let Ok(id) = i32::try_from(id) else {
            return false;
        };
        self.data.contact().iter().any(|c| c.geom.contains(&id))
    }
}

/// MuJoCo geom types we render and measure.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GeomKind {
    /// Infinite plane (size: half extents for rendering).
    Plane,
    /// Sphere (`size[0]`: radius).
    Sphere,
    /// Capsule along local z (radius, half length).
    Capsule,
    /// Ellipsoid (three semi-axes).
    Ellipsoid,
    /// Cylinder along local z (radius, half length).
    Cylinder,
    /// Box (three half sizes).
    Box,
    /// Triangle mesh.
    Mesh,
    /// Height fields and the rest: not drawn.
    Other,
}

/// A mesh geom's vertices and counter-clockwise faces, in the geom frame.
pub type MeshData = (Vec<[f32; 3]>, Vec<[u32; 3]>);

/// A geom's static description.
#[derive(Clone, Debug, PartialEq)]
pub struct GeomInfo {
    /// Geom id.
    pub id: usize,
    /// Geom name ("" when unnamed).
    pub name: String,
    /// Type.
    pub kind: GeomKind,
    /// MuJoCo size parameters (m).
    pub size: [f64; 3],
    /// Colour.
    pub rgba: [f32; 4],
    /// Body id.
    pub body: usize,
    /// Body name.
    pub body_name: String,
    /// The body's ancestor that is a direct child of the world (0 for world geoms).
    pub root_body: usize,
    /// Whether it takes part in collisions.
    pub collides: bool,
    /// Vertices and faces of a mesh geom (in the geom frame).
    pub mesh: Option<MeshData>,
}
