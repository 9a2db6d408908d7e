//! LeRobot v3.0 export: `meta/info.json`, the parquet schemas and the episode index match the v3 layout
//! facts (lerobot 7427f31: DEFAULT_FEATURES, Sequence → fixed_size_list, Image → struct{bytes, path},
//! per-episode ranges and file indices), read back with the `parquet` crate (no pyarrow).
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{
    Array, BinaryArray, FixedSizeListArray, Float32Array, Int64Array, ListArray, RecordBatch,
    StringArray, StructArray,
};
use arrow_schema::DataType;
use fingereye_data::{
    ArraySpec, CameraModel, CameraRole, CameraSpec, Dataset, DatasetSpec, DerivedSpec, Dtype,
    Frame, Values, FORMAT_VERSION,
};
use fingereye_interop::lerobot::{export_lerobot, ExportOptions, VideoMode};
use fingereye_interop::lerobot_import::{import_lerobot, LeRobotImportOptions};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::Value;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fe-interop-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

const LENS: [u64; 3] = [4, 6, 5];

/// Whether ffmpeg is on PATH. scripts/setup.sh installs it: in CI a missing ffmpeg is a failure, not a
/// skip; elsewhere the test says what it leaves out.
fn ffmpeg_available(what: &str) -> bool {
    let ok = std::process::Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "ffmpeg is not on PATH (scripts/setup.sh installs it)"
        );
        eprintln!("ffmpeg is not on PATH: {what} is not tested here");
    }
    ok
}

fn pixel(g: u64, i: usize) -> u8 {
    ((g * 37 + i as u64 * 11) % 251) as u8
}

/// A dataset with one camera (w×h), proprio, action, a flag, a 2-D tactile map and a derived summary.
fn make_dataset(name: &str, w: u32, h: u32) -> (PathBuf, Dataset) {
    let dir = scratch(name);
    let mut tactile = ArraySpec::vector("obs/tactile", Dtype::F32, &[], "N");
    tactile.shape = vec![2, 3];
    let spec = DatasetSpec {
        format_version: FORMAT_VERSION,
        task: "coin_standing".into(),
        robot: "leap_hand".into(),
        record_rate_hz: 10.0,
        control_rate_hz: 10.0,
        software_version: "test".into(),
        cameras: vec![CameraSpec {
            name: "tip".into(),
            role: CameraRole::FingertipTip,
            module: Some("index".into()),
            camera: CameraModel {
                width: w,
                height: h,
                fx: 50.0,
                fy: 50.0,
                cx: 8.0,
                cy: 6.0,
                distortion: [0.0; 5],
            },
        }],
        arrays: vec![
            ArraySpec::rgb("obs/tip/rgb", u64::from(h), u64::from(w)),
            ArraySpec::vector("obs/proprio", Dtype::F32, &["j0", "j1", "j2", "j3"], "rad"),
            ArraySpec::vector("action", Dtype::F32, &["a0", "a1", "a2"], "rad"),
            ArraySpec::vector("obs/flag", Dtype::U8, &["valid"], "1"),
            tactile,
        ],
    };
    let mut ds = Dataset::create(&dir, &spec).unwrap();
    let mut g = 0u64;
    for len in LENS {
        let mut wr = ds.begin_episode().unwrap();
        for _ in 0..len {
            let px: Vec<u8> = (0..(w * h * 3) as usize).map(|i| pixel(g, i)).collect();
            let f = Frame::new(1_000 + g as i64 * 100_000_000)
                .with("obs/tip/rgb", Values::U8(px))
                .with(
                    "obs/proprio",
                    Values::F32((0..4).map(|k| g as f32 + k as f32 * 0.25).collect()),
                )
                .with(
                    "action",
                    Values::F32((0..3).map(|k| -(g as f32) - k as f32).collect()),
                )
                .with("obs/flag", Values::U8(vec![(g % 2) as u8]))
                .with(
                    "obs/tactile",
                    Values::F32((0..6).map(|k| k as f32).collect()),
                );
            wr.append(&f).unwrap();
            g += 1;
        }
        wr.commit().unwrap();
    }
    let mut sw = ds
        .open_derived(&DerivedSpec {
            key: "obs/tip/summary".into(),
            dtype: Dtype::F32,
            shape: vec![8],
            chunk_rows: 4,
            derived_from: Some("obs/tip/rgb".into()),
            attrs: serde_json::Map::new(),
        })
        .unwrap();
    sw.append(&Values::F32((0..15 * 8).map(|v| v as f32).collect()))
        .unwrap();
    (dir, ds)
}

fn read_parquet(
    path: &Path,
) -> (
    Arc<arrow_schema::Schema>,
    Vec<RecordBatch>,
    Vec<(String, String)>,
) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let b = ParquetRecordBatchReaderBuilder::try_new(file).unwrap();
    let kv = b
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .map(|v| {
            v.iter()
                .map(|k| (k.key.clone(), k.value.clone().unwrap_or_default()))
                .collect()
        })
        .unwrap_or_default();
    let schema = b.schema().clone();
    let batches = b.build().unwrap().collect::<Result<Vec<_>, _>>().unwrap();
    (schema, batches, kv)
}

/// Standard base64 (with padding), as parquet writers store `ARROW:schema`.
fn base64_decode(s: &str) -> Vec<u8> {
    let value = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let bytes: Vec<u8> = s.bytes().filter(|&c| c != b'=').collect();
    let mut out = Vec::with_capacity(bytes.len() * 3 / 4);
    for chunk in bytes.chunks(4) {
        let v: Vec<u32> = chunk.iter().map(|&c| u32::from(value(c))).collect();
        let n = v.iter().fold(0u32, |acc, &x| (acc << 6) | x) << (6 * (4 - v.len()));
        out.extend(&n.to_be_bytes()[1..v.len()]);
    }
    out
}

fn concat_i64(batches: &[RecordBatch], col: &str) -> Vec<i64> {
    batches
        .iter()
        .flat_map(|b| {
            b.column_by_name(col)
                .unwrap_or_else(|| panic!("no column {col}"))
                .as_any()
                .downcast_ref::<Int64Array>()
                .unwrap()
                .values()
                .to_vec()
        })
        .collect()
}

#[test]
fn export_matches_the_v3_layout() {
    let (dir, ds) = make_dataset("lerobot", 16, 12);
    let out = dir.with_extension("lerobot");
    let _ = std::fs::remove_dir_all(&out);
    let opts = ExportOptions {
        video: VideoMode::Images,
        ..ExportOptions::default()
    };
    let report = export_lerobot(&ds, &out, &opts).unwrap();
    assert_eq!((report.episodes, report.frames, report.fps), (3, 15, 10));
    assert!(
        report.notes.iter().any(|n| n.contains("obs/tactile")),
        "{:?}",
        report.notes
    );

    // meta/info.json
    let info: Value =
        serde_json::from_slice(&std::fs::read(out.join("meta/info.json")).unwrap()).unwrap();
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["total_episodes"], 3);
    assert_eq!(info["total_frames"], 15);
    assert_eq!(info["total_tasks"], 1);
    assert_eq!(info["chunks_size"], 1000);
    assert_eq!(info["data_files_size_in_mb"], 100);
    assert_eq!(info["video_files_size_in_mb"], 200);
    assert_eq!(info["fps"], 10);
    assert_eq!(info["robot_type"], "leap_hand");
    assert_eq!(info["splits"]["train"], "0:3");
    assert_eq!(
        info["data_path"],
        "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    );
    assert!(info["video_path"].is_null());
    let feats = info["features"].as_object().unwrap();
    for (k, d) in [
        ("timestamp", "float32"),
        ("frame_index", "int64"),
        ("episode_index", "int64"),
        ("index", "int64"),
        ("task_index", "int64"),
    ] {
        assert_eq!(feats[k]["dtype"], d, "{k}");
        assert_eq!(feats[k]["shape"], serde_json::json!([1]), "{k}");
    }
    assert_eq!(feats["action"]["dtype"], "float32");
    assert_eq!(feats["action"]["shape"], serde_json::json!([3]));
    assert_eq!(
        feats["action"]["names"],
        serde_json::json!(["a0", "a1", "a2"])
    );
    assert_eq!(feats["observation.state"]["shape"], serde_json::json!([4]));
    assert_eq!(feats["observation.flag"]["dtype"], "uint8");
    assert_eq!(
        feats["observation.tactile"]["shape"],
        serde_json::json!([6])
    );
    assert_eq!(
        feats["observation.tip.summary"]["shape"],
        serde_json::json!([8])
    );
    let img = &feats["observation.images.tip"];
    assert_eq!(img["dtype"], "image");
    assert_eq!(img["shape"], serde_json::json!([12, 16, 3]));
    assert_eq!(
        img["names"],
        serde_json::json!(["height", "width", "channels"])
    );

    // data/chunk-000/file-000.parquet: schema and episode index
    let (schema, batches, _) = read_parquet(&out.join("data/chunk-000/file-000.parquet"));
    let ty = |n: &str| schema.field_with_name(n).unwrap().data_type().clone();
    assert_eq!(ty("timestamp"), DataType::Float32);
    for c in ["frame_index", "episode_index", "index", "task_index"] {
        assert_eq!(ty(c), DataType::Int64, "{c}");
    }
    match ty("action") {
        DataType::FixedSizeList(item, 3) => assert_eq!(item.data_type(), &DataType::Float32),
        t => panic!("action is {t:?}"),
    }
    assert!(matches!(
        ty("observation.state"),
        DataType::FixedSizeList(_, 4)
    ));
    assert!(matches!(
        ty("observation.tip.summary"),
        DataType::FixedSizeList(_, 8)
    ));
    assert_eq!(ty("observation.flag"), DataType::UInt8);
    match ty("observation.images.tip") {
        DataType::Struct(f) => {
            assert_eq!(f[0].name(), "bytes");
            assert_eq!(f[0].data_type(), &DataType::Binary);
            assert_eq!(f[1].name(), "path");
        }
        t => panic!("image column is {t:?}"),
    }
    let rows: usize = batches.iter().map(|b| b.num_rows()).sum();
    assert_eq!(rows, 15);
    let ep = concat_i64(&batches, "episode_index");
    let want_ep: Vec<i64> = LENS
        .iter()
        .enumerate()
        .flat_map(|(e, &l)| std::iter::repeat_n(e as i64, l as usize))
        .collect();
    assert_eq!(ep, want_ep);
    assert_eq!(concat_i64(&batches, "index"), (0..15).collect::<Vec<i64>>());
    let fi = concat_i64(&batches, "frame_index");
    let want_fi: Vec<i64> = LENS.iter().flat_map(|&l| 0..l as i64).collect();
    assert_eq!(fi, want_fi);
    assert_eq!(concat_i64(&batches, "task_index"), vec![0; 15]);
    assert_eq!(
        concat_i64(&batches, "timestamp_ns")[5],
        1_000 + 5 * 100_000_000
    );
    // Values: frame 5's action and image round-trip.
    assert_eq!(batches.len(), 1, "15 rows read as one batch");
    let b1 = &batches[0]; // row 5 = episode 1, frame 1
    let action = b1
        .column_by_name("action")
        .unwrap()
        .as_any()
        .downcast_ref::<FixedSizeListArray>()
        .unwrap()
        .value(5);
    let action = action.as_any().downcast_ref::<Float32Array>().unwrap();
    assert_eq!(action.values().to_vec(), vec![-5.0, -6.0, -7.0]);
    let ts = b1
        .column_by_name("timestamp")
        .unwrap()
        .as_any()
        .downcast_ref::<Float32Array>()
        .unwrap();
    assert_eq!(ts.value(5), 0.1);
    let imgs = b1
        .column_by_name("observation.images.tip")
        .unwrap()
        .as_any()
        .downcast_ref::<StructArray>()
        .unwrap()
        .column(0)
        .as_any()
        .downcast_ref::<BinaryArray>()
        .unwrap()
        .value(5)
        .to_vec();
    let decoded = image::load_from_memory(&imgs).unwrap().to_rgb8();
    let want: Vec<u8> = (0..16 * 12 * 3).map(|i| pixel(5, i)).collect();
    assert_eq!(decoded.as_raw(), &want);

    // meta/episodes/chunk-000/file-000.parquet
    let (eschema, eb, _) = read_parquet(&out.join("meta/episodes/chunk-000/file-000.parquet"));
    for c in [
        "episode_index",
        "tasks",
        "length",
        "data/chunk_index",
        "data/file_index",
        "dataset_from_index",
        "dataset_to_index",
        "meta/episodes/chunk_index",
        "meta/episodes/file_index",
        "stats/action/mean",
        "stats/index/max",
    ] {
        assert!(eschema.field_with_name(c).is_ok(), "episodes lack {c}");
    }
    assert_eq!(concat_i64(&eb, "episode_index"), vec![0, 1, 2]);
    assert_eq!(concat_i64(&eb, "length"), vec![4, 6, 5]);
    assert_eq!(concat_i64(&eb, "dataset_from_index"), vec![0, 4, 10]);
    assert_eq!(concat_i64(&eb, "dataset_to_index"), vec![4, 10, 15]);
    assert_eq!(concat_i64(&eb, "data/file_index"), vec![0, 0, 0]);
    let tasks = eb[0]
        .column_by_name("tasks")
        .unwrap()
        .as_any()
        .downcast_ref::<ListArray>()
        .unwrap()
        .value(2);
    assert_eq!(
        tasks
            .as_any()
            .downcast_ref::<StringArray>()
            .unwrap()
            .value(0),
        "coin_standing"
    );

    // meta/tasks.parquet: the pandas index "task" → task_index
    let (_, tb, kv) = read_parquet(&out.join("meta/tasks.parquet"));
    assert_eq!(concat_i64(&tb, "task_index"), vec![0]);
    let t = tb[0].column_by_name("task").unwrap();
    assert_eq!(
        t.as_any().downcast_ref::<StringArray>().unwrap().value(0),
        "coin_standing"
    );
    // The pandas index must be in the Arrow schema embedded in the file (`ARROW:schema`, base64 of an
    // IPC message whose metadata strings are plain UTF-8): pyarrow reads it from there, and LeRobot's
    // `item["task"]` comes from that index. (The `parquet` crate's reader also merges the file's
    // key/value metadata into the schema, so reading it back through the crate cannot tell.)
    let embedded = kv
        .iter()
        .find(|(k, _)| k == "ARROW:schema")
        .map(|(_, v)| base64_decode(v))
        .expect("an embedded Arrow schema");
    let text = String::from_utf8_lossy(&embedded);
    let at = text
        .find("{\"index_columns\"")
        .expect("pandas metadata in ARROW:schema");
    let json_end = at + text[at..].find("\"pandas_version\"").unwrap();
    let json_end = json_end + text[json_end..].find('}').unwrap() + 1;
    let pandas: Value = serde_json::from_str(&text[at..json_end]).unwrap();
    assert_eq!(pandas["index_columns"], serde_json::json!(["task"]));

    // meta/stats.json
    let stats: Value =
        serde_json::from_slice(&std::fs::read(out.join("meta/stats.json")).unwrap()).unwrap();
    // LeRobot's shapes: one value per element, `count` one number (frames).
    for k in [
        "min", "max", "mean", "std", "q01", "q10", "q50", "q90", "q99",
    ] {
        assert_eq!(
            stats["action"][k].as_array().unwrap().len(),
            3,
            "action {k}"
        );
    }
    assert_eq!(stats["action"]["count"], serde_json::json!([15]));
    assert_eq!(stats["action"]["min"][0], -14.0);
    assert_eq!(stats["index"]["max"][0], 14.0);
    // Quantiles as LeRobot aggregates them: the count-weighted mean of each episode's quantile. action[0]
    // is −g over episodes g = 0..3, 4..9, 10..14, whose medians (order statistic ⌈n/2⌉) are −2, −7, −12:
    // (4·(−2) + 6·(−7) + 5·(−12)) / 15 = −110/15 (the median of all 15 frames would be −7).
    let q50 = stats["action"]["q50"][0].as_f64().unwrap();
    assert!((q50 - (-110.0 / 15.0)).abs() < 1e-12, "q50 {q50}");
    // Mean and std equal those of all frames: mean of −g over 0..14 is −7, population variance 280/15.
    let mean = stats["action"]["mean"][0].as_f64().unwrap();
    let std = stats["action"]["std"][0].as_f64().unwrap();
    assert!((mean + 7.0).abs() < 1e-12 && (std - (280.0f64 / 15.0).sqrt()).abs() < 1e-12);
    // Our recorded clock has statistics too (LeRobot keeps them for every numeric feature): frame g
    // was stamped 1,000 + g·0.1 s.
    assert_eq!(stats["timestamp_ns"]["min"][0], 1_000.0);
    assert_eq!(stats["timestamp_ns"]["max"][0], 1_000.0 + 14.0 * 1e8);
    assert_eq!(stats["timestamp_ns"]["count"], serde_json::json!([15]));
    // Images: per channel as [[x]], in [0, 1], counted in frames.
    let img = &stats["observation.images.tip"];
    assert_eq!(img["count"], serde_json::json!([15]));
    let m = &img["mean"];
    assert_eq!(m.as_array().unwrap().len(), 3);
    assert!(m[0][0][0].as_f64().unwrap() > 0.0 && m[0][0][0].as_f64().unwrap() < 1.0);

    let _ = std::fs::remove_dir_all(&out);
    assert!(matches!(
        export_lerobot(&ds, &dir, &opts),
        Err(fingereye_interop::InteropError::OutputExists(_))
    ));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cameras_become_mp4_when_ffmpeg_is_installed() {
    if !ffmpeg_available("the video export") {
        return;
    }
    let (dir, ds) = make_dataset("lerobot-video", 64, 64);
    let out = dir.with_extension("lerobot");
    let _ = std::fs::remove_dir_all(&out);
    let report = export_lerobot(&ds, &out, &ExportOptions::default()).unwrap();
    assert!(report.video_codec.is_some(), "{:?}", report.notes);
    let mp4 = out.join("videos/observation.images.tip/chunk-000/file-000.mp4");
    assert!(std::fs::metadata(&mp4).unwrap().len() > 0);
    let info: Value =
        serde_json::from_slice(&std::fs::read(out.join("meta/info.json")).unwrap()).unwrap();
    let v = &info["features"]["observation.images.tip"];
    assert_eq!(v["dtype"], "video");
    assert_eq!(v["info"]["video.fps"], 10);
    assert_eq!(v["info"]["video.pix_fmt"], "yuv420p");
    assert_eq!(
        info["video_path"],
        "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    );
    let (schema, _, _) = read_parquet(&out.join("data/chunk-000/file-000.parquet"));
    assert!(schema.field_with_name("observation.images.tip").is_err());
    let (_, eb, _) = read_parquet(&out.join("meta/episodes/chunk-000/file-000.parquet"));
    let to = eb[0]
        .column_by_name("videos/observation.images.tip/to_timestamp")
        .unwrap()
        .as_any()
        .downcast_ref::<arrow_array::Float64Array>()
        .unwrap()
        .values()
        .to_vec();
    assert_eq!(to, vec![0.4, 1.0, 1.5]);
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn without_obs_proprio_the_state_is_the_joints_then_the_wrist() {
    // What the twin and the rig record: joints and wrist, no obs/proprio.
    let dir = scratch("state");
    let spec = DatasetSpec {
        format_version: FORMAT_VERSION,
        task: "coin_standing".into(),
        robot: "xarm7+leap_hand".into(),
        record_rate_hz: 10.0,
        control_rate_hz: 10.0,
        software_version: "test".into(),
        cameras: vec![],
        arrays: vec![
            ArraySpec::vector("obs/joint_pos", Dtype::F32, &["j0", "j1", "j2"], "rad"),
            ArraySpec::vector("obs/wrist_pos", Dtype::F32, &["x", "y"], "m"),
            ArraySpec::vector("action", Dtype::F32, &["a0"], "rad"),
        ],
    };
    let mut ds = Dataset::create(&dir, &spec).unwrap();
    let joints = |g: u64| {
        (0..3)
            .map(|k| g as f32 + 0.25 * k as f32)
            .collect::<Vec<f32>>()
    };
    let wrist = |g: u64| vec![-(g as f32), 100.0 + g as f32];
    let mut g = 0u64;
    for len in [3u64, 4] {
        let mut wr = ds.begin_episode().unwrap();
        for _ in 0..len {
            let f = Frame::new(1_000 + g as i64 * 100_000_000)
                .with("obs/joint_pos", Values::F32(joints(g)))
                .with("obs/wrist_pos", Values::F32(wrist(g)))
                .with("action", Values::F32(vec![g as f32]));
            wr.append(&f).unwrap();
            g += 1;
        }
        wr.commit().unwrap();
    }
    let out = dir.with_extension("lerobot");
    let _ = std::fs::remove_dir_all(&out);
    let report = export_lerobot(&ds, &out, &ExportOptions::default()).unwrap();
    assert!(
        report
            .notes
            .iter()
            .any(|n| n.contains("observation.state = obs/joint_pos + obs/wrist_pos")),
        "{:?}",
        report.notes
    );
    let info: Value =
        serde_json::from_slice(&std::fs::read(out.join("meta/info.json")).unwrap()).unwrap();
    let state = &info["features"]["observation.state"];
    assert_eq!(state["dtype"], "float32");
    assert_eq!(state["shape"], serde_json::json!([5]));
    assert_eq!(
        state["names"],
        serde_json::json!(["j0", "j1", "j2", "x", "y"])
    );
    // The parquet column holds each frame's joints, then its wrist.
    let (_, batches, _) = read_parquet(&out.join("data/chunk-000/file-000.parquet"));
    let got: Vec<f32> = batches
        .iter()
        .flat_map(|b| {
            let col = b.column_by_name("observation.state").unwrap();
            let list = col.as_any().downcast_ref::<FixedSizeListArray>().unwrap();
            let v = list
                .values()
                .as_any()
                .downcast_ref::<Float32Array>()
                .unwrap();
            v.values().to_vec()
        })
        .collect();
    let want: Vec<f32> = (0..7)
        .flat_map(|g| [joints(g), wrist(g)].concat())
        .collect();
    assert_eq!(got, want);
    // Its statistics are those of the composed vector: component 3 is −g over g = 0..6.
    let stats: Value =
        serde_json::from_slice(&std::fs::read(out.join("meta/stats.json")).unwrap()).unwrap();
    assert_eq!(stats["observation.state"]["min"][3], -6.0);
    assert_eq!(stats["observation.state"]["max"][4], 106.0);
    drop(ds);
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&out);
}

/// The export and re-import folders beside `dir`, removed if left over.
fn fresh_outputs(dir: &Path) -> (PathBuf, PathBuf) {
    let (out, back) = (dir.with_extension("lerobot"), dir.with_extension("back"));
    remove_all(&[&out, &back]);
    (out, back)
}

fn remove_all(dirs: &[&Path]) {
    for d in dirs {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// Every array of every episode of `a` and `b`, bit for bit (`skip`: keys compared elsewhere).
fn assert_same_arrays(a: &Dataset, b: &Dataset, skip: &[&str]) {
    assert_eq!(a.episodes(), b.episodes());
    for key in a.array_keys() {
        if skip.contains(&key) {
            continue;
        }
        for e in 0..a.num_episodes() {
            let (x, y) = (
                a.read_episode(key, e).unwrap(),
                b.read_episode(key, e).unwrap(),
            );
            assert_eq!(x.shape, y.shape, "{key} episode {e}");
            assert!(x.values == y.values, "{key} episode {e} differs");
        }
    }
}

#[test]
fn ours_to_lerobot_to_ours_gives_identical_arrays() {
    let (dir, ds) = make_dataset("roundtrip-images", 16, 12);
    let (out, back) = fresh_outputs(&dir);
    let opts = ExportOptions {
        video: VideoMode::Images,
        ..ExportOptions::default()
    };
    export_lerobot(&ds, &out, &opts).unwrap();
    let report = import_lerobot(&out, &back, &LeRobotImportOptions::default()).unwrap();
    assert_eq!((report.episodes, report.frames), (3, 15));
    let got = Dataset::open_read_only(&back).unwrap();
    // The spec comes back whole (keys, dtypes, units, names, camera calibration), and every array,
    // timestamps included, is bit-identical.
    assert_eq!(got.spec().arrays, ds.spec().arrays);
    assert_eq!(got.spec().cameras, ds.spec().cameras);
    assert_eq!(got.spec().task, "coin_standing");
    assert_same_arrays(&ds, &got, &[]);
    assert!(got.array_keys().contains(&"timestamp_ns"));
    remove_all(&[&out, &back, &dir]);
}

#[test]
fn a_video_export_comes_back_frame_aligned_within_the_codec_error() {
    if !ffmpeg_available("the video import") {
        return;
    }
    let (dir, ds) = make_dataset("roundtrip-video", 64, 64);
    let (out, back) = fresh_outputs(&dir);
    let report = export_lerobot(&ds, &out, &ExportOptions::default()).unwrap();
    assert!(report.video_codec.is_some(), "{:?}", report.notes);
    let report = import_lerobot(&out, &back, &LeRobotImportOptions::default()).unwrap();
    assert!(
        report.notes.iter().any(|n| n.contains("lossy")),
        "{:?}",
        report.notes
    );
    let got = Dataset::open_read_only(&back).unwrap();
    assert_same_arrays(&ds, &got, &["obs/tip/rgb"]);
    // Frame alignment: every decoded frame is nearest to the frame recorded at its index (the test
    // pattern differs by 37 DN per frame), and within the codec's error of it.
    let want = ds.read_array("obs/tip/rgb", 0..15).unwrap();
    let have = got.read_array("obs/tip/rgb", 0..15).unwrap();
    let (Values::U8(want), Values::U8(have)) = (want.values, have.values) else {
        panic!("u8 images");
    };
    let n = 64 * 64 * 3;
    let mae = |a: &[u8], b: &[u8]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (f64::from(*x) - f64::from(*y)).abs())
            .sum::<f64>()
            / a.len() as f64
    };
    let mut worst: f64 = 0.0;
    for g in 0..15 {
        let frame = &have[g * n..(g + 1) * n];
        let errors: Vec<f64> = (0..15)
            .map(|k| mae(frame, &want[k * n..(k + 1) * n]))
            .collect();
        let nearest = (0..15)
            .min_by(|&a, &b| errors[a].total_cmp(&errors[b]))
            .unwrap();
        assert_eq!(
            nearest, g,
            "decoded frame {g}: errors against each recorded frame {errors:?}"
        );
        worst = worst.max(errors[g]);
    }
    println!("video round trip: worst per-frame mean absolute error {worst:.2} DN");
    remove_all(&[&out, &back, &dir]);
}

#[test]
fn a_dataset_we_did_not_write_is_mapped_by_its_feature_names() {
    let (dir, ds) = make_dataset("foreign", 16, 12);
    let (out, back) = fresh_outputs(&dir);
    let opts = ExportOptions {
        video: VideoMode::Images,
        include_derived: false,
        ..ExportOptions::default()
    };
    export_lerobot(&ds, &out, &opts).unwrap();
    // As another LeRobot writer leaves it: no fingereye block, no timestamp_ns.
    let info_path = out.join("meta/info.json");
    let mut info: Value = serde_json::from_slice(&std::fs::read(&info_path).unwrap()).unwrap();
    info.as_object_mut().unwrap().remove("fingereye");
    info["features"]
        .as_object_mut()
        .unwrap()
        .remove("timestamp_ns");
    std::fs::write(&info_path, serde_json::to_vec(&info).unwrap()).unwrap();
    let report = import_lerobot(&out, &back, &LeRobotImportOptions::default()).unwrap();
    let got = Dataset::open_read_only(&back).unwrap();
    let spec = got.spec();
    assert_eq!(
        spec.task, "coin_standing",
        "the task comes from meta/tasks.parquet"
    );
    assert_eq!(spec.robot, "leap_hand");
    assert_eq!(spec.record_rate_hz, 10.0);
    let cam = &spec.cameras[0];
    assert_eq!(
        (
            cam.name.as_str(),
            cam.role,
            cam.camera.width,
            cam.camera.height
        ),
        ("tip", CameraRole::Other, 16, 12)
    );
    assert!(report
        .notes
        .iter()
        .any(|n| n.contains("nominal intrinsics")));
    let proprio = spec.arrays.iter().find(|a| a.key == "obs/proprio").unwrap();
    assert_eq!(proprio.names, ["j0", "j1", "j2", "j3"]);
    // The 2-D tactile map was flattened by the export: it comes back as a vector of 6.
    let tactile = spec.arrays.iter().find(|a| a.key == "obs/tactile").unwrap();
    assert_eq!(tactile.shape, vec![6]);
    assert_same_arrays(&ds, &got, &["timestamp_ns", "obs/tactile"]);
    // Without timestamp_ns the clock is index / fps.
    let ts = got.read_array("timestamp_ns", 0..15).unwrap().values;
    assert_eq!(ts, Values::I64((0..15).map(|i| i * 100_000_000).collect()));
    remove_all(&[&out, &back, &dir]);
}

#[test]
fn an_older_or_broken_lerobot_dataset_is_refused_with_the_reason() {
    let (dir, ds) = make_dataset("refused", 16, 12);
    let out = dir.with_extension("lerobot");
    let _ = std::fs::remove_dir_all(&out);
    let opts = ExportOptions {
        video: VideoMode::Images,
        ..ExportOptions::default()
    };
    export_lerobot(&ds, &out, &opts).unwrap();
    let info_path = out.join("meta/info.json");
    let good = std::fs::read(&info_path).unwrap();
    let mut info: Value = serde_json::from_slice(&good).unwrap();
    info["codebase_version"] = "v2.1".into();
    std::fs::write(&info_path, serde_json::to_vec(&info).unwrap()).unwrap();
    let back = dir.with_extension("back");
    let err = import_lerobot(&out, &back, &LeRobotImportOptions::default()).unwrap_err();
    assert!(err.to_string().contains("only LeRobot v3.0"), "{err}");
    // An episode whose frames are missing from the data file.
    std::fs::write(&info_path, &good).unwrap();
    let eps = out.join("meta/episodes/chunk-000/file-000.parquet");
    let saved = std::fs::read(&eps).unwrap();
    std::fs::remove_file(out.join("data/chunk-000/file-000.parquet")).unwrap();
    let err = import_lerobot(&out, &back, &LeRobotImportOptions::default()).unwrap_err();
    assert!(err.to_string().contains("file-000.parquet"), "{err}");
    assert_eq!(std::fs::read(&eps).unwrap(), saved);
    remove_all(&[&out, &back, &dir]);
}
