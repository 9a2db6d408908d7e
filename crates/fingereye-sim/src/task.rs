//! Tasks on the twin, the policies that act in them, and the episode loop at the 10 Hz control rate.
//!
//! A [`Task`] builds its scene (the hand plus its objects) once; each episode resets a [`State`] of
//! it with seeded randomisation, applies a policy's action every 0.1 s (the physics steps in between),
//! and ends at the first control step whose [`Evaluation`] is a success (latched, as the reference
//! evaluation counts it) or at the task's step limit.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::hand::HandConfig;
use crate::physics::State;
use crate::scene::{Scene, SceneConfig};
use crate::SimError;

/// Control period, s (10 Hz).
pub const CONTROL_DT: f64 = 0.1;

/// One episode's fixed parameters, drawn at reset.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Episode {
    /// Seed the episode was drawn with.
    pub seed: u64,
    /// Whether randomisation was on.
    pub randomized: bool,
    /// Task-specific drawn values (object pose, hole position, …), named by [`Task::param_names`].
    pub params: Vec<f64>,
    /// Hand joint targets at reset ([`crate::HAND_JOINTS`] order), rad.
    pub init_hand: [f64; 16],
    /// Wrist offset from its reference position at reset, m.
    pub init_wrist: [f64; 3],
}

/// A task's verdict on a state.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Evaluation {
    /// The success test holds.
    pub success: bool,
    /// Dense progress in [0, 1] (1 at success).
    pub progress: f64,
}

/// Something that acts in the twin step by step: a scripted expert, a replay (a learned policy acts
/// through `fingereye-episode`'s action sources; the network itself is `fingereye_policy::Policy`).
pub trait Actor: Send {
    /// The action for control step `step` (the task's action layout).
    fn act(&mut self, scene: &Scene, state: &State, episode: &Episode, step: usize) -> Vec<f64>;
}

/// A manipulation task.
pub trait Task: Send + Sync {
    /// Name on the command line (`coin`, `nut`, `peg`).
    fn name(&self) -> &'static str;
    /// The scene: the hand and this task's objects.
    fn scene_config(&self, hand: HandConfig) -> SceneConfig;
    /// Control steps per episode.
    fn episode_steps(&self) -> usize;
    /// Names of the action's components, in order.
    fn action_names(&self) -> Vec<String>;
    /// Names of [`Episode::params`].
    fn param_names(&self) -> Vec<&'static str>;
    /// Resets `state` to a fresh episode drawn from `rng` (randomised when `randomize`).
    fn reset(
        &self,
        scene: &Scene,
        state: &mut State,
        rng: &mut ChaCha8Rng,
        randomize: bool,
    ) -> Result<Episode, SimError>;
    /// Sends an action to the actuators (held until the next one).
    fn apply(&self, scene: &Scene, state: &mut State, episode: &Episode, action: &[f64]);
    /// The success test and progress of the current state.
    fn evaluate(&self, scene: &Scene, state: &State, episode: &Episode) -> Evaluation;
    /// The scripted expert for an episode (privileged state allowed).
    fn expert(&self, episode: &Episode) -> Box<dyn Actor>;
}

/// The 8-D hand action of the tasks (index leap_0 … leap_3 and thumb leap_12 … leap_15, absolute
/// targets in rad, the paper's "abs. hand joints (8)") written into a full 16-joint target, the other
/// fingers held at `hold`.
pub fn hand_targets(action8: &[f64], hold: &[f64; 16]) -> [f64; 16] {
    let mut q = *hold;
    for (i, a) in action8.iter().take(8).enumerate() {
        let j = if i < 4 { i } else { 8 + i };
        q[j] = *a;
    }
    q
}

/// Names of the 8-D hand action's joints, in order (see [`hand_targets`]).
pub fn hand_action_names() -> Vec<String> {
    [0, 1, 2, 3, 12, 13, 14, 15]
        .iter()
        .map(|&i| crate::HAND_JOINTS[i].to_owned())
        .collect()
}

/// The 8 actuated joints of a 16-joint vector (inverse of [`hand_targets`]).
pub fn hand_action(q: &[f64; 16]) -> [f64; 8] {
    [q[0], q[1], q[2], q[3], q[12], q[13], q[14], q[15]]
}

/// Outcome of one episode.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeResult {
    /// Task name.
    pub task: String,
    /// Index in the rollout.
    pub index: usize,
    /// The episode's seed and drawn parameters.
    pub episode: Episode,
    /// Whether the success test held at some control step.
    pub success: bool,
    /// Control step of the first success.
    pub success_step: Option<usize>,
    /// Control steps run.
    pub steps: usize,
    /// Progress at the end and its maximum over the episode.
    pub final_progress: f64,
    /// Largest progress reached.
    pub max_progress: f64,
    /// Physics steps per control step.
    pub substeps: usize,
}

/// Physics steps per control step for a scene.
pub fn substeps(scene: &Scene) -> usize {
    ((CONTROL_DT / scene.model.timestep()).round() as usize).max(1)
}

/// Runs one episode of `policy` (or the task's expert when `None`) from seed `seed`.
pub fn run_episode(
    task: &dyn Task,
    scene: &Scene,
    state: &mut State,
    policy: Option<Box<dyn Actor>>,
    seed: u64,
    index: usize,
    randomize: bool,
) -> Result<EpisodeResult, SimError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut episode = task.reset(scene, state, &mut rng, randomize)?;
    // `reset` sees only the generator; the seed is recorded here.
    episode.seed = seed;
    let mut policy = policy.unwrap_or_else(|| task.expert(&episode));
    let n_sub = substeps(scene);
    let (mut success_step, mut max_progress, mut last) = (None, 0.0f64, 0.0);
    let mut steps = 0;
    for step in 0..task.episode_steps() {
        // Actions cross to the actuators as f32, as datasets store them and the episode loop sends
        // them, so a recorded episode replays exactly.
        let action: Vec<f64> = policy
            .act(scene, state, &episode, step)
            .iter()
            .map(|&a| f64::from(a as f32))
            .collect();
        task.apply(scene, state, &episode, &action);
        state.step(n_sub);
        steps = step + 1;
        let e = task.evaluate(scene, state, &episode);
        if !e.progress.is_finite() || state.qpos().iter().any(|v| !v.is_finite()) {
            return Err(SimError::Config {
                field: "physics",
                message: format!("the simulation diverged at control step {step} (seed {seed})"),
            });
        }
        max_progress = max_progress.max(e.progress);
        last = e.progress;
        if e.success {
            success_step = Some(step);
            break;
        }
    }
    Ok(EpisodeResult {
        task: task.name().to_owned(),
        index,
        episode,
        success: success_step.is_some(),
        success_step,
        steps,
        final_progress: last,
        max_progress,
        substeps: n_sub,
    })
}

/// The seed of episode `index` of a rollout seeded `seed` (independent of thread scheduling).
pub fn episode_seed(seed: u64, index: usize) -> u64 {
    seed.wrapping_mul(1_000_003).wrapping_add(index as u64)
}

/// Runs `episodes` expert episodes in parallel (one state per worker, the model shared), in order
/// of index in the result; `progress` is called after each episode.
pub fn rollout_expert(
    task: &dyn Task,
    scene: &Scene,
    episodes: usize,
    seed: u64,
    randomize: bool,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Vec<EpisodeResult>, SimError> {
    use rayon::prelude::*;
    let done = std::sync::atomic::AtomicUsize::new(0);
    (0..episodes)
        .into_par_iter()
        .map_init(
            || scene.model.make_data(),
            |state, i| {
                let r = run_episode(
                    task,
                    scene,
                    state,
                    None,
                    episode_seed(seed, i),
                    i,
                    randomize,
                );
                progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
                r
            },
        )
        .collect()
}

/// Wilson score interval (95 %) of `successes` out of `n`.
pub fn wilson_ci95(successes: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_963_984_540_054f64;
    let (s, n) = (successes as f64, n as f64);
    let p = s / n;
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// Builds a task's scene with the given hand.
pub fn build_scene(task: &dyn Task, hand: HandConfig) -> Result<Scene, SimError> {
    Scene::new(task.scene_config(hand))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_of_known_cases() {
        // 55 of 64: p = 0.859; the Wilson interval is about [0.754, 0.924].
        let (lo, hi) = wilson_ci95(55, 64);
        assert!(
            (lo - 0.7539).abs() < 2e-3 && (hi - 0.9243).abs() < 2e-3,
            "{lo} {hi}"
        );
        assert_eq!(wilson_ci95(0, 0), (0.0, 1.0));
        let (lo, hi) = wilson_ci95(64, 64);
        assert!(hi == 1.0 && lo > 0.94);
    }

    #[test]
    fn hand_action_round_trips() {
        let hold = [0.5; 16];
        let a = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0];
        let q = hand_targets(&a, &hold);
        assert_eq!(hand_action(&q), a);
        assert_eq!(q[4..12], [0.5; 8]);
    }
}
