//! The twin's cameras with the sensing pipeline in the loop: a pressing sequence on the index plate,
//! read from rendered 640 × 480 tip images, against the twin's ground truth.

use fingereye_sense::wrench::WrenchModel;
use fingereye_sense::SensorConfig;
use fingereye_sim::cameras::{CameraRigConfig, CameraSelection, Randomization, TwinCameras};
use fingereye_sim::sensing::LoopSensing;
use fingereye_sim::{HandConfig, PlateSpring, Scene, SceneConfig};

fn scene() -> Scene {
    let spring = PlateSpring::from_model(&WrenchModel::reference()).expect("reference plate");
    Scene::new(SceneConfig::new(HandConfig::new(spring))).expect("scene")
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn pipeline_on_rendered_tip_images_matches_the_twin_while_pressing() {
    let scene = scene();
    let mut state = scene.model.make_data();
    let select = CameraSelection {
        policy: true,
        sensing: true,
        third: true,
    };
    let rig = CameraRigConfig::default();
    let mut cams =
        TwinCameras::new(&scene, &rig, select, 1, Randomization::off(), 0).expect("cameras");
    let mut sensing = LoopSensing::new(&cams, &SensorConfig::default()).expect("sensing");
    state.step(50);
    cams.render(&scene, &[&state]).expect("render");
    if let Some(dir) = std::env::var_os("FINGEREYE_VIEWS_OUT") {
        let dir = std::path::PathBuf::from(dir);
        std::fs::create_dir_all(&dir).expect("out dir");
        for (i, s) in cams.slots().to_vec().iter().enumerate() {
            cams.image(0, i)
                .expect("image")
                .save(dir.join(format!("{}.png", s.name)))
                .expect("png");
        }
    }
    sensing.tare(&cams, &scene, &state, 0).expect("tare");
    let index = scene
        .plates
        .iter()
        .position(|p| p.module == "index")
        .expect("index plate");
    let (mut pt, mut pr, mut dt, mut dr) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut deepest: f64 = 0.0;
    for k in 1..=6 {
        let s = f64::from(k) / 6.0;
        // A press (−z pushes the plate toward the camera) with some shear and tilt.
        let w = [0.04 * s, -0.03 * s, -0.45 * s, 0.0008 * s, -0.0006 * s, 0.0];
        scene.plates[index].hold_wrench(&mut state, &w, 150);
        scene.plates[index].apply_wrench(&mut state, &w);
        cams.render(&scene, &[&state]).expect("render");
        let readings = sensing.read(&cams, &scene, &state, 0).expect("read");
        for r in &readings {
            assert!(
                r.valid,
                "module {} press {k}: {:?}",
                r.module, r.invalid_reason
            );
            let (t, q) = r.pose_error().expect("pose");
            pt.push(t);
            pr.push(q);
            let (t, q) = r.delta_l_error().expect("ΔL");
            dt.push(t);
            dr.push(q);
            if r.module == "index" {
                deepest = deepest.min(r.delta_l_true.translation.z);
            }
        }
    }
    let (mpt, mpr, mdt, mdr) = (
        median(&mut pt),
        median(&mut pr),
        median(&mut dt),
        median(&mut dr),
    );
    println!(
        "twin press to {:.3} mm: pose error median {:.3} µm, {:.4} mrad; ΔL error median {:.3} µm, {:.4} mrad",
        -deepest * 1e3,
        mpt * 1e6,
        mpr * 1e3,
        mdt * 1e6,
        mdr * 1e3
    );
    assert!(deepest < -0.5e-3, "the press reached only {deepest} m");
    assert!(mpt < 5e-6 && mpr < 0.2e-3, "pose error {mpt} m, {mpr} rad");
    assert!(mdt < 2e-6 && mdr < 0.2e-3, "ΔL error {mdt} m, {mdr} rad");
}

/// Renders the third-person view of a hand scene with `world` added.
fn third_view(world: &str, assets: &str) -> image::RgbImage {
    let spring = PlateSpring::from_model(&WrenchModel::reference()).expect("reference plate");
    let mut cfg = SceneConfig::new(HandConfig::new(spring));
    cfg.world = world.to_owned();
    cfg.assets = assets.to_owned();
    let scene = Scene::new(cfg).expect("scene");
    let mut state = scene.model.make_data();
    state.forward();
    let select = CameraSelection {
        policy: false,
        sensing: false,
        third: true,
    };
    let mut cams = TwinCameras::new(
        &scene,
        &CameraRigConfig::default(),
        select,
        1,
        Randomization::off(),
        0,
    )
    .expect("cameras");
    cams.render(&scene, &[&state]).expect("render");
    cams.image(0, 0).expect("image")
}

#[test]
fn an_obj_mesh_renders_like_the_primitive_it_describes() {
    // A 4 cm cube as an OBJ file (loaded by MuJoCo), against the same cube as a box geom.
    let dir = std::env::temp_dir().join(format!("fingereye-obj-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let obj = dir.join("cube.obj");
    let h = 0.02;
    let mut text = String::new();
    for z in [-h, h] {
        for y in [-h, h] {
            for x in [-h, h] {
                text.push_str(&format!("v {x} {y} {z}\n"));
            }
        }
    }
    // Faces counter-clockwise from outside (1-based vertex indices; index = 1 + x + 2y + 4z).
    for f in [
        "1 3 4 2", "5 6 8 7", "1 2 6 5", "3 7 8 4", "1 5 7 3", "2 4 8 6",
    ] {
        text.push_str(&format!("f {f}\n"));
    }
    std::fs::write(&obj, text).expect("obj");
    let placed = r#"pos="0.05 0.0 0.04" rgba="0.9 0.5 0.1 1""#;
    let boxed = third_view(
        &format!(r#"<geom type="box" size="{h} {h} {h}" {placed}/>"#),
        "",
    );
    let meshed = third_view(
        &format!(r#"<geom type="mesh" mesh="cube" {placed}/>"#),
        &format!(r#"<mesh name="cube" file="{}"/>"#, obj.display()),
    );
    let _ = std::fs::remove_dir_all(&dir);
    let (mut differ, mut orange) = (0, 0);
    for (a, b) in boxed.pixels().zip(meshed.pixels()) {
        let d = (0..3)
            .map(|c| (i32::from(a.0[c]) - i32::from(b.0[c])).abs())
            .max()
            .unwrap_or(0);
        differ += usize::from(d > 8);
        orange += usize::from(a.0[0] > 150 && a.0[2] < 90);
    }
    println!("box vs OBJ cube: {orange} cube pixels, {differ} pixels differ by > 8 DN");
    assert!(orange > 500, "the cube is not in view ({orange} pixels)");
    assert!(differ < orange / 50, "{differ} pixels differ");
}
