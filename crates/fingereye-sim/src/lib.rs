//! The FingerEye digital twin: our MuJoCo model of the right LEAP Hand on a position-controlled
//! wrist with compliant FingerEye plates, read every step as ground-truth ΔL.
//!
//! [`physics`] wraps MuJoCo (through `mujoco-rs`, pinned with its library release); [`hand`] writes
//! the hand as MJCF from the LEAP facts and a wrench model's plate stiffness; [`scene`] assembles a
//! scene and reads the plates; [`task`] is the episode loop and rollouts; [`tasks`] the three tasks. SI units inside (m, rad, N, s).
//!
//! # Quick start
//!
//! Compiling and stepping a scene needs the pinned libmujoco (`scripts/setup.sh`; `tests/plate.rs` holds a
//! wrench on a plate and reads it back as ΔL); building the model is plain Rust. A plate is a body on six
//! joints sprung by a wrench model's whole stiffness K (its diagonal in the MJCF joints, the coupled terms
//! applied as a generalised force each step), and the scene's MJCF has the hand and its plates:
//!
//! ```rust
//! use fingereye_sense::wrench::WrenchModel;
//! use fingereye_sim::{HandConfig, PlateSpring, SceneConfig, HAND_JOINTS};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let spring = PlateSpring::from_model(&WrenchModel::reference())?;
//! assert_eq!(spring.diagonal()[..3], [320.0, 310.0, 740.0]); // N/m; then N·m/rad
//! // MuJoCo steps springs explicitly: a stiff axis of a 4 g plate gets armature to keep ω·dt ≤ 1,
//! // a soft one none (joint 3 is the twist about the normal, joint 0 the normal slide).
//! let dt = 0.002;
//! let joints = spring.joint_springs(dt);
//! assert!(joints.armature[3] > 0.0);
//! assert_eq!(joints.armature[0], 0.0);
//! let mjcf = SceneConfig::new(HandConfig::new(spring)).mjcf(); // what `Scene::new` compiles
//! for joint in HAND_JOINTS {
//!     assert!(mjcf.contains(&format!("<joint name=\"{joint}\"")), "{joint}");
//! }
//! for module in ["index", "thumb"] {
//!     assert!(mjcf.contains(&format!("<body name=\"{module}_plate\"")), "{module}");
//! }
//! assert!(!mjcf.contains("middle_plate"), "the middle finger's module is off by default");
//! # Ok(())
//! # }
//! ```

pub mod cameras;
pub mod grasp;
pub mod hand;
pub mod physics;
pub mod scene;
pub mod sensing;
pub mod tactile;
pub mod task;
pub mod tasks;

pub use hand::{HandConfig, PlateSpring, HAND_JOINTS, MODULES};
pub use physics::{check_library, Model, State, MUJOCO_VERSION};
pub use scene::{Plate, Scene, SceneConfig};
pub use task::{
    build_scene, rollout_expert, run_episode, wilson_ci95, Actor, Episode, EpisodeResult,
    Evaluation, Task,
};

/// Anything that can go wrong building or running the twin.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The loaded libmujoco is not the pinned release.
    #[error(
        "libmujoco {found} is loaded but this build needs {expected}: run scripts/setup.sh (it installs the \
         pinned release into third_party/mujoco/lib)"
    )]
    Library {
        /// The version loaded.
        found: String,
        /// The version required.
        expected: &'static str,
    },
    /// MuJoCo refused the model.
    #[error("MuJoCo could not compile the model: {0}")]
    Model(#[source] mujoco_rs::error::MjModelError),
    /// A TOML preset of the twin (the camera rig) did not parse.
    #[error("parsing the {what} preset: {source}")]
    Toml {
        /// Which preset.
        what: &'static str,
        /// The parser's error.
        #[source]
        source: toml::de::Error,
    },
    /// The delicate-grasp controller refused its configuration or failed while running in the twin.
    #[error("delicate grasp: {0}")]
    Grasp(#[source] fingereye_control::ControlError),
    /// A name is not in the model.
    #[error("the model has no {kind} named {name:?}")]
    Name {
        /// body, joint or actuator.
        kind: &'static str,
        /// The name looked up.
        name: String,
    },
    /// The camera renderer failed.
    #[error(transparent)]
    Render(#[from] fingereye_render::RenderError),
    /// A rendered view came back in a size its image buffer does not hold.
    #[error("rendered view {view} is {width}×{height}, which does not fit its image buffer")]
    ViewSize {
        /// The view's index in the batch.
        view: usize,
        /// Its width, px.
        width: u32,
        /// Its height, px.
        height: u32,
    },
    /// The sensing pipeline in the loop failed (its error, with its cause).
    #[error(transparent)]
    Sense(#[from] fingereye_sense::SenseError),
    /// A configuration value is out of range.
    #[error("invalid simulation setting `{field}`: {message}")]
    Config {
        /// The setting.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
}
