//! Import of the reference implementation's zarr layout (the authors' `pickle2zarr.py` / `pkl2zarr.py`,
//! zarr v2; `reference-impl.md` §4.5 and §6.6) into our dataset.
//!
//! Source layout: `data/obs/rgb_images` (N, n_cam, 3, H, W) u8 (CHW per camera),
//! `data/obs/rs_rgb_images` (N, 1, 3, H, W), `data/obs/all_qpos` (N, ds), `data/actions/original_actions`
//! (N, da), optionally `data/obs/abs_tag_transforms`, `tag_ori`, `current_transforms`, `qpos`,
//! `coin_pose`, `data/actions/delta_actions`, and any other per-frame array; `meta/episode_ends` (int64,
//! exclusive ends); `meta/rgb_camera_name_list`, `meta/rs_camera_name_list` (strings, optional).
//! Uncompressed, blosc, zstd or gzip chunks are read (through zarrs).
//!
//! What the import does about the layout's known problems:
//! - **No timestamps**: frames get synthesized monotonic timestamps at the given rate (default 10 Hz, the
//!   authors' `record_frequency`); every episode's metadata says so (`timestamps: "synthesized"`).
//! - **Unsorted episode order** (the converter globbed pickles without sorting): the stored order is kept
//!   (nothing in the store can recover the recording order) and each episode records its
//!   `source_episode` index.
//! - Per-frame uncompressed chunks: ours are zstd-compressed and sized for reading.
//! - `*_radio` arrays (RADIO summaries of another backbone) are not imported; run `fingereye cache`.
//!
//! Key mapping: `obs/all_qpos` → `obs/proprio`, `actions/original_actions` → `action`,
//! `actions/delta_actions` → `action_delta`, `obs/abs_tag_transforms` → `obs/tag_transforms`,
//! `obs/current_transforms` → `obs/link_transforms`, images → `obs/<camera>/rgb` (HWC); any other
//! `data/<key>` keeps `<key>`.

// zarrs takes one range per dimension: a 1-D subset is an array of one range.
#![allow(clippy::single_range_in_vec_init)]

use std::ops::Range;
use std::path::Path;
use std::sync::Arc;

use fingereye_data::{
    ArraySpec, CameraModel, CameraRole, CameraSpec, Dataset, DatasetSpec, Dtype, Frame, Values,
    FORMAT_VERSION,
};
use zarrs::array::{data_type, Array, DataType};
use zarrs::filesystem::FilesystemStore;

use crate::{source_err, source_part, InteropError};

/// Import options.
#[derive(Debug, Clone)]
pub struct ImportOptions {
    /// Rate (Hz) of the synthesized timestamps (the layout records none).
    pub rate_hz: f64,
    /// Task name for our spec.
    pub task: String,
    /// Robot description for our spec.
    pub robot: String,
}

impl Default for ImportOptions {
    fn default() -> Self {
        Self {
            rate_hz: 10.0,
            task: "imported".into(),
            robot: "xarm7+leap_hand".into(),
        }
    }
}

/// What an import did.
#[derive(Debug, Clone, Default)]
pub struct ImportReport {
    /// Episodes imported (in the stored order).
    pub episodes: usize,
    /// Frames imported.
    pub frames: u64,
    /// Cameras created (our names, from the store's name lists when readable).
    pub cameras: Vec<String>,
    /// Source array → our key(s).
    pub arrays: Vec<(String, String)>,
    /// Source arrays not imported, with the reason.
    pub skipped: Vec<(String, String)>,
    /// Things to know about the result.
    pub notes: Vec<String>,
}

type Store = Arc<FilesystemStore>;

/// A source array: its path below the store root, shape and element type.
struct Source {
    path: String,
    array: Array<FilesystemStore>,
}

/// Walks `root` for array metadata (zarr v2 `.zarray` or v3 `zarr.json` with `node_type` array).
fn find_arrays(root: &Path, rel: &Path, out: &mut Vec<String>) {
    let Ok(entries) = std::fs::read_dir(root.join(rel)) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if !p.is_dir() {
            continue;
        }
        let sub = rel.join(e.file_name());
        let v2 = p.join(".zarray").is_file();
        let v3 = std::fs::read(p.join("zarr.json"))
            .ok()
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
            .is_some_and(|v| v["node_type"] == "array");
        if v2 || v3 {
            out.push(sub.to_string_lossy().replace('\\', "/"));
        } else {
            find_arrays(root, &sub, out);
        }
    }
}

fn our_dtype(d: &DataType) -> Option<(Dtype, &'static str)> {
    let table: [(DataType, Dtype, &'static str); 11] = [
        (data_type::uint8(), Dtype::U8, "uint8"),
        (data_type::bool(), Dtype::U8, "bool"),
        (data_type::uint16(), Dtype::U16, "uint16"),
        (data_type::int8(), Dtype::I64, "int8"),
        (data_type::int16(), Dtype::I64, "int16"),
        (data_type::int32(), Dtype::I64, "int32"),
        (data_type::int64(), Dtype::I64, "int64"),
        (data_type::uint32(), Dtype::I64, "uint32"),
        (data_type::float32(), Dtype::F32, "float32"),
        (data_type::float64(), Dtype::F64, "float64"),
        (data_type::float16(), Dtype::F32, "float16"),
    ];
    table
        .into_iter()
        .find(|(t, _, _)| t == d)
        .map(|(_, o, n)| (o, n))
}

/// Reads `ranges` of `a` converted to our dtype.
/// Reads `ranges` of the source array `s` of the store at `src`, widened to our element types.
fn read(src: &Path, s: &Source, ranges: &[Range<u64>]) -> Result<Values, InteropError> {
    let (a, path) = (&s.array, &s.path);
    let d = a.data_type().clone();
    let e = |e: zarrs::array::ArrayError| source_part(src, path, e);
    Ok(if d == data_type::uint8() {
        Values::U8(a.retrieve_array_subset::<Vec<u8>>(&ranges).map_err(e)?)
    } else if d == data_type::bool() {
        Values::U8(
            a.retrieve_array_subset::<Vec<bool>>(&ranges)
                .map_err(e)?
                .into_iter()
                .map(u8::from)
                .collect(),
        )
    } else if d == data_type::uint16() {
        Values::U16(a.retrieve_array_subset::<Vec<u16>>(&ranges).map_err(e)?)
    } else if d == data_type::int8() {
        Values::I64(
            a.retrieve_array_subset::<Vec<i8>>(&ranges)
                .map_err(e)?
                .into_iter()
                .map(i64::from)
                .collect(),
        )
    } else if d == data_type::int16() {
        Values::I64(
            a.retrieve_array_subset::<Vec<i16>>(&ranges)
                .map_err(e)?
                .into_iter()
                .map(i64::from)
                .collect(),
        )
    } else if d == data_type::int32() {
        Values::I64(
            a.retrieve_array_subset::<Vec<i32>>(&ranges)
                .map_err(e)?
                .into_iter()
                .map(i64::from)
                .collect(),
        )
    } else if d == data_type::int64() {
        Values::I64(a.retrieve_array_subset::<Vec<i64>>(&ranges).map_err(e)?)
    } else if d == data_type::uint32() {
        Values::I64(
            a.retrieve_array_subset::<Vec<u32>>(&ranges)
                .map_err(e)?
                .into_iter()
                .map(i64::from)
                .collect(),
        )
    } else if d == data_type::float32() {
        Values::F32(a.retrieve_array_subset::<Vec<f32>>(&ranges).map_err(e)?)
    } else if d == data_type::float64() {
        Values::F64(a.retrieve_array_subset::<Vec<f64>>(&ranges).map_err(e)?)
    } else {
        return Err(source_err(
            src,
            format!("{path}: unsupported data type {d}"),
        ));
    })
}

fn full(shape: &[u64], frames: Range<u64>) -> Vec<Range<u64>> {
    std::iter::once(frames)
        .chain(shape[1..].iter().map(|&d| 0..d))
        .collect()
}

fn sanitize(name: &str) -> String {
    let s: String = name
        .trim()
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() {
        "camera".into()
    } else {
        s
    }
}

/// The camera names (a vlen-utf8 object array), `None` when missing or unreadable.
fn read_names(src: &Path, store: &Store, path: &str) -> Option<Vec<String>> {
    let a = Array::open(store.clone(), &format!("/{path}")).ok()?;
    let n = *a.shape().first()?;
    // zarrs 0.23's vlen decoder slices past a chunk whose element lengths overrun it (a panic found by
    // fuzz/reference_import): chunks stored uncompressed, as the authors write them, are checked first,
    // and a decoder panic on a compressed one is caught.
    if !uncompressed_vlen_chunks_are_framed(&src.join(path)) {
        return None;
    }
    let r = [0..n];
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        a.retrieve_array_subset::<Vec<String>>(&r).ok().or_else(|| {
            // The authors' converter stores the lists as numpy str arrays (`<U…`): fixed-length
            // UTF-32, padded with NULs.
            a.retrieve_array_subset::<Vec<Vec<char>>>(&r)
                .ok()
                .map(|names| {
                    names
                        .into_iter()
                        .map(|c| c.into_iter().take_while(|&ch| ch != '\0').collect())
                        .collect()
                })
        })
    }))
    .ok()
    .flatten()
}

/// For a 1-D zarr v2 array without a compressor: whether every stored chunk is a well-formed
/// vlen-utf8 chunk of the chunk's size (u32 count, then u32 length and the bytes per element, nothing
/// after). True when the array is compressed or its `.zarray` unreadable (left to the decoder).
fn uncompressed_vlen_chunks_are_framed(dir: &Path) -> bool {
    let Ok(text) = std::fs::read_to_string(dir.join(".zarray")) else {
        return true;
    };
    let Ok(meta) = serde_json::from_str::<serde_json::Value>(&text) else {
        return true;
    };
    let (Some(n), Some(c)) = (
        meta["shape"].get(0).and_then(serde_json::Value::as_u64),
        meta["chunks"].get(0).and_then(serde_json::Value::as_u64),
    ) else {
        return true;
    };
    // Only object arrays (`|O`, vlen-utf8) have the framing; numpy str arrays are fixed-length.
    if meta["dtype"].as_str() != Some("|O") || !meta["compressor"].is_null() || c == 0 {
        return true;
    }
    (0..n.div_ceil(c)).all(|i| match std::fs::read(dir.join(i.to_string())) {
        Ok(bytes) => vlen_framed(&bytes, c),
        Err(_) => true,
    })
}

/// Whether `bytes` is exactly a vlen-utf8 chunk of `count` elements.
fn vlen_framed(bytes: &[u8], count: u64) -> bool {
    let word = |at: usize| -> Option<u64> {
        let b = bytes.get(at..at.checked_add(4)?)?;
        Some(u64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])))
    };
    if word(0) != Some(count) {
        return false;
    }
    let mut at = 4usize;
    for _ in 0..count {
        let Some(len) = word(at).and_then(|l| usize::try_from(l).ok()) else {
            return false;
        };
        at = match at.checked_add(4).and_then(|a| a.checked_add(len)) {
            Some(end) if end <= bytes.len() => end,
            _ => return false,
        };
    }
    at == bytes.len()
}

/// A camera of the source: which image array, which slot in it, our name and spec.
struct Camera {
    source: usize,
    slot: u64,
    hwc: bool,
    key: String,
    spec: CameraSpec,
}

/// The authors' calibration of their index-finger tip eye (640 × 480) scaled to `w`×`h` when the aspect
/// matches (`true`), otherwise the nominal 120° pinhole view without distortion (`false`): the camera to assume
/// for tip-eye images that come without one.
pub fn reference_tip_eye(w: u32, h: u32) -> (CameraModel, bool) {
    let i = intrinsics("i_tip", w, h);
    let calibrated = i.distortion != [0.0; 5];
    (i, calibrated)
}

/// Nominal intrinsics at `w`×`h`: the tip eyes' calibrations of the reference config (640×480, scaled),
/// otherwise a 120° horizontal field of view centred, no distortion.
fn intrinsics(name: &str, w: u32, h: u32) -> CameraModel {
    let s = f64::from(w) / 640.0;
    let table = [
        (
            "i_tip",
            346.2013,
            345.4282,
            323.4810,
            222.2400,
            [-0.07940, 0.06302, -0.005239, 0.000907, -0.03785],
        ),
        (
            "m_tip",
            351.9166,
            350.3317,
            334.6598,
            229.3330,
            [-0.10122, 0.07904, 0.004250, 0.003450, -0.04636],
        ),
        (
            "t_tip",
            341.9500,
            342.4871,
            336.4566,
            220.4004,
            [-0.14676, 0.13713, -0.006448, 0.007438, -0.08850],
        ),
    ];
    if (f64::from(h) / 480.0 - s).abs() < 1e-9 {
        if let Some((_, fx, fy, cx, cy, d)) = table.iter().find(|t| t.0 == name) {
            let calibrated = CameraModel {
                width: 640,
                height: 480,
                fx: *fx,
                fy: *fy,
                cx: *cx,
                cy: *cy,
                distortion: *d,
            };
            return calibrated.scaled(w, h);
        }
    }
    let f = f64::from(w) / 2.0 / (60f64.to_radians()).tan();
    CameraModel {
        width: w,
        height: h,
        fx: f,
        fy: f,
        cx: (f64::from(w) - 1.0) / 2.0,
        cy: (f64::from(h) - 1.0) / 2.0,
        distortion: [0.0; 5],
    }
}

fn role_and_module(name: &str, wrist: bool) -> (CameraRole, Option<String>) {
    if wrist {
        return (CameraRole::Wrist, None);
    }
    let module = match name.chars().next() {
        Some('i') => Some("index"),
        Some('m') => Some("middle"),
        Some('t') => Some("thumb"),
        Some('r') => Some("ring"),
        _ => None,
    };
    let role = if name.ends_with("tip") {
        CameraRole::FingertipTip
    } else if name.ends_with("root") {
        CameraRole::FingertipRoot
    } else {
        CameraRole::Other
    };
    let module = if role == CameraRole::Other {
        None
    } else {
        module.map(str::to_string)
    };
    (role, module)
}

fn renamed(key: &str) -> String {
    match key {
        "obs/all_qpos" => "obs/proprio".into(),
        "actions/original_actions" => "action".into(),
        "actions/delta_actions" => "action_delta".into(),
        "obs/abs_tag_transforms" => "obs/tag_transforms".into(),
        "obs/current_transforms" => "obs/link_transforms".into(),
        k => k.to_string(),
    }
}

/// Imports the reference-layout zarr store `src` into a new dataset at `out`.
pub fn import_reference_zarr(
    src: &Path,
    out: &Path,
    opts: &ImportOptions,
) -> Result<ImportReport, InteropError> {
    if !(opts.rate_hz.is_finite() && opts.rate_hz > 0.0) {
        return Err(source_err(
            src,
            format!("rate {} Hz must be positive", opts.rate_hz),
        ));
    }
    let store: Store =
        Arc::new(FilesystemStore::new(src).map_err(|e| source_part(src, "the store", e))?);
    let mut report = ImportReport::default();
    let ends = read_episode_ends(src, &store)?;
    let frames = ends.last().copied().unwrap_or(0) as u64;
    let sources = open_sources(src, &store, frames, &mut report)?;
    let layout = plan_layout(src, &store, &sources, &mut report)?;
    add_layout_notes(&mut report, &layout, opts);
    let spec = DatasetSpec {
        format_version: FORMAT_VERSION,
        task: opts.task.clone(),
        robot: opts.robot.clone(),
        record_rate_hz: opts.rate_hz,
        control_rate_hz: opts.rate_hz,
        software_version: format!(
            "fingereye {} (imported from reference zarr {})",
            env!("CARGO_PKG_VERSION"),
            src.display()
        ),
        cameras: layout.cameras.iter().map(|c| c.spec.clone()).collect(),
        arrays: layout.arrays.iter().map(|(_, a)| a.clone()).collect(),
    };
    let mut ds = Dataset::create(out, &spec)?;
    copy_episodes(src, &mut ds, &sources, &layout, &ends, opts.rate_hz)?;
    report.episodes = ends.len();
    report.frames = frames;
    report.cameras = layout.cameras.iter().map(|c| c.spec.name.clone()).collect();
    Ok(report)
}

/// `meta/episode_ends`, checked to increase strictly from a first episode of at least one frame.
fn read_episode_ends(src: &Path, store: &Store) -> Result<Vec<i64>, InteropError> {
    let path = "meta/episode_ends";
    let array =
        Array::open(store.clone(), &format!("/{path}")).map_err(|e| source_part(src, path, e))?;
    let n_ep = array.shape().first().copied().unwrap_or(0);
    let ends_source = Source {
        path: path.into(),
        array,
    };
    let ends: Vec<i64> = match read(src, &ends_source, &[0..n_ep])? {
        Values::I64(v) => v,
        _ => return Err(source_err(src, format!("{path} is not an integer array"))),
    };
    let mut prev = 0i64;
    for (i, &e) in ends.iter().enumerate() {
        if e <= prev {
            return Err(source_err(
                src,
                format!("{path}[{i}] = {e} does not increase on {prev}"),
            ));
        }
        prev = e;
    }
    if prev == 0 {
        return Err(source_err(src, format!("no episodes ({path} is empty)")));
    }
    Ok(ends)
}

/// Every per-frame array under `data/` with `frames` frames and a type we store; the authors' RADIO
/// summaries and unsupported types are listed in the report as skipped.
fn open_sources(
    src: &Path,
    store: &Store,
    frames: u64,
    report: &mut ImportReport,
) -> Result<Vec<Source>, InteropError> {
    let mut paths = Vec::new();
    find_arrays(&src.join("data"), Path::new(""), &mut paths);
    paths.sort();
    let mut sources: Vec<Source> = Vec::new();
    for p in paths {
        let full_path = format!("data/{p}");
        if p.ends_with("_radio") {
            report.skipped.push((
                full_path,
                "RADIO summaries of the authors' backbone; compute ours with `fingereye cache`"
                    .into(),
            ));
            continue;
        }
        let array = Array::open(store.clone(), &format!("/{full_path}"))
            .map_err(|e| source_part(src, &full_path, e))?;
        let len = array.shape().first().copied().unwrap_or(0);
        if len != frames {
            return Err(source_err(
                src,
                format!("{full_path} has {len} frames but meta/episode_ends ends at {frames}"),
            ));
        }
        if our_dtype(array.data_type()).is_none() {
            report.skipped.push((
                full_path,
                format!("data type {} is not supported", array.data_type()),
            ));
            continue;
        }
        sources.push(Source {
            path: full_path,
            array,
        });
    }
    Ok(sources)
}

/// What the new dataset holds: one camera per slot of the image arrays and one array per other source.
struct Layout {
    cameras: Vec<Camera>,
    /// Each array with the index of its source (`usize::MAX` for a camera's image array).
    arrays: Vec<(usize, ArraySpec)>,
    /// Camera names taken so far (a repeated name gets `_` appended).
    used_names: std::collections::BTreeSet<String>,
}

impl Layout {
    /// Whether source `i` is read at all.
    fn needs(&self, i: usize) -> bool {
        self.arrays.iter().any(|(j, _)| *j == i) || self.cameras.iter().any(|c| c.source == i)
    }
}

/// The dataset's cameras (from `obs/rgb_images` and `obs/rs_rgb_images`) and arrays (the rest, renamed).
fn plan_layout(
    src: &Path,
    store: &Store,
    sources: &[Source],
    report: &mut ImportReport,
) -> Result<Layout, InteropError> {
    let mut layout = Layout {
        cameras: Vec::new(),
        arrays: Vec::new(),
        used_names: std::collections::BTreeSet::new(),
    };
    for (i, s) in sources.iter().enumerate() {
        let key = s.path.strip_prefix("data/").unwrap_or(&s.path).to_string();
        let is_u8 = s.array.data_type() == &data_type::uint8();
        let image_kind = match key.as_str() {
            "obs/rgb_images" => Some(("meta/rgb_camera_name_list", false, "cam")),
            "obs/rs_rgb_images" => Some(("meta/rs_camera_name_list", true, "wrist")),
            _ => None,
        };
        if let (Some(kind), true, 5) = (image_kind, is_u8, s.array.shape().len()) {
            add_cameras(src, store, i, s, kind, &mut layout, report)?;
            continue;
        }
        let Some((dtype, _)) = our_dtype(s.array.data_type()) else {
            continue;
        };
        let spec = array_spec(renamed(&key), dtype, &s.array.shape()[1..]);
        report.arrays.push((s.path.clone(), spec.key.clone()));
        layout.arrays.push((i, spec));
    }
    Ok(layout)
}

/// The cameras of one image array (N, cameras, 3, H, W) or (N, cameras, H, W, 3): named from
/// `names_path` where it is readable, else `prefix0`, `prefix1`, ...
fn add_cameras(
    src: &Path,
    store: &Store,
    source: usize,
    s: &Source,
    (names_path, wrist, prefix): (&str, bool, &str),
    layout: &mut Layout,
    report: &mut ImportReport,
) -> Result<(), InteropError> {
    let shape = s.array.shape();
    let (chw, hwc) = (shape[2] == 3, shape[4] == 3);
    if !(chw || hwc) {
        return Err(source_err(
            src,
            format!(
                "{} has shape {shape:?}; expected (N, cameras, 3, H, W) or (N, cameras, H, W, 3)",
                s.path
            ),
        ));
    }
    let (h, w) = if chw {
        (shape[3], shape[4])
    } else {
        (shape[2], shape[3])
    };
    let names = read_names(src, store, names_path);
    if names.is_none() {
        report.notes.push(format!(
            "{names_path} is missing or unreadable: cameras of {} are named {prefix}0, {prefix}1, ...",
            s.path
        ));
    }
    for slot in 0..shape[1] {
        let raw = names
            .as_ref()
            .and_then(|v| v.get(slot as usize).cloned())
            .unwrap_or_else(|| {
                if wrist && shape[1] == 1 {
                    prefix.to_string()
                } else {
                    format!("{prefix}{slot}")
                }
            });
        let mut name = sanitize(&raw);
        while !layout.used_names.insert(name.clone()) {
            name.push('_');
        }
        let (role, module) = role_and_module(&name, wrist);
        let spec = CameraSpec {
            name: name.clone(),
            role,
            module,
            camera: intrinsics(&name, w as u32, h as u32),
        };
        let key = fingereye_data::keys::rgb(&name);
        report
            .arrays
            .push((format!("{}[:, {slot}]", s.path), key.clone()));
        layout
            .arrays
            .push((usize::MAX, ArraySpec::rgb(key.clone(), h, w)));
        layout.cameras.push(Camera {
            source,
            slot,
            hwc,
            key,
            spec,
        });
    }
    Ok(())
}

/// The spec of a non-image array `key` with per-frame shape `per_frame`, chunked at about 1 MiB.
fn array_spec(key: String, dtype: Dtype, per_frame: &[u64]) -> ArraySpec {
    let frame_len: u64 = per_frame.iter().product::<u64>().max(1);
    let elem = match dtype {
        Dtype::U8 => 1,
        Dtype::U16 => 2,
        _ => 8,
    };
    let chunk_frames = (1_048_576 / (frame_len * elem)).clamp(1, 1024);
    let unit = if key == "obs/proprio" {
        "rad".into()
    } else {
        String::new()
    };
    ArraySpec {
        key,
        dtype,
        shape: if per_frame.is_empty() {
            vec![1]
        } else {
            per_frame.to_vec()
        },
        names: Vec::new(),
        unit,
        chunk_frames,
    }
}

/// What the import could not carry over or had to make up.
fn add_layout_notes(report: &mut ImportReport, layout: &Layout, opts: &ImportOptions) {
    if layout.cameras.is_empty() {
        report
            .notes
            .push("no image arrays (data/obs/rgb_images, data/obs/rs_rgb_images) found".into());
    }
    report.notes.push(format!(
        "timestamps synthesized at {} Hz (the reference layout records none)",
        opts.rate_hz
    ));
    report.notes.push(
        "episodes kept in the stored order (the reference converter's glob order; the recording order \
         cannot be recovered); each episode's source_episode attribute gives its index in the store"
            .into(),
    );
    if layout
        .cameras
        .iter()
        .any(|c| c.spec.camera.distortion == [0.0; 5])
    {
        report.notes.push(
            "intrinsics are nominal (120° field of view, no distortion) except the I/M/T tip eyes, whose \
             reference calibrations were scaled to the stored size"
                .into(),
        );
    }
}

/// Copies every episode, one read of each needed source per episode, timestamps at `rate_hz`.
fn copy_episodes(
    src: &Path,
    ds: &mut Dataset,
    sources: &[Source],
    layout: &Layout,
    ends: &[i64],
    rate_hz: f64,
) -> Result<(), InteropError> {
    let needed: Vec<bool> = (0..sources.len()).map(|i| layout.needs(i)).collect();
    let period_ns = (1e9 / rate_hz).round().max(1.0) as i64;
    let mut start = 0u64;
    for (e, &end) in ends.iter().enumerate() {
        let end = end as u64;
        let mut data: Vec<Option<Values>> = Vec::with_capacity(sources.len());
        for (s, &need) in sources.iter().zip(&needed) {
            data.push(if need {
                Some(read(src, s, &full(s.array.shape(), start..end))?)
            } else {
                None
            });
        }
        let mut w = ds.begin_episode()?;
        for f in 0..(end - start) as usize {
            let g = start + f as u64;
            let mut frame = Frame::new(g as i64 * period_ns);
            for (i, a) in layout.arrays.iter().filter(|(i, _)| *i != usize::MAX) {
                let Some(v) = &data[*i] else { continue };
                frame.insert(a.key.clone(), slice(v, f, a.frame_len() as usize));
            }
            for c in &layout.cameras {
                let Some(Values::U8(px)) = &data[c.source] else {
                    continue;
                };
                let slots = sources[c.source].array.shape()[1];
                frame.insert(c.key.clone(), Values::U8(camera_image(c, px, f, slots)));
            }
            w.append(&frame)?;
        }
        w.set_attr("source_episode", serde_json::json!(e));
        w.set_attr(
            "timestamps",
            serde_json::json!(format!("synthesized at {rate_hz} Hz")),
        );
        w.commit()?;
        start = end;
    }
    Ok(())
}

/// Camera `c`'s interleaved RGB image of episode frame `f` from its source's pixels (`slots` cameras per
/// frame, planar or interleaved).
fn camera_image(c: &Camera, px: &[u8], f: usize, slots: u64) -> Vec<u8> {
    let (h, w) = (
        u64::from(c.spec.camera.height),
        u64::from(c.spec.camera.width),
    );
    let per = (h * w * 3) as usize;
    let base = (f as u64 * slots + c.slot) as usize * per;
    let src_px = &px[base..base + per];
    if c.hwc {
        return src_px.to_vec();
    }
    let plane = (h * w) as usize;
    let mut out = vec![0u8; per];
    for p in 0..plane {
        for ch in 0..3 {
            out[p * 3 + ch] = src_px[ch * plane + p];
        }
    }
    out
}

/// Frame `f`'s `len` elements of `v`.
fn slice(v: &Values, f: usize, len: usize) -> Values {
    let r = f * len..(f + 1) * len;
    match v {
        Values::U8(x) => Values::U8(x[r].to_vec()),
        Values::U16(x) => Values::U16(x[r].to_vec()),
        Values::I64(x) => Values::I64(x[r].to_vec()),
        Values::F32(x) => Values::F32(x[r].to_vec()),
        Values::F64(x) => Values::F64(x[r].to_vec()),
    }
}
