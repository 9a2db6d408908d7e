//! The per-tag-averaged baseline against our pooled PnP on rendered plates with known ΔL: both
//! measure it, and pooling is the steadier one (the paper's argument for it, as numbers).

use fingereye_sense::wrench::simulate::{nearest_distance, nominal_pose};
use fingereye_sense::{
    AveragedTagPoses, CameraModel, Deformation, PlateEstimator, PlateSensor, SenseError,
    SensorConfig,
};
use fingereye_tags::render::{render_plate, RenderOptions};
use fingereye_tags::{BoardLayout, TagFamily};
use image::GrayImage;
use nalgebra::Vector3;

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
