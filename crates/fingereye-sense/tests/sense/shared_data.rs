//! Acceptance on the independently rendered tag frames of `../shared/data/tags` (ground truth in
//! `gt.json`): detection, corner accuracy, pose accuracy and tared deformation, against the floors of the
//! sensing-core issue. Skipped, with a note, when the data folder is not beside the repository.

#![allow(clippy::unwrap_used)] // test data helpers: a malformed gt.json should fail loudly

use std::path::PathBuf;

use fingereye_sense::{CameraModel, PlateSensor, SensorConfig, TareReference};
use fingereye_tags::{BoardLayout, Detector, Lens, TagFamily};
use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};

fn data_dir() -> Option<PathBuf> {
    let dir = PathBuf::from(
        std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR for tests"),
    )
    .join("../../../shared/data/tags");
    if dir.join("gt.json").exists() {
        Some(dir)
    } else {
        missing_data(&dir);
        eprintln!(
            "note: {} not found; skipping the shared-data acceptance test",
            dir.display()
        );
        None
    }
}

/// A missing data file skips the test on a checkout without the shared data, but fails it under CI
/// (`CI=true`), where a skip would be a silent pass.
fn missing_data(path: &std::path::Path) {
    assert!(
        std::env::var("CI").map_or(true, |v| v != "true"),
        "{} is missing and CI=true: the shared-data test must run in CI",
        path.display()
    );
}

fn vec3(v: &serde_json::Value) -> Vector3<f64> {
    Vector3::new(
        v[0].as_f64().unwrap(),
        v[1].as_f64().unwrap(),
        v[2].as_f64().unwrap(),
    )
}

fn true_pose(f: &serde_json::Value) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(vec3(&f["tvec"]) * 1e-3),
        UnitQuaternion::from_rotation_matrix(&Rotation3::new(vec3(&f["rvec"]))),
    )
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Per-kind tallies: visible tags, found, wrong (> 3 px off), squared corner errors.
#[derive(Default)]
struct Tally {
    visible: usize,
    found: usize,
    bad: usize,
    sq: f64,
    corners: usize,
}

#[test]
fn shared_frames_meet_the_sensing_floors() {
    let Some(dir) = data_dir() else { return };
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("gt.json")).unwrap()).unwrap();
    let camera = CameraModel::load(&dir.join("camera.toml")).unwrap();
    let layout = BoardLayout::load(&dir.join("layout.toml")).unwrap();
    let mut sensor = PlateSensor::new(
        camera,
        layout,
        TagFamily::tag25h9(),
        SensorConfig::default(),
    )
    .unwrap();
    let mut tallies: std::collections::BTreeMap<String, Tally> = Default::default();
    let (mut t_err, mut r_err) = (Vec::new(), Vec::new());
    let mut fixed_poses = Vec::new();
    for f in gt["frames"].as_array().unwrap() {
        let file = f["file"].as_str().unwrap();
        let kind = f["kind"].as_str().unwrap().to_string();
        let img = image::open(dir.join(file)).unwrap().to_luma8();
        // Unrelated poses: every frame is acquired from scratch, as the bench's acquisition mode does.
        sensor.reset_tracking();
        let rep = sensor.process(&img).unwrap().clone();
        assert!(rep.valid, "{file}: {:?}", rep.invalid_reason);
        let corners = f["corners"].as_array().unwrap();
        let c = |id: usize, k: usize| {
            Vector2::new(
                corners[id][k][0].as_f64().unwrap(),
                corners[id][k][1].as_f64().unwrap(),
            )
        };
        let t = tallies.entry(kind.clone()).or_default();
        for tag in &rep.tags {
            let id = tag.id as usize;
            let good =
                id < corners.len() && (0..4).all(|k| (tag.corners[k] - c(id, k)).norm() < 3.0);
            if !good {
                t.bad += 1;
                continue;
            }
            if f["occluded_frac"][id].as_f64().unwrap() == 0.0 {
                for k in 0..4 {
                    t.sq += (tag.corners[k] - c(id, k)).norm_squared();
                    t.corners += 1;
                }
            }
        }
        for id in 0..corners.len() {
            if f["in_image"][id].as_bool().unwrap()
                && f["occluded_frac"][id].as_f64().unwrap() == 0.0
            {
                t.visible += 1;
                t.found += rep.tags.iter().any(|tag| tag.id as usize == id) as usize;
            }
        }
        let est = rep.pose.as_ref().unwrap().camera_from_plate;
        let truth = true_pose(f);
        t_err.push((est.translation.vector - truth.translation.vector).norm());
        r_err.push((truth.rotation.inverse() * est.rotation).angle());
        if kind == "fixed" {
            fixed_poses.push(est);
        }
    }
    let rms = |t: &Tally| (t.sq / t.corners.max(1) as f64).sqrt();
    let (vis, found, bad): (usize, usize, usize) = tallies.values().fold((0, 0, 0), |a, t| {
        (a.0 + t.visible, a.1 + t.found, a.2 + t.bad)
    });
    let report: Vec<String> = tallies
        .iter()
        .map(|(k, t)| {
            format!(
                "{k}: det {}/{} bad {} rms {:.3} px",
                t.found,
                t.visible,
                t.bad,
                rms(t)
            )
        })
        .collect();
    eprintln!("{}", report.join("; "));
    assert!(
        found as f64 >= 0.999 * vis as f64,
        "detection {found}/{vis}"
    );
    let hard = &tallies["hard"];
    assert!(
        hard.found as f64 >= 0.999 * hard.visible as f64,
        "hard detection {}/{}",
        hard.found,
        hard.visible
    );
    assert_eq!(bad, 0, "detections more than 3 px off or with a wrong id");
    let (clean, light) = (&tallies["clean"], &tallies["light"]);
    let clean_light =
        ((clean.sq + light.sq) / (clean.corners + light.corners).max(1) as f64).sqrt();
    assert!(
        clean_light <= 0.15,
        "clean+light corner RMS {clean_light:.3} px"
    );
    assert!(rms(hard) <= 0.30, "hard corner RMS {:.3} px", rms(hard));
    let (tm, rm) = (median(&mut t_err), median(&mut r_err));
    assert!(
        tm <= 5e-6 && rm <= 0.15e-3,
        "pose median {:.2} µm / {:.3} mrad",
        tm * 1e6,
        rm * 1e3
    );
    // Deformation of each fixed frame against a tare of the other nine: the plate did not move.
    let (mut dt, mut dr) = (Vec::new(), Vec::new());
    for i in 0..fixed_poses.len() {
        let others: Vec<_> = fixed_poses
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, p)| *p)
            .collect();
        let d = TareReference::from_poses(&others)
            .unwrap()
            .deformation(&fixed_poses[i]);
        dt.push(d.translation.norm());
        dr.push(d.rotation.norm());
    }
    // Medians, as tag-anchors.md reports its "deform" column.
    let (dtm, drm) = (median(&mut dt), median(&mut dr));
    eprintln!(
        "pose median {:.2} µm / {:.3} mrad; fixed deformation median {:.2} µm / {:.3} mrad",
        tm * 1e6,
        rm * 1e3,
        dtm * 1e6,
        drm * 1e3
    );
    assert!(
        dtm <= 1e-6 && drm <= 0.1e-3,
        "fixed-frame deformation median {:.2} µm / {:.3} mrad",
        dtm * 1e6,
        drm * 1e3
    );
}

/// The built-in layout against the authors' sticker artwork (3× upscale, fronto-parallel virtual camera):
/// the tags decode, fit one board pose with no mirror or turn, and sit where the layout puts them.
#[test]
fn default_layout_matches_the_sticker_artwork() {
    let Some(dir) = data_dir().map(|d| d.join("sticker-x3")) else {
        return;
    };
    if !dir.join("sticker_x3.png").exists() {
        missing_data(&dir);
        eprintln!("note: {} not found; skipping", dir.display());
        return;
    }
    let camera = CameraModel::load(&dir.join("camera.toml")).unwrap();
    let img = image::open(dir.join("sticker_x3.png")).unwrap().to_luma8();
    let mut cfg = SensorConfig::default();
    cfg.detector.max_tag_px = 400.0; // 2 mm at 35 px/mm
    let layout = BoardLayout::fingereye_default();
    // Every tag of the artwork decodes, through the camera model and in plain pixels (libapriltag finds
    // all 35 too). In pixels the upright tags used to be lost (17 of 35): a side's edge samples share
    // one x to the last bit and the line fit's eigenvector came out tilted (`refine::fit_line`).
    for lens in [Some(&camera as &dyn Lens), None] {
        let mut det = Detector::new(TagFamily::tag25h9(), cfg.detector.clone()).unwrap();
        let mut found = Vec::new();
        det.detect(&img, lens, &mut found);
        let mut ids: Vec<u32> = found.iter().map(|d| d.id).collect();
        ids.sort_unstable();
        assert_eq!(
            ids,
            (0..35).collect::<Vec<u32>>(),
            "lens: {}",
            lens.is_some()
        );
    }
    let detector_cfg = cfg.detector.clone();
    let mut sensor =
        PlateSensor::new(camera.clone(), layout.clone(), TagFamily::tag25h9(), cfg).unwrap();
    let rep = sensor.process(&img).unwrap();
    assert!(rep.valid, "{:?}", rep.invalid_reason);
    let pose = rep.pose.as_ref().unwrap();
    // Same handedness and orientation: the artwork is drawn upright, as the camera sees the plate.
    let angle = pose.camera_from_plate.rotation.angle();
    assert!(angle < 1e-3, "plate turned by {angle} rad");
    // The virtual camera looks at the artwork's centre, the layout's origin; its scale, about
    // 35.4 px/mm (3 × 11.8) at f = 1000 px, puts the plate at about 28.2 mm.
    let t = pose.camera_from_plate.translation.vector;
    assert!(
        t.x.abs() < 0.05e-3 && t.y.abs() < 0.05e-3,
        "plate off centre by {:?} mm",
        t * 1e3
    );
    assert!((t.z - 28.2e-3).abs() < 0.3e-3, "plate at {} mm", t.z * 1e3);
    // Artwork positions agree with the layout to about 0.03 mm (the reprojection RMS at ~35 px/mm)...
    assert!(pose.rms_px < 1.0, "reprojection RMS {:.2} px", pose.rms_px);
    // ... except tag 2's: the artwork draws it at (−4.56, −3.82) mm, 0.18 mm below where the layout
    // (the authors' base_settings.yaml: (−4.5, −4.0)) puts it, 6.5 px here. It does not fit the
    // board, so the pose leaves it out, and only it: every other tag sits within 3 px, one pixel of
    // the original 11.8 px/mm artwork (0.085 mm), of the pose's projection of its layout position.
    let centre_px = |id: u32| {
        let tag = layout.tag(id).unwrap();
        let p = pose.camera_from_plate * nalgebra::Point3::new(tag.x, tag.y, 0.0);
        camera.normalized_to_pixel(Vector2::new(p.x / p.z, p.y / p.z))
    };
    let mut used: Vec<u32> = rep.tags.iter().map(|t| t.id).collect();
    used.sort_unstable();
    assert_eq!(used, (0..35).filter(|&i| i != 2).collect::<Vec<u32>>());
    assert_eq!(pose.tags_used, 34);
    for tag in &rep.tags {
        let seen = tag.corners.iter().sum::<Vector2<f64>>() / 4.0;
        let off = (seen - centre_px(tag.id)).norm();
        assert!(
            off < 3.0,
            "tag {} is {off:.2} px from its layout position",
            tag.id
        );
    }
    let mut det = Detector::new(TagFamily::tag25h9(), detector_cfg).unwrap();
    let mut found = Vec::new();
    det.detect(&img, Some(&camera), &mut found);
    let two = found.iter().find(|d| d.id == 2).unwrap();
    let off = two.corners.iter().sum::<Vector2<f64>>() / 4.0 - centre_px(2);
    assert!(
        off.y > 4.5 && off.y < 9.0 && off.x.abs() < 4.0,
        "tag 2 is off its layout position by {off:?} px"
    );
}
