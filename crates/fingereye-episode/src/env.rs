//! The environment interface that the twin and the rig both implement.

use fingereye_data::DatasetSpec;
use fingereye_sim::{Episode, Evaluation, Scene, State, Task};

use crate::observation::{Needs, Observation};
use crate::Result;

/// The simulator's own view of an environment, for sources that may use privileged state (the
/// scripted expert). A rig has none.
#[derive(Clone, Copy)]
pub struct Privileged<'a> {
    /// The task.
    pub task: &'a dyn Task,
    /// The scene.
    pub scene: &'a Scene,
    /// The environment's physics state.
    pub state: &'a State,
    /// The episode's drawn parameters.
    pub episode: &'a Episode,
}

/// A batch of environments stepped together at the control rate (the twin: any number; a rig: one).
pub trait Env {
    /// Number of environments.
    fn num_envs(&self) -> usize;

    /// The dataset layout of a recording of these environments (cameras, vectors, action).
    fn dataset_spec(&self) -> DatasetSpec;

    /// Names of the action's components, in order.
    fn action_names(&self) -> Vec<String>;

    /// Control steps after which an episode ends without success (the twin: the task's limit).
    fn episode_steps(&self) -> usize;

    /// Starts a new episode in environment `env` (the twin: drawn from `seed`; the rig: the seed is
    /// recorded only). Its observation is then at step 0.
    fn reset(&mut self, env: usize, seed: u64) -> Result<()>;

    /// Builds every environment's observation of the current step with what `needs[env]` asks for
    /// (`needs.len() == num_envs()`); parts not asked for keep their last values, marked stale.
    fn observe(&mut self, needs: &[Needs]) -> Result<()>;

    /// Environment `env`'s observation from the last [`Env::observe`].
    fn observation(&self, env: usize) -> &Observation;

    /// Sends `action` to environment `env` (held until the next one).
    fn apply(&mut self, env: usize, action: &[f32]) -> Result<()>;

    /// The last action sent to environment `env`, in the recorded action layout (on a rig with an arm
    /// that the source does not drive, the arm's part is where it held).
    fn applied_action(&self, env: usize) -> &[f32];

    /// Advances the environments marked `active` by one control step (the twin: physics, in
    /// parallel; the rig: nothing, time passes by itself).
    fn advance(&mut self, active: &[bool]) -> Result<()>;

    /// The task's verdict on environment `env`'s current state (the twin; a rig has no verdict).
    fn verdict(&self, env: usize) -> Option<Evaluation>;

    /// The simulator's view of environment `env` (the twin only).
    fn privileged(&self, env: usize) -> Option<Privileged<'_>>;

    /// Time spent in this environment's stages so far (rendering, sensing, physics, …), s.
    fn stage_times(&self) -> Vec<(&'static str, f64)> {
        Vec::new()
    }
}
