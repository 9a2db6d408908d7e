//! The policy pipeline through the binary on a small recorded dataset: `fingereye cache` (the default
//! EfficientNet-Lite0 backbone) → `fingereye train --preset quick` → `fingereye diagnose` → the inference
//! runtime on the checkpoint, plus a size-matched flat-decoder run. (Simulated collection is covered by
//! the demo test, whose section 6 collects the dataset that section 7 trains on.)

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use fingereye_data::{
    ArraySpec, CameraModel, CameraRole, CameraSpec, Dataset, DatasetSpec, Dtype, Frame,
    FORMAT_VERSION,
};
use fingereye_policy::burn::tensor::Device;
use fingereye_policy::data::observation_at;
use fingereye_policy::runtime::PolicyRuntime;
use serde_json::Value;

const EPISODES: usize = 3;
const FRAMES: usize = 30;
const W: u32 = 256;
const H: u32 = 192;

fn run(args: &[&str]) -> Output {
    let o = Command::new(env!("CARGO_BIN_EXE_fingereye"))
        .args(args)
        .output()
        .expect("the fingereye binary runs");
    assert!(
        o.status.success(),
        "fingereye {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn last_json(o: &Output) -> Value {
    let text = String::from_utf8_lossy(&o.stdout);
    let line = text.lines().last().unwrap_or_default();
    serde_json::from_str(line).unwrap_or_else(|e| panic!("last line {line:?} is not JSON: {e}"))
}

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("policy-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch folder");
    dir
}

/// Phase in [0, 1) of frame `i` of episode `ep` (episodes start at different phases).
fn phase(ep: usize, i: usize) -> f32 {
    ((i as f32 / FRAMES as f32) + 0.3 * ep as f32).fract()
}

/// The action of a frame: a function of the phase, in radians around 5 rad (so that a missing
/// de-normalisation would be far off).
fn action(p: f32) -> Vec<f32> {
    let a = 2.0 * std::f32::consts::PI * p;
    vec![5.0 + 0.5 * a.sin(), -1.0 + 0.3 * a.cos()]
}

/// An image whose content follows the phase: a bright bar that moves across (fingertip) or a brightness
/// level (wrist).
fn image(p: f32, fingertip: bool) -> Vec<u8> {
    let mut v = vec![0u8; (W * H * 3) as usize];
    let bar = (p * W as f32) as u32;
    for y in 0..H {
        for x in 0..W {
            let o = ((y * W + x) * 3) as usize;
            let level = if fingertip {
                if x.abs_diff(bar) < 24 {
                    230
                } else {
                    30 + (y / 4) as u8
                }
            } else {
                (40.0 + 180.0 * p) as u8
            };
            v[o] = level;
            v[o + 1] = level / 2 + 20;
            v[o + 2] = 255 - level;
        }
    }
    v
}

fn camera(name: &str, role: CameraRole) -> CameraSpec {
    CameraSpec {
        name: name.into(),
        role,
        module: None,
        camera: CameraModel {
            width: W,
            height: H,
            fx: 76.0,
            fy: 76.0,
            cx: 127.5,
            cy: 95.5,
            distortion: [0.0; 5],
        },
    }
}

fn record(dir: &Path) {
    let spec = DatasetSpec {
        format_version: FORMAT_VERSION,
        task: "coin".into(),
        robot: "leap_hand (test)".into(),
        record_rate_hz: 10.0,
        control_rate_hz: 10.0,
        software_version: "fingereye test".into(),
        cameras: vec![
            camera("tip", CameraRole::FingertipTip),
            camera("cam_wrist", CameraRole::Wrist),
        ],
        arrays: vec![
            ArraySpec::rgb("obs/tip/rgb", H as u64, W as u64),
            ArraySpec::rgb("obs/cam_wrist/rgb", H as u64, W as u64),
            ArraySpec::vector("obs/joint_pos", Dtype::F32, &["j0", "j1", "j2"], "rad"),
            ArraySpec::vector("action", Dtype::F32, &["a0", "a1"], "rad"),
        ],
    };
    let mut ds = Dataset::create(dir, &spec).expect("create");
    for ep in 0..EPISODES {
        let mut w = ds.begin_episode().expect("begin");
        for i in 0..FRAMES {
            let p = phase(ep, i);
            let t = (ep * 10_000 + i * 100) as i64 * 1_000_000;
            let f = Frame::new(t)
                .with("obs/tip/rgb", image(p, true))
                .with("obs/cam_wrist/rgb", image(p, false))
                .with("obs/joint_pos", vec![p, 0.1 * ep as f32, 0.0])
                .with("action", action(p));
            w.append(&f).expect("append");
        }
        w.commit().expect("commit");
    }
}

#[test]
fn cache_train_diagnose_and_infer_on_a_recorded_dataset() {
    let dir = scratch("pipeline");
    let ds_path = dir.join("ds.zarr");
    record(&ds_path);
    let ds_s = ds_path.to_str().expect("utf-8 path");

    // Summaries of both cameras with the default backbone.
    run(&["cache", "--dataset", ds_s]);
    let ds = Dataset::open_read_only(&ds_path).expect("open");
    let hash = ds
        .array_attributes("obs/tip/summary")
        .expect("summary attributes")
        .get("backbone_sha256")
        .and_then(Value::as_str)
        .map(str::to_string)
        .expect("backbone hash");

    // Train the quick preset (its groups come from the dataset) for a bounded number of steps.
    let run_dir = dir.join("run");
    let run_s = run_dir.to_str().expect("utf-8 path");
    let steps = 200;
    let o = run(&[
        "train",
        "--preset",
        "quick",
        "--dataset",
        ds_s,
        "--out",
        run_s,
        "--steps",
        "200",
        "--json",
    ]);
    let j = last_json(&o);
    assert_eq!(j["steps"].as_u64(), Some(steps));
    let params = j["params"].as_u64().expect("params");
    assert!(params > 10_000, "{j}");
    let train_loss = j["train_loss"].as_f64().expect("train loss");
    let val_loss = j["val_loss"].as_f64().expect("a validation split exists");
    assert!(train_loss.is_finite() && val_loss.is_finite(), "{j}");

    // The run folder: checkpoint with config, normalisers and backbone hash; loss curve.
    let ckpt = run_dir.join("checkpoints").join(format!("step_{steps:08}"));
    assert!(
        run_dir.join("last").exists(),
        "no `last` pointer in {}",
        run_dir.display()
    );
    for f in [
        "model.safetensors",
        "ema.safetensors",
        "config.toml",
        "meta.json",
    ] {
        assert!(ckpt.join(f).is_file(), "{} lacks {f}", ckpt.display());
    }
    let meta: Value =
        serde_json::from_str(&std::fs::read_to_string(ckpt.join("meta.json")).expect("meta"))
            .expect("meta JSON");
    assert_eq!(
        meta["backbone_sha256"]["obs/tip/summary"].as_str(),
        Some(hash.as_str())
    );
    assert!(
        meta["normalizers"]["by_key"]["action"].is_object(),
        "{}",
        meta["normalizers"]
    );
    // The element names of the vectors it reads and of its action, for evaluation to check.
    assert_eq!(
        meta["element_names"]["obs/joint_pos"],
        serde_json::json!(["j0", "j1", "j2"]),
        "{}",
        meta["element_names"]
    );
    assert_eq!(
        meta["element_names"]["action"],
        serde_json::json!(["a0", "a1"])
    );
    let history = meta["history"].as_array().expect("history");
    assert_eq!(history.len() as u64, steps);
    let mean =
        |h: &[Value]| h.iter().filter_map(|p| p["train"].as_f64()).sum::<f64>() / h.len() as f64;
    let (first, end) = (mean(&history[..20]), mean(&history[history.len() - 20..]));
    assert!(
        end < 0.6 * first,
        "the training loss did not fall: {first} -> {end}"
    );
    let png = image::open(run_dir.join("loss.png")).expect("loss.png decodes");
    assert!(png.width() > 100 && png.height() > 100);

    // Diagnostics of the group decoder: one update norm per group, shares summing to one.
    let o = run(&[
        "diagnose",
        "--checkpoint",
        run_s,
        "--dataset",
        ds_s,
        "--json",
    ]);
    let d = last_json(&o);
    let groups: Vec<&str> = d["groups"]
        .as_array()
        .expect("groups")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert_eq!(groups, ["fe", "wrist", "proprio"]);
    let share: f64 = d["group"]["share"]
        .as_array()
        .expect("shares")
        .iter()
        .filter_map(Value::as_f64)
        .sum();
    assert!((share - 1.0).abs() < 1e-9, "{d}");

    // Inference: the runtime on the checkpoint returns de-normalised chunks (radians around 5 and -1) close
    // to the recorded future actions, executes T_a of every T_p and times each prediction.
    let mut rt = PolicyRuntime::load(&run_dir, &Device::flex()).expect("runtime");
    let config = rt.config().clone();
    let (tp, ta) = (config.model.horizon, config.model.n_action_steps);
    let (mut err, mut spread, mut n) = (0.0f64, 0.0f64, 0usize);
    let all: Vec<Vec<f32>> = (0..EPISODES)
        .flat_map(|ep| (0..FRAMES).map(move |i| action(phase(ep, i))))
        .collect();
    let mean_a: Vec<f64> = (0..2)
        .map(|k| all.iter().map(|a| a[k] as f64).sum::<f64>() / all.len() as f64)
        .collect();
    for ep in 0..EPISODES {
        for i in (0..FRAMES - tp).step_by(5) {
            let chunk = rt
                .predict(&observation_at(&ds, &config, ep, i).expect("obs"))
                .expect("predict");
            assert_eq!(chunk.len(), tp);
            for (k, a) in chunk.iter().enumerate() {
                let want = action(phase(ep, i + k));
                for c in 0..2 {
                    err += (a[c] as f64 - want[c] as f64).abs();
                    spread += (want[c] as f64 - mean_a[c]).abs();
                    n += 1;
                }
            }
        }
    }
    let (err, spread) = (err / n as f64, spread / n as f64);
    println!("runtime: mean |error| {err:.4} rad, mean |action - mean| {spread:.4} rad");
    assert!(err < 0.5 * spread, "error {err} vs spread {spread}");
    rt.reset();
    let before = rt.latency().count;
    let obs = observation_at(&ds, &config, 0, 0).expect("obs");
    for _ in 0..ta + 1 {
        rt.act(&obs).expect("act");
    }
    assert_eq!(rt.latency().count, before + 2, "one plan per T_a actions");
    let lat = rt.latency();
    assert!(lat.median_s > 0.0 && lat.median_s <= lat.max_s);

    // A flat decoder size-matched to GEnc+GDec: within 2 % of its count; Table A as numbers.
    let flat_dir = dir.join("run-flat");
    let flat_s = flat_dir.to_str().expect("utf-8 path");
    let o = run(&[
        "train",
        "--preset",
        "quick",
        "--dataset",
        ds_s,
        "--out",
        flat_s,
        "--steps",
        "20",
        "--variant",
        "GEnc+FDec",
        "--match-params",
        "GEnc+GDec",
        "--json",
    ]);
    let j = last_json(&o);
    assert_eq!(j["variant"].as_str(), Some("GEnc+FDec"));
    let flat_params = j["params"].as_u64().expect("params");
    let rel = (flat_params as f64 - params as f64).abs() / params as f64;
    assert!(rel <= 0.02, "{flat_params} vs {params}");
    let o = run(&[
        "diagnose",
        "--checkpoint",
        flat_s,
        "--dataset",
        ds_s,
        "--json",
    ]);
    let d = last_json(&o);
    let mass: f64 = d["flat"]["mass"]
        .as_array()
        .expect("mass")
        .iter()
        .filter_map(Value::as_f64)
        .sum();
    assert!((mass - 1.0).abs() < 1e-6, "{d}");
    let win = d["proprio_win_rate"].as_f64().expect("win rate");
    assert!((0.0..=1.0).contains(&win));
    let _ = std::fs::remove_dir_all(&dir);
}
