//! The twin's FingerEye plates: a known static wrench settles at F/k on every axis, the model stands
//! still when nothing touches it, and a simulated calibration recovers the stiffness it was built from.

#![allow(clippy::unwrap_used)] // test helpers: a failed setup is a failed test

use fingereye_sense::wrench::{fit, Axis, CalibrationPair, FitOptions, WrenchModel};
use fingereye_sim::{HandConfig, PlateSpring, Scene, SceneConfig};

/// The hand with the reference plate, held open high above the table.
fn scene() -> (Scene, PlateSpring) {
    let spring = PlateSpring::from_model(&WrenchModel::reference()).unwrap();
    let scene = Scene::new(SceneConfig::new(HandConfig::new(spring.clone()))).unwrap();
    (scene, spring)
}

#[test]
fn static_wrench_settles_at_f_over_k_on_every_axis() {
    let (scene, spring) = scene();
    let mut state = scene.model.make_data();
    scene.set_configuration(&mut state, &[0.0; 16], [0.0; 3]);
    state.step(250);
    for plate in &scene.plates {
        for axis in 0..6 {
            let k = spring.stiffness[axis];
            // 0.3 mm or 0.03 rad of deflection, inside the joint ranges.
            let target = if axis < 3 { 0.3e-3 } else { 0.03 };
            let mut w = [0.0; 6];
            w[axis] = k * target;
            let rest = plate.deformation(&state).as_array();
            plate.hold_wrench(&mut state, &w, 400);
            let d = plate.deformation(&state).as_array();
            let moved = d[axis] - rest[axis];
            assert!(
                (moved / target - 1.0).abs() < 0.01,
                "{} axis {axis}: moved {moved:e}, F/k {target:e}",
                plate.module
            );
            state.step(400);
        }
    }
}

#[test]
fn unloaded_hand_and_plates_stay_still() {
    let (scene, _) = scene();
    let mut state = scene.model.make_data();
    scene.set_configuration(&mut state, &[0.0; 16], [0.0; 3]);
    state.step(500);
    let before: Vec<[f64; 6]> = scene
        .plates
        .iter()
        .map(|p| p.deformation(&state).as_array())
        .collect();
    let wrist0 = scene.plates[0].pose(&state).translation.vector;
    state.step(5000); // 10 s
    for (p, b) in scene.plates.iter().zip(&before) {
        let d = p.deformation(&state).as_array();
        for i in 0..3 {
            assert!(
                (d[i] - b[i]).abs() < 1e-6,
                "{} drifted {:?} → {:?}",
                p.module,
                b,
                d
            );
            assert!(
                d[i].abs() < 1e-5,
                "{} rests off its reference: {:?}",
                p.module,
                d
            );
        }
    }
    let drift = (scene.plates[0].pose(&state).translation.vector - wrist0).norm();
    assert!(drift < 1e-4, "the held hand drifted {drift} m in 10 s");
}

#[test]
fn simulated_calibration_recovers_the_plate_stiffness() {
    // Known wrenches on all six axes, one at a time (slow load cycles, sampled every 20 steps), the
    // ground-truth ΔL recorded, then the same fit as `fingereye calibrate fit`.
    let (scene, spring) = scene();
    let plate = scene.plate("index").unwrap().clone();
    let mut state = scene.model.make_data();
    scene.set_configuration(&mut state, &[0.0; 16], [0.0; 3]);
    state.step(250);
    let rest = plate.deformation(&state).as_array();
    let per_axis = 200;
    let mut pairs = Vec::new();
    for (a, axis) in Axis::ALL.iter().enumerate() {
        let full = spring.stiffness[a] * if a < 3 { 0.5e-3 } else { 0.05 };
        for i in 0..per_axis {
            let s = (i + 1) as f64 / per_axis as f64;
            let mut w = [0.0; 6];
            w[a] = full * (2.0 * std::f64::consts::PI * s).sin();
            plate.hold_wrench(&mut state, &w, 20);
            let d = plate.deformation(&state).as_array();
            pairs.push(CalibrationPair {
                axis: *axis,
                deformation: std::array::from_fn(|j| d[j] - rest[j]),
                wrench: w,
                line: 0,
            });
        }
    }
    assert!(pairs.len() >= 1000);
    let cal = fit(&pairs, &FitOptions::default()).unwrap();
    for (c, s) in cal.stats.iter().enumerate() {
        assert!(s.r2_test >= 0.999, "{}: R² {}", s.name, s.r2_test);
        let rel = cal.model.k[(c, c)] / spring.stiffness[c] - 1.0;
        assert!(
            rel.abs() < 0.02,
            "{}: K {} vs {}",
            s.name,
            cal.model.k[(c, c)],
            spring.stiffness[c]
        );
    }
}
