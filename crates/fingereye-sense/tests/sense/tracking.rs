//! Detection, tracking and pooled pose on rendered plates at known poses.

use fingereye_sense::{CameraModel, PlateSensor, SensorConfig, TareReference, TrackMode};
use fingereye_tags::{
    render::{project_corners, render_plate, Occluder, RenderOptions},
    BoardLayout, Detector, DetectorConfig, TagFamily,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector2, Vector3};

fn camera() -> CameraModel {
    CameraModel::simulated_tip()
}

/// The shared data set's board (4×4 cluster at 2.4 mm pitch + 19 tags on a 9 mm ring, tangential).
fn ring_layout() -> BoardLayout {
    let mut text = String::from("family = \"tag25h9\"\ntag_size_mm = 2.0\n");
    let mut id = 0;
    for r in 0..4 {
        for c in 0..4 {
            text += &format!(
                "[[tags]]\nid = {id}\nx_mm = {}\ny_mm = {}\ntheta_rad = 0.0\n",
                -3.6 + 2.4 * c as f64,
                -3.6 + 2.4 * r as f64
            );
            id += 1;
        }
    }
    for k in 0..19 {
        let a = 2.0 * std::f64::consts::PI * k as f64 / 19.0;
        text += &format!(
            "[[tags]]\nid = {id}\nx_mm = {}\ny_mm = {}\ntheta_rad = {a}\n",
            9.0 * a.cos(),
            9.0 * a.sin()
        );
        id += 1;
    }
    BoardLayout::from_toml_str(&text).expect("ring layout")
}

/// The simulated tip camera, the ring board, tag25h9 and a default sensor on them.
fn ring_sensor() -> (CameraModel, BoardLayout, TagFamily, PlateSensor) {
    let cam = camera();
    let layout = ring_layout();
    let family = TagFamily::tag25h9();
    let sensor = PlateSensor::new(
        cam.clone(),
        layout.clone(),
        family.clone(),
        SensorConfig::default(),
    )
    .expect("a default sensor on the ring board");
    (cam, layout, family, sensor)
}

fn pose(rx: f64, ry: f64, rz: f64, t: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_scaled_axis(Vector3::new(rx, ry, rz)),
    )
}

fn opts(seed: u64) -> RenderOptions {
    RenderOptions {
        seed,
        ..RenderOptions::default()
    }
}

fn max_corner_error(
    found: &[(u32, [Vector2<f64>; 4])],
    truth: &[(u32, [Vector2<f64>; 4], bool)],
) -> (usize, f64, f64) {
    let mut worst: f64 = 0.0;
    let mut ss = 0.0;
    let mut n = 0;
    for (id, c) in found {
        let Some((_, t, _)) = truth.iter().find(|(tid, _, _)| tid == id) else {
            panic!("tag {id} is not in the layout")
        };
        for k in 0..4 {
            let e = (c[k] - t[k]).norm();
            worst = worst.max(e);
            ss += e * e;
            n += 1;
        }
    }
    (found.len(), worst, (ss / n.max(1) as f64).sqrt())
}

#[test]
fn detector_finds_every_tag_in_every_orientation_with_ordered_corners() {
    let cam = camera();
    let layout = ring_layout();
    let family = TagFamily::tag25h9();
    let mut det = Detector::new(family.clone(), DetectorConfig::default()).unwrap();
    // In-plane rotations covering all four quadrants exercise every decoded rotation.
    for (i, rz) in [0.0, 0.9, 1.7, 2.6, -2.2, -0.8].into_iter().enumerate() {
        let p = pose(0.05, -0.04, rz, [0.2e-3, -0.3e-3, 10e-3]);
        let img = render_plate(&cam, &p, &layout, &family, &opts(i as u64)).unwrap();
        let truth = project_corners(&cam, &p, &layout);
        let mut out = Vec::new();
        det.detect(&img, Some(&cam), &mut out);
        let found: Vec<_> = out.iter().map(|d| (d.id, d.corners)).collect();
        let visible = truth.iter().filter(|t| t.2).count();
        let (n, worst, rms) = max_corner_error(&found, &truth);
        assert_eq!(n, visible, "rz {rz}: found {n} of {visible}");
        assert!(worst < 1.0, "rz {rz}: worst corner error {worst} px");
        assert!(rms < 0.3, "rz {rz}: corner RMS {rms} px");
    }
}

#[test]
fn tracker_follows_synthetic_motion_with_subpixel_corners() {
    let (cam, layout, family, mut sensor) = ring_sensor();
    let mut tracked = 0;
    for f in 0..12 {
        let s = f as f64 / 11.0;
        // Moves up to 0.5 mm and 3° between the ends: about 1.5 px per frame at the ring.
        let p = pose(
            0.03 * s,
            -0.02 * s,
            0.05 * s,
            [0.5e-3 * s, -0.3e-3 * s, 10e-3 - 0.4e-3 * s],
        );
        let img = render_plate(&cam, &p, &layout, &family, &opts(100 + f)).unwrap();
        let truth = project_corners(&cam, &p, &layout);
        let rep = sensor.process(&img).unwrap();
        if f > 0 {
            assert_eq!(rep.mode, TrackMode::Track, "frame {f} lost tracking");
            tracked += 1;
        }
        assert!(rep.valid, "frame {f}: {:?}", rep.invalid_reason);
        let found: Vec<_> = rep.tags.iter().map(|t| (t.id, t.corners)).collect();
        let (n, worst, rms) = max_corner_error(&found, &truth);
        assert_eq!(n, truth.iter().filter(|t| t.2).count(), "frame {f}");
        assert!(
            worst < 0.4 && rms < 0.12,
            "frame {f}: worst {worst} px, RMS {rms} px"
        );
        let est = rep.pose.as_ref().unwrap().camera_from_plate;
        let dt = (est.translation.vector - p.translation.vector).norm();
        let dr = (est.rotation.inverse() * p.rotation).angle();
        assert!(
            dt < 5e-6 && dr < 0.5e-3,
            "frame {f}: pose error {dt} m, {dr} rad"
        );
    }
    assert_eq!(tracked, 11);
}

#[test]
fn partly_hidden_tags_are_kept_and_a_lost_track_reacquires() {
    let (cam, layout, family, mut sensor) = ring_sensor();
    let p = pose(0.02, 0.01, 0.1, [0.0, 0.0, 10e-3]);
    let clean = render_plate(&cam, &p, &layout, &family, &opts(7)).unwrap();
    assert!(sensor.process(&clean).unwrap().valid);
    // A small dark blob over one corner region of tag 16 (the ring tag at +x): most of its edges remain.
    let truth = project_corners(&cam, &p, &layout);
    let t16 = truth.iter().find(|t| t.0 == 16).unwrap().1;
    let blob_at = t16[1] * 0.85 + t16[0] * 0.15;
    let mut o = opts(8);
    o.occluders = vec![Occluder {
        center_px: blob_at,
        radii_px: Vector2::new(3.5, 3.5),
        angle_rad: 0.0,
        level_dn: 20.0,
        softness_px: 1.0,
    }];
    let hidden = render_plate(&cam, &p, &layout, &family, &o).unwrap();
    let rep = sensor.process(&hidden).unwrap();
    assert_eq!(rep.mode, TrackMode::Track);
    let tag = rep
        .tags
        .iter()
        .find(|t| t.id == 16)
        .expect("tag 16 kept with part of its border hidden");
    for k in 0..4 {
        assert!(
            (tag.corners[k] - t16[k]).norm() < 0.5,
            "corner {k}: {:?} vs {:?}",
            tag.corners[k],
            t16[k]
        );
    }
    // A jump far beyond the tracker's search: tracking fails, the frame is re-acquired.
    let far = pose(-0.05, 0.04, 0.6, [1.0e-3, 0.8e-3, 10.5e-3]);
    let img = render_plate(&cam, &far, &layout, &family, &opts(9)).unwrap();
    let rep = sensor.process(&img).unwrap();
    assert_eq!(rep.mode, TrackMode::Acquire);
    assert!(rep.valid);
    let est = rep.pose.as_ref().unwrap().camera_from_plate;
    assert!((est.translation.vector - far.translation.vector).norm() < 10e-6);
}

#[test]
fn deformation_against_a_tare_recovers_a_known_press() {
    let (cam, layout, family, mut sensor) = ring_sensor();
    let reference = pose(0.03, -0.02, 0.05, [0.1e-3, 0.2e-3, 10e-3]);
    let mut poses = Vec::new();
    for k in 0..5 {
        let img = render_plate(&cam, &reference, &layout, &family, &opts(200 + k)).unwrap();
        let rep = sensor.process(&img).unwrap();
        poses.push(rep.pose.as_ref().unwrap().camera_from_plate);
    }
    sensor.set_reference(TareReference::from_poses(&poses).unwrap());
    // Press 0.3 mm along the plate normal (toward the camera) with a 5 mrad tilt about the plate x axis.
    let press = Isometry3::from_parts(
        Translation3::new(20e-6, 0.0, -0.3e-3),
        UnitQuaternion::from_scaled_axis(Vector3::new(5e-3, 0.0, 0.0)),
    );
    let pressed = reference * press;
    let img = render_plate(&cam, &pressed, &layout, &family, &opts(300)).unwrap();
    let rep = sensor.process(&img).unwrap();
    let d = rep.deformation.expect("deformation with a reference set");
    assert!(
        (d.press_depth() - 0.3e-3).abs() < 3e-6,
        "press depth {} m",
        d.press_depth()
    );
    assert!(
        (d.translation.x - 20e-6).abs() < 3e-6,
        "shear {} m",
        d.translation.x
    );
    assert!(
        (d.rotation.x - 5e-3).abs() < 0.3e-3,
        "tilt {} rad",
        d.rotation.x
    );
}

/// `PlateSensor::tare` (what the CLI session and the Python bindings call): frames without a plate are
/// left out, the reference is the rendered rest pose, and a tare over nothing keeps the old reference.
#[test]
fn tare_over_frames_skips_invalid_ones_and_sets_the_rest_pose() {
    let (cam, layout, family, mut sensor) = ring_sensor();
    let rest = pose(-0.02, 0.04, 0.1, [-0.2e-3, 0.1e-3, 10e-3]);
    let blank = image::GrayImage::from_pixel(cam.width, cam.height, image::Luma([128]));
    let mut frames = vec![blank.clone()];
    for k in 0..4 {
        frames.push(render_plate(&cam, &rest, &layout, &family, &opts(400 + k)).unwrap());
    }
    frames.push(blank.clone());
    let reference = sensor.tare(&frames).unwrap().clone();
    assert_eq!(reference.frames, 4, "the two blank frames are left out");
    let dt = (reference.camera_from_plate.translation.vector - rest.translation.vector).norm();
    let dr = (reference.camera_from_plate.rotation.inverse() * rest.rotation).angle();
    assert!(dt < 5e-6, "reference {dt} m from the rendered rest pose");
    assert!(dr < 1e-3, "reference {dr} rad from the rendered rest pose");
    // Tracking starts afresh after the tare, and ΔL of the rest pose is about zero.
    let rep = sensor.process(&frames[1]).unwrap();
    assert_eq!(rep.mode, TrackMode::Acquire);
    assert!(rep.deformation.expect("tared").press_depth().abs() < 3e-6);

    let err = sensor.tare(&[blank.clone(), blank]).unwrap_err();
    assert!(
        matches!(
            err,
            fingereye_sense::SenseError::EmptyTare { valid: 0, total: 2 }
        ),
        "{err}"
    );
    assert_eq!(
        sensor.reference(),
        Some(&reference),
        "the old reference stays"
    );
}

/// Over-exposure clips the white quiet zones at 255 and pulls every edge toward the dark side; the
/// per-tag size correction against the board pose takes that shrinkage out again.
#[test]
fn saturated_frames_keep_their_corners_with_the_size_correction() {
    let cam = camera();
    let layout = ring_layout();
    let family = TagFamily::tag25h9();
    let p = pose(0.04, -0.03, 0.2, [0.2e-3, 0.1e-3, 10e-3]);
    let mut o = opts(11);
    o.gain = 1.8;
    let img = render_plate(&cam, &p, &layout, &family, &o).unwrap();
    let truth = project_corners(&cam, &p, &layout);
    let rms_with = |size_correction: bool| {
        let mut cfg = SensorConfig::default();
        cfg.tracker.size_correction = size_correction;
        let mut sensor =
            PlateSensor::new(cam.clone(), layout.clone(), family.clone(), cfg).unwrap();
        let rep = sensor.process(&img).unwrap();
        assert!(rep.valid);
        let found: Vec<_> = rep.tags.iter().map(|t| (t.id, t.corners)).collect();
        max_corner_error(&found, &truth).2
    };
    let (off, on) = (rms_with(false), rms_with(true));
    eprintln!(
        "saturated render: corner RMS {off:.3} px without, {on:.3} px with the size correction"
    );
    assert!(
        off > 0.2,
        "the clipped render should bias the edges (RMS {off:.3} px without correction)"
    );
    assert!(
        on < 0.6 * off && on < 0.15,
        "corner RMS {on:.3} px with the correction, {off:.3} px without"
    );
}

mod property {
    //! Valid means accurate: whatever random contact blobs, glare and noise do to a frame, a pose the
    //! pipeline flags valid is close to the truth, and nothing panics.
    use super::*;
    use fingereye_tags::render::Glare;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 12, failure_persistence: None, ..ProptestConfig::default() })]
        #[test]
        fn valid_poses_are_accurate_under_random_damage(
            seed in any::<u64>(),
            blobs in prop::collection::vec((40.0f64..600.0, 40.0f64..440.0, 3.0f64..60.0, 0.0f64..255.0), 0..5),
            glare in prop::option::of((100.0f64..540.0, 80.0f64..400.0, 10.0f64..80.0, 20.0f64..200.0)),
            noise in 0.5f64..8.0,
            tilt in -0.1f64..0.1,
        ) {
            let cam = camera();
            let layout = ring_layout();
            let family = TagFamily::tag25h9();
            let mut sensor = PlateSensor::new(cam.clone(), layout.clone(), family.clone(), SensorConfig::default()).unwrap();
            let truth = pose(tilt, -0.5 * tilt, 2.0 * tilt, [0.3e-3, -0.2e-3, 10e-3]);
            // A clean frame to lock, then the damaged one tracked from it.
            let clean = render_plate(&cam, &truth, &layout, &family, &opts(seed)).unwrap();
            prop_assert!(sensor.process(&clean).unwrap().valid);
            let mut o = opts(seed.wrapping_add(1));
            o.read_noise_dn = noise;
            o.occluders = blobs.iter().map(|&(x, y, r, level)| Occluder {
                center_px: Vector2::new(x, y), radii_px: Vector2::new(r, 0.7 * r), angle_rad: 0.3, level_dn: level, softness_px: 1.5,
            }).collect();
            o.glare = glare.into_iter().map(|(x, y, s, a)| Glare { center_px: Vector2::new(x, y), sigma_px: s, amplitude_dn: a }).collect();
            let damaged = render_plate(&cam, &truth, &layout, &family, &o).unwrap();
            for _ in 0..2 {
                let rep = sensor.process(&damaged).unwrap();
                if rep.valid {
                    let est = rep.pose.as_ref().unwrap().camera_from_plate;
                    let dt = (est.translation.vector - truth.translation.vector).norm();
                    let dr = (est.rotation.inverse() * truth.rotation).angle();
                    prop_assert!(dt < 30e-6 && dr < 3e-3, "valid pose off by {:.1} µm / {:.2} mrad with {} tags", dt * 1e6, dr * 1e3, rep.tags.len());
                }
            }
        }
    }
}

/// Regression: a static plate tracked for many frames must stay put. With a constant-velocity
/// prediction, the corner samples' slight pull toward their prediction fed back through the
/// extrapolation and the pose ran away in z after ~30 identical frames.
#[test]
fn a_static_plate_stays_locked_for_hundreds_of_frames() {
    let cam = camera();
    let layout = ring_layout();
    let family = TagFamily::tag25h9();
    let p = pose(0.03, -0.02, 0.1, [0.2e-3, -0.1e-3, 10e-3]);
    let img = render_plate(&cam, &p, &layout, &family, &opts(21)).unwrap();
    let mut sensor = PlateSensor::new(cam, layout, family, SensorConfig::default()).unwrap();
    let first = sensor
        .process(&img)
        .unwrap()
        .pose
        .as_ref()
        .unwrap()
        .camera_from_plate;
    for f in 0..300 {
        let rep = sensor.process(&img).unwrap();
        assert_eq!(rep.mode, TrackMode::Track, "frame {f} lost the track");
        let est = rep.pose.as_ref().unwrap().camera_from_plate;
        let drift = (est.translation.vector - first.translation.vector).norm();
        assert!(drift < 1e-6, "frame {f}: drifted {:.2} µm", drift * 1e6);
    }
}

/// A slow press (a fifth of a pixel per frame at the ring) is tracked in a single pass per frame: the
/// estimate must not lag behind it. Lag is measured against the same frames acquired from scratch
/// (same image noise, no prior).
#[test]
fn a_slow_press_is_followed_without_lag() {
    let cam = camera();
    let layout = ring_layout();
    let family = TagFamily::tag25h9();
    let reference = pose(0.03, -0.02, 0.1, [0.2e-3, -0.1e-3, 10e-3]);
    let mut tracked = PlateSensor::new(
        cam.clone(),
        layout.clone(),
        family.clone(),
        SensorConfig::default(),
    )
    .unwrap();
    let mut fresh = PlateSensor::new(
        cam.clone(),
        layout.clone(),
        family.clone(),
        SensorConfig::default(),
    )
    .unwrap();
    let img = render_plate(&cam, &reference, &layout, &family, &opts(40)).unwrap();
    tracked.process(&img).unwrap();
    let (mut sum, mut worst): (f64, f64) = (0.0, 0.0);
    for f in 1..=12 {
        let depth = 10e-6 * f as f64;
        let pressed = reference
            * Isometry3::from_parts(
                Translation3::new(0.0, 0.0, -depth),
                UnitQuaternion::identity(),
            );
        let img = render_plate(&cam, &pressed, &layout, &family, &opts(60 + f)).unwrap();
        let rep = tracked.process(&img).unwrap();
        assert_eq!(rep.mode, TrackMode::Track, "frame {f}");
        let z_tracked = rep.pose.as_ref().unwrap().camera_from_plate.translation.z;
        fresh.reset_tracking();
        let z_fresh = fresh
            .process(&img)
            .unwrap()
            .pose
            .as_ref()
            .unwrap()
            .camera_from_plate
            .translation
            .z;
        // The plate moves toward the camera: a lagging estimate stays farther (larger z).
        let lag = z_tracked - z_fresh;
        sum += lag;
        worst = worst.max(lag.abs());
    }
    let mean = sum / 12.0;
    eprintln!(
        "slow press: tracked − fresh z, mean {:.3} µm, worst {:.3} µm",
        mean * 1e6,
        worst * 1e6
    );
    assert!(
        mean.abs() < 0.1e-6 && worst < 0.3e-6,
        "tracking lags a 10 µm/frame press by {:.2} µm on average (worst {:.2} µm)",
        mean * 1e6,
        worst * 1e6
    );
}
