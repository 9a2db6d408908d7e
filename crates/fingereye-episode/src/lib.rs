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
}

/// Results of this crate.
pub type Result<T, E = EpisodeError> = std::result::Result<T, E>;
