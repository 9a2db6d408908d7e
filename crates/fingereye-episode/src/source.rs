//! Where actions come from: the interface, the twin's scripted expert and the replay of a recorded
//! dataset's actions. (A trained checkpoint is in [`crate::checkpoint`], the teleop leader in
//! [`crate::rig`].)

use std::path::Path;

use fingereye_data::{keys, Dataset, Values};

use crate::env::Env;
use crate::observation::Needs;
use crate::{EpisodeError, Result};

/// The episode an environment starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EpisodeStart {
    /// Index of the episode in the run (results are reported in this order).
    pub index: usize,
    /// Its seed.
    pub seed: u64,
}

/// Replanning statistics of one episode.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ReplanStats {
    /// Predictions made (action chunks).
    pub replans: usize,
    /// Their total latency: observation to chunk (backbone and policy), s.
    pub latency_s: f64,
}

impl ReplanStats {
    /// Mean latency per replanning step, s (0 without replanning).
    pub fn mean_latency_s(&self) -> f64 {
        if self.replans == 0 {
            0.0
        } else {
            self.latency_s / self.replans as f64
        }
    }
}

/// Something that acts in a batch of environments.
pub trait ActionSource {
    /// A short description for reports (`expert`, `checkpoint runs/x`, `replay data.zarr`).
    fn name(&self) -> String;

    /// Environment `env` has started episode `start` (its observation is at step 0).
    fn begin(&mut self, envs: &dyn Env, env: usize, start: EpisodeStart) -> Result<()>;

    /// What environment `env`'s next observation must hold for this source.
    fn needs(&self, env: usize) -> Needs;

    /// The actions of environments `ids` from their current observations: `actions[k]` is the action
    /// of `ids[k]` (resized by the source).
    fn act(&mut self, envs: &dyn Env, ids: &[usize], actions: &mut [Vec<f32>]) -> Result<()>;

    /// The replanning statistics of environment `env`'s episode so far, reset to zero.
    fn take_replan_stats(&mut self, _env: usize) -> ReplanStats {
        ReplanStats::default()
    }

    /// Time spent in this source's stages so far (backbone, policy, …), s.
    fn stage_times(&self) -> Vec<(&'static str, f64)> {
        Vec::new()
    }
}

/// The task's scripted expert in the twin (it reads the simulator's privileged state, so it needs no
/// observation at all).
#[derive(Default)]
pub struct ExpertSource {
    experts: Vec<Option<Box<dyn fingereye_sim::Actor>>>,
    time_s: f64,
}

impl ExpertSource {
    /// An expert for every environment.
    pub fn new() -> Self {
        Self::default()
    }
}

impl ActionSource for ExpertSource {
    fn name(&self) -> String {
        "expert".into()
    }

    fn begin(&mut self, envs: &dyn Env, env: usize, _start: EpisodeStart) -> Result<()> {
        let p = envs.privileged(env).ok_or_else(|| {
            EpisodeError::Config(
                "the scripted expert needs the simulator's state: it acts only in the twin".into(),
            )
        })?;
        if self.experts.len() <= env {
            self.experts.resize_with(env + 1, || None);
        }
        self.experts[env] = Some(p.task.expert(p.episode));
        Ok(())
    }

    fn needs(&self, _env: usize) -> Needs {
        Needs::NONE
    }

    fn act(&mut self, envs: &dyn Env, ids: &[usize], actions: &mut [Vec<f32>]) -> Result<()> {
        let t = std::time::Instant::now();
        for (&i, out) in ids.iter().zip(actions.iter_mut()) {
            let p = envs.privileged(i).ok_or_else(|| {
                EpisodeError::Config("the scripted expert acts only in the twin".into())
            })?;
            let expert = self
                .experts
                .get_mut(i)
                .and_then(Option::as_mut)
                .ok_or_else(|| {
                    EpisodeError::Config(format!("environment {i} has no episode started"))
                })?;
            let step = envs.observation(i).step;
            let a = expert.act(p.scene, p.state, p.episode, step);
            out.clear();
            out.extend(a.iter().map(|&x| x as f32));
        }
        self.time_s += t.elapsed().as_secs_f64();
        Ok(())
    }

    fn stage_times(&self) -> Vec<(&'static str, f64)> {
        vec![("expert", self.time_s)]
    }
}

/// One recorded episode's actions and the seed it was recorded from.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedEpisode {
    /// The `seed` attribute of the episode.
    pub seed: u64,
    /// One action per recorded step.
    pub actions: Vec<Vec<f32>>,
    /// Whether the recording marked the episode a success (attribute `success`).
    pub success: bool,
}

/// The element names of a dataset's recorded action (empty when its spec names none).
pub fn recorded_action_names(path: &Path) -> Result<Vec<String>> {
    let ds = Dataset::open_read_only(path)?;
    Ok(ds
        .spec()
        .arrays
        .iter()
        .find(|a| a.key == keys::ACTION)
        .map(|a| a.names.clone())
        .unwrap_or_default())
}

/// Reads every episode of a dataset for replay: its recorded actions and seed.
pub fn recorded_episodes(path: &Path) -> Result<Vec<RecordedEpisode>> {
    let ds = Dataset::open_read_only(path)?;
    let mut out = Vec::new();
    for e in 0..ds.num_episodes() {
        let meta = ds
            .episode_meta(e)
            .ok_or_else(|| EpisodeError::Config(format!("episode {e} has no metadata")))?;
        let seed = meta
            .attrs
            .get("seed")
            .and_then(serde_json::Value::as_u64)
            .ok_or_else(|| {
                EpisodeError::Config(format!(
                    "episode {e} of {} has no `seed` attribute: only twin recordings can be replayed from their seeds",
                    path.display()
                ))
            })?;
        let success = meta
            .attrs
            .get("success")
            .and_then(serde_json::Value::as_bool)
            .unwrap_or(false);
        let a = ds.read_episode(keys::ACTION, e)?;
        let dim = a.shape.iter().skip(1).product::<u64>() as usize;
        let values = match a.values {
            Values::F32(v) => v,
            Values::F64(v) => v.into_iter().map(|x| x as f32).collect(),
            _ => {
                return Err(EpisodeError::Config(format!(
                    "{}: the action array is not floating point",
                    path.display()
                )))
            }
        };
        let actions = values.chunks(dim.max(1)).map(<[f32]>::to_vec).collect();
        out.push(RecordedEpisode {
            seed,
            actions,
            success,
        });
    }
    Ok(out)
}

/// Replays recorded actions: episode `index` of the run plays recorded episode `index` (its last
/// action is held past the recording's end).
pub struct ReplaySource {
    episodes: Vec<RecordedEpisode>,
    playing: Vec<Option<usize>>,
    label: String,
    /// The recording's action element names (empty: not known, not checked).
    action_names: Vec<String>,
}

impl ReplaySource {
    /// A replay of `episodes`, described as `label`.
    pub fn new(episodes: Vec<RecordedEpisode>, label: impl Into<String>) -> Self {
        Self {
            episodes,
            playing: Vec::new(),
            label: label.into(),
            action_names: Vec::new(),
        }
    }

    /// Checks each environment's action names against the recording's before replaying into it.
    pub fn with_action_names(mut self, names: Vec<String>) -> Self {
        self.action_names = names;
        self
    }

    /// The recorded episodes, in order.
    pub fn episodes(&self) -> &[RecordedEpisode] {
        &self.episodes
    }
}

impl ActionSource for ReplaySource {
    fn name(&self) -> String {
        format!("replay {}", self.label)
    }

    fn begin(&mut self, envs: &dyn Env, env: usize, start: EpisodeStart) -> Result<()> {
        if !self.action_names.is_empty() {
            let names = envs.action_names();
            if names != self.action_names {
                return Err(EpisodeError::ElementNames {
                    source_name: format!("recording {}", self.label),
                    key: keys::ACTION.to_owned(),
                    expected: self.action_names.clone(),
                    env: names,
                });
            }
        }
        if start.index >= self.episodes.len() {
            return Err(EpisodeError::Config(format!(
                "episode {} asked for, but the recording has {}",
                start.index,
                self.episodes.len()
            )));
        }
        if self.playing.len() <= env {
            self.playing.resize(env + 1, None);
        }
        self.playing[env] = Some(start.index);
        Ok(())
    }

    fn needs(&self, _env: usize) -> Needs {
        Needs::NONE
    }

    fn act(&mut self, envs: &dyn Env, ids: &[usize], actions: &mut [Vec<f32>]) -> Result<()> {
        for (&i, out) in ids.iter().zip(actions.iter_mut()) {
            let e = self
                .playing
                .get(i)
                .copied()
                .flatten()
                .and_then(|e| self.episodes.get(e))
                .ok_or_else(|| {
                    EpisodeError::Config(format!("environment {i} has no episode started"))
                })?;
            let step = envs.observation(i).step;
            let a =
                e.actions.get(step).or(e.actions.last()).ok_or_else(|| {
                    EpisodeError::Config("a recorded episode has no actions".into())
                })?;
            out.clear();
            out.extend_from_slice(a);
        }
        Ok(())
    }
}
