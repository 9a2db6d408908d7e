//! Build script: an rpath to the MuJoCo library directory (set by `.cargo/config.toml`, filled by
//! `scripts/setup.sh`) so the binary finds libmujoco without LD_LIBRARY_PATH; with the `apriltag`
//! feature, also link Debian's `libapriltag-utils`, which holds the `image_u8_*` functions that
//! Debian's `libapriltag.so` does not export (`research/tag-anchors.md` §0).

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
    if std::env::var_os("CARGO_FEATURE_APRILTAG").is_some() {
        println!("cargo:rustc-link-lib=apriltag-utils");
    }
}
