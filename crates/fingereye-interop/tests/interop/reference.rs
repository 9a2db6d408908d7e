//! Import of the authors' zarr layout: a small store in exactly their format (zarr v2, `.zarray` +
//! uncompressed per-frame chunks as `pickle2zarr.py` writes them, `episode_ends` with zarr's default blosc
//! compressor, vlen-utf8 camera names), written by the test itself.
#![allow(clippy::unwrap_used, clippy::single_range_in_vec_init)]

use std::path::{Path, PathBuf};

use fingereye_data::{validate, CameraRole, Dataset, Values};
use fingereye_interop::reference::{import_reference_zarr, ImportOptions};
use fingereye_interop::InteropError;
use serde_json::json;

const ENDS: [i64; 3] = [3, 7, 12];
const N: u64 = 12;
const NCAM: u64 = 2;
const H: u64 = 6;
const W: u64 = 8;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fe-ref-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn group(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join(".zgroup"), br#"{"zarr_format": 2}"#).unwrap();
}

/// A v2 array with per-frame chunks and no compressor; `frame(i)` gives frame i's little-endian bytes.
fn raw_array(dir: &Path, shape: &[u64], dtype: &str, frame: impl Fn(u64) -> Vec<u8>) {
    std::fs::create_dir_all(dir).unwrap();
    let mut chunks = shape.to_vec();
    chunks[0] = 1;
    let meta = json!({
        "chunks": chunks, "compressor": null, "dtype": dtype, "fill_value": 0, "filters": null,
        "order": "C", "shape": shape, "zarr_format": 2
    });
    std::fs::write(dir.join(".zarray"), meta.to_string()).unwrap();
    for i in 0..shape[0] {
        let name = std::iter::once(i.to_string())
            .chain(std::iter::repeat_n("0".to_string(), shape.len() - 1))
            .collect::<Vec<_>>()
            .join(".");
        std::fs::write(dir.join(name), frame(i)).unwrap();
    }
}

fn f32s(v: impl IntoIterator<Item = f32>) -> Vec<u8> {
    v.into_iter().flat_map(f32::to_le_bytes).collect()
}

/// Source pixel of camera `c`, channel `ch`, row `y`, column `x` at frame `i` (CHW).
fn px(i: u64, c: u64, ch: u64, y: u64, x: u64) -> u8 {
    ((i * 31 + c * 17 + ch * 7 + y * 5 + x * 3) % 256) as u8
}

fn qpos(i: u64, k: u64) -> f32 {
    i as f32 * 0.5 + k as f32
}

/// The store. `ends_blosc`: episode_ends compressed with Blosc(lz4, 5, shuffle), zarr's default.
fn write_store(root: &Path, ends_blosc: bool, short_actions: bool) {
    group(root);
    for g in ["data", "data/obs", "data/actions", "meta"] {
        group(&root.join(g));
    }
    raw_array(
        &root.join("data/obs/rgb_images"),
        &[N, NCAM, 3, H, W],
        "|u1",
        |i| {
            let mut v = Vec::new();
            for c in 0..NCAM {
                for ch in 0..3 {
                    for y in 0..H {
                        for x in 0..W {
                            v.push(px(i, c, ch, y, x));
                        }
                    }
                }
            }
            v
        },
    );
    raw_array(&root.join("data/obs/all_qpos"), &[N, 4], "<f4", |i| {
        f32s((0..4).map(|k| qpos(i, k)))
    });
    let na = if short_actions { N - 1 } else { N };
    raw_array(
        &root.join("data/actions/original_actions"),
        &[na, 3],
        "<f4",
        |i| f32s((0..3).map(|k| -(i as f32) * 2.0 - k as f32)),
    );
    raw_array(&root.join("data/obs/tag_ori"), &[N, 2, 5], "<f4", |i| {
        f32s((0..10).map(|k| i as f32 + k as f32 * 0.1))
    });
    raw_array(
        &root.join("data/obs/rgb_images_radio"),
        &[N, NCAM, 4],
        "<f4",
        |_| f32s([0.0; 8]),
    );
    // Camera names: an object array with the vlen-utf8 filter (numcodecs' encoding).
    let names = ["I-tip", "T-root"];
    let dir = root.join("meta/rgb_camera_name_list");
    std::fs::create_dir_all(&dir).unwrap();
    let meta = json!({
        "chunks": [2], "compressor": null, "dtype": "|O", "fill_value": 0,
        "filters": [{"id": "vlen-utf8"}], "order": "C", "shape": [2], "zarr_format": 2
    });
    std::fs::write(dir.join(".zarray"), meta.to_string()).unwrap();
    let mut chunk = (names.len() as u32).to_le_bytes().to_vec();
    for n in names {
        chunk.extend((n.len() as u32).to_le_bytes());
        chunk.extend(n.as_bytes());
    }
    std::fs::write(dir.join("0"), chunk).unwrap();
    // episode_ends
    let dir = root.join("meta/episode_ends");
    std::fs::create_dir_all(&dir).unwrap();
    let compressor = if ends_blosc {
        json!({"id": "blosc", "cname": "lz4", "clevel": 5, "shuffle": 1, "blocksize": 0})
    } else {
        serde_json::Value::Null
    };
    let meta = json!({
        "chunks": [3], "compressor": compressor, "dtype": "<i8", "fill_value": 0, "filters": null,
        "order": "C", "shape": [3], "zarr_format": 2
    });
    std::fs::write(dir.join(".zarray"), meta.to_string()).unwrap();
    if ends_blosc {
        // Let zarrs' blosc codec (c-blosc, as numcodecs) compress the chunk through the v2 metadata.
        let store = std::sync::Arc::new(zarrs::filesystem::FilesystemStore::new(root).unwrap());
        let a = zarrs::array::Array::open(store, "/meta/episode_ends").unwrap();
        a.store_array_subset(&[0..3], &ENDS[..]).unwrap();
        let stored = std::fs::read(dir.join("0")).unwrap();
        assert_ne!(stored.len(), 24, "the chunk must be blosc-framed, not raw");
    } else {
        std::fs::write(
            dir.join("0"),
            ENDS.iter()
                .flat_map(|e| e.to_le_bytes())
                .collect::<Vec<u8>>(),
        )
        .unwrap();
    }
}

#[test]
fn imports_the_reference_layout() {
    let src = scratch("src");
    write_store(&src, true, false);
    let out = scratch("out");
    let report = import_reference_zarr(&src, &out, &ImportOptions::default()).unwrap();
    assert_eq!((report.episodes, report.frames), (3, N));
    assert_eq!(
        report.cameras,
        vec!["i_tip".to_string(), "t_root".to_string()]
    );
    assert!(report
        .skipped
        .iter()
        .any(|(k, _)| k == "data/obs/rgb_images_radio"));
    assert!(report.notes.iter().any(|n| n.contains("synthesized")));
    assert!(validate(&out).is_ok(), "{}", validate(&out));

    let ds = Dataset::open(&out).unwrap();
    let lens: Vec<u64> = ds.episodes().iter().map(|r| r.end - r.start).collect();
    assert_eq!(lens, vec![3, 4, 5]);
    let cams = &ds.spec().cameras;
    assert_eq!(cams[0].role, CameraRole::FingertipTip);
    assert_eq!(cams[0].module.as_deref(), Some("index"));
    assert!((cams[0].camera.fx - 346.2013 * 8.0 / 640.0).abs() < 1e-9);
    assert_eq!(cams[1].role, CameraRole::FingertipRoot);
    assert_eq!(cams[1].module.as_deref(), Some("thumb"));
    // Images: CHW per camera → HWC.
    for (c, name) in ["i_tip", "t_root"].iter().enumerate() {
        let got = ds.read_array(&format!("obs/{name}/rgb"), 0..N).unwrap();
        assert_eq!(got.shape, vec![N, H, W, 3]);
        let Values::U8(v) = got.values else { panic!() };
        for i in [0, 5, 11] {
            for (y, x, ch) in [(0, 0, 0), (2, 5, 1), (5, 7, 2)] {
                let at = (((i * H + y) * W + x) * 3 + ch) as usize;
                assert_eq!(v[at], px(i, c as u64, ch, y, x), "{name} frame {i}");
            }
        }
    }
    let q = ds.read_array("obs/proprio", 0..N).unwrap();
    assert_eq!(
        q.values,
        Values::F32(
            (0..N)
                .flat_map(|i| (0..4).map(move |k| qpos(i, k)))
                .collect()
        )
    );
    let a = ds.read_episode("action", 1).unwrap();
    assert_eq!(a.shape, vec![4, 3]);
    let Values::F32(a) = a.values else { panic!() };
    assert_eq!(&a[..3], &[-6.0, -7.0, -8.0]);
    assert_eq!(
        ds.read_array("obs/tag_ori", 0..1).unwrap().shape,
        vec![1, 2, 5]
    );
    assert!(ds.read_array("obs/rgb_images_radio", 0..1).is_err());
    let ts = ds.read_array("timestamp_ns", 0..N).unwrap();
    assert_eq!(
        ts.values,
        Values::I64((0..N as i64).map(|i| i * 100_000_000).collect())
    );
    assert_eq!(
        ds.episode_meta(2).unwrap().attrs["source_episode"],
        json!(2)
    );

    // Uncompressed episode_ends work as well.
    let src2 = scratch("src2");
    write_store(&src2, false, false);
    let out2 = scratch("out2");
    import_reference_zarr(&src2, &out2, &ImportOptions::default()).unwrap();
    // The same source data with only episode_ends stored differently: the same dataset.
    let (a, b) = (
        Dataset::open_read_only(&out).unwrap(),
        Dataset::open_read_only(&out2).unwrap(),
    );
    assert_eq!(a.episodes(), b.episodes());
    assert_eq!(a.spec().arrays, b.spec().arrays);
    for arr in &a.spec().arrays {
        let n = a.num_frames();
        assert_eq!(
            a.read_array(&arr.key, 0..n).unwrap(),
            b.read_array(&arr.key, 0..n).unwrap(),
            "{}",
            arr.key
        );
    }
    drop((a, b));
    for d in [&src, &out, &src2, &out2] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn import_names_what_is_wrong() {
    let src = scratch("bad");
    write_store(&src, false, true);
    let out = scratch("bad-out");
    match import_reference_zarr(&src, &out, &ImportOptions::default()) {
        Err(InteropError::Source { reason, .. }) => {
            assert!(
                reason.contains("data/actions/original_actions has 11 frames"),
                "{reason}"
            );
        }
        r => panic!("expected a source error, got {r:?}"),
    }
    assert!(!out.exists(), "nothing is created for a bad source");
    let missing = scratch("missing");
    std::fs::create_dir_all(&missing).unwrap();
    assert!(
        import_reference_zarr(&missing, &out, &ImportOptions::default())
            .is_err_and(|e| e.to_string().contains("meta/episode_ends"))
    );
    let _ = std::fs::remove_dir_all(&src);
    let _ = std::fs::remove_dir_all(&missing);
}

#[test]
fn camera_names_whose_lengths_overrun_their_chunk_fall_back_to_numbered_names() {
    // fuzz/reference_import's first crash: the names chunk says 2 elements, the first 5 bytes long,
    // with 6 bytes left; zarrs' vlen decoder sliced past the end and panicked.
    let bad_chunks: [&[u8]; 3] = [
        b"\x02\x00\x00\x00\x05\x00\x00\x00|O\"iot",
        // Count right, second length huge.
        b"\x02\x00\x00\x00\x01\x00\x00\x00a\xff\xff\xff\xff",
        // Count wrong.
        b"\x03\x00\x00\x00\x01\x00\x00\x00a\x01\x00\x00\x00b",
    ];
    for (k, chunk) in bad_chunks.iter().enumerate() {
        let src = scratch(&format!("names-{k}"));
        write_store(&src, false, false);
        std::fs::write(src.join("meta/rgb_camera_name_list/0"), chunk).unwrap();
        let out = scratch(&format!("names-{k}-out"));
        let report = import_reference_zarr(&src, &out, &ImportOptions::default()).unwrap();
        assert_eq!(report.cameras, vec!["cam0".to_string(), "cam1".to_string()]);
        assert!(
            report
                .notes
                .iter()
                .any(|n| n.contains("missing or unreadable")),
            "{:?}",
            report.notes
        );
        assert!(validate(&out).is_ok());
        for d in [&src, &out] {
            let _ = std::fs::remove_dir_all(d);
        }
    }
}
