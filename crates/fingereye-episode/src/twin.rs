//! The MuJoCo twin as an [`Env`]: any number of environments of one task, their cameras rendered in
//! one batch, the sensing pipeline reading each module's 640 × 480 tip render, the W+T tactile maps,
//! physics stepped in parallel.
//!
//! Everything an episode shows depends only on its seed: the reset draw, the scene's appearance and
//! the camera noise (keyed by seed, step and camera), so an episode's observations and outcome are the
//! same whichever environment runs it, beside whichever others, and whichever steps were rendered.
//! For that, each environment has its own renderer by default: the rasteriser's results depend on a
//! view's place in the atlas (measured: up to 23 DN on a few thousand bytes of a root view between two
//! places), so one shared atlas would make an image depend on the environment slot.
//! [`TwinConfig::batch_render`] renders all environments in one atlas and one submit instead (less
//! setup and memory, fewer submits on a GPU; images then differ by slot in those few pixels).

use std::time::Instant;

use fingereye_data::keys::specs;
use fingereye_data::{CameraRole, CameraSpec, DatasetSpec, FORMAT_VERSION};
use fingereye_sense::{Deformation, SensorConfig};
use fingereye_sim::cameras::{
    link_from_tag, CameraKind, CameraRigConfig, CameraSelection, Randomization, TwinCameras,
};
use fingereye_sim::sensing::LoopSensing;
use fingereye_sim::tactile::{TactileMap, TactileSensor, COLS, ROWS};
use fingereye_sim::task::{hand_action_names, substeps, CONTROL_DT};
use fingereye_sim::{Episode, Evaluation, Scene, SimError, State, Task};
use image::RgbImage;
use nalgebra::Isometry3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::env::{Env, Privileged};
use crate::observation::{CameraFrame, ModuleFrame, Needs, Observation, TactileFrame};
use crate::{EpisodeError, Result};

/// The modules with W+T tactile maps (the paper's index and thumb).
pub const TACTILE_MODULES: [&str; 2] = ["index", "thumb"];

/// The hand joints observed as `obs/joint_pos` (the tasks' 8 actuated joints, in action order).
const OBSERVED_JOINTS: [usize; 8] = [0, 1, 2, 3, 12, 13, 14, 15];

/// What the twin renders and measures.
#[derive(Clone, Debug)]
pub struct TwinConfig {
    /// Environments stepped together.
    pub envs: usize,
    /// Randomise the task's reset draw (object poses, offsets).
    pub randomize: bool,
    /// Randomise the appearance (lights, object colours, table grey) and add camera noise to the
    /// policy images; applied only with `randomize`.
    pub appearance: bool,
    /// Which appearance an episode gets: 0 draws it (and the camera noise) from the episode's seed;
    /// another value draws a different one for the same physics (the demonstrations' replayed
    /// copies of `sim collect --augment`).
    pub appearance_variant: u64,
    /// The camera rig.
    pub rig: CameraRigConfig,
    /// Render the policy cameras (FingerEye tip and root per module, wrist) when asked for.
    pub cameras: bool,
    /// Render each module's 640 × 480 tip view and run the sensing pipeline on it when asked for.
    pub sensing: bool,
    /// Measure the W+T tactile maps of the index and thumb when asked for.
    pub tactile: bool,
    /// Render the third-person camera when asked for (videos).
    pub third: bool,
    /// Render every environment in one shared atlas with one submit (see the module docs); off: one
    /// renderer per environment, and only the environments whose observation needs images are rendered.
    pub batch_render: bool,
    /// The sensing pipeline's settings.
    pub sensor: SensorConfig,
}

impl TwinConfig {
    /// `envs` environments with the built-in rig, randomised, policy cameras only.
    pub fn new(envs: usize) -> Self {
        Self {
            envs,
            randomize: true,
            appearance: true,
            appearance_variant: 0,
            rig: CameraRigConfig::default(),
            cameras: true,
            sensing: false,
            tactile: false,
            third: false,
            batch_render: false,
            sensor: SensorConfig::default(),
        }
    }
}

/// One environment's state and buffers.
struct Slot {
    state: State,
    episode: Option<Episode>,
    step: usize,
    t0: f64,
    sensing: Option<LoopSensing>,
    tactile: Option<TactileSensor>,
    maps: Vec<TactileMap>,
    /// Per plate: the tag frame on its holder at the tare (the cameras are rigid on the holder).
    truth_ref: Vec<Isometry3<f64>>,
    obs: Observation,
    eval: Option<Evaluation>,
    /// The renderer's last output shows this environment's current state.
    rendered: bool,
    action: Vec<f64>,
    applied: Vec<f32>,
}

/// Time per stage, s.
#[derive(Clone, Copy, Debug, Default)]
struct Times {
    reset: f64,
    render: f64,
    images: f64,
    sensing: f64,
    tactile: f64,
    physics: f64,
}

/// The twin's environments.
pub struct TwinEnv<'a> {
    task: &'a dyn Task,
    scene: &'a Scene,
    config: TwinConfig,
    /// One renderer for all environments (`batch_render`), one per environment, or none.
    cams: Vec<TwinCameras>,
    /// (renderer slot, observation camera) of every camera the observations carry.
    camera_slots: Vec<(usize, usize, CameraKind)>,
    slots: Vec<Slot>,
    substeps: usize,
    times: Times,
}

/// The seed of an episode's appearance and camera noise: its own seed for variant 0, otherwise the
/// seed mixed with the variant (SplitMix64 finaliser).
pub fn appearance_seed(seed: u64, variant: u64) -> u64 {
    if variant == 0 {
        return seed;
    }
    let mut z = seed ^ variant.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The tag frame of plate `plate` in its holder's frame.
fn tag_on_holder(scene: &Scene, state: &State, plate: usize) -> Isometry3<f64> {
    let p = &scene.plates[plate];
    state.body_pose(p.holder_body()).inverse() * p.pose(state) * link_from_tag()
}

impl<'a> TwinEnv<'a> {
    /// `config.envs` environments of `task` in `scene`.
    pub fn new(task: &'a dyn Task, scene: &'a Scene, config: TwinConfig) -> Result<Self> {
        if config.envs == 0 {
            return Err(EpisodeError::Config(
                "at least one environment is needed".into(),
            ));
        }
        let select = CameraSelection {
            policy: config.cameras,
            sensing: config.sensing,
            third: config.third,
        };
        let rand = if config.randomize && config.appearance {
            Randomization::on()
        } else {
            Randomization::off()
        };
        let mut cams = Vec::new();
        if config.cameras || config.sensing || config.third {
            if config.batch_render {
                cams.push(TwinCameras::new(
                    scene,
                    &config.rig,
                    select,
                    config.envs,
                    rand,
                    0,
                )?);
            } else {
                for _ in 0..config.envs {
                    cams.push(TwinCameras::new(scene, &config.rig, select, 1, rand, 0)?);
                }
            }
        }
        let mut camera_slots = Vec::new();
        let mut frames = Vec::new();
        if let Some(c) = cams.first() {
            for (i, s) in c.slots().iter().enumerate() {
                let role = match s.kind {
                    CameraKind::Tip => CameraRole::FingertipTip,
                    CameraKind::Root => CameraRole::FingertipRoot,
                    CameraKind::Wrist => CameraRole::Wrist,
                    CameraKind::Third => CameraRole::Other,
                    CameraKind::TipSensing => continue,
                };
                camera_slots.push((i, frames.len(), s.kind));
                frames.push(CameraFrame {
                    name: s.name.clone(),
                    role,
                    module: s.module.clone(),
                    image: RgbImage::new(s.lens.width, s.lens.height),
                    capture_ns: 0,
                    seq: -1,
                    fresh: false,
                });
            }
        }
        let modules: Vec<ModuleFrame> = scene
            .plates
            .iter()
            .map(|p| ModuleFrame {
                module: p.module.clone(),
                delta_l: None,
                delta_l_true: None,
                wrench: None,
                capture_ns: 0,
                fresh: false,
            })
            .collect();
        let mut slots = Vec::with_capacity(config.envs);
        for env in 0..config.envs {
            let sensing = match (cams.get(env).or(cams.first()), config.sensing) {
                (Some(c), true) => Some(LoopSensing::new(c, &config.sensor)?),
                _ => None,
            };
            let tactile = if config.tactile {
                Some(TactileSensor::new(scene, &TACTILE_MODULES)?)
            } else {
                None
            };
            slots.push(Slot {
                state: scene.model.make_data(),
                episode: None,
                step: 0,
                t0: 0.0,
                sensing,
                tactile,
                maps: Vec::new(),
                truth_ref: vec![Isometry3::identity(); scene.plates.len()],
                obs: Observation {
                    cameras: frames.clone(),
                    modules: modules.clone(),
                    ..Observation::default()
                },
                eval: None,
                rendered: false,
                action: Vec::new(),
                applied: Vec::new(),
            });
        }
        Ok(Self {
            task,
            scene,
            substeps: substeps(scene),
            config,
            cams,
            camera_slots,
            slots,
            times: Times::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &TwinConfig {
        &self.config
    }

    /// The task.
    pub fn task(&self) -> &dyn Task {
        self.task
    }

    /// The episode running in environment `env`.
    pub fn episode(&self, env: usize) -> Option<&Episode> {
        self.slots.get(env).and_then(|s| s.episode.as_ref())
    }

    /// Environment `env`'s physics state.
    pub fn state(&self, env: usize) -> Option<&State> {
        self.slots.get(env).map(|s| &s.state)
    }

    /// Renders the environments marked in `want` at their current steps (with a shared atlas: all of
    /// them, in one submit).
    fn render(&mut self, want: &[bool]) -> Result<()> {
        if self.cams.is_empty() {
            return Err(EpisodeError::Config(
                "no cameras were set up in this twin (TwinConfig::cameras / sensing / third)"
                    .into(),
            ));
        }
        let t = Instant::now();
        if self.config.batch_render {
            let cams = &mut self.cams[0];
            for (i, s) in self.slots.iter().enumerate() {
                cams.set_step(i, s.step as u64);
            }
            let states: Vec<&State> = self.slots.iter().map(|s| &s.state).collect();
            cams.render(self.scene, &states)?;
            for s in &mut self.slots {
                s.rendered = true;
            }
        } else {
            for (i, (slot, cams)) in self.slots.iter_mut().zip(&mut self.cams).enumerate() {
                if want.get(i).copied().unwrap_or(false) && !slot.rendered {
                    cams.set_step(0, slot.step as u64);
                    cams.render(self.scene, &[&slot.state])?;
                    slot.rendered = true;
                }
            }
        }
        self.times.render += t.elapsed().as_secs_f64();
        Ok(())
    }
}

impl Env for TwinEnv<'_> {
    fn num_envs(&self) -> usize {
        self.slots.len()
    }

    fn dataset_spec(&self) -> DatasetSpec {
        let mut cameras = Vec::new();
        let mut arrays = Vec::new();
        if let Some(c) = self.cams.first() {
            for &(slot, _, kind) in &self.camera_slots {
                if kind == CameraKind::Third {
                    continue;
                }
                let s = &c.slots()[slot];
                let role = match kind {
                    CameraKind::Tip => CameraRole::FingertipTip,
                    CameraKind::Root => CameraRole::FingertipRoot,
                    _ => CameraRole::Wrist,
                };
                cameras.push(CameraSpec {
                    name: s.name.clone(),
                    role,
                    module: s.module.clone(),
                    camera: s.lens.clone(),
                });
                arrays.push(specs::rgb(&s.name, s.lens.height, s.lens.width));
            }
        }
        let joints = hand_action_names();
        let joint_refs: Vec<&str> = joints.iter().map(String::as_str).collect();
        arrays.push(specs::joint_pos(&joint_refs));
        arrays.push(specs::wrist_pos());
        for p in &self.scene.plates {
            if self.config.sensing {
                arrays.push(specs::delta_l(&p.module));
            }
            arrays.push(specs::delta_l_true(&p.module));
            if self.config.sensing {
                arrays.push(specs::delta_l_valid(&p.module));
            }
        }
        if self.config.tactile {
            for m in TACTILE_MODULES {
                arrays.push(specs::tactile(m, ROWS as u64, COLS as u64));
            }
        }
        let actions = self.task.action_names();
        let action_refs: Vec<&str> = actions.iter().map(String::as_str).collect();
        arrays.push(specs::action(&action_refs, "rad"));
        DatasetSpec {
            format_version: FORMAT_VERSION,
            task: self.task.name().to_owned(),
            robot: "leap_hand+wrist (fingereye twin)".into(),
            record_rate_hz: 1.0 / CONTROL_DT,
            control_rate_hz: 1.0 / CONTROL_DT,
            software_version: format!("fingereye {}", env!("CARGO_PKG_VERSION")),
            cameras,
            arrays,
        }
    }

    fn action_names(&self) -> Vec<String> {
        self.task.action_names()
    }

    fn episode_steps(&self) -> usize {
        self.task.episode_steps()
    }

    fn reset(&mut self, env: usize, seed: u64) -> Result<()> {
        let t = Instant::now();
        let (task, scene, randomize) = (self.task, self.scene, self.config.randomize);
        let slot = self
            .slots
            .get_mut(env)
            .ok_or_else(|| EpisodeError::Config(format!("no environment {env}")))?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        slot.state.reset();
        let mut episode = task.reset(scene, &mut slot.state, &mut rng, randomize)?;
        // `reset` sees only the generator; the seed is recorded here.
        episode.seed = seed;
        slot.episode = Some(episode);
        slot.step = 0;
        slot.t0 = slot.state.time();
        slot.eval = None;
        slot.rendered = false;
        for (pi, r) in slot.truth_ref.iter_mut().enumerate() {
            *r = tag_on_holder(scene, &slot.state, pi);
        }
        for m in &mut slot.obs.modules {
            m.delta_l = None;
            m.fresh = false;
        }
        for c in &mut slot.obs.cameras {
            c.fresh = false;
            c.seq = -1;
        }
        let batch = self.config.batch_render;
        if let Some(c) = self.cams.get_mut(if batch { 0 } else { env }) {
            c.reset_env(
                if batch { env } else { 0 },
                appearance_seed(seed, self.config.appearance_variant),
            );
        }
        if self.config.sensing {
            // The tare is taken on the reset state's render, as a real module is tared before contact.
            let mut want = vec![false; self.slots.len()];
            want[env] = true;
            self.render(&want)?;
            let (index, cams) = if batch {
                (env, self.cams.first())
            } else {
                (0, self.cams.get(env))
            };
            let (Some(cams), slot) = (cams, &mut self.slots[env]) else {
                return Err(EpisodeError::Config("sensing needs the cameras".into()));
            };
            if let Some(s) = slot.sensing.as_mut() {
                let ts = Instant::now();
                s.tare(cams, scene, &slot.state, index)?;
                self.times.sensing += ts.elapsed().as_secs_f64();
            }
        }
        self.times.reset += t.elapsed().as_secs_f64();
        Ok(())
    }

    fn observe(&mut self, needs: &[Needs]) -> Result<()> {
        if needs.len() != self.slots.len() {
            return Err(EpisodeError::Config(format!(
                "{} needs for {} environments",
                needs.len(),
                self.slots.len()
            )));
        }
        let want: Vec<bool> = self
            .slots
            .iter()
            .zip(needs)
            .map(|(s, n)| s.episode.is_some() && n.any_image())
            .collect();
        if self.slots.iter().zip(&want).any(|(s, &w)| w && !s.rendered) {
            self.render(&want)?;
        }
        let scene = self.scene;
        let plates = scene.plates.len();
        let batch = self.config.batch_render;
        let all_cams = &self.cams;
        let camera_slots = &self.camera_slots;
        let t = Instant::now();
        // Per environment: (image copy, sensing, tactile) seconds, summed after the parallel section.
        let work: Vec<Result<(f64, f64, f64)>> = self
            .slots
            .par_iter_mut()
            .zip(needs.par_iter())
            .enumerate()
            .map(|(env, (slot, need))| {
                let mut times = (0.0, 0.0, 0.0);
                if slot.episode.is_none() {
                    return Ok(times);
                }
                let step = slot.step;
                let stamp = ((slot.state.time() - slot.t0) * 1e9).round() as i64 + 1;
                let o = &mut slot.obs;
                o.step = step;
                o.stamp_ns = stamp;
                o.joint_pos.clear();
                o.joint_pos.extend(
                    OBSERVED_JOINTS
                        .iter()
                        .map(|&j| slot.state.qpos()[scene.hand_qpos[j]]),
                );
                let w = scene.wrist_qpos.map(|a| slot.state.qpos()[a]);
                o.wrist_pos = Some(w);
                for pi in 0..plates {
                    let now = tag_on_holder(scene, &slot.state, pi);
                    o.modules[pi].delta_l_true = Some(Deformation::from_relative_pose(
                        &(slot.truth_ref[pi].inverse() * now),
                    ));
                }
                for c in &mut o.cameras {
                    c.fresh = false;
                }
                let (cams, index) = if batch {
                    (all_cams.first(), env)
                } else {
                    (all_cams.get(env), 0)
                };
                if let Some(cams) = cams.filter(|_| need.any_image()) {
                    let ti = Instant::now();
                    for &(rs, oc, kind) in camera_slots {
                        let wanted = match kind {
                            CameraKind::Third => need.third,
                            _ => need.cameras,
                        };
                        if wanted {
                            let f = &mut o.cameras[oc];
                            cams.image_into(index, rs, &mut f.image)?;
                            f.capture_ns = stamp;
                            f.seq = step as i64;
                            f.fresh = true;
                        }
                    }
                    times.0 = ti.elapsed().as_secs_f64();
                    if need.sensing {
                        if let Some(s) = slot.sensing.as_mut() {
                            let ts = Instant::now();
                            let readings = s.read(cams, scene, &slot.state, index)?;
                            for r in readings {
                                if let Some(m) = o.modules.iter_mut().find(|m| m.module == r.module)
                                {
                                    m.delta_l = r.delta_l;
                                    m.capture_ns = stamp;
                                    m.fresh = true;
                                }
                            }
                            times.1 = ts.elapsed().as_secs_f64();
                        }
                    }
                }
                if need.tactile {
                    if let Some(ts) = slot.tactile.as_mut() {
                        let tt = Instant::now();
                        ts.measure(scene, &slot.state, &mut slot.maps);
                        o.tactile.resize_with(slot.maps.len(), || TactileFrame {
                            module: String::new(),
                            rows: ROWS,
                            cols: COLS,
                            cells: Vec::new(),
                        });
                        for (f, m) in o.tactile.iter_mut().zip(&slot.maps) {
                            if f.module != m.module {
                                f.module.clone_from(&m.module);
                            }
                            f.cells.clear();
                            f.cells.extend_from_slice(&m.cells);
                        }
                        times.2 = tt.elapsed().as_secs_f64();
                    }
                }
                Ok(times)
            })
            .collect();
        let wall = t.elapsed().as_secs_f64();
        let (mut img, mut sens, mut tac) = (0.0, 0.0, 0.0);
        for w in work {
            let (a, b, c) = w?;
            img += a;
            sens += b;
            tac += c;
        }
        // The parallel section's wall time, split in proportion to the work of each stage.
        let total = (img + sens + tac).max(f64::MIN_POSITIVE);
        self.times.images += wall * img / total;
        self.times.sensing += wall * sens / total;
        self.times.tactile += wall * tac / total;
        if self
            .slots
            .iter()
            .zip(needs)
            .any(|(s, n)| n.sensing && s.episode.is_some() && s.sensing.is_none())
        {
            return Err(EpisodeError::Config(
                "the sensed ΔL was asked for, but this twin runs without the sensing pipeline (TwinConfig::sensing)"
                    .into(),
            ));
        }
        Ok(())
    }

    fn observation(&self, env: usize) -> &Observation {
        &self.slots[env].obs
    }

    fn apply(&mut self, env: usize, action: &[f32]) -> Result<()> {
        let task = self.task;
        let scene = self.scene;
        let slot = self
            .slots
            .get_mut(env)
            .ok_or_else(|| EpisodeError::Config(format!("no environment {env}")))?;
        let episode = slot
            .episode
            .as_ref()
            .ok_or_else(|| EpisodeError::Config(format!("environment {env} has no episode")))?;
        let want = task.action_names().len();
        if action.len() != want || action.iter().any(|a| !a.is_finite()) {
            return Err(EpisodeError::Config(format!(
                "environment {env}: an action of {} values ({}), the task takes {want} finite ones",
                action.len(),
                if action.iter().all(|a| a.is_finite()) {
                    "finite"
                } else {
                    "not all finite"
                }
            )));
        }
        slot.action.clear();
        slot.action.extend(action.iter().map(|&a| f64::from(a)));
        slot.applied.clear();
        slot.applied.extend_from_slice(action);
        task.apply(scene, &mut slot.state, episode, &slot.action);
        Ok(())
    }

    fn applied_action(&self, env: usize) -> &[f32] {
        self.slots.get(env).map_or(&[], |s| &s.applied)
    }

    fn advance(&mut self, active: &[bool]) -> Result<()> {
        let t = Instant::now();
        let (task, scene, n_sub) = (self.task, self.scene, self.substeps);
        let results: Vec<Result<()>> = self
            .slots
            .par_iter_mut()
            .zip(active.par_iter())
            .map(|(slot, &on)| {
                let Some(episode) = slot.episode.as_ref().filter(|_| on) else {
                    return Ok(());
                };
                slot.state.step(n_sub);
                let step = slot.step;
                slot.step += 1;
                slot.rendered = false;
                let e = task.evaluate(scene, &slot.state, episode);
                if !e.progress.is_finite() || slot.state.qpos().iter().any(|v| !v.is_finite()) {
                    return Err(SimError::Config {
                        field: "physics",
                        message: format!(
                            "the simulation diverged at control step {step} (seed {})",
                            episode.seed
                        ),
                    }
                    .into());
                }
                slot.eval = Some(e);
                Ok(())
            })
            .collect();
        self.times.physics += t.elapsed().as_secs_f64();
        results.into_iter().collect()
    }

    fn verdict(&self, env: usize) -> Option<Evaluation> {
        self.slots.get(env).and_then(|s| s.eval)
    }

    fn privileged(&self, env: usize) -> Option<Privileged<'_>> {
        let s = self.slots.get(env)?;
        Some(Privileged {
            task: self.task,
            scene: self.scene,
            state: &s.state,
            episode: s.episode.as_ref()?,
        })
    }

    fn stage_times(&self) -> Vec<(&'static str, f64)> {
        let t = &self.times;
        vec![
            ("reset", t.reset),
            ("render", t.render),
            ("images", t.images),
            ("sensing", t.sensing),
            ("tactile", t.tactile),
            ("physics", t.physics),
        ]
    }
}
