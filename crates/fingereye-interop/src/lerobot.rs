//! Export to the LeRobot v3.0 layout (`huggingface/lerobot`, `CODEBASE_VERSION = "v3.0"`):
//!
//! ```text
//! meta/info.json                                  codebase_version, fps, features, totals, paths, splits
//! meta/stats.json                                 per feature: min, max, mean, std, count, q01 … q99
//! meta/tasks.parquet                              task (the pandas index) → task_index
//! meta/episodes/chunk-000/file-000.parquet        one row per episode (ranges, video spans, stats)
//! data/chunk-000/file-000.parquet                 every frame of every episode
//! videos/<video_key>/chunk-000/file-000.mp4       every frame of a camera (with ffmpeg), else
//!                                                 the images are `image` features in the data file
//! ```
//!
//! Feature names: `action` → `action`, `obs/proprio` → `observation.state` (without one,
//! `observation.state` is `obs/joint_pos` then `obs/wrist_pos`, side by side, with their component
//! names: what the twin and the rig record), `obs/<camera>/rgb` →
//! `observation.images.<camera>`, any other `obs/a/b` → `observation.a.b`, other keys with `/` → `.`.
//! Our recorded `timestamp_ns` (monotonic, ns) is exported as the feature `timestamp_ns`; LeRobot's
//! `timestamp` is `frame_index / fps` (what its video decoding expects). Arrays of more than one
//! dimension per frame (e.g. tactile maps `[8, 12]`) are flattened to 1-D features (shape `[96]`).
//! Derived arrays (the summary cache's `obs/<camera>/summary`) are exported as float32 features.
//! Everything goes into file 000 of chunk 000 (LeRobot rolls over to a new file beyond
//! `data_files_size_in_mb` / `video_files_size_in_mb`; its reader follows the per-episode file indices,
//! so one larger file is still read correctly).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::Arc;

use arrow_array::builder::{ListBuilder, StringBuilder};
use arrow_array::{
    ArrayRef, BinaryArray, FixedSizeListArray, Float32Array, Float64Array, Int64Array, RecordBatch,
    StringArray, StructArray, UInt16Array, UInt8Array,
};
use arrow_schema::{DataType, Field, Fields, Schema};
use fingereye_data::{Dataset, Dtype, Values};
use image::ImageEncoder;
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::WriterProperties;
use serde_json::{json, Value};

use crate::lerobot_stats::{self, FeatureStats};
use crate::{fresh_dir, io_err, InteropError};

/// LeRobot's codebase version written to `meta/info.json`.
pub const CODEBASE_VERSION: &str = "v3.0";
/// Episodes per chunk folder (`chunks_size`).
pub const CHUNKS_SIZE: u64 = 1000;
/// The data file path template.
pub const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
/// The video file path template.
pub const VIDEO_PATH: &str = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";
/// The first (and here only) data / video / episodes file.
pub const FILE_000: &str = "chunk-000/file-000";

/// How camera images are exported.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VideoMode {
    /// MP4 through `ffmpeg` when it is on PATH (and the image size suits the codec), else images.
    Auto,
    /// Always `image` features (PNG bytes in the data parquet).
    Images,
}

/// Export options.
#[derive(Debug, Clone)]
pub struct ExportOptions {
    /// Camera streams as video or images.
    pub video: VideoMode,
    /// Also export derived arrays (the summary cache's summaries).
    pub include_derived: bool,
    /// The ffmpeg executable.
    pub ffmpeg: PathBuf,
}

impl Default for ExportOptions {
    fn default() -> Self {
        Self {
            video: VideoMode::Auto,
            include_derived: true,
            ffmpeg: PathBuf::from("ffmpeg"),
        }
    }
}

/// What an export wrote.
#[derive(Debug, Clone)]
pub struct ExportReport {
    /// Episodes written.
    pub episodes: usize,
    /// Frames written.
    pub frames: u64,
    /// LeRobot feature names and their dtypes (`float32`, `image`, `video`, ...), in info.json order.
    pub features: Vec<(String, String)>,
    /// The video codec used (`av1`, `h264`), if any camera went to MP4.
    pub video_codec: Option<String>,
    /// The fps written (LeRobot's fps is an integer).
    pub fps: u64,
    /// Things the user should know (rounded fps, flattened shapes, cameras kept as images, ...).
    pub notes: Vec<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Numeric,
    Image,
    Video,
}

#[derive(Debug, Clone)]
struct Feature {
    key: String,
    /// Further keys whose values follow `key`'s in each frame (a feature composed of several arrays).
    more: Vec<String>,
    name: String,
    kind: Kind,
    dtype: Dtype,
    shape: Vec<u64>,
    names: Vec<String>,
}

impl Feature {
    fn frame_len(&self) -> usize {
        self.shape.iter().product::<u64>() as usize
    }
    fn lerobot_dtype(&self) -> &'static str {
        match self.kind {
            Kind::Image => "image",
            Kind::Video => "video",
            Kind::Numeric => dtype_name(self.dtype),
        }
    }
}

/// LeRobot's (numpy's) name of our dtype.
pub(crate) fn dtype_name(d: Dtype) -> &'static str {
    match d {
        Dtype::U8 => "uint8",
        Dtype::U16 => "uint16",
        Dtype::I64 => "int64",
        Dtype::F32 => "float32",
        Dtype::F64 => "float64",
    }
}

fn arrow_type(d: Dtype) -> DataType {
    match d {
        Dtype::U8 => DataType::UInt8,
        Dtype::U16 => DataType::UInt16,
        Dtype::I64 => DataType::Int64,
        Dtype::F32 => DataType::Float32,
        Dtype::F64 => DataType::Float64,
    }
}

/// The LeRobot feature name of our array key.
pub fn feature_name(key: &str) -> String {
    if key == "action" {
        return "action".into();
    }
    if key == "obs/proprio" {
        return "observation.state".into();
    }
    if let Some(rest) = key.strip_prefix("obs/") {
        if let Some(cam) = rest.strip_suffix("/rgb") {
            if !cam.contains('/') {
                return format!("observation.images.{cam}");
            }
        }
        return format!("observation.{}", rest.replace('/', "."));
    }
    key.replace('/', ".")
}

/// The proprioception of the twin and the rig, in this order, as LeRobot's `observation.state` when the
/// dataset has no `obs/proprio`: LeRobot's policies (ACT, diffusion) need that feature.
const STATE_PARTS: [&str; 2] = [
    fingereye_data::keys::JOINT_POS,
    fingereye_data::keys::WRIST_POS,
];

/// `observation.state` composed of the [`STATE_PARTS`] the dataset records, one vector per frame
/// with their component names; `None` when the dataset has its own `obs/proprio` or none of them.
fn composed_state(
    spec: &fingereye_data::DatasetSpec,
    features: &[Feature],
    notes: &mut Vec<String>,
) -> Option<Feature> {
    if features.iter().any(|f| f.name == "observation.state") {
        return None;
    }
    let parts: Vec<&fingereye_data::ArraySpec> = STATE_PARTS
        .iter()
        .filter_map(|k| spec.arrays.iter().find(|a| a.key == *k))
        .collect();
    let first = parts.first()?;
    let keys = |sep: &str| {
        parts
            .iter()
            .map(|a| a.key.as_str())
            .collect::<Vec<_>>()
            .join(sep)
    };
    if parts.iter().any(|a| a.dtype != first.dtype) {
        notes.push(format!(
            "observation.state not written: {} have different dtypes",
            keys(" and ")
        ));
        return None;
    }
    let len: u64 = parts.iter().map(|a| a.frame_len()).sum();
    let names = parts
        .iter()
        .flat_map(|a| {
            let n = a.frame_len() as usize;
            if a.names.len() == n {
                a.names.clone()
            } else {
                (0..n).map(|i| format!("{}_{i}", a.key)).collect()
            }
        })
        .collect();
    notes.push(format!(
        "observation.state = {} (no obs/proprio; LeRobot's policies read observation.state)",
        keys(" + ")
    ));
    Some(Feature {
        key: first.key.clone(),
        more: parts[1..].iter().map(|a| a.key.clone()).collect(),
        name: "observation.state".into(),
        kind: Kind::Numeric,
        dtype: first.dtype,
        shape: vec![len],
        names,
    })
}

/// Frames `r` of feature `f`: its array, or its arrays side by side per frame.
fn read_feature(
    ds: &Dataset,
    f: &Feature,
    r: std::ops::Range<u64>,
) -> Result<fingereye_data::ArrayData, InteropError> {
    let first = ds.read_array(&f.key, r.clone())?;
    if f.more.is_empty() {
        return Ok(first);
    }
    let n = (r.end - r.start) as usize;
    let mut parts = vec![first.values];
    for k in &f.more {
        parts.push(ds.read_array(k, r.clone())?.values);
    }
    let widths: Vec<usize> = parts.iter().map(|p| p.len() / n.max(1)).collect();
    let mixed = || InteropError::Source {
        path: ds.path().to_path_buf(),
        reason: format!("the arrays of {} have different dtypes", f.name),
    };
    // Each frame's values of every part, in part order.
    macro_rules! side_by_side {
        ($variant:ident) => {{
            let mut out = Vec::with_capacity(n * f.frame_len());
            let slices = parts
                .iter()
                .map(|p| match p {
                    Values::$variant(v) => Ok(v.as_slice()),
                    _ => Err(mixed()),
                })
                .collect::<Result<Vec<_>, _>>()?;
            for i in 0..n {
                for (s, &w) in slices.iter().zip(&widths) {
                    out.extend_from_slice(&s[i * w..(i + 1) * w]);
                }
            }
            Values::$variant(out)
        }};
    }
    let values = match f.dtype {
        Dtype::U8 => side_by_side!(U8),
        Dtype::U16 => side_by_side!(U16),
        Dtype::I64 => side_by_side!(I64),
        Dtype::F32 => side_by_side!(F32),
        Dtype::F64 => side_by_side!(F64),
    };
    Ok(fingereye_data::ArrayData {
        shape: vec![n as u64, f.frame_len() as u64],
        values,
    })
}

fn ffmpeg_codec(ffmpeg: &Path) -> Option<(&'static str, &'static str)> {
    let out = Command::new(ffmpeg)
        .args(["-hide_banner", "-encoders"])
        .stdin(Stdio::null())
        .stderr(Stdio::null())
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let has = |name: &str| text.split_whitespace().any(|w| w == name);
    if has("libsvtav1") {
        Some(("libsvtav1", "av1"))
    } else if has("libx264") {
        Some(("libx264", "h264"))
    } else if has("mpeg4") {
        Some(("mpeg4", "mpeg4"))
    } else {
        None
    }
}

fn values_to_f64(v: &Values) -> Vec<f64> {
    match v {
        Values::U8(x) => x.iter().map(|&a| f64::from(a)).collect(),
        Values::U16(x) => x.iter().map(|&a| f64::from(a)).collect(),
        Values::I64(x) => x.iter().map(|&a| a as f64).collect(),
        Values::F32(x) => x.iter().map(|&a| f64::from(a)).collect(),
        Values::F64(x) => x.clone(),
    }
}

fn primitive(v: Values) -> ArrayRef {
    match v {
        Values::U8(x) => Arc::new(UInt8Array::from(x)),
        Values::U16(x) => Arc::new(UInt16Array::from(x)),
        Values::I64(x) => Arc::new(Int64Array::from(x)),
        Values::F32(x) => Arc::new(Float32Array::from(x)),
        Values::F64(x) => Arc::new(Float64Array::from(x)),
    }
}

/// `fixed_size_list<item: T>[n]`, as HF `Sequence(length=n)` stores it.
fn list_field(n: usize, dtype: DataType) -> DataType {
    DataType::FixedSizeList(Arc::new(Field::new("item", dtype, true)), n as i32)
}

fn image_struct() -> DataType {
    DataType::Struct(Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ]))
}

fn parquet_err(path: &Path) -> impl Fn(parquet::errors::ParquetError) -> InteropError + '_ {
    move |e| InteropError::Parquet {
        path: path.to_path_buf(),
        source: Box::new(e),
    }
}

fn arrow_err(path: &Path) -> impl Fn(arrow_schema::ArrowError) -> InteropError + '_ {
    move |e| InteropError::Parquet {
        path: path.to_path_buf(),
        source: Box::new(e),
    }
}

fn writer_props(metadata: Vec<(String, String)>) -> WriterProperties {
    let kv = metadata
        .into_iter()
        .map(|(k, v)| parquet::file::metadata::KeyValue::new(k, v))
        .collect();
    WriterProperties::builder()
        .set_compression(Compression::ZSTD(ZstdLevel::default()))
        .set_key_value_metadata(Some(kv))
        .build()
}

fn write_parquet(
    path: &Path,
    batch: &RecordBatch,
    metadata: Vec<(String, String)>,
) -> Result<(), InteropError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    }
    let file = std::fs::File::create(path).map_err(io_err(path))?;
    let mut w = ArrowWriter::try_new(file, batch.schema(), Some(writer_props(metadata)))
        .map_err(parquet_err(path))?;
    w.write(batch).map_err(parquet_err(path))?;
    w.close().map_err(parquet_err(path))?;
    Ok(())
}

struct VideoWriter {
    path: PathBuf,
    child: Option<Child>,
    stdin: Option<ChildStdin>,
}

impl VideoWriter {
    fn start(
        ffmpeg: &Path,
        encoder: &str,
        path: PathBuf,
        w: u64,
        h: u64,
        fps: u64,
    ) -> Result<Self, InteropError> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        }
        let mut cmd = Command::new(ffmpeg);
        cmd.args(["-hide_banner", "-loglevel", "error", "-y", "-f", "rawvideo"])
            .args([
                "-pix_fmt",
                "rgb24",
                "-s",
                &format!("{w}x{h}"),
                "-r",
                &fps.to_string(),
            ])
            .args(["-i", "-", "-c:v", encoder, "-pix_fmt", "yuv420p", "-g", "2"]);
        if encoder != "mpeg4" {
            cmd.args(["-crf", "30"]);
        }
        let mut child = cmd
            .arg(&path)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(io_err(ffmpeg))?;
        let stdin = child.stdin.take();
        Ok(Self {
            path,
            child: Some(child),
            stdin,
        })
    }

    fn write(&mut self, frames: &[u8]) -> Result<(), InteropError> {
        let ok = match &mut self.stdin {
            Some(s) => s.write_all(frames).is_ok(),
            None => false,
        };
        if ok {
            Ok(())
        } else {
            // ffmpeg exited early: report its message.
            Err(self.wait().err().unwrap_or_else(|| InteropError::Ffmpeg {
                path: self.path.clone(),
                message: "ffmpeg stopped reading frames".into(),
            }))
        }
    }

    /// Closes ffmpeg's input and waits for it; an error carries its last stderr line.
    fn wait(&mut self) -> Result<(), InteropError> {
        self.stdin = None;
        let Some(child) = self.child.take() else {
            return Ok(());
        };
        let o = child.wait_with_output().map_err(io_err(&self.path))?;
        if o.status.success() {
            return Ok(());
        }
        Err(InteropError::Ffmpeg {
            path: self.path.clone(),
            message: String::from_utf8_lossy(&o.stderr)
                .lines()
                .last()
                .unwrap_or("ffmpeg failed")
                .to_string(),
        })
    }
}

/// Exports `ds` (its committed episodes) to a LeRobot v3.0 dataset in `out` (which must not exist or be
/// empty).
pub fn export_lerobot(
    ds: &Dataset,
    out: &Path,
    opts: &ExportOptions,
) -> Result<ExportReport, InteropError> {
    fresh_dir(out)?;
    let spec = ds.spec();
    let mut notes = Vec::new();
    let fps_f = spec.record_rate_hz;
    let fps = fps_f.round().max(1.0) as u64;
    if (fps as f64 - fps_f).abs() > 1e-9 {
        notes.push(format!(
            "record rate {fps_f} Hz written as fps {fps} (LeRobot's fps is an integer)"
        ));
    }
    let codec = match opts.video {
        VideoMode::Auto => ffmpeg_codec(&opts.ffmpeg),
        VideoMode::Images => None,
    };
    if opts.video == VideoMode::Auto && codec.is_none() {
        notes.push(format!(
            "{} not found (or without a usable encoder): cameras are image features",
            opts.ffmpeg.display()
        ));
    }
    let features = export_features(ds, opts, codec, &mut notes)?;

    // Video writers.
    let mut videos: BTreeMap<String, VideoWriter> = BTreeMap::new();
    if let Some((enc, _)) = codec {
        for f in features.iter().filter(|f| f.kind == Kind::Video) {
            let path = out
                .join("videos")
                .join(&f.name)
                .join(format!("{FILE_000}.mp4"));
            videos.insert(
                f.name.clone(),
                VideoWriter::start(&opts.ffmpeg, enc, path, f.shape[1], f.shape[0], fps)?,
            );
        }
    }

    // Data: one record batch per episode.
    let data_path = out.join("data").join(format!("{FILE_000}.parquet"));
    let schema = data_schema(&features);
    std::fs::create_dir_all(data_path.parent().unwrap_or(out)).map_err(io_err(out))?;
    let file = std::fs::File::create(&data_path).map_err(io_err(&data_path))?;
    let mut writer = ArrowWriter::try_new(file, schema.clone(), Some(writer_props(Vec::new())))
        .map_err(parquet_err(&data_path))?;

    let mut ep_stats: Vec<BTreeMap<String, FeatureStats>> = Vec::new();
    let episodes = ds.episodes();
    for (e, r) in episodes.iter().enumerate() {
        let (cols, this_ep) = episode_columns(ds, (e, r), fps, &features, &mut videos, &data_path)?;
        ep_stats.push(this_ep);
        let batch = RecordBatch::try_new(schema.clone(), cols).map_err(arrow_err(&data_path))?;
        writer.write(&batch).map_err(parquet_err(&data_path))?;
    }
    writer.close().map_err(parquet_err(&data_path))?;
    for v in videos.values_mut() {
        v.wait()?;
    }

    let n_total = ds.num_frames();
    // meta/stats.json: every feature over all episodes, combined as LeRobot combines episodes.
    let stats: serde_json::Map<String, Value> = lerobot_stats::aggregate_all(&ep_stats)
        .into_iter()
        .map(|(name, st)| (name, st.to_json()))
        .collect();
    let meta = out.join("meta");
    std::fs::create_dir_all(&meta).map_err(io_err(&meta))?;
    write_json(&meta.join("stats.json"), &Value::Object(stats))?;

    write_tasks(&meta, &spec.task)?;

    write_episodes_meta(&meta, &spec.task, &episodes, fps, &features, &ep_stats)?;

    let n_ep = episodes.len();
    let codec_name = codec.map(|(_, c)| c.to_string());
    write_info(
        &meta,
        spec,
        (n_ep, n_total),
        fps,
        &features,
        codec_name.as_deref(),
    )?;
    let has_video = features.iter().any(|f| f.kind == Kind::Video);
    let report_features = std::iter::once(("timestamp".to_string(), "float32".to_string()))
        .chain(
            features
                .iter()
                .map(|f| (f.name.clone(), f.lerobot_dtype().to_string())),
        )
        .collect();
    Ok(ExportReport {
        episodes: n_ep,
        frames: n_total,
        features: report_features,
        video_codec: if has_video { codec_name } else { None },
        fps,
        notes,
    })
}

/// The exported features: the spec's arrays in order (cameras as video or image features, the rest
/// numeric), the derived arrays when asked, and the composed `observation.state`.
fn export_features(
    ds: &Dataset,
    opts: &ExportOptions,
    codec: Option<(&'static str, &'static str)>,
    notes: &mut Vec<String>,
) -> Result<Vec<Feature>, InteropError> {
    let spec = ds.spec();
    let camera_keys: Vec<String> = spec
        .cameras
        .iter()
        .map(|c| fingereye_data::keys::rgb(&c.name))
        .collect();
    let mut features: Vec<Feature> = Vec::new();
    for a in &spec.arrays {
        let is_cam = camera_keys.contains(&a.key)
            && a.dtype == Dtype::U8
            && a.shape.len() == 3
            && a.shape[2] == 3;
        let kind = if is_cam {
            let (h, w) = (a.shape[0], a.shape[1]);
            match codec {
                Some((enc, _))
                    if h % 2 == 0 && w % 2 == 0 && (enc != "libsvtav1" || (h >= 64 && w >= 64)) =>
                {
                    Kind::Video
                }
                Some(_) => {
                    notes.push(format!(
                        "{}: {w}x{h} does not suit the video encoder; exported as images",
                        a.key
                    ));
                    Kind::Image
                }
                None => Kind::Image,
            }
        } else {
            Kind::Numeric
        };
        if kind == Kind::Numeric && a.shape.len() > 1 {
            notes.push(format!(
                "{} [{:?} per frame] flattened to shape [{}]",
                a.key,
                a.shape,
                a.frame_len()
            ));
        }
        features.push(Feature {
            key: a.key.clone(),
            more: Vec::new(),
            name: feature_name(&a.key),
            kind,
            dtype: a.dtype,
            shape: a.shape.clone(),
            names: a.names.clone(),
        });
    }
    if opts.include_derived {
        for key in ds.derived_keys() {
            let rows = ds.derived_rows(&key)?.unwrap_or(0);
            if rows < ds.num_frames() {
                notes.push(format!(
                    "{key}: only {rows} of {} rows computed; not exported (run fingereye cache)",
                    ds.num_frames()
                ));
                continue;
            }
            let probe = ds.read_derived(&key, 0..rows.min(1))?;
            features.push(Feature {
                name: feature_name(&key),
                key,
                more: Vec::new(),
                kind: Kind::Numeric,
                dtype: probe.values.dtype(),
                shape: probe.shape[1..].to_vec(),
                names: Vec::new(),
            });
        }
    }
    if let Some(state) = composed_state(spec, &features, notes) {
        features.push(state);
    }
    let mut seen = std::collections::BTreeSet::new();
    for f in &features {
        if !seen.insert(f.name.clone()) {
            return Err(InteropError::Source {
                path: ds.path().to_path_buf(),
                reason: format!("two arrays map to the LeRobot feature {:?}", f.name),
            });
        }
    }
    Ok(features)
}

/// The data file's schema: the default columns, then one per image or numeric feature.
fn data_schema(features: &[Feature]) -> Arc<Schema> {
    let mut fields = vec![
        Field::new("timestamp", DataType::Float32, false),
        Field::new("frame_index", DataType::Int64, false),
        Field::new("episode_index", DataType::Int64, false),
        Field::new("index", DataType::Int64, false),
        Field::new("task_index", DataType::Int64, false),
        Field::new("timestamp_ns", DataType::Int64, false),
    ];
    for f in features {
        match f.kind {
            Kind::Video => {}
            Kind::Image => fields.push(Field::new(&f.name, image_struct(), true)),
            Kind::Numeric if f.frame_len() == 1 => {
                fields.push(Field::new(&f.name, arrow_type(f.dtype), true))
            }
            Kind::Numeric => fields.push(Field::new(
                &f.name,
                list_field(f.frame_len(), arrow_type(f.dtype)),
                true,
            )),
        }
    }
    Arc::new(Schema::new(fields))
}

/// One episode's data columns (images PNG-encoded, video frames sent to their encoders) and its
/// per-feature statistics.
fn episode_columns(
    ds: &Dataset,
    (e, r): (usize, &std::ops::Range<u64>),
    fps: u64,
    features: &[Feature],
    videos: &mut BTreeMap<String, VideoWriter>,
    data_path: &Path,
) -> Result<(Vec<ArrayRef>, BTreeMap<String, FeatureStats>), InteropError> {
    let n = (r.end - r.start) as usize;
    let ts = match ds.read_array("timestamp_ns", r.clone())?.values {
        Values::I64(v) => v,
        other => {
            return Err(InteropError::Source {
                path: ds.path().to_path_buf(),
                reason: format!("timestamp_ns is {:?}, not i64", other.dtype()),
            })
        }
    };
    let frame_index: Vec<i64> = (0..n as i64).collect();
    let mut cols: Vec<ArrayRef> = vec![
        Arc::new(Float32Array::from_iter_values(
            frame_index.iter().map(|&i| (i as f64 / fps as f64) as f32),
        )),
        Arc::new(Int64Array::from(frame_index.clone())),
        Arc::new(Int64Array::from(vec![e as i64; n])),
        Arc::new(Int64Array::from_iter_values(
            (r.start..r.end).map(|i| i as i64),
        )),
        Arc::new(Int64Array::from(vec![0i64; n])),
        Arc::new(Int64Array::from(ts.clone())),
    ];
    let mut this_ep: BTreeMap<String, FeatureStats> = BTreeMap::new();
    for f in features {
        let data = read_feature(ds, f, r.clone())?;
        match f.kind {
            Kind::Video | Kind::Image => {
                let Values::U8(px) = &data.values else {
                    continue;
                };
                let mut h = [[0u64; 256]; 3];
                for (i, &b) in px.iter().enumerate() {
                    h[i % 3][b as usize] += 1;
                }
                this_ep.insert(f.name.clone(), FeatureStats::of_histograms(&h, n as u64));
                if f.kind == Kind::Video {
                    if let Some(v) = videos.get_mut(&f.name) {
                        v.write(px)?;
                    }
                    continue;
                }
                let (hh, ww) = (f.shape[0] as u32, f.shape[1] as u32);
                let mut pngs: Vec<Vec<u8>> = Vec::with_capacity(n);
                for frame in px.chunks_exact(f.frame_len()) {
                    let mut buf = Vec::new();
                    image::codecs::png::PngEncoder::new(&mut buf)
                        .write_image(frame, ww, hh, image::ExtendedColorType::Rgb8)
                        .map_err(|source| InteropError::Png {
                            path: data_path.to_path_buf(),
                            key: f.key.clone(),
                            source,
                        })?;
                    pngs.push(buf);
                }
                let bytes = BinaryArray::from_iter_values(pngs.iter().map(|b| b.as_slice()));
                let paths = StringArray::from(vec![None::<&str>; n]);
                let DataType::Struct(sf) = image_struct() else {
                    unreachable!("image_struct is a struct")
                };
                cols.push(Arc::new(
                    StructArray::try_new(sf, vec![Arc::new(bytes), Arc::new(paths)], None)
                        .map_err(arrow_err(data_path))?,
                ));
            }
            Kind::Numeric => {
                let len = f.frame_len();
                let flat = values_to_f64(&data.values);
                let mut per_elem: Vec<Vec<f64>> = vec![Vec::with_capacity(n); len];
                for (i, v) in flat.iter().enumerate() {
                    per_elem[i % len].push(*v);
                }
                this_ep.insert(f.name.clone(), FeatureStats::of_columns(&per_elem));
                let prim = primitive(data.values);
                if len == 1 {
                    cols.push(prim);
                } else {
                    let item = Arc::new(Field::new("item", arrow_type(f.dtype), true));
                    cols.push(Arc::new(
                        FixedSizeListArray::try_new(item, len as i32, prim, None)
                            .map_err(arrow_err(data_path))?,
                    ));
                }
            }
        }
    }
    // Stats of the default features, per episode.
    let idx: Vec<f64> = (r.start..r.end).map(|i| i as f64).collect();
    let fi: Vec<f64> = (0..n).map(|i| i as f64).collect();
    // The timestamp as stored (f32), so that its statistics are those of the column.
    this_ep.insert(
        "timestamp".into(),
        FeatureStats::of_columns(&[fi.iter().map(|i| (i / fps as f64) as f32 as f64).collect()]),
    );
    this_ep.insert(
        "frame_index".into(),
        FeatureStats::of_columns(std::slice::from_ref(&fi)),
    );
    this_ep.insert(
        "episode_index".into(),
        FeatureStats::of_columns(&[vec![e as f64; n]]),
    );
    this_ep.insert("index".into(), FeatureStats::of_columns(&[idx]));
    // LeRobot keeps statistics of every numeric feature, our recorded clock included.
    let ts_f: Vec<f64> = ts.iter().map(|&t| t as f64).collect();
    this_ep.insert(
        "timestamp_ns".into(),
        FeatureStats::of_columns(std::slice::from_ref(&ts_f)),
    );
    this_ep.insert(
        "task_index".into(),
        FeatureStats::of_columns(&[vec![0.0; n]]),
    );
    Ok((cols, this_ep))
}

/// `meta/tasks.parquet`: the one task.
fn write_tasks(meta: &Path, task: &str) -> Result<(), InteropError> {
    // meta/tasks.parquet: the pandas index `task` → task_index. The pandas metadata goes on the Arrow
    // schema, so that it is inside the embedded `ARROW:schema`, which is where pyarrow (and so LeRobot's
    // `pd.read_parquet`) looks; in the file's key/value metadata alone it is ignored and the tasks come
    // back numbered, `item["task"]` an int.
    let pandas = json!({
        "index_columns": ["task"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": null},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": null}
        ],
        "creator": {"library": "fingereye", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.3"
    });
    let tasks_schema = Arc::new(Schema::new_with_metadata(
        vec![
            Field::new("task_index", DataType::Int64, true),
            Field::new("task", DataType::Utf8, true),
        ],
        std::collections::HashMap::from([("pandas".to_string(), pandas.to_string())]),
    ));
    let tasks_path = meta.join("tasks.parquet");
    let tasks = RecordBatch::try_new(
        tasks_schema,
        vec![
            Arc::new(Int64Array::from(vec![0i64])),
            Arc::new(StringArray::from(vec![task])),
        ],
    )
    .map_err(arrow_err(&tasks_path))?;
    write_parquet(&tasks_path, &tasks, Vec::new())?;
    Ok(())
}

/// `meta/episodes/chunk-000/file-000.parquet`: per episode its extent, video time span and statistics.
fn write_episodes_meta(
    meta: &Path,
    task: &str,
    episodes: &[std::ops::Range<u64>],
    fps: u64,
    features: &[Feature],
    ep_stats: &[BTreeMap<String, FeatureStats>],
) -> Result<(), InteropError> {
    let ep_path = meta.join("episodes").join(format!("{FILE_000}.parquet"));
    let n_ep = episodes.len();
    let mut ep_fields = vec![
        Field::new("episode_index", DataType::Int64, true),
        Field::new(
            "tasks",
            DataType::List(Arc::new(Field::new("item", DataType::Utf8, true))),
            true,
        ),
        Field::new("length", DataType::Int64, true),
        Field::new("data/chunk_index", DataType::Int64, true),
        Field::new("data/file_index", DataType::Int64, true),
        Field::new("dataset_from_index", DataType::Int64, true),
        Field::new("dataset_to_index", DataType::Int64, true),
    ];
    let mut tasks_b = ListBuilder::new(StringBuilder::new());
    for _ in 0..n_ep {
        tasks_b.values().append_value(task);
        tasks_b.append(true);
    }
    let zeros = || -> ArrayRef { Arc::new(Int64Array::from(vec![0i64; n_ep])) };
    let mut ep_cols: Vec<ArrayRef> = vec![
        Arc::new(Int64Array::from_iter_values(0..n_ep as i64)),
        Arc::new(tasks_b.finish()),
        Arc::new(Int64Array::from_iter_values(
            episodes.iter().map(|r| (r.end - r.start) as i64),
        )),
        zeros(),
        zeros(),
        Arc::new(Int64Array::from_iter_values(
            episodes.iter().map(|r| r.start as i64),
        )),
        Arc::new(Int64Array::from_iter_values(
            episodes.iter().map(|r| r.end as i64),
        )),
    ];
    for f in features.iter().filter(|f| f.kind == Kind::Video) {
        let k = &f.name;
        ep_fields.push(Field::new(
            format!("videos/{k}/chunk_index"),
            DataType::Int64,
            true,
        ));
        ep_fields.push(Field::new(
            format!("videos/{k}/file_index"),
            DataType::Int64,
            true,
        ));
        ep_fields.push(Field::new(
            format!("videos/{k}/from_timestamp"),
            DataType::Float64,
            true,
        ));
        ep_fields.push(Field::new(
            format!("videos/{k}/to_timestamp"),
            DataType::Float64,
            true,
        ));
        ep_cols.push(zeros());
        ep_cols.push(zeros());
        ep_cols.push(Arc::new(Float64Array::from_iter_values(
            episodes.iter().map(|r| r.start as f64 / fps as f64),
        )));
        ep_cols.push(Arc::new(Float64Array::from_iter_values(
            episodes.iter().map(|r| r.end as f64 / fps as f64),
        )));
    }
    ep_fields.push(Field::new(
        "meta/episodes/chunk_index",
        DataType::Int64,
        true,
    ));
    ep_fields.push(Field::new(
        "meta/episodes/file_index",
        DataType::Int64,
        true,
    ));
    ep_cols.push(zeros());
    ep_cols.push(zeros());
    // Flattened per-episode stats of the numeric and default features.
    let stat_features: Vec<String> = [
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
        "timestamp_ns",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain(
        features
            .iter()
            .filter(|f| f.kind == Kind::Numeric)
            .map(|f| f.name.clone()),
    )
    .collect();
    for name in &stat_features {
        let quantile_names = lerobot_stats::QUANTILES.map(|(_, n)| n);
        for stat in ["min", "max", "mean", "std", "count"]
            .into_iter()
            .chain(quantile_names)
        {
            let is_count = stat == "count";
            let item = if is_count {
                DataType::Int64
            } else {
                DataType::Float64
            };
            ep_fields.push(Field::new(
                format!("stats/{name}/{stat}"),
                DataType::List(Arc::new(Field::new("item", item.clone(), true))),
                true,
            ));
            let lists = ep_stats
                .iter()
                .map(|s| s.get(name).and_then(|st| st.stat(stat)));
            if is_count {
                // Counts are frame counts: whole numbers well inside f64's exact range.
                let values_i: Vec<Option<Vec<Option<i64>>>> = lists
                    .map(|l| l.map(|l| l.iter().map(|&c| Some(c as i64)).collect()))
                    .collect();
                ep_cols.push(Arc::new(arrow_array::ListArray::from_iter_primitive::<
                    arrow_array::types::Int64Type,
                    _,
                    _,
                >(values_i)));
            } else {
                let values_f: Vec<Option<Vec<Option<f64>>>> = lists
                    .map(|l| l.map(|l| l.iter().map(|&v| v.is_finite().then_some(v)).collect()))
                    .collect();
                ep_cols.push(Arc::new(arrow_array::ListArray::from_iter_primitive::<
                    arrow_array::types::Float64Type,
                    _,
                    _,
                >(values_f)));
            }
        }
    }
    let ep_batch = RecordBatch::try_new(Arc::new(Schema::new(ep_fields)), ep_cols)
        .map_err(arrow_err(&ep_path))?;
    write_parquet(&ep_path, &ep_batch, Vec::new())?;
    Ok(())
}

/// `meta/info.json`: the features, paths and counts, and our own spec with the key of each feature.
fn write_info(
    meta: &Path,
    spec: &fingereye_data::DatasetSpec,
    (n_ep, n_total): (usize, u64),
    fps: u64,
    features: &[Feature],
    codec_name: Option<&str>,
) -> Result<(), InteropError> {
    let mut feats = serde_json::Map::new();
    let scalar = |d: &str| json!({"dtype": d, "shape": [1], "names": null});
    feats.insert("timestamp".into(), scalar("float32"));
    feats.insert("frame_index".into(), scalar("int64"));
    feats.insert("episode_index".into(), scalar("int64"));
    feats.insert("index".into(), scalar("int64"));
    feats.insert("task_index".into(), scalar("int64"));
    feats.insert("timestamp_ns".into(), scalar("int64"));
    for f in features {
        let v = match f.kind {
            Kind::Numeric => {
                let names = if f.names.len() == f.frame_len() && !f.names.is_empty() {
                    json!(f.names)
                } else {
                    Value::Null
                };
                json!({"dtype": f.lerobot_dtype(), "shape": [f.frame_len()], "names": names})
            }
            Kind::Image => json!({
                "dtype": "image",
                "shape": [f.shape[0], f.shape[1], 3],
                "names": ["height", "width", "channels"],
            }),
            Kind::Video => json!({
                "dtype": "video",
                "shape": [f.shape[0], f.shape[1], 3],
                "names": ["height", "width", "channels"],
                "info": {
                    "video.height": f.shape[0],
                    "video.width": f.shape[1],
                    "video.codec": codec_name,
                    "video.pix_fmt": "yuv420p",
                    "video.is_depth_map": false,
                    "video.fps": fps,
                    "video.channels": 3,
                    "has_audio": false
                }
            }),
        };
        feats.insert(f.name.clone(), v);
    }
    let has_video = features.iter().any(|f| f.kind == Kind::Video);
    // Our spec and which feature holds which array, so that `import_lerobot` gives the dataset back
    // with its own keys, units and calibrations (LeRobot ignores keys of info.json it does not know).
    let keys: serde_json::Map<String, Value> = features
        .iter()
        .filter(|f| f.more.is_empty() && spec.arrays.iter().any(|a| a.key == f.key))
        .map(|f| (f.name.clone(), json!(f.key)))
        .collect();
    let fingereye = json!({"spec": spec, "keys": keys});
    let info = json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": spec.robot,
        "total_episodes": n_ep,
        "total_frames": n_total,
        "total_tasks": 1,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": fps,
        "splits": {"train": format!("0:{n_ep}")},
        "data_path": DATA_PATH,
        "video_path": if has_video { json!(VIDEO_PATH) } else { Value::Null },
        "features": Value::Object(feats),
        "fingereye": fingereye,
    });
    write_json(&meta.join("info.json"), &info)?;
    Ok(())
}

fn write_json(path: &Path, v: &Value) -> Result<(), InteropError> {
    let text = serde_json::to_string_pretty(v).map_err(|source| InteropError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    std::fs::write(path, text).map_err(io_err(path))
}
