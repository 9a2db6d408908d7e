//! Import of a store that zarr-python 2 wrote (tests/data/reference-zarr2, made by
//! scripts/make_reference_fixture.py) in the authors' pickle2zarr layout: blosc chunks from numcodecs'
//! c-blosc, uncompressed per-frame chunks, chunks that span episodes, a partial last chunk and numpy
//! `<U…` camera name lists. Every imported value is checked against the generator's formulas, which are
//! repeated here.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use fingereye_data::{validate, CameraRole, Dataset, Dtype, Values};
use fingereye_interop::reference::{import_reference_zarr, ImportOptions};
use serde_json::json;

const ENDS: [u64; 3] = [2, 5, 9];
const N: u64 = 9;
const H: u64 = 4;
const W: u64 = 6;
const LINKS: u64 = 3;
const FINGERS: u64 = 2;

fn fixture() -> PathBuf {
    Path::new(
        &std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR for tests"),
    )
    .join("tests/data/reference-zarr2")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fe-ref-zarr2-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

// The generator's formulas (Python computes them in float64 and stores float32; so do these).

fn rgb_px(i: u64, c: u64, ch: u64, y: u64, x: u64) -> u8 {
    ((i * 29 + c * 50 + ch * 80 + y * 6 + x) % 256) as u8
}

fn rs_px(i: u64, ch: u64, y: u64, x: u64) -> u8 {
    ((200 + i * 7 + ch * 11 + y * 13 + x * 3) % 256) as u8
}

fn qpos(i: u64, k: u64) -> f32 {
    (i as f64 * 0.25 + k as f64 * 0.5 - 1.0) as f32
}

fn action(i: u64, k: u64) -> f32 {
    (-2.0 * i as f64 - k as f64 + 0.125) as f32
}

fn delta(i: u64, k: u64) -> f32 {
    ((i as f64 - k as f64) * 0.0625) as f32
}

fn link_transform(i: u64, l: u64, r: u64, c: u64) -> f32 {
    let eye = if r == c { 1.0 } else { 0.0 };
    let t = if c == 3 && r < 3 {
        i as f64 * 0.125 + l as f64 * 0.25 + r as f64 * 0.03125
    } else {
        0.0
    };
    (eye + t) as f32
}

fn tag_transform(i: u64, f: u64, r: u64, c: u64) -> f32 {
    let eye = if r == c { 1.0 } else { 0.0 };
    let t = if c == 3 && r < 3 {
        f as f64 * 0.5 - i as f64 * 0.015625 + r as f64 * 0.25
    } else {
        0.0
    };
    (eye + t) as f32
}

fn tag_ori(i: u64, f: u64, k: u64) -> f32 {
    (i as f64 + f as f64 * 0.5 + k as f64 * 0.015625) as f32
}

/// Every frame's elements of a per-frame array of `dims` (row-major), from `at(frame, index)`.
fn expected<T>(dims: &[u64], at: impl Fn(u64, &[u64]) -> T) -> Vec<T> {
    let per: u64 = dims.iter().product();
    let mut out = Vec::new();
    for i in 0..N {
        for flat in 0..per {
            let mut idx = vec![0u64; dims.len()];
            let mut rest = flat;
            for d in (0..dims.len()).rev() {
                idx[d] = rest % dims[d];
                rest /= dims[d];
            }
            out.push(at(i, &idx));
        }
    }
    out
}

#[test]
fn imports_a_store_written_by_zarr_python_2() {
    let src = fixture();
    assert!(
        src.join("meta/episode_ends/.zarray").is_file(),
        "missing fixture {}; run scripts/make_reference_fixture.py",
        src.display()
    );
    let out = scratch("out");
    let report = import_reference_zarr(&src, &out, &ImportOptions::default()).unwrap();
    assert_eq!((report.episodes, report.frames), (3, N));
    // pickle2zarr stores the names as numpy str arrays (`<U6`, fixed-length UTF-32), not vlen-utf8.
    assert!(
        !report
            .notes
            .iter()
            .any(|n| n.contains("missing or unreadable")),
        "the `<U…` camera name lists were not read: {:?}",
        report.notes
    );
    assert_eq!(
        report.cameras,
        vec![
            "i_tip".to_string(),
            "t_root".to_string(),
            "d435".to_string()
        ]
    );
    assert_eq!(
        report
            .skipped
            .iter()
            .map(|(k, _)| k.as_str())
            .collect::<Vec<_>>(),
        vec!["data/obs/rgb_images_radio"]
    );
    for (from, to) in [
        ("data/obs/all_qpos", "obs/proprio"),
        ("data/actions/original_actions", "action"),
        ("data/actions/delta_actions", "action_delta"),
        ("data/obs/abs_tag_transforms", "obs/tag_transforms"),
        ("data/obs/current_transforms", "obs/link_transforms"),
        ("data/obs/tag_ori", "obs/tag_ori"),
        ("data/obs/rgb_images[:, 0]", "obs/i_tip/rgb"),
        ("data/obs/rgb_images[:, 1]", "obs/t_root/rgb"),
        ("data/obs/rs_rgb_images[:, 0]", "obs/d435/rgb"),
    ] {
        assert!(
            report.arrays.iter().any(|(f, t)| f == from && t == to),
            "{from} → {to} not in {:?}",
            report.arrays
        );
    }
    let v = validate(&out);
    assert!(v.is_ok(), "{v}");

    let ds = Dataset::open_read_only(&out).unwrap();
    assert_eq!(ds.num_frames(), N);
    assert_eq!(ds.episodes(), vec![0..2, 2..5, 5..9]);
    for (e, end) in ENDS.iter().enumerate() {
        let meta = ds.episode_meta(e).unwrap();
        assert_eq!(meta.end, *end);
        assert_eq!(meta.attrs["source_episode"], json!(e));
        assert_eq!(meta.attrs["timestamps"], json!("synthesized at 10 Hz"));
    }
    assert_eq!(
        ds.read_array("timestamp_ns", 0..N).unwrap().values,
        Values::I64((0..N as i64).map(|i| i * 100_000_000).collect())
    );

    // Cameras: 4×6 matches no reference calibration, so all get the nominal 120° intrinsics.
    let cams = &ds.spec().cameras;
    let names: Vec<&str> = cams.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, vec!["i_tip", "t_root", "d435"]);
    let roles: Vec<(CameraRole, Option<&str>)> =
        cams.iter().map(|c| (c.role, c.module.as_deref())).collect();
    assert_eq!(
        roles,
        vec![
            (CameraRole::FingertipTip, Some("index")),
            (CameraRole::FingertipRoot, Some("thumb")),
            (CameraRole::Wrist, None),
        ]
    );
    let f = (W as f64) / 2.0 / 60f64.to_radians().tan();
    for c in cams {
        assert_eq!(
            (c.camera.width, c.camera.height),
            (W as u32, H as u32),
            "{}",
            c.name
        );
        let k = &c.camera;
        assert!(
            (k.fx - f).abs() < 1e-9 && (k.fy - f).abs() < 1e-9,
            "{}",
            c.name
        );
        assert!((k.cx - 2.5).abs() < 1e-12 && (k.cy - 1.5).abs() < 1e-12);
        assert_eq!(k.distortion, [0.0; 5]);
    }

    // Images: CHW per camera in the source (blosc chunks of 4 frames for rgb_images, raw per-frame
    // chunks for rs_rgb_images) → HWC.
    for (c, name) in ["i_tip", "t_root"].iter().enumerate() {
        let got = ds.read_array(&format!("obs/{name}/rgb"), 0..N).unwrap();
        assert_eq!(got.shape, vec![N, H, W, 3], "{name}");
        let want = expected(&[H, W, 3], |i, ix| rgb_px(i, c as u64, ix[2], ix[0], ix[1]));
        assert_eq!(got.values, Values::U8(want), "{name}");
    }
    let got = ds.read_array("obs/d435/rgb", 0..N).unwrap();
    assert_eq!(got.shape, vec![N, H, W, 3]);
    let want = expected(&[H, W, 3], |i, ix| rs_px(i, ix[2], ix[0], ix[1]));
    assert_eq!(got.values, Values::U8(want));

    // Float arrays, whole and exact.
    let floats: [(&str, Vec<u64>, Vec<f32>); 6] = [
        (
            "obs/proprio",
            vec![5],
            expected(&[5], |i, ix| qpos(i, ix[0])),
        ),
        ("action", vec![4], expected(&[4], |i, ix| action(i, ix[0]))),
        (
            "action_delta",
            vec![4],
            expected(&[4], |i, ix| delta(i, ix[0])),
        ),
        (
            "obs/link_transforms",
            vec![LINKS, 4, 4],
            expected(&[LINKS, 4, 4], |i, ix| {
                link_transform(i, ix[0], ix[1], ix[2])
            }),
        ),
        (
            "obs/tag_transforms",
            vec![FINGERS, 4, 4],
            expected(&[FINGERS, 4, 4], |i, ix| {
                tag_transform(i, ix[0], ix[1], ix[2])
            }),
        ),
        (
            "obs/tag_ori",
            vec![FINGERS, 60],
            expected(&[FINGERS, 60], |i, ix| tag_ori(i, ix[0], ix[1])),
        ),
    ];
    for (key, dims, want) in floats {
        let spec = ds.spec().arrays.iter().find(|a| a.key == key).unwrap();
        assert_eq!((spec.dtype, &spec.shape), (Dtype::F32, &dims), "{key}");
        let got = ds.read_array(key, 0..N).unwrap();
        let mut shape = vec![N];
        shape.extend(&dims);
        assert_eq!(got.shape, shape, "{key}");
        assert_eq!(got.values, Values::F32(want), "{key}");
    }
    // Per episode as well: the middle episode starts inside the first 4-frame chunk.
    let a = ds.read_episode("obs/link_transforms", 1).unwrap();
    assert_eq!(a.shape, vec![3, LINKS, 4, 4]);
    let Values::F32(a) = a.values else {
        panic!("obs/link_transforms is not f32")
    };
    assert_eq!(a[3], link_transform(2, 0, 0, 3));
    assert_eq!(a[a.len() - 13], link_transform(4, LINKS - 1, 0, 3));

    let mut keys: Vec<&str> = ds.spec().arrays.iter().map(|a| a.key.as_str()).collect();
    keys.sort_unstable();
    assert_eq!(
        keys,
        vec![
            "action",
            "action_delta",
            "obs/d435/rgb",
            "obs/i_tip/rgb",
            "obs/link_transforms",
            "obs/proprio",
            "obs/t_root/rgb",
            "obs/tag_ori",
            "obs/tag_transforms",
        ]
    );
    assert!(ds.read_array("obs/rgb_images_radio", 0..1).is_err());
    drop(ds);
    let _ = std::fs::remove_dir_all(&out);
}
