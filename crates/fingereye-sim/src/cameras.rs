//! The twin's cameras: per FingerEye module a tip and a root camera on the holder (they do not follow
//! the plate's compliance), a wrist camera on the palm and an optional third-person camera, all
//! rendered by `fingereye-render` in one batch per control step, with seeded domain randomisation.
//!
//! Mount geometry (paper, appendix "Complementary binocular cameras"; `presets/cameras.toml`): the
//! tip camera looks along the plate normal from 10 mm behind the printed tags; the root camera sits
//! toward the finger root, tilted 21.48° toward the fingertip, with the same 120° lens. Poses are given
//! in the module's tag frame at rest (our plate frame: x, y in the plate, z out of the fingertip).

use std::path::Path;

use fingereye_camera::CameraModel;
pub use fingereye_render::StageTimes;
use fingereye_render::{
    augment, CameraNoise, Instance, Light, Mesh, PlateArt, PrintStyle, Renderer, RendererDesc,
    ViewPose, ViewSpec,
};
use fingereye_tags::{BoardLayout, TagFamily};
use image::RgbImage;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::physics::{GeomInfo, GeomKind, State};
use crate::scene::Scene;
use crate::SimError;

/// Tag-0 centre on the acrylic's inner surface in the plate link frame: 2 mm behind the contact face
/// (local x = −11 mm), centred on it.
pub const TAG_CENTRE_LOCAL: Vector3<f64> = Vector3::new(-0.009, -0.002415, 0.0);

/// Our plate frame's axes in the plate link frame (x = local z, y = local y, z = −local x).
fn local_from_ours() -> Matrix3<f64> {
    Matrix3::new(0.0, 0.0, -1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0)
}

/// The tag frame (origin at tag 0's centre, our plate axes) in the plate link frame.
pub fn link_from_tag() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(TAG_CENTRE_LOCAL),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(local_from_ours())),
    )
}

/// A camera mount in its parent frame: a position and either a rotation vector or a point to look at.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mount {
    /// Position in the parent frame (m).
    pub position_m: [f64; 3],
    /// Rotation vector of the camera (OpenCV axes: x right, y down, z forward) in the parent frame
    /// (rad); ignored when `look_at_m` is given.
    #[serde(default)]
    pub rotation_rad: [f64; 3],
    /// A point the optical axis goes through (m, parent frame).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub look_at_m: Option<[f64; 3]>,
    /// With `look_at_m`: the parent-frame direction that is up in the image.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub up: Option<[f64; 3]>,
}

impl Mount {
    /// The mount as `parent_from_camera`.
    pub fn isometry(&self) -> Isometry3<f64> {
        let rotation = match self.look_at_m {
            Some(target) => {
                look_at_rotation(self.position_m, target, self.up.unwrap_or([0.0, 0.0, 1.0]))
            }
            None => UnitQuaternion::from_scaled_axis(Vector3::from(self.rotation_rad)),
        };
        Isometry3::from_parts(Translation3::from(Vector3::from(self.position_m)), rotation)
    }
}

/// The rotation of a camera at `eye` looking at `target` with image-up along `up`.
fn look_at_rotation(eye: [f64; 3], target: [f64; 3], up: [f64; 3]) -> UnitQuaternion<f64> {
    let z = (Vector3::from(target) - Vector3::from(eye)).normalize();
    let down = -Vector3::from(up);
    let x = down.cross(&z).normalize();
    let y = z.cross(&x);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(
        &[x, y, z],
    )))
}

/// Where the twin's cameras are and what they are like.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraRigConfig {
    /// Policy image size [width, height] of every camera (the authors': 256 × 192).
    pub policy_size: [u32; 2],
    /// FingerEye lens at the sensing resolution (640 × 480); policy images use it scaled.
    pub fingereye_lens: CameraModel,
    /// Tip camera in the module's tag frame at rest.
    pub tip: Mount,
    /// Root camera in the module's tag frame at rest.
    pub root: Mount,
    /// Wrist camera lens at the policy size.
    pub wrist_lens: CameraModel,
    /// Wrist camera in the palm frame.
    pub wrist: Mount,
    /// Third-person camera lens (videos).
    pub third_lens: CameraModel,
    /// Third-person camera in the world.
    pub third: Mount,
    /// Sub-rays per pixel axis where the 640 × 480 sensing views sample the plate.
    pub plate_supersample: u32,
    /// Sub-rays per pixel axis where the policy-size FingerEye views sample the plate (the print is
    /// mip-mapped, so one ray per pixel is already area-filtered; 1 draws it in the renderer's world
    /// pass, its fast path, see `fingereye_render::ViewSpec::supersample`).
    pub policy_supersample: u32,
}

/// A camera at `eye` looking at `target` with image-up along `up`, as a mount.
pub fn look_at(eye: [f64; 3], target: [f64; 3], up: [f64; 3]) -> Mount {
    Mount {
        position_m: eye,
        rotation_rad: [0.0; 3],
        look_at_m: Some(target),
        up: Some(up),
    }
}

impl Default for CameraRigConfig {
    fn default() -> Self {
        let tilt = 21.48f64.to_radians();
        Self {
            policy_size: [256, 192],
            fingereye_lens: CameraModel::simulated_tip(),
            // 10 mm behind the tags, looking out along the plate normal.
            tip: Mount {
                position_m: [0.0, 0.0, -0.010],
                rotation_rad: [0.0; 3],
                look_at_m: None,
                up: None,
            },
            // Toward the finger root (+y), further back, tilted toward the fingertip (−y).
            root: Mount {
                position_m: [0.0, 0.014, -0.012],
                rotation_rad: [tilt, 0.0, 0.0],
                look_at_m: None,
                up: None,
            },
            wrist_lens: CameraModel {
                width: 256,
                height: 192,
                fx: 128.0,
                fy: 128.0,
                cx: 127.5,
                cy: 95.5,
                distortion: [0.0; 5],
            },
            // Under the back of the palm (pad side), looking past the fingers at the workspace.
            wrist: look_at(
                [-0.125, -0.045, -0.045],
                [0.11, -0.03, -0.14],
                [0.0, 0.0, 1.0],
            ),
            third_lens: CameraModel {
                width: 640,
                height: 480,
                fx: 733.0,
                fy: 733.0,
                cx: 319.5,
                cy: 239.5,
                distortion: [0.0; 5],
            },
            third: look_at([0.40, 0.42, 0.30], [0.04, -0.02, 0.06], [0.0, 0.0, 1.0]),
            plate_supersample: 4,
            policy_supersample: 1,
        }
    }
}

impl CameraRigConfig {
    /// Parses and validates a rig TOML (see `presets/cameras.toml`).
    pub fn from_toml_str(text: &str) -> Result<Self, SimError> {
        let cfg: Self = toml::from_str(text).map_err(|source| SimError::Toml {
            what: "camera rig",
            source,
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads a rig TOML file.
    pub fn load(path: &Path) -> Result<Self, SimError> {
        let text = std::fs::read_to_string(path).map_err(|e| SimError::Config {
            field: "cameras",
            message: format!("{}: {e}", path.display()),
        })?;
        Self::from_toml_str(&text)
    }

    /// Checks every lens and mount.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |field: &'static str, message: String| Err(SimError::Config { field, message });
        for (name, lens) in [
            ("fingereye_lens", &self.fingereye_lens),
            ("wrist_lens", &self.wrist_lens),
            ("third_lens", &self.third_lens),
        ] {
            if let Err(e) = lens.validate() {
                return bad("cameras", format!("{name}: {e}"));
            }
        }
        if self.policy_size[0] < 16 || self.policy_size[1] < 16 || self.policy_size[0] > 4096 {
            return bad("cameras.policy_size", format!("{:?}", self.policy_size));
        }
        for (name, m) in [
            ("tip", &self.tip),
            ("root", &self.root),
            ("wrist", &self.wrist),
            ("third", &self.third),
        ] {
            let extra = m.look_at_m.iter().chain(m.up.iter()).flatten();
            if !m
                .position_m
                .iter()
                .chain(&m.rotation_rad)
                .chain(extra)
                .all(|v| v.is_finite())
            {
                return bad("cameras", format!("{name}: mount must be finite"));
            }
            if let Some(t) = m.look_at_m {
                let d = Vector3::from(t) - Vector3::from(m.position_m);
                let up = Vector3::from(m.up.unwrap_or([0.0, 0.0, 1.0]));
                if d.norm() < 1e-9 || d.cross(&up).norm() < 1e-9 * d.norm() * up.norm().max(1e-300)
                {
                    return bad(
                        "cameras",
                        format!("{name}: look_at_m must differ from the position and not lie along `up`"),
                    );
                }
            }
        }
        for (field, n) in [
            ("cameras.plate_supersample", self.plate_supersample),
            ("cameras.policy_supersample", self.policy_supersample),
        ] {
            if !(1..=8).contains(&n) {
                return bad(field, format!("{n}; must be 1 to 8"));
            }
        }
        Ok(())
    }

    /// The FingerEye lens at the policy size.
    pub fn fingereye_policy_lens(&self) -> CameraModel {
        self.fingereye_lens
            .scaled(self.policy_size[0], self.policy_size[1])
    }
}

/// What a camera is, for datasets and file names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraKind {
    /// FingerEye tip camera at the policy size.
    Tip,
    /// FingerEye root camera at the policy size.
    Root,
    /// Wrist camera.
    Wrist,
    /// Third-person camera.
    Third,
    /// FingerEye tip camera at the sensing size (for the pipeline in the loop).
    TipSensing,
}

/// One rendered camera of one environment.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraSlot {
    /// Name (`index_tip`, `thumb_root`, `wrist`, `third`, `index_tip_sensing`).
    pub name: String,
    /// Kind.
    pub kind: CameraKind,
    /// Module for FingerEye cameras.
    pub module: Option<String>,
    /// Lens.
    pub lens: CameraModel,
    /// `parent_from_camera`: the holder for FingerEye cameras, the palm for the wrist, the world.
    mount: Isometry3<f64>,
    /// Plate index in the scene for FingerEye cameras.
    plate: Option<usize>,
}

/// Which cameras to render.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CameraSelection {
    /// Tip and root cameras of every module, and the wrist camera (the policy's views).
    pub policy: bool,
    /// The 640 × 480 tip images for the sensing pipeline.
    pub sensing: bool,
    /// The third-person camera.
    pub third: bool,
}

/// Domain randomisation (seeded; on by default for data generation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Randomization {
    /// Light intensity, direction, and object/table colours.
    pub scene: bool,
    /// Camera noise on the policy images.
    pub camera_noise: Option<CameraNoise>,
}

impl Randomization {
    /// Everything off.
    pub fn off() -> Self {
        Self {
            scene: false,
            camera_noise: None,
        }
    }

    /// Everything on with the authors' ranges.
    pub fn on() -> Self {
        Self {
            scene: true,
            camera_noise: Some(CameraNoise::default()),
        }
    }
}

/// Per-environment draw of the randomised scene appearance.
#[derive(Clone, Debug, PartialEq)]
struct Appearance {
    light: Light,
    object_color: Option<[f32; 3]>,
    table_gray: Option<f32>,
}

impl Appearance {
    fn nominal() -> Self {
        Self {
            light: Light::default(),
            object_color: None,
            table_gray: None,
        }
    }

    fn draw(rng: &mut ChaCha8Rng) -> Self {
        // The authors vary a rect light's intensity over a factor of 25 and jitter its white; on our
        // directional light that is intensity ×U(0.6, 1.3), a direction within ~35° of the nominal
        // one, and a ±0.05 colour jitter.
        let k = rng.random_range(0.6f32..1.3);
        let jitter = [0, 1, 2].map(|_| 1.0 + rng.random_range(-0.05f32..0.05));
        let dir = [
            0.3 + rng.random_range(-0.5f32..0.5),
            0.2 + rng.random_range(-0.5f32..0.5),
            -1.0,
        ];
        Self {
            light: Light {
                direction: dir,
                color: jitter.map(|j| (k * j).min(1.5)),
                ambient: rng.random_range(0.25f32..0.45),
            },
            object_color: Some([0, 1, 2].map(|_| rng.random_range(0.0f32..1.0))),
            table_gray: Some((0.7 + rng.random_range(-0.3f32..0.3)).clamp(0.05, 1.0)),
        }
    }
}

/// What a drawable geom is, for colour randomisation and visibility.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum GeomRole {
    Table,
    Fixture,
    Object,
    Hand { group: u32 },
}

struct Drawable {
    geom: usize,
    mesh: u32,
    scale: [f32; 3],
    rgba: [f32; 4],
    role: GeomRole,
}

/// Renders the twin's cameras for a batch of environments.
pub struct TwinCameras {
    renderer: Renderer,
    slots: Vec<CameraSlot>,
    drawables: Vec<Drawable>,
    envs: usize,
    palm_body: usize,
    randomization: Randomization,
    appearance: Vec<Appearance>,
    /// Per environment: the episode seed and the control step of the last render, which key the
    /// camera noise (so an image does not depend on which other images were taken before it).
    noise_keys: Vec<(u64, u64)>,
    instances: Vec<Instance>,
    poses: Vec<ViewPose>,
    lights: Vec<Light>,
}

/// Seed offsets of the camera-noise and appearance streams, so they never coincide with the reset's.
const NOISE_STREAM: u64 = 0x006e_6f69_7365;
const LIGHT_STREAM: u64 = 0x006c_6967_6874;

/// The seed of one image's camera noise: episode seed, control step and camera slot mixed
/// (SplitMix64 finaliser), in its own stream.
fn noise_seed(seed: u64, step: u64, slot: usize) -> u64 {
    let mut z = seed ^ NOISE_STREAM;
    for v in [step, slot as u64] {
        z = z.wrapping_add(0x9e37_79b9_7f4a_7c15).wrapping_add(v);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
    }
    z
}

/// Group id that hides a module's holder and plate from its own cameras.
fn module_group(plate_index: usize) -> u32 {
    plate_index as u32 + 1
}

/// A geom's mesh: a shared unit primitive with a per-axis scale where scaling is exact (box, sphere,
/// ellipsoid, cylinder: one instanced draw for all of them), else its own mesh keyed by its shape.
fn geom_mesh(g: &GeomInfo) -> Option<(String, Mesh, [f32; 3])> {
    let s = g.size.map(|v| v as f32);
    Some(match g.kind {
        GeomKind::Box => ("box".into(), Mesh::cuboid([1.0; 3]), s),
        GeomKind::Sphere => ("sphere".into(), Mesh::sphere(1.0), [s[0]; 3]),
        GeomKind::Ellipsoid => ("sphere".into(), Mesh::sphere(1.0), s),
        GeomKind::Cylinder => (
            "cylinder".into(),
            Mesh::cylinder(1.0, 1.0),
            [s[0], s[0], s[1]],
        ),
        GeomKind::Capsule => (
            format!("capsule {} {}", s[0], s[1]),
            Mesh::capsule(s[0], s[1]),
            [1.0; 3],
        ),
        GeomKind::Plane => {
            let hx = if s[0] > 0.0 { s[0] } else { 2.0 };
            let hy = if s[1] > 0.0 { s[1] } else { 2.0 };
            (format!("plane {hx} {hy}"), Mesh::plane(hx, hy), [1.0; 3])
        }
        GeomKind::Mesh => {
            let (v, f) = g.mesh.as_ref()?;
            (
                format!("mesh {}", g.id),
                Mesh::from_triangles(v, f),
                [1.0; 3],
            )
        }
        GeomKind::Other => return None,
    })
}

impl TwinCameras {
    /// Sets up the cameras of `envs` environments of `scene`.
    pub fn new(
        scene: &Scene,
        rig: &CameraRigConfig,
        select: CameraSelection,
        envs: usize,
        randomization: Randomization,
        seed: u64,
    ) -> Result<Self, SimError> {
        rig.validate()?;
        if envs == 0 {
            return Err(SimError::Config {
                field: "envs",
                message: "at least one environment is needed".into(),
            });
        }
        let geoms = scene.model.geoms();
        let palm_body = scene.model.body("palm")?;
        let wrist_root = scene.model.body("wrist")?;
        let mut meshes = Vec::new();
        let mut mesh_ids: std::collections::BTreeMap<String, u32> = Default::default();
        let mut drawables = Vec::new();
        for g in &geoms {
            let Some((key, mesh, scale)) = geom_mesh(g) else {
                continue;
            };
            if g.rgba[3] <= 0.0 {
                continue;
            }
            let role = if g.name == "table" {
                GeomRole::Table
            } else if g.root_body == wrist_root {
                let group = scene
                    .plates
                    .iter()
                    .position(|p| g.body == p.plate_body() || g.body == p.holder_body())
                    .map_or(0, module_group);
                GeomRole::Hand { group }
            } else if g.body == 0 {
                GeomRole::Fixture
            } else {
                GeomRole::Object
            };
            let id = *mesh_ids.entry(key).or_insert_with(|| {
                meshes.push(mesh);
                (meshes.len() - 1) as u32
            });
            drawables.push(Drawable {
                geom: g.id,
                mesh: id,
                scale,
                rgba: g.rgba,
                role,
            });
        }
        let layout = BoardLayout::fingereye_default();
        let family = TagFamily::tag25h9();
        let art = PlateArt::new(&layout, &family, &PrintStyle::default(), 10e-6)?;
        let holder_from_tag: Vec<Isometry3<f64>> = scene
            .plates
            .iter()
            .map(|p| p.holder_from_rest() * link_from_tag())
            .collect();
        let mut slots = Vec::new();
        for (pi, p) in scene.plates.iter().enumerate() {
            let policy_lens = rig.fingereye_policy_lens();
            if select.policy {
                for (kind, mount, suffix) in [
                    (CameraKind::Tip, &rig.tip, "tip"),
                    (CameraKind::Root, &rig.root, "root"),
                ] {
                    slots.push(CameraSlot {
                        name: format!("{}_{suffix}", p.module),
                        kind,
                        module: Some(p.module.clone()),
                        lens: policy_lens.clone(),
                        mount: holder_from_tag[pi] * mount.isometry(),
                        plate: Some(pi),
                    });
                }
            }
            if select.sensing {
                slots.push(CameraSlot {
                    name: format!("{}_tip_sensing", p.module),
                    kind: CameraKind::TipSensing,
                    module: Some(p.module.clone()),
                    lens: rig.fingereye_lens.clone(),
                    mount: holder_from_tag[pi] * rig.tip.isometry(),
                    plate: Some(pi),
                });
            }
        }
        if select.policy {
            slots.push(CameraSlot {
                name: "wrist".into(),
                kind: CameraKind::Wrist,
                module: None,
                lens: rig.wrist_lens.clone(),
                mount: rig.wrist.isometry(),
                plate: None,
            });
        }
        if select.third {
            slots.push(CameraSlot {
                name: "third".into(),
                kind: CameraKind::Third,
                module: None,
                lens: rig.third_lens.clone(),
                mount: rig.third.isometry(),
                plate: None,
            });
        }
        if slots.is_empty() {
            return Err(SimError::Config {
                field: "cameras",
                message: "no camera selected".into(),
            });
        }
        let mut views = Vec::new();
        for env in 0..envs {
            for s in &slots {
                let mut v = ViewSpec::new(format!("{}@{env}", s.name), s.lens.clone());
                v.env = env as u32;
                v.plate = s.plate.map(|_| 0);
                v.hidden_group = s.plate.map_or(0, module_group);
                v.supersample = if s.kind == CameraKind::TipSensing {
                    rig.plate_supersample
                } else {
                    rig.policy_supersample
                };
                views.push(v);
            }
        }
        let renderer = Renderer::new(RendererDesc {
            meshes,
            textures: Vec::new(),
            plates: vec![art],
            views,
            background: [0.62, 0.66, 0.72],
        })?;
        Ok(Self {
            renderer,
            slots,
            drawables,
            envs,
            palm_body,
            randomization,
            appearance: vec![Appearance::nominal(); envs],
            noise_keys: vec![(seed, 0); envs],
            instances: Vec::new(),
            poses: Vec::new(),
            lights: Vec::new(),
        })
    }

    /// The cameras of one environment, in render order.
    pub fn slots(&self) -> &[CameraSlot] {
        &self.slots
    }

    /// The renderer (adapter name, timing).
    pub fn renderer(&self) -> &Renderer {
        &self.renderer
    }

    /// Draws environment `env`'s appearance for a new episode from `seed` (nominal when scene
    /// randomisation is off) and restarts its camera-noise stream at step 0.
    pub fn reset_env(&mut self, env: usize, seed: u64) {
        if let Some(k) = self.noise_keys.get_mut(env) {
            *k = (seed, 0);
        }
        if let Some(a) = self.appearance.get_mut(env) {
            *a = if self.randomization.scene {
                Appearance::draw(&mut ChaCha8Rng::seed_from_u64(seed ^ LIGHT_STREAM))
            } else {
                Appearance::nominal()
            };
        }
    }

    /// Sets the control step of environment `env`'s next render: the camera noise of its images is
    /// drawn from (episode seed, step, camera), so the same state at the same step of the same episode
    /// gives the same images whichever steps were rendered before.
    pub fn set_step(&mut self, env: usize, step: u64) {
        if let Some(k) = self.noise_keys.get_mut(env) {
            k.1 = step;
        }
    }

    /// World pose of slot `slot`'s camera in `state`.
    pub fn camera_pose(&self, scene: &Scene, state: &State, slot: usize) -> Isometry3<f64> {
        let s = &self.slots[slot];
        match (s.kind, s.plate) {
            (CameraKind::Third, _) => s.mount,
            (CameraKind::Wrist, _) => state.body_pose(self.palm_body) * s.mount,
            (_, Some(pi)) => state.body_pose(scene.plates[pi].holder_body()) * s.mount,
            _ => s.mount,
        }
    }

    /// The true pose of plate `plate`'s tag frame in the world.
    pub fn tag_pose(scene: &Scene, state: &State, plate: usize) -> Isometry3<f64> {
        scene.plates[plate].pose(state) * link_from_tag()
    }

    /// Renders every camera of every environment (`states[env]`) in one batch.
    pub fn render(&mut self, scene: &Scene, states: &[&State]) -> Result<(), SimError> {
        self.frame_inputs(scene, states)?;
        self.renderer
            .render(&self.instances, &self.lights, &self.poses)
            .map_err(SimError::from)
    }

    /// Renders like [`TwinCameras::render`], one submit per stage, and reports each stage's time.
    pub fn profile(&mut self, scene: &Scene, states: &[&State]) -> Result<StageTimes, SimError> {
        self.frame_inputs(scene, states)?;
        self.renderer
            .profile(&self.instances, &self.lights, &self.poses)
            .map_err(SimError::from)
    }

    /// This frame's instances, lights and view poses from the environments' states.
    fn frame_inputs(&mut self, scene: &Scene, states: &[&State]) -> Result<(), SimError> {
        if states.len() != self.envs {
            return Err(SimError::Config {
                field: "states",
                message: format!("{} states for {} environments", states.len(), self.envs),
            });
        }
        self.instances.clear();
        self.poses.clear();
        self.lights.clear();
        for (env, state) in states.iter().enumerate() {
            let app = &self.appearance[env];
            self.lights.push(app.light);
            for d in &self.drawables {
                let mut color = d.rgba;
                match d.role {
                    GeomRole::Object => {
                        if let Some(c) = app.object_color {
                            color = [c[0], c[1], c[2], color[3]];
                        }
                    }
                    GeomRole::Table => {
                        if let Some(g) = app.table_gray {
                            color = [g, g, g, color[3]];
                        }
                    }
                    _ => {}
                }
                let mut inst = Instance::new(d.mesh, state.geom_pose(d.geom), color);
                inst.scale = d.scale;
                inst.env = env as u32;
                if let GeomRole::Hand { group } = d.role {
                    inst.group = group;
                }
                self.instances.push(inst);
            }
            for si in 0..self.slots.len() {
                let world_from_camera = self.camera_pose(scene, state, si);
                let mut p = ViewPose::new(world_from_camera);
                if let Some(pi) = self.slots[si].plate {
                    let tag = Self::tag_pose(scene, state, pi);
                    p.camera_from_plate = Some(world_from_camera.inverse() * tag);
                    let l = app.light.color;
                    // The print is lit by the scene light diffusing through the module.
                    let k = 0.85;
                    p.plate_light = [k * l[0], k * l[1], k * l[2]];
                    p.plate_tint = [0.96, 0.97, 0.98];
                }
                self.poses.push(p);
            }
        }
        Ok(())
    }

    /// Camera `slot` of environment `env` from the last render, with camera noise applied to policy
    /// images when it is on (sensing images are never augmented: the pipeline sees the clean render,
    /// as a real sensor sees its scene).
    pub fn image(&mut self, env: usize, slot: usize) -> Result<RgbImage, SimError> {
        let mut img = RgbImage::new(0, 0);
        self.image_into(env, slot, &mut img)?;
        Ok(img)
    }

    /// [`TwinCameras::image`] into a reused buffer (no allocation once `out` has the view's size).
    pub fn image_into(&self, env: usize, slot: usize, out: &mut RgbImage) -> Result<(), SimError> {
        if env >= self.envs || slot >= self.slots.len() {
            return Err(SimError::Config {
                field: "cameras",
                message: format!(
                    "no camera {slot} of environment {env} ({} cameras, {} environments)",
                    self.slots.len(),
                    self.envs
                ),
            });
        }
        let i = env * self.slots.len() + slot;
        let mut buf = std::mem::take(out).into_raw();
        let [w, h] = self.renderer.view_into(i, &mut buf)?;
        *out = RgbImage::from_raw(w, h, buf).ok_or(SimError::ViewSize {
            view: i,
            width: w,
            height: h,
        })?;
        let kind = self.slots[slot].kind;
        if let (Some(noise), true) = (
            self.randomization.camera_noise,
            matches!(kind, CameraKind::Tip | CameraKind::Root | CameraKind::Wrist),
        ) {
            let (seed, step) = self.noise_keys[env];
            let mut rng = ChaCha8Rng::seed_from_u64(noise_seed(seed, step, slot));
            let s = noise.sample(&mut rng);
            // The authors blur only the tip cameras.
            let blur = if kind == CameraKind::Tip {
                noise.blur
            } else {
                0
            };
            augment(out, &s, noise.noise_sigma, blur, &mut rng);
        }
        Ok(())
    }

    /// The scene plate a FingerEye slot looks through.
    pub fn plate_of(&self, slot: usize) -> Option<usize> {
        self.slots.get(slot).and_then(|s| s.plate)
    }

    /// Index of the slot called `name`.
    pub fn slot(&self, name: &str) -> Option<usize> {
        self.slots.iter().position(|s| s.name == name)
    }
}

/// A world point of the plate's tag frame (for tests and overlays).
pub fn tag_point(scene: &Scene, state: &State, plate: usize, p: [f64; 3]) -> Point3<f64> {
    TwinCameras::tag_pose(scene, state, plate) * Point3::from(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_preset_file_is_the_default_rig() {
        let preset = CameraRigConfig::from_toml_str(include_str!("../presets/cameras.toml"))
            .expect("presets/cameras.toml");
        assert_eq!(preset, CameraRigConfig::default());
    }

    #[test]
    fn look_at_points_the_optical_axis_at_the_target_with_up_up() {
        let m = look_at([1.0, 2.0, 3.0], [1.0, 5.0, 3.0], [0.0, 0.0, 1.0]);
        let iso = m.isometry();
        let z = iso.rotation * Vector3::z();
        let y = iso.rotation * Vector3::y();
        assert!((z - Vector3::y()).norm() < 1e-12, "{z}");
        assert!(
            (y + Vector3::z()).norm() < 1e-12,
            "image down is world down: {y}"
        );
    }

    #[test]
    fn bad_rigs_are_refused_with_the_field() {
        let text = include_str!("../presets/cameras.toml")
            .replace("plate_supersample = 4", "plate_supersample = 0");
        let e = CameraRigConfig::from_toml_str(&text).expect_err("supersample 0");
        assert!(e.to_string().contains("plate_supersample"), "{e}");
        let text = include_str!("../presets/cameras.toml").replace("policy_size", "policy_sise");
        assert!(CameraRigConfig::from_toml_str(&text).is_err());
    }
}
