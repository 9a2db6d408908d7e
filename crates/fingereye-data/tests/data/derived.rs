//! Derived arrays (the summary cache's `obs/<camera>/summary`): created beside the recorded arrays,
//! appended and committed row by row, resumable, never part of the recorder's frames, and a process
//! SIGKILLed while appending loses no committed row.
#![allow(clippy::unwrap_used, clippy::single_range_in_vec_init)]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::*;
use fingereye_data::{
    validate, ArraySpec, DataError, Dataset, DatasetSpec, DerivedSpec, Dtype, Frame, Values,
    DERIVED_FROM_ATTR, FORMAT_VERSION,
};
use serde_json::json;

const KEY: &str = "obs/tip_index/summary";
const DIM: u64 = 5;

fn summary_spec(chunk_rows: u64, sha: &str) -> DerivedSpec {
    let mut attrs = serde_json::Map::new();
    attrs.insert("backbone_sha256".into(), json!(sha));
    DerivedSpec {
        key: KEY.into(),
        dtype: Dtype::F32,
        shape: vec![DIM],
        chunk_rows,
        derived_from: Some("obs/tip_index/rgb".into()),
        attrs,
    }
}

/// Row `r` of the test summary (distinct bit patterns per row and column).
fn row(r: u64) -> Vec<f32> {
    (0..DIM)
        .map(|k| (r * DIM + k) as f32 * 0.5 - 7.25)
        .collect()
}

fn rows(range: std::ops::Range<u64>) -> Values {
    Values::F32(range.flat_map(row).collect())
}

#[test]
fn derived_arrays_append_resume_and_stay_out_of_the_recorder() {
    let dir = scratch("derived");
    let mut ds = Dataset::create(&dir, &spec()).unwrap();
    for ep in 0..3 {
        record(&mut ds, ep, 4 + ep);
    }
    let n = ds.num_frames();
    assert_eq!(n, 15);
    assert_eq!(ds.derived_rows(KEY).unwrap(), None);
    {
        let mut w = ds.open_derived(&summary_spec(4, "aa")).unwrap();
        assert_eq!((w.rows(), w.target_rows(), w.row_len()), (0, 15, DIM));
        assert_eq!(w.append(&rows(0..3)).unwrap(), 3);
        assert_eq!(w.append(&rows(3..5)).unwrap(), 5);
        // Errors: wrong dtype, partial row, past the dataset's frames.
        assert!(matches!(
            w.append(&Values::F64(vec![0.0; 5])),
            Err(DataError::DtypeMismatch { .. })
        ));
        assert!(matches!(
            w.append(&Values::F32(vec![0.0; 7])),
            Err(DataError::LengthMismatch { .. })
        ));
        assert!(matches!(
            w.append(&rows(5..16)),
            Err(DataError::OutOfRange { end: 16, .. })
        ));
        assert_eq!(w.rows(), 5);
    }
    // Reopen (the first writer closed: one writer at a time): 5 committed rows, attributes as
    // stored, readable through read_array.
    drop(ds);
    let ds2 = Dataset::open(&dir).unwrap();
    assert!(ds2.recovery().is_clean());
    assert_eq!(ds2.derived_rows(KEY).unwrap(), Some(5));
    assert_eq!(ds2.derived_keys(), vec![KEY.to_string()]);
    let attrs = ds2.array_attributes(KEY).unwrap();
    assert_eq!(attrs["backbone_sha256"], json!("aa"));
    assert_eq!(attrs[DERIVED_FROM_ATTR], json!("obs/tip_index/rgb"));
    let got = ds2.read_array(KEY, 0..5).unwrap();
    assert_eq!(got.shape, vec![5, DIM]);
    assert_eq!(got.values, rows(0..5));
    assert!(matches!(
        ds2.read_array(KEY, 0..6),
        Err(DataError::OutOfRange { frames: 5, .. })
    ));
    // A recorded array's attributes are readable too.
    assert!(ds2
        .array_attributes("obs/proprio")
        .unwrap()
        .contains_key("unit"));
    assert!(matches!(
        ds2.array_attributes("nope"),
        Err(DataError::NoSuchArray(_))
    ));
    drop(ds2);

    // Resume: attributes are the stored ones (the caller compares them), rows continue.
    let mut ds = Dataset::open(&dir).unwrap();
    {
        let mut w = ds.open_derived(&summary_spec(4, "bb")).unwrap();
        assert_eq!(w.attributes()["backbone_sha256"], json!("aa"));
        assert_eq!(w.rows(), 5);
        w.append(&rows(5..15)).unwrap();
    }
    // The recorder ignores derived arrays: frames without the key record fine; the cache then trails.
    record(&mut ds, 3, 6);
    assert!(validate(&dir).is_ok(), "{}", validate(&dir));
    assert_episode(&ds, 3, 3);
    assert_eq!(ds.derived_rows(KEY).unwrap(), Some(15));
    {
        let mut w = ds.open_derived(&summary_spec(4, "aa")).unwrap();
        assert_eq!((w.rows(), w.target_rows()), (15, 21));
        w.append(&rows(15..21)).unwrap();
    }
    assert_eq!(ds.read_array(KEY, 0..21).unwrap().values, rows(0..21));
    for ep in 0..4 {
        assert_episode(&ds, ep, ep as u64);
    }

    // Refusals: recorded keys, collisions, bad keys, a different shape, read-only datasets.
    let mut bad = summary_spec(4, "aa");
    bad.key = "obs/proprio".into();
    assert!(matches!(ds.open_derived(&bad), Err(DataError::Derived(_))));
    bad.key = "obs/proprio/x".into();
    assert!(matches!(ds.open_derived(&bad), Err(DataError::Derived(_))));
    bad.key = "../x".into();
    assert!(matches!(ds.open_derived(&bad), Err(DataError::Derived(_))));
    let mut other_shape = summary_spec(4, "aa");
    other_shape.shape = vec![DIM + 1];
    assert!(matches!(
        ds.open_derived(&other_shape),
        Err(DataError::Derived(m)) if m.contains("stored as")
    ));
    assert!(matches!(
        ds.remove_derived("obs/proprio"),
        Err(DataError::Derived(_))
    ));
    let ro = Dataset::open_read_only(&dir).unwrap();
    assert!(matches!(
        ro.open_derived(&summary_spec(4, "aa")),
        Err(DataError::ReadOnly)
    ));
    assert_eq!(ro.read_derived(KEY, 3..4).unwrap().values, rows(3..4));
    drop(ro);

    // Start over (a different backbone): removed, recreated empty with the new attributes.
    ds.remove_derived(KEY).unwrap();
    assert_eq!(ds.derived_rows(KEY).unwrap(), None);
    assert!(matches!(
        ds.read_array(KEY, 0..1),
        Err(DataError::NoSuchArray(_))
    ));
    let w = ds.open_derived(&summary_spec(8, "cc")).unwrap();
    assert_eq!(w.rows(), 0);
    assert_eq!(w.attributes()["backbone_sha256"], json!("cc"));
    assert!(validate(&dir).is_ok());
    let _ = std::fs::remove_dir_all(&dir);
}

// ---- SIGKILL while appending ----------------------------------------------------------------------

const CHILD_DIR: &str = "FE_DATA_DERIVED_DIR";
const FRAMES: u64 = 20_000;

fn small_spec() -> DatasetSpec {
    DatasetSpec {
        format_version: FORMAT_VERSION,
        task: "t".into(),
        robot: "r".into(),
        // 1 MHz: frames 1 µs apart, so the recorder's progress note (once a second of frames) is rare.
        record_rate_hz: 1e6,
        control_rate_hz: 1e6,
        software_version: "fingereye-data test".into(),
        cameras: Vec::new(),
        arrays: vec![ArraySpec::vector("action", Dtype::F32, &["a"], "1")],
    }
}

/// Child mode only (does nothing in a normal run): appends 3-row commits until killed (chunks of 8
/// rows, so most commits rewrite a chunk that already holds committed rows).
#[test]
fn derived_crash_child() {
    let Ok(dir) = std::env::var(CHILD_DIR) else {
        return;
    };
    let dir = PathBuf::from(dir);
    let ds = Dataset::open(&dir).unwrap();
    let mut w = ds.open_derived(&summary_spec(8, "aa")).unwrap();
    let ready = dir.with_extension("ready");
    let deadline = Instant::now() + Duration::from_secs(60);
    while Instant::now() < deadline && w.rows() + 3 <= w.target_rows() {
        let r = w.rows();
        w.append(&rows(r..r + 3)).unwrap();
        if r >= 30 {
            std::fs::write(&ready, b"").unwrap();
        }
    }
}

fn run_and_kill(dir: &Path, delay: Duration) {
    let ready = dir.with_extension("ready");
    let _ = std::fs::remove_file(&ready);
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "derived::derived_crash_child",
            "--exact",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_DIR, dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !ready.exists() {
        assert!(child.try_wait().unwrap().is_none(), "child exited early");
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "child never got ready"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    std::thread::sleep(delay);
    child.kill().unwrap();
    assert!(
        !child.wait().unwrap().success(),
        "the child must die by the signal"
    );
    let _ = std::fs::remove_file(&ready);
}

#[test]
fn sigkill_while_appending_keeps_every_committed_row() {
    let dir = scratch("derived-kill");
    let mut ds = Dataset::create(&dir, &small_spec()).unwrap();
    {
        let mut w = ds.begin_episode().unwrap();
        for i in 0..FRAMES {
            let mut f = Frame::new(i as i64 * 1_000);
            f.insert("action", Values::F32(vec![i as f32]));
            w.append(&f).unwrap();
        }
        w.commit().unwrap();
    }
    drop(ds);
    let mut last = 0;
    for (k, delay_ms) in [0u64, 7, 23, 61].into_iter().enumerate() {
        run_and_kill(&dir, Duration::from_millis(delay_ms));
        let ds = Dataset::open(&dir).unwrap();
        let n = ds.derived_rows(KEY).unwrap().unwrap();
        assert!(n >= last && n >= 30, "kill {k}: {n} rows after {last}");
        assert_eq!(
            ds.read_array(KEY, 0..n).unwrap().values,
            rows(0..n),
            "kill {k}"
        );
        assert!(validate(&dir).is_ok(), "kill {k}: {}", validate(&dir));
        last = n;
    }
    // Resume to the end: every row is the right one.
    let ds = Dataset::open(&dir).unwrap();
    let mut w = ds.open_derived(&summary_spec(8, "aa")).unwrap();
    assert_eq!(w.rows(), last);
    let upto = (last + 100).min(FRAMES);
    w.append(&rows(last..upto)).unwrap();
    assert_eq!(ds.read_array(KEY, 0..upto).unwrap().values, rows(0..upto));
    let leftovers = walk_tmp(&dir.join("data").join(KEY));
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

fn walk_tmp(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk_tmp(&p));
        } else if p.to_string_lossy().ends_with(".tmp") {
            out.push(p);
        }
    }
    out
}
