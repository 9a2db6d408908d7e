//! The peg-in-hole pushing task: the success test on hand-built states, a still scene, seeded
//! determinism, and the scripted expert's success rate.

#![allow(clippy::unwrap_used)] // test helpers: a failed setup is a failed test

use fingereye_sense::wrench::WrenchModel;
use fingereye_sim::tasks::peg::PegTask;
use fingereye_sim::{
    build_scene, rollout_expert, run_episode, wilson_ci95, Episode, HandConfig, PlateSpring, Scene,
    State, Task,
};
use nalgebra::UnitQuaternion;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn scene(task: &PegTask) -> Scene {
    let spring = PlateSpring::from_model(&WrenchModel::reference()).unwrap();
    build_scene(task, HandConfig::new(spring)).unwrap()
}

fn reset(task: &PegTask, scene: &Scene, st: &mut State, seed: u64, randomize: bool) -> Episode {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    task.reset(scene, st, &mut rng, randomize).unwrap()
}

/// Puts the cylinder at `pos` (world) tilted by `tilt` about world x, and recomputes.
fn place(scene: &Scene, st: &mut State, pos: [f64; 3], tilt: f64) {
    let adr = scene.model.joint_qpos("peg_free").unwrap();
    let q = UnitQuaternion::from_euler_angles(tilt, 0.0, 0.3);
    let v = st.qpos_mut();
    v[adr..adr + 3].copy_from_slice(&pos);
    v[adr + 3..adr + 7].copy_from_slice(&[q.w, q.i, q.j, q.k]);
    st.forward();
}

fn peg_pos(scene: &Scene, st: &State) -> [f64; 3] {
    let adr = scene.model.joint_qpos("peg_free").unwrap();
    [st.qpos()[adr], st.qpos()[adr + 1], st.qpos()[adr + 2]]
}

#[test]
fn success_test_on_hand_built_states() {
    let task = PegTask::default();
    let scene = scene(&task);
    let mut st = scene.model.make_data();
    let ep = reset(&task, &scene, &mut st, 1, false);
    let [hx, hy] = task.hole_xy;
    let z = task.seated_z();
    let cases = [
        ("seated", [hx, hy, z], 0.0, true),
        ("0.7 mm off in x", [hx + 0.0007, hy, z], 0.0, true),
        ("0.9 mm off in x", [hx + 0.0009, hy, z], 0.0, false),
        ("0.9 mm off in y", [hx, hy - 0.0009, z], 0.0, false),
        ("0.25 mm high", [hx, hy, z + 0.00025], 0.0, true),
        ("0.33 mm high", [hx, hy, z + 0.00033], 0.0, false),
        ("0.33 mm low", [hx, hy, z - 0.00033], 0.0, false),
        ("tilted 4°", [hx, hy, z], 4f64.to_radians(), true),
        ("tilted 6°", [hx, hy, z], 6f64.to_radians(), false),
        (
            "on the plate at the start",
            [hx - 0.03, hy, task.plate_thickness + z],
            0.0,
            false,
        ),
        (
            "over the hole, on the plate",
            [hx, hy, task.plate_thickness + z],
            0.0,
            false,
        ),
    ];
    for (name, pos, tilt, want) in cases {
        place(&scene, &mut st, pos, tilt);
        let e = task.evaluate(&scene, &st, &ep);
        assert_eq!(e.success, want, "{name}: {e:?}");
        assert!((0.0..=1.0).contains(&e.progress), "{name}: {e:?}");
        assert_eq!(e.progress == 1.0, want, "{name}: progress {e:?}");
    }
}

#[test]
fn scene_stays_still_without_action() {
    let task = PegTask::default();
    let scene = scene(&task);
    let mut st = scene.model.make_data();
    for seed in [3, 4] {
        reset(&task, &scene, &mut st, seed, true);
        let p0 = peg_pos(&scene, &st);
        let hand0 = scene.plate("thumb").unwrap().pose(&st).translation.vector;
        st.step(5000); // 10 s
        let p1 = peg_pos(&scene, &st);
        let drift =
            ((p1[0] - p0[0]).powi(2) + (p1[1] - p0[1]).powi(2) + (p1[2] - p0[2]).powi(2)).sqrt();
        assert!(
            drift < 1e-4,
            "seed {seed}: the cylinder drifted {drift} m in 10 s"
        );
        let hand1 = scene.plate("thumb").unwrap().pose(&st).translation.vector;
        assert!(
            (hand1 - hand0).norm() < 1e-4,
            "seed {seed}: the hand drifted"
        );
        // Resting on the plate, not sunk into it.
        let rest = task.plate_thickness + task.seated_z();
        assert!(
            (p1[2] - rest).abs() < 1e-4,
            "seed {seed}: rests at z {} (ideal {rest})",
            p1[2]
        );
    }
}

#[test]
fn same_seed_gives_identical_episodes() {
    let task = PegTask::default();
    let scene = scene(&task);
    let mut st = scene.model.make_data();
    let a = run_episode(&task, &scene, &mut st, None, 11, 0, true).unwrap();
    let qa: Vec<u64> = st.qpos().iter().map(|v| v.to_bits()).collect();
    let b = run_episode(&task, &scene, &mut st, None, 11, 0, true).unwrap();
    let qb: Vec<u64> = st.qpos().iter().map(|v| v.to_bits()).collect();
    assert_eq!(a, b);
    assert_eq!(qa, qb);
    let c = run_episode(&task, &scene, &mut st, None, 12, 0, true).unwrap();
    assert_ne!(a.episode.params, c.episode.params);
}

#[test]
fn expert_success_rate_over_64_episodes() {
    let task = PegTask::default();
    let scene = scene(&task);
    let t0 = std::time::Instant::now();
    let r = rollout_expert(&task, &scene, 64, 2024, true, &|_| {}).unwrap();
    let ok = r.iter().filter(|e| e.success).count();
    let (lo, hi) = wilson_ci95(ok, r.len());
    for side in [-1.0, 1.0] {
        let s: Vec<_> = r.iter().filter(|e| e.episode.params[2] == side).collect();
        println!(
            "side {side:+}: {} / {}",
            s.iter().filter(|e| e.success).count(),
            s.len()
        );
    }
    println!(
        "peg expert: {ok} / {} = {:.3} (Wilson 95 % [{lo:.3}, {hi:.3}]) in {:?}",
        r.len(),
        ok as f64 / r.len() as f64,
        t0.elapsed()
    );
    // The target: ≥ 90 % with a 95 % interval whose lower end is ≥ 0.80, so that 200 demonstrations
    // are affordable. 58 of 64 is the least that meets both (0.906, Wilson lower end 0.81); the expert
    // measures 61 of 64 on this seed (63 before the plate tilts got their true inertia; `sim run`
    // seeds 0 and 1: 62 and 64), so the floor leaves three episodes of margin.
    assert!(
        ok >= 58 && lo >= 0.80,
        "peg expert {ok}/64 (Wilson lower end {lo:.3}) is below the 90 % target"
    );
}
