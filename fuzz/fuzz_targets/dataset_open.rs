//! A dataset's metadata as another tool (or a crash, or a disk) may leave it: the bytes replace one of
//! `zarr.json`, `meta/commit.json`, `meta/open_episode.json`, the open episode's log, an array's
//! `zarr.json` or one of its chunks in a small valid dataset; `validate` and both opens must not panic.
#![no_main]
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use fingereye_data::{ArraySpec, Dataset, DatasetSpec, Dtype, Frame, Values, FORMAT_VERSION};
use libfuzzer_sys::fuzz_target;

fn template() -> &'static PathBuf {
    static T: OnceLock<PathBuf> = OnceLock::new();
    T.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("fe-fuzz-ds-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut q = ArraySpec::vector("obs/q", Dtype::F32, &["a", "b"], "rad");
        q.chunk_frames = 4;
        let mut img = ArraySpec::vector("obs/cam/rgb", Dtype::U8, &[], "");
        img.shape = vec![2, 2, 3];
        img.chunk_frames = 2;
        let spec = DatasetSpec {
            format_version: FORMAT_VERSION,
            task: "fuzz".into(),
            robot: "fuzz".into(),
            record_rate_hz: 10.0,
            control_rate_hz: 10.0,
            software_version: "fuzz".into(),
            cameras: vec![],
            arrays: vec![q, img],
        };
        let mut ds = Dataset::create(&dir, &spec).expect("create");
        for ep in 0..2 {
            let mut w = ds.begin_episode().expect("begin");
            for i in 0..5i64 {
                let f = Frame::new(ep * 10_000_000_000 + i * 100_000_000)
                    .with("obs/q", Values::F32(vec![i as f32, -1.0]))
                    .with("obs/cam/rgb", Values::U8(vec![i as u8; 12]));
                w.append(&f).expect("append");
            }
            w.commit().expect("commit");
        }
        dir
    })
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("mkdir");
    for e in std::fs::read_dir(from).expect("read_dir").flatten() {
        let p = e.path();
        let q = to.join(e.file_name());
        if p.is_dir() {
            copy_dir(&p, &q);
        } else {
            std::fs::copy(&p, &q).expect("copy");
        }
    }
}

const TARGETS: [&str; 7] = [
    "zarr.json",
    "meta/commit.json",
    "meta/open_episode.json",
    "meta/open_episode.wal",
    "data/obs/q/zarr.json",
    "data/obs/q/c/0/0",
    "meta/episode_ends/zarr.json",
];

fuzz_target!(|data: &[u8]| {
    let Some((&which, rest)) = data.split_first() else { return };
    let dir = std::env::temp_dir().join(format!("fe-fuzz-case-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    copy_dir(template(), &dir);
    let target = dir.join(TARGETS[usize::from(which) % TARGETS.len()]);
    if let Some(parent) = target.parent() {
        let _ = std::fs::create_dir_all(parent);
    }
    if target.is_dir() {
        let _ = std::fs::remove_dir_all(&target);
    }
    if std::fs::write(&target, rest).is_err() {
        return;
    }
    let _ = fingereye_data::validate(&dir);
    if let Ok(ds) = Dataset::open_read_only(&dir) {
        for e in 0..ds.num_episodes() {
            let _ = ds.read_episode("obs/q", e);
        }
    }
    if let Ok(ds) = Dataset::open(&dir) {
        let _ = ds.num_frames();
    }
});
