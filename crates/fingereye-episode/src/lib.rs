//! One episode loop for the FingerEye twin and the real rig.
//!
//! An [`Env`] is a batch of environments that the loop observes and acts in: the MuJoCo twin
//! ([`twin::TwinEnv`], any number of environments stepped together) or the rig ([`rig::RigEnv`], one).
//! Each step the loop asks its [`ActionSource`] what the next observation must hold ([`Needs`]), has
//! the environment build it ([`Observation`]: camera images with stamps, each module's ΔL, joints,
//! tactile maps), asks the source for the actions and applies them. Sources: the task's scripted
//! expert ([`source::ExpertSource`], twin only), a replay of recorded actions
//! ([`source::ReplaySource`]), a trained checkpoint ([`checkpoint::CheckpointSource`]: backbone
//! summaries of its cameras, its vector observations by key, receding horizon) and the teleoperation
//! leader ([`rig::LeaderSource`]). Runners: [`runner::run_episodes`] as fast as possible (collection,
//! evaluation) and [`rig::run_realtime`] on absolute deadlines; both can record every step through
//! the dataset recorder ([`record`]).
//!
//! Actions cross the loop as `f32` values, as datasets store them, so a recorded episode replayed
//! from its seed drives the twin through exactly the states it was recorded in.
//!
//! # Quick start
//!
//! The loop itself needs an environment (the twin needs libmujoco, the rig its devices or their fakes;
//! `tests/twin_loop.rs` and `tests/rig_loop.rs` run both). What it records of each step is plain data: a
//! [`record::FrameBuilder`] turns an [`Observation`] and its action into a dataset frame of any layout:
//!
//! ```rust
//! use fingereye_data::{keys::specs, DatasetSpec, Frame, Values, FORMAT_VERSION};
//! use fingereye_episode::{record::FrameBuilder, ModuleFrame, Observation};
//! use fingereye_sense::Deformation;
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let spec = DatasetSpec {
//!     format_version: FORMAT_VERSION, task: "coin_standing".into(), robot: "xarm7+leap_hand".into(),
//!     record_rate_hz: 10.0, control_rate_hz: 10.0, software_version: "quick start".into(), cameras: vec![],
//!     arrays: vec![specs::joint_pos(&["j0", "j1"]), specs::delta_l("index"), specs::delta_l_valid("index"),
//!                  specs::action(&["a0", "a1"], "rad")],
//! };
//! let builder = FrameBuilder::new(&spec)?;
//! assert!(builder.needs().sensing && !builder.needs().cameras); // ΔL runs the sensing pipeline; no images
//! let press = Deformation::from_array([0.0, 0.0, -1e-4, 0.0, 0.0, 0.0]); // the index plate pressed 0.1 mm
//! let index = ModuleFrame { module: "index".into(), delta_l: Some(press), delta_l_true: None, wrench: None,
//!                           capture_ns: 100_000_000, fresh: true };
//! let obs = Observation { stamp_ns: 100_000_001, joint_pos: vec![0.5, -0.25], modules: vec![index],
//!                         ..Observation::default() };
//! let mut frame = Frame::default();
//! builder.fill(&obs, &[0.1, 0.2], &mut frame)?;
//! assert_eq!(frame.timestamp_ns, 100_000_001);
//! assert_eq!(frame.values["obs/joint_pos"], Values::F32(vec![0.5, -0.25]));
//! assert_eq!(frame.values["obs/index/delta_l"], Values::F32(vec![0.0, 0.0, -1e-4, 0.0, 0.0, 0.0]));
//! assert_eq!(frame.values["obs/index/delta_l_valid"], Values::U8(vec![1]));
//! assert_eq!(frame.values["action"], Values::F32(vec![0.1, 0.2]));
//! # Ok(())
//! # }
//! ```

pub mod checkpoint;
pub mod collect;
pub mod env;
pub mod observation;
pub mod record;
pub mod rig;
pub mod runner;
pub mod source;
pub mod twin;

pub use env::{Env, Privileged};
pub use observation::{CameraFrame, ModuleFrame, Needs, Observation, TactileFrame};
pub use runner::{run_episodes, EpisodeOutcome, RunOptions, RunReport, StageTimes};
pub use source::ActionSource;

/// Anything that stops an episode loop.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    /// The twin failed (model, rendering, sensing, divergence).
    #[error(transparent)]
    Sim(#[from] fingereye_sim::SimError),
    /// Reading or writing a dataset failed.
    #[error(transparent)]
    Data(#[from] fingereye_data::DataError),
    /// Loading or running the policy failed.
    #[error(transparent)]
    Policy(#[from] fingereye_policy::PolicyError),
    /// Loading or running the backbone failed.
    #[error(transparent)]
    Backbone(#[from] fingereye_backbone::BackboneError),
    /// A rig device failed.
    #[error("{what}: {source}")]
    Device {
        /// The device.
        what: String,
        /// The device's error.
        #[source]
        source: fingereye_control::DeviceError,
    },
    /// The rig loop refused its settings or a write.
    #[error(transparent)]
    Record(#[from] fingereye_hw::record::RecordError),
    /// The checkpoint was trained on summaries of another backbone.
    #[error(
        "the checkpoint's {key} summaries came from a backbone with sha256 {checkpoint}, but the backbone \
         given is {backbone} ({path}); pass the checkpoint's backbone"
    )]
    BackboneMismatch {
        /// The summary key.
        key: String,
        /// The checkpoint's backbone hash.
        checkpoint: String,
        /// The hash of the backbone given.
        backbone: String,
        /// The backbone file.
        path: String,
    },
    /// The environment names or orders the elements of a vector an action source reads or drives
    /// (a checkpoint's inputs and action, a recording's action) otherwise than the source's data did.
    #[error(
        "the {source_name} names {key}'s elements {expected:?}, this environment names them {env:?}; fed \
         (or driving) joints in other places it would act on the wrong ones (retrain, or re-record, with \
         this environment's layout)"
    )]
    ElementNames {
        /// The action source (a checkpoint with its training data, a recording).
        source_name: String,
        /// The array key.
        key: String,
        /// The names in the source's data.
        expected: Vec<String>,
        /// The names in this environment's dataset layout.
        env: Vec<String>,
    },
    /// An observation the source needs is not provided by this environment.
    #[error("the {source_name} needs {key}, which this environment does not provide{hint}")]
    MissingObservation {
        /// The action source.
        source_name: String,
        /// The missing key.
        key: String,
        /// What would provide it.
        hint: String,
    },
    /// Settings that cannot work together.
    #[error("{0}")]
    Config(String),
    /// An action whose length fits none of the ways the rig's joint layout can be split.
    #[error("the rig refused an action: {0}")]
    Action(#[source] fingereye_control::LayoutMismatch),
    /// A caller's observer (frame writer, report) failed inside the episode loop.
    #[error("{what}: {source}")]
    Observer {
        /// What the observer was doing.
        what: &'static str,
        /// Its error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

/// Results of this crate.
pub type Result<T, E = EpisodeError> = std::result::Result<T, E>;
