//! Round trip, validation of corrupted datasets, frame checks and dropped-frame counting.
#![allow(clippy::unwrap_used, clippy::single_range_in_vec_init)]

use std::path::Path;
use std::sync::Arc;

use crate::common::*;
use fingereye_data::{
    validate, DataError, Dataset, Dtype, Frame, FrameTiming, Problem, SpecError, Values,
};
use zarrs::array::Array;
use zarrs::filesystem::FilesystemStore;

/// Episodes 0, 2, 3 committed (lengths 7, 20, 13); episode 1 (9 frames) discarded.
fn good_dataset(name: &str) -> std::path::PathBuf {
    let dir = scratch(name);
    let mut ds = Dataset::create(&dir, &spec()).unwrap();
    record(&mut ds, 0, 7);
    let s = ds.spec().clone();
    let mut w = ds.begin_episode().unwrap();
    for i in 0..9 {
        w.append(&frame(&s, 1, i)).unwrap();
    }
    assert_eq!(w.discard().unwrap(), 9);
    record(&mut ds, 2, 20);
    record(&mut ds, 3, 13);
    dir
}

#[test]
fn round_trip_is_bit_identical() {
    let dir = good_dataset("roundtrip");
    for reopen in [false, true] {
        let ds = if reopen {
            Dataset::open(&dir).unwrap()
        } else {
            Dataset::open_read_only(&dir).unwrap()
        };
        assert!(ds.recovery().is_clean(), "{:?}", ds.recovery());
        assert_eq!(ds.episodes(), vec![0..7, 7..27, 27..40]);
        assert_eq!(ds.num_frames(), 40);
        assert_eq!(ds.spec(), &spec());
        for (index, ep) in [(0, 0), (1, 2), (2, 3)] {
            assert_episode(&ds, index, ep);
            let m = ds.episode_meta(index).unwrap();
            assert_eq!((m.index, m.first_timestamp_ns), (index, ts(ep, 0)));
            assert_eq!((m.drop_events, m.late_frames, m.dropped_frames), (0, 0, 0));
        }
        // A range across episodes equals the concatenation.
        let all = ds.read_array("obs/proprio", 5..30).unwrap();
        assert_eq!(all.shape, vec![25, 4]);
        let proprio = ds
            .spec()
            .arrays
            .iter()
            .find(|a| a.key == "obs/proprio")
            .unwrap()
            .clone();
        // Frames 5..30 are episode 0's frames 5–6 (written as ep 0), episode 1's 0–19 (ep 2) and
        // episode 2's 0–2 (ep 3): the values the writer was given, in that order.
        let mut want = Vec::new();
        for (ep, local) in [(0, 5..7), (2, 0..20), (3, 0..3)] {
            for i in local {
                want.extend(values(&proprio, ep, i).to_le_bytes());
            }
        }
        assert!(
            all.values.to_le_bytes() == want,
            "frames 5..30 are not the concatenation of the episodes' frames"
        );
        assert!(matches!(
            ds.read_array("obs/proprio", 30..41),
            Err(DataError::OutOfRange { .. })
        ));
        assert!(matches!(
            ds.read_array("nope", 0..1),
            Err(DataError::NoSuchArray(_))
        ));
    }
    let mut ro = Dataset::open_read_only(&dir).unwrap();
    let summary = ro.summary();
    assert!(
        summary.contains("3 episodes, 40 frames") && summary.contains("data/obs/proprio f32 [4]"),
        "{summary}"
    );
    assert!(matches!(ro.begin_episode(), Err(DataError::ReadOnly)));
    let report = validate(&dir);
    assert!(report.is_ok(), "{report}");
    assert_eq!((report.episodes, report.frames), (3, 40));
    // The stored layout is the Diffusion-Policy one.
    assert!(dir.join("meta/episode_ends/zarr.json").is_file());
    assert!(dir.join("data/obs/tip_index/rgb/c/39/0/0/0").is_file());
    assert!(
        !dir.join("data/obs/tip_index/rgb/c/40").exists(),
        "discarded frames must leave no chunks"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn zarr_array(dir: &Path, path: &str) -> Array<FilesystemStore> {
    Array::open(Arc::new(FilesystemStore::new(dir).unwrap()), path).unwrap()
}

fn set_ends(dir: &Path, ends: &[i64]) {
    let mut a = zarr_array(dir, "/meta/episode_ends");
    a.set_shape(vec![ends.len() as u64]).unwrap();
    a.store_array_subset(&[0..ends.len() as u64], ends).unwrap();
    a.store_metadata().unwrap();
}

fn problems(dir: &Path) -> Vec<Problem> {
    let r = validate(dir);
    println!("{r}");
    r.problems
}

#[test]
fn validate_names_each_corruption() {
    // Truncated chunk.
    let dir = good_dataset("truncated");
    let chunk = dir.join("data/obs/tip_index/rgb/c/3/0/0/0");
    let bytes = std::fs::read(&chunk).unwrap();
    std::fs::write(&chunk, &bytes[..bytes.len() / 2]).unwrap();
    let p = problems(&dir);
    assert!(
        p.iter()
            .any(|x| matches!(x, Problem::CorruptChunk { key, chunk: 3, .. } if key == "data/obs/tip_index/rgb")),
        "{p:?}"
    );
    assert_eq!(p.len(), 1, "{p:?}");
    assert!(p[0].to_string().contains("data/obs/tip_index/rgb: chunk 3"));
    // A missing chunk file.
    std::fs::remove_file(dir.join("data/obs/counter/c/2/0")).unwrap();
    let p = problems(&dir);
    assert!(
        p.iter()
            .any(|x| matches!(x, Problem::MissingChunk { key, chunk: 2, .. } if key == "data/obs/counter")),
        "{p:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);

    // Missing array.
    let dir = good_dataset("missing");
    std::fs::remove_dir_all(dir.join("data/action")).unwrap();
    let p = problems(&dir);
    assert!(
        matches!(&p[..], [Problem::MissingArray { key, .. }] if key == "data/action"),
        "{p:?}"
    );
    assert!(p[0].to_string().starts_with("missing array data/action"));
    assert!(Dataset::open(&dir).is_err());
    let _ = std::fs::remove_dir_all(&dir);

    // episode_ends that overruns the arrays.
    let dir = good_dataset("overrun");
    set_ends(&dir, &[7, 27, 100]);
    let p = problems(&dir);
    assert!(
        p.iter()
            .any(|x| matches!(x, Problem::EpisodeEndsOverrun { key, len: 40, end: 100 } if key == "data/action")),
        "{p:?}"
    );
    assert!(p.iter().any(|x| matches!(x, Problem::EndsDisagree { .. })));
    // Non-increasing episode_ends.
    set_ends(&dir, &[7, 5, 40]);
    let p = problems(&dir);
    assert!(
        p.iter().any(|x| matches!(
            x,
            Problem::NonIncreasingEpisodeEnds {
                index: 1,
                prev: 7,
                value: 5
            }
        )),
        "{p:?}"
    );
    // Open repairs episode_ends from the commit log.
    let ds = Dataset::open(&dir).unwrap();
    assert!(ds.recovery().rewrote_episode_ends);
    drop(ds);
    assert!(validate(&dir).is_ok());
    let _ = std::fs::remove_dir_all(&dir);

    // Mismatched lengths: one array's stored shape cut to 30 frames.
    let dir = good_dataset("lengths");
    let meta = dir.join("data/obs/proprio/zarr.json");
    let mut json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&meta).unwrap()).unwrap();
    json["shape"][0] = 30.into();
    std::fs::write(&meta, serde_json::to_vec(&json).unwrap()).unwrap();
    let p = problems(&dir);
    let lm = p
        .iter()
        .find(|x| matches!(x, Problem::LengthMismatch { .. }))
        .unwrap();
    assert!(lm.to_string().contains("data/obs/proprio=30"), "{lm}");
    assert!(lm.to_string().contains("data/action=40"), "{lm}");
    assert!(p
        .iter()
        .any(|x| matches!(x, Problem::EpisodeEndsOverrun { key, len: 30, .. } if key == "data/obs/proprio")));
    let _ = std::fs::remove_dir_all(&dir);

    // Non-monotonic timestamps inside episode 1 (global frame 10).
    let dir = good_dataset("timestamps");
    let a = zarr_array(&dir, "/data/timestamp_ns");
    a.store_array_subset(&[10..11], &[ts(2, 1)][..]).unwrap();
    let p = problems(&dir);
    assert!(
        matches!(
            &p[..],
            [Problem::NonMonotonicTimestamp {
                episode: 1,
                frame: 10,
                ..
            }]
        ),
        "{p:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn frames_are_checked_and_errors_name_the_key() {
    let dir = scratch("frames");
    let s = spec();
    let mut ds = Dataset::create(&dir, &s).unwrap();
    let mut w = ds.begin_episode().unwrap();
    let good = frame(&s, 0, 0);
    let mut f = good.clone();
    f.values.remove("action");
    assert!(matches!(w.append(&f), Err(DataError::MissingKey(k)) if k == "action"));
    let f = good.clone().with("extra", vec![1u8]);
    assert!(matches!(w.append(&f), Err(DataError::UnknownKey(k)) if k == "extra"));
    let f = good.clone().with("timestamp_ns", vec![1i64]);
    assert!(matches!(w.append(&f), Err(DataError::UnknownKey(k)) if k == "timestamp_ns"));
    let f = good.clone().with("obs/proprio", vec![0.0f64; 4]);
    let e = w.append(&f).unwrap_err();
    assert!(
        matches!(&e, DataError::DtypeMismatch { key, expected: Dtype::F32, got: Dtype::F64 } if key == "obs/proprio")
    );
    let f = good.clone().with("obs/proprio", vec![0.0f32; 5]);
    let e = w.append(&f).unwrap_err();
    assert!(
        e.to_string().contains("\"obs/proprio\" takes 4 elements"),
        "{e}"
    );
    assert_eq!(w.len(), 0, "rejected frames are not appended");
    w.append(&good).unwrap();
    let mut same = frame(&s, 0, 1);
    same.timestamp_ns = good.timestamp_ns;
    assert!(matches!(
        w.append(&same),
        Err(DataError::NonIncreasingTimestamp { .. })
    ));
    w.append(&frame(&s, 0, 1)).unwrap();
    w.commit().unwrap();
    assert!(matches!(
        ds.begin_episode().unwrap().commit(),
        Err(DataError::EmptyEpisode)
    ));
    assert_eq!(ds.num_episodes(), 1);
    assert!(validate(&dir).is_ok());
    assert!(matches!(
        Dataset::create(&dir, &s),
        Err(DataError::Exists(_))
    ));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn spec_errors_are_precise() {
    let check = |f: &dyn Fn(&mut fingereye_data::DatasetSpec)| {
        let mut s = spec();
        f(&mut s);
        s.validate().unwrap_err()
    };
    assert!(matches!(
        check(&|s| s.arrays[2].names.pop().map(|_| ()).unwrap()),
        SpecError::NamesLength {
            names: 3,
            elements: 4,
            ..
        }
    ));
    assert!(matches!(
        check(&|s| s.arrays.push(s.arrays[2].clone())),
        SpecError::KeyCollision { .. }
    ));
    assert!(matches!(
        check(&|s| s.arrays[2].key = "obs/plate".into()),
        SpecError::KeyCollision { .. }
    ));
    assert!(matches!(
        check(&|s| s.arrays[3].shape = vec![0]),
        SpecError::ZeroSize { .. }
    ));
    assert!(matches!(
        check(&|s| s.arrays[3].chunk_frames = 0),
        SpecError::ZeroSize {
            what: "chunk_frames",
            ..
        }
    ));
    assert!(matches!(
        check(&|s| s.arrays[3].key = "timestamp_ns".into()),
        SpecError::BadKey { .. }
    ));
    assert!(matches!(
        check(&|s| s.arrays[3].key = "obs//x".into()),
        SpecError::BadKey { .. }
    ));
    assert!(matches!(
        check(&|s| s.cameras[0].camera.width = 31),
        SpecError::CameraShape { .. }
    ));
    assert!(matches!(
        check(&|s| s.cameras[1].camera.fx = f64::NAN),
        SpecError::BadCamera { .. }
    ));
    assert!(matches!(
        check(&|s| s.cameras.push(s.cameras[0].clone())),
        SpecError::DuplicateCamera(_)
    ));
    assert!(matches!(
        check(&|s| s.record_rate_hz = 0.0),
        SpecError::Rate { .. }
    ));
    let dir = scratch("badspec");
    let mut bad = spec();
    bad.arrays[0].shape = vec![24, 0, 3];
    assert!(matches!(
        Dataset::create(&dir, &bad),
        Err(DataError::Spec(_))
    ));
}

#[test]
fn dropped_and_late_frames_are_counted() {
    let dir = scratch("drops");
    let s = spec();
    let mut ds = Dataset::create(&dir, &s).unwrap();
    let mut w = ds.begin_episode().unwrap();
    let ms = 1_000_000i64;
    let times = [0, 100, 200, 330, 700, 800, 1000, 1100];
    let want = [
        FrameTiming::OnTime,
        FrameTiming::OnTime,
        FrameTiming::OnTime,
        FrameTiming::Late,
        FrameTiming::AfterDrop(3),
        FrameTiming::OnTime,
        FrameTiming::AfterDrop(1),
        FrameTiming::OnTime,
    ];
    for (i, (&t, &expected)) in times.iter().zip(&want).enumerate() {
        let mut f: Frame = frame(&s, 0, i as u64);
        f.timestamp_ns = t * ms;
        assert_eq!(w.append(&f).unwrap(), expected, "frame {i}");
    }
    assert_eq!(w.timing_counts(), (1, 2, 4));
    w.set_attr("success", serde_json::json!(true));
    let m = w.commit().unwrap();
    assert_eq!(
        (
            m.late_frames,
            m.drop_events,
            m.dropped_frames,
            m.max_interval_ns
        ),
        (1, 2, 4, 370 * ms)
    );
    let ds = Dataset::open_read_only(&dir).unwrap();
    let m = ds.episode_meta(0).unwrap();
    assert_eq!((m.late_frames, m.drop_events, m.dropped_frames), (1, 2, 4));
    assert_eq!(m.attrs["success"], serde_json::json!(true));
    // Nothing was filled in: 8 frames stored, timestamps as given.
    let t = ds.read_episode("timestamp_ns", 0).unwrap();
    assert_eq!(
        t.values,
        Values::I64(times.iter().map(|t| t * ms).collect())
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// One vector array in 4-frame chunks: small enough to know every chunk file a recording leaves.
fn chunked_spec() -> fingereye_data::DatasetSpec {
    let mut s = spec();
    s.cameras.clear();
    let mut x = fingereye_data::ArraySpec::vector("obs/x", Dtype::F32, &["a", "b"], "m");
    x.chunk_frames = 4;
    s.arrays = vec![x];
    s
}

fn x_frame(g: u64, value: f32) -> Frame {
    Frame::new(1_000 + g as i64 * PERIOD_NS).with("obs/x", Values::F32(vec![value, -value]))
}

/// Records frames `frames` of the one-array spec (`obs/x` = (v(g), −v(g))) as one committed episode.
fn commit_x(ds: &mut Dataset, frames: std::ops::Range<u64>, v: impl Fn(u64) -> f32) {
    let mut w = ds.begin_episode().unwrap();
    for g in frames {
        w.append(&x_frame(g, v(g))).unwrap();
    }
    w.commit().unwrap();
}

/// Appends `frames` and leaves the episode open as a recorder that died would: neither the writer nor
/// the dataset is dropped, and the lock file is unlinked (a dead process's lock goes with it; the
/// forgotten one would still hold it).
fn die_with_open_x(
    mut ds: Dataset,
    dir: &Path,
    frames: std::ops::Range<u64>,
    v: impl Fn(u64) -> f32,
) {
    let mut w = ds.begin_episode().unwrap();
    for g in frames {
        w.append(&x_frame(g, v(g))).unwrap();
    }
    std::mem::forget(w);
    std::mem::forget(ds);
    std::fs::remove_file(dir.join("meta/fingereye/writer.lock")).unwrap();
}

/// A recorder that died with an episode open: the reopen removes exactly the chunk files beyond the
/// committed end (and leftover temporary files, each counted), bounds the lost frames from those chunks, and says it
/// was not clean. Known answer from the layout: 6 frames committed in 4-frame chunks (chunk 1 straddles
/// the end), 7 more appended, so chunks 1 (frames 4–7) and 2 (8–11) were flushed and frame 12 was only
/// buffered and logged; chunk 2 is the one beyond the end, and it proves frames up to 2·4 + 1 − 6 = 3
/// past the end (its first frame) — the progress note, written every 10 frames at 10 Hz, says 0.
#[test]
fn a_dead_recorders_tail_is_removed_and_counted() {
    let dir = scratch("dead-tail");
    let mut ds = Dataset::create(&dir, &chunked_spec()).unwrap();
    commit_x(&mut ds, 0..6, |g| g as f32 + 1.0);
    die_with_open_x(ds, &dir, 6..13, |g| g as f32 + 1.0);
    let chunks = dir.join("data/obs/x/c");
    assert!(chunks.join("2").is_dir() && !chunks.join("3").exists());
    // Leftovers of interrupted atomic writes: one in the straddling chunk, one in the chunk beyond the
    // end (removed with it, and counted), one beside the metadata.
    std::fs::write(chunks.join("1").join("0.tmp"), b"partial").unwrap();
    std::fs::write(chunks.join("2").join("0.tmp"), b"partial").unwrap();
    // And one of the bookkeeping files' own (an interrupted write of the commit log, below `meta/`).
    std::fs::write(dir.join("meta/fingereye/commit.json.tmp"), b"{").unwrap();
    std::fs::write(dir.join("data/obs/x/zarr.json.tmp"), b"{").unwrap();

    let ds = Dataset::open_with(&dir, fingereye_data::OpenEpisode::Discard).unwrap();
    let rec = ds.recovery().clone();
    assert!(!rec.is_clean(), "{rec:?}");
    assert_eq!(
        rec.removed_files, 5,
        "chunk 2 with its temp file, chunk 1's temp file, the metadata and the commit log temp files"
    );
    let dropped = rec.dropped_episode.expect("the open episode is reported");
    assert_eq!(dropped.start_frame, 6);
    assert_eq!(dropped.frames_at_least, 3);
    assert!(!chunks.join("2").exists());
    assert!(!chunks.join("1").join("0.tmp").exists());
    assert!(!dir.join("data/obs/x/zarr.json.tmp").exists());
    assert!(!dir.join("meta/fingereye/commit.json.tmp").exists());
    // The committed frames are untouched, chunk 1's included.
    let x = ds.read_array("obs/x", 0..6).unwrap();
    let want: Vec<f32> = (0..6)
        .flat_map(|g| [g as f32 + 1.0, -(g as f32 + 1.0)])
        .collect();
    assert_eq!(x.values, Values::F32(want));
    drop(ds);
    // And a clean reopen is clean.
    assert!(Dataset::open(&dir).unwrap().recovery().is_clean());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Every chunk of a committed episode is on disk even when it holds only the fill value (zeros): the
/// validator counts a missing chunk as corruption, and zarr would otherwise skip storing it.
#[test]
fn all_zero_chunks_are_stored_and_the_commit_is_stamped_with_the_wall_clock() {
    let dir = scratch("zero-chunks");
    let mut ds = Dataset::create(&dir, &chunked_spec()).unwrap();
    let before = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_millis() as u64;
    let mut w = ds.begin_episode().unwrap();
    for g in 0..8 {
        // +0.0 in both elements: the fill value bit for bit (−0.0 would not be).
        let zero =
            Frame::new(1_000 + g as i64 * PERIOD_NS).with("obs/x", Values::F32(vec![0.0; 2]));
        w.append(&zero).unwrap();
    }
    let meta = w.commit().unwrap();
    let after = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_millis() as u64;
    assert!(
        (before..=after).contains(&meta.committed_unix_ms),
        "committed at {} ms, between {before} and {after} expected",
        meta.committed_unix_ms
    );
    drop(ds);
    for c in ["0", "1"] {
        assert!(
            dir.join("data/obs/x/c").join(c).join("0").is_file(),
            "chunk {c}"
        );
    }
    let report = validate(&dir);
    assert!(report.is_ok(), "{report}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A commit log that exists but cannot be read is an I/O error naming it, not "not a dataset" (only a
/// missing file means absent); the dataset's Debug form names its folder and size.
#[test]
fn an_unreadable_commit_log_is_an_io_error_and_debug_names_the_dataset() {
    let dir = scratch("unreadable-log");
    let mut ds = Dataset::create(&dir, &chunked_spec()).unwrap();
    commit_x(&mut ds, 0..3, |_| 1.0);
    let shown = format!("{ds:?}");
    assert!(
        shown.contains(&dir.display().to_string()) && shown.contains("frames: 3"),
        "{shown}"
    );
    drop(ds);
    // A directory where the log file should be: reading it fails with EISDIR, not NotFound.
    let log = dir.join("meta/fingereye/commit.json");
    std::fs::remove_file(&log).unwrap();
    std::fs::create_dir(&log).unwrap();
    match Dataset::open_read_only(&dir) {
        Err(DataError::Io { path, .. }) => assert_eq!(path, log),
        other => panic!("expected an I/O error on {}, got {other:?}", log.display()),
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A shared buffer that `tracing` writes its lines into.
#[derive(Clone, Default)]
struct Captured(Arc<std::sync::Mutex<Vec<u8>>>);

impl std::io::Write for Captured {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl<'a> tracing_subscriber::fmt::MakeWriter<'a> for Captured {
    type Writer = Captured;
    fn make_writer(&'a self) -> Self::Writer {
        self.clone()
    }
}

/// What `tracing` has written in this test binary so far. A global subscriber, not a scoped one:
/// `tracing` caches each call site's interest across threads, so a thread-local subscriber can miss an event
/// while the parallel tests, with no subscriber, hit the same call site (it did, once, in CI).
fn captured_log() -> String {
    static LOG: std::sync::OnceLock<Captured> = std::sync::OnceLock::new();
    let out = LOG.get_or_init(|| {
        let out = Captured::default();
        let sub = tracing_subscriber::fmt()
            .with_writer(out.clone())
            .with_ansi(false)
            .finish();
        tracing::subscriber::set_global_default(sub).expect("the first global subscriber");
        out
    });
    String::from_utf8_lossy(&out.0.lock().unwrap()).into_owned()
}

/// Opening a dataset that needed recovery says so in a warning naming it (and a clean one stays silent).
#[test]
fn a_recovered_open_warns_and_a_clean_one_does_not() {
    let dir = scratch("recovery-warning");
    let ds = Dataset::create(&dir, &chunked_spec()).unwrap();
    die_with_open_x(ds, &dir, 0..5, |_| 2.0);
    let mine = |log: &str| {
        log.lines()
            .filter(|l| l.contains("recovered dataset") && l.contains(&dir.display().to_string()))
            .count()
    };
    let before = mine(&captured_log());
    let ds = Dataset::open_with(&dir, fingereye_data::OpenEpisode::Recover).unwrap();
    assert!(!ds.recovery().is_clean());
    let log = captured_log();
    assert_eq!(mine(&log), before + 1, "{log}");
    assert!(log
        .lines()
        .any(|l| l.contains("WARN") && l.contains("recovered dataset")));
    drop(ds);
    let ds = Dataset::open_with(&dir, fingereye_data::OpenEpisode::Recover).unwrap();
    assert!(ds.recovery().is_clean());
    assert_eq!(
        mine(&captured_log()),
        before + 1,
        "a clean open adds no warning"
    );
    drop(ds);
    let _ = std::fs::remove_dir_all(&dir);
}
