//! The twin's FingerEye plates: a known static wrench settles at K⁻¹F in every component, the model stands
//! still when nothing touches it, and a simulated calibration recovers the stiffness it was built from.

#![allow(clippy::unwrap_used)] // test helpers: a failed setup is a failed test

use fingereye_sense::wrench::{fit, Axis, CalibrationPair, FitOptions, WrenchModel};
use fingereye_sim::{HandConfig, PlateSpring, Scene, SceneConfig};
use nalgebra::Vector6;

/// The hand with the reference plate, held open high above the table.
fn scene() -> (Scene, PlateSpring) {
    let spring = PlateSpring::from_model(&WrenchModel::reference()).unwrap();
    let scene = Scene::new(SceneConfig::new(HandConfig::new(spring.clone()))).unwrap();
    (scene, spring)
}

/// A plate's settled ΔL against its rest under a bench load: the wrench `w` held in the plate's rest
/// frame on its holder (the finger's small give under the load turns it; the plate's own turning
/// does not, which would add a second-order follower term).
fn settled_response(
    scene: &Scene,
    state: &mut fingereye_sim::State,
    plate: usize,
    w: &[f64; 6],
) -> Vector6<f64> {
    let plate = &scene.plates[plate];
    let rest = plate.deformation(state).as_array();
    for _ in 0..600 {
        plate.apply_wrench_at_rest(state, w);
        state.step(1);
    }
    let d = plate.deformation(state).as_array();
    plate.apply_wrench(state, &[0.0; 6]);
    state.step(600);
    Vector6::from_fn(|i, _| d[i] - rest[i])
}

#[test]
fn static_wrench_settles_at_k_inverse_f_in_every_component() {
    // Coupled (K whole, the default) and diagonal-only plates, every plate, a load on each axis alone:
    // ΔL = K⁻¹F component by component, the coupled ones included (a shear force tilts the plate).
    for coupled in [true, false] {
        let mut spring = PlateSpring::from_model(&WrenchModel::reference()).unwrap();
        spring.coupled = coupled;
        let compliance = spring.applied_stiffness().try_inverse().unwrap();
        let scene = Scene::new(SceneConfig::new(HandConfig::new(spring.clone()))).unwrap();
        let mut state = scene.model.make_data();
        scene.set_configuration(&mut state, &[0.0; 16], [0.0; 3]);
        state.step(250);
        for plate in 0..scene.plates.len() {
            for axis in 0..6 {
                // 0.05 mm or 5 mrad along the loaded axis alone: small, so that the second-order
                // terms (the hinge chain's angles are a rotation vector only to first order: two
                // tilts make a twist of half their product) stay well inside the tolerance.
                let mut w = [0.0; 6];
                w[axis] = spring.k[(axis, axis)] * if axis < 3 { 5e-5 } else { 5e-3 };
                let expected = compliance * Vector6::from_column_slice(&w);
                let moved = settled_response(&scene, &mut state, plate, &w);
                for (group, unit) in [(0..3, "m"), (3..6, "rad")] {
                    let scale = expected.rows(group.start, 3).amax();
                    for i in group {
                        // 1 % of each component, or where K⁻¹F is zero or nearly so, 0.1 % of the
                        // largest in its group (metres or radians; rounding where all are zero).
                        let tolerance = (0.01 * expected[i].abs()).max(1e-3 * scale).max(1e-12);
                        assert!(
                            (moved[i] - expected[i]).abs() <= tolerance,
                            "coupled {coupled}, {} load on axis {axis}: ΔL[{i}] {:.4e} {unit}, \
                             K⁻¹F {:.4e} (tolerance {tolerance:.1e})",
                            scene.plates[plate].module,
                            moved[i],
                            expected[i]
                        );
                    }
                }
            }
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
        let full = spring.k[(a, a)] * if a < 3 { 0.5e-3 } else { 0.05 };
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
    for s in &cal.stats {
        assert!(s.r2_test >= 0.999, "{}: R² {}", s.name, s.r2_test);
    }
    // The whole K comes back, its coupled terms included, each entry within 2 % of the geometric
    // mean of its row's and column's own stiffness (the scale a coupling is measured against).
    for r in 0..6 {
        for c in 0..6 {
            let scale = (spring.k[(r, r)] * spring.k[(c, c)]).sqrt();
            let error = (cal.model.k[(r, c)] - spring.k[(r, c)]) / scale;
            assert!(
                error.abs() < 0.02,
                "K[{r}][{c}]: fitted {:.4e}, built with {:.4e}",
                cal.model.k[(r, c)],
                spring.k[(r, c)]
            );
        }
    }
}
