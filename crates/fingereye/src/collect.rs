//! Demonstration generation on the twin: the task's scripted expert with every policy camera
//! rendered, the sensing pipeline reading the rendered tip images, and (optionally) tactile maps,
//! recorded through the dataset recorder; successful episodes are committed, the others discarded.

use std::path::Path;

use anyhow::{bail, Context, Result};
use fingereye_data::{
    ArraySpec, CameraRole, CameraSpec, Dataset, DatasetSpec, Dtype, Frame, Intrinsics,
    FORMAT_VERSION,
};
use fingereye_sense::SensorConfig;
use fingereye_sim::cameras::{
    CameraKind, CameraRigConfig, CameraSelection, Randomization, TwinCameras,
};
use fingereye_sim::sensing::LoopSensing;
use fingereye_sim::tactile::{TactileSensor, COLS, ROWS};
use fingereye_sim::task::{episode_seed, hand_action_names, substeps, CONTROL_DT};
use fingereye_sim::{Scene, State, Task};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// What to collect.
#[derive(Clone, Debug)]
pub struct CollectConfig {
    /// Successful episodes wanted.
    pub episodes: usize,
    /// Most episodes tried before giving up.
    pub max_tries: usize,
    /// Rollout seed (try i uses `episode_seed(seed, i)`).
    pub seed: u64,
    /// Domain randomisation (reset, lights, colours, camera noise).
    pub randomize: bool,
    /// Record the W+T tactile maps of the index and thumb.
    pub tactile: bool,
}

/// How the collection went.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct CollectReport {
    /// Episodes tried.
    pub tried: usize,
    /// Episodes kept (successful and committed).
    pub kept: usize,
    /// Frames committed.
    pub frames: u64,
    /// Frames whose plate reading was invalid, per module, over the kept episodes.
    pub invalid_readings: u64,
    /// Seeds of the kept episodes.
    pub kept_seeds: Vec<u64>,
}

/// The dataset layout of a collection from `cameras` of `task`.
pub fn dataset_spec(
    task: &dyn Task,
    cameras: &TwinCameras,
    modules: &[String],
    tactile: bool,
) -> DatasetSpec {
    let mut cams = Vec::new();
    let mut arrays = Vec::new();
    for s in cameras.slots() {
        let role = match s.kind {
            CameraKind::Tip => CameraRole::FingertipTip,
            CameraKind::Root => CameraRole::FingertipRoot,
            CameraKind::Wrist => CameraRole::Wrist,
            CameraKind::Third | CameraKind::TipSensing => continue,
        };
        let c = s.lens.camera();
        cams.push(CameraSpec {
            name: s.name.clone(),
            role,
            module: s.module.clone(),
            width: c.width,
            height: c.height,
            intrinsics: Intrinsics {
                fx: c.fx,
                fy: c.fy,
                cx: c.cx,
                cy: c.cy,
                distortion: c.distortion,
            },
        });
        arrays.push(ArraySpec::rgb(
            format!("obs/{}/rgb", s.name),
            u64::from(c.height),
            u64::from(c.width),
        ));
    }
    let joints = hand_action_names();
    let joint_refs: Vec<&str> = joints.iter().map(String::as_str).collect();
    arrays.push(ArraySpec::vector(
        "obs/joint_pos",
        Dtype::F32,
        &joint_refs,
        "rad",
    ));
    arrays.push(ArraySpec::vector(
        "obs/wrist_pos",
        Dtype::F32,
        &["x", "y", "z"],
        "m",
    ));
    let dl = ["dx", "dy", "dz", "dthx", "dthy", "dthz"];
    for m in modules {
        arrays.push(ArraySpec::vector(
            format!("obs/{m}/delta_l"),
            Dtype::F32,
            &dl,
            "m|rad",
        ));
        arrays.push(ArraySpec::vector(
            format!("obs/{m}/delta_l_true"),
            Dtype::F32,
            &dl,
            "m|rad",
        ));
        arrays.push(ArraySpec::vector(
            format!("obs/{m}/delta_l_valid"),
            Dtype::U8,
            &["valid"],
            "1",
        ));
    }
    if tactile {
        for m in ["index", "thumb"] {
            arrays.push(ArraySpec {
                key: format!("obs/{m}/tactile"),
                dtype: Dtype::F32,
                shape: vec![ROWS as u64, COLS as u64],
                names: Vec::new(),
                unit: "m".into(),
                chunk_frames: 64,
            });
        }
    }
    let actions = task.action_names();
    let action_refs: Vec<&str> = actions.iter().map(String::as_str).collect();
    arrays.push(ArraySpec::vector("action", Dtype::F32, &action_refs, "rad"));
    DatasetSpec {
        format_version: FORMAT_VERSION,
        task: task.name().to_owned(),
        robot: "leap_hand+wrist (fingereye twin)".into(),
        record_rate_hz: 1.0 / CONTROL_DT,
        control_rate_hz: 1.0 / CONTROL_DT,
        software_version: format!("fingereye {}", env!("CARGO_PKG_VERSION")),
        cameras: cams,
        arrays,
    }
}

/// Collects `cfg.episodes` successful expert episodes of `task` into a new dataset at `out`;
/// `progress(tried, kept)` is called after each try.
pub fn collect(
    task: &dyn Task,
    scene: &Scene,
    rig: &CameraRigConfig,
    cfg: &CollectConfig,
    out: &Path,
    progress: &dyn Fn(usize, usize),
) -> Result<CollectReport> {
    if cfg.episodes == 0 || cfg.max_tries < cfg.episodes {
        bail!(
            "asked for {} episodes with at most {} tries; need 1 ≤ episodes ≤ tries",
            cfg.episodes,
            cfg.max_tries
        );
    }
    let select = CameraSelection {
        policy: true,
        sensing: true,
        third: false,
    };
    let rand = if cfg.randomize {
        Randomization::on()
    } else {
        Randomization::off()
    };
    let mut cams = TwinCameras::new(scene, rig, select, 1, rand, cfg.seed)?;
    let mut sensing = LoopSensing::new(&cams, &SensorConfig::default())?;
    let modules: Vec<String> = scene.plates.iter().map(|p| p.module.clone()).collect();
    let mut tactile = if cfg.tactile {
        Some(TactileSensor::new(scene, &["index", "thumb"])?)
    } else {
        None
    };
    let spec = dataset_spec(task, &cams, &modules, cfg.tactile);
    let mut ds = Dataset::create(out, &spec)
        .with_context(|| format!("creating the dataset {}", out.display()))?;
    let policy_slots: Vec<(usize, String)> = cams
        .slots()
        .iter()
        .enumerate()
        .filter(|(_, s)| {
            matches!(
                s.kind,
                CameraKind::Tip | CameraKind::Root | CameraKind::Wrist
            )
        })
        .map(|(i, s)| (i, s.name.clone()))
        .collect();
    let n_sub = substeps(scene);
    let mut report = CollectReport::default();
    let mut maps = Vec::new();
    let mut state: State = scene.model.make_data();
    for try_index in 0..cfg.max_tries {
        if report.kept >= cfg.episodes {
            break;
        }
        let seed = episode_seed(cfg.seed, try_index);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        state.reset();
        let mut episode = task.reset(scene, &mut state, &mut rng, cfg.randomize)?;
        episode.seed = seed;
        cams.reset_env(0, seed);
        cams.render(scene, &[&state])?;
        sensing.tare(&mut cams, scene, &state, 0)?;
        let mut expert = task.expert(&episode);
        let mut writer = ds.begin_episode()?;
        writer.set_attr("seed", serde_json::json!(seed));
        writer.set_attr("randomized", serde_json::json!(cfg.randomize));
        writer.set_attr("params", serde_json::json!(episode.params));
        let t0 = state.time();
        let mut success = false;
        let mut invalid = 0u64;
        for step in 0..task.episode_steps() {
            if step > 0 {
                cams.render(scene, &[&state])?;
            }
            let readings = sensing.read(&mut cams, scene, &state, 0)?;
            let action = expert.act(scene, &state, &episode, step);
            let ts = ((state.time() - t0) * 1e9).round() as i64 + 1;
            let mut frame = Frame::new(ts);
            for (slot, name) in &policy_slots {
                frame = frame.with(format!("obs/{name}/rgb"), cams.image(0, *slot)?.into_raw());
            }
            let q: Vec<f32> = [0usize, 1, 2, 3, 12, 13, 14, 15]
                .iter()
                .map(|&j| state.qpos()[scene.hand_qpos[j]] as f32)
                .collect();
            let w: Vec<f32> = scene
                .wrist_qpos
                .iter()
                .map(|&a| state.qpos()[a] as f32)
                .collect();
            frame = frame.with("obs/joint_pos", q).with("obs/wrist_pos", w);
            for r in &readings {
                let est: Vec<f32> = r
                    .delta_l
                    .map_or([f32::NAN; 6], |d| d.map(|v| v as f32))
                    .to_vec();
                invalid += u64::from(!r.valid);
                frame = frame
                    .with(format!("obs/{}/delta_l", r.module), est)
                    .with(
                        format!("obs/{}/delta_l_true", r.module),
                        r.delta_l_true.map(|v| v as f32).to_vec(),
                    )
                    .with(
                        format!("obs/{}/delta_l_valid", r.module),
                        vec![u8::from(r.valid)],
                    );
            }
            if let Some(t) = &mut tactile {
                t.measure(scene, &state, &mut maps);
                for m in &maps {
                    frame = frame.with(format!("obs/{}/tactile", m.module), m.cells.clone());
                }
            }
            frame = frame.with(
                "action",
                action.iter().map(|&a| a as f32).collect::<Vec<f32>>(),
            );
            writer.append(&frame)?;
            task.apply(scene, &mut state, &episode, &action);
            state.step(n_sub);
            if task.evaluate(scene, &state, &episode).success {
                success = true;
                break;
            }
        }
        report.tried += 1;
        if success {
            writer.set_attr("success", serde_json::json!(true));
            let meta = writer.commit()?;
            report.kept += 1;
            report.frames += meta.end - meta.start;
            report.invalid_readings += invalid;
            report.kept_seeds.push(seed);
        } else {
            writer.discard()?;
        }
        progress(report.tried, report.kept);
    }
    Ok(report)
}
