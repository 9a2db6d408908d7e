//! Parallel rollouts are deterministic: the same seed gives the same episodes whatever the number of
//! worker threads, and a different seed gives different draws.

#![allow(clippy::unwrap_used)] // test helpers: a failed setup is a failed test

use fingereye_sense::wrench::WrenchModel;
use fingereye_sim::{build_scene, rollout_expert, tasks, HandConfig, PlateSpring};

#[test]
fn rollouts_do_not_depend_on_the_thread_count() {
    let task = tasks::by_name("coin").unwrap();
    let hand = HandConfig::new(PlateSpring::from_model(&WrenchModel::reference()).unwrap());
    let scene = build_scene(task.as_ref(), hand).unwrap();
    let run = |threads: usize, seed: u64| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| rollout_expert(task.as_ref(), &scene, 4, seed, true, &|_| {}).unwrap())
    };
    let one = run(1, 5);
    let two = run(2, 5);
    assert_eq!(one, two);
    assert!(one.iter().enumerate().all(|(i, r)| r.index == i));
    let other = run(2, 6);
    assert_ne!(one[0].episode.params, other[0].episode.params);
}
