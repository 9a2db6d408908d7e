//! The summary cache over a dataset: every camera, resumable after an interruption, refuses another
//! backbone's summaries unless forced, and stores exactly what the backbone computes.
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use fingereye_backbone::cache::{
    cache_summaries, check_summary_backbone, summary_key, CacheError, CacheOptions,
    BACKBONE_SHA256_ATTR,
};
use fingereye_backbone::{Backbone, BackboneError, OnnxBackbone, RgbImage};
use fingereye_data::{
    ArraySpec, CameraModel, CameraRole, CameraSpec, Dataset, DatasetSpec, Dtype, Frame, Values,
    FORMAT_VERSION,
};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fe-backbone-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn camera(name: &str, w: u32, h: u32) -> CameraSpec {
    CameraSpec {
        name: name.into(),
        role: CameraRole::FingertipTip,
        module: Some("index".into()),
        camera: CameraModel {
            width: w,
            height: h,
            fx: 100.0,
            fy: 100.0,
            cx: w as f64 / 2.0,
            cy: h as f64 / 2.0,
            distortion: [0.0; 5],
        },
    }
}

/// Two cameras of different sizes, episodes of 7 and 5 frames.
fn dataset(name: &str, images: &dyn Fn(&str, u64, usize) -> Vec<u8>) -> (PathBuf, Dataset) {
    let dir = scratch(name);
    let cams = [("tip", 16u32, 12u32), ("wrist", 8, 6)];
    let spec = DatasetSpec {
        format_version: FORMAT_VERSION,
        task: "t".into(),
        robot: "r".into(),
        record_rate_hz: 10.0,
        control_rate_hz: 10.0,
        software_version: "test".into(),
        cameras: cams.iter().map(|(n, w, h)| camera(n, *w, *h)).collect(),
        arrays: cams
            .iter()
            .map(|(n, w, h)| ArraySpec::rgb(format!("obs/{n}/rgb"), u64::from(*h), u64::from(*w)))
            .chain(std::iter::once(ArraySpec::vector(
                "action",
                Dtype::F32,
                &["a"],
                "1",
            )))
            .collect(),
    };
    let mut ds = Dataset::create(&dir, &spec).unwrap();
    let mut g = 0u64;
    for len in [7u64, 5] {
        let mut w = ds.begin_episode().unwrap();
        for _ in 0..len {
            let mut f = Frame::new(g as i64 * 100_000_000);
            for (n, wd, ht) in cams {
                f.insert(format!("obs/{n}/rgb"), images(n, g, (wd * ht * 3) as usize));
            }
            f.insert("action", Values::F32(vec![0.0]));
            w.append(&f).unwrap();
            g += 1;
        }
        w.commit().unwrap();
    }
    (dir, ds)
}

fn pattern(cam: &str, frame: u64, len: usize) -> Vec<u8> {
    (0..len)
        .map(|i| (i as u64 * 7 + frame * 13 + cam.len() as u64 * 31) as u8)
        .collect()
}

/// Summary = [mean, first byte, frame-size, width]; fails on the `fail_at`-th call when set.
struct Fake {
    id: String,
    calls: AtomicUsize,
    fail_at: Option<usize>,
}

impl Fake {
    fn new(id: &str, fail_at: Option<usize>) -> Self {
        Self {
            id: id.into(),
            calls: AtomicUsize::new(0),
            fail_at,
        }
    }
    fn summary(img: &RgbImage<'_>) -> [f32; 4] {
        let mean = img.data.iter().map(|&b| f32::from(b)).sum::<f32>() / img.data.len() as f32;
        [
            mean,
            f32::from(img.data[0]),
            img.data.len() as f32,
            img.width as f32,
        ]
    }
}

impl Backbone for Fake {
    fn summary_dim(&self) -> usize {
        4
    }
    fn id(&self) -> &str {
        &self.id
    }
    fn summarize(&self, images: &[RgbImage<'_>]) -> Result<Vec<f32>, BackboneError> {
        let n = self.calls.fetch_add(1, Ordering::SeqCst);
        if self.fail_at == Some(n) {
            return Err(BackboneError::Run("injected failure".into()));
        }
        Ok(images.iter().flat_map(Fake::summary).collect())
    }
}

fn expected(ds: &Dataset, cam: &str) -> Vec<f32> {
    let a = ds
        .spec()
        .arrays
        .iter()
        .find(|a| a.key == format!("obs/{cam}/rgb"))
        .unwrap();
    let (h, w) = (a.shape[0] as u32, a.shape[1] as u32);
    let len = (h * w * 3) as usize;
    (0..ds.num_frames())
        .flat_map(|f| {
            let px = pattern(cam, f, len);
            Fake::summary(&RgbImage::new(w, h, &px))
        })
        .collect()
}

#[test]
fn cache_fills_every_camera_resumes_and_checks_the_backbone() {
    let (dir, ds) = dataset("cache", &pattern);
    let opts = CacheOptions {
        batch: 3,
        ..CacheOptions::default()
    };
    // Interrupted on its 3rd batch (the first camera's rows 6..9): rows 0..6 stay committed.
    let failing = Fake::new("aa", Some(2));
    let err = cache_summaries(&ds, &failing, &opts, &mut |_| {}).unwrap_err();
    assert!(matches!(err, CacheError::Backbone(_)), "{err}");
    assert_eq!(ds.derived_rows(&summary_key("tip")).unwrap(), Some(6));

    // Resume: only the missing rows are computed (6 of "tip" in 2 batches, 12 of "wrist" in 4).
    let fake = Fake::new("aa", None);
    let mut last = None;
    let reports = cache_summaries(&ds, &fake, &opts, &mut |p| last = Some(p.clone())).unwrap();
    assert_eq!(fake.calls.load(Ordering::SeqCst), 2 + 4);
    assert_eq!(reports.len(), 2);
    assert_eq!((reports[0].rows_before, reports[0].rows_computed), (6, 6));
    assert_eq!((reports[1].rows_before, reports[1].rows_computed), (0, 12));
    let last = last.unwrap();
    assert_eq!((last.all_done, last.all_total), (24, 24));
    for cam in ["tip", "wrist"] {
        let key = summary_key(cam);
        let got = ds.read_array(&key, 0..12).unwrap();
        assert_eq!(got.shape, vec![12, 4]);
        assert_eq!(got.values, Values::F32(expected(&ds, cam)), "{cam}");
        let attrs = ds.array_attributes(&key).unwrap();
        assert_eq!(attrs[BACKBONE_SHA256_ATTR], serde_json::json!("aa"));
        check_summary_backbone(&ds, &key, "aa").unwrap();
        assert!(matches!(
            check_summary_backbone(&ds, &key, "bb"),
            Err(CacheError::BackboneMismatch { .. })
        ));
    }
    // Complete: a rerun computes nothing.
    let again = Fake::new("aa", None);
    let reports = cache_summaries(&ds, &again, &opts, &mut |_| {}).unwrap();
    assert_eq!(again.calls.load(Ordering::SeqCst), 0);
    assert!(reports.iter().all(|r| r.rows_computed == 0));

    // Another backbone: refused, then replaced with --force.
    let other = Fake::new("bb", None);
    match cache_summaries(&ds, &other, &opts, &mut |_| {}) {
        Err(CacheError::BackboneMismatch { stored, ours, .. }) => {
            assert_eq!((stored.as_str(), ours.as_str()), ("aa", "bb"));
        }
        r => panic!("expected a mismatch, got {r:?}"),
    }
    let forced = CacheOptions {
        force: true,
        ..opts.clone()
    };
    let reports = cache_summaries(&ds, &other, &forced, &mut |_| {}).unwrap();
    assert!(reports.iter().all(|r| r.replaced && r.rows_computed == 12));
    check_summary_backbone(&ds, &summary_key("wrist"), "bb").unwrap();
    assert!(fingereye_data::validate(&dir).is_ok());

    // Only some cameras; an unknown one is named.
    let only = CacheOptions {
        cameras: vec!["nope".into()],
        ..opts
    };
    assert!(cache_summaries(&ds, &other, &only, &mut |_| {})
        .is_err_and(|e| e.to_string().contains("obs/nope/rgb")));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn real_backbone_summaries_equal_direct_runs() {
    let chelsea = image::open(
        PathBuf::from(
            std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR for tests"),
        )
        .join("../../assets/backbone/test/chelsea_256x192.png"),
    )
    .unwrap()
    .to_rgb8();
    let small = image::imageops::resize(&chelsea, 16, 12, image::imageops::FilterType::Triangle);
    let tiny = image::imageops::resize(&chelsea, 8, 6, image::imageops::FilterType::Triangle);
    let images = |cam: &str, f: u64, _len: usize| -> Vec<u8> {
        let base = if cam == "tip" { &small } else { &tiny };
        base.as_raw()
            .iter()
            .map(|&b| b.wrapping_add(f as u8))
            .collect()
    };
    let (dir, ds) = dataset("cache-real", &images);
    let m = OnnxBackbone::default_model().unwrap();
    let opts = CacheOptions {
        batch: 8,
        cameras: vec!["tip".into()],
        ..CacheOptions::default()
    };
    cache_summaries(&ds, &m, &opts, &mut |_| {}).unwrap();
    let got = ds.read_array(&summary_key("tip"), 0..12).unwrap();
    assert_eq!(got.shape, vec![12, 1280]);
    let Values::F32(got) = got.values else {
        panic!("f32")
    };
    for f in [0u64, 11] {
        let px = images("tip", f, 0);
        let direct = m.summarize(&[RgbImage::new(16, 12, &px)]).unwrap();
        assert_eq!(
            &got[f as usize * 1280..(f as usize + 1) * 1280],
            &direct[..]
        );
    }
    assert_eq!(
        ds.array_attributes(&summary_key("tip")).unwrap()[BACKBONE_SHA256_ATTR],
        serde_json::json!(m.id())
    );
    assert_eq!(ds.derived_rows(&summary_key("wrist")).unwrap(), None);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn summaries_from_either_runtime_are_one_cache() {
    use fingereye_backbone::{BackboneConfig, Runtime};
    let load = |runtime| {
        OnnxBackbone::load(BackboneConfig {
            runtime,
            ..BackboneConfig::from_file(fingereye_backbone::default_config_path()).unwrap()
        })
        .unwrap_or_else(|e| panic!("{runtime:?}: {e}"))
    };
    let (tract, ort) = (load(Runtime::Tract), load(Runtime::Onnxruntime));
    let opts = CacheOptions {
        batch: 5,
        cameras: vec!["tip".into()],
        ..CacheOptions::default()
    };
    let read = |ds: &Dataset| -> Vec<f32> {
        let Values::F32(v) = ds.read_array(&summary_key("tip"), 0..12).unwrap().values else {
            panic!("f32")
        };
        v
    };
    // A dataset cached through tract is complete for ONNX Runtime: the weights, not the engine, key it.
    let (dir_a, ds_a) = dataset("cache-tract", &pattern);
    cache_summaries(&ds_a, &tract, &opts, &mut |_| {}).unwrap();
    let again = cache_summaries(&ds_a, &ort, &opts, &mut |_| {}).unwrap();
    assert_eq!((again[0].rows_before, again[0].rows_computed), (12, 0));
    assert!(!again[0].replaced);
    // The same frames cached through ONNX Runtime: the same summaries to 1e-4, the same sha256 attribute.
    let (dir_b, ds_b) = dataset("cache-ort", &pattern);
    let made = cache_summaries(&ds_b, &ort, &opts, &mut |_| {}).unwrap();
    assert_eq!(made[0].rows_computed, 12);
    let (a, b) = (read(&ds_a), read(&ds_b));
    assert_eq!(a.len(), 12 * 1280);
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    assert!(
        worst < 1e-4,
        "tract and ONNX Runtime caches differ by {worst}"
    );
    assert_eq!(
        ds_a.array_attributes(&summary_key("tip")).unwrap()[BACKBONE_SHA256_ATTR],
        ds_b.array_attributes(&summary_key("tip")).unwrap()[BACKBONE_SHA256_ATTR]
    );
    let _ = std::fs::remove_dir_all(&dir_a);
    let _ = std::fs::remove_dir_all(&dir_b);
}
