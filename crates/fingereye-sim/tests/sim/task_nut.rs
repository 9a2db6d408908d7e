//! The nut-picking task: its success test on hand-built states, a still scene, determinism, and the
//! scripted expert's success rate.

#![allow(clippy::unwrap_used)] // test helpers: a failed setup is a failed test

use fingereye_sense::wrench::WrenchModel;
use fingereye_sim::task::{hand_action, hand_targets, run_episode};
use fingereye_sim::tasks::nut::{face_centres, pinch_pose, NutTask};
use fingereye_sim::{
    build_scene, rollout_expert, wilson_ci95, HandConfig, PlateSpring, Scene, State, Task,
};
use nalgebra::{Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn scene(task: &NutTask) -> Scene {
    let hand = HandConfig::new(PlateSpring::from_model(&WrenchModel::reference()).unwrap());
    build_scene(task, hand).unwrap()
}

/// Hand in the pinch pose at the nut's flats width with the wrist offset `wrist`; returns the state
/// and the two face centres.
fn pinched(
    task: &NutTask,
    scene: &Scene,
    wrist: [f64; 3],
) -> (State, fingereye_sim::Episode, [Vector3<f64>; 2]) {
    let mut state = scene.model.make_data();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let ep = task.reset(scene, &mut state, &mut rng, false).unwrap();
    let flats = task.across_corners * 30f64.to_radians().cos();
    let q = pinch_pose(scene, flats, &hand_action(&ep.init_hand)).unwrap();
    scene.set_configuration(&mut state, &hand_targets(&q, &ep.init_hand), wrist);
    let faces = face_centres(scene, &state).unwrap();
    (state, ep, faces)
}

/// Evaluates with the nut centre at `c`.
fn success_at(
    task: &NutTask,
    scene: &Scene,
    state: &mut State,
    ep: &fingereye_sim::Episode,
    c: Vector3<f64>,
) -> bool {
    task.set_nut(scene, state, [c.x, c.y, c.z], task.nut_yaw)
        .unwrap();
    state.forward();
    task.evaluate(scene, state, ep).success
}

#[test]
fn success_test_on_hand_built_states() {
    let task = NutTask::default();
    let scene = scene(&task);
    // Pinch point 18 mm above the resting nut's centre: the nut top can sit at 20 mm ± a hair.
    let (mut state, ep, [fi, ft]) = pinched(&task, &scene, [0.0, 0.0, 0.018]);
    let mid = (fi + ft) / 2.0;
    let axis = (fi - ft).normalize();
    let len = (fi - ft).norm();
    let z_ok = task.support_top + task.lift_height - task.height / 2.0;
    let at = |dz: f64| Vector3::new(mid.x, mid.y, z_ok + dz);
    assert!(
        success_at(&task, &scene, &mut state, &ep, at(1e-4)),
        "centred, lifted 20.1 mm"
    );
    assert!(
        !success_at(&task, &scene, &mut state, &ep, at(-1e-4)),
        "lifted 19.9 mm"
    );
    // Off the tip line (sideways, along world y): r + 4 mm is the limit.
    let limit = task.radius() + task.line_margin;
    let side = Vector3::y();
    let off = at(1e-3) - mid;
    let base = mid + off; // 1 mm above the lift limit
    let d0 = off.norm();
    let lateral = |d: f64| base + side * (d * d - d0 * d0).max(0.0).sqrt();
    assert!(success_at(
        &task,
        &scene,
        &mut state,
        &ep,
        lateral(limit - 5e-4)
    ));
    assert!(!success_at(
        &task,
        &scene,
        &mut state,
        &ep,
        lateral(limit + 5e-4)
    ));
    // Along the tip line: 5–95 %.
    let along = |s: f64| base + axis * (s - 0.5) * len;
    assert!(success_at(&task, &scene, &mut state, &ep, along(0.93)));
    assert!(!success_at(&task, &scene, &mut state, &ep, along(0.97)));
    assert!(success_at(&task, &scene, &mut state, &ep, along(0.07)));
    assert!(!success_at(&task, &scene, &mut state, &ep, along(0.03)));
    // The same nut with the hand still down at the post: tips below post top + h/2 + 1 mm.
    let (mut low, ep, [li, lt]) = pinched(&task, &scene, [0.0, 0.0, 0.0]);
    assert!(li.z.min(lt.z) < task.support_top + task.height / 2.0 + 1e-3);
    assert!(!success_at(&task, &scene, &mut low, &ep, base));
    // Grasped but resting on the post: not lifted; progress below 1.
    let rest = (li + lt) / 2.0;
    assert!(!success_at(
        &task,
        &scene,
        &mut low,
        &ep,
        Vector3::new(rest.x, rest.y, task.rest_z())
    ));
    let e = task.evaluate(&scene, &low, &ep);
    assert!(e.progress > 0.0 && e.progress < 1.0, "{e:?}");
}

#[test]
fn pinch_pose_opposes_the_plates_and_reset_starts_clear() {
    let task = NutTask::default();
    let scene = scene(&task);
    let mut state = scene.model.make_data();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let ep = task.reset(&scene, &mut state, &mut rng, false).unwrap();
    for w in [task.open_width, 0.013, 0.008] {
        // A least-squares fit (8 joints against two face positions and normals): within 1.5 mm.
        let q = pinch_pose(&scene, w, &hand_action(&ep.init_hand)).unwrap();
        scene.set_configuration(&mut state, &hand_targets(&q, &ep.init_hand), [0.0; 3]);
        let [fi, ft] = face_centres(&scene, &state).unwrap();
        let d = fi - ft;
        assert!(
            (d.x - w).abs() < 1.5e-3 && d.y.hypot(d.z) < 2e-3,
            "width {w}: {d:?}"
        );
        // At wrist offset 0 the pinch point sits at the resting nut's centre.
        let mid = (fi + ft) / 2.0;
        assert!(
            mid.x.hypot(mid.y) < 1.5e-3 && (mid.z - task.rest_z()).abs() < 1.5e-3,
            "{mid:?}"
        );
        for (name, want) in [("index", -1.0), ("thumb", 1.0)] {
            let n = scene.plate(name).unwrap().pose(&state).rotation * Vector3::new(-1.0, 0.0, 0.0);
            assert!(n.x * want > 0.995, "{name} normal {n:?}");
        }
    }
    // The open pose at the lowest reset height: every plate corner is above the nut top.
    scene.set_configuration(&mut state, &ep.init_hand, [0.0, 0.0, task.wrist_z_range[0]]);
    for name in ["index", "thumb"] {
        let pose = scene.plate(name).unwrap().pose(&state);
        for (x, y, z) in (0..8).map(|k| {
            (
                [-0.011, 0.0][k & 1],
                [-0.02326, 0.01843][(k >> 1) & 1],
                [-0.015, 0.015][k >> 2],
            )
        }) {
            let p = pose * Point3::new(x, y, z);
            assert!(
                p.z > task.support_top + task.height + 1e-3,
                "{name} corner at {p:?}"
            );
        }
    }
}

#[test]
fn scene_stays_still_when_nothing_touches_it() {
    let task = NutTask::default();
    let scene = scene(&task);
    let mut state = scene.model.make_data();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let ep = task.reset(&scene, &mut state, &mut rng, true).unwrap();
    let nut0 = task.nut_pose(&scene, &state).unwrap();
    let faces0 = face_centres(&scene, &state).unwrap();
    state.step(5000); // 10 s with the reset targets held
    let nut1 = task.nut_pose(&scene, &state).unwrap();
    let drift = (nut1.translation.vector - nut0.translation.vector).norm();
    assert!(drift < 1e-4, "the nut drifted {drift} m");
    assert!(nut1.rotation.angle_to(&nut0.rotation) < 1e-3);
    let faces1 = face_centres(&scene, &state).unwrap();
    for (a, b) in faces0.iter().zip(&faces1) {
        assert!((a - b).norm() < 1e-4, "a plate drifted {a:?} → {b:?}");
    }
    assert!(!task.evaluate(&scene, &state, &ep).success);
}

#[test]
fn same_seed_same_episode() {
    let task = NutTask::default();
    let scene = scene(&task);
    let mut runs = Vec::new();
    for _ in 0..2 {
        let mut state = scene.model.make_data();
        let r = run_episode(&task, &scene, &mut state, None, 42, 0, true).unwrap();
        runs.push((r, state.qpos().to_vec()));
    }
    assert_eq!(runs[0].0, runs[1].0);
    assert!(runs[0]
        .1
        .iter()
        .zip(&runs[1].1)
        .all(|(a, b)| a.to_bits() == b.to_bits()));
}

#[test]
fn expert_succeeds_on_randomised_episodes() {
    let task = NutTask::default();
    let scene = scene(&task);
    let results = rollout_expert(&task, &scene, 16, 11, true, &|_| {}).unwrap();
    let ok = results.iter().filter(|r| r.success).count();
    for r in results.iter().filter(|r| !r.success) {
        eprintln!(
            "failed: {:?} max progress {:.3}",
            r.episode.params, r.max_progress
        );
    }
    assert!(ok >= 13, "expert succeeded in {ok} of 16");
}

#[test]
#[ignore]
fn expert_success_rate_64() {
    let task = NutTask::default();
    let scene = scene(&task);
    let results = rollout_expert(&task, &scene, 64, 2026, true, &|_| {}).unwrap();
    let ok = results.iter().filter(|r| r.success).count();
    for r in results.iter().filter(|r| !r.success) {
        println!(
            "failed #{}: {:?} wrist {:?} max progress {:.3}",
            r.index, r.episode.params, r.episode.init_wrist, r.max_progress
        );
    }
    let (lo, hi) = wilson_ci95(ok, 64);
    println!(
        "nut expert: {ok}/64 = {:.3}, Wilson 95 % [{lo:.3}, {hi:.3}]",
        ok as f64 / 64.0
    );
    // The twin's target for every scripted expert: at least 80 % (52 of 64).
    assert!(ok >= 52, "nut expert {ok}/64 is below the 80 % target");
}
