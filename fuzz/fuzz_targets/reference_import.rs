//! The authors' zarr v2 layout as their scripts, another tool or a cut-off copy may leave it: the bytes
//! replace one array's `.zarray` or chunk (images, joint positions, actions, camera names, episode ends) of
//! a small valid store, which is then imported; an import that succeeds must give a dataset that validates.
//!
//! With `FINGEREYE_FUZZ_SEEDS=DIR` set, the template's files are written there as seeds first
//! (how `fuzz/seeds/reference_import/` was made).
#![no_main]
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use fingereye_interop::reference::{import_reference_zarr, ImportOptions};
use libfuzzer_sys::fuzz_target;

const FILES: [&str; 10] = [
    "data/obs/rgb_images/.zarray",
    "data/obs/rgb_images/0.0.0.0.0",
    "data/obs/all_qpos/.zarray",
    "data/obs/all_qpos/3.0",
    "data/actions/original_actions/.zarray",
    "data/actions/original_actions/0.0",
    "meta/rgb_camera_name_list/.zarray",
    "meta/rgb_camera_name_list/0",
    "meta/episode_ends/.zarray",
    "meta/episode_ends/0",
];

/// Writes an uncompressed v2 array with one chunk per frame; `frame_bytes` little-endian bytes each.
fn array(dir: &Path, shape: &[u64], dtype: &str, frame_bytes: usize) {
    std::fs::create_dir_all(dir).expect("array folder");
    let mut chunks = shape.to_vec();
    chunks[0] = 1;
    let meta = format!(
        r#"{{"chunks": {chunks:?}, "compressor": null, "dtype": "{dtype}", "fill_value": 0, "filters": null, "order": "C", "shape": {shape:?}, "zarr_format": 2}}"#
    );
    std::fs::write(dir.join(".zarray"), meta).expect("meta");
    for i in 0..shape[0] {
        let mut key = i.to_string();
        for _ in 1..shape.len() {
            key.push_str(".0");
        }
        let bytes: Vec<u8> = (0..frame_bytes).map(|b| (i as usize * 7 + b) as u8).collect();
        std::fs::write(dir.join(key), bytes).expect("chunk");
    }
}

fn template() -> &'static PathBuf {
    static T: OnceLock<PathBuf> = OnceLock::new();
    T.get_or_init(|| {
        let root = std::env::temp_dir().join(format!("fe-fuzz-ref-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        for g in ["", "data", "data/obs", "data/actions", "meta"] {
            std::fs::create_dir_all(root.join(g)).expect("group");
            std::fs::write(root.join(g).join(".zgroup"), br#"{"zarr_format": 2}"#).expect("group");
        }
        // 5 frames in 2 episodes; 2 cameras of 4 × 6 pixels (CHW); floats are small integers' bytes.
        array(&root.join("data/obs/rgb_images"), &[5, 2, 3, 4, 6], "|u1", 2 * 3 * 4 * 6);
        let f32s = |n: usize| n * 4;
        array(&root.join("data/obs/all_qpos"), &[5, 4], "<f4", f32s(4));
        array(&root.join("data/actions/original_actions"), &[5, 3], "<f4", f32s(3));
        let names = root.join("meta/rgb_camera_name_list");
        std::fs::create_dir_all(&names).expect("names");
        std::fs::write(
            names.join(".zarray"),
            r#"{"chunks": [2], "compressor": null, "dtype": "|O", "fill_value": 0, "filters": [{"id": "vlen-utf8"}], "order": "C", "shape": [2], "zarr_format": 2}"#,
        )
        .expect("names meta");
        let mut chunk = 2u32.to_le_bytes().to_vec();
        for n in ["I-tip", "T-root"] {
            chunk.extend((n.len() as u32).to_le_bytes());
            chunk.extend(n.as_bytes());
        }
        std::fs::write(names.join("0"), chunk).expect("names chunk");
        let ends = root.join("meta/episode_ends");
        std::fs::create_dir_all(&ends).expect("ends");
        std::fs::write(
            ends.join(".zarray"),
            r#"{"chunks": [2], "compressor": null, "dtype": "<i8", "fill_value": 0, "filters": null, "order": "C", "shape": [2], "zarr_format": 2}"#,
        )
        .expect("ends meta");
        let bytes: Vec<u8> = [2i64, 5].iter().flat_map(|e| e.to_le_bytes()).collect();
        std::fs::write(ends.join("0"), bytes).expect("ends chunk");
        if let Some(seeds) = std::env::var_os("FINGEREYE_FUZZ_SEEDS") {
            let seeds = Path::new(&seeds);
            std::fs::create_dir_all(seeds).expect("seed folder");
            for (i, name) in FILES.iter().enumerate() {
                let mut seed = vec![i as u8];
                seed.extend(std::fs::read(root.join(name)).expect("template file"));
                std::fs::write(seeds.join(format!("{i:02}")), seed).expect("seed");
            }
        }
        root
    })
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("mkdir");
    for e in std::fs::read_dir(from).expect("read_dir").flatten() {
        let (p, q) = (e.path(), to.join(e.file_name()));
        if p.is_dir() {
            copy_dir(&p, &q);
        } else {
            std::fs::copy(&p, &q).expect("copy");
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let template = template();
    let Some((&which, rest)) = data.split_first() else { return };
    let base = std::env::temp_dir().join(format!("fe-fuzz-ref-case-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let (src, out) = (base.join("src"), base.join("out"));
    copy_dir(template, &src);
    std::fs::write(src.join(FILES[usize::from(which) % FILES.len()]), rest).expect("write");
    if import_reference_zarr(&src, &out, &ImportOptions::default()).is_ok() {
        let report = fingereye_data::validate(&out);
        assert!(report.is_ok(), "an accepted import must validate: {report}");
    }
});
