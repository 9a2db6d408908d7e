//! Recording through the dataset recorder: one [`FrameBuilder`] turns an observation and its action
//! into a dataset frame for any spec (twin or rig), and [`Recorder`] is the runner hook that keeps a
//! run's episodes (every one, or the successful ones up to a count), committed in episode order so that
//! a dataset does not depend on how many environments ran side by side.

use std::collections::BTreeMap;

use fingereye_data::keys::{self, Key};
use fingereye_data::{ArraySpec, Dataset, DatasetSpec, Frame, Values};
use serde::Serialize;

use crate::env::Env;
use crate::observation::{Needs, Observation};
use crate::runner::{EpisodeOutcome, RunHook};
use crate::{EpisodeError, Result};

/// Builds dataset frames of one spec from observations, reusing the frame's buffers.
#[derive(Clone, Debug)]
pub struct FrameBuilder {
    arrays: Vec<ArraySpec>,
    action_len: usize,
}

impl FrameBuilder {
    /// A builder for the arrays of `spec` (the action array is filled from the action).
    pub fn new(spec: &DatasetSpec) -> Result<Self> {
        let action = spec
            .arrays
            .iter()
            .find(|a| a.key == keys::ACTION)
            .ok_or_else(|| EpisodeError::Config("the dataset layout has no action array".into()))?;
        Ok(Self {
            arrays: spec
                .arrays
                .iter()
                .filter(|a| a.key != keys::ACTION)
                .cloned()
                .collect(),
            action_len: action.frame_len() as usize,
        })
    }

    /// What an observation must hold to fill every array.
    pub fn needs(&self) -> Needs {
        let mut n = Needs::NONE;
        for a in &self.arrays {
            match Key::parse(&a.key) {
                Some(Key::Rgb(_)) => n.cameras = true,
                Some(Key::DeltaL(_) | Key::DeltaLValid(_) | Key::Wrench(_)) => n.sensing = true,
                Some(Key::Tactile(_)) => n.tactile = true,
                _ => {}
            }
        }
        n
    }

    /// Writes `obs` and `action` into `frame` (its timestamp is the observation's stamp).
    pub fn fill(&self, obs: &Observation, action: &[f32], frame: &mut Frame) -> Result<()> {
        if action.len() != self.action_len {
            return Err(EpisodeError::Config(format!(
                "an action of {} values for a dataset whose actions have {}",
                action.len(),
                self.action_len
            )));
        }
        frame.timestamp_ns = obs.stamp_ns;
        for a in &self.arrays {
            obs.record_into(a, frame)?;
        }
        match frame.values.get_mut(keys::ACTION) {
            Some(Values::F32(v)) => {
                v.clear();
                v.extend_from_slice(action);
            }
            _ => {
                frame
                    .values
                    .insert(keys::ACTION.to_owned(), Values::F32(action.to_vec()));
            }
        }
        Ok(())
    }
}

/// Which finished episodes a [`Recorder`] keeps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Keep {
    /// Every episode.
    All,
    /// The successful ones only (demonstrations).
    Successes,
}

/// What a [`Recorder`] did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RecordReport {
    /// Episodes that ended.
    pub tried: usize,
    /// Episodes committed.
    pub kept: usize,
    /// Frames committed.
    pub frames: u64,
    /// Seeds of the committed episodes, in order.
    pub kept_seeds: Vec<u64>,
    /// Sensed plate readings that were invalid, over the committed frames.
    pub invalid_readings: u64,
}

/// The runner hook that records episodes into a dataset.
pub struct Recorder<'d> {
    dataset: &'d mut Dataset,
    builder: FrameBuilder,
    keep: Keep,
    wanted: Option<usize>,
    attrs: BTreeMap<String, serde_json::Value>,
    frames: BTreeMap<usize, Vec<Frame>>,
    finished: BTreeMap<usize, EpisodeOutcome>,
    pool: Vec<Frame>,
    next_commit: usize,
    successes_seen: usize,
    report: RecordReport,
    valid_keys: Vec<String>,
    time_s: f64,
}

impl<'d> Recorder<'d> {
    /// Records into `dataset` (whose spec the environment's must be), keeping `keep` episodes, at most
    /// `wanted` of them (the run then starts no more episodes); `attrs` go on every episode.
    pub fn new(
        dataset: &'d mut Dataset,
        keep: Keep,
        wanted: Option<usize>,
        attrs: BTreeMap<String, serde_json::Value>,
    ) -> Result<Self> {
        let builder = FrameBuilder::new(dataset.spec())?;
        let valid_keys = dataset
            .spec()
            .arrays
            .iter()
            .filter(|a| matches!(Key::parse(&a.key), Some(Key::DeltaLValid(_))))
            .map(|a| a.key.clone())
            .collect();
        Ok(Self {
            dataset,
            builder,
            keep,
            wanted,
            attrs,
            frames: BTreeMap::new(),
            finished: BTreeMap::new(),
            pool: Vec::new(),
            next_commit: 0,
            successes_seen: 0,
            report: RecordReport::default(),
            valid_keys,
            time_s: 0.0,
        })
    }

    /// What the recording needs of each observation.
    pub fn record_needs(&self) -> Needs {
        self.builder.needs()
    }

    /// What was recorded so far.
    pub fn report(&self) -> &RecordReport {
        &self.report
    }

    /// Commits (or drops) every finished episode whose predecessors are all finished.
    fn flush(&mut self) -> Result<()> {
        while let Some(o) = self.finished.remove(&self.next_commit) {
            let frames = self.frames.remove(&o.index).unwrap_or_default();
            let room = self.wanted.is_none_or(|w| self.report.kept < w);
            let keep = room && (self.keep == Keep::All || o.success) && !frames.is_empty();
            self.report.tried += 1;
            if keep {
                let mut ep = self.dataset.begin_episode()?;
                for f in &frames {
                    ep.append(f)?;
                }
                for (k, v) in &self.attrs {
                    ep.set_attr(k.clone(), v.clone());
                }
                ep.set_attr("seed", serde_json::json!(o.seed));
                ep.set_attr("params", serde_json::json!(o.params));
                ep.set_attr("success", serde_json::json!(o.success));
                ep.set_attr("success_step", serde_json::json!(o.success_step));
                let meta = ep.commit()?;
                self.report.kept += 1;
                self.report.frames += meta.end - meta.start;
                self.report.kept_seeds.push(o.seed);
                for f in &frames {
                    for k in &self.valid_keys {
                        if let Some(Values::U8(v)) = f.values.get(k) {
                            self.report.invalid_readings +=
                                v.iter().filter(|&&x| x == 0).count() as u64;
                        }
                    }
                }
            }
            self.pool.extend(frames);
            self.next_commit += 1;
        }
        Ok(())
    }
}

impl RunHook for Recorder<'_> {
    fn needs(&self, _index: usize) -> Needs {
        self.builder.needs()
    }

    fn want(&mut self, index: usize) -> bool {
        // Episodes start in index order and every started one is finished, so stopping once enough
        // successes have been seen (in any order) keeps the same episodes as a single environment would.
        match (self.keep, self.wanted) {
            (_, None) => true,
            (Keep::Successes, Some(w)) => self.successes_seen < w,
            (Keep::All, Some(w)) => index < w,
        }
    }

    fn on_step(&mut self, index: usize, envs: &dyn Env, env: usize, action: &[f32]) -> Result<()> {
        let t = std::time::Instant::now();
        let mut frame = self.pool.pop().unwrap_or_default();
        self.builder
            .fill(envs.observation(env), action, &mut frame)?;
        self.frames.entry(index).or_default().push(frame);
        self.time_s += t.elapsed().as_secs_f64();
        Ok(())
    }

    fn on_end(&mut self, outcome: &EpisodeOutcome) -> Result<()> {
        let t = std::time::Instant::now();
        if outcome.success {
            self.successes_seen += 1;
        }
        self.finished.insert(outcome.index, outcome.clone());
        let r = self.flush();
        self.time_s += t.elapsed().as_secs_f64();
        r
    }

    fn finish(&mut self) -> Result<()> {
        self.flush()
    }

    fn stage_time(&self) -> Option<(&'static str, f64)> {
        Some(("record", self.time_s))
    }
}
