//! The episode loop on the twin against known answers: the expert through the loop gives exactly the
//! twin's own rollouts; a recording replayed from its seeds reproduces every success at the same step;
//! the observation evaluation builds is the frame collection recorded (images bit for bit, summaries
//! as the cache stored them); results do not depend on how many environments run together; and a
//! collection keeps the same episodes with one environment or several.

#![allow(clippy::unwrap_used)] // test helpers: a failed setup is a failed test

use fingereye_backbone::cache::{cache_summaries, CacheOptions};
use fingereye_backbone::OnnxBackbone;
use fingereye_data::{keys, Dataset, Values};
use fingereye_episode::checkpoint::CheckpointSource;
use fingereye_episode::collect::{collect, CollectConfig};
use fingereye_episode::runner::{run_episodes, EpisodeOutcome, RunOptions};
use fingereye_episode::source::{recorded_episodes, ExpertSource, ReplaySource};
use fingereye_episode::twin::{TwinConfig, TwinEnv};
use fingereye_episode::{Env, Needs};
use fingereye_policy::burn::tensor::Device;
use fingereye_policy::runtime::PolicyRuntime;
use fingereye_policy::{Policy, PolicyConfig};
use fingereye_sense::wrench::WrenchModel;
use fingereye_sim::task::episode_seed;
use fingereye_sim::{build_scene, rollout_expert, tasks, HandConfig, PlateSpring, Scene, Task};

fn coin() -> (Box<dyn Task>, Scene) {
    let task = tasks::by_name("coin").unwrap();
    let hand = HandConfig::new(PlateSpring::from_model(&WrenchModel::reference()).unwrap());
    let scene = build_scene(task.as_ref(), hand).unwrap();
    (task, scene)
}

fn scratch(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("fingereye-episode-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A policy of the quick preset's size over the twin's policy cameras and proprioception, untrained
/// (seeded weights), no normalisers: a deterministic function of the observation.
fn untrained(env: &TwinEnv<'_>) -> CheckpointSource {
    let mut config = PolicyConfig::quick();
    config.groups = fingereye_policy::summary::dataset_groups(&env.dataset_spec());
    config.model.action_dim = env.action_names().len();
    config.validate().unwrap();
    let device = Device::flex();
    let model = Policy::new(&config, 7, &device).unwrap();
    let runtime = PolicyRuntime::new(model, config, None, &device);
    CheckpointSource::new(
        runtime,
        Box::new(OnnxBackbone::default_model().unwrap()),
        "untrained".into(),
    )
    .unwrap()
}

#[test]
fn a_twin_dataset_names_each_joint_as_a_rig_dataset_does() {
    // Every task's joint observation and hand action name the LEAP motors as the rig's layout does
    // (`leap_<motor id>`), in the rig's order, so a twin and a rig dataset line up column by column.
    let rig =
        fingereye_control::JointLayout::new([fingereye_control::JointGroup::leap_hand()]).names();
    for name in tasks::NAMES {
        let task = tasks::by_name(name).unwrap();
        let hand = HandConfig::new(PlateSpring::from_model(&WrenchModel::reference()).unwrap());
        let scene = build_scene(task.as_ref(), hand).unwrap();
        let mut cfg = TwinConfig::new(1);
        cfg.cameras = false;
        let env = TwinEnv::new(task.as_ref(), &scene, cfg).unwrap();
        let spec = env.dataset_spec();
        for key in [
            fingereye_data::keys::JOINT_POS,
            fingereye_data::keys::ACTION,
        ] {
            let array = spec.arrays.iter().find(|a| a.key == key).unwrap();
            let joints: Vec<usize> = array
                .names
                .iter()
                .filter(|n| n.starts_with("leap_"))
                .map(|n| rig.iter().position(|r| r == n).unwrap())
                .collect();
            assert_eq!(joints.len(), 8, "{name} {key}: {:?}", array.names);
            assert!(
                joints.windows(2).all(|w| w[0] < w[1]),
                "{name} {key}: {:?} is not in the rig's order",
                array.names
            );
        }
    }
}

#[test]
fn the_expert_through_the_loop_is_the_twins_own_rollout() {
    let (task, scene) = coin();
    let n = 4;
    let reference = rollout_expert(task.as_ref(), &scene, n, 3, true, &|_| {}).unwrap();
    for envs in [1, 3] {
        let mut cfg = TwinConfig::new(envs);
        cfg.cameras = false;
        let mut env = TwinEnv::new(task.as_ref(), &scene, cfg).unwrap();
        let seeds: Vec<u64> = (0..n).map(|i| episode_seed(3, i)).collect();
        let r = run_episodes(
            &mut env,
            &mut ExpertSource::new(),
            &seeds,
            &RunOptions::default(),
            &mut [],
        )
        .unwrap();
        assert_eq!(r.outcomes.len(), n);
        for (a, b) in reference.iter().zip(&r.outcomes) {
            assert_eq!(a.episode.seed, b.seed);
            assert_eq!(
                (a.success, a.success_step, a.steps),
                (b.success, b.success_step, b.steps),
                "seed {} with {envs} environment(s)",
                a.episode.seed
            );
            assert_eq!(a.final_progress, b.final_progress);
            assert_eq!(a.max_progress, b.max_progress);
            assert_eq!(a.episode.params, b.params);
        }
    }
    assert!(
        reference.iter().all(|r| r.success),
        "the coin expert succeeds from these seeds"
    );
}

#[test]
fn a_collection_replays_its_successes_and_evaluation_sees_what_collection_recorded() {
    let (task, scene) = coin();
    let dir = scratch("parity");
    let path = dir.join("demos.zarr");
    let mut cfg = CollectConfig::new(2, 11);
    cfg.envs = 2;
    let c = collect(task.as_ref(), &scene, &cfg, &path, &mut |_, _| {}).unwrap();
    assert_eq!(c.record.kept, 2);

    // Replay from the recorded seeds: every recorded success comes back at the same step.
    let episodes = recorded_episodes(&path).unwrap();
    assert!(episodes.iter().all(|e| e.success));
    let seeds: Vec<u64> = episodes.iter().map(|e| e.seed).collect();
    assert_eq!(seeds, c.record.kept_seeds);
    let names = fingereye_episode::source::recorded_action_names(&path).unwrap();
    assert_eq!(names, task.action_names());
    let mut replay = ReplaySource::new(episodes.clone(), "demos").with_action_names(names.clone());
    let mut tcfg = TwinConfig::new(2);
    tcfg.cameras = false;
    let mut env = TwinEnv::new(task.as_ref(), &scene, tcfg).unwrap();
    let r = run_episodes(
        &mut env,
        &mut replay,
        &seeds,
        &RunOptions::default(),
        &mut [],
    )
    .unwrap();
    let collected: Vec<&EpisodeOutcome> = c
        .outcomes
        .iter()
        .filter(|o| c.record.kept_seeds.contains(&o.seed))
        .collect();
    for (o, want) in r.outcomes.iter().zip(&collected) {
        assert!(o.success, "replay of seed {} failed", o.seed);
        assert_eq!(o.success_step, want.success_step, "seed {}", o.seed);
        // The recording ends at the success step: one frame per step up to and including it.
        assert_eq!(
            episodes[o.index].actions.len(),
            want.success_step.unwrap() + 1
        );
    }
    // A recording whose action names its joints in another order is refused, not replayed.
    let mut swapped = names;
    swapped.swap(0, 1);
    let mut replay = ReplaySource::new(episodes.clone(), "demos").with_action_names(swapped);
    let err = run_episodes(
        &mut env,
        &mut replay,
        &seeds,
        &RunOptions::default(),
        &mut [],
    )
    .expect_err("a recording with other joint names must be refused");
    assert!(err.to_string().contains("recording demos"), "{err}");

    // Parity: the observation evaluation builds at a step equals the recorded frame (images bit for bit,
    // proprioception exactly), at step 0 and after replaying the recorded actions to step 9.
    let backbone = OnnxBackbone::default_model().unwrap();
    {
        let ds = Dataset::open(&path).unwrap();
        cache_summaries(&ds, &backbone, &CacheOptions::default(), &mut |_| {}).unwrap();
    }
    let ds = Dataset::open_read_only(&path).unwrap();
    let mut tcfg = TwinConfig::new(1);
    tcfg.cameras = true;
    let mut env = TwinEnv::new(task.as_ref(), &scene, tcfg).unwrap();
    let mut policy = untrained(&env);
    let config = policy.config().clone();
    for (e, ep) in episodes.iter().enumerate() {
        env.reset(0, ep.seed).unwrap();
        for step in 0..10 {
            if step == 0 || step == 9 {
                env.observe(&[Needs {
                    cameras: true,
                    ..Needs::NONE
                }])
                .unwrap();
                let obs = env.observation(0);
                assert_eq!(obs.step, step);
                for cam in &ds.spec().cameras {
                    let rec = ds.read_episode(&keys::rgb(&cam.name), e).unwrap();
                    let Values::U8(px) = rec.values else {
                        panic!("images are u8")
                    };
                    let n = (cam.camera.width * cam.camera.height * 3) as usize;
                    let recorded = &px[step * n..(step + 1) * n];
                    let built = obs.camera(&cam.name).unwrap();
                    assert!(built.fresh);
                    assert!(
                        built.image.as_raw() == recorded,
                        "episode {e} step {step} camera {}: the image differs from the recorded frame",
                        cam.name
                    );
                }
                let trained_on =
                    fingereye_policy::data::observation_at(&ds, &config, e, step).unwrap();
                let built = policy.observation_map(&env, 0).unwrap();
                assert_eq!(
                    trained_on.keys().collect::<Vec<_>>(),
                    built.keys().collect::<Vec<_>>()
                );
                for (k, want) in &trained_on {
                    let got = &built[k];
                    let worst = want
                        .iter()
                        .zip(got)
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0f32, f32::max);
                    let tol = if k.ends_with("/summary") { 1e-5 } else { 0.0 };
                    assert!(worst <= tol, "episode {e} step {step} {k}: off by {worst}");
                }
            } else {
                env.observe(&[Needs::NONE]).unwrap();
            }
            env.apply(0, &ep.actions[step]).unwrap();
            env.advance(&[true]).unwrap();
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_checkpoint_trained_on_other_joint_names_is_refused_before_it_acts() {
    let (task, scene) = coin();
    let mut env = TwinEnv::new(task.as_ref(), &scene, TwinConfig::new(1)).unwrap();
    let spec = env.dataset_spec();
    let names = |key: &str| {
        spec.arrays
            .iter()
            .find(|a| a.key == key)
            .map(|a| a.names.clone())
            .unwrap()
    };
    let own: std::collections::BTreeMap<String, Vec<String>> = ["obs/joint_pos", "action"]
        .into_iter()
        .map(|k| (k.to_owned(), names(k)))
        .collect();
    let opts = RunOptions { max_steps: Some(2) };
    // Trained on data named as this environment names it: it runs.
    let mut policy = untrained(&env).with_element_names(own.clone());
    run_episodes(&mut env, &mut policy, &[1], &opts, &mut []).unwrap();
    // Trained on data with the index's first two joints the other way round (the twin's order
    // before it took the LEAP motor order): refused, naming both orders.
    let mut swapped = own;
    swapped.get_mut("action").unwrap().swap(0, 1);
    let mut policy = untrained(&env).with_element_names(swapped);
    let err = run_episodes(&mut env, &mut policy, &[1], &opts, &mut [])
        .expect_err("a checkpoint with swapped joint names must be refused");
    let message = err.to_string();
    assert!(
        message.contains("\"leap_1\", \"leap_0\"") && message.contains("\"leap_0\", \"leap_1\""),
        "{message}"
    );
}

#[test]
fn a_policy_gives_the_same_episodes_whatever_the_number_of_environments() {
    let (task, scene) = coin();
    let seeds: Vec<u64> = (0..4).map(|i| episode_seed(21, i)).collect();
    let opts = RunOptions {
        max_steps: Some(20),
    };
    let mut runs = Vec::new();
    for (envs, threads) in [(1, 1), (4, 2), (3, 2)] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let outcomes = pool.install(|| {
            let mut env = TwinEnv::new(task.as_ref(), &scene, TwinConfig::new(envs)).unwrap();
            let mut policy = untrained(&env);
            run_episodes(&mut env, &mut policy, &seeds, &opts, &mut [])
                .unwrap()
                .outcomes
        });
        runs.push(outcomes);
    }
    for o in &runs[0] {
        // T_p 16, T_a 8: a chunk every 8 steps.
        assert_eq!(o.steps, 20);
        assert_eq!(o.replans, 3);
    }
    for other in &runs[1..] {
        assert_eq!(runs[0].len(), other.len());
        for (a, b) in runs[0].iter().zip(other) {
            assert_eq!(
                (a.seed, a.success, a.steps, a.final_progress, a.max_progress),
                (b.seed, b.success, b.steps, b.final_progress, b.max_progress)
            );
        }
    }
}

#[test]
fn a_collection_keeps_the_same_episodes_with_one_environment_or_several() {
    let (task, scene) = coin();
    let dir = scratch("order");
    let mut kept = Vec::new();
    for envs in [1, 3] {
        let path = dir.join(format!("{envs}.zarr"));
        let mut cfg = CollectConfig::new(3, 5);
        cfg.envs = envs;
        cfg.max_tries = 5;
        let c = collect(task.as_ref(), &scene, &cfg, &path, &mut |_, _| {}).unwrap();
        let ds = Dataset::open_read_only(&path).unwrap();
        let actions = ds.read_array(keys::ACTION, 0..ds.num_frames()).unwrap();
        kept.push((c.record.kept_seeds.clone(), ds.episodes(), actions));
        assert!(fingereye_data::validate(&path).is_ok());
    }
    assert_eq!(kept[0], kept[1]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn rollout_attention_covers_every_replanning_step() {
    let (task, scene) = coin();
    let mut env = TwinEnv::new(task.as_ref(), &scene, TwinConfig::new(2)).unwrap();
    let mut config = PolicyConfig::quick();
    config.groups = fingereye_policy::summary::dataset_groups(&env.dataset_spec());
    config.model.action_dim = env.action_names().len();
    config.model.encoder = fingereye_policy::EncoderKind::NoEnc;
    config.model.decoder = fingereye_policy::DecoderKind::FlatDec;
    let device = Device::flex();
    let model = Policy::new(&config, 3, &device).unwrap();
    let runtime = PolicyRuntime::new(model, config, None, &device);
    let mut policy = CheckpointSource::new(
        runtime,
        Box::new(OnnxBackbone::default_model().unwrap()),
        "untrained flat".into(),
    )
    .unwrap();
    policy.record_attention();
    let seeds: Vec<u64> = (0..3).map(|i| episode_seed(8, i)).collect();
    let r = run_episodes(
        &mut env,
        &mut policy,
        &seeds,
        &RunOptions {
            max_steps: Some(17),
        },
        &mut [],
    )
    .unwrap();
    let replans: usize = r.outcomes.iter().map(|o| o.replans).sum();
    // 17 steps with T_a 8: chunks at steps 0, 8 and 16.
    assert_eq!(replans, 3 * 3);
    let a = policy.attention().unwrap();
    assert_eq!(a.samples, replans);
    assert_eq!(a.groups, ["fe", "wrist", "proprio"]);
    let flat = a.flat.unwrap();
    let mass: f64 = flat.mass.iter().sum();
    let wins: f64 = flat.win_rate.iter().sum();
    assert!((mass - 1.0).abs() < 1e-6, "masses sum to {mass}");
    assert!((wins - 1.0).abs() < 1e-9, "win rates sum to {wins}");
    // 4 FingerEye tokens, 1 wrist, 1 proprioception.
    assert_eq!(flat.uniform_mass, [4.0 / 6.0, 1.0 / 6.0, 1.0 / 6.0]);
    assert!(a.proprio_win_rate.is_some());
}

#[test]
fn augmented_copies_replay_the_demonstration_under_another_appearance() {
    let (task, scene) = coin();
    let dir = scratch("augment");
    let path = dir.join("aug.zarr");
    let mut cfg = CollectConfig::new(1, 17);
    cfg.augment = 1;
    let c = collect(task.as_ref(), &scene, &cfg, &path, &mut |_, _| {}).unwrap();
    assert_eq!(c.record.kept, 2, "the demonstration and one copy");
    let ds = Dataset::open_read_only(&path).unwrap();
    assert_eq!(ds.num_episodes(), 2);
    let (a, b) = (ds.episode_meta(0).unwrap(), ds.episode_meta(1).unwrap());
    assert_eq!(a.attrs["seed"], b.attrs["seed"]);
    assert_eq!(b.attrs["appearance_variant"], 1);
    assert_eq!(b.attrs["success"], true);
    // The same physics, bit for bit: actions and joints equal; the images are not.
    for key in [keys::ACTION, keys::JOINT_POS] {
        assert_eq!(
            ds.read_episode(key, 0).unwrap(),
            ds.read_episode(key, 1).unwrap(),
            "{key}"
        );
    }
    let wrist = keys::rgb("wrist");
    assert_ne!(
        ds.read_episode(&wrist, 0).unwrap(),
        ds.read_episode(&wrist, 1).unwrap()
    );
    assert!(fingereye_data::validate(&path).is_ok());
    let _ = std::fs::remove_dir_all(&dir);
}
