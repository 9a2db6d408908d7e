//! The paper's two rejected alternatives against our pooled PnP on rendered plates with known ΔL: the
//! per-tag-averaged poses measure it, and pooling is the steadier (the paper's argument for it, as
//! numbers); the keyline-marker tracker follows a slow press but has no marker identity to fall back
//! on.

use fingereye_sense::wrench::simulate::{nearest_distance, nominal_pose};
use fingereye_sense::{
    AveragedTagPoses, CameraModel, Deformation, KeylineConfig, KeylineTracker, PlateEstimator,
    PlateSensor, SenseError, SensorConfig,
};
use fingereye_tags::render::{render_markers, render_plate, RenderOptions};
use fingereye_tags::{BoardLayout, MarkerLayout, TagFamily};
use image::GrayImage;
use nalgebra::{Isometry3, Vector3};

/// Both estimators on the built-in FingerEye plate and the simulated tip camera, and the reference
/// pose (the nearest distance at which every tag stays inside the image).
fn estimators() -> (Vec<Box<dyn PlateEstimator>>, nalgebra::Isometry3<f64>) {
    let camera = CameraModel::simulated_tip();
    let layout = BoardLayout::fingereye_default();
    let family = TagFamily::tag25h9();
    let press = Deformation {
        translation: Vector3::new(0.0, 0.0, -0.8e-3),
        rotation: Vector3::new(0.02, 0.0, 0.0),
    };
    let distance = nearest_distance(
        &camera,
        &layout,
        0.010,
        &[press.apply_to(&nalgebra::Isometry3::identity())],
    )
    .expect("a distance");
    let cfg = SensorConfig::default();
    let pooled = PlateSensor::new(camera.clone(), layout.clone(), family.clone(), cfg.clone())
        .expect("pooled sensor");
    let averaged = AveragedTagPoses::new(camera, layout, family, cfg).expect("averaged baseline");
    (
        vec![Box::new(pooled), Box::new(averaged)],
        nominal_pose(distance),
    )
}

fn render(reference: &nalgebra::Isometry3<f64>, dl: &Deformation, seed: u64) -> GrayImage {
    let layout = BoardLayout::fingereye_default();
    render_plate(
        &CameraModel::simulated_tip(),
        &dl.apply_to(reference),
        &layout,
        &TagFamily::tag25h9(),
        &RenderOptions {
            seed,
            ..RenderOptions::default()
        },
    )
    .expect("render")
}

#[test]
fn both_measure_a_known_press_and_pooling_is_steadier() {
    let (mut estimators, reference) = estimators();
    let tare: Vec<GrayImage> = (0..10)
        .map(|i| render(&reference, &Deformation::zero(), 100 + i))
        .collect();
    let press = Deformation {
        translation: Vector3::new(0.1e-3, -0.05e-3, -0.4e-3),
        rotation: Vector3::new(0.01, -0.005, 0.002),
    };
    let frames: Vec<GrayImage> = (0..20)
        .map(|i| render(&reference, &press, 200 + i))
        .collect();
    let mut rms = Vec::new();
    for est in &mut estimators {
        est.tare(&tare).expect("tare");
        let mut sq = (0.0, 0.0);
        for f in &frames {
            let d = est
                .measure(f)
                .expect("measure")
                .unwrap_or_else(|| panic!("{} lost a clean frame", est.name()));
            let (dt, dr) = d.distance(&press);
            sq.0 += dt * dt;
            sq.1 += dr * dr;
        }
        let n = frames.len() as f64;
        let (t, r) = ((sq.0 / n).sqrt(), (sq.1 / n).sqrt());
        println!(
            "{}: ΔL error RMS {:.2} µm, {:.3} mrad",
            est.name(),
            t * 1e6,
            r * 1e3
        );
        rms.push((t, r));
    }
    let (pooled, averaged) = (rms[0], rms[1]);
    // Both measure the press (0.4 mm, 10 mrad) to within a few per cent.
    assert!(pooled.0 < 2e-6 && pooled.1 < 0.2e-3, "pooled {pooled:?}");
    assert!(
        averaged.0 < 20e-6 && averaged.1 < 2e-3,
        "averaged {averaged:?}"
    );
    // Pooling all corners into one solve is the more precise: at least twice, in both parts.
    assert!(
        averaged.0 > 2.0 * pooled.0 && averaged.1 > 2.0 * pooled.1,
        "pooled {pooled:?}, averaged {averaged:?}"
    );
}

#[test]
fn a_frame_without_tags_gives_no_estimate_and_cannot_tare() {
    let (mut estimators, reference) = estimators();
    // A grey frame: no tag anywhere.
    let camera = CameraModel::simulated_tip();
    let blank = GrayImage::from_pixel(camera.width, camera.height, image::Luma([128]));
    for est in &mut estimators {
        match est.tare(std::slice::from_ref(&blank)) {
            Err(SenseError::EmptyTare { valid: 0, total: 1 }) => {}
            other => panic!("{}: tare on a blank frame gave {other:?}", est.name()),
        }
        let clean: Vec<GrayImage> = (0..3)
            .map(|i| render(&reference, &Deformation::zero(), i))
            .collect();
        est.tare(&clean).expect("tare");
        assert_eq!(
            est.measure(&blank).expect("measure"),
            None,
            "{}",
            est.name()
        );
    }
}

/// The keyline-marker tracker on the built-in marker plate at `reference`, and a renderer of it.
fn keyline(reference: &Isometry3<f64>) -> KeylineTracker {
    KeylineTracker::new(
        CameraModel::simulated_tip(),
        MarkerLayout::keyline_default(),
        KeylineConfig::default(),
        *reference,
    )
    .expect("keyline tracker")
}

fn render_markers_at(reference: &Isometry3<f64>, dl: &Deformation, seed: u64) -> GrayImage {
    render_markers(
        &CameraModel::simulated_tip(),
        &dl.apply_to(reference),
        &MarkerLayout::keyline_default(),
        &RenderOptions {
            seed,
            ..RenderOptions::default()
        },
    )
    .expect("render")
}

#[test]
fn keyline_markers_follow_a_slow_press_through_their_filter() {
    let (_, reference) = estimators();
    let mut tracker = keyline(&reference);
    let tare: Vec<GrayImage> = (0..10)
        .map(|i| render_markers_at(&reference, &Deformation::zero(), 100 + i))
        .collect();
    tracker.tare(&tare).expect("tare");
    // A press of 0.4 mm with shear and tilt, reached in 20 frames and then held for 20.
    let press = Deformation {
        translation: Vector3::new(0.1e-3, -0.05e-3, -0.4e-3),
        rotation: Vector3::new(0.01, -0.005, 0.002),
    };
    let mut held = (0.0, 0.0);
    for k in 0u32..40 {
        let s = (f64::from(k) / 20.0).min(1.0);
        let truth = Deformation {
            translation: press.translation * s,
            rotation: press.rotation * s,
        };
        let d = tracker
            .measure(&render_markers_at(&reference, &truth, 200 + u64::from(k)))
            .expect("measure")
            .unwrap_or_else(|| panic!("frame {k}: keyline lost a clean frame"));
        let (dt, dr) = d.distance(&truth);
        if k >= 30 {
            held.0 += dt * dt / 10.0;
            held.1 += dr * dr / 10.0;
        }
        // While the press moves, the filter lags: within 10 % of the 0.4 mm press at any frame.
        assert!(dt < 40e-6, "frame {k}: {dt:e} m off");
    }
    let (t, r) = (held.0.sqrt(), held.1.sqrt());
    println!(
        "keyline, held press: ΔL error RMS {:.2} µm, {:.3} mrad",
        t * 1e6,
        r * 1e3
    );
    // Held, the filter has settled: ΔL within about 1 % of the press and 5 % of the tilt (measured
    // 1.1 µm, 0.09 mrad).
    assert!(t < 5e-6 && r < 0.5e-3, "keyline {t:e} m, {r:e} rad");
}

#[test]
fn keyline_markers_have_no_identity_so_a_jump_of_one_pitch_is_read_as_no_motion() {
    let (mut tags, reference) = estimators();
    let mut tracker = keyline(&reference);
    let clean: Vec<GrayImage> = (0..3)
        .map(|i| render_markers_at(&reference, &Deformation::zero(), i))
        .collect();
    tracker.tare(&clean).expect("tare");
    // The plate slides by exactly one marker pitch (3.5 mm) between two frames: every marker now sits
    // where its neighbour was, and nearest-neighbour association takes it for that neighbour.
    let jump = Deformation {
        translation: Vector3::new(3.5e-3, 0.0, 0.0),
        rotation: Vector3::zeros(),
    };
    let d = tracker
        .measure(&render_markers_at(&reference, &jump, 9))
        .expect("measure")
        .expect("a pose from the aliased markers");
    assert!(
        d.translation.norm() < 0.1e-3,
        "keyline read the 3.5 mm jump as {:?}",
        d.translation
    );
    // The tag array is identified in every frame: the same jump is read as what it is.
    let pooled = &mut tags[0];
    let tag_frames: Vec<GrayImage> = (0..3)
        .map(|i| render(&reference, &Deformation::zero(), i))
        .collect();
    pooled.tare(&tag_frames).expect("tare");
    let d = pooled
        .measure(&render(&reference, &jump, 9))
        .expect("measure")
        .expect("a pose from the tags still in view");
    assert!(
        (d.translation - jump.translation).norm() < 5e-6,
        "pooled read the jump as {:?}",
        d.translation
    );
}

#[test]
fn keyline_markers_on_a_blank_frame_give_no_estimate() {
    let (_, reference) = estimators();
    let mut tracker = keyline(&reference);
    let camera = CameraModel::simulated_tip();
    let blank = GrayImage::from_pixel(camera.width, camera.height, image::Luma([128]));
    match tracker.tare(std::slice::from_ref(&blank)) {
        Err(SenseError::EmptyTare { valid: 0, total: 1 }) => {}
        other => panic!("tare on a blank frame gave {other:?}"),
    }
    let clean: Vec<GrayImage> = (0..3)
        .map(|i| render_markers_at(&reference, &Deformation::zero(), i))
        .collect();
    tracker.tare(&clean).expect("tare");
    assert_eq!(tracker.measure(&blank).expect("measure"), None);
    // A frame of the wrong size is an error, not a lost frame.
    let small = GrayImage::new(320, 240);
    assert!(matches!(
        tracker.measure(&small),
        Err(SenseError::ImageSize { got_w: 320, .. })
    ));
}
