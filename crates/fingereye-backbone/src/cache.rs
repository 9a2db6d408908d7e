//! The summary cache: every camera's images of a dataset through a frozen backbone, stored beside them as
//! the derived array `obs/<camera>/summary` (shape `[frames, D]`, f32), resumable, with the backbone's
//! file hash in the array attribute [`BACKBONE_SHA256_ATTR`] so that training can refuse summaries from a
//! different backbone.

use std::time::Instant;

use fingereye_data::keys::Key;
use fingereye_data::{DataError, Dataset, DerivedSpec, Dtype, Values};
use serde_json::json;

use crate::{Backbone, BackboneError, RgbImage};

/// Array attribute holding the sha256 (lowercase hex) of the backbone that produced the summaries.
pub const BACKBONE_SHA256_ATTR: &str = "backbone_sha256";
/// Rows per chunk of a summary array (1.3 MB of f32 at D = 1280).
pub const SUMMARY_CHUNK_ROWS: u64 = 256;

/// Key (below `data/`) of camera `camera`'s images (the dataset vocabulary's [`fingereye_data::keys::rgb`]).
pub fn rgb_key(camera: &str) -> String {
    fingereye_data::keys::rgb(camera)
}

/// Key (below `data/`) of camera `camera`'s summaries ([`fingereye_data::keys::summary`]).
pub fn summary_key(camera: &str) -> String {
    fingereye_data::keys::summary(camera)
}

/// Anything that stops the cache.
#[derive(Debug, thiserror::Error)]
pub enum CacheError {
    /// Reading the images or writing the summaries failed.
    #[error(transparent)]
    Data(#[from] DataError),
    /// The backbone failed.
    #[error(transparent)]
    Backbone(#[from] BackboneError),
    /// Summaries already stored were made by another backbone.
    #[error(
        "data/{key} was made by backbone {stored} but this backbone is {ours}; \
         pass --force to recompute it from scratch"
    )]
    BackboneMismatch {
        /// The summary array.
        key: String,
        /// The stored `backbone_sha256` (or `none`).
        stored: String,
        /// The backbone's id.
        ours: String,
    },
    /// A camera's image array is not `[frames, h, w, 3]` u8.
    #[error("data/{key} is {detail}, not an RGB image array [frames, h, w, 3] u8")]
    NotRgb {
        /// The image array.
        key: String,
        /// What it is.
        detail: String,
    },
    /// The dataset has no camera images to summarise.
    #[error("the dataset has no cameras with an obs/<camera>/rgb array")]
    NoCameras,
}

/// How to run the cache.
#[derive(Debug, Clone)]
pub struct CacheOptions {
    /// Images read, summarised and committed together.
    pub batch: usize,
    /// Recompute summaries made by another backbone (otherwise that is an error).
    pub force: bool,
    /// Cameras to do (empty: every camera with an image array).
    pub cameras: Vec<String>,
}

impl Default for CacheOptions {
    fn default() -> Self {
        Self {
            batch: 64,
            force: false,
            cameras: Vec::new(),
        }
    }
}

/// Progress, reported after every committed batch (and once per camera before its first batch).
#[derive(Debug, Clone)]
pub struct CacheProgress {
    /// The camera.
    pub camera: String,
    /// Rows of this camera done (including those of earlier runs).
    pub rows_done: u64,
    /// Rows this camera needs (the dataset's committed frames).
    pub rows_total: u64,
    /// Rows done over all cameras so far, of [`CacheProgress::all_total`].
    pub all_done: u64,
    /// Rows needed over all cameras.
    pub all_total: u64,
}

/// What the cache did for one camera.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraReport {
    /// The camera.
    pub camera: String,
    /// The summary array's key.
    pub key: String,
    /// Rows found already computed (by an earlier, possibly interrupted, run).
    pub rows_before: u64,
    /// Rows computed in this run.
    pub rows_computed: u64,
    /// Whether summaries of another backbone were removed (`force`).
    pub replaced: bool,
    /// Seconds spent on this camera.
    pub seconds: f64,
}

/// What a summary array is computed from.
enum SourceKind {
    /// A camera's `[h, w, 3]` u8 images.
    Rgb,
    /// A module's `[rows, cols]` f32 tactile map, as [`crate::tactile::tactile_rgb`] draws it.
    Tactile,
}

/// One summary array to fill.
struct Source {
    name: String,
    from: String,
    to: String,
    kind: SourceKind,
    width: u32,
    height: u32,
}

/// The summary sources of a dataset: every camera with an image array, then every module with a
/// tactile map (`obs/<module>/tactile` → `obs/<module>/tactile_summary`), filtered by `names`.
fn sources(ds: &Dataset, names: &[String]) -> Result<Vec<Source>, CacheError> {
    let keys = ds.array_keys();
    let wanted = |n: &str| names.is_empty() || names.iter().any(|c| c == n);
    let mut out = Vec::new();
    for c in &ds.spec().cameras {
        let rgb = rgb_key(&c.name);
        if !wanted(&c.name) || !keys.contains(&rgb.as_str()) {
            continue;
        }
        let a = ds
            .spec()
            .arrays
            .iter()
            .find(|a| a.key == rgb)
            .ok_or_else(|| DataError::NoSuchArray(rgb.clone()))?;
        if a.dtype != Dtype::U8 || a.shape.len() != 3 || a.shape[2] != 3 {
            return Err(CacheError::NotRgb {
                key: rgb,
                detail: format!("{:?} {}", a.shape, a.dtype.name()),
            });
        }
        out.push(Source {
            name: c.name.clone(),
            to: summary_key(&c.name),
            from: rgb,
            kind: SourceKind::Rgb,
            width: a.shape[1] as u32,
            height: a.shape[0] as u32,
        });
    }
    for a in &ds.spec().arrays {
        let Some(Key::Tactile(module)) = Key::parse(&a.key) else {
            continue;
        };
        if !wanted(&module) {
            continue;
        }
        if a.dtype != Dtype::F32 || a.shape.len() != 2 {
            return Err(CacheError::NotRgb {
                key: a.key.clone(),
                detail: format!(
                    "{:?} {} (a tactile map is [rows, cols] f32)",
                    a.shape,
                    a.dtype.name()
                ),
            });
        }
        out.push(Source {
            to: fingereye_data::keys::tactile_summary(&module),
            name: module,
            from: a.key.clone(),
            kind: SourceKind::Tactile,
            width: a.shape[1] as u32,
            height: a.shape[0] as u32,
        });
    }
    if let Some(missing) = names.iter().find(|c| !out.iter().any(|s| &s.name == *c)) {
        return Err(DataError::NoSuchArray(rgb_key(missing)).into());
    }
    if out.is_empty() {
        return Err(CacheError::NoCameras);
    }
    Ok(out)
}

/// Computes the missing summaries of every camera (and of every tactile map, see `sources`); returns
/// per-source reports.
pub fn cache_summaries(
    ds: &Dataset,
    backbone: &dyn Backbone,
    opts: &CacheOptions,
    progress: &mut dyn FnMut(&CacheProgress),
) -> Result<Vec<CameraReport>, CacheError> {
    let batch = opts.batch.max(1) as u64;
    let sources = sources(ds, &opts.cameras)?;
    let total = ds.num_frames();
    let dim = backbone.summary_dim() as u64;
    let id = backbone.id().to_string();
    let all_total = total * sources.len() as u64;
    let mut all_done = 0;
    let mut reports = Vec::new();
    let mut pixels = Vec::new();
    for src in &sources {
        let t0 = Instant::now();
        let key = src.to.clone();
        let mut attrs = serde_json::Map::new();
        attrs.insert(BACKBONE_SHA256_ATTR.into(), json!(id));
        attrs.insert("summary_dim".into(), json!(dim));
        let spec = DerivedSpec {
            key: key.clone(),
            dtype: Dtype::F32,
            shape: vec![dim],
            chunk_rows: SUMMARY_CHUNK_ROWS,
            derived_from: Some(src.from.clone()),
            attrs,
        };
        let mut replaced = false;
        let mut writer = match ds.open_derived(&spec) {
            Ok(w) => w,
            // Another backbone's array with another dimension.
            Err(DataError::Derived(m)) if m.contains("stored as") && opts.force => {
                ds.remove_derived(&key)?;
                replaced = true;
                ds.open_derived(&spec)?
            }
            Err(DataError::Derived(m)) if m.contains("stored as") => {
                let stored = ds
                    .array_attributes(&key)
                    .ok()
                    .and_then(|a| a.get(BACKBONE_SHA256_ATTR).cloned())
                    .and_then(|v| v.as_str().map(str::to_string))
                    .unwrap_or_else(|| "none".into());
                return Err(CacheError::BackboneMismatch {
                    key,
                    stored,
                    ours: id,
                });
            }
            Err(e) => return Err(e.into()),
        };
        let stored = writer
            .attributes()
            .get(BACKBONE_SHA256_ATTR)
            .and_then(|v| v.as_str())
            .map(str::to_string);
        if stored.as_deref() != Some(id.as_str()) {
            if !opts.force {
                return Err(CacheError::BackboneMismatch {
                    key,
                    stored: stored.unwrap_or_else(|| "none".into()),
                    ours: id,
                });
            }
            drop(writer);
            ds.remove_derived(&key)?;
            replaced = true;
            writer = ds.open_derived(&spec)?;
        }
        let rows_before = writer.rows();
        all_done += rows_before;
        progress(&CacheProgress {
            camera: src.name.clone(),
            rows_done: rows_before,
            rows_total: total,
            all_done,
            all_total,
        });
        let (w, h) = (src.width, src.height);
        while writer.rows() < total {
            let from = writer.rows();
            let to = (from + batch).min(total);
            let data = ds.read_array(&src.from, from..to)?;
            let bytes: &[u8] = match (&src.kind, &data.values) {
                (SourceKind::Rgb, Values::U8(b)) => b,
                (SourceKind::Tactile, Values::F32(cells)) => {
                    crate::tactile::tactile_rgb(cells, &mut pixels);
                    &pixels
                }
                (_, v) => {
                    return Err(CacheError::NotRgb {
                        key: src.from.clone(),
                        detail: format!("{:?}", v.dtype()),
                    })
                }
            };
            let frame = (h * w * 3) as usize;
            let images: Vec<RgbImage<'_>> = bytes
                .chunks_exact(frame)
                .map(|c| RgbImage::new(w, h, c))
                .collect();
            let summaries = backbone.summarize(&images)?;
            writer.append(&Values::F32(summaries))?;
            all_done += to - from;
            progress(&CacheProgress {
                camera: src.name.clone(),
                rows_done: to,
                rows_total: total,
                all_done,
                all_total,
            });
        }
        reports.push(CameraReport {
            camera: src.name.clone(),
            key,
            rows_before,
            rows_computed: total - rows_before,
            replaced,
            seconds: t0.elapsed().as_secs_f64(),
        });
    }
    Ok(reports)
}

/// using them); the error names both hashes.
pub fn check_summary_backbone(ds: &Dataset, key: &str, sha256: &str) -> Result<(), CacheError> {
    let attrs = ds.array_attributes(key)?;
    match attrs.get(BACKBONE_SHA256_ATTR).and_then(|v| v.as_str()) {
        Some(s) if s == sha256 => Ok(()),
        other => Err(CacheError::BackboneMismatch {
            key: key.to_string(),
            stored: other.unwrap_or("none").to_string(),
            ours: sha256.to_string(),
        }),
    }
}
