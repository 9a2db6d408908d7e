//! Deterministic spec and frames shared by the tests.
#![allow(dead_code, clippy::unwrap_used)]

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use fingereye_data::{
    ArraySpec, CameraModel, CameraRole, CameraSpec, Dataset, DatasetSpec, Dtype, Frame, Values,
    FORMAT_VERSION,
};

/// Nominal period at 10 Hz.
pub const PERIOD_NS: i64 = 100_000_000;

/// A fresh, empty scratch directory (removed first if left over).
pub fn scratch(name: &str) -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("fe-data-{}-{name}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn camera(name: &str, role: CameraRole, module: Option<&str>, w: u32, h: u32) -> CameraSpec {
    CameraSpec {
        name: name.into(),
        role,
        module: module.map(Into::into),
        camera: CameraModel {
            width: w,
            height: h,
            fx: 200.0,
            fy: 201.0,
            cx: w as f64 / 2.0,
            cy: h as f64 / 2.0,
            distortion: [0.1, -0.02, 0.0, 0.0, 0.001],
        },
    }
}

/// Every dtype, images with 1- and 2-frame chunks, vectors with various chunk sizes.
pub fn spec() -> DatasetSpec {
    let mut tactile = ArraySpec::vector("obs/tactile/index", Dtype::F32, &[], "");
    tactile.shape = vec![8, 12];
    tactile.chunk_frames = 4;
    let mut wrist = ArraySpec::rgb("obs/wrist/rgb", 12, 16);
    wrist.chunk_frames = 2;
    let mut proprio =
        ArraySpec::vector("obs/proprio", Dtype::F32, &["j0", "j1", "j2", "j3"], "rad");
    proprio.chunk_frames = 16;
    let mut dl = ArraySpec::vector(
        "obs/plate/index/delta_l",
        Dtype::F64,
        &["dx", "dy", "dz", "rx", "ry", "rz"],
        "m|rad",
    );
    dl.chunk_frames = 16;
    let mut valid = ArraySpec::vector("obs/plate/index/valid", Dtype::U8, &["valid"], "1");
    valid.chunk_frames = 16;
    let mut depth = ArraySpec::vector("obs/depth", Dtype::U16, &[], "mm");
    depth.shape = vec![6, 8];
    depth.chunk_frames = 3;
    let mut counter = ArraySpec::vector("obs/counter", Dtype::I64, &["a", "b"], "1");
    counter.chunk_frames = 5;
    let mut action = ArraySpec::vector("action", Dtype::F32, &["x", "y", "z"], "rad");
    action.chunk_frames = 16;
    DatasetSpec {
        format_version: FORMAT_VERSION,
        task: "coin_standing".into(),
        robot: "xarm7+leap_hand".into(),
        record_rate_hz: 10.0,
        control_rate_hz: 50.0,
        software_version: "fingereye-data test".into(),
        cameras: vec![
            camera("tip_index", CameraRole::FingertipTip, Some("index"), 32, 24),
            camera("wrist", CameraRole::Wrist, None, 16, 12),
        ],
        arrays: vec![
            ArraySpec::rgb("obs/tip_index/rgb", 24, 32),
            wrist,
            proprio,
            dl,
            valid,
            tactile,
            depth,
            counter,
            action,
        ],
    }
}

fn hash(seed: u64, i: u64) -> u64 {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ i.wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    x ^= x >> 31;
    x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x ^ (x >> 29)
}

/// Timestamp of frame `i` of episode `ep`.
pub fn ts(ep: u64, i: u64) -> i64 {
    (ep as i64 + 1) * 1_000_000_000_000 + i as i64 * PERIOD_NS
}

/// Values of `a` for frame `i` of episode `ep` (floats include NaN and −0.0 to test bit identity).
pub fn values(a: &ArraySpec, ep: u64, i: u64) -> Values {
    let n = a.frame_len();
    let seed =
        ep * 1_000_003 + a.key.len() as u64 * 7919 + a.key.as_bytes()[a.key.len() - 1] as u64;
    let h = |k: u64| hash(seed, i * 100_000 + k);
    match a.dtype {
        Dtype::U8 => Values::U8((0..n).map(|k| (h(k) & 0xff) as u8).collect()),
        Dtype::U16 => Values::U16((0..n).map(|k| (h(k) & 0xffff) as u16).collect()),
        Dtype::I64 => Values::I64((0..n).map(|k| h(k) as i64).collect()),
        Dtype::F32 => Values::F32(
            (0..n)
                .map(|k| match h(k) % 11 {
                    0 => f32::NAN,
                    1 => -0.0,
                    r => (h(k) >> 20) as f32 * 1e-6 - r as f32,
                })
                .collect(),
        ),
        Dtype::F64 => Values::F64(
            (0..n)
                .map(|k| {
                    if h(k) % 13 == 0 {
                        f64::NAN
                    } else {
                        (h(k) >> 11) as f64 * 1e-9 - 3.0
                    }
                })
                .collect(),
        ),
    }
}

/// Frame `i` of episode `ep`.
pub fn frame(spec: &DatasetSpec, ep: u64, i: u64) -> Frame {
    let mut f = Frame::new(ts(ep, i));
    for a in &spec.arrays {
        f.insert(a.key.clone(), values(a, ep, i));
    }
    f
}

/// Records episode `ep` with `len` frames and commits it.
pub fn record(ds: &mut Dataset, ep: u64, len: u64) {
    let spec = ds.spec().clone();
    let mut w = ds.begin_episode().unwrap();
    for i in 0..len {
        w.append(&frame(&spec, ep, i)).unwrap();
    }
    w.commit().unwrap();
}

/// Asserts that committed episode `index` holds episode `ep`'s data bit for bit (every array, timestamps).
pub fn assert_episode(ds: &Dataset, index: usize, ep: u64) {
    let spec = ds.spec().clone();
    let r = ds.episodes()[index].clone();
    let len = r.end - r.start;
    for a in &spec.arrays {
        let got = ds.read_episode(&a.key, index).unwrap();
        let mut want = Vec::new();
        for i in 0..len {
            want.extend(values(a, ep, i).to_le_bytes());
        }
        assert_eq!(got.shape[0], len, "{}", a.key);
        assert_eq!(got.shape[1..], a.shape[..], "{}", a.key);
        assert!(
            got.values.to_le_bytes() == want,
            "episode {index} array {} differs",
            a.key
        );
    }
    let t = ds.read_episode("timestamp_ns", index).unwrap();
    let want: Vec<i64> = (0..len).map(|i| ts(ep, i)).collect();
    assert_eq!(t.values, Values::I64(want));
}
