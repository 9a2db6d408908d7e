//! Tactile maps of the W+T baseline against a box placed at a known distance or penetration.

use fingereye_sense::wrench::WrenchModel;
use fingereye_sim::tactile::{TactileMap, TactileSensor, COLS, RANGE, ROWS};
use fingereye_sim::{HandConfig, PlateSpring, Scene, SceneConfig};
use nalgebra::{UnitQuaternion, Vector3};

/// A scene with a 16 × 16 mm box whose face sits `offset` outside the index plate's contact face
/// (negative: pressed into it), at the reference configuration.
fn scene_with_box(offset: f64) -> (Scene, fingereye_sim::State) {
    let hand =
        || HandConfig::new(PlateSpring::from_model(&WrenchModel::reference()).expect("plate"));
    let probe = Scene::new(SceneConfig::new(hand())).expect("scene");
    let mut st = probe.model.make_data();
    st.forward();
    let plate = probe
        .plates
        .iter()
        .find(|p| p.module == "index")
        .expect("index");
    let (c, n) = plate.face(&st);
    let h = 0.005;
    let centre = c + n * (offset + h);
    let q = UnitQuaternion::rotation_between(&Vector3::z(), &n).expect("rotation");
    let mut cfg = SceneConfig::new(hand());
    cfg.world = format!(
        r#"<geom name="press_box" type="box" size="0.008 0.008 {h}" pos="{} {} {}" quat="{} {} {} {}" contype="1" conaffinity="1"/>"#,
        centre.x, centre.y, centre.z, q.w, q.i, q.j, q.k
    );
    let scene = Scene::new(cfg).expect("scene with box");
    let mut state = scene.model.make_data();
    state.forward();
    (scene, state)
}

fn maps(scene: &Scene, state: &fingereye_sim::State) -> Vec<TactileMap> {
    let mut sensor = TactileSensor::new(scene, &["index", "thumb"]).expect("tactile");
    let mut out = Vec::new();
    sensor.measure(scene, state, &mut out);
    out
}

#[test]
fn maps_are_silent_before_contact() {
    let (scene, state) = scene_with_box(2e-3);
    for m in maps(&scene, &state) {
        assert_eq!(m.max(), 0.0, "{}: max {}", m.module, m.max());
    }
}

#[test]
fn a_flat_press_fills_a_patch_as_deep_as_the_penetration() {
    let penetration = 0.4e-3;
    let (scene, state) = scene_with_box(-penetration);
    let m = &maps(&scene, &state)[0];
    assert_eq!(m.module, "index");
    let (c, n) = scene.plates[0].face(&state);
    let plate = &scene.plates[0];
    // Classify cells by their in-plane distance from the box's footprint (16 × 16 mm about the face
    // centre, measured in the face plane).
    let pose = plate.pose(&state);
    let (u, v) = (pose.rotation * Vector3::y(), pose.rotation * Vector3::z());
    let (mut inside, mut outside, mut worst_inside, mut worst_outside) = (0, 0, 0f64, 0f64);
    for row in 0..ROWS {
        for col in 0..COLS {
            let p = TactileSensor::cell_point(&scene, &state, 0, row, col);
            let rel = p - c;
            assert!(rel.dot(&n).abs() < 1e-9, "cells lie in the face plane");
            let (a, b) = (rel.dot(&u).abs(), rel.dot(&v).abs());
            let cell = f64::from(m.cells[row * COLS + col]);
            if a < 0.0075 && b < 0.0075 {
                inside += 1;
                worst_inside = worst_inside.max((cell - RANGE - penetration).abs());
            } else if a > 0.0095 || b > 0.0095 {
                outside += 1;
                worst_outside = worst_outside.max(cell);
            }
        }
    }
    println!(
        "flat press {:.2} mm: {inside} patch cells within {:.4} mm of 1 mm + penetration, {outside} far cells ≤ {:.4} mm",
        penetration * 1e3,
        worst_inside * 1e3,
        worst_outside * 1e3
    );
    assert!(inside > 500, "{inside} patch cells");
    assert!(
        worst_inside < 0.05e-3,
        "patch depth off by {worst_inside} m"
    );
    assert_eq!(worst_outside, 0.0, "far cells must be silent");
}
