//! Datasets written before the bookkeeping files moved into `meta/fingereye` (commit log, open-episode
//! marker and log, writer lock and normalisers side by side in `meta/`, where zarr-python warns about each)
//! still open: read-only in place, and moved by the first writable open, losing nothing, an open episode
//! included.
#![allow(clippy::unwrap_used)]

use std::path::Path;

use crate::common::*;
use fingereye_data::{validate, Dataset};

/// Turns a dataset of today's layout into the old one: every bookkeeping file back in `meta/`, no sidecar.
fn to_legacy_layout(dir: &Path) {
    let side = dir.join("meta/fingereye");
    for entry in std::fs::read_dir(&side).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_owned();
        if name != "zarr.json" {
            std::fs::rename(&path, dir.join("meta").join(name)).unwrap();
        }
    }
    std::fs::remove_dir_all(&side).unwrap();
}

fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn bookkeeping_lives_in_a_node_zarr_readers_skip() {
    let dir = scratch("layout");
    let mut ds = Dataset::create(&dir, &spec()).unwrap();
    record(&mut ds, 0, 4);
    // Only zarr nodes in the group folders zarr-python lists: meta holds the ends array and the sidecar
    // (an empty array whose folder holds our files).
    assert_eq!(
        listing(&dir.join("meta")),
        ["episode_ends", "fingereye", "zarr.json"]
    );
    let node: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("meta/fingereye/zarr.json")).unwrap())
            .unwrap();
    assert_eq!(node["node_type"], "array");
    assert_eq!(node["shape"], serde_json::json!([0]));
    let files = listing(&dir.join("meta/fingereye"));
    assert!(
        files.contains(&"commit.json".to_string()) && files.contains(&"writer.lock".to_string()),
        "{files:?}"
    );
    drop(ds);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_old_layout_opens_read_only_in_place_and_moves_on_the_first_writable_open() {
    let dir = scratch("legacy");
    let mut ds = Dataset::create(&dir, &spec()).unwrap();
    record(&mut ds, 0, 5);
    record(&mut ds, 1, 7);
    // An episode left open by a recorder that died (its frames are in the write-ahead log).
    let s = ds.spec().clone();
    let mut w = ds.begin_episode().unwrap();
    for i in 0..3 {
        w.append(&frame(&s, 2, i)).unwrap();
    }
    std::mem::forget(w);
    std::mem::forget(ds);
    to_legacy_layout(&dir);
    assert!(dir.join("meta/commit.json").exists() && dir.join("meta/open_episode.wal").exists());

    // Read-only: the committed episodes, nothing written.
    let before = listing(&dir.join("meta"));
    let ro = Dataset::open_read_only(&dir).unwrap();
    assert_eq!(ro.num_episodes(), 2);
    assert_episode(&ro, 1, 1);
    drop(ro);
    let report = validate(&dir);
    assert!(report.is_ok(), "{report}");
    assert!(
        report.notes.iter().any(|n| n.contains("left open")),
        "{report}"
    );
    assert_eq!(
        listing(&dir.join("meta")),
        before,
        "a read-only open changes nothing"
    );

    // Writable: moved into the sidecar, the open episode recovered from its log.
    let ds = Dataset::open(&dir).unwrap();
    assert_eq!(
        listing(&dir.join("meta")),
        ["episode_ends", "fingereye", "zarr.json"]
    );
    assert_eq!(ds.num_episodes(), 3);
    let rec = ds.recovery().recovered_episode.clone().expect("recovered");
    assert_eq!((rec.index, rec.frames), (2, 3));
    for i in 0..3 {
        assert_episode(&ds, i, i as u64);
    }
    drop(ds);
    let report = validate(&dir);
    assert!(report.is_ok() && report.notes.is_empty(), "{report}");
    let _ = std::fs::remove_dir_all(&dir);
}
