//! The command line end to end: `layout`, `sense --json` on the shared frames, bad inputs, `demo`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use fingereye_tags::BoardLayout;
use serde_json::Value;

/// The `fingereye` binary under test.
pub(crate) fn fingereye() -> Command {
    Command::new(env!("CARGO_BIN_EXE_fingereye"))
}

/// Runs the binary with `args`.
pub(crate) fn run(args: &[&str]) -> Output {
    fingereye()
        .args(args)
        .output()
        .expect("the fingereye binary runs")
}

/// A fresh scratch folder for one test.
pub(crate) fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("cli-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch folder");
    dir
}

/// `shared/data/tags` beside the repository, when present.
fn data_dir() -> Option<PathBuf> {
    let dir = Path::new(
        &std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR for tests"),
    )
    .join("../../../shared/data/tags");
    if dir.join("gt.json").is_file() {
        Some(dir)
    } else {
        missing_data(&dir);
        println!("note: {} is absent; test skipped", dir.display());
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

/// The process's stdout as text.
pub(crate) fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The process's stderr as text.
pub(crate) fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A valid camera TOML (the demo camera).
const CAMERA: &str = "width = 640\nheight = 480\nfx = 190.0\nfy = 190.0\ncx = 319.5\ncy = 239.5\ndistortion = [-0.15, 0.03, 0.0, 0.0, 0.0]\n";

#[test]
fn layout_default_parses_back_and_checks() {
    let o = run(&["layout", "--default"]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let text = stdout(&o);
    let layout = BoardLayout::from_toml_str(&text).expect("the printed layout parses");
    assert_eq!(layout, BoardLayout::fingereye_default());
    assert_eq!(layout.tags.len(), 35);

    let dir = scratch("layout");
    let file = dir.join("layout.toml");
    std::fs::write(&file, &text).expect("write layout");
    let o = run(&["layout", "--check", file.to_str().expect("utf-8 path")]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let line = stdout(&o);
    assert!(
        line.contains("35 tags") && line.contains("tag25h9") && line.contains("mm"),
        "{line}"
    );
    assert_eq!(line.lines().count(), 1, "{line}");
}

#[test]
fn marker_layouts_print_parse_back_check_and_name_their_faults() {
    let o = run(&["layout", "--markers", "--default"]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let text = stdout(&o);
    let layout = fingereye_tags::MarkerLayout::from_toml_str(&text).expect("it parses back");
    assert_eq!(layout.markers.len(), 42);
    let dir = scratch("marker-layout");
    let good = dir.join("markers.toml");
    std::fs::write(&good, &text).expect("write");
    let o = run(&[
        "layout",
        "--markers",
        "--check",
        good.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    assert!(
        stdout(&o).contains("42 keyline markers, 1.20 mm dots"),
        "{}",
        stdout(&o)
    );
    // Dots 3 mm wide at a 3.5 mm pitch with their rings overlap: refused, the markers named.
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        text.replace("marker_diameter_mm = 1.2", "marker_diameter_mm = 3.0"),
    )
    .expect("write");
    let o = run(&[
        "layout",
        "--markers",
        "--check",
        bad.to_str().expect("utf-8"),
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("markers[0] and markers[1] overlap"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn layout_check_names_the_bad_field() {
    let dir = scratch("layout-bad");
    let file = dir.join("layout.toml");
    let text = BoardLayout::fingereye_default().to_toml_string().replacen(
        "tag_size_mm = 2",
        "tag_size_mm = -2",
        1,
    );
    std::fs::write(&file, text).expect("write layout");
    let o = run(&["layout", "--check", file.to_str().expect("utf-8 path")]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.starts_with("error: ") && err.contains("tag_size_mm") && err.contains("layout.toml"),
        "{err}"
    );
}

#[test]
fn sense_json_lines_have_the_required_fields() {
    let Some(data) = data_dir() else { return };
    let p = |f: &str| data.join(f).to_string_lossy().into_owned();
    let o = run(&[
        "sense",
        "--camera",
        &p("camera.toml"),
        "--layout",
        &p("layout.toml"),
        "--json",
        &p("f000_clean.png"),
        &p("f001_clean.png"),
        &p("f030_hard.png"),
    ]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let gt: Value =
        serde_json::from_str(&std::fs::read_to_string(data.join("gt.json")).expect("gt.json"))
            .expect("gt parses");
    let lines: Vec<Value> = stdout(&o)
        .lines()
        .map(|l| serde_json::from_str(l).expect("each line is JSON"))
        .collect();
    assert_eq!(lines.len(), 3);
    for (line, file) in lines
        .iter()
        .zip(["f000_clean.png", "f001_clean.png", "f030_hard.png"])
    {
        assert_eq!(line["file"], file);
        for key in [
            "tags",
            "pose",
            "reproj_rms_px",
            "tags_used",
            "valid",
            "time_us",
            "mode",
            "invalid_reason",
        ] {
            assert!(line.get(key).is_some(), "{file}: no {key:?} in {line}");
        }
        assert!(
            line.get("deformation").is_none(),
            "{file}: deformation without --tare"
        );
        let clean = file.contains("clean");
        if clean {
            assert_eq!(line["valid"], true, "{file}: {line}");
        }
        assert!(line["time_us"].as_u64().is_some(), "{file}: time_us");
        let tags = line["tags"].as_array().expect("tags array");
        assert!(tags.len() >= 30, "{file}: {} tags", tags.len());
        for t in tags {
            assert!(t["id"].as_u64().is_some_and(|id| id < 35), "{t}");
            let corners = t["corners"].as_array().expect("corners");
            assert_eq!(corners.len(), 4);
            assert!(corners.iter().all(|c| c
                .as_array()
                .is_some_and(|c| c.len() == 2 && c.iter().all(Value::is_f64))));
        }
        let pose = &line["pose"];
        assert_eq!(pose["rvec"].as_array().map(Vec::len), Some(3));
        assert_eq!(pose["tvec_mm"].as_array().map(Vec::len), Some(3));
        if !clean {
            continue;
        }
        // Coarse agreement with the truth (the libraries' tests check accuracy).
        let truth = gt["frames"]
            .as_array()
            .expect("frames")
            .iter()
            .find(|f| f["file"] == file)
            .expect("frame in gt");
        for i in 0..3 {
            let (t, e) = (
                truth["tvec"][i].as_f64().expect("gt tvec"),
                pose["tvec_mm"][i].as_f64().expect("tvec"),
            );
            assert!(
                (t - e).abs() < 0.1,
                "{file}: tvec[{i}] {e} mm vs true {t} mm"
            );
        }
    }
    assert_eq!(lines[0]["mode"], "acquire");
}

#[test]
fn sense_with_tare_reports_deformation_and_continues_past_bad_files() {
    let Some(data) = data_dir() else { return };
    let p = |f: &str| data.join(f).to_string_lossy().into_owned();
    let dir = scratch("sense-tare");
    let small = dir.join("small.png");
    image::GrayImage::new(10, 10)
        .save(&small)
        .expect("write small png");
    let o = run(&[
        "sense",
        "--camera",
        &p("camera.toml"),
        "--layout",
        &p("layout.toml"),
        "--tare",
        &p("f040_fixed.png"),
        &p("f041_fixed.png"),
        &p("f042_fixed.png"),
        "--json",
        &p("f043_fixed.png"),
        &p("missing.png"),
        small.to_str().expect("utf-8 path"),
        &p("f044_fixed.png"),
    ]);
    assert_eq!(o.status.code(), Some(1), "stderr: {}", stderr(&o));
    let lines: Vec<Value> = stdout(&o)
        .lines()
        .map(|l| serde_json::from_str(l).expect("each line is JSON"))
        .collect();
    assert_eq!(lines.len(), 4, "{}", stdout(&o));
    for i in [0, 3] {
        let d = &lines[i]["deformation"];
        let t = d["t_mm"].as_array().expect("deformation t_mm");
        assert_eq!(t.len(), 3);
        assert_eq!(d["rot_rad"].as_array().map(Vec::len), Some(3));
        // The fixed frames share one pose: the deformation is tiny.
        assert!(
            t.iter().all(|v| v.as_f64().is_some_and(|v| v.abs() < 0.01)),
            "{d}"
        );
    }
    assert_eq!(lines[1]["file"], "missing.png");
    assert_eq!(lines[1]["valid"], false);
    assert!(
        lines[1]["error"]
            .as_str()
            .is_some_and(|e| e.contains("missing.png")),
        "{}",
        lines[1]
    );
    assert_eq!(lines[2]["file"], "small.png");
    assert!(
        lines[2]["error"]
            .as_str()
            .is_some_and(|e| e.contains("10") && e.contains("640")),
        "{}",
        lines[2]
    );
    assert_eq!(lines[3]["mode"], "track");
}

#[test]
fn sense_without_camera_and_layout_takes_the_tip_eye_and_the_built_in_layout_and_says_so() {
    // A plate rendered through the authors' index tip-eye calibration at a known pose: with the
    // defaults the pose comes back; the notes on stderr name what was assumed.
    let (camera, calibrated) = fingereye_interop::reference::reference_tip_eye(640, 480);
    assert!(calibrated);
    let truth = nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(0.3e-3, -0.2e-3, 10e-3),
        nalgebra::UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(0.03, -0.02, 0.05)),
    );
    let img = fingereye_tags::render::render_plate(
        &camera,
        &truth,
        &BoardLayout::fingereye_default(),
        &fingereye_tags::TagFamily::tag25h9(),
        &fingereye_tags::render::RenderOptions::default(),
    )
    .expect("render");
    let dir = scratch("sense-defaults");
    let frame = dir.join("frame.png");
    img.save(&frame).expect("png");
    let o = run(&["sense", "--json", frame.to_str().expect("utf-8")]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("no --camera: the authors' index tip-eye calibration")
            && err.contains("no --layout: the built-in FingerEye layout"),
        "{err}"
    );
    let line: Value = serde_json::from_str(stdout(&o).trim()).expect("one JSON line");
    assert_eq!(line["valid"], true, "{line}");
    let t: Vec<f64> = line["pose"]["tvec_mm"]
        .as_array()
        .expect("tvec_mm")
        .iter()
        .filter_map(Value::as_f64)
        .collect();
    let want = truth.translation.vector * 1e3;
    for k in 0..3 {
        // The demo's pipeline on a rendered plate is good to about a micrometre; 10 µm here.
        assert!(
            (t[k] - want[k]).abs() < 0.01,
            "t = {t:?} mm, truth {want:?} mm"
        );
    }
}

#[test]
fn sense_text_mode_prints_a_line_per_image_and_timing() {
    let Some(data) = data_dir() else { return };
    let p = |f: &str| data.join(f).to_string_lossy().into_owned();
    let o = run(&[
        "sense",
        "--camera",
        &p("camera.toml"),
        "--layout",
        &p("layout.toml"),
        &p("f000_clean.png"),
        &p("f001_clean.png"),
    ]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let out = stdout(&o);
    assert!(
        out.lines()
            .next()
            .is_some_and(|l| l.starts_with("f000_clean.png") && l.contains("acquire")),
        "{out}"
    );
    assert!(
        out.contains("timing acquire") && out.contains("timing track"),
        "{out}"
    );
}

#[test]
fn bad_camera_toml_names_the_field() {
    let dir = scratch("bad-camera");
    let layout = dir.join("layout.toml");
    std::fs::write(&layout, BoardLayout::fingereye_default().to_toml_string())
        .expect("write layout");
    let image = dir.join("frame.png");
    image::GrayImage::new(640, 480)
        .save(&image)
        .expect("write png");
    for (name, text, field) in [
        (
            "fx-string",
            CAMERA.replace("fx = 190.0", "fx = \"a\""),
            "fx",
        ),
        ("no-cy", CAMERA.replace("cy = 239.5\n", ""), "cy"),
    ] {
        let camera = dir.join(format!("{name}.toml"));
        std::fs::write(&camera, text).expect("write camera");
        let o = run(&[
            "sense",
            "--camera",
            camera.to_str().expect("utf-8"),
            "--layout",
            layout.to_str().expect("utf-8"),
            image.to_str().expect("utf-8"),
        ]);
        assert_eq!(o.status.code(), Some(2), "{name}");
        let err = stderr(&o);
        assert!(err.starts_with("error: "), "{name}: {err}");
        assert!(
            err.contains(field) && err.contains(&format!("{name}.toml")),
            "{name}: the error must name {field:?} and the file: {err}"
        );
    }
}

#[test]
fn bench_without_data_says_to_pass_data() {
    let o = run(&["bench", "sense", "--data", "/nonexistent/fingereye-data"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("/nonexistent/fingereye-data"),
        "{}",
        stderr(&o)
    );
}

/// `bench sense` on the shared frames, one repeat: every method is scored against the ground truth
/// (all fully visible tags found, none wrong) and the speed-ups are paired ratios against the anchor
/// (libapriltag when built, else our acquisition mode, whose own row is then exactly 1).
#[test]
fn bench_sense_scores_every_method_and_pairs_its_speedups() {
    let Some(dir) = data_dir() else { return };
    let o = run(&[
        "bench",
        "sense",
        "--data",
        dir.to_str().expect("utf-8"),
        "--repeats",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    let row = |name: &str| -> Vec<String> {
        out.lines()
            .find(|l| l.starts_with(name))
            .unwrap_or_else(|| panic!("no {name} row in {out}"))
            .split_whitespace()
            .map(str::to_owned)
            .collect()
    };
    for name in ["fingereye acquire", "fingereye track"] {
        let cols = row(name);
        // name (2 words), med, p95, CPU | det hard bad | rms rms | pose µm / mrad | × wall × CPU
        assert_eq!(cols[6], "1.0000", "{name}: detection rate: {cols:?}");
        assert_eq!(cols[8], "0", "{name}: bad detections: {cols:?}");
        let speedup: f64 = cols[cols.len() - 2].parse().expect("× wall is a number");
        assert!(speedup.is_finite() && speedup > 0.0, "{name}: {cols:?}");
    }
    if !out.contains("libapriltag dec 2") {
        let acquire = row("fingereye acquire");
        assert_eq!(
            acquire[acquire.len() - 2],
            "1.00",
            "the reference against itself"
        );
        // Tracking from the previous pose skips the full-frame search: several times faster.
        let track = row("fingereye track");
        let track: f64 = track[track.len() - 2].parse().expect("a number");
        assert!(track > 2.0, "tracking vs acquisition: {track}×");
    }
}

#[test]
fn bench_robustness_scores_every_pipeline_under_every_perturbation() {
    let dir = scratch("robustness");
    let o = run(&[
        "bench",
        "robustness",
        "--quick",
        "--json",
        "--out",
        dir.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_str(stdout(&o).trim()).expect("one JSON object");
    let perturbations = j["perturbations"].as_array().expect("perturbations");
    let names: Vec<&str> = perturbations
        .iter()
        .filter_map(|p| p["perturbation"].as_str())
        .collect();
    assert_eq!(
        names,
        [
            "speed",
            "dimming",
            "flicker",
            "glare",
            "occlusion",
            "background",
            "blur",
            "noise"
        ]
    );
    for p in perturbations {
        let name = p["perturbation"].as_str().unwrap_or("?");
        let strengths = p["strengths"].as_array().expect("strengths");
        assert_eq!(strengths.len(), 2, "{name}");
        let clean = strengths[0]["pipelines"].as_array().expect("pipelines");
        assert_eq!(clean.len(), 4, "{name}");
        let field = |r: &serde_json::Value, path: &[&str]| {
            path.iter()
                .fold(r, |v, k| &v[*k])
                .as_f64()
                .unwrap_or_else(|| panic!("{name}: {path:?} in {r}"))
        };
        // Unperturbed (the first strength): nothing lost, ΔL near the truth (measured p95: pooled
        // 0.4–0.7 µm, averaged 8–14 µm, keyline markers unfiltered 2.5 µm).
        for (r, bound_um) in clean.iter().zip([2.0, 30.0, f64::INFINITY, 8.0]) {
            assert_eq!(field(r, &["lost"]), 0.0, "{name}: {r}");
            assert!(field(r, &["error_um", "p95"]) < bound_um, "{name}: {r}");
        }
        // The keyline filter p ← αp' + (1 − α)p lags a ramp by (1 − α)/α of a frame's motion: at α 0.7
        // and the cycle's fastest 63 µm a frame, 27 µm, which dominates its error while it moves.
        let lag = field(&clean[2], &["error_um", "p95"]);
        assert!(
            (15.0..45.0).contains(&lag),
            "{name}: filtered keyline p95 {lag} µm"
        );
        // Pooling all corners is steadier than averaging per-tag poses on the still frames.
        assert!(
            field(&clean[0], &["jitter_mrad"]) < field(&clean[1], &["jitter_mrad"]),
            "{name}: {clean:?}"
        );
        assert!(
            dir.join(format!("robustness-{name}.png")).is_file(),
            "{name}: no figure in {}",
            dir.display()
        );
    }
    assert!(dir.join("robustness.png").is_file(), "no contact sheet");
}

#[test]
fn demo_writes_its_run_folder_and_passes_its_sanity_bound() {
    let dir = scratch("demo").join("run");
    let o = run(&["demo", "--out", dir.to_str().expect("utf-8")]);
    assert!(
        o.status.success(),
        "stdout: {}\nstderr: {}",
        stdout(&o),
        stderr(&o)
    );
    let out = stdout(&o);
    assert!(
        out.lines()
            .next()
            .is_some_and(|l| l.contains(dir.to_str().expect("utf-8"))),
        "{out}"
    );
    for f in ["detections.png", "press_depth.png", "summary.json"] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let img = image::open(dir.join("detections.png")).expect("detections.png decodes");
    assert_eq!((img.width(), img.height()), (1280, 960));
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).expect("summary"))
            .expect("json");
    // The known answer is the rendered truth. The demo's own sanity bound (20 µm) only catches a
    // broken pipeline; here the bound is what the product needs: half the thinnest onset threshold of
    // the presets (0.01 mm), so that a median error cannot move an onset by a whole threshold.
    // A working pipeline sits well inside it (jitter σ ≈ 0.15 µm plus the blur's bias).
    assert!(
        summary["summary"]["press_error_um"]["median"]
            .as_f64()
            .is_some_and(|v| v < 5.0),
        "{summary}"
    );
    assert_eq!(summary["frames"].as_array().map(Vec::len), Some(30));

    // Section 2, the wrench calibration: ≥ 1,000 simulated pairs over all six axes, rendered and
    // sensed; held-out R² ≥ 0.999 (forces) and ≥ 0.99 (torques); fitted K within 2 % of the truth.
    let cal = &summary["calibration"];
    assert!(cal["pairs"].as_u64().is_some_and(|n| n >= 1000), "{cal}");
    let r2: Vec<f64> = cal["fit"]["r2_test"]
        .as_array()
        .expect("r2_test")
        .iter()
        .filter_map(Value::as_f64)
        .collect();
    assert_eq!(r2.len(), 6, "{cal}");
    assert!(r2[..3].iter().all(|&r| r >= 0.999), "{r2:?}");
    assert!(r2[3..].iter().all(|&r| r >= 0.99), "{r2:?}");
    assert!(
        cal["fit"]["k_relative_error"]
            .as_f64()
            .is_some_and(|e| e <= 0.02),
        "{cal}"
    );
    assert!(cal["sensitivity"]["f_min_empirical"].is_array(), "{cal}");
    for c in ["fx", "fy", "fz", "tx", "ty", "tz", "all"] {
        assert!(dir.join(format!("calibration_{c}.png")).is_file(), "{c}");
    }
    for f in [
        "calibration_pairs.csv",
        "calibration_truth.toml",
        "calibration_wrench.toml",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }

    // Section 3, the grasp against the simulated world; section 4, the twin.
    assert_eq!(
        summary["grasp"].as_array().map(Vec::len),
        Some(3),
        "{}",
        summary["grasp"]
    );
    let twin = &summary["twin"];
    let settle = twin["plate_settle_ratio"]
        .as_array()
        .expect("settle ratios");
    assert_eq!(settle.len(), 6);
    assert!(
        settle
            .iter()
            .all(|r| r.as_f64().is_some_and(|r| (r - 1.0).abs() < 0.01)),
        "{twin}"
    );
    assert!(
        twin["plate_worst_component"]
            .as_f64()
            .is_some_and(|e| e < 0.01),
        "{twin}"
    );
    // All nine of the paper's objects, each carried and none broken.
    let grasps = twin["grasps"].as_array().expect("grasps");
    assert_eq!(grasps.len(), 9, "{twin}");
    for g in grasps {
        assert_eq!(g["carried"].as_bool(), Some(true), "{g}");
        assert_eq!(g["broken"].as_bool(), Some(false), "{g}");
    }
    // The grape read from rendered tip views stops where the true readings stop, within 30 µm.
    assert_eq!(
        twin["rendered_grape"]["stops_agree"].as_bool(),
        Some(true),
        "{twin}"
    );
    assert!(
        twin["rendered_grape"]["worst_press_depth_error_m"]
            .as_f64()
            .is_some_and(|e| e < 30e-6),
        "{twin}"
    );
    assert_eq!(
        twin["coin_episode"]["success"].as_bool(),
        Some(true),
        "{twin}"
    );
    // Section 9: both pipelines under flicker and occlusion; the per-tag average is the less steady.
    let robustness = summary["robustness"].as_array().expect("robustness");
    assert_eq!(robustness.len(), 2, "{robustness:?}");
    for r in robustness {
        let clean = &r["strengths"][0]["pipelines"];
        let jitter = |i: usize| clean[i]["jitter_um"].as_f64().expect("jitter");
        assert!(jitter(0) < jitter(1), "{r}");
    }
    assert!(
        dir.join("robustness.png").is_file(),
        "robustness.png missing"
    );
    assert!(
        dir.join("twin_grasp_dz.png").is_file(),
        "twin_grasp_dz.png missing"
    );
}

#[test]
fn sim_grasp_reports_crossings_and_stops_and_draws_the_press_depth_figure() {
    let dir = scratch("sim-grasp");
    let plot = dir.join("dz.png");
    let o = run(&[
        "sim",
        "grasp",
        "--objects",
        "grape",
        "--plot",
        plot.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    // The grape row: its threshold crossing and the stop one frame before the detection, per finger.
    let row = out
        .lines()
        .find(|l| l.starts_with("grape "))
        .unwrap_or_else(|| panic!("no grape row in {out}"));
    let cols: Vec<&str> = row.split_whitespace().collect();
    // grape thr frames × ms touch / cross / stop (thumb) touch / cross / stop (index) peak peak
    // outcome broke rose-mm
    assert_eq!(&cols[2..5], ["10", "×", "20"], "{row}");
    let (touch, cross, stop): (u32, u32, u32) = (
        cols[5].parse().expect("touch tick"),
        cols[7].parse().expect("crossing frame"),
        cols[9].parse().expect("stop frame"),
    );
    // The crossing is a real onset (at or after the touch), and the finger stopped the frame before.
    assert!(touch <= cross, "{row}");
    assert_eq!(stop + 1, cross, "{row}");
    assert_eq!(cols[cols.len() - 2], "no", "{row}");
    // The free grape rose with the hand: most of the 60 mm lift.
    let rose: f64 = cols[cols.len() - 1].parse().expect("rise in mm");
    assert!(rose > 48.0 && rose <= 60.5, "{row}");
    let img = image::open(&plot).expect("the figure decodes");
    assert!(img.width() >= 700 && img.height() >= 400);
}
