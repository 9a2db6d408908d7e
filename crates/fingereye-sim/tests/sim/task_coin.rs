//! The coin-standing task: its success test on hand-built states, a still scene, determinism, and
//! the scripted expert's success rate.

#![allow(clippy::unwrap_used)] // test helpers: a failed setup is a failed test

use fingereye_sense::wrench::WrenchModel;
use fingereye_sim::tasks::coin::CoinTask;
use fingereye_sim::{
    build_scene, rollout_expert, run_episode, wilson_ci95, HandConfig, PlateSpring, Scene, State,
    Task,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn setup() -> (CoinTask, Scene, State) {
    let task = CoinTask::default();
    let scene = build_scene(
        &task,
        HandConfig::new(PlateSpring::from_model(&WrenchModel::reference()).unwrap()),
    )
    .unwrap();
    let state = scene.model.make_data();
    (task, scene, state)
}

/// Puts the coin at `pos` tilted `tilt` rad about world y (0: flat), at rest, the hand as reset.
fn place(scene: &Scene, state: &mut State, pos: [f64; 3], tilt: f64) {
    let adr = scene.model.joint_qpos("coin_free").unwrap();
    let (s, c) = (tilt / 2.0).sin_cos();
    state.qpos_mut()[adr..adr + 7].copy_from_slice(&[pos[0], pos[1], pos[2], c, 0.0, s, 0.0]);
    state.qvel_mut().fill(0.0);
    state.forward();
}

#[test]
fn success_test_on_hand_built_states() {
    let (task, scene, mut state) = setup();
    let ep = task
        .reset(&scene, &mut state, &mut ChaCha8Rng::seed_from_u64(0), false)
        .unwrap();
    let x = task.wall_x - task.thickness / 2.0;
    let deg = |d: f64| d.to_radians();
    // On its rim against the wall, hand far away (index straight above): success.
    place(&scene, &mut state, [x, task.coin_y, task.radius], deg(90.0));
    assert!(task.evaluate(&scene, &state, &ep).success);
    // Normal 9° from horizontal: still upright; 11°: not.
    place(
        &scene,
        &mut state,
        [x - 0.002, task.coin_y, task.radius],
        deg(81.0),
    );
    let e = task.evaluate(&scene, &state, &ep);
    assert!(e.success && e.progress == 1.0, "{e:?}");
    place(
        &scene,
        &mut state,
        [x - 0.002, task.coin_y, task.radius],
        deg(79.0),
    );
    let e = task.evaluate(&scene, &state, &ep);
    assert!(!e.success && e.progress < 0.8, "{e:?}");
    // Flat: no success, no progress.
    place(
        &scene,
        &mut state,
        [x, task.coin_y, task.thickness / 2.0],
        0.0,
    );
    let e = task.evaluate(&scene, &state, &ep);
    assert!(!e.success && e.progress < 1e-6, "{e:?}");
    // Upright but moving (still falling or rolling): no success.
    place(&scene, &mut state, [x, task.coin_y, task.radius], deg(90.0));
    let dof = scene.model.joint_dof("coin_free").unwrap();
    state.qvel_mut()[dof + 1] = 0.05;
    let e = task.evaluate(&scene, &state, &ep);
    assert!(!e.success, "{e:?}");
    state.qvel_mut()[dof + 1] = 0.0;
    state.qvel_mut()[dof + 4] = 2.0;
    assert!(!task.evaluate(&scene, &state, &ep).success);
    // Upright, at rest, but the index fingertip within 1 cm of it: not released.
    let mut tip = [0.0; 16];
    tip.copy_from_slice(&ep.init_hand);
    let mut near = None;
    for i in 0..60 {
        // Curl the index down in front of the coin until its tip comes within 1 cm.
        tip[2] = 0.03 * i as f64;
        tip[3] = 0.03 * i as f64;
        scene.set_configuration(&mut state, &tip, [0.0; 3]);
        place(&scene, &mut state, [x, task.coin_y, task.radius], deg(90.0));
        let c = task.check(&scene, &state).unwrap();
        if c.clearance < 0.008 && c.clearance > 0.0 {
            near = Some(c);
            break;
        }
    }
    let c = near.expect("some index pose comes within 8 mm of the coin");
    let e = task.evaluate(&scene, &state, &ep);
    assert!(
        !e.success && e.progress > 0.8 && e.progress < 0.95,
        "{c:?} {e:?}"
    );
}

#[test]
fn scene_stays_still_without_action() {
    let (task, scene, mut state) = setup();
    let ep = task
        .reset(&scene, &mut state, &mut ChaCha8Rng::seed_from_u64(3), true)
        .unwrap();
    let coin = scene.model.body("coin").unwrap();
    let before = state.body_pose(coin);
    let hand0: Vec<f64> = scene.hand_qpos.iter().map(|a| state.qpos()[*a]).collect();
    let hold = fingereye_sim::task::hand_action(&ep.init_hand).to_vec();
    for _ in 0..100 {
        // 10 s of the reset pose held.
        task.apply(&scene, &mut state, &ep, &hold);
        state.step(50);
    }
    let after = state.body_pose(coin);
    let drift = (after.translation.vector - before.translation.vector).norm();
    assert!(drift < 1e-4, "coin drifted {drift:e} m");
    assert!(before.rotation.angle_to(&after.rotation) < 1e-3);
    for (a, q0) in scene.hand_qpos.iter().zip(&hand0) {
        assert!((state.qpos()[*a] - q0).abs() < 1e-3, "hand joint moved");
    }
}

#[test]
fn same_seed_same_episode() {
    let (task, scene, mut state) = setup();
    let a = run_episode(&task, &scene, &mut state, None, 11, 0, true).unwrap();
    let qa = state.qpos().to_vec();
    let b = run_episode(&task, &scene, &mut state, None, 11, 0, true).unwrap();
    assert_eq!(a, b);
    assert_eq!(qa, state.qpos().to_vec(), "bit-identical final state");
    let c = run_episode(&task, &scene, &mut state, None, 12, 0, true).unwrap();
    assert_ne!(a.episode.params, c.episode.params);
}

/// Successes of the expert over `n` randomised episodes.
fn expert_rate(n: usize) -> usize {
    let (task, scene, _) = setup();
    let results = rollout_expert(&task, &scene, n, 7, true, &|_| {}).unwrap();
    for r in results.iter().filter(|r| !r.success) {
        println!(
            "failed: episode {} {:?} max progress {:.3}",
            r.index, r.episode.params, r.max_progress
        );
    }
    results.iter().filter(|r| r.success).count()
}

#[test]
fn expert_succeeds_on_16_randomised_episodes() {
    let ok = expert_rate(16);
    assert!(ok >= 13, "{ok}/16");
}

#[test]
#[ignore] // about 30 s on 2 cores: `cargo test --release -p fingereye-sim --test task_coin -- --ignored`
fn expert_success_rate_64() {
    let ok = expert_rate(64);
    let (lo, hi) = wilson_ci95(ok, 64);
    println!(
        "coin expert: {ok}/64 = {:.3}, Wilson 95 % [{lo:.3}, {hi:.3}]",
        ok as f64 / 64.0
    );
    // The twin's target for every scripted expert: at least 80 % (52 of 64).
    assert!(ok >= 52, "coin expert {ok}/64 is below the 80 % target");
}
