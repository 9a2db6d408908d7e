//! The twin's joint convention: every joint vector is in LEAP motor order (`leap_0` … `leap_15`, the
//! rig's), and each name moves the joint the LEAP Hand's motor of that id moves.

#![allow(clippy::unwrap_used)] // test helpers: a failed setup is a failed test

use fingereye_sense::wrench::WrenchModel;
use fingereye_sim::task::hand_action_names;
use fingereye_sim::{HandConfig, PlateSpring, Scene, SceneConfig, HAND_JOINTS};
use nalgebra::Vector3;

#[test]
fn joint_vectors_are_in_leap_motor_order() {
    for (i, name) in HAND_JOINTS.iter().enumerate() {
        assert_eq!(*name, format!("leap_{i}"));
    }
    // The tasks' 8-D hand action: the index's four motors, then the thumb's.
    assert_eq!(
        hand_action_names(),
        ["leap_0", "leap_1", "leap_2", "leap_3", "leap_12", "leap_13", "leap_14", "leap_15"]
    );
}

/// World displacement of the index plate when only joint `joint` of the hand moves by 0.3 rad.
fn index_plate_moves(scene: &Scene, joint: usize) -> Vector3<f64> {
    let mut state = scene.model.make_data();
    let plate = scene.plate("index").unwrap();
    scene.set_configuration(&mut state, &[0.0; 16], [0.0; 3]);
    let rest = plate.pose(&state).translation.vector;
    let mut q = [0.0; 16];
    q[joint] = 0.3;
    scene.set_configuration(&mut state, &q, [0.0; 3]);
    plate.pose(&state).translation.vector - rest
}

#[test]
fn each_index_joint_moves_the_finger_its_motor_id_names() {
    let spring = PlateSpring::from_model(&WrenchModel::reference()).unwrap();
    let scene = Scene::new(SceneConfig::new(HandConfig::new(spring))).unwrap();
    // The palm's +x runs toward the fingertips and its −z is the pad side (the hand hangs pads down).
    // leap_0, the MCP side joint, swings the straight finger sideways (palm y) and barely lifts it;
    // leap_1, the MCP flexion, curls it toward the pad side (−z).
    let side = index_plate_moves(&scene, 0);
    let flexion = index_plate_moves(&scene, 1);
    assert!(
        side.y.abs() > 5.0 * side.z.abs() && side.y.abs() > 0.01,
        "leap_0 moved the index plate by {side:?}"
    );
    assert!(
        -flexion.z > 5.0 * flexion.y.abs() && -flexion.z > 0.01,
        "leap_1 moved the index plate by {flexion:?}"
    );
    // The thumb's and the other fingers' motors leave the index alone.
    for joint in 4..16 {
        assert!(
            index_plate_moves(&scene, joint).norm() < 1e-12,
            "joint {joint}"
        );
    }
}
